"""Poses against skeletons: the costs and the one-to-one matching of the track guidance (and of
the adoption of lone poses, which measures poses against a frame's skeletons alike).

The costs are Eq. 2 and 4: the mean, over the joints both have, of the distance of the skeleton's
joint to the pose's ray, each clipped at a cap. The matching gives each camera's poses to the
skeletons one-to-one; most cameras need no Hungarian algorithm (every pose's least-cost skeleton
is its own), and the few that do get SciPy's.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .geometry import point_ray


@njit(cache=True)
def skeleton_costs(centers, dirs, valid, points, cap):
    """Eq. 2 and 4 of every pose against every skeleton: the mean over joints of the distance of
    the skeleton's joint to the pose's ray, each clipped at ``cap``.

    Parameters
    ----------
    centers : (N, 3), dirs : (N, J, 3), valid : (N, J) bool, the poses
    points : (K, J, 3) float64, metres, skeletons (NaN where a joint is unknown)
    cap : float, metres (inf: no clipping)

    Returns
    -------
    cost : (N, K) float64, metres, inf where no joint is shared
    shared : (N, K) int64
    """
    N, J = valid.shape
    K = points.shape[0]
    cost = np.full((N, K), np.inf)
    shared = np.zeros((N, K), np.int64)
    for n in range(N):
        ox, oy, oz = centers[n, 0], centers[n, 1], centers[n, 2]
        for q in range(K):
            tot, k = 0.0, 0
            for j in range(J):
                if valid[n, j] and np.isfinite(points[q, j, 0]):
                    d = point_ray(points[q, j, 0], points[q, j, 1], points[q, j, 2], ox, oy, oz,
                                  dirs[n, j, 0], dirs[n, j, 1], dirs[n, j, 2])
                    tot += d if d < cap else cap
                    k += 1
            if k > 0:
                cost[n, q] = tot / k
            shared[n, q] = k
    return cost, shared


def oriented_costs(centers: np.ndarray, dirs: np.ndarray, valid: np.ndarray, skeletons: np.ndarray,
                   perms: np.ndarray, cap_m: float | None) -> tuple[np.ndarray, np.ndarray]:
    """:func:`skeleton_costs` against skeletons (K, J, 3) with their joints permuted by each of
    ``perms`` (V, J): cost (N, V, K), metres, and shared joints (N, V, K)."""
    n, K, V = len(valid), len(skeletons), len(perms)
    variants = np.asarray(skeletons, dtype=float)[:, perms].transpose(1, 0, 2, 3).reshape(V * K, -1, 3)
    cost, shared = skeleton_costs(centers, dirs, valid, np.ascontiguousarray(variants),
                                  np.inf if cap_m is None else float(cap_m))
    return cost.reshape(n, V, K), shared.reshape(n, V, K)


@njit(cache=True)
def _gate(cost_all, shared_all, variant, cam, num_cameras, gate, min_shared):
    """Gate the pose-to-skeleton costs and match the easy cameras.

    Returns
    -------
    cost : (N, K) float64, the gated costs (inf where above ``gate`` or sharing too few joints)
    matched : (N,) int64, each pose's skeleton (-1 if none) in the cameras not in ``conflict``
    conflict : (C,) bool, cameras where two poses have the same least-cost skeleton, or a pose two
        least-cost skeletons (a tie): there the one-to-one matching needs the Hungarian algorithm.
        Elsewhere every pose with a finite cost takes its least-cost skeleton, which is that
        matching's unique optimum.
    """
    N, V, K = cost_all.shape
    cost = np.full((N, K), np.inf)
    best = np.full(N, -1, np.int64)
    tie = np.zeros(N, np.bool_)  # a pose's least cost reached by two skeletons: the Hungarian decides
    for n in range(N):
        v = variant[n]
        for k in range(K):
            if v < 0:
                c, s = cost_all[n, 0, k], shared_all[n, 0, k]
                for u in range(1, V):
                    if cost_all[n, u, k] < c:
                        c, s = cost_all[n, u, k], shared_all[n, u, k]
            else:
                c, s = cost_all[n, v, k], shared_all[n, v, k]
            if s >= min_shared and c < gate:
                cost[n, k] = c
                if best[n] < 0 or c < cost[n, best[n]]:
                    best[n] = k
                    tie[n] = False
                elif c == cost[n, best[n]]:
                    tie[n] = True
    conflict = np.zeros(num_cameras, np.bool_)
    owner = np.full((num_cameras, K), -1, np.int64)
    for n in range(N):
        k = best[n]
        if tie[n]:
            conflict[cam[n]] = True
        if k >= 0:
            if owner[cam[n], k] >= 0:
                conflict[cam[n]] = True
            owner[cam[n], k] = n
    matched = np.full(N, -1, np.int64)
    for n in range(N):
        if not conflict[cam[n]]:
            matched[n] = best[n]
    return cost, matched, conflict


def match_poses(cost_all: np.ndarray, shared_all: np.ndarray, cam: np.ndarray, variant: np.ndarray | None,
                gate_m: float, min_shared: int) -> np.ndarray:
    """Each camera's poses matched one-to-one to skeletons, below ``gate_m``.

    Parameters
    ----------
    cost_all, shared_all : (N, V, K), :func:`oriented_costs`
    cam : (N,) int, each pose's camera
    variant : (N,) int, optional
        The orientation each pose is measured in (a row of the costs' V); -1 or None: its best.
    gate_m : float, metres; min_shared : int

    Returns
    -------
    (N,) intp: each pose's skeleton, -1 if none.

    Raises
    ------
    ValueError
        ``variant`` is not one orientation index (or -1) per pose.
    """
    n = len(cam)
    cam = np.asarray(cam, dtype=np.int64)
    var = np.full(n, -1, np.int64) if variant is None else np.asarray(variant, dtype=np.int64)
    if var.shape != (n,) or np.any((var < -1) | (var >= np.shape(cost_all)[1])):
        raise ValueError(f"variant must be (N,) = ({n},) orientations in [0, {np.shape(cost_all)[1]}) or -1; "
                         f"got shape {var.shape}, range [{var.min(initial=0)}, {var.max(initial=0)}]")
    num_cameras = int(cam.max()) + 1 if n else 0
    cost, matched, conflict = _gate(np.ascontiguousarray(cost_all), np.ascontiguousarray(shared_all), var, cam,
                                    num_cameras, float(gate_m), int(min_shared))
    matched = matched.astype(np.intp)
    if np.any(conflict):
        from ..assignment import min_cost_assignment  # only on the rare frames that need it

        for c in np.flatnonzero(conflict):  # two poses of one camera want one skeleton: an assignment
            rows = np.flatnonzero(cam == c)
            r, k = min_cost_assignment(cost[rows])
            matched[rows[r]] = k
    return matched


def seeds_of(matched: np.ndarray) -> np.ndarray:
    """(S, 2) int64: the pose pairs that chain each skeleton's matched poses (by skeleton, then
    pose), as Algorithm 1 takes them."""
    poses: dict[int, list[int]] = {}
    for p, k in enumerate(np.asarray(matched).tolist()):
        if k >= 0:
            poses.setdefault(k, []).append(p)
    seeds = [(m[0], p) for k in sorted(poses) for m in (poses[k],) for p in m[1:]]
    return np.array(seeds, dtype=np.int64).reshape(-1, 2)
