"""Input checks and pooling shared by the metrics modules."""

from __future__ import annotations

from functools import reduce
from typing import Iterable, TypeVar

import numpy as np

T = TypeVar("T")


def pool(results: Iterable[T]) -> T:
    """Pool per-frame results into one by summing their counts.

    Works for every result record of :mod:`skeletrack.metrics` that supports ``+``
    (:class:`AssociationScores`, :class:`MPJPEResult`): rates computed from the pooled record are
    ratios of summed counts, not means of per-frame rates.

    Parameters
    ----------
    results : iterable of AssociationScores or MPJPEResult
        At least one record, all of the same type.

    Returns
    -------
    The same type as the inputs.

    Raises
    ------
    ValueError
        If ``results`` is empty.

    Example
    -------
    >>> import numpy as np
    >>> from skeletrack.metrics import association_scores, pool
    >>> frames = [association_scores(np.array([0, 0, 1]), np.array([0, 0, 1]))] * 3
    >>> pool(frames).tp
    3
    """
    items = list(results)
    if not items:
        raise ValueError("results must hold at least one record; got none")
    return reduce(lambda a, b: a + b, items)


def check_skeletons(points: np.ndarray, what: str, num_joints: int | None = None) -> np.ndarray:
    """Return ``points`` as a new (K, J, 3) float64 array; an empty input gives (0, J, 3).

    Infinite coordinates are rejected; NaN marks a missing joint.
    """
    arr = np.array(points, dtype=float, copy=True)
    if arr.size == 0 and num_joints is not None:
        return np.zeros((0, num_joints, 3))
    if arr.ndim != 3 or arr.shape[-1] != 3 or (num_joints is not None and arr.shape[1] != num_joints):
        want = f"(K, {num_joints}, 3)" if num_joints is not None else "(K, J, 3)"
        raise ValueError(f"{what} must be {want}; got {arr.shape}")
    if np.any(np.isinf(arr)):
        raise ValueError(f"{what} contains infinite values (use NaN for missing joints)")
    return arr


def check_gate(gate_m: float | None, what: str = "gate_m") -> float | None:
    """Validate an optional distance gate in metres."""
    if gate_m is None:
        return None
    gate = float(gate_m)
    if not gate > 0:
        raise ValueError(f"{what} must be a positive distance in metres or None; got {gate_m!r}")
    return gate
