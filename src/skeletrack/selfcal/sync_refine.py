"""Time offsets refined on the reprojection error, once the cameras and the association are good.

The tracklet scores of :mod:`.sync` compare rays of two cameras: a calibration error of a degree
or two biases them by as much as a few frames of walking, and their dips are a frame wide. Once
the rig is refined and the people associated, a camera's offset can be read from its pixels
instead: the other cameras triangulate each associated person frame by frame (their poses
interpolated linearly to the first camera's integer frames, so their own offsets may be
fractional), the 3D joints are interpolated linearly in time to the instant each of the camera's
own frames shows under a candidate offset, projected, and compared with the camera's 2D joints.
People walk 4-5 cm per frame at 30 fps, a few pixels; the detector's noise averages out over
thousands of joints. The cost of a candidate offset is a Cauchy mean of the per-pose median
reprojection errors (relative to the pose's size), so wrong matches and standing people do not
steer it. Each camera's offset is searched over every whole frame in range, camera by camera with
the others held (leave one out), until no camera moves; then to a fraction of a frame (Brent's
method within half a frame of the whole one) the same way.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.optimize import minimize_scalar

from ..camera import Camera, Rig
from .bundle import triangulate_problem
from .matching import TrackletIndex
from .params import SelfCalParams
from .tracklets import _sizes, nanmedian

__all__ = ["resample_groups", "LeaveOneOut", "leave_one_out", "refine_offsets"]

log = logging.getLogger(__name__)


def resample_groups(index: TrackletIndex, groups: list[list[int]], offsets: np.ndarray,
                    num_cameras: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The poses of the tracklet groups at the integer frames of the first camera's timeline.

    Camera c's pose at frame F is its own pose at time ``F - offsets[c]``, linearly interpolated
    between the two frames around it of the same tracklet (both needed; NaN otherwise). With whole
    offsets this is the poses themselves, as :func:`.matching.person_frames` lays them out.

    Parameters
    ----------
    index : TrackletIndex
    groups : list of lists of tracklet ids (people)
    offsets : (C,) float, frames
    num_cameras : int

    Returns
    -------
    group : (n,) int64, the group of each row
    frame : (n,) int64, its frame in the first camera's timeline
    obs_px : (n, J, C, 2) float64, undistorted px; NaN where unseen
    obs_conf : (n, J, C) float64, the lower confidence of the two poses interpolated (0: unseen)
    """
    d = np.asarray(offsets, dtype=float)
    J = index.poses[0].uv.shape[1] if index.poses else 0
    parts = []  # (group, frame, camera, uv (m, J, 2), conf (m, J))
    for g, members in enumerate(groups):
        for k in members:
            tr = index.tracklets[k]
            c, fr = tr.camera, tr.frames
            F = np.arange(int(np.ceil(fr[0] + d[c] - 1e-9)), int(np.floor(fr[-1] + d[c] + 1e-9)) + 1)
            u = F - d[c]
            f0 = np.floor(u + 1e-9).astype(np.int64)
            a = np.clip(u - f0, 0.0, 1.0)
            a[a < 1e-9] = 0.0
            dense = np.full(int(fr[-1] - fr[0]) + 2, -1, dtype=np.int64)
            dense[fr - fr[0]] = tr.poses
            r0 = dense[np.clip(f0 - fr[0], 0, dense.size - 1)]
            r1 = dense[np.clip(f0 + 1 - fr[0], 0, dense.size - 1)]
            ok = (r0 >= 0) & ((a == 0.0) | (r1 >= 0))
            if not ok.any():
                continue
            r0, r1, a = r0[ok], np.where(r1[ok] >= 0, r1[ok], r0[ok]), a[ok]
            p = index.poses[c]
            uv = (1.0 - a)[:, None, None] * p.uv[r0] + a[:, None, None] * p.uv[r1]
            conf = np.where(a[:, None] > 0, np.minimum(p.conf[r0], p.conf[r1]), p.conf[r0])
            parts.append((g, F[ok], c, uv, np.where(np.isfinite(uv[..., 0]), conf, 0.0)))
    if not parts:
        return (np.zeros(0, np.int64), np.zeros(0, np.int64), np.full((0, J, num_cameras, 2), np.nan),
                np.zeros((0, J, num_cameras)))
    gs = np.concatenate([np.full(len(f), g, dtype=np.int64) for g, f, *_ in parts])
    fs = np.concatenate([f for _, f, *_ in parts]).astype(np.int64)
    cs = np.concatenate([np.full(len(f), c, dtype=np.int64) for _, f, c, *_ in parts])
    uv = np.concatenate([x for *_, x, _ in parts])
    conf = np.concatenate([x for *_, x in parts])
    f_lo = int(fs.min())
    key = gs * (int(fs.max()) - f_lo + 1) + (fs - f_lo)
    uniq, row = np.unique(key, return_inverse=True)
    n = len(uniq)
    obs = np.full((n, J, num_cameras, 2), np.nan)
    w = np.zeros((n, J, num_cameras))
    # Two tracklets of one camera in one group never overlap (the clustering forbids it); should
    # they, the first one written wins, as in person_frames.
    order = np.arange(len(row))[::-1]
    obs[row[order], :, cs[order]] = uv[order]
    w[row[order], :, cs[order]] = conf[order]
    first = np.zeros(n, dtype=np.int64)
    first[row[order]] = order
    return gs[first], fs[first], obs, w


def _camera_group_poses(index: TrackletIndex, groups: list[list[int]], c: int):
    """(group (m,), own frame (m,), pose row (m,)) of camera c's tracklets in the groups."""
    g, f, r = [], [], []
    for n, members in enumerate(groups):
        for k in members:
            tr = index.tracklets[k]
            if tr.camera == c:
                g.append(np.full(len(tr.frames), n, dtype=np.int64))
                f.append(tr.frames)
                r.append(tr.poses)
    if not g:
        return None
    return np.concatenate(g), np.concatenate(f), np.concatenate(r)


@dataclass(frozen=True)
class LeaveOneOut:
    """Camera c against the people the other cameras triangulate: its reprojection cost as a function
    of its time offset (build with :func:`leave_one_out`).

    Attributes
    ----------
    camera : Camera, c under the rig
    points : (n, J, 3) float64, metres: the joints the other cameras triangulate, per row
    keys : (n,) int64, ascending: ``group * width + (frame - f_lo)`` of each row of ``points``, a
        frame of the first camera's timeline (looked up by bisection: a dense (groups, frames)
        table would hold every frame between two joined recordings)
    rows : (n,) int64, the row of ``points`` of each key
    f_lo, width : int
    group, frame : (m,) int64, camera c's associated poses: their group and own frame
    uv : (m, J, 2) float64, their undistorted pixels; size : (m,) their bounding-box diagonals, px
    scale : float, the Cauchy scale, share of the size; min_poses : int
    """

    camera: Camera
    points: np.ndarray
    keys: np.ndarray
    rows: np.ndarray
    f_lo: int
    width: int
    group: np.ndarray
    frame: np.ndarray
    uv: np.ndarray
    size: np.ndarray
    scale: float
    min_poses: int

    def at(self, delta: float) -> tuple[np.ndarray, np.ndarray]:
        """(k,) indices of c's poses that the other cameras saw at time ``frame + delta`` of the first
        camera's timeline, and (k, J, 3) the joints there (linear in time between the two frames
        around it, both needed)."""
        t = self.frame + float(delta)
        F0 = np.floor(t + 1e-9).astype(np.int64)
        a = np.clip(t - F0, 0.0, 1.0)
        i0 = F0 - self.f_lo
        inside = (i0 >= 0) & (i0 + 1 < self.width)
        r0 = np.where(inside, self._row(self.group * self.width + i0), -1)
        r1 = np.where(inside, self._row(self.group * self.width + i0 + 1), -1)
        ok = (r0 >= 0) & ((a < 1e-9) | (r1 >= 0))
        k = np.flatnonzero(ok)
        w = a[k, None, None]
        return k, (1.0 - w) * self.points[r0[k]] + w * self.points[np.where(r1[k] >= 0, r1[k], r0[k])]

    def _row(self, key: np.ndarray) -> np.ndarray:
        """The row of ``points`` of each key, -1 where there is none (``keys`` is never empty:
        :func:`leave_one_out` returns None instead)."""
        i = np.minimum(np.searchsorted(self.keys, key), len(self.keys) - 1)
        return np.where(self.keys[i] == key, self.rows[i], -1)

    def cost(self, delta: float, camera: Camera | None = None) -> tuple[float, int]:
        """``(value, poses)``: the mean over the poses compared of ``log(1 + (e / scale)^2)``, e the
        pose's median joint reprojection error over its size, under ``camera`` (default c's);
        ``inf`` with fewer than ``min_poses`` poses."""
        k, X = self.at(delta)
        cam = self.camera if camera is None else camera
        proj = cam.project(X, distort=False)  # the pixels are undistorted
        e = nanmedian(np.linalg.norm(proj - self.uv[k], axis=-1) / self.size[k, None])
        e = e[np.isfinite(e)]
        if e.size < self.min_poses:
            return np.inf, int(e.size)
        return float(np.mean(np.log1p((e / self.scale) ** 2))), int(e.size)

    def resect(self, delta: float, max_points: int = 3000, trim: float = 3.0, trim_min_px: float = 3.0) -> Camera:
        """Camera c's pose refitted to the joints at time ``frame + delta`` (OpenCV's iterative PnP from
        its current pose, twice without the points beyond ``trim`` times the median reprojection
        error and ``trim_min_px``): under a rig adjusted with a wrong offset, c's pose has absorbed
        part of the error, and comparing offsets each with its own best pose undoes that."""
        k, X = self.at(delta)
        uv = self.uv[k]
        ok = np.all(np.isfinite(X), axis=-1) & np.all(np.isfinite(uv), axis=-1)
        P3, P2 = X[ok], uv[ok]
        if len(P3) < 12:
            return self.camera
        step = max(1, len(P3) // max_points)
        P3, P2 = np.ascontiguousarray(P3[::step]), np.ascontiguousarray(P2[::step])
        cam = self.camera
        rvec, tvec = cv2.Rodrigues(cam.R)[0], cam.t.reshape(3, 1).astype(float)
        for _ in range(2):
            found, rvec, tvec = cv2.solvePnP(P3, P2, cam.K, None, rvec.copy(), tvec.copy(), useExtrinsicGuess=True,
                                             flags=cv2.SOLVEPNP_ITERATIVE)
            if not found:
                return self.camera
            moved = Camera(cam.name, cam.K, cv2.Rodrigues(rvec)[0], tvec.ravel(), cam.dist, cam.size, cam.fisheye,
                           cam.time_offset_frames)
            err = np.linalg.norm(moved.project(P3, distort=False) - P2, axis=-1)
            keep = err <= max(trim * float(np.nanmedian(err)), trim_min_px)
            if keep.sum() < 12:
                break
            P3, P2 = P3[keep], P2[keep]
        return moved


def leave_one_out(index: TrackletIndex, groups: list[list[int]], rig: Rig, offsets: np.ndarray, c: int,
                  params: SelfCalParams, frame_step: int = 1) -> LeaveOneOut | None:
    """Camera c's :class:`LeaveOneOut`: the other cameras' poses (at their ``offsets``,
    :func:`resample_groups`) triangulated with :func:`.bundle.triangulate_problem` under ``rig``,
    at every ``frame_step``-th frame of the first camera's timeline.

    None when camera c has no associated tracklet or no person is seen by two other cameras.
    """
    mine = _camera_group_poses(index, groups, c)
    if mine is None:
        return None
    G, f, rows = mine
    C = len(rig)
    others = [o for o in range(C) if o != c]
    group, frame, obs, conf = resample_groups(index, groups, offsets, C)
    keep = ((conf[:, :, others] > 0).sum(axis=-1) >= 2).any(axis=1) & (frame % frame_step == 0)
    if not keep.any():
        return None
    group, frame = group[keep], frame[keep]
    X, _ = triangulate_problem(rig.subset([rig.names[o] for o in others]), obs[keep][:, :, others],
                               conf[keep][:, :, others])  # NaN where under two views agree
    f_lo = int(frame.min())
    width = int(frame.max()) - f_lo + 2
    key = group * width + (frame - f_lo)
    order = np.argsort(key, kind="stable")
    uv = index.poses[c].uv[rows]
    return LeaveOneOut(rig[c], X, key[order], order, f_lo, width, G, f, uv, _sizes(uv),
                       params.sync_cost_scale, params.min_overlap_samples)


def refine_offsets(index: TrackletIndex, groups: list[list[int]], rig: Rig, offsets: np.ndarray,
                   params: SelfCalParams, *, subframe: bool = True, max_sweeps: int = 4,
                   resect_radius: int = 2, frame_step: int = 1) -> tuple[np.ndarray, dict]:
    """Each camera's time offset that minimises its reprojection error against the other cameras.

    Whole frames first, camera by camera with the others held at their whole offsets: every offset
    in ``[-max_offset_frames, max_offset_frames]`` is scored under the rig, and the ones within
    ``resect_radius`` of the best and of the current one again, each with the camera's pose
    refitted to it (:meth:`LeaveOneOut.resect`: the rig was adjusted with the current offsets, and
    a camera's pose absorbs part of a wrong one). The best of those is kept; sweeps until none
    moves. The first camera is searched like the others and the result carried back to its
    timeline (offset 0). Then, with ``subframe``, the same camera by camera within half a frame of
    its whole offset (Brent's method, the pose refitted at the whole offset, the others at their
    fractional offsets) until none moves by 0.01 frame. The whole offsets stand (the fractions are
    kept within half a frame of them): the fractions are an estimate, whose error is measured in
    BENCHMARKS.md ("Self-calibration and synchronisation").

    Parameters
    ----------
    index : TrackletIndex
    groups : list of lists of tracklet ids, the association (made with ``np.rint(offsets)``)
    rig : Rig, the refined cameras
    offsets : (C,) float, frames: the starting estimate
    params : SelfCalParams (``max_offset_frames``, ``sync_cost_scale``, ``min_overlap_samples``)
    subframe : bool
        Refine to a fraction of a frame (else whole frames).
    max_sweeps : int
        Sweeps over the cameras in each phase, at most.
    resect_radius : int
    frame_step : int
        Compare at every ``frame_step``-th frame only (:func:`leave_one_out`): a cheaper estimate.

    Returns
    -------
    offsets : (C,) float64, offsets[0] = 0; a camera without an associated person keeps its start
    info : dict with ``cost`` (C,) at the result (NaN: not searched), ``poses`` (C,) compared,
        ``sweeps`` (whole-frame, sub-frame)
    """
    C = len(rig)
    S = int(params.max_offset_frames)
    d = np.rint(np.asarray(offsets, dtype=float))
    cost_at = np.full(C, np.nan)
    used = np.zeros(C, dtype=np.int64)
    cache: dict = {}

    def loo(c: int) -> LeaveOneOut | None:
        key = (c, tuple(np.delete(d, c).tolist()))  # what camera c's cost depends on
        if key not in cache:
            cache[key] = leave_one_out(index, groups, rig, d, c, params, frame_step)
        return cache[key]

    whole_sweeps = 0
    for whole_sweeps in range(1, max_sweeps + 1):
        moved = False
        for c in range(C):
            fit = loo(c)
            if fit is None:
                continue
            rest = np.delete(d, c)
            # Every offset stays within max_offset_frames once carried into the first camera's timeline.
            lo, hi = (-S, S) if c else (int(rest.max()) - S, int(rest.min()) + S)
            grid = np.arange(min(lo, d[c]), max(hi, d[c]) + 1, dtype=float)
            plain = np.array([fit.cost(x)[0] for x in grid])
            if not np.isfinite(plain).any():
                continue
            near = np.abs(grid - grid[int(np.argmin(plain))]) <= resect_radius
            near |= np.abs(grid - d[c]) <= resect_radius
            cands = grid[near & np.isfinite(plain)]
            scored = [fit.cost(x, fit.resect(x)) for x in cands]
            values = np.array([v for v, _ in scored])
            i = int(np.argmin(values))
            here = int(np.flatnonzero(cands == d[c])[0]) if np.any(cands == d[c]) else None
            if cands[i] != d[c] and (here is None or values[i] < values[here]):
                d[c] = cands[i]
                moved = True
            cost_at[c], used[c] = scored[i] if cands[i] == d[c] else scored[here]
            if c == 0 and d[0] != 0.0:  # the others carried into the first camera's timeline
                d -= d[0]
        if not moved:
            break
    sub_sweeps = 0
    if subframe:
        whole = d.copy()
        for sub_sweeps in range(1, max_sweeps + 1):
            before = d.copy()
            for c in range(C):
                fit = loo(c)
                if fit is None:
                    continue
                mid = float(np.rint(d[c]))
                cam = fit.resect(mid)
                res = minimize_scalar(lambda x: fit.cost(x, cam)[0], bounds=(mid - 0.5, mid + 0.5), method="bounded",
                                      options={"xatol": 1e-3})
                here = fit.cost(d[c], cam)
                if np.isfinite(res.fun) and res.fun < here[0]:
                    d[c] = float(res.x)
                    cost_at[c], used[c] = fit.cost(d[c], cam)
                else:
                    cost_at[c], used[c] = here
            d -= d[0]
            if np.max(np.abs(d - before)) < 0.01:
                break
        # The whole offsets stand: the fractions are an estimate, and on short scenes the sweeps can
        # drift together by half a frame (measured: 0.5 frame in four sweeps on a 120-frame lab scene;
        # one pass against the others' whole offsets instead was off by 0.3-0.4 frame on 300 frames,
        # the linear interpolation of the joints smoothing their noise between frames).
        d = whole + np.clip(d - whole, -0.499, 0.499)
    log.debug("time offsets refined on the reprojection error: %s (%d + %d sweeps)", np.round(d, 3).tolist(),
              whole_sweeps, sub_sweeps)
    return d, {"cost": cost_at, "poses": used, "sweeps": (whole_sweeps, sub_sweeps)}
