"""Identity metrics of 3D tracks against ground truth: MOTA, IDF1, ID switches (paper Table 4).

The counting is py-motmetrics' (CLEAR MOT, Bernardin & Stiefelhagen 2008; ID measures, Ristani et
al. 2016); this module only builds its per-frame distance matrices from 3D skeletons. Install it
with ``pip install "skeletrack[eval]"``; it is imported when a function here is called, so
``import skeletrack.metrics`` works without it.

How py-motmetrics counts, frame by frame in ascending frame order:

- A true person matched to a prediction in the previous frames keeps that prediction while their
  distance stays within the gate, even when swapping would cost less; only the remaining people
  are matched by minimum total distance (Hungarian).
- An ID switch is a match of a true person to a prediction other than the one it was last matched
  to, however many frames ago; a swap of two people's ids counts two switches.
- A fragmentation is a true person's change from matched to missed between their first and last
  matched frame; a track that is lost and never found again counts none.
- IDF1 matches whole trajectories one-to-one (true person to prediction id) to maximise the
  person-frames in which the pair lies within the gate; IDP and IDR are its precision and recall.
"""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass
from typing import Mapping, Sequence

import numpy as np

from ._util import check_gate, check_skeletons
from .matching import pose_distance_matrix

__all__ = ["DISTANCES", "IdentityScores", "identity_scores", "identity_scores_from_reconstructions",
           "hip_indices"]

log = logging.getLogger(__name__)

DISTANCES = ("mean_joint", "root")
"""Distances between a prediction and a true person that :func:`identity_scores` accepts."""

_INSTALL_HINT = ('identity metrics need py-motmetrics: pip install "skeletrack[eval]" '
                 "(or pip install motmetrics)")

# The motmetrics metrics read into IdentityScores, by field name.
_COUNTS = ("num_frames", "num_switches", "num_fragmentations", "num_false_positives", "num_misses",
           "num_detections", "num_objects", "num_predictions", "num_unique_objects", "mostly_tracked",
           "partially_tracked", "mostly_lost", "idtp", "idfp", "idfn")
_RATES = ("idf1", "idp", "idr", "mota", "motp")


@dataclass(frozen=True)
class IdentityScores:
    """Identity and CLEAR MOT scores of one sequence.

    Rates are fractions in [0, 1] (MOTA can be negative); a rate whose denominator is 0 is NaN.
    Counts are over person-frames: one true person (an "object") or one prediction at one frame.

    Attributes
    ----------
    idf1, idp, idr : float
        ID F1, precision and recall: ``idf1 = 2 idtp / (num_objects + num_predictions)``.
    mota : float
        ``1 - (num_misses + num_false_positives + num_switches) / num_objects``.
    motp_m : float, metres
        Mean distance of the matched pairs (switches included); NaN if none.
    num_frames : int
        Frames evaluated (the truth's).
    num_switches : int
        ID switches (see the module notes).
    num_fragmentations : int
        Interruptions of a true person's matched span.
    num_false_positives, num_misses : int
        Predictions and true person-frames left unmatched.
    num_detections : int
        Matched pairs, switches included.
    num_objects, num_predictions : int
        True and predicted person-frames.
    num_unique_objects : int
        Distinct true identities.
    mostly_tracked, partially_tracked, mostly_lost : int
        True identities matched in >= 80 %, 20-80 % and < 20 % of their frames.
    idtp, idfp, idfn : int
        Person-frames of the trajectory matching behind IDF1.
    gate_m : float, metres
        Largest distance of a match.
    distance : str
        ``"mean_joint"`` or ``"root"``.
    """

    idf1: float
    idp: float
    idr: float
    mota: float
    motp_m: float
    num_frames: int
    num_switches: int
    num_fragmentations: int
    num_false_positives: int
    num_misses: int
    num_detections: int
    num_objects: int
    num_predictions: int
    num_unique_objects: int
    mostly_tracked: int
    partially_tracked: int
    mostly_lost: int
    idtp: int
    idfp: int
    idfn: int
    gate_m: float
    distance: str

    @property
    def switches_per_1000(self) -> float:
        """ID switches per 1,000 true person-frames; NaN without any."""
        return 1000.0 * self.num_switches / self.num_objects if self.num_objects else float("nan")

    def to_dict(self) -> dict[str, float | int | str]:
        """Every field plus ``switches_per_1000``, as plain Python numbers (JSON-ready)."""
        out = asdict(self)
        out["switches_per_1000"] = self.switches_per_1000
        return out

    def format(self) -> str:
        """A short readable block, one topic per line."""
        return "\n".join([
            f"IDF1 {_pct(self.idf1)}  (IDP {_pct(self.idp)}, IDR {_pct(self.idr)})",
            f"MOTA {_pct(self.mota)}  MOTP {self.motp_m:.3f} m",
            f"ID switches {self.num_switches} ({self.switches_per_1000:.2f} per 1,000 person-frames), "
            f"fragmentations {self.num_fragmentations}",
            f"false positives {self.num_false_positives}, misses {self.num_misses} "
            f"of {self.num_objects} true person-frames ({self.num_predictions} predicted)",
            f"{self.num_unique_objects} people: mostly tracked {self.mostly_tracked}, "
            f"partially {self.partially_tracked}, mostly lost {self.mostly_lost}",
            f"{self.num_frames} frames, gate {self.gate_m:g} m on the {self.distance} distance",
        ])


def _pct(x: float) -> str:
    return "nan" if np.isnan(x) else f"{100 * x:.1f} %"


def _import_motmetrics():
    try:
        import motmetrics
    except ImportError as exc:
        raise ImportError(_INSTALL_HINT) from exc
    return motmetrics


def hip_indices(skeleton) -> tuple[int, ...]:
    """Indices of ``LHip`` and ``RHip`` in a layout (those it has), for ``distance="root"``.

    Parameters
    ----------
    skeleton : Skeleton or str

    Example
    -------
    >>> hip_indices("shelf14")
    (3, 2)
    """
    from ..skeleton import get_skeleton

    skel = get_skeleton(skeleton)
    return tuple(skel.index(n) for n in ("LHip", "RHip") if skel.has(n))


def _roots(points: np.ndarray, hips: Sequence[int] | None) -> np.ndarray:
    """(K, 3) root of each skeleton: mean of the present hips, else of all present joints; NaN if none."""
    present = np.all(np.isfinite(points), axis=-1)  # (K, J)

    def mean_of(mask: np.ndarray) -> np.ndarray:
        count = mask.sum(axis=-1, keepdims=True)
        total = np.where(mask[..., None], points, 0.0).sum(axis=-2)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(count > 0, total / np.maximum(count, 1), np.nan)

    everything = mean_of(present)
    if not hips:
        return everything
    hip_mask = np.zeros_like(present)
    hip_mask[:, list(hips)] = True
    at_hips = mean_of(present & hip_mask)
    return np.where(np.isfinite(at_hips), at_hips, everything)


def _distances(pred: np.ndarray, true: np.ndarray, distance: str, hips: Sequence[int] | None,
               gate: float) -> np.ndarray:
    """(P, K) true-by-predicted distances, metres, NaN where a pair cannot match (motmetrics' order)."""
    if distance == "mean_joint":
        # Eq. 12: mean over the joints present in both; inf when none is shared.
        d = pose_distance_matrix(pred, true).T
    else:
        d = np.linalg.norm(_roots(true, hips)[:, None] - _roots(pred, hips)[None, :], axis=-1)
    return np.where(np.isfinite(d) & (d <= gate), d, np.nan)


def _check_frame(entry, what: str, num_joints: int | None) -> tuple[np.ndarray, np.ndarray]:
    """One mapping value -> (ids (K,) int64, points (K, J, 3) float64), validated."""
    try:
        ids, points = entry
    except (TypeError, ValueError):
        raise ValueError(
            f"{what} must be a pair (ids (K,), points (K, J, 3)); got {type(entry).__name__}"
        ) from None
    ids = np.asarray(ids)
    if ids.ndim != 1:
        raise ValueError(f"{what} ids must be (K,); got shape {ids.shape}")
    if ids.size and not np.issubdtype(ids.dtype, np.integer):
        raise ValueError(f"{what} ids must be integers; got dtype {ids.dtype}")
    ids = ids.astype(np.int64)
    pts = check_skeletons(points, f"{what} points", num_joints)
    if pts.shape[0] != ids.shape[0]:
        raise ValueError(f"{what} has {ids.shape[0]} ids for {pts.shape[0]} skeletons")
    if len(np.unique(ids)) != len(ids):
        raise ValueError(f"{what} ids must be unique within a frame; got {ids.tolist()}")
    return ids, pts


def _num_joints(*mappings: Mapping) -> int | None:
    """J of the first (K, J, 3) array found, or None when every array is empty and shapeless."""
    for mapping in mappings:
        for entry in mapping.values():
            try:
                shape = np.shape(entry[1])
            except (TypeError, IndexError, KeyError):
                continue
            if len(shape) == 3:
                return int(shape[1])
    return None


def identity_scores(pred: Mapping[int, tuple[np.ndarray, np.ndarray]],
                    truth: Mapping[int, tuple[np.ndarray, np.ndarray]], *, gate_m: float = 0.5,
                    distance: str = "mean_joint", hip_joints: Sequence[int] | None = None) -> IdentityScores:
    """MOTA, IDF1, ID switches and fragmentations of predicted tracks, computed by py-motmetrics.

    Parameters
    ----------
    pred : mapping frame -> (ids (K,) int, points (K, J, 3) float, metres)
        Predicted tracks by frame; NaN where a joint is missing. A truth frame missing here has no
        predictions; frames absent from ``truth`` are ignored.
    truth : mapping frame -> (ids (P,) int, points (P, J, 3) float, metres)
        True people by frame, the same joint layout (convert layouts beforehand). Its frames are
        the ones evaluated, in ascending order.
    gate_m : float, metres
        Largest distance of a match; pairs farther apart count as a miss and a false positive.
    distance : {"mean_joint", "root"}
        ``"mean_joint"``: mean per-joint distance over the joints present in both (a pair with none
        in common cannot match). ``"root"``: distance between roots, a root being the mean of the
        present ``hip_joints``, else of all present joints.
    hip_joints : sequence of int, optional
        Joint indices of the hips for ``distance="root"`` (see :func:`hip_indices`); default none,
        so the root is the mean of all present joints.

    Returns
    -------
    IdentityScores

    Raises
    ------
    ImportError
        If py-motmetrics is not installed.
    ValueError
        If ``truth`` has no frame, the arrays have bad shapes, ids repeat within a frame, the
        layouts differ, or ``gate_m`` or ``distance`` is invalid.

    Notes
    -----
    A true person without any finite joint still counts, as a miss: leave unannotated people out
    of ``truth``. A prediction without any finite joint is a false positive.

    Example
    -------
    >>> pts = np.zeros((1, 14, 3))
    >>> truth = {t: (np.array([7]), pts + [t * 0.1, 0.0, 0.0]) for t in range(5)}
    >>> pred = {t: (np.array([1]), p + 0.01) for t, (_, p) in truth.items()}
    >>> s = identity_scores(pred, truth)
    >>> s.idf1, s.mota, s.num_switches
    (1.0, 1.0, 0)
    """
    gate = check_gate(gate_m)
    if gate is None or not np.isfinite(gate):
        raise ValueError(f"gate_m must be a positive finite distance in metres; got {gate_m!r}")
    if distance not in DISTANCES:
        raise ValueError(f"distance must be one of {DISTANCES}; got {distance!r}")
    if not truth:
        raise ValueError("truth must hold at least one frame; got none")
    # With no (K, J, 3) array anywhere there is nobody at all; J = 0 lets empty frames through.
    num_joints = _num_joints(truth, pred) or 0
    hips = None
    if hip_joints is not None:
        hips = [int(j) for j in hip_joints]
        if num_joints and any(not 0 <= j < num_joints for j in hips):
            raise ValueError(f"hip_joints must be joint indices in [0, {num_joints}); got {hips}")

    frames = sorted(int(f) for f in truth)
    pred_frames = {int(f): f for f in pred}
    shared = len(set(frames) & set(pred_frames))
    if pred_frames and not shared:
        log.warning("pred and truth share no frame (pred %d..%d, truth %d..%d); every truth is a miss",
                    min(pred_frames), max(pred_frames), frames[0], frames[-1])
    elif len(pred_frames) > shared:
        log.debug("ignoring %d predicted frames absent from the truth", len(pred_frames) - shared)

    mm = _import_motmetrics()
    acc = mm.MOTAccumulator(auto_id=False)
    truth_keys = {int(f): f for f in truth}
    empty = (np.zeros(0, dtype=np.int64), np.zeros((0, num_joints, 3)))
    for t in frames:
        true_ids, true_pts = _check_frame(truth[truth_keys[t]], f"truth[{t}]", num_joints)
        entry = pred[pred_frames[t]] if t in pred_frames else empty
        pred_ids, pred_pts = _check_frame(entry, f"pred[{t}]", num_joints)
        if len(true_ids) and len(pred_ids):
            dists = _distances(pred_pts, true_pts, distance, hips, gate)
        else:
            dists = np.zeros((len(true_ids), len(pred_ids)))
        acc.update(true_ids, pred_ids, dists, frameid=t)

    # motmetrics picks the first LAP solver installed; pinning scipy's keeps results the same
    # whatever else is installed (solvers may break ties differently).
    host = mm.metrics.create()
    with mm.lap.set_default_solver("scipy"):
        values = host.compute(acc, metrics=list(_RATES + _COUNTS), return_dataframe=False)
    counts = {name: int(round(float(values[name]))) for name in _COUNTS}
    rates = {name: float(values[name]) for name in _RATES}
    if counts["num_objects"] == 0:
        rates["mota"] = float("nan")  # motmetrics gives -inf with false positives and no truth
    return IdentityScores(idf1=rates["idf1"], idp=rates["idp"], idr=rates["idr"], mota=rates["mota"],
                          motp_m=rates["motp"], **counts, gate_m=gate, distance=distance)


def identity_scores_from_reconstructions(rec, truth_rec, **kwargs) -> IdentityScores:
    """:func:`identity_scores` of a :class:`~skeletrack.structures.Reconstruction` against another.

    Parameters
    ----------
    rec : Reconstruction
        The tracks to evaluate.
    truth_rec : Reconstruction
        The ground truth in the same joint layout, e.g.
        ``skeletrack.project.truth_reconstruction(scene)``; its ``frames`` are evaluated.
    **kwargs
        ``gate_m``, ``distance``, ``hip_joints`` of :func:`identity_scores`. With
        ``distance="root"``, ``hip_joints`` defaults to the layout's LHip and RHip.

    Returns
    -------
    IdentityScores

    Raises
    ------
    ValueError
        If the two layouts differ (convert with :func:`skeletrack.skeleton.convert` first).
    ImportError
        If py-motmetrics is not installed.
    """
    if rec.skeleton.joints != truth_rec.skeleton.joints:
        raise ValueError(
            f"rec and truth_rec must share a joint layout; got {rec.skeleton.name} "
            f"({rec.skeleton.num_joints} joints) and {truth_rec.skeleton.name} "
            f"({truth_rec.skeleton.num_joints} joints); convert one with skeletrack.skeleton.convert"
        )
    if kwargs.get("distance") == "root" and kwargs.get("hip_joints") is None:
        kwargs["hip_joints"] = hip_indices(truth_rec.skeleton)
    return identity_scores(rec.by_frame(), truth_rec.by_frame(), **kwargs)
