"""Cross-view matching of tracklets by costs accumulated over many frames.

Per frame, the 2D-2D cost of two poses (Eq. 1, 4: ray-to-ray distances of their joints) under a
wrong calibration is biased by metres' worth of systematic error and people near each other are
confused. Accumulated over all the frames two tracklets share, the median cost of the true pair
stays at the level of the calibration error while a wrong pair's grows and varies as the people
move apart: the tracklets are matched on that median, greedily and cycle-consistently (as
Algorithm 1 does with poses, here with whole tracklets).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ..camera import Rig
from ..costs import ray_ray_distance
from .params import SelfCalParams
from .tracklets import (CameraPoses, Tracklet, _sizes, camera_poses, link_tracklets, nanmedian,
                        pixels_to_normalised)

__all__ = ["TrackletIndex", "tracklet_index", "PairCosts", "pose_rays", "pose_pairs", "sample_pair_costs", "tracklet_costs",
           "cluster_tracklets",
           "distinctive_pairs", "group_medians"]

log = logging.getLogger(__name__)


def pose_rays(rig: Rig, poses: list[CameraPoses]) -> list[np.ndarray]:
    """Per camera, (N, J, 3) unit world directions of every pose joint under ``rig`` (NaN where unused).

    The points are undistorted pixels, so only K (skew included), R and the centre are used.
    """
    out = []
    for cam, p in zip(rig, poses):
        xy = pixels_to_normalised(cam.K, p.uv)
        d = np.concatenate([xy, np.ones(xy.shape[:-1] + (1,))], axis=-1) @ cam.R  # R^T x, row form
        out.append(d / np.linalg.norm(d, axis=-1, keepdims=True))
    return out


class TrackletIndex:
    """Which tracklet every pose belongs to, and the poses of each camera by frame.

    Parameters
    ----------
    poses : list of CameraPoses
    tracklets : list of Tracklet (global ids are their positions)
    """

    def __init__(self, poses: list[CameraPoses], tracklets: list[Tracklet]):
        self.poses = poses
        self.tracklets = tracklets
        self.owner = [np.full(len(p), -1, dtype=np.int64) for p in poses]
        for k, tr in enumerate(tracklets):
            self.owner[tr.camera][tr.poses] = k
        self.by_frame: list[dict[int, np.ndarray]] = []
        for c, p in enumerate(poses):
            rows = np.flatnonzero(self.owner[c] >= 0)
            rows = rows[np.argsort(p.frame[rows], kind="stable")]
            frames, starts = np.unique(p.frame[rows], return_index=True)
            self.by_frame.append(dict(zip(frames.tolist(), np.split(rows, starts[1:]))))
        self.camera = np.array([t.camera for t in tracklets], dtype=np.int64)

    @cached_property
    def median_pose_size(self) -> list[float]:
        """Per camera, the median pose size (bounding-box diagonal) of its poses, px (NaN: no pose)."""
        return [float(np.median(_sizes(p.uv))) if len(p) else np.nan for p in self.poses]

    def span(self, offsets: np.ndarray) -> np.ndarray:
        """(K, 2) first and last frame of each tracklet in the first camera's timeline."""
        d = np.asarray(offsets, dtype=np.int64)
        return np.array([[t.first + d[t.camera], t.last + d[t.camera]] for t in self.tracklets],
                        dtype=np.int64).reshape(-1, 2)

    def reference_frames(self, offsets: np.ndarray) -> np.ndarray:
        """Ascending frames of the first camera's timeline in which some tracklet has a pose."""
        d = np.asarray(offsets, dtype=np.int64)
        frames = [np.fromiter(bf.keys(), dtype=np.int64, count=len(bf)) + d[c] for c, bf in enumerate(self.by_frame)]
        return np.unique(np.concatenate(frames)) if frames else np.zeros(0, np.int64)


def tracklet_index(detections, params: SelfCalParams) -> TrackletIndex:
    """Every camera's tracklets of ``detections`` (a DetectionSequence; :func:`.tracklets.camera_poses`,
    :func:`.tracklets.link_tracklets`) in one index."""
    poses = camera_poses(detections, params)
    return TrackletIndex(poses, [t for c, p in enumerate(poses) for t in link_tracklets(p, c, params)])


def pose_pairs(index: TrackletIndex, c1: int, c2: int, frames1: np.ndarray,
               delta: int) -> tuple[np.ndarray, np.ndarray]:
    """Every pair of tracklet poses of camera c1 at its frames ``frames1`` and camera c2 at ``frames1 + delta``:
    (M,) rows of each camera's CameraPoses."""
    bf1, bf2 = index.by_frame[c1], index.by_frame[c2]
    r1, r2 = [], []
    for f in frames1.tolist():
        a, b = bf1.get(f), bf2.get(f + delta)
        if a is not None and b is not None:
            r1.append(np.repeat(a, b.size))
            r2.append(np.tile(b, a.size))
    if not r1:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    return np.concatenate(r1), np.concatenate(r2)


def sample_pair_costs(index: TrackletIndex, rays: list[np.ndarray], centers: np.ndarray, c1: int, c2: int,
                      frames1: np.ndarray, delta: int,
                      params: SelfCalParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pose costs between camera ``c1`` at its frames ``frames1`` and camera ``c2`` at ``frames1 + delta``.

    Eq. 1 per joint (capped at ``joint_cap_m``), the median over the joints both poses saw
    (at least ``min_shared_joints``) as the pose cost.

    Returns
    -------
    t1, t2 : (M,) int64, the tracklets of the two poses
    cost : (M,) float64, metres
    """
    r1, r2 = pose_pairs(index, c1, c2, frames1, delta)
    if r1.size == 0:
        e = np.zeros(0, np.int64)
        return e, e, np.zeros(0)
    d1, d2 = rays[c1][r1], rays[c2][r2]  # (M, J, 3)
    dist = ray_ray_distance(centers[c1], d1, centers[c2], d2)  # NaN where either joint is unused
    dist = np.minimum(dist, params.joint_cap_m)
    shared = np.isfinite(dist).sum(axis=1)
    ok = shared >= params.min_shared_joints
    cost = nanmedian(dist[ok])
    return index.owner[c1][r1[ok]], index.owner[c2][r2[ok]], cost


def group_medians(keys: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Median and count of ``values`` per distinct key: (unique keys, medians, counts)."""
    if keys.size == 0:
        return keys, np.zeros(0), np.zeros(0, np.int64)
    order = np.lexsort((values, keys))
    k, v = keys[order], values[order]
    uniq, starts, counts = np.unique(k, return_index=True, return_counts=True)
    med = 0.5 * (v[starts + (counts - 1) // 2] + v[starts + counts // 2])
    return uniq, med, counts


@dataclass(frozen=True)
class PairCosts:
    """Accumulated costs of tracklet pairs of different cameras (``a < b``).

    Attributes
    ----------
    a, b : (M,) int64, tracklet ids
    cost : (M,) float64, metres: median pose cost over the sampled frames they share
    count : (M,) int64, those frames
    """

    a: np.ndarray
    b: np.ndarray
    cost: np.ndarray
    count: np.ndarray

    def as_dict(self) -> dict[tuple[int, int], float]:
        return {(int(a), int(b)): float(c) for a, b, c in zip(self.a, self.b, self.cost)}


def tracklet_costs(index: TrackletIndex, rig: Rig, offsets: np.ndarray, params: SelfCalParams,
                   rays: list[np.ndarray] | None = None) -> PairCosts:
    """Median pose cost of every pair of tracklets of different cameras over the frames they share.

    Parameters
    ----------
    index : TrackletIndex
    rig : Rig, the current calibration (its rays; distortion is already removed)
    offsets : (C,) int, frames: camera c's frame f is the first camera's ``f + offsets[c]``
    params : SelfCalParams (``cost_frame_step``, ``min_overlap_samples``...)

    Returns
    -------
    PairCosts, pairs with at least ``min_overlap_samples`` sampled frames in common.
    """
    rays = pose_rays(rig, index.poses) if rays is None else rays
    d = np.asarray(offsets, dtype=np.int64)
    ref = index.reference_frames(d)[:: params.cost_frame_step]
    K = max(len(index.tracklets), 1)
    keys, vals = [], []
    C = len(rig)
    for c1 in range(C):
        for c2 in range(c1 + 1, C):
            t1, t2, cost = sample_pair_costs(index, rays, rig.centers, c1, c2, ref - d[c1], int(d[c1] - d[c2]), params)
            lo, hi = np.minimum(t1, t2), np.maximum(t1, t2)
            keys.append(lo * K + hi)
            vals.append(cost)
    keys = np.concatenate(keys) if keys else np.zeros(0, np.int64)
    vals = np.concatenate(vals) if vals else np.zeros(0)
    uniq, med, count = group_medians(keys, vals)
    ok = count >= params.min_overlap_samples
    return PairCosts(uniq[ok] // K, uniq[ok] % K, med[ok], count[ok])


def distinctive_pairs(index: TrackletIndex, costs: PairCosts, offsets: np.ndarray, ratio: float) -> np.ndarray:
    """(M,) bool: pairs clearly better than every simultaneous alternative on both sides.

    Pair (a, b) passes when its cost is at most ``ratio`` times the cost of a with any other
    tracklet of b's camera that overlaps b in time, and likewise for b (a ratio test, as in
    feature matching). Tracklets that follow each other (one person, a broken tracklet) are not
    alternatives to one another.
    """
    span = index.span(offsets)
    by: dict[tuple[int, int], list[tuple[float, int]]] = {}
    for a, b, c in zip(costs.a.tolist(), costs.b.tolist(), costs.cost.tolist()):
        by.setdefault((a, int(index.camera[b])), []).append((c, b))
        by.setdefault((b, int(index.camera[a])), []).append((c, a))
    ok = np.ones(len(costs.cost), dtype=bool)
    for n, (a, b, c) in enumerate(zip(costs.a.tolist(), costs.b.tolist(), costs.cost.tolist())):
        for x, y in ((a, b), (b, a)):
            for c2, z in by[(x, int(index.camera[y]))]:
                if z != y and span[z, 0] <= span[y, 1] and span[y, 0] <= span[z, 1] and c > ratio * c2:
                    ok[n] = False
                    break
            if not ok[n]:
                break
    return ok


def cluster_tracklets(index: TrackletIndex, costs: PairCosts, offsets: np.ndarray, params: SelfCalParams,
                      tau_bounds: tuple[float, float] | None = None) -> tuple[list[list[int]], dict]:
    """Group tracklets of different cameras into people, greedily by accumulated cost.

    Candidates are the :func:`distinctive_pairs` (ratio ``match_ratio``). Each camera pair gets
    its own threshold, ``tau_factor`` times the median cost of its candidates, clipped to
    ``tau_bounds`` (default ``(tau_min_m, tau_max_m)``): a wrong calibration biases the costs of
    each camera pair differently. Costs are divided by their pair's threshold and candidates taken
    in increasing order; joining the groups of a pair is valid when its normalised cost is below 1,
    when no camera then has two tracklets of the group overlapping in time, and when the mean
    normalised cost of all the pairs the join implies (each tracklet of one group with each of the
    other, where they share frames) is below 1 too: the cycle-consistency of Algorithm 1.

    Returns
    -------
    groups : list of lists of tracklet ids, each with tracklets of at least two cameras
    tau : dict (c1, c2) -> threshold of that camera pair, in the costs' unit
    """
    K = len(index.tracklets)
    lo_tau, hi_tau = (params.tau_min_m, params.tau_max_m) if tau_bounds is None else tau_bounds
    cand = distinctive_pairs(index, costs, offsets, params.match_ratio)
    ca, cb = index.camera[costs.a], index.camera[costs.b]
    pair = np.minimum(ca, cb) * 10_000 + np.maximum(ca, cb)
    tau_of = np.full(len(costs.cost), np.nan)
    taus = {}
    for p in np.unique(pair):
        here = pair == p
        sel = here & cand
        t = lo_tau if not sel.any() else float(np.clip(params.tau_factor * np.median(costs.cost[sel]), lo_tau, hi_tau))
        tau_of[here] = t
        taus[(int(p // 10_000), int(p % 10_000))] = t
    norm = costs.cost / tau_of
    span = index.span(offsets)
    lookup = {(int(a), int(b)): float(v) for a, b, v in zip(costs.a, costs.b, norm)}
    members: dict[int, list[int]] = {k: [k] for k in range(K)}
    root = np.arange(K)
    idx = np.flatnonzero(cand)
    for n in idx[np.argsort(norm[idx], kind="stable")]:
        if norm[n] >= 1.0:
            break
        ra, rb = int(root[costs.a[n]]), int(root[costs.b[n]])
        if ra == rb:
            continue
        A, B = members[ra], members[rb]
        if _conflict(A, B, index.camera, span):
            continue
        implied = [lookup.get((min(x, y), max(x, y))) for x in A for y in B if index.camera[x] != index.camera[y]]
        implied = [v for v in implied if v is not None]
        if not implied or float(np.mean(implied)) >= 1.0:
            continue
        members[ra] = A + B
        del members[rb]
        root[B] = ra
    groups = [sorted(m) for m in members.values() if len({int(index.camera[k]) for k in m}) >= 2]
    groups.sort(key=lambda g: (int(span[g, 0].min()), g[0]))
    log.debug("tracklet clustering: %d candidate pairs: %d groups of %d tracklets", int(cand.sum()),
              len(groups), K)
    return groups, taus


def _conflict(A: list[int], B: list[int], camera: np.ndarray, span: np.ndarray) -> bool:
    """Some camera has a tracklet in A and one in B that overlap in time."""
    for x in A:
        for y in B:
            if camera[x] == camera[y] and span[x, 0] <= span[y, 1] and span[y, 0] <= span[x, 1]:
                return True
    return False


def person_frames(index: TrackletIndex, groups: list[list[int]], offsets: np.ndarray, num_cameras: int,
                  budget: int):
    """The person-frames of the tracklet groups: per group and frame of the first camera's
    timeline, the pose of every camera whose tracklet of the group covers it.

    Rows seen by at least two cameras are kept. Every k-th frame (k >= 2, chosen so that about
    ``budget`` rows are used) is marked for the bundle adjustment and the frames halfway between
    are held out (the "no worse" test).

    Returns
    -------
    BundleProblem (:mod:`.bundle`), and the (n, C) int64 pose rows (-1 where unseen) of each row.
    """
    from .bundle import BundleProblem

    d = np.asarray(offsets, dtype=np.int64)
    J = index.poses[0].uv.shape[1] if index.poses else 0
    rows_g, rows_f, rows_p = [], [], []
    for g, members in enumerate(groups):
        table: dict[int, np.ndarray] = {}
        for k in members:
            tr = index.tracklets[k]
            for f, p in zip((tr.frames + d[tr.camera]).tolist(), tr.poses.tolist()):
                slot = table.setdefault(f, np.full(num_cameras, -1, dtype=np.int64))
                if slot[tr.camera] < 0:
                    slot[tr.camera] = p
        for f in sorted(table):
            if (table[f] >= 0).sum() >= 2:
                rows_g.append(g)
                rows_f.append(f)
                rows_p.append(table[f])
    n = len(rows_g)
    pose_rows = np.array(rows_p, dtype=np.int64).reshape(n, num_cameras)
    obs = np.full((n, J, num_cameras, 2), np.nan)
    conf = np.zeros((n, J, num_cameras))
    for c in range(num_cameras):
        have = pose_rows[:, c] >= 0
        obs[have, :, c] = index.poses[c].uv[pose_rows[have, c]]
        conf[have, :, c] = index.poses[c].conf[pose_rows[have, c]]
    frame = np.array(rows_f, dtype=np.int64)
    step = max(2, int(np.ceil(n / max(budget, 1))))
    use = frame % step == 0
    held = frame % step == step // 2
    problem = BundleProblem(obs, conf, np.array(rows_g, dtype=np.int64), frame, use)
    return problem, pose_rows, held
