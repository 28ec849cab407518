"""NumPy arrays.

``.npz`` (:func:`write_npz`): arrays ``frames (F,) int64``, ``track_ids (K,) int64``,
``points (F, K, J, 3) float64`` metres (NaN where a joint is missing or the track absent),
``present (F, K) bool``, ``joints (J,) str``, ``fps`` (NaN when unknown), ``skeleton``, ``units``
(``"m"``), ``schema`` (``"skeletrack.points/1"``); loadable with ``np.load`` without pickles.
"""

from __future__ import annotations

import io
import math
import os
from pathlib import Path

import numpy as np

from ...errors import InputError
from ...structures import Reconstruction, check_fps
from .._util import atomic_write_bytes
from .common import PointTable, point_table

__all__ = ["write_npz", "read_npz"]

_NPZ_SCHEMA = "skeletrack.points/1"


def write_npz(rec: Reconstruction, path: str | os.PathLike, fps: float | None = None) -> Path:
    """Write every track as arrays in a compressed ``.npz`` (keys in the module docstring).

    Parameters
    ----------
    rec : Reconstruction
    path : path-like
    fps : float, optional
        Frame rate, Hz (``rec.fps`` when omitted; stored as NaN when unknown).

    Returns
    -------
    Path

    Raises
    ------
    ValueError
        fps <= 0 or not finite; malformed tracks.

    Example
    -------
    >>> write_npz(rec, "out.npz", fps=30)  # doctest: +SKIP
    >>> np.load("out.npz")["points"].shape  # doctest: +SKIP
    (300, 4, 25, 3)
    """
    table = point_table(rec, check_fps(fps, required=False))
    buf = io.BytesIO()
    np.savez_compressed(
        buf,
        schema=np.array(_NPZ_SCHEMA),
        frames=table.frames,
        track_ids=table.track_ids,
        points=table.points,
        present=table.present,
        joints=np.array(table.joints, dtype=str),
        fps=np.float64(table.fps if table.fps is not None else np.nan),
        skeleton=np.array(table.skeleton or ""),
        units=np.array("m"),
    )
    return atomic_write_bytes(path, buf.getvalue())


def read_npz(path: str | os.PathLike) -> PointTable:
    """Read an ``.npz`` written by :func:`write_npz` (no pickles are loaded).

    Raises
    ------
    InputError
        Not an npz, another schema, missing arrays or inconsistent shapes.
    """
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            doc = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise InputError("file not found", path) from None
    except (ValueError, OSError) as e:
        raise InputError(f"not a readable .npz file ({e})", path) from None
    if str(doc.get("schema", "")) != _NPZ_SCHEMA:
        raise InputError(f"schema must be {_NPZ_SCHEMA!r}; got {str(doc.get('schema'))!r}", path)
    missing = [k for k in ("frames", "track_ids", "points", "present", "joints", "fps") if k not in doc]
    if missing:
        raise InputError(f"missing arrays {missing}", path)
    frames, ids, points = doc["frames"], doc["track_ids"], doc["points"]
    joints = tuple(str(j) for j in doc["joints"].tolist())
    if points.shape != (len(frames), len(ids), len(joints), 3) or doc["present"].shape != points.shape[:2]:
        raise InputError(f"points {points.shape} and present {doc['present'].shape} do not fit frames "
                         f"{frames.shape}, track_ids {ids.shape}, joints ({len(joints)},)", path)
    fps = float(doc["fps"])
    return PointTable(frames.astype(np.int64), ids.astype(np.int64), joints, points.astype(float),
                      doc["present"].astype(bool), None if math.isnan(fps) else fps,
                      str(doc.get("skeleton", "")) or None)
