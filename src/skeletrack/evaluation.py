"""Scoring a reconstruction against ground truth (``skeletrack evaluate``).

Two kinds of truth:

- a skeletrack truth file (written by ``skeletrack synth``; the reconstruction schema with one track
  per person and the true person of every 2D pose in ``assignments``): MPJPE over matched
  skeletons, the paper's Table 1 association accuracy with pairwise precision/recall/F1, and the
  share of true people reconstructed;
- Shelf/Campus ground truth (4D Association's ``gt.txt`` or TUM's ``actorsGT.mat``): PCP per actor
  and part with the field's protocol, MPJPE and false positives (:func:`skeletrack.metrics.evaluate_pcp`).
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .errors import InputError
from .metrics import AssociationScores, association_scores, evaluate_pcp, mpjpe, pool
from .metrics.pcp import PCPReport
from .skeleton import HEAD_MODEL, HeadModel, to_shelf14
from .structures import Reconstruction

__all__ = ["SceneReport", "ShelfReport", "evaluate_scene", "evaluate_shelf", "evaluate_files", "shelf_identity"]

log = logging.getLogger(__name__)

MATCH_GATE_M = 0.5


@dataclass
class SceneReport:
    """Accuracy of a reconstruction against a synthetic scene's truth.

    Attributes
    ----------
    frames : int
        Frames scored (those in both files).
    mpjpe_m : float
        Mean per-joint position error over matched skeletons (Hungarian, gate 0.5 m), metres.
    association : AssociationScores
        Pairs of 2D poses per frame, pooled (the paper's Table 1 matrix).
    matched, missed, false_positives : int
        Person-frames reconstructed, true person-frames without a skeleton, skeletons matching nobody.
    identity : IdentityScores or None
        ID switches, IDF1, MOTA... of the tracks (None without py-motmetrics).
    mpjpe_result : MPJPEResult or None
        The pooled errors with their per-joint means (``per_joint_m``), for per-joint plots.
    """

    frames: int
    mpjpe_m: float
    association: AssociationScores
    matched: int
    missed: int
    false_positives: int
    identity: object | None = None
    extra: dict = field(default_factory=dict)
    mpjpe_result: object | None = None

    def to_dict(self) -> dict:
        return {
            "frames": self.frames,
            "mpjpe_m": self.mpjpe_m,
            "association": self.association.to_dict(),
            "matched": self.matched,
            "missed": self.missed,
            "false_positives": self.false_positives,
            "identity": self.identity.to_dict() if self.identity is not None else None,
            **self.extra,
        }

    def __str__(self) -> str:
        a = self.association
        total = self.matched + self.missed
        return "\n".join([
            f"frames scored: {self.frames}",
            f"MPJPE: {self.mpjpe_m * 1e3:.1f} mm over {self.matched} matched person-frames",
            f"association (pairs of 2D poses): F1 {a.f1:.4f}, precision {a.precision:.4f}, "
            f"recall {a.recall:.4f}, accuracy {a.accuracy * 100:.2f} %",
            f"people reconstructed: {self.matched} of {total} person-frames "
            f"({100 * self.matched / max(total, 1):.1f} %), false-positive skeletons: {self.false_positives}",
        ] + (["identity of the tracks:"] + ["  " + line for line in self.identity.format().splitlines()]
             if self.identity is not None else []))


def _labels_by_frame(rec: Reconstruction) -> dict[int, dict[tuple[int, int], int]]:
    out: dict[int, dict[tuple[int, int], int]] = {}
    for f, c, d, t in rec.assignments.tolist():
        out.setdefault(f, {})[(c, d)] = t
    return out


def evaluate_scene(rec: Reconstruction, truth: Reconstruction) -> SceneReport:
    """Score a reconstruction against a synthetic scene's truth (same cameras, same detections).

    Raises
    ------
    InputError
        If the two disagree on skeleton or cameras.
    """
    if rec.skeleton.name != truth.skeleton.name:
        raise InputError(f"reconstruction uses skeleton {rec.skeleton.name}; the truth {truth.skeleton.name}")
    if tuple(rec.cameras) != tuple(truth.cameras):
        # Match by name: a reconstruction may list the cameras in another order.
        missing = set(truth.cameras) - set(rec.cameras)
        if missing:
            raise InputError(f"the reconstruction lacks cameras of the truth: {sorted(missing)}")
    cam_map = {i: truth.cameras.index(name) for i, name in enumerate(rec.cameras)}
    truth = _in_timeline_of(truth, rec, cam_map)
    frames = sorted(set(rec.frames) & set(truth.frames))
    pred_frames, true_frames = rec.by_frame(), truth.by_frame()
    pred_labels, true_labels = _labels_by_frame(rec), _labels_by_frame(truth)
    errors, scores = [], []
    for f in frames:
        _, pred = pred_frames.get(f, (None, np.zeros((0, rec.skeleton.num_joints, 3))))
        _, true = true_frames.get(f, (None, np.zeros((0, truth.skeleton.num_joints, 3))))
        errors.append(mpjpe(pred, true, gate_m=MATCH_GATE_M))
        t_lab = true_labels.get(f, {})
        p_lab = {(cam_map[c], d): t for (c, d), t in pred_labels.get(f, {}).items()}
        keys = sorted(t_lab)
        if len(keys) >= 2:
            t_arr = np.array([t_lab[k] for k in keys])
            p_arr = np.array([p_lab.get(k, -1) for k in keys])
            # -1 means "no person" in both files; metrics treat every negative label as unique.
            scores.append(association_scores(p_arr, t_arr))
    err = pool(errors) if errors else None
    assoc = pool(scores) if scores else AssociationScores()
    identity = None
    if len(frames) > 1:
        try:
            from .metrics import identity_scores

            identity = identity_scores({f: pred_frames[f] for f in frames if f in pred_frames},
                                       {f: true_frames[f] for f in frames if f in true_frames}, gate_m=MATCH_GATE_M)
        except ImportError:
            log.info("identity metrics skipped: py-motmetrics is not installed")
    return SceneReport(
        frames=len(frames),
        mpjpe_m=float(err.mpjpe_m) if err is not None else float("nan"),
        association=assoc,
        matched=int(err.num_matched) if err is not None else 0,
        missed=int(err.num_misses) if err is not None else 0,
        false_positives=int(err.num_false_positives) if err is not None else 0,
        identity=identity,
        mpjpe_result=err,
    )


def _in_timeline_of(truth: Reconstruction, rec: Reconstruction, cam_map: dict[int, int]) -> Reconstruction:
    """The truth with its 2D poses in the reconstruction's timeline: a run that applied time offsets
    (``rec.time_offsets_frames``) has camera c's own frame f at ``f + d_c``. The labels compared are
    people, so a wrong offset shows as a wrong 3D pose, not as a wrong association."""
    if rec.time_offsets_frames is None and truth.time_offsets_frames is None:
        return truth
    shift = np.zeros(len(truth.cameras))
    for i, j in cam_map.items():
        if rec.time_offsets_frames is not None:
            shift[j] += rec.time_offsets_frames[i]
    if truth.time_offsets_frames is not None:
        shift -= np.asarray(truth.time_offsets_frames, dtype=float)
    if not np.rint(shift).any():
        return truth
    a = truth.assignments.copy()
    a[:, 0] += np.rint(shift).astype(np.int64)[a[:, 1]]
    return replace(truth, assignments=a, time_offsets_frames=rec.time_offsets_frames)


@dataclass
class ShelfReport:
    """PCP with the field's protocol, and identity metrics against the actor ids when available."""

    pcp: PCPReport
    identity_all: object | None = None
    identity_annotated: object | None = None
    note: str = ""

    def format_table(self) -> str:
        parts = [self.pcp.format_table()]
        if self.identity_annotated is not None:
            parts.append("\nIdentity against the actor ids, on annotated person-frames (skeletons within 0.5 m of "
                         "no annotated person are left out: the ground truth does not annotate everyone):")
            parts.append(self.identity_annotated.format())
            parts.append("\nIdentity counting every track (unannotated people become false positives):")
            parts.append(self.identity_all.format())
        elif self.note:
            parts.append("\n" + self.note)
        return "\n".join(parts)

    def to_dict(self) -> dict:
        out = {"pcp": self.pcp.to_dict()}
        if self.identity_annotated is not None:
            out["identity_annotated"] = self.identity_annotated.to_dict()
            out["identity_all"] = self.identity_all.to_dict()
        return out


def shelf_predictions(rec: Reconstruction, head: HeadModel = HEAD_MODEL) -> dict:
    """Frame -> (track ids, (K, 14, 3) Shelf-14 joints) of every processed frame with skeletons."""
    return {f: (ids, to_shelf14(pts, rec.skeleton, head)) for f, (ids, pts) in rec.by_frame().items()}


def shelf_identity(rec: Reconstruction, truth, gate_m: float = MATCH_GATE_M, frame_offset: int = 0,
                   head: HeadModel = HEAD_MODEL, pred: dict | None = None):
    """Identity metrics of tracks against Shelf/Campus actor ids, on the 14 Shelf joints.

    Returns ``(annotated, every)``, over the frames the reconstruction processed. The ground truth does not annotate every visible person (nor
    every frame of an actor), so the first leaves out, frame by frame, the skeletons within
    ``gate_m`` of no annotated person (as the PCP protocol ignores them); ID switches and skeletons
    given the wrong identity still count. The second counts every skeleton. ``pred`` (frame ->
    (ids, Shelf-14 joints), :func:`shelf_predictions`) when the caller has it already.

    Raises
    ------
    ImportError
        Without py-motmetrics (``pip install "skeletrack[eval]"``).
    """
    from .metrics import identity_scores
    from .metrics.matching import pose_distance_matrix

    pred = shelf_predictions(rec, head) if pred is None else pred
    # Only the frames the reconstruction processed: a partial run is not charged with the others.
    processed = {int(f) for f in rec.frames}
    true = {int(f) - frame_offset: (truth.person_ids[i], truth.joints[i]) for i, f in enumerate(truth.frames)
            if int(f) - frame_offset in processed}
    annotated = {}
    for f, (ids, pts) in pred.items():
        keep = np.zeros(len(ids), dtype=bool)
        if f in true and len(ids) and len(true[f][0]):
            keep = np.any(pose_distance_matrix(pts, true[f][1]) <= gate_m, axis=1)
        annotated[f] = (ids[keep], pts[keep])
    return identity_scores(annotated, true, gate_m=gate_m), identity_scores(pred, true, gate_m=gate_m)


def evaluate_shelf(rec: Reconstruction, gt_path: str | os.PathLike, frame_offset: int = 0,
                   actors=(0, 1, 2), head: HeadModel = HEAD_MODEL) -> ShelfReport:
    """PCP of a reconstruction on Shelf/Campus with the field's protocol.

    Parameters
    ----------
    rec : Reconstruction
    gt_path : path-like
        4D Association's ``gt.txt`` or TUM's ``actorsGT.mat``.
    frame_offset : int
        Truth frame = reconstruction frame + offset (0 for gt.txt with 4D Association's detections,
        whose frames are both numbered 0..300; 300 for actorsGT.mat with those detections).
    actors : the actors averaged in the headline figures (0-based; the protocol's 1-3 by default)
    head : HeadModel
        How the Shelf head joints are made from the skeleton's face joints (the field's 'facing'
        model by default; ``HeadModel(style="axis", top_up_m=0.12)`` the alternative).
    """
    from .io.shelf import read_actors_gt_mat, read_shelf_gt

    gt_path = Path(gt_path)
    if gt_path.suffix.lower() == ".mat":
        frames = [f + frame_offset for f in rec.frames]
        truth = read_actors_gt_mat(gt_path, frames=frames)
    else:
        truth = read_shelf_gt(gt_path)
    pred = shelf_predictions(rec, head)
    preds, gts = [], []
    for i, f in enumerate(truth.frames.tolist()):
        f_rec = f - frame_offset
        if f_rec not in pred:
            continue
        preds.append(pred[f_rec][1])
        gts.append((truth.person_ids[i], truth.joints[i]))
    if not preds:
        raise InputError("no frame of the reconstruction is in the ground truth (check --frame-offset)", gt_path)
    report = ShelfReport(evaluate_pcp(preds, gts, actors=actors))
    try:
        report.identity_annotated, report.identity_all = shelf_identity(rec, truth, frame_offset=frame_offset,
                                                                        head=head, pred=pred)
    except ImportError as exc:
        report.note = f"identity metrics skipped: {exc}"
    return report


def _is_shelf_truth(path: Path) -> bool:
    if path.suffix.lower() == ".mat":
        return True
    try:
        with open(path, "rb") as fh:
            head = fh.read(64).split()
    except OSError:
        return False
    return len(head) >= 2 and head[0].isdigit() and head[1].isdigit()


def evaluate_files(reconstruction: str | os.PathLike | Reconstruction, truth: str | os.PathLike,
                   frame_offset: int = 0, head: HeadModel = HEAD_MODEL):
    """Score ``OUT.json`` (or a reconstruction already read) against a truth file; returns a report
    whose ``str`` is a readable table (a :class:`ShelfReport` for Shelf/Campus truth).

    ``head`` is the Shelf/Campus head model (:func:`evaluate_shelf`); synthetic truth ignores it."""
    from .io.reconstruction import read_reconstruction

    rec = reconstruction if isinstance(reconstruction, Reconstruction) else read_reconstruction(reconstruction)
    truth = Path(truth)
    if _is_shelf_truth(truth):
        return evaluate_shelf(rec, truth, frame_offset, head=head)
    return evaluate_scene(rec, read_reconstruction(truth))
