"""What becomes of a linked track: the cull, then the filters (paper 3.3).

**Cull.** A track shorter than ``min_length_frames`` or with fewer than ``min_mean_joints`` joints
on average is culled (paper: 30 frames, 5 joints).

**Filtering.** The link rule's tolerance is reused to drop joints that jump and to decide whether
a joint's hole may be interpolated. With the speed rule (the paper's), a joint jumps when it is
farther than tau_S from the same joint in both neighbouring frames, and a joint missing for up to
``joint_gap_frames`` frames is interpolated linearly when the frames around the gap agree within
tau_S. With the predicted rule, a joint jumps when it is farther from the straight line (constant
velocity) through the same joint in the neighbouring frames than ``motion_tolerance_m`` allows,
and a hole is interpolated also when the joint moved across it as the body did, within the same
tolerance. Frames a link skipped are filled by linear interpolation between the skeletons at its
ends; every track is smoothed with a 3-frame triangle filter (1/4, 1/2, 1/4) when the frames are at
video rate (``smooth_max_interval_s``).
"""

from __future__ import annotations

import numpy as np

from ..structures import Track
from .linking import mean_displacement
from .params import TrackingParams

__all__ = ["postprocess_track"]


def _body_speed_mps(A: np.ndarray, B: np.ndarray, seconds: np.ndarray) -> np.ndarray:
    """(T,) speed of the body between skeletons A and B (T, J, 3), ``seconds`` apart: their mean
    joint displacement (0 where they share no joint), m/s."""
    both = np.isfinite(A[..., 0]) & np.isfinite(B[..., 0])
    n = both.sum(axis=-1)
    total = np.where(both[..., None], B - A, 0.0).sum(axis=1)
    mean = np.divide(total, n[:, None], out=np.zeros_like(total), where=n[:, None] > 0)
    return np.linalg.norm(mean, axis=-1) / seconds


def _drop_jumps(frames: np.ndarray, X: np.ndarray, params: TrackingParams, fps: float | None) -> np.ndarray:
    """Drop the joints that jump against both neighbouring measured frames (module docstring)."""
    X = X.copy()
    T = len(frames)
    if T < 3:
        return X
    if params.predicted:
        return _drop_jumps_predicted(frames, X, params, fps or params.fps)
    gap_prev = np.diff(frames)[:-1]
    gap_next = np.diff(frames)[1:]
    d_prev = np.linalg.norm(X[1:-1] - X[:-2], axis=-1)  # (T-2, J)
    d_next = np.linalg.norm(X[1:-1] - X[2:], axis=-1)
    tp = params.tau_s(gap_prev, fps)[:, None]
    tn = params.tau_s(gap_next, fps)[:, None]
    jump = (d_prev > tp) & (d_next > tn)  # NaN comparisons are False: needs both neighbours
    X[1:-1][jump] = np.nan
    return X


def _drop_jumps_predicted(frames: np.ndarray, X: np.ndarray, params: TrackingParams, rate: float) -> np.ndarray:
    """The predicted rule's jump test on a copy ``X`` (T >= 3): a joint jumps when it is off the
    straight line through the same joint in the two neighbouring frames, and neither side vouches
    for it. A side vouches when the joint is on the line its two frames on that side extrapolate to
    it or, with one frame of the joint on that side (a track's end), within ``first_link_m`` of it:
    so a joint next to a jump, whose line the jump bends, is kept. Tolerances are
    ``motion_tolerance_m`` (Lagrange factors t1 * t2 between neighbours, t * (t + span) ahead), the
    body's speed measured between the neighbours."""
    t = frames / rate
    mid = X[1:-1]
    t1, t2 = t[1:-1] - t[:-2], t[2:] - t[1:-1]
    w = (t1 / (t1 + t2))[:, None, None]
    speed = _body_speed_mps(X[:-2], X[2:], t1 + t2)
    off = np.linalg.norm(mid - (X[:-2] + w * (X[2:] - X[:-2])), axis=-1)  # (T-2, J), NaN without both neighbours
    jump = off > params.motion_tolerance_m(np.minimum(t1, t2), speed, t1 * t2)[:, None]
    for side in (-1, 1):  # the frames before, then after
        near = X[:-2] if side < 0 else X[2:]
        dt = t1 if side < 0 else t2
        far = np.full_like(near, np.nan)
        span = np.full(len(dt), np.nan)
        if len(X) > 3:
            if side < 0:
                far[1:], span[1:] = X[:-3], t[1:-2] - t[:-3]
            else:
                far[:-1], span[:-1] = X[3:], t[3:] - t[2:-1]
        with np.errstate(invalid="ignore"):
            line = near + (near - far) * (dt / span)[:, None, None]
            tol = params.motion_tolerance_m(dt, speed, dt * (dt + span))[:, None]
            on_line = np.linalg.norm(mid - line, axis=-1) <= tol
        within_reach = np.linalg.norm(mid - near, axis=-1) <= params.first_link_m(dt * rate, rate)[:, None]
        alone = ~np.isfinite(far[..., 0]) & within_reach
        jump &= ~(on_line | alone)
    X[1:-1][jump] = np.nan
    return X


def _interpolate_joints(frames: np.ndarray, X: np.ndarray, params: TrackingParams, fps: float | None) -> np.ndarray:
    """Fill a joint missing for up to joint_gap_frames measured frames when its ends agree."""
    X = X.copy()
    g = params.joint_gap_frames
    if g == 0:
        return X
    T, J, _ = X.shape
    present = np.isfinite(X[..., 0])
    rate = fps or params.fps
    for j in range(J):
        idx = np.flatnonzero(present[:, j])
        if len(idx) < 2:
            continue
        holes = np.diff(idx) - 1
        for h in np.flatnonzero((holes >= 1) & (holes <= g)):
            a, b = idx[h], idx[h + 1]
            if np.linalg.norm(X[a, j] - X[b, j]) >= params.tau_s(frames[b] - frames[a], fps):
                if not params.predicted:
                    continue
                # Or the joint moved across the hole as the body did (a sprinter's feet), within the
                # limbs' and the noise's share: an arm waved by someone standing still is the speed
                # bound's, a runner's stride the body's.
                seconds = (frames[b] - frames[a]) / rate
                body = mean_displacement(X[a], X[b])
                off = np.linalg.norm(X[b, j] - X[a, j] - body)
                if off >= params.motion_tolerance_m(seconds, np.linalg.norm(body) / seconds, 0.0):
                    continue
            w = (frames[a + 1:b] - frames[a]) / (frames[b] - frames[a])
            X[a + 1:b, j] = X[a, j] + w[:, None] * (X[b, j] - X[a, j])
    return X


def _smooth(frames: np.ndarray, X: np.ndarray) -> np.ndarray:
    """3-frame triangle filter over consecutive frames; weights renormalised at gaps and ends."""
    out = X.copy()
    T = len(frames)
    if T < 2:
        return out
    w_c = np.where(np.isfinite(X[..., :1]), 0.5, 0.0)
    acc = np.where(np.isfinite(X), X, 0.0) * w_c
    wsum = w_c.copy()
    consecutive = np.diff(frames) == 1
    for shift, sl_to, sl_from in ((1, slice(1, None), slice(None, -1)), (-1, slice(None, -1), slice(1, None))):
        nb = X[sl_from]
        ok = np.isfinite(nb[..., :1]) & consecutive[:, None, None]
        acc[sl_to] += np.where(ok, nb, 0.0) * 0.25
        wsum[sl_to] += np.where(ok, 0.25, 0.0)
    smoothed = np.divide(acc, wsum, out=np.full_like(acc, np.nan), where=wsum > 0)
    return np.where(np.isfinite(X), smoothed, np.nan)


def _fill_frames(frames: np.ndarray, raw: np.ndarray, filtered: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Insert the frames a link skipped, interpolated between the raw skeletons at its ends.

    Returns the full frame range, the points, and a (T,) bool mask of measured frames.
    """
    if len(frames) < 2 or np.all(np.diff(frames) == 1):
        return frames, filtered, np.ones(len(frames), dtype=bool)
    full = np.arange(frames[0], frames[-1] + 1)
    pos = frames - frames[0]
    X = np.full((len(full),) + filtered.shape[1:], np.nan)
    X[pos] = filtered
    measured = np.zeros(len(full), dtype=bool)
    measured[pos] = True
    for i in np.flatnonzero(np.diff(frames) > 1):
        a, b = frames[i], frames[i + 1]
        w = ((np.arange(a + 1, b) - a) / (b - a))[:, None, None]
        X[a + 1 - frames[0]:b - frames[0]] = raw[i] + w * (raw[i + 1] - raw[i])
    return full, X, measured


def postprocess_track(frames: np.ndarray, raw: np.ndarray, params: TrackingParams = TrackingParams(),
                      fps: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Jump removal, joint interpolation, triangle smoothing and gap filling of one track.

    Parameters
    ----------
    frames : (T,) int, ascending (the measured frames)
    raw : (T, J, 3) float64, metres, NaN where missing

    Returns
    -------
    frames : (T',) int, with the frames links skipped filled in when ``fill_gaps``
    points : (T', J, 3) float64, metres
    measured : (T',) bool, frames that had a skeleton
    """
    frames = np.asarray(frames, dtype=np.int64)
    X = raw
    if params.drop_jumps:
        X = _drop_jumps(frames, X, params, fps)
    X = _interpolate_joints(frames, X, params, fps)
    if params.smooth and 1.0 / (fps or params.fps) <= params.smooth_max_interval_s:
        X = _smooth(frames, X)
    if params.fill_gaps:
        return _fill_frames(frames, raw, X)
    return frames, X, np.ones(len(frames), dtype=bool)


def _cull_ok(count: int, joint_sum: int, params: TrackingParams, num_frames: int | None = None) -> bool:
    """The paper's cull on a track of ``count`` skeletons holding ``joint_sum`` joints: long enough
    and with enough joints on average. ``num_frames`` (frames in the sequence) caps the length
    asked for."""
    need = params.min_length_frames if num_frames is None else min(params.min_length_frames, num_frames)
    return count >= need and count > 0 and joint_sum / count >= params.min_mean_joints


def _keep(points: np.ndarray, params: TrackingParams, num_frames: int | None = None) -> bool:
    """:func:`_cull_ok` of a track's stacked (T, J, 3) skeletons."""
    return _cull_ok(len(points), int(np.isfinite(points[..., 0]).sum()), params, num_frames)


def _final_track(tid: int, frames, raw: np.ndarray, params: TrackingParams, fps: float | None,
                 num_frames: int) -> Track | None:
    """A linked chain's final track (culled: None): post-processed as both trackers finish."""
    if not _keep(raw, params, num_frames):
        return None
    full, X, _ = postprocess_track(np.asarray(frames, dtype=np.int64), raw, params, fps)
    return Track(tid, full, X)
