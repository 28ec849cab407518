import json
import subprocess
import sys

import pytest

from skeletrack.cli import main
from skeletrack.config import Config, config_from_dict, config_to_toml, load_config


def run(*args):
    return subprocess.run([sys.executable, "-m", "skeletrack", *args], capture_output=True, text=True)


def test_synth_then_reconstruct_then_evaluate(tmp_path, capsys):
    assert main(["synth", "--preset", "demo", "--seed", "3", "--frames", "12", "--out", str(tmp_path / "p")]) == 0
    out = tmp_path / "out.json"
    assert main(["reconstruct", "-q", "--calibration", str(tmp_path / "p" / "calibration" / "Calib_scene.toml"),
                 "--detections", str(tmp_path / "p" / "pose"), "-o", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert len(doc["frames"]) == 12
    assert main(["evaluate", str(out), "--truth", str(tmp_path / "p" / "truth.json")]) == 0
    text = capsys.readouterr().out
    assert "MPJPE" in text and "F1" in text


def test_reconstruct_project_folder(tmp_path):
    assert main(["synth", "--preset", "clean", "--out", str(tmp_path / "proj")]) == 0
    assert main(["reconstruct", "-q", str(tmp_path / "proj")]) == 0
    assert (tmp_path / "proj" / "pose-3d" / "skeletrack.json").is_file()


def test_demo_prints_accuracy():
    r = run("demo", "-q")
    assert r.returncode == 0, r.stderr
    assert "MPJPE" in r.stdout and "F1" in r.stdout


def test_errors_are_one_line_with_exit_2(tmp_path):
    bad = tmp_path / "calib.toml"
    bad.write_text("[cam_01]\nmatrix = [[1, 0], [0, 1]]\n")
    (tmp_path / "pose").mkdir()
    r = run("reconstruct", "--calibration", str(bad), "--detections", str(tmp_path / "pose"), "-o", str(tmp_path / "o.json"))
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "calib.toml" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "o.json").exists()
    r = run("reconstruct", str(tmp_path / "nope"))
    assert r.returncode == 2 and "not found" in r.stderr


def test_config_prints_a_loadable_file(tmp_path, capsys):
    assert main(["config"]) == 0
    text = capsys.readouterr().out
    path = tmp_path / "c.toml"
    path.write_text(text)
    assert load_config(path) == Config()
    assert config_to_toml() == text


def test_misspelt_config_key_suggests_the_right_one(tmp_path):
    with pytest.raises(ValueError, match="did you mean 'tau_m'"):
        config_from_dict({"association": {"tau": 0.2}})
    with pytest.raises(ValueError, match="did you mean 'triangulation'"):
        config_from_dict({"triangulaton": {}})
    with pytest.raises(ValueError, match="must be a number"):
        config_from_dict({"association": {"tau_m": "big"}})
    path = tmp_path / "c.toml"
    path.write_text("[association]\ntau_mm = 0.2\n")
    r = run("reconstruct", "--config", str(path), "--calibration", "x", "--detections", "y", "-o", "z")
    assert r.returncode == 2 and "did you mean" in r.stderr


def test_help_shows_input_layout():
    r = run("reconstruct", "--help")
    assert r.returncode == 0 and "input layout" in r.stdout and "Pose2Sim" in r.stdout


def test_export_openpose_writes_track_ids(tmp_path):
    from skeletrack.io import read_calibration, read_detections

    assert main(["synth", "--preset", "demo", "--seed", "1", "--frames", "40", "--out", str(tmp_path / "p")]) == 0
    out = tmp_path / "out.json"
    assert main(["reconstruct", "-q", str(tmp_path / "p"), "-o", str(out)]) == 0
    assert main(["export", str(out), str(tmp_path / "p"), "--openpose", str(tmp_path / "tracked")]) == 0
    doc = json.loads(out.read_text())
    by_pose = {(a["frame"], a["camera"], a["detection"]): a["track"] for a in doc["assignments"]}
    rig = read_calibration(tmp_path / "p" / "calibration" / "Calib_scene.toml")
    files = sorted((tmp_path / "tracked").glob("*_json/*.json"))
    assert len(files) == 40 * len(rig)
    seen_ids = set()
    for path in files[:60]:
        cam = path.parent.name[: -len("_json")]
        frame = int(path.stem.split(".")[-1])
        people = json.loads(path.read_text())["people"]
        for d, person in enumerate(people):
            want = by_pose[(frame, cam, d)]
            assert person["person_id"] == [-1 if want is None else want]
            seen_ids.add(person["person_id"][0])
    assert seen_ids & {t["id"] for t in doc["tracks"]}
    # Read back as detections: the same number of poses per camera and frame.
    seq = read_detections(tmp_path / "tracked", rig)
    assert seq.frames == doc["frames"]
