"""2D-detection readers and writers: folder matching, OpenPose JSON (round trip, layouts, lazy
reading, malformed input), VoxelPose pickles (restricted unpickling, real sample) and dispatch.
"""

from __future__ import annotations

import collections
import json
import logging
import os
import pickle
import re
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

import skeletrack.io as skio
from skeletrack.camera import Camera, Rig
from skeletrack.errors import InputError
from skeletrack.io import (
    DETECTION_FORMATS,
    match_folders,
    read_calibration,
    read_detections,
    read_openpose,
    read_voxelpose_pkl,
    write_openpose,
)
from skeletrack.skeleton import get_skeleton
from skeletrack.structures import DetectionSequence, FrameDetections, check_keypoints

DATA = Path(os.environ.get("SKELETRACK_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))
K = np.array([[1000.0, 0, 960], [0, 1000, 540], [0, 0, 1]])


def make_rig(names=("cam01", "cam02", "cam03")) -> Rig:
    return Rig(Camera(n, K, np.eye(3), [0.1 * i, 0, 4], size=(1920, 1080)) for i, n in enumerate(names))


def raises(path: Path, what: str):
    """``pytest.raises(InputError)`` whose message names ``path`` and matches ``what``."""
    return pytest.raises(InputError, match=re.escape(path.name) + ".*" + what)


def random_frames(rig: Rig, J: int, frames=range(5), seed: int = 0) -> list[FrameDetections]:
    """Poses with random missing joints, an all-missing pose and a camera without people."""
    rng = np.random.default_rng(seed)
    out = []
    for t in frames:
        poses = []
        for c in range(len(rig)):
            D = 0 if (c == 1 and t == 2) else int(rng.integers(1, 4))
            kp = np.concatenate([rng.uniform(1, 1900, (D, J, 2)), rng.uniform(0.05, 1.0, (D, J, 1))], axis=-1)
            kp[rng.random((D, J)) < 0.2] = 0.0
            if D > 1 and t == 3:
                kp[1] = 0.0  # an all-missing pose keeps its index
            poses.append(check_keypoints(kp, J))
        out.append(FrameDetections(t, tuple(poses)))
    return out


def assert_same_frames(a, b) -> None:
    a, b = list(a), list(b)
    assert [f.frame for f in a] == [f.frame for f in b]
    for fa, fb in zip(a, b):
        assert len(fa.poses) == len(fb.poses)
        for pa, pb in zip(fa.poses, fb.poses):
            assert pa.shape == pb.shape
            np.testing.assert_array_equal(pa, pb)  # NaN == NaN here


def op_file(path: Path, people: list) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"version": 1.3, "people": people}))
    return path


def person(n: int, value: float = 10.0, conf: float = 0.5) -> dict:
    return {"person_id": [-1], "pose_keypoints_2d": [value, value, conf] * n}


# ----- folder matching ------------------------------------------------------------------------------

@pytest.mark.parametrize("camera, folder", [
    ("cam_01", "cam01_json"), ("cam1", "cam_01"), ("00_03", "pizza_00_03_json"), ("CAM-001", "cam1"),
    ("1", "cam1"), ("0", "Camera0"), ("cam01", "cam01_json"),
])
def test_match_examples(camera, folder):
    assert match_folders([camera, "other_99"], [folder]) == {folder: camera}


def test_match_pose2sim_calibration_names():
    cams = ["int_cam01_img", "int_cam02_img"]
    assert match_folders(cams, ["cam02_json", "cam01_json"]) == {"cam02_json": "int_cam02_img",
                                                                 "cam01_json": "int_cam01_img"}
    with pytest.raises(InputError, match="'cam_json' is ambiguous"):
        match_folders(cams, ["cam_json"])


def test_match_rejects_partial_numbers():
    with pytest.raises(InputError, match=r"folder 'cam11' matches no camera.*cameras: \['1', '2'\]"):
        match_folders(["1", "2"], ["cam11"])


def test_match_prefers_exact_equality():
    # "cam1_2" contains both (1, 2)... and equals cam1_2 exactly.
    assert match_folders(["1_2", "cam_1_2"], ["cam1_2"]) == {"cam1_2": "cam_1_2"}
    assert match_folders(["1", "cam1"], ["cam1_json", "1"]) == {"cam1_json": "cam1", "1": "1"}


def test_match_ambiguous():
    with pytest.raises(InputError, match=r"'cam_1_2' is ambiguous.*\['1', '2'\]"):
        match_folders(["1", "2"], ["cam_1_2"])
    with pytest.raises(InputError, match=r"ambiguous folders: \['cam1', 'cam_01_json'\].*'1'"):
        match_folders(["1", "2"], ["cam1", "cam_01_json"])


def test_match_panoptic_names():
    cams = [f"00_{i:02d}" for i in range(31)] + [f"{p:02d}_{n:02d}" for p in range(1, 21) for n in range(1, 25)]
    folders = ["hd_00_03_json", "hd_00_30_json", "vga_12_07"]
    assert match_folders(cams, folders) == {"hd_00_03_json": "00_03", "hd_00_30_json": "00_30", "vga_12_07": "12_07"}


# ----- OpenPose ---------------------------------------------------------------------------------------

def test_openpose_round_trip(tmp_path):
    rig = make_rig()
    frames = random_frames(rig, 25)
    ids = {(0, 0): list(range(len(frames[0].poses[0])))}
    dirs = write_openpose(frames, rig, tmp_path / "pose", person_ids=ids)
    assert dirs == {n: tmp_path / "pose" / f"{n}_json" for n in rig.names}
    first = json.loads((tmp_path / "pose" / "cam01_json" / "cam01.000000.json").read_text())
    assert [p["person_id"] for p in first["people"]] == [[i] for i in ids[(0, 0)]]
    missing = np.isnan(frames[0].poses[0][0, :, 0])
    assert np.all(np.reshape(first["people"][0]["pose_keypoints_2d"], (25, 3))[missing] == 0)

    seq = read_openpose(tmp_path / "pose", rig, skeleton="body25")
    assert isinstance(seq, DetectionSequence)
    assert seq.rig.names == rig.names and seq.skeleton.name == "body25" and seq.frames == [0, 1, 2, 3, 4]
    assert_same_frames(frames, seq)
    assert seq[2].poses[1].shape == (0, 25, 3)
    # guessed skeleton, and round trip of a whole sequence
    seq2 = read_openpose(tmp_path / "pose", rig)
    assert seq2.skeleton.name == "body25"
    write_openpose(seq2, seq2.rig, tmp_path / "again")
    assert_same_frames(frames, read_openpose(tmp_path / "again", rig))
    assert [p.name for p in (tmp_path / "pose" / "cam02_json").iterdir() if p.name.startswith(".")] == []


def test_openpose_names_subset_and_missing_frames(tmp_path, caplog):
    rig = make_rig(("cam01", "cam02", "cam03", "cam04"))
    root = tmp_path / "pose"
    op_file(root / "cam_03" / "video_000000000012_keypoints.json", [person(17)])
    op_file(root / "cam_03" / "video_000000000010_keypoints.json", [])
    op_file(root / "CAM1" / "cam1.0010.json", [person(17, 20.0), {"person_id": [-1], "pose_keypoints_2d": []},
                                               person(17, 30.0)])
    (root / "CAM1" / "notes.txt").write_text("not a pose")
    with caplog.at_level(logging.INFO, logger="skeletrack.io"):
        seq = read_openpose(root, rig)
    assert seq.rig.names == ("cam01", "cam03")  # calibration order, cameras without folder left out
    assert seq.skeleton.name == "coco17" and seq.frames == [10, 12]
    f10, f12 = seq[10], seq[12]
    assert [p.shape for p in f10.poses] == [(3, 17, 3), (0, 17, 3)]
    assert np.all(np.isnan(f10.poses[0][1, :, :2])) and np.all(f10.poses[0][1, :, 2] == 0)
    np.testing.assert_array_equal(f10.poses[0][2, :, 0], 30.0)
    assert [p.shape for p in f12.poses] == [(0, 17, 3), (1, 17, 3)]
    text = caplog.text
    assert "cam02" in text and "cam04" in text and "left out" in text
    assert "camera cam01: no file for 1 of 2 frames" in text
    with pytest.raises(KeyError, match="frame 11"):
        seq[11]


def test_openpose_whole_body_keeps_named_joints(tmp_path):
    rig = make_rig(("cam01",))
    kp = np.arange(133 * 3, dtype=float).reshape(133, 3) + 1
    kp[:, 2] = 0.9
    op_file(tmp_path / "cam01" / "cam01.000001.json", [{"person_id": [3], "pose_keypoints_2d": kp.ravel().tolist()}])
    seq = read_openpose(tmp_path, rig)
    assert seq.skeleton.name == "coco133"
    poses = seq[1].poses[0]
    assert poses.shape == (1, 23, 3)
    np.testing.assert_array_equal(poses[0], kp[:23])
    # writing with the skeleton pads the extras back as undetected keypoints
    write_openpose(seq, seq.rig, tmp_path / "out", skeleton="coco133")
    assert_same_frames(seq, read_openpose(tmp_path / "out", rig))


def test_openpose_body25b_explicit(tmp_path):
    rig = make_rig(("cam01",))
    op_file(tmp_path / "cam01" / "f_0.json", [person(25)])
    assert read_openpose(tmp_path, rig, skeleton="body25b").skeleton.name == "body25b"


def test_openpose_is_lazy(tmp_path):
    rig = make_rig()
    write_openpose(random_frames(rig, 25), rig, tmp_path)
    bad = tmp_path / "cam02_json" / "cam02.000003.json"
    bad.write_text('{"people": [{"pose_keypoints_2d": [1, 2')
    seq = read_openpose(tmp_path, rig)  # listing does not parse frame 3
    seq[0], seq[4]
    with raises(bad, "truncated JSON"):
        seq[3]


def test_write_openpose_checks_arguments(tmp_path):
    rig = make_rig()
    frames = random_frames(rig, 25, frames=[0])
    with pytest.raises(ValueError, match="frame number"):
        write_openpose(frames, rig, tmp_path, file_pattern="{camera}.json")
    with pytest.raises(ValueError, match="same folder"):
        write_openpose(frames, rig, tmp_path, dir_pattern="pose")
    D = len(frames[0].poses[1])
    with pytest.raises(ValueError, match=rf"person_ids\[\(0, 1\)\] has {D + 1} ids for {D} poses"):
        write_openpose(frames, rig, tmp_path, person_ids={(0, 1): [7] * (D + 1)})
    with pytest.raises(ValueError, match="poses for 2 cameras"):
        write_openpose([FrameDetections(0, frames[0].poses[:2])], rig, tmp_path)


# ----- OpenPose malformed input ---------------------------------------------------------------------

def _one_camera(tmp_path: Path, content: str | bytes, name: str = "cam01.000000.json") -> tuple[Rig, Path]:
    path = tmp_path / "pose" / "cam01_json" / name
    path.parent.mkdir(parents=True, exist_ok=True)
    (path.write_bytes if isinstance(content, bytes) else path.write_text)(content)
    return make_rig(("cam01",)), path


def _read_all(root: Path, rig: Rig, skeleton=None):
    return list(read_openpose(root, rig, skeleton))


@pytest.mark.parametrize("content, what", [
    ('{"version": 1.3, "people": [{"pose_keypoints_2d": [1.0, 2.0', "truncated JSON"),
    ('{"version": 1.3, "people": [}', "invalid JSON"),
    ("", "empty"),
    ('{"version": 1.3}', "missing key 'people'"),
    ('{"version": 1.3, "people": {}}', "'people' must be a list"),
    ('{"people": [{"person_id": [-1]}]}', "person 0 has no 'pose_keypoints_2d'"),
    ('{"people": [{"pose_keypoints_2d": [1, 2, 0.5, 1]}]}', "not a multiple of 3"),
])
def test_openpose_malformed_file(tmp_path, content, what):
    rig, path = _one_camera(tmp_path, content)
    with raises(path, what):
        _read_all(tmp_path / "pose", rig, "body25")


def test_openpose_wrong_keypoint_count(tmp_path):
    rig, path = _one_camera(tmp_path, json.dumps({"people": [person(25), person(25), person(18)]}))
    with raises(path, "person 2 has 18 keypoints; body25 expects 25"):
        _read_all(tmp_path / "pose", rig)
    op_file(path, [person(18)])
    with raises(path, "person 0: 18 keypoints per person match no known skeleton"):
        _read_all(tmp_path / "pose", rig)


def test_openpose_files_must_agree(tmp_path):
    rig, first = _one_camera(tmp_path, json.dumps({"people": [person(17)]}))
    second = op_file(first.with_name("cam01.000001.json"), [person(25)])
    with raises(second, "person 0 has 25 keypoints; coco17 expects 17"):
        _read_all(tmp_path / "pose", rig)


@pytest.mark.parametrize("values, what", [
    ('[1, "2", 0.5]', "non-number '2'"),
    ("[1, null, 0.5]", "non-number None"),
    ("[1, true, 0.5]", "non-number True"),
    ("[NaN, 2, 0.5]", "NaN or infinite"),
    ("[1, Infinity, 0.5]", "NaN or infinite"),
    ("[1, 2, -0.1]", r"confidences must lie in \[0, 1.5\]"),
    ("[1, 2, 1.7]", r"confidences must lie in \[0, 1.5\]"),
])
def test_openpose_bad_values(tmp_path, values, what):
    tail = ", 1, 1, 0.5" * 16
    rig, path = _one_camera(tmp_path, '{"people": [{"pose_keypoints_2d": [' + values[1:-1] + tail + "]}]}")
    with raises(path, "person 0: .*" + what):
        _read_all(tmp_path / "pose", rig, "coco17")


def test_openpose_non_utf8(tmp_path):
    rig, path = _one_camera(tmp_path, b'{"people": [], "version": "\xff\xfe"}')
    with raises(path, "not UTF-8"):
        _read_all(tmp_path / "pose", rig, "body25")


def test_openpose_unknown_and_ambiguous_folder(tmp_path):
    rig = make_rig(("cam01", "cam02"))
    op_file(tmp_path / "a" / "cam01_json" / "x_0.json", [])
    op_file(tmp_path / "a" / "cam03_json" / "x_0.json", [])
    with raises(tmp_path / "a", r"folder 'cam03_json' matches no camera.*\['cam01', 'cam02'\]"):
        read_openpose(tmp_path / "a", rig)
    op_file(tmp_path / "b" / "cam01_json" / "x_0.json", [])
    op_file(tmp_path / "b" / "cam_1" / "x_0.json", [])
    with raises(tmp_path / "b", r"ambiguous folders: \['cam01_json', 'cam_1'\].*'cam01'"):
        read_openpose(tmp_path / "b", rig)


def test_openpose_bad_layout(tmp_path):
    rig = make_rig(("cam01",))
    (tmp_path / "p" / "cam01").mkdir(parents=True)
    with raises(tmp_path / "p" / "cam01", "no OpenPose JSON files"):
        read_openpose(tmp_path / "p", rig)
    op_file(tmp_path / "p" / "cam01" / "keypoints.json", [])
    with raises(tmp_path / "p" / "cam01" / "keypoints.json", "no frame number"):
        read_openpose(tmp_path / "p", rig)
    (tmp_path / "q").mkdir()
    with raises(tmp_path / "q", "no camera subfolders"):
        read_openpose(tmp_path / "q", rig)
    with raises(tmp_path / "missing", "not found"):
        read_openpose(tmp_path / "missing", rig)


# ----- VoxelPose pickle -------------------------------------------------------------------------------

def _vox_pickle(path: Path, protocol: int = 4) -> dict:
    rng = np.random.default_rng(3)
    data = collections.defaultdict(list)
    for cam in range(3):
        for frame in (300, 301):
            for _ in range(cam + 1):
                pred = np.column_stack([rng.uniform(5, 1000, (17, 2)), rng.uniform(0.05, 0.99, 17)])
                data[f"{cam}_{frame}"].append({"pred": pred})
    data["1_302"] = []
    data["0_300"][0]["pred"][4] = [0.0, 0.0, -0.02]  # HRNet's "no maximum"
    path.write_bytes(pickle.dumps(data, protocol=protocol))
    return data


@pytest.mark.parametrize("protocol", [2, 3, 4, 5])
def test_voxelpose_pickle(tmp_path, protocol):
    path = tmp_path / "pred.pkl"
    data = _vox_pickle(path, protocol)
    rig = make_rig(("0", "1", "2", "3"))
    seq = read_voxelpose_pkl(path, rig)
    assert seq.skeleton.name == "coco17" and seq.rig.names == ("0", "1", "2") and seq.frames == [300, 301, 302]
    f = seq[300]
    assert [p.shape for p in f.poses] == [(1, 17, 3), (2, 17, 3), (3, 17, 3)]
    np.testing.assert_array_equal(f.poses[2][1], data["2_300"][1]["pred"])
    assert np.all(np.isnan(f.poses[0][0, 4, :2])) and f.poses[0][0, 4, 2] == 0
    assert [p.shape for p in seq[302].poses] == [(0, 17, 3)] * 3
    assert read_detections(path, rig).frames == [300, 301, 302]


class _Evil:
    def __reduce__(self):
        return (os.system, ("echo pwned",))


@pytest.mark.parametrize("payload, what", [
    (_Evil(), "refusing to load posix.system|refusing to load os.system"),
    ({"0_1": [{"pred": collections.Counter()}]}, "refusing to load collections.Counter"),
])
def test_voxelpose_pickle_refuses_code(tmp_path, payload, what):
    path = tmp_path / "evil.pkl"
    path.write_bytes(pickle.dumps(payload))
    with raises(path, what):
        read_voxelpose_pkl(path, make_rig(("0", "1")))


def test_voxelpose_pickle_malformed(tmp_path):
    rig = make_rig(("0", "1", "2"))
    path = tmp_path / "pred.pkl"
    _vox_pickle(path)
    path.write_bytes(path.read_bytes()[:-100])
    with raises(path, "truncated pickle|cannot unpickle"):
        read_voxelpose_pkl(path, rig)
    for payload, what in [
        ({"0_1": [{"pred": np.zeros((14, 3))}]}, r"\['0_1'\]\[0\]\['pred'\] must be 17x3"),
        ({"0_1": [{"box": np.zeros((17, 3))}]}, r"\['0_1'\]\[0\] has no 'pred'"),
        ({"frame1": []}, "not of the form '<camera>_<frame>'"),
        ({"7_1": [{"pred": np.ones((17, 3))}]}, r"camera key '7' matches no camera"),
        ({"0_1": [{"pred": np.full((17, 3), 2.0)}]}, r"confidences outside \[0, 1.5\]"),
        ({"0_1": [{"pred": np.full((17, 3), np.nan)}]}, "NaN"),
        ([1, 2], "expected a dict"),
    ]:
        path.write_bytes(pickle.dumps(payload))
        with raises(path, what):
            read_voxelpose_pkl(path, rig)
    path.write_bytes(b"")
    with raises(path, "empty"):
        read_voxelpose_pkl(path, rig)


@pytest.mark.skipif(not (DATA / "formats" / "voxelpose_pkl").is_dir(), reason="shared evaluation data not available")
def test_voxelpose_real_sample():
    rig = read_calibration(DATA / "shelf" / "voxelpose" / "calibration_shelf.json")
    seq = read_detections(DATA / "formats" / "voxelpose_pkl" / "shelf" / "pred_shelf_maskrcnn_hrnet_coco.pkl", rig)
    assert seq.rig.names == ("0", "1", "2", "3", "4") and seq.frames == [0, 1, 2]
    counts = [[len(p) for p in f.poses] for f in seq]
    assert all(3 <= n <= 5 for row in counts for n in row)
    for f in seq:
        for cam, p in zip(seq.rig, f.poses):
            assert p.shape[1:] == (17, 3)
            seen = p[..., 2] > 0
            assert np.all(cam.in_image(p[..., :2][seen], margin_px=1))
    campus = read_calibration(DATA / "campus" / "voxelpose" / "calibration_campus.json")
    empty = read_voxelpose_pkl(DATA / "formats" / "voxelpose_pkl" / "campus" / "pred_campus_maskrcnn_hrnet_coco.pkl",
                               campus)
    assert empty.rig.names == ("0", "1", "2") and all(f.num_poses == 0 for f in empty)


# ----- dispatch -----------------------------------------------------------------------------------------

def test_read_detections_dispatch(tmp_path):
    rig = make_rig()
    frames = random_frames(rig, 17, frames=[0, 1])
    write_openpose(frames, rig, tmp_path / "pose")
    assert skio.detection_format(tmp_path / "pose") == "openpose"
    assert_same_frames(frames, read_detections(tmp_path / "pose", rig))
    assert_same_frames(frames, read_detections(tmp_path / "pose", rig, format="openpose", skeleton="coco17"))
    assert "bottomup" in DETECTION_FORMATS
    with raises(tmp_path / "pose", "unknown detection format 'csv'; known: openpose, voxelpose, bottomup"):
        read_detections(tmp_path / "pose", rig, format="csv")
    (tmp_path / "nothing").mkdir()
    with raises(tmp_path / "nothing", "cannot recognise the detection format"):
        read_detections(tmp_path / "nothing", rig)
    path = tmp_path / "pred.pkl"
    _vox_pickle(path)
    with raises(path, "coco17 layout; skeleton='body25'"):
        read_detections(path, make_rig(("0", "1", "2")), skeleton="body25")


def test_read_detections_calls_bottomup_module(tmp_path, monkeypatch):
    rig = make_rig()
    expected = DetectionSequence.from_frames(rig, get_skeleton("body25"), [])
    calls = []
    fake = SimpleNamespace(
        is_bottomup=lambda p: Path(p).name == "detection",
        read_bottomup=lambda p, r: calls.append((Path(p), r)) or expected,
    )
    monkeypatch.setattr(skio, "_optional_module", lambda name, strict=True: fake if name == "bottomup" else None)
    (tmp_path / "detection").mkdir()
    assert skio.detection_format(tmp_path / "detection") == "bottomup"
    assert read_detections(tmp_path / "detection", rig) is expected
    assert calls == [(tmp_path / "detection", rig)]
    monkeypatch.setattr(skio, "_optional_module", lambda name, strict=True: None)
    with raises(tmp_path / "detection", "no reader for the 'bottomup' format"):
        read_detections(tmp_path / "detection", rig, format="bottomup")
