"""Solving a track's graph: Levenberg-Marquardt window by window, two passes (the bones are
measured on the first), with the result in one record."""

from __future__ import annotations

import dataclasses
import logging
import time
from dataclasses import dataclass, field

import numpy as np

from .._compat import LazyModule, warn_moved
from ..factors import make_cameras
from .graph import (
    ExtraFactors,
    adaptive_acceleration_sigma,
    base_graph,
    bone_lengths,
    initial_values,
    separate_coincident,
    windows,
    with_bones,
)
from .params import RefinementParams
from .problem import TrackProblem

gtsam = LazyModule("gtsam")  # imported when the first graph is built

__all__ = ["RefinementResult", "refine_track", "lm_params"]

log = logging.getLogger(__name__)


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
    points : (T, J, 3) float64, metres
        The refined joints (the initial ones where the track was skipped or failed); NaN where a
        joint has no value.
    covariance : (T, J, 3, 3) float64 or None
        Each joint's marginal covariance, m^2, with ``RefinementParams.covariance``.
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
    points: np.ndarray | None = field(default=None, repr=False)
    covariance: np.ndarray | None = field(default=None, repr=False)

    def __iter__(self):
        """Deprecated (removed in 0.2): ``points, result, covariance = refine_track(...)``, the
        tuple refine_track returned before it returned this record."""
        warn_moved("unpacking refine_track's result into (points, result, covariance)",
                   "its fields: result.points, result.covariance")
        return iter((self.points, self, self.covariance))

def lm_params(params: RefinementParams, max_iterations: int) -> gtsam.LevenbergMarquardtParams:
    """GTSAM's Levenberg-Marquardt settings for one solve."""
    p = gtsam.LevenbergMarquardtParams()
    p.setMaxIterations(max_iterations)
    p.setRelativeErrorTol(params.relative_error_tol)
    p.setAbsoluteErrorTol(params.absolute_error_tol)
    p.setOrderingType("COLAMD")  # measured fastest on these chains (METIS +20 %, time-major x3)
    if params.lambda_floor > 0:
        p.setlambdaInitial(params.lambda_floor)
        p.setlambdaLowerBound(params.lambda_floor)
    return p


def _solve_window(base, n_base, init, bones, lengths, params, max_iterations, with_cov=False):
    """Solve a window's graph (base factors plus bones) from ``init``."""
    values, present = initial_values(init)
    graph, n_bones = with_bones(base, present, bones, lengths, params)
    if values.size() == 0:
        return init.copy(), 0.0, 0.0, 0, 0, None
    opt = gtsam.LevenbergMarquardtOptimizer(graph, values, lm_params(params, max_iterations))
    e0 = opt.error()  # the optimizer evaluated it on construction
    result = opt.optimize()
    out = np.full_like(init, np.nan)
    # Values iterate in key order, t * J + j: the row-major order of ``present``.
    out[present] = np.asarray(gtsam.utilities.extractPoint3(result))
    cov = None
    if with_cov:
        cov = np.full(init.shape + (3,), np.nan)
        marg = gtsam.Marginals(graph, result)
        J = init.shape[1]
        for t, j in zip(*np.nonzero(present)):
            cov[t, j] = marg.marginalCovariance(int(t) * J + int(j))
    return out, e0, opt.error(), opt.iterations(), n_base + n_bones, cov


def refine_track(problem: TrackProblem, params: RefinementParams = RefinementParams(), *,
                 extra_factors: ExtraFactors | None = None) -> RefinementResult:
    """Refine one track: reprojection, constant velocity and constant bone lengths in a GTSAM graph.

    Every 2D joint of the poses the track came from reprojects to its fixed camera (undistorted
    pixels) under a robust kernel; every joint moves with nearly constant velocity; every bone keeps
    one length, measured on a first solve without bone factors. Long tracks are solved in
    overlapping windows.

    Parameters
    ----------
    problem : TrackProblem
    params : RefinementParams
    extra_factors : callable, optional
        ``fn(track_id, frames, key)`` returning GTSAM factors to add to each window's graph (an
        iterable; empty for none), the door for a research script's own factor:

        - ``frames`` is the window's frame numbers (the input's, (W,) int);
        - ``key(frame, joint)`` is the GTSAM key of that joint's ``Point3`` at that frame
          (:class:`WindowKeys`; ``key.has(frame, joint)`` tells whether the variable exists).

        It is called whenever a window's graph is built: once per window for a track of one
        window (twice with ``adaptive_smoothness``, whose second pass rebuilds it), once per window
        and pass for longer ones. It may return a list of factors, a ``NonlinearFactorGraph``, one
        factor or None. Use GTSAM's built-in C++ factors (a Python
        ``CustomFactor`` is 100x slower in graphs this size). Tracks refined in worker processes
        call it there: it must be picklable (a module-level function or a ``functools.partial``).

    Returns
    -------
    RefinementResult
        With ``points`` (T, J, 3) and, with ``params.covariance``, ``covariance`` (T, J, 3, 3).

    Raises
    ------
    ValueError
        An inconsistent problem (:meth:`TrackProblem.check`).
    TypeError
        ``extra_factors`` returned something that is not a GTSAM factor.

    Notes
    -----
    A track without a single usable observation (every ``obs_conf`` 0, or no finite ``obs_px``
    at a joint that has a value) is not solved: smoothness and bone factors alone do not fix the
    track in space, so LM would move it anywhere. It keeps its initial joints, with status
    ``"skipped"`` and message ``"no observations"`` (logged at INFO).
    """
    problem.check()
    t0, c0 = time.perf_counter(), time.process_time()
    init = separate_coincident(problem.initial, problem.bones)
    T = len(problem.frames)
    present = np.all(np.isfinite(init), axis=-1)
    res = RefinementResult(problem.track_id, "converged", variables=int(present.sum()))
    if T == 0 or res.variables == 0:
        res.points = init.copy()
        return res
    observed = (problem.obs_conf > 0) & np.all(np.isfinite(problem.obs_px), axis=-1) & present[..., None]
    if not np.any(observed):
        res.status, res.message = "skipped", "no observations"
        log.info("refinement of track %d skipped: no observations; keeping its initial joints", problem.track_id)
        res.seconds = time.perf_counter() - t0
        res.cpu_seconds = time.process_time() - c0
        res.points = problem.initial.copy()
        return res
    cameras = make_cameras(problem.K, problem.R, problem.t)
    dt = 1.0 / problem.fps
    flip = problem.flip if params.symmetric_bones else None
    passes = 2 if (params.bones and params.reestimate_bones) else 1
    # Two passes: the first has no bone factors (their lengths come from its result); one pass:
    # lengths from the initial values.
    lengths = bone_lengths(init, problem.bones, flip) if (params.bones and passes == 1) else None
    spans = windows(T, params)
    res.windows = len(spans)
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
            for start, stop, keep_from, keep_to in spans:
                sl = slice(start, stop)
                if kept is None:
                    base, n_base = base_graph(cameras, init[sl], problem.obs_px[sl], problem.obs_conf[sl], dt, params,
                                              problem.track_id, problem.frames[sl], extra_factors)
                    if len(spans) == 1:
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
    res.points, res.covariance = current, cov_all
    return res
