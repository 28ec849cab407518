"""The pose pairs of a frame: which pairs are compared, their Eq. 1 joint costs, their Eq. 4 pose
costs, and the compressed rows the greedy loop looks them up in.

A frame's pairs are the largest array of the per-frame pipeline (12 cameras and 24 people make
12,000 of them), so they are listed and measured here without n^2 temporaries. A guided frame of a
large rig compares a small part of them (:func:`guided_pairs`).
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np
from numba import njit, types

from .geometry import ray_ray

#: Compressed rows of a frame's pose-pair costs (:func:`pair_rows`): pose a's partners are
#: ``nbr[indptr[a]:indptr[a + 1]]``, ascending, with costs ``val``.
Pairs = namedtuple("Pairs", "indptr nbr val")


@njit(cache=True)
def joint_distances(centers, dirs, valid, i, k, ja, jb):
    """Eq. 1 between joint ja[l] of pose i[p] and joint jb[l] of pose k[p]: (P, L) metres, NaN
    where either lacks its joint.

    ``ja = jb = arange(J)`` gives every joint; other index lists compare a pose's left joints with
    another's right ones (swap scores).
    """
    P, L = i.shape[0], ja.shape[0]
    out = np.empty((P, L))
    for p in range(P):
        a, b = i[p], k[p]
        ox, oy, oz = centers[a, 0], centers[a, 1], centers[a, 2]
        px, py, pz = centers[b, 0], centers[b, 1], centers[b, 2]
        for l in range(L):
            u, v = ja[l], jb[l]
            if valid[a, u] and valid[b, v]:
                out[p, l] = ray_ray(ox, oy, oz, dirs[a, u, 0], dirs[a, u, 1], dirs[a, u, 2],
                                    px, py, pz, dirs[b, v, 0], dirs[b, v, 1], dirs[b, v, 2])
            else:
                out[p, l] = np.nan
    return out


@njit(cache=True)
def pair_summary(d, cap, agree_m):
    """Eq. 4 over the rows of (P, J) joint costs (NaN = not shared), in one pass.

    Returns
    -------
    mean : (P,) plain mean over shared joints (inf where none)
    capped : (P,) mean of the costs clipped at ``cap`` (inf where none)
    shared : (P,) int64, shared joints
    agree : (P,) int64, shared joints whose cost is below ``agree_m``
    """
    P, J = d.shape
    mean = np.full(P, np.inf)
    capped = np.full(P, np.inf)
    shared = np.zeros(P, np.int64)
    agree = np.zeros(P, np.int64)
    for p in range(P):
        tot, tot_c, k, a = 0.0, 0.0, 0, 0
        for j in range(J):
            x = d[p, j]
            if np.isfinite(x):
                tot += x
                tot_c += x if x < cap else cap
                k += 1
                if x < agree_m:
                    a += 1
        if k > 0:
            mean[p] = tot / k
            capped[p] = tot_c / k
        shared[p] = k
        agree[p] = a
    return mean, capped, shared, agree


@njit(cache=True)
def _sort_ints(buf, n):
    """Sort ``buf[:n]`` in place (insertion: the lists sorted here are short and nearly sorted)."""
    for e in range(1, n):
        x = buf[e]
        f = e - 1
        while f >= 0 and buf[f] > x:
            buf[f + 1] = buf[f]
            f -= 1
        buf[f + 1] = x


@njit(cache=True, locals={"nb": types.int64})  # not Literal[int](0) at first: _sort_ints compiles once
def guided_pairs(people, cam, limit, table, near):
    """The pose pairs a guided frame compares (see ``costs.PoseViews.only_pairs_within``), listed
    directly rather than by filtering all n^2 pairs.

    Parameters
    ----------
    people : (N,) int64, each pose's person, -1 for none
    cam : (N,) int64
    limit : bool, whether a person's own pairs are limited to the offsets of ``table``
    table : (M + 1, M) bool, ``costs.partner_offsets``: with ``limit``, the poses at positions a < b
        of a person of m poses (in pose order) form a pair where ``table[m, b - a]``
    near : (N, K) bool, or (0, 0) for all: a pose of nobody pairs with person k's poses only where
        ``near[pose, k]``

    Returns
    -------
    i, k : (P,) int64, the pairs of poses of different cameras, i < k, in lexicographic order
    """
    n = people.shape[0]
    K = 0
    for p in range(n):
        K = max(K, people[p] + 1)
    size = np.zeros(K + 1, np.int64)
    for p in range(n):
        if people[p] >= 0:
            size[people[p] + 1] += 1
    start = np.zeros(K + 1, np.int64)
    for q in range(K):
        start[q + 1] = start[q] + size[q + 1]
    members = np.empty(start[K], np.int64)
    pos = np.zeros(n, np.int64)
    fill = start.copy()
    n_lone = 0
    for p in range(n):  # members by person, each in pose order
        q = people[p]
        if q >= 0:
            pos[p] = fill[q] - start[q]
            members[fill[q]] = p
            fill[q] += 1
        else:
            n_lone += 1
    lone = np.empty(n_lone, np.int64)
    u = 0
    for p in range(n):
        if people[p] < 0:
            lone[u] = p
            u += 1
    use_near = near.shape[0] == n and n > 0
    bound = 0  # each pose's partners after it: its person's later poses and the poses of nobody, or every later pose
    for p in range(n):
        bound += (size[people[p] + 1] - 1 - pos[p] + n_lone) if people[p] >= 0 else n - 1 - p
    out_i = np.empty(bound, np.int64)
    out_k = np.empty(bound, np.int64)
    buf = np.empty(n, np.int64)
    P = 0
    for a in range(n):
        nb = 0
        q = people[a]
        if q >= 0:
            m = size[q + 1]
            for b in range(pos[a] + 1, m):  # own partners
                if not limit or table[m, b - pos[a]]:
                    buf[nb] = members[start[q] + b]
                    nb += 1
            for e in range(n_lone):  # poses of nobody near this person
                c = lone[e]
                if c > a and (not use_near or near[c, q]):
                    buf[nb] = c
                    nb += 1
        else:
            for c in range(a + 1, n):
                if people[c] < 0 or not use_near or near[a, people[c]]:
                    buf[nb] = c
                    nb += 1
        _sort_ints(buf, nb)
        for e in range(nb):
            if cam[buf[e]] != cam[a]:
                out_i[P], out_k[P] = a, buf[e]
                P += 1
    return out_i[:P], out_k[:P]


@njit(cache=True)
def pair_rows(n, pi, pk, pcost):
    """Compressed rows of the symmetric pose-pair costs.

    Parameters
    ----------
    n : int, poses
    pi, pk : (P,) int64, pairs (no pair twice, pi != pk)
    pcost : (P,) float64, their costs

    Returns
    -------
    Pairs
        ``indptr`` (n + 1,) int64, ``nbr`` (2P,) int64, ``val`` (2P,) float64; a pair not listed
        costs inf.
    """
    P = pi.shape[0]
    indptr = np.zeros(n + 1, np.int64)
    for p in range(P):
        indptr[pi[p] + 1] += 1
        indptr[pk[p] + 1] += 1
    for a in range(n):
        indptr[a + 1] += indptr[a]
    fill = indptr[:-1].copy()
    nbr = np.empty(2 * P, np.int64)
    val = np.empty(2 * P)
    for p in range(P):
        a, b = pi[p], pk[p]
        nbr[fill[a]], val[fill[a]] = b, pcost[p]
        fill[a] += 1
        nbr[fill[b]], val[fill[b]] = a, pcost[p]
        fill[b] += 1
    # Pairs in lexicographic order (as the pipeline gives them) fill sorted rows; otherwise sort
    # each row by partner (partners are distinct, so the order is unique).
    for a in range(n):
        for e in range(indptr[a] + 1, indptr[a + 1]):
            x, c = nbr[e], val[e]
            f = e - 1
            while f >= indptr[a] and nbr[f] > x:
                nbr[f + 1], val[f + 1] = nbr[f], val[f]
                f -= 1
            nbr[f + 1], val[f + 1] = x, c
    return Pairs(indptr, nbr, val)


@njit(cache=True, forceinline=True)
def pair_cost(indptr, nbr, val, a, b):
    """The cost of poses a and b from :func:`pair_rows`'s arrays (binary search of a's row; inf
    if absent)."""
    lo, hi = indptr[a], indptr[a + 1]
    while lo < hi:
        mid = (lo + hi) >> 1
        if nbr[mid] < b:
            lo = mid + 1
        else:
            hi = mid
    if lo < indptr[a + 1] and nbr[lo] == b:
        return val[lo]
    return np.inf
