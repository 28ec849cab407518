"""Evaluation: association accuracy, MPJPE and PCP (pure functions over arrays, metres).

- :mod:`~skeletrack.metrics.association`: the paper's Table 1, pairwise agreement of a frame's
  cross-view association with the truth (accuracy, precision, recall, F1 and the raw counts).
- :mod:`~skeletrack.metrics.matching`: one-to-one matching of 3D skeletons (Hungarian, optional gate)
  and the mean per-joint position error, with false positives and misses.
- :mod:`~skeletrack.metrics.pcp`: percentage of correct parts on Shelf/Campus with the field's
  protocol (actors 1-3 averaged, actor 4 apart), average and strict, plus MPJPE and false positives.

Per-frame records add up: ``pool(records)`` (or ``sum(records)``) gives sequence rates from summed
counts.

- :mod:`~skeletrack.metrics.identity`: identity metrics of 3D tracks (ID switches as in the paper's
  Table 4, IDF1, MOTA, fragmentations) computed by py-motmetrics (``pip install "skeletrack[eval]"``).
"""

from ._util import pool
from .association import AssociationScores, association_scores, same_person_matrix, true_pose_labels
from .matching import MPJPEResult, SkeletonMatching, joint_errors, match_skeletons, mpjpe, pose_distance_matrix
from .pcp import MID_HIP, PART_JOINTS, PART_NAMES, PartScores, PCPReport, evaluate_pcp, pcp_parts

__all__ = [
    "pool",
    "AssociationScores",
    "association_scores",
    "same_person_matrix",
    "true_pose_labels",
    "SkeletonMatching",
    "MPJPEResult",
    "joint_errors",
    "pose_distance_matrix",
    "match_skeletons",
    "mpjpe",
    "PART_NAMES",
    "PART_JOINTS",
    "MID_HIP",
    "PartScores",
    "pcp_parts",
    "PCPReport",
    "evaluate_pcp",
]

# Identity metrics (MOTA, IDF1, ID switches); py-motmetrics is imported only when they are called.
from .identity import (
    DISTANCES,
    IdentityScores,
    hip_indices,
    identity_scores,
    identity_scores_from_reconstructions,
)

__all__ += ["DISTANCES", "IdentityScores", "hip_indices", "identity_scores",
            "identity_scores_from_reconstructions"]
