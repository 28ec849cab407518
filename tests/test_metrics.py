"""Tests of skeletrack.metrics: association accuracy, matching and MPJPE, PCP and its protocol."""

from __future__ import annotations

import json

import numpy as np
import pytest

from skeletrack.metrics import (
    PART_NAMES,
    AssociationScores,
    MPJPEResult,
    association_scores,
    evaluate_pcp,
    match_skeletons,
    mpjpe,
    pcp_parts,
    pool,
    pose_distance_matrix,
    same_person_matrix,
    true_pose_labels,
)
from skeletrack.skeleton import get_skeleton

SHELF = get_skeleton("shelf14")
BODY = SHELF.reference_pose()  # (14, 3) metres, every joint defined
PART = {name: i for i, name in enumerate(PART_NAMES)}


def body_at(x: float, y: float = 0.0) -> np.ndarray:
    """The reference body standing at (x, y), (14, 3) metres."""
    return BODY + np.array([x, y, 0.0])


# ----------------------------------------------------------------------------- association


def test_association_two_people_two_cameras_one_wrong_label():
    # Poses: cam0 person A, cam0 person B, cam1 person A, cam1 person B; the last one is
    # wrongly given A's label. Pairs: (0,2) TP; (0,3), (2,3) FP; (1,3) FN; (0,1), (1,2) TN.
    s = association_scores(np.array([0, 1, 0, 0]), np.array([0, 1, 0, 1]))
    assert (s.tp, s.fp, s.fn, s.tn) == (1, 2, 1, 2)
    assert s.num_pairs == 6
    assert s.accuracy == pytest.approx(3 / 6)
    assert s.precision == pytest.approx(1 / 3)
    assert s.recall == pytest.approx(1 / 2)
    assert s.f1 == pytest.approx(0.4)  # 2 tp / (2 tp + fp + fn) = 2 / 5


def test_association_perfect_and_label_values_do_not_matter():
    s = association_scores(np.array([7, 3, 7, 3]), np.array([0, 1, 0, 1]))
    assert (s.tp, s.fp, s.fn, s.tn) == (2, 0, 0, 4)
    assert s.accuracy == 1.0 and s.f1 == 1.0


def test_association_negative_labels_are_unique():
    # Four unassociated poses of four different people: nothing to find, nothing claimed.
    s = association_scores(np.full(4, -1), np.array([-1, -1, -1, -1]))
    assert (s.tp, s.fp, s.fn, s.tn) == (0, 0, 0, 6)
    assert s.accuracy == 1.0
    assert (s.precision, s.recall, s.f1) == (1.0, 1.0, 1.0)
    # -1 predictions never associate with each other: a missed pair, not a hit.
    s = association_scores(np.array([-1, -1]), np.array([5, 5]))
    assert (s.tp, s.fp, s.fn, s.tn) == (0, 0, 1, 0)
    assert (s.precision, s.recall, s.f1) == (1.0, 0.0, 0.0)
    # Two false-positive poses (true -1 and -2) associated together: a false positive pair.
    s = association_scores(np.array([4, 4]), np.array([-1, -2]))
    assert (s.tp, s.fp, s.fn, s.tn) == (0, 1, 0, 0)
    assert (s.precision, s.recall, s.f1) == (0.0, 1.0, 0.0)


def test_association_too_few_poses_has_no_accuracy():
    s = association_scores(np.array([0]), np.array([0]))
    assert s.num_pairs == 0 and np.isnan(s.accuracy) and s.f1 == 1.0
    assert association_scores(np.array([], dtype=int), np.array([], dtype=int)).num_pairs == 0


def test_association_pooling_sums_counts():
    a = association_scores(np.array([0, 1, 0, 0]), np.array([0, 1, 0, 1]))  # 3 of 6 right
    b = association_scores(np.array([2, 2]), np.array([0, 0]))  # 1 of 1 right
    pooled = pool([a, b])
    assert pooled == a + b == sum([a, b]) == AssociationScores(tp=2, fp=2, fn=1, tn=2)
    # Pair-weighted, not the mean of the per-frame accuracies (0.75).
    assert pooled.accuracy == pytest.approx(4 / 7)
    assert pooled.f1 == pytest.approx(4 / 7)  # 2*2 / (2*2 + 2 + 1)


def test_association_counts_equal_the_pair_matrix():
    rng = np.random.default_rng(0)
    for n in (2, 17, 120):
        pred = rng.integers(-1, 6, size=n)
        true = rng.integers(-1, 6, size=n)
        iu = np.triu_indices(n, 1)
        p, t = same_person_matrix(pred)[iu], same_person_matrix(true)[iu]
        s = association_scores(pred, true)
        assert (s.tp, s.fp, s.fn, s.tn) == (
            int(np.sum(p & t)), int(np.sum(p & ~t)), int(np.sum(~p & t)), int(np.sum(~p & ~t))
        )


def test_association_accepts_integral_floats_and_rejects_bad_input():
    s = association_scores(np.array([0.0, 0.0, 1.0]), np.array([0, 0, 1]))
    assert s.accuracy == 1.0
    with pytest.raises(ValueError, match=r"pred_labels and true_labels .* got \(3,\) and \(2,\)"):
        association_scores(np.array([0, 0, 1]), np.array([0, 0]))
    with pytest.raises(ValueError, match=r"pred_labels must be \(N,\).*\(2, 2\)"):
        association_scores(np.zeros((2, 2), dtype=int), np.zeros(4, dtype=int))
    with pytest.raises(ValueError, match="true_labels must hold integer labels"):
        association_scores(np.array([0, 1]), np.array([0.5, 1.0]))


def test_same_person_matrix():
    m = same_person_matrix(np.array([0, -1, 0, -1]))
    assert m.shape == (4, 4) and (m == m.T).all() and not m.diagonal().any()
    assert m[0, 2] and m.sum() == 2


def test_true_pose_labels_seventy_percent_rule():
    owners = np.array([
        [3] * 7 + [5] * 3,   # 70 %: person 3
        [3] * 6 + [5] * 4,   # 60 %: fused, unique
        [-1] * 10,           # clutter
        [5] * 10,
    ])
    np.testing.assert_array_equal(true_pose_labels(owners), [3, -1, -1, 5])
    # Undetected joints do not count: 6 of 8 detected joints is 75 %.
    detected = np.ones((1, 10), dtype=bool)
    detected[0, 6:8] = False
    np.testing.assert_array_equal(true_pose_labels(owners[1:2], detected), [3])
    # A pose without a detected joint belongs to nobody.
    np.testing.assert_array_equal(true_pose_labels(owners[:1], np.zeros((1, 10), bool)), [-1])
    with pytest.raises(ValueError, match=r"min_share must be in \(0.5, 1\]"):
        true_pose_labels(owners, min_share=0.5)


# ----------------------------------------------------------------------------- matching, MPJPE


def test_mpjpe_known_offset():
    true = np.stack([body_at(0.0), body_at(2.0)])
    result = mpjpe(true + [0.0, 0.1, 0.0], true)
    assert result.mpjpe_m == pytest.approx(0.1)
    np.testing.assert_allclose(result.per_joint_m, 0.1)
    assert (result.num_matched, result.num_false_positives, result.num_misses) == (2, 0, 0)


def test_matching_undoes_swapped_order():
    true = np.stack([body_at(0.0), body_at(2.0)])
    pred = np.stack([body_at(2.0) + [0.0, 0.0, 0.1], body_at(0.0) + [0.0, 0.05, 0.0]])
    m = match_skeletons(pred, true)
    np.testing.assert_array_equal(m.pairs, [[1, 0], [0, 1]])
    np.testing.assert_allclose(m.cost_m, [0.05, 0.1])
    assert mpjpe(pred, true).mpjpe_m == pytest.approx(0.075)


def test_matching_is_globally_optimal_not_greedy():
    # Greedy would take the closest pair (0.6 -> 1.0, 0.4 m) and then 1.5 -> 0.0 (1.5 m), 1.9 m
    # in total; the assignment pairs 0.6 -> 0.0 and 1.5 -> 1.0, 1.1 m.
    true = np.stack([body_at(0.0), body_at(1.0)])
    pred = np.stack([body_at(0.6), body_at(1.5)])
    m = match_skeletons(pred, true)
    np.testing.assert_array_equal(m.pairs, [[0, 0], [1, 1]])
    np.testing.assert_allclose(m.cost_m, [0.6, 0.5])


def test_missing_joints_are_ignored():
    true = body_at(0.0)[None].copy()
    pred = true + [0.1, 0.0, 0.0]
    pred[0, 6] = np.nan  # a missing predicted wrist
    pred[0, 7] = [9.0, 9.0, 9.0]  # a wild elbow ...
    true[0, 7] = np.nan  # ... whose truth is missing
    result = mpjpe(pred, true)
    assert result.mpjpe_m == pytest.approx(0.1)
    assert np.isnan(result.per_joint_m[[6, 7]]).all()
    assert np.isfinite(result.errors_m).sum() == 12
    assert pose_distance_matrix(pred, true)[0, 0] == pytest.approx(0.1)


def test_matching_gate_and_no_common_joint():
    true = body_at(0.0)[None]
    far = body_at(1.0)[None]
    assert match_skeletons(far, true).pairs.shape == (1, 2)
    gated = mpjpe(far, true, gate_m=0.5)
    assert (gated.num_matched, gated.num_false_positives, gated.num_misses) == (0, 1, 1)
    assert np.isnan(gated.mpjpe_m)
    # No joint in common: no distance, never a match.
    disjoint_pred, disjoint_true = true.copy(), true.copy()
    disjoint_pred[0, :7] = np.nan
    disjoint_true[0, 7:] = np.nan
    assert np.isinf(pose_distance_matrix(disjoint_pred, disjoint_true)[0, 0])
    m = match_skeletons(disjoint_pred, disjoint_true)
    np.testing.assert_array_equal(m.unmatched_pred, [0])
    np.testing.assert_array_equal(m.unmatched_true, [0])


def test_gated_matching_takes_as_many_pairs_as_possible():
    # Prediction 0 is within the gate of both truths, prediction 1 only of truth 1.
    true = np.stack([body_at(0.0), body_at(1.0)])
    pred = np.stack([body_at(0.45), body_at(1.6)])
    m = match_skeletons(pred, true, gate_m=0.7)
    np.testing.assert_array_equal(m.pairs, [[0, 0], [1, 1]])


def test_mpjpe_empty_frames_and_pooling():
    true = np.stack([body_at(0.0), body_at(2.0)])
    nothing = mpjpe(np.zeros((0, 14, 3)), true)
    assert (nothing.num_matched, nothing.num_misses) == (0, 2) and np.isnan(nothing.mpjpe_m)
    ghosts = mpjpe(true, np.zeros((0, 14, 3)))
    assert ghosts.num_false_positives == 2
    one = mpjpe(true[:1] + [0.2, 0.0, 0.0], true[:1])
    pooled = pool([nothing, one, ghosts])
    assert isinstance(pooled, MPJPEResult)
    assert (pooled.num_matched, pooled.num_misses, pooled.num_false_positives) == (1, 2, 2)
    assert pooled.mpjpe_m == pytest.approx(0.2)
    assert sum([one, one]).num_matched == 2


def test_matching_rejects_bad_input():
    with pytest.raises(ValueError, match=r"same joints .* got \(1, 14, 3\) and \(2, 13, 3\)"):
        mpjpe(np.zeros((1, 14, 3)), np.zeros((2, 13, 3)))
    with pytest.raises(ValueError, match=r"pred must be \(K, 14, 3\); got \(14, 3\)"):
        match_skeletons(np.zeros((14, 3)), np.zeros((1, 14, 3)))
    with pytest.raises(ValueError, match="infinite"):
        mpjpe(np.full((1, 14, 3), np.inf), np.zeros((1, 14, 3)))
    with pytest.raises(ValueError, match="gate_m must be a positive distance"):
        match_skeletons(np.zeros((1, 14, 3)), np.zeros((1, 14, 3)), gate_m=0.0)
    with pytest.raises(ValueError, match="cannot pool"):
        _ = mpjpe(np.zeros((1, 14, 3)), np.zeros((1, 14, 3))) + mpjpe(np.zeros((1, 3, 3)), np.zeros((1, 3, 3)))


# ----------------------------------------------------------------------------- PCP, one person


def test_pcp_perfect_prediction():
    average, strict, valid = pcp_parts(BODY, BODY)
    assert average.shape == strict.shape == valid.shape == (10,)
    assert average.all() and strict.all() and valid.all()


def test_pcp_elbow_moved_by_0_6_upper_arm():
    shoulder, elbow, wrist = BODY[9], BODY[10], BODY[11]  # left arm
    upper = np.linalg.norm(shoulder - elbow)
    lower = np.linalg.norm(elbow - wrist)
    assert lower < upper  # the hand computation below relies on it
    pred = BODY.copy()
    pred[10] += [0.6 * upper, 0.0, 0.0]
    average, strict, _ = pcp_parts(pred, BODY)
    # Strict: the elbow error 0.6 L_upper exceeds half of either arm segment.
    assert not strict[PART["Upper arm L"]] and not strict[PART["Lower arm L"]]
    assert strict.sum() == 8
    # Average: upper (0 + 0.6 L_u) / 2 = 0.3 L_u <= 0.5 L_u; lower 0.3 L_u = 0.090 <= 0.5 L_l = 0.126.
    assert 0.3 * upper <= 0.5 * lower
    assert average.all()
    # Moved by 1.2 L_upper: 0.6 L_u exceeds 0.5 L_u and 0.5 L_l, both arm parts fail on average too.
    pred[10] = BODY[10] + [1.2 * upper, 0.0, 0.0]
    average, strict, _ = pcp_parts(pred, BODY)
    assert not average[PART["Upper arm L"]] and not average[PART["Lower arm L"]]
    assert average.sum() == 8 and strict.sum() == 8


def test_pcp_boundary_is_inclusive_by_default():
    gt = BODY.copy()
    gt[0] = gt[1] - [0.0, 0.0, 0.5]  # right lower leg of exactly 0.5 m, half length 0.25 m
    pred = gt.copy()
    pred[0] += [0.0, 0.0, 0.25]  # ankle error exactly 0.25 m, knee exact
    leg = PART["Lower leg R"]
    average, strict, _ = pcp_parts(pred, gt)
    assert strict[leg] and average[leg]
    average, strict, _ = pcp_parts(pred, gt, inclusive=False)  # 4D Association's <
    assert not strict[leg] and average[leg]  # average: mean error 0.125 < 0.25
    pred[0] = gt[0] + [0.0, 0.0, 0.5]  # mean error (0 + 0.5) / 2 = 0.25 exactly
    assert pcp_parts(pred, gt).average[leg]
    assert not pcp_parts(pred, gt, inclusive=False).average[leg]


def test_pcp_missing_predicted_joint_is_wrong_and_missing_truth_is_not_counted():
    pred = BODY.copy()
    pred[10] = np.nan
    average, strict, valid = pcp_parts(pred, BODY)
    wrong = [PART["Upper arm L"], PART["Lower arm L"]]
    assert not average[wrong].any() and not strict[wrong].any() and valid.all()
    assert average.sum() == 8
    pred = BODY.copy()
    pred[2] = np.nan  # no right hip: right upper leg and the torso (mid-hip) are wrong
    average, _, _ = pcp_parts(pred, BODY)
    assert not average[PART["Upper leg R"]] and not average[PART["Torso"]] and average.sum() == 8
    gt = BODY.copy()
    gt[13] = np.nan
    average, strict, valid = pcp_parts(BODY, gt)
    assert not valid[PART["Head"]] and valid.sum() == 9 and not average[PART["Head"]]


def test_pcp_torso_uses_given_mid_hip():
    mid = 0.5 * (BODY[2] + BODY[3])
    assert pcp_parts(BODY, BODY, mid).strict.all()
    # A true mid-hip 0.6 m forward: the predicted (hip-mean) mid-hip is 0.6 m off while half the
    # true torso is |(0.6, 0, -0.59) - (0.02, 0, 0)| / 2 = 0.41 m: strict fails, average 0.3 passes.
    moved = mid + [0.6, 0.0, 0.0]
    average, strict, _ = pcp_parts(BODY, BODY, moved)
    assert not strict[PART["Torso"]] and average[PART["Torso"]] and strict.sum() == 9
    assert not pcp_parts(BODY, BODY, pred_midhip=mid + [0.5, 0.0, 0.0]).strict[PART["Torso"]]


def test_pcp_parts_rejects_bad_shapes():
    with pytest.raises(ValueError, match=r"pred14 must be \(K, 14, 3\); got \(1, 15, 3\)"):
        pcp_parts(np.zeros((15, 3)), BODY)
    with pytest.raises(ValueError, match=r"gt_midhip must be \(3,\); got \(2,\)"):
        pcp_parts(BODY, BODY, np.zeros(2))


# ----------------------------------------------------------------------------- Shelf protocol


def test_evaluate_frame_without_prediction_scores_zero():
    gt = [(np.array([0]), body_at(0.0)[None])] * 3
    preds = [body_at(0.0)[None], np.zeros((0, 14, 3)), []]
    report = evaluate_pcp(preds, gt, actors=(0,))
    row = report.actor_row(0)
    np.testing.assert_allclose(report.average_pct[row], 100 / 3)
    np.testing.assert_allclose(report.strict_pct[row], 100 / 3)
    assert report.num_person_frames[row] == 3
    assert report.mpjpe_m[row] == pytest.approx(0.0)  # only the frame with a prediction
    assert (report.num_predictions, report.num_false_positives, report.num_misses) == (1, 0, 2)


def _four_actor_scene() -> tuple[list, list]:
    """Actors 0-3 two metres apart; actor 0 exact, 1 with an elbow off by 0.6 upper arm, 2 with
    no left elbow, 3 (actor 4) without a prediction near it; plus one ghost far away."""
    gts = np.stack([body_at(2.0 * i) for i in range(4)])
    upper = np.linalg.norm(BODY[9] - BODY[10])
    pred = gts[:3].copy()
    pred[1, 10] += [0.0, 0.6 * upper, 0.0]
    pred[2, 10] = np.nan
    ghost = body_at(50.0)[None]
    preds = np.concatenate([pred[::-1], ghost])  # order does not matter
    return [preds], [(np.array([3, 1, 0, 2]), gts[[3, 1, 0, 2]])]


def test_evaluate_actor_averaging_and_actor_four_apart():
    report = evaluate_pcp(*_four_actor_scene())
    assert report.actor_ids == (0, 1, 2, 3)
    np.testing.assert_allclose(report.average_total_pct, [100, 100, 80, 0])
    np.testing.assert_allclose(report.strict_total_pct, [100, 80, 80, 0])
    # Headline: actors 1-3 (ids 0-2) only, unweighted.
    assert report.headline_average_total_pct == pytest.approx((100 + 100 + 80) / 3)
    assert report.headline_strict_total_pct == pytest.approx((100 + 80 + 80) / 3)
    upper_l = PART["Upper arm L"]
    assert report.headline_strict_pct[upper_l] == pytest.approx(100 / 3)
    assert report.headline_average_pct[PART["Head"]] == pytest.approx(100)
    # The ghost is a false positive, actor 4 a miss; the PCP protocol ignores both.
    assert (report.num_predictions, report.num_false_positives, report.num_misses) == (4, 1, 1)
    np.testing.assert_array_equal(report.num_person_frames, [1, 1, 1, 1])
    assert report.mpjpe_m[0] == pytest.approx(0.0)
    assert report.mpjpe_m[2] == pytest.approx(0.0)  # the missing elbow is left out
    assert report.mpjpe_m[3] > 1.0  # actor 4 took its closest prediction, 2 m away


def test_evaluate_people_may_share_their_closest_prediction():
    a, b = body_at(0.0), body_at(0.0, 0.1)
    report = evaluate_pcp([a[None]], [(np.array([0, 1]), np.stack([a, b]))], actors=(0, 1))
    # Both actors pick the single prediction; 0.1 m is within half of every part of actor 1.
    np.testing.assert_allclose(report.strict_total_pct, [100, 100])
    np.testing.assert_allclose(report.mpjpe_m, [0.0, 0.1])
    assert report.overall_mpjpe_m == pytest.approx(0.05)
    assert (report.num_false_positives, report.num_misses) == (0, 1)


def test_evaluate_false_positive_gate():
    gt = [(np.array([0]), body_at(0.0)[None])]
    pred = [body_at(0.4)[None]]  # mean joint distance 0.4 m
    loose = evaluate_pcp(pred, gt, actors=(0,), fp_gate_m=0.5)
    tight = evaluate_pcp(pred, gt, actors=(0,), fp_gate_m=0.3)
    assert (loose.num_false_positives, loose.num_misses) == (0, 0)
    assert (tight.num_false_positives, tight.num_misses) == (1, 1)
    np.testing.assert_array_equal(loose.average_pct, tight.average_pct)  # PCP ignores the gate


def test_evaluate_accepts_gt_with_mid_hip_joint_and_empty_frames():
    gt15 = np.concatenate([BODY, 0.5 * (BODY[2:3] + BODY[3:4])])[None]
    gt = [(np.array([1]), gt15), (np.zeros(0, dtype=int), np.zeros((0, 15, 3)))]
    report = evaluate_pcp([BODY[None], body_at(3.0)[None]], gt)
    assert report.actor_ids == (1,) and report.num_frames == 2
    assert report.headline_average_total_pct == 100.0
    assert report.num_false_positives == 1  # the prediction of the frame without people


def test_evaluate_inclusive_flag_reaches_the_parts():
    gt = BODY.copy()
    gt[0] = gt[1] - [0.0, 0.0, 0.5]
    pred = gt.copy()
    pred[0] += [0.0, 0.0, 0.25]
    frames = ([pred[None]], [(np.array([0]), gt[None])])
    leg = PART["Lower leg R"]
    assert evaluate_pcp(*frames, actors=(0,)).strict_pct[0, leg] == 100
    assert evaluate_pcp(*frames, actors=(0,), inclusive=False).strict_pct[0, leg] == 0


def test_report_table_and_dict():
    report = evaluate_pcp(*_four_actor_scene())
    table = report.format_table()
    for text in ("Average PCP", "Strict PCP", "Actor 1", "Actor 4", "Actors 1-3 mean",
                 "Average (total)", "Upper arm L", "Torso", "MPJPE (mm)", "False-positive skeletons: 1"):
        assert text in table
    total_rows = [line for line in table.splitlines() if line.startswith("Average (total)")]
    assert total_rows[0].split()[-5:] == ["100.0", "100.0", "80.0", "0.0", "93.3"]
    assert total_rows[1].split()[-5:] == ["100.0", "80.0", "80.0", "0.0", "86.7"]
    d = json.loads(json.dumps(report.to_dict(), allow_nan=False))
    assert d["headline"]["actors"] == [0, 1, 2]
    assert d["headline"]["average_total_pct"] == pytest.approx(280 / 3)
    assert d["actors"]["3"]["name"] == "Actor 4" and d["actors"]["3"]["average_total_pct"] == 0
    assert d["actors"]["1"]["strict_pct"]["Lower arm L"] == 0
    assert d["num_false_positives"] == 1 and d["boundary"] == "<="


def test_report_without_any_annotated_person():
    report = evaluate_pcp([np.zeros((0, 14, 3))], [(np.zeros(0, dtype=int), np.zeros((0, 14, 3)))])
    assert report.actor_ids == () and np.isnan(report.headline_average_total_pct)
    assert json.dumps(report.to_dict(), allow_nan=False)
    assert "Actors 1-3 mean" in report.format_table()


def test_evaluate_rejects_bad_input():
    gt = [(np.array([0]), BODY[None])]
    with pytest.raises(ValueError, match="one entry per frame; got 2 and 1"):
        evaluate_pcp([BODY[None]] * 2, gt)
    with pytest.raises(ValueError, match=r"pred_frames\[0\] must be \(K, 14, 3\); got \(1, 25, 3\)"):
        evaluate_pcp([np.zeros((1, 25, 3))], gt)
    with pytest.raises(ValueError, match=r"gt_frames\[0\] joints must be .* P = 2 ids; got \(1, 14, 3\)"):
        evaluate_pcp([BODY[None]], [(np.array([0, 1]), BODY[None])])
    with pytest.raises(ValueError, match=r"gt_frames\[0\] must be a pair"):
        evaluate_pcp([BODY[None]], [BODY[None]])
    with pytest.raises(ValueError, match="fp_gate_m must be a positive"):
        evaluate_pcp([BODY[None]], gt, fp_gate_m=-1.0)
