"""COCO-keypoint detections as mmpose, rtmlib and similar top-down tools write them.

Two layouts of a detection folder, told apart by what it holds:

1. **One JSON file per camera** holding the whole sequence::

       <folder>/cam01.json, cam02.json ...     # the stem names the camera (a leading
                                                # "results_", as mmpose's demo writes, is dropped)

   Each file is parsed once, when :func:`read_coco` is called, and every frame is checked then.
   A single such file may also be given as ``path`` (a one-camera rig, or one camera of it).

2. **One folder per camera, one JSON file per frame**::

       <folder>/cam01/000000.json, 000001.json ...   # frame = last digits of the file name

   Files are parsed when their frame is requested (lazily), as for OpenPose JSON. A camera
   folder holding a single file whose content is a whole sequence (mmpose's ``--pred-out-dir``
   for one video per camera) is read as layout 1.

Folders and file stems are matched to the calibration's cameras with
:func:`~skeletrack.io.matching.match_folders`.

Contents read
-------------
A *person instance* is a JSON object with either

- ``"keypoints": [x0, y0, s0, x1, y1, s1, ...]`` (3 K numbers: the COCO results format), or
- ``"keypoints": [[x0, y0], [x1, y1], ...]`` and ``"keypoint_scores": [s0, s1, ...]`` (mmpose 1.x).

Other keys (``bbox``, ``bbox_score``, ``score``, ``track_id``...) are ignored; an instance whose
``category_id`` is present and is not 1 (COCO's "person") is skipped. Pose ``d`` of a frame is
the ``d``-th person instance in the file, in file order.

A whole-sequence file (layout 1) is one of:

- COCO keypoint results, as mmpose 0.x ``tools/test.py`` / ``evaluate`` and Detectron2 write
  them: ``[{"image_id": 12, "category_id": 1, "keypoints": [...], "score": 0.9}, ...]``; the
  frame is ``"frame_id"``, ``"image_id"`` or ``"img_id"`` (the first present), an integer or a
  string whose last digits give it (``"cam01/000012.jpg"`` -> 12); every entry needs one;
- mmpose 1.x ``MMPoseInferencer`` video predictions (``--pred-out-dir``):
  ``[{"frame_id": 0, "instances": [instance, ...]}, ...]``;
- mmpose 1.x ``demo/topdown_demo_with_mmdet.py --save-predictions``:
  ``{"meta_info": {...}, "instance_info": [{"frame_id": 1, "instances": [...]}, ...]}``;
- a list of per-frame lists of instances, ``[[instance, ...], ...]``.

Where a frame record has no ``frame_id``, its position in the list is the frame number (0 first).

A per-frame file (layout 2) is one of:

- a list of instances (mmpose 1.x ``MMPoseInferencer`` image predictions; also a COCO results
  list for one image, whose ``image_id`` is then ignored);
- ``{"meta_info": ..., "instance_info": [instance, ...]}`` (mmpose's demo on one image);
- ``{"predictions": [[instance, ...]]}`` (an inferencer result dumped as it is returned);
- rtmlib's arrays dumped with ``.tolist()``: ``{"keypoints": (D, K, 2), "scores": (D, K)}``
  (``"keypoint_scores"`` is accepted for ``"scores"``).

Keypoint sets: COCO-17, HALPE-26 and COCO-WholeBody-133 are recognised from the count (17, 26,
133; the 110 face and hand points of COCO-WholeBody are checked and dropped, only its 23 body and
foot joints are used, see :class:`~skeletrack.skeleton.Skeleton` ``extra``). 25 points are OpenPose
BODY_25 or BODY_25B, which the count cannot tell apart and the poses do
(:mod:`skeletrack.io.layout`). Scores must lie
in [0, 1.5] (:func:`~skeletrack.structures.check_keypoints`); a score of 0 or coordinates (0, 0)
mark an undetected joint.
"""

from __future__ import annotations

import logging
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..camera import Rig
from ..errors import InputError
from ..skeleton import Skeleton, get_skeleton, guess_skeleton
from ..structures import DetectionSequence, FrameDetections, check_keypoints
from ._util import frame_number, load_json, numeric_array, resolve_skeleton, short_repr
from .layout import layout_candidates, settle_layout
from .matching import match_rig

__all__ = ["read_coco", "is_coco", "FRAME_KEYS"]

logger = logging.getLogger(__name__)

#: Keys of a frame number, in the order they are looked up.
FRAME_KEYS = ("frame_id", "image_id", "img_id")
_MAX_SCORE = 1.5  # check_keypoints' bound on confidences
_GUESS_SCAN_FILES = 500  # per-frame files scanned for a first person when the skeleton is guessed
_SNIFF_BYTES = 65536
_SNIFF_FILES = 20
_RESULTS_PREFIX = "results_"  # mmpose's demo names its output results_<video>.json
_COCO_TOKENS = re.compile(r'"(keypoints|keypoint_scores|instance_info|instances|meta_info|predictions)"')


# ----- recognising the format ------------------------------------------------------------------

def _json_files(folder: Path) -> list[Path]:
    """The visible ``.json`` files of a folder, sorted by name (scandir: no stat per file, no Path
    comparisons; a folder of 600 frames is listed in a millisecond)."""
    with os.scandir(folder) as listing:
        names = sorted(e.name for e in listing
                       if e.name.lower().endswith(".json") and not e.name.startswith(".") and e.is_file())
    return [folder / name for name in names]


def _subfolders(folder: Path) -> list[Path]:
    """The visible subfolders of a folder, sorted by name."""
    with os.scandir(folder) as listing:
        names = sorted(e.name for e in listing if e.is_dir() and not e.name.startswith("."))
    return [folder / name for name in names]


def _json_dirs(folder: Path) -> list[Path]:
    return [d for d in _subfolders(folder) if _json_files(d)]


def _sniff(path: Path) -> bool | None:
    """True for COCO-style content, False for OpenPose (or other) JSON, None when undecided."""
    try:
        with open(path, "rb") as f:
            head = f.read(_SNIFF_BYTES).decode("utf-8-sig", errors="replace")
    except OSError:
        return None
    text = head.lstrip()
    if not text:
        return None
    if '"people"' in head or '"pose_keypoints_2d"' in head:
        return False  # OpenPose
    if text.startswith("["):
        return True  # every list layout above; OpenPose files are objects
    return True if _COCO_TOKENS.search(head) else None


def is_coco(path: str | os.PathLike) -> bool:
    """Whether ``path`` holds COCO-keypoint JSON in one of the layouts of this module.

    Reads at most the first 64 KB of a few files: OpenPose JSON (a ``"people"`` key) is not COCO.
    """
    path = Path(path)
    if path.is_file():
        return path.suffix.lower() == ".json" and bool(_sniff(path))
    if not path.is_dir():
        return False
    files = _json_files(path)
    if not files:  # the first subfolder holding JSON files speaks for the others
        files = next((found for d in _subfolders(path) if (found := _json_files(d))), [])
    for f in files[:_SNIFF_FILES]:
        verdict = _sniff(f)
        if verdict is not None:
            return verdict
    return False


# ----- parsing ---------------------------------------------------------------------------------

@dataclass
class _Instances:
    """The raw person instances of one frame of one camera, and where they come from."""

    items: list
    path: Path
    where: str  # "frame 12, " or "" (for messages)


def _frame_id(value: Any, what: str, path: Path) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, str)):
        raise InputError(f"{what} must be an integer frame number; got {short_repr(value)}", path)
    if isinstance(value, str):
        n = frame_number(value)
        if n is None:
            raise InputError(f"{what} {value!r} holds no frame number (digits)", path)
        return n
    if value < 0:
        raise InputError(f"{what} must be >= 0; got {value}", path)
    return int(value)


def _frame_key(entry: dict) -> str | None:
    return next((k for k in FRAME_KEYS if k in entry), None)


def _is_record(item: Any) -> bool:
    return isinstance(item, dict) and "instances" in item


def _is_sequence(doc: Any) -> bool:
    """Whether a parsed document is a whole-sequence layout (module docstring)."""
    if isinstance(doc, dict) and "instance_info" in doc:
        info = doc["instance_info"]
        return isinstance(info, list) and bool(info) and _is_record(info[0])
    if isinstance(doc, list) and doc:
        first = doc[0]
        if _is_record(first) or isinstance(first, list):
            return True
        return isinstance(first, dict) and "keypoints" in first and _frame_key(first) is not None
    return False


def _sequence_frames(doc: Any, path: Path) -> dict[int, _Instances]:
    """``{frame: instances}`` of a whole-sequence file."""
    if isinstance(doc, dict) and "instance_info" in doc:
        doc = doc["instance_info"]
        if not isinstance(doc, list):
            raise InputError(f"'instance_info' must be a list; got {short_repr(doc)}", path)
    if not isinstance(doc, list):
        got = f"an object with keys {sorted(doc)[:8]}" if isinstance(doc, dict) else type(doc).__name__
        raise InputError(
            "expected a whole sequence: a list of COCO keypoint results, of {'frame_id', 'instances'} "
            f"records or of per-frame lists, or {{'instance_info': [...]}}; got {got}", path)
    if not doc:
        return {}
    first = doc[0]
    frames: dict[int, _Instances] = {}
    if _is_record(first) or isinstance(first, list):
        with_id = None
        for i, rec in enumerate(doc):
            if isinstance(rec, list):
                items, key = rec, None
            elif _is_record(rec):
                items, key = rec["instances"], _frame_key(rec)
            else:
                raise InputError(f"entry {i} must be a {{'frame_id', 'instances'}} record or a list of "
                                 f"instances like entry 0; got {short_repr(rec)}", path)
            if with_id is None:
                with_id = key is not None
            elif with_id != (key is not None):
                raise InputError(f"entry {i}: either every frame record has a frame id or none has", path)
            frame = _frame_id(rec[key], f"entry {i}: {key!r}", path) if key else i
            if not isinstance(items, list):
                raise InputError(f"entry {i}: 'instances' must be a list; got {short_repr(items)}", path)
            if frame in frames:
                raise InputError(f"entry {i}: frame {frame} appears twice", path)
            frames[frame] = _Instances(items, path, f"frame {frame}, ")
        return frames
    for i, entry in enumerate(doc):
        if not isinstance(entry, dict) or "keypoints" not in entry:
            raise InputError(f"entry {i} must be a COCO keypoint result with 'keypoints'; got {short_repr(entry)}",
                             path)
        key = _frame_key(entry)
        if key is None:
            raise InputError(f"entry {i} has no frame key (one of {', '.join(FRAME_KEYS)}): a whole-sequence "
                             "file needs one in every entry; put per-frame files in one folder per camera", path)
        frame = _frame_id(entry[key], f"entry {i}: {key!r}", path)
        frames.setdefault(frame, _Instances([], path, f"frame {frame}, ")).items.append(entry)
    return frames


def _frame_items(doc: Any, path: Path) -> list:
    """The person instances (or one rtmlib array dict) of a per-frame file."""
    if isinstance(doc, list):
        return doc
    if isinstance(doc, dict):
        if "instance_info" in doc:
            items = doc["instance_info"]
        elif "predictions" in doc:
            batch = doc["predictions"]
            if not isinstance(batch, list) or len(batch) != 1:
                n = len(batch) if isinstance(batch, list) else short_repr(batch)
                raise InputError(f"'predictions' must hold the instances of exactly one image; got {n}", path)
            items = batch[0]
        elif "keypoints" in doc:
            return [doc]  # rtmlib arrays: expanded by _arrays
        else:
            raise InputError(f"missing key 'instance_info', 'predictions' or 'keypoints' (not COCO-keypoint "
                             f"JSON?); got keys {sorted(doc)[:8]}", path)
        if not isinstance(items, list):
            raise InputError(f"the instances must be a list; got {short_repr(items)}", path)
        return items
    raise InputError(f"expected a list of person instances or an object; got {type(doc).__name__}", path)


def _as_numbers(value: Any, what: str, path: Path) -> np.ndarray:
    """``value`` as a float64 array; a fast path for the common all-number case."""
    try:
        arr = np.array(value)
    except (ValueError, TypeError):
        arr = None
    if arr is not None and arr.dtype.kind in "iuf":
        return arr.astype(float)
    # Strings, null, booleans or ragged lists: numeric_array says which.
    return numeric_array(value, what, path, finite=False)


def _score_hint(scores: np.ndarray) -> str:
    if np.all(np.isin(scores, (0.0, 1.0, 2.0))):
        return " (0/1/2 are COCO ground-truth visibility flags, not detector scores)"
    return " (RTMPose/SimCC scores are not normalised: rescale them to [0, 1])"


def _keypoints(inst: Any, where: str, path: Path) -> np.ndarray:
    """(K, 3) float64 x, y, score of one person instance; (0, 3) for an empty one."""
    if not isinstance(inst, dict):
        raise InputError(f"{where}must be an object with 'keypoints'; got {short_repr(inst)}", path)
    if "keypoints" not in inst:
        raise InputError(f"{where}missing key 'keypoints'; got keys {sorted(inst)[:8]}", path)
    kp = inst["keypoints"]
    if not isinstance(kp, list):
        raise InputError(f"{where}'keypoints' must be a list; got {short_repr(kp)}", path)
    if not kp:
        return np.zeros((0, 3))
    if isinstance(kp[0], list):
        xy = _as_numbers(kp, f"{where}'keypoints'", path)
        if xy.ndim != 2 or xy.shape[1] != 2:
            raise InputError(f"{where}'keypoints' must be [[x, y], ...]; got shape {xy.shape}", path)
        if "keypoint_scores" not in inst:
            raise InputError(f"{where}missing key 'keypoint_scores' (needed with [[x, y], ...] keypoints)", path)
        scores = _as_numbers(inst["keypoint_scores"], f"{where}'keypoint_scores'", path).reshape(-1)
        if len(scores) != len(xy):
            raise InputError(f"{where}{len(xy)} keypoints but {len(scores)} 'keypoint_scores'", path)
        arr = np.column_stack([xy, scores])
    else:
        flat = _as_numbers(kp, f"{where}'keypoints'", path)
        if flat.ndim != 1 or len(flat) % 3:
            raise InputError(f"{where}'keypoints' has {flat.size} values, not a multiple of 3 (x, y, score)", path)
        arr = flat.reshape(-1, 3)
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{where}keypoints hold NaN or infinite values", path)
    s = arr[:, 2]
    if s.min() < 0 or s.max() > _MAX_SCORE:
        raise InputError(f"{where}scores must lie in [0, {_MAX_SCORE}]; got {s.min():.3g} .. {s.max():.3g}"
                         + _score_hint(s), path)
    return arr


def _expand(items: list, where: str, path: Path) -> list[tuple[str, Any]]:
    """Person instances with their message prefix; rtmlib array dicts split into instances."""
    out = []
    for d, inst in enumerate(items):
        if isinstance(inst, dict) and "keypoints" in inst and (
                "scores" in inst or _nested_depth(inst["keypoints"]) == 3):
            out.extend(_arrays(inst, where, path))
            continue
        if isinstance(inst, dict) and inst.get("category_id", 1) != 1:
            continue  # not a person
        out.append((f"{where}instance {d}: ", inst))
    return out


def _nested_depth(value: Any) -> int:
    depth = 0
    while isinstance(value, list) and value:
        depth += 1
        value = value[0]
    return depth


def _arrays(doc: dict, where: str, path: Path) -> list[tuple[str, dict]]:
    """rtmlib's ``keypoints`` (D, K, 2) and ``scores`` (D, K) as D instances."""
    key = "scores" if "scores" in doc else "keypoint_scores"
    if key not in doc:
        raise InputError(f"{where}missing key 'scores' next to (D, K, 2) 'keypoints' (rtmlib arrays)", path)
    kp = _as_numbers(doc["keypoints"], f"{where}'keypoints'", path)
    sc = _as_numbers(doc[key], f"{where}{key!r}", path)
    if kp.size == 0:
        return []
    if kp.ndim != 3 or kp.shape[2] != 2 or sc.shape != kp.shape[:2]:
        raise InputError(f"{where}rtmlib arrays must be 'keypoints' (D, K, 2) and 'scores' (D, K); "
                         f"got {kp.shape} and {sc.shape}", path)
    return [(f"{where}person {d}: ", {"keypoints": kp[d].tolist(), "keypoint_scores": sc[d].tolist()})
            for d in range(len(kp))]


def _poses(items: list, where: str, path: Path, skeleton: Skeleton) -> np.ndarray:
    """(D, J, 3) float64 poses of one frame of one camera (see ``check_keypoints``)."""
    insts = _expand(items, where, path)
    J, K = skeleton.num_joints, skeleton.num_keypoints
    out = np.zeros((len(insts), J, 3))
    for d, (prefix, inst) in enumerate(insts):
        arr = _keypoints(inst, prefix, path)
        if not len(arr):
            continue  # kept as an all-missing pose so that detection indices match the file
        if len(arr) != K:
            raise InputError(f"{prefix}{len(arr)} keypoints; {skeleton.name} expects {K}", path)
        # Whole-body layouts: the named joints come first; the face and hand points are dropped.
        out[d] = arr[:J]
    try:
        return check_keypoints(out, J, what=f"{where or ''}poses")
    except ValueError as e:
        raise InputError(str(e), path) from None


def _first_count(items: list, where: str, path: Path) -> int | None:
    """Keypoint count of the first non-empty person instance, or None."""
    for prefix, inst in _expand(items, where, path):
        n = len(_keypoints(inst, prefix, path))
        if n:
            return n
    return None


def _skeleton_for(count: int, path: Path) -> Skeleton:
    # 25 keypoints fit BODY_25 and BODY_25B: read_coco's settle_layout tells them apart.
    try:
        return guess_skeleton(count)
    except ValueError as e:
        raise InputError(f"{e}; pass the skeleton explicitly", path) from None


# ----- finding the per-camera inputs -----------------------------------------------------------

@dataclass
class _Camera:
    """One camera's input: a parsed whole sequence, or per-frame files."""

    name: str
    sequence: dict[int, _Instances] | None = None
    files: dict[int, Path] = field(default_factory=dict)
    poses: dict[int, np.ndarray] = field(default_factory=dict)

    @property
    def frames(self):
        """The camera's frame numbers (a set-like view of its dict's keys, not a copy)."""
        return (self.sequence if self.sequence is not None else self.files).keys()


def _camera_name(stem: str) -> str:
    return stem[len(_RESULTS_PREFIX):] if stem.lower().startswith(_RESULTS_PREFIX) and len(stem) > 8 else stem


def _list_frames(folder: Path) -> dict[int, Path]:
    files: dict[int, Path] = {}
    for f in _json_files(folder):
        n = frame_number(f.stem)
        if n is None:
            raise InputError("no frame number in the file name (expected digits, e.g. 000012.json)", f)
        if n in files:
            raise InputError(f"files {files[n].name!r} and {f.name!r} both hold frame {n}", folder)
        files[n] = f
    return files


def _discover(root: Path) -> tuple[list[str], list[Path], str]:
    """Names to match, their paths, and the kind (``"file"`` or ``"folder"``)."""
    if not root.exists():
        raise InputError("detections not found", root)
    if root.is_file():
        return [_camera_name(root.stem)], [root], "file"
    files, dirs = _json_files(root), _json_dirs(root)
    if files and dirs:
        raise InputError(f"holds both JSON files ({files[0].name}, ...) and folders of JSON files ({dirs[0].name}, "
                         "...): keep one JSON file per camera, or one folder of per-frame files per camera", root)
    if files:
        names = [_camera_name(f.stem) for f in files]
        for i, n in enumerate(names):
            if names.index(n) != i:
                raise InputError(f"files {files[names.index(n)].name!r} and {files[i].name!r} both name camera "
                                 f"{n!r}; keep one", root)
        return names, files, "file"
    if dirs:
        return [d.name for d in dirs], dirs, "folder"
    raise InputError("no JSON files: expected one JSON file per camera, or one folder of per-frame JSON files "
                     "per camera", root)


def _cameras(root: Path, rig: Rig) -> tuple[Rig, list[_Camera]]:
    names, paths, kind = _discover(root)
    sub, inputs = match_rig(rig, dict(zip(names, paths)), root, what=kind)
    cameras = []
    for name, p in zip(sub.names, inputs):
        if p.is_file():
            cameras.append(_Camera(name, sequence=_sequence_frames(load_json(p), p)))
            continue
        files = _list_frames(p)
        if len(files) == 1:
            only = next(iter(files.values()))
            doc = load_json(only)
            if _is_sequence(doc):
                cameras.append(_Camera(name, sequence=_sequence_frames(doc, only)))
                continue
        cameras.append(_Camera(name, files=files))
    return sub, cameras


def _guess(cameras: list[_Camera], frames: list[int], root: Path) -> Skeleton:
    """The skeleton of the first non-empty person (at most ``_GUESS_SCAN_FILES`` per-frame files read)."""
    found = None
    for cam in cameras:
        if cam.sequence is not None:
            for frame in sorted(cam.sequence):
                inst = cam.sequence[frame]
                n = _first_count(inst.items, inst.where, inst.path)
                if n:
                    found = (n, inst.path)
                    break
        if found:
            break
    scanned = 0
    if not found:
        for frame in frames:
            for cam in cameras:
                path = cam.files.get(frame)
                if path is None:
                    continue
                n = _first_count(_frame_items(load_json(path), path), "", path)
                if n:
                    found = (n, path)
                    break
                scanned += 1
            if found or scanned >= _GUESS_SCAN_FILES:
                break
    if not found:
        logger.warning("%s: no person in the files read; assuming coco17 (pass skeleton= to choose)", root)
        return get_skeleton("coco17")
    skeleton = _skeleton_for(*found)
    if not layout_candidates(skeleton.num_keypoints):  # else settle_layout says which
        logger.info("%s: %d keypoints per person, read as %s", root, found[0], skeleton.name)
    return skeleton


class _Loader:
    """One frame of every camera: parsed sequences from memory, per-frame files on demand."""

    def __init__(self, root: Path, cameras: list[_Camera], skeleton: Skeleton, frames: Sequence[int]):
        self.root, self.cameras, self.skeleton = root, cameras, skeleton
        self.frames = frozenset(frames)

    def __call__(self, frame: int) -> FrameDetections:
        if frame not in self.frames:
            raise KeyError(f"frame {frame} is not in {self.root}")
        J = self.skeleton.num_joints
        poses = []
        for cam in self.cameras:
            if cam.sequence is not None:
                p = cam.poses.get(frame)
                poses.append(np.zeros((0, J, 3)) if p is None else p.copy())
            elif (path := cam.files.get(frame)) is None:
                poses.append(np.zeros((0, J, 3)))
            else:
                poses.append(_poses(_frame_items(load_json(path), path), "", path, self.skeleton))
        return FrameDetections(frame, tuple(poses))


def read_coco(path: str | os.PathLike, rig: Rig, skeleton: Skeleton | str | None = None) -> DetectionSequence:
    """Read COCO-keypoint JSON detections (mmpose, rtmlib and alike), one input per camera.

    Parameters
    ----------
    path : path-like
        A folder of one whole-sequence JSON file per camera, a folder of one folder of per-frame
        JSON files per camera, or one whole-sequence file (module docstring for the contents).
    rig : Rig
        The calibration; file stems or folder names are matched to its camera names.
    skeleton : Skeleton or str, optional
        Keypoint layout; recognised from the keypoint count when omitted (17 coco17, 26 halpe26,
        133 coco133; 25 fit BODY_25 and BODY_25B, and the poses tell which,
        :func:`~skeletrack.io.layout.settle_layout`). The choice is logged.

    Returns
    -------
    DetectionSequence
        Over the cameras that have an input (calibration order; the others are logged and left
        out) and the union of their frame numbers, ascending. Frame ``t`` gives per camera a
        ``(D, J, 3)`` float64 array (x px, y px, score; NaN and 0 for missing joints), pose ``d``
        being the file's ``d``-th person instance; a camera without that frame gives
        ``(0, J, 3)``. Whole-sequence files are parsed and checked here, once per camera;
        per-frame files when their frame is requested.

    Raises
    ------
    InputError
        Naming the file: missing path, no JSON files, a file or folder matching no camera (or
        ambiguously), truncated or invalid JSON, an unknown layout, missing keys (``keypoints``,
        ``keypoint_scores``, a frame key), a keypoint count that is not the skeleton's, 25-point
        poses that show another layout than ``skeleton`` (a
        :class:`~skeletrack.io.layout.LayoutError`) or, without it, disagree on one, non-numeric, NaN or infinite values, scores outside
        [0, 1.5], a frame given twice.

    Example
    -------
    >>> rig = read_calibration("calibration/Calib.toml")  # doctest: +SKIP
    >>> seq = read_coco("predictions/", rig)  # cam01.json, cam02.json ... from MMPoseInferencer  # doctest: +SKIP
    >>> seq.skeleton.name, seq[seq.frames[0]].poses[0].shape  # doctest: +SKIP
    ('halpe26', (2, 26, 3))
    """
    root = Path(path)
    sub_rig, cameras = _cameras(root, rig)
    frames = sorted(set().union(*(c.frames for c in cameras)))
    for cam in cameras:
        have = cam.frames
        missing = len(frames) - len(have)
        if missing:
            first = next(f for f in frames if f not in have)
            logger.info("camera %s: no detections for %d of %d frames (first: %d); read as no detection",
                        cam.name, missing, len(frames), first)
    skel = resolve_skeleton(skeleton, root, lambda: _guess(cameras, frames, root))
    for cam in cameras:
        if cam.sequence is not None:
            cam.poses = {f: _poses(inst.items, inst.where, inst.path, skel) for f, inst in cam.sequence.items()}
            cam.sequence = {f: _Instances([], inst.path, "") for f, inst in cam.sequence.items()}  # free the raw JSON
    provisional = _Loader(root, cameras, skel, frames)
    skel = settle_layout(lambda f: provisional(f).poses, frames, skel, asked=skeleton is not None, where=root)
    return DetectionSequence(sub_rig, skel, frames, _Loader(root, cameras, skel, frames), source=str(root),
                             from_files=any(cam.sequence is None for cam in cameras))
