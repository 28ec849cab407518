"""Building a window's factor graph: reprojection, smoothness, bone lengths, and a research
script's own factors (the ``extra_factors`` hook).

Variables are one ``Point3`` per (frame, joint) of the window that has a value, keyed
``t * J + j`` with t the frame's index in the window (:func:`skeletrack.factors.joint_key`).
Factor families and their noise: :mod:`skeletrack.factors` and ``factors/`` in the repository.
"""

from __future__ import annotations

from typing import Callable, Iterable

import numpy as np

from .._compat import LazyModule
from ..factors import add_bone_factors, add_reprojection_factors, add_smoothness_factors, joint_key
from .params import RefinementParams

gtsam = LazyModule("gtsam")  # imported when the first graph is built

__all__ = ["ExtraFactors", "WindowKeys", "windows", "base_graph", "with_bones", "initial_values", "bone_lengths",
           "adaptive_acceleration_sigma", "separate_coincident"]

#: ``fn(track_id, frames, key) -> iterable of gtsam factors``: factors a research script adds to
#: every window's graph (see :func:`skeletrack.refinement.refine_track`).
ExtraFactors = Callable[[int, np.ndarray, "WindowKeys"], Iterable]


class WindowKeys:
    """The GTSAM keys of a window's joints, for ``extra_factors``: ``key(frame, joint)``.

    Parameters
    ----------
    frames : (W,) int, the window's frame numbers (the input's)
    present : (W, J) bool, which joints have a variable

    Example
    -------
    >>> def floor(track_id, frames, key):
    ...     model = gtsam.noiseModel.Isotropic.Sigma(3, 0.01)
    ...     return [gtsam.PriorFactorPoint3(key(f, 0), np.zeros(3), model) for f in frames if key.has(f, 0)]
    """

    def __init__(self, frames: np.ndarray, present: np.ndarray):
        self.frames = np.asarray(frames)
        self.present = present
        self.num_joints = present.shape[1]
        self._index = {int(f): t for t, f in enumerate(self.frames.tolist())}

    def has(self, frame: int, joint: int) -> bool:
        """Does the window hold a variable for this joint at this frame?"""
        t = self._index.get(int(frame))
        return t is not None and 0 <= joint < self.num_joints and bool(self.present[t, joint])

    def __call__(self, frame: int, joint: int) -> int:
        """The key of ``joint``'s Point3 at ``frame``.

        Raises
        ------
        KeyError
            The window has no variable there (the frame is outside it, or the joint has no value
            in that frame: ask :meth:`has` first).
        """
        if not self.has(frame, joint):
            where = "is not in this window" if int(frame) not in self._index else f"has no joint {joint}"
            raise KeyError(f"frame {frame} {where} (window frames {self.frames[0]}..{self.frames[-1]})")
        return joint_key(self._index[int(frame)], int(joint), self.num_joints)

    def __repr__(self) -> str:
        return f"WindowKeys(frames {self.frames[0]}..{self.frames[-1]}, {int(self.present.sum())} variables)"


def windows(T: int, params: RefinementParams) -> list[tuple[int, int, int, int]]:
    """(start, stop, keep_from, keep_to): windows over [0, T) and the part each contributes.

    As few windows of at most ``window_frames`` as cover the track with ``overlap_frames`` shared
    between neighbours, spread evenly; each contributes up to the middle of its overlaps.
    """
    W, O = params.window_frames, params.overlap_frames
    if T <= W:
        return [(0, T, 0, T)]
    n = int(np.ceil((T - O) / (W - O)))
    length = int(np.ceil((T + (n - 1) * O) / n))
    starts = [int(round(i * (T - length) / (n - 1))) for i in range(n)]
    out = []
    for i, s in enumerate(starts):
        keep_from = 0 if i == 0 else (s + starts[i - 1] + length) // 2
        keep_to = T if i == n - 1 else (starts[i + 1] + s + length) // 2
        out.append((s, s + length, keep_from, keep_to))
    return out


def base_graph(cameras: list, init: np.ndarray, obs_px: np.ndarray, obs_conf: np.ndarray, dt: float,
               params: RefinementParams, track_id: int = -1, frames: np.ndarray | None = None,
               extra_factors: ExtraFactors | None = None) -> tuple[gtsam.NonlinearFactorGraph, int]:
    """The factors of a window that stay the same between passes: reprojection, smoothness and
    the hook's factors (the bones change between passes: :func:`with_bones`).

    Returns
    -------
    graph, number of factors
    """
    present = np.all(np.isfinite(init), axis=-1)
    graph = gtsam.NonlinearFactorGraph()
    n = add_reprojection_factors(graph, cameras, obs_px, obs_conf, present, params.noise, init)
    if params.smoothness:
        n += add_smoothness_factors(graph, present, dt, params.noise)
    if extra_factors is not None:
        n += _add_extra(graph, extra_factors, track_id, np.asarray(frames), present)
    return graph, n


def _add_extra(graph, fn: ExtraFactors, track_id: int, frames: np.ndarray, present: np.ndarray) -> int:
    """Add what ``fn(track_id, frames, key)`` returns (factors, a graph, one factor or None); a clear
    error for anything else."""
    out = fn(int(track_id), frames, WindowKeys(frames, present))
    if out is None:
        return 0
    if isinstance(out, gtsam.NonlinearFactor):
        out = [out]
    elif isinstance(out, gtsam.NonlinearFactorGraph):
        out = [out.at(i) for i in range(out.size())]
    try:
        out = iter(out)
    except TypeError:
        raise TypeError(f"extra_factors returned {type(out).__name__} for track {track_id}; it must return GTSAM "
                        "factors (a list of them, a NonlinearFactorGraph, or one factor)") from None
    count = 0
    for factor in out:
        if not isinstance(factor, gtsam.NonlinearFactor):
            raise TypeError(f"extra_factors returned {type(factor).__name__!s} for track {track_id}; it must return "
                            "GTSAM factors (gtsam.NonlinearFactor, e.g. gtsam.PriorFactorPoint3)")
        graph.add(factor)
        count += 1
    return count


def with_bones(base: gtsam.NonlinearFactorGraph, present: np.ndarray, bones: np.ndarray,
               lengths: np.ndarray | None, params: RefinementParams) -> tuple[gtsam.NonlinearFactorGraph, int]:
    """A copy of ``base`` with the bone factors added (none before their lengths are measured)."""
    graph = base.clone()
    n = 0
    if params.bones and lengths is not None:
        n = add_bone_factors(graph, present, bones, lengths, params.noise)
    return graph, n


def initial_values(init: np.ndarray) -> tuple[gtsam.Values, np.ndarray]:
    """The window's variables at their initial joints, and which (frame, joint) they are (T, J)."""
    T, J, _ = init.shape
    present = np.all(np.isfinite(init), axis=-1)
    values = gtsam.Values()
    for t, j in zip(*np.nonzero(present)):
        values.insertPoint3(joint_key(t, j, J), init[t, j])
    return values, present


def bone_lengths(points: np.ndarray, bones: np.ndarray, flip: np.ndarray | None = None) -> np.ndarray:
    """Each bone's length over a track: the median of its per-frame lengths, metres.

    Parameters
    ----------
    points : (T, J, 3), bones : (B, 2)
    flip : (J,) int, optional: with it, a bone and its mirror image share the mean of their medians

    Returns
    -------
    (B,) float64, NaN for a bone never seen whole.
    """
    L = np.linalg.norm(points[:, bones[:, 0]] - points[:, bones[:, 1]], axis=-1)  # (T, B)
    seen = np.isfinite(L).any(axis=0)
    med = np.full(L.shape[1], np.nan)
    if seen.any():
        med[seen] = np.nanmedian(L[:, seen], axis=0)
    if flip is None:
        return med
    index = {tuple(sorted(map(int, b))): i for i, b in enumerate(bones)}
    out = med.copy()
    for i, (a, b) in enumerate(bones):
        twin = index.get(tuple(sorted((int(flip[a]), int(flip[b])))))
        if twin is not None and twin != i and np.isfinite(med[i]) and np.isfinite(med[twin]):
            out[i] = 0.5 * (med[i] + med[twin])
    return out


def adaptive_acceleration_sigma(points: np.ndarray, fps: float, params: RefinementParams) -> float:
    """The acceleration sigma for a track's second solve: its mean joint acceleration, m/s^2.

    ``|x[t-1] - 2 x[t] + x[t+1]| * fps^2`` over every joint and consecutive frames where all
    three exist, averaged, then clipped to ``[adaptive_min_mps2, adaptive_max_mps2]``; the
    configured ``acceleration_sigma_mps2`` when no such triple exists.

    Parameters
    ----------
    points : (T, J, 3) float64, metres (NaN where missing): the first solve's result
    fps : float
    params : RefinementParams
    """
    if len(points) < 3:
        return params.noise.acceleration_sigma_mps2
    acc = np.linalg.norm(points[:-2] - 2 * points[1:-1] + points[2:], axis=-1) * fps ** 2
    ok = np.isfinite(acc)
    if not ok.any():
        return params.noise.acceleration_sigma_mps2
    return float(np.clip(acc[ok].mean(), params.adaptive_min_mps2, params.adaptive_max_mps2))


def separate_coincident(points: np.ndarray, bones: np.ndarray, gap_m: float = 1e-3) -> np.ndarray:
    """Move apart a bone's two joints that start at one point: the bone factor's Jacobian is NaN
    there, and LM would then reject every step of the window."""
    d = np.linalg.norm(points[:, bones[:, 0]] - points[:, bones[:, 1]], axis=-1)  # (T, B)
    bad = d < gap_m
    if not np.any(bad):
        return points
    out = points.copy()
    for t, b in zip(*np.nonzero(bad)):
        out[t, bones[b, 1]] = out[t, bones[b, 0]] + np.array([gap_m, 0.0, 0.0])
    return out
