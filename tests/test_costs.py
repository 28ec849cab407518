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
