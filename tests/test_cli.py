import json
import subprocess
import sys
from pathlib import Path

import numpy as np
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


def test_synth_sprint_flags(tmp_path):
    import tomllib

    from skeletrack.io.reconstruction import read_reconstruction

    out = tmp_path / "p"
    assert main(["synth", "--preset", "pitch", "--people", "3", "--frames", "30", "--fps", "25", "--run-speed", "8,9.5",
                 "--max-accel", "9", "--out", str(out)]) == 0
    assert tomllib.loads((out / "Config.toml").read_text())["project"]["frame_rate"] == 25.0
    truth = read_reconstruction(out / "truth.json")
    assert truth.fps == 25.0
    first = {int(t.id): t.points[0, 8] for t in truth.tracks}  # standing start: slower than a sprint
    assert all(np.linalg.norm(t.points[1, 8, :2] - first[int(t.id)][:2]) * 25 < 1.0 for t in truth.tracks)


def test_reconstruct_project_folder(tmp_path):
    assert main(["synth", "--preset", "clean", "--out", str(tmp_path / "proj")]) == 0
    assert main(["reconstruct", "-q", str(tmp_path / "proj")]) == 0
    assert (tmp_path / "proj" / "pose-3d" / "skeletrack.json").is_file()


def test_demo_warns_about_nothing(tmp_path):
    r = run("demo", "-q", "--out", str(tmp_path / "demo"))
    assert r.returncode == 0, r.stderr
    assert "WARNING" not in r.stderr  # the scene carries its frame rate


def test_demo_leaves_a_folder_a_picture_and_commands_that_work(tmp_path, monkeypatch, capsys):
    """`skeletrack demo` writes ./skeletrack-demo/ and leaves it, with a picture of one frame; the
    commands it prints run as printed; it writes a previous demo's folder again, never someone else's."""
    import os
    import shlex

    import cv2

    monkeypatch.chdir(tmp_path)
    assert main(["demo", "-q"]) == 0
    out = capsys.readouterr().out
    assert "MPJPE" in out and "F1" in out and "written as a Pose2Sim project in skeletrack-demo/" in out
    folder = tmp_path / "skeletrack-demo"
    assert {"calibration", "pose", "Config.toml", "truth.json", "reconstruction.json", "frame30.png",
            "skeletrack-demo.txt"} <= set(os.listdir(folder))
    picture = cv2.imread(str(folder / "frame30.png"))
    assert picture.shape == (540, 960, 3) and _differs_from_background(picture)
    assert "look at it: skeletrack-demo/frame30.png (frame 30" in out
    commands = [ln.strip() for ln in out.splitlines() if ln.startswith("  skeletrack ")]
    assert [c.split()[1] for c in commands] == ["render", "plot"]
    documented = (Path(__file__).resolve().parents[1] / "docs" / "outputs.md").read_text()
    assert all(c.split("  #")[0] in documented for c in commands)  # docs/outputs.md shows them
    for command in commands:
        assert main(shlex.split(command, comments=True)[1:]) == 0, command
    assert cv2.VideoCapture(str(folder / "demo.mp4")).get(cv2.CAP_PROP_FRAME_COUNT) == 60
    assert cv2.imread(str(folder / "skeletons.png")) is not None
    assert main(["demo", "-q", "--seed", "1"]) == 0  # a previous demo's folder: written again
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("mine")
    assert main(["demo", "-q", "--out", str(mine)]) == 2
    assert "not empty and not a previous demo's folder" in capsys.readouterr().err
    assert os.listdir(mine) == ["notes.txt"]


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


@pytest.fixture(scope="module")
def demo_project(tmp_path_factory):
    """A synthetic Pose2Sim project reconstructed with one command, with every export."""
    root = tmp_path_factory.mktemp("p2s")
    proj = root / "proj"
    assert main(["synth", "--preset", "demo", "--seed", "1", "--frames", "20", "--out", str(proj)]) == 0
    args = ["reconstruct", "-q", str(proj), "--csv", str(root / "o.csv"), "--npz", str(root / "o.npz"),
            "--trc", str(root / "trc")]
    try:
        import ezc3d  # noqa: F401
        args += ["--c3d", str(root / "o.c3d")]
    except ImportError:
        pass
    assert main(args) == 0
    return root, proj


def test_pose2sim_project_gets_trc_files_in_pose_3d(demo_project):
    from skeletrack.io.export import pose2sim_persons, read_trc
    from skeletrack.io.reconstruction import read_reconstruction

    root, proj = demo_project
    rec = read_reconstruction(proj / "pose-3d" / "skeletrack.json")
    trcs = sorted((proj / "pose-3d").glob("*.trc"))
    assert len(trcs) == len(rec.tracks) == 3
    track_of = {n: tid for tid, n in pose2sim_persons(rec).items()}
    assert sorted(track_of) == [1, 2, 3]
    for path in trcs:
        trc = read_trc(path)
        assert trc.rate == 30.0 and trc.units == "m"          # the rate of the project's Config.toml
        track = rec.track(track_of[int(path.stem.split("_P")[1].split("_")[0])])
        # Pose2Sim's name: <trial>_P<n>_<first>-<one past the last>.trc
        assert path.name == f"proj_P{path.stem.split('_P')[1].split('_')[0]}_{track.frames[0]}-{track.frames[-1] + 1}.trc"
        assert len(trc.frame_numbers) == len(track.frames)
        # Pose2Sim's axes: (X, Y, Z) = (y, z, x) of the world, height in Y.
        np.testing.assert_allclose(trc.points[:, :, 0], track.points[:, :, 1], atol=1e-5)
        np.testing.assert_allclose(trc.points[:, :, 1], track.points[:, :, 2], atol=1e-5)
    assert len(list((root / "trc").glob("*.trc"))) == 3


def test_csv_npz_and_c3d_hold_the_reconstruction(demo_project):
    from skeletrack.io.export import read_csv, read_npz
    from skeletrack.io.reconstruction import read_reconstruction

    root, proj = demo_project
    rec = read_reconstruction(proj / "pose-3d" / "skeletrack.json")
    for table in (read_csv(root / "o.csv"), read_npz(root / "o.npz")):
        for k, tid in enumerate(table.track_ids.tolist()):
            track = rec.track(tid)
            rows = np.searchsorted(table.frames, track.frames)
            np.testing.assert_allclose(table.points[rows, k], track.points, atol=1e-6, equal_nan=True)
    if (root / "o.c3d").exists():
        from skeletrack.io.export import read_c3d

        c3d = read_c3d(root / "o.c3d")
        assert c3d.fps == 30.0 and len(c3d.labels) == 3 * rec.skeleton.num_joints


def test_reconstruct_without_a_frame_rate(tmp_path, capsys, caplog):
    """A project without a rate takes Pose2Sim 0.10's 30 fps and says so; --trc without one refuses at once."""
    import logging

    from skeletrack.io.export import read_trc

    proj = tmp_path / "proj"
    assert main(["synth", "--preset", "clean", "--frames", "5", "--out", str(proj)]) == 0
    (proj / "Config.toml").unlink()
    assert main(["reconstruct", "-q", "--calibration", str(proj / "calibration" / "Calib_scene.toml"),
                 "--detections", str(proj / "pose"), "-o", str(tmp_path / "o.json"), "--trc", str(tmp_path / "trc")]) == 2
    assert "--trc need the frame rate: give --fps HZ" in capsys.readouterr().err
    assert not (tmp_path / "o.json").exists() and not (tmp_path / "trc").exists()
    with caplog.at_level(logging.WARNING):
        assert main(["reconstruct", "-q", "--no-refine", str(proj)]) == 0
    assert any(r.levelname == "WARNING" and "frame rate assumed 30 fps" in r.getMessage() for r in caplog.records)
    trcs = list((proj / "pose-3d").glob("*.trc"))
    assert trcs and all(read_trc(t).rate == 30.0 for t in trcs)
    assert main(["reconstruct", "-q", "--no-refine", str(proj), "--fps", "25"]) == 0
    assert all(read_trc(t).rate == 25.0 for t in (proj / "pose-3d").glob("*.trc"))


def test_set_overrides_a_parameter_and_suggests_on_typos(tmp_path, capsys):
    assert main(["config", "--set", "association.tau_m=0.12", "--set", "refinement.noise.kernel=cauchy"]) == 0
    text = capsys.readouterr().out
    assert "tau_m = 0.12" in text and 'kernel = "cauchy"' in text
    r = run("config", "--set", "association.tau=0.12")
    assert r.returncode == 2 and "tau_m" in r.stderr and "Traceback" not in r.stderr


def _differs_from_background(img, bg=(40, 40, 40)):
    return (np.abs(img.astype(int) - np.array(bg)).sum(axis=-1) > 30).mean()


def test_render_writes_pictures_and_video_of_the_demo(demo_project):
    import cv2

    root, proj = demo_project
    out = proj / "pose-3d" / "skeletrack.json"
    assert main(["render", "-q", str(out), str(proj), "-o", str(root / "grid.png"), "--frame", "10"]) == 0
    grid = cv2.imread(str(root / "grid.png"))
    assert grid.shape == (720, 1280, 3)                  # 2 x 2 tiles of 640 x 360 for 4 cameras
    for tile in (grid[:360, :640], grid[:360, 640:], grid[360:, :640], grid[360:, 640:]):
        assert 0.002 < _differs_from_background(tile[30:]) < 0.2   # skeletons drawn, not everything
    assert main(["render", "-q", str(out), str(proj), "-o", str(root / "v.mp4"), "--frames", "0:6"]) == 0
    cap = cv2.VideoCapture(str(root / "v.mp4"))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 6
    cap.release()
    assert main(["render", "-q", str(out), str(proj), "-o", str(root / "cam"), "--camera", "cam_02",
                 "--frames", "0:3"]) == 0
    assert len(list((root / "cam").glob("frame_*.png"))) == 3
    r = run("render", str(out), str(proj), "-o", str(root / "x.png"), "--camera", "nope")
    assert r.returncode == 2 and "nope" in r.stderr and "Traceback" not in r.stderr


def test_plot_makes_every_kind_of_picture(demo_project):
    pytest.importorskip("matplotlib")
    import cv2

    root, proj = demo_project
    out = proj / "pose-3d" / "skeletrack.json"
    for kind, extra in (("skeletons", ["--frames", "0,10,19"]), ("trajectories", [str(proj)]),
                        ("timeline", []), ("parts", ["--truth", str(proj / "truth.json")])):
        path = root / f"{kind}.png"
        assert main(["plot", kind, str(out), *extra, "-o", str(path)]) == 0
        img = cv2.imread(str(path))
        assert img.shape[0] > 200 and img.shape[1] > 200
        white = (img > 245).all(axis=-1).mean()
        assert 0.3 < white < 0.995, kind                   # a drawn plot on a white page
    r = run("plot", "parts", str(out), "-o", str(root / "p.png"))
    assert r.returncode == 2 and "--truth" in r.stderr


def test_overrides_are_checked_against_the_configuration_they_change():
    from skeletrack.config import Config, apply_overrides, update_config
    from skeletrack.errors import InputError

    # Checked against the loaded configuration, not the defaults: valid there, so accepted...
    loaded = update_config(Config(), tracking={"max_gap_frames": 20})
    assert apply_overrides(loaded, ["tracking.joint_gap_frames=9"]).tracking.joint_gap_frames == 9
    # ...and invalid there, so one InputError (it used to pass the check and fail later).
    loaded = update_config(Config(), tracking={"joint_gap_frames": 3})
    with pytest.raises(InputError, match="max_gap_frames must be at least"):
        apply_overrides(loaded, ["tracking.max_gap_frames=4"])
    # Values are converted as a file's would be.
    c = apply_overrides(Config(), ["association.tau_m=1", "triangulation.bone_ratio=[0.4, 1.7]"])
    assert isinstance(c.association.tau_m, float) and c.triangulation.bone_ratio == (0.4, 1.7)


def test_the_command_ends_without_teardown_yet_loses_nothing(tmp_path, capsys):
    """``python -m skeletrack`` ends with os._exit after main(): its piped (block-buffered) output
    is whole, its exit status kept, and a profiler still writes its report."""
    assert main(["config"]) == 0
    expected = capsys.readouterr().out
    done = run("config")
    assert done.returncode == 0 and done.stdout == expected
    bad = run("reconstruct", str(tmp_path / "absent"))
    assert bad.returncode == 2 and "not found" in bad.stderr
    stats = tmp_path / "profile.out"
    done = subprocess.run([sys.executable, "-m", "cProfile", "-o", str(stats), "-m", "skeletrack", "config"],
                          capture_output=True, text=True)
    assert done.returncode == 0 and stats.stat().st_size > 0


def test_a_plain_reconstruction_loads_only_what_it_needs(tmp_path):
    """``reconstruct --no-refine`` of a distortion-free rig: no GTSAM, OpenCV, Dask, matplotlib or
    scipy.optimize (each costs tenths of a second at start-up)."""
    from skeletrack.project import write_scene
    from skeletrack.synthetic import make_scene

    write_scene(make_scene("demo", seed=2, frames=8, people=2, cameras=3, distorted_fraction=0.0), tmp_path / "p")
    script = ("import sys; from skeletrack.cli import main; "
              f"code = main(['reconstruct', '-q', '--no-refine', {str(tmp_path / 'p')!r}]); "
              "print(sorted(m for m in ('gtsam', 'cv2', 'dask', 'matplotlib', 'scipy.optimize') if m in sys.modules)); "
              "sys.exit(code)")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip().splitlines()[-1] == "[]"


def test_rotation_vectors_read_as_opencv_reads_them():
    import cv2

    from skeletrack.camera import rotation_from_vector

    rng = np.random.default_rng(5)
    for r in [np.zeros(3), np.array([1e-20, 0, 0]), np.array([np.pi, 0, 0])] + list(rng.normal(size=(500, 3)) * 1.5):
        assert rotation_from_vector(r).tobytes() == cv2.Rodrigues(np.asarray(r, float).reshape(3, 1))[0].tobytes()
