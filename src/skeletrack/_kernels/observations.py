"""A person's observations, camera by camera, and how well its skeleton reprojects onto them."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def gather_groups(cam, conf, dirs, xy, members, offsets, num_cameras):
    """Observations of groups of poses, camera by camera.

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
