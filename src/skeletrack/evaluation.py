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

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import InputError
from .metrics import AssociationScores, association_scores, evaluate_pcp, mpjpe, pool
from .metrics.pcp import PCPReport
from .skeleton import to_shelf14
from .structures import Reconstruction

__all__ = ["SceneReport", "evaluate_scene", "evaluate_shelf", "evaluate_files"]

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
    """

    frames: int
    mpjpe_m: float
    association: AssociationScores
    matched: int
    missed: int
    false_positives: int
    extra: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {
            "frames": self.frames,
            "mpjpe_m": self.mpjpe_m,
            "association": self.association.to_dict(),
            "matched": self.matched,
            "missed": self.missed,
            "false_positives": self.false_positives,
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
        ])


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
    return SceneReport(
        frames=len(frames),
        mpjpe_m=float(err.mpjpe_m) if err is not None else float("nan"),
        association=assoc,
        matched=int(err.num_matched) if err is not None else 0,
        missed=int(err.num_misses) if err is not None else 0,
        false_positives=int(err.num_false_positives) if err is not None else 0,
    )


def evaluate_shelf(rec: Reconstruction, gt_path: str | os.PathLike, frame_offset: int = 0,
                   actors=(0, 1, 2)) -> PCPReport:
    """PCP of a reconstruction on Shelf/Campus with the field's protocol.

    Parameters
    ----------
    rec : Reconstruction
    gt_path : path-like
        4D Association's ``gt.txt`` or TUM's ``actorsGT.mat``.
    frame_offset : int
        Truth frame = reconstruction frame + offset (0 for gt.txt with 4D Association's detections,
        whose frames are both numbered 0..300; 300 for actorsGT.mat with those detections).
    """
    from .io.shelf import read_actors_gt_mat, read_shelf_gt

    gt_path = Path(gt_path)
    if gt_path.suffix.lower() == ".mat":
        frames = [f + frame_offset for f in rec.frames]
        truth = read_actors_gt_mat(gt_path, frames=frames)
    else:
        truth = read_shelf_gt(gt_path)
    by_frame = rec.by_frame()
    preds, gts = [], []
    for i, f in enumerate(truth.frames.tolist()):
        f_rec = f - frame_offset
        if f_rec not in by_frame:
            continue
        _, pts = by_frame[f_rec]
        preds.append(to_shelf14(pts, rec.skeleton))
        gts.append((truth.person_ids[i], truth.joints[i]))
    if not preds:
        raise InputError("no frame of the reconstruction is in the ground truth (check --frame-offset)", gt_path)
    return evaluate_pcp(preds, gts, actors=actors)


def _is_shelf_truth(path: Path) -> bool:
    if path.suffix.lower() == ".mat":
        return True
    try:
        with open(path, "rb") as fh:
            head = fh.read(64).split()
    except OSError:
        return False
    return len(head) >= 2 and head[0].isdigit() and head[1].isdigit()


def evaluate_files(reconstruction: str | os.PathLike, truth: str | os.PathLike, frame_offset: int = 0):
    """Score ``OUT.json`` against a truth file; returns a report whose ``str`` is a readable table."""
    from .io.reconstruction import read_reconstruction

    rec = read_reconstruction(reconstruction)
    truth = Path(truth)
    if _is_shelf_truth(truth):
        return evaluate_shelf(rec, truth, frame_offset)
    return evaluate_scene(rec, read_reconstruction(truth))
