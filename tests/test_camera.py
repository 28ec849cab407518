import cv2
import numpy as np
import pytest

from skeletrack.camera import Camera, Rig, check_rotation

R = cv2.Rodrigues(np.array([0.3, -0.5, 2.0]))[0]
T = np.array([0.2, 1.0, 6.0])
K = np.array([[1000.0, 0.5, 500], [0, 1100, 400], [0, 0, 1]])


def points(n=300, seed=0):
    return np.random.default_rng(seed).normal(size=(n, 3))


@pytest.mark.parametrize("dist", [[], [-0.2, 0.05, 0.001, -0.002], [-0.2, 0.05, 0.001, -0.002, -0.02],
                                  [-0.3, 0.1, 0.001, 0.001, -0.02, 0.01, 0.001, 0.0]])
def test_project_matches_opencv_and_undistortion_round_trips(dist):
    cam = Camera("a", K * [[1, 0, 1], [1, 1, 1], [1, 1, 1]], R, T, dist=dist)  # no skew: OpenCV ignores it
    X = points()
    uv = cam.project(X)
    want = cv2.projectPoints(X, cv2.Rodrigues(R)[0], T, cam.K, cam.dist if len(dist) else None)[0].reshape(-1, 2)
    np.testing.assert_allclose(uv, want, atol=1e-8)
    Xc = cam.to_camera(X)
    ok = np.abs(Xc[:, :2] / Xc[:, 2:]).max(axis=1) < 0.6
    np.testing.assert_allclose(cam.normalize(uv)[ok], (Xc[:, :2] / Xc[:, 2:])[ok], atol=1e-9)


def test_fisheye_matches_opencv():
    cam = Camera("f", K * [[1, 0, 1], [1, 1, 1], [1, 1, 1]], R, T, dist=[0.1, -0.05, 0.01, -0.002], fisheye=True)
    X = points()
    uv = cam.project(X)
    want = cv2.fisheye.projectPoints(X.reshape(-1, 1, 3), cv2.Rodrigues(R)[0], T, cam.K, cam.dist)[0].reshape(-1, 2)
    np.testing.assert_allclose(uv, want, atol=1e-8)


def test_skewed_intrinsics_round_trip_and_rays():
    cam = Camera("s", K, R, T, dist=[-0.1, 0.01, 0, 0, 0])
    X = points()
    uv = cam.project(X)
    d = cam.rays(uv)
    v = X - cam.center
    np.testing.assert_allclose(np.linalg.norm(np.cross(d, v / np.linalg.norm(v, axis=1, keepdims=True)), axis=1), 0,
                               atol=1e-8)


def test_projection_matrix_decomposes_back():
    cam = Camera("a", K, R, T)
    for scale in (1.0, -3.0, 0.01):
        back = Camera.from_projection("b", cam.P * scale)
        np.testing.assert_allclose(back.K, cam.K, atol=1e-9)
        np.testing.assert_allclose(back.R, cam.R, atol=1e-12)
        np.testing.assert_allclose(back.t, cam.t, atol=1e-9)


def test_points_behind_the_camera_project_to_nan():
    cam = Camera("a", K, np.eye(3), [0, 0, 0])
    uv = cam.project(np.array([[0, 0, -1.0], [0, 0, 2.0]]))
    assert np.all(np.isnan(uv[0])) and np.all(np.isfinite(uv[1]))


def test_bad_cameras_are_rejected():
    with pytest.raises(ValueError, match="singular|non-positive"):
        Camera("a", np.diag([0.0, 1000, 1]), np.eye(3), np.zeros(3))
    with pytest.raises(ValueError, match="not a rotation"):
        Camera("a", K, np.diag([1.0, 1.0, 2.0]), np.zeros(3))
    with pytest.raises(ValueError, match="distortion"):
        Camera("a", K, np.eye(3), np.zeros(3), dist=[0.1, 0.2, 0.3])
    with pytest.raises(ValueError, match="finite"):
        Camera("a", K, np.eye(3), [np.nan, 0, 0])
    with pytest.raises(ValueError, match="unique"):
        Rig([Camera("a", K, np.eye(3), np.zeros(3)), Camera("a", K, np.eye(3), np.zeros(3))])
    assert check_rotation(R + 1e-5).shape == (3, 3)  # nearly orthonormal: repaired


def test_rig_access():
    rig = Rig([Camera(n, K, R, T) for n in ("a", "b")])
    assert rig["b"].name == "b" and rig.index("b") == 1 and rig.names == ("a", "b")
    assert rig.projections.shape == (2, 3, 4) and rig.project(points(5)).shape == (2, 5, 2)
    with pytest.raises(KeyError, match="no camera named 'c'"):
        rig["c"]


def test_rig_normalize_equals_each_cameras_own():
    """The rig-wide undistortion (one batch for the frame's poses) gives each camera's own values,
    NaN rows included, for plain, distorted, skewed and fisheye cameras."""
    cams = [Camera("plain", K, R, T), Camera("dist", K * [[1, 0, 1], [1, 1, 1], [1, 1, 1]], R, T, dist=[-0.2, 0.05, 0.001, -0.002]),
            Camera("skew", K, R, T, dist=[-0.1, 0.01, 0, 0, 0]),
            Camera("fish", K * [[1, 0, 1], [1, 1, 1], [1, 1, 1]], R, T, dist=[0.1, -0.05, 0.01, -0.002], fisheye=True)]
    rig = Rig(cams)
    rng = np.random.default_rng(3)
    cam = rng.integers(0, len(cams), 30)
    uv = np.stack([cams[c].project(points(7, seed=i)) for i, c in enumerate(cam)])  # (30, 7, 2)
    uv[rng.random((30, 7)) < 0.2] = np.nan
    got = rig.normalize(uv, cam)
    want = np.stack([cams[c].normalize(uv[i]) for i, c in enumerate(cam)])
    np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    assert np.isnan(want).any() and rig.normalize(np.zeros((0, 7, 2)), np.zeros(0, int)).shape == (0, 7, 2)
    odd = np.array([[[np.inf, 300.0], [300.0, np.nan], [300.0, 200.0]]])
    np.testing.assert_array_equal(np.isnan(rig.normalize(odd, [1])), np.isnan(cams[1].normalize(odd[0]))[None])
