"""Self-calibration and synchronisation (skeletrack.selfcal), time offsets in calibrations and the
synthetic scenes' calibration error: seeded, small scenes."""

from __future__ import annotations

import dataclasses
import logging
import re

import numpy as np
import pytest

from helpers import data_dir
from skeletrack.camera import Camera, Rig
from skeletrack.errors import InputError
from skeletrack.io import read_calibration, write_calibration_toml
from skeletrack.selfcal import (SelfCalParams, apply_time_offsets, assignments_in_first_timeline, calibrate, rig_errors,
                               with_rig)
from skeletrack.selfcal import calibration as calibrate_module
from skeletrack.selfcal.report import align_rig, transform_rig, umeyama
from skeletrack.structures import DetectionSequence, FrameDetections, join_recordings
from skeletrack.synthetic import make_scene, perturb_rig, rotation_about


def _frames_equal(a, b) -> bool:
    return all(x.frame == y.frame and all(np.array_equal(p, q, equal_nan=True) for p, q in zip(x.poses, y.poses))
               for x, y in zip(a, b))


# ----- synthetic calibration error and offsets ------------------------------------------------

def test_scene_without_errors_is_unchanged_by_the_new_parameters():
    plain = make_scene("demo", seed=3, frames=12)
    zero = make_scene("demo", seed=3, frames=12, rotation_error_deg=0.0, translation_error_m=0.0, focal_error=0.0,
                      time_offset_max_frames=0)
    assert _frames_equal(plain.detections, zero.detections)
    assert plain.truth.rig is not None and np.array_equal(plain.rig.rotations, plain.truth.rig.rotations)
    assert np.array_equal(plain.truth.time_offsets_frames, np.zeros(len(plain.rig)))


def test_perturbed_scene_gives_a_wrong_rig_and_keeps_the_truth():
    scene = make_scene("demo", seed=1, frames=12, rotation_error_deg=2.0, translation_error_m=0.1, focal_error=0.03)
    e = rig_errors(scene.rig, scene.truth.rig, align=False)
    np.testing.assert_allclose(e["rotation_deg"], 2.0, atol=1e-9)
    np.testing.assert_allclose(e["centre_m"], 0.1, atol=1e-9)
    np.testing.assert_allclose(e["focal"], 0.03, atol=1e-12)
    assert scene.detections.rig is scene.rig
    # The detections are the true cameras' (same seed, no error).
    assert _frames_equal(scene.detections, make_scene("demo", seed=1, frames=12).detections)


def test_time_offsets_shift_each_cameras_frames():
    scene = make_scene("demo", seed=2, frames=30, time_offset_max_frames=4)
    d = scene.truth.time_offsets_frames
    assert d[0] == 0 and np.all(np.abs(d) <= 4) and np.any(d != 0)
    c = int(np.argmax(np.abs(d)))
    f = 12
    ct = scene.truth[f].cameras[c]
    row = int(np.flatnonzero(ct.source >= 0)[0])
    j = int(np.flatnonzero(ct.joint_source[row] >= 0)[0])
    shown = scene.truth.rig[c].project(scene.truth[f + int(d[c])].points)[ct.source[row], ct.joint_source[row, j]]
    np.testing.assert_allclose(ct.uv_true[row, j], shown, atol=1e-9)  # frame f of c shows frame f + d


def test_rig_parameters_are_validated():
    with pytest.raises(ValueError, match="rotation_error_deg"):
        make_scene("demo", rotation_error_deg=-1.0)
    with pytest.raises(ValueError, match="time_offset_max_frames"):
        make_scene("demo", time_offset_max_frames=1.5)


# ----- time offsets in calibrations -----------------------------------------------------------

def test_toml_round_trip_with_time_offsets(tmp_path):
    rig = make_scene("demo", seed=0, frames=2).rig
    shifted = Rig(Camera(c.name, c.K, c.R, c.t, c.dist, c.size, c.fisheye, o)
                  for c, o in zip(rig, [0.0, -3.0, 2.25, 0.0]))
    path = write_calibration_toml(shifted, tmp_path / "calib.toml")
    text = path.read_text()
    assert text.count("time_offset_frames") == 2 and "time_offset_frames = 2.25" in text
    back = read_calibration(path)
    assert [c.time_offset_frames for c in back] == [0.0, -3.0, 2.25, 0.0]
    np.testing.assert_allclose(back.rotations, shifted.rotations, atol=1e-12)
    plain = write_calibration_toml(rig, tmp_path / "plain.toml").read_text()
    assert "time_offset_frames" not in plain
    (tmp_path / "bad.toml").write_text(text.replace("time_offset_frames = 2.25", 'time_offset_frames = "x"'))
    with pytest.raises(InputError, match="time_offset_frames"):
        read_calibration(tmp_path / "bad.toml")


def test_camera_time_offset_is_validated_and_kept_by_with_pose():
    cam = make_scene("demo", seed=0, frames=2).rig[0]
    for bad in (float("nan"), float("inf"), "1", True):
        with pytest.raises(ValueError, match="time_offset_frames"):
            Camera(cam.name, cam.K, cam.R, cam.t, time_offset_frames=bad)
    moved = Camera(cam.name, cam.K, cam.R, cam.t, time_offset_frames=4).with_pose(cam.R, cam.t + 1)
    assert moved.time_offset_frames == 4.0


def test_join_recordings_renumbers_frames_and_fills_missing_cameras():
    scene = make_scene("clean", seed=0, frames=6)
    seq, rig = scene.detections, scene.detections.rig
    first = seq.select(seq.frames[:3])
    second_rig = rig.subset(rig.names[1:])  # a trial without the first camera's detections
    second = DetectionSequence.from_frames(second_rig, seq.skeleton,
                                           [FrameDetections(f.frame, f.poses[1:]) for f in seq.select(seq.frames[3:])])
    joined = join_recordings([first, second], rig, gap_frames=100)
    assert joined.rig is rig and joined.frames == [0, 1, 2, 102, 103, 104]  # 2 + 100 = 102: second's frame 3
    frame = joined[103]
    assert frame.frame == 103 and len(frame.poses) == len(rig) and frame.poses[0].shape == (0, seq.skeleton.num_joints, 3)
    for got, want in zip(frame.poses[1:], seq[4].poses[1:]):
        np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(joined[1].poses[0], seq[1].poses[0])
    moved = Rig([rig[0].with_pose(rig[0].R, rig[0].t + 0.01), *list(rig)[1:]])
    with pytest.raises(ValueError, match="camera .* is not calibrated as the rig's"):
        join_recordings([first, with_rig(second, second_rig), with_rig(first, moved)], rig)
    with pytest.raises(ValueError, match="no recording"):
        join_recordings([], rig)
    offset = Rig([dataclasses.replace(rig[0], time_offset_frames=2.0), *list(rig)[1:]])
    with pytest.raises(ValueError, match="another time offset"):
        join_recordings([first, with_rig(first, offset)], rig)
    with pytest.raises(ValueError, match="not in the rig"):
        join_recordings([first], second_rig)
    with pytest.raises(ValueError, match="gap_frames"):
        join_recordings([first, second], rig, gap_frames=0)
    nobody = first.select([])  # an empty recording takes no frame numbers
    assert join_recordings([first, nobody, second], rig, gap_frames=100).frames == joined.frames


def test_apply_time_offsets_puts_every_camera_in_the_first_cameras_timeline():
    scene = make_scene("demo", seed=2, frames=30, time_offset_max_frames=4)
    d = scene.truth.time_offsets_frames
    seq = apply_time_offsets(scene.detections, d)
    assert all(c.time_offset_frames == 0 for c in seq.rig) and seq.frames == scene.detections.frames
    for g in (5, 17):
        for c in range(len(scene.rig)):
            f = g - int(d[c])
            want = scene.detections[f].poses[c] if f in scene.detections.frames else np.zeros((0, 25, 3))
            np.testing.assert_array_equal(seq[g].poses[c], want)
    # The rig's own offsets are the default, and a synchronised rig is a no-op.
    rig = Rig(Camera(c.name, c.K, c.R, c.t, c.dist, c.size, c.fisheye, float(o)) for c, o in zip(scene.rig, d))
    again = apply_time_offsets(with_rig(scene.detections, rig))
    assert _frames_equal(again, seq)
    assert apply_time_offsets(scene.detections) is scene.detections
    with pytest.raises(ValueError, match="offsets"):
        apply_time_offsets(scene.detections, [0.0, 1.0])
    # The truth's per-camera-frame labels follow the poses into the first camera's timeline.
    rows = np.array([[f, c, k, int(scene.truth[f].cameras[c].labels[k])] for f in (10, 11) for c in range(len(d))
                     for k in range(len(scene.truth[f].cameras[c]))])
    moved = assignments_in_first_timeline(rows, d, seq.frames)
    for g, c, k, label in moved.tolist():
        assert np.array_equal(seq[g].poses[c][k], scene.detections[g - int(d[c])].poses[c][k], equal_nan=True)
        assert label == scene.truth[g - int(d[c])].cameras[c].labels[k]


def test_umeyama_recovers_a_similarity():
    rng = np.random.default_rng(0)
    src = rng.normal(size=(6, 3))
    Q = rotation_about(rng.normal(size=3), 0.5)
    s, Q2, p = umeyama(src, 1.7 * src @ Q.T + [1.0, 2.0, 3.0])
    assert s == pytest.approx(1.7) and np.allclose(Q2, Q) and np.allclose(p, [1.0, 2.0, 3.0])
    rig = make_scene("demo", frames=2).rig
    moved = transform_rig(rig, 2.0, Q, np.array([0.5, 0.0, -1.0]))
    X = np.array([[0.2, 0.1, 1.0]])
    np.testing.assert_allclose(moved.project(2.0 * X @ Q.T + [0.5, 0.0, -1.0]), rig.project(X), atol=1e-9)
    assert np.allclose(rig_errors(moved, rig)["rotation_deg"], 0.0, atol=1e-4)  # acos near 1
    assert np.allclose(align_rig(moved, rig).centers, rig.centers)


# ----- calibrate ------------------------------------------------------------------------------

def test_calibrate_recovers_a_perturbed_rig():
    scene = make_scene("lab", seed=1, frames=90, rotation_error_deg=1.5, translation_error_m=0.08)
    result = calibrate(scene.detections, fix_intrinsics=True)
    before, after = rig_errors(scene.rig, scene.truth.rig), rig_errors(result.rig, scene.truth.rig)
    assert result.status == "refined" and not result.kept_input and result.rounds >= SelfCalParams().min_rounds
    assert after["rotation_deg"].max() < 0.2 < before["rotation_deg"].min()
    assert after["centre_m"].max() < 0.02 < before["centre_m"].min()
    assert result.reproj_after_px < 0.5 * result.reproj_before_px
    assert result.rig.names == scene.rig.names and np.array_equal(result.rig.focal_px, scene.rig.focal_px)
    assert len(result.cameras) == 5 and all(c.frames > 0 and c.people > 0 for c in result.cameras)
    assert "refined" in result.format()


def _true_problem(scene, params: SelfCalParams, budget: int = 150):
    """The bundle adjustment's person-frames of ``scene`` under the true grouping of its tracklets."""
    from skeletrack.selfcal.matching import person_frames, tracklet_index
    from skeletrack.selfcal.report import tracklet_people

    index = tracklet_index(scene.detections, params)
    people = tracklet_people(index, scene.truth.per_frame)
    groups = [list(np.flatnonzero(people == p)) for p in np.unique(people)]
    C = len(scene.rig)
    return person_frames(index, groups, np.zeros(C, np.int64), C, budget)[0]


def test_bundle_adjustment_started_from_its_own_joints_stays_there():
    # The rounds after the first start their person-frames from the last adjustment's joints.
    from skeletrack.selfcal.bundle import bundle_adjust

    scene = make_scene("lab", seed=1, frames=60, rotation_error_deg=1.5, translation_error_m=0.08)
    params = SelfCalParams()
    C = len(scene.rig)
    problem = _true_problem(scene, params)
    kw = dict(free_focal=np.zeros(C, bool), hold_pose=np.zeros(C, bool))
    bones = scene.detections.skeleton.bone_array
    cold = bundle_adjust(problem, scene.rig, scene.rig, bones, params, **kw)
    J = problem.obs_px.shape[1]
    assert cold.points_m.shape == (int(problem.use.sum()), J, 3)
    assert np.isfinite(cold.points_m).all(axis=-1).sum() == cold.points
    warm = bundle_adjust(problem, cold.rig, scene.rig, bones, params, init_points=cold.points_m, **kw)
    again = bundle_adjust(problem, cold.rig, scene.rig, bones, params, **kw)  # re-triangulated
    assert warm.initial_error < again.initial_error and warm.iterations <= 2
    moved = rig_errors(warm.rig, cold.rig, align=False)
    # (the cold run stopped at LM's relative tolerance; the warm one goes on a little: 0.016 deg)
    assert moved["rotation_deg"].max() < 0.05 and moved["centre_m"].max() < 0.005, moved


def test_limb_swaps_finds_the_views_whose_arms_or_legs_were_exchanged():
    from skeletrack.selfcal.bundle import bundle_adjust, limb_swaps

    scene = make_scene("lab", seed=1, frames=60, swap_rate=0.0, split_rate=0.0, fuse_rate=0.0, fp_rate=0.0,
                       outlier_rate=0.0)
    params = SelfCalParams()
    C = len(scene.rig)
    problem = _true_problem(scene, params)
    skeleton = scene.detections.skeleton
    pairs, perms = skeleton.limb_pairs, skeleton.limb_orientations()
    rows = np.flatnonzero(problem.use)
    seen = (problem.obs_conf[rows] > 0).all(axis=1)  # (n, C): views with every joint
    rng = np.random.default_rng(0)
    r, c = np.nonzero(seen)
    pick = rng.choice(len(r), size=12, replace=False)
    want = np.zeros((len(rows), C, len(pairs)), dtype=bool)
    for k, i in enumerate(pick):
        bit = k % 2  # arms, then legs
        row, cam = rows[r[i]], c[i]
        problem.obs_px[row, :, cam] = problem.obs_px[row, perms[1 << bit], cam]
        problem.obs_conf[row, :, cam] = problem.obs_conf[row, perms[1 << bit], cam]
        want[r[i], cam, bit] = True
    ba = bundle_adjust(problem, scene.truth.rig, scene.truth.rig, skeleton.bone_array, params,
                       free_focal=np.zeros(C, bool), hold_pose=np.zeros(C, bool))
    found = limb_swaps(problem.obs_px[rows], problem.obs_conf[rows], ba.points_m, ba.rig, pairs, 0.5, 3.0)
    assert found.shape == want.shape
    assert not (found & ~want).any(), np.argwhere(found & ~want)  # no view exchanged that was right
    assert found.sum() >= 9, np.argwhere(want & ~found)  # (10: two swapped views pulled their joints)
    assert not limb_swaps(problem.obs_px[rows], problem.obs_conf[rows], ba.points_m, ba.rig, pairs, 0.5,
                          1e6).any()  # nothing beyond that floor
    # Exchanged back, the next adjustment's joints show one more (as the rounds do).
    for n, cam, bit in np.argwhere(found):
        problem.obs_px[rows[n], :, cam] = problem.obs_px[rows[n], perms[1 << bit], cam]
        problem.obs_conf[rows[n], :, cam] = problem.obs_conf[rows[n], perms[1 << bit], cam]
    again = bundle_adjust(problem, ba.rig, scene.truth.rig, skeleton.bone_array, params, init_points=ba.points_m,
                          free_focal=np.zeros(C, bool), hold_pose=np.zeros(C, bool))
    more = limb_swaps(problem.obs_px[rows], problem.obs_conf[rows], again.points_m, again.rig, pairs, 0.5, 3.0)
    assert more.any() and not (more & ~(want & ~found)).any(), (np.argwhere(more), np.argwhere(want & ~found))


def test_joint_noise_scale_finds_which_joints_the_detector_finds_precisely():
    # The lab's detector: an eye 0.6 times, a hip 1.3 times the noise of an elbow (synthetic.detector).
    from skeletrack.selfcal.bundle import bundle_adjust, joint_noise_scale
    from skeletrack.synthetic.detector import _JOINT_NOISE

    scene = make_scene("lab", seed=1, frames=60)
    params = SelfCalParams(joint_noise_range=2.0)
    C = len(scene.rig)
    problem = _true_problem(scene, params)
    skeleton = scene.detections.skeleton
    ba = bundle_adjust(problem, scene.truth.rig, scene.truth.rig, skeleton.bone_array, params,
                       free_focal=np.zeros(C, bool), hold_pose=np.zeros(C, bool))
    rows = np.flatnonzero(problem.use)
    args = (problem.obs_px[rows], problem.obs_conf[rows], ba.points_m, ba.rig)
    scale = joint_noise_scale(*args, params)
    true = np.array([_JOINT_NOISE.get(name, 1.1) for name in skeleton.joints])
    true /= np.exp(np.mean(np.log(true)))
    assert np.abs(np.log(scale / true)).max() < 0.15, np.round(scale / true, 2)
    eyes, hips = [skeleton.index(n) for n in ("REye", "LEye")], [skeleton.index(n) for n in ("RHip", "LHip")]
    assert scale[eyes].max() < 0.75 and scale[hips].min() > 1.15, np.round(scale, 2)
    step = np.log(scale) / np.log(1.05)
    assert np.allclose(step, np.round(step))  # on the sigmas' 5 % steps
    narrow = joint_noise_scale(*args, dataclasses.replace(params, joint_noise_range=1.1))
    assert narrow.min() >= 1 / 1.1 and narrow.max() <= 1.1 and np.ptp(narrow) > 0.09
    assert np.array_equal(joint_noise_scale(*args, dataclasses.replace(params, joint_noise_range=1.0)),
                          np.ones(len(scale)))
    with pytest.raises(ValueError, match="joint_noise_range"):
        SelfCalParams(joint_noise_range=0.5)


def test_calibrate_exchanges_the_detectors_left_right_swaps(caplog):
    scene = make_scene("lab", seed=1, frames=90, rotation_error_deg=1.5, translation_error_m=0.08, swap_rate=0.1)
    with caplog.at_level(logging.INFO, logger="skeletrack.selfcal.calibration"):
        result = calibrate(scene.detections, fix_intrinsics=True)
    assert "left/right swaps" in caplog.text
    off = calibrate(scene.detections, dataclasses.replace(SelfCalParams(), swap_ratio=0.0), fix_intrinsics=True)
    err, err_off = rig_errors(result.rig, scene.truth.rig), rig_errors(off.rig, scene.truth.rig)
    assert err["centre_m"].max() < err_off["centre_m"].max(), (err, err_off)


def test_a_focal_length_through_zero_is_held_and_the_adjustment_rerun(monkeypatch):
    # (The lab from 2 m off, 100 frames, seed 7, drove one to -533 px, and Camera refused it.)
    import gtsam

    from skeletrack.selfcal import calibration as calibration_module
    from skeletrack.selfcal.bundle import bundle_adjust

    scene = make_scene("lab", seed=1, frames=60, rotation_error_deg=1.0, translation_error_m=0.05)
    params = SelfCalParams()
    C = len(scene.rig)
    problem = _true_problem(scene, params)
    bones = scene.detections.skeleton.bone_array
    free = np.array([True, False, True, True, True])
    monkeypatch.setattr(gtsam.Cal3Bundler, "fx", lambda self: -533.0)  # every free focal through zero
    ba = bundle_adjust(problem, scene.rig, scene.rig, bones, params, free_focal=free, hold_pose=np.zeros(C, bool))
    np.testing.assert_array_equal(ba.focal_held, free)
    np.testing.assert_array_equal(ba.rig.focal_px, scene.rig.focal_px)  # held at the start
    assert rig_errors(ba.rig, scene.truth.rig)["rotation_deg"].max() < 0.5  # the rerun refined the poses
    notes: list[str] = []
    calibration_module._hold_runaway(ba, free, scene.rig, notes)
    assert not free.any() and len(notes) == 4 and "went through zero" in notes[0]


def test_calibrate_finds_time_offsets():
    scene = make_scene("lab", seed=2, frames=120, rotation_error_deg=0.5, translation_error_m=0.03,
                       time_offset_max_frames=6)
    steps: list[str] = []
    result = calibrate(scene.detections, SelfCalParams(max_offset_frames=8), sync=True, fix_intrinsics=True,
                       on_step=steps.append)
    np.testing.assert_array_equal(np.rint(result.time_offsets_frames), scene.truth.time_offsets_frames)
    assert [c.time_offset_frames for c in result.rig] == list(result.time_offsets_frames)
    # Progress: each step named as it starts, in order, an adjustment per round.
    assert steps[:2] == ["tracklets", "round 1: associate"] and steps[-2:] == ["sub-frame time offsets", "held-out check"]
    assert sum(s.endswith(": adjust") for s in steps) == result.rounds
    assert "round 2: time offsets" in steps and "out-of-step check" not in steps


def test_calibrating_out_of_step_cameras_without_sync_warns():
    # Taken as in step, cameras out of step by up to 4 frames: each fits the others' people best at
    # another offset, and the report says to rerun with sync. Given the true offsets: no warning.
    scene = make_scene("lab", seed=2, frames=90, rotation_error_deg=0.5, translation_error_m=0.03,
                       time_offset_max_frames=4)
    true = scene.truth.time_offsets_frames
    assert np.count_nonzero(true) >= 3
    result = calibrate(scene.detections, fix_intrinsics=True)
    note = [n for n in result.notes if n.startswith("the cameras look out of step")]
    assert len(note) == 1 and "rerun with --sync" in note[0], result.notes
    for name, d in zip(scene.rig.names, true):  # each named with the sign of its offset, at most 2 frames
        named = re.search(rf"\b{name} {int(np.sign(d) * min(abs(d), 2)):+d}\b", note[0]) is not None
        assert named == bool(d), (name, d, note[0])
    given = Rig(dataclasses.replace(c, time_offset_frames=float(d)) for c, d in zip(scene.rig, true))
    result = calibrate(with_rig(scene.detections, given), fix_intrinsics=True)
    assert not any(n.startswith("the cameras look out of step") for n in result.notes), result.notes
    steps: list[str] = []
    off = calibrate(scene.detections, SelfCalParams(step_check_frames=0), fix_intrinsics=True, on_step=steps.append)
    assert not any(n.startswith("the cameras look out of step") for n in off.notes)
    assert "out-of-step check" not in steps and not any("time offsets" in s for s in steps)


def test_no_worse_rule_keeps_the_input(monkeypatch, caplog):
    scene = make_scene("lab", seed=1, frames=60, rotation_error_deg=1.0, translation_error_m=0.05)
    real = calibrate_module.bundle_adjust

    def worse(problem, rig, start, *args, **kwargs):  # a bundle adjustment that makes things worse
        out = real(problem, rig, start, *args, **kwargs)
        out.rig = perturb_rig(start, 3.0, 0.2, 0.0, np.random.default_rng(0))
        return out

    monkeypatch.setattr(calibrate_module, "bundle_adjust", worse)
    with caplog.at_level(logging.WARNING, logger="skeletrack.selfcal"):
        result = calibrate(scene.detections, fix_intrinsics=True)
    assert result.kept_input and result.status == "not_improved" and result.rig is scene.rig
    assert result.reproj_after_px >= result.reproj_before_px
    assert any("did not lower" in r.message for r in caplog.records)



def test_a_wandering_association_restarts_from_the_refined_rig_and_then_warns(monkeypatch, caplog):
    scene = make_scene("lab", seed=1, frames=60, rotation_error_deg=1.0, translation_error_m=0.05)
    real, calls, rounds = calibrate_module._rounds, [], []

    def unsettled(index, skeleton, start, init, *args, **kwargs):  # every pass ends with the association wandering
        calls.append(init)
        run = real(index, skeleton, start, init, *args, **kwargs)
        rounds.append(run.rounds)
        return dataclasses.replace(run, converged=False, near=False)

    monkeypatch.setattr(calibrate_module, "_rounds", unsettled)
    with caplog.at_level(logging.WARNING, logger="skeletrack.selfcal"):
        result = calibrate(scene.detections, fix_intrinsics=True)
    assert len(calls) == 2 and calls[0] is scene.rig
    # The restart begins where the first pass ended, not at the given rig.
    assert rig_errors(calls[1], scene.truth.rig)["rotation_deg"].max() < 0.5 < \
        rig_errors(scene.rig, scene.truth.rig)["rotation_deg"].max()
    assert any("the rounds were run again from the refined rig" in n for n in result.notes)
    assert any("after 1 restart(s) too" in r.message and "may be wrong" in r.message for r in caplog.records)
    assert not result.converged and result.status == "refined"  # a warning, not a refusal
    assert result.rounds == sum(rounds) and min(rounds) >= 1  # both passes' rounds

    calls.clear()
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="skeletrack.selfcal"):
        result = calibrate(scene.detections, SelfCalParams(restarts=0), fix_intrinsics=True)
    assert len(calls) == 1 and not any("run again" in n for n in result.notes)
    assert any(r.message.startswith("the association moved by more than focal_tolerance every round: ") for r in caplog.records)


def test_an_alternating_association_lets_the_focal_lengths_join_on_what_both_groupings_agree_on(monkeypatch):
    # A few tracklets going back and forth between two person-tracks, every round, by more than
    # focal_tolerance: before, the focal lengths stayed held at the given (3 % off here).
    scene = make_scene("lab", seed=1, frames=90, rotation_error_deg=1.0, translation_error_m=0.05, focal_error=0.03)
    real, first = calibrate_module.cluster_tracklets, []

    def alternating(index, costs, offsets, params, *args):
        if not first:
            first.append(real(index, costs, offsets, params, *args)[0])
        groups = [list(g) for g in first[0]]
        if len(first) % 2 == 0:  # every other round: half the longest group's tracklets join the next
            groups.sort(key=len, reverse=True)
            half = len(groups[0]) // 2
            groups[1] += groups[0][:half]
            groups[0] = groups[0][half:]
        first.append(None)
        return groups, None

    monkeypatch.setattr(calibrate_module, "cluster_tracklets", alternating)
    result = calibrate(scene.detections)
    assert any("the association alternated between groupings" in n and "focal lengths joined" in n
               for n in result.notes), result.notes
    assert result.status == "refined" and all("focal" not in c.held for c in result.cameras)
    assert rig_errors(result.rig, scene.truth.rig)["focal"].max() < 0.01  # from 3 %
    assert calibrate_module._common([[0, 1, 2, 3], [4, 5]], [[0, 1, 4], [2, 3, 5]], _Cameras([0, 1, 0, 1, 0, 1])) \
        == [[0, 1], [2, 3]]  # the parts of one camera ([4], [5]) go


class _Cameras:
    def __init__(self, cameras):
        self.camera = np.asarray(cameras)


def test_a_restart_brings_back_a_run_that_did_not_settle():
    # Lab, 100 frames, every camera 50 cm off, seed 1: four rounds leave the association moving and
    # the rig 13.9 deg off (held-out reprojection 59.1 -> 6.8 px); the restart from that rig lands
    # 0.09 deg / 1.5 cm from the truth.
    scene = make_scene("lab", seed=1, frames=100, translation_error_m=0.5)
    result = calibrate(scene.detections)
    e = rig_errors(result.rig, scene.truth.rig)
    assert e["rotation_deg"].max() < 0.5 and e["centre_m"].max() < 0.05
    assert result.notes[0].startswith("the association did not settle within max_rounds = 4, moving by more than")
    assert not any("may be wrong" in n for n in result.notes)


def test_a_focal_length_moved_beyond_its_prior_is_warned_about(caplog):
    # The given focal lengths 15 % off: refined, they move by more than prior_focal (10 %).
    scene = make_scene("lab", seed=1, frames=60, rotation_error_deg=0.5, translation_error_m=0.02, focal_error=0.15)
    with caplog.at_level(logging.WARNING, logger="skeletrack.selfcal"):
        result = calibrate(scene.detections)
    moved = result.rig.focal_px / scene.rig.focal_px - 1.0
    warned = [n for n in result.notes if "its focal length moved by" in n]
    assert result.status == "refined" and len(warned) == int((np.abs(moved) > 0.1).sum()) > 0
    assert any("more than prior_focal (10 %)" in r.message for r in caplog.records)
    quiet = calibrate(scene.detections, SelfCalParams(prior_focal=0.5))
    assert not any("its focal length moved by" in n for n in quiet.notes)

def test_one_person_standing_still_is_unobservable_and_held():
    scene = make_scene("lab", seed=0, frames=60, people=1, activity=(1.0, 0.0, 0.0), rotation_error_deg=1.0,
                       translation_error_m=0.05)
    result = calibrate(scene.detections)
    held = [c for c in result.cameras if c.held]
    assert held and any("unobservable" in n for n in result.notes)
    if len(held) == len(result.cameras):  # nothing left to refine: no gain, the input is kept
        assert result.kept_input and result.rig is scene.rig
    for c in held:
        assert c.std_rotation_deg > 0.3 or c.std_centre_m > 0.045 or c.std_focal > 0.02  # 1 % of >= 4.5 m
        if "pose" in c.held:  # and its focal length with it: fitted under a held pose, it takes up its error
            assert c.rotation_deg < 1e-3 and c.centre_cm < 1e-3 and "focal" in c.held and c.focal_pct == 0.0


def test_a_pose_unobservable_with_its_focal_free_is_refined_with_the_focal_held():
    # Two people standing, 60 frames: with the focal lengths free, cam_04's centre is unobservable
    # (along the focal-distance valley); with its focal length held at the given it is not. The
    # focal lengths are exact here: the chi-square test would hold them all (focal_hold_level), so it
    # is off to see the others refined.
    scene = make_scene("lab", seed=0, frames=60, people=2, activity=(1.0, 0.0, 0.0), rotation_error_deg=1.0,
                       translation_error_m=0.05)
    result = calibrate(scene.detections, SelfCalParams(focal_hold_level=0.0))
    retried = [n for n in result.notes if n.startswith("with the focal lengths free, the pose")]
    assert result.status == "refined" and len(retried) == 1 and "cam_04 (std" in retried[0]
    by_name = {c.name: c for c in result.cameras}
    assert by_name["cam_04"].held == ("focal",) and by_name["cam_04"].focal_pct == 0.0
    assert not any("pose" in c.held for c in result.cameras)
    assert any(c.focal_pct != 0.0 for c in result.cameras)  # the others' focal lengths are refined
    start, end = rig_errors(scene.rig, scene.truth.rig), rig_errors(result.rig, scene.truth.rig)
    assert end["rotation_deg"][3] < 0.5 * start["rotation_deg"][3]  # cam_04's pose is refined


def test_focal_lengths_the_data_do_not_contradict_are_held_at_the_given():
    # Exact focal lengths: refined, they move by what chance explains (a squared Mahalanobis distance
    # within the chi-square bound), and the poses took the moves up along the focal-distance valley:
    # held at the given, the rig comes out several times closer. 3 % off, they move far beyond it.
    exact = make_scene("lab", seed=2, frames=120, rotation_error_deg=2.0, translation_error_m=0.1)
    held = calibrate(exact.detections)
    free = calibrate(exact.detections, SelfCalParams(focal_hold_level=0.0))
    note = [n for n in held.notes if n.startswith("focal lengths held at the given")]
    assert len(note) == 1 and "within the chi-square bound 15.1" in note[0], held.notes
    assert all(c.held == ("focal",) and c.focal_pct == 0.0 for c in held.cameras)
    assert all(c.held == () and c.focal_pct != 0.0 for c in free.cameras)
    e_held, e_free = rig_errors(held.rig, exact.truth.rig), rig_errors(free.rig, exact.truth.rig)
    assert e_held["centre_m"].max() < 0.006 < 0.5 * e_free["centre_m"].max()  # measured 0.35 and 1.36 cm
    assert e_held["rotation_deg"].max() < e_free["rotation_deg"].max()
    off = make_scene("lab", seed=2, frames=120, rotation_error_deg=2.0, translation_error_m=0.1, focal_error=0.03)
    result = calibrate(off.detections)
    assert not any(n.startswith("focal lengths held") for n in result.notes)
    assert all(c.held == () for c in result.cameras) and rig_errors(result.rig, off.truth.rig)["focal"].max() < 0.01
    with pytest.raises(ValueError, match="focal_hold_level must be < 1"):
        SelfCalParams(focal_hold_level=1.0)


def test_two_cameras_hold_their_focal_lengths():
    scene = make_scene("lab", seed=1, frames=60, cameras=2, rotation_error_deg=0.5, translation_error_m=0.02)
    result = calibrate(scene.detections)
    assert all("focal" in c.held and c.focal_pct == 0.0 for c in result.cameras)
    assert any("two cameras" in n for n in result.notes)


def test_nothing_associable_raises_one_clear_error():
    scene = make_scene("demo", seed=0, frames=40)
    J = scene.skeleton.num_joints
    frames = []
    for fd in scene.detections:  # camera 1 sees people only after camera 0 stopped seeing them
        keep0, keep1 = fd.frame < 20, fd.frame >= 20
        poses = tuple(p if (c == 0 and keep0) or (c == 1 and keep1) else np.zeros((0, J, 3))
                      for c, p in enumerate(fd.poses))
        frames.append(FrameDetections(fd.frame, poses))
    seq = DetectionSequence.from_frames(scene.rig, scene.skeleton, frames)
    with pytest.raises(InputError, match="nothing could be associated"):
        calibrate(seq)
    empty = DetectionSequence.from_frames(scene.rig, scene.skeleton,
                                          [FrameDetections(f.frame, tuple(np.zeros((0, J, 3)) for _ in f.poses))
                                           for f in scene.detections])
    with pytest.raises(InputError, match="nothing to calibrate from"):
        calibrate(empty)
    with pytest.raises(InputError, match="two cameras"):
        calibrate(DetectionSequence.from_frames(scene.rig[:1], scene.skeleton,
                                                [FrameDetections(f.frame, f.poses[:1]) for f in scene.detections]))


def test_associations_agree_within_the_tolerance():
    a = [[0, 1, 2], [3, 4]]
    assert calibrate_module._agree(a, [[0, 1, 2], [3, 4]], 0.0)
    moved = [[0, 1], [2, 3, 4]]  # tracklet 2 changed person: 4 of 6 pairs differ
    assert not calibrate_module._agree(a, moved, 0.5) and calibrate_module._agree(a, moved, 0.7)
    assert calibrate_module._change(a, moved) == pytest.approx(4 / 6)


def test_params_are_validated():
    with pytest.raises(ValueError, match="min_tracklet_frames"):
        SelfCalParams(min_tracklet_frames=0)
    with pytest.raises(ValueError, match="match_ratio"):
        SelfCalParams(match_ratio=1.5)
    with pytest.raises(ValueError, match="kernel"):
        SelfCalParams(kernel="l2")
    with pytest.raises(ValueError, match="first_kernel"):
        SelfCalParams(first_kernel="l2")
    with pytest.raises(ValueError, match="prior_focal"):
        SelfCalParams(prior_focal=float("nan"))
    with pytest.raises(ValueError, match="min_rounds"):
        SelfCalParams(min_rounds=5, max_rounds=4)
    with pytest.raises(ValueError, match="restarts"):
        SelfCalParams(restarts=-1)


# ----- synchronisation: consensus over camera pairs, offsets refined on the pixels -------------

def test_consensus_outvotes_a_pair_whose_deepest_dip_is_wrong():
    from skeletrack.selfcal.sync import consensus_offsets

    s = np.arange(-6, 7)

    def v(k):  # a V with its dip at shift k
        return np.abs(s - k) + 1.0

    wrong = v(3)
    wrong[s == -2] = 0.5  # camera pair (0, 2): its deepest dip says -2, the others imply 3
    offsets, _ = consensus_offsets({(0, 1): v(2), (1, 2): v(1), (0, 2): wrong}, s, 3, 4)
    assert offsets.tolist() == [0, -2, -3]  # d0 - d1 = 2, d1 - d2 = 1, d0 - d2 = 3


def test_nanmedian_ignores_nan():
    from skeletrack.selfcal.tracklets import nanmedian

    x = np.array([[1.0, np.nan, 3.0, 10.0], [np.nan] * 4, [2.0, 4.0, np.nan, np.nan], [5.0, np.nan, np.nan, np.nan]])
    np.testing.assert_array_equal(nanmedian(x), [3.0, np.nan, 3.0, 5.0])


def test_resample_groups_interpolates_a_camera_at_a_fractional_offset():
    from skeletrack.selfcal.matching import TrackletIndex
    from skeletrack.selfcal.sync_refine import resample_groups
    from skeletrack.selfcal.tracklets import CameraPoses, Tracklet

    J = 3
    uv = np.arange(4 * J * 2, dtype=float).reshape(4, J, 2)  # camera 1's poses at its frames 10..13
    poses = [CameraPoses(uv[:2] + 100.0, np.ones((2, J)), np.array([10, 11]), np.zeros(2, np.int64)),
             CameraPoses(uv, np.full((4, J), 0.8), np.arange(10, 14), np.zeros(4, np.int64))]
    index = TrackletIndex(poses, [Tracklet(0, np.arange(2), np.array([10, 11])),
                                  Tracklet(1, np.arange(4), np.arange(10, 14))])
    group, frame, obs, conf = resample_groups(index, [[0, 1]], np.array([0.0, 0.0]), 2)
    assert frame.tolist() == [10, 11, 12, 13] and group.tolist() == [0] * 4
    np.testing.assert_array_equal(obs[:, :, 1], uv)  # whole offsets: the poses themselves
    np.testing.assert_array_equal(obs[:2, :, 0], uv[:2] + 100.0)
    assert np.isnan(obs[2:, :, 0]).all() and (conf[2:, :, 0] == 0).all()
    # Offset 0.5: the first camera's frame F is camera 1's time F - 0.5, between two of its frames.
    _, frame, obs, conf = resample_groups(index, [[0, 1]], np.array([0.0, 0.5]), 2)
    assert frame.tolist() == [10, 11, 12, 13]
    rows = np.flatnonzero(np.isfinite(obs[:, 0, 1, 0]))
    assert frame[rows].tolist() == [11, 12, 13]
    np.testing.assert_allclose(obs[rows, :, 1], 0.5 * (uv[:-1] + uv[1:]))
    assert np.allclose(conf[rows, :, 1], 0.8)


def test_calibrate_synchronises_a_rig_two_degrees_off():
    """Issue 15, criterion 4's scene at a seed the tracklet scores alone got wrong by 12 frames:
    the consensus over the camera pairs and the offsets refined on the pixels get every one."""
    scene = make_scene("lab", seed=1, frames=300, rotation_error_deg=2.0, translation_error_m=0.1,
                       time_offset_max_frames=12)
    result = calibrate(scene.detections, sync=True)
    np.testing.assert_array_equal(np.rint(result.time_offsets_frames), scene.truth.time_offsets_frames)
    assert np.abs(result.time_offsets_frames - scene.truth.time_offsets_frames).max() < 0.3


DEMO_TRIAL = "pose2sim_demo/S00_Demo_Session/S00_P01_MultiParticipants/S00_P01_T02_Participants1-2"


@pytest.mark.skipif(data_dir() is None or not (data_dir() / DEMO_TRIAL).is_dir(),
                    reason="Pose2Sim's demo session is not in the shared data")
def test_pose2sim_demo_refines_poses_with_the_given_focal_lengths():
    # 1.7 s of people barely moving: no pose is observable with the focal lengths free; with them
    # held at the given, three of four are, and the held-out reprojection falls from 8.5 to 1.75 px
    # (BENCHMARKS, "A second real recording").
    from skeletrack.io import read_detections
    from skeletrack.io.session import read_trial
    from skeletrack.skeleton import get_skeleton

    trial = read_trial(data_dir() / DEMO_TRIAL)
    seq = read_detections(trial.pose, read_calibration(trial.calibration), skeleton=get_skeleton(trial.skeleton))
    result = calibrate(seq)
    assert result.status == "refined" and any(n.startswith("with the focal lengths free, the pose")
                                              for n in result.notes)
    assert all(c.focal_pct == 0.0 and "focal" in c.held for c in result.cameras)
    assert [c.name for c in result.cameras if "pose" in c.held] == ["cam_03"]
    assert result.reproj_after_px < 0.3 * result.reproj_before_px
