"""Bottom-up grouping (OpenPose's greedy parse) on constructed candidates and affinities."""

import numpy as np
import pytest

from skeletrack.grouping import (
    BODY25_ASSEMBLY_ORDER,
    BODY25_PAF_LIMBS,
    GroupingParams,
    group_candidate_indices,
    group_candidates,
)
from skeletrack.structures import check_keypoints

# A 4-joint arm: 0 neck, 1 shoulder, 2 elbow, 3 wrist.
ARM = [(0, 1), (1, 2), (2, 3)]
RAW = GroupingParams(paf_power=1.0)  # scores as given, to keep thresholds readable


def cands(*rows):
    """Candidates of one joint: rows of (x, y, score)."""
    return np.array(rows, dtype=float).reshape(-1, 3)


def arm_people(xs, score=0.9):
    """Per joint, one candidate per person x in ``xs``, joints 50 px apart vertically."""
    return [cands(*[(x, 100.0 + 50 * j, score) for x in xs]) for j in range(4)]


def test_two_people_side_by_side_give_two_clean_poses():
    c = arm_people([100.0, 300.0])
    a = [np.array([[0.9, 0.0], [0.0, 0.8]])] * 3
    poses = group_candidates(c, a, ARM, 4, RAW)
    assert poses.shape == (2, 4, 3)
    assert np.all(poses[:, :, 2] == 0.9)
    np.testing.assert_array_equal(poses[0, :, 0], 100.0)
    np.testing.assert_array_equal(poses[1, :, 0], 300.0)
    np.testing.assert_array_equal(poses[0, :, 1], [100, 150, 200, 250])
    np.testing.assert_array_equal(check_keypoints(poses, 4), poses)


def test_power_keeps_the_grouping_and_confidences_are_candidate_scores():
    c = arm_people([100.0, 300.0])
    c[2][1, 2] = 0.42
    a = [np.array([[0.9, 0.1], [0.2, 0.8]])] * 3
    for params in (RAW, GroupingParams(paf_power=0.2)):
        idx = group_candidate_indices(c, a, ARM, 4, params)
        np.testing.assert_array_equal(idx, [[0, 0, 0, 0], [1, 1, 1, 1]])
    assert group_candidates(c, a, ARM, 4)[1, 2, 2] == 0.42


def test_missing_elbow_wrist_affinity_drops_the_wrist():
    c = arm_people([100.0])
    a = [np.array([[0.9]]), np.array([[0.9]]), np.array([[0.0]])]
    poses = group_candidates(c, a, ARM, 4, RAW)
    assert poses.shape == (1, 4, 3)
    assert np.all(np.isnan(poses[0, 3, :2])) and poses[0, 3, 2] == 0
    assert np.all(np.isfinite(poses[0, :3, :2]))


def test_missing_limb_splits_the_rest_of_the_chain_into_another_person():
    # 5 joints: the arm plus a hand tip. Without elbow-wrist, wrist and tip form their own
    # 2-joint person: pruned at OpenPose's min_joints=3, visible as a split at 2.
    limbs = ARM + [(3, 4)]
    c = [cands((100.0, 100.0 + 50 * j, 0.9)) for j in range(5)]
    a = [np.array([[0.9]]), np.array([[0.9]]), np.array([[0.0]]), np.array([[0.9]])]
    assert group_candidate_indices(c, a, limbs, 5, RAW).tolist() == [[0, 0, 0, -1, -1]]
    split = group_candidate_indices(c, a, limbs, 5, GroupingParams(paf_power=1.0, min_joints=2))
    assert split.tolist() == [[0, 0, 0, -1, -1], [-1, -1, -1, 0, 0]]


def test_crossed_forearms_take_the_higher_affinity_pairing():
    # Elbows at x 100 and 300; the wrists are crossed in the candidate list (wrist 0 is at x 300).
    c = arm_people([100.0, 300.0])
    c[3] = cands((300.0, 250.0, 0.9), (100.0, 250.0, 0.9))
    straight = np.array([[0.9, 0.0], [0.0, 0.9]])
    forearm = np.array([[0.3, 0.8], [0.85, 0.4]])  # right pairing: elbow 0-wrist 1, elbow 1-wrist 0
    poses = group_candidates(c, [straight, straight, forearm], ARM, 4, RAW)
    np.testing.assert_array_equal(poses[:, 3, 0], [100.0, 300.0])


def test_each_candidate_is_used_once_per_limb_type_greedily():
    # Greedy by score, not an optimal matching: (0, 0) at 0.9 goes first, which leaves (1, 1) at
    # 0.1; the matching (0, 1) + (1, 0) would total 1.5 against 1.0.
    c = arm_people([100.0, 300.0])
    straight = np.array([[0.9, 0.0], [0.0, 0.9]])
    forearm = np.array([[0.9, 0.8], [0.7, 0.1]])
    idx = group_candidate_indices(c, [straight, straight, forearm], ARM, 4, RAW)
    assert idx[:, 3].tolist() == [0, 1]


def test_one_neck_connects_one_shoulder_per_limb_type_but_serves_every_limb_type():
    # joints 0 neck, 1 right shoulder, 2 left shoulder; one neck, two right-shoulder candidates.
    c = [cands((200, 100, 0.9)), cands((150, 100, 0.9), (160, 100, 0.8)), cands((250, 100, 0.9))]
    a = [np.array([[0.7, 0.9]]), np.array([[0.8]])]
    idx = group_candidate_indices(c, a, [(0, 1), (0, 2)], 3, RAW)
    assert idx.tolist() == [[0, 1, 0]]  # the better shoulder; the other is connected to nobody


def test_unconnected_candidates_are_dropped():
    c = arm_people([100.0])
    c[1] = cands((100.0, 150.0, 0.9), (500.0, 500.0, 0.99))
    a = [np.array([[0.9, 0.0]]), np.array([[0.9], [0.0]]), np.array([[0.9]])]
    poses = group_candidates(c, a, ARM, 4, RAW)
    assert len(poses) == 1 and poses[0, 1, 0] == 100.0


def test_partial_people_without_common_joints_merge():
    # joints 0 neck, 1 shoulder, 2 nose, 3 ear; neck-nose is missing, shoulder-ear (a redundant
    # limb, visited last) joins {neck, shoulder} and {nose, ear}.
    limbs = [(0, 1), (0, 2), (2, 3), (1, 3)]
    c = [cands((100.0, 10.0 * j, 0.9)) for j in range(4)]
    linked = [np.array([[0.9]]), np.array([[0.0]]), np.array([[0.9]]), np.array([[0.6]])]
    assert group_candidate_indices(c, linked, limbs, 4, RAW).tolist() == [[0, 0, 0, 0]]
    apart = linked[:3] + [np.array([[0.0]])]
    two = GroupingParams(paf_power=1.0, min_joints=2)
    assert group_candidate_indices(c, apart, limbs, 4, two).tolist() == [[0, 0, -1, -1], [-1, -1, 0, 0]]
    assert len(group_candidate_indices(c, apart, limbs, 4, RAW)) == 0  # both below 3 joints


def test_partial_people_sharing_a_joint_type_do_not_merge():
    # Visit (0, 1), (2, 3), (3, 0), then (1, 2): the second person has taken the other candidate of
    # joint 0, so joining through (1, 2) would give one body two joint-0s; both stay apart.
    limbs = [(0, 1), (2, 3), (3, 0), (1, 2)]
    c = [cands((100, 0, 0.9), (300, 0, 0.9)), cands((100, 10, 0.9)), cands((300, 20, 0.9)),
         cands((300, 30, 0.9))]
    a = [np.array([[0.9], [0.0]]), np.array([[0.9]]), np.array([[0.0, 0.9]]), np.array([[0.9]])]
    idx = group_candidate_indices(c, a, limbs, 4, GroupingParams(paf_power=1.0, min_joints=2))
    assert idx.tolist() == [[0, 0, -1, -1], [1, -1, 0, 0]]


def test_assembly_order_changes_who_is_extended():
    # The same data visited leaf-first starts two people and merges them: one person either way.
    c = arm_people([100.0])
    a = [np.array([[0.9]])] * 3
    assert group_candidate_indices(c, a, ARM, 4, RAW, order=[2, 0, 1]).tolist() == [[0, 0, 0, 0]]
    with pytest.raises(ValueError, match="permutation"):
        group_candidate_indices(c, a, ARM, 4, RAW, order=[0, 0, 1])


def test_paf_threshold_applies_to_powered_scores():
    c = arm_people([100.0])
    a = [np.array([[0.9]]), np.array([[0.9]]), np.array([[0.05]])]  # 0.05 ** 0.2 = 0.549
    has_wrist = lambda p: bool(group_candidates(c, a, ARM, 4, p)[0, 3, 2] > 0)  # noqa: E731
    assert has_wrist(GroupingParams())
    assert has_wrist(GroupingParams(min_paf_score=0.5))
    assert not has_wrist(GroupingParams(min_paf_score=0.6))
    assert not has_wrist(GroupingParams(paf_power=1.0, min_paf_score=0.1))
    a[2] = np.array([[-0.5]])  # never positive, never a connection
    assert not has_wrist(GroupingParams())


def test_people_below_min_joints_or_min_mean_score_are_dropped():
    c = arm_people([100.0], score=0.2)
    a = [np.array([[0.3]])] * 3
    # mean score = (4 * 0.2 + 3 * 0.3) / 4 = 0.425 with raw scores
    assert len(group_candidates(c, a, ARM, 4, GroupingParams(paf_power=1.0, min_mean_score=0.42))) == 1
    assert len(group_candidates(c, a, ARM, 4, GroupingParams(paf_power=1.0, min_mean_score=0.43))) == 0
    assert len(group_candidates(c, a, ARM, 4, GroupingParams(paf_power=1.0, min_joints=5))) == 0
    assert len(group_candidates(c, a, ARM, 4, GroupingParams(paf_power=1.0, min_joints=4))) == 1


def test_empty_inputs_give_no_people():
    empty = [np.zeros((0, 3))] * 4
    out = group_candidates(empty, [np.zeros((0, 0))] * 3, ARM, 4)
    assert out.shape == (0, 4, 3)
    c = arm_people([100.0])
    c[0] = np.zeros((0, 3))
    out = group_candidates(c, [np.zeros((0, 1)), np.array([[0.9]]), np.array([[0.9]])], ARM, 4)
    assert out.shape == (1, 4, 3) and out[0, 0, 2] == 0


def test_a_full_body25_person():
    rng = np.random.default_rng(0)
    c = [cands((*rng.uniform(0, 1000, 2), 0.8)) for _ in range(25)]
    a = [np.array([[0.7]]) for _ in BODY25_PAF_LIMBS]
    poses = group_candidates(c, a, BODY25_PAF_LIMBS, 25, order=BODY25_ASSEMBLY_ORDER)
    assert poses.shape == (1, 25, 3)
    np.testing.assert_array_equal(poses[0], np.concatenate(c))


def test_body25_assembly_order_grows_a_tree_from_the_neck():
    limbs = [BODY25_PAF_LIMBS[i] for i in BODY25_ASSEMBLY_ORDER]
    assert sorted(BODY25_ASSEMBLY_ORDER) == list(range(26)) and len(set(BODY25_PAF_LIMBS)) == 26
    assert limbs[0] == (1, 8)
    reached = {1}
    for a, b in limbs:
        assert a in reached, (a, b)  # every limb starts from a joint already reached
        reached.add(b)
    assert reached == set(range(25))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"paf_power": 0.0}, "paf_power"),
        ({"paf_power": float("nan")}, "paf_power"),
        ({"min_paf_score": -0.1}, "min_paf_score"),
        ({"min_joints": 0}, "min_joints"),
        ({"min_joints": 2.5}, "min_joints"),
        ({"min_mean_score": float("inf")}, "min_mean_score"),
    ],
)
def test_params_are_validated(kwargs, match):
    with pytest.raises(ValueError, match=match):
        GroupingParams(**kwargs)


def test_inconsistent_inputs_raise():
    c = arm_people([100.0, 300.0])
    a = [np.eye(2)] * 3
    with pytest.raises(ValueError, match="one array per joint"):
        group_candidates(c[:3], a, ARM, 4)
    with pytest.raises(ValueError, match=r"affinities\[1\].*\(2, 2\); got \(2, 3\)"):
        group_candidates(c, [a[0], np.ones((2, 3)), a[2]], ARM, 4)
    with pytest.raises(ValueError, match="one matrix per limb"):
        group_candidates(c, a[:2], ARM, 4)
    with pytest.raises(ValueError, match=r"candidates\[2\] must be \(n_j, 3\)"):
        group_candidates(c[:2] + [np.ones((2, 2))] + c[3:], a, ARM, 4)
    with pytest.raises(ValueError, match="distinct joints"):
        group_candidates(c, a, [(0, 1), (1, 1), (2, 3)], 4)
    with pytest.raises(ValueError, match="NaN"):
        group_candidates(c, [a[0], np.full((2, 2), np.nan), a[2]], ARM, 4)
    bad = [x.copy() for x in c]
    bad[1][0, 0] = np.inf
    with pytest.raises(ValueError, match="non-finite"):
        group_candidates(bad, a, ARM, 4)
