import numpy as np
import pytest

from skeletrack.pipeline import per_frame
from skeletrack.structures import FrameResult
from skeletrack.synthetic import make_scene
from skeletrack.tracking import IncrementalTracker, TrackingParams, postprocess_track, skeleton_cost, track


def results_for(preset="lab", seed=0, frames=90, **kw):
    scene = make_scene(preset, seed=seed, frames=frames, **kw)
    return scene, list(per_frame(scene.detections))


def fake(frame, pts):
    pts = np.asarray(pts, dtype=float).reshape(len(pts), -1, 3)
    K, J = pts.shape[:2]
    return FrameResult(frame, pts, np.zeros((K, J), np.int8), (), np.zeros((K, J)), np.zeros((K, J), np.int16))


def test_skeleton_cost_is_eq12_and_iou():
    A = np.zeros((1, 3, 3))
    B = np.array([[[0.1, 0, 0], [0, 0.3, 0], [np.nan] * 3]])
    cost, iou = skeleton_cost(A, B)
    assert cost[0, 0] == pytest.approx(0.2) and iou[0, 0] == pytest.approx(2 / 3)


def test_two_walkers_make_two_tracks_with_gaps_bridged():
    p = TrackingParams(min_length_frames=3, min_mean_joints=1)
    frames = []
    for f in range(12):
        a = [[f * 0.03, 0, 1.0]] * 4
        b = [[5 - f * 0.03, 2, 1.0]] * 4
        if f in (4, 5):  # person b missed for two frames
            frames.append(fake(f, [a]))
        else:
            frames.append(fake(f, [a, b]))
    tracks, member = track(frames, p)
    assert len(tracks) == 2
    b_track = [t for t in tracks if t.points[0, 0, 1] > 1][0]
    assert b_track.frames.tolist() == list(range(12))  # the gap is filled
    np.testing.assert_allclose(b_track.points[4, 0], [5 - 4 * 0.03, 2, 1.0], atol=1e-9)


def test_far_jump_is_not_linked_and_short_tracks_are_culled():
    p = TrackingParams(min_length_frames=3, min_mean_joints=1)
    frames = [fake(f, [[[0.0, 0, 1]] * 4]) for f in range(5)] + [fake(f, [[[3.0, 0, 1]] * 4]) for f in range(5, 7)]
    tracks, _ = track(frames, p)
    assert [len(t) for t in tracks] == [5]  # the 2-frame track after the 3 m jump is culled


def test_filters():
    p = TrackingParams()
    frames = np.arange(5)
    X = np.zeros((5, 2, 3))
    X[:, :, 0] = np.arange(5)[:, None] * 0.02
    X[2, 0] = [5.0, 5, 5]  # a jump
    X[3, 1] = np.nan  # a missing joint
    f, Y, measured = postprocess_track(frames, X, p)
    assert measured.all()
    np.testing.assert_allclose(Y[3, 1], [0.06, 0, 0], atol=1e-9)  # interpolated, then smoothed (linear: unchanged)
    assert np.all(np.isfinite(Y[2, 0]))  # the jumping joint was dropped, then interpolated back
    np.testing.assert_allclose(Y[2, 0], [0.04, 0, 0], atol=1e-9)


def test_incremental_equals_offline_on_a_synthetic_scene():
    scene, results = results_for("lab", seed=1, frames=120)
    params = TrackingParams()
    offline, member_off = track(results, params, fps=scene.fps)
    inc = IncrementalTracker(params, fps=scene.fps)
    released = []
    for r in results:
        out = inc.push(r)
        for rel in out:
            assert rel.frame <= r.frame - params.max_gap_frames  # latency of max_gap_frames
        released += out
    released += inc.flush()
    online, member_on = inc.finish()
    assert member_on == member_off
    assert [t.id for t in online] == [t.id for t in offline]
    for a, b in zip(online, offline):
        np.testing.assert_array_equal(a.frames, b.frames)
        np.testing.assert_allclose(a.points, b.points, equal_nan=True)
    # Every released frame already had the final ids and joints of the kept tracks.
    kept = {t.id: t for t in offline}
    assert [r.frame for r in released] == [r.frame for r in results]
    for rel in released:
        for tid, pts in zip(rel.ids, rel.points):
            if tid in kept:
                t = kept[tid]
                i = int(np.searchsorted(t.frames, rel.frame))
                np.testing.assert_allclose(pts, t.points[i], equal_nan=True)


def test_frames_must_increase():
    inc = IncrementalTracker()
    inc.push(fake(3, [[[0.0, 0, 1]]]))
    with pytest.raises(ValueError, match="increasing"):
        inc.push(fake(3, [[[0.0, 0, 1]]]))


def test_params_validation():
    with pytest.raises(ValueError, match="max_gap_frames"):
        TrackingParams(max_gap_frames=2, joint_gap_frames=1)
    assert TrackingParams().tau_s(1, fps=30) == pytest.approx(0.1 + 6.0 / 30)


# ----- sprinters (issue 17): the predicted link rule -------------------------------------------

def _sprinter(frames=80, seed=0):
    """One sprinter's true joints (T, 25, 3) at a steady 12 m/s, 25 fps, turning gently, and headings."""
    from skeletrack.synthetic import MotionParams, simulate_people

    m = simulate_people(MotionParams(people=1, frames=frames, fps=25.0, region="pitch", pitch_size_m=(400.0, 400.0),
                                     activity=(0.0, 0.0, 1.0), run_speed_mps=(12.0, 12.0), turn_noise_rad_s=0.3),
                        np.random.default_rng(seed))
    assert np.allclose(m.speed_mps, 12.0)
    return m.points[:, 0], m.heading_rad[:, 0]


def _measured(X, rng, noise_m=0.02, joint_miss=0.1):
    """Triangulated-like copies: Gaussian noise, some joints missing."""
    Y = X + rng.normal(scale=noise_m, size=X.shape)
    Y[rng.random(X.shape[:-1]) < joint_miss] = np.nan
    return Y


def test_sprinter_keeps_one_identity_through_a_10_frame_gap():
    X, _ = _sprinter()
    rng = np.random.default_rng(1)
    lost = range(41, 50)  # seen at 40, then at 50: a link across 10 frames, 4.8 m, max_gap_frames allows
    frames = [fake(f, _measured(X[f][None], rng)) for f in range(len(X)) if f not in lost]
    tracks, member = track(frames, TrackingParams(), fps=25.0)
    assert len(tracks) == 1 and tracks[0].frames.tolist() == list(range(len(X)))
    assert set(member.values()) == {tracks[0].id} and len(member) == len(frames)
    # The paper's speed bound (6 m/s from the last position) loses him at every frame.
    tracks, _ = track(frames, TrackingParams(link_rule="speed", min_length_frames=1), fps=25.0)
    assert len(tracks) == len(frames)


def test_two_sprinters_1_m_apart_do_not_swap():
    """B runs 1 m to A's left, two frames (0.96 m) behind; each is missed for two frames, B just
    before A, so that A's last skeleton and B's next one are 1 m apart with nothing in between:
    a bound on the displacement from the last position that admits a sprint (12.5 m/s) takes that
    link and swaps them; the prediction of where A is heading does not."""
    X, heading = _sprinter()
    left = np.stack([-np.sin(heading), np.cos(heading), np.zeros_like(heading)], axis=-1)  # (T, 3)
    rng = np.random.default_rng(2)
    frames, person = [], {}
    for f in range(2, len(X)):
        a, b = X[f], X[f - 2] + left[f - 2]
        missed_a = f % 20 in (18, 19)
        missed_b = f % 20 in (17, 18)
        people = [p for p, missed in ((0, missed_a), (1, missed_b)) if not missed]
        if not people:
            continue
        frames.append(fake(f, np.stack([_measured((a, b)[p][None], rng)[0] for p in people])))
        for k, p in enumerate(people):
            person[(f, k)] = p
    for params, swaps in ((TrackingParams(), False),
                          (TrackingParams(link_rule="speed", max_speed_mps=12.5), True)):
        _, member = track(frames, params, fps=25.0)
        people_of = {}
        for key, tid in member.items():
            people_of.setdefault(tid, set()).add(person[key])
        assert any(len(p) > 1 for p in people_of.values()) == swaps, (params.link_rule, people_of)
        if not swaps:
            assert len(people_of) == 2
