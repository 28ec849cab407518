"""Bottom-up grouping of joint candidates into people, as OpenPose parses its own output.

A bottom-up detector (OpenPose) finds, per joint type, a list of *candidates* (image peaks), and
scores every candidate pair of a limb's two joints with a part-affinity field (PAF) line integral.
This module turns those candidates and scores into per-person 2D poses with OpenPose's greedy
parse (Cao et al., "OpenPose: Realtime Multi-Person 2D Pose Estimation using Part Affinity
Fields", TPAMI 2019, section 3.5), implemented here from that description:

1. **Limb connections.** For each limb type, the candidate pairs whose score is positive and above
   ``min_paf_score`` are sorted by score, descending, and accepted greedily while neither candidate
   is already used by that limb type (each candidate is used once per limb type; a bipartite
   matching per limb, not a global one).
2. **Assembly.** The limbs are visited in OpenPose's order (a tree from the neck outwards, then the
   redundant shoulder-ear limbs, then the feet), and each accepted connection, best first:

   - extends the person owning one end with the other end, when that person has that joint free;
   - starts a new person when neither end belongs to anyone;
   - merges the two people owning the ends when they share no joint type (OpenPose's merge of
     partial people), and otherwise changes nothing.
3. **Pruning.** People with fewer than ``min_joints`` joints, or whose score (sum of their
   candidates' scores and of their connections' scores) divided by their number of joints is
   below ``min_mean_score``, are dropped. A candidate connected to nobody is not a person.

Nothing here hides the grouping's mistakes: one body split into two poses, or two bodies merged
into one, come out as such; the error-correction stage repairs them (Bridgeman et al. 2019, 3.2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

__all__ = [
    "GroupingParams",
    "BODY25_PAF_LIMBS",
    "BODY25_ASSEMBLY_ORDER",
    "group_candidate_indices",
    "group_candidates",
]

# The 26 limbs of OpenPose BODY_25 in the order of its PAF channels (the order the 4D Association
# detection files list their affinity matrices in): (joint A, joint B), BODY_25 joint indices.
BODY25_PAF_LIMBS: tuple[tuple[int, int], ...] = (
    (1, 8), (9, 10), (10, 11), (8, 9), (8, 12), (12, 13), (13, 14), (1, 2), (2, 3), (3, 4),
    (2, 17), (1, 5), (5, 6), (6, 7), (5, 18), (1, 0), (0, 15), (0, 16), (15, 17), (16, 18),
    (14, 19), (19, 20), (14, 21), (11, 22), (22, 23), (11, 24),
)

# OpenPose's assembly order of the same limbs: the body tree from the neck outwards, then the
# redundant shoulder-ear limbs (2, 17) and (5, 18), then the feet.
_BODY25_ASSEMBLY_PAIRS = (
    (1, 8), (1, 2), (1, 5), (2, 3), (3, 4), (5, 6), (6, 7), (8, 9), (9, 10), (10, 11), (8, 12),
    (12, 13), (13, 14), (1, 0), (0, 15), (15, 17), (0, 16), (16, 18), (2, 17), (5, 18),
    (14, 19), (19, 20), (14, 21), (11, 22), (22, 23), (11, 24),
)
#: Indices into :data:`BODY25_PAF_LIMBS` in OpenPose's assembly order.
BODY25_ASSEMBLY_ORDER: tuple[int, ...] = tuple(BODY25_PAF_LIMBS.index(p) for p in _BODY25_ASSEMBLY_PAIRS)


@dataclass(frozen=True)
class GroupingParams:
    """Parameters of the bottom-up grouping (OpenPose's parse).

    Attributes
    ----------
    paf_power : float
        Affinity scores are raised to this power before use. 4D Association uses 0.2 on the raw
        scores of its Shelf files (raw in [0, 1.19]); OpenPose itself uses 1. The power is monotone,
        so it never changes which connections the greedy step accepts, only what the thresholds
        below mean: with 0.2, a raw 0.05 becomes 0.55.
    min_paf_score : float
        A candidate pair is a possible connection only if its (powered) score is above this.
        OpenPose's default keeps every positive score (its own sampling test along the limb has
        already run upstream; in the Shelf files every positive raw score is >= 0.05).
    min_joints : int
        Fewest joints a person must have to be kept (OpenPose's default for BODY_25: 3).
    min_mean_score : float
        Lowest kept ``(sum of candidate scores + sum of connection scores) / number of joints``
        (OpenPose's default: 0.4).
    """

    paf_power: float = 0.2
    min_paf_score: float = 0.0
    min_joints: int = 3
    min_mean_score: float = 0.4

    def __post_init__(self) -> None:
        if not (math.isfinite(self.paf_power) and self.paf_power > 0):
            raise ValueError(f"paf_power must be a positive finite number; got {self.paf_power}")
        if not (math.isfinite(self.min_paf_score) and self.min_paf_score >= 0):
            raise ValueError(f"min_paf_score must be finite and >= 0; got {self.min_paf_score}")
        if isinstance(self.min_joints, bool) or int(self.min_joints) != self.min_joints or self.min_joints < 1:
            raise ValueError(f"min_joints must be an integer >= 1; got {self.min_joints}")
        if not (math.isfinite(self.min_mean_score) and self.min_mean_score >= 0):
            raise ValueError(f"min_mean_score must be finite and >= 0; got {self.min_mean_score}")


@dataclass(frozen=True)
class _Prepared:
    """Grouping inputs packed flat: one table of candidates and one vector of affinities."""

    table: np.ndarray  # (N, 3) every candidate, joint after joint
    offsets: np.ndarray  # (J + 1,) candidates of joint j are table[offsets[j]:offsets[j + 1]]
    flat: np.ndarray  # (S,) every affinity matrix raveled, limb after limb
    starts: np.ndarray  # (L + 1,) limb i's matrix is flat[starts[i]:starts[i + 1]]
    limbs: np.ndarray  # (L, 2) joints A, B of each limb
    rank: np.ndarray  # (L,) place of each limb in the assembly order


def _check_inputs(candidates, affinities, limbs, num_joints, order) -> _Prepared:
    """Validate the grouping inputs and pack them into flat arrays."""
    if len(candidates) != num_joints:
        raise ValueError(f"candidates must have one array per joint ({num_joints}); got {len(candidates)}")
    cands = []
    for j, c in enumerate(candidates):
        c = np.asarray(c, dtype=float)
        if c.size == 0:
            c = c.reshape(0, 3)
        if c.ndim != 2 or c.shape[1] != 3:
            raise ValueError(f"candidates[{j}] must be (n_j, 3); got {c.shape}")
        cands.append(c)
    table = np.concatenate(cands) if cands else np.zeros((0, 3))
    if not np.all(np.isfinite(table)):
        bad = sorted({j for j, c in enumerate(cands) if not np.all(np.isfinite(c))})
        raise ValueError(f"candidates{bad} have non-finite values")
    counts = [len(c) for c in cands]
    limbs = [(int(a), int(b)) for a, b in limbs]
    if len(affinities) != len(limbs):
        raise ValueError(f"affinities must have one matrix per limb ({len(limbs)}); got {len(affinities)}")
    flats = []
    for i, ((a, b), m) in enumerate(zip(limbs, affinities)):
        if not (0 <= a < num_joints and 0 <= b < num_joints) or a == b:
            raise ValueError(f"limbs[{i}] = ({a}, {b}) is not a pair of distinct joints in [0, {num_joints})")
        m = np.asarray(m, dtype=float)
        expected = (counts[a], counts[b])
        if m.shape != expected and not (m.size == 0 and 0 in expected):
            raise ValueError(f"affinities[{i}] for limb ({a}, {b}) must be {expected}; got {m.shape}")
        flats.append(m.ravel())
    flat = np.concatenate(flats) if flats else np.zeros(0)
    if np.any(np.isnan(flat)):
        raise ValueError("affinities have NaN values")
    if order is None:
        order = list(range(len(limbs)))
    else:
        order = [int(i) for i in order]
        if sorted(order) != list(range(len(limbs))):
            raise ValueError(f"order must be a permutation of range({len(limbs)}); got {order}")
    rank = np.empty(len(limbs), dtype=np.intp)
    rank[order] = np.arange(len(limbs))
    sizes = [len(f) for f in flats]
    return _Prepared(
        table=table,
        offsets=np.concatenate([[0], np.cumsum(counts)]).astype(np.intp),
        flat=flat,
        starts=np.concatenate([[0], np.cumsum(sizes)]).astype(np.intp),
        limbs=np.asarray(limbs, dtype=np.intp).reshape(-1, 2),
        rank=rank,
    )


def _connections(prep: _Prepared, params: GroupingParams):
    """Candidate pairs that may connect, in the order the parse visits them.

    Returns lists (limb, joint A, joint B, candidate A, candidate B, score), candidates as rows
    of ``prep.table``, sorted by the limb's assembly rank, then by descending score.
    """
    pos = np.flatnonzero(prep.flat > 0)
    s = prep.flat[pos]
    if params.paf_power != 1.0:
        s = s ** params.paf_power
    ok = s > params.min_paf_score
    pos, s = pos[ok], s[ok]
    limb = np.searchsorted(prep.starts, pos, side="right") - 1
    local = pos - prep.starts[limb]
    ja, jb = prep.limbs[limb, 0], prep.limbs[limb, 1]
    n_b = prep.offsets[jb + 1] - prep.offsets[jb]
    ca = prep.offsets[ja] + local // n_b
    cb = prep.offsets[jb] + local % n_b
    # Step 1 sorts each limb's pairs by score; lexsort is stable, so ties keep row-major order.
    order = np.lexsort((-s, prep.rank[limb]))
    return (limb[order].tolist(), ja[order].tolist(), jb[order].tolist(), ca[order].tolist(),
            cb[order].tolist(), s[order].tolist())


def _assemble(prep: _Prepared, params: GroupingParams) -> np.ndarray:
    """Steps 1-3 of the module docstring: (D, J) intp rows of ``prep.table``, -1 where missing."""
    num_joints = len(prep.offsets) - 1
    cand_score = prep.table[:, 2].tolist()
    owner = [-1] * len(prep.table)  # person each candidate belongs to, -1 if none
    people: list[list[int]] = []  # per person: its candidate (table row) per joint, -1 if none
    score: list[float] = []  # OpenPose's person score: candidate scores + connection scores
    count: list[int] = []
    alive: list[bool] = []
    current = -1
    used: set[int] = set()
    for limb, ja, jb, a, b, s in zip(*_connections(prep, params)):
        if limb != current:
            current, used = limb, set()
        # Step 1: greedy per limb type; a candidate is used once per limb type. The assembly of
        # an accepted connection can run at once: acceptance does not depend on it.
        if a in used or b in used:
            continue
        used.add(a)
        used.add(b)
        pa, pb = owner[a], owner[b]
        if pa < 0 and pb < 0:
            row = [-1] * num_joints
            row[ja], row[jb] = a, b
            owner[a] = owner[b] = len(people)
            people.append(row)
            score.append(cand_score[a] + cand_score[b] + s)
            count.append(2)
            alive.append(True)
        elif pb < 0:
            # A's person takes B if it has no B yet; else the connection is left unused.
            if people[pa][jb] < 0:
                people[pa][jb] = b
                owner[b] = pa
                score[pa] += cand_score[b] + s
                count[pa] += 1
        elif pa < 0:
            # In OpenPose's order only the redundant limbs (2, 17) and (5, 18) get here.
            if people[pb][ja] < 0:
                people[pb][ja] = a
                owner[a] = pb
                score[pb] += cand_score[a] + s
                count[pb] += 1
        elif pa != pb:
            keep, gone = people[pa], people[pb]
            if all(x < 0 or y < 0 for x, y in zip(keep, gone)):  # no joint type in common
                for j, n in enumerate(gone):
                    if n >= 0:
                        keep[j] = n
                        owner[n] = pa
                score[pa] += score[pb] + s
                count[pa] += count[pb]
                alive[pb] = False
    kept = [
        p for p in range(len(people))
        if alive[p] and count[p] >= params.min_joints and score[p] / count[p] >= params.min_mean_score
    ]
    if not kept:
        return np.zeros((0, num_joints), dtype=np.intp)
    return np.array([people[p] for p in kept], dtype=np.intp)


def group_candidate_indices(
    candidates: Sequence[np.ndarray],
    affinities: Sequence[np.ndarray],
    limbs: Sequence[tuple[int, int]],
    num_joints: int,
    params: GroupingParams = GroupingParams(),
    *,
    order: Sequence[int] | None = None,
) -> np.ndarray:
    """Group joint candidates into people; return which candidate each person uses.

    Same parameters and errors as :func:`group_candidates`.

    Returns
    -------
    (D, J) intp
        Index into ``candidates[j]`` of person d's joint j, -1 where the person has none. People
        are in the order the assembly started them, after pruning; two merged people take the
        place of the one that held the joining limb's joint A.
    """
    prep = _check_inputs(candidates, affinities, limbs, int(num_joints), order)
    rows = _assemble(prep, params)
    return np.where(rows >= 0, rows - prep.offsets[:-1], -1)


def group_candidates(
    candidates: Sequence[np.ndarray],
    affinities: Sequence[np.ndarray],
    limbs: Sequence[tuple[int, int]],
    num_joints: int,
    params: GroupingParams = GroupingParams(),
    *,
    order: Sequence[int] | None = None,
) -> np.ndarray:
    """Group bottom-up joint candidates into per-person 2D poses (OpenPose's greedy parse).

    See the module docstring for the algorithm.

    Parameters
    ----------
    candidates : sequence of J arrays (n_j, 3) float
        Per joint j: its candidates' x px, y px and detection score.
    affinities : sequence of L arrays (n_A, n_B) float
        Per limb: the raw affinity (PAF) score between candidate a of joint A and candidate b of
        joint B. Non-positive scores never connect.
    limbs : sequence of L (int, int)
        The (joint A, joint B) of each affinity matrix.
    num_joints : int
        J.
    params : GroupingParams
    order : sequence of int, optional
        The order to visit the limbs in during assembly (indices into ``limbs``); default their
        given order. For BODY_25 in PAF-channel order, :data:`BODY25_ASSEMBLY_ORDER` is OpenPose's.

    Returns
    -------
    (D, J, 3) float64
        Per person d: x px, y px, confidence (the candidate's score); NaN coordinates and
        confidence 0 where the person has no such joint (as
        :func:`~skeletrack.structures.check_keypoints` cleans them). Index d is the person's
        place in :func:`group_candidate_indices`.

    Raises
    ------
    ValueError
        If the arrays' shapes disagree with each other or with ``limbs``, candidates are not
        finite, affinities hold NaN, or ``order`` is not a permutation of the limbs.

    Example
    -------
    >>> cands = [np.array([[10., 10., .9]]), np.array([[10., 50., .8]]), np.array([[10., 90., .7]])]
    >>> affs = [np.array([[0.9]]), np.array([[0.8]])]
    >>> group_candidates(cands, affs, [(0, 1), (1, 2)], 3).shape
    (1, 3, 3)
    """
    prep = _check_inputs(candidates, affinities, limbs, int(num_joints), order)
    rows = _assemble(prep, params)
    # A sentinel row (NaN, NaN, 0) stands for "no candidate" (index -1).
    table = np.vstack([prep.table, [np.nan, np.nan, 0.0]])
    return table[rows]
