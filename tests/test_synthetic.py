"""Tests of the synthetic-scene generator (skeletrack.synthetic)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from skeletrack.skeleton import get_skeleton
from skeletrack.structures import DetectionSequence, check_keypoints
from skeletrack.synthetic import (
    PRESETS,
    CameraTruth,
    DetectorParams,
    ErrorFlag,
    MotionParams,
    RigParams,
    capsule_occlusion,
    make_scene,
    majority_labels,
    preset_params,
    rest_pose,
    simulate_people,
)

SKEL = get_skeleton("body25")
MID = SKEL.index("MidHip")


@pytest.fixture(scope="module")
def lab():
    return make_scene("lab", seed=0, frames=120)


@pytest.fixture(scope="module")
def clean():
    return make_scene("clean", seed=1)


def _all_rows(scene):
    """Yield (frame truth, camera index, keypoints, camera truth) for every camera of every frame."""
    for fd, ft in zip(scene.detections, scene.truth):
        for c, (kp, ct) in enumerate(zip(fd.poses, ft.cameras)):
            yield ft, c, kp, ct


def _stack_detections(scene):
    return np.concatenate([kp.reshape(-1) for fd in scene.detections for kp in fd.poses])


# ----- determinism, shapes ---------------------------------------------------------------------
def test_same_seed_same_scene_other_seed_differs():
    a, b = make_scene("demo", seed=5, frames=20), make_scene("demo", seed=5, frames=20)
    c = make_scene("demo", seed=6, frames=20)
    np.testing.assert_array_equal(a.truth.points, b.truth.points)
    np.testing.assert_array_equal(_stack_detections(a), _stack_detections(b))
    for fa, fb in zip(a.truth, b.truth):
        for ca, cb in zip(fa.cameras, fb.cameras):
            np.testing.assert_array_equal(ca.labels, cb.labels)
            np.testing.assert_array_equal(ca.errors, cb.errors)
    np.testing.assert_array_equal(a.rig.projections, b.rig.projections)
    assert not np.allclose(a.truth.points, c.truth.points)
    assert not np.allclose(a.rig.projections, c.rig.projections)


def test_detector_settings_do_not_change_people_or_rig():
    a = make_scene("demo", seed=2, frames=10)
    b = make_scene("demo", seed=2, frames=10, swap_rate=0.5, fp_rate=1.0, noise_scale=2.0)
    np.testing.assert_array_equal(a.truth.points, b.truth.points)
    np.testing.assert_array_equal(a.rig.projections, b.rig.projections)


def test_noise_seed_redraws_the_noise_only():
    base = make_scene("demo", seed=2, frames=10)
    a, b = (make_scene("demo", seed=2, frames=10, noise_seed=1) for _ in range(2))
    other = make_scene("demo", seed=2, frames=10, noise_seed=2)
    np.testing.assert_array_equal(_stack_detections(a), _stack_detections(b))
    np.testing.assert_array_equal(base.truth.points, a.truth.points)
    for fb, fa in zip(base.truth, a.truth):  # the same people detected: only their noise differs
        for cb, ca in zip(fb.cameras, fa.cameras):
            np.testing.assert_array_equal(np.sort(cb.labels), np.sort(ca.labels))
    assert _stack_detections(a).shape == _stack_detections(base).shape
    assert not np.allclose(_stack_detections(a), _stack_detections(base), equal_nan=True)
    assert not np.allclose(_stack_detections(a), _stack_detections(other), equal_nan=True)


def test_shapes_and_valid_keypoints(lab):
    T, P = 120, 4
    assert lab.truth.points.shape == (T, P, 25, 3)
    assert isinstance(lab.detections, DetectionSequence)
    assert len(lab.detections) == T and lab.detections.fps == 30.0 and lab.fps == 30.0
    assert lab.detections.skeleton.name == "body25" and len(lab.rig) == 5
    np.testing.assert_array_equal(lab.person_ids, np.arange(P))
    for ft, c, kp, ct in _all_rows(lab):
        assert kp.ndim == 3 and kp.shape[1:] == (25, 3)
        D = kp.shape[0]
        assert ct.labels.shape == ct.source.shape == ct.errors.shape == (D,)
        assert ct.owner.shape == ct.joint_source.shape == (D, 25) and ct.uv_true.shape == (D, 25, 2)
        np.testing.assert_array_equal(check_keypoints(kp, 25), kp)
        present = kp[..., 2] > 0
        assert np.all(present.any(axis=1))
        assert np.all(np.isfinite(kp[..., :2]) == present[..., None])
        real = ~ct.has(ErrorFlag.FALSE_POSITIVE)
        np.testing.assert_array_equal(present[real], ct.owner[real] >= 0)
    ft = lab.truth[lab.frames[3]]
    assert ft.in_view.shape == ft.occluded.shape == (5, P, 25) and ft.detected.shape == (5, P)
    with pytest.raises(ValueError, match="read-only"):
        ft.points[0, 0, 0] = 0.0  # the truth is shared: read-only
    with pytest.raises(KeyError, match="no frame 999"):
        lab.truth[999]


def test_presets_build_and_report_their_parameters():
    assert set(PRESETS) == {"table1", "lab", "pitch", "sprint", "demo", "clean"}
    for name, fn in PRESETS.items():
        assert fn.__doc__
    s = make_scene("table1", seed=0, people=8, cameras=2, baseline="narrow")
    assert s.truth.points.shape[:2] == (10, 8) and len(s.rig) == 2
    assert s.preset == "table1" and s.params.rig.baseline == "narrow"
    p = make_scene("pitch", seed=0, people=24, cameras=8, frames=3)
    assert p.truth.points.shape[:2] == (3, 24) and len(p.rig) == 8
    assert all(c.size == (1920, 1080) for c in p.rig)


# ----- people ----------------------------------------------------------------------------------
def test_bone_lengths_are_constant_per_person(lab):
    bones = SKEL.bone_array
    pts = lab.truth.points
    lengths = np.linalg.norm(pts[:, :, bones[:, 0]] - pts[:, :, bones[:, 1]], axis=-1)  # (T, P, B)
    np.testing.assert_allclose(lengths, np.broadcast_to(lengths[0], lengths.shape), rtol=0, atol=1e-9)
    np.testing.assert_allclose(lengths[0], lab.truth.bone_lengths_m, atol=1e-9)
    # Bone lengths scale with height (to within the per-person build, which changes widths only).
    thigh = SKEL.bones.index((SKEL.index("RHip"), SKEL.index("RKnee")))
    ratio = lab.truth.bone_lengths_m[:, thigh] / lab.truth.heights_m
    np.testing.assert_allclose(ratio, ratio[0], rtol=1e-2)


def test_acceleration_bound_makes_sprinters_start_standing_and_turn_within_it():
    p = MotionParams(people=3, frames=150, fps=25.0, region="pitch", pitch_size_m=(105.0, 68.0), activity=(0, 0, 1),
                     run_speed_mps=(10.5, 12.0), personal_space_m=0.0, max_accel_mps2=9.0)
    m = simulate_people(p, np.random.default_rng(4))
    v = m.speed_mps[..., None] * np.stack([np.cos(m.heading_rad), np.sin(m.heading_rad)], axis=-1)
    accel = np.linalg.norm(np.diff(v, axis=0), axis=-1) * p.fps
    assert np.all(m.speed_mps[0] == 0) and accel.max() <= 9.0 + 1e-9
    assert m.speed_mps[-50:].min() > 10.0  # up to speed within 1.3 s, and kept through the turns
    free = simulate_people(dataclasses.replace(p, max_accel_mps2=None), np.random.default_rng(4))
    assert np.all(free.speed_mps[0] >= 10.5)  # without the bound: at full speed from the first frame
    with pytest.raises(ValueError, match="max_accel_mps2"):
        MotionParams(max_accel_mps2=0.0)


def test_heights_vary_in_range_and_feet_touch_ground():
    m = simulate_people(MotionParams(people=12, frames=40, activity=(0.3, 0.4, 0.3)), np.random.default_rng(3))
    assert np.all((m.heights_m >= 1.55) & (m.heights_m <= 1.95)) and np.ptp(m.heights_m) > 0.1
    top = m.points[..., SKEL.index("Nose"), 2]
    assert np.all(top > 0.8 * m.heights_m) and np.all(top < m.heights_m)
    feet = m.points[..., [SKEL.index(n) for n in ("RHeel", "LHeel", "RBigToe", "LBigToe", "RSmallToe",
                                                   "LSmallToe")], 2]
    assert feet.min() > 0.0
    # Below running speed a foot is always on the ground (the toe keypoint 1.5 cm above it).
    grounded = m.speed_mps < 2.0
    sole = np.broadcast_to(0.015 / 1.75 * m.heights_m, grounded.shape)
    np.testing.assert_allclose(feet.min(axis=2)[grounded], sole[grounded])
    assert np.any(feet.min(axis=2)[~grounded] > sole[~grounded] + 0.01)  # runners fly
    walking = m.activity == 1
    knee = m.points[..., SKEL.index("RKnee"), :] - m.points[..., MID, :]
    assert np.ptp(knee[..., 0][walking]) > 0.1


def test_people_stay_in_their_region_and_apart():
    for preset, kw in (("table1", {"people": 8, "frames": 40}), ("lab", {"frames": 300})):
        s = make_scene(preset, seed=4, **kw)
        m = s.params.motion
        r = np.linalg.norm(s.truth.points[..., MID, :2], axis=-1)
        assert r.max() <= m.region_radius_m - m.edge_margin_m + 1e-9
        xy = s.truth.points[..., MID, :2]
        d = np.linalg.norm(xy[:, :, None] - xy[:, None], axis=-1)
        P = xy.shape[1]
        d[:, np.arange(P), np.arange(P)] = np.inf
        assert d.min() > 0.3
    s = make_scene("pitch", seed=0, frames=60)
    half = np.array(s.params.motion.pitch_size_m) / 2 - s.params.motion.edge_margin_m
    assert np.all(np.abs(s.truth.points[..., MID, :2]) <= half + 1e-9)
    assert np.ptp(s.truth.points[..., MID, 0]) > 30  # they use the pitch


def test_people_walk_and_turn_smoothly(lab):
    speed, heading = lab.truth.speed_mps, lab.truth.heading_rad
    assert speed.max() > 0.7 and speed.min() >= 0.0
    turn = np.angle(np.exp(1j * np.diff(heading, axis=0))) * lab.fps
    assert np.abs(turn).max() <= 3.0 + 1e-9  # rad/s
    step = np.linalg.norm(np.diff(lab.truth.points, axis=0), axis=-1).max()
    assert step < 0.25  # metres per frame at 30 fps: no jumps


# ----- rigs ------------------------------------------------------------------------------------
@pytest.mark.parametrize("baseline, spacing", [("narrow", 10.0), ("wide", 45.0)])
def test_table1_rings(baseline, spacing):
    s = make_scene("table1", seed=0, cameras=8, baseline=baseline, frames=1)
    centers = s.rig.centers
    np.testing.assert_allclose(np.linalg.norm(centers[:, :2], axis=1), 5.0)
    ang = np.degrees(np.arctan2(centers[:, 1], centers[:, 0]))
    gaps = np.abs((np.diff(ang) + 180) % 360 - 180)
    np.testing.assert_allclose(gaps, spacing, atol=1e-9)
    for cam in s.rig:  # every camera looks at the centre
        uv = cam.project(np.array([0.0, 0.0, 1.0]))
        np.testing.assert_allclose(uv, [(cam.size[0] - 1) / 2, (cam.size[1] - 1) / 2], atol=1e-6)


def test_some_lab_cameras_have_distortion(lab):
    assert 0 < sum(c.has_distortion for c in lab.rig) < len(lab.rig)
    for ft, c, kp, ct in _all_rows(lab):
        real = ~ct.has(ErrorFlag.FALSE_POSITIVE)
        if real.any():
            d = np.flatnonzero(real)[0]
            ok = ct.owner[d] >= 0
            want = lab.rig[c].project(ft.points[ct.owner[d, ok], ct.joint_source[d, ok]])
            np.testing.assert_allclose(ct.uv_true[d, ok], want, atol=1e-9)


# ----- clean scene: exact projections ----------------------------------------------------------
def test_clean_detections_are_exact_projections(clean):
    n = 0
    for ft, c, kp, ct in _all_rows(clean):
        cam = clean.rig[c]
        assert ct.errors.max(initial=0) == 0
        np.testing.assert_array_equal(np.sort(ct.labels), np.sort(np.flatnonzero(ft.detected[c])))
        for d, p in enumerate(ct.labels):
            uv = cam.project(ft.points[p])
            present = kp[d, :, 2] > 0
            np.testing.assert_array_equal(present, ft.in_view[c, p])  # missing only out of view
            np.testing.assert_allclose(kp[d, present, :2], uv[present], rtol=0, atol=1e-9)
            assert np.all(kp[d, present, 2] == 1.0)
            np.testing.assert_array_equal(ct.joint_source[d, present], np.flatnonzero(present))
            n += 1
    assert n > 0


def _dlt(P: np.ndarray, uv: np.ndarray) -> np.ndarray:
    A = np.concatenate([uv[:, :1] * P[:, 2] - P[:, 0], uv[:, 1:] * P[:, 2] - P[:, 1]])
    X = np.linalg.svd(A)[2][-1]
    return X[:3] / X[3]


def test_clean_triangulates_to_the_truth(clean):
    worst = 0.0
    for fd, ft in zip(clean.detections, clean.truth):
        for p in ft.person_ids:
            for j in range(25):
                Ps, uvs = [], []
                for c, (kp, ct) in enumerate(zip(fd.poses, ft.cameras)):
                    d = np.flatnonzero(ct.labels == p)
                    if d.size and kp[d[0], j, 2] > 0:
                        Ps.append(clean.rig[c].P)
                        uvs.append(kp[d[0], j, :2])
                if len(Ps) >= 2:
                    worst = max(worst, np.linalg.norm(_dlt(np.array(Ps), np.array(uvs)) - ft.points[p, j]))
    assert worst < 1e-6


# ----- noise and occlusion ---------------------------------------------------------------------
def test_noise_scales_with_apparent_size():
    s = make_scene("pitch", seed=1, frames=8, outlier_rate=0.0, occlusion=False, swap_rate=0.0,
                   split_rate=0.0, fuse_rate=0.0, fp_rate=0.0, noise_floor_px=0.0)
    heights, errors = [], []
    for ft, c, kp, ct in _all_rows(s):
        for d in range(len(ct)):
            ok = kp[d, :, 2] > 0
            p = ct.source[d]
            heights.append(ft.height_px[c, p])
            errors.append(np.sqrt(np.mean(np.sum((kp[d, ok, :2] - ct.uv_true[d, ok]) ** 2, axis=1) / 2)))
    heights, errors = np.array(heights), np.array(errors)
    small, big = heights < np.percentile(heights, 30), heights > np.percentile(heights, 70)
    assert np.median(errors[big]) > 2 * np.median(errors[small])
    rel_small, rel_big = np.median(errors[small] / heights[small]), np.median(errors[big] / heights[big])
    assert 0.01 < rel_small < 0.025 and abs(rel_big / rel_small - 1) < 0.2


def test_confidence_falls_with_error_and_stays_in_range(lab):
    conf, err = [], []
    for ft, c, kp, ct in _all_rows(lab):
        real = ~ct.has(ErrorFlag.FALSE_POSITIVE)
        ok = (kp[..., 2] > 0) & real[:, None]
        conf.append(kp[..., 2][ok])
        h = ft.height_px[c][np.maximum(ct.owner, 0)]
        err.append((np.linalg.norm(kp[..., :2] - ct.uv_true, axis=-1) / h)[ok])
    conf, err = np.concatenate(conf), np.concatenate(err)
    assert conf.min() >= 0.1 and conf.max() <= 1.0
    assert conf[err > 0.05].mean() < conf[err < 0.01].mean() - 0.1


def test_capsule_occlusion_hides_the_farther_person():
    rest = rest_pose(np.array([1.75, 1.75]))
    # Camera at the origin looking along +z (camera frame): near person 3 m away, far one at 6 m.
    body = np.stack([rest[0][:, 1], -rest[0][:, 2] + 1.0, rest[0][:, 0]], axis=1)  # (J, 3) camera frame
    near, far = body + [0, 0, 3.0], body + [0.05, 0, 6.0]
    X = np.stack([near, far])[None]  # (1, 2, J, 3)
    f = 1000.0
    uv = X[..., :2] / X[..., 2:] * f
    occ = capsule_occlusion(uv, X[..., 2], np.array([1.75, 1.75]), f, SKEL, self_occlusion=False)
    assert not occ[0, 0].any()
    assert occ[0, 1].mean() > 0.8
    # Moved well aside, the far person is free.
    far_side = far + [3.0, 0, 0]
    X2 = np.stack([near, far_side])[None]
    occ2 = capsule_occlusion(X2[..., :2] / X2[..., 2:] * f, X2[..., 2], np.array([1.75, 1.75]), f, SKEL)
    assert not occ2[0, 1].any()


def test_occluded_joints_go_missing_in_scenes():
    s = make_scene("table1", seed=2, people=8, cameras=4, frames=10, swap_rate=0.0, split_rate=0.0,
                   fuse_rate=0.0, fp_rate=0.0)
    hidden, shown = [], []
    for ft, c, kp, ct in _all_rows(s):
        for d, p in enumerate(ct.source):
            present = kp[d, :, 2] > 0
            iv = ft.in_view[c, p]
            hidden.append(present[ft.occluded[c, p] & iv])
            shown.append(present[~ft.occluded[c, p] & iv])
    hidden, shown = np.concatenate(hidden), np.concatenate(shown)
    assert hidden.size > 200
    assert hidden.mean() < 0.3 and shown.mean() > 0.95


# ----- detector errors and labels --------------------------------------------------------------
def test_injected_error_rates_match_the_configuration():
    s = make_scene("lab", seed=3, frames=150, swap_rate=0.1, split_rate=0.06, fuse_rate=0.05, fp_rate=0.4)
    n = s.truth.error_counts()
    people_poses = n["true_poses"] - n["split_pairs"]
    swaps = n["swap_arms"] + n["swap_legs"] + n["swap_both"]
    assert 0.075 < swaps / people_poses < 0.125  # binomial sd 0.0055
    assert 0.045 < n["split_pairs"] / people_poses < 0.07
    assert 0.5 < n["swap_both"] / (0.2 * swaps) < 1.5
    assert n["fused"] > 0.01 * people_poses
    frames_cams = len(s.frames) * len(s.rig)
    assert 0.3 < n["false_positives"] / frames_cams < 0.45
    assert 0 < n["ghosts"] < n["false_positives"]
    z = make_scene("lab", seed=3, frames=20, swap_rate=0.0, split_rate=0.0, fuse_rate=0.0, fp_rate=0.0)
    nz = z.truth.error_counts()
    assert nz["swap_arms"] + nz["swap_legs"] + nz["swap_both"] + nz["split_pairs"] + nz["fused"] == 0


def test_swaps_exchange_left_and_right_exactly():
    s = make_scene("clean", seed=0, swap_rate=1.0, swap_kinds=(0.0, 0.0, 1.0))
    flip = SKEL.flip_index
    limbs = np.concatenate([g.reshape(-1) for g in SKEL.limb_pairs.values()])
    for ft, c, kp, ct in _all_rows(s):
        for d, p in enumerate(ct.labels):
            ok = kp[d, :, 2] > 0
            assert ct.has(ErrorFlag.SWAP_ARMS | ErrorFlag.SWAP_LEGS)[d]
            want = np.arange(25)
            want[limbs] = flip[limbs]
            np.testing.assert_array_equal(ct.joint_source[d, ok], want[ok])
            uv = s.rig[c].project(ft.points[p])
            np.testing.assert_allclose(kp[d, ok, :2], uv[want[ok]], atol=1e-9)
            assert p >= 0  # a swap does not change who the pose is


def test_split_parts_are_disjoint_and_keep_the_label():
    s = make_scene("clean", seed=0, split_rate=1.0, split_shared_joint=0.5)
    pairs = shared = 0
    for ft, c, kp, ct in _all_rows(s):
        for d in np.flatnonzero(ct.has(ErrorFlag.SPLIT)):
            e = ct.split_partner[d]
            assert e >= 0 and ct.split_partner[e] == d and ct.labels[d] == ct.labels[e] >= 0
            a, b = kp[d, :, 2] > 0, kp[e, :, 2] > 0
            both = np.flatnonzero(a & b)
            if ct.has(ErrorFlag.SHARED_JOINT)[[d, e]].any():
                assert both.size == 1
                np.testing.assert_array_equal(kp[d, both, :2], kp[e, both, :2])
                shared += 1
            else:
                assert both.size == 0
            np.testing.assert_array_equal(a | b, ft.in_view[c, ct.labels[d]])
            pairs += 1
    assert pairs > 20 and shared > 0


def test_fused_poses_follow_the_70_percent_rule():
    s = make_scene("table1", seed=1, people=8, cameras=4, fuse_rate=1.0, noise_scale=0.0, occlusion=False,
                   joint_miss_rate=0.0)
    fused = 0
    for ft, c, kp, ct in _all_rows(s):
        for d in np.flatnonzero(ct.has(ErrorFlag.FUSED)):
            fused += 1
            own = ct.owner[d][ct.owner[d] >= 0]
            share = np.mean(own == ct.source[d])
            assert (ct.labels[d] == ct.source[d]) == (share >= 0.7 - 1e-9)
            q = ct.fused_with[d]
            assert q >= 0 and q != ct.source[d] and np.any(own == q)
            donor = np.flatnonzero((ct.source == q) & ct.has(ErrorFlag.DONOR))
            taken = np.flatnonzero(ct.owner[d] == q)
            for e in donor:  # the neighbour lost what the fused pose took
                assert np.all(ct.owner[e, taken] != q)
            uv = s.rig[c].project(ft.points[q])
            np.testing.assert_allclose(kp[d, taken, :2], uv[ct.joint_source[d, taken]], atol=1e-9)
    assert fused > 5


def test_majority_labels_on_a_constructed_fused_pose():
    owner = np.full((4, 25), -1)
    owner[0, :20] = 3
    owner[0, 20:] = 5  # 80 % person 3
    owner[1, :7], owner[1, 7:10] = 3, 5  # exactly 70 %
    owner[2, :6], owner[2, 6:10] = 3, 5  # 60 %: no majority
    np.testing.assert_array_equal(majority_labels(owner), [3, 3, -1, -1])
    with pytest.raises(ValueError, match="min_share"):
        majority_labels(owner, min_share=0.4)


def test_labels_unique_negatives_and_pair_matrix():
    s = make_scene("table1", seed=0, people=6, cameras=4, fp_rate=1.0, fuse_rate=0.5)
    negatives = 0
    for ft in s.truth:
        lab = ft.flat_labels
        neg = lab[lab < 0]
        negatives += neg.size
        assert np.unique(neg).size == neg.size
        same = ft.same_person()
        assert same.shape == (lab.size, lab.size) and not same.diagonal().any()
        idx = ft.pose_index()
        i, j = np.triu_indices(lab.size, 1)
        np.testing.assert_array_equal(same[i, j], (lab[i] == lab[j]) & (lab[i] >= 0))
        for k in range(lab.size):
            assert lab[k] == ft.cameras[idx[k, 0]].labels[idx[k, 1]]
        for ct in ft.cameras:
            fp = ct.has(ErrorFlag.FALSE_POSITIVE)
            assert np.all(ct.labels[fp] < 0) and np.all(ct.owner[fp] == -1) and np.all(ct.source[fp] == -1)
    assert negatives > 0


# ----- parameters ------------------------------------------------------------------------------
def test_unknown_override_suggests_the_nearest_name():
    with pytest.raises(ValueError, match="did you mean 'swap_rate'"):
        make_scene("lab", swap_rat=0.1)
    with pytest.raises(ValueError, match="did you mean 'people'"):
        preset_params("table1", peple=4)
    with pytest.raises(ValueError, match="unknown preset 'tabel1'.*'table1'"):
        make_scene("tabel1")


@pytest.mark.parametrize("cls, kwargs, match", [
    (MotionParams, {"people": 0}, "people"),
    (MotionParams, {"region": "moon"}, "region"),
    (MotionParams, {"activity": (0, 0, 0)}, "activity"),
    (RigParams, {"baseline": "medium"}, "baseline"),
    (RigParams, {"cameras": 40, "baseline": "narrow"}, "narrow"),
    (DetectorParams, {"swap_rate": 1.5}, "swap_rate"),
    (DetectorParams, {"conf_min": 0.0}, "conf_min"),
    (DetectorParams, {"label_share": 0.5}, "label_share"),
    (DetectorParams, {"noise_seed": -1}, "noise_seed"),
    (DetectorParams, {"noise_seed": 1.5}, "noise_seed"),
])
def test_invalid_parameters_raise(cls, kwargs, match):
    with pytest.raises(ValueError, match=match):
        cls(**kwargs)


def test_camera_truth_flags_query():
    ct = CameraTruth(np.array([0, -1]), np.array([0, -1]), np.zeros((2, 25), int), np.zeros((2, 25), int),
                     np.array([int(ErrorFlag.SWAP_ARMS), int(ErrorFlag.FALSE_POSITIVE | ErrorFlag.GHOST)], np.uint16),
                     np.full(2, -1), np.full(2, -1), np.zeros((2, 25, 2)))
    np.testing.assert_array_equal(ct.has(ErrorFlag.GHOST), [False, True])
    np.testing.assert_array_equal(ct.has(ErrorFlag.SWAP_ARMS | ErrorFlag.SWAP_LEGS), [True, False])
