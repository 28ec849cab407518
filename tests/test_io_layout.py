"""BODY_25 or BODY_25B: the 25-point layout told from the poses (skeletrack.io.layout), on synthetic
scenes of both layouts and on Pose2Sim's demo session (skipped when absent)."""

from __future__ import annotations

import json
import logging
import re
from pathlib import Path

import numpy as np
import pytest

from skeletrack.cli import main
from skeletrack.errors import InputError
from skeletrack.io import read_coco, read_detections, read_openpose, write_calibration_toml, write_openpose
from skeletrack.io.layout import LayoutError, layout_candidates, layout_evidence, layout_votes
from skeletrack.skeleton import convert
from skeletrack.structures import FrameDetections
from skeletrack.synthetic import make_scene

DEMO_TRIAL = (Path(__file__).resolve().parents[2] / "shared" / "data" / "pose2sim_demo" / "S00_Demo_Session"
              / "S00_P01_MultiParticipants" / "S00_P01_T02_Participants1-2")
BOTH = layout_candidates(25)


@pytest.fixture(scope="module")
def scene():
    return make_scene("demo", seed=2, frames=16)


def _frames(scene, layout: str) -> list[FrameDetections]:
    """The scene's detections in ``layout`` (BODY_25B: joint by joint from BODY_25; UpperNeck and
    HeadTop, which BODY_25 lacks, are undetected)."""
    return [FrameDetections(f.frame, tuple(p if layout == "body25" else convert(p, "body25", "body25b")
                                           for p in f.poses)) for f in scene.detections]


def _openpose(scene, layout: str, root: Path, cameras=None) -> Path:
    frames = _frames(scene, layout)
    keep = list(range(len(scene.rig))) if cameras is None else cameras
    rig = scene.rig if cameras is None else scene.rig[keep[0]:keep[-1] + 1]
    write_openpose([FrameDetections(f.frame, tuple(f.poses[c] for c in keep)) for f in frames], rig, root)
    return root


def test_candidates_and_votes_shapes():
    assert [s.name for s in BOTH] == ["body25", "body25b"]
    assert layout_candidates(17) == ()
    assert layout_votes(np.zeros((0, 25, 3)), BOTH).shape == (0,)
    assert layout_votes(np.zeros((3, 25, 3)), BOTH).tolist() == [-1, -1, -1]  # nothing detected
    with pytest.raises(ValueError, match=r"poses must be \(D, K, 3\); got shape \(25, 3\)"):
        layout_votes(np.zeros((25, 3)), BOTH)


@pytest.mark.parametrize("layout", ["body25", "body25b"])
def test_every_pose_of_a_synthetic_scene_votes_for_its_layout(scene, layout):
    evidence = layout_evidence([f.poses for f in _frames(scene, layout)], BOTH)
    assert evidence.winner() == layout
    assert set(evidence.votes) == {layout}  # not one pose votes for the other layout
    assert evidence.decisive > 0.9 * evidence.poses


@pytest.mark.parametrize("layout", ["body25", "body25b"])
def test_openpose_folder_is_read_in_its_layout(scene, layout, tmp_path, caplog):
    root = _openpose(scene, layout, tmp_path / "pose")
    with caplog.at_level(logging.INFO):
        assert read_openpose(root, scene.rig).skeleton.name == layout
    assert f"read as {layout}" in caplog.text and "keypoint 1" in caplog.text
    assert read_openpose(root, scene.rig, skeleton=layout).skeleton.name == layout


@pytest.mark.parametrize("layout, asked", [("body25", "body25b"), ("body25b", "BODY_25")])
def test_a_contradicting_skeleton_is_an_error_naming_both(scene, layout, asked, tmp_path):
    root = _openpose(scene, layout, tmp_path / "pose")
    with pytest.raises(LayoutError) as info:
        read_detections(root, scene.rig, skeleton=asked)
    e = info.value
    assert e.found == layout and e.asked != layout and Path(e.path) == root
    assert re.search(rf"the detections are {layout}, not {e.asked} as asked: \d+ of \d+ decisive poses", e.message)


def test_cli_message_names_the_flag_and_both_layouts(scene, tmp_path, capsys):
    root = _openpose(scene, "body25b", tmp_path / "pose")
    calib = write_calibration_toml(scene.rig, tmp_path / "calib.toml")
    assert main(["reconstruct", "-q", "--skeleton", "body25", "--calibration", str(calib), "--detections", str(root),
                 "-o", str(tmp_path / "out.json")]) == 2
    assert not (tmp_path / "out.json").exists()
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0
    assert re.match(rf"skeletrack: error: {re.escape(str(root))}: --skeleton body25 contradicts the detections, "
                    r"which are body25b: \d+ of \d+ decisive poses .* keypoint 1 beside the nose", err), err


def test_cameras_that_disagree_are_an_error_unless_a_skeleton_is_given(scene, tmp_path, caplog):
    """Two cameras in BODY_25, two in BODY_25B: never read silently either way."""
    root = tmp_path / "pose"
    _openpose(scene, "body25", root, cameras=[0, 1])
    _openpose(scene, "body25b", root, cameras=[2, 3])
    with pytest.raises(InputError, match=r"25 keypoints per person fit body25 or body25b, and the poses do not "
                                         r"agree on one \(\d+ of \d+ poses \(\d+ frames\) are decisive: \d+ body25, "
                                         r"\d+ body25b\); pass the skeleton"):
        read_openpose(root, scene.rig)
    with caplog.at_level(logging.WARNING):
        assert read_openpose(root, scene.rig, skeleton="body25").skeleton.name == "body25"
    assert "read as body25, as asked; the poses do not confirm it" in caplog.text


def test_coco_json_with_25_points_is_read_in_its_layout(scene, tmp_path):
    """COCO-style JSON of BODY_25B poses (as some tools export OpenPose's): recognised, not refused."""
    folder = tmp_path / "pred"
    folder.mkdir()
    for c, cam in enumerate(scene.rig.names):
        results = []
        for f in _frames(scene, "body25b"):
            for pose in np.nan_to_num(f.poses[c], nan=0.0):
                results.append({"image_id": f.frame, "category_id": 1, "score": 0.9,
                                "keypoints": pose.ravel().tolist()})
        (folder / f"{cam}.json").write_text(json.dumps(results))
    assert read_coco(folder, scene.rig).skeleton.name == "body25b"
    with pytest.raises(LayoutError, match="the detections are body25b, not body25"):
        read_coco(folder, scene.rig, skeleton="body25")


@pytest.mark.skipif(not DEMO_TRIAL.is_dir(), reason="Pose2Sim's demo session is not in ../shared/data")
def test_pose2sim_demo_is_recognised_as_body25b():
    from skeletrack.io import read_calibration

    rig = read_calibration(DEMO_TRIAL.parents[1] / "S00_Calibration" / "Calib_qualisys.toml")
    seq = read_openpose(DEMO_TRIAL / "pose", rig)
    assert seq.skeleton.name == "body25b"
    with pytest.raises(LayoutError) as info:
        read_openpose(DEMO_TRIAL / "pose", rig, skeleton="body25")
    evidence = info.value.evidence
    assert evidence.votes.get("body25", 0) == 0 and evidence.votes["body25b"] >= 0.9 * evidence.poses
