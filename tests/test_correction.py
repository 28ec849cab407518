import warnings

import numpy as np
import pytest

from skeletrack.association import associate
from skeletrack.correction import CorrectionParams, correct_swaps, exchange_limbs, swaps_against_skeletons
from skeletrack.costs import PoseViews
from skeletrack.skeleton import get_skeleton
from skeletrack.synthetic import ErrorFlag, make_scene

from helpers import place, project_all, ring_rig

SK = get_skeleton("body25")


def walker(x, y, heading, arms=0.4, legs=0.35):
    """A body with arms and legs apart, so that left and right differ in every view."""
    body = SK.reference_pose().copy()
    for name, sign in (("L", 1), ("R", -1)):
        for j in ("Elbow", "Wrist"):
            body[SK.index(name + j), 0] += sign * arms * (0.5 if j == "Elbow" else 1.0)
        for j in ("Knee", "Ankle", "BigToe", "SmallToe", "Heel"):
            body[SK.index(name + j), 0] -= sign * legs * (0.5 if j == "Knee" else 1.0)
    return place(body, x, y, heading)


def frame_views(rig, people, swap_cam=None, group="arms", rng=0, noise_px=1.0):
    kp = project_all(rig, people, rng=rng, noise_px=noise_px)
    views = PoseViews.from_frame(rig, kp, 25)
    if swap_cam is not None:
        row = int(np.flatnonzero(views.cam == swap_cam)[0])
        exchange_limbs(views, np.array([row]), SK.limb_pairs[group])
        return views, row
    return views, None


@pytest.mark.parametrize("group", ["arms", "legs"])
def test_swap_in_one_view_is_repaired_by_eq7(group):
    rig = ring_rig(5)
    people = [walker(-1.0, 0.3, 0.4), walker(1.0, -0.2, 2.5)]
    views, row = frame_views(rig, people, swap_cam=2, group=group)
    result = correct_swaps(views, SK, len(rig))
    g = result.groups.index(group)
    assert result.flipped[row, g]
    assert result.flipped.sum() == 1  # nothing else touched
    clean, _ = frame_views(rig, people)
    np.testing.assert_allclose(result.views.uv[row], clean.uv[row])
    # The input is not modified.
    assert not np.allclose(views.uv[row], clean.uv[row])


def test_no_swaps_no_flips_and_switch_off():
    rig = ring_rig(5)
    people = [walker(-1.0, 0.3, 0.4), walker(1.0, -0.2, 2.5)]
    views, _ = frame_views(rig, people)
    assert not correct_swaps(views, SK, len(rig)).flipped.any()
    views, row = frame_views(rig, people, swap_cam=1)
    assert not correct_swaps(views, SK, len(rig), CorrectionParams(swaps=False)).flipped.any()


def test_3d_check_finds_swap_and_association_reports_it():
    rig = ring_rig(5)
    people = [walker(-1.0, 0.3, 0.4), walker(1.0, -0.2, 2.5)]
    views, row = frame_views(rig, people, swap_cam=3, group="legs")
    groups = [np.flatnonzero(np.arange(len(views)) % 2 == p) for p in range(2)]  # project_all order
    flips = swaps_against_skeletons(views, groups, SK, tau_m=0.1)
    assert flips[row, list(SK.limb_pairs).index("legs")] and flips.sum() == 1
    assoc = associate(rig, SK, views)
    assert assoc.flipped[row].any() and assoc.flipped.sum() == 1
    assert len(assoc.triangulations) == 2


def test_repair_rates_on_the_lab_preset():
    """Injected swaps are mostly repaired, and correct poses are almost never flipped."""
    injected = repaired = false = correct = 0
    for seed in range(2):
        scene = make_scene("lab", seed=seed, frames=20)
        for frame, truth in zip(scene.detections, scene.truth):
            views = PoseViews.from_frame(scene.rig, frame.poses, 25)
            flipped = associate(scene.rig, SK, views).flipped
            errs = np.concatenate([c.errors for c in truth.cameras])
            real = (errs & ErrorFlag.FALSE_POSITIVE) == 0
            swapped = np.stack([(errs & ErrorFlag.SWAP_ARMS) != 0, (errs & ErrorFlag.SWAP_LEGS) != 0], axis=1)
            injected += swapped[real].sum()
            repaired += (swapped & flipped)[real].sum()
            false += (~swapped & flipped)[real].sum()
            correct += (~swapped)[real].sum()
    assert injected > 20
    assert repaired / injected > 0.7
    assert false / correct < 0.005


def test_params_validation():
    with pytest.raises(ValueError, match="tau_flip"):
        CorrectionParams(tau_flip=0)
    with pytest.raises(ValueError, match="tau_m_match"):
        CorrectionParams(tau_m_match=-1)


def _reference_consensus(views, members, pairs, gate, ratio, max_poses=8):
    """NumPy transcription of the compiled swap consensus (the specification it is tested against)."""
    from skeletrack.costs import point_ray_distance
    from skeletrack.triangulation import _closest_midpoints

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
    X = _closest_midpoints(o[ha][:, None, None, :], rays[ha, 0], o[hb][:, None, None, :], rays[hb, hs])
    X = np.where((ok[ha, 0] & ok[hb, hs])[..., None], X, np.nan)
    with np.errstate(invalid="ignore"):
        d = point_ray_distance(X[:, None, None], o[None, :, None, None, None, :], rays[None])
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
    from skeletrack import _swap_consensus

    scene = make_scene(preset, seed=4, frames=frames)
    checked = 0
    for frame in scene.detections:
        views = PoseViews.from_frame(scene.rig, frame.poses, 25)
        for members in associate(scene.rig, SK, views).groups.values():
            if len(set(views.cam[members].tolist())) < 3:
                continue
            for name, pairs in SK.limb_pairs.items():
                want = _reference_consensus(views, members, pairs, 0.1, 0.5, max_poses)
                got = _swap_consensus.consensus(views.centers[members], views.dirs[members], views.valid[members],
                                                pairs.astype(np.int64), 0.1, 0.5, max_poses)
                np.testing.assert_array_equal(got, want)
                checked += 1
    assert checked > 100


def _reference_swap_scores(views, num_cameras, tau):
    """NumPy transcription of Eq. 8-10 (the specification of the compiled swap scores)."""
    from skeletrack.costs import pairwise_2d2d, ray_ray_distance

    n = len(views)
    _, shared, _ = pairwise_2d2d(views)
    i, k, mean, _, _, _ = views.pair_summary()
    full = np.full((n, n), np.inf)
    full[i, k] = full[k, i] = mean
    out = {}
    for name, pairs in SK.limb_pairs.items():
        limb, swap = pairs.ravel(), pairs[:, ::-1].ravel()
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
                                             ray_ray_distance(views.centers[p], views.dirs[p, ja], views.centers[q],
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
