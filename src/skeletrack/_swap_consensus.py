"""Compiled core of the swap consensus (see :func:`skeletrack.correction.swaps_against_skeletons`).

One call handles one person and one limb pair: RANSAC over pose pairs and their two relative
orientations, every other pose taking the orientation that fits best. The geometry is that of
:mod:`skeletrack.costs` (half-line point-to-ray distances, midpoints of common perpendiculars);
tests compare it with a NumPy transcription.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ._algorithm1 import _point_ray, _ray_ray3


@njit(cache=True, inline="always")
def _midpoint(centers, dirs, a, ja, b, jb, out, side, p):
    """Midpoint of the common perpendicular of the lines of joint ``ja`` of pose ``a`` and joint
    ``jb`` of pose ``b``, written to ``out[side, p]``; False when they are parallel. Indices, not
    array views: a view per call cost more than the arithmetic."""
    w0x, w0y, w0z = centers[a, 0] - centers[b, 0], centers[a, 1] - centers[b, 1], centers[a, 2] - centers[b, 2]
    b_ = dirs[a, ja, 0] * dirs[b, jb, 0] + dirs[a, ja, 1] * dirs[b, jb, 1] + dirs[a, ja, 2] * dirs[b, jb, 2]
    d = dirs[a, ja, 0] * w0x + dirs[a, ja, 1] * w0y + dirs[a, ja, 2] * w0z
    e = dirs[b, jb, 0] * w0x + dirs[b, jb, 1] * w0y + dirs[b, jb, 2] * w0z
    denom = 1.0 - b_ * b_
    if not denom > 1e-12:
        return False
    s = (b_ * e - d) / denom
    t = (e - b_ * d) / denom
    for i in range(3):
        out[side, p, i] = 0.5 * (centers[a, i] + s * dirs[a, ja, i] + centers[b, i] + t * dirs[b, jb, i])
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
                            if not _midpoint(centers, dirs, a, ja, b, jb, X, side, p):
                                X[side, p, 0] = np.nan
                inliers = 0
                trunc = 0.0
                for m in range(M):
                    cx, cy, cz = centers[m, 0], centers[m, 1], centers[m, 2]
                    for o in range(2):
                        tot, c = 0.0, 0
                        for side in range(2):
                            for p in range(P):
                                j = pairs[p, side if o == 0 else 1 - side]
                                if valid[m, j] and np.isfinite(X[side, p, 0]):
                                    tot += _point_ray(X[side, p, 0], X[side, p, 1], X[side, p, 2], cx, cy, cz,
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


@njit(cache=True)
def best_matches(cam, num_cameras, i, k, mean):
    """Eq. 9: each pose's best match in every other camera (the first on ties).

    Parameters
    ----------
    cam : (N,) int64
    num_cameras : int
    i, k, mean : (P,) the pose pairs and their plain mean Eq. 1 cost (``PoseViews.pair_summary``)

    Returns
    -------
    best : (N, C) int64, the matching pose (-1: none); best_cost : (N, C) float64, metres
    """
    N = cam.shape[0]
    best = np.full((N, num_cameras), -1, np.int64)
    best_cost = np.full((N, num_cameras), np.inf)
    for p in range(i.shape[0]):
        a, b, c = i[p], k[p], mean[p]
        for x, y in ((a, b), (b, a)):
            cy = cam[y]
            if c < best_cost[x, cy] or (c == best_cost[x, cy] and y < best[x, cy]):
                best_cost[x, cy] = c
                best[x, cy] = y
    return best, best_cost


@njit(cache=True)
def swap_scores(centers, dirs, valid, best, best_cost, tau_match, limb, swap):
    """The 2D swap scores (Eq. 8-10, :func:`skeletrack.correction.swap_scores`) of one limb group.

    Parameters
    ----------
    centers, dirs, valid : the poses (``PoseViews``)
    best, best_cost : (N, C), :func:`best_matches`
    tau_match : float, metres (Eq. 10: only matches below it count)
    limb, swap : (L,) int64, the group's joints, and the joint each faces when the group is exchanged

    Returns
    -------
    original, swapped : (N,) float64, metres; inf where no view counts
    """
    N, num_cameras = best.shape
    L = limb.shape[0]
    tot_o = np.zeros(N)
    tot_s = np.zeros(N)
    cnt = np.zeros(N)
    for x in range(N):
        ox, oy, oz = centers[x, 0], centers[x, 1], centers[x, 2]
        for b in range(num_cameras):
            y = best[x, b]
            if y < 0 or not best_cost[x, b] < tau_match:
                continue
            px, py, pz = centers[y, 0], centers[y, 1], centers[y, 2]
            so, no, ss, ns = 0.0, 0, 0.0, 0
            for l in range(L):
                u, w = limb[l], swap[l]
                if valid[y, u]:
                    if valid[x, u]:
                        so += _ray_ray3(ox, oy, oz, dirs[x, u, 0], dirs[x, u, 1], dirs[x, u, 2],
                                        px, py, pz, dirs[y, u, 0], dirs[y, u, 1], dirs[y, u, 2])
                        no += 1
                    if valid[x, w]:
                        ss += _ray_ray3(ox, oy, oz, dirs[x, w, 0], dirs[x, w, 1], dirs[x, w, 2],
                                        px, py, pz, dirs[y, u, 0], dirs[y, u, 1], dirs[y, u, 2])
                        ns += 1
            if no > 0 and ns > 0:  # both orientations measured over this view
                tot_o[x] += so / no
                tot_s[x] += ss / ns
                cnt[x] += 1.0
    original = np.full(N, np.inf)
    swapped = np.full(N, np.inf)
    for x in range(N):
        if cnt[x] > 0:
            original[x] = tot_o[x] / (cnt[x] * cnt[x])  # Eq. 8
            swapped[x] = tot_s[x] / (cnt[x] * cnt[x])
    return original, swapped


def warm_up() -> None:
    """Compile the kernels for the argument types the pipeline passes (cached on disk)."""
    n, J = 3, 2
    dirs, valid = np.ones((n, J, 3)) / np.sqrt(3.0), np.ones((n, J), np.bool_)
    consensus_groups(np.zeros((n, 3)), dirs, valid, np.arange(n, dtype=np.intp), np.array([0, n], np.intp),
                     np.array([[0, 1]], np.int64), 0.1, 0.5, 8)
    pair = np.array([0], np.int64)
    best, best_cost = best_matches(np.arange(n, dtype=np.int64), n, pair, pair + 1, np.zeros(1))
    swap_scores(np.zeros((n, 3)), dirs, valid, best, best_cost, 0.3, np.array([0, 1], np.int64),
                np.array([1, 0], np.int64))
