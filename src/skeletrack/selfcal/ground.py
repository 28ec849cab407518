"""Calibration-free costs between tracklets of two cameras: the transfer of the feet by a ground-plane
homography fitted, with RANSAC, to the likely tracklet matches.

People stand on a common floor, so their feet in two views are related by one homography,
whatever the calibration. Unlike an epipolar distance, which only measures how far a joint lies
from a line, a transfer error is a distance between two points: two people on the same epipolar
line, common with distant cameras whose epipolar lines are nearly parallel, are told apart. And a
homography of a near-planar scene is well conditioned where an essential matrix is not: the
pitch's people occupy a slab 2 m high on a 100 m field, and its per-pair essential matrices are
2-4 deg from the truth (``benchmarks/selfcal_epipolar.py``). Measured on the pitch at 1 deg /
50 cm, seeds 0-3: 0.9-2.8 % of the tracklet poses grouped in the first round belong to another
person, against 8.8-19 % under the essential matrices (BENCHMARKS).

Feet in the air (a running stride lifts them 0.1-0.5 m) break the plane; the RANSAC threshold
and the median over the frames a tracklet pair shares absorb them.
"""

from __future__ import annotations

import logging
import warnings

import cv2
import numpy as np

from ..camera import Rig
from ..skeleton import Skeleton
from .matching import PairCosts, TrackletIndex, distinctive_pairs, group_medians, pose_pairs
from .params import SelfCalParams

__all__ = ["foot_joints", "foot_points", "fit_homography", "transfer_error", "ground_costs"]

log = logging.getLogger(__name__)

_FOOT_WORDS = ("Ankle", "Heel", "Toe")


def foot_joints(skeleton: Skeleton) -> np.ndarray:
    """Indices of the skeleton's ankle, heel and toe joints (empty when it has none)."""
    return np.array([j for j, name in enumerate(skeleton.joints) if any(w in name for w in _FOOT_WORDS)],
                    dtype=np.int64)


def foot_points(index: TrackletIndex, skeleton: Skeleton) -> list[np.ndarray]:
    """Per camera, (N, 2) mean undistorted pixel of each pose's foot joints, px.

    NaN where fewer than a quarter of the layout's foot joints (at least one) were seen: one ankle
    of BODY_25's eight foot points is half a foot away from their mean.
    """
    J = foot_joints(skeleton)
    need = max(1, len(J) // 4)
    out = []
    for p in index.poses:
        if J.size == 0 or len(p) == 0:
            out.append(np.full((len(p), 2), np.nan))
            continue
        f = p.uv[:, J]
        seen = np.isfinite(f[..., 0]).sum(axis=1)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            m = np.nanmean(f, axis=1)
        m[seen < need] = np.nan
        out.append(m)
    return out


def fit_homography(x1: np.ndarray, x2: np.ndarray, threshold_px: float, iterations: int = 2000,
                   min_points: int = 20) -> tuple[np.ndarray | None, float]:
    """Homography ``x2 ~ H x1`` of pixel correspondences (M, 2) by RANSAC: ``(H, inlier share)``.

    None when there are fewer than ``min_points`` correspondences, RANSAC finds no model or the
    model is singular.
    """
    if len(x1) < min_points:
        return None, 0.0
    H, mask = cv2.findHomography(np.ascontiguousarray(x1, dtype=np.float64),
                                 np.ascontiguousarray(x2, dtype=np.float64), cv2.RANSAC, threshold_px,
                                 maxIters=iterations, confidence=0.999)
    if H is None or H.shape != (3, 3) or not np.all(np.isfinite(H)) or abs(np.linalg.det(H)) < 1e-12:
        return None, 0.0
    return H, float(mask.mean())


def _apply(H: np.ndarray, x: np.ndarray) -> np.ndarray:
    h = np.concatenate([x, np.ones(x.shape[:-1] + (1,))], axis=-1) @ H.T
    with np.errstate(invalid="ignore", divide="ignore"):
        return h[..., :2] / h[..., 2:]


def transfer_error(H: np.ndarray, x1: np.ndarray, x2: np.ndarray, size1: float, size2: float) -> np.ndarray:
    """(M,) symmetric transfer error of correspondences (M, 2), each side as a share of its camera's
    pose size (bounding-box diagonal, px): ``(|H x1 - x2| / size2 + |H^-1 x2 - x1| / size1) / 2``."""
    e2 = np.linalg.norm(_apply(H, x1) - x2, axis=-1) / size2
    e1 = np.linalg.norm(_apply(np.linalg.inv(H), x2) - x1, axis=-1) / size1
    return 0.5 * (e1 + e2)


def ground_costs(index: TrackletIndex, rig: Rig, offsets: np.ndarray, candidates: PairCosts,
                 skeleton: Skeleton, params: SelfCalParams) -> tuple[PairCosts, dict]:
    """Tracklet pair costs as median foot transfer errors under per-camera-pair ground homographies.

    For each camera pair, the feet (:func:`foot_points`) of the :func:`distinctive_pairs` of
    ``candidates`` at the sampled frames feed :func:`fit_homography` (threshold
    ``ground_threshold`` of the mean pose size); every pair of that camera pair's tracklets then
    gets the median :func:`transfer_error` over the frames they share. This is done
    ``ground_passes`` times, each pass taking its candidates from the previous pass's costs.
    Camera pairs without a model (too few feet seen together) keep no cost.

    Returns
    -------
    PairCosts (share of the pose size), and per camera pair ``(c1, c2)`` the inlier share of its
    last model (0: none).
    """
    d = np.asarray(offsets, dtype=np.int64)
    ref = index.reference_frames(d)[:: params.cost_frame_step]
    feet = foot_points(index, skeleton)
    size = index.median_pose_size
    K = max(len(index.tracklets), 1)
    C = len(rig)
    # The pose pairs of each camera pair at the sampled frames: the same for every pass.
    rows = {}
    for c1 in range(C):
        for c2 in range(c1 + 1, C):
            r1, r2 = pose_pairs(index, c1, c2, ref - d[c1], int(d[c1] - d[c2]))
            if r1.size:
                rows[(c1, c2)] = (r1, r2)
    costs, quality = candidates, {}
    for _ in range(params.ground_passes):
        cand = distinctive_pairs(index, costs, d, params.match_ratio)
        good = costs.a[cand] * K + costs.b[cand]  # the likely matches' keys
        keys, vals, quality = [], [], {}
        for (c1, c2), (r1, r2) in rows.items():
            t1, t2 = index.owner[c1][r1], index.owner[c2][r2]
            key = np.minimum(t1, t2) * K + np.maximum(t1, t2)
            p1, p2 = feet[c1][r1], feet[c2][r2]
            seen = np.isfinite(p1[:, 0]) & np.isfinite(p2[:, 0])
            fit = seen & np.isin(key, good)
            thr = params.ground_threshold * 0.5 * (size[c1] + size[c2])
            H, share = fit_homography(p1[fit], p2[fit], thr)
            quality[(c1, c2)] = share
            if H is None:
                continue
            keys.append(key[seen])
            vals.append(transfer_error(H, p1[seen], p2[seen], size[c1], size[c2]))
        keys = np.concatenate(keys) if keys else np.zeros(0, np.int64)
        vals = np.concatenate(vals) if vals else np.zeros(0)
        fin = np.isfinite(vals)
        uniq, med, count = group_medians(keys[fin], vals[fin])
        ok = count >= params.min_overlap_samples
        costs = PairCosts(uniq[ok] // K, uniq[ok] % K, med[ok], count[ok])
    log.debug("ground homographies of %d camera pairs, inlier shares %s", len(quality),
              ", ".join(f"{a}-{b}: {q:.2f}" for (a, b), q in quality.items()))
    return costs, quality
