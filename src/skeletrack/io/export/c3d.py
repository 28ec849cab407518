"""C3D files, through ezc3d.

``.c3d`` (:func:`write_c3d`, through ezc3d): every track's joints as points labelled
``track{id}_{joint}`` (tracks by ascending id, joints in skeleton order), millimetres
(``POINT:UNITS = "mm"``, float storage, ``POINT:SCALE = -1``), world frame unrotated
(``POINT:X_SCREEN = "+X"``, ``POINT:Y_SCREEN = "+Z"``: z up), ``POINT:RATE`` = fps. Frames run
from the first to the last frame of the reconstruction without gaps; C3D numbers frames from 1,
so input frame ``f`` is C3D frame ``f + 1`` (time ``f / fps`` as in the other files). A joint that
is missing, or a track absent at a frame, is invalid: residual -1 (coordinates NaN). More than
255 points are written as C3D's ``POINT:LABELS2``... continuation parameters.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...errors import InputError
from ...structures import Reconstruction, check_fps
from .._util import atomic_path
from .common import point_table

__all__ = ["C3dData", "write_c3d", "read_c3d"]

logger = logging.getLogger(__name__)

_C3D_FIRST_FRAME_MAX = 65534  # the header's first frame is a 16-bit, 1-based number
_C3D_EXTRA = 'pip install "skeletrack[c3d]"'


def _ezc3d():
    try:
        import ezc3d
    except ImportError:
        raise ImportError(f"C3D files need the ezc3d package: {_C3D_EXTRA}") from None
    return ezc3d


@dataclass(frozen=True)
class C3dData:
    """The points of a ``.c3d`` file.

    Attributes
    ----------
    labels : tuple of str, P point labels.
    frames : (F,) int64, input frame numbers (C3D frame number - 1).
    points : (F, P, 3) float64, metres; NaN where invalid (residual < 0).
    fps : float, ``POINT:RATE``.
    units : str, ``POINT:UNITS`` as stored.
    """

    labels: tuple[str, ...]
    frames: np.ndarray
    points: np.ndarray
    fps: float
    units: str


def write_c3d(rec: Reconstruction, path: str | os.PathLike, fps: float) -> Path:
    """Write every track's joints as C3D points (layout in the module docstring).

    Parameters
    ----------
    rec : Reconstruction
    path : path-like
    fps : float
        Frame rate, Hz (``POINT:RATE``).

    Returns
    -------
    Path

    Raises
    ------
    ValueError
        fps None, <= 0 or not finite; no frame to write; malformed tracks.
    ImportError
        ezc3d is not installed (``pip install "skeletrack[c3d]"``).

    Example
    -------
    >>> write_c3d(rec, "out.c3d", fps=50)  # doctest: +SKIP
    """
    fps = check_fps(fps, required=True)
    ezc3d = _ezc3d()
    table = point_table(rec, fps)
    if not len(table.frames):
        raise ValueError("the reconstruction has no frame to write")
    first, last = int(table.frames[0]), int(table.frames[-1])
    n_frames = last - first + 1
    if n_frames > 2 * len(table.frames):
        logger.warning("C3D frames run without gaps from %d to %d: %d frames for %d with data",
                       first, last, n_frames, len(table.frames))
    K, J = len(table.track_ids), len(table.joints)
    labels = [f"track{int(k)}_{j}" for k in table.track_ids for j in table.joints]
    xyz = np.full((n_frames, K * J, 3), np.nan)
    xyz[table.frames - first] = table.points.reshape(len(table.frames), K * J, 3) * 1000.0  # m -> mm
    valid = np.all(np.isfinite(xyz), axis=2)  # (F, P)
    c3d = ezc3d.c3d()
    point = c3d["parameters"]["POINT"]
    point["RATE"]["value"] = [fps]
    point["LABELS"]["value"] = tuple(labels)
    point["UNITS"]["value"] = ["mm"]
    c3d.add_parameter("POINT", "X_SCREEN", "+X")
    c3d.add_parameter("POINT", "Y_SCREEN", "+Z")
    data = np.ones((4, K * J, n_frames))
    data[:3] = np.transpose(xyz, (2, 1, 0))
    residuals = np.where(valid.T, 0.0, -1.0)[None]  # 0: valid (computed), -1: invalid, C3D's convention
    c3d["data"]["points"] = data
    c3d["data"]["meta_points"] = {"residuals": residuals}
    if first > _C3D_FIRST_FRAME_MAX:
        logger.warning("first frame %d does not fit the C3D header (16 bits); C3D frames start at 1", first)
        first = 0
    c3d["header"]["points"]["first_frame"] = first  # ezc3d's 0-based first frame: C3D frame first + 1
    path = Path(path)
    with atomic_path(path, suffix=".tmp.c3d") as tmp:
        c3d.write(tmp)  # ezc3d writes to a path (it would append .c3d to any other suffix)
    return path


def read_c3d(path: str | os.PathLike) -> C3dData:
    """Read the points of a ``.c3d`` file (with ezc3d), in metres.

    Raises
    ------
    InputError
        The file is missing or ezc3d cannot read it; units other than mm or m.
    ImportError
        ezc3d is not installed.
    """
    ezc3d = _ezc3d()
    path = Path(path)
    if not path.is_file():
        raise InputError("file not found", path)
    try:
        c3d = ezc3d.c3d(str(path))
    except Exception as e:  # ezc3d raises RuntimeError or IOError from C++ for malformed files
        raise InputError(f"not a readable C3D file ({e})", path) from None
    point = c3d["parameters"]["POINT"]
    labels: list[str] = list(point["LABELS"]["value"])
    i = 2
    while f"LABELS{i}" in point:
        labels.extend(point[f"LABELS{i}"]["value"])
        i += 1
    units = str(point["UNITS"]["value"][0]).strip() if len(point["UNITS"]["value"]) else "mm"
    scale = {"mm": 1e-3, "m": 1.0}.get(units)
    if scale is None:
        raise InputError(f"POINT:UNITS must be mm or m; got {units!r}", path)
    data = c3d["data"]["points"]  # (4, P, F)
    residuals = c3d["data"]["meta_points"]["residuals"][0]  # (P, F)
    pts = np.transpose(data[:3], (2, 1, 0)) * scale
    pts[(residuals < 0).T] = np.nan
    first = int(c3d["header"]["points"]["first_frame"])
    frames = np.arange(first, first + pts.shape[0], dtype=np.int64)
    return C3dData(tuple(labels[: pts.shape[1]]), frames, pts, float(point["RATE"]["value"][0]), units)
