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
(``__pycache__``); :func:`warm_up` compiles everything the pipeline calls, once, so that the cost
never lands in a frame's timing. Nothing here is public API.
"""

from __future__ import annotations

import importlib
from pathlib import Path

__all__ = ["warm_up", "cached"]

#: The kernel modules, imported on first use (``_kernels.greedy``...): importing numba takes a
#: fifth of a second, which a command that runs no frame (``--help``, ``config``) should not pay.
MODULES = ("geometry", "pairs", "guidance", "swaps", "greedy", "ransac", "observations")


def __getattr__(name: str):
    if name in MODULES:
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def cached() -> bool:
    """Has numba cached the compiled greedy loop (the largest kernel) next to the package?"""
    cache = Path(__file__).parent / "__pycache__"
    return any(cache.glob("greedy._run-*.nbi")) if cache.is_dir() else False


def warm_up() -> None:
    """Compile every kernel for the argument types the pipeline passes (a few milliseconds once
    cached; the first run on a machine compiles them)."""
    import numpy as np

    from . import greedy, guidance, observations, pairs, ransac, swaps

    n, J = 2, 2
    f = np.zeros
    centers, dirs, valid = f((n, 3)), np.ones((n, J, 3)) / np.sqrt(3.0), np.ones((n, J), np.bool_)
    cam = np.array([0, 1], np.int64)
    one = np.array([0], np.int64)
    greedy.algorithm1(cam=cam, num_cameras=2, centers=centers, dirs=dirs, valid=valid, conf=np.ones((n, J)),
                      uv=f((n, J, 2)), flip=np.array([1, 0]), pairs_i=one, pairs_k=one + 1,
                      pair_costs=np.full(1, np.inf), pair_shared=f(1, np.int64), tau=0.1, min_shared=3, alpha=1.0,
                      beta=1.0, check_implied=True, split_rule=True, eps_px=2.0, cap=0.15, min_agreement=0.7,
                      agreement_m=0.3, confirm_seeds=True, points_mode=False)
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
