"""Minimum-cost one-to-one assignment of small cost matrices, without importing SciPy.

The per-frame step needs an assignment only on the rare frames where two poses of one camera want
the same tracked skeleton: a handful of poses against the skeletons near them. Importing
``scipy.optimize`` for that costs a tenth of a second, a tenth of a whole short run (BENCHMARKS,
"Pose2Sim sessions"), so small problems are solved here exactly, by enumeration, and larger ones
by :func:`scipy.optimize.linear_sum_assignment`, which gives the same assignment whenever the
optimum is unique.
"""

from __future__ import annotations

from itertools import permutations
from math import perm

import numpy as np

__all__ = ["min_cost_assignment", "MAX_ENUMERATED"]

#: The largest number of candidate assignments enumerated (n!/(n-k)! for k rows into n columns).
MAX_ENUMERATED = 5040

#: The cost that stands for "not allowed" (non-finite entries), as the callers used with SciPy:
#: far above any real cost (metres), so that more allowed pairs always win.
_FORBIDDEN = 1e6


def min_cost_assignment(cost: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The rows and columns of a minimum-cost one-to-one assignment, allowed pairs only.

    Non-finite entries are forbidden pairs. The assignment first pairs as many rows as it can with
    allowed columns, then minimises the summed cost of those pairs: what
    ``linear_sum_assignment`` does on the matrix with the forbidden entries set to 1e6, less the
    forbidden pairs it would return.

    Parameters
    ----------
    cost : (R, C) float

    Returns
    -------
    rows, cols : (P,) intp, rows ascending; ``cost[rows, cols]`` is finite.
    """
    cost = np.asarray(cost, dtype=float)
    if cost.ndim != 2:
        raise ValueError(f"cost must be a 2D matrix; got shape {cost.shape}")
    allowed = np.isfinite(cost)
    rows_in, cols_in = np.flatnonzero(allowed.any(axis=1)), np.flatnonzero(allowed.any(axis=0))
    empty = np.zeros(0, dtype=np.intp)
    if not rows_in.size:
        return empty, empty
    sub = np.where(allowed, cost, _FORBIDDEN)[np.ix_(rows_in, cols_in)]
    transposed = sub.shape[0] > sub.shape[1]
    if transposed:
        sub = sub.T
    k, n = sub.shape
    if perm(n, k) <= MAX_ENUMERATED:
        choices = np.array(list(permutations(range(n), k)), dtype=np.intp)  # (P, k): row i takes choices[:, i]
        totals = sub[np.arange(k), choices].sum(axis=1)
        r, c = np.arange(k), choices[int(np.argmin(totals))]
    else:
        from scipy.optimize import linear_sum_assignment

        r, c = linear_sum_assignment(sub)
    if transposed:
        r, c = c, r
    r, c = rows_in[r], cols_in[c]
    order = np.argsort(r, kind="stable")
    r, c = r[order], c[order]
    ok = allowed[r, c]
    return r[ok].astype(np.intp), c[ok].astype(np.intp)
