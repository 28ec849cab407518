"""Compiled hypothesis scoring of the robust triangulation (see :mod:`skeletrack.triangulation`).

Scoring every view pair's hypothesis against every view of every joint is the largest step of a
frame on big rigs (24 people x 17 joints x 64 pairs x 12 cameras = 313,000 point-ray distances);
in NumPy its temporaries cost more than the arithmetic. This kernel runs it in one pass per joint
with the same definitions as the NumPy code it replaces (a test checks the two agree).
"""

from __future__ import annotations

import numpy as np
from numba import njit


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
    H = pairs.shape[0]
    g2 = gate * gate
    inliers = np.zeros((M, C), dtype=np.bool_)
    failed = np.zeros(M, dtype=np.bool_)
    X = np.empty(3)
    for m in range(M):
        best, best_h = np.inf, -1
        bx = by = bz = 0.0
        for h in range(H):
            a, b = pairs[h, 0], pairs[h, 1]
            if not (seen[m, a] and seen[m, b]):
                continue
            # Scalars, not views dirs[m, a]: a view per hypothesis cost more than its arithmetic.
            w0x, w0y, w0z = centers[a, 0] - centers[b, 0], centers[a, 1] - centers[b, 1], centers[a, 2] - centers[b, 2]
            bb = dirs[m, a, 0] * dirs[m, b, 0] + dirs[m, a, 1] * dirs[m, b, 1] + dirs[m, a, 2] * dirs[m, b, 2]
            dd = dirs[m, a, 0] * w0x + dirs[m, a, 1] * w0y + dirs[m, a, 2] * w0z
            ee = dirs[m, b, 0] * w0x + dirs[m, b, 1] * w0y + dirs[m, b, 2] * w0z
            denom = 1.0 - bb * bb
            if not denom > 1e-12:
                continue
            s = (bb * ee - dd) / denom
            t = (ee - bb * dd) / denom
            for i in range(3):
                X[i] = 0.5 * (centers[a, i] + s * dirs[m, a, i] + centers[b, i] + t * dirs[m, b, i])
            if not (np.isfinite(X[0]) and np.isfinite(X[1]) and np.isfinite(X[2])):
                continue
            score = 0.0
            for c in range(C):
                if not seen[m, c]:
                    continue
                vx, vy, vz = X[0] - centers[c, 0], X[1] - centers[c, 1], X[2] - centers[c, 2]
                along = vx * dirs[m, c, 0] + vy * dirs[m, c, 1] + vz * dirs[m, c, 2]
                if along > 0:
                    sq = vx * vx + vy * vy + vz * vz - along * along
                    sq = sq if sq > 0 else 0.0
                    score += sq if sq < g2 else g2
                else:
                    score += g2
            if score < best:
                best, best_h = score, h
                bx, by, bz = X[0], X[1], X[2]
        if best_h < 0:
            failed[m] = True
            continue
        count = 0
        for c in range(C):
            if not seen[m, c]:
                continue
            vx, vy, vz = bx - centers[c, 0], by - centers[c, 1], bz - centers[c, 2]
            along = vx * dirs[m, c, 0] + vy * dirs[m, c, 1] + vz * dirs[m, c, 2]
            if along > 0:
                sq = vx * vx + vy * vy + vz * vz - along * along
                if np.sqrt(sq if sq > 0 else 0.0) < gate:
                    inliers[m, c] = True
                    count += 1
        if count < 2:
            failed[m] = True
            for c in range(C):
                inliers[m, c] = False
    return inliers, failed


@njit(cache=True)
def triangulate_rays(centers, dirs, w, f2, iterations):
    """Compiled :func:`skeletrack.triangulation.triangulate_rays` for (M, C) observations.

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
    out = np.full((M, 3), np.nan)
    weight = np.empty(C)
    A = np.empty((3, 3))
    b = np.empty(3)
    for m in range(M):
        seen = 0
        for c in range(C):
            ok = w[m, c] > 0 and np.isfinite(w[m, c])
            weight[c] = w[m, c] * f2[c] if ok else 0.0
            seen += ok
        if seen < 2:
            continue
        x0 = x1 = x2 = np.nan
        for it in range(iterations + 1):
            A[:, :] = 0.0
            b[:] = 0.0
            for c in range(C):
                wc = weight[c]
                if wc == 0.0:
                    continue
                dx, dy, dz = dirs[m, c, 0], dirs[m, c, 1], dirs[m, c, 2]
                ox, oy, oz = centers[c, 0], centers[c, 1], centers[c, 2]
                s = dx * ox + dy * oy + dz * oz
                # w (I - d d^T) and w (I - d d^T) o = w (o - d (d.o))
                A[0, 0] += wc * (1.0 - dx * dx)
                A[0, 1] -= wc * dx * dy
                A[0, 2] -= wc * dx * dz
                A[1, 1] += wc * (1.0 - dy * dy)
                A[1, 2] -= wc * dy * dz
                A[2, 2] += wc * (1.0 - dz * dz)
                b[0] += wc * (ox - dx * s)
                b[1] += wc * (oy - dy * s)
                b[2] += wc * (oz - dz * s)
            a00, a01, a02, a11, a12, a22 = A[0, 0], A[0, 1], A[0, 2], A[1, 1], A[1, 2], A[2, 2]
            c00 = a11 * a22 - a12 * a12
            c01 = a02 * a12 - a01 * a22
            c02 = a01 * a12 - a02 * a11
            det = a00 * c00 + a01 * c01 + a02 * c02
            scale = max(abs(a00), abs(a11), abs(a22), abs(a01), abs(a02), abs(a12))
            if not abs(det) > 1e-12 * scale * scale * scale:
                x0 = x1 = x2 = np.nan
                break
            c11 = a00 * a22 - a02 * a02
            c12 = a01 * a02 - a00 * a12
            c22 = a00 * a11 - a01 * a01
            inv = 1.0 / det
            x0 = (c00 * b[0] + c01 * b[1] + c02 * b[2]) * inv
            x1 = (c01 * b[0] + c11 * b[1] + c12 * b[2]) * inv
            x2 = (c02 * b[0] + c12 * b[1] + c22 * b[2]) * inv
            if it == iterations:
                break
            for c in range(C):
                if not (w[m, c] > 0 and np.isfinite(w[m, c])):
                    continue
                depth = ((x0 - centers[c, 0]) * dirs[m, c, 0] + (x1 - centers[c, 1]) * dirs[m, c, 1]
                         + (x2 - centers[c, 2]) * dirs[m, c, 2])
                weight[c] = w[m, c] * f2[c] / (depth * depth) if depth > 1e-6 else 0.0
                if not np.isfinite(weight[c]):
                    weight[c] = 0.0
        out[m, 0], out[m, 1], out[m, 2] = x0, x1, x2
    return out


# JointStatus codes (skeletrack.structures.JointStatus; a test checks they agree).
OK, TOO_FEW_VIEWS, DEGENERATE, BEHIND_CAMERA, NO_CONSENSUS, NOT_DETECTED = 0, 1, 2, 3, 4, 6


@njit(cache=True)
def _label_lost_behind(dirs, wi, centers, f2, iterations, inliers, X, status):
    """Tell ``BEHIND_CAMERA`` from ``DEGENERATE`` among the joints whose reweighted system turned
    singular (``DEGENERATE`` with a non-finite ``X``); ``status`` is edited in place.

    The reweighting of :func:`triangulate_rays` gives a camera the point lies behind (depth
    <= 1e-6) weight 0; with two views the system is then singular. Such a joint is
    ``BEHIND_CAMERA`` when its last finite iterate lies behind one of its inlier cameras,
    ``DEGENERATE`` otherwise. Iterate k is what ``triangulate_rays`` returns with k passes, so the
    iterates are recomputed, for the lost joints only, with the same code: no other joint's result
    depends on this. Apart from the scan for such joints, the common case costs nothing.
    """
    M, C = wi.shape
    rows = np.empty(M, np.int64)
    R = 0
    for m in range(M):
        if status[m] == DEGENERATE and not (np.isfinite(X[m, 0]) and np.isfinite(X[m, 1]) and np.isfinite(X[m, 2])):
            rows[R] = m
            R += 1
    if R == 0:
        return
    rows = rows[:R]
    sub_dirs = dirs[rows]
    sub_w = wi[rows]
    last = np.full((R, 3), np.nan)
    for it in range(iterations):
        Xi = triangulate_rays(centers, sub_dirs, sub_w, f2, it)
        for e in range(R):
            if np.isfinite(Xi[e, 0]) and np.isfinite(Xi[e, 1]) and np.isfinite(Xi[e, 2]):
                last[e, 0], last[e, 1], last[e, 2] = Xi[e, 0], Xi[e, 1], Xi[e, 2]
    for e in range(R):
        if not np.isfinite(last[e, 0]):
            continue
        m = rows[e]
        for c in range(C):
            if not inliers[m, c]:
                continue
            depth = ((last[e, 0] - centers[c, 0]) * dirs[m, c, 0] + (last[e, 1] - centers[c, 1]) * dirs[m, c, 1]
                     + (last[e, 2] - centers[c, 2]) * dirs[m, c, 2])
            if not depth > 1e-6:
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
        else:
            for c in range(C):
                inliers[m, c] = seen[m, c]
    if ransac:
        multi = np.flatnonzero(nviews >= 3)
        if multi.shape[0] > 0:
            inl, failed = best_inliers(dirs[multi], seen[multi], centers, pairs, gate)
            for e in range(multi.shape[0]):
                m = multi[e]
                for c in range(C):
                    inliers[m, c] = inl[e, c]
                if failed[e]:
                    status[m] = NO_CONSENSUS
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


@njit(cache=True)
def reprojection(R, t, focal, K2, c2, points, inliers, xy):
    """Reprojection errors of triangulated joints, and their observations in undistorted pixels.

    Parameters
    ----------
    R : (C, 3, 3), t : (C, 3), focal : (C,) px, K2 : (C, 2, 2) px, c2 : (C, 2) px, the cameras
    points : (M, 3) float64, metres (NaN where not triangulated)
    inliers : (M, C) bool, the views each joint used
    xy : (M, C, 2) float64, undistorted normalised coordinates of the observations (NaN unseen)

    Returns
    -------
    err : (M,) float64, px, the mean distance over the inlier views of each projected point to its
        observation (NaN for joints without inliers)
    obs_px : (M, C, 2) float64, ``K2 @ xy + c2``, px
    """
    M, C = inliers.shape
    err = np.full(M, np.nan)
    obs = np.empty((M, C, 2))
    for m in range(M):
        tot, n = 0.0, 0
        for c in range(C):
            x, y = xy[m, c, 0], xy[m, c, 1]
            obs[m, c, 0] = K2[c, 0, 0] * x + K2[c, 0, 1] * y + c2[c, 0]
            obs[m, c, 1] = K2[c, 1, 0] * x + K2[c, 1, 1] * y + c2[c, 1]
            if inliers[m, c]:
                px, py, pz = points[m, 0], points[m, 1], points[m, 2]
                u = R[c, 0, 0] * px + R[c, 0, 1] * py + R[c, 0, 2] * pz + t[c, 0]
                v = R[c, 1, 0] * px + R[c, 1, 1] * py + R[c, 1, 2] * pz + t[c, 1]
                z = R[c, 2, 0] * px + R[c, 2, 1] * py + R[c, 2, 2] * pz + t[c, 2]
                du, dv = u / z - x, v / z - y
                tot += np.sqrt(du * du + dv * dv) * focal[c]
                n += 1
        if n > 0:
            err[m] = tot / n
    return err, obs


def warm_up() -> None:
    """Compile the kernels for the argument types the pipeline passes (cached on disk)."""
    best_inliers(np.ones((1, 2, 3)) / np.sqrt(3.0), np.ones((1, 2), np.bool_), np.zeros((2, 3)),
                 np.array([[0, 1]], np.intp), 0.1)
    triangulate_rays(np.zeros((2, 3)), np.ones((1, 2, 3)) / np.sqrt(3.0), np.ones((1, 2)), np.ones(2), 2)
    triangulate_joints(np.ones((1, 2, 3)) / np.sqrt(3.0), np.ones((1, 2)), np.zeros((2, 3)), np.ones(2),
                       np.array([[0, 1]], np.intp), 0.1, True, 2, 0.99)
    reprojection(np.ones((2, 3, 3)), np.zeros((2, 3)), np.ones(2), np.ones((2, 2, 2)), np.zeros((2, 2)),
                 np.ones((1, 3)), np.ones((1, 2), np.bool_), np.ones((1, 2, 2)))
