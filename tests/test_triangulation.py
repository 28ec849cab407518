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


def test_group_observations_keep_the_more_confident_part_of_a_split():
    from skeletrack.costs import PoseViews
    from skeletrack.triangulation import group_observations, groups_observations

    rng = np.random.default_rng(2)
    rig = ring_rig(3)
    J = 25
    kp = [rng.uniform(100, 900, size=(2, J, 3)) for _ in range(3)]
    for k in kp:
        k[..., 2] = rng.uniform(0.2, 1.0, size=(2, J))
    kp[1][0, :10, 2] = 0.0  # camera 1's two poses: parts of one person
    kp[1][1, 10:, 2] = 0.0
    kp[1][1, 3, 2] = 0.99   # and one joint both have
    views = PoseViews.from_frame(rig, kp, J)
    members = np.array([0, 2, 3, 4])  # camera 0 pose 0, camera 1 both poses, camera 2 pose 0
    dirs, w, xy = group_observations(views, members, 3)
    np.testing.assert_array_equal(w[:, 0], views.conf[0])
    want1 = np.maximum(views.conf[2], views.conf[3])
    np.testing.assert_array_equal(w[:, 1], want1)
    from_part = np.where(views.conf[3] > views.conf[2], 3, 2)
    np.testing.assert_array_equal(dirs[:, 1], views.dirs[from_part, np.arange(J)])
    np.testing.assert_array_equal(xy[:, 2], views.xy[4])
    assert np.isnan(dirs[:, 2][views.conf[4] == 0]).all()
    batch = groups_observations(views, [members, np.array([1, 5])], 3)
    np.testing.assert_array_equal(batch[1][0], w)
    assert batch[0].shape == (2, J, 3, 3) and np.all(batch[1][1][:, 1] == 0)



