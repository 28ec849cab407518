"""Ground truth of a synthetic scene: 3D people, and where every 2D keypoint came from.

Provenance is recorded per keypoint, so that every derived quantity (labels, errors, true pixel
positions) can be checked: keypoint ``(d, j)`` of camera ``c`` shows joint ``joint_source[d, j]``
of person ``owner[d, j]`` (both -1 for a missing joint or a false positive). A left/right swap
shows as ``joint_source[d, j] != j``, a fusion as an ``owner`` other than the pose's ``source``.

Label convention (as :mod:`skeletrack.metrics`): a label ``>= 0`` is a person id, stable over the
sequence; a negative label is unique within its frame (``-1, -2, ...`` across all cameras of the
frame), so two poses of a frame are one person exactly when their labels are equal and ``>= 0``
(equal negative labels never occur in a frame). Labels follow the paper's rule: a pose gets a
person's id when at least 70 % of its detected joints belong to that person.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntFlag
from typing import Iterator

import numpy as np

from ..camera import Rig

__all__ = ["ErrorFlag", "CameraTruth", "FrameTruth", "SceneTruth", "majority_labels"]


class ErrorFlag(IntFlag):
    """Detector errors injected into a pose, as bits of ``CameraTruth.errors``.

    ``SWAP_ARMS | SWAP_LEGS`` is a swap of both limb pairs. ``SPLIT`` marks both parts of a split
    person (linked by ``split_partner``); ``SHARED_JOINT`` the part that repeats the cut joint at
    identical coordinates. ``FUSED`` marks a pose holding joints of another person (``fused_with``),
    ``DONOR`` a pose that lost joints to such a pose. ``GHOST`` is a small false positive.
    """

    NONE = 0
    SWAP_ARMS = 1
    SWAP_LEGS = 2
    SPLIT = 4
    SHARED_JOINT = 8
    FUSED = 16
    DONOR = 32
    FALSE_POSITIVE = 64
    GHOST = 128


def majority_labels(owner: np.ndarray, min_share: float = 0.7) -> np.ndarray:
    """The paper's labelling rule (3.2): a pose's person is the owner of >= ``min_share`` of its joints.

    Parameters
    ----------
    owner : (D, J) int
        Person id of each keypoint's joint, -1 where the pose has no joint or it is on nobody.
    min_share : float in (0.5, 1]

    Returns
    -------
    (D,) int64: the person id, or -1 where no person owns ``min_share`` of the present joints
    (the caller replaces -1 by unique negative labels).

    Example
    -------
    >>> majority_labels(np.array([[3] * 7 + [5] * 3, [3] * 6 + [5] * 4]))
    array([ 3, -1])
    """
    if not 0.5 < float(min_share) <= 1.0:
        raise ValueError(f"min_share must be in (0.5, 1]; got {min_share!r}")
    owner = np.asarray(owner)
    if owner.ndim != 2:
        raise ValueError(f"owner must be (D, J) ints; got shape {owner.shape}")
    out = np.full(owner.shape[0], -1, dtype=np.int64)
    present = owner >= 0
    if owner.shape[0] == 0 or not present.any():
        return out
    ids = np.unique(owner[present])
    counts = (owner[:, :, None] == ids[None, None, :]).sum(axis=1)  # (D, n_ids)
    best = counts.argmax(axis=1)
    n_present = present.sum(axis=1)
    # Tolerance so that 7 of 10 joints meets 0.7 despite rounding.
    ok = (n_present > 0) & (counts[np.arange(len(out)), best] >= min_share * n_present - 1e-9)
    out[ok] = ids[best[ok]]
    return out


@dataclass(frozen=True, eq=False)
class CameraTruth:
    """Truth of one camera's poses at one frame; row d is detection d of ``FrameDetections.poses[c]``.

    Attributes
    ----------
    labels : (D,) int64
        True label (see the module's convention).
    source : (D,) int64
        The person the pose was generated from (its main person); -1 for false positives.
    owner : (D, J) int64
        Person whose joint each keypoint shows; -1 where missing or on nobody.
    joint_source : (D, J) int64
        Which joint of ``owner`` each keypoint shows (``!= j`` after a swap); -1 where missing.
    errors : (D,) uint16
        :class:`ErrorFlag` bits.
    split_partner : (D,) int64
        Row of the other part of a split pose in this camera, -1 otherwise.
    fused_with : (D,) int64
        Person who gave joints to a ``FUSED`` pose, -1 otherwise.
    uv_true : (D, J, 2) float64, px
        Noise-free (distorted) projection of the joint each keypoint shows; NaN where missing.
    """

    labels: np.ndarray
    source: np.ndarray
    owner: np.ndarray
    joint_source: np.ndarray
    errors: np.ndarray
    split_partner: np.ndarray
    fused_with: np.ndarray
    uv_true: np.ndarray

    def __len__(self) -> int:
        return int(self.labels.shape[0])

    def has(self, flag: ErrorFlag) -> np.ndarray:
        """(D,) bool: poses carrying any bit of ``flag``."""
        return (self.errors & int(flag)) != 0


@dataclass(frozen=True, eq=False)
class FrameTruth:
    """Truth of one frame.

    Attributes
    ----------
    frame : int
    points : (P, J, 3) float64, metres: every person's joints (all present).
    person_ids : (P,) int64, in the order of ``points``.
    cameras : tuple of CameraTruth, in rig order.
    in_view : (C, P, J) bool
        The joint projects inside camera c's image, in front of it.
    occluded : (C, P, J) bool
        The joint is covered by a nearer body part in camera c (before the detector's coin flip
        that hides it or not).
    detected : (C, P) bool
        The person produced a pose in camera c (before splits, fusions and false positives).
    height_px : (C, P) float64, px
        Apparent standing height of the person in camera c (NaN behind it).
    """

    frame: int
    points: np.ndarray
    person_ids: np.ndarray
    cameras: tuple[CameraTruth, ...]
    in_view: np.ndarray
    occluded: np.ndarray
    detected: np.ndarray
    height_px: np.ndarray

    @property
    def labels(self) -> tuple[np.ndarray, ...]:
        """Per camera, (D_c,) int64 true labels."""
        return tuple(c.labels for c in self.cameras)

    @property
    def flat_labels(self) -> np.ndarray:
        """(N,) int64: the labels of all the frame's poses, camera after camera (:meth:`pose_index`)."""
        if not self.cameras:
            return np.zeros(0, dtype=np.int64)
        return np.concatenate(self.labels)

    def pose_index(self) -> np.ndarray:
        """(N, 2) int64: (camera, detection) of each entry of :attr:`flat_labels`."""
        rows = [np.stack([np.full(len(c), i), np.arange(len(c))], axis=1) for i, c in enumerate(self.cameras)]
        return np.concatenate(rows).astype(np.int64) if rows else np.zeros((0, 2), np.int64)

    def same_person(self) -> np.ndarray:
        """(N, N) bool over :attr:`flat_labels`: True where two poses show one person (diagonal False)."""
        lab = self.flat_labels
        same = (lab[:, None] == lab[None, :]) & (lab[:, None] >= 0)
        np.fill_diagonal(same, False)
        return same


@dataclass(frozen=True, eq=False)
class SceneTruth:
    """Truth of a whole scene.

    Attributes
    ----------
    frames : (T,) int64, frame numbers.
    person_ids : (P,) int64.
    points : (T, P, J, 3) float64, metres: tracks of every person (``points[:, p]``).
    heights_m : (P,) float64, standing heights.
    bone_lengths_m : (P, B) float64, metres: each person's constant bone lengths (skeleton.bones order).
    heading_rad, speed_mps : (T, P) float64: facing direction (counter-clockwise from +x), ground speed.
    activity : (T, P) int8: 0 standing, 1 walking, 2 running.
    per_frame : tuple of FrameTruth, one per frame in order.
    rig : Rig or None
        The exact cameras (the scene's ``rig`` is the given one, perturbed when the rig
        parameters ask for calibration error).
    time_offsets_frames : (C,) float64 or None
        Per camera, the true offset d: its frame f shows the first camera's frame ``f + d``.
    """

    frames: np.ndarray
    person_ids: np.ndarray
    points: np.ndarray
    heights_m: np.ndarray
    bone_lengths_m: np.ndarray
    heading_rad: np.ndarray
    speed_mps: np.ndarray
    activity: np.ndarray
    per_frame: tuple[FrameTruth, ...]
    rig: Rig | None = None
    time_offsets_frames: np.ndarray | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "_by_frame", {int(f): i for i, f in enumerate(self.frames)})

    def __len__(self) -> int:
        return len(self.per_frame)

    def __iter__(self) -> Iterator[FrameTruth]:
        return iter(self.per_frame)

    def __getitem__(self, frame: int) -> FrameTruth:
        """The truth of a frame by its frame number."""
        try:
            return self.per_frame[self._by_frame[int(frame)]]  # type: ignore[attr-defined]
        except KeyError:
            span = f"{int(self.frames[0])}..{int(self.frames[-1])}" if len(self.frames) else "none"
            raise KeyError(f"no frame {frame}; frames are {span}") from None

    def error_counts(self) -> dict[str, int]:
        """Numbers of poses and of injected errors over the scene (for ablations).

        Keys: ``poses`` (all), ``true_poses`` (not false positives), ``swap_arms``, ``swap_legs``,
        ``swap_both`` (each person's pose counted once, under one key; the two parts of a split
        count as one pose with the swaps of both), ``split_pairs``, ``shared_joint``,
        ``fused``, ``fused_unlabelled`` (fused poses without a 70 % majority), ``false_positives``,
        ``ghosts``, ``missed`` (person-camera-frames with a joint in view but no pose).
        """
        out = dict.fromkeys(("poses", "true_poses", "swap_arms", "swap_legs", "swap_both", "split_pairs",
                             "shared_joint", "fused", "fused_unlabelled", "false_positives", "ghosts",
                             "missed"), 0)
        for ft in self.per_frame:
            for ct in ft.cameras:
                e = ct.errors
                # A split pair is one detected person: count its swaps once, from both parts.
                second = (ct.split_partner >= 0) & (ct.split_partner < np.arange(len(e)))
                whole = e.copy()
                first = np.flatnonzero((ct.split_partner >= 0) & ~second)
                whole[first] |= e[ct.split_partner[first]]
                swap = np.where(second, 0, whole)
                arms = (swap & ErrorFlag.SWAP_ARMS) != 0
                legs = (swap & ErrorFlag.SWAP_LEGS) != 0
                fp = (e & ErrorFlag.FALSE_POSITIVE) != 0
                fused = (e & ErrorFlag.FUSED) != 0
                out["poses"] += len(e)
                out["true_poses"] += int((~fp).sum())
                out["swap_arms"] += int((arms & ~legs).sum())
                out["swap_legs"] += int((legs & ~arms).sum())
                out["swap_both"] += int((arms & legs).sum())
                out["split_pairs"] += int(((e & ErrorFlag.SPLIT) != 0).sum()) // 2
                out["shared_joint"] += int(((e & ErrorFlag.SHARED_JOINT) != 0).sum())
                out["fused"] += int(fused.sum())
                out["fused_unlabelled"] += int((fused & (ct.labels < 0)).sum())
                out["false_positives"] += int(fp.sum())
                out["ghosts"] += int(((e & ErrorFlag.GHOST) != 0).sum())
            out["missed"] += int((ft.in_view.any(axis=2) & ~ft.detected).sum())
        return out
