"""The refinement of tracks (``skeletrack.refinement``): the LM settings, the windows, the pool,
end-to-end refinements of a noise-free synthetic track, the result record, the ``extra_factors``
hook and the deprecated names.

The factor families themselves (residuals, Jacobians, noise, the catalogue in ``factors/``) are
checked in test_factors.py.
"""

from __future__ import annotations

import dataclasses
import functools
import multiprocessing
import os
import threading
from pathlib import Path

import gtsam
import numpy as np
import pytest

from skeletrack import execution
from skeletrack.config import Config
from skeletrack.factors import FactorNoise, add_bone_factors, add_reprojection_factors, joint_key
from skeletrack.pipeline import per_frame, reconstruct
from skeletrack.refinement import (
    PoolParams,
    RefinementParams,
    RefinementResult,
    TrackProblem,
    WindowKeys,
    adaptive_acceleration_sigma,
    frame_observations,
    parallel_threshold,
    refine_track,
    refine_tracks,
    track_problems,
)
from skeletrack.refinement import graph as refinement_graph
from skeletrack.refinement.graph import separate_coincident, windows
from skeletrack.refinement.solve import lm_params
from skeletrack.synthetic import make_scene
from skeletrack.tracking import IncrementalTracker

PIN_SIGMA_M = 1e-4  # the hook tests' tight prior
PIN_SHIFT_M = np.array([0.04, -0.03, 0.02])  # where they move a frame's joints to (5.4 cm, rigidly)


def pipeline_problems(scene) -> list[TrackProblem]:
    """The scene's tracks as the pipeline hands them to the refinement."""
    config = Config()
    tracker = IncrementalTracker(config.tracking, scene.detections.fps, release=False)
    measured = {}
    for result in per_frame(scene.detections, config, predict=lambda f: tracker.predict(f)[1]):
        measured.update(frame_observations([result]))
        tracker.push(result)
    tracks, membership = tracker.finish()
    return track_problems(tracks, membership, measured, scene.rig, scene.skeleton, scene.detections.fps)


@pytest.fixture(scope="module")
def walking():
    """20 frames of one walking person seen by 4 cameras, with exact (undistorted) projections."""
    scene = make_scene("clean", seed=0, people=1, frames=20, fps=30.0)
    X = np.array(scene.truth.points[:, 0], dtype=float)  # (T, J, 3), m
    T, J, _ = X.shape
    rig = scene.rig
    obs = np.stack([cam.project(X.reshape(-1, 3), distort=False).reshape(T, J, 2) for cam in rig], axis=2)
    assert all(cam.in_front(X.reshape(-1, 3)).all() for cam in rig)

    def problem(initial):
        return TrackProblem(0, np.arange(T), initial, obs.astype(np.float32), np.ones((T, J, len(rig)), np.float32),
                            np.stack([c.K for c in rig]), rig.rotations, rig.translations,
                            scene.skeleton.bone_array, scene.skeleton.flip_index, scene.fps)

    return X, problem


# ---------------------------------------------------------------------------------------------
# LM settings


def test_lm_absolute_tolerance_bounds_the_decrease_not_the_error():
    params = RefinementParams()
    lm = lm_params(params, params.max_iterations)
    assert lm.getMaxIterations() == 30 and lm.getOrderingType() == "COLAMD"
    rel, abs_, err = lm.getRelativeErrorTol(), lm.getAbsoluteErrorTol(), lm.getErrorTol()
    assert (rel, abs_, err) == (params.relative_error_tol, params.absolute_error_tol, 0.0)
    # An error that drops below absolute_error_tol by a large step does not stop LM...
    assert not gtsam.checkConvergence(rel, abs_, err, 10.0, 1e-7)
    # ...a decrease at most absolute_error_tol does, and so does a relative decrease <= 1e-3.
    assert gtsam.checkConvergence(0.0, abs_, err, 1e-7, 0.5e-7)
    assert gtsam.checkConvergence(rel, 0.0, err, 100.0, 99.95)
    assert not gtsam.checkConvergence(rel, abs_, err, 100.0, 99.0)


def test_lm_damping_floor_sets_the_first_and_lowest_lambda():
    params = RefinementParams()
    lm = lm_params(params, params.max_iterations)
    assert lm.getlambdaInitial() == params.lambda_floor == 0.01 and lm.getlambdaLowerBound() == 0.01
    own = gtsam.LevenbergMarquardtParams()
    lm0 = lm_params(RefinementParams(lambda_floor=0.0), 30)
    assert (lm0.getlambdaInitial(), lm0.getlambdaLowerBound()) == (own.getlambdaInitial(), own.getlambdaLowerBound())
    for bad in (-1.0, float("inf"), float("nan"), 1e5):
        with pytest.raises(ValueError, match="lambda_floor"):
            RefinementParams(lambda_floor=bad)


def test_damping_floor_leaves_a_well_observed_track_where_it_was():
    """The floor only spares LM's climbs back from tiny damping: on a well observed track (no
    rejected step) it refines to the same joints, within 0.1 mm."""
    problems = pipeline_problems(make_scene("lab", seed=1, frames=40))
    assert problems
    for problem in problems[:2]:
        a = refine_track(problem, RefinementParams(lambda_floor=0.0))
        b = refine_track(problem, RefinementParams())
        assert b.status == "converged" and b.final_error <= a.final_error * (1 + 1e-6)
        assert np.nanmax(np.linalg.norm(a.points - b.points, axis=-1)) < 1e-4


# ---------------------------------------------------------------------------------------------
# where the tracks are refined


def test_parallel_threshold_follows_how_processes_start(monkeypatch):
    assert parallel_threshold(PoolParams(min_person_frames=50)) == 50
    monkeypatch.setattr(threading, "active_count", lambda: 1)
    monkeypatch.setattr(multiprocessing, "get_start_method", lambda allow_none=False: "fork")
    assert parallel_threshold(PoolParams()) == 200
    monkeypatch.setattr(multiprocessing, "get_start_method", lambda allow_none=False: "spawn")
    assert parallel_threshold(PoolParams()) == 2000
    # no method set yet: the platform's default, first of get_all_start_methods()
    monkeypatch.setattr(multiprocessing, "get_start_method", lambda allow_none=False: None)
    monkeypatch.setattr(multiprocessing, "get_all_start_methods", lambda: ["forkserver", "spawn", "fork"])  # 3.14
    assert parallel_threshold(PoolParams()) == 2000
    monkeypatch.setattr(multiprocessing, "get_all_start_methods", lambda: ["fork", "spawn", "forkserver"])
    assert parallel_threshold(PoolParams()) == 200
    monkeypatch.setattr(threading, "active_count", lambda: 2)  # forking with threads: no
    assert parallel_threshold(PoolParams()) == 2000


def test_pool_params_are_checked_and_part_of_the_execution_configuration():
    assert execution.PoolParams is PoolParams
    assert PoolParams() == PoolParams(workers=0, min_person_frames=0)
    with pytest.raises(ValueError, match="workers must be >= 0"):
        PoolParams(workers=-1)
    with pytest.raises(ValueError, match="min_person_frames must be >= 0"):
        PoolParams(min_person_frames=-1)


def test_pool_refines_as_this_process_does():
    problems = pipeline_problems(make_scene("lab", seed=2, frames=30))[:3]
    assert len(problems) >= 2
    serial = refine_tracks(problems, RefinementParams(), pool=PoolParams(workers=1))
    pooled = refine_tracks(problems, RefinementParams(), pool=PoolParams(workers=2))
    assert all(isinstance(r, RefinementResult) for r in serial + pooled)
    assert [r.track_id for r in serial] == [p.track_id for p in problems]
    for a, b in zip(serial, pooled):
        np.testing.assert_array_equal(a.points, b.points)
        assert (a.track_id, a.iterations, a.final_error) == (b.track_id, b.iterations, b.final_error)


def _daemon_refines(problems, out):
    out.put([r.status for r in refine_tracks(problems, RefinementParams(), pool=PoolParams(workers=2))])


def test_a_daemon_process_refines_in_itself():
    """A daemon process may not start processes: refine_tracks stays in it instead of failing."""
    problems = pipeline_problems(make_scene("lab", seed=2, frames=20))[:2]
    ctx = multiprocessing.get_context("fork")
    out = ctx.Queue()
    proc = ctx.Process(target=_daemon_refines, args=(problems, out), daemon=True)
    proc.start()
    statuses = out.get(timeout=120)
    proc.join(timeout=30)
    assert proc.exitcode == 0 and statuses and all(st == "converged" for st in statuses)


# ---------------------------------------------------------------------------------------------
# windows


def fewest_windows(T: int, W: int, O: int) -> int:
    """The fewest windows of at most W frames, neighbours sharing at least O, that cover T frames."""
    n = 1
    while n * W - (n - 1) * O < T:  # n windows reach at most n W - (n - 1) O frames
        n += 1
    return n


@pytest.mark.parametrize(("W", "O"), [(300, 30), (8, 2), (10, 0), (5, 1), (7, 2), (50, 24), (3, 0)])
def test_windows_are_the_fewest_that_cover_the_track_spread_evenly(W, O):
    params = RefinementParams(window_frames=W, overlap_frames=O)
    for T in [*range(1, 8 * W), 10 * W + 7, 33 * W + 1]:
        spans = windows(T, params)
        starts = [w[0] for w in spans]
        lengths = {e - s for s, e, _, _ in spans}
        assert len(spans) == fewest_windows(T, W, O), T
        assert spans[0][0] == 0 and spans[-1][1] == T and spans[0][2] == 0 and spans[-1][3] == T, T
        assert len(lengths) == 1 and lengths.pop() <= W, T  # one length, at most window_frames
        gaps = np.diff(starts)
        assert len(gaps) == 0 or (gaps.min() > 0 and gaps.max() - gaps.min() <= 1), T  # evenly spread:
        if len(starts) > 1:  # each start is the nearest frame to its even share of the track
            ideal = np.arange(len(starts)) * (T - (spans[0][1] - spans[0][0])) / (len(starts) - 1)
            assert np.abs(np.array(starts) - ideal).max() <= 0.5, T
        for (s, e, kf, kt), nxt in zip(spans, spans[1:]):
            assert e - nxt[0] >= O, T  # neighbours share at least overlap_frames
            assert kt == nxt[2] and kt == (nxt[0] + e) // 2, T  # the kept parts tile, switching mid-overlap
            assert s <= kf < kt <= e, T


def test_windows_examples():
    params = RefinementParams()  # 300 frames, 30 shared
    assert windows(300, params) == [(0, 300, 0, 300)]
    # 301 frames: two windows of 166, sharing [135, 166) and switching at 150.
    assert windows(301, params) == [(0, 166, 0, 150), (135, 301, 150, 301)]
    assert windows(700, params) == [(0, 254, 0, 238), (223, 477, 238, 461), (446, 700, 461, 700)]
    # 1000 frames: 4 windows of 273, starting at 0, 242.3, 484.7 and 727, to the nearest frame.
    assert windows(1000, params) == [(0, 273, 0, 257), (242, 515, 257, 500), (485, 758, 500, 742),
                                     (727, 1000, 742, 1000)]
    assert windows(20, RefinementParams(window_frames=8, overlap_frames=2)) == [
        (0, 8, 0, 7), (6, 14, 7, 13), (12, 20, 13, 20)]


# ---------------------------------------------------------------------------------------------
# end to end

# The constant-velocity prior biases real motion: on this scene, refined from the truth itself
# without bones, joints end up to 1.44 mm (mean 0.07 mm) away from it (factors/smoothness.md).
SMOOTHNESS_BIAS_M = 1.5e-3
# With adaptive_smoothness the second solve's prior is this walker's own acceleration (clipped at
# 5 m/s^2, against the fixed 20): tighter, so on noise-free images the bias grows, to 7.1 mm at
# most (mean 0.32 mm) on this scene (factors/smoothness.md).
ADAPTIVE_BIAS_M = 7.5e-3


@pytest.mark.parametrize(("params", "start_sd_m", "n_windows", "max_m", "mean_m"), [
    (RefinementParams(smoothness=False, bones=False), 0.05, 1, 1e-5, 1e-6),
    (RefinementParams(), 0.001, 1, SMOOTHNESS_BIAS_M, 3e-4),
    (RefinementParams(adaptive_smoothness=True), 0.01, 1, ADAPTIVE_BIAS_M, 5e-4),
    (RefinementParams(window_frames=8, overlap_frames=2), 0.001, 3, SMOOTHNESS_BIAS_M, 3e-4),
    (RefinementParams(bones=False), 0.02, 1, SMOOTHNESS_BIAS_M, 1e-4),
], ids=["reprojection-only", "defaults", "adaptive-sigma", "three-windows", "coarse-start-no-bones"])
def test_refine_track_recovers_noise_free_truth(walking, params, start_sd_m, n_windows, max_m, mean_m):
    X, problem = walking
    initial = X + np.random.default_rng(1).normal(scale=start_sd_m, size=X.shape)
    start = np.linalg.norm(initial - X, axis=-1)
    assert start.max() > 0.002
    result = refine_track(problem(initial), params)
    assert result.status == "converged" and result.windows == n_windows and result.covariance is None
    assert result.variables == X.shape[0] * X.shape[1] and result.iterations > 0
    assert result.final_error < result.initial_error
    err = np.linalg.norm(result.points - X, axis=-1)
    assert err.max() < max_m and err.mean() < mean_m
    assert err.mean() < start.mean() / 5


def test_refine_track_reaches_the_same_optimum_from_a_coarse_start(walking):
    """Without bones (whose lengths are measured on the start), the start does not matter."""
    X, problem = walking
    params = RefinementParams(bones=False)
    from_truth = refine_track(problem(X.copy()), params).points
    coarse = X + np.random.default_rng(2).normal(scale=0.02, size=X.shape)
    result = refine_track(problem(coarse), params)
    assert result.status == "converged"
    assert np.linalg.norm(result.points - from_truth, axis=-1).max() < 1e-4
    # The optimum is not the truth: that is the smoothness bias.
    assert 1e-4 < np.linalg.norm(from_truth - X, axis=-1).max() < SMOOTHNESS_BIAS_M


def test_refine_track_takes_reprojection_depths_from_the_initial_values(walking, monkeypatch):
    """Every window's reprojection sigmas, in both passes, come from the initial joints' depths."""
    X, problem = walking
    initial = X + np.random.default_rng(3).normal(scale=0.01, size=X.shape)
    seen = []

    def spy(graph, cameras, obs_px, obs_conf, present, noise, initial):
        seen.append(initial.copy())
        return add_reprojection_factors(graph, cameras, obs_px, obs_conf, present, noise, initial)

    monkeypatch.setattr(refinement_graph, "add_reprojection_factors", spy)
    params = RefinementParams(window_frames=8, overlap_frames=2)
    spans = windows(len(X), params)
    result = refine_track(problem(initial), params)
    assert result.status == "converged" and result.windows == 3
    assert len(seen) >= len(spans)
    slices = [initial[s:e] for s, e, _, _ in spans]
    for got in seen:
        assert any(got.shape == want.shape and np.array_equal(got, want) for want in slices)


def test_refinement_separates_coincident_joints_by_1_mm():
    XA, XB = np.array([0.1, 0.2, 1.0]), np.array([0.25, 0.12, 0.78])
    bones = np.array([[0, 1], [1, 2], [2, 3]])
    points = np.array([[XA, XB, XB + [0.0, 0.0, 0.0005], XB + [0.0, 0.002, 0.0]],  # bone 1: 0.5 mm; bone 2: 2 mm
                       [XA, XA, XB, [np.nan] * 3]])  # bone 0 at one point; joint 3 missing
    before = points.copy()
    out = separate_coincident(points, bones)
    np.testing.assert_array_equal(points, before)  # the input is not changed
    moved = np.zeros(points.shape[:2], bool)
    moved[0, 2] = moved[1, 1] = True  # the second joint of each bone closer than 1 mm
    np.testing.assert_array_equal(out[~moved], before[~moved])
    np.testing.assert_allclose(out[0, 2], out[0, 1] + [1e-3, 0.0, 0.0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(out[1, 1], out[1, 0] + [1e-3, 0.0, 0.0], rtol=0, atol=1e-15)
    # Apart, the bone factor has a finite Jacobian again (at one point it is NaN: test_factors.py).
    graph = gtsam.NonlinearFactorGraph()
    add_bone_factors(graph, np.ones((1, 2), bool), np.array([[0, 1]]), np.array([0.3]), FactorNoise())
    values = gtsam.Values()
    values.insertPoint3(0, out[1, 0])
    values.insertPoint3(1, out[1, 1])
    A, _ = graph.linearize(values).at(0).jacobian()
    assert np.isfinite(A).all()


def test_refine_track_makes_progress_from_coincident_joints(walking):
    """A bone's two joints at one point (NaN bone Jacobian) no longer stall LM (factors/bone.md)."""
    X, problem = walking
    initial = X + np.random.default_rng(2).normal(scale=0.005, size=X.shape)
    bones = problem(initial).bones
    a, b = bones[0]
    initial[7, b] = initial[7, a]  # joint b of frame 7 starts 0.5 m from the truth, on joint a
    assert np.linalg.norm(initial[7, b] - X[7, b]) > 0.1
    result = refine_track(problem(initial), RefinementParams())
    assert result.status == "converged" and result.iterations > 0
    assert result.final_error < 1e-3 * result.initial_error
    assert np.linalg.norm(result.points - X, axis=-1).max() < 0.005
    assert np.linalg.norm(result.points[7, b] - X[7, b]) < 0.005


def test_adaptive_acceleration_sigma_is_the_tracks_own_mean_acceleration_clipped():
    params = RefinementParams(adaptive_smoothness=True)
    fps = 30.0
    t = np.arange(10) / fps
    still = np.zeros((10, 2, 3))
    assert adaptive_acceleration_sigma(still, fps, params) == params.adaptive_min_mps2
    # Constant acceleration a on every joint: the mean second difference * fps^2 is a.
    for a, want in ((12.0, 12.0), (500.0, params.adaptive_max_mps2)):
        moving = np.zeros((10, 2, 3))
        moving[..., 0] = 0.5 * a * t[:, None] ** 2
        assert adaptive_acceleration_sigma(moving, fps, params) == pytest.approx(want)
    moving[3, 0] = np.nan  # missing joints are left out, not spread
    assert adaptive_acceleration_sigma(moving, fps, params) == pytest.approx(params.adaptive_max_mps2)
    assert adaptive_acceleration_sigma(np.full((10, 2, 3), np.nan), fps, params) == params.noise.acceleration_sigma_mps2
    with pytest.raises(ValueError, match="adaptive_min_mps2"):
        RefinementParams(adaptive_min_mps2=10.0, adaptive_max_mps2=5.0)


def test_adaptive_smoothness_tightens_a_slow_walkers_prior(walking):
    X, problem = walking
    rng = np.random.default_rng(2)
    initial = X + rng.normal(scale=0.02, size=X.shape)
    base = problem(initial)
    # A walker (accelerations up to 3 m/s^2) seen through 3 px of detector noise: the default
    # sigma (20 m/s^2) lets the noise through, the track's own acceleration does not.
    noisy_px = base.obs_px + rng.normal(scale=3.0, size=base.obs_px.shape)
    noisy = dataclasses.replace(base, obs_px=noisy_px.astype(np.float32))
    fixed = refine_track(noisy, RefinementParams(adaptive_smoothness=False))
    adapted = refine_track(noisy, RefinementParams(adaptive_smoothness=True))
    assert adapted.acceleration_sigma_mps2 < RefinementParams().noise.acceleration_sigma_mps2
    assert adapted.status == "converged"
    assert not np.array_equal(fixed.points, adapted.points)  # the second solve used another sigma
    err = lambda P: float(np.linalg.norm(P - X, axis=-1).mean())
    assert err(adapted.points) < err(fixed.points)


# ---------------------------------------------------------------------------------------------
# the result record


def test_refine_track_returns_one_record_with_the_points_and_covariances(walking):
    X, problem = walking
    initial = X + np.random.default_rng(4).normal(scale=0.005, size=X.shape)
    initial[5, 3] = np.nan  # no variable: NaN in the output
    result = refine_track(problem(initial), RefinementParams(covariance=True))
    assert isinstance(result, RefinementResult) and result.status == "converged"
    assert result.points.shape == X.shape and result.points.dtype == np.float64
    has_value = np.isfinite(initial).all(axis=-1)
    assert np.isfinite(result.points[has_value]).all() and np.isnan(result.points[~has_value]).all()
    cov = result.covariance
    assert cov.shape == X.shape + (3,)
    assert np.isnan(cov[5, 3]).all()
    np.testing.assert_allclose(cov[has_value], np.swapaxes(cov[has_value], -1, -2), rtol=0, atol=1e-12)  # symmetric
    eig = np.linalg.eigvalsh(cov[has_value])
    # Positive definite; four views with 0.03 m of noise each: a few centimetres at most.
    assert eig.min() > 0 and np.sqrt(eig.max()) < 0.05
    assert refine_track(problem(initial)).covariance is None  # only when asked for


def test_unpacking_the_record_the_old_way_warns_and_still_works(walking):
    X, problem = walking
    result = refine_track(problem(X.copy()))
    with pytest.warns(DeprecationWarning, match=r"unpacking refine_track's result .* is deprecated .* "
                                                r"use its fields: result\.points"):
        points, record, covariance = result
    assert points is result.points and record is result and covariance is result.covariance is None


# ---------------------------------------------------------------------------------------------
# the extra_factors hook


def pin_frame(track_id: int, frames: np.ndarray, key: WindowKeys, *, targets: dict, calls: Path | None = None) -> list:
    """A tight prior holding every joint of one frame of each track at ``targets[track_id] =
    (frame, (J, 3) points)``; with ``calls``, a file per call, named by the process and the window."""
    if calls is not None:
        (calls / f"{os.getpid()}-{track_id}-{frames[0]}-{frames[-1]}").touch()
    frame, points = targets[track_id]
    model = gtsam.noiseModel.Isotropic.Sigma(3, PIN_SIGMA_M)
    return [gtsam.PriorFactorPoint3(key(frame, j), points[j], model)
            for j in range(len(points)) if np.isfinite(points[j]).all() and key.has(frame, j)]


def test_window_keys_name_the_windows_variables():
    frames = np.arange(100, 104)
    present = np.ones((4, 3), bool)
    present[2, 1] = False
    key = WindowKeys(frames, present)
    assert key(100, 0) == joint_key(0, 0, 3) and key(103, 2) == joint_key(3, 2, 3) and key(101, 2) == joint_key(1, 2, 3)
    assert key.has(101, 1) and not key.has(102, 1) and not key.has(99, 0) and not key.has(104, 0)
    assert not key.has(100, 3) and not key.has(100, -1)
    with pytest.raises(KeyError, match=r"frame 102 has no joint 1"):
        key(102, 1)
    with pytest.raises(KeyError, match=r"frame 99 is not in this window \(window frames 100\.\.103\)"):
        key(99, 0)
    with pytest.raises(KeyError, match="frame 100 has no joint 3"):
        key(100, 3)


def test_extra_factors_pin_a_frame_of_refine_track(walking):
    X, problem = walking
    initial = X + np.random.default_rng(5).normal(scale=0.005, size=X.shape)
    target = X[10] + PIN_SHIFT_M
    plain = refine_track(problem(initial))
    pinned = refine_track(problem(initial), extra_factors=functools.partial(pin_frame, targets={0: (10, target)}))
    assert np.linalg.norm(plain.points[10] - target, axis=-1).min() > 0.04  # not there without the hook
    assert np.linalg.norm(pinned.points[10] - target, axis=-1).max() < 1e-3
    assert pinned.factors == plain.factors + len(target)
    assert pinned.status == "converged"


def test_extra_factors_are_asked_per_window_and_pass_with_the_windows_frames(walking):
    X, problem = walking
    initial = X + np.random.default_rng(6).normal(scale=0.005, size=X.shape)
    first = 100  # the input's frame numbers, not the window's indices
    track = dataclasses.replace(problem(initial), track_id=7, frames=np.arange(len(X)) + first)
    calls = []

    def hook(track_id, frames, key):
        calls.append((track_id, frames.tolist()))
        return pin_frame(track_id, frames, key, targets={7: (first + 7, X[7] + PIN_SHIFT_M)})

    params = RefinementParams(window_frames=8, overlap_frames=2)
    result = refine_track(track, params, extra_factors=hook)
    spans = [list(range(first + s, first + e)) for s, e, _, _ in windows(len(X), params)]
    assert len(spans) == result.windows == 3
    assert calls == [(7, frames) for frames in spans] * 2  # each window, in both passes
    # Frame 7 is in the first two windows, which share frames 6 and 7; the first one's is kept.
    assert np.linalg.norm(result.points[7] - (X[7] + PIN_SHIFT_M), axis=-1).max() < 1e-3
    calls.clear()
    refine_track(track, RefinementParams(), extra_factors=hook)
    assert calls == [(7, list(range(first, first + len(X))))]  # one window: its graph kept between passes


def test_extra_factors_returning_nothing_change_nothing(walking):
    X, problem = walking
    track = problem(X + np.random.default_rng(7).normal(scale=0.005, size=X.shape))
    params = RefinementParams(window_frames=8, overlap_frames=2)
    plain = refine_track(track, params)
    hooked = refine_track(track, params, extra_factors=lambda track_id, frames, key: [])
    np.testing.assert_array_equal(hooked.points, plain.points)
    assert (hooked.factors, hooked.iterations, hooked.final_error) == (plain.factors, plain.iterations,
                                                                       plain.final_error)


def test_extra_factors_must_return_gtsam_factors(walking):
    X, problem = walking
    track = dataclasses.replace(problem(X.copy()), track_id=7)
    with pytest.raises(TypeError, match=r"extra_factors returned ndarray for track 7; it must return GTSAM factors"):
        refine_track(track, extra_factors=lambda track_id, frames, key: [np.zeros(3)])
    prior = gtsam.PriorFactorPoint3(0, np.zeros(3), gtsam.noiseModel.Isotropic.Sigma(3, 0.01))
    with pytest.raises(TypeError, match="returned Values for track 7"):  # one bad item among factors
        refine_track(track, extra_factors=lambda track_id, frames, key: [prior, gtsam.Values()])


def test_extra_factors_key_raises_where_the_window_has_no_variable(walking):
    X, problem = walking
    initial = X.copy()
    initial[5, 3] = np.nan  # joint 3 of frame 5: no variable
    track = problem(initial)
    with pytest.raises(KeyError, match="frame 5 has no joint 3"):
        refine_track(track, extra_factors=lambda track_id, frames, key: [key(5, 3)])
    with pytest.raises(KeyError, match="frame 20 is not in this window"):
        refine_track(track, extra_factors=lambda track_id, frames, key: [key(20, 0)])


def _pinned_runs(calls: str) -> dict:
    """The criterion's runs, in a fresh interpreter (see the test): the default pool with the
    pinning hook, then one process with it; what the test checks, as plain data."""
    scene = make_scene("lab", seed=0, frames=60)
    plain = reconstruct(scene.detections, Config())
    person_frames = sum(len(t.frames) for t in plain.tracks)
    # The middle frame of every track, moved rigidly by 5.4 cm from where refinement put it.
    targets = {t.id: (int(t.frames[len(t.frames) // 2]), t.points[len(t.frames) // 2] + PIN_SHIFT_M)
               for t in plain.tracks}
    pooled = reconstruct(scene.detections, Config(), extra_factors=functools.partial(pin_frame, targets=targets,
                                                                                        calls=Path(calls)))
    here = reconstruct(scene.detections, Config(), extra_factors=functools.partial(pin_frame, targets=targets),
                       pool=PoolParams(workers=1))
    errors = {}
    for track in pooled.tracks:
        frame, points = targets[track.id]
        pinned = np.isfinite(points).all(axis=-1)
        got = track.points[np.searchsorted(track.frames, frame)]
        errors[track.id] = (int(pinned.sum()), float(np.linalg.norm(got[pinned] - points[pinned], axis=-1).max()))
    same = all(np.array_equal(a.points, b.points, equal_nan=True) and (a.track_id, a.factors, a.iterations, a.final_error)
               == (b.track_id, b.factors, b.iterations, b.final_error) for a, b in zip(pooled.refinement, here.refinement))
    return {"pid": os.getpid(), "person_frames": person_frames, "threshold": parallel_threshold(PoolParams()),
            "tracks": sorted(targets), "pooled_tracks": [t.id for t in pooled.tracks],
            "plain_tracks": [t.id for t in plain.tracks], "errors": errors, "same_in_one_process": same}


def test_reconstruct_applies_extra_factors_in_the_default_worker_processes(tmp_path):
    """The issue's criterion: a tight prior on every joint of one frame of each track puts those
    joints at the prior's points, with the default pool, which forks worker processes.

    Run in a fresh interpreter: the default pool forks only a process that runs no other thread
    (:func:`parallel_threshold`), and earlier tests (a Dask client) leave threads in this one."""
    import json
    import subprocess
    import sys

    script = ("import json, sys; from test_refinement import _pinned_runs; "
              f"print(json.dumps(_pinned_runs({str(tmp_path)!r}), default=str))")
    run = subprocess.run([sys.executable, "-c", script], cwd=Path(__file__).parent, capture_output=True, text=True,
                         timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    out = json.loads(run.stdout.strip().splitlines()[-1])
    assert out["person_frames"] >= out["threshold"] == 200, out  # the default pool is used
    pids = {int(p.name.split("-")[0]) for p in tmp_path.iterdir()}
    assert pids and out["pid"] not in pids  # every track's graph was built in a worker process
    assert {int(p.name.split("-")[1]) for p in tmp_path.iterdir()} == set(out["tracks"])
    assert out["pooled_tracks"] == out["plain_tracks"]
    for track_id, (pinned, error_m) in out["errors"].items():
        assert pinned >= 20 and error_m < 1e-3, (track_id, pinned, error_m)
    assert out["same_in_one_process"]  # the hook in this process gives the same result, bit for bit


# ---------------------------------------------------------------------------------------------
# deprecated names (removed in 0.2)


def test_deprecated_pool_fields_of_refinement_params_warn_and_are_honoured():
    assert RefinementParams().workers is None and RefinementParams().parallel_min_person_frames is None
    assert PoolParams.from_refinement(RefinementParams()) == PoolParams()
    with pytest.warns(DeprecationWarning, match=r"RefinementParams\.workers is deprecated .* "
                                                r"use skeletrack\.execution\.PoolParams\.workers"):
        params = RefinementParams(workers=2)
    assert PoolParams.from_refinement(params) == PoolParams(workers=2, min_person_frames=0)
    with pytest.warns(DeprecationWarning, match=r"RefinementParams\.parallel_min_person_frames is deprecated"):
        params = RefinementParams(parallel_min_person_frames=50)
    assert PoolParams.from_refinement(params) == PoolParams(workers=0, min_person_frames=50)
    with pytest.warns(DeprecationWarning), pytest.raises(ValueError, match="parallel_min_person_frames"):
        RefinementParams(parallel_min_person_frames=-1)


def test_deprecated_pipeline_names_warn_and_are_the_new_functions():
    from skeletrack import refinement

    with pytest.warns(DeprecationWarning, match=r"skeletrack\.pipeline\.track_problems is deprecated and will "
                                                r"be removed in skeletrack 0\.2: use "
                                                r"skeletrack\.refinement\.track_problems"):
        from skeletrack.pipeline import track_problems as old
    assert old is refinement.track_problems
    with pytest.warns(DeprecationWarning, match=r"skeletrack\.pipeline\.frame_observations is deprecated"):
        from skeletrack.pipeline import frame_observations as old
    assert old is refinement.frame_observations
