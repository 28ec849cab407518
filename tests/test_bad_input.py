"""The bad-input matrix (issue 8): every reader and public pipeline function against malformed,
degenerate and extreme input, one test id per case.

Each case asserts one outcome:

- an :class:`~skeletrack.errors.InputError` whose ``path`` is the offending file and whose message
  says what is wrong (for in-memory input, a ``ValueError`` naming the argument);
- a logged skip (``caplog``) with the right output;
- the right result (100 people give 100 skeletons, nobody gives none, one camera gives none).

The command line is checked on a few of them: one line on stderr, exit status 2, no traceback,
no output file left behind. Cases that fail because of code outside ``io/``, ``camera.py`` and
``structures.py`` are strict xfails with the reason.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
import pickle
import re
import subprocess
import sys
from pathlib import Path
from typing import Callable

import numpy as np
import pytest

from helpers import look_at, place, project_all, ring_rig
from skeletrack.frame import reconstruct_frame
from skeletrack.camera import Camera, Rig
from skeletrack.config import Config
from skeletrack.errors import InputError
from skeletrack.grouping import BODY25_PAF_LIMBS
from skeletrack.io import (
    detection_format,
    read_calibration,
    read_coco,
    read_detections,
    read_openpose,
    read_voxelpose_pkl,
    write_calibration_toml,
)
from skeletrack.io.bottomup import read_bottomup
from skeletrack.io.reconstruction import read_reconstruction, write_reconstruction
from skeletrack.io.shelf import read_actors_gt_mat, read_shelf_gt
from skeletrack.pipeline import reconstruct
from skeletrack.refinement import RefinementParams, TrackProblem, refine_track
from skeletrack.skeleton import get_skeleton
from skeletrack.structures import (
    DetectionSequence,
    FrameDetections,
    JointStatus,
    Reconstruction,
    Track,
    check_keypoints,
)
from skeletrack.synthetic import make_scene
from skeletrack.tracking import track
from skeletrack.triangulation import triangulate_poses

BODY25 = get_skeleton("body25")
RIG = ring_rig(3)  # cam00, cam01, cam02, 1920x1080
NO_REFINE = dataclasses.replace(Config(), refinement=dataclasses.replace(Config().refinement, enabled=False))
HUGE_INT = "1" + "0" * 400  # a JSON / TOML integer beyond float range


@contextlib.contextmanager
def input_error(path: Path, what: str):
    """Expect an InputError whose ``path`` is ``path`` and whose message matches ``what``."""
    with pytest.raises(InputError) as info:
        yield
    e = info.value
    assert e.path is not None and Path(e.path) == Path(path), f"{e} does not name {path}"
    assert re.search(what, e.message), f"{e.message!r} does not say {what!r}"
    assert "\n" not in str(e)


def non_utf8(text: str) -> bytes:
    data = text.encode()
    return data[:40] + b"\xff\xfe" + data[40:]


def write(path: Path, content: str | bytes) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content)
    return path


# ================================================================================================
# Calibrations: every format, every defect
# ================================================================================================

def _yml_matrix(key: str, m: np.ndarray) -> str:
    m = np.atleast_2d(np.asarray(m, dtype=float))
    data = ", ".join(repr(float(v)) for v in m.ravel())
    return f"{key}: !!opencv-matrix\n   rows: {m.shape[0]}\n   cols: {m.shape[1]}\n   dt: d\n   data: [ {data} ]\n"


def write_good_calibration(fmt: str, folder: Path, rig: Rig = RIG) -> Path:
    """A valid calibration of ``rig`` in ``fmt``; returns what to pass to read_calibration."""
    folder.mkdir(parents=True, exist_ok=True)
    if fmt == "toml":
        return write_calibration_toml(rig, folder / "calib.toml")
    if fmt == "opencv":
        names = "names:\n" + "".join(f'   - "{c.name}"\n' for c in rig)
        intri = "%YAML:1.0\n---\n" + names + "".join(
            _yml_matrix(f"K_{c.name}", c.K) + _yml_matrix(f"dist_{c.name}", np.zeros((1, 5))) for c in rig)
        extri = "%YAML:1.0\n---\n" + names + "".join(
            _yml_matrix(f"Rot_{c.name}", c.R) + _yml_matrix(f"T_{c.name}", c.t.reshape(3, 1)) for c in rig)
        write(folder / "intri.yml", intri)
        write(folder / "extri.yml", extri)
        return folder
    if fmt == "pmat":
        for i, c in enumerate(rig):
            write(folder / f"P{i}.txt", "".join(" ".join(repr(float(v)) for v in row) + "\n" for row in c.P))
        return folder
    if fmt == "4da":
        data = {c.name: {"K": c.K.ravel().tolist(), "RT": np.hstack([c.R, c.t[:, None]]).ravel().tolist(),
                         "imgSize": list(c.size)} for c in rig}
    elif fmt == "voxelpose":
        data = {c.name: {"R": c.R.tolist(), "T": (c.center * 1000).tolist(), "fx": c.K[0, 0], "fy": c.K[1, 1],
                         "cx": c.K[0, 2], "cy": c.K[1, 2], "k": [0.0, 0.0, 0.0], "p": [0.0, 0.0]} for c in rig}
    else:
        data = {"cameras": [{"name": c.name, "resolution": list(c.size), "K": c.K.tolist(), "distCoef": [0.0] * 5,
                             "R": c.R.tolist(), "t": (c.t * 100).tolist()} for c in rig]}
    return write(folder / "calibration.json", json.dumps(data))


def _good_names(fmt: str) -> tuple[str, ...]:
    """The camera names read back from ``write_good_calibration(fmt, ...)``: P*.txt files are
    named by their number."""
    return tuple(str(i) for i in range(len(RIG))) if fmt == "pmat" else RIG.names


def _first_line(key: str, new: str) -> Callable[[str], str]:
    """TOML edit: replace the first ``key = ...`` line (the first camera's)."""
    return lambda text: re.sub(rf"^{key} = .*$", new, text, count=1, flags=re.MULTILINE)


def _json(edit: Callable[[dict], None]) -> Callable[[str], str]:
    """JSON edit on the first camera (``cam`` is its object)."""
    def apply(text: str) -> str:
        doc = json.loads(text)
        edit(doc["cameras"][0] if "cameras" in doc else doc[next(iter(doc))])
        return json.dumps(doc)
    return apply


def _json_top(edit: Callable[[dict], None]) -> Callable[[str], str]:
    def apply(text: str) -> str:
        doc = json.loads(text)
        edit(doc)
        return json.dumps(doc)
    return apply


def _yml_data(key: str, first: str) -> Callable[[str], str]:
    """OpenCV YAML edit: the first value of matrix ``key`` replaced by ``first``."""
    def apply(text: str) -> str:
        i = text.index("data: [ ", text.index(f"{key}:")) + len("data: [ ")
        return text[:i] + first + text[text.index(",", i):]
    return apply


def _yml_matrix_edit(key: str, m) -> Callable[[str], str]:
    def apply(text: str) -> str:
        start = text.index(f"{key}:")
        end = text.index("]\n", start) + 2
        return text[:start] + _yml_matrix(key, np.asarray(m, dtype=float)) + text[end:]
    return apply


def _set(key, value):
    return lambda cam: cam.__setitem__(key, value)


def _del(key):
    return lambda cam: cam.pop(key)


def _set_item(key, i, value):
    return lambda cam: cam[key].__setitem__(i, value)


_TRUNCATE = {
    "toml": (lambda t: t[: t.index("matrix") + 20], "invalid TOML"),
    "opencv": (lambda t: t[: t.index("data: [") + 14], "invalid OpenCV YAML"),
    "pmat": (lambda t: "".join(t.splitlines(keepends=True)[:2]), r"expected a 3x4 projection matrix .*got 2 lines"),
    "4da": (lambda t: t[: len(t) // 2], "truncated JSON"),
    "voxelpose": (lambda t: t[: len(t) // 2], "truncated JSON"),
    "panoptic": (lambda t: t[: len(t) // 2], "truncated JSON"),
}
_TARGET = {"toml": "calib.toml", "opencv": "intri.yml", "pmat": "P1.txt", "4da": "calibration.json",
           "voxelpose": "calibration.json", "panoptic": "calibration.json"}
_SINGULAR = [[0.0, 0, 0], [0, 0, 0], [0, 0, 1]]
_NOT_ORTHONORMAL = [[1.0, 0, 0], [0, 2, 0], [0, 0, 1]]
_SHEARED = [[1.0, 0.1, 0], [0, 1, 0], [0, 0, 1]]

# (id, format, file edited, edit, what the message says)
CALIBRATION_CASES = [
    # --- Pose2Sim / anipose TOML
    ("toml-wrong-type", "toml", "calib.toml", _first_line("matrix", 'matrix = "K"'), r"'matrix' must hold numbers"),
    ("toml-missing-key", "toml", "calib.toml", _first_line("rotation", ""), r"has no 'rotation' key"),
    ("toml-nan", "toml", "calib.toml", _first_line("matrix", "matrix = [[nan, 0, 960], [0, 1000, 540], [0, 0, 1]]"),
     r"'matrix' contains NaN or infinite"),
    ("toml-inf", "toml", "calib.toml", _first_line("translation", "translation = [inf, 0, 5]"),
     r"'translation' contains NaN or infinite"),
    ("toml-singular-K", "toml", "calib.toml", _first_line("matrix", f"matrix = {_SINGULAR}"), r"K is singular"),
    ("toml-non-orthonormal-R", "toml", "calib.toml", _first_line("rotation", f"rotation = {_NOT_ORTHONORMAL}"),
     r"R is not a rotation matrix"),
    ("toml-reflection-R", "toml", "calib.toml",
     _first_line("rotation", "rotation = [[1, 0, 0], [0, 1, 0], [0, 0, -1]]"), r"R is not a rotation matrix.*det = -1"),
    ("toml-huge-integer", "toml", "calib.toml",
     _first_line("matrix", f"matrix = [[{HUGE_INT}, 0, 960], [0, 1000, 540], [0, 0, 1]]"), r"too large for a float"),
    ("toml-wrong-distortion-count", "toml", "calib.toml", _first_line("distortions", "distortions = [0, 0, 0]"),
     r"'distortions' must be 0 or 4 or 5 or 8 numbers"),
    ("toml-fisheye-not-bool", "toml", "calib.toml", _first_line("fisheye", 'fisheye = "yes"'),
     r"'fisheye' must be true or false"),
    ("toml-negative-size", "toml", "calib.toml", _first_line("size", "size = [-1920, 1080]"),
     r"'size' must be two non-negative whole numbers"),
    # --- EasyMocap / OpenCV YAML
    ("opencv-wrong-type", "opencv", "intri.yml", _yml_data("K_cam00", "abc"), r"'K_cam00' is not a valid !!opencv-matrix"),
    ("opencv-missing-key", "opencv", "intri.yml", lambda t: t.replace("K_cam00:", "X_cam00:"),
     r"camera 'cam00' has no 'K_cam00' key"),
    ("opencv-nan", "opencv", "intri.yml", _yml_data("K_cam00", ".nan"), r"'K_cam00' contains NaN or infinite"),
    ("opencv-inf", "opencv", "extri.yml", _yml_data("T_cam00", ".inf"), r"'T_cam00' contains NaN or infinite"),
    ("opencv-singular-K", "opencv", "intri.yml", _yml_matrix_edit("K_cam00", _SINGULAR), r"K is singular"),
    ("opencv-non-orthonormal-R", "opencv", "extri.yml", _yml_matrix_edit("Rot_cam00", _NOT_ORTHONORMAL),
     r"R is not a rotation matrix"),
    ("opencv-sheared-R", "opencv", "extri.yml", _yml_matrix_edit("Rot_cam00", _SHEARED), r"R is not a rotation matrix"),
    ("opencv-wrong-shape", "opencv", "intri.yml", _yml_matrix_edit("K_cam00", np.eye(2)), r"'K_cam00' must be 3x3"),
    # --- projection matrices (a P always decomposes into K and an orthonormal R: no R case)
    ("pmat-wrong-type", "pmat", "P1.txt", lambda t: "abc" + t[t.index(" "):], r"line 1: 'abc' is not a number"),
    ("pmat-nan", "pmat", "P1.txt", lambda t: "nan" + t[t.index(" "):], r"projection matrix contains NaN or infinite"),
    ("pmat-inf", "pmat", "P1.txt", lambda t: "inf" + t[t.index(" "):], r"projection matrix contains NaN or infinite"),
    ("pmat-singular", "pmat", "P1.txt", lambda t: "1 0 0 1\n0 1 0 1\n1 1 0 1\n", r"singular 3x3 block"),
    ("pmat-zero-block", "pmat", "P1.txt", lambda t: "0 0 0 1\n0 0 0 1\n0 0 0 1\n", r"singular 3x3 block"),
    ("pmat-extra-line", "pmat", "P1.txt", lambda t: t + "1 2 3 4\n", r"3x4 projection matrix .*got 4 lines"),
    # --- 4D Association JSON
    ("4da-wrong-type", "4da", "calibration.json", _json(_set("K", "abc")), r"'K' must hold numbers"),
    ("4da-bool", "4da", "calibration.json", _json(_set("K", [True] * 9)), r"'K' must hold numbers; found True"),
    ("4da-missing-key", "4da", "calibration.json", _json(_del("K")), r"has no 'K' key"),
    ("4da-nan", "4da", "calibration.json", _json(_set_item("K", 0, float("nan"))), r"'K' contains NaN or infinite"),
    ("4da-inf", "4da", "calibration.json", _json(_set_item("RT", 3, float("inf"))), r"'RT' contains NaN or infinite"),
    ("4da-singular-K", "4da", "calibration.json", _json(_set("K", [0.0] * 8 + [1.0])), r"K is singular"),
    ("4da-non-orthonormal-R", "4da", "calibration.json", _json(_set("RT", [1, 0, 0, 0, 0, 2, 0, 0, 0, 0, 1, 5])),
     r"R is not a rotation matrix"),
    ("4da-wrong-shape", "4da", "calibration.json", _json(_set("RT", [1, 2, 3, 4])), r"'RT' must be 3x4"),
    ("4da-huge-integer", "4da", "calibration.json", lambda t: t.replace('"K": [', f'"K": [{HUGE_INT}, ', 1),
     r"too large for a float"),
    ("4da-camera-not-object", "4da", "calibration.json", _json_top(lambda d: d.__setitem__("cam00", [1, 2])),
     r"camera 'cam00' is \[1, 2\]"),
    # --- VoxelPose JSON
    ("voxelpose-wrong-type", "voxelpose", "calibration.json", _json(_set("fx", "abc")), r"'fx' must hold numbers"),
    ("voxelpose-missing-key", "voxelpose", "calibration.json", _json(_del("fx")), r"has no 'fx' key"),
    ("voxelpose-nan", "voxelpose", "calibration.json", _json(_set("fx", float("nan"))), r"'fx' contains NaN"),
    ("voxelpose-inf", "voxelpose", "calibration.json", _json(_set_item("T", 0, float("inf"))),
     r"'T' contains NaN or infinite"),
    ("voxelpose-singular-K", "voxelpose", "calibration.json", _json(_set("fx", 0.0)), r"K is singular"),
    ("voxelpose-non-orthonormal-R", "voxelpose", "calibration.json", _json(_set("R", _NOT_ORTHONORMAL)),
     r"R is not a rotation matrix"),
    ("voxelpose-wrong-shape", "voxelpose", "calibration.json", _json(_set("R", [1, 2, 3, 4])), r"'R' must be 3x3"),
    # --- CMU Panoptic JSON
    ("panoptic-wrong-type", "panoptic", "calibration.json", _json(_set("K", "abc")), r"'K' must hold numbers"),
    ("panoptic-missing-key", "panoptic", "calibration.json", _json(_del("R")), r"has no 'R' key"),
    ("panoptic-nan", "panoptic", "calibration.json", _json(_set("K", [[float("nan")] * 3] * 3)),
     r"'K' contains NaN or infinite"),
    ("panoptic-inf", "panoptic", "calibration.json", _json(_set("t", [float("inf"), 0, 0])),
     r"'t' contains NaN or infinite"),
    ("panoptic-singular-K", "panoptic", "calibration.json", _json(_set("K", _SINGULAR)), r"K is singular"),
    ("panoptic-non-orthonormal-R", "panoptic", "calibration.json", _json(_set("R", _SHEARED)),
     r"R is not a rotation matrix"),
    ("panoptic-camera-not-object", "panoptic", "calibration.json",
     _json_top(lambda d: d["cameras"].__setitem__(0, "cam")), r"cameras\[0\] must be a JSON object"),
    ("panoptic-no-camera", "panoptic", "calibration.json", _json_top(lambda d: d.__setitem__("cameras", [])),
     r"holds no camera"),
]
# A camera that has camera keys but lacks one: an error naming the camera and the key, in every
# format (issue 16: a TOML table without 'matrix' used to be dropped, and the run then failed with
# "folder cam00_json matches no camera").
_REQUIRED_KEYS = {
    "toml": ("calib.toml", "cam00", ("matrix", "rotation", "translation")),
    "4da": ("calibration.json", "cam00", ("K", "RT")),
    "voxelpose": ("calibration.json", "cam00", ("R", "T", "fx", "fy", "cx", "cy")),
    "panoptic": ("calibration.json", "cam00", ("K", "R", "t")),
}
for _fmt, (_target, _cam, _keys) in _REQUIRED_KEYS.items():
    for _k in _keys:
        _edit = _first_line(_k, "") if _fmt == "toml" else _json(_del(_k))
        CALIBRATION_CASES.append((f"{_fmt}-camera-without-{_k}", _fmt, _target, _edit,
                                  rf"camera '{_cam}' has no '{_k}' key"))
CALIBRATION_CASES += [
    ("toml-table-with-only-a-name", "toml", "calib.toml", lambda t: t + '[cam_09]\nname = "cam09"\n',
     r"camera 'cam09' has no 'matrix' key"),
    ("toml-table-without-matrix-keeps-no-camera", "toml", "calib.toml",
     lambda t: re.sub(r"^matrix = .*$", "", t, flags=re.MULTILINE), r"camera 'cam00' has no 'matrix' key"),
    ("panoptic-camera-without-name", "panoptic", "calibration.json", _json(_del("name")),
     r"camera 'cameras\[0\]' has no 'name' key"),
    ("opencv-camera-without-T", "opencv", "extri.yml", lambda t: t.replace("T_cam00:", "X_cam00:"),
     r"camera 'cam00' has no 'T_cam00' key"),
    ("opencv-camera-without-rotation", "opencv", "extri.yml", lambda t: t.replace("Rot_cam00:", "X_cam00:"),
     r"camera 'cam00' has no 'R_cam00' or 'Rot_cam00' key"),
    ("opencv-camera-not-in-names", "opencv", "intri.yml", lambda t: t.replace('   - "cam00"\n', "", 1),
     r"camera 'cam00' has a 'K_cam00' key but is not in 'names'"),
]
for _fmt, (_cut, _what) in _TRUNCATE.items():
    CALIBRATION_CASES += [
        (f"{_fmt}-truncated", _fmt, _TARGET[_fmt], _cut, _what),
        (f"{_fmt}-empty", _fmt, _TARGET[_fmt], lambda t: "", r"the file is empty"),
        (f"{_fmt}-non-utf8", _fmt, _TARGET[_fmt], non_utf8, r"is not UTF-8 text"),
    ]


@pytest.mark.parametrize("fmt, target, edit, what", [c[1:] for c in CALIBRATION_CASES],
                         ids=[c[0] for c in CALIBRATION_CASES])
def test_calibration(tmp_path, fmt, target, edit, what):
    source = write_good_calibration(fmt, tmp_path / "calib")
    assert read_calibration(source).names == _good_names(fmt)  # the unedited file is fine
    bad = tmp_path / "calib" / target
    write(bad, edit(bad.read_text()))
    with input_error(bad, what):
        read_calibration(source)


@pytest.mark.parametrize("where", ["intri", "both"])
def test_calibration_opencv_names(tmp_path, where):
    """'names' is read from intri.yml, else from extri.yml; missing from both, it is an error."""
    folder = write_good_calibration("opencv", tmp_path / "calib")
    for f in ("intri.yml", "extri.yml") if where == "both" else ("intri.yml",):
        write(folder / f, (folder / f).read_text().replace("names:", "nomes:"))
    if where == "intri":
        assert read_calibration(folder).names == RIG.names
        return
    with input_error(folder / "intri.yml", r"missing key 'names' \(the list of camera names\)"):
        read_calibration(folder)


@pytest.mark.parametrize("fmt", ["toml", "opencv", "pmat", "4da", "voxelpose", "panoptic"])
def test_calibration_single_camera_is_read(tmp_path, fmt):
    """One camera is a valid calibration (the pipeline then makes no skeleton, see below)."""
    source = write_good_calibration(fmt, tmp_path / "calib", RIG[:1])
    assert len(read_calibration(source)) == 1


def test_calibration_opencv_pair_incomplete(tmp_path):
    folder = write_good_calibration("opencv", tmp_path / "calib")
    (folder / "extri.yml").unlink()
    with input_error(folder / "extri.yml", r"missing extri.yml next to intri.yml"):
        read_calibration(folder / "intri.yml")


@pytest.mark.parametrize("case", ["duplicate-names", "no-camera", "unknown-format", "unrecognised", "not-found",
                                  "two-candidates", "json-top-level-list"])
def test_calibration_rig_level(tmp_path, case):
    path = tmp_path / "calib.toml"
    text = write_calibration_toml(RIG, path).read_text()
    fmt = None
    if case == "duplicate-names":
        write(path, text.replace('name = "cam01"', 'name = "cam00"'))
        what = r"camera names must be unique; repeated: \['cam00'\]"
    elif case == "no-camera":
        write(path, "[metadata]\nadjusted = false\n")
        what = r"holds no camera"
    elif case == "unknown-format":
        fmt, what = "yaml2", r"unknown calibration format 'yaml2'"
    elif case == "unrecognised":
        path = write(tmp_path / "calib.txt", "hello, calibration\n")
        what = r"cannot recognise the calibration format"
    elif case == "not-found":
        path, what = tmp_path / "nope.toml", r"calibration not found"
    elif case == "json-top-level-list":
        path = write(tmp_path / "calibration.json", "[1, 2]")
        what = r"JSON calibration of unknown layout: .*got list"
    else:
        write(tmp_path / "other.toml", text)
        path, what = tmp_path, r"several candidate files"
    with input_error(path, what):
        read_calibration(path, format=fmt)


# ================================================================================================
# OpenPose JSON
# ================================================================================================

def op_person(n: int = 25, conf: float = 0.8, value: float | None = None) -> dict:
    kp = np.column_stack([100.0 + 10 * np.arange(n), 200.0 + 5 * np.arange(n), np.full(n, conf)])
    if value is not None:
        kp[:, :2] = value
    return {"person_id": [-1], "pose_keypoints_2d": kp.ravel().tolist()}


def op_tree(root: Path, rig: Rig = RIG, frames=(0, 1), people=lambda cam, frame: [op_person()]) -> Path:
    for cam in rig.names:
        for f in frames:
            write(root / f"{cam}_json" / f"{cam}.{f:06d}.json", json.dumps({"version": 1.3, "people": people(cam, f)}))
    return root


def _op_doc(*people) -> str:
    return json.dumps({"version": 1.3, "people": list(people)})


_GOOD_OP = _op_doc(op_person())
OPENPOSE_FILE_CASES = [
    ("empty", "", r"the file is empty"),
    ("whitespace", " \n", r"the file is empty"),
    ("non-utf8", non_utf8(_GOOD_OP), r"is not UTF-8 text"),
    ("truncated", _GOOD_OP[: len(_GOOD_OP) // 2], r"truncated JSON"),
    ("invalid-json", "{people: []}", r"invalid JSON"),
    ("top-level-list", "[]", r"missing key 'people'"),
    ("missing-people", '{"version": 1.3}', r"missing key 'people'"),
    ("people-not-list", '{"people": {}}', r"'people' must be a list"),
    ("missing-keypoints", '{"people": [{"person_id": [-1]}]}', r"person 0 has no 'pose_keypoints_2d'"),
    ("keypoints-not-list", '{"people": [{"pose_keypoints_2d": "abc"}]}', r"'pose_keypoints_2d' must be a list"),
    ("keypoints-strings", json.dumps({"people": [{"pose_keypoints_2d": ["1"] * 75}]}), r"holds a non-number '1'"),
    ("keypoints-null", json.dumps({"people": [{"pose_keypoints_2d": [None] * 75}]}), r"holds a non-number None"),
    ("keypoints-bool", json.dumps({"people": [{"pose_keypoints_2d": [True] * 75}]}), r"holds a non-number True"),
    ("not-multiple-of-3", json.dumps({"people": [{"pose_keypoints_2d": [1.0] * 74}]}), r"74 values, not a multiple of 3"),
    ("nan", _op_doc(op_person(value=float("nan"))), r"NaN or infinite"),
    ("infinity", _op_doc(op_person(value=float("inf"))), r"NaN or infinite"),
    ("huge-integer", _GOOD_OP.replace("100.0", HUGE_INT, 1), r"too large for a float"),
    ("negative-confidence", _op_doc(op_person(conf=-0.1)), r"confidences must lie in \[0, 1.5\]; got -0.1"),
    ("confidence-above-1.5", _op_doc(op_person(conf=1.6)), r"confidences must lie in \[0, 1.5\]; got 1.6"),
    ("keypoint-count-19", _op_doc(op_person(19)), r"person 0 has 19 keypoints; body25 expects 25"),
    ("keypoint-count-17", _op_doc(op_person(), op_person(17)), r"person 1 has 17 keypoints; body25 expects 25"),
]


@pytest.mark.parametrize("content, what", [c[1:] for c in OPENPOSE_FILE_CASES], ids=[c[0] for c in OPENPOSE_FILE_CASES])
def test_openpose_file(tmp_path, content, what):
    root = op_tree(tmp_path / "pose")
    bad = write(root / "cam01_json" / "cam01.000001.json", content)
    seq = read_openpose(root, RIG)  # frame 0 guesses body25; frame 1 is read lazily
    assert seq[0].poses[1].shape == (1, 25, 3)
    with input_error(bad, what):
        seq[1]


@pytest.mark.parametrize("conf", [1.2, 1.5])
def test_openpose_confidence_up_to_1_5_is_accepted(tmp_path, conf):
    """OpenPose documents confidences slightly above 1; [0, 1.5] is read as is."""
    root = op_tree(tmp_path / "pose", people=lambda cam, f: [op_person(conf=conf)])
    poses = read_openpose(root, RIG)[1].poses
    assert all(np.all(p[..., 2] == conf) for p in poses)


def test_openpose_count_matching_no_skeleton(tmp_path):
    root = op_tree(tmp_path / "pose", people=lambda cam, f: [op_person(19)])
    with input_error(root / "cam00_json" / "cam00.000000.json",
                     r"19 keypoints per person match no known skeleton.*pass the skeleton"):
        read_openpose(root, RIG)


def test_openpose_count_other_than_given_skeleton(tmp_path):
    root = op_tree(tmp_path / "pose")
    seq = read_openpose(root, RIG, skeleton="coco17")
    with input_error(root / "cam00_json" / "cam00.000000.json", r"person 0 has 25 keypoints; coco17 expects 17"):
        seq[0]


@pytest.mark.parametrize("case", ["folder-matches-no-camera", "ambiguous-folders", "no-frame-number",
                                  "folder-without-json", "root-is-a-file", "no-subfolder", "unknown-skeleton"])
def test_openpose_layout(tmp_path, case):
    root = op_tree(tmp_path / "pose")
    skeleton, path = None, root  # path: the one the error names (root unless said)
    if case == "folder-matches-no-camera":
        write(root / "cam07_json" / "cam07.000000.json", _GOOD_OP)
        what = r"folder 'cam07_json' matches no camera of the calibration; cameras: \['cam00', 'cam01', 'cam02'\]"
    elif case == "ambiguous-folders":
        write(root / "cam1" / "cam1.000000.json", _GOOD_OP)
        what = r"ambiguous folders: \['cam01_json', 'cam1'\] all match camera 'cam01'"
    elif case == "no-frame-number":
        path = write(root / "cam01_json" / "keypoints.json", _GOOD_OP)
        what = r"no frame number in the file name"
    elif case == "folder-without-json":
        for f in (root / "cam01_json").iterdir():
            f.unlink()
        path, what = root / "cam01_json", r"no OpenPose JSON files in the camera folder"
    elif case == "root-is-a-file":
        root = path = write(tmp_path / "pose.json", _GOOD_OP)
        what = r"expected a folder .* got a file"
    elif case == "no-subfolder":
        root = path = tmp_path / "empty"
        path.mkdir()
        what = r"no camera subfolders"
    else:
        skeleton, what = "body26", r"unknown skeleton 'body26'"
    with input_error(path, what):
        read_openpose(root, RIG, skeleton)


def test_openpose_camera_without_folder_is_left_out(tmp_path, caplog):
    root = op_tree(tmp_path / "pose", rig=RIG[:2])
    with caplog.at_level(logging.INFO, logger="skeletrack.io"):
        seq = read_openpose(root, RIG)
    assert seq.rig.names == ("cam00", "cam01")
    assert "1 cameras have no detection folder and are left out: ['cam02']" in caplog.text
    assert [p.shape for p in seq[0].poses] == [(1, 25, 3), (1, 25, 3)]


def test_openpose_frames_missing_in_some_cameras(tmp_path, caplog):
    root = op_tree(tmp_path / "pose", frames=(0, 1, 2))
    (root / "cam01_json" / "cam01.000001.json").unlink()
    (root / "cam02_json" / "cam02.000000.json").unlink()
    (root / "cam02_json" / "cam02.000002.json").unlink()
    with caplog.at_level(logging.INFO, logger="skeletrack.io"):
        seq = read_openpose(root, RIG)
    assert seq.frames == [0, 1, 2]
    assert [[len(p) for p in seq[f].poses] for f in seq.frames] == [[1, 1, 0], [1, 0, 1], [1, 1, 0]]
    assert "camera cam01: no file for 1 of 3 frames (first: 1)" in caplog.text
    assert "camera cam02: no file for 2 of 3 frames (first: 0)" in caplog.text


def test_openpose_nobody_and_empty_person(tmp_path):
    people = {0: [], 1: [op_person(), {"person_id": [-1], "pose_keypoints_2d": []}]}
    root = op_tree(tmp_path / "pose", people=lambda cam, f: people[f])
    seq = read_openpose(root, RIG)
    assert all(p.shape == (0, 25, 3) for p in seq[0].poses)
    p = seq[1].poses[0]
    assert p.shape == (2, 25, 3) and np.all(np.isnan(p[1, :, :2])) and np.all(p[1, :, 2] == 0)


def test_openpose_file_with_100_people(tmp_path):
    root = op_tree(tmp_path / "pose", people=lambda cam, f: [op_person() for _ in range(100)])
    assert [p.shape for p in read_openpose(root, RIG)[1].poses] == [(100, 25, 3)] * 3


def test_openpose_single_camera(tmp_path, caplog):
    root = op_tree(tmp_path / "pose", rig=RIG[1:2])
    with caplog.at_level(logging.INFO, logger="skeletrack.io"):
        seq = read_openpose(root, RIG)
    assert seq.rig.names == ("cam01",) and [p.shape for p in seq[0].poses] == [(1, 25, 3)]
    assert "2 cameras have no detection folder and are left out: ['cam00', 'cam02']" in caplog.text


def test_openpose_far_outside_the_image_is_read_as_is(tmp_path):
    """The reader does not clip: coordinates are the detector's; the pipeline copes (below)."""
    root = op_tree(tmp_path / "pose", people=lambda cam, f: [op_person(value=-1e7)])
    assert np.all(read_openpose(root, RIG)[0].poses[0][..., :2] == -1e7)


# ================================================================================================
# COCO-keypoint JSON (mmpose, rtmlib), both layouts
# ================================================================================================

def coco_inst(n: int = 17, score: float = 0.8, value: float | None = None, **extra) -> dict:
    kp = np.column_stack([100.0 + 10 * np.arange(n), 200.0 + 5 * np.arange(n), np.full(n, score)])
    if value is not None:
        kp[:, :2] = value
    return {"keypoints": kp.ravel().tolist(), "score": 0.9, "category_id": 1, **extra}


def coco_tree(root: Path, layout: str, instances=lambda cam, f: [coco_inst()], frames=(0, 1)) -> Path:
    for cam in RIG.names:
        if layout == "file":
            write(root / f"{cam}.json",
                  json.dumps([dict(i, image_id=f) for f in frames for i in instances(cam, f)]))
        else:
            for f in frames:
                write(root / cam / f"{f:06d}.json", json.dumps(instances(cam, f)))
    return root


def _coco_doc(layout: str, *instances) -> str:
    """One camera's bad content: the whole sequence (file layout) or frame 1 (per-frame layout)."""
    if layout == "file":
        return json.dumps([dict(i, image_id=1) for i in instances])
    return json.dumps(list(instances))


COCO_CASES = [
    ("empty", lambda lay: "", r"the file is empty"),
    ("non-utf8", lambda lay: non_utf8(_coco_doc(lay, coco_inst())), r"is not UTF-8 text"),
    ("truncated", lambda lay: _coco_doc(lay, coco_inst())[:200], r"truncated JSON"),
    ("wrong-top-level", lambda lay: "5", r"got int"),
    ("instance-not-object", lambda lay: '[["x"]]' if lay == "file" else '["x"]', r"instance 0: must be an object"),
    ("missing-keypoints", lambda lay: _coco_doc(lay, {"score": 1.0}),
     r"COCO keypoint result with 'keypoints'|missing key 'keypoints'"),
    ("keypoints-not-list", lambda lay: _coco_doc(lay, {"keypoints": "abc"}), r"'keypoints' must be a list"),
    ("keypoints-strings", lambda lay: _coco_doc(lay, {"keypoints": ["a"] * 51}), r"'keypoints' must hold numbers"),
    ("keypoints-null", lambda lay: _coco_doc(lay, {"keypoints": [None] * 51}), r"must hold numbers; found None"),
    ("missing-scores", lambda lay: _coco_doc(lay, {"keypoints": [[1.0, 2.0]] * 17}), r"missing key 'keypoint_scores'"),
    ("scores-count", lambda lay: _coco_doc(lay, {"keypoints": [[1.0, 2.0]] * 17, "keypoint_scores": [0.5] * 16}),
     r"17 keypoints but 16 'keypoint_scores'"),
    ("nan", lambda lay: _coco_doc(lay, coco_inst(value=float("nan"))), r"keypoints hold NaN or infinite"),
    ("infinity", lambda lay: _coco_doc(lay, coco_inst(value=float("inf"))), r"keypoints hold NaN or infinite"),
    ("huge-integer", lambda lay: _coco_doc(lay, coco_inst()).replace("100.0", HUGE_INT, 1), r"too large for a float"),
    ("negative-score", lambda lay: _coco_doc(lay, coco_inst(score=-0.1)), r"scores must lie in \[0, 1.5\]; got -0.1"),
    ("score-above-1.5", lambda lay: _coco_doc(lay, coco_inst(score=1.6)), r"scores must lie in \[0, 1.5\]; got 1.6"),
    ("visibility-flags", lambda lay: _coco_doc(lay, coco_inst(score=2.0)), r"visibility flags, not detector scores"),
    ("keypoint-count", lambda lay: _coco_doc(lay, coco_inst(19)), r"19 keypoints; coco17 expects 17"),
]


@pytest.mark.parametrize("layout", ["file", "frames"])
@pytest.mark.parametrize("content, what", [c[1:] for c in COCO_CASES], ids=[c[0] for c in COCO_CASES])
def test_coco(tmp_path, layout, content, what):
    root = coco_tree(tmp_path / "pred", layout)
    bad = write(root / "cam01.json" if layout == "file" else root / "cam01" / "000001.json", content(layout))
    with input_error(bad, what):
        seq = read_coco(root, RIG, skeleton="coco17")  # whole-sequence files are checked here
        [seq[f] for f in seq.frames]  # per-frame files when read


@pytest.mark.parametrize("score", [1.2, 1.5])
def test_coco_scores_up_to_1_5_are_accepted(tmp_path, score):
    """read_coco documents scores in [0, 1.5] (OpenPose-style detectors exceed 1 slightly)."""
    root = coco_tree(tmp_path / "pred", "file", instances=lambda cam, f: [coco_inst(score=score)])
    seq = read_coco(root, RIG)
    assert seq.skeleton.name == "coco17"
    assert np.all(seq[1].poses[2][..., 2] == score)


def test_coco_count_matching_no_skeleton(tmp_path):
    root = coco_tree(tmp_path / "pred", "file", instances=lambda cam, f: [coco_inst(19)])
    with input_error(root / "cam00.json", r"19 keypoints per person match no known skeleton"):
        read_coco(root, RIG)


def test_coco_25_keypoints_that_tell_no_layout_are_read_with_a_warning(tmp_path, caplog):
    """Points on a line fit BODY_25 and BODY_25B alike: never silent (tests/test_io_layout.py has the rest)."""
    root = coco_tree(tmp_path / "pred", "file", instances=lambda cam, f: [coco_inst(25)])
    with caplog.at_level(logging.WARNING):
        assert read_coco(root, RIG).skeleton.name == "body25"
    assert "25 keypoints per person fit body25 or body25b and the poses do not tell which" in caplog.text


def test_coco_sequence_entry_without_frame_key(tmp_path):
    root = coco_tree(tmp_path / "pred", "file")
    bad = write(root / "cam02.json", json.dumps([dict(coco_inst(), image_id=0), coco_inst()]))
    with input_error(bad, r"entry 1 has no frame key"):
        read_coco(root, RIG)


def test_coco_frames_missing_and_nobody(tmp_path, caplog):
    root = coco_tree(tmp_path / "pred", "frames", frames=(0, 1, 2),
                     instances=lambda cam, f: [] if f == 2 else [coco_inst()])
    (root / "cam01" / "000001.json").unlink()
    with caplog.at_level(logging.INFO, logger="skeletrack.io"):
        seq = read_coco(root, RIG, skeleton="coco17")
    assert "camera cam01: no detections for 1 of 3 frames (first: 1)" in caplog.text
    assert [[len(p) for p in seq[f].poses] for f in seq.frames] == [[1, 1, 1], [1, 0, 1], [0, 0, 0]]


def test_coco_camera_without_file_is_left_out(tmp_path, caplog):
    root = coco_tree(tmp_path / "pred", "file")
    (root / "cam02.json").unlink()
    with caplog.at_level(logging.INFO, logger="skeletrack.io"):
        seq = read_coco(root, RIG)
    assert seq.rig.names == ("cam00", "cam01")
    assert "1 cameras have no detections and are left out: ['cam02']" in caplog.text


def test_coco_far_outside_the_image_is_read_as_is(tmp_path):
    root = coco_tree(tmp_path / "pred", "file", instances=lambda cam, f: [coco_inst(value=-1e7)])
    assert np.all(read_coco(root, RIG)[0].poses[0][..., :2] == -1e7)


def test_coco_camera_matching_no_file(tmp_path):
    root = coco_tree(tmp_path / "pred", "file")
    write(root / "side.json", (root / "cam00.json").read_text())
    with input_error(root, r"file 'side' matches no camera of the calibration"):
        read_coco(root, RIG)


# ================================================================================================
# VoxelPose pickles
# ================================================================================================

def vp_pred(score: float = 0.8, value: float | None = None) -> dict:
    kp = np.column_stack([100.0 + 10 * np.arange(17), 200.0 + 5 * np.arange(17), np.full(17, score)])
    if value is not None:
        kp[:, :2] = value
    return {"pred": kp}


class _Evil:
    def __reduce__(self):
        import os
        return (os.system, ("echo owned",))


_GOOD_VP = {f"{cam}_{f}": [vp_pred()] for cam in RIG.names for f in (0, 1)}
VOXELPOSE_CASES = [
    ("empty", b"", r"the file is empty"),
    ("truncated", pickle.dumps(_GOOD_VP, protocol=2)[:100], r"cannot unpickle the file .*truncated"),
    ("not-a-pickle", b"\x80\x02 this is text", r"cannot unpickle the file"),
    ("unsafe", pickle.dumps({"cam00_0": _Evil()}), r"refusing to load .*system.*pickles can run code"),
    ("not-a-dict", pickle.dumps([1, 2]), r"expected a dict keyed '<camera>_<frame>'; got list"),
    ("bad-key", pickle.dumps({"cam00": []}), r"key 'cam00' is not of the form '<camera>_<frame>'"),
    ("value-not-list", pickle.dumps({"cam00_0": 5}), r"\['cam00_0'\] must be a list of detections"),
    ("missing-pred", pickle.dumps({"cam00_0": [{"x": 1}]}), r"\['cam00_0'\]\[0\] has no 'pred'"),
    ("wrong-shape", pickle.dumps({"cam00_0": [{"pred": np.zeros((25, 3))}]}), r"\['pred'\] must be 17x3; got 25x3"),
    ("strings", pickle.dumps({"cam00_0": [{"pred": [["a"] * 3] * 17}]}), r"\['pred'\] must hold numbers"),
    ("nan", pickle.dumps({"cam00_0": [vp_pred(value=np.nan)]}), r"\['pred'\] contains NaN or infinite"),
    ("infinity", pickle.dumps({"cam00_0": [vp_pred(value=np.inf)]}), r"\['pred'\] contains NaN or infinite"),
    ("huge-integer", pickle.dumps({"cam00_0": [{"pred": [[10 ** 400, 1, 1]] * 17}]}), r"too large for a float"),
    ("score-above-1.5", pickle.dumps({"cam00_0": [vp_pred(score=1.6)]}), r"confidences outside \[0, 1.5\]"),
    ("camera-matching-nothing", pickle.dumps({"cam07_0": [vp_pred()]}), r"camera key 'cam07' matches no camera"),
    ("no-key", pickle.dumps({}), r"the pickle holds no key"),
]


@pytest.mark.parametrize("content, what", [c[1:] for c in VOXELPOSE_CASES], ids=[c[0] for c in VOXELPOSE_CASES])
def test_voxelpose(tmp_path, content, what):
    bad = write(tmp_path / "pred.pkl", content)
    with input_error(bad, what):
        read_detections(bad, RIG)


def test_voxelpose_negative_scores_read_as_undetected(tmp_path, caplog):
    """Documented: HRNet's "no maximum" (negative score) is an undetected joint, logged."""
    pred = vp_pred()
    pred["pred"][:5, 2] = -1.0
    path = write(tmp_path / "pred.pkl", pickle.dumps({"cam00_0": [pred], "cam01_0": [vp_pred(score=1.2)]}))
    with caplog.at_level(logging.DEBUG, logger="skeletrack.io"):
        seq = read_voxelpose_pkl(path, RIG)
    assert "5 joints with negative scores read as undetected" in caplog.text
    poses = seq[0].poses[0][0]
    assert np.all(poses[:5, 2] == 0) and np.all(np.isnan(poses[:5, :2])) and np.all(poses[5:, 2] == 0.8)
    assert np.all(seq[0].poses[1][0][:, 2] == 1.2)  # up to 1.5 is a confidence


def test_voxelpose_empty_camera_key_matching_nothing_is_skipped(tmp_path, caplog):
    path = write(tmp_path / "pred.pkl", pickle.dumps({"cam07_0": [], "cam00_0": [vp_pred()], "cam01_0": []}))
    with caplog.at_level(logging.INFO, logger="skeletrack.io"):
        seq = read_voxelpose_pkl(path, RIG)
    assert "camera key 'cam07' matches no camera and holds no detection; skipped" in caplog.text
    assert "left out: ['cam02']" in caplog.text
    assert seq.rig.names == ("cam00", "cam01") and [len(p) for p in seq[0].poses] == [1, 0]


def test_voxelpose_frames_missing_in_some_cameras(tmp_path):
    """A '<camera>_<frame>' key absent for one camera is a camera that saw nobody at that frame."""
    data = {"cam00_0": [vp_pred()], "cam00_1": [vp_pred()], "cam01_1": [vp_pred(), vp_pred()], "cam02_0": []}
    seq = read_voxelpose_pkl(write(tmp_path / "pred.pkl", pickle.dumps(data)), RIG)
    assert seq.frames == [0, 1]
    assert [[len(p) for p in seq[f].poses] for f in seq.frames] == [[1, 0, 0], [1, 2, 0]]


def test_voxelpose_far_outside_the_image_is_read_as_is(tmp_path):
    path = write(tmp_path / "pred.pkl", pickle.dumps({"cam00_0": [vp_pred(value=-1e7)]}))
    assert np.all(read_voxelpose_pkl(path, RIG)[0].poses[0][..., :2] == -1e7)


def test_voxelpose_other_skeleton_asked(tmp_path):
    path = write(tmp_path / "pred.pkl", pickle.dumps(_GOOD_VP))
    with input_error(path, r"the voxelpose detections use the coco17 layout; skeleton='body25' was asked"):
        read_detections(path, RIG, skeleton="body25")


# ================================================================================================
# 4D Association bottom-up candidates
# ================================================================================================

def bu_frame(n: int = 1, score="0.5", xy="0.5") -> str:
    out = []
    for _ in range(25):
        out += [str(n), " ".join([str(xy)] * n), " ".join([str(xy)] * n), " ".join([str(score)] * n)]
    out += [" ".join(["1.0"] * (n * n)) for _ in BODY25_PAF_LIMBS]
    return "\n".join(out) + "\n"


_GOOD_BU = "4 1\n" + bu_frame()
BOTTOMUP_CASES = [
    ("empty", "", r"missing header"),
    ("non-utf8", b"4 1\n\xff\xfe" + bu_frame().encode(), r"not a finite number \(in frame 0\)"),
    ("truncated", _GOOD_BU[: len(_GOOD_BU) // 2], r"truncated: ran out of numbers in frame 0"),
    ("header", "4\n", r"missing header"),
    ("unsupported-skeleton", "3 1\n" + bu_frame(), r"unsupported skeleton type 3 \(COCO18\)"),
    ("negative-count", "4 1\n-1\n", r"candidate count of joint 0 in frame 0 is -1"),
    ("fractional-count", "4 1\n1.5\n", r"candidate count of joint 0 in frame 0 is 1.5"),
    ("strings", "4 1\n" + bu_frame(xy="abc"), r"'abc', not a finite number"),
    ("nan", "4 1\n" + bu_frame(xy="nan"), r"'nan', not a finite number"),
    ("infinity", "4 1\n" + bu_frame(score="inf"), r"'inf', not a finite number"),
    ("score-above-1.5", "4 1\n" + bu_frame(score="1.6"), r"candidate scores must lie in \[0, 1.5\]"),
    ("negative-score", "4 1\n" + bu_frame(score="-0.5"), r"candidate scores must lie in \[0, 1.5\]"),
    ("fewer-frames", "4 2\n" + bu_frame(), r"the header says 2 frames but the file ends after 1"),
    ("extra-numbers", _GOOD_BU + "1 2 3\n", r"3 more numbers follow frame 0"),
]


@pytest.mark.parametrize("content, what", [c[1:] for c in BOTTOMUP_CASES], ids=[c[0] for c in BOTTOMUP_CASES])
def test_bottomup(tmp_path, content, what):
    write(tmp_path / "detection" / "0.txt", _GOOD_BU)
    bad = write(tmp_path / "detection" / "1.txt", content)
    with input_error(bad, what):
        read_bottomup(tmp_path / "detection", RIG)


@pytest.mark.parametrize("case", ["camera-without-size", "file-matching-no-camera", "frame-counts-disagree"])
def test_bottomup_layout(tmp_path, case):
    folder = tmp_path / "detection"
    write(folder / "0.txt", _GOOD_BU)
    rig = RIG
    if case == "camera-without-size":
        rig = Rig([Camera(c.name, c.K, c.R, c.t) for c in RIG])
        path, what = folder / "0.txt", r"camera 'cam00' has no image size"
    elif case == "file-matching-no-camera":
        path, what = write(folder / "7.txt", _GOOD_BU), r"no camera of the rig .* matches camera number 7"
    else:
        write(folder / "1.txt", "4 2\n" + bu_frame() + bu_frame())
        path, what = folder, r"the files disagree on the number of frames \(0.txt: 1, 1.txt: 2\)"
    with input_error(path, what):
        read_bottomup(folder, rig)


def test_bottomup_far_outside_the_image_is_read_as_is(tmp_path):
    """Normalised coordinates far outside [0, 1] are scaled to pixels like any other."""
    write(tmp_path / "detection" / "0.txt", "4 1\n" + bu_frame(xy="-1000"))
    write(tmp_path / "detection" / "1.txt", _GOOD_BU)
    xy = read_bottomup(tmp_path / "detection", RIG)[0].poses[0][..., :2]
    assert np.all(xy == -1000 * (np.array(RIG[0].size) - 1.0))  # x (width - 1), y (height - 1)


def test_bottomup_nobody_and_camera_without_file(tmp_path, caplog):
    write(tmp_path / "detection" / "0.txt", "4 1\n" + bu_frame(n=0))
    write(tmp_path / "detection" / "1.txt", _GOOD_BU)
    with caplog.at_level(logging.INFO, logger="skeletrack.io"):
        seq = read_detections(tmp_path / "detection", RIG)
    assert "no detection file for cameras ['cam02']; leaving them out" in caplog.text
    assert seq.rig.names == ("cam00", "cam01") and [p.shape for p in seq[0].poses] == [(0, 25, 3), (1, 25, 3)]


# ================================================================================================
# Shelf ground truth
# ================================================================================================

_SHELF_PERSON = "0 " + " ".join(["0.5"] * 45 + ["1"] * 15)
SHELF_CASES = [
    ("empty", "", r"header must be '15 <frame count>'"),
    ("non-utf8", b"15 1\n1\n\xff " + _SHELF_PERSON.encode(), r"non-numeric token"),
    ("truncated", f"15 2\n1\n{_SHELF_PERSON}\n", r"truncated: the header says 2 frames, the file ends in frame 1"),
    ("truncated-person", f"15 1\n1\n{_SHELF_PERSON[:50]}\n", r"truncated: ran out of numbers in frame 0"),
    ("header", "14 1\n0\n", r"header must be '15 <frame count>'.*got '14 1'"),
    ("strings", f"15 1\n1\nabc {_SHELF_PERSON}", r"non-numeric token 'abc'"),
    ("nan", f"15 1\n1\n{_SHELF_PERSON.replace('0.5', 'nan', 1)}\n", r"'nan', not a finite number"),
    ("infinity", f"15 1\n1\n{_SHELF_PERSON.replace('0.5', 'inf', 1)}\n", r"'inf', not a finite number"),
    ("repeated-id", f"15 1\n2\n{_SHELF_PERSON}\n{_SHELF_PERSON}\n", r"frame 0: repeated person id"),
    ("negative-id", f"15 1\n1\n-1 {_SHELF_PERSON[2:]}\n", r"person ids must be non-negative integers"),
    ("fractional-count", "15 1\n0.5\n", r"person count 0.5 is not a non-negative integer"),
    ("extra-numbers", "15 1\n0\n5\n", r"1 more numbers follow"),
]


@pytest.mark.parametrize("content, what", [c[1:] for c in SHELF_CASES], ids=[c[0] for c in SHELF_CASES])
def test_shelf_gt(tmp_path, content, what):
    bad = write(tmp_path / "gt.txt", content)
    with input_error(bad, what):
        read_shelf_gt(bad)


def test_shelf_gt_frame_with_nobody(tmp_path):
    truth = read_shelf_gt(write(tmp_path / "gt.txt", f"15 2\n0\n1\n{_SHELF_PERSON}\n"))
    assert len(truth) == 2 and truth.person_frames() == 1 and truth.joints[0].shape == (0, 14, 3)


@pytest.mark.parametrize("case", ["missing", "empty", "not-matlab", "no-actor3D", "actor3D-not-cells"])
def test_shelf_actors_mat(tmp_path, case):
    from scipy.io import savemat

    path = tmp_path / "actorsGT.mat"
    if case == "missing":
        what = r"no such file"
    elif case == "empty":
        write(path, b"")
        what = r"not a readable MATLAB file"
    elif case == "not-matlab":
        write(path, b"\xff" * 256)
        what = r"not a readable MATLAB file"
    elif case == "no-actor3D":
        savemat(path, {"foo": np.zeros(3)})
        what = r"no 'actor3D' variable \(found \['foo'\]\)"
    else:
        savemat(path, {"actor3D": np.zeros(3)})
        what = r"'actor3D' must be a 1 x P cell array"
    with input_error(path, what):
        read_actors_gt_mat(path)


# ================================================================================================
# Reconstruction files (OUT.json, truth.json)
# ================================================================================================

def _good_reconstruction(tmp_path: Path) -> dict:
    pts = np.arange(2 * 17 * 3, dtype=float).reshape(2, 17, 3) / 10
    pts[0, 3] = np.nan
    rec = Reconstruction(get_skeleton("coco17"), ("a", "b"), [0, 1], [Track(3, np.array([0, 1]), pts)],
                         np.array([[0, 0, 0, 3], [1, 1, 0, -1]]), fps=25.0, swapped=np.array([1, 0], np.uint8))
    return json.loads(write_reconstruction(rec, tmp_path / "good.json").read_text())


def _edit(fn):
    def apply(doc):
        fn(doc)
        return json.dumps(doc)
    return apply


def _joint(value):
    return _edit(lambda d: d["tracks"][0]["joints"][0].__setitem__(0, value))


RECONSTRUCTION_CASES = [
    ("empty", lambda d: "", r"the file is empty"),
    ("non-utf8", lambda d: non_utf8(json.dumps(d)), r"is not UTF-8 text"),
    ("truncated", lambda d: json.dumps(d)[:300], r"truncated JSON"),
    ("not-an-object", lambda d: "[1]", r"expected a JSON object"),
    ("other-schema", _edit(lambda d: d.__setitem__("schema", "x/1")), r"schema must be 'skeletrack.reconstruction/1'"),
    ("missing-skeleton", _edit(lambda d: d.pop("skeleton")), r"missing key 'skeleton'"),
    ("unknown-skeleton", _edit(lambda d: d["skeleton"].__setitem__("name", "foo")), r"unknown skeleton 'foo'"),
    ("skeleton-name-type", _edit(lambda d: d["skeleton"].__setitem__("name", 5)),
     r"^skeleton.'name' must be a str; got int$"),
    ("missing-tracks", _edit(lambda d: d.pop("tracks")), r"missing key 'tracks'"),
    ("tracks-not-list", _edit(lambda d: d.__setitem__("tracks", {})), r"'tracks' must be a list"),
    ("frames-strings", _edit(lambda d: d.__setitem__("frames", ["a"])), r"'frames' must list integer frame numbers"),
    ("frames-null", _edit(lambda d: d.__setitem__("frames", [None])), r"'frames' must list integer frame numbers"),
    ("frames-fractional", _edit(lambda d: d.__setitem__("frames", [0, 1.5])), r"found 1.5"),
    ("track-frames-strings", _edit(lambda d: d["tracks"][0].__setitem__("frames", ["a", "b"])),
     r"tracks\[0\].'frames' must list integer frame numbers"),
    ("track-frames-nested", _edit(lambda d: d["tracks"][0].__setitem__("frames", [[0], [1]])), r"found \[0\]"),
    ("track-frames-huge", _edit(lambda d: d["tracks"][0].__setitem__("frames", [10 ** 30, 1])),
     r"must list integer frame numbers"),
    ("track-id-bool", _edit(lambda d: d["tracks"][0].__setitem__("id", True)), r"'id' must be an integer; got True"),
    ("track-id-string", _edit(lambda d: d["tracks"][0].__setitem__("id", "7")), r"'id' must be a int; got str"),
    ("joint-nan", _joint([float("nan"), 0, 0]), r"joints\[0\]\[0\] must be \[x, y, z\] \(finite numbers\) or null"),
    ("joint-infinity", _joint([0, float("inf"), 0]), r"joints\[0\]\[0\] must be \[x, y, z\] \(finite numbers\)"),
    ("joint-bool", _joint([True, 0, 0]), r"joints\[0\]\[0\] must be \[x, y, z\]"),
    ("joint-string", _joint(["a", 0, 0]), r"joints\[0\]\[0\] must be \[x, y, z\]"),
    ("joint-count", _edit(lambda d: d["tracks"][0]["joints"][0].pop()), r"joints\[0\] must list 17 joints for coco17"),
    ("joints-frames-mismatch", _edit(lambda d: d["tracks"][0]["joints"].pop()), r"joints has 1 frames; frames has 2"),
    ("assignment-unknown-camera", _edit(lambda d: d["assignments"][0].__setitem__("camera", "zz")),
     r"assignments\[0\] names camera 'zz', which is not in 'cameras'"),
    ("assignment-camera-list", _edit(lambda d: d["assignments"][0].__setitem__("camera", ["a"])),
     r"assignments\[0\] names camera \['a'\]"),
    ("assignment-fractional", _edit(lambda d: d["assignments"][0].__setitem__("frame", 1.7)),
     r"assignments\[0\] needs integer 'frame', 'detection' and 'track'"),
    ("assignment-missing-detection", _edit(lambda d: d["assignments"][0].pop("detection")),
     r"assignments\[0\] needs integer 'frame', 'detection'"),
    ("assignment-swapped-unknown", _edit(lambda d: d["assignments"][0].__setitem__("swapped", ["heads"])),
     r"swapped must list some of \['arms', 'legs'\]"),
    ("assignment-swapped-nested", _edit(lambda d: d["assignments"][0].__setitem__("swapped", [["arms"]])),
     r"swapped must list some of"),
    ("fps-string", _edit(lambda d: d.__setitem__("fps", "25")), r"'fps' must be a positive number"),
    ("fps-nan", _edit(lambda d: d.__setitem__("fps", float("nan"))), r"'fps' must be a positive number"),
    ("fps-negative", _edit(lambda d: d.__setitem__("fps", -25)), r"'fps' must be a positive number"),
]


@pytest.mark.parametrize("edit, what", [c[1:] for c in RECONSTRUCTION_CASES], ids=[c[0] for c in RECONSTRUCTION_CASES])
def test_reconstruction_file(tmp_path, edit, what):
    doc = _good_reconstruction(tmp_path)
    assert read_reconstruction(tmp_path / "good.json").tracks[0].id == 3
    bad = write(tmp_path / "out.json", edit(doc))
    with input_error(bad, what):
        read_reconstruction(bad)


# ================================================================================================
# read_detections / detection_format
# ================================================================================================

@pytest.mark.parametrize("case", ["not-found", "unrecognised", "unknown-format", "unknown-skeleton"])
def test_read_detections_dispatch(tmp_path, case):
    root = op_tree(tmp_path / "pose")
    fmt = skeleton = None
    if case == "not-found":
        root, what = tmp_path / "nope", r"detections not found"
    elif case == "unrecognised":
        root = tmp_path / "notes"
        write(root / "cam00" / "readme.txt", "nothing here")
        what = r"cannot recognise the detection format"
    elif case == "unknown-format":
        fmt, what = "alphapose", r"unknown detection format 'alphapose'; known: openpose"
    else:
        skeleton, what = "body26", r"unknown skeleton 'body26'"
    with input_error(root, what):
        if case == "unrecognised":
            detection_format(root)
        read_detections(root, RIG, format=fmt, skeleton=skeleton)


# ================================================================================================
# The pipeline: in-memory input, degenerate rigs and crowds
# ================================================================================================

@pytest.fixture(scope="module")
def scene():
    return make_scene("clean", seed=0, frames=4)


def _frames(scene, edit=None, rig=None):
    """The scene's frames, each camera's poses passed through ``edit(c, poses)``."""
    out = []
    for f in scene.detections:
        out.append(FrameDetections(f.frame, tuple(p if edit is None else edit(c, p.copy())
                                                  for c, p in enumerate(f.poses))))
    return out


def _sequence(scene, frames, rig=None) -> DetectionSequence:
    """The frames as a sequence at the scene's frame rate (10 fps: too slow for the tracker's
    3-frame smoothing, so that the clean scene's skeletons stay exact)."""
    return DetectionSequence.from_frames(scene.rig if rig is None else rig, scene.skeleton, frames,
                                         fps=scene.detections.fps)


def _matched_error_m(points: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Per true person, the mean joint distance to the nearest skeleton, metres."""
    d = np.nanmean(np.linalg.norm(points[:, None] - truth[None], axis=-1), axis=-1)  # (K, P)
    return d.min(axis=0)


def _bad_poses(kind: str):
    def edit(c, p):
        if c != 1 or not len(p):
            return p
        if kind == "nan-confidence":
            p[0, 3, 2] = np.nan
        elif kind == "infinite-coordinate":
            p[0, 3, 0] = np.inf
        elif kind == "confidence-above-1.5":
            p[0, 3, 2] = 2.0
        elif kind == "negative-confidence":
            p[0, 3, 2] = -0.5
        elif kind == "wrong-joint-count":
            p = p[:, :17]
        elif kind == "strings":
            p = p.astype(str)
        return p
    return edit


@pytest.mark.parametrize("kind, what", [
    ("nan-confidence", r"frame 0: poses\[cam_02\] contains NaN confidences"),
    ("infinite-coordinate", r"frame 0: poses\[cam_02\] contains infinite values"),
    ("confidence-above-1.5", r"frame 0: poses\[cam_02\] has confidences outside \[0, 1.5\]"),
    ("negative-confidence", r"frame 0: poses\[cam_02\] has confidences outside \[0, 1.5\]"),
    ("wrong-joint-count", r"frame 0: poses\[cam_02\] must be \(D, 25, 3\); got \(3, 17, 3\)"),
    ("strings", r"frame 0: poses\[cam_02\] must be a \(D, 25, 3\) array of numbers"),
])
def test_detection_sequence_from_frames_checks_poses(scene, kind, what):
    with pytest.raises(ValueError, match=what):
        DetectionSequence.from_frames(scene.rig, scene.skeleton, _frames(scene, _bad_poses(kind)))


def test_detection_sequence_from_frames_camera_count(scene):
    frames = [FrameDetections(0, scene.detections[0].poses[:3])]
    with pytest.raises(ValueError, match=r"frame 0 has poses for 3 cameras; the rig has 4"):
        DetectionSequence.from_frames(scene.rig, scene.skeleton, frames)


@pytest.mark.parametrize("keypoints, what", [
    (np.ones((2, 17, 3)), r"keypoints must be \(D, 25, 3\); got \(2, 17, 3\)"),
    (np.ones((25, 3)), r"keypoints must be \(D, 25, 3\); got \(25, 3\)"),
    (np.full((1, 25, 3), np.inf), r"contains infinite values"),
    (np.full((1, 25, 3), np.nan), r"contains NaN confidences"),
    (np.full((1, 25, 3), -1.0), r"confidences outside \[0, 1.5\]"),
    (np.full((1, 25, 3), 1.6), r"confidences outside \[0, 1.5\]"),
    ([[["a"] * 3] * 25], r"must be a \(D, 25, 3\) array of numbers"),
    ([[[1, 2, 3]] * 25, [[1, 2]] * 25], r"must be a \(D, 25, 3\) array of numbers; got ragged rows"),
    (np.full((1, 25, 3), "0.5"), r"must be a \(D, 25, 3\) array of numbers; got dtype <U3"),
    ([[[None, 1.0, 1.0]] * 25], r"must be a \(D, 25, 3\) array of numbers; got dtype object"),
    (np.ones((1, 25, 3), dtype=bool), r"must be a \(D, 25, 3\) array of numbers; got dtype bool"),
], ids=["joints", "2d", "inf", "nan-confidence", "negative", "above-1.5", "strings", "ragged", "numeric-strings",
        "none", "bool"])
def test_check_keypoints_rejects(keypoints, what):
    with pytest.raises(ValueError, match=what):
        check_keypoints(keypoints, 25)


def test_check_keypoints_cleans_missing_joints():
    kp = np.array([[[0.0, 0.0, 0.9], [np.nan, 3.0, 0.9], [5.0, 6.0, 0.0], [7.0, 8.0, 1.5]]])
    out = check_keypoints(kp, 4)
    assert np.all(np.isnan(out[0, :3, :2])) and np.all(out[0, :3, 2] == 0) and out[0, 3].tolist() == [7, 8, 1.5]
    assert check_keypoints([], 4).shape == (0, 4, 3)


@pytest.mark.parametrize("edit, what", [
    (dict(K=np.zeros((3, 3))), r"K must be upper triangular with K\[2,2\] != 0"),
    (dict(K=np.diag([0.0, 1000, 1])), r"K is singular or has non-positive focal lengths"),
    (dict(R=np.diag([1.0, 2, 1])), r"R is not a rotation matrix"),
    (dict(R=np.diag([1.0, 1, -1])), r"R is not a rotation matrix .*det = -1"),
    (dict(t=[0, np.nan, 0]), r"t must be 3 finite values"),
    (dict(dist=[0.1, 0, 0]), r"distortion must have 0 or 4 or 5 or 8 finite values"),
    (dict(size=(-1, 10)), r"image size must be non-negative"),
], ids=["K-zero", "K-singular", "R-non-orthonormal", "R-reflection", "t-nan", "dist-count", "size"])
def test_camera_constructor_rejects(edit, what):
    args = dict(K=np.diag([1000.0, 1000, 1]), R=np.eye(3), t=[0, 0, 5], dist=(), size=(640, 480))
    args.update(edit)
    with pytest.raises(ValueError, match=r"camera 'c': " + what):
        Camera("c", **args)


def test_rig_constructor_rejects():
    with pytest.raises(ValueError, match="at least one camera"):
        Rig([])
    with pytest.raises(ValueError, match=r"repeated: \['cam00'\]"):
        Rig([RIG[0], RIG[0]])


# ----- reconstruct ---------------------------------------------------------------------------------

def test_reconstruct_frames_with_nobody(scene):
    empty = [FrameDetections(f, tuple(np.zeros((0, 25, 3)) for _ in scene.rig)) for f in scene.frames]
    rec = reconstruct(_sequence(scene, empty), NO_REFINE)
    assert rec.frames == scene.frames and rec.tracks == [] and rec.assignments.shape == (0, 4)


def test_reconstruct_single_camera_gives_no_skeleton(scene):
    """One view cannot fix a depth: every pose is kept, unassigned, and no skeleton is made."""
    frames = [FrameDetections(f.frame, f.poses[:1]) for f in scene.detections]
    rec = reconstruct(_sequence(scene, frames, scene.rig[:1]), NO_REFINE)
    assert rec.tracks == []
    assert len(rec.assignments) == sum(len(f.poses[0]) for f in frames)
    assert np.all(rec.assignments[:, 3] == -1)


@pytest.mark.parametrize("which", ["rig", "detections"])
def test_reconstruct_single_camera_warns_once(scene, caplog, which):
    """One camera, in the rig or the only one with detections: one WARNING says why the output is empty."""
    if which == "rig":
        seq = _sequence(scene, [FrameDetections(f.frame, f.poses[:1]) for f in scene.detections], scene.rig[:1])
    else:
        seq = _sequence(scene, _frames(scene, lambda c, p: p if c == 2 else p[:0]))
    with caplog.at_level(logging.INFO, logger="skeletrack"):
        rec = reconstruct(seq, NO_REFINE)
    assert rec.tracks == []
    warnings = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1 and warnings[0].name == "skeletrack.pipeline"
    assert "a single camera cannot triangulate: the output will be empty" in warnings[0].getMessage()
    assert (scene.rig.names[0] if which == "rig" else scene.rig.names[2]) in warnings[0].getMessage()


def test_reconstruct_several_cameras_do_not_warn(scene, caplog):
    with caplog.at_level(logging.WARNING, logger="skeletrack"):
        reconstruct(_sequence(scene, _frames(scene)), NO_REFINE)
    assert "single camera" not in caplog.text


def test_reconstruct_frames_absent_in_some_cameras(scene):
    """A camera without poses at a frame (no file) is a camera that saw nobody."""
    frames = _frames(scene, lambda c, p: p[:0] if c == 0 else p)
    rec = reconstruct(_sequence(scene, frames), NO_REFINE)
    assert len(rec.tracks) == 3 and not np.any(rec.assignments[:, 1] == 0)
    for f in scene.frames:
        _, pts = rec.frame_points(f)
        assert np.all(_matched_error_m(pts, scene.truth[f].points) < 0.01)


def _facing_away(cam: Camera) -> Camera:
    """The same camera centre, turned 180 degrees about its own y axis."""
    R = np.diag([-1.0, 1.0, -1.0]) @ cam.R
    return Camera(cam.name, cam.K, R, -R @ cam.center, cam.dist, cam.size)


def test_reconstruct_camera_facing_away_from_every_point(scene):
    rig = Rig([_facing_away(scene.rig[0])] + list(scene.rig[1:]))
    rec = reconstruct(_sequence(scene, list(scene.detections), rig), NO_REFINE)
    assert len(rec.tracks) == 3
    assert np.all(rec.assignments[rec.assignments[:, 1] == 0, 3] == -1)  # its poses fit nobody
    for tr in rec.tracks:
        X = tr.points[np.all(np.isfinite(tr.points), axis=-1)]
        assert not np.any(rig[0].in_front(X))
    for f in scene.frames:
        assert np.all(_matched_error_m(rec.frame_points(f)[1], scene.truth[f].points) < 0.01)


def test_reconstruct_every_camera_facing_away(scene):
    rig = Rig([_facing_away(c) for c in scene.rig])
    result = reconstruct_frame(rig, scene.skeleton, scene.detections[0])
    assert result.num_skeletons == 0 and all(np.all(lab == -1) for lab in result.labels)


def test_reconstruct_pose_far_outside_the_image(scene):
    """A pose 10^6 px outside every image matches nobody; the others are unaffected."""
    def edit(c, p):
        if c == 2:
            far = p[:1].copy()
            far[..., :2] = -1e6
            p = np.concatenate([p, far])
        return p
    rec = reconstruct(_sequence(scene, _frames(scene, edit)), NO_REFINE)
    assert len(rec.tracks) == 3
    far = (rec.assignments[:, 1] == 2) & (rec.assignments[:, 2] == 3)
    assert far.sum() == len(scene.frames) and np.all(rec.assignments[far, 3] == -1)
    for f in scene.frames:
        assert np.all(_matched_error_m(rec.frame_points(f)[1], scene.truth[f].points) < 0.01)


def _crowd(n_side: int = 10, spacing_m: float = 2.0, shift_m: float = 0.0) -> list[np.ndarray]:
    xs = (np.arange(n_side) - (n_side - 1) / 2) * spacing_m
    return [place(BODY25.reference_pose(), x + shift_m, y, 0.37 * i)
            for i, (x, y) in enumerate((x, y) for x in xs for y in xs)]


def _crowd_rig() -> Rig:
    angles = np.linspace(0, 2 * np.pi, 6, endpoint=False)
    return Rig(look_at(f"cam{i}", (16 * np.cos(a), 16 * np.sin(a), 9), (0, 0, 0.5), f=900.0)
               for i, a in enumerate(angles))


def _crowd_frame(rig: Rig, people: list[np.ndarray], frame: int = 0) -> FrameDetections:
    poses = []
    for c, kp in enumerate(project_all(rig, people)):
        kp[~rig[c].in_image(kp[..., :2])] = 0.0  # what a detector would not see
        poses.append(check_keypoints(kp, 25))
    return FrameDetections(frame, tuple(poses))


def test_frame_with_100_people():
    rig, people = _crowd_rig(), _crowd()
    result_frame = _crowd_frame(rig, people)
    result = reconstruct_frame(rig, BODY25, result_frame)
    assert result.num_skeletons == 100
    truth = np.stack(people)
    assert np.all(_matched_error_m(result.points, truth) < 1e-6)
    # every skeleton is a different person
    d = np.nanmean(np.linalg.norm(result.points[:, None] - truth[None], axis=-1), axis=-1)
    assert len(set(d.argmin(axis=1).tolist())) == 100
    # every pose with a joint in its image was given to one (a person wholly outside an image
    # leaves an empty pose there, which nobody can take)
    for poses, lab in zip(result_frame.poses, result.labels):
        seen = np.any(poses[..., 2] > 0, axis=1)
        assert np.all(lab[seen] >= 0) and np.all(lab[~seen] == -1)


def test_reconstruct_100_people_over_two_frames():
    rig = _crowd_rig()
    frames = [_crowd_frame(rig, _crowd(shift_m=0.02 * t), t) for t in range(2)]
    rec = reconstruct(DetectionSequence.from_frames(rig, BODY25, frames, fps=30.0), NO_REFINE)
    assert len(rec.tracks) == 100 and all(len(t) == 2 for t in rec.tracks)


# ----- reconstruct_frame -----------------------------------------------------------------------------

def test_reconstruct_frame_camera_count(scene):
    with pytest.raises(ValueError, match=r"frame 0 has poses for 3 cameras; the rig has 4"):
        reconstruct_frame(scene.rig, scene.skeleton, FrameDetections(0, scene.detections[0].poses[:3]))


def test_reconstruct_frame_nobody(scene):
    result = reconstruct_frame(scene.rig, scene.skeleton, FrameDetections(0, tuple(np.zeros((0, 25, 3)) for _ in scene.rig)))
    assert result.points.shape == (0, 25, 3) and result.status.shape == (0, 25)
    assert all(lab.shape == (0,) for lab in result.labels)


@pytest.mark.parametrize("kind", ["nan-confidence", "infinite-coordinate", "negative-confidence"])
def test_reconstruct_frame_unusable_joints_count_as_undetected(scene, kind):
    """reconstruct_frame does not check its input (DetectionSequence.from_frames and the readers
    do): a joint without a usable coordinate or confidence is not used, the others are."""
    frame = _frames(scene, lambda c, p: _whole_pose_bad(p, kind) if c == 1 else p)[0]
    result = reconstruct_frame(scene.rig, scene.skeleton, frame)
    assert result.num_skeletons == 3 and result.labels[1][0] == -1
    assert np.all(_matched_error_m(result.points, scene.truth[0].points) < 1e-6)


def _whole_pose_bad(p, kind):
    p[0, :, 2 if kind != "infinite-coordinate" else 0] = {"nan-confidence": np.nan, "negative-confidence": -1.0,
                                                           "infinite-coordinate": np.inf}[kind]
    return p


@pytest.mark.parametrize("kind", ["wrong-joint-count", "one-pose-2d"])
def test_reconstruct_frame_wrong_pose_shape(scene, kind):
    poses = list(scene.detections[0].poses)
    poses[1] = poses[1][:, :17] if kind == "wrong-joint-count" else poses[1][0]
    with pytest.raises(ValueError, match=r"cam_02.*\(D, 25, 3\)"):
        reconstruct_frame(scene.rig, scene.skeleton, FrameDetections(0, tuple(poses)))


# ----- triangulate_poses ---------------------------------------------------------------------------

def _one_person(rig: Rig) -> dict[int, np.ndarray]:
    X = place(BODY25.reference_pose(), 0.3, -0.2, 0.7)
    return dict(enumerate(kp[0] for kp in project_all(rig, [X])))


def test_triangulate_poses_views():
    rig = ring_rig(4)
    poses = _one_person(rig)
    assert np.all(triangulate_poses(rig, BODY25, poses).status == JointStatus.OK)
    one = triangulate_poses(rig, BODY25, {0: poses[0]})
    assert np.all(one.status == JointStatus.TOO_FEW_VIEWS) and np.all(np.isnan(one.points))
    none = triangulate_poses(rig, BODY25, {})
    assert np.all(none.status == JointStatus.NOT_DETECTED) and np.all(np.isnan(none.points))
    unusable = {0: np.full((25, 3), np.nan), 1: poses[1] * [1, 1, 0]}
    out = triangulate_poses(rig, BODY25, unusable)
    assert np.all(out.status == JointStatus.NOT_DETECTED) and np.all(np.isnan(out.points))


def test_triangulate_poses_wrong_shape():
    rig = ring_rig(4)
    with pytest.raises(ValueError, match=r"pose of camera cam01 must be \(25, 3\); got \(17, 3\)"):
        triangulate_poses(rig, BODY25, {1: np.ones((17, 3))})


def test_triangulate_poses_camera_index_out_of_range():
    rig = ring_rig(4)
    with pytest.raises(ValueError, match=r"camera index 7"):
        triangulate_poses(rig, BODY25, {0: _one_person(rig)[0], 7: _one_person(rig)[1]})


def _behind_camera_0() -> tuple[Rig, dict[int, np.ndarray]]:
    """Two views whose lines of sight meet behind camera 0 (camera 1 sees the point in front)."""
    c0 = ring_rig(2)[0]
    X = place(BODY25.reference_pose(), 0.3, -0.2, 0.7)
    behind = 2 * c0.center - X  # on camera 0's lines of sight through X's pixels, behind it
    assert not np.any(c0.in_front(behind))
    side = np.cross(c0.center - X.mean(axis=0), [0.0, 0.0, 1.0])
    cam1 = look_at("cam01", behind.mean(axis=0) + 4 * side / np.linalg.norm(side), behind.mean(axis=0))
    kp0 = np.column_stack([c0.project(X), np.ones(25)])
    kp1 = np.column_stack([cam1.project(behind), np.ones(25)])
    assert np.all(np.isfinite(kp0)) and np.all(np.isfinite(kp1))
    return Rig([c0, cam1]), {0: kp0, 1: kp1}


def test_triangulate_poses_point_behind_a_camera():
    """Rays whose lines meet behind one of the cameras: a failure status and NaN, not the point."""
    rig, poses = _behind_camera_0()
    out = triangulate_poses(rig, BODY25, poses)
    assert np.all(np.isin(out.status, [JointStatus.BEHIND_CAMERA, JointStatus.DEGENERATE, JointStatus.NO_CONSENSUS]))
    assert np.all(np.isnan(out.points)) and not np.any(out.inliers)


def test_triangulate_poses_point_behind_a_camera_status():
    rig, poses = _behind_camera_0()
    assert np.all(triangulate_poses(rig, BODY25, poses).status == JointStatus.BEHIND_CAMERA)


# ----- tracking ----------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def results(scene):
    return [reconstruct_frame(scene.rig, scene.skeleton, f) for f in scene.detections]


def test_track_degenerate_input(results):
    assert track([]) == ([], {})
    nobody = [dataclasses.replace(r, points=r.points[:0]) for r in results]
    assert track(nobody) == ([], {})
    unseen = [dataclasses.replace(r, points=np.full_like(r.points, np.nan)) for r in results]
    assert track(unseen)[0] == []
    tracks, _ = track(results[::-1])  # out of order: linked in frame order
    assert len(tracks) == 3 and all(t.frames.tolist() == [0, 1, 2, 3] for t in tracks)


def test_track_repeated_frame(results):
    with pytest.raises(ValueError, match=r"frame 0"):
        track([results[0], results[0], results[1]])


@pytest.mark.parametrize("fps", [0.0, -5.0, float("nan"), float("inf"), True, "30"])
def test_track_non_positive_fps(results, fps):
    with pytest.raises(ValueError, match=r"fps .*must be a positive, finite number of frames per second"):
        track(results, fps=fps)


# ----- refinement --------------------------------------------------------------------------------

def _problem(scene, **changes) -> TrackProblem:
    rig = scene.rig
    truth = np.stack([scene.truth[f].points[0] for f in scene.frames])
    obs = np.transpose(rig.project(truth, distort=False), (1, 2, 0, 3)).astype(np.float32)
    args = dict(track_id=0, frames=np.array(scene.frames), initial=truth + 0.01, obs_px=obs,
                obs_conf=np.ones(obs.shape[:-1], np.float32), K=np.stack([c.K for c in rig]), R=rig.rotations,
                t=rig.translations, bones=BODY25.bone_array, flip=BODY25.flip_index, fps=10.0)
    args.update(changes)
    return TrackProblem(**args)


def test_refine_track_degenerate_input(scene):
    truth = np.stack([scene.truth[f].points[0] for f in scene.frames])
    res = refine_track(_problem(scene))
    pts = res.points
    assert res.status == "converged" and np.max(np.linalg.norm(pts - truth, axis=-1)) < 0.005
    p = _problem(scene)
    empty = dataclasses.replace(p, frames=p.frames[:0], initial=p.initial[:0], obs_px=p.obs_px[:0],
                                obs_conf=p.obs_conf[:0])
    res = refine_track(empty)
    pts = res.points
    assert pts.shape == (0, 25, 3) and res.status == "converged"
    res = refine_track(dataclasses.replace(p, initial=np.full_like(p.initial, np.nan)))
    pts = res.points
    assert np.all(np.isnan(pts)) and res.variables == 0


def test_refine_track_without_observations_keeps_the_initial_joints(scene):
    p = _problem(scene, obs_conf=np.zeros((4, 25, 4), np.float32))
    res = refine_track(p, RefinementParams())
    pts = res.points
    assert np.max(np.linalg.norm(pts - p.initial, axis=-1)) < 1e-6


@pytest.mark.parametrize("case", ["frames-mismatch", "joints-mismatch", "zero-fps"])
def test_refine_track_inconsistent_problem(scene, case):
    p = _problem(scene)
    if case == "frames-mismatch":
        p = dataclasses.replace(p, initial=p.initial[:3])
    elif case == "joints-mismatch":
        p = dataclasses.replace(p, initial=p.initial[:, :17])
    else:
        p = dataclasses.replace(p, fps=0.0)
    with pytest.raises(ValueError, match=r"initial|obs_px|fps"):
        refine_track(p)


# ================================================================================================
# The command line: one line on stderr, exit 2, no traceback, no output file
# ================================================================================================

def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "skeletrack", *args], capture_output=True, text=True, timeout=120)


@pytest.fixture(scope="module")
def project(tmp_path_factory):
    """A small Pose2Sim-layout project: calibration/calib.toml and pose/<camera>_json/."""
    root = tmp_path_factory.mktemp("cli")
    write_calibration_toml(RIG, root / "calibration" / "calib.toml")
    op_tree(root / "pose", frames=(0, 1, 2))
    return root


def _copy_project(project: Path, dest: Path) -> Path:
    import shutil

    shutil.copytree(project, dest)
    return dest


CLI_CASES = [  # (id, file edited, edit, file or folder the error names, what it says)
    ("truncated-detection", "pose/cam01_json/cam01.000001.json", lambda t: t[: len(t) // 2], None, r"truncated JSON"),
    ("non-utf8-calibration", "calibration/calib.toml", non_utf8, None, r"is not UTF-8 text"),
    ("singular-K", "calibration/calib.toml", _first_line("matrix", f"matrix = {_SINGULAR}"), None, r"K is singular"),
    ("confidence-above-1.5", "pose/cam02_json/cam02.000002.json", lambda t: _op_doc(op_person(conf=3.0)), None,
     r"confidences must lie in \[0, 1.5\]"),
    ("folder-matching-no-camera", "pose/side_json/side.000000.json", lambda t: _GOOD_OP, "pose",
     r"folder 'side_json' matches no camera"),
]


@pytest.mark.parametrize("target, edit, names, what", [c[1:] for c in CLI_CASES], ids=[c[0] for c in CLI_CASES])
def test_cli_reconstruct_bad_input(project, tmp_path, target, edit, names, what):
    root = _copy_project(project, tmp_path / "p")
    bad = root / target
    write(bad, edit(bad.read_text() if bad.exists() else ""))
    out = tmp_path / "out.json"
    # With its frame rate (a run without one starts with a warning saying what it assumes) and
    # --skeleton (the flat test poses do not show their layout, which would add a warning line).
    r = _cli("reconstruct", "-q", "--fps", "25", "--skeleton", "body25", "--calibration", str(root / "calibration" / "calib.toml"),
             "--detections", str(root / "pose"), "-o", str(out))
    _assert_one_line_error(r, f"{root / (names or target)}: ", what)
    assert not out.exists() and not list(tmp_path.glob(".out.json.*"))


def _assert_one_line_error(r: subprocess.CompletedProcess, names: str, what: str) -> None:
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("skeletrack: error: ") and names in lines[0] and re.search(what, lines[0]), lines[0]


def test_cli_reconstruct_good_project(project, tmp_path):
    """The control: the same project, unedited, reconstructs (--skeleton: the flat poses do not show
    their layout). Without a frame rate the run says first, once, what it assumes and which flag
    gives it."""
    out = tmp_path / "out.json"
    args = ("reconstruct", "-q", "--no-refine", "--skeleton", "body25", "--calibration", str(project / "calibration" / "calib.toml"),
            "--detections", str(project / "pose"), "-o", str(out))
    r = _cli(*args)
    assert r.returncode == 0, r.stderr
    assert read_reconstruction(out).frames == [0, 1, 2]
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("WARNING") and "30 Hz" in lines[0] and "--fps" in lines[0], lines
    assert "frame rate" not in r.stdout
    r = _cli(*args, "--fps", "25")
    assert r.returncode == 0 and r.stderr == "", r.stderr


def test_cli_unknown_skeleton(project, tmp_path):
    out = tmp_path / "out.json"
    r = _cli("reconstruct", "-q", "--skeleton", "body26", "--calibration", str(project / "calibration" / "calib.toml"),
             "--detections", str(project / "pose"), "-o", str(out))
    _assert_one_line_error(r, "", r"unknown skeleton 'body26'")
    assert not out.exists()
