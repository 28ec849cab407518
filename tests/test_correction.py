import numpy as np
import pytest

from skeletrack.association import limb_consensus
from skeletrack.correction import CorrectionParams, correct_swaps, exchange_limbs
from skeletrack.costs import PoseViews
from skeletrack.frame import associate_views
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
    flips = limb_consensus(views, groups, SK, tau_m=0.1)
    assert flips[row, list(SK.limb_pairs).index("legs")] and flips.sum() == 1
    assoc = associate_views(rig, SK, views)
    assert assoc.flipped[row].any() and assoc.flipped.sum() == 1
    assert len(assoc.triangulations) == 2


def test_repair_rates_on_the_lab_preset():
    """Injected swaps are mostly repaired, and correct poses are almost never flipped."""
    injected = repaired = false = correct = 0
    for seed in range(2):
        scene = make_scene("lab", seed=seed, frames=20)
        for frame, truth in zip(scene.detections, scene.truth):
            views = PoseViews.from_frame(scene.rig, frame.poses, 25)
            flipped = associate_views(scene.rig, SK, views).flipped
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
