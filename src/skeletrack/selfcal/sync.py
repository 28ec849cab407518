"""Time offsets between cameras, from the people, and detections resampled into one timeline.

Convention (as ``Camera.time_offset_frames``): an offset d means that the camera's frame f shows
the same instant as the first camera's frame ``f + d``. For two cameras a and b, frame f of a and
frame ``f + d_a - d_b`` of b show one instant.

Estimation: for each pair of cameras and each relative shift, the tracklets of the two are
compared by the accumulated cost of :mod:`.matching`, and the shift's score is the median over
the first camera's tracklets of their best match. Moving people make the score dip at the true
shift (a wrong shift adds the distance walked in between to every true pair), whatever the
calibration adds. The dip's position is refined to a fraction of a frame by fitting a V to the
three scores around it (the score grows linearly with the shift for people moving steadily), and
the per-pair shifts are reconciled into one offset per camera by weighted least squares.
"""

from __future__ import annotations

import logging

import numpy as np

from ..camera import Camera, Rig
from ..costs import signed_line_distance
from ..structures import DetectionSequence, FrameDetections
from .matching import TrackletIndex, group_medians, pose_pairs, pose_rays
from .params import SelfCalParams
from .tracklets import nanmedian

__all__ = ["articulation_costs", "shift_scores", "consensus_offsets", "estimate_offsets", "apply_time_offsets", "with_rig", "assignments_in_first_timeline"]

log = logging.getLogger(__name__)


def articulation_costs(index: TrackletIndex, rays: list[np.ndarray], centers: np.ndarray, c1: int, c2: int,
                       frames1: np.ndarray, delta: int,
                       params: SelfCalParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pose costs between camera ``c1`` at its frames ``frames1`` and camera ``c2`` at ``frames1 + delta``
    that a calibration error does not bias.

    Per joint, the signed distance between the two cameras' lines through it along their common
    normal (:func:`skeletrack.costs.signed_line_distance`). A calibration error of a degree or two
    moves them all by about the same amount: a person is small beside its distance to the cameras.
    A wrong time shift moves the limbs, which swing, against the trunk. The cost is the mean over
    the joints both poses saw (at least ``min_shared_joints``) of the absolute deviation of the
    signed distances from their median: the pose's articulation mismatch, in metres. (Eq. 1's
    distance itself carries the calibration's bias, which a time shift can cancel along the
    direction people walk: under 2 deg / 10 cm its dips sat up to 20 frames off.)

    Returns
    -------
    t1, t2 : (M,) int64, the tracklets of the two poses
    cost : (M,) float64, metres
    """
    r1, r2 = pose_pairs(index, c1, c2, frames1, delta)
    if r1.size == 0:
        e = np.zeros(0, np.int64)
        return e, e, np.zeros(0)
    dist = signed_line_distance(centers[c1], rays[c1][r1], centers[c2], rays[c2][r2])  # (M, J)
    ok = np.isfinite(dist).sum(axis=1) >= params.min_shared_joints
    dist = dist[ok]
    dev = np.abs(dist - nanmedian(dist)[:, None])
    cost = np.nansum(dev, axis=1) / np.isfinite(dev).sum(axis=1)
    return index.owner[c1][r1[ok]], index.owner[c2][r2[ok]], cost


def shift_scores(index: TrackletIndex, rays: list[np.ndarray], rig: Rig, c1: int, c2: int, shifts: np.ndarray,
                 params: SelfCalParams) -> tuple[np.ndarray, np.ndarray]:
    """Score of every relative shift between cameras c1 and c2 (frame f of c1 with f + shift of c2).

    Per tracklet pair, the median over the sampled frames they share (at least
    ``min_overlap_samples``) of :func:`articulation_costs`; the score is the median over c1's
    tracklets of their best match.

    Returns
    -------
    score : (S,) float64, metres: median over c1's tracklets of the best accumulated cost (inf: none)
    matched : (S,) int64, the number of c1 tracklets with a match
    """
    frames1 = np.array(sorted(index.by_frame[c1]), dtype=np.int64)[:: params.cost_frame_step]
    K = max(len(index.tracklets), 1)
    score = np.full(len(shifts), np.inf)
    matched = np.zeros(len(shifts), dtype=np.int64)
    for i, s in enumerate(shifts.tolist()):
        t1, t2, cost = articulation_costs(index, rays, rig.centers, c1, c2, frames1, int(s), params)
        keys, med, count = group_medians(t1 * K + t2, cost)
        ok = count >= params.min_overlap_samples
        if not ok.any():
            continue
        best = np.full(K, np.inf)
        np.minimum.at(best, keys[ok] // K, med[ok])
        best = best[np.isfinite(best)]
        score[i] = float(np.median(best))
        matched[i] = best.size
    return score, matched


def _vertex(y_minus: float, y0: float, y_plus: float) -> float:
    """Sub-sample position of a V-shaped minimum from three equally spaced samples, in [-0.5, 0.5]."""
    if not (np.isfinite(y_minus) and np.isfinite(y_plus)):
        return 0.0
    rise = max(y_minus, y_plus) - y0
    if rise <= 0:
        return 0.0
    return float(np.clip((y_minus - y_plus) / (2.0 * rise), -0.5, 0.5))


def consensus_offsets(curves: dict[tuple[int, int], np.ndarray], shifts: np.ndarray, num_cameras: int,
                      max_offset: int, rng=None, starts: int = 50) -> tuple[np.ndarray, float]:
    """Whole offsets of every camera that agree best with all the camera pairs' shift scores.

    Each pair's curve is divided by its median (1 = a typical shift, lower = a dip) and capped at 1,
    and the offsets minimise the sum over pairs of the normalised score at the shift they imply,
    ``d_c1 - d_c2`` (1 where a pair has no score there). A pair whose deepest dip is elsewhere is
    outvoted by the cycles through the other pairs (``d_a - d_b + d_b - d_c = d_a - d_c``), and a
    pair whose true dip is only its second is read there. The search is coordinate descent over
    whole offsets in ``[-max_offset, max_offset]`` from ``starts`` spanning trees of the pairs'
    deepest dips (random edge orders, ``rng``) and from all offsets 0; the best end point is kept.

    Parameters
    ----------
    curves : dict (c1, c2) -> (S,) float, scores over ``shifts`` (lower is better; inf: none)
    shifts : (S,) int, consecutive, the relative shifts ``d_c1 - d_c2`` scored
    num_cameras : int
    max_offset : int
    rng : seed or Generator (default 0)
    starts : int

    Returns
    -------
    offsets : (C,) int64, offsets[0] = 0
    objective : float, the sum of normalised scores at them (lower is better)

    Example
    -------
    >>> s = np.arange(-4, 5)
    >>> v = lambda k: np.abs(s - k) + 1.0          # a V with its dip at shift k
    >>> consensus_offsets({(0, 1): v(2), (1, 2): v(1), (0, 2): v(3)}, s, 3, 3)[0].tolist()
    [0, -2, -3]
    """
    rng = np.random.default_rng(0 if rng is None else rng)
    C, lo = int(num_cameras), int(shifts[0])
    norm, deepest = {}, {}
    for pair, s in curves.items():
        s = np.asarray(s, dtype=float)
        fin = np.isfinite(s)
        if not fin.any():
            continue
        norm[pair] = np.minimum(np.where(fin, s / max(float(np.median(s[fin])), 1e-12), 1.0), 1.0)
        deepest[pair] = int(shifts[int(np.argmin(norm[pair]))])

    def objective(D: np.ndarray) -> np.ndarray:  # (N, C) whole offsets -> (N,)
        total = np.zeros(len(D))
        for (a, b), s in norm.items():
            i = D[:, a] - D[:, b] - lo
            inside = (i >= 0) & (i < len(s))
            total += np.where(inside, s[np.clip(i, 0, len(s) - 1)], 1.0)
        return total

    grid = np.arange(-int(max_offset), int(max_offset) + 1)

    def descend(d: np.ndarray) -> np.ndarray:
        for _ in range(10 * C):
            before = d.copy()
            for c in range(1, C):
                D = np.repeat(d[None], len(grid), axis=0)
                D[:, c] = grid
                d = D[int(np.argmin(objective(D)))]
            if np.array_equal(before, d):
                break
        return d

    seeds = [np.zeros(C, dtype=np.int64)]
    edges = list(deepest)
    for _ in range(starts if edges else 0):
        seeds.append(np.clip(_tree_offsets(C, [edges[i] for i in rng.permutation(len(edges))], deepest),
                             -int(max_offset), int(max_offset)))
    best, best_value = seeds[0], np.inf
    for s0 in seeds:
        d = descend(s0.copy())
        value = float(objective(d[None])[0])
        if value < best_value:
            best, best_value = d, value
    return best - best[0], best_value


def _tree_offsets(C: int, edges: list[tuple[int, int]], shift: dict[tuple[int, int], int]) -> np.ndarray:
    """Offsets implied by the spanning forest the edges make in their order (d_c1 - d_c2 = shift)."""
    root = list(range(C))

    def find(x: int) -> int:
        while root[x] != x:
            x = root[x]
        return x

    adj: dict[int, list[tuple[int, int]]] = {c: [] for c in range(C)}
    for a, b in edges:
        if find(a) != find(b):
            root[find(a)] = find(b)
            adj[a].append((b, -shift[(a, b)]))
            adj[b].append((a, shift[(a, b)]))
    d = np.zeros(C, dtype=np.int64)
    seen, stack = {0}, [0]
    while stack:
        x = stack.pop()
        for y, step in adj[x]:
            if y not in seen:
                d[y] = d[x] + step
                seen.add(y)
                stack.append(y)
    return d


def estimate_offsets(index: TrackletIndex, rig: Rig, params: SelfCalParams) -> tuple[np.ndarray, dict]:
    """Each camera's time offset relative to the first camera from the tracklet scores, frames.

    Every camera pair's score is scanned over all relative shifts up to twice
    ``max_offset_frames``, the whole offsets are their :func:`consensus_offsets`, and the fraction
    of a frame comes from the V fits of the pairs' dips at the shifts the consensus implies,
    reconciled by weighted least squares (and kept within half a frame of the whole offsets).

    Parameters
    ----------
    index : TrackletIndex
    rig : Rig, the current calibration
    params : SelfCalParams (``max_offset_frames`` bounds each camera's offset)

    Returns
    -------
    offsets : (C,) float64, offsets[0] = 0; NaN for a camera no pair could place
    pairs : dict (c1, c2) -> (shift, weight): the per-pair estimates at the consensus
    """
    C = len(rig)
    rays = pose_rays(rig, index.poses)
    S = int(params.max_offset_frames)
    full = np.arange(-2 * S, 2 * S + 1)
    curves: dict[tuple[int, int], np.ndarray] = {}
    votes: dict[tuple[int, int], np.ndarray] = {}
    for c1 in range(C):
        for c2 in range(c1 + 1, C):
            score, matched = shift_scores(index, rays, rig, c1, c2, full, params)
            if np.isfinite(score).any():
                curves[(c1, c2)], votes[(c1, c2)] = score, matched
    offsets = np.full(C, np.nan)
    offsets[0] = 0.0
    if not curves:
        return offsets, {}
    whole, _ = consensus_offsets(curves, full, C, S)
    pairs: dict[tuple[int, int], tuple[float, float]] = {}
    for (c1, c2), score in curves.items():
        i = int(whole[c1] - whole[c2]) - int(full[0])
        if not np.isfinite(score[i]):
            continue
        lo, hi = score[i - 1] if i > 0 else np.inf, score[i + 1] if i + 1 < len(score) else np.inf
        # Weight: how far the dip lies below the pair's typical score, times the tracklets that voted.
        depth = 1.0 - score[i] / float(np.median(score[np.isfinite(score)]))
        if depth > 0:
            pairs[(c1, c2)] = (float(full[i]) + _vertex(lo, score[i], hi), depth * votes[(c1, c2)][i])
    placed = np.zeros(C, dtype=bool)
    placed[0] = True
    for c1, c2 in pairs:
        placed[[c1, c2]] = True
    frac = np.zeros(C)
    if pairs:
        A = np.zeros((len(pairs) + 1, C))
        b = np.zeros(len(pairs) + 1)
        w = np.zeros(len(pairs) + 1)
        for n, ((c1, c2), (shift, weight)) in enumerate(pairs.items()):
            # d_c1 - d_c2 = shift: frame f of c1 and f + shift of c2 are one instant.
            A[n, c1], A[n, c2], b[n], w[n] = 1.0, -1.0, shift, weight
        A[-1, 0], w[-1] = 1.0, 1e6  # d_0 = 0
        sw = np.sqrt(w)[:, None]
        x, *_ = np.linalg.lstsq(A * sw, b * sw[:, 0], rcond=None)
        frac = np.clip(x - x[0] - whole, -0.5, 0.5)
    offsets = np.where(placed, whole + frac, np.nan)
    return offsets, pairs


def apply_time_offsets(detections: DetectionSequence, offsets=None) -> DetectionSequence:
    """The detections in the first camera's timeline: camera c's poses at frame g are its frame ``g - d_c``.

    Whole frames: a fractional offset is rounded to the nearest frame (logged at INFO; the
    residual half frame or less is what the benchmark measures as the cost of rounding). The
    frames are the input's; a camera has no poses at a frame whose ``g - d_c`` it lacks. The
    returned rig carries offsets 0, so applying twice is harmless.

    Parameters
    ----------
    detections : DetectionSequence
    offsets : (C,) float, optional
        Default: the rig's ``time_offset_frames``.

    Returns
    -------
    DetectionSequence, lazy like its input (each source frame is read once while iterating).

    Raises
    ------
    ValueError
        ``offsets`` not of one finite value per camera.
    """
    rig = detections.rig
    d = np.array([c.time_offset_frames for c in rig] if offsets is None else offsets, dtype=float).reshape(-1)
    if d.shape != (len(rig),) or not np.all(np.isfinite(d)):
        raise ValueError(f"offsets must be {len(rig)} finite numbers of frames; got {np.asarray(offsets).tolist()}")
    whole = np.rint(d).astype(np.int64)
    if np.any(np.abs(d - whole) > 1e-9):
        log.info("time offsets %s rounded to whole frames %s", np.round(d, 3).tolist(), whole.tolist())
    if all(c.time_offset_frames == 0 for c in rig):
        zero_rig = rig
    else:
        zero_rig = Rig(Camera(c.name, c.K, c.R, c.t, c.dist, c.size, c.fisheye, 0.0) for c in rig)
    if not whole.any():
        if zero_rig is rig:
            return detections
        return DetectionSequence(zero_rig, detections.skeleton, detections.frames, detections._loader,
                                 detections.source, detections.fps, detections.from_files)
    available = set(detections.frames)
    J = detections.skeleton.num_joints
    empty = np.zeros((0, J, 3))
    cache: dict[int, FrameDetections] = {}
    span = int(np.abs(whole).max()) * 2 + 2

    def load(g: int) -> FrameDetections:
        poses = []
        for c in range(len(rig)):
            f = g - int(whole[c])
            if f not in available:
                poses.append(empty)
                continue
            if f not in cache:
                cache[f] = detections[f]
                for old in [k for k in cache if abs(k - g) > span]:
                    del cache[old]
            poses.append(cache[f].poses[c])
        return FrameDetections(g, tuple(poses))

    return DetectionSequence(zero_rig, detections.skeleton, detections.frames, load,
                             f"{detections.source} (time offsets {whole.tolist()})", detections.fps,
                             detections.from_files)



def with_rig(detections: DetectionSequence, rig: Rig) -> DetectionSequence:
    """The same detections handed over with another calibration of the same cameras (lazy).

    Raises
    ------
    ValueError
        ``rig`` does not have the detections' camera names in their order.
    """
    if tuple(rig.names) != tuple(detections.rig.names):
        raise ValueError(f"the rig's cameras {list(rig.names)} are not the detections' {list(detections.rig.names)}")
    return DetectionSequence(rig, detections.skeleton, detections.frames, detections._loader, detections.source,
                             detections.fps, detections.from_files)


def assignments_in_first_timeline(assignments: np.ndarray, offsets, frames=None) -> np.ndarray:
    """2D-pose rows ``(frame, camera, detection, id)`` of each camera's own frames moved into the first
    camera's timeline, as :func:`apply_time_offsets` moves the detections (for scoring a synchronised
    reconstruction against a truth whose assignments are per camera frame).

    Parameters
    ----------
    assignments : (A, 4) int64
    offsets : (C,) float, rounded to whole frames as :func:`apply_time_offsets` does
    frames : iterable of int, optional: keep only rows that land on these frames

    Returns
    -------
    (A', 4) int64, a new array
    """
    a = np.array(assignments, dtype=np.int64, copy=True).reshape(-1, 4)
    a[:, 0] += np.rint(np.asarray(offsets, dtype=float)).astype(np.int64)[a[:, 1]]
    if frames is not None:
        a = a[np.isin(a[:, 0], np.fromiter(frames, dtype=np.int64))]
    return a
