"""Compiled inner loop of Algorithm 1 (see :mod:`skeletrack.association` for the method).

The greedy loop is sequential by nature: every accepted association changes the costs that pick
the next one, so NumPy cannot batch it, and its per-call overhead (~100 small calls per merge)
made the loop the slowest part of a frame. This module runs the whole loop in one numba-compiled
function over flat arrays. The geometry is the same as :mod:`skeletrack.costs` (Eq. 1, 2, 4 with
half-line rays); tests check the two against each other.

Groups are identified by their root (smallest pose index); per-group arrays are valid at roots.
Members of a group form a linked list (``head``, ``nxt``, ``tail``).

The frame's pose pairs come as a sparse list (a guided frame of a large rig compares a small part
of its n^2 pairs), held in compressed rows (:func:`pair_rows`). The greedy loop's cost and rank
tables are dense but over *slots*: the groups left once the seeds are merged, in root order. In a
guided frame these are the tracked people and the few poses no track took, not every pose, so the
tables no longer grow as the square of the frame's poses.
"""

from __future__ import annotations

import numpy as np
from numba import njit

# Added to the rank of a deferred seed: larger than any rank a candidate can have.
DEFERRED = 1e6
# After a merge, only groups within this many tau of either part are re-costed: the merged
# skeleton lies near both parts, so a group farther than that from both cannot come within tau.
REFRESH_REACH = 3.0


@njit(cache=True, inline="always")
def _point_ray(px, py, pz, ox, oy, oz, dx, dy, dz):
    """Eq. 2: distance of a point to the half-line ray o + s d, s >= 0."""
    vx, vy, vz = px - ox, py - oy, pz - oz
    s = vx * dx + vy * dy + vz * dz
    sq = vx * vx + vy * vy + vz * vz
    if s > 0:
        sq -= s * s
    return np.sqrt(sq) if sq > 0 else 0.0


@njit(cache=True, inline="always")
def _ray_ray3(ox, oy, oz, dx, dy, dz, px, py, pz, ex, ey, ez):
    """Eq. 1: distance between the half-line rays o + s d and p + t e (s, t >= 0), on scalars."""
    w0x, w0y, w0z = ox - px, oy - py, oz - pz
    b = dx * ex + dy * ey + dz * ez
    d = dx * w0x + dy * w0y + dz * w0z
    e = ex * w0x + ey * w0y + ez * w0z
    denom = 1.0 - b * b
    if denom < 1e-12:
        s, t = 0.0, e
    else:
        s = (b * e - d) / denom
        t = (e - b * d) / denom
    if s >= 0 and t >= 0:
        rx = w0x + s * dx - t * ex
        ry = w0y + s * dy - t * ey
        rz = w0z + s * dz - t * ez
        return np.sqrt(rx * rx + ry * ry + rz * rz)
    t0 = e if e > 0 else 0.0
    rx, ry, rz = w0x - t0 * ex, w0y - t0 * ey, w0z - t0 * ez
    a0 = rx * rx + ry * ry + rz * rz
    s0 = -d if -d > 0 else 0.0
    rx, ry, rz = w0x + s0 * dx, w0y + s0 * dy, w0z + s0 * dz
    a1 = rx * rx + ry * ry + rz * rz
    return np.sqrt(a0 if a0 < a1 else a1)


@njit(cache=True)
def _ray_ray(o1, d1, o2, d2):
    """Eq. 1: distance between two half-line rays (3-vectors)."""
    return _ray_ray3(o1[0], o1[1], o1[2], d1[0], d1[1], d1[2], o2[0], o2[1], o2[2], d2[0], d2[1], d2[2])


@njit(cache=True)
def joint_distances(centers, dirs, valid, i, k, ja, jb):
    """Eq. 1 between joint ja[l] of pose i[p] and joint jb[l] of pose k[p]: (P, L) metres, NaN
    where either lacks its joint.

    The compiled form of ``costs.ray_ray_distance`` over pose pairs, without its temporaries: the
    pairs of a frame are the largest array of the per-frame pipeline (12 cameras and 24 people
    make 12,000 of them). ``ja = jb = arange(J)`` gives every joint; other index lists compare a
    pose's left joints with another's right ones (swap scores).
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
                out[p, l] = _ray_ray3(ox, oy, oz, dirs[a, u, 0], dirs[a, u, 1], dirs[a, u, 2],
                                      px, py, pz, dirs[b, v, 0], dirs[b, v, 1], dirs[b, v, 2])
            else:
                out[p, l] = np.nan
    return out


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
                    d = _point_ray(points[q, j, 0], points[q, j, 1], points[q, j, 2], ox, oy, oz,
                                   dirs[n, j, 0], dirs[n, j, 1], dirs[n, j, 2])
                    tot += d if d < cap else cap
                    k += 1
            if k > 0:
                cost[n, q] = tot / k
            shared[n, q] = k
    return cost, shared


@njit(cache=True)
def guide_match(cost_all, shared_all, variant, cam, num_cameras, gate, min_shared):
    """Gate the pose-to-skeleton costs of the track guidance and match the easy cameras.

    Parameters
    ----------
    cost_all, shared_all : (N, V, K), :func:`skeleton_costs` of each pose against each skeleton
        in V orientations
    variant : (N,) int64, the orientation to use for each pose, -1 for its best (least cost, the
        first on ties)
    cam : (N,) int64
    num_cameras : int
    gate : float, metres; min_shared : int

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


@njit(cache=True)
def gather_groups(cam, conf, dirs, xy, members, offsets, num_cameras):
    """Observations of groups of poses, camera by camera (see ``association.group_observations``).

    ``members[offsets[g]:offsets[g + 1]]`` are group g's poses; where two of them share a camera
    (a split person), each joint keeps the more confident detection (the first on ties).

    Returns
    -------
    gdirs : (G, J, C, 3), gw : (G, J, C), gxy : (G, J, C, 2); NaN / 0 where unseen
    """
    G = offsets.shape[0] - 1
    J = conf.shape[1]
    gdirs = np.full((G, J, num_cameras, 3), np.nan)
    gxy = np.full((G, J, num_cameras, 2), np.nan)
    gw = np.zeros((G, J, num_cameras))
    for g in range(G):
        for e in range(offsets[g], offsets[g + 1]):
            m = members[e]
            c = cam[m]
            for j in range(J):
                if conf[m, j] > gw[g, j, c]:
                    gw[g, j, c] = conf[m, j]
                    for i in range(3):
                        gdirs[g, j, c, i] = dirs[m, j, i]
                    gxy[g, j, c, 0] = xy[m, j, 0]
                    gxy[g, j, c, 1] = xy[m, j, 1]
    return gdirs, gw, gxy


@njit(cache=True)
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
        buf[:nb].sort()
        for e in range(nb):
            if cam[buf[e]] != cam[a]:
                out_i[P], out_k[P] = a, buf[e]
                P += 1
    return out_i[:P], out_k[:P]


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
def _solve_joint(M, b, out):
    """Solve a symmetric 3x3 system by Cramer's rule; NaN when (nearly) singular."""
    a00, a01, a02 = M[0, 0], M[0, 1], M[0, 2]
    a11, a12, a22 = M[1, 1], M[1, 2], M[2, 2]
    c00 = a11 * a22 - a12 * a12
    c01 = a02 * a12 - a01 * a22
    c02 = a01 * a12 - a02 * a11
    det = a00 * c00 + a01 * c01 + a02 * c02
    scale = max(abs(a00), abs(a11), abs(a22), abs(a01), abs(a02), abs(a12))
    if not abs(det) > 1e-12 * scale * scale * scale:
        out[0] = out[1] = out[2] = np.nan
        return
    c11 = a00 * a22 - a02 * a02
    c12 = a01 * a02 - a00 * a12
    c22 = a00 * a11 - a01 * a01
    inv = 1.0 / det
    out[0] = (c00 * b[0] + c01 * b[1] + c02 * b[2]) * inv
    out[1] = (c01 * b[0] + c11 * b[1] + c12 * b[2]) * inv
    out[2] = (c02 * b[0] + c12 * b[1] + c22 * b[2]) * inv


@njit(cache=True)
def _rank(cost, shared, nu, J, tau, min_shared, alpha, beta):
    """Eq. 6 as documented in skeletrack.association; inf for pairs that are no candidates."""
    if not (cost < tau) or shared < min_shared:
        return np.inf
    return cost * (J / max(shared, 1)) ** alpha / (1.0 + nu) ** beta


@njit(cache=True)
def _solve_skeleton(M, b, nv, out):
    for j in range(nv.shape[0]):
        if nv[j] < 2:
            out[j, 0] = out[j, 1] = out[j, 2] = np.nan
        else:
            _solve_joint(M[j], b[j], out[j])


@njit(cache=True)
def _confirmed(a, b, cam, centers, dirs, valid, M, B, nv, tau, cap, min_shared, tmp, cones):
    """Does a pose of a third camera agree with the skeleton of single poses a and b?

    A pose whose rays all pass farther than ``cap`` from the skeleton's bounding sphere (its cone,
    :func:`pose_cones`) has every joint at the cap, a mean of ``cap`` > ``tau``: it is skipped
    unmeasured (a crowd seen by many cameras has hundreds of such poses per candidate).
    """
    n, J = valid.shape
    _solve_skeleton(M[a] + M[b], B[a] + B[b], nv[a] + nv[b], tmp)
    cx, cy, cz, radius = _sphere_of(tmp)
    bound = cap > tau and np.isfinite(radius)
    any_other = False
    for q in range(n):
        if cam[q] == cam[a] or cam[q] == cam[b]:
            continue
        any_other = True
        if bound and np.isfinite(cones[q, 3]) and \
                _cone_distance(cx, cy, cz, centers[q], cones[q]) - radius >= cap + CONE_MARGIN:
            continue
        tot, cnt = 0.0, 0
        for j in range(J):
            if valid[q, j] and np.isfinite(tmp[j, 0]):
                dd = _point_ray(tmp[j, 0], tmp[j, 1], tmp[j, 2], centers[q, 0], centers[q, 1], centers[q, 2],
                                dirs[q, j, 0], dirs[q, j, 1], dirs[q, j, 2])
                tot += dd if dd < cap else cap
                cnt += 1
        if cnt >= min_shared and tot / cnt < tau:
            return True
    return not any_other


@njit(cache=True)
def _agrees(group, pose, skel, lone_o, lone_d, centers, dirs, valid, flip, agreement_m, min_agreement):
    """Share of a single pose's joints near the group's joints or their mirror images (fused poses)."""
    J = valid.shape[1]
    shared, agree = 0, 0
    o = centers[pose]
    for j in range(J):
        if not valid[pose, j]:
            continue
        if np.isfinite(lone_d[group, j, 0]):
            near = _ray_ray(lone_o[group, j], lone_d[group, j], o, dirs[pose, j])
        else:
            near = np.inf
            for jj in (j, flip[j]):
                p = skel[group, jj]
                if np.isfinite(p[0]):
                    dd = _point_ray(p[0], p[1], p[2], o[0], o[1], o[2], dirs[pose, j, 0], dirs[pose, j, 1],
                                    dirs[pose, j, 2])
                    near = min(near, dd)
            if not np.isfinite(near):
                continue
        shared += 1
        if near < agreement_m:
            agree += 1
    return shared == 0 or agree >= min_agreement * shared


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
    indptr : (n + 1,) int64; nbr : (2P,) int64; val : (2P,) float64
        Pose a's partners are ``nbr[indptr[a]:indptr[a + 1]]`` (ascending) with costs ``val``; a pair
        not listed costs inf.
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
    for a in range(n):  # pairs in lexicographic order (as the pipeline gives them) fill sorted rows
        lo, hi = indptr[a], indptr[a + 1]
        for e in range(lo + 1, hi):
            if nbr[e] < nbr[e - 1]:
                order = np.argsort(nbr[lo:hi])
                nbr[lo:hi] = nbr[lo:hi][order]
                val[lo:hi] = val[lo:hi][order]
                break
    return indptr, nbr, val


@njit(cache=True, inline="always")
def _pair_cost(pairs, a, b):
    """The cost of poses a and b from :func:`pair_rows` (binary search of a's row; inf if absent)."""
    indptr, nbr, val = pairs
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


@njit(cache=True)
def _split_compatible(pa, pb, pool_head, nxt, cam, uv, valid, pairs, tau, eps_px):
    """Paper 3.2: two poses of one image may be one person when they share no joint (beyond
    near-identical coordinates) and both associate well with a third pose of another image."""
    J = valid.shape[1]
    for j in range(J):
        if valid[pa, j] and valid[pb, j]:
            gx, gy = uv[pa, j, 0] - uv[pb, j, 0], uv[pa, j, 1] - uv[pb, j, 1]
            if np.sqrt(gx * gx + gy * gy) > eps_px:
                return False
    for head in pool_head:
        r = head
        while r >= 0:
            if cam[r] != cam[pa] and _pair_cost(pairs, pa, r) < tau and _pair_cost(pairs, pb, r) < tau:
                return True
            r = nxt[r]
    return False


@njit(cache=True)
def _valid(a, b, head, nxt, size, cam_in, cam, uv, valid, pairs, skel, lone_o, lone_d, centers, dirs, flip,
           tau, split_rule, eps_px, check_implied, min_agreement, agreement_m):
    conflict = False
    for c in range(cam_in.shape[1]):
        if cam_in[a, c] and cam_in[b, c]:
            conflict = True
            break
    if conflict:
        if not split_rule:
            return False
        pool = np.array([head[a], head[b]])
        pa = head[a]
        while pa >= 0:
            pb = head[b]
            while pb >= 0:
                if cam[pa] == cam[pb] and not _split_compatible(pa, pb, pool, nxt, cam, uv, valid, pairs, tau, eps_px):
                    return False
                pb = nxt[pb]
            pa = nxt[pa]
    if check_implied and size[a] + size[b] > 2:
        tot, cnt = 0.0, 0
        pa = head[a]
        while pa >= 0:
            pb = head[b]
            while pb >= 0:
                c = _pair_cost(pairs, pa, pb)
                if np.isfinite(c):
                    tot += c
                    cnt += 1
                pb = nxt[pb]
            pa = nxt[pa]
        if cnt > 0 and tot / cnt >= tau:
            return False
    if min_agreement > 0 and (size[a] == 1) != (size[b] == 1):
        group, pose = (b, a) if size[a] == 1 else (a, b)
        if not _agrees(group, pose, skel, lone_o, lone_d, centers, dirs, valid, flip, agreement_m, min_agreement):
            return False
    return True


@njit(cache=True)
def pose_cones(centers, dirs, valid):
    """(N, 4): the axis (unit) and half-angle (radians) of a cone from each pose's camera centre
    holding all its joint rays."""
    n, J = valid.shape
    out = np.full((n, 4), np.nan)
    for p in range(n):
        ax = ay = az = 0.0
        for j in range(J):
            if valid[p, j]:
                ax += dirs[p, j, 0]
                ay += dirs[p, j, 1]
                az += dirs[p, j, 2]
        norm = np.sqrt(ax * ax + ay * ay + az * az)
        if not norm > 1e-9:
            continue
        ax, ay, az = ax / norm, ay / norm, az / norm
        half = 0.0
        for j in range(J):
            if valid[p, j]:
                c = ax * dirs[p, j, 0] + ay * dirs[p, j, 1] + az * dirs[p, j, 2]
                half = max(half, np.arccos(min(1.0, max(-1.0, c))))
        out[p, 0], out[p, 1], out[p, 2], out[p, 3] = ax, ay, az, half + 1e-9
    return out


@njit(cache=True, inline="always")
def _cone_distance(px, py, pz, o, cone):
    """Distance of a point to a solid cone (apex o, ``cone`` = axis and half-angle): a lower bound
    on its distance to every ray inside the cone."""
    vx, vy, vz = px - o[0], py - o[1], pz - o[2]
    norm = np.sqrt(vx * vx + vy * vy + vz * vz)
    along = vx * cone[0] + vy * cone[1] + vz * cone[2]
    perp = np.sqrt(max(norm * norm - along * along, 0.0))
    excess = np.arctan2(perp, along) - cone[3]
    if excess <= 0:
        return 0.0
    if excess >= 0.5 * np.pi:
        return norm
    return norm * np.sin(excess)


# Margin, metres, on the cone bound before a pose is taken to be beyond the cost cap everywhere.
CONE_MARGIN = 1e-6


@njit(cache=True, inline="always")
def _popcount(x):
    """Number of set bits of a non-negative int64."""
    c = 0
    while x:
        x &= x - 1
        c += 1
    return c


@njit(cache=True)
def valid_masks(valid):
    """(N,) int64: bit j set where pose n has joint j (0 for every pose when J > 63)."""
    n, J = valid.shape
    out = np.zeros(n, np.int64)
    if J > 63:
        return out
    for p in range(n):
        for j in range(J):
            if valid[p, j]:
                out[p] |= np.int64(1) << j
    return out


@njit(cache=True)
def _sphere_of(points):
    """Bounding sphere (centre x, y, z, radius) of the finite rows of ``points`` (J, 3); radius inf
    if none."""
    J = points.shape[0]
    cx = cy = cz = 0.0
    k = 0
    for j in range(J):
        if np.isfinite(points[j, 0]):
            cx += points[j, 0]
            cy += points[j, 1]
            cz += points[j, 2]
            k += 1
    if k == 0:
        return 0.0, 0.0, 0.0, np.inf
    cx, cy, cz = cx / k, cy / k, cz / k
    radius = 0.0
    for j in range(J):
        if np.isfinite(points[j, 0]):
            dx, dy, dz = points[j, 0] - cx, points[j, 1] - cy, points[j, 2] - cz
            radius = max(radius, np.sqrt(dx * dx + dy * dy + dz * dz))
    return cx, cy, cz, radius


@njit(cache=True, inline="always")
def _sphere(skel, g):
    """:func:`_sphere_of` group g's skeleton."""
    return _sphere_of(skel[g])


@njit(cache=True)
def _joint_masks(skel, lone_d, g):
    """Bit masks of group g's joints: triangulated (finite), and known by a lone ray only."""
    fin, lone = np.int64(0), np.int64(0)
    for j in range(skel.shape[1]):
        if np.isfinite(skel[g, j, 0]):
            fin |= np.int64(1) << j
        elif np.isfinite(lone_d[g, j, 0]):
            lone |= np.int64(1) << j
    return fin, lone


@njit(cache=True)
def _rays_beyond(cx, cy, cz, radius, g, head, nxt, centers, cones, cap):
    """Do all poses of group g have their rays farther than ``cap`` from the sphere?"""
    if not np.isfinite(radius):
        return False
    m = head[g]
    while m >= 0:
        if not (np.isfinite(cones[m, 3])
                and _cone_distance(cx, cy, cz, centers[m], cones[m]) - radius >= cap + CONE_MARGIN):
            return False
        m = nxt[m]
    return True


@njit(cache=True)
def _refresh(sroot, near, slot_root, head, nxt, owner, size, skel, lone_o, lone_d, centers, dirs, valid, cost,
             rank, J, tau, cap, min_shared, alpha, beta, points_mode, tot, cnt, cones, gmask):
    """Recompute the costs of a changed group (slot ``sroot``) against the groups near it
    (``near`` over slots; Eq. 1, 2, 3, 5).

    Where every ray involved lies farther than ``cap`` from the skeleton it is measured against
    (a cone around each pose's rays against a sphere around the skeleton), every joint cost is at
    the cap: the cost is set from the count of shared joints, without measuring them.
    """
    root = slot_root[sroot]
    use_cones = J <= 63 and np.isfinite(cap)
    cx, cy, cz, radius = _sphere(skel, root)
    fin_root, lone_root = _joint_masks(skel, lone_d, root)
    # The capped Eq. 4 total of k joints all at the cap, summed as the loops below sum it.
    capsum = np.zeros(J + 1)
    for k in range(1, J + 1):
        capsum[k] = capsum[k - 1] + cap
    for s in range(slot_root.shape[0]):
        r = slot_root[s]
        if s == sroot or owner[r] != r or not near[s]:
            continue
        if use_cones:
            k_mask = np.int64(-1)
            if size[r] == 1:
                if (gmask[r] & lone_root) == 0 and _rays_beyond(cx, cy, cz, radius, r, head, nxt, centers, cones, cap):
                    k_mask = gmask[r] & fin_root
            elif not points_mode:
                fin_r, lone_r = _joint_masks(skel, lone_d, r)
                ok, k_mask = True, np.int64(0)
                if size[r] <= size[root]:  # the root's skeleton against r's rays
                    ok = _rays_beyond(cx, cy, cz, radius, r, head, nxt, centers, cones, cap)
                    k_mask |= gmask[r] & fin_root
                if ok and size[r] >= size[root]:  # r's skeleton against the root's rays
                    rx, ry, rz, rr = _sphere(skel, r)
                    ok = _rays_beyond(rx, ry, rz, rr, root, head, nxt, centers, cones, cap)
                    k_mask |= gmask[root] & fin_r
                if not ok or (lone_root & lone_r & ~k_mask) != 0:
                    k_mask = np.int64(-1)  # not bounded, or lone rays of both: measure
            if k_mask >= 0:
                k = _popcount(k_mask)
                c = capsum[k] / k if k > 0 else np.inf
                cost[sroot, s] = cost[s, sroot] = c
                rank[sroot, s] = rank[s, sroot] = _rank(c, k, size[root] - 1 + size[r] - 1, J, tau, min_shared,
                                                      alpha, beta)
                continue
        tot[:] = 0.0
        cnt[:] = 0
        if size[r] == 1:
            # Eq. 2: the group's joint against the pose's ray; Eq. 1 where the group has a lone ray.
            for j in range(J):
                if not valid[r, j]:
                    continue
                p = skel[root, j]
                if np.isfinite(p[0]):
                    tot[j] = _point_ray(p[0], p[1], p[2], centers[r, 0], centers[r, 1], centers[r, 2],
                                        dirs[r, j, 0], dirs[r, j, 1], dirs[r, j, 2])
                    cnt[j] = 1
                elif np.isfinite(lone_d[root, j, 0]):
                    tot[j] = _ray_ray(lone_o[root, j], lone_d[root, j], centers[r], dirs[r, j])
                    cnt[j] = 1
        elif points_mode:
            for j in range(J):  # Eq. 3
                p, q = skel[root, j], skel[r, j]
                if np.isfinite(p[0]) and np.isfinite(q[0]):
                    dx, dy, dz = p[0] - q[0], p[1] - q[1], p[2] - q[2]
                    tot[j] = np.sqrt(dx * dx + dy * dy + dz * dz)
                    cnt[j] = 1
        else:
            # The larger group's skeleton against the other's rays (both ways for equal sizes).
            for side in range(2):
                if side == 0 and not size[r] <= size[root]:
                    continue
                if side == 1 and not size[r] >= size[root]:
                    continue
                sk, rays = (root, r) if side == 0 else (r, root)
                m = head[rays]
                while m >= 0:
                    for j in range(J):
                        p = skel[sk, j]
                        if valid[m, j] and np.isfinite(p[0]):
                            tot[j] += _point_ray(p[0], p[1], p[2], centers[m, 0], centers[m, 1], centers[m, 2],
                                                 dirs[m, j, 0], dirs[m, j, 1], dirs[m, j, 2])
                            cnt[j] += 1
                    m = nxt[m]
            for j in range(J):
                if cnt[j] == 0 and np.isfinite(lone_d[root, j, 0]) and np.isfinite(lone_d[r, j, 0]):
                    tot[j] = _ray_ray(lone_o[root, j], lone_d[root, j], lone_o[r, j], lone_d[r, j])
                    cnt[j] = 1
        # Eq. 4 with the per-joint cap.
        total, k = 0.0, 0
        for j in range(J):
            if cnt[j] > 0:
                c = tot[j] / cnt[j]
                total += c if c < cap else cap
                k += 1
        c = total / k if k > 0 else np.inf
        cost[sroot, s] = cost[s, sroot] = c
        rank[sroot, s] = rank[s, sroot] = _rank(c, k, size[root] - 1 + size[r] - 1, J, tau, min_shared, alpha, beta)


@njit(cache=True, inline="always")
def _clear(m, cost, rank):
    """Set row and column m (a slot) of the symmetric ``cost`` and ``rank`` to inf.

    Only the finite entries are touched, found along the row (rank is finite only where cost is):
    clearing whole columns costs a cache miss per row, and in a guided frame most entries are
    inf already.
    """
    for c in range(cost.shape[1]):
        if cost[m, c] < np.inf:
            cost[m, c] = cost[c, m] = np.inf
            rank[m, c] = rank[c, m] = np.inf


@njit(cache=True, inline="always")
def _join(root, other, owner, head, tail, nxt, size, cam_in, M, B, nv, gmask):
    """Make group ``other`` part of group ``root``: members, cameras, joint masks, normal equations."""
    num_cameras, J = cam_in.shape[1], nv.shape[1]
    m = head[other]
    while m >= 0:
        owner[m] = root
        m = nxt[m]
    nxt[tail[root]] = head[other]
    tail[root] = tail[other]
    size[root] += size[other]
    for c in range(num_cameras):
        cam_in[root, c] = cam_in[root, c] or cam_in[other, c]
    gmask[root] |= gmask[other]
    M[root] += M[other]
    B[root] += B[other]
    for j in range(J):
        nv[root, j] += nv[other, j]


@njit(cache=True)
def _lone_rays(root, other, nv, lone_o, lone_d, J):
    """A merged group's lone rays: a joint seen by one member keeps that member's ray."""
    for j in range(J):
        if nv[root, j] == 1:
            if not np.isfinite(lone_d[root, j, 0]):
                lone_o[root, j] = lone_o[other, j]
                lone_d[root, j] = lone_d[other, j]
        else:
            lone_o[root, j] = np.nan
            lone_d[root, j] = np.nan


@njit(cache=True)
def _merge(sa, sb, slot_root, owner, head, tail, nxt, size, cam_in, M, B, nv, skel, lone_o, lone_d, cost, rank,
           near, centers, dirs, valid, J, tau, cap, min_shared, alpha, beta, points_mode, tot, cnt, cones, gmask):
    """Merge the groups of slots sa and sb (the root stays the smaller index) and refresh its costs."""
    sroot, sother = (sa, sb) if sa < sb else (sb, sa)
    root, other = slot_root[sroot], slot_root[sother]
    _join(root, other, owner, head, tail, nxt, size, cam_in, M, B, nv, gmask)
    _solve_skeleton(M[root], B[root], nv[root], skel[root])
    _lone_rays(root, other, nv, lone_o, lone_d, J)
    for s in range(slot_root.shape[0]):
        near[s] = min(cost[sroot, s], cost[sother, s]) < REFRESH_REACH * tau
    _clear(sother, cost, rank)
    _clear(sroot, cost, rank)
    _refresh(sroot, near, slot_root, head, nxt, owner, size, skel, lone_o, lone_d, centers, dirs, valid, cost, rank,
             J, tau, cap, min_shared, alpha, beta, points_mode, tot, cnt, cones, gmask)


@njit(cache=True)
def _join_seeds(seed_edges, owner, head, tail, nxt, size, cam_in, M, B, nv, skel, lone_o, lone_d, gmask, edges):
    """Merge the seed associations all at once (before any cost is measured).

    One merge per seed would refresh the growing group against the track's remaining poses after
    every merge: m^2 cost evaluations for a track seen by m cameras. Here the groups are joined
    first (members, normal equations and lone rays as :func:`_merge` leaves them) and their
    skeletons solved; :func:`_seed_costs` then measures each merged group once.

    Returns
    -------
    n_edges : int, edges written to ``edges``
    touched : (n,) bool, the roots of the merged groups
    """
    n, J = nv.shape
    n_edges = 0
    touched = np.zeros(n, np.bool_)
    for e in range(seed_edges.shape[0]):
        a, b = seed_edges[e, 0], seed_edges[e, 1]
        if owner[a] == owner[b]:
            continue
        ra, rb = owner[a], owner[b]
        root, other = (ra, rb) if ra < rb else (rb, ra)
        _join(root, other, owner, head, tail, nxt, size, cam_in, M, B, nv, gmask)
        _lone_rays(root, other, nv, lone_o, lone_d, J)
        touched[root] = True
        touched[other] = False
        edges[n_edges, 0], edges[n_edges, 1] = a, b
        n_edges += 1
    for root in range(n):
        if touched[root]:
            _solve_skeleton(M[root], B[root], nv[root], skel[root])
    return n_edges, touched


@njit(cache=True)
def _seed_costs(pi, pk, pcost, pshared, pairs, touched, slot_root, slot_of, owner, head, nxt, size, skel, lone_o,
                lone_d, cost, rank, near, centers, dirs, valid, J, tau, cap, min_shared, alpha, beta, points_mode,
                tot, cnt, cones, gmask):
    """Fill the slot tables once the seeds are merged.

    Two single poses keep their 2D-2D pair cost (Eq. 1, 4); each merged group is measured against
    the groups with a pose within ``REFRESH_REACH * tau`` (2D-2D) of any of its poses, in root
    order (a later group's measure of an earlier one is the one kept).
    """
    for p in range(pi.shape[0]):
        a, b = pi[p], pk[p]
        sa, sb = slot_of[a], slot_of[b]
        if sa >= 0 and sb >= 0 and size[a] == 1 and size[b] == 1:
            cost[sa, sb] = cost[sb, sa] = pcost[p]
            rank[sa, sb] = rank[sb, sa] = _rank(pcost[p], pshared[p], 0, J, tau, min_shared, alpha, beta)
    indptr, nbr, val = pairs
    for sroot in range(slot_root.shape[0]):
        root = slot_root[sroot]
        if not touched[root]:
            continue
        near[:] = False
        m = head[root]
        while m >= 0:
            for e in range(indptr[m], indptr[m + 1]):
                if val[e] < REFRESH_REACH * tau:
                    near[slot_of[owner[nbr[e]]]] = True
            m = nxt[m]
        _clear(sroot, cost, rank)
        _refresh(sroot, near, slot_root, head, nxt, owner, size, skel, lone_o, lone_d, centers, dirs, valid, cost,
                 rank, J, tau, cap, min_shared, alpha, beta, points_mode, tot, cnt, cones, gmask)


@njit(cache=True)
def _row_min(rank, r, rowmin, rowarg):
    """Least entry of row r of ``rank`` and its first column."""
    best, arg = np.inf, -1
    for c in range(rank.shape[1]):
        if rank[r, c] < best:
            best, arg = rank[r, c], c
    rowmin[r], rowarg[r] = best, arg


@njit(cache=True)
def _rows_changed(rank, a, b, rowmin, rowarg):
    """Keep the row minima right after rows and columns a and b of ``rank`` changed.

    With them, the greedy loop finds the best candidate in O(G) instead of a scan of all G^2
    entries (G slots), and picks the same one: the first least entry in row-major order (as ``np.argmin``).
    """
    _row_min(rank, a, rowmin, rowarg)
    _row_min(rank, b, rowmin, rowarg)
    for r in range(rank.shape[0]):
        if r == a or r == b:
            continue
        if rowarg[r] == a or rowarg[r] == b:
            _row_min(rank, r, rowmin, rowarg)
            continue
        for c in (a, b):
            v = rank[r, c]
            if v < rowmin[r] or (v == rowmin[r] and v < np.inf and c < rowarg[r]):
                rowmin[r], rowarg[r] = v, c


@njit(cache=True)
def _best(rowmin, rowarg):
    """The best candidate (a, b), or (-1, -1) when none is left."""
    best, a = np.inf, -1
    for r in range(rowmin.shape[0]):
        if rowmin[r] < best:
            best, a = rowmin[r], r
    if a < 0:
        return -1, -1
    return a, rowarg[a]


@njit(cache=True)
def run(cam, num_cameras, centers, dirs, valid, conf, uv, flip, pi, pk, pcost, pshared,
        tau, min_shared, alpha, beta, check_implied, split_rule, eps_px, cap, min_agreement, agreement_m,
        confirm_seeds, points_mode, seed_edges):
    """Algorithm 1: while a valid association exists, accept the best-ranked one.

    ``pi, pk`` (P,) are the frame's pose pairs (each once), ``pcost`` (P,) their capped 2D-2D costs
    (Eq. 1, 4; metres) and ``pshared`` (P,) their shared joints; a pair not listed is no candidate.
    ``seed_edges`` (S, 2) are associations made before the loop (poses matched to a tracked
    person); they are merged as given, without the validity test.

    Returns
    -------
    edges : (E, 2) int64, the accepted associations in order
    stats : (3,) int64, accepted, rejected and deferred candidates
    """
    n, J = valid.shape
    edges = np.zeros((max(n - 1, 1), 2), np.int64)
    stats = np.zeros(3, np.int64)
    if n < 2:
        return edges[:0], stats
    # Per-pose shares of the least-squares intersection, w (I - d d^T) and w (I - d d^T) o.
    M = np.zeros((n, J, 3, 3))
    B = np.zeros((n, J, 3))
    nv = np.zeros((n, J), np.int64)
    for p in range(n):
        for j in range(J):
            if not valid[p, j]:
                continue
            w = conf[p, j]
            nv[p, j] = 1
            for r in range(3):
                for c in range(3):
                    M[p, j, r, c] = w * ((1.0 if r == c else 0.0) - dirs[p, j, r] * dirs[p, j, c])
            for r in range(3):
                B[p, j, r] = M[p, j, r, 0] * centers[p, 0] + M[p, j, r, 1] * centers[p, 1] + M[p, j, r, 2] * centers[p, 2]
    skel = np.full((n, J, 3), np.nan)
    lone_o = np.full((n, J, 3), np.nan)
    lone_d = np.full((n, J, 3), np.nan)
    for p in range(n):
        for j in range(J):
            if valid[p, j]:
                lone_o[p, j] = centers[p]
                lone_d[p, j] = dirs[p, j]
    owner = np.arange(n)
    head = np.arange(n)
    tail = np.arange(n)
    nxt = np.full(n, -1)
    size = np.ones(n, np.int64)
    cam_in = np.zeros((n, num_cameras), np.bool_)
    for p in range(n):
        cam_in[p, cam[p]] = True
    tmp = np.empty((J, 3))
    tot = np.zeros(J)
    cnt = np.zeros(J, np.int64)
    cones = pose_cones(centers, dirs, valid)
    gmask = valid_masks(valid)
    pairs = pair_rows(n, pi, pk, pcost)
    n_edges, touched = _join_seeds(seed_edges, owner, head, tail, nxt, size, cam_in, M, B, nv, skel, lone_o,
                                   lone_d, gmask, edges)
    # Slots: the groups now, in root order (a merge keeps the smaller root, so the order holds).
    slot_of = np.full(n, -1)
    G = 0
    for p in range(n):
        if owner[p] == p:
            slot_of[p] = G
            G += 1
    slot_root = np.empty(G, np.int64)
    for p in range(n):
        if slot_of[p] >= 0:
            slot_root[slot_of[p]] = p
    cost = np.full((G, G), np.inf)
    rank = np.full((G, G), np.inf)
    checked = np.zeros((G, G), np.bool_)
    near = np.zeros(G, np.bool_)
    _seed_costs(pi, pk, pcost, pshared, pairs, touched, slot_root, slot_of, owner, head, nxt, size, skel, lone_o,
                lone_d, cost, rank, near, centers, dirs, valid, J, tau, cap, min_shared, alpha, beta, points_mode,
                tot, cnt, cones, gmask)
    rowmin = np.full(G, np.inf)
    rowarg = np.full(G, -1)
    for r in range(G):
        _row_min(rank, r, rowmin, rowarg)
    while True:
        sa, sb = _best(rowmin, rowarg)
        if sa < 0:
            break
        a, b = slot_root[sa], slot_root[sb]
        if not _valid(a, b, head, nxt, size, cam_in, cam, uv, valid, pairs, skel, lone_o, lone_d, centers, dirs,
                      flip, tau, split_rule, eps_px, check_implied, min_agreement, agreement_m):
            rank[sa, sb] = rank[sb, sa] = np.inf
            _rows_changed(rank, sa, sb, rowmin, rowarg)
            stats[1] += 1
            continue
        if confirm_seeds and size[a] == 1 and size[b] == 1 and not checked[sa, sb]:
            checked[sa, sb] = checked[sb, sa] = True
            if not _confirmed(a, b, cam, centers, dirs, valid, M, B, nv, tau, cap, min_shared, tmp, cones):
                rank[sa, sb] = rank[sb, sa] = rank[sa, sb] + DEFERRED
                _rows_changed(rank, sa, sb, rowmin, rowarg)
                stats[2] += 1
                continue
        _merge(sa, sb, slot_root, owner, head, tail, nxt, size, cam_in, M, B, nv, skel, lone_o, lone_d, cost, rank,
               near, centers, dirs, valid, J, tau, cap, min_shared, alpha, beta, points_mode, tot, cnt, cones, gmask)
        _rows_changed(rank, sa, sb, rowmin, rowarg)
        edges[n_edges, 0], edges[n_edges, 1] = a, b
        n_edges += 1
        stats[0] += 1
    return edges[:n_edges], stats


def warm_up() -> None:
    """Compile :func:`run` for the argument types the pipeline passes (a no-op once cached).

    numba compiles on the first call and caches the machine code next to this module; calling this
    first keeps that one-time cost out of the first frame's timing.
    """
    n, J = 2, 2
    f = np.zeros
    one = np.array([0], np.int64)
    run(np.array([0, 1], np.int64), 2, f((n, 3)), np.ones((n, J, 3)) / np.sqrt(3.0), np.ones((n, J), np.bool_),
        np.ones((n, J)), f((n, J, 2)), np.array([1, 0], np.int64), one, one + 1, np.full(1, np.inf), f(1, np.int64),
        0.1, 3, 1.0, 1.0, True, True, 2.0, 0.15, 0.7, 0.3, True, False, np.zeros((0, 2), np.int64))
    idx = np.arange(J, dtype=np.intp)
    joint_distances(f((n, 3)), np.ones((n, J, 3)) / np.sqrt(3.0), np.ones((n, J), np.bool_),
                    np.array([0], np.intp), np.array([1], np.intp), idx, idx)
    pair_summary(np.ones((1, J)), 0.15, 0.3)
    table = np.ones((2, 2), np.bool_)
    table.flags.writeable = False  # as costs.partner_offsets gives it
    guided_pairs(np.array([0, -1], np.int64), np.array([0, 1], np.int64), False, table, np.zeros((0, 0), np.bool_))
    skeleton_costs(f((n, 3)), np.ones((n, J, 3)) / np.sqrt(3.0), np.ones((n, J), np.bool_), f((1, J, 3)), 0.15)
    gather_groups(np.array([0, 1], np.intp), np.ones((n, J)), np.ones((n, J, 3)), f((n, J, 2)),
                  np.array([0, 1], np.intp), np.array([0, 2], np.intp), 2)
    guide_match(np.ones((n, 1, 1)), np.ones((n, 1, 1), np.int64), np.full(n, -1, np.int64), np.array([0, 1], np.int64),
                2, 0.1, 1)
