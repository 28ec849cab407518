"""Track guidance (skeletrack.guidance): tracked people claim their poses first."""

import numpy as np
import pytest

from skeletrack.costs import PoseViews
from skeletrack.frame import associate_views
from skeletrack.guidance import guide_costs, guide_from_tracks, guide_match
from skeletrack.association import AssociationParams
from skeletrack.skeleton import get_skeleton

SK = get_skeleton("body25")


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
        # Two tracks with identical predictions: every pose ties, and the assignment decides. Either
        # of the tied tracks is a minimum: the matching must be one-to-one per camera, as large and
        # as cheap as the Hungarian's.
        _, got = guide_match(views, np.concatenate([cost, cost[:, :, :1]], axis=2),
                             np.concatenate([shared, shared[:, :, :1]], axis=2), None, 0.1, 3)
        tied = np.concatenate([c, c[:, :1]], axis=1)
        want = _hungarian_per_camera(tied, cam)
        assert (got >= 0).sum() == (want >= 0).sum(), f"trial {trial}, tied"
        total = lambda m: tied[np.flatnonzero(m >= 0), m[m >= 0]].sum()  # noqa: E731
        assert total(got) == pytest.approx(total(want), abs=1e-12), f"trial {trial}, tied"
        for b in np.unique(cam):
            mine = got[(cam == b) & (got >= 0)]
            assert len(set(mine.tolist())) == len(mine), f"trial {trial}, tied: camera {b} not one-to-one"
    with pytest.raises(ValueError, match="variant"):
        guide_match(views, cost, shared, np.full(n, 2), 0.1, 3)


def test_guide_costs_of_corrected_poses_are_the_mirrored_costs():
    """A pose whose limbs swap correction exchanged costs against a track what the pose as
    detected costs against the track mirrored alike (how the seeds reuse the guidance's costs)."""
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
        corrected.exchange_limbs(np.flatnonzero((variant >> g) & 1), SK.limb_pairs[name])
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
    result = associate_views(scene.rig, SK, views, predicted=truth.points)
    scores = association_scores(result.labels, truth.flat_labels)
    assert scores.f1 == 1.0
    assert len(result.views.pair_distances()[0]) < 0.7 * len(views.only_pairs_within(np.zeros(len(views), int))
                                                           .pair_distances()[0])



def test_guidance_without_tracks_changes_nothing():
    from skeletrack.synthetic import make_scene

    scene = make_scene("lab", seed=1, frames=2)
    views = PoseViews.from_frame(scene.rig, scene.detections[1].poses, 25)
    for predicted in (None, np.zeros((0, 25, 3))):
        g = guide_from_tracks(views, predicted, SK, AssociationParams(), 0.1)
        assert g.views is views and not g.active and np.all(g.owner == -1)


def test_guidance_gives_each_pose_its_person_and_drops_the_pairs_of_two_people():
    from skeletrack.synthetic import make_scene

    scene = make_scene("lab", seed=2, frames=2, swap_rate=0.0, split_rate=0.0, fuse_rate=0.0, fp_rate=0.0)
    frame, truth = scene.detections[1], scene.truth[1]
    views = PoseViews.from_frame(scene.rig, frame.poses, 25)
    g = guide_from_tracks(views, truth.points, SK, AssociationParams(), 0.1)
    assert g.active and g.cost.shape == (len(views), len(SK.limb_orientations()), len(truth.points))
    index = {int(p): k for k, p in enumerate(truth.person_ids)}
    person = np.array([index.get(int(lab), -2) for lab in truth.flat_labels])  # row of truth.points, -2: nobody
    given = g.owner >= 0
    assert given.mean() > 0.9
    np.testing.assert_array_equal(g.owner[given], person[given])  # each pose claimed by its own person
    i, k, _ = g.views.pair_distances()
    claimed_by_two = (g.owner[i] >= 0) & (g.owner[k] >= 0) & (g.owner[i] != g.owner[k])
    assert not claimed_by_two.any() and len(i) < len(views.pair_distances()[0])
