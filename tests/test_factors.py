"""The factor families of the refinement graph against hand computations, and the catalogue in ``factors/``.

Per family: the residual and ``graph.error`` against numpy at a chosen point, the linearisation
(``graph.linearize``: whitened A and b) against central differences of the hand residual, and the
noise scaling (for reprojection, the metric sigma worked out by hand from the focal length, the
depth and the confidence, rounded to 5 % steps; each kernel at its own default threshold). Then the
catalogue's consistency with the code. The refinement that assembles these factors (LM settings,
windows, end-to-end refinements of a noise-free synthetic track) is checked in test_refinement.py;
the catalogue cites tests of both files.
"""

from __future__ import annotations

import ast
import dataclasses
import importlib
import inspect
import pkgutil
import re
from pathlib import Path

import gtsam
import numpy as np
import pytest
from scipy import integrate

from skeletrack import factors, refinement
from skeletrack.factors import (
    FAMILIES,
    FactorNoise,
    add_bone_factors,
    add_prior_factors,
    add_reprojection_factors,
    add_smoothness_factors,
    joint_key,
)
from skeletrack.refinement import RefinementParams

CATALOGUE = Path(__file__).resolve().parents[1] / "factors"
REFINEMENT_TESTS = Path(__file__).with_name("test_refinement.py")  # the catalogue cites its tests too
NOISE = FactorNoise()

# A camera with skew and fx != fy, so that make_cameras' use of every K entry is checked.
K = np.array([[1100.0, 0.7, 950.0], [0.0, 1050.0, 530.0], [0.0, 0.0, 1.0]])


def _rotation(rx: float, ry: float, rz: float) -> np.ndarray:
    cx, sx, cy, sy, cz, sz = np.cos(rx), np.sin(rx), np.cos(ry), np.sin(ry), np.cos(rz), np.sin(rz)
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


R = _rotation(0.1, -0.2, 0.3)
T_CAM = np.array([0.2, -0.1, 4.0])
X0 = np.array([0.3, -0.2, 0.5])  # in front of the camera, about 4.4 m away


def project(X: np.ndarray, K_c: np.ndarray = K, R_c: np.ndarray = R, t_c: np.ndarray = T_CAM) -> np.ndarray:
    """OpenCV's pinhole projection of a world point, px: K (R X + t), divided by depth."""
    xc = R_c @ X + t_c
    return (K_c @ (xc / xc[2]))[:2]


def numeric_jacobian(f, x: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    """Central differences of f at the flat vector x (eps in metres)."""
    x = np.asarray(x, dtype=float)
    cols = []
    for i in range(x.size):
        e = np.zeros_like(x)
        e[i] = eps
        cols.append((np.asarray(f(x + e)) - np.asarray(f(x - e))) / (2 * eps))
    return np.stack(cols, axis=-1)


def values_of(points: dict[int, np.ndarray]) -> gtsam.Values:
    v = gtsam.Values()
    for k, X in points.items():
        v.insertPoint3(k, np.asarray(X, dtype=float))
    return v


# The kernels' loss rho(u) and weight w(u) on the whitened norm u, as catalogued in factors/README.md.
def _huber(u, k):
    return (0.5 * u * u if u <= k else k * u - 0.5 * k * k), min(1.0, k / u)


def _cauchy(u, k):
    return 0.5 * k * k * np.log1p(u * u / (k * k)), k * k / (k * k + u * u)


def _tukey(u, k):
    if u <= k:
        return k * k / 6 * (1 - (1 - u * u / (k * k)) ** 3), (1 - u * u / (k * k)) ** 2
    return k * k / 6, 0.0


def _geman_mcclure(u, k):
    return 0.5 * k * k * u * u / (k * k + u * u), k ** 4 / (k * k + u * u) ** 2


KERNELS = {"huber": _huber, "cauchy": _cauchy, "tukey": _tukey, "geman_mcclure": _geman_mcclure}


# ---------------------------------------------------------------------------------------------
# reprojection

F = 0.5 * (K[0, 0] + K[1, 1])  # the mean focal length the sigma uses: 1075 px
STEP = np.log(1.05)


def depth_in(X: np.ndarray, R_c: np.ndarray = R, t_c: np.ndarray = T_CAM) -> float:
    """The depth of a world point in a camera: z of R X + t, m (not the range along the ray)."""
    return float((R_c @ X + t_c)[2])


def expected_sigma(f: float, depth: float, conf: float, noise: FactorNoise = NOISE) -> float:
    """The reprojection sigma by hand (factors/reprojection.md, Noise), px.

    f * sigma_m / depth, floored at min_px, divided by the floored confidence, then rounded to the
    nearest power of 1.05 (5 % steps in log space).
    """
    raw = max(f * noise.reprojection_sigma_m / depth, noise.reprojection_min_px) / max(conf, noise.min_confidence)
    steps = np.log(raw) / STEP
    # Far from a rounding boundary, so that the hand value does not hang on the last bit.
    assert abs(steps - np.floor(steps) - 0.5) > 1e-6
    return 1.05 ** int(np.round(steps))


SIGMA0 = expected_sigma(F, depth_in(X0), 1.0)  # X0 at confidence 1


def reprojection_graph(uv, conf=1.0, noise=NOISE, X=X0):
    """A graph of one reprojection factor on key 0 (T = J = C = 1), through the builder, from X."""
    cams = factors.make_cameras(K[None], R[None], T_CAM[None])
    graph = gtsam.NonlinearFactorGraph()
    n = add_reprojection_factors(graph, cams, np.asarray(uv, float).reshape(1, 1, 1, 2),
                                 np.full((1, 1, 1), conf, np.float32), np.ones((1, 1), bool), noise,
                                 np.asarray(X, float).reshape(1, 1, 3))
    assert n == 1 and graph.size() == 1
    return graph


def observation_at(u: float, sigma: float = SIGMA0) -> np.ndarray:
    """An observed pixel whose residual to X0's projection has whitened norm u."""
    d = np.array([0.6, -0.8])
    return project(X0) - u * sigma * d  # residual = projected - observed = u * sigma * d


def test_reprojection_sigma_of_x0_by_hand():
    # X0 is 4.528 m deep: 1075 px * 0.03 m / 4.528 m = 7.123 px = 1.05^40.24, rounded to 1.05^40.
    assert depth_in(X0) == pytest.approx(4.5276, abs=1e-4)
    assert SIGMA0 == pytest.approx(1.05 ** 40) and SIGMA0 == pytest.approx(7.040, abs=1e-3)
    sigmas = reprojection_graph(project(X0)).at(0).noiseModel().noise().sigmas()
    np.testing.assert_allclose(sigmas, [SIGMA0, SIGMA0], rtol=1e-9)


@pytest.mark.parametrize("kernel", sorted(KERNELS))
@pytest.mark.parametrize("u", [0.5, 3.0, 10.0])
def test_reprojection_residual_matches_hand_projection(kernel, u):
    noise = FactorNoise(kernel=kernel)
    z = observation_at(u)
    graph = reprojection_graph(z, noise=noise)
    values = values_of({0: X0})
    r = project(X0) - z
    # Without the kernel: the unwhitened residual is projected - observed, px.
    np.testing.assert_allclose(graph.at(0).unwhitenedError(values), r, atol=1e-9)
    assert np.linalg.norm(r) / SIGMA0 == pytest.approx(u)
    # With it: the error is rho of the whitened 2D norm, at the kernel's own default threshold.
    assert noise.k == factors.KERNEL_DEFAULT_K[kernel]
    rho, _ = KERNELS[kernel](u, noise.k)
    assert graph.error(values) == pytest.approx(rho, rel=1e-9)
    if kernel == "huber" and u <= noise.k:
        assert graph.error(values) == pytest.approx(0.5 * np.sum((r / SIGMA0) ** 2), rel=1e-9)


@pytest.mark.parametrize("kernel", sorted(KERNELS))
@pytest.mark.parametrize("u", [0.5, 3.0])
def test_reprojection_linearization_matches_finite_differences(kernel, u):
    noise = FactorNoise(kernel=kernel)
    z = observation_at(u)
    graph = reprojection_graph(z, noise=noise)
    lin = graph.linearize(values_of({0: X0})).at(0)
    A, b = lin.jacobian()
    assert list(lin.keys()) == [0]
    J_num = numeric_jacobian(lambda X: project(X) - z, X0)  # px / m
    _, w = KERNELS[kernel](u, noise.k)
    scale = np.sqrt(w) / SIGMA0  # GTSAM whitens by 1/sigma and reweights by sqrt(w(u)) (IRLS)
    np.testing.assert_allclose(A, scale * J_num, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(b, -scale * (project(X0) - z), rtol=1e-9, atol=1e-9)


def test_kernel_thresholds_default_per_kernel_and_can_be_set():
    assert FactorNoise().kernel_k is None
    assert factors.KERNEL_DEFAULT_K == {"huber": 1.345, "cauchy": 2.3849, "tukey": 4.6851, "geman_mcclure": 3.7874}
    for kernel, k in factors.KERNEL_DEFAULT_K.items():
        assert FactorNoise(kernel=kernel).k == k
        assert FactorNoise(kernel=kernel, kernel_k=2.0).k == 2.0
    # The threshold reaches the factor: Huber's weight beyond k is k / u.
    for noise in (FactorNoise(), FactorNoise(kernel_k=2.0)):
        robust = reprojection_graph(project(X0), noise=noise).at(0).noiseModel().robust()
        assert robust.weight(5.0) == pytest.approx(noise.k / 5.0, rel=1e-12)
    with pytest.raises(ValueError, match="kernel_k"):
        FactorNoise(kernel_k=0.0)
    with pytest.raises(ValueError, match="kernel must be"):
        FactorNoise(kernel="welsch")


def gaussian_efficiency(kernel: str, k: float) -> float:
    """Asymptotic efficiency of GTSAM's kernel at threshold k on 1D Gaussian residuals.

    For psi(x) = x w(x) and x ~ N(0, 1): E[psi']^2 / E[psi^2], with E[psi'] = E[x psi] (Stein).
    """
    cls = {"huber": gtsam.noiseModel.mEstimator.Huber, "cauchy": gtsam.noiseModel.mEstimator.Cauchy,
           "tukey": gtsam.noiseModel.mEstimator.Tukey, "geman_mcclure": gtsam.noiseModel.mEstimator.GemanMcClure}
    m = cls[kernel].Create(k)

    def mean(g):  # E[g(x)] for x ~ N(0, 1), split at the kernel's corner
        pdf = lambda x: np.exp(-0.5 * x * x) / np.sqrt(2 * np.pi)  # noqa: E731
        return 2 * sum(integrate.quad(lambda x: g(x) * pdf(x), a, b, limit=200)[0]
                       for a, b in ((1e-12, k), (k, np.inf)))

    return mean(lambda x: x * x * m.weight(x)) ** 2 / mean(lambda x: (x * m.weight(x)) ** 2)


@pytest.mark.parametrize("kernel", [
    "huber", "cauchy", "tukey",
    "geman_mcclure",
])
def test_kernel_default_k_gives_95_percent_efficiency(kernel):
    assert gaussian_efficiency(kernel, FactorNoise(kernel=kernel).k) == pytest.approx(0.95, abs=5e-4)


def test_reprojection_sigmas_are_rounded_to_5_percent_steps_in_log_space():
    rng = np.random.default_rng(3)
    f = np.array([800.0, 1075.0, 2200.0])
    depth = rng.uniform(0.5, 120.0, size=(50, 4, 3))
    conf = rng.uniform(0.0, 1.0, size=(50, 4, 3))
    depth[0, 0] = [0.0, -1.0, np.nan]  # no positive depth: NaN
    got = factors.reprojection_sigmas(f, depth, conf, NOISE)
    assert got.shape == depth.shape and got.dtype == np.float64
    assert np.all(np.isnan(got[0, 0]))
    ok = np.isfinite(depth) & (depth > 0)
    assert np.isfinite(got[ok]).all()
    raw = (np.maximum(f * NOISE.reprojection_sigma_m / np.where(ok, depth, 1.0), NOISE.reprojection_min_px)
           / np.maximum(conf, NOISE.min_confidence))
    steps = np.log(got[ok]) / STEP
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-9)  # powers of 1.05
    assert np.all(np.abs(np.log(got[ok] / raw[ok])) <= 0.5 * STEP + 1e-12)  # the nearest one
    # Noise models are shared: 600 observations need only a few dozen sigmas.
    assert len(np.unique(got[ok])) < 120


@pytest.mark.parametrize("noise", [NOISE, FactorNoise(reprojection_sigma_m=0.012, reprojection_min_px=2.0,
                                                   min_confidence=0.25)], ids=["defaults", "other-noise"])
def test_reprojection_sigma_follows_depth_and_confidence(noise):
    """Every factor's sigma against f * sigma_m / depth / confidence by hand, over two cameras."""
    K2 = np.array([[1400.0, 0.0, 960.0], [0.0, 800.0, 540.0], [0.0, 0.0, 1.0]])  # f = 1100 (not 1400, not 1058)
    R2, t2 = _rotation(0.05, 0.6, -0.1), np.array([-0.3, 0.1, 3.0])
    Ks, Rs, ts = np.stack([K, K2]), np.stack([R, R2]), np.stack([T_CAM, t2])
    cams = factors.make_cameras(Ks, Rs, ts)
    f = [0.5 * (k[0, 0] + k[1, 1]) for k in Ks]
    # Joints placed in camera 0's frame, then taken to the world.
    in_cam0 = np.array([
        [0.0, 0.0, 2.0],     # 0: near, on the axis
        [1.6, -0.3, 2.5],    # 1: 33 degrees off the axis: depth 2.5 m, range 3.0 m
        [0.5, 0.2, 90.0],    # 2: far: 1075 * 0.03 / 90 = 0.36 px, floored at 0.5 px
        [0.1, 0.1, 5.0],     # 3: confidence 0.5
        [0.2, -0.1, 6.0],    # 4: confidence 0.05, floored at 0.1
        [0.0, 0.3, 3.0],     # 5: confidence 0 in camera 0: no factor there
        [-0.2, 0.0, 4.0],    # 6: NaN pixel in camera 1: no factor there
        [0.3, 0.3, 3.5],     # 7: no variable: no factor at all
        [2.8, 0.8, 1.8],     # 8: half a metre behind camera 1: no factor there
    ])
    X = (R.T @ (in_cam0 - T_CAM).T).T
    J = len(X)
    depth = np.array([[depth_in(x, Rs[c], ts[c]) for c in range(2)] for x in X])  # (J, C)
    assert depth[8, 1] < 0 < depth[:8, 1].min() and depth[:, 0].min() > 0
    assert np.linalg.norm(in_cam0[1]) / depth[1, 0] > 1.15  # depth, not range, makes the difference
    conf = np.ones((J, 2), np.float32)
    conf[0, 1], conf[1, 1], conf[2, 1] = 0.8, 0.33, 0.25
    conf[3] = 0.5
    conf[4] = 0.05
    conf[5, 0] = 0.0
    obs = np.stack([[project(x, Ks[c], Rs[c], ts[c]) for c in range(2)] for x in X])  # (J, C, 2)
    obs[6, 1] = np.nan
    present = np.ones((1, J), bool)
    present[0, 7] = False
    graph = gtsam.NonlinearFactorGraph()
    n = add_reprojection_factors(graph, cams, obs[None], conf[None], present, noise, X[None])
    want = {(j, c) for j in range(J) for c in range(2)} - {(5, 0), (6, 1), (7, 0), (7, 1), (8, 1)}
    assert n == graph.size() == len(want) == 13
    got = {}
    for i in range(graph.size()):
        fac = graph.at(i)
        (j,) = fac.keys()
        (c,) = [c for c in range(2) if np.allclose(fac.measured(), obs[j, c], rtol=0, atol=1e-9)]
        s = fac.noiseModel().noise().sigmas()
        assert s[0] == s[1]
        got[(j, c)] = s[0]
    assert set(got) == want
    for (j, c), s in got.items():
        assert s == pytest.approx(expected_sigma(f[c], depth[j, c], float(conf[j, c]), noise), rel=1e-9), (j, c)
    if noise == NOISE:
        # Hand-picked values: joint 0 is 2 m deep (16.1 px), joint 2 sits on the 0.5 px floor, and
        # joint 4's confidence counts as 0.1.
        assert got[(0, 0)] == pytest.approx(1.05 ** 57)  # 1075 * 0.03 / 2 = 16.125 px = 1.05^56.97
        assert got[(2, 0)] == pytest.approx(1.05 ** -14)  # 0.5 px = 1.05^-14.21
        assert got[(4, 0)] == pytest.approx(expected_sigma(f[0], depth[4, 0], 0.1))
    # A point twice as deep gets half the sigma (up to the 5 % rounding).
    near, far = expected_sigma(F, 2.0, 1.0), expected_sigma(F, 4.0, 1.0)
    assert near / far == pytest.approx(2.0, rel=0.05)


def test_reprojection_behind_camera_gives_constant_residual_and_zero_jacobian():
    # The builder leaves out a joint that starts behind its camera...
    behind = [R.T @ (np.array(p) - T_CAM) for p in ([0.1, 0.2, -2.0], [-0.5, 0.3, -6.0])]
    cams = factors.make_cameras(K[None], R[None], T_CAM[None])
    for X in behind:
        assert depth_in(X) < 0
        assert add_reprojection_factors(gtsam.NonlinearFactorGraph(), cams, project(X0).reshape(1, 1, 1, 2),
                                        np.ones((1, 1, 1), np.float32), np.ones((1, 1), bool), NOISE,
                                        X.reshape(1, 1, 3)) == 0
    # ...because GTSAM gives it a constant residual and a zero Jacobian; an LM step that carries a
    # joint behind the camera meets the same dead factor.
    graph = reprojection_graph(project(X0))
    errors = []
    for X in behind:
        values = values_of({0: X})
        np.testing.assert_allclose(graph.at(0).unwhitenedError(values), [2 * K[0, 0], 2 * K[0, 0]])
        A, _ = graph.linearize(values).at(0).jacobian()
        np.testing.assert_array_equal(A, 0.0)
        errors.append(graph.error(values))
    assert errors[0] == pytest.approx(errors[1])


# ---------------------------------------------------------------------------------------------
# smoothness

XS = np.array([[0.0, 0.0, 1.0], [0.03, 0.011, 1.002], [0.061, 0.019, 1.001]])  # one joint, 3 frames


def second_difference(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x).reshape(3, 3)
    return x[0] - 2 * x[1] + x[2]


def test_smoothness_residual_matches_second_difference():
    dt = 1 / 30
    graph = gtsam.NonlinearFactorGraph()
    assert add_smoothness_factors(graph, np.ones((3, 1), bool), dt, NOISE) == 1
    sigma = NOISE.acceleration_sigma_mps2 * dt * dt
    r = second_difference(XS)
    assert graph.error(values_of(dict(enumerate(XS)))) == pytest.approx(0.5 * np.sum((r / sigma) ** 2), rel=1e-12)


def test_smoothness_linearization_matches_finite_differences():
    dt = 1 / 25
    J = 2  # joint 1 of two: keys 1, 3, 5
    graph = gtsam.NonlinearFactorGraph()
    assert add_smoothness_factors(graph, np.ones((3, J), bool), dt, NOISE) == 2
    keys = [joint_key(t, 1, J) for t in range(3)]
    points = {k: X for k, X in zip(keys, XS)}
    points.update({joint_key(t, 0, J): np.zeros(3) for t in range(3)})
    lin = graph.linearize(values_of(points))
    (jf,) = [lin.at(i) for i in range(lin.size()) if list(lin.at(i).keys()) == keys]
    A, b = jf.jacobian()
    sigma = NOISE.acceleration_sigma_mps2 * dt * dt
    J_num = numeric_jacobian(second_difference, XS.ravel())
    np.testing.assert_allclose(A, J_num / sigma, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(A * sigma, np.hstack([np.eye(3), -2 * np.eye(3), np.eye(3)]), atol=1e-9)
    np.testing.assert_allclose(b, -second_difference(XS) / sigma, rtol=1e-9, atol=1e-9)


def test_smoothness_sigma_scales_with_dt_squared():
    errors = {}
    for fps in (10.0, 30.0, 60.0, 120.0):
        dt = 1 / fps
        graph = gtsam.NonlinearFactorGraph()
        add_smoothness_factors(graph, np.ones((3, 1), bool), dt, NOISE)
        sigmas = graph.at(0).toJacobian().get_model().sigmas()
        np.testing.assert_allclose(sigmas, NOISE.acceleration_sigma_mps2 * dt * dt, rtol=1e-12)
        errors[fps] = graph.error(values_of(dict(enumerate(XS))))
    assert graph.at(0).toJacobian().get_model().sigmas()[0] == pytest.approx(20.0 / 120.0 ** 2)
    # Halving dt quarters sigma: the same second difference costs 16 times more.
    assert errors[60.0] / errors[30.0] == pytest.approx(16.0)
    assert errors[120.0] / errors[60.0] == pytest.approx(16.0)


def test_smoothness_only_over_three_existing_consecutive_variables():
    T, J = 6, 2
    present = np.ones((T, J), bool)
    present[3, 0] = False  # a gap in joint 0 at frame 3
    graph = gtsam.NonlinearFactorGraph()
    n = add_smoothness_factors(graph, present, 0.1, NOISE)
    got = {tuple(graph.at(i).keys()) for i in range(graph.size())}
    want = {tuple(joint_key(t + d, j, J) for d in range(3))
            for j in range(J) for t in range(T - 2) if present[t:t + 3, j].all()}
    assert n == graph.size() == 5 and got == want
    assert (joint_key(0, 0, J), joint_key(1, 0, J), joint_key(2, 0, J)) in got
    assert add_smoothness_factors(gtsam.NonlinearFactorGraph(), np.ones((2, J), bool), 0.1, NOISE) == 0


# ---------------------------------------------------------------------------------------------
# bone

XA, XB = np.array([0.1, 0.2, 1.0]), np.array([0.25, 0.12, 0.78])


def bone_residual(x: np.ndarray, L: float) -> np.ndarray:
    x = np.asarray(x).reshape(2, 3)
    return np.array([np.linalg.norm(x[0] - x[1]) - L])


def bone_graph(L: float):
    graph = gtsam.NonlinearFactorGraph()
    assert add_bone_factors(graph, np.ones((1, 2), bool), np.array([[0, 1]]), np.array([L]), NOISE) == 1
    return graph


@pytest.mark.parametrize("L", [0.2, 0.3])  # shorter and longer than the distance (0.28 m)
def test_bone_residual_matches_distance_minus_length(L):
    graph = bone_graph(L)
    values = values_of({0: XA, 1: XB})
    r = bone_residual(np.r_[XA, XB], L)
    np.testing.assert_allclose(graph.at(0).unwhitenedError(values), r, atol=1e-12)  # range - length
    assert graph.error(values) == pytest.approx(0.5 * (r[0] / NOISE.bone_sigma_m) ** 2, rel=1e-12)


def test_bone_linearization_matches_finite_differences():
    L = 0.3
    lin = bone_graph(L).linearize(values_of({0: XA, 1: XB})).at(0)
    A, b = lin.jacobian()
    assert list(lin.keys()) == [0, 1]
    J_num = numeric_jacobian(lambda x: bone_residual(x, L), np.r_[XA, XB])
    np.testing.assert_allclose(A, J_num / NOISE.bone_sigma_m, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(b, -bone_residual(np.r_[XA, XB], L) / NOISE.bone_sigma_m, rtol=1e-9)


def test_bone_noise_is_constant_and_needs_both_joints():
    T, J = 4, 3
    present = np.ones((T, J), bool)
    present[1, 1] = False
    present[2, 2] = False
    bones = np.array([[0, 1], [1, 2], [0, 2]])
    lengths = np.array([0.3, np.nan, 0.5])  # bone 1: never seen whole, no factor
    graph = gtsam.NonlinearFactorGraph()
    n = add_bone_factors(graph, present, bones, lengths, NOISE)
    got = {tuple(graph.at(i).keys()) for i in range(graph.size())}
    want = {(joint_key(t, a, J), joint_key(t, b, J)) for (a, b), L in zip(bones, lengths) if np.isfinite(L)
            for t in range(T) if present[t, a] and present[t, b]}
    assert n == graph.size() == 6 and got == want
    for i in range(graph.size()):
        np.testing.assert_array_equal(graph.at(i).noiseModel().sigmas(), [NOISE.bone_sigma_m])


def test_bone_jacobian_is_nan_at_coincident_joints():
    A, _ = bone_graph(0.3).linearize(values_of({0: XA, 1: XA})).at(0).jacobian()
    assert np.all(np.isnan(A))


# ---------------------------------------------------------------------------------------------
# prior

P = np.array([1.0, 2.0, 0.9])
XP = np.array([1.004, 1.99, 0.93])


def prior_graph():
    graph = gtsam.NonlinearFactorGraph()
    assert add_prior_factors(graph, P.reshape(1, 1, 3), np.ones((1, 1), bool), NOISE) == 1
    return graph


def test_prior_residual_matches_offset():
    graph = prior_graph()
    values = values_of({0: XP})
    np.testing.assert_allclose(graph.at(0).unwhitenedError(values), XP - P, atol=1e-12)
    assert graph.error(values) == pytest.approx(0.5 * np.sum(((XP - P) / NOISE.prior_sigma_m) ** 2), rel=1e-12)


def test_prior_linearization_matches_finite_differences():
    A, b = prior_graph().linearize(values_of({0: XP})).at(0).jacobian()
    J_num = numeric_jacobian(lambda x: x - P, XP)
    np.testing.assert_allclose(A, J_num / NOISE.prior_sigma_m, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(b, -(XP - P) / NOISE.prior_sigma_m, rtol=1e-9)


def test_prior_noise_is_constant_and_follows_where():
    T, J = 3, 4
    rng = np.random.default_rng(0)
    points = rng.normal(size=(T, J, 3))
    where = rng.random((T, J)) < 0.5
    graph = gtsam.NonlinearFactorGraph()
    n = add_prior_factors(graph, points, where, NOISE)
    assert n == graph.size() == where.sum()
    assert {graph.at(i).keys()[0] for i in range(n)} == {joint_key(t, j, J) for t, j in zip(*np.nonzero(where))}
    for i in range(n):
        f = graph.at(i)
        t, j = divmod(f.keys()[0], J)
        np.testing.assert_array_equal(f.prior(), points[t, j])
        np.testing.assert_array_equal(f.noiseModel().sigmas(), [NOISE.prior_sigma_m] * 3)


# ---------------------------------------------------------------------------------------------
# the catalogue

BUILDERS = {name: getattr(factors, f"add_{name}_factors") for name in FAMILIES}
DEFAULT_LINE = re.compile(r"^(?:- )?Default: (\w+) = (\S+)\s*$", re.M)


def page(name: str) -> str:
    return (CATALOGUE / f"{name}.md").read_text(encoding="utf-8")


def promised_sections() -> list[str]:
    """The sections the README's "Page layout" promises (its numbered, bold items)."""
    text = page("README")
    layout = text.split("## Page layout", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"^\d+\. \*\*(.+?)\*\*", layout, re.M)


def section(text: str, heading: str) -> str:
    return text.split(f"\n## {heading}\n", 1)[1].split("\n## ", 1)[0]


def same_value(quoted: str, default) -> bool:
    if isinstance(default, bool):
        return quoted == str(default)
    if isinstance(default, (int, float)):
        return float(quoted) == float(default)
    return quoted == str(default)


def test_every_family_has_a_page_and_the_index_links_it():
    readme = page("README")
    for name in FAMILIES:
        assert (CATALOGUE / f"{name}.md").is_file(), f"factors/{name}.md missing"
        assert f"({name}.md)" in readme, f"factors/README.md does not link {name}.md"
    assert set(FAMILIES) == set(BUILDERS)


def test_pages_have_the_promised_sections():
    promised = promised_sections()
    assert promised == ["Residual", "Variables", "Units", "Noise", "Robust kernel", "GTSAM class",
                        "When it is added", "Pitfalls", "Test"]
    for name in FAMILIES:
        headings = re.findall(r"^## (.+?)\s*$", page(name), re.M)
        assert headings == promised, f"factors/{name}.md has sections {headings}"
        for heading in promised:
            assert section(page(name), heading).strip(), f"factors/{name}.md: section {heading!r} is empty"


def noise_fields_read(builder) -> set[str]:
    """The FactorNoise fields a builder reads: ``noise.<name>`` in its source and in the source of
    the ``skeletrack.factors`` functions it calls, with a property replaced by the fields it reads."""
    fields = {f.name for f in dataclasses.fields(FactorNoise)}
    helpers = {n: f for n, f in inspect.getmembers(factors, inspect.isfunction) if f.__module__ == factors.__name__}
    sources, todo = set(), [builder.__name__]
    while todo:
        fname = todo.pop()
        if fname in sources:
            continue
        sources.add(fname)
        src = inspect.getsource(helpers[fname])
        todo += [n for n in helpers if n != fname and re.search(rf"\b{n}\(", src)]
    names = set()
    for fname in sources:
        names |= set(re.findall(r"\bnoise\.(\w+)", inspect.getsource(helpers[fname])))
    out = set()
    for n in names:
        attr = inspect.getattr_static(FactorNoise, n, None)
        if isinstance(attr, property):
            out |= set(re.findall(r"\bself\.(\w+)", inspect.getsource(attr.fget)))
        else:
            out.add(n)
    assert out <= fields, f"{builder.__name__} reads {sorted(out - fields)}, which are no FactorNoise fields"
    return out


def test_noise_fields_read_follows_helpers_and_properties():
    assert noise_fields_read(add_reprojection_factors) == {
        "reprojection_sigma_m", "reprojection_min_px", "min_confidence", "kernel", "kernel_k"}
    assert noise_fields_read(add_bone_factors) == {"bone_sigma_m"}


def test_kernel_defaults_quoted_equal_kernel_default_k():
    quoted = dict(re.findall(r"^- Default k: (\w+) = (\S+)\s*$", page("reprojection"), re.M))
    assert quoted.keys() == factors.KERNEL_DEFAULT_K.keys()
    for kernel, value in quoted.items():
        assert float(value) == factors.KERNEL_DEFAULT_K[kernel], f"factors/reprojection.md: {kernel} k = {value}"


def test_quoted_defaults_equal_factor_noise():
    defaults = {f.name: f.default for f in dataclasses.fields(FactorNoise)}
    quoted_anywhere = set()
    for name in FAMILIES:
        quoted = dict(DEFAULT_LINE.findall(page(name)))
        for field, value in quoted.items():
            assert field in defaults, f"factors/{name}.md quotes {field}, which FactorNoise does not have"
            assert same_value(value, defaults[field]), (
                f"factors/{name}.md quotes {field} = {value}; FactorNoise() has {defaults[field]!r}")
        # A page quotes exactly the noise fields its builder reads.
        used = noise_fields_read(BUILDERS[name])
        assert set(quoted) == used, f"factors/{name}.md quotes {sorted(quoted)}; its builder reads {sorted(used)}"
        quoted_anywhere |= set(quoted)
    assert quoted_anywhere == set(defaults), f"FactorNoise fields not catalogued: {set(defaults) - quoted_anywhere}"


def test_readme_quoted_defaults_equal_refinement_params():
    fields = dataclasses.fields(RefinementParams)
    deprecated = {f.name: f.metadata["deprecated"] for f in fields if "deprecated" in f.metadata}
    defaults = {f.name: f.default for f in fields if f.default is not dataclasses.MISSING and f.name not in deprecated}
    quoted = dict(DEFAULT_LINE.findall(page("README")))
    assert {"max_iterations", "first_pass_iterations", "relative_error_tol", "absolute_error_tol",
            "window_frames", "overlap_frames"} <= set(quoted)
    for field, value in quoted.items():
        assert field not in deprecated, (
            f"factors/README.md quotes the deprecated RefinementParams.{field}: it is {deprecated[field]} now")
        assert field in defaults, f"factors/README.md quotes {field}, which RefinementParams does not have"
        assert same_value(value, defaults[field]), (
            f"factors/README.md quotes {field} = {value}; RefinementParams() has {defaults[field]!r}")


def test_pages_name_the_gtsam_class_the_builder_uses():
    for name in FAMILIES:
        classes = re.findall(r"^Class: gtsam\.(\w+)\s*$", page(name), re.M)
        assert len(classes) == 1, f"factors/{name}.md needs one 'Class: gtsam.<name>' line"
        assert f"gtsam.{classes[0]}(" in inspect.getsource(BUILDERS[name])


def refinement_source() -> str:
    """The source of every module of the skeletrack.refinement package."""
    modules = [importlib.import_module(m.name)
               for m in pkgutil.iter_modules(refinement.__path__, refinement.__name__ + ".")]
    assert modules, "skeletrack.refinement is no package"
    return "\n".join(inspect.getsource(m) for m in [refinement, *modules])


def test_pages_say_whether_refine_track_uses_the_family():
    source = refinement_source()
    for name in FAMILIES:
        said = re.findall(r"^Used by refine_track: (yes|no)\s*$", page(name), re.M)
        assert len(said) == 1, f"factors/{name}.md needs one 'Used by refine_track: yes|no' line"
        called = re.search(rf"\b{BUILDERS[name].__name__}\(", source) is not None
        assert (said[0] == "yes") == called, (
            f"factors/{name}.md says used: {said[0]}; skeletrack.refinement calls it: {called}")


def test_pages_cite_existing_tests():
    here = {n for n, f in globals().items() if n.startswith("test_") and callable(f)}
    here |= {node.name for node in ast.parse(REFINEMENT_TESTS.read_text(encoding="utf-8")).body
             if isinstance(node, ast.FunctionDef) and node.name.startswith("test_")}
    for name in FAMILIES:
        cited = set(re.findall(r"`(test_\w+)`", section(page(name), "Test")))
        assert cited, f"factors/{name}.md cites no test"
        assert cited <= here, f"factors/{name}.md cites missing tests {sorted(cited - here)}"
    cited = set(re.findall(r"`(test_\w+)`", page("README")))
    assert cited <= here, f"factors/README.md cites missing tests {sorted(cited - here)}"
