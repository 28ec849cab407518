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
from ..structures import DetectionSequence, FrameDetections
from .matching import TrackletIndex, group_medians, pose_rays, sample_pair_costs
from .params import SelfCalParams

__all__ = ["shift_scores", "estimate_offsets", "apply_time_offsets", "with_rig", "assignments_in_first_timeline"]

log = logging.getLogger(__name__)


def shift_scores(index: TrackletIndex, rays: list[np.ndarray], rig: Rig, c1: int, c2: int, shifts: np.ndarray,
                 params: SelfCalParams) -> tuple[np.ndarray, np.ndarray]:
    """Score of every relative shift between cameras c1 and c2 (frame f of c1 with f + shift of c2).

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
        t1, t2, cost = sample_pair_costs(index, rays, rig.centers, c1, c2, frames1, int(s), params)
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


def estimate_offsets(index: TrackletIndex, rig: Rig, params: SelfCalParams, around: np.ndarray | None = None,
                     radius: int = 3) -> tuple[np.ndarray, dict]:
    """Each camera's time offset relative to the first camera, frames (sub-frame).

    Parameters
    ----------
    index : TrackletIndex
    rig : Rig, the current calibration
    params : SelfCalParams (``max_offset_frames`` bounds each camera's offset)
    around : (C,) float, optional
        A previous estimate: each pair's shifts are then scanned only within ``radius`` frames of
        what it implies (the re-estimate with a refined rig), instead of the whole range.

    Returns
    -------
    offsets : (C,) float64, offsets[0] = 0; NaN for a camera no pair could place
    pairs : dict (c1, c2) -> (shift, weight): the per-pair estimates used
    """
    C = len(rig)
    rays = pose_rays(rig, index.poses)
    S = int(params.max_offset_frames)
    full = np.arange(-2 * S, 2 * S + 1)
    pairs: dict[tuple[int, int], tuple[float, float]] = {}
    for c1 in range(C):
        for c2 in range(c1 + 1, C):
            if around is None:
                shifts = full
            else:
                mid = int(np.rint(around[c1] - around[c2]))
                shifts = np.arange(mid - radius, mid + radius + 1)
            score, matched = shift_scores(index, rays, rig, c1, c2, shifts, params)
            if not np.isfinite(score).any():
                continue
            i = int(np.argmin(score))
            lo, hi = score[i - 1] if i > 0 else np.inf, score[i + 1] if i + 1 < len(score) else np.inf
            shift = float(shifts[i]) + _vertex(lo, score[i], hi)
            # Weight: how clearly the dip stands out (median rise to the other shifts), times the
            # tracklets that voted.
            rest = score[np.isfinite(score) & (np.abs(shifts - shifts[i]) > 2)]
            rise = float(np.median(rest) - score[i]) / max(score[i], 1e-6) if rest.size else 0.0
            if rise > 0:
                pairs[(c1, c2)] = (shift, rise * matched[i])
    offsets = np.full(C, np.nan)
    offsets[0] = 0.0
    if not pairs:
        return offsets, pairs
    eq = list(pairs.items())
    for _ in range(3):  # weighted least squares, dropping pairs that disagree by over a frame
        A = np.zeros((len(eq) + 1, C))
        b = np.zeros(len(eq) + 1)
        w = np.zeros(len(eq) + 1)
        for n, ((c1, c2), (shift, weight)) in enumerate(eq):
            # d_c1 - d_c2 = shift: frame f of c1 and f + shift of c2 are one instant.
            A[n, c1], A[n, c2], b[n], w[n] = 1.0, -1.0, shift, weight
        A[-1, 0], w[-1] = 1.0, 1e6  # d_0 = 0
        sw = np.sqrt(w)[:, None]
        x, *_ = np.linalg.lstsq(A * sw, b * sw[:, 0], rcond=None)
        resid = np.abs(A[:-1] @ x - b[:-1])
        keep = resid <= 1.0
        if keep.all() or keep.sum() < C - 1:
            break
        eq = [e for e, k in zip(eq, keep) if k]
    placed = np.zeros(C, dtype=bool)
    placed[0] = True
    for (c1, c2), _ in eq:
        placed[[c1, c2]] = True
    offsets = np.where(placed, x - x[0], np.nan)
    if np.any(np.abs(offsets[placed]) > S + 0.5):
        log.warning("time offsets %s exceed max_offset_frames = %d", np.round(offsets, 2).tolist(), S)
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
                                 detections.source, detections.fps)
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
                             f"{detections.source} (time offsets {whole.tolist()})", detections.fps)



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
                             detections.fps)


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
