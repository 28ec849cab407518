"""Which keypoint layout 2D poses are in, told from the poses themselves.

Two layouts have 25 keypoints, OpenPose's BODY_25 and BODY_25B, and a file does not say which it
holds. Their joints sit at different indices: keypoint 1 is the neck, between the shoulders, in
BODY_25, and the left eye, beside the nose, in BODY_25B; keypoints 15 and 16 are the eyes in one and
the ankles in the other. Read in the wrong layout, every joint carries another joint's name.

Each candidate layout predicts where some joints lie relative to others (:data:`NEAR`: an eye
beside the nose, a heel beside its ankle; :data:`BETWEEN`: the neck halfway between the
shoulders). For every pose, each layout's predictions are measured in the image, relative to the
pose's size; a pose votes for a layout when that layout's mean error is at most half the other's
(:func:`layout_votes`). Over poses sampled from the whole sequence, a layout wins when it has at
least :data:`MIN_VOTES` votes and :data:`MIN_SHARE` of them (:func:`settle_layout`); otherwise
the layout is ambiguous, which is an error, or a warning when the caller named a layout.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from ..errors import InputError
from ..skeleton import SKELETONS, Skeleton

__all__ = ["NEAR", "BETWEEN", "MIN_VOTES", "MIN_SHARE", "LayoutEvidence", "LayoutError", "layout_candidates",
           "layout_votes", "layout_evidence", "settle_layout"]

logger = logging.getLogger(__name__)

#: Joints a few centimetres apart on any body (distance <= 0.08 m on the reference body).
NEAR: tuple[tuple[str, str], ...] = (("Nose", "LEye"), ("Nose", "REye"), ("LAnkle", "LHeel"), ("RAnkle", "RHeel"))
#: Joints halfway between two others (within 0.09 m on the reference body): (joint, one side, other side).
BETWEEN: tuple[tuple[str, str, str], ...] = (("Neck", "RShoulder", "LShoulder"), ("MidHip", "RHip", "LHip"),
                                             ("UpperNeck", "RShoulder", "LShoulder"))
#: A pose votes for a layout whose mean error is at most this fraction of the other's.
VOTE_RATIO = 0.5
#: Decisive poses the winning layout needs, and its share of them.
MIN_VOTES = 3
MIN_SHARE = 0.9
#: Frames sampled, evenly over the sequence (every camera of each), in an order that spreads them
#: (:func:`_spread`); sampling stops early once this many poses have voted, all for one layout.
SAMPLE_FRAMES = 24
UNANIMOUS_VOTES = 40
#: A keypoint counts when its confidence is above this.
MIN_CONFIDENCE = 0.1
#: A pose counts when it has at least this many keypoints.
MIN_JOINTS = 6

# What each 25-point layout's keypoint 1 is, for messages.
_CUE = {"body25": "keypoint 1 between the shoulders (BODY_25's Neck)",
        "body25b": "keypoint 1 beside the nose (BODY_25B's LEye)"}


@dataclass(frozen=True)
class LayoutEvidence:
    """The votes of the poses examined.

    Attributes
    ----------
    votes : dict of str to int
        Per candidate layout name, the poses that voted for it.
    poses : int
        Poses examined.
    frames : int
        Frames they came from.
    """

    votes: dict[str, int]
    poses: int
    frames: int

    @property
    def decisive(self) -> int:
        """Poses that voted for a layout."""
        return sum(self.votes.values())

    def winner(self) -> str | None:
        """The layout with at least MIN_VOTES votes and MIN_SHARE of them, else None."""
        if not self.votes:
            return None
        name, n = max(self.votes.items(), key=lambda kv: kv[1])
        return name if n >= MIN_VOTES and n >= MIN_SHARE * self.decisive else None

    def describe(self) -> str:
        """``"280 of 284 decisive poses (of 300, 24 frames) show keypoint 1 beside the nose ..."``."""
        winner = self.winner()
        counts = ", ".join(f"{n} {name}" for name, n in sorted(self.votes.items()))
        if winner is None:
            return (f"{self.decisive} of {self.poses} poses ({self.frames} frames) are decisive: {counts or 'none'}")
        cue = _CUE.get(winner, f"the joints where {winner} puts them")
        return (f"{self.votes[winner]} of {self.decisive} decisive poses (of {self.poses}, {self.frames} frames) "
                f"show {cue}")


class LayoutError(InputError):
    """The detections contradict the layout that was asked for.

    Attributes
    ----------
    asked, found : str
        The layout asked for and the one the detections show.
    evidence : LayoutEvidence
    """

    def __init__(self, asked: str, found: str, evidence: LayoutEvidence, path: str | os.PathLike | None = None):
        self.asked, self.found, self.evidence = asked, found, evidence
        super().__init__(f"the detections are {found}, not {asked} as asked: {evidence.describe()}", path)


def layout_candidates(num_keypoints: int) -> tuple[Skeleton, ...]:
    """The layouts with that many keypoints per person, when there are several (else empty)."""
    found = tuple(s for s in SKELETONS.values() if s.num_keypoints == num_keypoints)
    return found if len(found) > 1 else ()


def _constraints(skeleton: Skeleton) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(N,) index arrays a, b, c: joint a predicted at (x_b + x_c) / 2 (c == b for NEAR pairs)."""
    rows = [(skeleton.index(a), skeleton.index(b), skeleton.index(b)) for a, b in NEAR
            if skeleton.has(a) and skeleton.has(b)]
    rows += [(skeleton.index(a), skeleton.index(b), skeleton.index(c)) for a, b, c in BETWEEN
             if skeleton.has(a) and skeleton.has(b) and skeleton.has(c)]
    a, b, c = np.array(rows, dtype=np.intp).reshape(-1, 3).T
    return a, b, c


def _mean_error(uv: np.ndarray, ok: np.ndarray, scale: np.ndarray, skeleton: Skeleton) -> np.ndarray:
    """(D,) mean of the skeleton's constraint errors over the ones each pose has, / scale; NaN if none."""
    a, b, c = _constraints(skeleton)
    have = ok[:, a] & ok[:, b] & ok[:, c]
    err = np.linalg.norm(uv[:, a] - 0.5 * (uv[:, b] + uv[:, c]), axis=-1) / scale[:, None]
    n = have.sum(axis=1)
    with np.errstate(invalid="ignore"):
        return np.where(n > 0, np.where(have, err, 0.0).sum(axis=1) / np.maximum(n, 1), np.nan)


def layout_votes(poses: np.ndarray, candidates: Sequence[Skeleton]) -> np.ndarray:
    """Which candidate layout each pose looks like.

    Parameters
    ----------
    poses : (D, K, 3) float
        x px, y px, confidence; a confidence <= MIN_CONFIDENCE, (0, 0) or NaN is a missing keypoint.
    candidates : sequence of Skeleton
        Layouts with K keypoints (two, in practice: body25 and body25b).

    Returns
    -------
    (D,) int
        The index in ``candidates`` of the layout whose predictions the pose fits at least twice
        as well as every other's (:data:`VOTE_RATIO`), or -1: too few keypoints, no prediction of
        two layouts to compare, or no clear difference.

    Example
    -------
    >>> layout_votes(np.zeros((2, 25, 3)), layout_candidates(25))
    array([-1, -1])
    """
    poses = np.asarray(poses, dtype=float)
    if poses.ndim != 3 or poses.shape[-1] != 3:
        raise ValueError(f"poses must be (D, K, 3); got shape {poses.shape}")
    uv, conf = poses[..., :2], poses[..., 2]
    ok = np.isfinite(uv).all(axis=-1) & (conf > MIN_CONFIDENCE) & np.any(uv != 0, axis=-1)
    lo = np.where(ok[..., None], uv, np.inf).min(axis=1)
    hi = np.where(ok[..., None], uv, -np.inf).max(axis=1)
    with np.errstate(invalid="ignore"):
        scale = np.linalg.norm(hi - lo, axis=-1)  # the diagonal of the pose's box
    usable = (ok.sum(axis=1) >= MIN_JOINTS) & np.isfinite(scale) & (scale > 0)
    scale = np.where(usable, scale, 1.0)
    errors = np.stack([_mean_error(uv, ok, scale, s) for s in candidates], axis=1)  # (D, L)
    usable &= ~np.isnan(errors).any(axis=1)
    order = np.argsort(np.where(usable[:, None], errors, 0.0), axis=1)
    best, second = np.take_along_axis(errors, order[:, :2], axis=1).T
    with np.errstate(invalid="ignore"):
        clear = usable & (second > 0) & (best <= VOTE_RATIO * second)
    return np.where(clear, order[:, 0], -1).astype(np.int64)


def layout_evidence(frames: Sequence[Sequence[np.ndarray]], candidates: Sequence[Skeleton]) -> LayoutEvidence:
    """The votes (:func:`layout_votes`) of every pose of some frames.

    Parameters
    ----------
    frames : sequence of sequences of (D, K, 3) arrays
        Per frame, per camera, the poses.
    candidates : sequence of Skeleton
    """
    counts = np.zeros(len(candidates), dtype=np.int64)
    examined = 0
    for per_camera in frames:
        for poses in per_camera:
            poses = np.asarray(poses, dtype=float)
            if not poses.size:
                continue
            v = layout_votes(poses, candidates)
            counts += np.bincount(v[v >= 0], minlength=len(candidates))
            examined += len(poses)
    return LayoutEvidence({s.name: int(n) for s, n in zip(candidates, counts) if n}, examined, len(frames))


def _spread(items: Sequence) -> list:
    """``items`` reordered so that every prefix is spread over them: first, last, middle, quarters..."""
    n = len(items)
    order, seen, step = [], set(), n
    while len(order) < n:
        for k in range(0, n, max(step, 1)):
            j = min(k, n - 1)
            if j not in seen:
                seen.add(j)
                order.append(j)
        if n - 1 not in seen:
            seen.add(n - 1)
            order.append(n - 1)
        step //= 2
    return [items[j] for j in order]


def settle_layout(
    load: Callable[[int], Sequence[np.ndarray]],
    frames: Sequence[int],
    skeleton: Skeleton,
    *,
    asked: bool,
    where: str | os.PathLike,
) -> Skeleton:
    """The layout of a sequence whose keypoint count fits several, from its poses.

    Parameters
    ----------
    load : callable(frame) -> sequence of (D, K, 3) arrays
        The poses of every camera in a frame.
    frames : sequence of int
        The frames available; :data:`SAMPLE_FRAMES` of them, spread evenly, are examined, fewer
        when the first :data:`UNANIMOUS_VOTES` decisive poses all agree (a frame whose files
        cannot be read is left out: its error comes when the frame is read).
    skeleton : Skeleton
        The layout asked for, or the provisional one read from the keypoint count.
    asked : bool
        Whether ``skeleton`` was asked for (by name) rather than read from the count.
    where : path-like
        The detections, for messages.

    Returns
    -------
    Skeleton
        ``skeleton`` when no other layout has its keypoint count, or the poses agree with it or do
        not tell (a WARNING when it was not asked for, or the poses disagree among themselves); the
        layout the poses show when it was not asked for.

    Raises
    ------
    LayoutError
        The poses clearly show another layout than the one asked for.
    InputError
        The layout was not asked for and the poses disagree among themselves.
    """
    candidates = layout_candidates(skeleton.num_keypoints)
    if not candidates or not frames:
        return skeleton
    pick = np.unique(np.linspace(0, len(frames) - 1, min(len(frames), SAMPLE_FRAMES)).round().astype(int))
    votes: dict[str, int] = {}
    poses = examined = 0
    for i in _spread(pick):
        try:
            one = layout_evidence([load(frames[i])], candidates)
        except InputError as exc:  # a bad file is reported when its frame is read, if it is
            logger.debug("%s: frame %d not examined for the layout: %s", where, frames[i], exc)
            continue
        for name, n in one.votes.items():
            votes[name] = votes.get(name, 0) + n
        poses, examined = poses + one.poses, examined + 1
        if len(votes) == 1 and sum(votes.values()) >= UNANIMOUS_VOTES:
            break  # enough, and not one pose against
    evidence = LayoutEvidence(votes, poses, examined)
    winner = evidence.winner()
    names = " or ".join(s.name for s in candidates)
    if winner is not None:
        if asked and winner != skeleton.name:
            raise LayoutError(skeleton.name, winner, evidence, where)
        logger.info("%s: %s (%s)", where, f"read as {winner}", evidence.describe())
        return SKELETONS[winner]
    if evidence.decisive >= MIN_VOTES:  # the poses disagree among themselves
        if not asked:
            raise InputError(f"{skeleton.num_keypoints} keypoints per person fit {names}, and the poses do not "
                             f"agree on one ({evidence.describe()}); pass the skeleton (--skeleton)", where)
        logger.warning("%s: read as %s, as asked; the poses do not confirm it (%s)", where, skeleton.name,
                       evidence.describe())
        return skeleton
    if not asked:
        logger.warning("%s: %d keypoints per person fit %s and the poses do not tell which (%s); read as %s, "
                       "OpenPose's default; pass the skeleton (--skeleton) to choose", where, skeleton.num_keypoints,
                       names, evidence.describe(), skeleton.name)
    return skeleton
