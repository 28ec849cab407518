"""``skeletrack calibrate``, ``reconstruct --refine-calibration``, and time offsets carried through
reconstruct, evaluate and export (issue 15's wiring into the product)."""

import dataclasses
import json
import re
import subprocess
import sys

import numpy as np
import pytest

from skeletrack.camera import Rig
from skeletrack.cli import main
from skeletrack.evaluation import evaluate_scene
from skeletrack.io import read_calibration, read_detections
from skeletrack.io.reconstruction import read_reconstruction, write_reconstruction
from skeletrack.pipeline import reconstruct
from skeletrack.project import export_openpose, truth_reconstruction
from skeletrack.selfcal import rig_errors, with_rig
from skeletrack.synthetic import make_scene


def run(*args):
    return subprocess.run([sys.executable, "-m", "skeletrack", *args], capture_output=True, text=True)


@pytest.fixture(scope="module")
def wrong_rig_project(tmp_path_factory):
    """A lab scene on disk whose calibration is 1.5 deg / 8 cm off, with its true calibration."""
    out = tmp_path_factory.mktemp("selfcal") / "lab"
    assert main(["synth", "--preset", "lab", "--seed", "1", "--frames", "90", "--calibration-error", "1.5,0.08",
                 "--out", str(out)]) == 0
    return out


def test_synth_writes_the_wrong_calibration_and_the_true_one(wrong_rig_project):
    given = read_calibration(wrong_rig_project / "calibration" / "Calib_scene.toml")
    true = read_calibration(wrong_rig_project / "truth_calibration.toml")
    errors = rig_errors(given, true, align=False)
    np.testing.assert_allclose(errors["rotation_deg"], 1.5, atol=1e-6)
    np.testing.assert_allclose(errors["centre_m"], 0.08, atol=1e-6)


def test_synth_rejects_a_malformed_calibration_error(tmp_path):
    r = run("synth", "--preset", "lab", "--calibration-error", "2", "--out", str(tmp_path / "s"))
    assert r.returncode == 2 and "DEG,METRES" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "s").exists()


def test_calibrate_writes_a_rig_closer_to_the_truth(wrong_rig_project, tmp_path, capsys):
    refined = tmp_path / "refined.toml"
    assert main(["calibrate", str(wrong_rig_project), "-o", str(refined), "--fix-intrinsics"]) == 0
    text = capsys.readouterr().out
    assert "refined" in text and f"wrote {refined}" in text
    true = read_calibration(wrong_rig_project / "truth_calibration.toml")
    given = read_calibration(wrong_rig_project / "calibration" / "Calib_scene.toml")
    after, before = rig_errors(read_calibration(refined), true), rig_errors(given, true)
    assert after["rotation_deg"].max() < 0.2 < before["rotation_deg"].min()
    assert after["centre_m"].max() < 0.02 < before["centre_m"].min()


def test_a_camera_without_detections_is_written_as_given(wrong_rig_project, tmp_path, capsys):
    import shutil

    project = tmp_path / "lab"
    shutil.copytree(wrong_rig_project, project)
    shutil.rmtree(project / "pose" / "cam_03_json")
    refined = tmp_path / "refined.toml"
    assert main(["calibrate", "-q", str(project), "-o", str(refined), "--fix-intrinsics"]) == 0
    text = capsys.readouterr().out
    assert "note: cam_03: no detections, so not refined: written as given" in text
    given, out = read_calibration(project / "calibration" / "Calib_scene.toml"), read_calibration(refined)
    assert out.names == given.names  # every camera of the input, in its order
    np.testing.assert_allclose(out["cam_03"].R, given["cam_03"].R, atol=1e-9)
    np.testing.assert_allclose(out["cam_03"].t, given["cam_03"].t, atol=1e-9)
    assert not np.allclose(out["cam_02"].R, given["cam_02"].R, atol=1e-6)


def test_reconstruct_refine_calibration_writes_it_beside_the_output(wrong_rig_project, tmp_path):
    out = tmp_path / "out.json"
    plain = tmp_path / "plain.json"
    assert main(["reconstruct", "-q", str(wrong_rig_project), "-o", str(plain)]) == 0
    assert main(["reconstruct", "-q", str(wrong_rig_project), "-o", str(out), "--refine-calibration",
                 "--fix-intrinsics"]) == 0
    assert (tmp_path / "out.calibration.toml").is_file()
    truth = read_reconstruction(wrong_rig_project / "truth.json")
    refined = evaluate_scene(read_reconstruction(out), truth)
    given = evaluate_scene(read_reconstruction(plain), truth)
    assert refined.association.f1 > 0.98 and refined.mpjpe_m < 0.5 * given.mpjpe_m
    # evaluate scores in the refined rig's own frame (the given one's gauge) and says how to align
    r = run("evaluate", str(out), "--truth", str(wrong_rig_project / "truth.json"))
    assert r.returncode == 0 and "--align" in r.stdout and "out.calibration.toml" in r.stdout
    r = run("evaluate", str(out), "--truth", str(wrong_rig_project / "truth.json"),
            "--align", str(tmp_path / "out.calibration.toml"), str(wrong_rig_project / "truth_calibration.toml"))
    assert r.returncode == 0 and r.stdout.startswith("aligned: ") and "note:" not in r.stdout
    aligned = float(r.stdout.split("MPJPE: ")[1].split(" mm")[0])
    assert aligned < 1000 * refined.mpjpe_m


def test_align_reconstruction_undoes_a_known_similarity(wrong_rig_project):
    from skeletrack.errors import InputError
    from skeletrack.selfcal import align_reconstruction, transform_rig
    from skeletrack.structures import Track

    truth = read_reconstruction(wrong_rig_project / "truth.json")
    true = read_calibration(wrong_rig_project / "truth_calibration.toml")
    a = np.radians(5.0)
    Q = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
    s, p = 1.02, np.array([0.3, -0.2, 0.1])
    moved_rig = Rig(reversed(list(transform_rig(true, s, Q, p))))  # another camera order: matched by name
    moved = dataclasses.replace(truth, tracks=[Track(t.id, t.frames, s * t.points @ Q.T + p) for t in truth.tracks])
    back, (s2, Q2, p2), err = align_reconstruction(moved, moved_rig, true)
    assert s2 == pytest.approx(1 / s) and np.allclose(Q2, Q.T) and err["centre_m"].max() < 1e-9
    for t, u in zip(back.tracks, truth.tracks):
        np.testing.assert_allclose(t.points, u.points, atol=1e-9)
    assert evaluate_scene(back, truth).mpjpe_m < 1e-6 < 0.05 < evaluate_scene(moved, truth).mpjpe_m
    with pytest.raises(InputError, match=r"different cameras: only the reference has \['cam_05'\]"):
        align_reconstruction(moved, Rig(list(moved_rig)[1:]), true)
    two = Rig(list(true)[:2])
    with pytest.raises(InputError, match="three cameras or more"):
        align_reconstruction(moved, two, two)


def test_evaluate_align_names_a_missing_calibration(wrong_rig_project, tmp_path):
    r = run("evaluate", str(wrong_rig_project / "truth.json"), "--truth", str(wrong_rig_project / "truth.json"),
            "--align", str(tmp_path / "nope.toml"), str(wrong_rig_project / "truth_calibration.toml"))
    assert r.returncode == 2 and "nope.toml: --align: no such calibration" in r.stderr and "Traceback" not in r.stderr
    two = tmp_path / "two.toml"
    from skeletrack.io import write_calibration_toml
    write_calibration_toml(Rig(list(read_calibration(wrong_rig_project / "truth_calibration.toml"))[:2]), two)
    r = run("evaluate", str(wrong_rig_project / "truth.json"), "--truth", str(wrong_rig_project / "truth.json"),
            "--align", str(two), str(wrong_rig_project / "truth_calibration.toml"))
    assert r.returncode == 2 and "are not those" in r.stderr and "Traceback" not in r.stderr


def test_calibration_flags_belong_to_refine_calibration(wrong_rig_project, tmp_path):
    r = run("reconstruct", str(wrong_rig_project), "-o", str(tmp_path / "o.json"), "--sync")
    assert r.returncode == 2 and "--refine-calibration" in r.stderr
    assert not (tmp_path / "o.json").exists()


def test_calibrate_fails_in_one_line_and_writes_nothing(tmp_path):
    project = tmp_path / "p"
    assert main(["synth", "--preset", "demo", "--frames", "10", "--out", str(project)]) == 0
    for path in (project / "pose").glob("*/*.json"):  # no camera sees anyone
        path.write_text(json.dumps({"version": 1.3, "people": []}))
    r = run("calibrate", str(project), "-o", str(tmp_path / "refined.toml"))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    errors = [line for line in r.stderr.splitlines() if "error:" in line]  # besides the reader's WARNING
    assert len(errors) == 1 and "nothing to calibrate from" in errors[0]
    assert not (tmp_path / "refined.toml").exists()
    r = run("calibrate", str(project), "-o", str(tmp_path / "refined.json"))
    assert r.returncode == 2 and ".toml" in r.stderr


def _session(tmp_path, halves: bool = True):
    """A Pose2Sim session as Pose2Sim lays it out (the calibration, 1 deg / 5 cm off, beside the
    participant; a Config.toml at each level) holding trial P1/T1 of 40 frames; with ``halves``,
    also P1/T2, T1 keeping the first 20 frames and T2 the last 20."""
    import shutil

    session = tmp_path / "session"
    trial = session / "P1" / "T1"
    assert main(["synth", "--preset", "demo", "--frames", "40", "--calibration-error", "1,0.05", "--out", str(trial)]) == 0
    shutil.move(trial / "calibration", session / "calibration")
    for level in (session, session / "P1"):
        shutil.copy(trial / "Config.toml", level / "Config.toml")
    if halves:
        shutil.copytree(trial, session / "P1" / "T2")
        for half, folder in ((slice(20, None), trial), (slice(None, 20), session / "P1" / "T2")):
            for camera in (folder / "pose").iterdir():
                for path in sorted(camera.glob("*.json"))[half]:
                    path.unlink()
    return session, trial


def test_calibrate_takes_a_sessions_trials_at_once_and_one_with_sync(tmp_path):
    # One trial: calibrate takes it and says so. Two (the first and the second half of the
    # recording): both at once; with --sync, whose offsets are per trial, one error line lists
    # them and nothing is written.
    import shutil

    session, trial = _session(tmp_path / "one", halves=False)
    r = run("calibrate", str(session), "-o", str(tmp_path / "one.toml"), "--fix-intrinsics")
    assert r.returncode == 0, r.stderr
    assert f"calibrating from {trial}, the one trial found in {session}" in r.stdout
    assert "self-calibration: refined" in r.stdout and (tmp_path / "one.toml").is_file()
    session, trial = _session(tmp_path / "two")
    shutil.rmtree(session / "P1" / "T2" / "pose" / "cam_03_json")  # in T1 only
    for folder in (trial, session / "P1" / "T2"):
        shutil.rmtree(folder / "pose" / "cam_04_json")  # in neither: written as given
    r = run("calibrate", str(session), "-o", str(tmp_path / "both.toml"), "--fix-intrinsics")
    assert r.returncode == 0, r.stderr
    assert f"calibrating from the 2 trials in {session} at once (P1/T1, P1/T2): 40 frames" in r.stdout
    assert "self-calibration: refined" in r.stdout and "note: cam_04: no detections, so not refined" in r.stdout
    both, true = read_calibration(tmp_path / "both.toml"), read_calibration(trial / "truth_calibration.toml")
    given = read_calibration(session / "calibration" / "Calib_scene.toml")
    assert both.names == given.names and np.allclose(both["cam_04"].P, given["cam_04"].P)
    three = [n for n in both.names if n != "cam_04"]
    assert rig_errors(both.subset(three), true.subset(three))["rotation_deg"].max() < 0.5
    alone = run("calibrate", str(trial), "-o", str(tmp_path / "alone.toml"), "--fix-intrinsics")
    used = [int(re.search(r"(\d+) person-frames of", out).group(1)) for out in (r.stdout, alone.stdout)]
    assert used[0] > 1.5 * used[1]  # the second trial's people joined the first's
    r = run("calibrate", str(session), "-o", str(tmp_path / "sync.toml"), "--sync")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    errors = [line for line in r.stderr.splitlines() if "error:" in line]
    assert len(errors) == 1 and "holds 2 Pose2Sim trials (P1/T1, P1/T2), whose time offsets may differ" in errors[0]
    assert not (tmp_path / "sync.toml").exists()


def test_calibrate_a_session_whose_trials_are_calibrated_otherwise_fails_in_one_line(tmp_path):
    import shutil

    session, trial = _session(tmp_path)
    other = session / "P1" / "T2" / "calibration"  # T2's own calibration: the true one, not the session's
    other.mkdir()
    shutil.copy(trial / "truth_calibration.toml", other / "Calib_scene.toml")
    r = run("calibrate", str(session), "-o", str(tmp_path / "refined.toml"))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    errors = [line for line in r.stderr.splitlines() if "error:" in line]
    assert len(errors) == 1 and "T2 is calibrated otherwise than" in errors[0], r.stderr
    assert not (tmp_path / "refined.toml").exists()


def test_reconstruct_a_session_refines_the_calibration_from_its_trials_at_once(tmp_path):
    session, trial = _session(tmp_path)
    r = run("reconstruct", "-q", str(session), "--refine-calibration", "--fix-intrinsics", "--no-refine")
    assert r.returncode == 0, r.stderr
    assert f"calibrating from the 2 trials in {session} at once (P1/T1, P1/T2): 40 frames" in r.stdout
    assert r.stdout.count("self-calibration: refined") == 1  # once, for both
    written = [t / "pose-3d" / "skeletrack.calibration.toml" for t in (trial, session / "P1" / "T2")]
    assert written[0].read_text() == written[1].read_text()
    for t in (trial, session / "P1" / "T2"):
        assert (t / "pose-3d" / "skeletrack.json").is_file()
    true = read_calibration(trial / "truth_calibration.toml")
    assert rig_errors(read_calibration(written[0]), true)["rotation_deg"].max() < 0.5
    r = run("reconstruct", "-q", str(session), "--refine-calibration", "--sync", "--no-refine")
    assert r.returncode == 0, r.stderr  # with --sync, each trial its own calibration and offsets
    assert r.stdout.count("self-calibration:") == 2 and "at once" not in r.stdout


@pytest.fixture(scope="module")
def out_of_step():
    """A lab scene whose cameras are out of step (true calibration), its rig holding the true offsets."""
    scene = make_scene("lab", seed=2, frames=80, time_offset_max_frames=5)
    assert np.any(scene.truth.time_offsets_frames)
    rig = Rig(dataclasses.replace(c, time_offset_frames=float(d))
              for c, d in zip(scene.truth.rig, scene.truth.time_offsets_frames))
    return scene, rig


def test_reconstruct_honours_the_calibrations_time_offsets(out_of_step):
    scene, rig = out_of_step
    truth = truth_reconstruction(scene)
    synced = reconstruct(with_rig(scene.detections, rig))
    unsynced = reconstruct(scene.detections)
    assert synced.time_offsets_frames == tuple(scene.truth.time_offsets_frames.tolist())
    assert unsynced.time_offsets_frames is None
    good, bad = evaluate_scene(synced, truth), evaluate_scene(unsynced, truth)
    assert good.association.f1 > 0.98 and good.mpjpe_m < 0.03
    assert bad.mpjpe_m > 2 * good.mpjpe_m


def test_time_offsets_survive_the_file_and_export_keeps_each_cameras_frames(out_of_step, tmp_path):
    scene, rig = out_of_step
    rec = reconstruct(with_rig(scene.detections, rig))
    path = write_reconstruction(rec, tmp_path / "out.json")
    back = read_reconstruction(path)
    assert back.time_offsets_frames == rec.time_offsets_frames
    export_openpose(back, scene.detections, tmp_path / "tracked")
    d = np.rint(rec.time_offsets_frames).astype(int)
    track_of = {(f - d[c], c, det): t for f, c, det, t in rec.assignments.tolist()}
    seq = read_detections(tmp_path / "tracked", scene.rig)
    assert seq.frames == scene.detections.frames  # each camera's own frame numbers
    checked = 0
    for c, name in enumerate(scene.rig.names):
        for path in sorted((tmp_path / "tracked" / f"{name}_json").glob("*.json"))[::7]:
            frame = int(path.stem.split(".")[-1])
            for det, person in enumerate(json.loads(path.read_text())["people"]):
                assert person["person_id"] == [track_of.get((frame, c, det), -1)]
                checked += person["person_id"][0] >= 0
    assert checked > 20
