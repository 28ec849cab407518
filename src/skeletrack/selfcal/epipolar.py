"""Calibration-free costs between tracklets of two cameras: epipolar distances under an essential
matrix fitted, with RANSAC, to the joints of the likely tracklet matches.

Under a wrong calibration the ray-to-ray costs of true pairs carry the calibration's systematic
error, which differs from one camera pair to the next (measured: 0.05-0.4 m on the lab at 3 deg /
15 cm, 0.65 m on the pitch at 1 deg / 50 cm, where people stand 1.5 m apart). The relative
geometry of a camera pair is, however, in the data: thousands of joint correspondences of the
candidate pairs, most of them right, fix the essential matrix, and the wrong pairs are its
outliers. The distance of the joints to their epipolar lines then separates true from wrong
pairs to the level of the detector's noise, whatever the starting extrinsics.
"""

from __future__ import annotations

import logging

import cv2
import numpy as np

from ..camera import Rig
from .matching import PairCosts, TrackletIndex, distinctive_pairs, group_medians, pose_pairs
from .params import SelfCalParams
from .tracklets import nanmedian, pixels_to_normalised

__all__ = ["normalised_points", "fit_essential", "epipolar_costs"]

log = logging.getLogger(__name__)


def normalised_points(rig: Rig, index: TrackletIndex) -> list[np.ndarray]:
    """Per camera, (N, J, 2) undistorted normalised coordinates ``K^-1 [u v 1]`` of every pose joint."""
    return [pixels_to_normalised(cam.K, p.uv) for cam, p in zip(rig, index.poses)]


def fit_essential(x1: np.ndarray, x2: np.ndarray, threshold: float, rng: np.random.Generator,
                  max_points: int = 4000, iterations: int = 1000) -> tuple[np.ndarray | None, float]:
    """Essential matrix of normalised correspondences (M, 2) by RANSAC: ``(E, inlier share)``.

    None when there are fewer than 30 correspondences or RANSAC finds no model. ``iterations``:
    RANSAC's cap (OpenCV's default, 1000; ``SelfCalParams.epipolar_iterations``).
    """
    if len(x1) < 30:
        return None, 0.0
    if len(x1) > max_points:
        pick = rng.choice(len(x1), max_points, replace=False)
        x1, x2 = x1[pick], x2[pick]
    E, mask = cv2.findEssentialMat(np.ascontiguousarray(x1), np.ascontiguousarray(x2), np.eye(3),
                                   method=cv2.RANSAC, prob=0.999, threshold=threshold, maxIters=iterations)
    if E is None or E.shape != (3, 3):
        return None, 0.0  # several solutions stacked (a degenerate sample): not trusted
    return E, float(mask.mean())


def _epipolar_distance(E: np.ndarray, x1: np.ndarray, x2: np.ndarray) -> np.ndarray:
    """Symmetric epipolar distance of normalised points (..., 2), normalised units (NaN stays NaN)."""
    h1 = np.concatenate([x1, np.ones(x1.shape[:-1] + (1,))], axis=-1)
    h2 = np.concatenate([x2, np.ones(x2.shape[:-1] + (1,))], axis=-1)
    l2 = h1 @ E.T  # lines in image 2
    l1 = h2 @ E  # lines in image 1
    r = np.abs(np.sum(h2 * l2, axis=-1))
    with np.errstate(invalid="ignore", divide="ignore"):
        return 0.5 * (r / np.linalg.norm(l2[..., :2], axis=-1) + r / np.linalg.norm(l1[..., :2], axis=-1))


def epipolar_costs(index: TrackletIndex, rig: Rig, offsets: np.ndarray, costs3d: PairCosts,
                   params: SelfCalParams, rng: np.random.Generator, *, camera_pairs: set | None = None,
                   per_size: bool = False) -> tuple[PairCosts, dict]:
    """Tracklet pair costs as median epipolar distances (px) under per-pair fitted essential matrices.

    For each camera pair, the joints of its :func:`distinctive_pairs` under ``costs3d`` (the
    ray-to-ray costs of the current rig) at the sampled frames feed :func:`fit_essential`; every
    pair of that camera pair's tracklets then gets the median, over the frames they share, of its
    poses' median epipolar distance over shared joints, in pixels of the two cameras' mean focal
    length. Camera pairs without a model keep no cost.

    ``camera_pairs``: only these ``(c1, c2)``, ``c1 < c2`` (default: all). ``per_size``: the costs
    as shares of the two cameras' mean median pose size instead of pixels (the unit of
    :func:`skeletrack.selfcal.ground.ground_costs`).

    Returns
    -------
    PairCosts (px, or shares of the pose size with ``per_size``), and per camera pair ``(c1, c2)`` the inlier share of its model (or 0).
    """
    d = np.asarray(offsets, dtype=np.int64)
    ref = index.reference_frames(d)[:: params.cost_frame_step]
    xy = normalised_points(rig, index)
    cand = distinctive_pairs(index, costs3d, d, params.match_ratio)
    good = {(int(a), int(b)) for a, b in zip(costs3d.a[cand], costs3d.b[cand])}
    K = max(len(index.tracklets), 1)
    keys, vals, quality = [], [], {}
    size = index.median_pose_size
    for c1 in range(len(rig)):
        for c2 in range(c1 + 1, len(rig)):
            if camera_pairs is not None and (c1, c2) not in camera_pairs:
                continue
            r1, r2 = pose_pairs(index, c1, c2, ref - d[c1], int(d[c1] - d[c2]))
            if r1.size == 0:
                continue
            t1, t2 = index.owner[c1][r1], index.owner[c2][r2]
            lo, hi = np.minimum(t1, t2), np.maximum(t1, t2)
            sel = np.array([(a, b) in good for a, b in zip(lo.tolist(), hi.tolist())], dtype=bool)
            p1, p2 = xy[c1][r1[sel]], xy[c2][r2[sel]]
            both = np.all(np.isfinite(p1), axis=-1) & np.all(np.isfinite(p2), axis=-1)
            f = 0.5 * (rig[c1].focal_px + rig[c2].focal_px)
            thr_px = max(params.epipolar_min_px, params.epipolar_threshold * 0.5 * (size[c1] + size[c2]))
            E, share = fit_essential(p1[both], p2[both], thr_px / f, rng, iterations=params.epipolar_iterations)
            quality[(c1, c2)] = share
            if E is None:
                continue
            dist = _epipolar_distance(E, xy[c1][r1], xy[c2][r2]) * f  # (M, J) px
            shared = np.isfinite(dist).sum(axis=1)
            ok = shared >= params.min_shared_joints
            cost = nanmedian(dist[ok])
            keys.append(lo[ok] * K + hi[ok])
            vals.append(cost / (0.5 * (size[c1] + size[c2])) if per_size else cost)
    keys = np.concatenate(keys) if keys else np.zeros(0, np.int64)
    vals = np.concatenate(vals) if vals else np.zeros(0)
    uniq, med, count = group_medians(keys, vals)
    ok = count >= params.min_overlap_samples
    log.debug("essential matrices of %d camera pairs, inlier shares %s", len(quality),
              ", ".join(f"{a}-{b}: {q:.2f}" for (a, b), q in quality.items()))
    return PairCosts(uniq[ok] // K, uniq[ok] % K, med[ok], count[ok]), quality
