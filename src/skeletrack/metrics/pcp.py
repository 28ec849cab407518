"""Percentage of correct parts (PCP) on Shelf and Campus, with the field's protocol.

Ten parts of the 14-joint Shelf layout (:data:`PART_NAMES`, :data:`PART_JOINTS`): eight limbs, the
head (bottom to top of head) and the torso (mid-hip to bottom of head, the mid-hip being the mean
of the two hips). With endpoint errors ``e_a, e_b`` and true part length ``L``:

- "average" PCP (the number the field reports): correct when ``(e_a + e_b) / 2 <= L / 2``;
- "strict" PCP (the original definition): correct when ``e_a <= L / 2`` and ``e_b <= L / 2``.

``<=`` follows VoxelPose's evaluation; 4D Association uses ``<`` (``inclusive=False`` here). The
two differ only on exact ties. A part with a missing predicted endpoint is incorrect; a part whose
true endpoints are missing is not evaluated.

Protocol (VoxelPose, mvpose, 4D Association): in every frame each true person is compared with
the predicted skeleton of that frame closest to it (smallest mean per-joint distance over the
joints present in both). Each true person chooses independently, so two people may choose the same
prediction, and predictions nobody chooses cost nothing. :func:`evaluate_pcp` therefore also
counts false-positive skeletons with a gated one-to-one matching, which the protocol ignores.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import NamedTuple, Sequence

import numpy as np

from ._util import check_gate, check_skeletons
from .matching import _assign, joint_errors, pose_distance_matrix

__all__ = ["PART_NAMES", "PART_JOINTS", "MID_HIP", "PartScores", "pcp_parts", "PCPReport",
           "evaluate_pcp"]

log = logging.getLogger(__name__)

#: Index of the mid-hip appended after the 14 Shelf joints in :data:`PART_JOINTS`.
MID_HIP = 14

PART_NAMES: tuple[str, ...] = (
    "Upper arm L", "Upper arm R", "Lower arm L", "Lower arm R",
    "Upper leg L", "Upper leg R", "Lower leg L", "Lower leg R",
    "Head", "Torso",
)

#: (10, 2) int: the endpoints of each part in the Shelf order (0 RAnkle, 1 RKnee, 2 RHip, 3 LHip,
#: 4 LKnee, 5 LAnkle, 6 RWrist, 7 RElbow, 8 RShoulder, 9 LShoulder, 10 LElbow, 11 LWrist,
#: 12 HeadBottom, 13 HeadTop) plus 14 = mid-hip.
PART_JOINTS: np.ndarray = np.array(
    [(9, 10), (8, 7), (10, 11), (7, 6), (3, 4), (2, 1), (4, 5), (1, 0), (12, 13), (MID_HIP, 12)],
    dtype=np.intp,
)
PART_JOINTS.setflags(write=False)


class PartScores(NamedTuple):
    """Per-part outcome for one person, each (10,) bool in :data:`PART_NAMES` order."""

    average: np.ndarray
    strict: np.ndarray
    valid: np.ndarray


def _with_mid_hip(joints: np.ndarray, mid_hip: np.ndarray | None) -> np.ndarray:
    """(M, 14, 3) -> (M, 15, 3): append the mid-hip (given, else the mean of joints 2 and 3)."""
    if mid_hip is None:
        mid_hip = 0.5 * (joints[:, 2] + joints[:, 3])
    return np.concatenate([joints, mid_hip[:, None, :]], axis=1)


def _score_parts(pred15: np.ndarray, gt15: np.ndarray, inclusive: bool) -> PartScores:
    """Score (M, 15, 3) predictions against truths: three (M, 10) bool arrays."""
    a, b = PART_JOINTS[:, 0], PART_JOINTS[:, 1]
    err_a = joint_errors(pred15[:, a], gt15[:, a])
    err_b = joint_errors(pred15[:, b], gt15[:, b])
    half = 0.5 * np.linalg.norm(gt15[:, a] - gt15[:, b], axis=-1)
    within = np.less_equal if inclusive else np.less
    # NaN errors (missing predicted endpoints) compare False: such a part is incorrect.
    with np.errstate(invalid="ignore"):
        average = within(0.5 * (err_a + err_b), half)
        strict = within(err_a, half) & within(err_b, half)
    valid = np.isfinite(half)
    return PartScores(average & valid, strict & valid, valid)


def pcp_parts(
    pred14: np.ndarray,
    gt14: np.ndarray,
    gt_midhip: np.ndarray | None = None,
    *,
    pred_midhip: np.ndarray | None = None,
    inclusive: bool = True,
) -> PartScores:
    """Which of the ten parts of one person are correct, by both PCP definitions.

    Parameters
    ----------
    pred14 : (14, 3) float, metres
        Predicted joints in the Shelf layout (see :func:`skeletrack.skeleton.to_shelf14`), NaN
        where missing.
    gt14 : (14, 3) float, metres
        True joints.
    gt_midhip, pred_midhip : (3,) float, metres, optional
        Mid-hips for the torso; default the mean of joints 2 and 3 (right and left hip).
    inclusive : bool
        ``True`` counts an error of exactly half the length as correct (``<=``, VoxelPose);
        ``False`` uses ``<`` (4D Association).

    Returns
    -------
    PartScores
        ``(average, strict, valid)``, each (10,) bool in :data:`PART_NAMES` order; ``valid`` is
        False where a true endpoint is missing (such a part is then neither correct nor counted).

    Raises
    ------
    ValueError
        If an array has the wrong shape or infinite values.

    Example
    -------
    >>> from skeletrack.skeleton import get_skeleton
    >>> gt = get_skeleton("shelf14").reference_pose()
    >>> average, strict, valid = pcp_parts(gt + 0.01, gt)
    >>> bool(average.all() and strict.all())
    True
    """
    pred = check_skeletons(np.asarray(pred14, dtype=float)[None], "pred14", 14)
    gt = check_skeletons(np.asarray(gt14, dtype=float)[None], "gt14", 14)
    mids = []
    for what, mid in (("pred_midhip", pred_midhip), ("gt_midhip", gt_midhip)):
        if mid is not None:
            mid = np.asarray(mid, dtype=float)
            if mid.shape != (3,):
                raise ValueError(f"{what} must be (3,); got {mid.shape}")
            mid = mid[None]
        mids.append(mid)
    scores = _score_parts(_with_mid_hip(pred, mids[0]), _with_mid_hip(gt, mids[1]), inclusive)
    return PartScores(*(s[0] for s in scores))


def _nan_to_none(x: float) -> float | None:
    return None if not np.isfinite(x) else float(x)


@dataclass(frozen=True, eq=False)
class PCPReport:
    """PCP per actor and part over a sequence, with MPJPE and false positives.

    Actor ids are 0-based (the Shelf ground truth's); tables call id ``i`` "Actor i+1".

    Attributes
    ----------
    actor_ids : tuple of int
        Every actor present in the ground truth, sorted; rows of the arrays below.
    average_pct, strict_pct : (A, 10) float64, percent
        PCP per actor and part (NaN for a part never evaluated).
    num_person_frames : (A,) int
        Evaluated (frame, actor) instances.
    mpjpe_m : (A,) float64, metres
        Mean per-joint error of each actor and the prediction the protocol picked for it, over
        the 14 joints present in both (NaN if no frame had a prediction).
    overall_mpjpe_m : float, metres
        The same over every actor's joints pooled.
    headline_actors : tuple of int
        Actors whose mean is the headline number (Shelf and Campus: 0, 1, 2).
    num_frames, num_predictions : int
        Frames and predicted skeletons evaluated.
    num_false_positives : int
        Predicted skeletons left over by a one-to-one matching with gate ``fp_gate_m``.
    num_misses : int
        True person-frames left over by that matching.
    fp_gate_m : float or None, metres
        None = no gate.
    inclusive : bool
        Whether an error of exactly half a part's length counted as correct.
    """

    actor_ids: tuple[int, ...]
    average_pct: np.ndarray
    strict_pct: np.ndarray
    num_person_frames: np.ndarray
    mpjpe_m: np.ndarray
    overall_mpjpe_m: float
    headline_actors: tuple[int, ...]
    num_frames: int
    num_predictions: int
    num_false_positives: int
    num_misses: int
    fp_gate_m: float | None
    inclusive: bool = True

    @property
    def part_names(self) -> tuple[str, ...]:
        return PART_NAMES

    @property
    def average_total_pct(self) -> np.ndarray:
        """(A,) percent: each actor's average PCP, the mean over its parts."""
        return _nanmean(self.average_pct, axis=1)

    @property
    def strict_total_pct(self) -> np.ndarray:
        """(A,) percent: each actor's strict PCP, the mean over its parts."""
        return _nanmean(self.strict_pct, axis=1)

    def _headline_rows(self) -> np.ndarray:
        return np.array([i for i, a in enumerate(self.actor_ids) if a in self.headline_actors], dtype=np.intp)

    @property
    def headline_average_pct(self) -> np.ndarray:
        """(10,) percent: per part, the unweighted mean over the headline actors present."""
        return _nanmean(self.average_pct[self._headline_rows()], axis=0)

    @property
    def headline_strict_pct(self) -> np.ndarray:
        """(10,) percent: strict PCP per part, the mean over the headline actors present."""
        return _nanmean(self.strict_pct[self._headline_rows()], axis=0)

    @property
    def headline_average_total_pct(self) -> float:
        """The headline number: mean over the headline actors of their average PCP, percent."""
        return float(_nanmean(self.average_total_pct[self._headline_rows()], axis=0))

    @property
    def headline_strict_total_pct(self) -> float:
        """Mean over the headline actors of their strict PCP, percent."""
        return float(_nanmean(self.strict_total_pct[self._headline_rows()], axis=0))

    @property
    def headline_mpjpe_m(self) -> float:
        """Mean over the headline actors of their MPJPE, metres."""
        return float(_nanmean(self.mpjpe_m[self._headline_rows()], axis=0))

    def actor_row(self, actor_id: int) -> int:
        """Row of ``actor_id`` in the per-actor arrays."""
        if actor_id not in self.actor_ids:
            raise KeyError(f"actor {actor_id} is not in the ground truth; actors: {self.actor_ids}")
        return self.actor_ids.index(actor_id)

    def _headline_title(self) -> str:
        ids = sorted(self.headline_actors)
        if ids == list(range(ids[0], ids[-1] + 1)) and len(ids) > 1:
            return f"Actors {ids[0] + 1}-{ids[-1] + 1} mean"
        return "Mean of actors " + ", ".join(str(i + 1) for i in ids)

    def format_table(self) -> str:
        """The report as a plain-text table (rows parts, columns actors and the headline mean).

        Example
        -------
        >>> print(report.format_table())  # doctest: +SKIP
        """
        cols = [f"Actor {a + 1}" for a in self.actor_ids] + [self._headline_title()]
        widths = [max(7, len(c)) for c in cols]
        name_w = max(len(n) for n in PART_NAMES + ("Average (total)", "Person-frames"))

        def row(name: str, values: Sequence[float], spec: str = ".1f") -> str:
            cells = [
                (f"{v:{spec}}" if np.isfinite(v) else "-").rjust(w) for v, w in zip(values, widths)
            ]
            return name.ljust(name_w) + "".join("  " + c for c in cells)

        header = "Part".ljust(name_w) + "".join("  " + c.rjust(w) for c, w in zip(cols, widths))
        rule = "-" * len(header)
        op = "<=" if self.inclusive else "<"
        lines: list[str] = []
        for title, per_part, total, head_part, head_total in (
            (f"Average PCP (%): mean of the two endpoint errors {op} half the true part length",
             self.average_pct, self.average_total_pct, self.headline_average_pct,
             self.headline_average_total_pct),
            (f"Strict PCP (%): both endpoint errors {op} half the true part length",
             self.strict_pct, self.strict_total_pct, self.headline_strict_pct,
             self.headline_strict_total_pct),
        ):
            lines += [title, header, rule]
            lines += [row(name, [*per_part[:, p], head_part[p]]) for p, name in enumerate(PART_NAMES)]
            lines += [rule, row("Average (total)", [*total, head_total]), ""]
        head_frames = int(self.num_person_frames[self._headline_rows()].sum())
        lines.append(row("Person-frames", [*self.num_person_frames, head_frames], "d"))
        lines.append(row("MPJPE (mm)", [*(1000 * self.mpjpe_m), 1000 * self.headline_mpjpe_m]))
        gate = "no gate" if self.fp_gate_m is None else f"gate {self.fp_gate_m:.2f} m"
        lines += [
            "",
            f"MPJPE over all actors' joints pooled: {1000 * self.overall_mpjpe_m:.1f} mm",
            f"False-positive skeletons: {self.num_false_positives} of {self.num_predictions} predictions "
            f"in {self.num_frames} frames; missed person-frames: {self.num_misses} "
            f"(one-to-one matching, {gate}; the PCP protocol ignores both)",
        ]
        return "\n".join(lines)

    def to_dict(self) -> dict:
        """Plain nested dicts and lists (NaN as None) for JSON; percentages and metres."""
        def parts(row: np.ndarray) -> dict[str, float | None]:
            return {n: _nan_to_none(v) for n, v in zip(PART_NAMES, row)}

        actors = {}
        for i, a in enumerate(self.actor_ids):
            actors[str(a)] = {
                "name": f"Actor {a + 1}",
                "person_frames": int(self.num_person_frames[i]),
                "average_pct": parts(self.average_pct[i]),
                "strict_pct": parts(self.strict_pct[i]),
                "average_total_pct": _nan_to_none(self.average_total_pct[i]),
                "strict_total_pct": _nan_to_none(self.strict_total_pct[i]),
                "mpjpe_m": _nan_to_none(self.mpjpe_m[i]),
            }
        return {
            "parts": list(PART_NAMES),
            "boundary": "<=" if self.inclusive else "<",
            "actors": actors,
            "headline": {
                "actors": list(self.headline_actors),
                "average_pct": parts(self.headline_average_pct),
                "strict_pct": parts(self.headline_strict_pct),
                "average_total_pct": _nan_to_none(self.headline_average_total_pct),
                "strict_total_pct": _nan_to_none(self.headline_strict_total_pct),
                "mpjpe_m": _nan_to_none(self.headline_mpjpe_m),
            },
            "mpjpe_m": _nan_to_none(self.overall_mpjpe_m),
            "num_frames": self.num_frames,
            "num_predictions": self.num_predictions,
            "num_false_positives": self.num_false_positives,
            "num_misses": self.num_misses,
            "fp_gate_m": self.fp_gate_m,
        }


def _nanmean(x: np.ndarray, axis: int) -> np.ndarray:
    """Mean ignoring NaN, NaN (without a warning) where nothing is finite."""
    ok = np.isfinite(x)
    count = ok.sum(axis=axis)
    total = np.where(ok, x, 0.0).sum(axis=axis)
    return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def _check_gt_frame(frame: object, t: int) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """One ground-truth frame -> ids (P,), joints (P, 14, 3), mid-hips (P, 3) or None."""
    try:
        ids, joints = frame  # type: ignore[misc]
    except (TypeError, ValueError):
        raise ValueError(f"gt_frames[{t}] must be a pair (ids (P,), joints (P, 14, 3))") from None
    ids = np.asarray(ids)
    if ids.ndim != 1 or (ids.size and ids.dtype.kind not in "iu"):
        raise ValueError(f"gt_frames[{t}] ids must be (P,) integers; got shape {ids.shape}, dtype {ids.dtype}")
    ids = ids.astype(np.int64)
    joints = np.asarray(joints, dtype=float)
    if ids.size == 0 and joints.size == 0:
        return ids, np.zeros((0, 14, 3)), None
    if joints.ndim != 3 or joints.shape[0] != ids.size or joints.shape[1:] not in ((14, 3), (15, 3)):
        raise ValueError(
            f"gt_frames[{t}] joints must be (P, 14, 3) or (P, 15, 3) with P = {ids.size} ids; got {joints.shape}"
        )
    if np.any(np.isinf(joints)):
        raise ValueError(f"gt_frames[{t}] joints contain infinite values")
    if len(np.unique(ids)) != ids.size:
        raise ValueError(f"gt_frames[{t}] ids must be distinct; got {ids.tolist()}")
    mid = joints[:, MID_HIP] if joints.shape[1] == 15 else None
    return ids, joints[:, :14], mid


def evaluate_pcp(
    pred_frames: Sequence[np.ndarray],
    gt_frames: Sequence[tuple[np.ndarray, np.ndarray]],
    actors: Sequence[int] = (0, 1, 2),
    *,
    fp_gate_m: float | None = 0.5,
    inclusive: bool = True,
) -> PCPReport:
    """PCP (average and strict), MPJPE and false positives over a sequence, Shelf/Campus protocol.

    In every frame, each true person is compared with the prediction of that frame that is
    closest to it (smallest mean per-joint distance over the joints present in both), chosen
    independently for each person as in VoxelPose: two people may pick one prediction. A person
    whose frame has no prediction sharing a joint with it gets every part wrong (and no MPJPE).
    The mid-hip of the torso is the mean of the hips, unless the truth carries it as joint 14.
    Percentages are per actor; the headline is the unweighted mean over ``actors`` (Shelf and
    Campus: 0, 1, 2, i.e. actors 1-3; Shelf's actor 4, id 3, is reported apart).

    Parameters
    ----------
    pred_frames : sequence of (K, 14, 3) float, metres
        Per frame, the predicted skeletons in the Shelf layout (convert with
        :func:`skeletrack.skeleton.to_shelf14`), NaN where missing; K may be 0.
    gt_frames : sequence of (ids (P,) int, joints (P, 14, 3) float, metres)
        Per frame, the annotated actors; joints may be (P, 15, 3) with the mid-hip as joint 14
        (4D Association's ``gt.txt``).
    actors : sequence of int
        Actor ids averaged into the headline number.
    fp_gate_m : float or None, metres
        Gate of the one-to-one (Hungarian) matching that counts false-positive predictions and
        missed people: a pair further apart (mean per-joint distance) is no match. None = no
        gate (a prediction is then a false positive only when left over because predictions
        outnumber people, or when it shares no joint with anybody).
    inclusive : bool
        ``<=`` (VoxelPose, default) or ``<`` (4D Association) at half the part length.

    Returns
    -------
    PCPReport

    Raises
    ------
    ValueError
        Sequences of different lengths, or a frame with a bad shape.

    Example
    -------
    >>> from skeletrack.skeleton import get_skeleton
    >>> body = get_skeleton("shelf14").reference_pose()
    >>> report = evaluate_pcp([body[None]], [(np.array([0]), body[None])], actors=(0,))
    >>> report.headline_average_total_pct
    100.0
    """
    if len(pred_frames) != len(gt_frames):
        raise ValueError(
            f"pred_frames and gt_frames must have one entry per frame; got {len(pred_frames)} and {len(gt_frames)}"
        )
    gate = check_gate(fp_gate_m, "fp_gate_m")
    headline = tuple(int(a) for a in actors)
    if not headline:
        raise ValueError("actors must name at least one actor id; got none")

    person_ids, picked, truths, gt_mids, have_mid = [], [], [], [], []
    num_predictions = num_false_positives = num_misses = 0
    for t, (pred, gt) in enumerate(zip(pred_frames, gt_frames)):
        pred = check_skeletons(pred, f"pred_frames[{t}]", 14)
        ids, joints, mid = _check_gt_frame(gt, t)
        num_predictions += pred.shape[0]
        cost = pose_distance_matrix(pred, joints)  # (K, P)
        match = _assign(cost, gate)
        num_false_positives += match.unmatched_pred.size
        num_misses += match.unmatched_true.size
        if ids.size == 0:
            continue
        # The protocol's match: every true person takes its closest prediction on its own.
        chosen = np.full((ids.size, 14, 3), np.nan)
        if pred.shape[0]:
            best = cost.argmin(axis=0)
            found = np.isfinite(cost[best, np.arange(ids.size)])
            chosen[found] = pred[best[found]]
        person_ids.append(ids)
        picked.append(chosen)
        truths.append(joints)
        gt_mids.append(mid if mid is not None else np.full((ids.size, 3), np.nan))
        have_mid.append(np.full(ids.size, mid is not None))

    if person_ids:
        ids_all = np.concatenate(person_ids)
        pred_all, gt_all = np.concatenate(picked), np.concatenate(truths)
        given_mid = np.concatenate(have_mid)
        gt_mid = np.where(given_mid[:, None], np.concatenate(gt_mids), 0.5 * (gt_all[:, 2] + gt_all[:, 3]))
        scores = _score_parts(_with_mid_hip(pred_all, None), _with_mid_hip(gt_all, gt_mid), inclusive)
        errors = joint_errors(pred_all, gt_all)  # (Q, 14), NaN where no prediction
    else:
        ids_all = np.zeros(0, dtype=np.int64)
        scores = PartScores(*(np.zeros((0, len(PART_NAMES)), dtype=bool) for _ in range(3)))
        errors = np.zeros((0, 14))

    actor_ids = tuple(int(a) for a in np.unique(ids_all))
    missing = [a for a in headline if a not in actor_ids]
    if missing:
        log.warning("headline actors %s never appear in the ground truth; averaging over the others", missing)
    n_parts = len(PART_NAMES)
    average_pct = np.full((len(actor_ids), n_parts), np.nan)
    strict_pct = np.full((len(actor_ids), n_parts), np.nan)
    counts = np.zeros(len(actor_ids), dtype=np.int64)
    mpjpe_m = np.full(len(actor_ids), np.nan)
    for i, a in enumerate(actor_ids):
        rows = ids_all == a
        counts[i] = int(rows.sum())
        evaluated = scores.valid[rows].sum(axis=0)
        with np.errstate(invalid="ignore", divide="ignore"):
            average_pct[i] = np.where(evaluated > 0, 100.0 * scores.average[rows].sum(axis=0) / evaluated, np.nan)
            strict_pct[i] = np.where(evaluated > 0, 100.0 * scores.strict[rows].sum(axis=0) / evaluated, np.nan)
        mpjpe_m[i] = _pooled_mean(errors[rows])
    return PCPReport(
        actor_ids=actor_ids,
        average_pct=average_pct,
        strict_pct=strict_pct,
        num_person_frames=counts,
        mpjpe_m=mpjpe_m,
        overall_mpjpe_m=_pooled_mean(errors),
        headline_actors=headline,
        num_frames=len(gt_frames),
        num_predictions=num_predictions,
        num_false_positives=num_false_positives,
        num_misses=num_misses,
        fp_gate_m=gate,
        inclusive=bool(inclusive),
    )


def _pooled_mean(errors: np.ndarray) -> float:
    ok = np.isfinite(errors)
    return float(errors[ok].mean()) if ok.any() else float("nan")
