"""Algorithm 1's greedy loop, compiled (see :mod:`skeletrack.association` for the method).

The loop is sequential by nature: every accepted association changes the costs that pick the next
one, so NumPy cannot batch it. It runs here in one compiled call over flat arrays, grouped into
records: structrefs of arrays, one pointer between compiled functions (a named tuple of arrays is
passed and reference-counted array by array, which made the loop's compilation a fifth slower),
and a named tuple of scalars:

- :data:`POSES`, the frame's poses as rays (read only);
- :class:`Rules`, the association's parameters (scalars);
- :data:`GROUPS`, the growing groups: members as linked lists (``head``, ``nxt``, ``tail``), the
  cameras and joints they hold, and each group's skeleton as the least-squares intersection of
  its rays, kept as summed normal equations so that a merge is one addition and one 3x3 solve per
  joint. Per-group arrays are valid at a group's root (its smallest pose index);
- :data:`SLOTS`, the cost and rank tables. They are dense but over *slots*: the groups left once
  the track seeds are merged, in root order; in a guided frame these are the tracked people and
  the few poses no track took, not every pose.

Call it through :func:`algorithm1`, whose arguments are all keywords.
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np
from numba import njit, types
from numba.experimental import structref

from .geometry import (
    CONE_MARGIN,
    cone_distance,
    point_point,
    point_ray,
    popcount,
    pose_cones,
    ray_ray,
    solve_sym3,
    sphere_of,
    valid_masks,
)
from .pairs import pair_cost, pair_rows

# Added to the rank of a deferred seed: larger than any rank a candidate can have.
DEFERRED = 1e6
# After a merge, only groups within this many tau of either part are re-costed: the merged
# skeleton lies near both parts, so a group farther than that from both cannot come within tau.
REFRESH_REACH = 3.0

#: The association's parameters (:class:`skeletrack.association.AssociationParams`).
Rules = namedtuple("Rules", "num_cameras tau min_shared alpha beta check_implied split_rule eps_px cap "
                            "min_agreement agreement_m confirm_seeds points_mode")


@structref.register
class PosesType(types.StructRef):
    """The numba type class of :data:`POSES`."""


@structref.register
class GroupsType(types.StructRef):
    """The numba type class of :data:`GROUPS`."""


@structref.register
class SlotsType(types.StructRef):
    """The numba type class of :data:`SLOTS`."""


@structref.register
class ScratchType(types.StructRef):
    """The numba type class of :data:`SCRATCH`."""


_i1, _i2, _b1, _b2 = types.int64[::1], types.int64[:, ::1], types.bool_[::1], types.bool_[:, ::1]
_f1, _f2, _f3, _f4 = types.float64[::1], types.float64[:, ::1], types.float64[:, :, ::1], types.float64[:, :, :, ::1]
_ro = dict(readonly=True)
#: The frame's poses (read only): camera (N,), centre (N, 3), rays (N, J, 3), joints seen (N, J),
#: confidences (N, J), pixels (N, J, 2), each joint's mirror (J,), and the cone holding each pose's
#: rays (N, 4).
POSES = PosesType([("cam", types.Array(types.int64, 1, "C", **_ro)),
                   ("centers", types.Array(types.float64, 2, "C", **_ro)),
                   ("dirs", types.Array(types.float64, 3, "C", **_ro)),
                   ("valid", types.Array(types.bool_, 2, "C", **_ro)),
                   ("conf", types.Array(types.float64, 2, "C", **_ro)),
                   ("uv", types.Array(types.float64, 3, "C", **_ro)),
                   ("flip", types.Array(types.int64, 1, "C", **_ro)),
                   ("cones", types.Array(types.float64, 2, "C", **_ro))])
#: The groups, indexed by pose (N), valid at roots (``owner[r] == r``): each pose's root, the
#: members as linked lists (``head``, ``tail``, ``nxt``: -1 ends), sizes, the cameras held (N, C),
#: the summed normal equations M (N, J, 3, 3), B (N, J, 3) and rays nv (N, J), the skeleton
#: (N, J, 3), the lone rays (origin, direction; N, J, 3) and the joint bit masks (N,).
GROUPS = GroupsType([("owner", _i1), ("head", _i1), ("tail", _i1), ("nxt", _i1), ("size", _i1), ("cam_in", _b2),
                     ("M", _f4), ("B", _f3), ("nv", _i2), ("skel", _f3), ("lone_o", _f3), ("lone_d", _f3),
                     ("gmask", _i1)])
#: The tables over slots (G): each slot's root, each pose's slot (N,; -1 for none), cost and rank
#: (G, G), the seed pairs already confirmed (G, G), a mask of slots (G,), the row minima of
#: ``rank`` and their columns (G,).
SLOTS = SlotsType([("root", _i1), ("of", _i1), ("cost", _f2), ("rank", _f2), ("checked", _b2), ("near", _b1),
                   ("rowmin", _f1), ("rowarg", _i1)])
#: Scratch space over joints: sums and counts (J,), normal equations (J, 3, 3), (J, 3), (J,) and a
#: skeleton (J, 3).
SCRATCH = ScratchType([("tot", _f1), ("cnt", _i1), ("M", _f3), ("B", _f2), ("nv", _i1), ("skel", _f2)])


@njit(cache=True, forceinline=True)
def _rank(cost, shared, nu, J, rules):
    """Eq. 6 as documented in skeletrack.association; inf for pairs that are no candidates."""
    if not (cost < rules.tau) or shared < rules.min_shared:
        return np.inf
    return cost * (J / max(shared, 1)) ** rules.alpha / (1.0 + nu) ** rules.beta


@njit(cache=True)
def _solve_skeleton(M, B, nv, out):
    """Each joint's least-squares ray intersection from its normal equations; NaN with fewer than
    two rays or a singular system."""
    for j in range(nv.shape[0]):
        if nv[j] < 2:
            out[j, 0] = out[j, 1] = out[j, 2] = np.nan
        else:
            m = M[j]
            b = B[j]
            _, out[j, 0], out[j, 1], out[j, 2] = solve_sym3(m[0, 0], m[0, 1], m[0, 2], m[1, 1], m[1, 2], m[2, 2],
                                                            b[0], b[1], b[2])


@njit(cache=True, inline="always")
def _initial_groups(poses, num_cameras):
    """Every pose a group of its own, with its share of the normal equations,
    ``w (I - d d^T)`` and ``w (I - d d^T) o``, and its rays as lone rays."""
    centers = poses.centers
    dirs = poses.dirs
    valid = poses.valid
    conf = poses.conf
    n, J = valid.shape
    M = np.zeros((n, J, 3, 3))
    B = np.zeros((n, J, 3))
    nv = np.zeros((n, J), np.int64)
    lone_o = np.full((n, J, 3), np.nan)
    lone_d = np.full((n, J, 3), np.nan)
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
                lone_o[p, j, r] = centers[p, r]
                lone_d[p, j, r] = dirs[p, j, r]
    cam_in = np.zeros((n, num_cameras), np.bool_)
    for p in range(n):
        cam_in[p, poses.cam[p]] = True
    groups = structref.new(GROUPS)
    groups.owner = np.arange(n)
    groups.head = np.arange(n)
    groups.tail = np.arange(n)
    groups.nxt = np.full(n, -1)
    groups.size = np.ones(n, np.int64)
    groups.cam_in = cam_in
    groups.M = M
    groups.B = B
    groups.nv = nv
    groups.skel = np.full((n, J, 3), np.nan)
    groups.lone_o = lone_o
    groups.lone_d = lone_d
    groups.gmask = valid_masks(valid)
    return groups


@njit(cache=True, forceinline=True)
def _join(groups, root, other):
    """Make group ``other`` part of group ``root``: members, cameras, joint masks, normal equations."""
    owner = groups.owner
    head = groups.head
    tail = groups.tail
    nxt = groups.nxt
    M = groups.M
    B = groups.B
    nv = groups.nv
    m = head[other]
    while m >= 0:
        owner[m] = root
        m = nxt[m]
    nxt[tail[root]] = head[other]
    tail[root] = tail[other]
    groups.size[root] += groups.size[other]
    cam_in = groups.cam_in
    for c in range(cam_in.shape[1]):
        cam_in[root, c] = cam_in[root, c] or cam_in[other, c]
    groups.gmask[root] |= groups.gmask[other]
    for j in range(nv.shape[1]):
        for r in range(3):
            for c in range(3):
                M[root, j, r, c] += M[other, j, r, c]
            B[root, j, r] += B[other, j, r]
        nv[root, j] += nv[other, j]


@njit(cache=True)
def _lone_rays(groups, root, other):
    """A merged group's lone rays: a joint seen by one member keeps that member's ray."""
    nv = groups.nv
    lone_o = groups.lone_o
    lone_d = groups.lone_d
    for j in range(nv.shape[1]):
        if nv[root, j] == 1:
            if not np.isfinite(lone_d[root, j, 0]):
                for i in range(3):
                    lone_o[root, j, i] = lone_o[other, j, i]
                    lone_d[root, j, i] = lone_d[other, j, i]
        else:
            for i in range(3):
                lone_o[root, j, i] = np.nan
                lone_d[root, j, i] = np.nan


@njit(cache=True, forceinline=True)
def _joint_masks(skel, lone_d, g):
    """Bit masks of group g's joints: triangulated (finite), and known by a lone ray only."""
    fin, lone = np.int64(0), np.int64(0)
    for j in range(skel.shape[1]):
        if np.isfinite(skel[g, j, 0]):
            fin |= np.int64(1) << j
        elif np.isfinite(lone_d[g, j, 0]):
            lone |= np.int64(1) << j
    return fin, lone


@njit(cache=True, forceinline=True)
def _rays_beyond(cx, cy, cz, radius, g, head, nxt, centers, cones, cap):
    """Do all poses of group g have their rays farther than ``cap`` from the sphere?"""
    if not np.isfinite(radius):
        return False
    m = head[g]
    while m >= 0:
        if not (np.isfinite(cones[m, 3]) and cone_distance(cx, cy, cz, centers[m], cones[m]) - radius >= cap + CONE_MARGIN):
            return False
        m = nxt[m]
    return True


@njit(cache=True, forceinline=True)
def _measure(root, r, skel, lone_o, lone_d, size, head, nxt, centers, dirs, valid, tot, cnt, points_mode, cap):
    """Eq. 1-5: the capped Eq. 4 cost of groups ``root`` and ``r`` and their shared joints.

    A single pose against a group: the group's joints against its rays (Eq. 2), or lone ray
    against lone ray (Eq. 1). Two groups: joint to joint (Eq. 3) in ``points_mode``, else the
    larger group's skeleton against the other's rays (both ways for equal sizes). ``tot`` and
    ``cnt`` (J,) are scratch.
    """
    J = valid.shape[1]
    tot[:] = 0.0
    cnt[:] = 0
    if size[r] == 1:
        for j in range(J):
            if not valid[r, j]:
                continue
            p = skel[root, j]
            if np.isfinite(p[0]):
                tot[j] = point_ray(p[0], p[1], p[2], centers[r, 0], centers[r, 1], centers[r, 2],
                                   dirs[r, j, 0], dirs[r, j, 1], dirs[r, j, 2])
                cnt[j] = 1
            elif np.isfinite(lone_d[root, j, 0]):
                tot[j] = ray_ray(lone_o[root, j, 0], lone_o[root, j, 1], lone_o[root, j, 2], lone_d[root, j, 0],
                                 lone_d[root, j, 1], lone_d[root, j, 2], centers[r, 0], centers[r, 1], centers[r, 2],
                                 dirs[r, j, 0], dirs[r, j, 1], dirs[r, j, 2])
                cnt[j] = 1
    elif points_mode:
        for j in range(J):  # Eq. 3
            p = skel[root, j]
            q = skel[r, j]
            if np.isfinite(p[0]) and np.isfinite(q[0]):
                tot[j] = point_point(p[0], p[1], p[2], q[0], q[1], q[2])
                cnt[j] = 1
    else:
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
                        tot[j] += point_ray(p[0], p[1], p[2], centers[m, 0], centers[m, 1], centers[m, 2],
                                            dirs[m, j, 0], dirs[m, j, 1], dirs[m, j, 2])
                        cnt[j] += 1
                m = nxt[m]
        for j in range(J):
            if cnt[j] == 0 and np.isfinite(lone_d[root, j, 0]) and np.isfinite(lone_d[r, j, 0]):
                tot[j] = ray_ray(lone_o[root, j, 0], lone_o[root, j, 1], lone_o[root, j, 2], lone_d[root, j, 0],
                                 lone_d[root, j, 1], lone_d[root, j, 2], lone_o[r, j, 0], lone_o[r, j, 1],
                                 lone_o[r, j, 2], lone_d[r, j, 0], lone_d[r, j, 1], lone_d[r, j, 2])
                cnt[j] = 1
    # Eq. 4 with the per-joint cap.
    total, k = 0.0, 0
    for j in range(J):
        if cnt[j] > 0:
            c = tot[j] / cnt[j]
            total += c if c < cap else cap
            k += 1
    return (total / k if k > 0 else np.inf), k


@njit(cache=True)
def _refresh(sroot, slots, groups, poses, rules, scratch):
    """Recompute the costs of a changed group (slot ``sroot``) against the groups near it
    (``slots.near``; Eq. 1, 2, 3, 5).

    Where every ray involved lies farther than ``cap`` from the skeleton it is measured against
    (a cone around each pose's rays against a sphere around the skeleton), every joint cost is at
    the cap: the cost is set from the count of shared joints, without measuring them. That test
    runs for every near slot, so it is written out here rather than called: a call with array
    arguments costs reference counts that, per slot, made the loop 30 % slower.
    """
    # The arrays once, out of the records (each extraction is a reference count), then keywords.
    roots = slots.root
    near = slots.near
    cost = slots.cost
    rank = slots.rank
    owner = groups.owner
    size = groups.size
    head = groups.head
    nxt = groups.nxt
    gmask = groups.gmask
    skel = groups.skel
    lone_o = groups.lone_o
    lone_d = groups.lone_d
    centers = poses.centers
    dirs = poses.dirs
    valid = poses.valid
    cones = poses.cones
    tot = scratch.tot
    cnt = scratch.cnt
    cap = rules.cap
    points_mode = rules.points_mode
    root = roots[sroot]
    J = valid.shape[1]
    use_cones = J <= 63 and np.isfinite(cap)
    sphere = sphere_of(skel[root])
    root_masks = _joint_masks(skel, lone_d, root)
    # The capped Eq. 4 total of k joints all at the cap, summed as _measure sums it.
    capsum = np.zeros(J + 1)
    for k in range(1, J + 1):
        capsum[k] = capsum[k - 1] + cap
    for s in range(roots.shape[0]):
        r = roots[s]
        if s == sroot or owner[r] != r or not near[s]:
            continue
        k_mask = np.int64(-1)  # the joints whose costs are all at the cap; -1: measure them
        if use_cones:
            cx, cy, cz, radius = sphere
            fin_root, lone_root = root_masks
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
                    rx, ry, rz, rr = sphere_of(skel[r])
                    ok = _rays_beyond(rx, ry, rz, rr, root, head, nxt, centers, cones, cap)
                    k_mask |= gmask[root] & fin_r
                if not ok or (lone_root & lone_r & ~k_mask) != 0:
                    k_mask = np.int64(-1)  # not bounded, or lone rays of both: measure
        if k_mask >= 0:
            k = popcount(k_mask)
            c = capsum[k] / k if k > 0 else np.inf
        else:
            c, k = _measure(root, r, skel=skel, lone_o=lone_o, lone_d=lone_d, size=size, head=head, nxt=nxt,
                            centers=centers, dirs=dirs, valid=valid, tot=tot, cnt=cnt,
                            points_mode=points_mode, cap=cap)
        cost[sroot, s] = cost[s, sroot] = c
        rank[sroot, s] = rank[s, sroot] = _rank(c, k, size[root] - 1 + size[r] - 1, J, rules)


@njit(cache=True, forceinline=True)
def _clear(m, slots):
    """Set row and column m (a slot) of the symmetric cost and rank tables to inf.

    Only the finite entries are touched, found along the row (rank is finite only where cost is):
    clearing whole columns costs a cache miss per row, and in a guided frame most entries are
    inf already.
    """
    cost = slots.cost
    rank = slots.rank
    for c in range(cost.shape[1]):
        if cost[m, c] < np.inf:
            cost[m, c] = cost[c, m] = np.inf
            rank[m, c] = rank[c, m] = np.inf


@njit(cache=True, inline="always")
def _merge(sa, sb, slots, groups, poses, rules, scratch):
    """Merge the groups of slots sa and sb (the root stays the smaller index) and refresh its costs."""
    sroot, sother = (sa, sb) if sa < sb else (sb, sa)
    root = slots.root[sroot]
    other = slots.root[sother]
    _join(groups, root, other)
    _solve_skeleton(groups.M[root], groups.B[root], groups.nv[root], groups.skel[root])
    _lone_rays(groups, root, other)
    near = slots.near
    cost = slots.cost
    reach = REFRESH_REACH * rules.tau
    for s in range(near.shape[0]):
        near[s] = min(cost[sroot, s], cost[sother, s]) < reach
    _clear(sother, slots)
    _clear(sroot, slots)
    _refresh(sroot, slots, groups, poses, rules, scratch)


@njit(cache=True, inline="always")
def _join_seeds(seed_edges, groups, edges):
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
    owner = groups.owner
    n = owner.shape[0]
    n_edges = 0
    touched = np.zeros(n, np.bool_)
    for e in range(seed_edges.shape[0]):
        a = seed_edges[e, 0]
        b = seed_edges[e, 1]
        if owner[a] == owner[b]:
            continue
        ra = owner[a]
        rb = owner[b]
        root, other = (ra, rb) if ra < rb else (rb, ra)
        _join(groups, root, other)
        _lone_rays(groups, root, other)
        touched[root] = True
        touched[other] = False
        edges[n_edges, 0], edges[n_edges, 1] = a, b
        n_edges += 1
    for root in range(n):
        if touched[root]:
            _solve_skeleton(groups.M[root], groups.B[root], groups.nv[root], groups.skel[root])
    return n_edges, touched


@njit(cache=True, inline="always")
def _make_slots(owner):
    """The tables over the groups there are now, in root order (a merge keeps the smaller root,
    so the order holds)."""
    n = owner.shape[0]
    slot_of = np.full(n, -1)
    G = 0
    for p in range(n):
        if owner[p] == p:
            slot_of[p] = G
            G += 1
    root = np.empty(G, np.int64)
    for p in range(n):
        if slot_of[p] >= 0:
            root[slot_of[p]] = p
    slots = structref.new(SLOTS)
    slots.root = root
    slots.of = slot_of
    slots.cost = np.full((G, G), np.inf)
    slots.rank = np.full((G, G), np.inf)
    slots.checked = np.zeros((G, G), np.bool_)
    slots.near = np.zeros(G, np.bool_)
    slots.rowmin = np.full(G, np.inf)
    slots.rowarg = np.full(G, -1)
    return slots


@njit(cache=True, inline="always")
def _seed_costs(pi, pk, pcost, pshared, pairs, touched, slots, groups, poses, rules, scratch):
    """Fill the slot tables once the seeds are merged.

    Two single poses keep their 2D-2D pair cost (Eq. 1, 4); each merged group is measured against
    the groups with a pose within ``REFRESH_REACH * tau`` (2D-2D) of any of its poses, in root
    order (a later group's measure of an earlier one is the one kept).
    """
    J = poses.valid.shape[1]
    size = groups.size
    owner = groups.owner
    head = groups.head
    nxt = groups.nxt
    roots = slots.root
    slot_of = slots.of
    cost = slots.cost
    rank = slots.rank
    near = slots.near
    indptr = pairs.indptr
    nbr = pairs.nbr
    val = pairs.val
    reach = REFRESH_REACH * rules.tau
    for p in range(pi.shape[0]):
        a = pi[p]
        b = pk[p]
        sa = slot_of[a]
        sb = slot_of[b]
        if sa >= 0 and sb >= 0 and size[a] == 1 and size[b] == 1:
            cost[sa, sb] = cost[sb, sa] = pcost[p]
            # nu = 0, as an int64 like the other call's: one compilation of _rank, not one per literal
            rank[sa, sb] = rank[sb, sa] = _rank(pcost[p], pshared[p], np.int64(0), J, rules)
    for sroot in range(roots.shape[0]):
        root = roots[sroot]
        if not touched[root]:
            continue
        near[:] = False
        m = head[root]
        while m >= 0:
            for e in range(indptr[m], indptr[m + 1]):
                if val[e] < reach:
                    near[slot_of[owner[nbr[e]]]] = True
            m = nxt[m]
        _clear(sroot, slots)
        _refresh(sroot, slots, groups, poses, rules, scratch)


@njit(cache=True, forceinline=True)
def _row_min(rank, rowmin, rowarg, r):
    """Least entry of row r of the rank table and its first column."""
    best, arg = np.inf, -1
    for c in range(rank.shape[1]):
        if rank[r, c] < best:
            best = rank[r, c]
            arg = c
    rowmin[r], rowarg[r] = best, arg


@njit(cache=True)
def _rows_changed(slots, a, b):
    """Keep the row minima right after rows and columns a and b of the rank table changed.

    With them, the greedy loop finds the best candidate in O(G) instead of a scan of all G^2
    entries (G slots), and picks the same one: the first least entry in row-major order (as
    ``np.argmin``).
    """
    rank = slots.rank
    rowmin = slots.rowmin
    rowarg = slots.rowarg
    _row_min(rank, rowmin, rowarg, a)
    _row_min(rank, rowmin, rowarg, b)
    for r in range(rank.shape[0]):
        if r == a or r == b:
            continue
        if rowarg[r] == a or rowarg[r] == b:
            _row_min(rank, rowmin, rowarg, r)
            continue
        for c in (a, b):
            v = rank[r, c]
            if v < rowmin[r] or (v == rowmin[r] and v < np.inf and c < rowarg[r]):
                rowmin[r], rowarg[r] = v, c


@njit(cache=True)
def _best(slots):
    """The best candidate (a, b) over slots, or (-1, -1) when none is left."""
    rowmin = slots.rowmin
    best, a = np.inf, -1
    for r in range(rowmin.shape[0]):
        if rowmin[r] < best:
            best = rowmin[r]
            a = r
    b = slots.rowarg[a] if a >= 0 else -1  # one return: (-1, -1) typed as the other (int64, int64)
    return a, b


@njit(cache=True)
def _split_compatible(pa, pb, ha, hb, nxt, uv, valid, cam, indptr, nbr, val, tau, eps_px):
    """Paper 3.2: two poses of one image may be one person when they share no joint (beyond
    near-identical coordinates) and both associate well with a third pose of another image (a pose
    of either group, whose heads are ``ha`` and ``hb``)."""
    for j in range(valid.shape[1]):
        if valid[pa, j] and valid[pb, j]:
            gx, gy = uv[pa, j, 0] - uv[pb, j, 0], uv[pa, j, 1] - uv[pb, j, 1]
            if np.sqrt(gx * gx + gy * gy) > eps_px:
                return False
    for h in range(2):
        r = ha if h == 0 else hb
        while r >= 0:
            if cam[r] != cam[pa] and pair_cost(indptr, nbr, val, pa, r) < tau and \
                    pair_cost(indptr, nbr, val, pb, r) < tau:
                return True
            r = nxt[r]
    return False


@njit(cache=True)
def _agrees(group, pose, groups, poses, rules):
    """Share of a single pose's joints near the group's joints or their mirror images (fused poses)."""
    skel = groups.skel
    lone_o = groups.lone_o
    lone_d = groups.lone_d
    centers = poses.centers
    dirs = poses.dirs
    valid = poses.valid
    flip = poses.flip
    J = valid.shape[1]
    shared, agree = 0, 0
    ox = centers[pose, 0]
    oy = centers[pose, 1]
    oz = centers[pose, 2]
    for j in range(J):
        if not valid[pose, j]:
            continue
        if np.isfinite(lone_d[group, j, 0]):
            near = ray_ray(lone_o[group, j, 0], lone_o[group, j, 1], lone_o[group, j, 2], lone_d[group, j, 0],
                           lone_d[group, j, 1], lone_d[group, j, 2], ox, oy, oz, dirs[pose, j, 0], dirs[pose, j, 1],
                           dirs[pose, j, 2])
        else:
            near = np.inf
            for jj in (j, flip[j]):
                p = skel[group, jj]
                if np.isfinite(p[0]):
                    dd = point_ray(p[0], p[1], p[2], ox, oy, oz, dirs[pose, j, 0], dirs[pose, j, 1], dirs[pose, j, 2])
                    near = min(near, dd)
            if not np.isfinite(near):
                continue
        shared += 1
        if near < rules.agreement_m:
            agree += 1
    return shared == 0 or agree >= rules.min_agreement * shared


@njit(cache=True, inline="always")
def _valid(a, b, groups, poses, pairs, rules):
    """May groups a and b be associated? One pose per camera (unless split parts, paper 3.2), the
    implied associations' mean 2D-2D cost below tau, and a single pose agreeing with the group."""
    head = groups.head
    nxt = groups.nxt
    size = groups.size
    cam_in = groups.cam_in
    cam = poses.cam
    indptr = pairs.indptr
    nbr = pairs.nbr
    val = pairs.val
    tau = rules.tau
    conflict = False
    for c in range(cam_in.shape[1]):
        if cam_in[a, c] and cam_in[b, c]:
            conflict = True
            break
    if conflict:
        if not rules.split_rule:
            return False
        pa = head[a]
        while pa >= 0:
            pb = head[b]
            while pb >= 0:
                if cam[pa] == cam[pb] and not _split_compatible(
                        pa, pb, head[a], head[b], nxt=nxt, uv=poses.uv, valid=poses.valid, cam=cam, indptr=indptr,
                        nbr=nbr, val=val, tau=tau, eps_px=rules.eps_px):
                    return False
                pb = nxt[pb]
            pa = nxt[pa]
    if rules.check_implied and size[a] + size[b] > 2:
        tot, cnt = 0.0, 0
        pa = head[a]
        while pa >= 0:
            pb = head[b]
            while pb >= 0:
                c = pair_cost(indptr, nbr, val, pa, pb)
                if np.isfinite(c):
                    tot += c
                    cnt += 1
                pb = nxt[pb]
            pa = nxt[pa]
        if cnt > 0 and tot / cnt >= tau:
            return False
    if rules.min_agreement > 0 and (size[a] == 1) != (size[b] == 1):
        group, pose = (b, a) if size[a] == 1 else (a, b)
        if not _agrees(group, pose, groups, poses, rules):
            return False
    return True


@njit(cache=True, inline="always")
def _confirmed(a, b, groups, poses, rules, scratch):
    """Does a pose of a third camera agree with the skeleton of single poses a and b?

    A pose whose rays all pass farther than ``cap`` from the skeleton's bounding sphere (its cone)
    has every joint at the cap, a mean of ``cap`` > ``tau``: it is skipped unmeasured (a crowd seen
    by many cameras has hundreds of such poses per candidate).
    """
    cam = poses.cam
    centers = poses.centers
    dirs = poses.dirs
    valid = poses.valid
    cones = poses.cones
    M = groups.M
    B = groups.B
    nv = groups.nv
    n, J = valid.shape
    cap, tau = rules.cap, rules.tau
    M2 = scratch.M
    B2 = scratch.B
    nv2 = scratch.nv
    tmp = scratch.skel
    for j in range(J):
        for r in range(3):
            for c in range(3):
                M2[j, r, c] = M[a, j, r, c] + M[b, j, r, c]
            B2[j, r] = B[a, j, r] + B[b, j, r]
        nv2[j] = nv[a, j] + nv[b, j]
    _solve_skeleton(M2, B2, nv2, tmp)
    cx, cy, cz, radius = sphere_of(tmp)
    bound = cap > tau and np.isfinite(radius)
    any_other = False
    for q in range(n):
        if cam[q] == cam[a] or cam[q] == cam[b]:
            continue
        any_other = True
        if bound and np.isfinite(cones[q, 3]) and \
                cone_distance(cx, cy, cz, centers[q], cones[q]) - radius >= cap + CONE_MARGIN:
            continue
        tot, cnt = 0.0, 0
        for j in range(J):
            if valid[q, j] and np.isfinite(tmp[j, 0]):
                dd = point_ray(tmp[j, 0], tmp[j, 1], tmp[j, 2], centers[q, 0], centers[q, 1], centers[q, 2],
                               dirs[q, j, 0], dirs[q, j, 1], dirs[q, j, 2])
                tot += dd if dd < cap else cap
                cnt += 1
        if cnt >= rules.min_shared and tot / cnt < tau:
            return True
    return not any_other


@njit(cache=True)
def _run(cam, centers, dirs, valid, conf, uv, flip, cones, pi, pk, pcost, pshared, rules, seed_edges):
    """Algorithm 1: while a valid association exists, accept the best-ranked one (see
    :func:`algorithm1`, which calls it with keywords)."""
    poses = structref.new(POSES)
    poses.cam = cam
    poses.centers = centers
    poses.dirs = dirs
    poses.valid = valid
    poses.conf = conf
    poses.uv = uv
    poses.flip = flip
    poses.cones = cones
    n, J = valid.shape
    edges = np.zeros((max(n - 1, 1), 2), np.int64)
    stats = np.zeros(3, np.int64)
    groups = _initial_groups(poses, rules.num_cameras)
    scratch = structref.new(SCRATCH)
    scratch.tot = np.zeros(J)
    scratch.cnt = np.zeros(J, np.int64)
    scratch.M = np.empty((J, 3, 3))
    scratch.B = np.empty((J, 3))
    scratch.nv = np.empty(J, np.int64)
    scratch.skel = np.empty((J, 3))
    pairs = pair_rows(n, pi, pk, pcost)
    n_edges, touched = _join_seeds(seed_edges, groups, edges)
    slots = _make_slots(groups.owner)
    _seed_costs(pi, pk, pcost, pshared, pairs, touched, slots, groups, poses, rules, scratch)
    for r in range(slots.root.shape[0]):
        _row_min(slots.rank, slots.rowmin, slots.rowarg, r)
    size = groups.size
    while True:
        sa, sb = _best(slots)
        if sa < 0:
            break
        a = slots.root[sa]
        b = slots.root[sb]
        if not _valid(a, b, groups, poses, pairs, rules):
            slots.rank[sa, sb] = slots.rank[sb, sa] = np.inf
            _rows_changed(slots, sa, sb)
            stats[1] += 1
            continue
        if rules.confirm_seeds and size[a] == 1 and size[b] == 1 and not slots.checked[sa, sb]:
            slots.checked[sa, sb] = slots.checked[sb, sa] = True
            if not _confirmed(a, b, groups, poses, rules, scratch):
                slots.rank[sa, sb] = slots.rank[sb, sa] = slots.rank[sa, sb] + DEFERRED
                _rows_changed(slots, sa, sb)
                stats[2] += 1
                continue
        _merge(sa, sb, slots, groups, poses, rules, scratch)
        _rows_changed(slots, sa, sb)
        edges[n_edges, 0], edges[n_edges, 1] = a, b
        n_edges += 1
        stats[0] += 1
    return edges[:n_edges], stats


def algorithm1(*, cam: np.ndarray, num_cameras: int, centers: np.ndarray, dirs: np.ndarray, valid: np.ndarray,
               conf: np.ndarray, uv: np.ndarray, flip: np.ndarray, pairs_i: np.ndarray, pairs_k: np.ndarray,
               pair_costs: np.ndarray, pair_shared: np.ndarray, tau: float, min_shared: int, alpha: float,
               beta: float, check_implied: bool, split_rule: bool, eps_px: float, cap: float,
               min_agreement: float, agreement_m: float, confirm_seeds: bool, points_mode: bool,
               seeds: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Run Algorithm 1's greedy loop on one frame's poses.

    Parameters (all keywords)
    -------------------------
    cam : (N,) int, centers : (N, 3) metres, dirs : (N, J, 3) unit rays, valid : (N, J) bool,
    conf : (N, J), uv : (N, J, 2) px
        The poses (:class:`skeletrack.costs.PoseViews`).
    num_cameras : int
    flip : (J,) int, each joint's mirror image (``Skeleton.flip_index``)
    pairs_i, pairs_k : (P,) int, the pose pairs (each once); pair_costs : (P,) their capped 2D-2D
        costs (Eq. 1, 4; metres); pair_shared : (P,) their shared joints. A pair not listed is no
        candidate.
    tau, min_shared, alpha, beta, check_implied, split_rule, eps_px, cap, min_agreement,
    agreement_m, confirm_seeds, points_mode
        :class:`skeletrack.association.AssociationParams` (``cap`` inf for none; ``points_mode``:
        ``group_cost == "points"``).
    seeds : (S, 2) int, optional
        Associations made before the loop (poses matched to a tracked person), merged as given.

    Returns
    -------
    edges : (E, 2) int64, the accepted associations in order
    stats : (3,) int64, accepted, rejected and deferred candidates
    """
    c_array = np.ascontiguousarray  # the layout of the fields of POSES
    centers, dirs, valid = c_array(centers, dtype=float), c_array(dirs, dtype=float), c_array(valid, dtype=bool)
    rules = Rules(int(num_cameras), float(tau), int(min_shared), float(alpha), float(beta), bool(check_implied),
                  bool(split_rule), float(eps_px), float(cap), float(min_agreement), float(agreement_m),
                  bool(confirm_seeds), bool(points_mode))
    seed_edges = np.zeros((0, 2), np.int64) if seeds is None else np.asarray(seeds, dtype=np.int64).reshape(-1, 2)
    return _run(cam=c_array(cam, dtype=np.int64), centers=centers, dirs=dirs, valid=valid,
                conf=c_array(conf, dtype=float), uv=c_array(uv, dtype=float), flip=c_array(flip, dtype=np.int64),
                cones=pose_cones(centers, dirs, valid), pi=np.asarray(pairs_i, dtype=np.int64),
                pk=np.asarray(pairs_k, dtype=np.int64), pcost=np.ascontiguousarray(pair_costs, dtype=float),
                pshared=np.asarray(pair_shared, dtype=np.int64), rules=rules, seed_edges=seed_edges)
