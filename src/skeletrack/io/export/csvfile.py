"""Long-format CSV, written at once (:func:`write_csv`) or frame by frame (:class:`CsvStream`).

``.csv`` (:func:`write_csv`): long format, one row per (frame, track, joint) where the track
exists, ``frame,time,track,joint,x,y,z`` (``time`` only when fps is given), empty ``x,y,z`` for a
missing joint; rows by frame, then track id, then joint order.
"""

from __future__ import annotations

import csv
import io
import os
from pathlib import Path
from typing import Sequence

import numpy as np

from ...errors import InputError
from ...structures import Reconstruction, check_fps
from .._util import atomic_file, read_text
from .common import _DECIMALS, _TIME_DECIMALS, PointTable, _fmt, point_table

__all__ = ["write_csv", "CsvStream", "read_csv"]


def write_csv(
    rec: Reconstruction,
    path: str | os.PathLike,
    fps: float | None = None,
    *,
    decimals: int = _DECIMALS,
) -> Path:
    """Write every track as a long-format CSV: ``frame,time,track,joint,x,y,z`` (module docstring).

    Parameters
    ----------
    rec : Reconstruction
    path : path-like
    fps : float, optional
        Frame rate, Hz; the ``time`` column (``frame / fps``) is written only when it is given.
    decimals : int
        Decimals of x, y, z (metres, world frame).

    Returns
    -------
    Path

    Raises
    ------
    ValueError
        fps <= 0 or not finite; malformed tracks.

    Example
    -------
    >>> write_csv(rec, "out.csv", fps=30)  # doctest: +SKIP
    """
    fps = check_fps(fps, required=False)
    table = point_table(rec, fps)
    with CsvStream(path, table.joints, fps, decimals=decimals) as out:
        for t, frame in enumerate(table.frames.tolist()):
            k = np.flatnonzero(table.present[t])
            out.write_frame(frame, table.track_ids[k], table.points[t, k])
    return Path(path)


class CsvStream:
    """The long-format CSV of :func:`write_csv`, written frame by frame (streaming runs).

    Rows go to a temporary file beside ``path``, moved onto it when the ``with`` block ends without
    an exception; an interrupted run leaves the previous file (or none), never a truncated one.

    Example
    -------
    >>> with CsvStream("out.csv", detections.skeleton.joints, fps=30) as out:  # doctest: +SKIP
    ...     for done in skeletrack.pipeline.stream(detections):
    ...         out.write_frame(done.frame, done.ids, done.points)
    """

    def __init__(self, path: str | os.PathLike, joints: Sequence[str], fps: float | None = None, *,
                 decimals: int = _DECIMALS):
        self.path = Path(path)
        self.joints = list(joints)
        self.fps = check_fps(fps, required=False)
        self.decimals = decimals
        self.rows = 0
        self._cm = None
        self._f = None

    def __enter__(self) -> "CsvStream":
        self._cm = atomic_file(self.path)
        self._f = self._cm.__enter__()
        self._f.write("frame,time,track,joint,x,y,z\n" if self.fps else "frame,track,joint,x,y,z\n")
        return self

    def write_frame(self, frame: int, ids: np.ndarray, points: np.ndarray) -> None:
        """One frame's skeletons: ``ids (K,)`` track ids, ``points (K, J, 3)`` metres (NaN: missing)."""
        ids = np.asarray(ids, dtype=np.int64)
        points = np.asarray(points, dtype=float)
        if points.shape != (len(ids), len(self.joints), 3):
            raise ValueError(f"frame {frame}: points must be ({len(ids)}, {len(self.joints)}, 3); got {points.shape}")
        lead = f"{frame},{frame / self.fps:.{_TIME_DECIMALS}f}," if self.fps else f"{frame},"
        for k in np.argsort(ids, kind="stable").tolist():
            values = _fmt(points[k].reshape(-1), self.decimals)
            self._f.write("".join(f"{lead}{int(ids[k])},{j},{values[3 * i]},{values[3 * i + 1]},{values[3 * i + 2]}\n"
                                  for i, j in enumerate(self.joints)))
            self.rows += len(self.joints)

    def __exit__(self, *exc) -> bool:
        return bool(self._cm.__exit__(*exc))


def read_csv(path: str | os.PathLike) -> PointTable:
    """Read a CSV written by :func:`write_csv` back into a :class:`PointTable`.

    ``fps`` is recovered from the ``time`` column when there is one (None otherwise); ``skeleton``
    is None.

    Raises
    ------
    InputError
        Another header, non-numeric values, a joint order that differs between rows.
    """
    path = Path(path)
    rows = list(csv.reader(io.StringIO(read_text(path))))
    header = rows[0] if rows else []
    if header not in (["frame", "time", "track", "joint", "x", "y", "z"], ["frame", "track", "joint", "x", "y", "z"]):
        raise InputError(f"expected the header frame,[time,]track,joint,x,y,z; got {','.join(header)}", path)
    has_time = "time" in header
    body = rows[1:]
    try:
        frame_col = np.array([int(r[0]) for r in body], dtype=np.int64)
        track_col = np.array([int(r[2 if has_time else 1]) for r in body], dtype=np.int64)
        xyz = np.array([[float(v) if v else np.nan for v in r[-3:]] for r in body]).reshape(-1, 3)
        times = np.array([float(r[1]) for r in body]) if has_time else None
    except (ValueError, IndexError):
        raise InputError("rows must hold integer frame and track, and numbers or empty x, y, z", path) from None
    joint_col = [r[3 if has_time else 2] for r in body]
    joints: list[str] = []
    for j in joint_col:
        if j in joints:
            break
        joints.append(j)
    J = len(joints)
    if J == 0 or len(body) % J or joint_col != joints * (len(body) // J):
        raise InputError("every (frame, track) must list the same joints in the same order", path)
    frames, ids = np.unique(frame_col), np.unique(track_col)
    points = np.full((len(frames), len(ids), J, 3), np.nan)
    present = np.zeros((len(frames), len(ids)), dtype=bool)
    t = np.searchsorted(frames, frame_col[::J])
    k = np.searchsorted(ids, track_col[::J])
    points[t, k] = xyz.reshape(-1, J, 3)
    present[t, k] = True
    fps = None
    if times is not None:
        ok = times > 0
        if np.any(ok):
            fps = float(np.median(frame_col[ok] / times[ok]))
    return PointTable(frames, ids, tuple(joints), points, present, fps, None)
