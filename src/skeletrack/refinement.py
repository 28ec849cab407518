"""Refinement of every track as one nonlinear least-squares problem in GTSAM (beyond the paper).

The plain triangulation decides per joint and frame, with RANSAC's hard inlier test. Here a
track's joints over all its frames are solved together:

- every 2D joint of the poses the track came from reprojects to its fixed camera (undistorted
  pixels), under a Huber kernel (others selectable) whose noise follows the detector's confidence;
- every joint moves with nearly constant velocity (second differences, noise scaled with the frame
  interval), a chain that stops at gaps;
- every bone keeps one length over the track: lengths are the median of the initial per-frame
  lengths (optionally left/right symmetric), measured on a first solve without them.

Initial values are the robust per-frame triangulation (and the tracker's interpolation where a
frame or joint was missing). Long tracks are solved in overlapping windows, so the graph's size,
and the memory, do not grow with the track; tracks are refined in parallel processes (the GTSAM
wheel holds the GIL). Factor details and defaults: ``factors/`` and :mod:`skeletrack.factors`.
"""

from __future__ import annotations

import dataclasses
import logging
import multiprocessing
import os
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import Callable

import gtsam
import numpy as np

from .factors import (
    FactorNoise,
    add_bone_factors,
    add_reprojection_factors,
    add_smoothness_factors,
    joint_key,
    make_cameras,
)
from .structures import check_fps

__all__ = ["RefinementParams", "RefinementResult", "TrackProblem", "bone_lengths", "refine_track", "refine_tracks"]

log = logging.getLogger(__name__)

# GTSAM's LevenbergMarquardtParams lambdaUpperBound default: LM gives up on a step beyond it.
LAMBDA_UPPER_BOUND = 1e5


@dataclass(frozen=True)
class RefinementParams:
    """Parameters of the factor-graph refinement.

    Attributes
    ----------
    enabled : bool
        Refine every track (off: the plain triangulation, filtered by the tracker).
    noise : FactorNoise
        Noise and robust kernel of every factor family (:class:`skeletrack.factors.FactorNoise`).
    smoothness : bool
        Add the constant-velocity factors.
    bones : bool
        Add the constant-bone-length factors.
    symmetric_bones : bool
        Give a left bone and its right twin one length (their mean).
    reestimate_bones : bool
        Measure the bones on a first solve without bone factors (reprojection and smoothness
        only), then solve with them. Off: the bones are measured on the initial triangulation,
        whose noise makes them longer (by about 3 mm per bone, 11 mm on the toes, on the ``lab``
        preset), and a single solve follows.
    max_iterations : int
        Levenberg-Marquardt iterations per solve.
    first_pass_iterations : int
        Iterations of that first solve: it only has to smooth the joints enough to measure the
        bones (more changed nothing measurable on the synthetic presets).
    adaptive_smoothness : bool
        After the first solve, set the smoothness factors' acceleration sigma of the second solve to
        the track's own mean joint acceleration measured on the first solve, clipped to
        ``[adaptive_min_mps2, adaptive_max_mps2]``: tight for people standing or walking, loose for
        sprints (beyond the paper; needs ``reestimate_bones``, whose two solves it uses). Lower
        MPJPE on noisy input, but a tighter prior: more bias on clean input and accelerations
        shrunk below the truth's (factors/smoothness.md), so off by default.
    adaptive_min_mps2, adaptive_max_mps2 : float
        Bounds of that sigma, m/s^2.
    relative_error_tol, absolute_error_tol : float
        LM stops when an iteration lowers the error by less than this fraction of it, or by less
        than this absolute amount (GTSAM's relative and absolute decrease tolerances).
    lambda_floor : float
        LM's first damping and the lowest it goes (GTSAM's ``lambdaInitial`` and
        ``lambdaLowerBound``; 0: GTSAM's own, 1e-5 and 0); below 1e5, GTSAM's upper bound. The
        whitened normal equations' diagonal is about 1/sigma^2 = 1,100 per view of a joint (sigma =
        0.03 m), so damping of 0.01 leaves every step nearly a Gauss-Newton one; what it saves is
        LM's climb, after each rejected step, from damping of 1e-6 or less (one linear solve per
        factor of 10) up to the 10-1000 where the step is accepted.
    window_frames : int
        Longest window solved at once, frames; longer tracks are cut into overlapping windows.
    overlap_frames : int
        Frames two consecutive windows share; the result switches window in the middle.
    workers : int
        Processes refining tracks in parallel; 1: in this process; 0 (default): one per CPU core
        when the tracks hold at least ``parallel_min_person_frames`` person-frames, else in this
        process.
    parallel_min_person_frames : int
        Work below which ``workers = 0`` stays in this process; 0 (default): 200 where Python forks
        its worker processes (Linux up to Python 3.13: about 20 ms for a pool) and this process
        runs no other thread, else 2000 (spawned or forkserver processes import GTSAM and numba
        again, about a second; forking a process with threads risks a deadlock). A daemon process
        (a worker of a ``multiprocessing`` pool, a Dask nanny's worker) cannot start processes and
        refines in itself whatever the setting.
    covariance : bool
        Also compute each joint's 3x3 marginal covariance (costly: several times the solve).
    """

    enabled: bool = True
    noise: FactorNoise = field(default_factory=FactorNoise)
    smoothness: bool = True
    bones: bool = True
    symmetric_bones: bool = False
    reestimate_bones: bool = True
    max_iterations: int = 30
    first_pass_iterations: int = 2
    adaptive_smoothness: bool = False
    adaptive_min_mps2: float = 5.0
    adaptive_max_mps2: float = 40.0
    relative_error_tol: float = 1e-3
    absolute_error_tol: float = 1e-6
    lambda_floor: float = 0.01
    window_frames: int = 300
    overlap_frames: int = 30
    workers: int = 0
    parallel_min_person_frames: int = 0
    covariance: bool = False

    def __post_init__(self) -> None:
        if self.max_iterations < 1 or self.first_pass_iterations < 1:
            raise ValueError("max_iterations and first_pass_iterations must be >= 1")
        if self.window_frames < 3:
            raise ValueError(f"window_frames must be >= 3; got {self.window_frames}")
        if not 0 <= self.overlap_frames < self.window_frames // 2:
            raise ValueError(f"overlap_frames must be in [0, window_frames / 2); got {self.overlap_frames}")
        if self.workers < 0:
            raise ValueError(f"workers must be >= 0 (0: automatic); got {self.workers}")
        if self.parallel_min_person_frames < 0:
            raise ValueError("parallel_min_person_frames must be >= 0 (0: automatic); got "
                             f"{self.parallel_min_person_frames}")
        if not 0 <= self.lambda_floor < LAMBDA_UPPER_BOUND:
            raise ValueError(f"lambda_floor must be in [0, {LAMBDA_UPPER_BOUND:g}) (GTSAM's upper bound on the "
                             f"damping); got {self.lambda_floor}")
        if not 0 < self.adaptive_min_mps2 <= self.adaptive_max_mps2:
            raise ValueError("adaptive_min_mps2 and adaptive_max_mps2 must satisfy 0 < min <= max; got "
                             f"{self.adaptive_min_mps2} and {self.adaptive_max_mps2}")


@dataclass
class RefinementResult:
    """What happened to one track.

    Attributes
    ----------
    track_id : int
    status : str
        ``"converged"``, ``"max_iterations"`` (some window stopped at the limit), ``"failed"``
        (the solver raised; the track keeps its initial joints) or ``"skipped"`` (not solved, the
        reason in ``message``: ``"no observations"``; the track keeps its initial joints).
    initial_error, final_error : float
        Sum over windows of the graph's error (half the sum of squared whitened residuals).
    iterations : int
        LM iterations, summed over windows and passes.
    seconds : float
        Wall time of the track's refinement.
    cpu_seconds : float
        CPU time of the process refining it meanwhile (not inflated by other work on the machine).
    windows : int
    factors : int
    variables : int
    message : str
    acceleration_sigma_mps2 : float
        The smoothness factors' acceleration sigma in the last solve, m/s^2 (the track's own with
        ``adaptive_smoothness``; NaN without smoothness factors or when not solved).
    """

    track_id: int
    status: str
    initial_error: float = float("nan")
    final_error: float = float("nan")
    iterations: int = 0
    seconds: float = 0.0
    cpu_seconds: float = 0.0
    windows: int = 0
    factors: int = 0
    variables: int = 0
    message: str = ""
    acceleration_sigma_mps2: float = float("nan")


@dataclass
class TrackProblem:
    """One track's data, as plain arrays (picklable for worker processes).

    Attributes
    ----------
    track_id : int
    frames : (T,) int, contiguous frame numbers
    initial : (T, J, 3) float64, metres, NaN where a joint has no value
    obs_px : (T, J, C, 2) float32, undistorted pixels, NaN where unseen
    obs_conf : (T, J, C) float32
    K, R, t : (C, 3, 3), (C, 3, 3), (C, 3), the cameras
    bones : (B, 2) int; flip : (J,) int, each joint's mirror (symmetric bones)
    fps : float, > 0

    :meth:`check` tells whether the arrays agree; :func:`refine_track` calls it first.
    """

    track_id: int
    frames: np.ndarray
    initial: np.ndarray
    obs_px: np.ndarray
    obs_conf: np.ndarray
    K: np.ndarray
    R: np.ndarray
    t: np.ndarray
    bones: np.ndarray
    flip: np.ndarray
    fps: float

    def check(self) -> None:
        """Check that the arrays agree with each other (T frames, J joints, C cameras) and that
        ``fps`` is a frame rate.

        Not run on construction: a problem is built by the pipeline or edited with
        ``dataclasses.replace`` and checked where it is solved, by :func:`refine_track`.

        Raises
        ------
        ValueError
            Naming the first array that disagrees, what it should be and what it is:
            ``track 3: obs_px must be (T, J, C, 2) = (4, 17, 4, 2) ...; got (4, 25, 4, 2)``.
        """
        what = f"track {self.track_id}"
        check_fps(self.fps, f"{what}: fps", required=True)
        frames = np.shape(self.frames)
        if len(frames) != 1:
            raise ValueError(f"{what}: frames must be (T,); got {frames}")
        T = frames[0]
        initial = np.shape(self.initial)
        if len(initial) != 3 or initial[0] != T or initial[2] != 3:
            raise ValueError(f"{what}: initial must be (T, J, 3) with T = {T} (frames); got {initial}")
        J = initial[1]
        K = np.shape(self.K)
        if len(K) != 3 or K[1:] != (3, 3):
            raise ValueError(f"{what}: K must be (C, 3, 3); got {K}")
        C = K[0]
        expected = [("R", "(C, 3, 3)", (C, 3, 3)), ("t", "(C, 3)", (C, 3)), ("obs_px", "(T, J, C, 2)", (T, J, C, 2)),
                    ("obs_conf", "(T, J, C)", (T, J, C)), ("flip", "(J,)", (J,))]
        for name, letters, want in expected:
            got = np.shape(getattr(self, name))
            if got != want:
                raise ValueError(f"{what}: {name} must be {letters} = {want} for T = {T}, J = {J} (initial) and "
                                 f"C = {C} (K); got {got}")
        bones = np.asarray(self.bones)
        if bones.ndim != 2 or bones.shape[1] != 2:
            raise ValueError(f"{what}: bones must be (B, 2); got {bones.shape}")
        if bones.size and (bones.dtype.kind not in "iu" or bones.min() < 0 or bones.max() >= J):
            raise ValueError(f"{what}: bones must hold joint indices in [0, {J}) (J of initial)")


def adaptive_acceleration_sigma(points: np.ndarray, fps: float, params: RefinementParams) -> float:
    """The acceleration sigma for a track's second solve: its mean joint acceleration, m/s^2.

    ``|x[t-1] - 2 x[t] + x[t+1]| * fps^2`` over every joint and consecutive frames where all
    three exist, averaged, then clipped to ``[adaptive_min_mps2, adaptive_max_mps2]``; the
    configured ``acceleration_sigma_mps2`` when no such triple exists.

    Parameters
    ----------
    points : (T, J, 3) float64, metres (NaN where missing): the first solve's result
    fps : float
    params : RefinementParams
    """
    if len(points) < 3:
        return params.noise.acceleration_sigma_mps2
    acc = np.linalg.norm(points[:-2] - 2 * points[1:-1] + points[2:], axis=-1) * fps ** 2
    ok = np.isfinite(acc)
    if not ok.any():
        return params.noise.acceleration_sigma_mps2
    return float(np.clip(acc[ok].mean(), params.adaptive_min_mps2, params.adaptive_max_mps2))


def bone_lengths(points: np.ndarray, bones: np.ndarray, flip: np.ndarray | None = None) -> np.ndarray:
    """Each bone's length over a track: the median of its per-frame lengths, metres.

    Parameters
    ----------
    points : (T, J, 3), bones : (B, 2)
    flip : (J,) int, optional: with it, a bone and its mirror image share the mean of their medians

    Returns
    -------
    (B,) float64, NaN for a bone never seen whole.
    """
    L = np.linalg.norm(points[:, bones[:, 0]] - points[:, bones[:, 1]], axis=-1)  # (T, B)
    seen = np.isfinite(L).any(axis=0)
    med = np.full(L.shape[1], np.nan)
    if seen.any():
        med[seen] = np.nanmedian(L[:, seen], axis=0)
    if flip is None:
        return med
    index = {tuple(sorted(map(int, b))): i for i, b in enumerate(bones)}
    out = med.copy()
    for i, (a, b) in enumerate(bones):
        twin = index.get(tuple(sorted((int(flip[a]), int(flip[b])))))
        if twin is not None and twin != i and np.isfinite(med[i]) and np.isfinite(med[twin]):
            out[i] = 0.5 * (med[i] + med[twin])
    return out


def _separate_coincident(points: np.ndarray, bones: np.ndarray, gap_m: float = 1e-3) -> np.ndarray:
    """Move apart a bone's two joints that start at one point: the bone factor's Jacobian is NaN
    there, and LM would then reject every step of the window."""
    d = np.linalg.norm(points[:, bones[:, 0]] - points[:, bones[:, 1]], axis=-1)  # (T, B)
    bad = d < gap_m
    if not np.any(bad):
        return points
    out = points.copy()
    for t, b in zip(*np.nonzero(bad)):
        out[t, bones[b, 1]] = out[t, bones[b, 0]] + np.array([gap_m, 0.0, 0.0])
    return out


def _windows(T: int, params: RefinementParams) -> list[tuple[int, int, int, int]]:
    """(start, stop, keep_from, keep_to): windows over [0, T) and the part each contributes.

    As few windows of at most ``window_frames`` as cover the track with ``overlap_frames`` shared
    between neighbours, spread evenly; each contributes up to the middle of its overlaps.
    """
    W, O = params.window_frames, params.overlap_frames
    if T <= W:
        return [(0, T, 0, T)]
    n = int(np.ceil((T - O) / (W - O)))
    length = int(np.ceil((T + (n - 1) * O) / n))
    starts = [int(round(i * (T - length) / (n - 1))) for i in range(n)]
    out = []
    for i, s in enumerate(starts):
        keep_from = 0 if i == 0 else (s + starts[i - 1] + length) // 2
        keep_to = T if i == n - 1 else (starts[i + 1] + s + length) // 2
        out.append((s, s + length, keep_from, keep_to))
    return out


def _lm_params(params: RefinementParams, max_iterations: int):
    p = gtsam.LevenbergMarquardtParams()
    p.setMaxIterations(max_iterations)
    p.setRelativeErrorTol(params.relative_error_tol)
    p.setAbsoluteErrorTol(params.absolute_error_tol)
    p.setOrderingType("COLAMD")  # measured fastest on these chains (METIS +20 %, time-major x3)
    if params.lambda_floor > 0:
        p.setlambdaInitial(params.lambda_floor)
        p.setlambdaLowerBound(params.lambda_floor)
    return p


def parallel_threshold(params: RefinementParams) -> int:
    """Person-frames from which ``workers = 0`` refines in parallel (see
    ``RefinementParams.parallel_min_person_frames``); the pool uses the default start method."""
    if params.parallel_min_person_frames > 0:
        return params.parallel_min_person_frames
    method = multiprocessing.get_start_method(allow_none=True) or multiprocessing.get_all_start_methods()[0]
    return 200 if method == "fork" and threading.active_count() == 1 else 2000


def _base_graph(cameras, init, obs_px, obs_conf, dt, params):
    """The reprojection and smoothness factors of a window (the bones change between passes)."""
    present = np.all(np.isfinite(init), axis=-1)
    graph = gtsam.NonlinearFactorGraph()
    n = add_reprojection_factors(graph, cameras, obs_px, obs_conf, present, params.noise, init)
    if params.smoothness:
        n += add_smoothness_factors(graph, present, dt, params.noise)
    return graph, n


def _solve_window(base, n_base, init, bones, lengths, params, max_iterations, with_cov=False):
    """Solve a window's graph (base factors plus bones) from ``init``."""
    T, J, _ = init.shape
    present = np.all(np.isfinite(init), axis=-1)
    graph = base.clone()
    n = n_base
    if params.bones and lengths is not None:
        n += add_bone_factors(graph, present, bones, lengths, params.noise)
    values = gtsam.Values()
    for t, j in zip(*np.nonzero(present)):
        values.insertPoint3(joint_key(t, j, J), init[t, j])
    if values.size() == 0:
        return init.copy(), 0.0, 0.0, 0, 0, None
    opt = gtsam.LevenbergMarquardtOptimizer(graph, values, _lm_params(params, max_iterations))
    e0 = opt.error()  # the optimizer evaluated it on construction
    result = opt.optimize()
    out = np.full_like(init, np.nan)
    # Values iterate in key order, t * J + j: the row-major order of ``present``.
    out[present] = np.asarray(gtsam.utilities.extractPoint3(result))
    cov = None
    if with_cov:
        cov = np.full(init.shape + (3,), np.nan)
        marg = gtsam.Marginals(graph, result)
        for t, j in zip(*np.nonzero(present)):
            cov[t, j] = marg.marginalCovariance(joint_key(t, j, J))
    return out, e0, opt.error(), opt.iterations(), n, cov


def refine_track(problem: TrackProblem, params: RefinementParams = RefinementParams()):
    """Refine one track (see the module docstring).

    Parameters
    ----------
    problem : TrackProblem
    params : RefinementParams

    Returns
    -------
    points : (T, J, 3) float64, metres
    result : RefinementResult
    covariance : (T, J, 3, 3) float64 or None (with ``params.covariance``)

    Raises
    ------
    ValueError
        An inconsistent problem (:meth:`TrackProblem.check`).

    Notes
    -----
    A track without a single usable observation (every ``obs_conf`` 0, or no finite ``obs_px``
    at a joint that has a value) is not solved: smoothness and bone factors alone do not fix the
    track in space, so LM would move it anywhere. It keeps its initial joints, with status
    ``"skipped"`` and message ``"no observations"`` (logged at INFO).
    """
    problem.check()
    t0, c0 = time.perf_counter(), time.process_time()
    init = _separate_coincident(problem.initial, problem.bones)
    T = len(problem.frames)
    present = np.all(np.isfinite(init), axis=-1)
    res = RefinementResult(problem.track_id, "converged", variables=int(present.sum()))
    if T == 0 or res.variables == 0:
        res.status = "converged"
        return init.copy(), res, None
    observed = (problem.obs_conf > 0) & np.all(np.isfinite(problem.obs_px), axis=-1) & present[..., None]
    if not np.any(observed):
        res.status, res.message = "skipped", "no observations"
        log.info("refinement of track %d skipped: no observations; keeping its initial joints", problem.track_id)
        res.seconds = time.perf_counter() - t0
        res.cpu_seconds = time.process_time() - c0
        return problem.initial.copy(), res, None
    cameras = make_cameras(problem.K, problem.R, problem.t)
    dt = 1.0 / problem.fps
    flip = problem.flip if params.symmetric_bones else None
    passes = 2 if (params.bones and params.reestimate_bones) else 1
    # Two passes: the first has no bone factors (their lengths come from its result); one pass:
    # lengths from the initial values.
    lengths = bone_lengths(init, problem.bones, flip) if (params.bones and passes == 1) else None
    windows = _windows(T, params)
    res.windows = len(windows)
    current = init
    cov_all = None
    # One window at a time, so that memory stays bounded; a track of one window keeps its factors
    # between the passes.
    kept = None
    try:
        for p in range(passes):
            last = p == passes - 1
            iterations = params.max_iterations if last else params.first_pass_iterations
            out = np.full_like(init, np.nan)
            if last and params.covariance:
                cov_all = np.full(init.shape + (3,), np.nan)
            e0_sum = e1_sum = 0.0
            for start, stop, keep_from, keep_to in windows:
                sl = slice(start, stop)
                if kept is None:
                    base, n_base = _base_graph(cameras, init[sl], problem.obs_px[sl], problem.obs_conf[sl], dt, params)
                    if len(windows) == 1:
                        kept = (base, n_base)
                else:
                    base, n_base = kept
                pts, e0, e1, iters, n, cov = _solve_window(base, n_base, current[sl], problem.bones, lengths, params,
                                                           iterations, with_cov=last and params.covariance)
                keep = slice(keep_from - start, keep_to - start)
                out[keep_from:keep_to] = pts[keep]
                if cov is not None:
                    cov_all[keep_from:keep_to] = cov[keep]
                e0_sum += e0
                e1_sum += e1
                res.iterations += iters
                if last and iters >= params.max_iterations:
                    res.status = "max_iterations"
                if last:
                    res.factors += n
            if p == 0:
                res.initial_error = e0_sum
            res.final_error = e1_sum
            current = out
            if not last:
                lengths = bone_lengths(current, problem.bones, flip)
                if params.adaptive_smoothness and params.smoothness:
                    sigma = adaptive_acceleration_sigma(current, problem.fps, params)
                    params = dataclasses.replace(params, noise=dataclasses.replace(params.noise,
                                                                                  acceleration_sigma_mps2=sigma))
                    kept = None  # the smoothness factors change: rebuild the base graph
    except RuntimeError as exc:  # GTSAM raises on indeterminant systems
        res.status = "failed"
        res.message = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        log.warning("refinement of track %d failed (%s); keeping its plain triangulation", problem.track_id, res.message)
        current, cov_all = init.copy(), None
    if params.smoothness and res.status != "failed" and T >= 3:  # shorter: no smoothness factor
        res.acceleration_sigma_mps2 = float(params.noise.acceleration_sigma_mps2)
    res.seconds = time.perf_counter() - t0
    res.cpu_seconds = time.process_time() - c0
    return current, res, cov_all


def _refine_job(args):
    problem, params = args
    return refine_track(problem, params)


def refine_tracks(problems: list[TrackProblem], params: RefinementParams = RefinementParams(),
                  on_track: Callable[[RefinementResult], None] | None = None, executor=None):
    """Refine several tracks, in parallel processes when ``params.workers`` says so.

    Parameters
    ----------
    problems : list of TrackProblem
    params : RefinementParams
    on_track : callable, optional
        Called with each track's result as it finishes (progress reporting).
    executor : optional
        Refine on it (anything with ``submit``: a process pool, a ``dask.distributed.Client``)
        instead of the pool ``params.workers`` asks for.

    Returns
    -------
    list of (points, RefinementResult, covariance) in the order of ``problems``.
    """
    if executor is not None:
        # Longest tracks first keeps the workers busy until the end.
        order = sorted(range(len(problems)), key=lambda i: -len(problems[i].frames))
        futures = {i: executor.submit(_refine_job, (problems[i], params)) for i in order}
        done = {}
        for i in order:
            done[i] = futures[i].result()
            if on_track is not None:
                on_track(done[i][1])
        return [done[i] for i in range(len(problems))]
    workers = params.workers
    if multiprocessing.current_process().daemon:
        workers = 1  # a daemon process may not have children
    elif workers == 0:
        work = sum(len(p.frames) for p in problems)
        workers = (os.cpu_count() or 1) if work >= parallel_threshold(params) else 1
    workers = min(workers, len(problems))
    if workers <= 1:
        out = []
        for p in problems:
            out.append(refine_track(p, params))
            if on_track is not None:
                on_track(out[-1][1])
        return out
    with ProcessPoolExecutor(max_workers=workers) as pool:
        return refine_tracks(problems, params, on_track, executor=pool)
