"""The 2D poses of each camera, undistorted, and linked over time into tracklets (no calibration needed).

A tracklet is one person followed in one camera: consecutive poses whose joints barely move
relative to the pose's size, linked frame to frame by a Hungarian assignment and cut wherever
the link is ambiguous (people crossing in the image). Nothing here uses the extrinsics, so the
tracklets survive any calibration error; only the starting intrinsics and distortion are used,
to undistort the points once.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from ..structures import DetectionSequence
from .params import SelfCalParams

__all__ = ["CameraPoses", "Tracklet", "camera_poses", "link_tracklets", "pixels_to_normalised"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CameraPoses:
    """All usable poses of one camera, flat.

    Attributes
    ----------
    uv : (N, J, 2) float64, px
        Undistorted pixels (the starting camera's K and distortion); NaN where the joint is unused.
    conf : (N, J) float64, detector confidence, 0 where unused.
    frame : (N,) int64, the camera's own frame number of each pose.
    det : (N,) int64, the pose's index in its frame's detections.
    """

    uv: np.ndarray
    conf: np.ndarray
    frame: np.ndarray
    det: np.ndarray

    def __len__(self) -> int:
        return int(len(self.frame))


@dataclass(frozen=True)
class Tracklet:
    """One person followed in one camera.

    Attributes
    ----------
    camera : int, index in the rig.
    poses : (n,) int64, rows of the camera's :class:`CameraPoses`, in frame order.
    frames : (n,) int64, the camera's frame numbers of those poses (ascending).
    """

    camera: int
    poses: np.ndarray
    frames: np.ndarray

    @property
    def first(self) -> int:
        return int(self.frames[0])

    @property
    def last(self) -> int:
        return int(self.frames[-1])


def camera_poses(detections: DetectionSequence, params: SelfCalParams) -> list[CameraPoses]:
    """Read every frame once and keep, per camera, the poses with enough confident joints.

    Parameters
    ----------
    detections : DetectionSequence
    params : SelfCalParams

    Returns
    -------
    list of C :class:`CameraPoses`, rig order.
    """
    rig, J = detections.rig, detections.skeleton.num_joints
    acc: list[dict[str, list]] = [{"uv": [], "conf": [], "frame": [], "det": []} for _ in rig]
    for fd in detections:
        for c, kp in enumerate(fd.poses):
            if len(kp) == 0:
                continue
            kp = np.asarray(kp, dtype=float)
            conf = np.where((kp[..., 2] > params.min_confidence) & np.all(np.isfinite(kp[..., :2]), axis=-1),
                            kp[..., 2], 0.0)
            keep = np.flatnonzero((conf > 0).sum(axis=1) >= params.min_joints)
            if keep.size == 0:
                continue
            a = acc[c]
            a["uv"].append(np.where((conf[keep] > 0)[..., None], kp[keep, :, :2], np.nan))
            a["conf"].append(conf[keep])
            a["frame"].append(np.full(keep.size, fd.frame, dtype=np.int64))
            a["det"].append(keep.astype(np.int64))
    out = []
    for c, cam in enumerate(rig):
        a = acc[c]
        if not a["frame"]:
            out.append(CameraPoses(np.zeros((0, J, 2)), np.zeros((0, J)), np.zeros(0, np.int64), np.zeros(0, np.int64)))
            continue
        uv = np.concatenate(a["uv"])
        # Undistorted once with the starting calibration; distortion stays as given.
        uv = cam.undistort(uv) if cam.has_distortion else uv
        out.append(CameraPoses(uv, np.concatenate(a["conf"]), np.concatenate(a["frame"]), np.concatenate(a["det"])))
    return out


def pixels_to_normalised(K: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """(..., 2) undistorted pixels to normalised coordinates ``K^-1 [u v 1]`` (skew included)."""
    y = (uv[..., 1] - K[1, 2]) / K[1, 1]
    x = (uv[..., 0] - K[0, 2] - K[0, 1] * y) / K[0, 0]
    return np.stack([x, y], axis=-1)


def _sizes(uv: np.ndarray) -> np.ndarray:
    """(N,) diagonal of each pose's bounding box, px."""
    with np.errstate(invalid="ignore"):
        lo, hi = np.nanmin(uv, axis=1), np.nanmax(uv, axis=1)
    return np.maximum(np.linalg.norm(hi - lo, axis=-1), 1.0)


def nanmedian(a: np.ndarray) -> np.ndarray:
    """Median over the last axis of the finite entries (NaN where there are none): for NaN-marked
    gaps, ``np.nanmedian(a, axis=-1)`` without its masked-array path for short axes (80 us a call;
    tracklet linking calls it per frame); infinities are ignored like NaN."""
    if a.shape[-1] == 0:
        return np.full(a.shape[:-1], np.nan)
    finite = np.isfinite(a)
    a = np.sort(np.where(finite, a, np.inf), axis=-1)  # the gaps last
    n = finite.sum(axis=-1, keepdims=True)
    lo = np.take_along_axis(a, np.maximum(n - 1, 0) // 2, axis=-1)[..., 0]
    hi = np.take_along_axis(a, np.minimum(n // 2, a.shape[-1] - 1), axis=-1)[..., 0]
    with np.errstate(invalid="ignore"):  # inf + inf - where there are no finite entries
        return np.where(n[..., 0] > 0, (lo + hi) / 2, np.nan)


def _link_costs(uv_a: np.ndarray, uv_b: np.ndarray, size_a: np.ndarray, size_b: np.ndarray,
                min_shared: int) -> np.ndarray:
    """(A, B) median joint displacement over shared joints, as a share of the mean pose size."""
    d = np.linalg.norm(uv_a[:, None] - uv_b[None], axis=-1)  # (A, B, J), NaN where unshared
    shared = np.isfinite(d).sum(axis=-1)
    med = nanmedian(d)  # NaN where no joint is shared
    cost = med / (0.5 * (size_a[:, None] + size_b[None]))
    return np.where(shared >= min_shared, cost, np.inf)


def link_tracklets(poses: CameraPoses, camera: int, params: SelfCalParams) -> list[Tracklet]:
    """Link one camera's poses over time into tracklets.

    Frame by frame, the open tracklets (last seen at most ``max_gap_frames + 1`` frames ago) are
    assigned to the new poses by the Hungarian method on :func:`_link_costs`; a link is kept when
    its cost is below ``link_gate`` per frame of gap and below ``link_ambiguity`` times every
    other candidate of its row and column. An ambiguous tracklet is closed; a pose left over starts
    a new one.

    Returns
    -------
    list of Tracklet with at least ``min_tracklet_frames`` poses.
    """
    if len(poses) == 0:
        return []
    sizes = _sizes(poses.uv)
    order = np.argsort(poses.frame, kind="stable")
    frames, starts = np.unique(poses.frame[order], return_index=True)
    bounds = np.append(starts, len(order))
    open_: list[list[int]] = []  # rows of each open tracklet
    done: list[list[int]] = []
    for f, s, e in zip(frames.tolist(), bounds[:-1].tolist(), bounds[1:].tolist()):
        new = order[s:e]
        alive = [tr for tr in open_ if f - int(poses.frame[tr[-1]]) <= params.max_gap_frames + 1]
        done += [tr for tr in open_ if f - int(poses.frame[tr[-1]]) > params.max_gap_frames + 1]
        taken = np.zeros(len(new), dtype=bool)
        keep: list[list[int]] = []
        if alive:
            last = np.array([tr[-1] for tr in alive])
            gap = f - poses.frame[last]
            cost = _link_costs(poses.uv[last], poses.uv[new], sizes[last], sizes[new], params.min_shared_joints)
            big = np.where(np.isfinite(cost), cost, 1e9)
            rows, cols = linear_sum_assignment(big)
            linked = set()
            for r, c in zip(rows.tolist(), cols.tolist()):
                cst = cost[r, c]
                if not cst < params.link_gate * gap[r]:
                    continue
                others = np.concatenate([np.delete(cost[r], c), np.delete(cost[:, c], r)])
                if others.size and cst > params.link_ambiguity * others.min():
                    continue  # crossing people: neither side is trusted further
                alive[r].append(int(new[c]))
                taken[c] = True
                linked.add(r)
            for r, tr in enumerate(alive):
                near = np.isfinite(cost[r]) & (cost[r] < params.link_gate * gap[r])
                if r in linked:
                    keep.append(tr)
                elif near.any():
                    done.append(tr)  # an ambiguous candidate was there: close
                else:
                    keep.append(tr)  # nobody near: the person may come back within the gap
        open_ = keep + [[int(n)] for n in new[~taken]]
    done += open_
    out = [Tracklet(camera, np.array(tr, dtype=np.int64), poses.frame[np.array(tr)])
           for tr in done if len(tr) >= params.min_tracklet_frames]
    out.sort(key=lambda t: (t.first, int(t.poses[0])))
    log.debug("camera %d: %d tracklets of >= %d frames from %d poses", camera, len(out),
              params.min_tracklet_frames, len(poses))
    return out
