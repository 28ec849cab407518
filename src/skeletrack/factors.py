"""The factors of a track's factor graph, one builder per family (catalogue: ``factors/`` in the repo).

Every family uses a built-in GTSAM C++ factor: Python custom factors inside a large graph call back
into Python with the whole Values on every linearisation (``benchmarks/gtsam_custom_factor.py``:
133 times the built-in factor's solve on a 5,100-point chain), so there are none here.

Variables: one ``Point3`` per (frame, joint) of a track, metres, world frame, key
:func:`joint_key` ``(t, j) = t * J + j`` with t the frame's index in the window.

Families (:data:`FAMILIES`):

- ``reprojection``: a 2D joint observed by a fixed camera (``TriangulationFactorCal3_S2``);
- ``smoothness``: constant velocity, the second difference of a joint over three consecutive
  frames (``LinearContainerFactor`` of a ``JacobianFactor``: exact, Point3 is a vector space);
- ``bone``: the distance between the two joints of a bone (``RangeFactor3``);
- ``prior``: a joint held near a position (``PriorFactorPoint3``): a builder for constraints a
  user adds (a known position, a contact point); ``refine_track`` does not use it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._compat import LazyModule

gtsam = LazyModule("gtsam")  # imported when the first graph is built

__all__ = ["FAMILIES", "FactorNoise", "KERNEL_DEFAULT_K", "joint_key", "make_cameras", "robust_model",
           "reprojection_sigmas",
           "add_reprojection_factors", "add_smoothness_factors", "add_bone_factors", "add_prior_factors"]

#: Factor families of the graph, each documented in ``factors/<name>.md`` (a test checks).
FAMILIES = ("reprojection", "smoothness", "bone", "prior")

# The robust kernels, by GTSAM's class name in gtsam.noiseModel.mEstimator.
_KERNELS = {
    "huber": "Huber",
    "cauchy": "Cauchy",
    "tukey": "Tukey",
    "geman_mcclure": "GemanMcClure",
}
#: Each kernel's threshold for 95 % asymptotic efficiency on Gaussian residuals (in sigmas).
KERNEL_DEFAULT_K = {"huber": 1.345, "cauchy": 2.3849, "tukey": 4.6851, "geman_mcclure": 3.7874}


@dataclass(frozen=True)
class FactorNoise:
    """Noise of every factor family.

    Attributes
    ----------
    reprojection_sigma_m : float
        Image noise of a detection of confidence 1, expressed at the person: metres across the
        viewing ray, so that it follows the person's size in the image (a detector errs by a share
        of the person, not by a number of pixels). In pixels: ``f * reprojection_sigma_m / depth``,
        with f the camera's focal length and depth the joint's initial depth in that camera.
    reprojection_min_px : float
        Floor of that sigma, px (the detector's resolution on far, small people).
    min_confidence : float
        A detection of confidence c gets ``sigma / max(c, min_confidence)``. Sigmas are rounded to
        steps of 5 % so that factors share noise models (building one per factor is slow).
    kernel : {"huber", "cauchy", "tukey", "geman_mcclure"}
        Robust kernel of the reprojection factors.
    kernel_k : float or None
        Its threshold, in sigmas of the whitened 2D residual; None: the kernel's 95 %-efficiency
        constant (:data:`KERNEL_DEFAULT_K`: Huber 1.345, Cauchy 2.385, Tukey 4.685, Geman-McClure 3.787).
    acceleration_sigma_mps2 : float
        Joint acceleration allowed by the constant-velocity factor, m/s^2; the factor's sigma on
        the second difference is this times ``dt^2`` (so it scales with 1 / fps^2).
    bone_sigma_m : float
        Deviation of a bone from its length, metres.
    prior_sigma_m : float
        Deviation allowed by a prior, metres.
    """

    reprojection_sigma_m: float = 0.03
    reprojection_min_px: float = 0.5
    min_confidence: float = 0.1
    kernel: str = "huber"
    kernel_k: float | None = None
    acceleration_sigma_mps2: float = 20.0
    bone_sigma_m: float = 0.01
    prior_sigma_m: float = 0.01

    def __post_init__(self) -> None:
        if self.kernel not in _KERNELS:
            raise ValueError(f"kernel must be one of {sorted(_KERNELS)}; got {self.kernel!r}")
        if self.kernel_k is not None and not self.kernel_k > 0:
            raise ValueError(f"kernel_k must be > 0 or None; got {self.kernel_k}")
        for name in ("reprojection_sigma_m", "reprojection_min_px", "acceleration_sigma_mps2", "bone_sigma_m",
                     "prior_sigma_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0; got {getattr(self, name)}")
        if not 0 < self.min_confidence <= 1:
            raise ValueError(f"min_confidence must be in (0, 1]; got {self.min_confidence}")

    @property
    def k(self) -> float:
        """The robust kernel's threshold actually used."""
        return KERNEL_DEFAULT_K[self.kernel] if self.kernel_k is None else float(self.kernel_k)


def joint_key(t: int, j: int, num_joints: int) -> int:
    """The key of joint j at window frame t: plain ints are the fastest keys (about 2 us per factor
    built, ``benchmarks/gtsam_custom_factor.py``).
    Works on int arrays too."""
    return t * num_joints + j


def make_cameras(K: np.ndarray, R: np.ndarray, t: np.ndarray) -> list:
    """GTSAM pinhole cameras (undistorted) from OpenCV's ``x_cam = R x + t``.

    Parameters
    ----------
    K : (C, 3, 3), R : (C, 3, 3), t : (C, 3) metres
    """
    cams = []
    for Kc, Rc, tc in zip(K, R, t):
        cal = gtsam.Cal3_S2(Kc[0, 0], Kc[1, 1], Kc[0, 1], Kc[0, 2], Kc[1, 2])
        pose = gtsam.Pose3(gtsam.Rot3(Rc.T), -Rc.T @ tc)
        cams.append(gtsam.PinholeCameraCal3_S2(pose, cal))
    return cams


def robust_model(noise: FactorNoise, sigma_px: float):
    """The reprojection noise model: an isotropic 2D Gaussian under the robust kernel."""
    kernel = getattr(gtsam.noiseModel.mEstimator, _KERNELS[noise.kernel]).Create(noise.k)
    return gtsam.noiseModel.Robust.Create(kernel, gtsam.noiseModel.Isotropic.Sigma(2, sigma_px))


def reprojection_sigmas(cameras_f: np.ndarray, depth: np.ndarray, obs_conf: np.ndarray,
                        noise: FactorNoise) -> np.ndarray:
    """Sigma of every reprojection factor, px (see :class:`FactorNoise`).

    Parameters
    ----------
    cameras_f : (C,) focal lengths, px
    depth : (T, J, C) depth of each joint's initial value in each camera, metres
    obs_conf : (T, J, C) detector confidences

    Returns
    -------
    (T, J, C) float64, px, rounded to 5 % steps (NaN where the depth is not positive)
    """
    with np.errstate(invalid="ignore", divide="ignore"):
        sigma = np.maximum(cameras_f * noise.reprojection_sigma_m / np.where(depth > 0, depth, np.nan),
                           noise.reprojection_min_px)
        sigma = sigma / np.maximum(obs_conf, noise.min_confidence)
        step = np.log(1.05)
        return np.exp(np.round(np.log(sigma) / step) * step)


def add_reprojection_factors(graph, cameras: list, obs_px: np.ndarray, obs_conf: np.ndarray,
                             present: np.ndarray, noise: FactorNoise, initial: np.ndarray) -> int:
    """Reprojection of every observed 2D joint to its fixed camera.

    Residual: projected - observed undistorted pixel (px, 2D), whitened by the sigma of
    :func:`reprojection_sigmas`, under the robust kernel. Observations whose joint starts behind
    their camera are left out: GTSAM gives such a point a constant residual and a zero Jacobian.

    Parameters
    ----------
    graph : gtsam.NonlinearFactorGraph
    cameras : list of C gtsam.PinholeCameraCal3_S2
    obs_px : (T, J, C, 2) undistorted pixels (NaN where unseen)
    obs_conf : (T, J, C) confidences
    present : (T, J) bool, the variables that exist
    noise : FactorNoise
    initial : (T, J, 3) initial joints, metres (for the depths)

    Returns
    -------
    int, the number of factors added.
    """
    T, J, C = obs_conf.shape
    f = np.array([0.5 * (c.calibration().fx() + c.calibration().fy()) for c in cameras])
    depth = np.stack([np.einsum("i,tji->tj", np.asarray(c.pose().rotation().matrix())[:, 2],
                                initial - np.asarray(c.pose().translation())) for c in cameras], axis=-1)
    sigma = reprojection_sigmas(f, depth, obs_conf, noise)
    seen = (obs_conf > 0) & np.all(np.isfinite(obs_px), axis=-1) & present[..., None] & np.isfinite(sigma)
    tt, jj, cc = np.nonzero(seen)
    # Everything per factor prepared in bulk; the loop only constructs and adds (it is the cost).
    keys = joint_key(tt, jj, J).tolist()
    points = obs_px[tt, jj, cc].astype(float)
    levels, which = np.unique(sigma[tt, jj, cc], return_inverse=True)
    models = [robust_model(noise, float(s)) for s in levels]
    add = graph.add
    for key, c, uv, m in zip(keys, cc.tolist(), points, which.tolist()):
        add(gtsam.TriangulationFactorCal3_S2(cameras[c], uv, models[m], key, False))
    return len(keys)


def add_smoothness_factors(graph, present: np.ndarray, dt: float, noise: FactorNoise) -> int:
    """Constant velocity of every joint over three consecutive frames.

    Residual: ``x[t-1] - 2 x[t] + x[t+1]`` (metres, 3D), sigma ``acceleration_sigma_mps2 * dt^2``.
    Only triples of existing variables are linked: the chain stops at a gap of the track.

    Parameters
    ----------
    graph : gtsam.NonlinearFactorGraph
    present : (T, J) bool
    dt : float, seconds between frames
    noise : FactorNoise
    """
    T, J = present.shape
    model = gtsam.noiseModel.Isotropic.Sigma(3, noise.acceleration_sigma_mps2 * dt * dt)
    I3 = np.eye(3)
    zero = np.zeros(3)
    triple = present[:-2] & present[1:-1] & present[2:] if T >= 3 else np.zeros((0, J), bool)
    tt, jj = np.nonzero(triple)
    first = joint_key(tt, jj, J).tolist()  # the next frames' keys are + J, + 2 J
    # The factor is linear, so its linearisation point is zero; one Values holding every key
    # serves all of them (each factor copies the entries of its own three keys).
    lin = gtsam.Values()
    for k in sorted(set(first) | {k + J for k in first} | {k + 2 * J for k in first}):
        lin.insertPoint3(k, zero)
    add, minus2 = graph.add, -2.0 * I3
    for k0 in first:
        add(gtsam.LinearContainerFactor(gtsam.JacobianFactor(k0, I3, k0 + J, minus2, k0 + 2 * J, I3, zero, model),
                                        lin))
    return len(first)


def add_bone_factors(graph, present: np.ndarray, bones: np.ndarray, lengths_m: np.ndarray,
                     noise: FactorNoise) -> int:
    """Every bone at its length in every frame.

    Residual: ``|x_a - x_b| - length`` (metres, 1D), sigma ``bone_sigma_m``.

    Parameters
    ----------
    present : (T, J) bool
    bones : (B, 2) int, lengths_m : (B,) float (NaN: no factor for that bone)
    """
    T, J = present.shape
    model = gtsam.noiseModel.Isotropic.Sigma(1, noise.bone_sigma_m)
    count = 0
    for (a, b), L in zip(bones, lengths_m):
        if not np.isfinite(L):
            continue
        for t in np.flatnonzero(present[:, a] & present[:, b]):
            graph.add(gtsam.RangeFactor3(joint_key(t, a, J), joint_key(t, b, J), float(L), model))
            count += 1
    return count


def add_prior_factors(graph, points: np.ndarray, where: np.ndarray, noise: FactorNoise) -> int:
    """Hold joints near given positions: a user constraint (a marker-based reference, a known
    standing pose) for graphs built with these builders; :func:`refine_track` does not add any.

    Residual: ``x - position`` (metres, 3D), sigma ``prior_sigma_m``.

    Parameters
    ----------
    points : (T, J, 3), where : (T, J) bool
    """
    T, J, _ = points.shape
    model = gtsam.noiseModel.Isotropic.Sigma(3, noise.prior_sigma_m)
    count = 0
    for t, j in zip(*np.nonzero(where)):
        graph.add(gtsam.PriorFactorPoint3(joint_key(t, j, J), points[t, j].astype(float), model))
        count += 1
    return count
