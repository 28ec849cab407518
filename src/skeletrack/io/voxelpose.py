"""VoxelPose's 2D-prediction pickle (``pred_shelf_maskrcnn_hrnet_coco.pkl`` and alike).

A dict keyed ``'{camera}_{frame}'`` (``'0_312'``); each value a list, one entry per detected
person, of ``{'pred': (17, 3) array}`` with columns x px, y px, score, in COCO-17 order.

Pickles run code when loaded, so the file is read with an unpickler that only builds the few
types such a file holds (numpy arrays and dtypes, ``collections.defaultdict``, builtin
containers); anything else is an :class:`~skeletrack.errors.InputError`.
"""

from __future__ import annotations

import codecs
import collections
import io
import logging
import os
import pickle
import re
from pathlib import Path
from typing import Any

import numpy as np

from ..camera import Rig
from ..errors import InputError
from ..skeleton import get_skeleton
from ..structures import DetectionSequence, FrameDetections, check_keypoints
from ._util import numeric_array, read_bytes, short_repr
from .matching import match_folders, match_rig

__all__ = ["read_voxelpose_pkl", "load_restricted_pickle"]

logger = logging.getLogger(__name__)

try:  # numpy >= 2 moved the pickle helpers to numpy._core; old pickles name numpy.core
    from numpy._core import multiarray as _multiarray
    from numpy._core import numeric as _numeric
except ImportError:  # pragma: no cover - numpy 1.x
    from numpy.core import multiarray as _multiarray  # type: ignore[no-redef]
    from numpy.core import numeric as _numeric  # type: ignore[no-redef]

_NUMPY = {
    "_reconstruct": _multiarray._reconstruct,
    "scalar": _multiarray.scalar,
}
_ALLOWED: dict[tuple[str, str], Any] = {
    ("numpy", "ndarray"): np.ndarray,
    ("numpy", "dtype"): np.dtype,
    ("collections", "defaultdict"): collections.defaultdict,
    ("collections", "OrderedDict"): collections.OrderedDict,
    # Protocol 2 pickles written by Python 3 encode bytes with codecs.encode(str, "latin1").
    ("_codecs", "encode"): codecs.encode,
}
for _module in ("numpy.core.multiarray", "numpy._core.multiarray"):
    for _name, _obj in _NUMPY.items():
        _ALLOWED[(_module, _name)] = _obj
for _module in ("numpy.core.numeric", "numpy._core.numeric"):
    _ALLOWED[(_module, "_frombuffer")] = _numeric._frombuffer
for _type in (list, dict, tuple, set, frozenset, int, float, complex, str, bytes, bytearray, bool):
    _ALLOWED[("builtins", _type.__name__)] = _type
    _ALLOWED[("__builtin__", _type.__name__)] = _type  # Python 2 pickles


class _RestrictedUnpickler(pickle.Unpickler):
    def __init__(self, file, path: Path):
        super().__init__(file)
        self._path = path

    def find_class(self, module: str, name: str) -> Any:
        try:
            return _ALLOWED[(module, name)]
        except KeyError:
            raise InputError(
                f"refusing to load {module}.{name}: the pickle holds types other than numpy arrays "
                "and builtin containers (pickles can run code)",
                self._path,
            ) from None


def load_restricted_pickle(path: str | os.PathLike) -> Any:
    """Unpickle a file that may only contain numpy arrays and builtin containers.

    Raises
    ------
    InputError
        Missing or unreadable file, a truncated or corrupt pickle, or one that refers to any other
        class or function.
    """
    path = Path(path)
    data = read_bytes(path)
    if not data:
        raise InputError("the file is empty", path)
    try:
        return _RestrictedUnpickler(io.BytesIO(data), path).load()
    except InputError:
        raise
    except EOFError:
        raise InputError("truncated pickle (unexpected end of file)", path) from None
    except Exception as e:
        # Corrupt pickles fail in many ways (UnpicklingError, ValueError, TypeError, KeyError,
        # IndexError, MemoryError from numpy's reconstruction...); all mean "not a valid file".
        raise InputError(f"cannot unpickle the file ({type(e).__name__}: {e})", path) from None


_KEY = re.compile(r"^(.+)_(\d+)$")


def read_voxelpose_pkl(path: str | os.PathLike, rig: Rig) -> DetectionSequence:
    """Read VoxelPose's 2D predictions (COCO-17) from its pickle.

    Parameters
    ----------
    path : path-like
        The ``.pkl`` file.
    rig : Rig
        The calibration; the camera part of each key is matched to its names
        (:func:`~skeletrack.io.matching.match_folders`).

    Returns
    -------
    DetectionSequence
        Skeleton ``coco17``, over the cameras present in the file (calibration order) and the
        union of the frame numbers, ascending. Per camera a ``(D, 17, 3)`` float64 array (x px,
        y px, score; NaN and 0 where missing); a camera without a key for a frame gives
        ``(0, 17, 3)``. Negative scores (HRNet's "no maximum", coordinates zeroed) read as
        undetected joints.

    Raises
    ------
    InputError
        An unsafe, truncated or corrupt pickle; keys not of the form ``'{camera}_{frame}'``; a
        camera part matching no camera, or ambiguously (keys whose lists are all empty are
        skipped instead); entries without ``'pred'``, not (17, 3), non-numeric or non-finite;
        scores above 1.5.

    Example
    -------
    >>> seq = read_voxelpose_pkl("pred_shelf_maskrcnn_hrnet_coco.pkl", rig)  # doctest: +SKIP
    >>> seq.skeleton.name  # doctest: +SKIP
    'coco17'
    """
    path = Path(path)
    data = load_restricted_pickle(path)
    if not isinstance(data, dict):
        raise InputError(f"expected a dict keyed '<camera>_<frame>'; got {type(data).__name__}", path)
    skeleton = get_skeleton("coco17")
    J = skeleton.num_joints
    entries: dict[tuple[str, int], np.ndarray] = {}
    nonempty: set[str] = set()
    clipped = 0
    for key, value in data.items():
        m = _KEY.match(key) if isinstance(key, str) else None
        if m is None:
            raise InputError(f"key {short_repr(key)} is not of the form '<camera>_<frame>'", path)
        cam_key, frame = m.group(1), int(m.group(2))
        if not isinstance(value, (list, tuple)):
            raise InputError(f"[{key!r}] must be a list of detections; got {type(value).__name__}", path)
        poses = np.zeros((len(value), J, 3))
        for d, det in enumerate(value):
            if not isinstance(det, dict) or "pred" not in det:
                raise InputError(f"[{key!r}][{d}] has no 'pred'", path)
            poses[d] = numeric_array(det["pred"], f"[{key!r}][{d}]['pred']", path, shape=(J, 3))
        neg = poses[..., 2] < 0
        clipped += int(neg.sum())
        poses[..., 2][neg] = 0.0
        try:
            entries[(cam_key, frame)] = check_keypoints(poses, J, what=f"[{key!r}]")
        except ValueError as e:
            raise InputError(str(e), path) from None
        if len(value):
            nonempty.add(cam_key)
    if not entries:
        raise InputError("the pickle holds no key", path)
    if clipped:
        logger.debug("%s: %d joints with negative scores read as undetected", path, clipped)

    cam_keys = sorted({c for c, _ in entries})
    matchable = []
    for c in cam_keys:
        try:
            match_folders(rig.names, [c], what="camera key")
            matchable.append(c)
        except InputError as e:
            if c in nonempty:
                raise InputError(e.message, path) from None
            logger.info("%s: camera key %r matches no camera and holds no detection; skipped", path, c)
    if not matchable:  # (each matchable key matches a camera)
        raise InputError(f"no camera key matches the calibration's cameras {list(rig.names)}", path)
    used, keys = match_rig(rig, {c: c for c in matchable}, path, what="camera key")
    kept = set(keys)
    frames = sorted({f for c, f in entries if c in kept})
    per_camera = [{f: p for (c, f), p in entries.items() if c == key} for key in keys]
    frame_set = frozenset(frames)

    def load(frame: int) -> FrameDetections:
        if frame not in frame_set:
            raise KeyError(f"frame {frame} is not in {path}")
        return FrameDetections(
            frame, tuple(cam.get(frame, np.zeros((0, J, 3))).copy() for cam in per_camera)
        )

    return DetectionSequence(used, skeleton, frames, load, source=str(path))
