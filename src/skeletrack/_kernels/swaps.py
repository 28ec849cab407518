"""Left/right limb swaps: the 2D swap scores (Eq. 8-10) and the 3D consensus of a person's views.

The consensus handles one person and one limb pair per call: RANSAC over pose pairs and their two
relative orientations, every other pose taking the orientation that fits best (see
``association.agree_on_limbs``). Tests compare both with NumPy transcriptions.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .geometry import line_midpoint, point_ray, ray_ray


@njit(cache=True)
def _hypothesis_poses(valid, idx, pairs, max_poses):
    """The poses (positions in ``idx``) whose pairs make hypotheses: the ``max_poses`` seeing most
    of the pair's joints (ties: the earlier pose), in pose order."""
    M = idx.shape[0]
    P = pairs.shape[0]
    seen = np.zeros(M, np.int64)
    for m in range(M):
        for p in range(P):
            seen[m] += valid[idx[m], pairs[p, 0]] + valid[idx[m], pairs[p, 1]]
    H = min(M, max_poses)
    order = np.empty(H, np.int64)
    h = 0
    for m in range(M):
        ahead = 0  # poses ranked before m: more joints seen, or as many and earlier
        for q in range(M):
            if seen[q] > seen[m] or (seen[q] == seen[m] and q < m):
                ahead += 1
        if ahead < H:
            order[h] = m
            h += 1
    return order


@njit(cache=True)
def _consensus(centers, dirs, valid, idx, pairs, gate, ratio, max_poses):
    """:func:`consensus` of the poses ``idx`` (M,): (M,) bool."""
    M = idx.shape[0]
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
            if valid[idx[m], pairs[p, 0]] or valid[idx[m], pairs[p, 1]]:
                any_obs = True
    if not any_obs or M < 2:
        return out
    order = _hypothesis_poses(valid, idx, pairs, max_poses)
    H = order.shape[0]
    for ia in range(H):
        for ib in range(ia + 1, H):
            a, b = idx[order[ia]], idx[order[ib]]
            for s in range(2):
                # a as labelled, b as labelled (s = 0) or exchanged (s = 1).
                for side in range(2):
                    for p in range(P):
                        ja = pairs[p, side]
                        jb = pairs[p, side if s == 0 else 1 - side]
                        X[side, p, 0] = np.nan
                        if valid[a, ja] and valid[b, jb]:
                            ok, x, y, z = line_midpoint(
                                centers[a, 0], centers[a, 1], centers[a, 2], dirs[a, ja, 0], dirs[a, ja, 1],
                                dirs[a, ja, 2], centers[b, 0], centers[b, 1], centers[b, 2], dirs[b, jb, 0],
                                dirs[b, jb, 1], dirs[b, jb, 2])
                            if ok:
                                X[side, p, 0], X[side, p, 1], X[side, p, 2] = x, y, z
                inliers = 0
                trunc = 0.0
                for e in range(M):
                    m = idx[e]
                    cx, cy, cz = centers[m, 0], centers[m, 1], centers[m, 2]
                    for o in range(2):
                        tot, c = 0.0, 0
                        for side in range(2):
                            for p in range(P):
                                j = pairs[p, side if o == 0 else 1 - side]
                                if valid[m, j] and np.isfinite(X[side, p, 0]):
                                    tot += point_ray(X[side, p, 0], X[side, p, 1], X[side, p, 2], cx, cy, cz,
                                                     dirs[m, j, 0], dirs[m, j, 1], dirs[m, j, 2])
                                    c += 1
                        cnt[e, o] = c
                        mean[e, o] = tot / c if c > 0 else np.inf
                    bm = min(mean[e, 0], mean[e, 1])
                    if bm < gate:
                        inliers += 1
                    trunc += bm if bm < gate else gate
                score = inliers - trunc / (gate * M + 1)
                if score > best_score:
                    best_score = score
                    for e in range(M):
                        for o in range(2):
                            best_mean[e, o] = mean[e, o]
                            best_cnt[e, o] = cnt[e, o]
    # Decide from the best hypothesis.
    n_inl, n_ex, n_kept = 0, 0, 0
    exchanged = np.zeros(M, np.bool_)
    kept = np.zeros(M, np.bool_)
    for e in range(M):
        s_best = 0 if best_mean[e, 0] <= best_mean[e, 1] else 1
        best = best_mean[e, s_best]
        other = best_mean[e, 1 - s_best]
        if best < gate:
            n_inl += 1
        decisive = (best < gate and best_cnt[e, 0] >= 2 and best_cnt[e, 1] >= 2
                    and best < ratio * other and other >= gate)
        if decisive:
            if s_best == 1:
                exchanged[e] = True
                n_ex += 1
            else:
                kept[e] = True
                n_kept += 1
    if n_inl < 3:
        return out
    if n_ex > n_kept:
        return kept  # the mirror image: same geometry, fewer poses exchanged
    if n_ex == n_kept:
        return out
    return exchanged


@njit(cache=True)
def consensus(centers, dirs, valid, pairs, gate, ratio, max_poses=8):
    """Which of one person's poses show the limb pair exchanged: (M,) bool.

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
    return _consensus(centers, dirs, valid, np.arange(valid.shape[0]), pairs, gate, ratio, max_poses)


@njit(cache=True)
def consensus_groups(centers, dirs, valid, members, offsets, pairs, gate, ratio, max_poses):
    """:func:`consensus` of every group in one call: (N,) bool over all poses.

    ``members[offsets[g]:offsets[g + 1]]`` are the poses of group g.
    """
    out = np.zeros(valid.shape[0], np.bool_)
    for g in range(offsets.shape[0] - 1):
        idx = members[offsets[g]:offsets[g + 1]]
        orient = _consensus(centers, dirs, valid, idx, pairs, gate, ratio, max_poses)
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
                        so += ray_ray(ox, oy, oz, dirs[x, u, 0], dirs[x, u, 1], dirs[x, u, 2],
                                      px, py, pz, dirs[y, u, 0], dirs[y, u, 1], dirs[y, u, 2])
                        no += 1
                    if valid[x, w]:
                        ss += ray_ray(ox, oy, oz, dirs[x, w, 0], dirs[x, w, 1], dirs[x, w, 2],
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
