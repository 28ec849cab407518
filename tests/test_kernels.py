"""The compiled kernels (skeletrack._kernels) against plain NumPy statements of what they compute.

The references live in tests/helpers.py and here, written independently of the kernels: the
library holds one copy of each formula (the kernels), so the tests bring the second.
"""

import warnings

import networkx as nx
import numpy as np
import pytest

from helpers import ref_midpoints, ref_point_ray, ref_pose_cost, ref_ray_distance, ref_ray_ray, ref_triangulate_rays
from skeletrack._kernels import geometry, greedy, pairs, ransac, swaps
from skeletrack.association import AssociationParams, run_algorithm1
from skeletrack.frame import associate_views
from skeletrack.costs import PoseViews, point_ray_distance, pose_cost, ray_ray_distance
from skeletrack.skeleton import get_skeleton
from skeletrack.structures import JointStatus
from skeletrack.synthetic import make_scene
from skeletrack.triangulation import TriangulationParams

SK = get_skeleton("body25")


def unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def test_ray_kernels_match_numpy():
    rng = np.random.default_rng(0)
    o1, o2 = rng.normal(size=(200, 3)) * 3, rng.normal(size=(200, 3)) * 3
    d1, d2 = unit(rng.normal(size=(200, 3))), unit(rng.normal(size=(200, 3)))
    X = rng.normal(size=(200, 3)) * 2
    d2[:5] = d1[:5]                      # parallel rays
    want_rr, want_pr = ref_ray_ray(o1, d1, o2, d2), ref_point_ray(X, o1, d1)
    np.testing.assert_allclose(geometry.ray_ray_rows(o1, d1, o2, d2), want_rr, atol=1e-9)
    np.testing.assert_allclose(geometry.point_ray_rows(X, o1, d1), want_pr, atol=1e-9)
    np.testing.assert_allclose(ref_ray_distance(X, o1, d1), want_pr, atol=1e-9)
    # the public NumPy functions broadcast over the same kernels
    np.testing.assert_allclose(ray_ray_distance(o1[:, None], d1[:, None], o2[None, :3], d2[None, :3]),
                               ref_ray_ray(o1[:, None], d1[:, None], o2[None, :3], d2[None, :3]), atol=1e-9)
    np.testing.assert_allclose(point_ray_distance(X, o1, d1), want_pr, atol=1e-9)
    mid = geometry.midpoint_rows(o1, d1, o2, d2)
    want_mid = ref_midpoints(o1, d1, o2, d2)
    np.testing.assert_array_equal(np.isnan(mid), np.isnan(want_mid))
    np.testing.assert_allclose(mid[5:], want_mid[5:], atol=1e-9)
    assert np.isnan(mid[:5]).all()


def test_solve_matches_numpy_and_flags_singular():
    rng = np.random.default_rng(1)
    for _ in range(50):
        A = rng.normal(size=(3, 3))
        M = A @ A.T + 0.1 * np.eye(3)
        b = rng.normal(size=3)
        ok, *x = geometry.solve_sym3(M[0, 0], M[0, 1], M[0, 2], M[1, 1], M[1, 2], M[2, 2], *b)
        assert ok
        np.testing.assert_allclose(x, np.linalg.solve(M, b), rtol=1e-8, atol=1e-10)
    d = unit(np.array([1.0, 2.0, 3.0]))
    M = np.eye(3) - np.outer(d, d)  # one ray: rank 2
    ok, *x = geometry.solve_sym3(M[0, 0], M[0, 1], M[0, 2], M[1, 1], M[1, 2], M[2, 2], 0.0, 0.0, 0.0)
    assert not ok and np.all(np.isnan(x))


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
    got = pairs.joint_distances(centers, dirs, valid, i, kk, every, every)
    want = ref_ray_ray(centers[i][:, None], dirs[i], centers[kk][:, None], dirs[kk])
    want[~(valid[i] & valid[kk])] = np.nan
    np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
    np.testing.assert_allclose(got[~np.isnan(got)], want[~np.isnan(want)], atol=1e-12)


def test_pair_summary_matches_pose_cost():
    rng = np.random.default_rng(6)
    d = rng.random((500, 17)) * 0.3
    d[rng.random(d.shape) < 0.3] = np.nan
    d[7] = np.nan  # a pair without shared joints
    mean, capped, shared, agree = pairs.pair_summary(d, 0.15, 0.1)
    want_c, want_s, want_a = ref_pose_cost(d, 0.15, 0.1)
    np.testing.assert_allclose(capped, want_c, rtol=1e-12)
    np.testing.assert_array_equal(shared, want_s)
    np.testing.assert_array_equal(agree, want_a)
    np.testing.assert_allclose(mean, ref_pose_cost(d)[0], rtol=1e-12)
    for got, want in zip(pose_cost(d.reshape(50, 10, 17), 0.15, 0.1), ref_pose_cost(d, 0.15, 0.1)):
        np.testing.assert_allclose(got.ravel(), want, rtol=1e-12)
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
        indptr, nbr, val = pairs.pair_rows(n, a, b, c)
        assert all(np.all(np.diff(nbr[indptr[r]:indptr[r + 1]]) > 0) for r in range(n))
        got = np.array([[pairs.pair_cost(indptr, nbr, val, r, q) for q in range(n)] for r in range(n)])
        np.testing.assert_array_equal(got, dense)


def test_algorithm1_is_indifferent_to_the_order_of_its_pairs():
    """With and without seeds (the previous frame's skeletons take their poses first, as in a
    guided frame): the same associations whatever the order the pairs come in."""
    from skeletrack.frame import FrameParams, reconstruct_frame
    from skeletrack.guidance import guide_seeds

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
        previous = reconstruct_frame(scene.rig, sk, frame, FrameParams(association=params)).points
        i, kk, _, cost, shared, _ = views.pair_summary(params.joint_cost_cap_m)
        rules = dict(cam=views.cam, num_cameras=len(scene.rig), centers=views.centers, dirs=views.dirs,
                     valid=views.valid, conf=views.conf, uv=views.uv, flip=sk.flip_index, tau=params.tau_m,
                     min_shared=params.min_shared_joints, alpha=params.rank_joint_exponent,
                     beta=params.rank_group_exponent, check_implied=params.check_implied,
                     split_rule=params.split_rule, eps_px=params.split_identical_px, cap=params.joint_cost_cap_m,
                     min_agreement=params.min_agreement, agreement_m=params.agreement_m,
                     confirm_seeds=params.confirm_seeds, points_mode=False, seeds=seeds)
        want = greedy.algorithm1(pairs_i=i, pairs_k=kk, pair_costs=cost, pair_shared=shared, **rules)
        o = rng.permutation(len(i))
        got = greedy.algorithm1(pairs_i=kk[o], pairs_k=i[o], pair_costs=cost[o], pair_shared=shared[o], **rules)
        np.testing.assert_array_equal(got[0], want[0])
        np.testing.assert_array_equal(got[1], want[1])
        graph, _ = run_algorithm1(views, len(scene.rig), sk, params, seeds)
        assert graph.number_of_edges() == len(want[0])
        assert all(graph.has_edge(a, b) for a, b in seeds.tolist())  # the seeds are accepted as given
    assert seeded > 0


def _msac_reference(dirs, seen, centers, pairs, gate):
    """The NumPy form of the MSAC scoring that ``_kernels.ransac.best_inliers`` compiles."""
    d1, d2 = dirs[:, pairs[:, 0]], dirs[:, pairs[:, 1]]
    Xh = ref_midpoints(centers[pairs[:, 0]], d1, centers[pairs[:, 1]], d2)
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
    from skeletrack.triangulation import view_pairs as hypothesis_pairs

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
    view_pairs = hypothesis_pairs(C, 20)
    got = ransac.best_inliers(dirs, seen, centers, view_pairs, 0.1)
    want = _msac_reference(dirs, seen, centers, view_pairs, 0.1)
    np.testing.assert_array_equal(got[1], want[1])
    np.testing.assert_array_equal(got[0], want[0])
    assert 0 < want[1].sum() < M and want[0].any()


def test_compiled_ray_intersection_matches_its_numpy_form():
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
        got = ransac.triangulate_rays(centers, dirs, w, f ** 2, iterations)
        want = ref_triangulate_rays(centers, dirs, w, f, iterations)
        np.testing.assert_array_equal(triangulate_rays(centers, dirs, w, f, iterations), got)  # the public form
        each = triangulate_rays(np.broadcast_to(centers, dirs.shape), dirs, w, f, iterations)  # centres per row
        np.testing.assert_array_equal(each, got)
        np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
        np.testing.assert_allclose(got[np.isfinite(got)], want[np.isfinite(want)], atol=1e-9)
        assert np.isnan(got[:2]).all() and np.isfinite(got).sum() > 500


def _triangulate_views_reference(dirs, w, centers, focal_px, params):
    """The NumPy statement of what ``_kernels.ransac.triangulate_joints`` computes in one pass."""
    from skeletrack.triangulation import view_pairs as hypothesis_pairs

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
        best, failed = _msac_reference(dirs[multi], seen[multi], centers, hypothesis_pairs(C, params.max_hypotheses), gate)
        inliers[multi] = best
        status[multi[failed]] = JointStatus.NO_CONSENSUS
    wi = np.where(inliers, w, 0.0)
    X = ref_triangulate_rays(centers, dirs, wi, focal_px, params.refine_iterations)
    lost = (status == JointStatus.OK) & ~np.all(np.isfinite(X), axis=1)
    status[lost] = JointStatus.DEGENERATE
    # A singular reweighted system whose last finite iterate lies behind an inlier camera (which
    # the reweighting then gave weight 0) is BEHIND_CAMERA.
    last = np.full_like(X, np.nan)
    for it in range(params.refine_iterations):
        Xi = ref_triangulate_rays(centers, dirs, wi, focal_px, it)
        last = np.where(np.all(np.isfinite(Xi), axis=1)[:, None], Xi, last)
    ok = status == JointStatus.OK
    with np.errstate(invalid="ignore"):
        depth_last = np.sum((last[:, None, :] - centers) * dirs, axis=-1)
        status[lost & np.any(inliers & np.isfinite(depth_last) & ~(depth_last > 1e-6), axis=1)] = \
            JointStatus.BEHIND_CAMERA
        depth = np.sum((X[:, None, :] - centers) * dirs, axis=-1)
        status[ok & np.any(inliers & ~(depth > 0), axis=1)] = JointStatus.BEHIND_CAMERA  # before the gate
        dist = ref_ray_distance(X[:, None, :], centers, dirs)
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
    from skeletrack.triangulation import triangulate_views

    assert (ransac.OK, ransac.TOO_FEW_VIEWS, ransac.DEGENERATE, ransac.BEHIND_CAMERA, ransac.NO_CONSENSUS,
            ransac.NOT_DETECTED) == tuple(int(s) for s in (JointStatus.OK, JointStatus.TOO_FEW_VIEWS,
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


def _reference_consensus(views, members, pairs, gate, ratio, max_poses=8):
    """NumPy transcription of the compiled swap consensus (the specification it is tested against)."""

    M = len(members)
    left, right = pairs[:, 0], pairs[:, 1]
    o = views.centers[members]
    dl, dr = views.dirs[members][:, left], views.dirs[members][:, right]
    vl, vr = views.valid[members][:, left], views.valid[members][:, right]
    rays = np.stack([np.stack([dl, dr], 1), np.stack([dr, dl], 1)], 1)
    ok = np.stack([np.stack([vl, vr], 1), np.stack([vr, vl], 1)], 1)
    seen = (vl.astype(int) + vr.astype(int)).sum(axis=1)
    pick = np.sort(np.argsort(-seen, kind="stable")[:max_poses])
    a, b = np.triu_indices(len(pick), 1)
    a, b = pick[a], pick[b]
    ha, hb, hs = np.repeat(a, 2), np.repeat(b, 2), np.tile([0, 1], len(a))
    X = ref_midpoints(o[ha][:, None, None, :], rays[ha, 0], o[hb][:, None, None, :], rays[hb, hs])
    X = np.where((ok[ha, 0] & ok[hb, hs])[..., None], X, np.nan)
    with np.errstate(invalid="ignore"):
        d = ref_point_ray(X[:, None, None], o[None, :, None, None, None, :], rays[None])
    d = np.where(ok[None] & np.isfinite(d), d, np.nan)
    cnt = np.isfinite(d).sum(axis=(-2, -1))
    mean = np.divide(np.nansum(d, axis=(-2, -1)), cnt, out=np.full(cnt.shape, np.inf), where=cnt > 0)
    best_s = np.argmin(mean, axis=2)
    best = np.take_along_axis(mean, best_s[..., None], axis=2)[..., 0]
    inlier = best < gate
    score = inlier.sum(axis=1) - np.minimum(np.where(np.isfinite(best), best, gate), gate).sum(axis=1) / (gate * M + 1)
    h = int(np.argmax(score))
    if inlier[h].sum() < 3:
        return np.zeros(M, dtype=bool)
    other = np.take_along_axis(mean[h], (1 - best_s[h])[:, None], axis=1)[:, 0]
    decisive = inlier[h] & np.all(cnt[h] >= 2, axis=1) & (best[h] < ratio * other) & (other >= gate)
    exchanged, kept = decisive & (best_s[h] == 1), decisive & (best_s[h] == 0)
    if exchanged.sum() > kept.sum():
        return kept
    return np.zeros(M, dtype=bool) if exchanged.sum() == kept.sum() else exchanged


@pytest.mark.parametrize("preset, frames, max_poses", [("lab", 25, 8), ("pitch", 3, 8), ("pitch", 3, 5)])
def test_compiled_consensus_matches_its_numpy_specification(preset, frames, max_poses):
    scene = make_scene(preset, seed=4, frames=frames)
    checked = 0
    for frame in scene.detections:
        views = PoseViews.from_frame(scene.rig, frame.poses, 25)
        for members in associate_views(scene.rig, SK, views).groups.values():
            if len(set(views.cam[members].tolist())) < 3:
                continue
            for name, limb in SK.limb_pairs.items():
                want = _reference_consensus(views, members, limb, 0.1, 0.5, max_poses)
                got = swaps.consensus(views.centers[members], views.dirs[members], views.valid[members],
                                      limb.astype(np.int64), 0.1, 0.5, max_poses)
                np.testing.assert_array_equal(got, want)
                checked += 1
    assert checked > 100


def _reference_swap_scores(views, num_cameras, tau):
    """NumPy transcription of Eq. 8-10 (the specification of the compiled swap scores)."""
    from skeletrack.costs import pairwise_2d2d

    n = len(views)
    _, shared, _ = pairwise_2d2d(views)
    i, k, mean, _, _, _ = views.pair_summary()
    full = np.full((n, n), np.inf)
    full[i, k] = full[k, i] = mean
    out = {}
    for name, limb_pairs in SK.limb_pairs.items():
        limb, swap = limb_pairs.ravel(), limb_pairs[:, ::-1].ravel()
        tot, cnt = np.zeros((2, n)), np.zeros(n)
        for p in range(n):
            for b in range(num_cameras):
                cols = np.flatnonzero(views.cam == b)
                if not len(cols) or not full[p, cols].min() < tau:
                    continue
                q = cols[np.argmin(full[p, cols])]
                with np.errstate(invalid="ignore"), warnings.catch_warnings():
                    warnings.simplefilter("ignore", RuntimeWarning)  # a view without the limb: NaN
                    c = [np.nanmean(np.where(views.valid[p, ja] & views.valid[q, limb],
                                             ref_ray_ray(views.centers[p], views.dirs[p, ja], views.centers[q],
                                                              views.dirs[q, limb]), np.nan)) for ja in (limb, swap)]
                if np.all(np.isfinite(c)):
                    tot[:, p] += c
                    cnt[p] += 1
        with np.errstate(invalid="ignore", divide="ignore"):
            out[name] = tuple(np.where(cnt > 0, t / cnt ** 2, np.inf) for t in tot)
    return out


def test_compiled_swap_scores_match_their_numpy_specification():
    from skeletrack.correction import swap_scores

    scene = make_scene("lab", seed=2, frames=12)
    checked = 0
    for frame in scene.detections:
        views = PoseViews.from_frame(scene.rig, frame.poses, 25)
        got = swap_scores(views, SK, len(scene.rig), 0.3)
        want = _reference_swap_scores(views, len(scene.rig), 0.3)
        for name in SK.limb_pairs:
            for g, w in zip(got[name], want[name]):
                np.testing.assert_array_equal(np.isinf(g), np.isinf(w))
                np.testing.assert_allclose(g[np.isfinite(g)], w[np.isfinite(w)], rtol=1e-12, atol=1e-15)
                checked += int(np.isfinite(g).sum())
    assert checked > 500
