"""A camera the association lost, placed again from the people the other cameras see
(skeletrack.selfcal.resection). Seeded, small scenes."""

from __future__ import annotations

import numpy as np
import pytest

from skeletrack.camera import Camera, Rig
from skeletrack.selfcal import SelfCalParams, calibrate, rig_errors
from skeletrack.selfcal.matching import group_medians, tracklet_index
from skeletrack.selfcal.report import rotation_angle_deg, tracklet_people
from skeletrack.selfcal.resection import (_correspondences, _explained, _median_within, _Scorer, grouped_share,
                                       lost_cameras, resect_camera)
from skeletrack.synthetic import make_scene, rotation_about


@pytest.fixture(scope="module")
def lab():
    """A lab scene, its tracklets and the true grouping of them (one group per person)."""
    scene = make_scene("lab", seed=0, frames=120)
    params = SelfCalParams()
    index = tracklet_index(scene.detections, params)
    people = tracklet_people(index, scene.truth.per_frame)
    groups = [np.flatnonzero(people == p).tolist() for p in np.unique(people) if p >= 0]
    return scene, params, index, groups


def test_grouped_share_and_lost_cameras(lab):
    scene, params, index, groups = lab
    share = grouped_share(index, groups)
    assert np.all(share > 0.9)
    assert not lost_cameras(index, groups, params).any()
    # Camera 2 keeps only its shortest tracklet in a group: the association lost it.
    mine = [k for g in groups for k in g if index.camera[k] == 2]
    keep = min(mine, key=lambda k: len(index.tracklets[k].poses))
    fewer = [[k for k in g if index.camera[k] != 2 or k == keep] for g in groups]
    assert grouped_share(index, fewer)[2] < 0.3
    np.testing.assert_array_equal(lost_cameras(index, fewer, params), [False, False, True, False, False])


def test_resection_places_a_camera_from_the_others_people(lab):
    scene, params, index, groups = lab
    truth = scene.truth.rig
    cam = truth[2]
    R = cam.R @ rotation_about(np.array([0.3, 1.0, 0.2]), np.deg2rad(20.0))
    wrong = Camera(cam.name, cam.K, R, cam.t + np.array([0.8, -0.5, 0.3]), cam.dist, cam.size, cam.fisheye)
    rig = Rig([wrong if c == 2 else truth[c] for c in range(len(truth))])
    found, score, before = resect_camera(index, groups, np.zeros(len(truth), np.int64), rig, cam, 2, params)
    assert found is not None and score > 3 * before
    assert rotation_angle_deg(found.R, cam.R) < 0.2
    assert np.linalg.norm(found.center - cam.center) < 0.02
    # Its true pose explains its tracklets at least as well: nothing better to find there.
    again, _, _ = resect_camera(index, groups, np.zeros(len(truth), np.int64), truth, cam, 2, params)
    if again is not None:
        assert rotation_angle_deg(again.R, cam.R) < 0.5


def test_median_within_the_gate_without_sorting_is_the_median_test():
    rng = np.random.default_rng(0)
    sizes = rng.integers(1, 9, 400)  # odd and even blocks, one value upwards
    err = rng.choice([0.5, 1.0, 1.5, 2.0, 2.5, 3.0, np.inf], sizes.sum())  # ties at the gate, and behind the camera
    key = np.repeat(np.arange(len(sizes)), sizes)
    starts = np.r_[0, np.cumsum(sizes)[:-1]]
    for gate in (0.75, 1.5, 1.75, 2.0, 10.0):
        _, med, _ = group_medians(key, err)
        np.testing.assert_array_equal(_median_within(starts, err, gate), med <= gate)


def test_scorer_scores_as_explained_and_leaves_only_poses_that_cannot_reach(lab):
    scene, params, index, groups = lab
    truth = scene.truth.rig
    pair, track, X, uv = _correspondences(index, groups, np.zeros(len(truth), np.int64), truth, 2, params)
    order = np.argsort(pair, kind="stable")
    pair, track, X, uv = pair[order], track[order], X[order], uv[order]
    length = np.array([len(t.poses) for t in index.tracklets], dtype=float)
    gate = params.resect_gate * float(index.median_pose_size[2])
    scorer = _Scorer(pair, track, X, uv, length, gate, chunks=3)
    cam, scores = truth[2], []
    for deg in (0.0, 0.5, 1.0, 2.0, 5.0):
        moved = cam.with_pose(cam.R @ rotation_about(np.array([0.2, 1.0, 0.1]), np.deg2rad(deg)), cam.t)
        full, _ = _explained(moved, pair, track, X, uv, length, gate)
        assert scorer.score(moved) == full
        assert scorer.score(moved, beat=full) == full  # it reaches what it explains
        assert scorer.score(moved, beat=full + 1.0) is None  # and no more
        scores.append(full)
    assert scores[0] > 0 and scores[-1] < scores[0]  # the gate bites: the scores differ


def test_calibrate_places_the_camera_its_first_round_lost_again():
    # Every camera 50 cm off: the first round matches cam_03's tracklets to the wrong person, and
    # without resection the adjustment fits cam_03 to them (44 deg and 42 % focal off; held-out
    # reprojection 67 -> 5.8 px, so the "no worse" rule cannot tell).
    scene = make_scene("lab", seed=1, frames=150, translation_error_m=0.5)
    result = calibrate(scene.detections)
    e = rig_errors(result.rig, scene.truth.rig)
    assert e["rotation_deg"].max() < 0.5 and e["centre_m"].max() < 0.05
    assert any("cam_03" in n and "placed again by resection" in n for n in result.notes)
    off = calibrate(scene.detections, SelfCalParams(lost_share=0.0))  # resection off: the silent failure
    assert rig_errors(off.rig, scene.truth.rig)["rotation_deg"].max() > 10.0 and off.status == "refined"


def test_lost_share_is_validated():
    assert SelfCalParams(lost_share=0.0).lost_share == 0.0  # never
    with pytest.raises(ValueError, match="lost_share"):
        SelfCalParams(lost_share=1.0)
    with pytest.raises(ValueError, match="resect_gate"):
        SelfCalParams(resect_gate=0.0)


def test_a_camera_still_lost_at_the_end_is_warned_about(monkeypatch, caplog):
    from skeletrack.selfcal import calibration as calibrate_module

    monkeypatch.setattr(calibrate_module, "resect_camera", lambda *a, **k: (None, 0.0, 0.0))  # finds nothing
    scene = make_scene("lab", seed=1, frames=150, translation_error_m=0.5)
    with caplog.at_level("WARNING", logger="skeletrack.selfcal.calibration"):
        result = calibrate(scene.detections)
    assert any(n.startswith("cam_03: the association grouped only") for n in result.notes)
    assert any("cam_03" in r.getMessage() and "rests on few matches" in r.getMessage() for r in caplog.records)


@pytest.fixture(scope="module")
def split_scene():
    # Every camera 2 m off, 150 frames: the first round leaves cam_04 and cam_05 in person-tracks
    # of their own, which share no person-frame with cam_01 and cam_02 (cam_03 is lost). Before
    # the split was looked for, the adjustment placed the two parts by the gauge priors alone
    # (15.8 deg off at the end, the held-out reprojection 106 -> 6.6 px, as low as the truth's).
    return make_scene("lab", seed=1, frames=150, translation_error_m=2.0)


def test_calibrate_joins_a_rig_the_association_split(split_scene):
    result = calibrate(split_scene.detections)
    e = rig_errors(result.rig, split_scene.truth.rig)
    assert e["rotation_deg"].max() < 0.5 and e["centre_m"].max() < 0.05
    for name in ("cam_04", "cam_05"):
        assert any(n.startswith(f"{name}: shares no person-frame with cam_01, cam_02") and "placed again" in n
                   for n in result.notes)


def test_a_rig_still_split_at_the_end_is_held_and_warned_about(split_scene, monkeypatch, caplog):
    from skeletrack.selfcal import calibration as calibrate_module

    monkeypatch.setattr(calibrate_module, "resect_camera", lambda *a, **k: (None, 0.0, 0.0))  # finds nothing
    with caplog.at_level("WARNING", logger="skeletrack.selfcal.calibration"):
        # Without the restart, which from this unsettled run's rig joins the rig by itself.
        result = calibrate(split_scene.detections, SelfCalParams(restarts=0))
    start = split_scene.detections.rig
    for c, name in ((3, "cam_04"), (4, "cam_05")):
        assert any(n.startswith(f"{name}: shares no person-frame with") and "held at its start" in n
                   for n in result.notes)
        assert any(r.getMessage().startswith(f"{name}: shares no person-frame") for r in caplog.records)
        # Held at its start (here every camera ends held and the input is kept: nothing improved).
        np.testing.assert_allclose(result.rig[c].R, start[c].R, atol=1e-5)
        np.testing.assert_allclose(result.rig[c].center, start[c].center, atol=1e-4)
