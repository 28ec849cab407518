"""The first round's ground-plane costs (skeletrack.selfcal.ground): homography fit, foot points, the
costs telling true tracklet pairs from wrong ones under a wrong rig, and the epipolar fallback for
camera pairs that see no feet. Seeded, small scenes."""

from __future__ import annotations

import numpy as np
import pytest

from skeletrack.selfcal import SelfCalParams, calibrate, rig_errors
from skeletrack.selfcal import calibration as calibrate_module
from skeletrack.selfcal import ground as ground_module
from skeletrack.selfcal.ground import (fit_homography, floor_homographies, floor_plane, foot_joints, foot_points,
                                      ground_costs, transfer_error)
from skeletrack.selfcal.matching import cluster_tracklets, tracklet_costs, tracklet_index
from skeletrack.selfcal.report import grouping_errors, tracklet_people
from skeletrack.skeleton import get_skeleton
from skeletrack.structures import DetectionSequence, FrameDetections
from skeletrack.synthetic import make_scene


def _apply(H, x):
    h = np.c_[x, np.ones(len(x))] @ H.T
    return h[:, :2] / h[:, 2:]


def test_fit_homography_recovers_a_plane_through_outliers():
    rng = np.random.default_rng(0)
    H = np.array([[0.9, 0.1, 40.0], [-0.05, 1.1, -20.0], [1e-4, 2e-4, 1.0]])
    x1 = rng.uniform(0, 1000, (400, 2))
    x2 = _apply(H, x1) + rng.normal(0, 1.0, (400, 2))
    wrong = rng.random(400) < 0.4
    x2[wrong] = rng.uniform(0, 1000, (int(wrong.sum()), 2))
    est, share = fit_homography(x1, x2, threshold_px=4.0)
    assert est is not None and 0.5 < share < 0.7
    right = ~wrong
    err = transfer_error(est, x1[right], x2[right], 100.0, 100.0)  # share of a 100 px pose
    assert np.median(err) < 0.015
    assert np.median(transfer_error(est, x1[wrong], x2[wrong], 100.0, 100.0)) > 1.0
    assert fit_homography(x1[:10], x2[:10], 4.0) == (None, 0.0)  # too few points: no model


def test_foot_points_need_enough_foot_joints():
    body25, shelf = get_skeleton("body25"), get_skeleton("shelf14")
    assert [body25.joints[j] for j in foot_joints(body25)] == ["RAnkle", "LAnkle", "LBigToe", "LSmallToe", "LHeel",
                                                               "RBigToe", "RSmallToe", "RHeel"]
    assert len(foot_joints(shelf)) == 2 and len(foot_joints(get_skeleton("coco17"))) == 2
    scene = make_scene("lab", seed=0, frames=20)
    params = SelfCalParams()
    index = tracklet_index(scene.detections, params)
    feet = foot_points(index, scene.detections.skeleton)
    J = foot_joints(scene.detections.skeleton)
    for p, f in zip(index.poses, feet):
        seen = np.isfinite(p.uv[:, J, 0]).sum(axis=1)
        assert np.all(np.isnan(f[seen < 2])) and np.all(np.isfinite(f[seen >= 2]))
        ok = seen >= 2
        np.testing.assert_allclose(f[ok], np.nanmean(p.uv[ok][:, J], axis=1))


def _index(scene, params):
    return tracklet_index(scene.detections, params)


def test_floor_homographies_carry_floor_points_between_views():
    scene = make_scene("lab", seed=0, frames=2)
    n = np.array([0.1, -0.2, 1.0])
    n /= np.linalg.norm(n)
    G = floor_homographies(scene.rig, (n, 0.3))
    rng = np.random.default_rng(1)
    X = rng.uniform(-2, 2, (50, 3))
    X -= (X @ n - 0.3)[:, None] * n  # onto the plane n . X = 0.3
    uv = [cam.project(X, distort=False) for cam in scene.rig]
    for a in range(len(scene.rig)):
        for b in range(len(scene.rig)):
            np.testing.assert_allclose(_apply(G[b] @ np.linalg.inv(G[a]), uv[a]), uv[b], atol=1e-6)


def test_floor_plane_under_the_true_and_a_wrong_rig():
    # The lab's feet (ankles, heels, toes) are 0.10 m above its floor on average.
    params = SelfCalParams()
    for rot, trans, tilt_deg in ((0.0, 0.0, 1.0), (2.0, 0.1, 2.0)):  # measured: 0.48 and 1.10 deg
        scene = make_scene("lab", seed=0, frames=60, rotation_error_deg=rot, translation_error_m=trans)
        index = _index(scene, params)
        d = np.zeros(len(scene.rig), np.int64)
        rays = tracklet_costs(index, scene.rig, d, params)
        n, h = floor_plane(index, scene.rig, d, rays, scene.detections.skeleton, params, np.random.default_rng(0))
        n, h = (-n, -h) if n[2] < 0 else (n, h)
        assert np.degrees(np.arccos(n[2])) < tilt_deg and abs(h - 0.1) < 0.05, (n, h)
    # Fewer than 20 feet: no floor.
    few = make_scene("lab", seed=0, frames=12)
    index = _index(few, params)
    d = np.zeros(len(few.rig), np.int64)
    empty = tracklet_costs(index, few.rig, d, params)
    empty = type(empty)(empty.a[:0], empty.b[:0], empty.cost[:0], empty.count[:0])
    assert floor_plane(index, few.rig, d, empty, few.detections.skeleton, params, np.random.default_rng(0)) is None


def test_the_floor_rescues_camera_pairs_whose_ray_costs_mislead(monkeypatch):
    # Pitch seed 7 at 1 deg / 50 cm: for some camera pairs, 95 % of the ray costs' likely matches are
    # another person's and RANSAC on their feet locks onto a wrong homography; the starting rig's
    # floor homographies give likely matches that are right (100 frames: 1.3 % of the grouped poses
    # wrong with them, 12.6 % without).
    scene = make_scene("pitch", seed=7, frames=100, rotation_error_deg=1.0, translation_error_m=0.5)
    params = SelfCalParams()
    index = _index(scene, params)
    truth = tracklet_people(index, scene.truth.per_frame)
    d = np.zeros(len(scene.rig), np.int64)
    rays = tracklet_costs(index, scene.rig, d, params)
    wrong = {}
    for mode in ("floor", "none"):
        if mode == "none":
            monkeypatch.setattr(ground_module, "_fit_floor", lambda *a, **k: None)  # no floor found
        costs, bounds = calibrate_module._first_round_costs(index, scene.rig, d, rays, scene.detections.skeleton,
                                                            params)
        groups, _ = cluster_tracklets(index, costs, d, params, bounds)
        wrong[mode] = grouping_errors(groups, index, truth)["wrong"]
    assert wrong["floor"] < 0.03 and wrong["floor"] < 0.3 * wrong["none"], wrong


def test_ground_costs_group_the_pitch_better_than_essential_matrices():
    # The pitch at 1 deg / 50 cm: the given rig's rays confuse neighbours, and the essential
    # matrices of its near-planar scene are poor (BENCHMARKS: at 250 frames 9-19 % of the grouped poses
    # are another person's under essential matrices, 0-2 % under the ground homographies).
    scene = make_scene("pitch", seed=0, frames=100, rotation_error_deg=1.0, translation_error_m=0.5)
    params = SelfCalParams()
    index = tracklet_index(scene.detections, params)
    truth = tracklet_people(index, scene.truth.per_frame)
    d = np.zeros(len(scene.rig), np.int64)
    rays = tracklet_costs(index, scene.rig, d, params)
    ground, quality = ground_costs(index, scene.rig, d, rays, scene.detections.skeleton, params)
    shares = np.array(list(quality.values()))
    assert np.all(shares <= 1.0) and np.mean(shares > 0) > 0.7
    wrong = {}
    for mode in ("ground", "epipolar"):
        p = SelfCalParams(first_round=mode)
        costs, bounds = calibrate_module._first_round_costs(index, scene.rig, d, rays, scene.detections.skeleton, p)
        groups, _ = cluster_tracklets(index, costs, d, p, bounds)
        wrong[mode] = grouping_errors(groups, index, truth)["wrong"]
    assert wrong["ground"] < 0.03 and wrong["ground"] < 0.25 * wrong["epipolar"], wrong  # 0.0 %, 12.5 %


@pytest.mark.parametrize("without", ["all", "cam0"])
def test_first_round_falls_back_to_epipolar_costs_without_feet(monkeypatch, without):
    scene = make_scene("lab", seed=1, frames=90, rotation_error_deg=1.5, translation_error_m=0.08)
    J = foot_joints(scene.detections.skeleton)

    def no_feet(f):
        poses = []
        for c, p in enumerate(f.poses):
            p = p.copy()
            if without == "all" or c == 0:
                p[:, J] = 0.0  # undetected: zero confidence
            poses.append(p)
        return FrameDetections(f.frame, tuple(poses))

    det = DetectionSequence.from_frames(scene.rig, scene.detections.skeleton, [no_feet(f) for f in scene.detections])
    used = []
    real = calibrate_module.epipolar_costs

    def spy(*args, **kwargs):
        used.append(kwargs.get("camera_pairs"))
        return real(*args, **kwargs)

    monkeypatch.setattr(calibrate_module, "epipolar_costs", spy)
    result = calibrate(det, fix_intrinsics=True)
    if without == "all":
        assert used == [None]  # no homography anywhere: epipolar costs for every camera pair
    else:  # the four other cameras' pairs have both cues; camera 0's pairs the epipolar one alone
        assert len(used) == 2 and used[0] and all(0 not in p for p in used[0])
        assert used[1] == {(0, b) for b in range(1, 5)}
    after = rig_errors(result.rig, scene.truth.rig)
    assert result.status == "refined" and after["rotation_deg"].max() < 0.2


def test_first_round_is_validated():
    with pytest.raises(ValueError, match="first_round"):
        SelfCalParams(first_round="homography")
    with pytest.raises(ValueError, match="ground_passes"):
        SelfCalParams(ground_passes=0)
    with pytest.raises(ValueError, match="floor_threshold_m"):
        SelfCalParams(floor_threshold_m=0.0)
    with pytest.raises(ValueError, match="ground_min_tracklets"):
        SelfCalParams(ground_min_tracklets=0)
    with pytest.raises(ValueError, match="tau_min_share"):
        SelfCalParams(tau_min_share=0.5, tau_max_share=0.1)
