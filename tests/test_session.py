"""Pose2Sim sessions found as Pose2Sim finds them (skeletrack.io.session) and reconstructed with no
flags: a synthetic session laid out like Pose2Sim's demo (session, participant and trial
Config.toml, the calibration in the session folder), and the demo itself when ../shared/data has it."""

from __future__ import annotations

import logging
import re
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from skeletrack.cli import main
from skeletrack.errors import InputError
from skeletrack.io import read_trc, write_calibration_toml, write_openpose
from skeletrack.io.export import TRC_FROM_WORLD
from skeletrack.io.session import FALLBACK_FPS, find_calibration, find_trials, project_frame_rate, read_trial
from skeletrack.project import find_project_inputs
from skeletrack.skeleton import convert
from skeletrack.structures import FrameDetections, FrameRate
from skeletrack.synthetic import make_scene

DEMO_SESSION = Path(__file__).resolve().parents[2] / "shared" / "data" / "pose2sim_demo" / "S00_Demo_Session"
DEMO_TRIAL = Path("S00_P01_MultiParticipants") / "S00_P01_T02_Participants1-2"
FRAMES = 24
TRIAL = "S00_P01_T01_Walk"

SESSION_CONFIG = """\
[project]
frame_rate = 60 # fps
frame_range = [] # For example [10,300], or [] for all frames
exclude_from_batch = []

[calibration]
calibration_type = 'convert'

[pose]
pose_model = 'BODY_25B'
"""
PARTICIPANT_CONFIG = """\
# If a parameter is not found here, Pose2Sim will look for its value in the Config.toml file of the level above.
# [project]
# frame_rate = 60

[filtering]
type = 'butterworth'
"""
TRIAL_CONFIG = """\
[project]
multi_person = true

[markerAugmentation]
participant_height = [1.21, 1.72]
"""


@pytest.fixture(scope="module")
def scene():
    return make_scene("demo", seed=0, frames=FRAMES, fps=60.0)


def write_trial(scene, trial: Path, layout: str = "body25b", config: str | None = TRIAL_CONFIG) -> Path:
    """A trial folder: its Config.toml and pose/<camera>_json/ in ``layout``."""
    frames = [FrameDetections(f.frame, tuple(p if layout == "body25" else convert(p, "body25", layout)
                                             for p in f.poses)) for f in scene.detections]
    write_openpose(frames, scene.rig, trial / "pose")
    if config is not None:
        (trial / "Config.toml").write_text(config)
    return trial


def write_session(scene, root: Path, trials=(TRIAL,), session_config: str = SESSION_CONFIG, *,
                  names=("S00_Session", "S00_P01_Participant", "Calib_scene.toml")) -> Path:
    """A Pose2Sim session as the demo lays it out: the calibration in the session folder, two levels up."""
    session_name, participant_name, calib_name = names
    session = root / session_name
    participant = session / participant_name
    participant.mkdir(parents=True)
    (session / "Config.toml").write_text(session_config)
    (participant / "Config.toml").write_text(PARTICIPANT_CONFIG)
    write_calibration_toml(scene.rig, session / "S00_Calibration" / calib_name)
    for name in trials:
        write_trial(scene, participant / name)
    return session


def trial_of(session: Path, name: str = TRIAL) -> Path:
    return session / "S00_P01_Participant" / name


def _truth_trc(scene) -> dict[str, np.ndarray]:
    """Per joint name, the true (T, P, 3) positions in the .trc frame (y up)."""
    points = scene.truth.points @ TRC_FROM_WORLD.T
    return {j: points[:, :, k] for k, j in enumerate(scene.skeleton.joints)}


# ----- criterion 1 of issue 16, on a synthetic session -------------------------------------------

def test_trial_of_a_session_with_no_flags(scene, tmp_path, capsys):
    """`skeletrack reconstruct <session>/<participant>/<trial>`: calibration two levels up, the rate
    and the pose model from the session's Config.toml, Pose2Sim's .trc names and marker names."""
    trial = trial_of(write_session(scene, tmp_path))
    assert main(["reconstruct", "-q", str(trial)]) == 0
    out = capsys.readouterr().out
    assert re.search(r"Pose2Sim persons: P1 = track \d+, P2 = track \d+, P3 = track \d+", out)
    trcs = sorted((trial / "pose-3d").glob("*.trc"))
    assert [t.name for t in trcs] == [f"{TRIAL}_P{n}_0-{FRAMES}.trc" for n in (1, 2, 3)]
    truth = _truth_trc(scene)
    for path in trcs[:2]:  # participants 1 and 2
        trc = read_trc(path)
        assert trc.rate == 60.0 and len(trc.frame_numbers) == FRAMES
        assert {"Neck", "Head", "LEye", "RHeel"} <= set(trc.markers) and "UpperNeck" not in trc.markers
        common = [m for m in trc.markers if m in truth]
        got = np.stack([trc.points[:, trc.markers.index(m)] for m in common], axis=1)  # (T, M, 3)
        want = np.stack([truth[m] for m in common], axis=2)  # (T, P, M, 3)
        error_mm = np.nanmean(np.linalg.norm(got[:, None] - want, axis=-1), axis=(0, 2)) * 1e3
        assert error_mm.min() < 50, error_mm


def test_read_trial_says_where_everything_comes_from(scene, tmp_path):
    session = write_session(scene, tmp_path)
    t = read_trial(trial_of(session))
    assert t.session == session.resolve()
    assert t.calibration == session.resolve() / "S00_Calibration" / "Calib_scene.toml"
    assert [p.parent.name for p in t.configs] == ["S00_Session", "S00_P01_Participant", TRIAL]
    assert t.pose == trial_of(session) / "pose" and t.skeleton == "body25b" and t.frame_range is None
    assert t.sources["skeleton"] == f"pose_model = 'BODY_25B' in {session.resolve() / 'Config.toml'}"
    # merged table by table, the deeper file winning, the untouched keys kept
    assert t.config["project"] == {"frame_rate": 60, "frame_range": [], "exclude_from_batch": [], "multi_person": True}
    assert t.config["filtering"] == {"type": "butterworth"} and "calibration" in t.config
    assert project_frame_rate(trial_of(session)) == FrameRate(60.0, f"frame_rate = 60 in {session.resolve() / 'Config.toml'}")
    assert find_project_inputs(trial_of(session)) == (t.calibration, t.pose)
    # a deeper file overrides the rate
    (trial_of(session) / "Config.toml").write_text(TRIAL_CONFIG.replace("multi_person",
                                                                        "frame_rate = 50\nmulti_person"))
    assert project_frame_rate(trial_of(session)).hz == 50.0


def test_session_folder_runs_each_trial(scene, tmp_path, capsys, caplog):
    session = write_session(scene, tmp_path, trials=(TRIAL, "S00_P01_T02_Again"))
    static = session / "S00_P01_Participant" / "S00_P01_T00_Static"
    static.mkdir()
    (static / "Config.toml").write_text(TRIAL_CONFIG)  # a trial without poses: skipped, with a warning
    with caplog.at_level(logging.WARNING):
        assert main(["reconstruct", "-q", "--no-refine", str(session)]) == 0
    assert "S00_P01_T00_Static: a trial's Config.toml but no pose/ folder; skipped" in caplog.text
    out = capsys.readouterr().out
    assert "trial 1/2: " in out and "trial 2/2: " in out
    for name in (TRIAL, "S00_P01_T02_Again"):
        assert len(list((trial_of(session, name) / "pose-3d").glob(f"{name}_P*_0-{FRAMES}.trc"))) == 3
    assert main(["reconstruct", "-q", str(session), "-o", str(tmp_path / "x.json")]) == 2
    assert "holds 2 trials, each written into its own pose-3d/: drop -o" in capsys.readouterr().err
    # exclude_from_batch, by name or by path from the session
    excluded = "exclude_from_batch = ['S00_P01_Participant/S00_P01_T02_Again']"
    (session / "Config.toml").write_text(SESSION_CONFIG.replace("exclude_from_batch = []", excluded))
    assert find_trials(session) == [trial_of(session)]
    assert find_trials(session / "S00_P01_Participant") == [trial_of(session)]  # the session's list applies
    (session / "Config.toml").write_text(SESSION_CONFIG.replace("exclude_from_batch = []",
                                                                f"exclude_from_batch = ['{TRIAL}']"))
    assert find_trials(session) == [trial_of(session, "S00_P01_T02_Again")]
    assert find_trials(trial_of(session)) == [trial_of(session)]  # a trial given itself is run


# ----- frame rate, frame range, pose model -------------------------------------------------------

def _video(path: Path, fps: float) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (32, 32))
    for _ in range(3):
        writer.write(np.zeros((32, 32, 3), np.uint8))
    writer.release()
    return path


def test_frame_rate_auto_takes_the_videos_rate(scene, tmp_path, caplog, capsys):
    """Pose2Sim 0.10's projects: frame_rate = 'auto' and videos/*.mp4 (criterion 2 of issue 16)."""
    trial = write_trial(scene, tmp_path / "Demo", config="[project]\nframe_rate = 'auto'\nframe_range = []\n")
    write_calibration_toml(scene.rig, trial / "calibration" / "Calib.toml")
    (trial / "videos").mkdir()
    (trial / "videos" / "a_broken.mp4").write_bytes(b"not a video")  # unreadable: the next one is used
    _video(trial / "videos" / "cam01.mp4", 25.0)
    rate = project_frame_rate(trial)
    assert rate.hz == 25.0 and rate.source == f"{trial / 'videos' / 'cam01.mp4'} (frame_rate = 'auto' in " \
                                              f"{(trial / 'Config.toml').resolve()})"
    assert main(["reconstruct", "-q", "--no-refine", str(trial)]) == 0
    assert {read_trc(p).rate for p in (trial / "pose-3d").glob("*.trc")} == {25.0}
    # Without a readable video: Pose2Sim 0.10's 30 fps, with a WARNING naming it.
    shutil.rmtree(trial / "videos")
    with caplog.at_level(logging.WARNING):
        rate = project_frame_rate(trial)
    assert rate.hz == FALLBACK_FPS == 30.0 and rate.source.startswith("assumed, as Pose2Sim 0.10 does")
    assert re.search(r"WARNING .*frame rate assumed 30 fps, as Pose2Sim 0\.10 assumes", "\n".join(
        f"{r.levelname} {r.getMessage()}" for r in caplog.records))
    (trial / "Config.toml").unlink()  # no key at all: Pose2Sim's default, 'auto'
    assert project_frame_rate(trial).source.startswith("assumed, as Pose2Sim 0.10 does (no [project] frame_rate")


@pytest.mark.parametrize("value, what", [("'fast'", r"must be a positive number or 'auto'; got 'fast'"),
                                         ("-60", r"got -60"), ("true", r"got True")])
def test_bad_frame_rate_names_the_file(scene, tmp_path, value, what):
    session = write_session(scene, tmp_path, session_config=SESSION_CONFIG.replace("60 # fps", value))
    with pytest.raises(InputError, match=what) as info:
        project_frame_rate(trial_of(session))
    assert Path(info.value.path) == (session / "Config.toml").resolve()


def test_frame_range_is_pose2sims(scene, tmp_path):
    """[start, end]: frames start..end-1 by number; [] every frame."""
    session = write_session(scene, tmp_path, session_config=SESSION_CONFIG.replace("frame_range = []",
                                                                                   "frame_range = [4, 10]"))
    assert read_trial(trial_of(session)).frame_range == (4, 10)
    assert main(["reconstruct", "-q", "--no-refine", str(trial_of(session))]) == 0
    assert [p.name.rsplit("_", 1)[1] for p in (trial_of(session) / "pose-3d").glob("*.trc")] == ["4-10.trc"] * 3
    for value in ("[10, 4]", "[1, 2, 3]", "'10-20'", "[0.5, 4]"):
        (session / "Config.toml").write_text(SESSION_CONFIG.replace("frame_range = []", f"frame_range = {value}"))
        with pytest.raises(InputError, match=r"\[project\] frame_range must be \[start, end\]"):
            read_trial(trial_of(session))
    (session / "Config.toml").write_text(SESSION_CONFIG.replace("frame_range = []", "frame_range = [500, 600]"))
    assert main(["reconstruct", "-q", str(trial_of(session))]) == 2


@pytest.mark.parametrize("model, skeleton", [("BODY_25B", "body25b"), ("body_25", "body25"), ("HALPE_26", "halpe26"),
                                             ("Body_with_feet", "halpe26"), ("COCO_133", "coco133"),
                                             ("Whole_body", "coco133"), ("COCO_17", "coco17"), ("Body", "coco17")])
def test_pose_models_map_to_skeletons(scene, tmp_path, model, skeleton):
    session = write_session(scene, tmp_path, session_config=SESSION_CONFIG.replace("'BODY_25B'", f"'{model}'"))
    assert read_trial(trial_of(session)).skeleton == skeleton


def test_unknown_pose_model_is_an_error_naming_it(scene, tmp_path, capsys):
    session = write_session(scene, tmp_path, session_config=SESSION_CONFIG.replace("'BODY_25B'", "'BLAZEPOSE'"))
    with pytest.raises(InputError, match=r"\[pose\] pose_model = 'BLAZEPOSE': skeletrack has no such skeleton"):
        read_trial(trial_of(session))
    assert main(["reconstruct", "-q", "--no-refine", "--skeleton", "body25b", str(trial_of(session))]) == 0


def test_pose_model_contradicting_the_poses_is_an_error_naming_both(scene, tmp_path, capsys):
    session = write_session(scene, tmp_path, session_config=SESSION_CONFIG.replace("'BODY_25B'", "'BODY_25'"))
    assert main(["reconstruct", "-q", str(trial_of(session))]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and not (trial_of(session) / "pose-3d").exists()
    assert re.search(r"pose_model = 'BODY_25' in .*S00_Session/Config.toml contradicts the detections, which are "
                     r"body25b: \d+ of \d+ decisive poses", err), err


# ----- calibration folders -----------------------------------------------------------------------

def test_calibration_folder_rules(scene, tmp_path):
    session = write_session(scene, tmp_path)
    trial = trial_of(session)
    calib = session / "S00_Calibration"
    # the nearest "calib" folder wins: one in the trial hides the session's
    write_calibration_toml(scene.rig, trial / "calibration" / "Calib_board.toml")
    assert find_calibration(trial) == (trial / "calibration" / "Calib_board.toml").resolve()
    shutil.rmtree(trial / "calibration")
    # only what Pose2Sim's calibration step converts: an error naming that step
    (calib / "Calib_scene.toml").unlink()
    (calib / "Calib.qca.txt").write_text("<calibration/>")
    with pytest.raises(InputError, match=r"Calib.qca.txt is a qualisys calibration that Pose2Sim converts .*"
                                         r"calibration_type = 'convert', convert_from = 'qualisys'"):
        read_trial(trial)
    # EasyMocap's intri.yml + extri.yml are read as they are
    (calib / "intri.yml").write_text("%YAML:1.0\n")
    (calib / "extri.yml").write_text("%YAML:1.0\n")
    assert find_calibration(trial) == calib.resolve()
    for f in ("intri.yml", "extri.yml", "Calib.qca.txt"):
        (calib / f).unlink()
    with pytest.raises(InputError, match=r"no calibration file \(.toml, or intri.yml \+ extri.yml\)"):
        find_calibration(trial)
    (session / "Other_calib").mkdir()
    with pytest.raises(InputError, match=r"several calibration folders \(Other_calib, S00_Calibration\)"):
        find_calibration(trial)
    shutil.rmtree(session / "Other_calib")
    shutil.rmtree(calib)
    with pytest.raises(InputError, match=r"no calibration folder \(a folder whose name contains 'calib'\) in the "
                                         r"trial or the folders above it up to S00_Session"):
        find_calibration(trial)


def test_cli_errors_are_one_line(scene, tmp_path, capsys):
    session = write_session(scene, tmp_path)
    (session / "S00_Calibration" / "Calib_scene.toml").unlink()
    (session / "S00_Calibration" / "Calib.qca.txt").write_text("<calibration/>")
    assert main(["reconstruct", "-q", str(trial_of(session))]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "convert_from = 'qualisys'" in err
    (session / "Config.toml").write_text("[project\nframe_rate = 60\n")
    assert main(["reconstruct", "-q", str(trial_of(session))]) == 2
    assert "Config.toml: not valid TOML" in capsys.readouterr().err
    assert main(["reconstruct", "-q", str(tmp_path / "nothing")]) == 2
    assert main(["reconstruct", "-q", str(tmp_path)]) == 2  # no calibration anywhere: InputError, no traceback


# ----- Pose2Sim's own demo session ---------------------------------------------------------------

@pytest.mark.skipif(not DEMO_SESSION.is_dir(), reason="Pose2Sim's demo session is not in ../shared/data")
def test_pose2sim_demo_session_as_it_is(tmp_path, capsys):
    """Criterion 1 of issue 16: the demo session copied as it is, no flags: its trial's .trc at 60 Hz with
    BODY_25B's Pose2Sim marker names, participants 1 and 2 within 50 mm of Pose2Sim's own .trc."""
    session = tmp_path / DEMO_SESSION.name
    shutil.copytree(DEMO_SESSION, session, ignore=shutil.ignore_patterns("pose-associated", "pose-3d"))
    trial = session / DEMO_TRIAL
    assert main(["reconstruct", "-q", str(trial)]) == 0
    for n in (1, 2):
        ours = read_trc(trial / "pose-3d" / f"{trial.name}_P{n}_0-100.trc")
        theirs = read_trc(DEMO_SESSION / DEMO_TRIAL / "pose-3d" / f"{trial.name}_P{n}_0-100.trc")
        assert ours.rate == 60.0 and set(theirs.markers) <= set(ours.markers)
        idx = [ours.markers.index(m) for m in theirs.markers]
        error_mm = np.nanmean(np.linalg.norm(ours.points[:, idx] - theirs.points, axis=-1)) * 1e3
        assert error_mm < 50, (n, error_mm)


# ----- docs/pose2sim.md's commands, on a synthetic session with the demo's names -----------------

def _page_commands() -> list[str]:
    """The `skeletrack ...` lines of docs/pose2sim.md's shell blocks that are not `$ ` sessions
    (those run in tests/test_docs.py, on the synthetic demo project)."""
    text = (Path(__file__).resolve().parents[1] / "docs" / "pose2sim.md").read_text()
    blocks = re.findall(r"^```(\w*)\n(.*?)^```", text, flags=re.MULTILINE | re.DOTALL)
    return [ln for info, body in blocks if not info for ln in body.splitlines() if ln.startswith("skeletrack ")]


def test_pose2sim_page_commands_run_as_printed(scene, tmp_path, monkeypatch, capsys):
    import shlex

    commands = _page_commands()
    assert len(commands) == 6 and all("S00_Demo_Session" in c for c in commands)
    session = write_session(scene, tmp_path, trials=(DEMO_TRIAL.name,),
                            names=(DEMO_SESSION.name, DEMO_TRIAL.parent.name, "Calib_qualisys.toml"))
    trial = session / DEMO_TRIAL
    static = trial.parent / "S00_P01_T00_StaticTrialParticipant1"  # no poses: skipped
    static.mkdir()
    (static / "Config.toml").write_text(TRIAL_CONFIG)
    monkeypatch.chdir(tmp_path)
    for command in commands:
        assert main(shlex.split(command)[1:]) == 0, command
        assert (trial / "pose-3d" / f"{trial.name}_P1_0-{FRAMES}.trc").is_file()
    assert f"{trial.name}_P2_0-{FRAMES}.trc" in capsys.readouterr().out
    assert (tmp_path / "Calib_refined.toml").is_file() and (trial / "pose-3d" / "skeletrack.calibration.toml").is_file()
