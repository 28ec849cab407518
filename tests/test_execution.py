"""Chunked runs (processes, Dask, checkpoints) give the serial run's output, bit for bit."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from skeletrack.config import Config
from skeletrack.execution import ChunkParams, chunked_per_frame, local_executor
from skeletrack.pipeline import per_frame, reconstruct
from skeletrack.synthetic import make_scene
from skeletrack.tracking import IncrementalTracker


@pytest.fixture(scope="module")
def scene():
    return make_scene("lab", seed=2, frames=120)


@pytest.fixture(scope="module")
def serial(scene):
    return reconstruct(scene.detections, Config())


def assert_same(a, b):
    assert a.frames == b.frames
    assert [t.id for t in a.tracks] == [t.id for t in b.tracks]
    for s, t in zip(a.tracks, b.tracks):
        np.testing.assert_array_equal(s.frames, t.frames)
        np.testing.assert_array_equal(s.points, t.points)  # bit for bit, NaN where NaN
    np.testing.assert_array_equal(a.assignments, b.assignments)
    np.testing.assert_array_equal(a.swapped, b.swapped)


def test_trimmed_tracker_predicts_and_links_as_the_full_one(scene):
    results = list(per_frame(scene.detections, Config()))
    full = IncrementalTracker(Config().tracking, scene.fps, release=False)
    for r in results[:60]:
        full.push(r)
    cut = full.trimmed()
    assert cut.window_state() == full.window_state()
    assert cut.memory_footprint().skeleton_frames <= Config().tracking.max_gap_frames \
        < full.memory_footprint().skeleton_frames
    for r in results[60:]:
        for tracker in (full, cut):
            tracker.push(r)
        np.testing.assert_array_equal(full.predict(r.frame + 1)[1], cut.predict(r.frame + 1)[1])
        assert full.window_state() == cut.window_state()


@pytest.mark.parametrize("warmup", [40, 2])
def test_chunks_in_this_process_give_the_serial_output(scene, serial, warmup, tmp_path):
    # warmup=2 is shorter than the tracker's memory: chunks miss the serial state and are run
    # again from the previous chunk's; the output must not change either way.
    rec = reconstruct(scene.detections, Config(), checkpoint=tmp_path / "ck",
                      chunks=ChunkParams(chunk_frames=25, warmup_frames=warmup))
    assert_same(serial, rec)
    assert rec.stats["chunks"] == 5
    if warmup == 2:
        assert rec.stats["chunks_rerun"] >= 1
    else:
        assert rec.stats["chunks_rerun"] == 0
    assert len(list((tmp_path / "ck").glob("chunk-*.pkl"))) == 5


def test_two_worker_processes_give_the_serial_output(scene, serial):
    with local_executor(2) as ex:
        rec = reconstruct(scene.detections, Config(), executor=ex, workers=2, chunks=ChunkParams(chunk_frames=40))
    assert_same(serial, rec)


def test_dask_local_cluster_gives_the_serial_output_without_id_breaks(scene, serial):
    pytest.importorskip("dask.distributed")
    from skeletrack.evaluation import evaluate_scene
    from skeletrack.execution import DaskExecutor
    from skeletrack.project import truth_reconstruction

    with DaskExecutor(local_workers=2) as ex:
        assert ex.workers == 2
        rec = reconstruct(scene.detections, Config(), executor=ex, workers=2, chunks=ChunkParams(chunk_frames=30))
    assert_same(serial, rec)
    # Chunk boundaries at frames 30, 60, 90: every person keeps one track across them.
    ident = evaluate_scene(rec, truth_reconstruction(scene)).identity
    assert ident.num_switches == 0 and len(rec.tracks) == len(scene.person_ids)
    for t in rec.tracks:
        assert t.frames[0] < 30 and t.frames[-1] > 90


def test_unguided_chunks_need_no_warm_up(scene):
    import dataclasses

    cfg = Config()
    cfg = dataclasses.replace(cfg, tracking=dataclasses.replace(cfg.tracking, guide_association=False))
    want = list(per_frame(scene.detections.select(range(50)), cfg))
    got = list(chunked_per_frame(scene.detections.select(range(50)), cfg, None, ChunkParams(chunk_frames=7)))
    assert [r.frame for r in got] == [r.frame for r in want]
    for a, b in zip(got, want):
        np.testing.assert_array_equal(a.points, b.points)


def test_checkpoint_of_another_run_is_refused(scene, tmp_path):
    from skeletrack.errors import InputError

    ck = tmp_path / "ck"
    reconstruct(scene.detections.select(range(30)), Config(), checkpoint=ck, chunks=ChunkParams(chunk_frames=10))
    with pytest.raises(InputError, match="another run"):
        reconstruct(scene.detections.select(range(40)), Config(), checkpoint=ck, chunks=ChunkParams(chunk_frames=10))


def _cli(*args):
    return [sys.executable, "-m", "skeletrack", *args]


def _reconstruct_args(project, out, ck):
    return _cli("reconstruct", "-q", "-v", str(project), "-o", str(out), "--no-pose3d", "--no-refine",
                "--checkpoint", str(ck), "--chunk-frames", "20")


def test_killed_run_leaves_the_previous_output_and_resumes_to_the_same_result(tmp_path):
    project = tmp_path / "proj"
    subprocess.run(_cli("synth", "--preset", "lab", "--seed", "5", "--frames", "240", "--out", str(project)),
                   check=True, capture_output=True)
    # The uninterrupted run.
    full = tmp_path / "full.json"
    subprocess.run(_reconstruct_args(project, full, tmp_path / "ck_full"), check=True, capture_output=True)
    # The interrupted one: killed once some chunks are saved; the old output must survive.
    out, ck = tmp_path / "out.json", tmp_path / "ck"
    out.write_text('{"previous": true}')
    proc = subprocess.Popen(_reconstruct_args(project, out, ck), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None and not (ck / "chunk-00003.pkl").exists():
        time.sleep(0.01)
    assert proc.poll() is None, "the run finished before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert json.loads(out.read_text()) == {"previous": True}
    saved = sorted(p.name for p in ck.glob("chunk-*.pkl"))
    assert 3 <= len(saved) < 12
    # Resume: the saved chunks are loaded, the rest computed; the result is the uninterrupted one.
    r = subprocess.run(_reconstruct_args(project, out, ck), capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert f"{len(saved)} from the checkpoint" in r.stderr
    a, b = json.loads(full.read_text()), json.loads(out.read_text())
    assert a["tracks"] == b["tracks"] and a["assignments"] == b["assignments"]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".out.json")]


@pytest.mark.parametrize("flags, what", [(["--chunk-frames", "0"], "--chunk-frames"), (["--workers", "-1"], "--workers"),
                                         (["--dask-local", "0"], "--dask-local"),
                                         (["--dask-local", "1", "--scheduler", "tcp://127.0.0.1:1"], "not both")])
def test_cli_rejects_bad_execution_flags(tmp_path, flags, what):
    project = tmp_path / "p"
    subprocess.run(_cli("synth", "--preset", "demo", "--frames", "10", "--out", str(project)), check=True,
                   capture_output=True)
    r = subprocess.run(_cli("reconstruct", str(project), "-q", "-o", str(tmp_path / "o.json"), *flags),
                       capture_output=True, text=True)
    assert r.returncode == 2 and what in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert not (tmp_path / "o.json").exists()
