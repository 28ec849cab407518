"""Refining many tracks: in this process, on an executor, or in a pool of processes (the GTSAM
wheel holds the GIL while it solves, so threads would not help)."""

from __future__ import annotations

import multiprocessing
import os
import threading
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import Callable

from .._compat import warn_moved
from .graph import ExtraFactors
from .params import RefinementParams
from .problem import TrackProblem
from .solve import RefinementResult, refine_track

__all__ = ["PoolParams", "refine_tracks", "parallel_threshold"]


@dataclass(frozen=True)
class PoolParams:
    """Where the tracks are refined when no executor is given (part of the execution's
    configuration, :mod:`skeletrack.execution`: it never changes a result).

    Attributes
    ----------
    workers : int
        Processes refining tracks in parallel; 1: in this process; 0 (default): one per CPU core
        when the tracks hold at least ``min_person_frames`` person-frames, else in this process.
    min_person_frames : int
        Work below which ``workers = 0`` stays in this process; 0 (default): 200 where Python forks
        its worker processes (Linux up to Python 3.13: about 20 ms for a pool) and this process
        runs no other thread, else 2000 (spawned or forkserver processes import GTSAM and numba
        again, about a second; forking a process with threads risks a deadlock). A daemon process
        (a worker of a ``multiprocessing`` pool, a Dask nanny's worker) cannot start processes and
        refines in itself whatever the setting.
    """

    workers: int = 0
    min_person_frames: int = 0

    def __post_init__(self) -> None:
        if self.workers < 0:
            raise ValueError(f"workers must be >= 0 (0: automatic); got {self.workers}")
        if self.min_person_frames < 0:
            raise ValueError(f"min_person_frames must be >= 0 (0: automatic); got {self.min_person_frames}")

    @classmethod
    def from_refinement(cls, params: RefinementParams) -> "PoolParams":
        """The pool the deprecated ``RefinementParams.workers`` and ``parallel_min_person_frames``
        asked for (the defaults where they are unset)."""
        return cls(params.workers if params.workers is not None else 0,
                   params.parallel_min_person_frames if params.parallel_min_person_frames is not None else 0)

    def processes(self, person_frames: int) -> int:
        """How many processes refine tracks holding ``person_frames``; 1: this process."""
        if multiprocessing.current_process().daemon:
            return 1  # a daemon process may not have children
        if self.workers == 0:
            return (os.cpu_count() or 1) if person_frames >= parallel_threshold(self) else 1
        return self.workers


def parallel_threshold(pool: PoolParams) -> int:
    """Person-frames from which ``workers = 0`` refines in parallel (see
    ``PoolParams.min_person_frames``); the pool uses the default start method."""
    if isinstance(pool, RefinementParams):  # the old signature
        warn_moved("parallel_threshold(RefinementParams)", "parallel_threshold(PoolParams)")
        pool = PoolParams.from_refinement(pool)
    if pool.min_person_frames > 0:
        return pool.min_person_frames
    method = multiprocessing.get_start_method(allow_none=True) or multiprocessing.get_all_start_methods()[0]
    return 200 if method == "fork" and threading.active_count() == 1 else 2000


def _check_picklable(fn) -> None:
    """Tracks may be refined in other processes, which get ``fn`` pickled: fail at once, whatever
    the run's size, rather than only once a pool starts."""
    import pickle

    try:
        pickle.dumps(fn)
    except Exception as exc:  # pickle raises PicklingError, AttributeError or TypeError
        raise TypeError(f"extra_factors must be picklable (a module-level function, or a functools.partial of "
                        f"one), since tracks are refined in worker processes; {fn!r} is not: {exc}") from None


def _refine_job(args):
    problem, params, extra_factors = args
    return refine_track(problem, params, extra_factors=extra_factors)


def refine_tracks(problems: list[TrackProblem], params: RefinementParams = RefinementParams(),
                  on_track: Callable[[RefinementResult], None] | None = None, executor=None, *,
                  pool: PoolParams | None = None, extra_factors: ExtraFactors | None = None
                  ) -> list[RefinementResult]:
    """Refine several tracks (:func:`refine_track`), in parallel when an executor or ``pool`` says so.

    Parameters
    ----------
    problems : list of TrackProblem
    params : RefinementParams
    on_track : callable, optional
        Called with each track's result as it finishes (progress reporting).
    executor : optional
        Refine on it (anything with ``submit``: a process pool, a ``dask.distributed.Client``),
        longest tracks first.
    pool : PoolParams, optional
        Without an executor: the processes to start (default: :class:`PoolParams`, or what the
        deprecated ``params.workers`` asks for).
    extra_factors : callable, optional
        Factors of the caller's own for every window's graph (:func:`refine_track`); picklable
        when the tracks are refined in other processes.

    Returns
    -------
    list of RefinementResult, in the order of ``problems``.
    """
    if extra_factors is not None:
        _check_picklable(extra_factors)
    if executor is not None:
        order = sorted(range(len(problems)), key=lambda i: -len(problems[i].frames))  # keeps workers busy
        futures = {i: executor.submit(_refine_job, (problems[i], params, extra_factors)) for i in order}
        done = {}
        for i in order:
            done[i] = futures[i].result()
            if on_track is not None:
                on_track(done[i])
        return [done[i] for i in range(len(problems))]
    pool = pool if pool is not None else PoolParams.from_refinement(params)
    workers = min(pool.processes(sum(len(p.frames) for p in problems)), len(problems))
    if workers <= 1:
        out = []
        for p in problems:
            out.append(refine_track(p, params, extra_factors=extra_factors))
            if on_track is not None:
                on_track(out[-1])
        return out
    with ProcessPoolExecutor(max_workers=workers) as processes:
        return refine_tracks(problems, params, on_track, executor=processes, extra_factors=extra_factors)
