"""Reading per-frame detection files ahead, in a forked process (skeletrack.io.read_ahead)."""

import json
import sys

import numpy as np
import pytest

from skeletrack.errors import InputError
from skeletrack.io import read_openpose
from skeletrack.io.read_ahead import BATCH, MIN_FRAMES, read_ahead, worth_reading_ahead
from skeletrack.project import write_scene
from skeletrack.synthetic import make_scene

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="read-ahead forks: Linux only")


@pytest.fixture(scope="module")
def project(tmp_path_factory):
    root = tmp_path_factory.mktemp("ra") / "proj"
    write_scene(make_scene("demo", seed=1, frames=MIN_FRAMES + 10, people=2, cameras=3), root)
    return root


def _sequence(project):
    from skeletrack.io import read_calibration

    rig = read_calibration(next((project / "calibration").glob("*.toml")))
    return read_openpose(project / "pose", rig)


def test_the_frames_read_ahead_are_the_frames_read_here(project):
    seq = _sequence(project)
    assert seq.from_files and seq.select(seq.frames[:5]).from_files
    here, ahead = list(seq), list(read_ahead(seq))
    assert [f.frame for f in ahead] == [f.frame for f in here] == seq.frames
    for a, b in zip(ahead, here):
        assert len(a.poses) == len(b.poses)
        for pa, pb in zip(a.poses, b.poses):
            assert pa.dtype == pb.dtype and pa.shape == pb.shape
            assert pa.tobytes() == pb.tobytes()  # bit for bit, NaN included


def test_a_reconstruction_is_the_same_with_and_without_it(project, tmp_path):
    """In a fresh process (this one may hold threads, where read-ahead stands aside)."""
    import os
    import subprocess

    outputs = []
    for flag in ("1", "0"):
        out = tmp_path / f"out{flag}.json"
        env = dict(os.environ, SKELETRACK_READ_AHEAD=flag)
        script = ("import sys; from skeletrack.io.read_ahead import worth_reading_ahead as w; "
                  "import skeletrack.io.read_ahead as m; from skeletrack.cli import main; "
                  "seen = []; m.worth_reading_ahead = lambda *a: seen.append(w(*a)) or seen[-1]; "
                  "import skeletrack.frame as f; f.worth_reading_ahead = m.worth_reading_ahead; "
                  f"code = main(['reconstruct', '-q', '--no-refine', {str(project)!r}, '-o', {str(out)!r}]); "
                  "print(seen); sys.exit(code)")
        done = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True)
        assert done.returncode == 0, done.stderr
        assert done.stdout.strip().splitlines()[-1] == ("[True]" if flag == "1" else "[False]")
        outputs.append(json.loads(out.read_text()))
    assert outputs[0] == outputs[1] and outputs[0]["tracks"]


def test_a_bad_file_fails_after_the_frames_before_it(tmp_path, project):
    import shutil

    root = tmp_path / "proj"
    shutil.copytree(project, root)
    seq = _sequence(root)
    bad_frame = seq.frames[BATCH + 3]  # inside the second batch
    cam_dir = sorted((root / "pose").iterdir())[1]
    bad = next(p for p in sorted(cam_dir.iterdir()) if p.name.endswith(f"{bad_frame:06d}.json")
               or p.stem.endswith(str(bad_frame).zfill(12)))
    doc = json.loads(bad.read_text())
    doc["people"] = "nobody"
    bad.write_text(json.dumps(doc))
    got = []
    with pytest.raises(InputError, match=bad.name + ".*'people' must be a list"):
        for frame in read_ahead(seq):
            got.append(frame.frame)
    assert got == seq.frames[: seq.frames.index(bad_frame)]


def test_stopping_early_stops_the_reader(project):
    reader = read_ahead(_sequence(project))
    assert [next(reader).frame for _ in range(3)] == _sequence(project).frames[:3]
    reader.close()
    assert not reader._child.is_alive()
    with pytest.raises(StopIteration):
        next(reader)


def test_only_where_it_pays(project):
    seq = _sequence(project)
    assert not worth_reading_ahead(seq, MIN_FRAMES - 1)  # too short to pay the fork
    assert not worth_reading_ahead(list(seq), len(seq))  # frames already in memory
    scene = make_scene("demo", seed=1, frames=MIN_FRAMES, people=1, cameras=2)
    assert not scene.detections.from_files
    import threading

    stop = threading.Event()
    other = threading.Thread(target=stop.wait)
    other.start()
    try:
        assert not worth_reading_ahead(seq, len(seq))  # another thread: no fork
    finally:
        stop.set()
        other.join()


def test_the_reader_does_not_outlive_a_killed_parent(project, tmp_path):
    """A parent killed while the child waits on a full queue: the child ends within seconds."""
    import os
    import signal
    import subprocess
    import time

    pid_file = tmp_path / "child.pid"
    script = ("import sys, time; sys.path[:0] = []; import skeletrack.io.read_ahead as m; m.DEPTH = 1; m.BATCH = 1; "
              "from skeletrack.io import read_calibration, read_openpose; from pathlib import Path; "
              f"root = Path({str(project)!r}); rig = read_calibration(next((root / 'calibration').glob('*.toml'))); "
              "r = m.read_ahead(read_openpose(root / 'pose', rig)); next(r); "
              f"Path({str(pid_file)!r}).write_text(str(r._child.pid)); time.sleep(60)")
    parent = subprocess.Popen([sys.executable, "-c", script])
    try:
        for _ in range(200):
            if pid_file.exists() and pid_file.read_text():
                break
            time.sleep(0.05)
        child = int(pid_file.read_text())
    finally:
        parent.send_signal(signal.SIGKILL)
        parent.wait()
    for _ in range(100):  # its queue is full: it notices the orphaning at its next timeout (1 s)
        try:
            os.kill(child, 0)
        except ProcessLookupError:
            return
        if open(f"/proc/{child}/stat").read().split()[2] == "Z":  # a zombie, reaped by init later
            return
        time.sleep(0.1)
    pytest.fail(f"the read-ahead process {child} outlived its killed parent by 10 s")
