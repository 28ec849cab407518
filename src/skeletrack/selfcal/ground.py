"""Calibration-free costs between tracklets of two cameras: the transfer of the feet by a ground-plane
homography fitted, with RANSAC, to the likely tracklet matches.

People stand on a common floor, so their feet in two views are related by one homography,
whatever the calibration. Unlike an epipolar distance, which only measures how far a joint lies
from a line, a transfer error is a distance between two points: two people on the same epipolar
line, common with distant cameras whose epipolar lines are nearly parallel, are told apart. And a
homography of a near-planar scene is well conditioned where an essential matrix is not: the
pitch's people occupy a slab 2 m high on a 100 m field, and its per-pair essential matrices are
2-4 deg from the truth (``benchmarks/selfcal_epipolar.py``).

The homographies are fitted, by RANSAC, to the feet of the likely matches of two sources: the
starting rig's ray costs, and its floor: the plane through the feet it triangulates, which induces
a homography per camera pair that is off by about the rig's error but keeps true pairs apart from
wrong ones where the rays do not (the pitch's grazing views). The model that explains the most
tracklets wins (``benchmarks/selfcal_first_round.py``; BENCHMARKS).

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
from .tracklets import pixels_to_normalised

__all__ = ["foot_joints", "foot_points", "fit_homography", "transfer_error", "floor_plane", "floor_homographies",
           "ground_costs"]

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


def floor_plane(index: TrackletIndex, rig: Rig, offsets: np.ndarray, candidates: PairCosts, skeleton: Skeleton,
                params: SelfCalParams, rng: np.random.Generator) -> tuple[np.ndarray, float] | None:
    """The floor under the starting rig: ``(n, h)`` with unit normal n and ``n . X = h`` (metres).

    The feet (:func:`foot_points`) of the :func:`distinctive_pairs` of ``candidates`` at the sampled
    frames are triangulated two views at a time (the midpoint of the two rays' closest points) and
    a plane is fitted to them by RANSAC (threshold ``floor_threshold_m``), then refitted to its
    inliers. Wrong matches triangulate anywhere; a wrong rig tilts and shifts the plane by about
    its own error. None when fewer than 20 feet triangulate or no plane holds a tenth of them.
    """
    feet = foot_points(index, skeleton)
    good = _likely_keys(index, candidates, offsets, params)
    return _fit_floor(rig, feet, _foot_pairs(index, feet, offsets, params), good, params, rng)


def _likely_keys(index: TrackletIndex, costs: PairCosts, offsets: np.ndarray, params: SelfCalParams) -> np.ndarray:
    """Keys ``a * K + b`` of the :func:`distinctive_pairs` of ``costs`` (K: the number of tracklets)."""
    K = max(len(index.tracklets), 1)
    m = distinctive_pairs(index, costs, offsets, params.match_ratio)
    return costs.a[m] * K + costs.b[m]


def _foot_pairs(index: TrackletIndex, feet: list[np.ndarray], offsets: np.ndarray,
                params: SelfCalParams) -> dict[tuple[int, int], tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Per camera pair ``(c1, c2)``, the pose pairs at the sampled frames whose feet both cameras saw:
    rows ``r1``, ``r2`` of the two cameras' poses and the tracklet pair keys ``a * K + b``."""
    d = np.asarray(offsets, dtype=np.int64)
    ref = index.reference_frames(d)[:: params.cost_frame_step]
    K = max(len(index.tracklets), 1)
    out = {}
    C = len(index.poses)
    for c1 in range(C):
        for c2 in range(c1 + 1, C):
            r1, r2 = pose_pairs(index, c1, c2, ref - d[c1], int(d[c1] - d[c2]))
            if not r1.size:
                continue
            seen = np.isfinite(feet[c1][r1, 0]) & np.isfinite(feet[c2][r2, 0])
            if seen.any():
                r1, r2 = r1[seen], r2[seen]
                t1, t2 = index.owner[c1][r1], index.owner[c2][r2]
                out[(c1, c2)] = (r1, r2, np.minimum(t1, t2) * K + np.maximum(t1, t2))
    return out


def _fit_floor(rig: Rig, feet: list[np.ndarray], pairs: dict, good: np.ndarray, params: SelfCalParams,
               rng: np.random.Generator) -> tuple[np.ndarray, float] | None:
    """:func:`floor_plane` from the feet's pose pairs (:func:`_foot_pairs`) and the likely matches' keys."""
    dirs = [_directions(cam, f) for cam, f in zip(rig, feet)]
    centres = rig.centers
    points = []
    for (c1, c2), (r1, r2, key) in pairs.items():
        use = np.isin(key, good)
        points.append(_midpoints(centres[c1], dirs[c1][r1[use]], centres[c2], dirs[c2][r2[use]]))
    X = np.concatenate(points) if points else np.zeros((0, 3))
    X = X[np.all(np.isfinite(X), axis=1)]
    if len(X) < 20:
        return None
    S = X[rng.choice(len(X), min(len(X), 5000), replace=False)]  # scored on a sample: the hypotheses are many
    best, best_n = None, 0
    for start in range(0, params.floor_iterations, 250):
        a, b, c = (S[rng.integers(0, len(S), min(250, params.floor_iterations - start))] for _ in range(3))
        n = np.cross(b - a, c - a)
        norm = np.linalg.norm(n, axis=1)
        n, a = n[norm > 1e-9] / norm[norm > 1e-9, None], a[norm > 1e-9]
        count = (np.abs(S @ n.T - np.einsum("ij,ij->i", n, a)) < params.floor_threshold_m).sum(axis=0)
        if count.size and count.max() > best_n:
            i = int(count.argmax())
            best, best_n = (n[i], float(n[i] @ a[i])), int(count[i])
    if best is None or best_n < 0.1 * len(S):
        return None
    inl = np.abs(X @ best[0] - best[1]) < params.floor_threshold_m
    centroid = X[inl].mean(axis=0)
    n = np.linalg.svd(X[inl] - centroid, full_matrices=False)[2][-1]
    log.debug("floor under the starting rig: normal %s, %d of %d feet within %.2f m", np.round(n, 3).tolist(),
              int(inl.sum()), len(X), params.floor_threshold_m)
    return n, float(n @ centroid)


def floor_homographies(rig: Rig, plane: tuple[np.ndarray, float]) -> np.ndarray:
    """(C, 3, 3) per camera the homography from floor coordinates ``(x, y, 1)`` (metres, in an
    orthonormal basis of the plane ``n . X = h``) to its undistorted pixels: ``K [R u, R v, R o + t]``;
    camera a's pixels go to camera b's by ``G_b G_a^-1``."""
    n, h = plane
    u = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    o = n * h
    return np.stack([c.K @ np.column_stack([c.R @ u, c.R @ v, c.R @ o + c.t]) for c in rig])


def _directions(cam, uv: np.ndarray) -> np.ndarray:
    """(N, 3) unit world directions of undistorted pixels (N, 2) (NaN rows stay NaN)."""
    xy = pixels_to_normalised(cam.K, uv)
    d = np.concatenate([xy, np.ones((len(xy), 1))], axis=1) @ cam.R
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def _midpoints(o1: np.ndarray, d1: np.ndarray, o2: np.ndarray, d2: np.ndarray) -> np.ndarray:
    """(M, 3) midpoints of the closest points of rays ``o + s d`` (unit d); NaN where they meet behind
    a camera or are parallel."""
    w = o1 - o2
    b = np.einsum("ij,ij->i", d1, d2)
    dd, e = d1 @ w, d2 @ w
    den = 1.0 - b * b
    with np.errstate(invalid="ignore", divide="ignore"):
        s, t = (b * e - dd) / den, (e - b * dd) / den
        X = 0.5 * (o1 + s[:, None] * d1 + o2 + t[:, None] * d2)
    X[~((s > 0) & (t > 0) & (den > 1e-9))] = np.nan
    return X


def _support(H: np.ndarray, p1: np.ndarray, p2: np.ndarray, pairs: tuple[np.ndarray, np.ndarray, np.ndarray],
             K: int, size1: float, size2: float, threshold: float) -> int:
    """How many tracklets a homography explains: of the tracklet pairs whose feet (p1, p2 of each pose
    pair) transfer within ``threshold`` (share of the pose size) in more than half of their shared
    frames, the number of distinct tracklets on the side with fewer. A chance coincidence of two
    people's feet lasts a frame or two; a true pair's lasts their whole overlap.

    ``pairs``: the distinct tracklet pair keys ``a * K + b``, each pose pair's index into them, and
    their pose pair counts (``np.unique(keys, return_inverse=True, return_counts=True)``).
    """
    uniq, inverse, count = pairs
    within = np.bincount(inverse, weights=transfer_error(H, p1, p2, size1, size2) < threshold, minlength=len(uniq))
    ok = uniq[within > 0.5 * count]
    return min(np.unique(ok // K).size, np.unique(ok % K).size)


def ground_costs(index: TrackletIndex, rig: Rig, offsets: np.ndarray, candidates: PairCosts,
                 skeleton: Skeleton, params: SelfCalParams,
                 rng: np.random.Generator | None = None) -> tuple[PairCosts, dict]:
    """Tracklet pair costs as median foot transfer errors under per-camera-pair ground homographies.

    Per camera pair, the candidate models are the homography the starting rig induces through its
    floor (:func:`floor_plane`, :func:`floor_homographies`) and :func:`fit_homography`
    (threshold ``ground_threshold`` of the mean pose size) on the feet (:func:`foot_points`) of the
    :func:`distinctive_pairs` of ``candidates`` (the given rig's ray costs) and of the floor
    homographies' own costs, at the sampled frames. The model that explains the most tracklets
    (:func:`_support`: transfer below ``ground_support`` in most of their frames) wins. This is done
    ``ground_passes`` times, each pass fitting again to the likely matches of the previous pass's
    models and keeping the previous model where the new one explains fewer. Every pair of a
    camera pair's tracklets then gets the median :func:`transfer_error` over the frames they share.

    The two sources of candidates fail in different places. On the pitch at 1 deg / 50 cm most of
    the ray costs' likely matches of some camera pairs are another person's, and RANSAC locks onto
    a wrong model; the floor homographies are off too, but a wrong pair's feet land much further
    apart than a true pair's, so their likely matches are right (pitch seed 7:
    ``tests/test_selfcal_ground.py``). In a lab metres off, the floor moves with the rig and the
    ray costs hold. Scoring by tracklets
    rather than by feet: a wrong model fitted to many people's feet meets some of them by chance
    for a frame or two, a right one meets a true pair over their whole overlap.

    Returns
    -------
    PairCosts (share of the pose size), and per camera pair ``(c1, c2)`` the share of the
    tracklets (of the camera with fewer) its model explains (0: no model, too few feet seen
    together or fewer than ``ground_min_tracklets`` explained).
    """
    rng = np.random.default_rng(0) if rng is None else rng
    d = np.asarray(offsets, dtype=np.int64)
    feet = foot_points(index, skeleton)
    size = index.median_pose_size
    K = max(len(index.tracklets), 1)
    pairs = _foot_pairs(index, feet, d, params)
    # The camera pairs with enough feet seen together for a homography, and their tracklet pairs.
    rows = {p: (r1, r2, key, np.unique(key, return_inverse=True, return_counts=True))
            for p, (r1, r2, key) in pairs.items() if len(r1) >= 20}
    models: dict[tuple[int, int], np.ndarray] = {}
    likely = _likely_keys(index, candidates, d, params)
    plane = _fit_floor(rig, feet, pairs, likely, params, rng) if rows else None
    if plane is not None:
        G = floor_homographies(rig, plane)
        models = {(c1, c2): G[c2] @ np.linalg.inv(G[c1]) for (c1, c2) in rows}
    goods = [likely] + ([_likely_keys(index, _model_costs(models, rows, feet, size, K, params), d, params)]
                        if models else [])
    support: dict[tuple[int, int], int] = {}
    for n_pass in range(params.ground_passes):
        if n_pass:  # the likely matches of the last pass's models
            goods = [_likely_keys(index, _model_costs(models, rows, feet, size, K, params), d, params)]
        for (c1, c2), (r1, r2, key, tpairs) in rows.items():
            p1, p2 = feet[c1][r1], feet[c2][r2]
            thr = params.ground_threshold * 0.5 * (size[c1] + size[c2])
            options = [models.get((c1, c2))] + [fit_homography(p1[fit], p2[fit], thr)[0]
                                                for good in goods for fit in [np.isin(key, good)]]
            scored = [(_support(H, p1, p2, tpairs, K, size[c1], size[c2], params.ground_support), i, H)
                      for i, H in enumerate(options) if H is not None]
            if scored:
                support[(c1, c2)], _, models[(c1, c2)] = max(scored, key=lambda x: (x[0], -x[1]))
    quality = {}
    for (c1, c2), (r1, r2, key, _) in rows.items():
        n = min(np.unique(key // K).size, np.unique(key % K).size)
        explained = support.get((c1, c2), 0)
        quality[(c1, c2)] = explained / n if explained >= params.ground_min_tracklets else 0.0
    costs = _model_costs({p: H for p, H in models.items() if quality.get(p, 0.0) > 0.0}, rows, feet, size, K, params)
    log.debug("ground homographies of %d camera pairs%s, explained shares %s", len(quality),
              " (a floor found under the starting rig)" if plane is not None else "",
              ", ".join(f"{a}-{b}: {q:.2f}" for (a, b), q in quality.items()))
    return costs, quality


def _model_costs(models: dict, rows: dict, feet: list[np.ndarray], size: list[float], K: int,
                 params: SelfCalParams) -> PairCosts:
    """PairCosts of the tracklet pairs of the camera pairs in ``models``: median transfer error."""
    keys, vals = [], []
    for pair, H in models.items():
        (c1, c2), (r1, r2, key, _) = pair, rows[pair]
        keys.append(key)
        vals.append(transfer_error(H, feet[c1][r1], feet[c2][r2], size[c1], size[c2]))
    keys = np.concatenate(keys) if keys else np.zeros(0, np.int64)
    vals = np.concatenate(vals) if vals else np.zeros(0)
    fin = np.isfinite(vals)
    uniq, med, count = group_medians(keys[fin], vals[fin])
    ok = count >= params.min_overlap_samples
    return PairCosts(uniq[ok] // K, uniq[ok] % K, med[ok], count[ok])
