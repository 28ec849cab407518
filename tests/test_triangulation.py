import numpy as np
import pytest

from skeletrack.skeleton import get_skeleton
from skeletrack.structures import JointStatus
from skeletrack.triangulation import (
    TriangulationParams,
    reject_bone_outliers,
    solve3,
    triangulate_poses,
    triangulate_rays,
)

from helpers import look_at, place, project_all, ring_rig
from skeletrack.camera import Rig

SK = get_skeleton("body25")


def person(x=0.3, y=-0.2, heading=0.7):
    return place(SK.reference_pose(), x, y, heading)


def test_solve3_matches_numpy_and_flags_singular():
    rng = np.random.default_rng(0)
    M = rng.normal(size=(50, 3, 3))
    b = rng.normal(size=(50, 3))
    np.testing.assert_allclose(solve3(M, b), np.linalg.solve(M, b[..., None])[..., 0], rtol=1e-9, atol=1e-9)
    sing = np.array([[1.0, 2, 3], [2, 4, 6], [0, 1, 1]])
    assert np.all(np.isnan(solve3(sing, np.ones(3))))


def test_exact_recovery_without_noise():
    rig = ring_rig(5)
    X = person()
    poses = dict(enumerate(p[0] for p in project_all(rig, [X])))
    out = triangulate_poses(rig, SK, poses)
    assert np.all(out.status == JointStatus.OK)
    np.testing.assert_allclose(out.points, X, atol=1e-9)


def test_noise_gives_small_error_and_pixel_weighting():
    rig = ring_rig(5)
    X = person()
    errs = []
    for seed in range(5):
        poses = dict(enumerate(p[0] for p in project_all(rig, [X], rng=seed, noise_px=2.0)))
        out = triangulate_poses(rig, SK, poses)
        errs.append(np.nanmean(np.linalg.norm(out.points - X, axis=1)))
    # 2 px at ~5 m with f = 1000 px is ~1 cm per view; five views average it down.
    assert np.mean(errs) < 0.01


def test_ransac_rejects_outlier_views():
    rig = ring_rig(5)
    X = person()
    kp = [p[0] for p in project_all(rig, [X], rng=1, noise_px=1.0)]
    kp[0][4, :2] += 150.0  # right wrist wrong in two of five views
    kp[3][4, :2] -= 90.0
    out = triangulate_poses(rig, SK, dict(enumerate(kp)))
    assert out.status[4] == JointStatus.OK
    assert np.linalg.norm(out.points[4] - X[4]) < 0.02
    assert out.inliers[4].tolist() == [False, True, True, False, True]
    # Without RANSAC (plain weighted least squares) the wrist is pulled away.
    plain = triangulate_poses(rig, SK, dict(enumerate(kp)), TriangulationParams(ransac=False, reject_bones=False))
    assert plain.status[4] == JointStatus.OK
    assert np.linalg.norm(plain.points[4] - X[4]) > 0.05


def test_status_codes_for_missing_and_single_views():
    rig = ring_rig(3)
    kp = [p[0] for p in project_all(rig, [person()])]
    kp[0][0, 2] = 0.0
    kp[1][0, 2] = 0.0
    kp[2][0, 2] = 0.0  # nose: nobody
    kp[1][1, 2] = 0.0
    kp[2][1, 2] = 0.0  # neck: one view
    out = triangulate_poses(rig, SK, dict(enumerate(kp)), TriangulationParams(reject_bones=False))
    assert out.status[0] == JointStatus.NOT_DETECTED
    assert out.status[1] == JointStatus.TOO_FEW_VIEWS
    assert np.all(np.isnan(out.points[:2]))


def test_degenerate_near_parallel_rays_give_status_not_wild_point():
    # Two cameras 2 cm apart looking at a point 6 m away: rays 0.2 degrees apart.
    rig = Rig([look_at("a", (6.0, 0.0, 1.0)), look_at("b", (6.0, 0.02, 1.0))])
    X = person(0, 0, 0)
    kp = [p[0] for p in project_all(rig, [X])]
    out = triangulate_poses(rig, SK, dict(enumerate(kp)), TriangulationParams(reject_bones=False))
    assert np.all(out.status[np.isfinite(kp[0][:, 0])] == JointStatus.DEGENERATE)
    assert np.all(np.isnan(out.points))


def test_two_views_that_disagree_are_no_consensus():
    rig = ring_rig(4)[:2]  # two cameras 90 degrees apart
    kp = [p[0] for p in project_all(rig, [person()])]
    kp[1][7, 1] += 300.0
    out = triangulate_poses(rig, SK, dict(enumerate(kp)), TriangulationParams(reject_bones=False))
    assert out.status[7] == JointStatus.NO_CONSENSUS


def test_rays_batched_shapes():
    rig = ring_rig(4)
    X = person()
    dirs = np.stack([cam.rays(cam.project(X)) for cam in rig], axis=1)  # (J, C, 3)
    w = np.ones(dirs.shape[:2])
    out = triangulate_rays(rig.centers, dirs, w, rig.focal_px)
    assert out.shape == (25, 3)
    np.testing.assert_allclose(out, X, atol=1e-9)
    w[:, 1:] = 0
    assert np.all(np.isnan(triangulate_rays(rig.centers, dirs, w, rig.focal_px)))


def test_bone_rejection_removes_the_wrong_joint():
    X = person()
    st = np.zeros(25, dtype=np.int8)
    bad = X.copy()
    bad[4] += [0.0, 0.0, 1.5]  # right wrist 1.5 m off: forearm far too long
    pts, status = reject_bone_outliers(bad, st, SK)
    assert status[4] == JointStatus.BONE_LENGTH and np.all(np.isnan(pts[4]))
    assert np.sum(status != 0) == 1
    bad = X.copy()
    bad[3] += [0.0, 0.0, 0.9]  # right elbow off: both its bones implausible
    pts, status = reject_bone_outliers(bad, st, SK)
    assert status[3] == JointStatus.BONE_LENGTH and np.sum(status != 0) == 1


def test_params_are_validated():
    with pytest.raises(ValueError, match="inlier_m"):
        TriangulationParams(inlier_m=0)
    with pytest.raises(ValueError, match="bone_ratio"):
        TriangulationParams(bone_ratio=(2.0, 1.0))


def _msac_reference(dirs, seen, centers, pairs, gate):
    """The NumPy form of the MSAC scoring that ``_ransac.best_inliers`` compiles."""
    from skeletrack.triangulation import _closest_midpoints

    d1, d2 = dirs[:, pairs[:, 0]], dirs[:, pairs[:, 1]]
    Xh = _closest_midpoints(centers[pairs[:, 0]], d1, centers[pairs[:, 1]], d2)
    valid_h = seen[:, pairs[:, 0]] & seen[:, pairs[:, 1]] & np.all(np.isfinite(Xh), axis=-1)
    v = Xh[:, :, None, :] - centers[None, None]                   # (M, H, C, 3)
    along = np.einsum("mhci,mci->mhc", v, np.nan_to_num(dirs))
    front = along > 0
    dist = np.sqrt(np.maximum(np.sum(v * v, -1) - np.where(front, along ** 2, 0.0), 0.0))
    seen_m = seen[:, None, :]
    trunc = np.where(front & (dist < gate), dist ** 2, gate ** 2)
    score = np.where(valid_h, np.where(seen_m, trunc, 0.0).sum(-1), np.inf)
    best = np.argmin(score, axis=1)
    rows = np.arange(len(dirs))
    inl = (seen_m & front & (dist < gate))[rows, best]
    failed = ~np.isfinite(score[rows, best]) | (inl.sum(1) < 2)
    return inl & ~failed[:, None], failed


@pytest.mark.parametrize("seed", range(4))
def test_compiled_msac_matches_its_numpy_form(seed):
    from skeletrack import _ransac
    from skeletrack.triangulation import _view_pairs

    rng = np.random.default_rng(seed)
    C, M = 9, 300
    centers = rng.normal(size=(C, 3)) * 6
    X = rng.normal(size=(M, 3))
    dirs = X[:, None, :] - centers[None]
    dirs += rng.normal(size=dirs.shape) * 0.05 * (rng.random((M, C, 1)) < 0.7)  # noise on most
    dirs[rng.random((M, C)) < 0.2] *= -1                                         # some point away
    dirs /= np.linalg.norm(dirs, axis=-1, keepdims=True)
    seen = rng.random((M, C)) < 0.75
    dirs[1, 2] = dirs[1, 3]                                                      # parallel pair
    pairs = _view_pairs(C, 20)
    got = _ransac.best_inliers(dirs, seen, centers, pairs, 0.1)
    want = _msac_reference(dirs, seen, centers, pairs, 0.1)
    np.testing.assert_array_equal(got[1], want[1])
    np.testing.assert_array_equal(got[0], want[0])
    assert 0 < want[1].sum() < M and want[0].any()


def test_compiled_ray_intersection_matches_triangulate_rays():
    from skeletrack import _ransac
    from skeletrack.triangulation import triangulate_rays

    rng = np.random.default_rng(11)
    C, M = 7, 400
    centers = rng.normal(size=(C, 3)) * 5
    X = rng.normal(size=(M, 3))
    dirs = X[:, None, :] - centers[None] + rng.normal(size=(M, C, 3)) * 0.02
    dirs /= np.linalg.norm(dirs, axis=-1, keepdims=True)
    w = rng.random((M, C)) * (rng.random((M, C)) < 0.6)
    w[0] = 0.0
    w[1, 1:] = 0.0                       # one view: no point
    f = rng.uniform(800, 2000, C)
    for iterations in (0, 2):
        got = _ransac.triangulate_rays(centers, dirs, w, f ** 2, iterations)
        want = triangulate_rays(centers, dirs, w, f, iterations)
        np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
        np.testing.assert_allclose(got[np.isfinite(got)], want[np.isfinite(want)], atol=1e-9)
        assert np.isnan(got[:2]).all() and np.isfinite(got).sum() > 500


def _triangulate_views_reference(dirs, w, centers, focal_px, params):
    """The NumPy statement of what ``_ransac.triangulate_joints`` computes in one pass."""
    from skeletrack.triangulation import _ray_distance, _view_pairs, triangulate_rays

    J, C = w.shape
    seen = (w > 0) & np.all(np.isfinite(dirs), axis=-1)
    w = np.where(seen, w, 0.0)
    nviews = seen.sum(axis=1)
    status = np.full(J, JointStatus.OK, dtype=np.int8)
    status[nviews == 0] = JointStatus.NOT_DETECTED
    status[nviews == 1] = JointStatus.TOO_FEW_VIEWS
    inliers = seen & (nviews >= 2)[:, None]
    gate = params.inlier_m
    multi = np.flatnonzero(nviews >= 3)
    if params.ransac and len(multi):
        best, failed = _msac_reference(dirs[multi], seen[multi], centers, _view_pairs(C, params.max_hypotheses), gate)
        inliers[multi] = best
        status[multi[failed]] = JointStatus.NO_CONSENSUS
    wi = np.where(inliers, w, 0.0)
    X = triangulate_rays(centers, dirs, wi, focal_px, params.refine_iterations)
    lost = (status == JointStatus.OK) & ~np.all(np.isfinite(X), axis=1)
    status[lost] = JointStatus.DEGENERATE
    # A singular reweighted system whose last finite iterate lies behind an inlier camera (which
    # the reweighting then gave weight 0) is BEHIND_CAMERA.
    last = np.full_like(X, np.nan)
    for it in range(params.refine_iterations):
        Xi = triangulate_rays(centers, dirs, wi, focal_px, it)
        last = np.where(np.all(np.isfinite(Xi), axis=1)[:, None], Xi, last)
    ok = status == JointStatus.OK
    with np.errstate(invalid="ignore"):
        depth_last = np.sum((last[:, None, :] - centers) * dirs, axis=-1)
        status[lost & np.any(inliers & np.isfinite(depth_last) & ~(depth_last > 1e-6), axis=1)] = \
            JointStatus.BEHIND_CAMERA
        depth = np.sum((X[:, None, :] - centers) * dirs, axis=-1)
        status[ok & np.any(inliers & ~(depth > 0), axis=1)] = JointStatus.BEHIND_CAMERA  # before the gate
        dist = _ray_distance(X[:, None, :], centers, dirs)
        disagree = (status == JointStatus.OK) & (inliers.sum(axis=1) == 2) & np.any(inliers & ~(dist < gate), axis=1)
        status[disagree] = JointStatus.NO_CONSENSUS
    dots = np.einsum("jai,jbi->jab", np.nan_to_num(dirs), np.nan_to_num(dirs))
    min_dot = np.where(inliers[:, :, None] & inliers[:, None, :], dots, 1.0).min(axis=(1, 2))
    narrow = (status == JointStatus.OK) & (min_dot > np.cos(np.radians(params.min_ray_angle_deg)))
    status[narrow] = JointStatus.DEGENERATE
    good = status == JointStatus.OK
    X[~good] = np.nan
    return X, status, inliers & good[:, None]


@pytest.mark.parametrize("seed", range(3))
def test_compiled_triangulation_matches_its_numpy_statement(seed):
    from skeletrack import _ransac
    from skeletrack.triangulation import triangulate_views

    assert (_ransac.OK, _ransac.TOO_FEW_VIEWS, _ransac.DEGENERATE, _ransac.BEHIND_CAMERA, _ransac.NO_CONSENSUS,
            _ransac.NOT_DETECTED) == tuple(int(s) for s in (JointStatus.OK, JointStatus.TOO_FEW_VIEWS,
                                                            JointStatus.DEGENERATE, JointStatus.BEHIND_CAMERA,
                                                            JointStatus.NO_CONSENSUS, JointStatus.NOT_DETECTED))
    rng = np.random.default_rng(seed)
    C, M = 6, 600
    centers = rng.normal(size=(C, 3)) * 5
    centers[1] = centers[0] + [0.01, 0, 0]                          # a near-duplicate camera
    X = rng.normal(size=(M, 3))
    dirs = X[:, None, :] - centers[None] + rng.normal(size=(M, C, 3)) * 0.03
    dirs[rng.random((M, C)) < 0.15] *= -1                            # some rays point away
    dirs /= np.linalg.norm(dirs, axis=-1, keepdims=True)
    w = rng.random((M, C)) * (rng.random((M, C)) < 0.7)
    w[:40, 2:] = 0.0                                                 # two views, often the near-duplicates
    params = TriangulationParams()
    got = triangulate_views(dirs, w, centers, np.full(C, 1000.0), params)
    want = _triangulate_views_reference(dirs, w, centers, np.full(C, 1000.0), params)
    np.testing.assert_array_equal(got.status, want[1])
    np.testing.assert_array_equal(got.inliers, want[2])
    np.testing.assert_allclose(got.points, want[0], atol=1e-9)
    assert len(set(got.status.tolist())) >= 4                        # the cases were exercised
