"""The links of Algorithm 2 (paper 3.3) between skeletons of different frames.

The cost between skeletons of frames t1 < t2 is the mean distance of the joints both have
(Eq. 12); candidates are ranked by that cost divided by the intersection-over-union of their joint
sets. Links are made greedily, first between consecutive frames, then for gaps of 2, 3, ... up to
``max_gap_frames``, accepting a candidate when its cost is within a tolerance and never giving a
skeleton two successors or predecessors. Tracks are the chains of links.

What the cost measures the later skeleton against is the link rule (``TrackingParams.link_rule``):

- ``"predicted"`` (the default): where the earlier skeleton's track is heading. Every skeleton
  gets its track's velocity when it arrives (:func:`_motion`: its mean joint displacement from the
  oldest of its track's skeletons within ``velocity_window_frames``), and the candidate is
  compared with the earlier skeleton moved on at that velocity, within
  ``TrackingParams.motion_tolerance_m`` (noise, the limbs, the body's acceleration). A skeleton
  with no predecessor has no velocity: its first link is bounded by ``top_speed_mps`` from its
  position (``TrackingParams.first_link_m``), and first links are made after the links of the
  skeletons that have a velocity (each gap 1 first; :func:`_link_into`).
- ``"speed"`` (the paper's): the earlier skeleton as it is, within tau_S = ``noise_m +
  max_speed_mps * gap / fps``.

:func:`link_offline` and the incremental tracker make the links in one order, frame by frame
(:func:`_link_into`; see :mod:`skeletrack.tracking.incremental`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .params import TrackingParams

__all__ = ["skeleton_cost", "link_offline"]


class Motion(NamedTuple):
    """A skeleton's velocity, from its track's recent frames (the predicted link rule).

    Attributes
    ----------
    velocity : (3,) float64, metres per frame, the mean displacement of the joints
    span : int, frames between the two skeletons it is measured from
    """

    velocity: np.ndarray
    span: int


def skeleton_cost(A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 12 and the intersection-over-union of joint sets, for all pairs.

    Parameters
    ----------
    A : (K, J, 3), B : (L, J, 3) float64, metres, NaN where missing

    Returns
    -------
    cost : (K, L) float64, metres (inf where no joint is shared)
    iou : (K, L) float64
    """
    pa = np.isfinite(A[..., 0])
    pb = np.isfinite(B[..., 0])
    both = pa[:, None] & pb[None]
    union = (pa[:, None] | pb[None]).sum(axis=-1)
    d = np.linalg.norm(A[:, None] - B[None], axis=-1)
    n = both.sum(axis=-1)
    total = np.where(both, d, 0.0).sum(axis=-1)
    cost = np.divide(total, n, out=np.full(n.shape, np.inf), where=n > 0)
    iou = np.divide(n, union, out=np.zeros(n.shape), where=union > 0)
    return cost, iou


def mean_displacement(A: np.ndarray, B: np.ndarray) -> np.ndarray | None:
    """(3,) mean of ``B - A`` over the joints both (J, 3) skeletons have, metres; None without any."""
    both = np.isfinite(A[:, 0]) & np.isfinite(B[:, 0])
    if not both.any():
        return None
    return (B[both] - A[both]).mean(axis=0)


def _motion(key: tuple[int, int], pred: dict, points: dict, window: int) -> Motion | None:
    """The velocity of skeleton ``key`` = (frame, k) from its track: its mean joint displacement
    from the oldest of its predecessors within ``window`` frames that shares joints with it (at
    least the one before), per frame. None for a skeleton without a predecessor (or sharing no
    joint with any of them)."""
    f, k = key
    back = [pred[key]] if key in pred else []
    while back and back[-1] in pred and f - pred[back[-1]][0] <= window:
        back.append(pred[back[-1]])
    for s, j in reversed(back):
        d = mean_displacement(points[s][j], points[f][k])
        if d is not None:
            return Motion(d / (f - s), f - s)
    return None


def _candidates(A: np.ndarray, motions: list, B: np.ndarray, gap: int, params: TrackingParams,
                fps: float | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eq. 12 cost, IoU and tolerance (K, L) of linking each skeleton of ``A`` to each of ``B``,
    ``gap`` frames later, under ``params.link_rule``."""
    if not params.predicted:
        cost, iou = skeleton_cost(A, B)
        return cost, iou, np.full(cost.shape, float(params.tau_s(gap, fps)))
    rate = fps or params.fps
    moving = np.array([m is not None for m in motions])
    velocity = np.array([m.velocity if m is not None else np.zeros(3) for m in motions]).reshape(len(A), 3)
    span_s = np.array([m.span if m is not None else 0 for m in motions], dtype=float) / rate
    cost, iou = skeleton_cost(A + velocity[:, None] * gap, B)  # each skeleton moved on at its velocity
    gap_s = gap / rate
    tol = np.where(moving, params.motion_tolerance_m(gap_s, np.linalg.norm(velocity, axis=1) * rate,
                                                     gap_s * (gap_s + span_s)),
                   params.first_link_m(gap, fps))
    return cost, iou, np.broadcast_to(tol[:, None], cost.shape)


def _link_pair(cost: np.ndarray, iou: np.ndarray, tol: np.ndarray, free_a: np.ndarray,
               free_b: np.ndarray) -> list[tuple[int, int]]:
    """Greedy links between two frames' free skeletons (one gap level, one frame pair): ranked by
    cost / IoU, accepted below the tolerance."""
    with np.errstate(invalid="ignore", divide="ignore"):
        rank = np.where(iou > 0, cost / iou, np.inf)
    ok = (cost < tol) & free_a[:, None] & free_b[None] & np.isfinite(rank)
    ia, ib = np.nonzero(ok)
    if len(ia) == 0:
        return []
    order = np.lexsort((ib, ia, rank[ia, ib]))
    used_a, used_b, out = set(), set(), []
    for k in order:
        a, b = int(ia[k]), int(ib[k])
        if a in used_a or b in used_b:
            continue
        used_a.add(a)
        used_b.add(b)
        out.append((a, b))
    return out


def _link_into(succ: dict, pred: dict, motion: dict, points: dict, f: int, params: TrackingParams,
               fps: float | None) -> None:
    """Make the links that end at frame ``f`` (whose skeletons ``points[f]`` holds), gap 1 first,
    among the skeletons without a successor or predecessor yet, then give ``f``'s skeletons their
    motion (predicted rule; the skeletons with a velocity link before those without, each gap 1
    first). ``succ``, ``pred`` and ``motion`` are updated.

    The offline and incremental trackers both link through it, in this order: a link from frame S
    depends on the velocity of S's skeletons, so on the links into S, which are all made when S
    arrives (and under the speed rule the order does not matter: module docstring of
    :mod:`skeletrack.tracking.incremental`).
    """
    B = points[f]
    earlier = [(f - gap, gap) for gap in range(1, params.max_gap_frames + 1) if f - gap in points]
    motions = {s: [motion.get((s, k)) for k in range(len(points[s]))] for s, _ in earlier}
    candidates: dict = {}  # s -> (cost, iou, tol), computed once for both passes
    # Predicted rule: the tracks that have a velocity link first (gap 1 first), then the first
    # links of new tracks (gap 1 first), which only a top speed bounds: a skeleton that broke a
    # track (grossly wrong joints) starts a track of its own, and would otherwise take the next
    # frame's skeleton at gap 1 from the track it broke, whose gap-2 link is the better one.
    for moving in ((True, False) if params.predicted else (None,)):
        for s, gap in earlier:
            # Plain lists for the tests: most frames have nothing left to link, and NumPy's any() on
            # a handful of booleans costs more than the list.
            free_a = [(s, k) not in succ and (moving is None or (m is not None) == moving)
                      for k, m in enumerate(motions[s])]
            if not any(free_a):
                continue
            free_b = [(f, k) not in pred for k in range(len(B))]
            if not any(free_b):
                break
            if s not in candidates:
                candidates[s] = _candidates(points[s], motions[s], B, gap, params, fps)
            for a, b in _link_pair(*candidates[s], np.array(free_a, dtype=bool), np.array(free_b, dtype=bool)):
                succ[(s, a)] = (f, b)
                pred[(f, b)] = (s, a)
    if params.predicted:
        for k in range(len(B)):
            m = _motion((f, k), pred, points, params.velocity_window_frames)
            if m is not None:
                motion[(f, k)] = m


def link_offline(frames: list[int], points: list[np.ndarray], params: TrackingParams = TrackingParams(),
                 fps: float | None = None) -> tuple[dict, dict]:
    """Algorithm 2's links over a whole sequence, frame by frame (gap 1 first for each frame), as
    the incremental tracker makes them.

    Parameters
    ----------
    frames : list of int, ascending frame numbers
    points : list of (K_t, J, 3) float64, metres, the skeletons of each frame

    Returns
    -------
    succ, pred : dict (frame, k) -> (frame, k)
    """
    succ: dict = {}
    pred: dict = {}
    motion: dict = {}
    by_frame: dict = {}
    for f, P in zip(frames, points):
        by_frame[f] = P
        _link_into(succ, pred, motion, by_frame, f, params, fps)
    return succ, pred


def _chains(frames: list[int], points: list[np.ndarray], pred: dict, succ: dict) -> list[list[tuple[int, int]]]:
    """Tracks as chains of (frame, k), in the order of their first skeleton (frame, then k)."""
    out = []
    for f, P in zip(frames, points):
        for k in range(len(P)):
            if (f, k) in pred:
                continue
            chain = [(f, k)]
            while chain[-1] in succ:
                chain.append(succ[chain[-1]])
            out.append(chain)
    return out
