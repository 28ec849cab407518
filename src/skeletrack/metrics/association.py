"""Cross-view association accuracy (paper Table 1).

The paper builds, for one frame, a binary matrix over all unordered pairs of the frame's 2D poses
(all cameras together; 1 = same person) and compares it with the ground truth. This module counts
the four outcomes of that comparison through the contingency table of the two labelings (pair
counting, as for the Rand index): the counts equal those of comparing the N (N - 1) / 2 matrix
entries, in O(N log N) time and O(N) memory. :func:`same_person_matrix` builds the matrix itself
for inspection.

Label convention, for predictions and truth alike: a label >= 0 names a person; any negative label
(-1) is unique, equal to no other label, itself included -- an unassociated pose, a false-positive
detection, or a fused pose without a 70 % majority (see :func:`true_pose_labels`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["AssociationScores", "association_scores", "same_person_matrix", "true_pose_labels"]


@dataclass(frozen=True)
class AssociationScores:
    """Pair counts of one frame, or of several pooled with ``+`` / :func:`pool`.

    Positives are "same person" pairs. Rates are ratios of the counts, so the rates of pooled
    frames weigh every pair equally (frames with many poses count more).

    Attributes
    ----------
    tp : int
        Pairs that are one person and were associated.
    fp : int
        Pairs associated although they are two people.
    fn : int
        Pairs of one person that were not associated.
    tn : int
        Pairs of two people kept apart.

    Notes
    -----
    Empty denominators are vacuous successes: ``precision`` is 1.0 when nothing was associated,
    ``recall`` is 1.0 when there was nothing to associate, and ``f1 = 2 tp / (2 tp + fp + fn)`` is
    1.0 when both hold (no positive pair predicted or true). These choices agree with each other:
    F1 is always the harmonic mean of precision and recall. ``accuracy`` is NaN when there is no
    pair at all (fewer than two poses).
    """

    tp: int = 0
    fp: int = 0
    fn: int = 0
    tn: int = 0

    def __post_init__(self) -> None:
        for name in ("tp", "fp", "fn", "tn"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0; got {getattr(self, name)}")

    def __add__(self, other: AssociationScores) -> AssociationScores:
        if not isinstance(other, AssociationScores):
            return NotImplemented
        return AssociationScores(
            self.tp + other.tp, self.fp + other.fp, self.fn + other.fn, self.tn + other.tn
        )

    def __radd__(self, other: object) -> AssociationScores:
        # Lets the built-in sum() start from 0.
        if other == 0:
            return self
        return NotImplemented

    @property
    def num_pairs(self) -> int:
        """Number of compared pairs."""
        return self.tp + self.fp + self.fn + self.tn

    @property
    def accuracy(self) -> float:
        """Share of pairs where prediction and truth agree (the paper's Table 1 measure); NaN if no pair."""
        n = self.num_pairs
        return (self.tp + self.tn) / n if n else float("nan")

    @property
    def precision(self) -> float:
        """tp / (tp + fp); 1.0 if no pair was associated."""
        d = self.tp + self.fp
        return self.tp / d if d else 1.0

    @property
    def recall(self) -> float:
        """tp / (tp + fn); 1.0 if no pair is one person."""
        d = self.tp + self.fn
        return self.tp / d if d else 1.0

    @property
    def f1(self) -> float:
        """2 tp / (2 tp + fp + fn); 1.0 if no pair is positive in either."""
        d = 2 * self.tp + self.fp + self.fn
        return 2 * self.tp / d if d else 1.0

    def to_dict(self) -> dict[str, float | int | None]:
        """Counts and rates as plain numbers (NaN as None), for JSON."""
        acc = self.accuracy
        return {
            "tp": self.tp, "fp": self.fp, "fn": self.fn, "tn": self.tn,
            "num_pairs": self.num_pairs,
            "accuracy": None if np.isnan(acc) else acc,
            "precision": self.precision, "recall": self.recall, "f1": self.f1,
        }


def _check_labels(labels: np.ndarray, what: str) -> np.ndarray:
    arr = np.asarray(labels)
    if arr.ndim != 1:
        raise ValueError(f"{what} must be (N,) integer labels; got shape {arr.shape}")
    if arr.dtype.kind in "iu":
        return arr.astype(np.int64)
    if arr.dtype.kind == "f" and np.all(np.isfinite(arr)) and np.all(arr == np.round(arr)):
        return arr.astype(np.int64)
    if arr.size == 0:
        return np.zeros(0, dtype=np.int64)
    raise ValueError(f"{what} must hold integer labels; got dtype {arr.dtype}")


def _unique_negatives(labels: np.ndarray) -> np.ndarray:
    """Give every negative label a fresh value of its own (a new array)."""
    out = labels.copy()
    neg = out < 0
    start = max(int(out.max(initial=-1)), -1) + 1
    out[neg] = start + np.arange(int(neg.sum()))
    return out


def _pairs_within_groups(keys: np.ndarray) -> int:
    """Number of unordered pairs sharing a key: sum over groups of n (n - 1) / 2."""
    if keys.shape[0] < 2:
        return 0
    _, counts = np.unique(keys, axis=0, return_counts=True)
    counts = counts.astype(np.int64)
    return int((counts * (counts - 1) // 2).sum())


def association_scores(pred_labels: np.ndarray, true_labels: np.ndarray) -> AssociationScores:
    """Compare one frame's predicted association with the truth over all pairs of poses.

    Parameters
    ----------
    pred_labels : (N,) int
        Predicted person label of each of the frame's N 2D poses, all cameras concatenated in
        any fixed order; negative = unassociated (unique).
    true_labels : (N,) int
        True labels of the same poses in the same order; negative = unique (false positive, or a
        fused pose without a 70 % majority).

    Returns
    -------
    AssociationScores
        The pair counts; ``.accuracy`` is the paper's Table 1 number.

    Raises
    ------
    ValueError
        If the label arrays are not 1-D integers of one length.

    Example
    -------
    >>> s = association_scores(np.array([0, 0, 1, 1]), np.array([0, 0, 0, 1]))
    >>> s.tp, s.fp, s.fn, s.tn, round(s.accuracy, 4)
    (1, 1, 2, 2, 0.5)
    """
    pred = _check_labels(pred_labels, "pred_labels")
    true = _check_labels(true_labels, "true_labels")
    if pred.shape != true.shape:
        raise ValueError(
            f"pred_labels and true_labels must have one label per pose; got {pred.shape} and {true.shape}"
        )
    pred, true = _unique_negatives(pred), _unique_negatives(true)
    n = pred.shape[0]
    total = n * (n - 1) // 2
    pred_pos = _pairs_within_groups(pred)
    true_pos = _pairs_within_groups(true)
    tp = _pairs_within_groups(np.stack([pred, true], axis=1))
    fp, fn = pred_pos - tp, true_pos - tp
    return AssociationScores(tp=tp, fp=fp, fn=fn, tn=total - tp - fp - fn)


def same_person_matrix(labels: np.ndarray) -> np.ndarray:
    """The paper's binary pair matrix: True where two poses carry the same (non-negative) label.

    Parameters
    ----------
    labels : (N,) int
        Labels with the module's convention (negative = unique).

    Returns
    -------
    (N, N) bool, symmetric, False on the diagonal; its pairs are ``np.triu_indices(N, 1)``.

    Example
    -------
    >>> int(same_person_matrix(np.array([0, 0, -1, -1])).sum())
    2
    """
    lab = _check_labels(labels, "labels")
    same = (lab[:, None] == lab[None, :]) & (lab[:, None] >= 0)
    np.fill_diagonal(same, False)
    return same


def true_pose_labels(
    joint_person: np.ndarray, detected: np.ndarray | None = None, *, min_share: float = 0.7
) -> np.ndarray:
    """Ground-truth label of each 2D pose from the person each of its joints came from.

    The paper's rule (3.2): a pose gets a person's label when at least ``min_share`` of its
    detected joints belong to that person; otherwise (a fusion without a clear majority, or
    clutter) it gets a unique label, -1.

    Parameters
    ----------
    joint_person : (N, J) int
        For each pose and joint, the id (>= 0) of the person the joint was detected on, or a
        negative value for a joint on nobody.
    detected : (N, J) bool, optional
        Which joints the pose has; default all. Undetected joints do not count.
    min_share : float
        The majority needed, in (0.5, 1] so that the majority is unique; paper 0.7.

    Returns
    -------
    (N,) int64 labels, -1 where no person reaches the share (or the pose has no joint).

    Raises
    ------
    ValueError
        Bad shapes or ``min_share`` outside (0.5, 1].

    Example
    -------
    >>> true_pose_labels(np.array([[3, 3, 3, 3, 3, 3, 3, 5, 5, 5], [3] * 6 + [5] * 4]))
    array([ 3, -1])
    """
    if not 0.5 < float(min_share) <= 1.0:
        raise ValueError(f"min_share must be in (0.5, 1]; got {min_share!r}")
    owner = np.asarray(joint_person)
    if owner.ndim != 2 or owner.dtype.kind not in "iu":
        raise ValueError(f"joint_person must be (N, J) integers; got shape {owner.shape}, dtype {owner.dtype}")
    if detected is None:
        mask = np.ones(owner.shape, dtype=bool)
    else:
        mask = np.asarray(detected, dtype=bool)
        if mask.shape != owner.shape:
            raise ValueError(f"detected must match joint_person {owner.shape}; got {mask.shape}")
    n_poses = owner.shape[0]
    labels = np.full(n_poses, -1, dtype=np.int64)
    on_person = mask & (owner >= 0)
    if not on_person.any():
        return labels
    ids, inverse = np.unique(owner[on_person], return_inverse=True)
    counts = np.zeros((n_poses, ids.size), dtype=np.int64)
    rows = np.nonzero(on_person)[0]
    np.add.at(counts, (rows, inverse), 1)
    best = counts.argmax(axis=1)
    best_count = counts[np.arange(n_poses), best]
    n_detected = mask.sum(axis=1)
    # Tolerance so that e.g. 7 of 10 joints meets 0.7 despite rounding in 0.7 * 10.
    ok = (n_detected > 0) & (best_count >= float(min_share) * n_detected - 1e-9)
    labels[ok] = ids[best[ok]]
    return labels
