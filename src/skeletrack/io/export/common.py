"""What the export formats share: all tracks on one frame grid (:class:`PointTable`), the check
of a track and the text of a number."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...structures import Reconstruction, Track, check_fps

__all__ = ["PointTable", "point_table"]

_DECIMALS = 6  # micrometres, as OUT.json
_TIME_DECIMALS = 9


def _check_track(track: Track, num_joints: int) -> tuple[np.ndarray, np.ndarray]:
    frames = np.asarray(track.frames)
    points = np.asarray(track.points, dtype=float)
    if frames.ndim != 1 or (frames.size and frames.dtype.kind not in "iu"):
        raise ValueError(f"track {track.id}: frames must be (T,) integers; got {frames.dtype} {frames.shape}")
    if points.shape != (len(frames), num_joints, 3):
        raise ValueError(f"track {track.id}: points must be ({len(frames)}, {num_joints}, 3); got {points.shape}")
    if len(frames) > 1 and np.any(np.diff(frames) <= 0):
        raise ValueError(f"track {track.id}: frames must be strictly increasing")
    return frames.astype(np.int64), points


@dataclass(frozen=True)
class PointTable:
    """All tracks on one frame grid (what the ``.npz`` holds).

    Attributes
    ----------
    frames : (F,) int64, input frame numbers, ascending.
    track_ids : (K,) int64, ascending.
    joints : tuple of str, the J joint names.
    points : (F, K, J, 3) float64, metres; NaN where a joint is missing or the track absent.
    present : (F, K) bool, whether track k exists at frame t.
    fps : float or None
    skeleton : str or None, the layout's name.
    """

    frames: np.ndarray
    track_ids: np.ndarray
    joints: tuple[str, ...]
    points: np.ndarray
    present: np.ndarray
    fps: float | None = None
    skeleton: str | None = None


def point_table(rec: Reconstruction, fps: float | None = None) -> PointTable:
    """Every track of a reconstruction on the grid of its frames.

    Parameters
    ----------
    rec : Reconstruction
    fps : float, optional
        Stored in the table (``rec.fps`` when omitted).

    Returns
    -------
    PointTable
        Over the union of ``rec.frames`` and the tracks' frames; tracks by ascending id.

    Raises
    ------
    ValueError
        A track whose points are not ``(T, J, 3)``, whose frames are not increasing, or two
        tracks with the same id; a bad fps.
    """
    sk = rec.skeleton
    J = sk.num_joints
    tracks = sorted(rec.tracks, key=lambda t: int(t.id))
    ids = np.array([int(t.id) for t in tracks], dtype=np.int64)
    if len(np.unique(ids)) != len(ids):
        raise ValueError(f"track ids must be unique; got {ids.tolist()}")
    checked = [_check_track(t, J) for t in tracks]
    frames = np.unique(np.concatenate([np.asarray(rec.frames, dtype=np.int64)] + [f for f, _ in checked]))
    points = np.full((len(frames), len(tracks), J, 3), np.nan)
    present = np.zeros((len(frames), len(tracks)), dtype=bool)
    for k, (tf, tp) in enumerate(checked):
        rows = np.searchsorted(frames, tf)
        points[rows, k] = tp
        present[rows, k] = True
    fps = check_fps(fps if fps is not None else rec.fps, required=False)
    return PointTable(frames, ids, tuple(sk.joints), points, present, fps, sk.name)


def _fmt(values: np.ndarray, decimals: int) -> list[str]:
    """Numbers as fixed-point text, NaN as an empty field."""
    return ["" if v != v else f"{v:.{decimals}f}" for v in values.tolist()]
