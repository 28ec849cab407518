"""Readers and writers for calibrations, 2D detections and reconstructions.

Calibrations: :func:`read_calibration` (Pose2Sim TOML, EasyMocap/OpenCV YAML, projection
matrices, 4D Association, VoxelPose, CMU Panoptic) and :func:`write_calibration_toml`.

Outputs besides ``OUT.json`` (:mod:`skeletrack.io.reconstruction`): OpenSim ``.trc`` per track,
``.c3d`` (needs ``ezc3d``: ``pip install "skeletrack[c3d]"``), long-format ``.csv`` and ``.npz``
arrays, and a Pose2Sim project's ``pose-3d/`` files, in :mod:`skeletrack.io.export`.

Detections: :func:`read_detections` recognises the format and calls the reader:

=============  ================================================  ============================
format         input                                             reader
=============  ================================================  ============================
``openpose``   folder of per-camera folders of OpenPose JSON     :func:`read_openpose`
``coco``       COCO-keypoint JSON (mmpose, rtmlib): one file     :func:`read_coco`
               per camera, or per-camera folders of per-frame
               files
``voxelpose``  VoxelPose's 2D-prediction ``.pkl``                :func:`read_voxelpose_pkl`
``bottomup``   4D Association ``detection/<n>.txt`` folder       ``io.bottomup.read_bottomup``
=============  ================================================  ============================

To add a format: write ``read_<format>(path, rig) -> DetectionSequence`` and
``is_<format>(path) -> bool`` in a module of this package and register them in
``_DETECTION_MODULES`` below (optional modules are imported only when present).
"""

from __future__ import annotations

import importlib
import importlib.util
import logging
import os
from pathlib import Path
from types import ModuleType

from ..camera import Rig
from ..errors import InputError
from ..skeleton import Skeleton
from ..structures import DetectionSequence
from .calibration import CALIBRATION_FORMATS, read_calibration, write_calibration_toml
from .coco import is_coco, read_coco
from .export import (
    read_c3d,
    read_csv,
    read_npz,
    read_trc,
    write_c3d,
    write_csv,
    write_npz,
    write_pose2sim_outputs,
    write_trc,
    write_trc_files,
)
from ._util import named_skeleton
from .matching import match_folders, name_tokens
from .openpose import read_openpose, write_openpose
from .voxelpose import read_voxelpose_pkl

__all__ = [
    "CALIBRATION_FORMATS",
    "DETECTION_FORMATS",
    "read_calibration",
    "write_calibration_toml",
    "match_folders",
    "name_tokens",
    "read_openpose",
    "write_openpose",
    "read_voxelpose_pkl",
    "read_coco",
    "read_detections",
    "write_trc",
    "write_trc_files",
    "read_trc",
    "write_c3d",
    "read_c3d",
    "write_csv",
    "read_csv",
    "write_npz",
    "read_npz",
    "write_pose2sim_outputs",
    "detection_format",
]

logger = logging.getLogger(__name__)

DETECTION_FORMATS: tuple[str, ...] = ("openpose", "voxelpose", "bottomup", "coco")

# Formats read by optional modules of this package: format -> (module, reader, recogniser).
# They are tried before the built-in recognisers, in this order.
_DETECTION_MODULES: dict[str, tuple[str, str, str]] = {
    "bottomup": ("bottomup", "read_bottomup", "is_bottomup"),
}
_PICKLE_SUFFIXES = (".pkl", ".pickle")


def _optional_module(name: str, *, strict: bool = True) -> ModuleType | None:
    """``skeletrack.io.<name>`` if it exists, else None.

    An existing module that fails to import raises, unless ``strict`` is False (format
    recognition), where it is logged and skipped so that the other formats still work.
    """
    full = f"{__name__}.{name}"
    if importlib.util.find_spec(full) is None:
        return None
    if strict:
        return importlib.import_module(full)
    try:
        return importlib.import_module(full)
    except ImportError as e:
        logger.warning("skeletrack.io.%s cannot be imported (%s); its format is not recognised", name, e)
        return None


def _is_openpose(path: Path) -> bool:
    return path.is_dir() and any(
        d.is_dir() and any(f.suffix.lower() == ".json" for f in d.iterdir()) for d in path.iterdir()
    )


def _is_pickle(path: Path) -> bool:
    if not path.is_file():
        return False
    if path.suffix.lower() in _PICKLE_SUFFIXES:
        return True
    with open(path, "rb") as f:
        return f.read(1) == b"\x80"  # the PROTO opcode that starts pickles of protocol >= 2


def detection_format(path: str | os.PathLike) -> str:
    """Which of :data:`DETECTION_FORMATS` a file or folder holds, recognised from its content.

    Raises
    ------
    InputError
        The path does not exist or holds none of the known formats.
    """
    path = Path(path)
    if not path.exists():
        raise InputError("detections not found", path)
    for fmt, (module, _, recogniser) in _DETECTION_MODULES.items():
        mod = _optional_module(module, strict=False)
        is_format = getattr(mod, recogniser, None) if mod is not None else None
        if is_format is not None and is_format(path):
            return fmt
    if _is_pickle(path):
        return "voxelpose"
    # Before OpenPose: both are folders of JSON files; is_coco rejects OpenPose content.
    if is_coco(path):
        return "coco"
    if _is_openpose(path):
        return "openpose"
    available = [
        f for f in DETECTION_FORMATS
        if f not in _DETECTION_MODULES or _optional_module(_DETECTION_MODULES[f][0], strict=False)
    ]
    raise InputError(
        "cannot recognise the detection format: expected a folder of per-camera folders of OpenPose "
        "JSON files, COCO-keypoint JSON (one file or one folder per camera), a VoxelPose .pkl, or a "
        "folder of 4D Association <n>.txt files; "
        f"formats available: {', '.join(available)}",
        path,
    )


def read_detections(
    path: str | os.PathLike,
    rig: Rig,
    format: str | None = None,
    skeleton: Skeleton | str | None = None,
) -> DetectionSequence:
    """Read multi-camera 2D detections in any supported format.

    Parameters
    ----------
    path : path-like
        A folder or file of detections (module docstring).
    rig : Rig
        The calibration; per-camera inputs are matched to its camera names and the returned
        sequence's rig is the subset of cameras that have detections.
    format : str, optional
        One of :data:`DETECTION_FORMATS`; recognised from the content when omitted.
    skeleton : Skeleton or str, optional
        Keypoint layout. OpenPose and COCO JSON files are read with it (recognised from the
        keypoint count when omitted); the other formats have a fixed layout, which must then agree.

    Returns
    -------
    DetectionSequence

    Raises
    ------
    InputError
        Unknown or unrecognised format, a format whose reader is not installed, an unknown
        ``skeleton`` or a layout other than it, or any error of the reader.

    Example
    -------
    >>> rig = read_calibration("shelf/voxelpose/calibration_shelf.json")  # doctest: +SKIP
    >>> seq = read_detections("pred_shelf_maskrcnn_hrnet_coco.pkl", rig)  # doctest: +SKIP
    """
    path = Path(path)
    if skeleton is not None:
        skeleton = named_skeleton(skeleton, path)
    if format is None:
        fmt = detection_format(path)
    else:
        fmt = str(format).strip().lower()
        if fmt not in DETECTION_FORMATS:
            raise InputError(f"unknown detection format {format!r}; known: {', '.join(DETECTION_FORMATS)}", path)
    if fmt == "openpose":
        return read_openpose(path, rig, skeleton)
    if fmt == "coco":
        return read_coco(path, rig, skeleton)
    if fmt == "voxelpose":
        seq = read_voxelpose_pkl(path, rig)
    else:
        module, reader, _ = _DETECTION_MODULES[fmt]
        mod = _optional_module(module)
        if mod is None:
            raise InputError(f"no reader for the {fmt!r} format is installed (skeletrack.io.{module})", path)
        read = getattr(mod, reader, None)
        if read is None:
            raise InputError(f"skeletrack.io.{module} has no {reader}() to read the {fmt!r} format", path)
        seq = read(path, rig)
    if skeleton is not None and skeleton.name != seq.skeleton.name:
        raise InputError(
            f"the {fmt} detections use the {seq.skeleton.name} layout; skeleton={skeleton.name!r} was asked",
            path,
        )
    return seq
