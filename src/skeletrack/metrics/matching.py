"""Matching predicted to true 3D skeletons, and the mean per-joint position error (MPJPE).

Distances are the mean Euclidean distance over the joints present (finite) in both skeletons, in
metres, as in the paper's skeleton cost (Eq. 12). A pair with no joint in common cannot match.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from ._util import check_gate, check_skeletons

__all__ = ["pose_distance_matrix", "joint_errors", "SkeletonMatching", "match_skeletons",
           "MPJPEResult", "mpjpe"]


def joint_errors(pred: np.ndarray, true: np.ndarray) -> np.ndarray:
    """Per-joint Euclidean errors, broadcasting over leading axes.

    Parameters
    ----------
    pred, true : (..., J, 3) float, metres
        Broadcastable joint arrays; NaN = missing.

    Returns
    -------
    (..., J) float64, metres; NaN where either joint is missing.

    Example
    -------
    >>> joint_errors(np.zeros((2, 3)), np.array([[0.0, 0.0, 0.1], [np.nan] * 3]))
    array([0.1, nan])
    """
    return np.linalg.norm(np.asarray(pred, dtype=float) - np.asarray(true, dtype=float), axis=-1)


def _mean_present(err: np.ndarray) -> np.ndarray:
    """Mean over the last axis ignoring NaN; inf where every entry is NaN."""
    ok = np.isfinite(err)
    count = ok.sum(axis=-1)
    total = np.where(ok, err, 0.0).sum(axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / np.maximum(count, 1), np.inf)


def pose_distance_matrix(pred: np.ndarray, true: np.ndarray) -> np.ndarray:
    """Mean per-joint distance between every predicted and every true skeleton.

    Parameters
    ----------
    pred : (K, J, 3) float, metres
        Predicted skeletons, NaN where a joint is missing.
    true : (P, J, 3) float, metres
        True skeletons, same layout.

    Returns
    -------
    (K, P) float64, metres: mean over the joints present in both; ``inf`` for a pair with no
    joint in common.

    Raises
    ------
    ValueError
        If the arrays are not (K, J, 3) and (P, J, 3) with one J.

    Example
    -------
    >>> a = np.zeros((1, 2, 3)); b = a + [0.0, 0.0, 0.1]
    >>> pose_distance_matrix(a, b).round(3)
    array([[0.1]])
    """
    pred, true = _check_pair(pred, true)
    if pred.shape[0] == 0 or true.shape[0] == 0:
        return np.zeros((pred.shape[0], true.shape[0]))
    return _mean_present(joint_errors(pred[:, None], true[None, :]))


def _check_pair(pred: np.ndarray, true: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Validate (K, J, 3) and (P, J, 3); an empty one takes the other's J."""
    p = np.asarray(pred, dtype=float)
    t = np.asarray(true, dtype=float)
    j_p = p.shape[1] if p.ndim == 3 else None
    j_t = t.shape[1] if t.ndim == 3 else None
    p = check_skeletons(p, "pred", j_p if j_p is not None else j_t)
    t = check_skeletons(t, "true", j_t if j_t is not None else p.shape[1])
    if p.shape[1] != t.shape[1]:
        raise ValueError(
            f"pred and true must have the same joints (K, J, 3) and (P, J, 3); got {p.shape} and {t.shape}"
        )
    return p, t


@dataclass(frozen=True, eq=False)
class SkeletonMatching:
    """A one-to-one matching between K predicted and P true skeletons of one frame.

    Attributes
    ----------
    pred_index, true_index : (M,) int
        Matched pairs, sorted by ``true_index``.
    cost_m : (M,) float64, metres
        Mean per-joint distance of each pair.
    num_pred, num_true : int
        K and P.
    """

    pred_index: np.ndarray
    true_index: np.ndarray
    cost_m: np.ndarray
    num_pred: int
    num_true: int

    @property
    def pairs(self) -> np.ndarray:
        """(M, 2) int: rows (pred index, true index)."""
        return np.stack([self.pred_index, self.true_index], axis=1)

    @property
    def unmatched_pred(self) -> np.ndarray:
        """Indices of predictions matched to no truth (false positives)."""
        return np.setdiff1d(np.arange(self.num_pred), self.pred_index)

    @property
    def unmatched_true(self) -> np.ndarray:
        """Indices of truths matched to no prediction (misses)."""
        return np.setdiff1d(np.arange(self.num_true), self.true_index)


def match_skeletons(pred: np.ndarray, true: np.ndarray, *, gate_m: float | None = None) -> SkeletonMatching:
    """One-to-one matching of predicted to true skeletons (Hungarian, minimum total distance).

    The matching first maximises the number of admissible pairs, then minimises their summed
    distance. A pair is admissible when the skeletons share a joint and, with a gate, when their
    mean per-joint distance is at most ``gate_m``; inadmissible pairs are never reported.

    Parameters
    ----------
    pred : (K, J, 3) float, metres
        Predicted skeletons, NaN = missing joint. K may be 0.
    true : (P, J, 3) float, metres
        True skeletons. P may be 0.
    gate_m : float, optional
        Largest mean per-joint distance of a match, metres; default no gate.

    Returns
    -------
    SkeletonMatching

    Raises
    ------
    ValueError
        Bad shapes or a non-positive gate.

    Example
    -------
    >>> true = np.stack([np.zeros((14, 3)), np.ones((14, 3))])
    >>> match_skeletons(true[::-1] + 0.01, true).pred_index
    array([1, 0])
    """
    gate = check_gate(gate_m)
    pred, true = _check_pair(pred, true)
    cost = pose_distance_matrix(pred, true)
    return _assign(cost, gate)


def _assign(cost: np.ndarray, gate: float | None) -> SkeletonMatching:
    k, p = cost.shape
    allowed = np.isfinite(cost)
    if gate is not None:
        allowed &= cost <= gate
    empty = np.zeros(0, dtype=np.intp)
    if not allowed.any():
        return SkeletonMatching(empty, empty, np.zeros(0), k, p)
    # A forbidden pair costs more than any set of admissible ones, so the assignment takes as
    # many admissible pairs as possible before it looks at distances.
    big = (cost[allowed].max() + 1.0) * (min(k, p) + 1)
    rows, cols = linear_sum_assignment(np.where(allowed, cost, big))
    keep = allowed[rows, cols]
    rows, cols = rows[keep], cols[keep]
    order = np.argsort(cols, kind="stable")
    rows, cols = rows[order].astype(np.intp), cols[order].astype(np.intp)
    return SkeletonMatching(rows, cols, cost[rows, cols], k, p)


@dataclass(frozen=True, eq=False)
class MPJPEResult:
    """Per-joint errors of matched skeleton pairs, with detection counts; pool with ``+``.

    Attributes
    ----------
    errors_m : (M, J) float64, metres
        Error of every joint of every matched pair; NaN where the joint is missing in either.
    num_pred, num_true : int
        Predicted and true skeletons compared.
    """

    errors_m: np.ndarray
    num_pred: int
    num_true: int

    def __add__(self, other: MPJPEResult) -> MPJPEResult:
        if not isinstance(other, MPJPEResult):
            return NotImplemented
        if self.errors_m.shape[1] != other.errors_m.shape[1]:
            raise ValueError(
                f"cannot pool MPJPE over {self.errors_m.shape[1]} and {other.errors_m.shape[1]} joints"
            )
        return MPJPEResult(
            np.concatenate([self.errors_m, other.errors_m]),
            self.num_pred + other.num_pred,
            self.num_true + other.num_true,
        )

    def __radd__(self, other: object) -> MPJPEResult:
        if other == 0:
            return self
        return NotImplemented

    @property
    def num_matched(self) -> int:
        """Number of matched pairs M."""
        return int(self.errors_m.shape[0])

    @property
    def num_false_positives(self) -> int:
        """Predictions matched to no truth."""
        return self.num_pred - self.num_matched

    @property
    def num_misses(self) -> int:
        """Truths matched to no prediction."""
        return self.num_true - self.num_matched

    @property
    def mpjpe_m(self) -> float:
        """Mean error over every joint of every matched pair, metres; NaN if none."""
        ok = np.isfinite(self.errors_m)
        return float(self.errors_m[ok].mean()) if ok.any() else float("nan")

    @property
    def per_joint_m(self) -> np.ndarray:
        """(J,) float64, metres: mean error of each joint over the pairs having it; NaN if none."""
        ok = np.isfinite(self.errors_m)
        count = ok.sum(axis=0)
        total = np.where(ok, self.errors_m, 0.0).sum(axis=0)
        return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def mpjpe(pred: np.ndarray, true: np.ndarray, *, gate_m: float | None = None) -> MPJPEResult:
    """MPJPE of one frame: match skeletons one-to-one, then compare their common joints.

    Parameters
    ----------
    pred : (K, J, 3) float, metres
        Predicted skeletons, NaN = missing joint.
    true : (P, J, 3) float, metres
        True skeletons, same layout.
    gate_m : float, optional
        Pairs farther apart than this (mean per-joint distance, metres) are not matched; they
        count as a false positive and a miss instead. Default no gate.

    Returns
    -------
    MPJPEResult
        ``.mpjpe_m`` is the mean over matched pairs and the joints present in both.

    Example
    -------
    >>> true = np.zeros((1, 14, 3))
    >>> round(mpjpe(true + [0.1, 0.0, 0.0], true).mpjpe_m, 6)
    0.1
    """
    gate = check_gate(gate_m)
    pred, true = _check_pair(pred, true)
    match = _assign(pose_distance_matrix(pred, true), gate)
    errors = joint_errors(pred[match.pred_index], true[match.true_index])
    return MPJPEResult(errors.reshape(-1, true.shape[1]), pred.shape[0], true.shape[0])
