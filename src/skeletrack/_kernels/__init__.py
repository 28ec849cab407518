"""The compiled kernels of the per-frame step (numba), one module per job.

- :mod:`.geometry`: the ray and point arithmetic (Eq. 1-3), the 3x3 solve, bounding shapes; the
  only copy of those formulas;
- :mod:`.pairs`: which pose pairs a frame compares, their Eq. 1 and Eq. 4 costs;
- :mod:`.guidance`: poses against skeletons (track guidance, adoption of lone poses);
- :mod:`.swaps`: the 2D swap scores (Eq. 8-10) and the 3D consensus of a person's views;
- :mod:`.greedy`: Algorithm 1's greedy loop, its state in records;
- :mod:`.ransac`: robust triangulation of joints;
- :mod:`.observations`: a group's observations per camera, reprojection errors.

numba compiles each function on its first call and caches the machine code next to these files
(``__pycache__``); :func:`warm_up` compiles everything the pipeline calls, once (in two processes
on a first run), so that the cost never lands in a frame's timing. Nothing here is public API.
"""

from __future__ import annotations

import importlib
import logging
import os
import subprocess
import sys
from pathlib import Path

__all__ = ["warm_up", "cached"]

log = logging.getLogger(__name__)

#: The kernel modules, imported on first use (``_kernels.greedy``...): importing numba takes a
#: fifth of a second, which a command that runs no frame (``--help``, ``config``) should not pay.
MODULES = ("geometry", "pairs", "guidance", "swaps", "greedy", "ransac", "observations")


def __getattr__(name: str):
    if name in MODULES:
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _entry_points():
    """The compiled functions the pipeline calls from Python, by warm-up part."""
    from . import greedy, guidance, observations, pairs, ransac, swaps

    return {"greedy": [greedy._run],
            "rest": [pairs.joint_distances, pairs.pair_summary, pairs.guided_pairs, guidance.skeleton_costs,
                     guidance._gate, observations.gather_groups, observations.reprojection, ransac.triangulate_joints,
                     swaps.consensus_groups, swaps.best_matches, swaps.swap_scores]}


def cached() -> bool:
    """Has numba cached every kernel the pipeline calls (an index file for each)? A stale cache
    (other sources, another numba) counts as cached here; numba then compiles it again."""
    try:
        return all(Path(fn._cache._cache_file._index_path).is_file()  # numba's own cache file, wherever it is
                   for fns in _entry_points().values() for fn in fns)
    except AttributeError:  # another numba's internals: say no, and compile as on a first run
        return False


def warm_up(parallel: bool = True) -> bool:
    """Compile every kernel for the argument types the pipeline passes (a few milliseconds once
    cached, plus numba's own start); True when the cache did not hold them all (:func:`cached`),
    i.e. when this compiled.

    The first run on a machine compiles them: about 17 s of CPU on the project's 2-core machine.
    With ``parallel`` and two cores or more, the greedy loop is compiled here while a second
    Python process compiles the other kernels into the same cache, which halves the wait; should
    that process fail, everything is compiled here. ``SKELETRACK_COMPILE_JOBS=1`` keeps it to this
    process.
    """
    fresh = not cached()
    if parallel and _jobs() > 1 and fresh:
        helper = _start_helper()
        try:
            _compile("greedy")
        finally:
            if helper is not None and helper.wait() != 0:
                log.debug("the kernel compilation helper failed (status %s); compiling here", helper.returncode)
    _compile("greedy")  # from the cache, or compiled here
    _compile("rest")
    return fresh


def _jobs() -> int:
    value = os.environ.get("SKELETRACK_COMPILE_JOBS", "")
    try:
        return max(1, int(value)) if value else min(2, os.cpu_count() or 1)
    except ValueError:
        return 1


def _start_helper():
    """A Python process compiling the kernels other than the greedy loop, or None."""
    root = str(Path(__file__).resolve().parents[2])  # the folder holding the skeletrack package
    env = dict(os.environ)
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    try:
        return subprocess.Popen([sys.executable, "-c", "from skeletrack._kernels import _compile; _compile('rest')"],
                                env=env, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)
    except OSError as exc:
        log.debug("cannot start the kernel compilation helper (%s); compiling here", exc)
        return None


def _compile(part: str) -> None:
    """Call each kernel of a warm-up part once, on the argument types the pipeline passes."""
    import numpy as np

    from . import greedy, guidance, observations, pairs, ransac, swaps

    n, J = 2, 2
    f = np.zeros
    centers, dirs, valid = f((n, 3)), np.ones((n, J, 3)) / np.sqrt(3.0), np.ones((n, J), np.bool_)
    cam = np.array([0, 1], np.int64)
    one = np.array([0], np.int64)
    if part == "greedy":
        greedy.algorithm1(cam=cam, num_cameras=2, centers=centers, dirs=dirs, valid=valid, conf=np.ones((n, J)),
                          uv=f((n, J, 2)), flip=np.array([1, 0]), pairs_i=one, pairs_k=one + 1,
                          pair_costs=np.full(1, np.inf), pair_shared=f(1, np.int64), tau=0.1, min_shared=3,
                          alpha=1.0, beta=1.0, check_implied=True, split_rule=True, eps_px=2.0, cap=0.15,
                          min_agreement=0.7, agreement_m=0.3, confirm_seeds=True, points_mode=False)
        return
    idx = np.arange(J, dtype=np.intp)
    pairs.joint_distances(centers, dirs, valid, np.array([0], np.intp), np.array([1], np.intp), idx, idx)
    pairs.pair_summary(np.ones((1, J)), 0.15, 0.3)
    table = np.ones((2, 2), np.bool_)
    table.flags.writeable = False  # as costs.partner_offsets gives it
    pairs.guided_pairs(np.array([0, -1], np.int64), cam, False, table, np.zeros((0, 0), np.bool_))
    guidance.skeleton_costs(centers, dirs, valid, f((1, J, 3)), 0.15)
    guidance.match_poses(np.ones((n, 1, 1)), np.ones((n, 1, 1), np.int64), cam, None, 0.1, 1)
    observations.gather_groups(np.array([0, 1], np.intp), np.ones((n, J)), dirs, f((n, J, 2)),
                               np.array([0, 1], np.intp), np.array([0, 2], np.intp), 2)
    observations.reprojection(np.ones((2, 3, 3)), f((2, 3)), np.ones(2), np.ones((2, 2, 2)), f((2, 2)),
                              np.ones((1, 3)), np.ones((1, 2), np.bool_), np.ones((1, 2, 2)))
    ransac.triangulate_joints(np.ones((1, 2, 3)) / np.sqrt(3.0), np.ones((1, 2)), f((2, 3)), np.ones(2),
                              np.array([[0, 1]], np.intp), 0.1, True, 2, 0.99)
    m = 3
    swaps.consensus_groups(f((m, 3)), np.ones((m, J, 3)) / np.sqrt(3.0), np.ones((m, J), np.bool_),
                           np.arange(m, dtype=np.intp), np.array([0, m], np.intp), np.array([[0, 1]], np.int64),
                           0.1, 0.5, 8)
    best, best_cost = swaps.best_matches(np.arange(m, dtype=np.int64), m, one, one + 1, f(1))
    swaps.swap_scores(f((m, 3)), np.ones((m, J, 3)) / np.sqrt(3.0), np.ones((m, J), np.bool_), best, best_cost,
                      0.3, np.array([0, 1], np.int64), np.array([1, 0], np.int64))
