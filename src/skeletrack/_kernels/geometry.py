"""The ray and point arithmetic of every compiled kernel, once (paper 3.1.1, Eq. 1-3).

Rays are half-lines ``o + s d`` (s >= 0) from a camera centre ``o`` along a unit direction ``d``;
metres throughout. The functions take scalars, not array views: a view per call costs more than
the arithmetic in the inner loops that call them. Every kernel (pair costs, guidance, Algorithm 1,
RANSAC, the swap consensus) and the NumPy-facing functions of :mod:`skeletrack.costs` use these;
there is no second copy of the formulas.

Also here: the 3x3 symmetric solve of the ray intersections (Cramer's rule), and the bounding
shapes that let the greedy loop skip costs it knows are capped (a sphere around a skeleton, a cone
around a pose's rays).
"""

from __future__ import annotations

import numpy as np
from numba import njit

# Margin, metres, on the cone bound before a pose is taken to be beyond the cost cap everywhere.
CONE_MARGIN = 1e-6


@njit(cache=True, forceinline=True)
def ray_offset(px, py, pz, ox, oy, oz, dx, dy, dz):
    """A point against the line o + s d: ``(s, |p - o|^2)``, s the parameter of its foot."""
    vx, vy, vz = px - ox, py - oy, pz - oz
    return vx * dx + vy * dy + vz * dz, vx * vx + vy * vy + vz * vz


@njit(cache=True, forceinline=True)
def point_ray(px, py, pz, ox, oy, oz, dx, dy, dz):
    """Eq. 2: distance of a point to the half-line ray o + s d, s >= 0 (to o behind the camera)."""
    s, sq = ray_offset(px, py, pz, ox, oy, oz, dx, dy, dz)
    if s > 0:
        sq -= s * s
    return np.sqrt(sq) if sq > 0 else 0.0


@njit(cache=True, forceinline=True)
def point_point(px, py, pz, qx, qy, qz):
    """Eq. 3: distance between two points."""
    dx, dy, dz = px - qx, py - qy, pz - qz
    return np.sqrt(dx * dx + dy * dy + dz * dz)


@njit(cache=True, forceinline=True)
def closest_parameters(ox, oy, oz, dx, dy, dz, px, py, pz, ex, ey, ez):
    """The common perpendicular of the lines o + s d and p + t e.

    Returns ``(w0x, w0y, w0z, b, d, e, denom)`` with ``w0 = o - p``, ``b = d.e``, ``d = d.w0``,
    ``e = e.w0`` and ``denom = 1 - b^2`` (0 for parallel lines); the feet are at
    ``s = (b e - d) / denom`` and ``t = (e - b d) / denom``.
    """
    w0x, w0y, w0z = ox - px, oy - py, oz - pz
    b = dx * ex + dy * ey + dz * ez
    d = dx * w0x + dy * w0y + dz * w0z
    e = ex * w0x + ey * w0y + ez * w0z
    return w0x, w0y, w0z, b, d, e, 1.0 - b * b


@njit(cache=True, forceinline=True)
def ray_ray(ox, oy, oz, dx, dy, dz, px, py, pz, ex, ey, ez):
    """Eq. 1: distance between the half-line rays o + s d and p + t e (s, t >= 0)."""
    w0x, w0y, w0z, b, d, e, denom = closest_parameters(ox, oy, oz, dx, dy, dz, px, py, pz, ex, ey, ez)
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
    # On the boundary: one parameter at 0, the other clamped to its half-line.
    t0 = e if e > 0 else 0.0
    rx, ry, rz = w0x - t0 * ex, w0y - t0 * ey, w0z - t0 * ez
    a0 = rx * rx + ry * ry + rz * rz
    s0 = -d if -d > 0 else 0.0
    rx, ry, rz = w0x + s0 * dx, w0y + s0 * dy, w0z + s0 * dz
    a1 = rx * rx + ry * ry + rz * rz
    return np.sqrt(a0 if a0 < a1 else a1)


@njit(cache=True, forceinline=True)
def line_line_signed(ox, oy, oz, dx, dy, dz, px, py, pz, ex, ey, ez):
    """Signed distance between the lines o + s d and p + t e along their common normal d x e
    (unit): ``(p - o) . (d x e) / |d x e|``; NaN for (nearly) parallel lines."""
    nx, ny, nz = dy * ez - dz * ey, dz * ex - dx * ez, dx * ey - dy * ex
    nn = np.sqrt(nx * nx + ny * ny + nz * nz)
    if not nn > 1e-12:
        return np.nan
    return ((px - ox) * nx + (py - oy) * ny + (pz - oz) * nz) / nn


@njit(cache=True, forceinline=True)
def line_midpoint(ox, oy, oz, dx, dy, dz, px, py, pz, ex, ey, ez):
    """Midpoint of the common perpendicular of the lines o + s d and p + t e.

    Returns ``(ok, x, y, z)``; ``ok`` is False (and the point NaN) for (nearly) parallel lines.
    """
    w0x, w0y, w0z, b, d, e, denom = closest_parameters(ox, oy, oz, dx, dy, dz, px, py, pz, ex, ey, ez)
    if not denom > 1e-12:
        return False, np.nan, np.nan, np.nan
    s = (b * e - d) / denom
    t = (e - b * d) / denom
    return True, 0.5 * (ox + s * dx + px + t * ex), 0.5 * (oy + s * dy + py + t * ey), \
        0.5 * (oz + s * dz + pz + t * ez)


@njit(cache=True, forceinline=True)
def solve_sym3(a00, a01, a02, a11, a12, a22, b0, b1, b2):
    """Solve the symmetric 3x3 system ``A x = b`` by Cramer's rule.

    Returns ``(ok, x0, x1, x2)``; ``ok`` is False (and x NaN) when
    ``|det A| <= 1e-12 max|A_ij|^3`` (nearly singular: parallel rays, a single view).
    """
    c00 = a11 * a22 - a12 * a12
    c01 = a02 * a12 - a01 * a22
    c02 = a01 * a12 - a02 * a11
    det = a00 * c00 + a01 * c01 + a02 * c02
    scale = max(abs(a00), abs(a11), abs(a22), abs(a01), abs(a02), abs(a12))
    if not abs(det) > 1e-12 * scale * scale * scale:
        return False, np.nan, np.nan, np.nan
    c11 = a00 * a22 - a02 * a02
    c12 = a01 * a02 - a00 * a12
    c22 = a00 * a11 - a01 * a01
    inv = 1.0 / det
    return True, (c00 * b0 + c01 * b1 + c02 * b2) * inv, (c01 * b0 + c11 * b1 + c12 * b2) * inv, \
        (c02 * b0 + c12 * b1 + c22 * b2) * inv


@njit(cache=True)
def sphere_of(points):
    """Bounding sphere ``(cx, cy, cz, radius)`` of the finite rows of ``points`` (J, 3): centred on
    their mean; radius inf when no row is finite."""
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
            radius = max(radius, point_point(points[j, 0], points[j, 1], points[j, 2], cx, cy, cz))
    return cx, cy, cz, radius


@njit(cache=True)
def pose_cones(centers, dirs, valid):
    """(N, 4): the axis (unit) and half-angle (radians) of a cone from each pose's camera centre
    holding all its joint rays; NaN for a pose without joints."""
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


@njit(cache=True, forceinline=True)
def cone_distance(px, py, pz, o, cone):
    """Distance of a point to a solid cone (apex ``o``, ``cone`` = axis and half-angle): a lower
    bound on its distance to every ray inside the cone."""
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


@njit(cache=True, forceinline=True)
def popcount(x):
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


# ----- the same formulas over arrays, for skeletrack.costs (NumPy in, NumPy out) -----------

@njit(cache=True)
def ray_ray_rows(o1, d1, o2, d2):
    """:func:`ray_ray` of each row of (P, 3) arrays: (P,) metres."""
    P = o1.shape[0]
    out = np.empty(P)
    for p in range(P):
        out[p] = ray_ray(o1[p, 0], o1[p, 1], o1[p, 2], d1[p, 0], d1[p, 1], d1[p, 2],
                         o2[p, 0], o2[p, 1], o2[p, 2], d2[p, 0], d2[p, 1], d2[p, 2])
    return out


@njit(cache=True)
def line_line_signed_rows(o1, d1, o2, d2):
    """:func:`line_line_signed` of each row of (P, 3) arrays: (P,) metres."""
    P = o1.shape[0]
    out = np.empty(P)
    for p in range(P):
        out[p] = line_line_signed(o1[p, 0], o1[p, 1], o1[p, 2], d1[p, 0], d1[p, 1], d1[p, 2],
                                  o2[p, 0], o2[p, 1], o2[p, 2], d2[p, 0], d2[p, 1], d2[p, 2])
    return out


@njit(cache=True)
def point_ray_rows(X, o, d):
    """:func:`point_ray` of each row of (P, 3) arrays: (P,) metres."""
    P = X.shape[0]
    out = np.empty(P)
    for p in range(P):
        out[p] = point_ray(X[p, 0], X[p, 1], X[p, 2], o[p, 0], o[p, 1], o[p, 2], d[p, 0], d[p, 1], d[p, 2])
    return out


@njit(cache=True)
def midpoint_rows(o1, d1, o2, d2):
    """:func:`line_midpoint` of each row of (P, 3) arrays: (P, 3), NaN for parallel lines."""
    P = o1.shape[0]
    out = np.empty((P, 3))
    for p in range(P):
        _, out[p, 0], out[p, 1], out[p, 2] = line_midpoint(
            o1[p, 0], o1[p, 1], o1[p, 2], d1[p, 0], d1[p, 1], d1[p, 2],
            o2[p, 0], o2[p, 1], o2[p, 2], d2[p, 0], d2[p, 1], d2[p, 2])
    return out
