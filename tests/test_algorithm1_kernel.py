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


def test_pair_rows_look_up_every_listed_pair_in_any_order():
    rng = np.random.default_rng(7)
    n = 40
    i, kk = np.triu_indices(n, 1)
    pick = rng.random(len(i)) < 0.3
    i, kk = i[pick].astype(np.int64), kk[pick].astype(np.int64)
    cost = rng.random(len(i))
    dense = np.full((n, n), np.inf)
    dense[i, kk] = dense[kk, i] = cost
    order = rng.permutation(len(i))  # rows come out sorted whatever the order of the pairs
    for a, b, c in ((i, kk, cost), (kk[order], i[order], cost[order])):
        pairs = k.pair_rows(n, a, b, c)
        indptr, nbr, _ = pairs
        assert all(np.all(np.diff(nbr[indptr[r]:indptr[r + 1]]) > 0) for r in range(n))
        got = np.array([[k._pair_cost(pairs, r, q) for q in range(n)] for r in range(n)])
        np.testing.assert_array_equal(got, dense)


def test_algorithm1_is_indifferent_to_the_order_of_its_pairs():
    """With and without seeds (the previous frame's skeletons take their poses first, as in a
    guided frame): the same associations whatever the order the pairs come in."""
    from skeletrack.association import associate_frame, guide_seeds

    scene = make_scene("lab", seed=2, frames=6)
    sk = get_skeleton("body25")
    params = AssociationParams()
    rng = np.random.default_rng(0)
    previous = None
    seeded = 0
    for frame in scene.detections:
        views = PoseViews.from_frame(scene.rig, frame.poses, 25)
        seeds = np.zeros((0, 2), np.int64)
        if previous is not None:
            seeds, _ = guide_seeds(views, previous, 0.1, params.min_shared_joints, params.joint_cost_cap_m)
            seeds = seeds.astype(np.int64)
            seeded += len(seeds)
        previous = associate_frame(scene.rig, sk, frame, params).points
        i, kk, _, cost, shared, _ = views.pair_summary(params.joint_cost_cap_m)
        args = (views.cam.astype(np.int64), len(scene.rig), views.centers, views.dirs, views.valid, views.conf,
                views.uv, sk.flip_index.astype(np.int64))
        rest = (params.tau_m, params.min_shared_joints, params.rank_joint_exponent, params.rank_group_exponent,
                params.check_implied, params.split_rule, params.split_identical_px, params.joint_cost_cap_m,
                params.min_agreement, params.agreement_m, params.confirm_seeds, False, seeds)
        want = k.run(*args, i.astype(np.int64), kk.astype(np.int64), cost, shared.astype(np.int64), *rest)
        o = rng.permutation(len(i))
        got = k.run(*args, kk[o].astype(np.int64), i[o].astype(np.int64), cost[o], shared[o].astype(np.int64), *rest)
        np.testing.assert_array_equal(got[0], want[0])
        np.testing.assert_array_equal(got[1], want[1])
        graph, _ = run_algorithm1(views, len(scene.rig), sk, params, seeds)
        assert graph.number_of_edges() == len(want[0])
        assert all(graph.has_edge(a, b) for a, b in seeds.tolist())  # the seeds are accepted as given
    assert seeded > 0
