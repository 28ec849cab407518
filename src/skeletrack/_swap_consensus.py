"""Compiled core of the swap consensus (see :func:`skeletrack.correction.swaps_against_skeletons`).

One call handles one person and one limb pair: RANSAC over pose pairs and their two relative
orientations, every other pose taking the orientation that fits best. The geometry is that of
:mod:`skeletrack.costs` (half-line point-to-ray distances, midpoints of common perpendiculars);
tests compare it with a NumPy transcription.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ._algorithm1 import _point_ray


@njit(cache=True)
def _midpoint(o1, d1, o2, d2, out):
    """Midpoint of the common perpendicular of two lines; False when they are parallel."""
    w0x, w0y, w0z = o1[0] - o2[0], o1[1] - o2[1], o1[2] - o2[2]
    b = d1[0] * d2[0] + d1[1] * d2[1] + d1[2] * d2[2]
    d = d1[0] * w0x + d1[1] * w0y + d1[2] * w0z
    e = d2[0] * w0x + d2[1] * w0y + d2[2] * w0z
    denom = 1.0 - b * b
    if not denom > 1e-12:
        return False
    s = (b * e - d) / denom
    t = (e - b * d) / denom
    for i in range(3):
        out[i] = 0.5 * (o1[i] + s * d1[i] + o2[i] + t * d2[i])
    return True


@njit(cache=True)
def consensus(centers, dirs, valid, pairs, gate, ratio, max_poses=8):
    """Which poses show the limb pair exchanged: (M,) bool.

    Parameters
    ----------
    centers : (M, 3) camera centre of each pose
    dirs : (M, J, 3) unit joint rays; valid : (M, J) bool
    pairs : (P, 2) int64, (left, right) joint indices
    gate : inlier distance, metres; ratio : a deciding pose's other orientation is at least 1/ratio
        times farther
    max_poses : hypotheses come from the pairs of the ``max_poses`` poses that see most of the
        limb pair's joints (ties: the earlier pose); all pairs when there are no more poses
    """
    M = centers.shape[0]
    P = pairs.shape[0]
    out = np.zeros(M, np.bool_)
    X = np.full((2, P, 3), np.nan)  # hypothesis: side (0 left, 1 right), pair
    mean = np.empty((M, 2))
    cnt = np.zeros((M, 2), np.int64)
    best_mean = np.empty((M, 2))
    best_cnt = np.zeros((M, 2), np.int64)
    best_score = -np.inf
    any_obs = False
    for m in range(M):
        for p in range(P):
            if valid[m, pairs[p, 0]] or valid[m, pairs[p, 1]]:
                any_obs = True
    if not any_obs or M < 2:
        return out
    # The poses that make hypotheses: those seeing most of the pair's joints.
    seen = np.zeros(M, np.int64)
    for m in range(M):
        for p in range(P):
            seen[m] += valid[m, pairs[p, 0]] + valid[m, pairs[p, 1]]
    H = min(M, max_poses)
    order = np.sort(np.argsort(-seen, kind="mergesort")[:H])  # hypotheses in pose order
    for ia in range(H):
        for ib in range(ia + 1, H):
            a, b = order[ia], order[ib]
            for s in range(2):
                # a as labelled, b as labelled (s = 0) or exchanged (s = 1).
                for side in range(2):
                    for p in range(P):
                        ja = pairs[p, side]
                        jb = pairs[p, side if s == 0 else 1 - side]
                        X[side, p, 0] = np.nan
                        if valid[a, ja] and valid[b, jb]:
                            if not _midpoint(centers[a], dirs[a, ja], centers[b], dirs[b, jb], X[side, p]):
                                X[side, p, 0] = np.nan
                inliers = 0
                trunc = 0.0
                for m in range(M):
                    for o in range(2):
                        tot, c = 0.0, 0
                        for side in range(2):
                            for p in range(P):
                                j = pairs[p, side if o == 0 else 1 - side]
                                x = X[side, p]
                                if valid[m, j] and np.isfinite(x[0]):
                                    tot += _point_ray(x[0], x[1], x[2], centers[m, 0], centers[m, 1], centers[m, 2],
                                                      dirs[m, j, 0], dirs[m, j, 1], dirs[m, j, 2])
                                    c += 1
                        cnt[m, o] = c
                        mean[m, o] = tot / c if c > 0 else np.inf
                    bm = min(mean[m, 0], mean[m, 1])
                    if bm < gate:
                        inliers += 1
                    trunc += bm if bm < gate else gate
                score = inliers - trunc / (gate * M + 1)
                if score > best_score:
                    best_score = score
                    best_mean[:, :] = mean
                    best_cnt[:, :] = cnt
    # Decide from the best hypothesis.
    n_inl = 0
    exchanged = np.zeros(M, np.bool_)
    kept = np.zeros(M, np.bool_)
    for m in range(M):
        s_best = 0 if best_mean[m, 0] <= best_mean[m, 1] else 1
        best = best_mean[m, s_best]
        other = best_mean[m, 1 - s_best]
        if best < gate:
            n_inl += 1
        decisive = (best < gate and best_cnt[m, 0] >= 2 and best_cnt[m, 1] >= 2
                    and best < ratio * other and other >= gate)
        if decisive:
            if s_best == 1:
                exchanged[m] = True
            else:
                kept[m] = True
    if n_inl < 3:
        return out
    n_ex, n_kept = exchanged.sum(), kept.sum()
    if n_ex > n_kept:
        return kept  # the mirror image: same geometry, fewer poses exchanged
    if n_ex == n_kept:
        return out
    return exchanged


@njit(cache=True)
def consensus_groups(centers, dirs, valid, members, offsets, pairs, gate, ratio, max_poses):
    """:func:`consensus` of every group in one call: (N,) bool over all poses.

    ``members[offsets[g]:offsets[g + 1]]`` are the poses of group g.
    """
    out = np.zeros(valid.shape[0], np.bool_)
    for g in range(offsets.shape[0] - 1):
        idx = members[offsets[g]:offsets[g + 1]]
        orient = consensus(centers[idx], dirs[idx], valid[idx], pairs, gate, ratio, max_poses)
        for e in range(idx.shape[0]):
            if orient[e]:
                out[idx[e]] = True
    return out


def warm_up() -> None:
    """Compile :func:`consensus_groups` for the argument types the pipeline passes (cached on disk)."""
    n, J = 3, 2
    consensus_groups(np.zeros((n, 3)), np.ones((n, J, 3)) / np.sqrt(3.0), np.ones((n, J), np.bool_),
                     np.arange(n, dtype=np.intp), np.array([0, n], np.intp), np.array([[0, 1]], np.int64), 0.1, 0.5, 8)
