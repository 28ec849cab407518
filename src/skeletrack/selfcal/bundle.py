"""Bundle adjustment of the cameras on the people: the factor graph of self-calibration.

Variables: one ``Pose3`` per camera (world from camera), one ``Cal3_S2`` per camera unless the
intrinsics are fixed, and one ``Point3`` per joint of every person-frame used. Factors, all
built-in C++ classes (``notes/gtsam.md``: a Python factor in a graph this size costs 100x):

- ``camera_reprojection``: a 2D joint seen by a camera variable, Huber kernel
  (``GenericProjectionFactorCal3_S2``, or ``GeneralSFMFactor2Cal3Bundler`` with the focal free);
- ``bone``: each bone of a person-track at its median length (``RangeFactor3``, the refinement's
  family, :func:`skeletrack.factors.add_bone_factors`);
- ``camera_prior``: the gauge, a weak prior holding each camera near its starting pose
  (``PriorFactorPose3``); a tight one holds a camera whose pose is unobservable;
- ``focal_prior``: each free focal length near its start (``PriorFactorCal3Bundler``).

Focal-only parametrisation: the undistorted pixels are first mapped to square pixels of the
starting camera (``u' = cx + fx x``, ``v' = cy + fx y`` for normalised ``(x, y)``), where the
camera is a ``Cal3Bundler`` (one focal length f, principal point held, its radial terms k1, k2
held at 0 by the prior). A refined f scales fx, fy and the skew alike: aspect ratio, skew and
principal point stay as given.

Catalogue pages: ``factors/camera_reprojection.md``, ``factors/camera_prior.md``,
``factors/focal_prior.md``.
"""

from __future__ import annotations

import ctypes
import logging
import math
import os
import sys
import tempfile
import time
import warnings
from contextlib import contextmanager
from dataclasses import dataclass, field

import gtsam
import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

from ..camera import Camera, Rig
from ..factors import FactorNoise, add_bone_factors, reprojection_sigmas, robust_model
from ..refinement import bone_lengths
from ..triangulation import triangulate_rays
from .params import SelfCalParams
from .tracklets import pixels_to_normalised

__all__ = ["SELFCAL_FAMILIES", "BundleProblem", "BundleResult", "limb_swaps", "pose_key", "calibration_key",
           "gtsam_pose", "camera_from_gtsam", "square_calibration", "focal_calibration", "square_pixels",
           "add_camera_reprojection_factors", "add_camera_prior_factors",
           "add_focal_prior_factors", "triangulate_problem", "bundle_adjust", "camera_components", "shared_views",
           "gauge_free_std", "cheirality_to_log", "joint_noise_scale"]

log = logging.getLogger(__name__)

#: Factor families of the self-calibration graph, each documented in ``factors/<name>.md``
#: (``bone`` is the refinement's family, reused).
SELFCAL_FAMILIES = ("camera_reprojection", "camera_prior", "focal_prior")


@contextmanager
def cheirality_to_log():
    """Keep GTSAM's cheirality messages off the process's standard output, as one DEBUG record.

    ``GeneralSFMFactor2Cal3Bundler`` (the focal free) prints ``CheiralityException: Landmark ...
    behind Camera ...`` to C++'s ``std::cout`` whenever it is evaluated at a joint behind its
    camera (an iterate of a run far off: dozens of lines per adjustment on the lab from 2 m off),
    and gives that view a zero residual. For the duration, file descriptor 1 goes to a temporary
    file; those lines are counted and logged, anything else written meanwhile (by another thread)
    is passed on to ``sys.stdout`` afterwards. Without a file descriptor 1 nothing is redirected.
    """
    try:
        sys.stdout.flush()
        saved = os.dup(1)
    except (OSError, ValueError, AttributeError):
        yield
        return
    try:
        fflush = ctypes.CDLL(None).fflush  # C++'s stdout goes through C's buffer when it is a file
    except (OSError, TypeError, AttributeError):  # no C library to open by None (Windows)
        fflush = None
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 1)
        try:
            yield
        finally:  # also when GTSAM raises: stdout back, and what else was written passed on
            if fflush is not None:
                fflush(None)
            os.dup2(saved, 1)
            os.close(saved)
            tmp.seek(0)
            lines = tmp.read().decode(errors="replace").splitlines(keepends=True)
            other = [line for line in lines if not line.startswith("CheiralityException")]
            if len(other) < len(lines):
                log.debug("GTSAM: %d views evaluated at a joint behind their camera (CheiralityException)",
                          len(lines) - len(other))
            if other:
                sys.stdout.write("".join(other))
                sys.stdout.flush()


#: Sigma of a prior that holds a parameter at its start (rad, m, px).
HOLD_SIGMA = 1e-6
#: Sigma of the prior holding Cal3Bundler's radial terms k1, k2 at 0.
ZERO_RADIAL_SIGMA = 1e-8


def pose_key(c: int) -> int:
    """Key of camera c's ``Pose3`` (symbol ``x``); joints use plain small ints."""
    return gtsam.symbol("x", c)


def calibration_key(c: int) -> int:
    """Key of camera c's ``Cal3_S2`` (symbol ``k``)."""
    return gtsam.symbol("k", c)


def gtsam_pose(cam: Camera) -> gtsam.Pose3:
    """World-from-camera ``Pose3`` of OpenCV's ``x_cam = R x + t``."""
    return gtsam.Pose3(gtsam.Rot3(cam.R.T), cam.center)


def square_calibration(K: np.ndarray) -> gtsam.Cal3_S2:
    """The ``Cal3_S2`` of the square pixels of K: fx on both axes, no skew, K's principal point."""
    return gtsam.Cal3_S2(K[0, 0], K[0, 0], 0.0, K[0, 2], K[1, 2])


def focal_calibration(K: np.ndarray, f: float | None = None) -> gtsam.Cal3Bundler:
    """The focal-only ``Cal3Bundler`` (f, k1 = k2 = 0, K's principal point) of K's square pixels."""
    return gtsam.Cal3Bundler(float(K[0, 0] if f is None else f), 0.0, 0.0, float(K[0, 2]), float(K[1, 2]))


def square_pixels(rig: Rig, obs_px: np.ndarray) -> np.ndarray:
    """(..., C, 2) undistorted pixels of each camera to its square pixels (see the module docstring)."""
    out = np.empty_like(obs_px)
    for c, cam in enumerate(rig):
        K = cam.K
        out[..., c, :] = pixels_to_normalised(K, obs_px[..., c, :]) * K[0, 0] + K[:2, 2]
    return out


def camera_from_gtsam(cam: Camera, pose: gtsam.Pose3, focal_px: float | None = None) -> Camera:
    """``cam`` with the pose of GTSAM values and, given, the focal length f of its square pixels
    (fx, fy and skew scaled by ``f / fx``); distortion, size and time offset kept."""
    R = np.asarray(pose.rotation().matrix()).T
    t = -R @ np.asarray(pose.translation())
    K = cam.K.copy()
    if focal_px is not None:
        K[:2, :2] *= focal_px / cam.K[0, 0]
    return Camera(cam.name, K, R, t, cam.dist, cam.size, cam.fisheye, cam.time_offset_frames)


@dataclass(frozen=True)
class BundleProblem:
    """The person-frames of the association, as the bundle adjustment sees them.

    Attributes
    ----------
    obs_px : (n, J, C, 2) float64, undistorted pixels (starting K); NaN where unseen.
    obs_conf : (n, J, C) float64, confidences (0 where unseen).
    group : (n,) int64, the person-track (tracklet group) of each row.
    frame : (n,) int64, its frame in the first camera's timeline.
    use : (n,) bool, rows in the bundle adjustment; the others are held out.
    """

    obs_px: np.ndarray
    obs_conf: np.ndarray
    group: np.ndarray
    frame: np.ndarray
    use: np.ndarray

    def __len__(self) -> int:
        return int(len(self.group))


@dataclass
class BundleResult:
    """What one bundle adjustment did.

    Attributes
    ----------
    rig : Rig, the refined cameras.
    initial_error, final_error : float, GTSAM's graph error before and after.
    iterations : int
    factors : int, reprojection factors.
    points : int, Point3 variables.
    seconds : float
    points_m : (n_used, J, 3) float64, the refined joints of the used rows, metres (NaN: not a
        variable).
    focal_held : (C,) bool, cameras whose free focal length LM drove to zero or below: held at
        their start in this adjustment, which was run again.
    components : (C,) int, :func:`camera_components` of the cameras that share a person-frame of
        the adjustment (0: the rig, the most cameras; 1, 2, ...: parts the association split off,
        whose pose relative to the rig nothing in the adjustment fixes; -1: no view).
    """

    rig: Rig
    initial_error: float
    final_error: float
    iterations: int
    factors: int
    points: int
    seconds: float = 0.0
    points_m: np.ndarray | None = None
    focal_held: np.ndarray | None = None
    components: np.ndarray | None = None
    # What gauge_free_std needs, kept for a call after the last round.
    _data: object = field(default=None, repr=False)
    _values: object = field(default=None, repr=False)
    _free: np.ndarray | None = field(default=None, repr=False)
    _point_keys: np.ndarray | None = field(default=None, repr=False)

    def gauge_free_std(self) -> dict[str, np.ndarray]:
        """:func:`gauge_free_std` of this adjustment's data factors at its solution."""
        return gauge_free_std(self._data, self._values, self.rig, self._free, self._point_keys)


def _normalised(rig: Rig, obs_px: np.ndarray) -> np.ndarray:
    """(n, J, C, 2) normalised coordinates ``K_c^-1 [u v 1]`` of undistorted pixels."""
    return np.stack([pixels_to_normalised(cam.K, obs_px[:, :, c]) for c, cam in enumerate(rig)], axis=2)


def project(rig: Rig, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Undistorted projections (n, J, C, 2) px and depths (n, J, C) of points (n, J, 3)."""
    Xc = np.einsum("cab,njb->njca", rig.rotations, points) + rig.translations
    depth = Xc[..., 2]
    with np.errstate(invalid="ignore", divide="ignore"):
        xy = Xc[..., :2] / np.where(depth > 1e-9, depth, np.nan)[..., None]
    K = np.stack([c.K for c in rig])
    uv = np.einsum("cab,njcb->njca", K[:, :2, :2], xy) + K[:, :2, 2]
    return uv, depth


def triangulate_problem(rig: Rig, obs_px: np.ndarray, obs_conf: np.ndarray,
                        reject_factor: float = 3.0, reject_min_px: float = 8.0) -> tuple[np.ndarray, np.ndarray]:
    """Triangulate every joint of every row under ``rig``, dropping views that disagree.

    Confidence-weighted ray intersection (:func:`skeletrack.triangulation.triangulate_rays`), then
    the views whose reprojection error exceeds ``reject_factor`` times the joint's median and
    ``reject_min_px`` are dropped and the joint triangulated again.

    Returns
    -------
    points : (n, J, 3) float64, metres (NaN: fewer than two agreeing views or behind a camera)
    weight : (n, J, C) float64, the confidences of the views kept
    """
    xy = _normalised(rig, obs_px)
    xy1 = np.concatenate([xy, np.ones(xy.shape[:-1] + (1,))], axis=-1)
    dirs = np.einsum("njca,cab->njcb", xy1, rig.rotations)  # R^T x, row form
    dirs /= np.linalg.norm(dirs, axis=-1, keepdims=True)
    w = np.where(np.isfinite(obs_px[..., 0]), obs_conf, 0.0)
    X = triangulate_rays(rig.centers, dirs, w, rig.focal_px)
    uv, depth = project(rig, X)
    err = np.linalg.norm(uv - obs_px, axis=-1)
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # joints nobody saw
        med = np.nanmedian(np.where(w > 0, err, np.nan), axis=-1, keepdims=True) if err.size else err
        bad = (w > 0) & ((err > np.maximum(reject_factor * med, reject_min_px)) | ~(depth > 0))
    w = np.where(bad, 0.0, w)
    X = triangulate_rays(rig.centers, dirs, w, rig.focal_px)
    _, depth = project(rig, X)
    front = np.all((depth > 0) | (w == 0), axis=-1) & np.all(np.isfinite(X), axis=-1)
    X[~front] = np.nan
    return X, np.where(front[..., None], w, 0.0)


def limb_swaps(obs_px: np.ndarray, obs_conf: np.ndarray, points: np.ndarray, rig: Rig,
               limb_pairs: dict[str, np.ndarray], ratio: float, min_px: float) -> np.ndarray:
    """The views whose left/right limb groups fit the adjusted joints better exchanged.

    The paper's swap test (Eq. 7) with reprojection errors: for each view and limb group (arms,
    legs), the summed pixel distance of the group's joints to the projections of their own 3D
    joints (``d``) and of the opposite side's (``d_swapped``). The group is exchanged where
    ``d_swapped < ratio * d`` and ``d`` exceeds ``min_px`` per joint pair (beyond the noise).

    Parameters
    ----------
    obs_px : (n, J, C, 2) undistorted pixels (NaN where unseen)
    obs_conf : (n, J, C) confidences (0 where unseen)
    points : (n, J, 3) adjusted joints, metres (NaN where none)
    rig : Rig, the adjusted cameras
    limb_pairs : group name -> (P, 2) (left, right) joint indices, :attr:`Skeleton.limb_pairs`
    ratio : float, in (0, 1]
    min_px : float, px

    Returns
    -------
    (n, C, G) bool, G = len(limb_pairs), in its order
    """
    uv, _ = project(rig, points)
    seen = (obs_conf > 0) & np.all(np.isfinite(obs_px), axis=-1) & np.all(np.isfinite(uv), axis=-1)
    n, _, C = seen.shape
    out = np.zeros((n, C, len(limb_pairs)), dtype=bool)
    for g, pairs in enumerate(limb_pairs.values()):
        L, R = pairs[:, 0], pairs[:, 1]
        ok = seen[:, L] & seen[:, R]  # (n, P, C)
        with np.errstate(invalid="ignore"):
            own = np.linalg.norm(obs_px[:, L] - uv[:, L], axis=-1) + np.linalg.norm(obs_px[:, R] - uv[:, R], axis=-1)
            other = np.linalg.norm(obs_px[:, L] - uv[:, R], axis=-1) + np.linalg.norm(obs_px[:, R] - uv[:, L], axis=-1)
        d = np.where(ok, own, 0.0).sum(axis=1)  # (n, C)
        d_swapped = np.where(ok, other, 0.0).sum(axis=1)
        out[..., g] = (d_swapped < ratio * d) & (d > min_px * ok.sum(axis=1))
    return out


#: A joint type with fewer reprojection residuals than this keeps the scale 1 (:func:`joint_noise_scale`).
MIN_JOINT_RESIDUALS = 50


def _noise(params: SelfCalParams) -> FactorNoise:
    """The reprojection factors' noise model of ``params``."""
    return FactorNoise(reprojection_sigma_m=params.reprojection_sigma_m,
                       reprojection_min_px=params.reprojection_min_px,
                       min_confidence=max(params.min_confidence, 0.05))


def joint_noise_scale(obs_px: np.ndarray, obs_conf: np.ndarray, points: np.ndarray, rig: Rig,
                      params: SelfCalParams) -> np.ndarray:
    """Each joint type's image noise relative to the others', from an adjustment's residuals.

    A detector is not as precise on every joint: an eye is found to a fraction of a hip's error
    (COCO's per-keypoint OKS constants span a factor of four). The reprojection factors' sigma
    (:func:`skeletrack.factors.reprojection_sigmas`: the depth and the confidence) is the same for
    every joint type; this measures, per joint type, the median of the reprojection errors
    whitened by that sigma, relative to their geometric mean over the joint types. With
    ``joint_noise_range`` above 1, the adjustments after the association has nearly settled
    multiply each factor's sigma by its joint type's scale, so that a precise joint weighs more
    (a weighted least squares closer to the efficient one). The median leaves the gross errors
    (wrong matches, swaps) out of the estimate; the adjusted joints' own fit shrinks every joint
    type's residuals about alike.

    Parameters
    ----------
    obs_px : (n, J, C, 2) undistorted pixels (NaN where unseen)
    obs_conf : (n, J, C) confidences (0 where unseen)
    points : (n, J, 3) adjusted joints, metres (NaN where none)
    rig : Rig, the adjusted cameras
    params : SelfCalParams, the noise model and ``joint_noise_range``

    Returns
    -------
    (J,) float64, clipped to [1 / joint_noise_range, joint_noise_range] and rounded to 5 % steps;
    1 for a joint type with fewer than :data:`MIN_JOINT_RESIDUALS` residuals, and everywhere when
    the range is 1.
    """
    J = obs_px.shape[1]
    if params.joint_noise_range <= 1.0:
        return np.ones(J)
    uv, depth = project(rig, points)
    sigma = reprojection_sigmas(rig.focal_px, depth, obs_conf, _noise(params))
    with np.errstate(invalid="ignore"):
        e = np.linalg.norm(obs_px - uv, axis=-1) / sigma
    ok = (obs_conf > 0) & np.isfinite(e)
    med = np.full(J, np.nan)
    for j in range(J):
        if ok[:, j].sum() >= MIN_JOINT_RESIDUALS:
            med[j] = np.median(e[:, j][ok[:, j]])
    est = np.isfinite(med) & (med > 0)
    if not est.any():
        return np.ones(J)
    log_scale = np.zeros(J)
    log_scale[est] = np.log(med[est]) - np.mean(np.log(med[est]))
    step = math.log(1.05)  # the sigmas' 5 % steps (reprojection_sigmas): the products stay on them
    bound = math.floor(math.log(params.joint_noise_range) / step + 1e-9)
    return np.exp(np.clip(np.round(log_scale / step), -bound, bound) * step)


def add_camera_reprojection_factors(graph, obs_px: np.ndarray, sigma_px: np.ndarray, seen: np.ndarray,
                                    point_keys: np.ndarray, calibrations: list, free_focal: np.ndarray,
                                    huber_k: float, kernel: str = "huber") -> int:
    """One robust reprojection factor per seen observation, with the camera as a variable.

    Residual: projected - observed square pixel (px, 2D) of joint X by camera c with pose
    ``pose_key(c)`` and, when ``free_focal[c]``, the focal-only calibration ``calibration_key(c)``
    (``GeneralSFMFactor2Cal3Bundler``), else the fixed ``calibrations[c]``
    (``GenericProjectionFactorCal3_S2``). Whitened by ``sigma_px``, Huber at ``huber_k`` sigmas.

    Parameters
    ----------
    graph : gtsam.NonlinearFactorGraph
    obs_px : (n, J, C, 2) square pixels (:func:`square_pixels`); sigma_px : (n, J, C) px;
    seen : (n, J, C) bool
    point_keys : (n, J) int, keys of the Point3 variables
    calibrations : list of C gtsam.Cal3_S2 (:func:`square_calibration`, for the fixed cameras)
    free_focal : (C,) bool
    huber_k : float
    kernel : str, "huber" (default) or another kernel of :class:`skeletrack.factors.FactorNoise`,
        at its own 95 %-efficiency threshold

    Returns
    -------
    int, the number of factors added.
    """
    rr, jj, cc = np.nonzero(seen)
    sig = sigma_px[rr, jj, cc]
    levels, which = np.unique(sig, return_inverse=True)
    noise = FactorNoise(kernel=kernel, kernel_k=huber_k if kernel == "huber" else None)
    models = [robust_model(noise, float(s)) for s in levels]
    uv = obs_px[rr, jj, cc].astype(float)
    keys = point_keys[rr, jj].tolist()
    pkeys = [pose_key(c) for c in range(len(calibrations))]
    kkeys = [calibration_key(c) for c in range(len(calibrations))]
    free = [bool(f) for f in free_focal]
    add = graph.add
    for key, c, m, z in zip(keys, cc.tolist(), which.tolist(), uv):
        if free[c]:
            add(gtsam.GeneralSFMFactor2Cal3Bundler(z, models[m], pkeys[c], key, kkeys[c]))
        else:
            add(gtsam.GenericProjectionFactorCal3_S2(z, models[m], pkeys[c], key, calibrations[c]))
    return len(keys)


def add_camera_prior_factors(graph, rig: Rig, rotation_sigma_rad: np.ndarray, centre_sigma_m: np.ndarray) -> int:
    """A prior on every camera's pose at ``rig``'s (the gauge, or a hold).

    Residual: ``Logmap(prior^-1 X)`` (6D: rotation rad, then translation m in the camera frame),
    diagonal sigmas per camera.
    """
    for c, cam in enumerate(rig):
        model = gtsam.noiseModel.Diagonal.Sigmas(np.array([rotation_sigma_rad[c]] * 3 + [centre_sigma_m[c]] * 3))
        graph.add(gtsam.PriorFactorPose3(pose_key(c), gtsam_pose(cam), model))
    return len(rig)


def add_focal_prior_factors(graph, rig: Rig, focal_sigma: np.ndarray, free_focal: np.ndarray) -> int:
    """A prior on every free focal-only calibration at ``rig``'s: relative sigma ``focal_sigma`` on
    f, :data:`ZERO_RADIAL_SIGMA` on Cal3Bundler's k1 and k2 (held at 0: the points are undistorted).

    Residual: ``Cal3Bundler.localCoordinates`` of the prior and the variable: (f px, k1, k2).
    """
    n = 0
    for c, cam in enumerate(rig):
        if not free_focal[c]:
            continue
        s = np.array([focal_sigma[c] * cam.K[0, 0], ZERO_RADIAL_SIGMA, ZERO_RADIAL_SIGMA])
        graph.add(gtsam.PriorFactorCal3Bundler(calibration_key(c), focal_calibration(cam.K),
                                               gtsam.noiseModel.Diagonal.Sigmas(s)))
        n += 1
    return n


def _bone_factors(graph, problem: BundleProblem, rows: np.ndarray, points: np.ndarray, bones: np.ndarray,
                  sigma_m: float) -> int:
    """Each person-track's bones at their median lengths in every used row (keys ``row * J + j``)."""
    if sigma_m <= 0:
        return 0
    noise = FactorNoise(bone_sigma_m=sigma_m)
    present = np.all(np.isfinite(points), axis=-1)
    n = 0
    for g in np.unique(problem.group[rows]):
        mine = problem.group[rows] == g
        lengths = bone_lengths(points[mine], bones)
        n += add_bone_factors(graph, present & mine[:, None], bones, lengths, noise)
    return n


def bundle_adjust(problem: BundleProblem, rig: Rig, start: Rig, bones: np.ndarray, params: SelfCalParams, *,
                  free_focal: np.ndarray, hold_pose: np.ndarray, init_points: np.ndarray | None = None,
                  joint_scale: np.ndarray | None = None) -> BundleResult:
    """Refine the cameras on the used rows of ``problem``, starting from ``rig``.

    Parameters
    ----------
    problem : BundleProblem
    rig : Rig, the starting values
    start : Rig, the user's calibration: the priors (gauge and holds) are at its poses and focals
    bones : (B, 2) int, the skeleton's bones
    params : SelfCalParams
    free_focal : (C,) bool, cameras whose focal length is estimated
    hold_pose : (C,) bool, cameras held at their starting pose
    init_points : (n_used, J, 3) float64, metres, optional
        Starting joints of the used rows where finite (a previous adjustment's); the others are
        triangulated under ``rig``.
    joint_scale : (J,) float64, optional
        Multiplies the reprojection factors' sigma of each joint type (:func:`joint_noise_scale`);
        none: 1.

    Returns
    -------
    BundleResult
    """
    t0 = time.perf_counter()
    rows = np.flatnonzero(problem.use)
    obs, conf = problem.obs_px[rows], problem.obs_conf[rows]
    X, w = triangulate_problem(rig, obs, conf)
    if init_points is not None:
        warm = np.all(np.isfinite(init_points), axis=-1) & np.all(np.isfinite(X), axis=-1)
        X[warm] = init_points[warm]
    obs = square_pixels(start, obs)  # the pixels as the start's K saw them, square
    n, J, C = w.shape
    present = np.all(np.isfinite(X), axis=-1)
    seen = (w > 0) & present[..., None]
    seen &= seen.sum(axis=-1, keepdims=True) >= 2  # a joint seen once fixes nothing
    present &= seen.any(axis=-1)
    X[~present] = np.nan
    _, depth = project(rig, X)
    sigma = reprojection_sigmas(rig.focal_px, depth, np.where(seen, conf, 0.0), _noise(params))
    if joint_scale is not None:
        sigma = sigma * np.asarray(joint_scale, dtype=float)[None, :, None]
    seen &= np.isfinite(sigma)
    keys = (np.arange(n)[:, None] * J + np.arange(J)[None, :]).astype(np.int64)
    # Fixed cameras keep the start's K; a free one's f is relative to the start's square pixels.
    cals = [square_calibration(c.K) for c in start]
    data = gtsam.NonlinearFactorGraph()
    nf = add_camera_reprojection_factors(data, obs, sigma, seen, keys, cals, free_focal, params.huber_k, params.kernel)
    _bone_factors(data, problem, rows, X, bones, params.bone_sigma_m)
    graph = gtsam.NonlinearFactorGraph(data)
    rot = np.where(hold_pose, HOLD_SIGMA, math.radians(params.prior_rotation_deg))
    cen = np.where(hold_pose, HOLD_SIGMA, params.prior_centre_m)
    add_camera_prior_factors(graph, start, rot, cen)
    add_focal_prior_factors(graph, start, np.full(C, params.prior_focal), free_focal)
    values = gtsam.Values()
    for c, cam in enumerate(rig):
        values.insert(pose_key(c), gtsam_pose(cam))
        if free_focal[c]:
            # The current focal in the start's square pixels: f = fx_now (pixels did not change).
            values.insert(calibration_key(c), focal_calibration(start[c].K, cam.K[0, 0]))
    for r, j in zip(*np.nonzero(present)):
        values.insertPoint3(int(keys[r, j]), X[r, j])
    lm = gtsam.LevenbergMarquardtParams()
    lm.setMaxIterations(params.lm_iterations)
    lm.setRelativeErrorTol(params.lm_relative_tol)
    lm.setAbsoluteErrorTol(0.0)
    # The joints first, then the cameras: the ordering of a bundle adjustment (the joints eliminate
    # into the cameras' reduced system), given rather than left to COLAMD, which took longer to find
    # it than the iterations took (0.15 s of 0.5 for a lab round).
    order = gtsam.Ordering()
    for k in keys[present].tolist():
        order.push_back(int(k))
    for c in range(C):
        order.push_back(pose_key(c))
        if free_focal[c]:
            order.push_back(calibration_key(c))
    lm.setOrdering(order)
    with cheirality_to_log():
        opt = gtsam.LevenbergMarquardtOptimizer(graph, values, lm)
        e0 = graph.error(values)
        result = opt.optimize()
        e1 = graph.error(result)
    # A focal length through zero is no camera (the lab from 2 m off, 100 frames, seed 7: -533 px):
    # held at its start, and the adjustment again.
    ran = np.array([bool(free_focal[c]) and not result.atCal3Bundler(calibration_key(c)).fx() > 0 for c in range(C)])
    if ran.any():
        log.info("bundle adjustment: the focal length of %s went through zero: held at its start",
                 ", ".join(start.names[c] for c in np.flatnonzero(ran)))
        out = bundle_adjust(problem, rig, start, bones, params, free_focal=np.asarray(free_focal, bool) & ~ran,
                            hold_pose=hold_pose, init_points=init_points, joint_scale=joint_scale)
        out.focal_held = out.focal_held | ran
        return out
    cams = [camera_from_gtsam(s, result.atPose3(pose_key(c)),
                              result.atCal3Bundler(calibration_key(c)).fx() if free_focal[c] else None)
            for c, s in enumerate(start)]
    refined = Rig(cams)
    points = np.full((n, J, 3), np.nan)
    points[present] = [result.atPoint3(int(k)) for k in keys[present].tolist()]
    out = BundleResult(refined, float(e0), float(e1), int(opt.iterations()), nf, int(present.sum()),
                       time.perf_counter() - t0, points, np.zeros(C, dtype=bool), shared_views(seen), data, result,
                       np.asarray(free_focal, bool).copy(), keys[present])
    log.debug("bundle adjustment: %d points, %d reprojection factors, error %.4g -> %.4g in %d iterations, %.2f s",
              out.points, nf, out.initial_error, out.final_error, out.iterations, out.seconds)
    return out


POINT_REGULARISER_M = 100.0
"""Sigma of the weak prior on every joint when the joints' elimination is indeterminate, metres."""


def _reduced_camera_system(data, values, point_keys: np.ndarray):
    """The data factors linearised at ``values`` with the joints ``point_keys`` eliminated: a
    Gaussian factor graph over the cameras' variables.

    A joint that its views barely fix (near-parallel rays, or one view left after the robust kernel
    and the misfits) makes the elimination indeterminate (GTSAM raises); then every joint gets a
    prior of ``POINT_REGULARISER_M`` (100 m) at its value, which fixes it without constraining a
    camera measurably (information 1e-4 per m^2 against about 1e3 from a view).
    """
    pts = gtsam.Ordering()
    keys = [int(k) for k in np.asarray(point_keys).tolist()]
    for k in keys:
        pts.push_back(k)
    try:
        with cheirality_to_log():
            linear = data.linearize(values)
        return linear.eliminatePartialSequential(pts)[1]
    except RuntimeError as exc:
        if "ndeterminant" not in str(exc) and "ndeterminate" not in str(exc):
            raise
    graph = gtsam.NonlinearFactorGraph()
    graph.push_back(data)
    model = gtsam.noiseModel.Isotropic.Sigma(3, POINT_REGULARISER_M)
    for k in keys:
        graph.add(gtsam.PriorFactorPoint3(k, values.atPoint3(k), model))
    log.debug("joints' elimination indeterminate: weak priors (%g m) on the %d joints", POINT_REGULARISER_M, len(keys))
    with cheirality_to_log():
        linear = graph.linearize(values)
    return linear.eliminatePartialSequential(pts)[1]


def camera_components(linked: np.ndarray) -> np.ndarray:
    """(C,) int label of each camera's connected component in the (C, C) bool adjacency ``linked``
    (cameras that share a person-frame): 0 for the component of the most cameras (the lowest
    camera index among equals), 1, 2, ... for the others, -1 for a camera linked to nothing and
    without a view of its own (``linked[c, c]`` False)."""
    linked = np.asarray(linked, bool)
    C = len(linked)
    _, raw = connected_components(csr_matrix(linked | linked.T), directed=False)
    has = linked.any(axis=1) | linked.any(axis=0)
    sizes = {r: int(((raw == r) & has).sum()) for r in set(raw[has].tolist())}
    ranked = sorted(sizes, key=lambda r: (-sizes[r], int(np.flatnonzero(raw == r)[0])))
    out = np.full(C, -1, dtype=np.int64)
    for i, r in enumerate(ranked):
        out[(raw == r) & has] = i
    return out


def shared_views(seen: np.ndarray) -> np.ndarray:
    """(C,) :func:`camera_components` of cameras with a view in the same person-frame, from the
    (n, J, C) bool views of the adjustment's joints."""
    views = np.asarray(seen, bool).any(axis=1).astype(np.int64)  # (n, C)
    return camera_components(views.T @ views > 0)


def gauge_free_std(data, values, rig: Rig, free_focal: np.ndarray, point_keys: np.ndarray) -> dict[str, np.ndarray]:
    """Standard deviations of the camera parameters that the data alone fixes, the gauge removed.

    The data factors (no priors) are linearised at ``values`` and the joints eliminated, leaving
    the reduced camera system ``Lambda`` over the poses and (free) calibrations; skew and
    principal point are not variables, Cal3Bundler's k1 and k2 are conditioned on (held).
    ``Lambda`` is singular along the 7 similarity
    directions of the whole rig (what no image can fix); the covariance is taken on the
    complement of those directions (rotation in rad, translation in units of the rig's radius,
    focal lengths relative), so a parameter with a large standard deviation is one the images do
    not determine: one person standing still, two cameras' focal lengths.

    Cameras that share no joint with the others (``Lambda`` block-diagonal: the association
    split the rig, as in the lab from 2 m off, 150 frames, seed 1) form components, each with its
    own similarity that no image fixes. The component of the most cameras is the rig; the pose
    of a camera outside it is unobservable relative to the rig (``inf``; its focal length as its
    own component fixes it). A camera without any observation gets ``inf`` throughout.

    Returns
    -------
    dict with (C,) arrays ``rotation_deg``, ``centre_m``, ``focal`` (relative, NaN when fixed),
    and ``component`` (:func:`camera_components` of the cameras that share joints); and the (C, C)
    covariance of the relative focal lengths ``focal_cov`` (NaN outside the rig's component and
    where fixed).
    """
    C = len(rig)
    reduced = _reduced_camera_system(data, values, point_keys)
    have = set(reduced.keys())
    seen = np.array([pose_key(c) in have for c in range(C)])
    out = {"rotation_deg": np.full(C, np.inf), "centre_m": np.full(C, np.inf),
           "focal": np.where(free_focal, np.inf, np.nan), "component": np.full(C, -1, dtype=np.int64),
           "focal_cov": np.full((C, C), np.nan)}
    if not seen.any():
        return out
    order = gtsam.Ordering()
    dims = []  # (kind, camera, dimension) per variable, in the order's sequence
    for c in np.flatnonzero(seen).tolist():
        order.push_back(pose_key(c))
        dims.append(("pose", c, 6))
    for c in np.flatnonzero(seen).tolist():
        if free_focal[c] and calibration_key(c) in have:
            order.push_back(calibration_key(c))
            dims.append(("cal", c, 3))
    H, _ = reduced.hessian(order)
    # Keep the pose dims and f; conditioning on the held k1, k2 = dropping their rows.
    keep, owner, start = [], [], 0
    for kind, c, d in dims:
        idx = list(range(start, start + 6)) if kind == "pose" else [start]  # f; k1, k2 held
        keep += idx
        owner += [c] * len(idx)
        start += d
    H = H[np.ix_(keep, keep)]
    owner = np.array(owner)
    onehot = np.eye(C, dtype=np.int64)[owner]  # (variables, C)
    out["component"] = camera_components(onehot.T @ (H != 0) @ onehot > 0)  # cameras sharing a joint
    for label in range(int(out["component"].max()) + 1):
        cams = np.flatnonzero(out["component"] == label)
        if len(cams) < 2:
            continue  # one camera alone: nothing fixes it
        sel = np.isin(owner, cams)
        part = _component_std(H[np.ix_(sel, sel)], [(k, c) for k, c, _ in dims if c in cams], rig, cams)
        if label == 0:  # the rig; the other components' poses stay unobservable relative to it
            out["rotation_deg"][cams], out["centre_m"][cams] = part["rotation_deg"], part["centre_m"]
            out["focal_cov"][np.ix_(cams, cams)] = part["focal_cov"]
        out["focal"][cams] = np.where(np.isnan(out["focal"][cams]), np.nan, part["focal"])  # fixed: NaN
    return out


def _component_std(H: np.ndarray, dims: list[tuple[str, int]], rig: Rig, cams: np.ndarray) -> dict[str, np.ndarray]:
    """:func:`gauge_free_std` of one component, the cameras ``cams``: ``H`` is the reduced system
    over their poses (6 each, in ``cams``' order) and then their free focal lengths, ``dims`` its
    variables as (kind, camera). Returns (len(cams),) arrays."""
    sub = [rig[int(c)] for c in cams]
    n = len(cams)
    centre = np.mean([cam.center for cam in sub], axis=0)
    radius = float(np.mean([np.linalg.norm(cam.center - centre) for cam in sub])) or 1.0
    scale = []
    for kind, c in dims:
        scale += [1.0] * 3 + [1.0 / radius] * 3 if kind == "pose" else [1.0 / rig[c].K[0, 0]]
    D = np.array(scale)
    Hn = H / D[:, None] / D[None, :]
    # Similarity directions (rotation w, translation tau, log-scale l) in body-frame tangents.
    G = np.zeros((len(D), 7))
    for i, cam in enumerate(sub):
        Rwc, Cc = cam.R.T, cam.center
        block = np.zeros((6, 7))
        block[:3, :3] = Rwc.T
        skew = np.array([[0, -Cc[2], Cc[1]], [Cc[2], 0, -Cc[0]], [-Cc[1], Cc[0], 0]])
        block[3:, :3] = Rwc.T @ (-skew)  # w x C = -[C]x w
        block[3:, 3:6] = Rwc.T
        block[3:, 6] = Rwc.T @ Cc
        G[6 * i:6 * i + 6] = block
    Gn = G * D[:, None]
    u, _, _ = np.linalg.svd(Gn, full_matrices=True)
    Q = u[:, 7:]
    S = Q @ np.linalg.pinv(Q.T @ Hn @ Q, hermitian=True) @ Q.T
    S = S / D[:, None] / D[None, :]
    rot, cen = np.zeros(n), np.zeros(n)
    for i in range(n):
        b = 6 * i
        rot[i] = math.degrees(math.sqrt(max(np.linalg.eigvalsh(S[b:b + 3, b:b + 3]).max(), 0.0)))
        cen[i] = math.sqrt(max(np.linalg.eigvalsh(S[b + 3:b + 6, b + 3:b + 6]).max(), 0.0))
    where = {int(c): i for i, c in enumerate(cams)}
    free = [int(c) for kind, c in dims if kind == "cal"]  # in S's order, after the 6 n pose rows
    at, f = np.array([where[c] for c in free], dtype=np.int64), np.array([rig[c].K[0, 0] for c in free])
    cov = np.full((n, n), np.nan)  # of the relative focal lengths
    block = S[6 * n:6 * n + len(free), 6 * n:6 * n + len(free)]
    cov[np.ix_(at, at)] = block / np.outer(f, f)
    foc = np.sqrt(np.maximum(np.diag(cov), 0.0))
    return {"rotation_deg": rot, "centre_m": cen, "focal": foc, "focal_cov": cov}
