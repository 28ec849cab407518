import networkx as nx
import numpy as np
import pytest

from skeletrack.association import AssociationParams, associate, associate_frame
from skeletrack.costs import PoseViews
from skeletrack.skeleton import get_skeleton
from skeletrack.structures import FrameDetections, check_keypoints

from helpers import place, project_all, ring_rig

SK = get_skeleton("body25")


def people(n, rng):
    rng = np.random.default_rng(rng)
    out = []
    angles = np.linspace(0, 2 * np.pi, n, endpoint=False) + rng.uniform(0, 1)
    for i, a in enumerate(angles):
        body = SK.reference_pose() * rng.uniform(0.9, 1.1)
        body += rng.normal(scale=0.01, size=body.shape)
        out.append(place(body, 1.8 * np.cos(a), 1.8 * np.sin(a), rng.uniform(0, 2 * np.pi)))
    return out


def shuffled_frame(rig, truth, rng, noise_px=0.0):
    rng = np.random.default_rng(rng)
    poses, ids = [], []
    for kp in project_all(rig, truth, rng=rng, noise_px=noise_px):
        order = rng.permutation(len(kp))
        poses.append(kp[order])
        ids.append(order)
    return FrameDetections(0, tuple(poses)), ids


def consistent(result, ids):
    """Every person maps to one skeleton and every skeleton to one person."""
    pairs = {(int(p), int(k)) for lab, idc in zip(result.labels, ids) for p, k in zip(idc, lab)}
    persons = {p for p, _ in pairs}
    return len(pairs) == len(persons) and len({k for _, k in pairs}) == len(persons) and all(k >= 0 for _, k in pairs)


@pytest.mark.parametrize("seed", range(3))
def test_clean_scene_is_recovered_exactly(seed):
    rig = ring_rig(5)
    truth = people(4, seed)
    frame, ids = shuffled_frame(rig, truth, seed)
    result = associate_frame(rig, SK, frame)
    assert result.num_skeletons == 4
    assert consistent(result, ids)
    for lab, idc in zip(result.labels, ids):
        for p, k in zip(idc, lab):
            np.testing.assert_allclose(result.points[k], truth[p], atol=1e-6)


def test_noisy_scene_associates_and_is_accurate():
    rig = ring_rig(5)
    truth = people(4, 7)
    frame, ids = shuffled_frame(rig, truth, 7, noise_px=2.0)
    result = associate_frame(rig, SK, frame)
    assert consistent(result, ids)
    err = [np.nanmean(np.linalg.norm(result.points[k] - truth[p], axis=1))
           for p, k in zip(ids[0], result.labels[0])]
    assert max(err) < 0.03


def test_labels_are_connected_components_and_one_pose_per_camera():
    rig = ring_rig(5)
    truth = people(4, 3)
    frame, _ = shuffled_frame(rig, truth, 3, noise_px=1.0)
    views = PoseViews.from_frame(rig, frame.poses, 25)
    assoc = associate(rig, SK, views, AssociationParams(split_rule=False))
    comps = {frozenset(c) for c in nx.connected_components(assoc.graph)}
    assert comps == {frozenset(m.tolist()) for m in assoc.groups.values()}
    for members in assoc.groups.values():
        cams = views.cam[members]
        assert len(set(cams.tolist())) == len(cams)


def test_split_pose_is_rejoined_only_with_the_split_rule():
    rig = ring_rig(5)
    truth = people(3, 11)
    frame, ids = shuffled_frame(rig, truth, 11)
    # Split person 0 in camera 2 into an upper-body and a lower-body pose.
    poses = list(frame.poses)
    d = int(np.flatnonzero(ids[2] == 0)[0])
    whole = poses[2][d]
    upper, lower = whole.copy(), whole.copy()
    legs = [8, 9, 10, 11, 12, 13, 14, 19, 20, 21, 22, 23, 24]
    upper[legs] = [0, 0, 0]
    lower[[j for j in range(25) if j not in legs]] = [0, 0, 0]
    poses[2] = np.concatenate([np.delete(poses[2], d, axis=0), upper[None], lower[None]])
    split_frame = FrameDetections(0, tuple(check_keypoints(p, 25) for p in poses))
    with_rule = associate_frame(rig, SK, split_frame, AssociationParams(split_rule=True))
    labels = with_rule.labels[2]
    assert labels[-1] == labels[-2] >= 0  # both parts joined person 0's skeleton
    np.testing.assert_allclose(with_rule.points[labels[-1]], truth[0], atol=1e-6)
    without = associate_frame(rig, SK, split_frame, AssociationParams(split_rule=False))
    assert without.labels[2][-1] != without.labels[2][-2]


def test_empty_and_single_camera_frames():
    rig = ring_rig(3)
    empty = FrameDetections(5, tuple(np.zeros((0, 25, 3)) for _ in rig))
    result = associate_frame(rig, SK, empty)
    assert result.num_skeletons == 0 and all(len(lab) == 0 for lab in result.labels)
    truth = people(2, 0)
    kp = project_all(rig, truth)
    only_one = FrameDetections(6, (kp[0], np.zeros((0, 25, 3)), np.zeros((0, 25, 3))))
    result = associate_frame(rig, SK, only_one)
    assert result.num_skeletons == 0 and result.labels[0].tolist() == [-1, -1]


def test_wrong_camera_count_is_an_error():
    rig = ring_rig(3)
    with pytest.raises(ValueError, match="3 cameras|rig has 3"):
        associate_frame(rig, SK, FrameDetections(0, (np.zeros((0, 25, 3)),)))


def test_params_validation():
    with pytest.raises(ValueError, match="tau_m"):
        AssociationParams(tau_m=-1)
    with pytest.raises(ValueError, match="min_shared_joints"):
        AssociationParams(min_shared_joints=0)


def test_group_observations_keep_the_more_confident_part_of_a_split():
    from skeletrack.association import group_observations, groups_observations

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


def _hungarian_per_camera(cost, cam):
    """The reference: scipy's one-to-one matching of every camera's poses, finite costs only."""
    from scipy.optimize import linear_sum_assignment

    want = np.full(len(cam), -1)
    for b in np.unique(cam):
        rows = np.flatnonzero(cam == b)
        r, k = linear_sum_assignment(np.where(np.isfinite(cost[rows]), cost[rows], 1e6))
        ok = np.isfinite(cost[rows][r, k])
        want[rows[r[ok]]] = k[ok]
    return want


def test_guide_match_is_the_per_camera_hungarian_matching():
    """The compiled shortcut (each pose its least-cost track where no two poses of a camera want
    the same one) gives the one-to-one matching of minimum total cost, on costs with conflicts
    and with ties."""
    from skeletrack.association import guide_match

    rng = np.random.default_rng(5)
    for trial in range(200):
        n, K, C = int(rng.integers(1, 12)), int(rng.integers(1, 6)), int(rng.integers(1, 4))
        cam = np.sort(rng.integers(0, C, n))
        views = PoseViews(cam, np.arange(n), np.zeros((n, 1, 2)), np.ones((n, 1)), np.zeros((n, 1, 2)),
                          np.zeros((n, 1, 3)), np.zeros((n, 3)))
        cost = rng.uniform(0, 0.2, (n, 2, K))
        cost[rng.random((n, 2, K)) < 0.3] = np.inf
        shared = rng.integers(0, 6, (n, 2, K))
        best = np.argmin(cost, axis=1)[:, None]
        c = np.take_along_axis(cost, best, 1)[:, 0]
        s = np.take_along_axis(shared, best, 1)[:, 0]
        c = np.where((s >= 3) & (c < 0.1), c, np.inf)
        _, got = guide_match(views, cost, shared, None, 0.1, 3)
        np.testing.assert_array_equal(got, _hungarian_per_camera(c, cam), err_msg=f"trial {trial}")
        # Two tracks with identical predictions: every pose ties, and the Hungarian decides.
        _, got = guide_match(views, np.concatenate([cost, cost[:, :, :1]], axis=2),
                             np.concatenate([shared, shared[:, :, :1]], axis=2), None, 0.1, 3)
        np.testing.assert_array_equal(got, _hungarian_per_camera(np.concatenate([c, c[:, :1]], axis=1), cam),
                                      err_msg=f"trial {trial}, tied")
    with pytest.raises(ValueError, match="variant"):
        guide_match(views, cost, shared, np.full(n, 2), 0.1, 3)


def test_guide_costs_of_corrected_poses_are_the_mirrored_costs():
    """A pose whose limbs swap correction exchanged costs against a track what the pose as
    detected costs against the track mirrored alike (how associate reuses the first match's costs)."""
    from skeletrack.association import guide_costs
    from skeletrack.correction import exchange_limbs
    from skeletrack.synthetic import make_scene

    scene = make_scene("lab", seed=1, frames=3)
    frame, truth = scene.detections[2], scene.truth[2]
    views = PoseViews.from_frame(scene.rig, frame.poses, 25)
    orientations = SK.limb_orientations()
    cost_all, shared_all = guide_costs(views, truth.points, 0.15, orientations)
    rng = np.random.default_rng(0)
    variant = rng.integers(0, len(orientations), len(views))
    corrected = views.copy()
    for g, name in enumerate(SK.limb_pairs):
        exchange_limbs(corrected, np.flatnonzero((variant >> g) & 1), SK.limb_pairs[name])
    cost, shared = guide_costs(corrected, truth.points, 0.15)
    rows = np.arange(len(views))
    np.testing.assert_array_equal(shared[:, 0], shared_all[rows, variant])
    np.testing.assert_allclose(cost[:, 0], cost_all[rows, variant], rtol=1e-12)
    assert np.isfinite(cost).sum() > 10 and (variant > 0).sum() > 3


def test_guided_association_on_a_large_rig_with_bounded_partners():
    """20 cameras: each tracked person's poses are compared with 12 others each, yet every pose
    lands with its person."""
    from skeletrack.metrics import association_scores
    from skeletrack.synthetic import make_scene

    scene = make_scene("lab", seed=0, cameras=20, people=3, frames=3, swap_rate=0.0, split_rate=0.0,
                       fuse_rate=0.0, fp_rate=0.0)
    frame, truth = scene.detections[2], scene.truth[2]
    views = PoseViews.from_frame(scene.rig, frame.poses, 25)
    result = associate(scene.rig, SK, views, AssociationParams(), predicted=truth.points)
    scores = association_scores(result.labels, truth.flat_labels)
    assert scores.f1 == 1.0
    assert len(result.views.pair_distances()[0]) < 0.7 * len(views.only_pairs_within(np.zeros(len(views), int))
                                                           .pair_distances()[0])
