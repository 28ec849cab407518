"""COCO-keypoint JSON detections (mmpose, rtmlib): every layout, every keypoint set, lazy reading,
camera matching, dispatch, and malformed input naming the file."""

from __future__ import annotations

import json
import logging
import re
from pathlib import Path

import numpy as np
import pytest

import skeletrack.io as skio
import skeletrack.io.coco as coco
from skeletrack.camera import Camera, Rig
from skeletrack.errors import InputError
from skeletrack.io import read_coco, read_detections, write_openpose
from skeletrack.skeleton import get_skeleton
from skeletrack.structures import FrameDetections, check_keypoints

K_MAT = np.array([[1000.0, 0, 960], [0, 1000, 540], [0, 0, 1]])


def make_rig(names=("cam01", "cam02", "cam03")) -> Rig:
    return Rig(Camera(n, K_MAT, np.eye(3), [0.1 * i, 0, 4], size=(1920, 1080)) for i, n in enumerate(names))


def raises(path: Path, what: str):
    """``pytest.raises(InputError)`` whose message names ``path`` and matches ``what``."""
    return pytest.raises(InputError, match=re.escape(str(path)) + ".*" + what)


def random_keypoints(rng, D: int, K: int) -> np.ndarray:
    """(D, K, 3) x, y, score with about 20 % undetected joints (score 0)."""
    kp = np.concatenate([rng.uniform(1, 1900, (D, K, 2)), rng.uniform(0.05, 1.0, (D, K, 1))], axis=-1)
    kp[rng.random((D, K)) < 0.2, 2] = 0.0
    return kp


def scene(K: int, cameras=("cam01", "cam02", "cam03"), frames=range(4), seed: int = 0) -> dict:
    """``{camera: {frame: (D, K, 3)}}`` with a frame without people and a frame missing on one camera."""
    rng = np.random.default_rng(seed)
    out = {}
    for c, cam in enumerate(cameras):
        out[cam] = {}
        for t in frames:
            if c == 2 and t == 1:
                continue  # camera 3 has nothing for frame 1
            D = 0 if (c == 1 and t == 2) else int(rng.integers(1, 4))
            out[cam][t] = random_keypoints(rng, D, K)
    return out


def expected(kp: np.ndarray, skeleton) -> np.ndarray:
    sk = get_skeleton(skeleton)
    return check_keypoints(kp[:, : sk.num_joints], sk.num_joints)


def instance(kp: np.ndarray) -> dict:
    """One person as mmpose 1.x writes it."""
    return {"keypoints": kp[:, :2].tolist(), "keypoint_scores": kp[:, 2].tolist(),
            "bbox": [[0.0, 0.0, 100.0, 200.0]], "bbox_score": 0.93}


def coco_result(kp: np.ndarray, frame, key: str = "image_id") -> dict:
    return {key: frame, "category_id": 1, "keypoints": kp.reshape(-1).tolist(), "score": 0.9}


# ----- whole-sequence layouts -------------------------------------------------------------------

def sequence_doc(layout: str, per_frame: dict):
    frames = sorted(per_frame)
    if layout == "coco_results":
        return [coco_result(p, t) for t in frames for p in per_frame[t]]
    if layout == "coco_results_img_id":
        return [coco_result(p, f"images/cam/{t:06d}.jpg", key="img_id") for t in frames for p in per_frame[t]]
    if layout == "mmpose_video":
        return [{"frame_id": t, "instances": [instance(p) for p in per_frame[t]]} for t in frames]
    if layout == "mmpose_demo":
        return {"meta_info": {"dataset_name": "coco", "num_keypoints": 17},
                "instance_info": [{"frame_id": t, "instances": [instance(p) for p in per_frame[t]]} for t in frames]}
    if layout == "frame_lists":
        return [[instance(p) for p in per_frame[t]] for t in frames]
    raise AssertionError(layout)


def write_sequences(folder: Path, data: dict, layout: str, name="{camera}.json") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for cam, per_frame in data.items():
        (folder / name.format(camera=cam)).write_text(json.dumps(sequence_doc(layout, per_frame)))
    return folder


def assert_read(seq, data: dict, skeleton) -> None:
    J = get_skeleton(skeleton).num_joints
    frames = sorted(set().union(*(set(d) for d in data.values())))
    assert seq.frames == frames
    assert seq.skeleton.name == get_skeleton(skeleton).name
    for fd in seq:
        for c, cam in enumerate(seq.rig.names):
            kp = data[cam].get(fd.frame)
            want = np.zeros((0, J, 3)) if kp is None else expected(kp, skeleton)
            assert fd.poses[c].shape == want.shape
            np.testing.assert_allclose(fd.poses[c], want, rtol=0, atol=1e-9)  # NaN == NaN here


@pytest.mark.parametrize("layout", ["coco_results", "coco_results_img_id", "mmpose_video", "mmpose_demo"])
def test_whole_sequence_layouts_round_trip(tmp_path, layout):
    data = scene(17)
    if layout.startswith("coco_results"):
        # a frame without people has no entry in COCO results: it reads as no detection anyway
        data["cam02"].pop(2)
    folder = write_sequences(tmp_path / "pred", data, layout)
    seq = read_coco(folder, make_rig())
    assert_read(seq, data, "coco17")
    assert seq.rig.names == ("cam01", "cam02", "cam03")


def test_frame_lists_number_frames_by_position(tmp_path):
    data = scene(17, frames=range(3))
    data["cam03"][1] = np.zeros((0, 17, 3))
    folder = write_sequences(tmp_path / "pred", data, "frame_lists")
    seq = read_coco(folder, make_rig())
    assert seq.frames == [0, 1, 2]
    assert_read(seq, data, "coco17")


def test_mmpose_demo_frame_ids_are_kept(tmp_path):
    # topdown_demo_with_mmdet.py numbers video frames from 1
    data = {"cam01": {1: random_keypoints(np.random.default_rng(1), 2, 26), 2: np.zeros((0, 26, 3))}}
    folder = write_sequences(tmp_path / "pred", data, "mmpose_demo", name="results_{camera}.json")
    seq = read_coco(folder, make_rig())
    assert seq.frames == [1, 2] and seq.rig.names == ("cam01",)
    assert_read(seq, data, "halpe26")


def test_whole_sequence_is_parsed_once_when_read(tmp_path, monkeypatch):
    data = scene(17)
    folder = write_sequences(tmp_path / "pred", data, "mmpose_video")
    calls = []
    real = coco.load_json
    monkeypatch.setattr(coco, "load_json", lambda p, *a: calls.append(Path(p).name) or real(p, *a))
    seq = read_coco(folder, make_rig())
    assert sorted(calls) == ["cam01.json", "cam02.json", "cam03.json"]
    for f in folder.iterdir():
        f.unlink()  # frames come from memory from now on
    list(seq)
    assert len(calls) == 3
    assert_read(seq, data, "coco17")


def test_whole_sequence_errors_are_raised_at_read_time(tmp_path):
    data = scene(17)
    folder = write_sequences(tmp_path / "pred", data, "mmpose_video")
    doc = json.loads((folder / "cam02.json").read_text())
    doc[3]["instances"][0]["keypoint_scores"][5] = 3.0
    (folder / "cam02.json").write_text(json.dumps(doc))
    with raises(folder / "cam02.json", r"frame 3, instance 0: scores must lie in \[0, 1.5\]"):
        read_coco(folder, make_rig())


def test_single_file_and_person_category(tmp_path):
    rng = np.random.default_rng(2)
    a, b = random_keypoints(rng, 1, 17)[0], random_keypoints(rng, 1, 17)[0]
    doc = [coco_result(a, 0), {**coco_result(b, 0), "category_id": 2}, coco_result(b, 1)]
    path = tmp_path / "cam02.json"
    path.write_text(json.dumps(doc))
    seq = read_coco(path, make_rig())
    assert seq.rig.names == ("cam02",) and seq.frames == [0, 1]
    np.testing.assert_allclose(seq[0].poses[0], expected(a[None], "coco17"))  # the non-person is skipped
    np.testing.assert_allclose(seq[1].poses[0], expected(b[None], "coco17"))


# ----- per-frame layouts ------------------------------------------------------------------------

def frame_doc(layout: str, kp: np.ndarray):
    if layout == "mmpose_image":
        return [instance(p) for p in kp]
    if layout == "mmpose_demo_image":
        return {"meta_info": {"dataset_name": "coco"}, "instance_info": [instance(p) for p in kp]}
    if layout == "predictions":
        return {"predictions": [[instance(p) for p in kp]], "visualization": []}
    if layout == "rtmlib":
        return {"keypoints": kp[..., :2].tolist(), "scores": kp[..., 2].tolist()}
    if layout == "coco_results_image":
        return [coco_result(p, 999) for p in kp]  # the id is ignored: the file name gives the frame
    raise AssertionError(layout)


def write_frames(folder: Path, data: dict, layout: str, name="{camera}_{frame:012d}.json") -> Path:
    for cam, per_frame in data.items():
        (folder / f"{cam}_json").mkdir(parents=True, exist_ok=True)
        for t, kp in per_frame.items():
            (folder / f"{cam}_json" / name.format(camera=cam, frame=t)).write_text(json.dumps(frame_doc(layout, kp)))
    return folder


@pytest.mark.parametrize("layout", ["mmpose_image", "mmpose_demo_image", "predictions", "rtmlib",
                                    "coco_results_image"])
def test_per_frame_layouts_round_trip(tmp_path, layout):
    data = scene(26)
    folder = write_frames(tmp_path / "pose", data, layout)
    seq = read_coco(folder, make_rig())
    assert_read(seq, data, "halpe26")


def test_per_frame_files_are_read_lazily(tmp_path):
    data = scene(17)
    folder = write_frames(tmp_path / "pose", data, "mmpose_image")
    bad = folder / "cam01_json" / "cam01_000000000003.json"
    bad.write_text(bad.read_text()[:-20])
    seq = read_coco(folder, make_rig())  # listing does not parse frame 3
    assert_read(seq.select([0, 1, 2]), {c: {t: v for t, v in d.items() if t < 3} for c, d in data.items()}, "coco17")
    with raises(bad, "truncated JSON"):
        seq[3]


def test_camera_folder_with_one_sequence_file(tmp_path):
    # MMPoseInferencer --pred-out-dir, one run per camera video: <camera>/<video>.json
    data = scene(17, cameras=("cam01", "cam02"))
    for cam, per_frame in data.items():
        (tmp_path / "pred" / cam).mkdir(parents=True)
        (tmp_path / "pred" / cam / "video1.json").write_text(json.dumps(sequence_doc("mmpose_video", per_frame)))
    seq = read_coco(tmp_path / "pred", make_rig())
    assert_read(seq, data, "coco17")


# ----- keypoint sets ----------------------------------------------------------------------------

@pytest.mark.parametrize("count, skeleton, given", [
    (17, "coco17", None), (26, "halpe26", None), (133, "coco133", None), (25, "body25b", "body25b"),
    (25, "body25", "body25"),
])
def test_keypoint_sets(tmp_path, caplog, count, skeleton, given):
    data = scene(count, cameras=("cam01", "cam02"))
    folder = write_sequences(tmp_path / "pred", data, "mmpose_video")
    with caplog.at_level(logging.INFO, logger="skeletrack.io.coco"):
        seq = read_coco(folder, make_rig(), skeleton=given)
    assert_read(seq, data, skeleton)
    J = get_skeleton(skeleton).num_joints
    assert seq[0].poses[0].shape[1:] == (J, 3)
    if given is None:
        assert f"{count} keypoints per person, read as {skeleton}" in caplog.text


def test_wholebody_uses_body_joints_and_checks_the_rest(tmp_path):
    kp = random_keypoints(np.random.default_rng(3), 1, 133)
    folder = write_frames(tmp_path / "pose", {"cam01": {0: kp}}, "mmpose_image")
    seq = read_coco(folder, make_rig())
    assert seq.skeleton.name == "coco133" and seq[0].poses[0].shape == (1, 23, 3)
    np.testing.assert_allclose(seq[0].poses[0], expected(kp, "coco133"))
    kp[0, 120, 2] = 7.0  # a hand point: not used, still checked
    folder = write_frames(tmp_path / "pose2", {"cam01": {0: kp}}, "mmpose_image")
    path = folder / "cam01_json" / "cam01_000000000000.json"
    with raises(path, r"instance 0: scores must lie in \[0, 1.5\]"):
        read_coco(folder, make_rig())[0]


def test_25_keypoints_that_tell_no_layout(tmp_path, caplog):
    """Random points show neither 25-point layout: read as asked, else as body25 with a WARNING
    (poses that do show one: tests/test_io_layout.py)."""
    folder = write_sequences(tmp_path / "pred", scene(25, cameras=("cam01",)), "coco_results")
    with caplog.at_level(logging.WARNING):
        assert read_coco(folder, make_rig(), skeleton="BODY_25B").skeleton.name == "body25b"
        assert not caplog.records
        assert read_coco(folder, make_rig()).skeleton.name == "body25"
    assert "fit body25 or body25b and the poses do not tell which" in caplog.text


def test_unknown_keypoint_count(tmp_path):
    path = tmp_path / "cam01.json"
    path.write_text(json.dumps([coco_result(np.full((20, 3), 0.5), 0)]))
    with raises(path, "20 keypoints per person match no known skeleton; known: 14 .*pass the skeleton explicitly"):
        read_coco(path, make_rig())


def test_skeleton_given_must_match_the_count(tmp_path):
    folder = write_sequences(tmp_path / "pred", scene(17, cameras=("cam01",)), "mmpose_video")
    with raises(folder / "cam01.json", "frame 0, instance 0: 17 keypoints; halpe26 expects 26"):
        read_coco(folder, make_rig(), skeleton="halpe26")


def test_no_person_anywhere_defaults_to_coco17(tmp_path, caplog):
    folder = write_frames(tmp_path / "pose", {"cam01": {0: np.zeros((0, 17, 3)), 1: np.zeros((0, 17, 3))}},
                          "mmpose_image")
    with caplog.at_level(logging.WARNING):
        seq = read_coco(folder, make_rig())
    assert seq.skeleton.name == "coco17" and seq[1].poses[0].shape == (0, 17, 3)
    assert "assuming coco17" in caplog.text


# ----- cameras ----------------------------------------------------------------------------------

def test_cameras_are_matched_to_the_calibration(tmp_path, caplog):
    data = scene(17, cameras=("cam01", "cam03"))
    folder = write_sequences(tmp_path / "pred", data, "mmpose_video", name="results_{camera}.json")
    rig = make_rig(("int_cam01_img", "int_cam02_img", "int_cam03_img"))  # Pose2Sim's calibration names
    with caplog.at_level(logging.INFO):
        seq = read_coco(folder, rig)
    assert seq.rig.names == ("int_cam01_img", "int_cam03_img")
    assert "left out: ['int_cam02_img']" in caplog.text
    np.testing.assert_allclose(seq[0].poses[1], expected(data["cam03"][0], "coco17"))


def test_unknown_camera(tmp_path):
    folder = write_sequences(tmp_path / "pred", scene(17, cameras=("cam01", "cam09")), "mmpose_video")
    with raises(folder, "file 'cam09' matches no camera of the calibration"):
        read_coco(folder, make_rig())
    folder = write_frames(tmp_path / "pose", scene(17, cameras=("cam07",)), "mmpose_image")
    with raises(folder, "folder 'cam07_json' matches no camera"):
        read_coco(folder, make_rig())


def test_two_files_for_one_camera(tmp_path):
    folder = write_sequences(tmp_path / "pred", scene(17, cameras=("cam01",)), "mmpose_video")
    (folder / "results_cam01.json").write_text((folder / "cam01.json").read_text())
    with raises(folder, "both name camera 'cam01'"):
        read_coco(folder, make_rig())


# ----- dispatch ---------------------------------------------------------------------------------

def test_detection_format_and_dispatch(tmp_path):
    rig = make_rig()
    data = scene(17)
    seqs = write_sequences(tmp_path / "pred", data, "coco_results")
    frames = write_frames(tmp_path / "pose", data, "mmpose_image")
    assert skio.detection_format(seqs) == "coco"
    assert skio.detection_format(frames) == "coco"
    assert skio.detection_format(seqs / "cam01.json") == "coco"
    assert_read(read_detections(frames, rig), data, "coco17")
    assert_read(read_detections(seqs, rig, format="coco", skeleton="coco17"), data, "coco17")
    assert "coco" in skio.DETECTION_FORMATS
    # OpenPose folders are still OpenPose
    J = 17
    fd = [FrameDetections(0, tuple(check_keypoints(random_keypoints(np.random.default_rng(4), 1, J), J)
                                   for _ in rig))]
    write_openpose(fd, rig, tmp_path / "openpose")
    assert skio.detection_format(tmp_path / "openpose") == "openpose"
    assert not coco.is_coco(tmp_path / "openpose")


# ----- malformed input --------------------------------------------------------------------------

def _kp17(score=0.5):
    kp = np.full((17, 3), 10.0)
    kp[:, 2] = score
    return kp


MALFORMED_FRAME = [
    ("truncated", '[{"keypoints": [[1, 2], [3', "truncated JSON"),
    ("not_json", "[{keypoints: 1}]", "invalid JSON"),
    ("no_keypoints", [{"keypoint_scores": [0.5]}], "instance 0: missing key 'keypoints'"),
    ("no_scores", [{"keypoints": [[1.0, 2.0]] * 17}], "instance 0: missing key 'keypoint_scores'"),
    ("scores_count", [{"keypoints": [[1.0, 2.0]] * 17, "keypoint_scores": [0.5] * 16}],
     "17 keypoints but 16 'keypoint_scores'"),
    ("xyz_rows", [{"keypoints": [[1.0, 2.0, 3.0]] * 17, "keypoint_scores": [0.5] * 17}],
     r"must be \[\[x, y\], ...\]; got shape \(17, 3\)"),
    ("not_multiple_of_3", [{"keypoints": [1.0] * 50}], "50 values, not a multiple of 3"),
    ("string", [{"keypoints": [[1.0, "a"]] + [[1.0, 2.0]] * 16, "keypoint_scores": [0.5] * 17}],
     "must hold numbers; found 'a'"),
    ("null", [{"keypoints": [None] * 51}], "must hold numbers; found None"),
    ("ragged", [{"keypoints": [[1.0, 2.0], [1.0]] + [[1.0, 2.0]] * 15, "keypoint_scores": [0.5] * 17}],
     "rectangular array"),
    ("nan", '[{"keypoints": [[NaN, 2.0]' + ', [1.0, 2.0]' * 16 + '], "keypoint_scores": [' + ", ".join(["0.5"] * 17)
     + ']}]', "NaN or infinite"),
    ("score_high", [{"keypoints": _kp17(1.8).reshape(-1).tolist()}], r"scores must lie in \[0, 1.5\]; got 1.8 .. 1.8"
     + r".*RTMPose/SimCC scores are not normalised"),
    ("visibility_flags", [{"keypoints": _kp17(2.0).reshape(-1).tolist()}], "COCO ground-truth visibility flags"),
    ("score_negative", [{"keypoints": _kp17(-0.1).reshape(-1).tolist()}], r"scores must lie in \[0, 1.5\]"),
    ("wrong_count", [{"keypoints": _kp17().reshape(-1).tolist()}, {"keypoints": [1.0, 1.0, 0.5] * 18}],
     "instance 1: 18 keypoints; coco17 expects 17"),
    ("other_count", [{"keypoints": [1.0, 1.0, 0.5] * 20}], "instance 0: 20 keypoints; coco17 expects 17"),
    ("instance_not_object", [[1, 2, 3]], "must be an object with 'keypoints'"),
    ("object_without_instances", {"people": []}, "missing key 'instance_info', 'predictions' or 'keypoints'"),
    ("two_predictions", {"predictions": [[], []]}, "exactly one image; got 2"),
    ("rtmlib_shapes", {"keypoints": [[[1.0, 2.0]] * 17], "scores": [[0.5] * 16]},
     r"rtmlib arrays must be 'keypoints' \(D, K, 2\) and 'scores' \(D, K\)"),
    ("string_doc", '"hello"', "expected a list of person instances or an object; got str"),
]


@pytest.mark.parametrize("name, content, message", MALFORMED_FRAME, ids=[m[0] for m in MALFORMED_FRAME])
def test_malformed_per_frame_file(tmp_path, name, content, message):
    folder = tmp_path / "pose"
    (folder / "cam01").mkdir(parents=True)
    good = folder / "cam01" / "000000.json"
    good.write_text(json.dumps([instance(_kp17())]))
    bad = folder / "cam01" / "000001.json"
    bad.write_text(content if isinstance(content, str) else json.dumps(content))
    with raises(bad, message):
        seq = read_coco(folder, make_rig())
        seq[1]


MALFORMED_SEQUENCE = [
    ("truncated", '[{"frame_id": 0, "instances": [', "truncated JSON"),
    ("no_frame_key", [coco_result(_kp17(), 0), {"keypoints": _kp17().reshape(-1).tolist()}],
     "entry 1 must be a COCO keypoint result|entry 1 has no frame key"),
    ("frame_float", [coco_result(_kp17(), 1.5)], "must be an integer frame number; got 1.5"),
    ("frame_negative", [{"frame_id": -1, "instances": []}], "'frame_id' must be >= 0"),
    ("frame_no_digits", [coco_result(_kp17(), "first")], "holds no frame number"),
    ("frame_twice", [{"frame_id": 3, "instances": []}, {"frame_id": 3, "instances": []}],
     "entry 1: frame 3 appears twice"),
    ("frame_id_on_some", [{"frame_id": 0, "instances": []}, {"instances": []}],
     "either every frame record has a frame id or none has"),
    ("instances_not_list", [{"frame_id": 0, "instances": 3}], "'instances' must be a list"),
    ("mixed_entries", [{"frame_id": 0, "instances": []}, 7], "entry 1 must be a {'frame_id', 'instances'} record"),
    ("one_frame_only", [{"keypoints": _kp17().reshape(-1).tolist()}], "entry 0 has no frame key"),
    ("object", {"people": []}, "expected a whole sequence"),
    ("bad_score", [{"frame_id": 0, "instances": [instance(_kp17(0.5))]},
                   {"frame_id": 1, "instances": [instance(_kp17(0.5)), instance(_kp17(9.0))]}],
     r"frame 1, instance 1: scores must lie in \[0, 1.5\]"),
]


@pytest.mark.parametrize("name, content, message", MALFORMED_SEQUENCE, ids=[m[0] for m in MALFORMED_SEQUENCE])
def test_malformed_sequence_file(tmp_path, name, content, message):
    folder = tmp_path / "pred"
    folder.mkdir()
    (folder / "cam01.json").write_text(json.dumps(sequence_doc("mmpose_video", {0: _kp17()[None]})))
    bad = folder / "cam02.json"
    bad.write_text(content if isinstance(content, str) else json.dumps(content))
    with raises(bad, message):
        read_coco(folder, make_rig())


def test_malformed_folders(tmp_path):
    rig = make_rig()
    with raises(tmp_path / "missing", "detections not found"):
        read_coco(tmp_path / "missing", rig)
    (tmp_path / "empty").mkdir()
    with raises(tmp_path / "empty", "no JSON files"):
        read_coco(tmp_path / "empty", rig)
    mixed = write_sequences(tmp_path / "mixed", scene(17, cameras=("cam01",)), "mmpose_video")
    write_frames(mixed, scene(17, cameras=("cam02",)), "mmpose_image")
    with raises(mixed, "holds both JSON files"):
        read_coco(mixed, rig)
    nodigits = tmp_path / "nodigits"
    (nodigits / "cam01").mkdir(parents=True)
    (nodigits / "cam01" / "first.json").write_text("[]")
    (nodigits / "cam01" / "second.json").write_text("[]")
    with raises(nodigits / "cam01" / "first.json", "no frame number in the file name"):
        read_coco(nodigits, rig)
    twice = tmp_path / "twice"
    (twice / "cam01").mkdir(parents=True)
    (twice / "cam01" / "a_1.json").write_text("[]")
    (twice / "cam01" / "b_001.json").write_text("[]")
    with raises(twice / "cam01", "both hold frame 1"):
        read_coco(twice, rig)
    with raises(mixed, "unknown skeleton 'body99'"):
        read_coco(mixed / "cam01.json", rig, skeleton="body99")
