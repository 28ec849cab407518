"""Streaming: the bounded tracker and pipeline.stream give the offline tracks in flat memory."""

import csv
import dataclasses
import subprocess
import sys

import numpy as np
import pytest

from skeletrack.config import Config
from skeletrack.io.export import CsvStream, read_csv, write_csv
from skeletrack.pipeline import per_frame, reconstruct, stream
from skeletrack.structures import DetectionSequence, FrameDetections
from skeletrack.synthetic import make_scene
from skeletrack.tracking import IncrementalTracker, TrackingParams

NO_REFINE = dataclasses.replace(Config(), refinement=dataclasses.replace(Config().refinement, enabled=False))


def looped(scene, frames):
    """The scene played forwards and backwards up to ``frames`` frames (constant memory)."""
    base, period = list(scene.detections.frames), 2 * len(scene.detections) - 2
    load = scene.detections.__getitem__  # frame number -> FrameDetections

    def loader(f):
        i = f % period
        return FrameDetections(f, load(base[i if i < len(base) else period - i]).poses)

    return DetectionSequence(scene.detections.rig, scene.detections.skeleton, range(frames), loader,
                             fps=scene.detections.fps)


def test_bounded_tracker_releases_what_the_unbounded_one_does():
    scene = make_scene("lab", seed=1, frames=150)
    results = list(per_frame(scene.detections))
    full = IncrementalTracker(TrackingParams(), fps=scene.fps)
    bounded = IncrementalTracker(TrackingParams(), fps=scene.fps, bounded=True)
    a, b = [], []
    for r in results:
        a += full.push(r)
        b += bounded.push(r)
    a += full.flush()
    b += bounded.flush()
    assert [x.frame for x in a] == [x.frame for x in b] == [r.frame for r in results]
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x.ids, y.ids)
        np.testing.assert_array_equal(x.points, y.points)
        np.testing.assert_array_equal(x.provisional, y.provisional)
    with pytest.raises(RuntimeError, match="bounded"):
        bounded.finish()
    # Every kept track of the offline run was decided "kept" early, every culled one "culled".
    tracks, _ = full.finish()
    kept = {t.id for t in tracks}
    seen = {int(t) for x in b for t in x.ids}
    assert all(bounded.verdict(t) == (t in kept) for t in seen)


def test_bounded_tracker_state_stays_small():
    scene = make_scene("demo", seed=0, frames=200)
    seq = looped(scene, 2000)
    tracker = IncrementalTracker(Config().tracking, fps=seq.fps, bounded=True)
    sizes = []
    for i, r in enumerate(per_frame(seq, predict=lambda f: tracker.predict(f)[1])):
        tracker.push(r)
        if i in (500, 1999):
            sizes.append(tracker.memory_footprint())
    early, late = sizes
    gap = Config().tracking.max_gap_frames
    assert late.frames <= 2 * gap + 3 and late.skeleton_frames <= 2 * gap + 3
    assert late.longest_track <= 64 + Config().tracking.reach + 3 + gap + 2  # trimmed in blocks
    assert late.skeletons <= early.skeletons * 2 and late.tracks <= early.tracks + 5


def test_stream_gives_the_offline_tracks():
    scene = make_scene("lab", seed=3, frames=240)
    rec = reconstruct(scene.detections, NO_REFINE)
    stats = {}
    out = list(stream(scene.detections, NO_REFINE, stats=stats))
    assert [d.frame for d in out] == list(scene.detections.frames)
    assert stats["frames"] == stats["released"] == 240
    assert stats["tracks_kept"] == len(rec.tracks)
    by_track = {t.id: dict(zip(t.frames.tolist(), t.points)) for t in rec.tracks}
    n = 0
    for d in out:
        assert not d.provisional.any()
        for tid, pts in zip(d.ids.tolist(), d.points):
            np.testing.assert_array_equal(pts, by_track[tid][d.frame])
            n += 1
    assert n == sum(len(t.frames) for t in rec.tracks)


def test_stream_csv_matches_write_csv(tmp_path):
    scene = make_scene("demo", seed=2, frames=120)
    rec = reconstruct(scene.detections, NO_REFINE)
    write_csv(rec, tmp_path / "offline.csv", fps=30)
    with CsvStream(tmp_path / "stream.csv", scene.detections.skeleton.joints, fps=30) as f:
        for d in stream(scene.detections, NO_REFINE):
            f.write_frame(d.frame, d.ids, d.points)
    assert (tmp_path / "stream.csv").read_text() == (tmp_path / "offline.csv").read_text()
    assert read_csv(tmp_path / "stream.csv").points.shape[1] == len(rec.tracks)


def test_interrupted_stream_leaves_no_partial_csv(tmp_path):
    scene = make_scene("demo", seed=2, frames=60)
    path = tmp_path / "out.csv"
    path.write_text("previous\n")
    with pytest.raises(KeyboardInterrupt):
        with CsvStream(path, scene.detections.skeleton.joints) as f:
            for i, d in enumerate(stream(scene.detections, NO_REFINE)):
                f.write_frame(d.frame, d.ids, d.points)
                if i == 30:
                    raise KeyboardInterrupt
    assert path.read_text() == "previous\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.csv"]


def test_cli_stream(tmp_path):
    project = tmp_path / "p"
    run = lambda *a: subprocess.run([sys.executable, "-m", "skeletrack", *a], capture_output=True, text=True)
    r = run("synth", "--preset", "demo", "--seed", "1", "--frames", "60", "--out", str(project))
    assert r.returncode == 0, r.stderr
    r = run("reconstruct", str(project), "--stream", "-o", str(tmp_path / "s.csv"), "-q")
    assert r.returncode == 0, r.stderr
    assert "frames: 60" in r.stdout
    rows = list(csv.reader(open(tmp_path / "s.csv")))
    assert rows[0][:3] == ["frame", "time", "track"] and len(rows) > 60
    r = run("reconstruct", str(project), "--stream", "-o", str(tmp_path / "s.json"), "-q")
    assert r.returncode != 0 and "OUT.csv" in r.stderr and "Traceback" not in r.stderr
    r = run("reconstruct", str(project), "--stream", "-o", str(tmp_path / "t.csv"), "--trc", str(tmp_path / "x"), "-q")
    assert r.returncode != 0 and "--trc" in r.stderr
