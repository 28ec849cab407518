import numpy as np
import pytest

from skeletrack.costs import (
    PoseViews,
    pairwise_2d2d,
    point_point_distance,
    point_ray_distance,
    pose_cost,
    ray_ray_distance,
)
from skeletrack.skeleton import get_skeleton

from helpers import place, project_all, ring_rig


def test_ray_ray_distance_skew_lines():
    # x axis through the origin and a line parallel to y at height 2: distance 2.
    d = ray_ray_distance(np.array([-5.0, 0, 0]), np.array([1.0, 0, 0]),
                         np.array([0.0, -5, 2]), np.array([0.0, 1, 0]))
    assert d == pytest.approx(2.0)


def test_ray_ray_distance_is_a_half_line_distance():
    # The lines cross at the origin, but behind the second ray's start: the rays do not meet.
    o1, d1 = np.array([-5.0, 0, 0]), np.array([1.0, 0, 0])
    o2, d2 = np.array([0.0, 3, 0]), np.array([0.0, 1, 0])
    assert ray_ray_distance(o1, d1, o2, d2) == pytest.approx(3.0)


def test_ray_ray_distance_parallel_and_batched():
    o1 = np.zeros((4, 3))
    d1 = np.tile([0.0, 0, 1], (4, 1))
    o2 = np.array([[1.0, 0, 0], [0, 2, 0], [0, 0, 0], [3, 0, 5]])
    d = ray_ray_distance(o1, d1, o2, d1)
    np.testing.assert_allclose(d, [1, 2, 0, 3])


def test_point_ray_distance_behind_camera_measures_to_centre():
    o, d = np.zeros(3), np.array([0.0, 0, 1])
    assert point_ray_distance(np.array([1.0, 0, 5]), o, d) == pytest.approx(1.0)
    assert point_ray_distance(np.array([0.0, 0, -2]), o, d) == pytest.approx(2.0)


def test_point_point_and_pose_cost():
    a = np.zeros((3, 3))
    b = np.array([[0.1, 0, 0], [0, 0.2, 0], [np.nan, 0, 0]])
    d = point_point_distance(a, b)
    cost, shared, _ = pose_cost(d)
    assert shared == 2 and cost == pytest.approx(0.15)
    cost, shared, agree = pose_cost(np.array([0.01, 0.01, 1.0]), cap_m=0.2, agree_m=0.3)
    assert cost == pytest.approx(0.22 / 3) and shared == 3 and agree == 2
    cost, shared, _ = pose_cost(np.full(4, np.nan))
    assert shared == 0 and np.isinf(cost)


def test_pairwise_true_pairs_cost_zero_without_noise():
    sk = get_skeleton("body25")
    rig = ring_rig(4)
    people = [place(sk.reference_pose(), -1.0, 0.0, 0.3), place(sk.reference_pose(), 1.2, 0.5, 2.0)]
    poses = project_all(rig, people)
    views = PoseViews.from_frame(rig, poses, sk.num_joints)
    cost, shared, _ = pairwise_2d2d(views)
    person = np.tile([0, 1], 4)
    same = (person[:, None] == person[None]) & (views.cam[:, None] != views.cam[None])
    assert np.all(cost[same] < 1e-9)
    assert np.all(shared[same] == 25)
    other = (person[:, None] != person[None]) & (views.cam[:, None] != views.cam[None])
    assert np.all(cost[other] > 0.05)
    # Same camera pairs and the diagonal are never candidates.
    assert np.all(np.isinf(cost[views.cam[:, None] == views.cam[None]]))


def test_pose_views_ignores_low_confidence_and_missing():
    sk = get_skeleton("body25")
    rig = ring_rig(2)
    poses = project_all(rig, [sk.reference_pose()])
    poses[0][0, 3, 2] = 0.05
    poses[1][0, 4, :2] = np.nan
    views = PoseViews.from_frame(rig, poses, 25, min_confidence=0.1)
    assert not views.valid[0, 3] and not views.valid[1, 4]
    assert views.valid.sum() == 48


def test_partner_offsets_spread_each_pose_over_a_bounded_number_of_others():
    from skeletrack.costs import partner_offsets

    table = partner_offsets(40, 12)
    for m in range(2, 41):
        row = table[m, :m]
        assert not row[0]
        np.testing.assert_array_equal(row[1:], row[1:][::-1])  # offsets d and m - d: symmetric pairs
        if m <= 13:
            assert row[1:].all()
        else:
            assert 12 <= row.sum() <= 14


def test_only_pairs_within_keeps_a_persons_pairs_up_to_its_partners():
    from skeletrack.costs import PoseViews

    rng = np.random.default_rng(0)
    n, J = 40, 4
    cam = np.concatenate([np.arange(20), np.arange(20)])  # two people seen by 20 cameras each
    dirs = rng.normal(size=(n, J, 3))
    dirs /= np.linalg.norm(dirs, axis=-1, keepdims=True)
    views = PoseViews(cam, np.zeros(n, int), np.zeros((n, J, 2)), np.ones((n, J)), np.zeros((n, J, 2)), dirs,
                      rng.normal(size=(n, 3)))
    people = np.repeat([0, 1], 20)
    people[[5, 26]] = -1  # poses no track took (cameras 5 and 6)
    every = views.only_pairs_within(people).pair_distances()[0]
    bounded = views.only_pairs_within(people, 12)
    i, k, _ = bounded.pair_distances()
    same = people[i] == people[k]
    partners = np.bincount(np.concatenate([i[same], k[same]]), minlength=n)
    assert partners[people >= 0].max() <= 14 and partners[people >= 0].min() >= 10
    lone = (people[i] < 0) | (people[k] < 0)
    assert lone.sum() == ((people[every] < 0) | (people[views.only_pairs_within(people).pair_distances()[1]] < 0)).sum()
    assert not np.any((people[i] >= 0) & (people[k] >= 0) & ~same)  # never two people's poses
    # with `near`, a pose of nobody keeps only its pairs with the people it is near
    near = np.zeros((n, 2), dtype=bool)
    near[5, 0] = True  # pose 5 near person 0 only; pose 26 near nobody
    i3, k3, _ = views.only_pairs_within(people, 12, near).pair_distances()
    lone = (people[i3] < 0) != (people[k3] < 0)
    other = np.where(people[i3] < 0, k3, i3)[lone]
    who = np.where(people[i3] < 0, i3, k3)[lone]
    assert set(people[other[who == 5]].tolist()) == {0} and not np.any(who == 26)
    assert np.sum((people[i3] < 0) & (people[k3] < 0)) == 1  # the two lone poses still face each other
    # computed before the restriction, the same pairs are kept
    late = views.copy()
    late.pair_distances()
    i2, k2, _ = late.only_pairs_within(people, 12).pair_distances()
    np.testing.assert_array_equal(i, i2)
    np.testing.assert_array_equal(k, k2)


def test_guided_pairs_listed_directly_equal_the_filtered_pairs():
    """A guided frame lists its pairs without visiting all n^2 of them: the same pairs, in the
    same order, as filtering every pair (views whose pairs were computed before the guidance)."""
    from skeletrack.costs import PoseViews

    rng = np.random.default_rng(11)
    J = 3
    for _ in range(300):
        n, C, K = int(rng.integers(0, 90)), int(rng.integers(1, 30)), int(rng.integers(1, 8))
        cam = np.sort(rng.integers(0, C, n))
        dirs = rng.normal(size=(n, J, 3))
        dirs /= np.linalg.norm(dirs, axis=-1, keepdims=True)
        views = PoseViews(cam, np.zeros(n, int), np.zeros((n, J, 2)), np.ones((n, J)), np.zeros((n, J, 2)), dirs,
                          rng.normal(size=(n, 3)))
        people = rng.integers(-1, K, n) if rng.random() < 0.8 else np.full(n, -1)
        partners = int(rng.choice([0, 1, 3, 12]))
        near = rng.random((n, K)) < 0.4 if rng.random() < 0.7 else None
        late = views.copy()
        late.pair_distances()
        want = late.only_pairs_within(people, partners, near).pair_distances()
        got = views.only_pairs_within(people, partners, near).pair_distances()
        for w, g in zip(want, got):
            np.testing.assert_array_equal(g, w)


def test_only_pairs_within_names_mismatched_shapes():
    from skeletrack.costs import PoseViews

    n, J = 6, 3
    views = PoseViews(np.arange(n), np.zeros(n, int), np.zeros((n, J, 2)), np.ones((n, J)), np.zeros((n, J, 2)),
                      np.ones((n, J, 3)) / np.sqrt(3.0), np.zeros((n, 3)))
    people = np.array([0, 0, 1, 1, -1, 2])
    with pytest.raises(ValueError, match=r"people must be \(6,\)"):
        views.only_pairs_within(people[:5])
    with pytest.raises(ValueError, match=r"people must be"):
        views.only_pairs_within(np.array([0, 0, 1, 1, -2, 2]))
    with pytest.raises(ValueError, match=r"near must be \(6, K\) with K >= 3"):
        views.only_pairs_within(people, 12, np.ones((n, 2), bool))
    with pytest.raises(ValueError, match=r"near must be"):
        views.only_pairs_within(people, 12, np.ones((n - 1, 3), bool))
    assert len(views.only_pairs_within(people, 12, np.ones((n, 3), bool)).pair_distances()[0]) > 0


def test_signed_line_distance_has_the_side_of_the_common_normal():
    from skeletrack.costs import signed_line_distance

    o1, d1 = np.array([-5.0, 0, 0]), np.array([1.0, 0, 0])
    above, below = np.array([0.0, -5, 2]), np.array([0.0, -5, -2])
    d2 = np.array([0.0, 1, 0])  # d1 x d2 = +z
    assert signed_line_distance(o1, d1, above, d2) == pytest.approx(2.0)
    assert signed_line_distance(o1, d1, below, d2) == pytest.approx(-2.0)
    assert signed_line_distance(above, d2, o1, d1) == pytest.approx(2.0)  # both swapped: the same side
    # Whole lines, not rays: the second starts past the crossing and still measures 2.
    assert signed_line_distance(o1, d1, np.array([0.0, 5, 2]), d2) == pytest.approx(2.0)
    assert np.isnan(signed_line_distance(o1, d1, above, d1))  # parallel
    batch = signed_line_distance(np.tile(o1, (3, 1)), np.tile(d1, (3, 1)), np.stack([above, below, above]),
                                 np.stack([d2, d2, -d2]))
    np.testing.assert_allclose(batch, [2.0, -2.0, -2.0])
