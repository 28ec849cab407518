"""The compiled Algorithm 1 loop uses the same geometry as skeletrack.costs."""

import networkx as nx
import numpy as np

from skeletrack import _algorithm1 as k
from skeletrack.association import AssociationParams, run_algorithm1
from skeletrack.costs import PoseViews, point_ray_distance, ray_ray_distance
from skeletrack.skeleton import get_skeleton
from skeletrack.synthetic import make_scene


def unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def test_ray_kernels_match_numpy():
    rng = np.random.default_rng(0)
    o1, o2 = rng.normal(size=(200, 3)) * 3, rng.normal(size=(200, 3)) * 3
    d1, d2 = unit(rng.normal(size=(200, 3))), unit(rng.normal(size=(200, 3)))
    X = rng.normal(size=(200, 3)) * 2
    want_rr = ray_ray_distance(o1, d1, o2, d2)
    want_pr = point_ray_distance(X, o1, d1)
    for i in range(200):
        assert abs(k._ray_ray(o1[i], d1[i], o2[i], d2[i]) - want_rr[i]) < 1e-9
        assert abs(k._point_ray(*X[i], *o1[i], *d1[i]) - want_pr[i]) < 1e-9


def test_solve_joint_matches_numpy_and_flags_singular():
    rng = np.random.default_rng(1)
    for _ in range(50):
        A = rng.normal(size=(3, 3))
        M = A @ A.T + 0.1 * np.eye(3)
        b = rng.normal(size=3)
        out = np.empty(3)
        k._solve_joint(M, b, out)
        np.testing.assert_allclose(out, np.linalg.solve(M, b), rtol=1e-8, atol=1e-10)
    d = unit(np.array([1.0, 2.0, 3.0]))
    out = np.empty(3)
    k._solve_joint(np.eye(3) - np.outer(d, d), np.zeros(3), out)  # one ray: rank 2
    assert np.all(np.isnan(out))


def test_groups_never_hold_one_camera_twice_without_the_split_rule():
    scene = make_scene("lab", seed=3, frames=15)
    sk = get_skeleton("body25")
    for frame in scene.detections:
        views = PoseViews.from_frame(scene.rig, frame.poses, 25)
        graph, stats = run_algorithm1(views, len(scene.rig), sk, AssociationParams(split_rule=False))
        assert stats["accepted"] == graph.number_of_edges()
        for comp in nx.connected_components(graph):
            cams = views.cam[list(comp)]
            assert len(set(cams.tolist())) == len(cams)


def test_pair_joint_distances_match_numpy():
    rng = np.random.default_rng(5)
    n, J = 30, 17
    centers = rng.normal(size=(n, 3)) * 5
    dirs = unit(rng.normal(size=(n, J, 3)))
    valid = rng.random((n, J)) > 0.2
    i, kk = np.triu_indices(n, 1)
    every = np.arange(J, dtype=np.intp)
    got = k.joint_distances(centers, dirs, valid, i, kk, every, every)
    want = ray_ray_distance(centers[i][:, None], dirs[i], centers[kk][:, None], dirs[kk])
    want[~(valid[i] & valid[kk])] = np.nan
    np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
    np.testing.assert_allclose(got[~np.isnan(got)], want[~np.isnan(want)], atol=1e-12)


def test_pair_summary_matches_pose_cost():
    from skeletrack.costs import pose_cost

    rng = np.random.default_rng(6)
    d = rng.random((500, 17)) * 0.3
    d[rng.random(d.shape) < 0.3] = np.nan
    d[7] = np.nan  # a pair without shared joints
    mean, capped, shared, agree = k.pair_summary(d, 0.15, 0.1)
    want_c, want_s, want_a = pose_cost(d, 0.15, 0.1)
    np.testing.assert_allclose(capped, want_c, rtol=1e-12)
    np.testing.assert_array_equal(shared, want_s)
    np.testing.assert_array_equal(agree, want_a)
    np.testing.assert_allclose(mean, pose_cost(d)[0], rtol=1e-12)
    assert np.isinf(mean[7]) and np.isinf(capped[7]) and shared[7] == 0
