"""The links of Algorithm 2 (paper 3.3) between skeletons of different frames.

The cost between skeletons of frames t1 < t2 is the mean distance of the joints both have
(Eq. 12); candidates are ranked by that cost divided by the intersection-over-union of their joint
sets. Links are made greedily, first between consecutive frames, then for gaps of 2, 3, ... up to
``max_gap_frames``, accepting a candidate when its cost is below tau_S (the largest plausible
change over the gap) and never giving a skeleton two successors or predecessors. tau_S is really a
speed: ``noise_m + max_speed_mps * gap / fps``. Tracks are the chains of links.

:func:`link_offline` makes the links in the paper's offline order; the incremental tracker makes
the same ones frame by frame through :func:`_link_frames` (see :mod:`skeletrack.tracking.incremental`).
"""

from __future__ import annotations

import numpy as np

from .params import TrackingParams

__all__ = ["skeleton_cost", "link_offline"]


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


def _link_pair(A: np.ndarray, B: np.ndarray, free_a: np.ndarray, free_b: np.ndarray, tau: float) -> list[tuple[int, int]]:
    """Greedy links between two frames' free skeletons (one gap level, one frame pair)."""
    if not (np.any(free_a) and np.any(free_b)):
        return []
    cost, iou = skeleton_cost(A, B)
    with np.errstate(invalid="ignore", divide="ignore"):
        rank = np.where(iou > 0, cost / iou, np.inf)
    ok = (cost < tau) & free_a[:, None] & free_b[None] & np.isfinite(rank)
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


def link_offline(frames: list[int], points: list[np.ndarray], params: TrackingParams = TrackingParams(),
                 fps: float | None = None) -> tuple[dict, dict]:
    """Algorithm 2's links, in the paper's offline order (all gap-1 links, then gap 2, ...).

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
    index = {f: i for i, f in enumerate(frames)}
    for gap in range(1, params.max_gap_frames + 1):
        tau = float(params.tau_s(gap, fps))
        for f in frames:
            g = f + gap
            if g not in index:
                continue
            _link_frames(succ, pred, f, points[index[f]], g, points[index[g]], tau)
    return succ, pred


def _link_frames(succ: dict, pred: dict, s: int, A: np.ndarray, f: int, B: np.ndarray, tau: float) -> None:
    """Link the skeletons ``A`` of frame ``s`` to ``B`` of a later frame ``f`` (greedy, Eq. 12),
    among those without a successor or predecessor yet; ``succ`` and ``pred`` are updated.
    The offline and incremental trackers share it, so that they make the same links."""
    free_a = np.array([(s, k) not in succ for k in range(len(A))], dtype=bool)
    free_b = np.array([(f, k) not in pred for k in range(len(B))], dtype=bool)
    for a, b in _link_pair(A, B, free_a, free_b, tau):
        succ[(s, a)] = (f, b)
        pred[(f, b)] = (s, a)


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
