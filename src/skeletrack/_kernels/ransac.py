"""Robust triangulation of joints (paper 3.3; see :mod:`skeletrack.triangulation` for the method).

Scoring every view pair's hypothesis against every view of every joint is the largest step of a
frame on big rigs (24 people x 17 joints x 64 pairs x 12 cameras = 313,000 point-ray distances);
in NumPy its temporaries cost more than the arithmetic. These kernels run it in one pass per joint.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .geometry import line_midpoint, ray_offset, solve_sym3

# JointStatus codes (skeletrack.structures.JointStatus; a test checks they agree).
OK, TOO_FEW_VIEWS, DEGENERATE, BEHIND_CAMERA, NO_CONSENSUS, NOT_DETECTED = 0, 1, 2, 3, 4, 6


@njit(cache=True, forceinline=True)
def _front_sq(x, y, z, centers, dirs, m, c):
    """Whether the point is in front of camera c (along joint m's ray there), and its squared
    distance to that ray's line (clamped at 0)."""
    along, sq = ray_offset(x, y, z, centers[c, 0], centers[c, 1], centers[c, 2], dirs[m, c, 0], dirs[m, c, 1],
                           dirs[m, c, 2])
    sq = sq - along * along
    return along > 0, (sq if sq > 0 else 0.0)


@njit(cache=True)
def _msac_row(dirs, seen, centers, pairs, gate, m, inliers):
    """MSAC over view pairs for joint m; its inliers written to ``inliers[m]``. False when no
    hypothesis is valid or the best has fewer than two inliers (then no inlier is set)."""
    C = seen.shape[1]
    g2 = gate * gate
    best, best_h = np.inf, -1
    bx = by = bz = 0.0
    for h in range(pairs.shape[0]):
        a, b = pairs[h, 0], pairs[h, 1]
        if not (seen[m, a] and seen[m, b]):
            continue
        ok, x, y, z = line_midpoint(centers[a, 0], centers[a, 1], centers[a, 2], dirs[m, a, 0], dirs[m, a, 1],
                                    dirs[m, a, 2], centers[b, 0], centers[b, 1], centers[b, 2], dirs[m, b, 0],
                                    dirs[m, b, 1], dirs[m, b, 2])
        if not ok or not (np.isfinite(x) and np.isfinite(y) and np.isfinite(z)):
            continue
        score = 0.0
        for c in range(C):
            if not seen[m, c]:
                continue
            front, sq = _front_sq(x, y, z, centers, dirs, m, c)
            score += sq if front and sq < g2 else g2
        if score < best:
            best, best_h = score, h
            bx, by, bz = x, y, z
    if best_h < 0:
        return False
    count = 0
    for c in range(C):
        if not seen[m, c]:
            continue
        front, sq = _front_sq(bx, by, bz, centers, dirs, m, c)
        if front and np.sqrt(sq) < gate:
            inliers[m, c] = True
            count += 1
    if count < 2:
        for c in range(C):
            inliers[m, c] = False
        return False
    return True


@njit(cache=True)
def best_inliers(dirs, seen, centers, pairs, gate):
    """MSAC over view pairs for each joint.

    Parameters
    ----------
    dirs : (M, C, 3) float64, unit ray directions (anything where not ``seen``)
    seen : (M, C) bool
    centers : (C, 3) float64, metres
    pairs : (H, 2) int, the view pairs that make hypotheses
    gate : float, metres

    Returns
    -------
    inliers : (M, C) bool, inliers of the best hypothesis (all False where it failed)
    failed : (M,) bool, no valid hypothesis or fewer than two inliers

    A hypothesis is the midpoint of the common perpendicular of its two views' lines (invalid when
    nearly parallel or either view is unseen); its score sums, over the seen views, the squared
    distance to the half-line ray when the point lies in front of the camera and within ``gate``,
    else ``gate**2``. The first hypothesis of least score wins.
    """
    M, C = seen.shape
    inliers = np.zeros((M, C), dtype=np.bool_)
    failed = np.zeros(M, dtype=np.bool_)
    for m in range(M):
        failed[m] = not _msac_row(dirs, seen, centers, pairs, gate, m, inliers)
    return inliers, failed


@njit(cache=True)
def _triangulate_row(centers, dirs, m, w, f2, iterations, weight):
    """Weighted least-squares intersection of joint m's rays (see :func:`triangulate_rays`):
    ``(x, y, z)``, NaN with fewer than two observations or a (nearly) singular system.
    ``weight`` (C,) is scratch."""
    C = w.shape[1]
    seen = 0
    for c in range(C):
        ok = w[m, c] > 0 and np.isfinite(w[m, c])
        weight[c] = w[m, c] * f2[c] if ok else 0.0
        seen += ok
    if seen < 2:
        return np.nan, np.nan, np.nan
    x0 = x1 = x2 = np.nan
    for it in range(iterations + 1):
        a00 = a01 = a02 = a11 = a12 = a22 = 0.0
        b0 = b1 = b2 = 0.0
        for c in range(C):
            wc = weight[c]
            if wc == 0.0:
                continue
            dx, dy, dz = dirs[m, c, 0], dirs[m, c, 1], dirs[m, c, 2]
            ox, oy, oz = centers[c, 0], centers[c, 1], centers[c, 2]
            s = dx * ox + dy * oy + dz * oz
            # w (I - d d^T) and w (I - d d^T) o = w (o - d (d.o))
            a00 += wc * (1.0 - dx * dx)
            a01 -= wc * dx * dy
            a02 -= wc * dx * dz
            a11 += wc * (1.0 - dy * dy)
            a12 -= wc * dy * dz
            a22 += wc * (1.0 - dz * dz)
            b0 += wc * (ox - dx * s)
            b1 += wc * (oy - dy * s)
            b2 += wc * (oz - dz * s)
        ok, x0, x1, x2 = solve_sym3(a00, a01, a02, a11, a12, a22, b0, b1, b2)
        if not ok or it == iterations:
            break
        for c in range(C):  # reweight by depth: ray distances become image distances
            if not (w[m, c] > 0 and np.isfinite(w[m, c])):
                continue
            depth = (x0 - centers[c, 0]) * dirs[m, c, 0] + (x1 - centers[c, 1]) * dirs[m, c, 1] \
                + (x2 - centers[c, 2]) * dirs[m, c, 2]
            weight[c] = w[m, c] * f2[c] / (depth * depth) if depth > 1e-6 else 0.0
            if not np.isfinite(weight[c]):
                weight[c] = 0.0
    return x0, x1, x2


@njit(cache=True)
def triangulate_rays(centers, dirs, w, f2, iterations):
    """Weighted least-squares intersection of the rays of (M, C) observations, reweighted to pixel
    units (``triangulation.triangulate_views``).

    Parameters
    ----------
    centers : (C, 3) float64, metres
    dirs : (M, C, 3) float64, unit rays (ignored where ``w`` is 0)
    w : (M, C) float64, weights (0: not observed)
    f2 : (C,) float64, squared focal lengths, px^2
    iterations : int, reweighting passes by depth

    Returns
    -------
    (M, 3) float64, metres; NaN with fewer than two observations or (nearly) singular systems.
    """
    M, C = w.shape
    out = np.empty((M, 3))
    weight = np.empty(C)
    for m in range(M):
        out[m, 0], out[m, 1], out[m, 2] = _triangulate_row(centers, dirs, m, w, f2, iterations, weight)
    return out


@njit(cache=True)
def triangulate_rays_each(centers, dirs, w, f2, iterations):
    """:func:`triangulate_rays` with centres per row, (M, C, 3)."""
    M, C = w.shape
    out = np.empty((M, 3))
    weight = np.empty(C)
    for m in range(M):
        out[m, 0], out[m, 1], out[m, 2] = _triangulate_row(centers[m], dirs, m, w, f2, iterations, weight)
    return out


@njit(cache=True)
def _behind(x, y, z, centers, dirs, m, c):
    """Is the point behind camera c, along joint m's ray there (depth <= 1e-6)?"""
    depth = (x - centers[c, 0]) * dirs[m, c, 0] + (y - centers[c, 1]) * dirs[m, c, 1] \
        + (z - centers[c, 2]) * dirs[m, c, 2]
    return not depth > 1e-6


@njit(cache=True)
def _label_lost_behind(dirs, wi, centers, f2, iterations, inliers, X, status):
    """Tell ``BEHIND_CAMERA`` from ``DEGENERATE`` among the joints whose reweighted system turned
    singular (``DEGENERATE`` with a non-finite ``X``); ``status`` is edited in place.

    The reweighting of :func:`triangulate_rays` gives a camera the point lies behind (depth
    <= 1e-6) weight 0; with two views the system is then singular. Such a joint is
    ``BEHIND_CAMERA`` when its last finite iterate lies behind one of its inlier cameras,
    ``DEGENERATE`` otherwise. Iterate k is what ``triangulate_rays`` returns with k passes, so the
    iterates are recomputed, for the lost joints only, with the same code.
    """
    M, C = wi.shape
    weight = np.empty(C)
    for m in range(M):
        if status[m] != DEGENERATE or (np.isfinite(X[m, 0]) and np.isfinite(X[m, 1]) and np.isfinite(X[m, 2])):
            continue
        lx = ly = lz = np.nan
        for it in range(iterations):
            x, y, z = _triangulate_row(centers, dirs, m, wi, f2, it, weight)
            if np.isfinite(x) and np.isfinite(y) and np.isfinite(z):
                lx, ly, lz = x, y, z
        if not np.isfinite(lx):
            continue
        for c in range(C):
            if inliers[m, c] and _behind(lx, ly, lz, centers, dirs, m, c):
                status[m] = BEHIND_CAMERA
                break


@njit(cache=True)
def triangulate_joints(dirs, w, centers, f2, pairs, gate, ransac, iterations, cos_min_angle):
    """The whole of ``triangulation.triangulate_views`` in one pass (see it for the method).

    Parameters
    ----------
    dirs : (M, C, 3), w : (M, C), centers : (C, 3), f2 : (C,) squared focal lengths
    pairs : (H, 2) view pairs of the hypotheses; gate : float, metres; ransac : bool
    iterations : int, reweighting passes; cos_min_angle : float, cos of the least ray angle
        (> 1 disables the check)

    Returns
    -------
    X : (M, 3) float64, NaN unless OK; status : (M,) int8; inliers : (M, C) bool
    """
    M, C = w.shape
    seen = np.zeros((M, C), np.bool_)
    nviews = np.zeros(M, np.int64)
    for m in range(M):
        for c in range(C):
            if w[m, c] > 0 and np.isfinite(dirs[m, c, 0]) and np.isfinite(dirs[m, c, 1]) and np.isfinite(dirs[m, c, 2]):
                seen[m, c] = True
                nviews[m] += 1
    status = np.zeros(M, np.int8)
    inliers = np.zeros((M, C), np.bool_)
    for m in range(M):
        if nviews[m] == 0:
            status[m] = NOT_DETECTED
        elif nviews[m] == 1:
            status[m] = TOO_FEW_VIEWS
        elif ransac and nviews[m] >= 3:
            if not _msac_row(dirs, seen, centers, pairs, gate, m, inliers):
                status[m] = NO_CONSENSUS
        else:
            for c in range(C):
                inliers[m, c] = seen[m, c]
    wi = np.zeros((M, C))
    for m in range(M):
        for c in range(C):
            if inliers[m, c]:
                wi[m, c] = w[m, c]
    X = triangulate_rays(centers, dirs, wi, f2, iterations)
    g2 = gate * gate
    for m in range(M):
        if status[m] != OK:
            continue
        n_inl = 0
        for c in range(C):
            n_inl += inliers[m, c]
        if not (np.isfinite(X[m, 0]) and np.isfinite(X[m, 1]) and np.isfinite(X[m, 2])):
            status[m] = DEGENERATE
            continue
        disagree, behind = False, False
        for c in range(C):
            if not inliers[m, c]:
                continue
            vx, vy, vz = X[m, 0] - centers[c, 0], X[m, 1] - centers[c, 1], X[m, 2] - centers[c, 2]
            depth = vx * dirs[m, c, 0] + vy * dirs[m, c, 1] + vz * dirs[m, c, 2]
            s = depth if depth > 0 else 0.0
            rx, ry, rz = vx - s * dirs[m, c, 0], vy - s * dirs[m, c, 1], vz - s * dirs[m, c, 2]
            if n_inl == 2 and not (rx * rx + ry * ry + rz * rz < g2):
                disagree = True  # two views cannot outvote each other: they must agree within the gate
            if not depth > 0:
                behind = True
        # Behind first: the half-line distance to a camera the point is behind is its distance to
        # the centre, so two views would also "disagree" whatever their lines do.
        if behind:
            status[m] = BEHIND_CAMERA
        elif disagree:
            status[m] = NO_CONSENSUS
        elif cos_min_angle <= 1.0:
            least = 1.0
            for a in range(C):
                if not inliers[m, a]:
                    continue
                for b in range(C):
                    if inliers[m, b]:
                        dot = dirs[m, a, 0] * dirs[m, b, 0] + dirs[m, a, 1] * dirs[m, b, 1] + dirs[m, a, 2] * dirs[m, b, 2]
                        least = min(least, dot)
            if least > cos_min_angle:
                status[m] = DEGENERATE
    if iterations > 0:
        _label_lost_behind(dirs, wi, centers, f2, iterations, inliers, X, status)
    for m in range(M):
        if status[m] != OK:
            X[m, 0] = X[m, 1] = X[m, 2] = np.nan
            for c in range(C):
                inliers[m, c] = False
    return X, status, inliers
