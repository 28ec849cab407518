"""The factor families of the self-calibration graph (skeletrack.selfcal.bundle) against hand
computations, and their pages in ``factors/``.

Per family: the residual against numpy at a chosen point, and the linearisation (``graph.linearize``:
whitened A and b) against central differences of the hand residual, the camera perturbed through
GTSAM's own ``retract`` (so that the tangent space is GTSAM's). Then the catalogue: every family
has a page with the promised sections, names the GTSAM class its builder constructs, and cites
tests of this file.
"""

from __future__ import annotations

import inspect
import re
from pathlib import Path

import gtsam
import numpy as np
import pytest

from skeletrack.camera import Camera, Rig
from skeletrack.selfcal import bundle
from skeletrack.selfcal.bundle import (
    SELFCAL_FAMILIES,
    add_camera_prior_factors,
    add_camera_reprojection_factors,
    add_focal_prior_factors,
    calibration_key,
    focal_calibration,
    gtsam_pose,
    pose_key,
    square_calibration,
    square_pixels,
)

CATALOGUE = Path(__file__).resolve().parents[1] / "factors"
K = np.array([[1100.0, 0.7, 950.0], [0.0, 1050.0, 530.0], [0.0, 0.0, 1.0]])
R = gtsam.Rot3.RzRyRx(0.1, -0.2, 0.3).matrix()
T = np.array([0.2, -0.1, 4.0])
CAM = Camera("c", K, R, T)
X0 = np.array([0.3, -0.2, 0.5])
SIGMA = 2.0


def hand_projection(pose: gtsam.Pose3, X: np.ndarray, f: float, k1: float = 0.0, k2: float = 0.0) -> np.ndarray:
    """Square-pixel projection, OpenCV's convention: f g (R X + t) / z + principal point, with
    Cal3Bundler's radial factor g = 1 + k1 r^2 + k2 r^4 (held at 1 by the focal prior)."""
    Rwc, C = np.asarray(pose.rotation().matrix()), np.asarray(pose.translation())
    xc = Rwc.T @ (X - C)
    x, y = xc[0] / xc[2], xc[1] / xc[2]
    r2 = x * x + y * y
    g = 1.0 + k1 * r2 + k2 * r2 * r2
    return np.array([K[0, 2] + f * g * x, K[1, 2] + f * g * y])


def numeric(f, n: int, eps: float = 1e-6) -> np.ndarray:
    cols = []
    for i in range(n):
        e = np.zeros(n)
        e[i] = eps
        cols.append((np.asarray(f(e)) - np.asarray(f(-e))) / (2 * eps))
    return np.stack(cols, axis=-1)


def _radial(cal: gtsam.Cal3Bundler) -> tuple[float, float]:
    return float(cal.k1()), float(cal.k2())


def reprojection_graph(z: np.ndarray, free: bool) -> gtsam.NonlinearFactorGraph:
    graph = gtsam.NonlinearFactorGraph()
    n = add_camera_reprojection_factors(graph, z.reshape(1, 1, 1, 2), np.full((1, 1, 1), SIGMA),
                                        np.ones((1, 1, 1), bool), np.array([[0]]), [square_calibration(K)],
                                        np.array([free]), huber_k=1.345)
    assert n == 1 == graph.size()
    return graph


def values_at(pose: gtsam.Pose3, X: np.ndarray, f: float | None = None) -> gtsam.Values:
    v = gtsam.Values()
    v.insert(pose_key(0), pose)
    v.insertPoint3(0, X)
    if f is not None:
        v.insert(calibration_key(0), focal_calibration(K, f))
    return v


def test_square_pixels_give_the_same_rays():
    uv = np.array([[[[1200.0, 300.0]]]])
    sq = square_pixels(Rig([CAM]), uv)[0, 0, 0]
    x = np.linalg.solve(K, [uv[0, 0, 0, 0], uv[0, 0, 0, 1], 1.0])
    np.testing.assert_allclose(sq, [K[0, 2] + K[0, 0] * x[0], K[1, 2] + K[0, 0] * x[1]], rtol=1e-12)


@pytest.mark.parametrize("free", [False, True])
def test_camera_reprojection_residual_matches_hand_projection(free):
    pose = gtsam_pose(CAM)
    z = hand_projection(pose, X0, K[0, 0]) + np.array([1.0, -0.5])
    graph = reprojection_graph(z, free)
    values = values_at(pose, X0, K[0, 0] if free else None)
    r = hand_projection(pose, X0, K[0, 0]) - z
    assert graph.error(values) == pytest.approx(0.5 * np.sum((r / SIGMA) ** 2), rel=1e-9)  # inside Huber's zone
    name = "GeneralSFMFactor2Cal3Bundler" if free else "GenericProjectionFactorCal3_S2"
    assert type(graph.at(0)).__name__ == name


@pytest.mark.parametrize("free", [False, True])
def test_camera_reprojection_linearization_matches_finite_differences(free):
    pose, f = gtsam_pose(CAM), K[0, 0] * 1.01
    z = hand_projection(pose, X0, f) + np.array([0.8, 0.6])
    graph = reprojection_graph(z, free)
    values = values_at(pose, X0, f if free else None)
    lin = graph.linearize(values).at(0)
    A, b = lin.jacobian()
    f_fixed = f if free else K[0, 0]
    J_pose = numeric(lambda d: hand_projection(pose.retract(d), X0, f_fixed) - z, 6)
    J_point = numeric(lambda d: hand_projection(pose, X0 + d, f_fixed) - z, 3)
    blocks = {pose_key(0): J_pose, 0: J_point}
    if free:
        cal = focal_calibration(K, f)
        blocks[calibration_key(0)] = numeric(
            lambda d: hand_projection(pose, X0, *np.asarray(cal.retract(d).vector())[[0]], *_radial(cal.retract(d))) - z,
            3)
    expected = [blocks[key] for key in lin.keys()]
    r = hand_projection(pose, X0, f_fixed) - z
    assert np.linalg.norm(r / SIGMA) < 1.345  # Huber's weight is 1 here
    np.testing.assert_allclose(A, np.hstack(expected) / SIGMA, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(b, -r / SIGMA, rtol=1e-9, atol=1e-9)


def test_camera_reprojection_is_huber_beyond_k():
    pose = gtsam_pose(CAM)
    z = hand_projection(pose, X0, K[0, 0]) + np.array([30.0, 0.0])  # 15 sigmas
    graph = reprojection_graph(z, False)
    u = 30.0 / SIGMA
    assert graph.error(values_at(pose, X0)) == pytest.approx(1.345 * (u - 1.345 / 2), rel=1e-9)


def test_camera_prior_residual_and_linearization():
    rig = Rig([CAM])
    graph = gtsam.NonlinearFactorGraph()
    assert add_camera_prior_factors(graph, rig, np.array([0.1]), np.array([0.5])) == 1
    prior = gtsam_pose(CAM)
    delta = np.array([0.01, -0.02, 0.015, 0.05, 0.1, -0.07])
    x = prior.retract(delta)
    v = gtsam.Values()
    v.insert(pose_key(0), x)
    sig = np.array([0.1] * 3 + [0.5] * 3)
    r = gtsam.Pose3.Logmap(prior.between(x))
    assert graph.error(v) == pytest.approx(0.5 * np.sum((r / sig) ** 2), rel=1e-9)
    A, b = graph.linearize(v).at(0).jacobian()
    J = numeric(lambda d: gtsam.Pose3.Logmap(prior.between(x.retract(d))), 6)
    np.testing.assert_allclose(A, J / sig[:, None], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(b, -r / sig, rtol=1e-9, atol=1e-12)


def test_focal_prior_residual_and_linearization():
    rig = Rig([CAM])
    graph = gtsam.NonlinearFactorGraph()
    assert add_focal_prior_factors(graph, rig, np.array([0.1]), np.array([False])) == 0
    assert add_focal_prior_factors(graph, rig, np.array([0.1]), np.array([True])) == 1
    start = focal_calibration(K)
    x = focal_calibration(K, K[0, 0] * 1.03)
    v = gtsam.Values()
    v.insert(calibration_key(0), x)
    sig = np.array([0.1 * K[0, 0], bundle.ZERO_RADIAL_SIGMA, bundle.ZERO_RADIAL_SIGMA])
    r = np.array([0.03 * K[0, 0], 0.0, 0.0])
    assert graph.error(v) == pytest.approx(0.5 * np.sum((r / sig) ** 2), rel=1e-9)
    A, b = graph.linearize(v).at(0).jacobian()
    J = numeric(lambda d: start.localCoordinates(x.retract(d)), 3)
    np.testing.assert_allclose(A, J / sig[:, None], rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(b, -r / sig, rtol=1e-9, atol=1e-9)


def test_camera_from_gtsam_scales_the_whole_focal_block():
    pose = gtsam_pose(CAM)
    out = bundle.camera_from_gtsam(CAM, pose, K[0, 0] * 1.02)
    np.testing.assert_allclose(out.K[:2, :2], K[:2, :2] * 1.02)
    np.testing.assert_allclose(out.K[:2, 2], K[:2, 2])
    np.testing.assert_allclose(out.R, CAM.R, atol=1e-12)
    np.testing.assert_allclose(out.t, CAM.t, atol=1e-12)


# ----- the catalogue -----------------------------------------------------------------------------

BUILDERS = {name: getattr(bundle, f"add_{name}_factors") for name in SELFCAL_FAMILIES}


def page(name: str) -> str:
    return (CATALOGUE / f"{name}.md").read_text(encoding="utf-8")


def promised_sections() -> list[str]:
    layout = page("README").split("## Page layout", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"^\d+\. \*\*(.+?)\*\*", layout, re.M)


def test_every_selfcal_family_has_a_page_with_the_promised_sections():
    readme = page("README")
    for name in SELFCAL_FAMILIES:
        assert f"({name}.md)" in readme, f"factors/README.md does not link {name}.md"
        headings = re.findall(r"^## (.+?)\s*$", page(name), re.M)
        assert headings == promised_sections(), f"factors/{name}.md has sections {headings}"


def test_selfcal_pages_name_the_gtsam_classes_their_builders_use():
    for name in SELFCAL_FAMILIES:
        classes = re.findall(r"^Class: gtsam\.(\w+)\s*$", page(name), re.M)
        assert classes, f"factors/{name}.md needs a 'Class: gtsam.<name>' line"
        for cls in classes:
            assert f"gtsam.{cls}(" in inspect.getsource(BUILDERS[name]), f"{name}: {cls} not constructed"


def test_selfcal_pages_cite_existing_tests():
    here = {n for n, f in globals().items() if n.startswith("test_") and callable(f)}
    for name in SELFCAL_FAMILIES:
        test = page(name).split("\n## Test\n", 1)[1]
        cited = set(re.findall(r"`(test_\w+)`", test))
        assert cited and cited <= here, f"factors/{name}.md cites {sorted(cited - here)} (missing) or none"


RING_K = np.array([[1100.0, 0.0, 950.0], [0.0, 1100.0, 530.0], [0.0, 0.0, 1.0]])


def ring_rig(degrees) -> Rig:
    """Cameras 5 m round the origin at 2 m height, at the given angles, looking at (0, 0, 1)."""
    cams = []
    for i, a in enumerate(np.deg2rad(degrees)):
        eye = gtsam.Point3(5.0 * np.cos(a), 5.0 * np.sin(a), 2.0)
        pose = gtsam.PinholeCameraCal3_S2.Lookat(eye, gtsam.Point3(0, 0, 1), gtsam.Point3(0, 0, 1),
                                                 gtsam.Cal3_S2(1100.0, 1100.0, 0.0, 950.0, 530.0)).pose()
        Rcw = np.asarray(pose.rotation().matrix()).T
        cams.append(Camera(f"c{i}", RING_K, Rcw, -Rcw @ np.asarray(eye)))
    return Rig(cams)


def reprojection_data(rig: Rig, X: np.ndarray, seen: np.ndarray):
    """The reprojection factors of the views ``seen`` (1, J, C) of the joints X (J, 3), exact, and
    values at the truth (the joints with a view)."""
    C, J = len(rig), len(X)
    obs = np.stack([cam.project(X) for cam in rig], axis=1)[None]  # (1, J, C, 2)
    graph = gtsam.NonlinearFactorGraph()
    add_camera_reprojection_factors(graph, obs, np.full((1, J, C), 2.0), seen, np.arange(J).reshape(1, J),
                                    [square_calibration(RING_K)] * C, np.zeros(C, bool), huber_k=1.345)
    values = gtsam.Values()
    for c, cam in enumerate(rig):
        values.insert(pose_key(c), gtsam_pose(cam))
    joints = np.flatnonzero(seen[0].any(axis=1))
    for k in joints.tolist():
        values.insertPoint3(k, X[k])
    return graph, values, joints


def test_gauge_free_std_survives_a_joint_one_view_cannot_fix():
    # Three cameras round 20 joints, and one more joint seen by one camera only: eliminating it
    # from the data factors alone is indeterminate (GTSAM raises), the weak joint priors mend it.
    rig = ring_rig([0.0, 110.0, 230.0])
    X = np.random.default_rng(0).uniform([-0.5, -0.5, 0.2], [0.5, 0.5, 1.8], (21, 3))

    seen = np.ones((1, 21, 3), bool)
    seen[0, 20, 1:] = False
    graph, values, joints = reprojection_data(rig, X, seen)
    order = gtsam.Ordering()
    for k in joints.tolist():
        order.push_back(k)
    with pytest.raises(RuntimeError, match="ndetermina"):
        graph.linearize(values).eliminatePartialSequential(order)
    std = bundle.gauge_free_std(graph, values, rig, np.zeros(3, bool), joints)
    assert np.all(np.isfinite(std["rotation_deg"])) and np.all(np.isfinite(std["centre_m"]))
    # The same joints without the lone one: the weak priors change nothing measurable.
    seen[0, 20] = False
    graph, values, joints = reprojection_data(rig, X, seen)
    ref = bundle.gauge_free_std(graph, values, rig, np.zeros(3, bool), joints)
    np.testing.assert_allclose(std["centre_m"], ref["centre_m"], rtol=1e-3)
    np.testing.assert_allclose(std["rotation_deg"], ref["rotation_deg"], rtol=1e-3)


def test_camera_components_rank_the_parts_of_a_split_rig():
    linked = np.zeros((6, 6), bool)
    for a, b in ((0, 4), (1, 2), (2, 5), (1, 1)):
        linked[a, b] = True
    # {1, 2, 5} the most cameras, then {0, 4}; camera 3 has no view.
    np.testing.assert_array_equal(bundle.camera_components(linked), [1, 0, 0, -1, 1, 0])
    np.testing.assert_array_equal(bundle.camera_components(np.ones((3, 3), bool)), [0, 0, 0])
    seen = np.zeros((2, 4, 3), bool)  # (person-frames, joints, cameras)
    seen[0, 0, [0, 1]] = True
    seen[1, 3, 2] = True
    np.testing.assert_array_equal(bundle.shared_views(seen), [0, 0, 1])


def test_gauge_free_std_of_a_split_rig():
    # Five cameras: c0-c2 see 20 joints, c3 and c4 20 others; no joint links the two parts, so the
    # pose of c3 and c4 relative to the others is unobservable (before, a pseudo-inverse gave it
    # a std of a few cm), while c0-c2 keep the std they have on their own.
    rig = ring_rig([0.0, 70.0, 140.0, 210.0, 280.0])
    X = np.random.default_rng(1).uniform([-0.5, -0.5, 0.2], [0.5, 0.5, 1.8], (40, 3))
    seen = np.zeros((1, 40, 5), bool)
    seen[0, :20, :3] = True
    seen[0, 20:, 3:] = True
    graph, values, joints = reprojection_data(rig, X, seen)
    std = bundle.gauge_free_std(graph, values, rig, np.zeros(5, bool), joints)
    np.testing.assert_array_equal(std["component"], [0, 0, 0, 1, 1])
    assert np.all(np.isinf(std["rotation_deg"][3:])) and np.all(np.isinf(std["centre_m"][3:]))
    part = rig.subset(["c0", "c1", "c2"])
    graph, values, joints = reprojection_data(part, X[:20], np.ones((1, 20, 3), bool))
    alone = bundle.gauge_free_std(graph, values, part, np.zeros(3, bool), joints)
    np.testing.assert_allclose(std["rotation_deg"][:3], alone["rotation_deg"], rtol=1e-6)
    np.testing.assert_allclose(std["centre_m"][:3], alone["centre_m"], rtol=1e-6)
    assert np.all(std["centre_m"][:3] < 0.1)  # finite: 4-6 cm from 20 joints at 2 px


def test_cheirality_messages_leave_stdout_for_the_log(capfd, caplog):
    # A free-focal reprojection factor evaluated at a joint behind its camera: GTSAM prints a
    # CheiralityException line to C++'s stdout, which the context keeps off the terminal.
    graph = gtsam.NonlinearFactorGraph()
    model = gtsam.noiseModel.Isotropic.Sigma(2, 1.0)
    graph.add(gtsam.GeneralSFMFactor2Cal3Bundler(np.array([10.0, 20.0]), model, pose_key(0), 7, calibration_key(0)))
    values = gtsam.Values()
    values.insert(pose_key(0), gtsam.Pose3())
    values.insert(calibration_key(0), gtsam.Cal3Bundler(1000.0, 0.0, 0.0, 0.0, 0.0))
    values.insertPoint3(7, np.array([0.0, 0.0, -3.0]))  # behind the camera
    graph.error(values)
    assert "CheiralityException" in capfd.readouterr().out  # what GTSAM does unguarded
    with caplog.at_level("DEBUG", logger="skeletrack.selfcal.bundle"):
        with bundle.cheirality_to_log():
            graph.error(values)
            print("other output", flush=True)
    out = capfd.readouterr().out
    assert "CheiralityException" not in out and "other output" in out  # the rest is passed on
    assert any("behind their camera" in r.getMessage() for r in caplog.records)
