"""Per-frame association of 2D poses across views (paper 3.1, Algorithm 1).

Greedy and cycle-consistent: groups of poses (one person each) are grown by always taking the
best-ranked valid pair of groups, where

- a group of one pose is represented by its rays, a larger group by its triangulated skeleton,
  so the cost of a pair is 2D-2D, 2D-3D or 3D-3D (Eq. 5, 3D terms preferred as they appear);
- a pair is valid when its cost is below ``tau_m``, when every association it implies (each pose
  of one group with each pose of the other) has a mean 2D-2D cost below ``tau_m``, and when no
  camera contributes two poses to one group, unless those two are the parts of a split pose
  (paper 3.2: they share no joint and both match a third pose of another view);
- labels are the connected components of a networkx graph whose edges are the accepted
  associations; after each one the new group is re-triangulated and its costs refreshed.

Ranking (Eq. 6; the OCR lost its exact form). skeletrack ranks a pair by

    rank = cost * (J / omega) ** alpha / (1 + nu) ** beta

with ``omega`` the joints the two share, ``J`` the skeleton's joint count and ``nu`` the number of
poses already associated with either side. ``alpha`` > 0 favours pairs that share many joints
(their cost is better supported); ``beta`` > 0 favours growing established groups, whose
3D costs are less ambiguous, over starting new ones. Defaults: alpha = 1, beta = 1
(see BENCHMARKS.md for their effect).

In a frame (:mod:`skeletrack.frame`) this is the third step, after the track guidance
(:mod:`skeletrack.guidance`) and swap correction (:mod:`skeletrack.correction`): the poses the guidance
gave a tracked person seed its group (:func:`associate_poses`), Algorithm 1 grows the groups, and
each group's views are then made to agree on left and right (:func:`agree_on_limbs`, the second
swap pass). Triangulation follows (:mod:`skeletrack.triangulation`).
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ._compat import deprecated_names, warn_moved
from . import _kernels
from .correction import CorrectionParams, SwapResult
from .costs import PoseViews
from .guidance import Guidance
from .skeleton import Skeleton

if TYPE_CHECKING:
    import networkx as nx

    from .triangulation import GroupTriangulation

__all__ = ["AssociationParams", "FrameAssociation", "associate_poses", "run_algorithm1", "agree_on_limbs",
           "limb_consensus"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class AssociationParams:
    """Parameters of the per-frame association (Algorithm 1).

    Attributes
    ----------
    tau_m : float
        The paper's validity threshold on pose costs, metres (OCR: 0.1).
    min_shared_joints : int
        Pairs sharing fewer joints are never candidates (one or two joints can match by chance).
    rank_joint_exponent, rank_group_exponent : float
        ``alpha`` and ``beta`` of the Eq. 6 ranking (module docstring).
    check_implied : bool
        Require the mean 2D-2D cost of all implied pose pairs to be below ``tau_m`` too.
    split_rule : bool
        Allow two poses of one camera in a group when they are parts of one split person (paper
        3.2); switched off, every camera contributes at most one pose per person.
    split_identical_px : float
        Joints of two same-image poses closer than this count as the same detection, not as
        a shared joint (the paper's epsilon), px.
    min_confidence : float
        Joints with a lower detector confidence are ignored.
    joint_cost_cap_m : float or None
        Cap on each joint's cost inside a pose cost (None = the paper's plain mean), metres: a few
        wrong joints (a swapped limb, a fused person's arm) cannot veto an otherwise good match.
    min_agreement : float
        A single pose joins a skeleton only when this share of their shared joints agree (Eq. 2
        distance below ``agreement_m`` to the joint or to its mirror image, so that a swapped limb
        still agrees). 0.7 follows the paper's labelling rule for fused poses: a pose belongs to a
        person when at least 70 % of its joints do. 0 switches the test off.
    agreement_m : float
        A joint farther than this from its counterpart belongs to someone else, metres.
    min_skeleton_joints : int
        Skeletons with fewer triangulated joints are not reported (their poses stay unassigned).
    adopt_orphans : bool
        After the association, offer every pose left alone to the skeletons in all its left/right
        orientations (:func:`adopt_orphans`; beyond the paper).
    guided_partner_views : int
        With track guidance, each pose a track took is compared pair by pair (swap correction's
        Eq. 7-10, Algorithm 1's 2D-2D costs) with at most this many other poses of its track,
        spread over the track's cameras (:meth:`PoseViews.only_pairs_within`; 0: all of them),
        and a pose no track took only with the tracks it is near (:func:`near_tracks`). Rigs of up
        to this many cameras plus one compare all; above, the per-frame cost grows about
        linearly with the cameras instead of as their square.
    confirm_seeds : bool
        Before two single poses start a group, look for a third view that agrees with their
        skeleton (a pose of another camera within ``tau_m``, Eq. 2). A seed that other cameras could
        confirm but none does is deferred behind every confirmed candidate (not rejected): with
        close-together cameras, rays of different people nearly meet, and such ghost pairs would
        otherwise take poses from the true groups.
    group_cost : {"rays", "points"}
        Cost between two groups that both have a skeleton. ``"points"`` is the paper's Eq. 3
        (joint to joint). ``"rays"`` measures each group's skeleton against the other group's
        rays (Eq. 2 both ways, averaged over the poses): a skeleton seen from close-together
        cameras is poorly fixed in depth, along exactly those rays, so this cost ignores the
        uncertain direction that Eq. 3 counts in full.
    """

    tau_m: float = 0.1
    min_shared_joints: int = 3
    rank_joint_exponent: float = 1.0
    rank_group_exponent: float = 1.0
    check_implied: bool = True
    split_rule: bool = True
    split_identical_px: float = 2.0
    min_confidence: float = 0.0
    joint_cost_cap_m: float | None = 0.15
    min_agreement: float = 0.7
    agreement_m: float = 0.3
    min_skeleton_joints: int = 3
    group_cost: str = "rays"
    confirm_seeds: bool = True
    adopt_orphans: bool = True
    guided_partner_views: int = 12

    def __post_init__(self) -> None:
        if self.group_cost not in ("rays", "points"):
            raise ValueError(f"group_cost must be 'rays' or 'points'; got {self.group_cost!r}")
        if not self.tau_m > 0:
            raise ValueError(f"tau_m must be > 0; got {self.tau_m}")
        if self.min_shared_joints < 1:
            raise ValueError(f"min_shared_joints must be >= 1; got {self.min_shared_joints}")
        if self.rank_joint_exponent < 0 or self.rank_group_exponent < 0:
            raise ValueError("rank exponents must be >= 0")
        if self.split_identical_px < 0:
            raise ValueError(f"split_identical_px must be >= 0; got {self.split_identical_px}")
        if not 0 <= self.min_confidence < 1.5:
            raise ValueError(f"min_confidence must be in [0, 1.5); got {self.min_confidence}")
        if self.joint_cost_cap_m is not None and not self.joint_cost_cap_m > 0:
            raise ValueError(f"joint_cost_cap_m must be > 0 or None; got {self.joint_cost_cap_m}")
        if not self.agreement_m > 0:
            raise ValueError(f"agreement_m must be > 0; got {self.agreement_m}")
        if not 0 <= self.min_agreement <= 1:
            raise ValueError(f"min_agreement must be in [0, 1]; got {self.min_agreement}")
        if self.min_skeleton_joints < 1:
            raise ValueError(f"min_skeleton_joints must be >= 1; got {self.min_skeleton_joints}")
        if self.guided_partner_views < 0:
            raise ValueError(f"guided_partner_views must be >= 0 (0: all); got {self.guided_partner_views}")


@dataclass
class FrameAssociation:
    """Result of associating one frame.

    Attributes
    ----------
    views : PoseViews
        The frame's poses, flattened over cameras (index n).
    labels : (N,) intp
        Group label of each pose (the smallest pose index of its connected component).
    groups : dict label -> (M,) intp
        Pose indices of each group.
    triangulations : dict label -> GroupTriangulation
        Skeletons of the groups seen by at least two cameras (empty until
        :func:`skeletrack.triangulation.triangulate_people`).
    graph : networkx.Graph
        Poses as nodes, accepted associations as edges.
    iterations : int
        Accepted associations.
    flipped : (N, G) bool
        Limb groups (``skeleton.limb_pairs`` order) exchanged by swap correction, net of both passes.
    """

    views: PoseViews
    labels: np.ndarray
    groups: dict[int, np.ndarray]
    triangulations: dict[int, "GroupTriangulation"]
    graph: "nx.Graph"
    iterations: int = 0
    rejected: int = 0
    flipped: np.ndarray | None = None
    swap_groups: tuple[str, ...] = ()

    @property
    def split_groups(self) -> list[int]:
        """Roots of the groups holding two poses of one camera (a split person rejoined)."""
        cam = self.views.cam
        return [r for r, m in self.groups.items() if len(set(cam[m].tolist())) < len(m)]


def associate_poses(swaps: SwapResult, guidance: Guidance, skeleton: Skeleton, num_cameras: int,
                    params: AssociationParams = AssociationParams()) -> FrameAssociation:
    """Algorithm 1 on one frame's corrected poses, the tracked people's poses seeding their groups.

    Parameters
    ----------
    swaps : SwapResult
        The poses after swap correction (:func:`skeletrack.correction.correct_swaps`).
    guidance : Guidance
        The track guidance of the frame (:func:`skeletrack.guidance.guide_from_tracks`): with
        tracked people, each camera's corrected poses are matched to them again (a corrected
        pose's costs are those of the as-detected pose against the skeletons mirrored alike), and
        each person's matched poses form a group before the greedy loop starts.
    skeleton : Skeleton
    num_cameras : int
    params : AssociationParams

    Returns
    -------
    FrameAssociation
        Labels are the connected components of the graph of accepted associations; no
        triangulations yet.
    """
    views, flipped = swaps.views, swaps.flipped
    seeds = None
    if guidance.active:
        variant = flipped.astype(np.int64) @ (1 << np.arange(flipped.shape[1], dtype=np.int64))
        matched = _kernels.guidance.match_poses(guidance.cost, guidance.shared, views.cam, variant, guidance.gate_m,
                                        params.min_shared_joints)
        seeds = _kernels.guidance.seeds_of(matched)
    graph, stats = run_algorithm1(views, num_cameras, skeleton, params, seeds)
    import networkx as nx

    labels = np.arange(len(views), dtype=np.intp)
    groups = {}
    for comp in nx.connected_components(graph):
        members = np.array(sorted(comp), dtype=np.intp)
        labels[members] = members[0]
        groups[int(members[0])] = members
    return FrameAssociation(views, labels, groups, {}, graph, stats["accepted"], stats["rejected"], flipped,
                            swaps.groups)


def run_algorithm1(views: PoseViews, num_cameras: int, skeleton: Skeleton,
                   params: AssociationParams = AssociationParams(),
                   seeds: np.ndarray | None = None) -> tuple[nx.Graph, dict[str, int]]:
    """Algorithm 1 on one frame's poses: the accepted associations as a networkx graph.

    The greedy loop runs compiled (:mod:`skeletrack._kernels.greedy`); inside it a group's skeleton is
    the least-squares intersection of its rays, kept as summed normal equations so that a merge is
    one addition and one 3x3 solve per joint. Labels are the graph's connected components.

    Parameters
    ----------
    seeds : (S, 2) int, optional
        Associations made before the loop, as pose index pairs (see :func:`guide_seeds`).

    Returns
    -------
    graph : networkx.Graph
        Poses as nodes (index n of ``views``), accepted associations as edges.
    stats : dict
        ``accepted``, ``rejected`` (invalid candidates) and ``deferred`` (unconfirmed seeds).
    """
    n = len(views)
    i, k, _, cost, shared, _ = views.pair_summary(params.joint_cost_cap_m)
    cap = np.inf if params.joint_cost_cap_m is None else float(params.joint_cost_cap_m)
    edges, stats = _kernels.greedy.algorithm1(
        cam=views.cam, num_cameras=num_cameras, centers=views.centers, dirs=views.dirs, valid=views.valid,
        conf=views.conf, uv=views.uv, flip=skeleton.flip_index, pairs_i=i, pairs_k=k, pair_costs=cost,
        pair_shared=shared, tau=params.tau_m, min_shared=params.min_shared_joints,
        alpha=params.rank_joint_exponent, beta=params.rank_group_exponent, check_implied=params.check_implied,
        split_rule=params.split_rule, eps_px=params.split_identical_px, cap=cap,
        min_agreement=params.min_agreement, agreement_m=params.agreement_m, confirm_seeds=params.confirm_seeds,
        points_mode=params.group_cost == "points", seeds=seeds)
    import networkx as nx  # on first use: its import is a fifth of the package's

    graph = nx.Graph()
    graph.add_nodes_from(range(n))
    graph.add_edges_from(edges.tolist())
    return graph, {"accepted": int(stats[0]), "rejected": int(stats[1]), "deferred": int(stats[2])}


def agree_on_limbs(assoc: FrameAssociation, skeleton: Skeleton, tau_m: float,
                   params: CorrectionParams = CorrectionParams()) -> FrameAssociation:
    """The second swap pass: every person's views made to agree on each limb pair (beyond the paper).

    :func:`limb_consensus` finds the poses to turn; they are exchanged in a copy of the views and
    in ``flipped``. Off with ``params.swaps`` or ``params.swaps_3d`` false.

    Returns
    -------
    FrameAssociation
        ``assoc`` itself when nothing changes, else a copy with the new views and flips.
    """
    if not (params.swaps and params.swaps_3d):
        return assoc
    views = assoc.views
    multi = [m for m in assoc.groups.values() if len(set(views.cam[m].tolist())) >= 2]
    again = limb_consensus(views, multi, skeleton, tau_m, params)
    if not np.any(again):
        return assoc
    views = views.copy()
    views.exchange_groups(again, skeleton.limb_pairs, assoc.swap_groups)
    return dataclasses.replace(assoc, views=views, flipped=assoc.flipped ^ again)


def limb_consensus(views: PoseViews, groups: list[np.ndarray], skeleton: Skeleton, tau_m: float,
                   params: CorrectionParams = CorrectionParams()) -> np.ndarray:
    """Which poses to turn so that each person's views agree on each limb pair (after association).

    For every person (a group of poses from three or more cameras) and limb pair (arms, legs), each
    pose may show the pair as labelled or exchanged. RANSAC over pose pairs: two poses, in one of
    their two relative orientations, triangulate the left and right joints of the pair; every other
    pose then takes the orientation that fits those joints (Eq. 2 distances) and counts as an
    inlier when it fits within ``tau_m``. The hypothesis with most inliers (then least distance)
    fixes the relative orientation of all poses. The left/right labelling itself is the one that
    exchanges fewer poses (a tie changes nothing): the detector is usually right. A pose decides
    only when both orientations can be measured (two joints or more), one fits (within ``tau_m``)
    and the other does not and is at least 1 / ``params.tau_flip_3d`` times farther: legs together,
    or a limb hidden behind the other one along the camera's rays, fit both ways and are left as
    detected. Unlike the 2D test (Eq. 7) this stays sharp when several views are swapped at once
    and with close-together cameras, whose rays nearly meet anyway. Compiled:
    :func:`skeletrack._kernels.swaps.consensus_groups`.

    Parameters
    ----------
    views : PoseViews
    groups : list of (M,) int arrays
        Pose indices of each person (from the association).
    skeleton : Skeleton
    tau_m : float
        Inlier distance, metres (the association's validity threshold).
    params : CorrectionParams

    Returns
    -------
    (N, G) bool: limb group g (``skeleton.limb_pairs`` order) of pose n is exchanged.
    """
    names = tuple(skeleton.limb_pairs)
    n = len(views)
    flipped = np.zeros((n, len(names)), dtype=bool)
    if not params.swaps_3d or n == 0:
        return flipped
    cam = views.cam.tolist()
    groups = [m for m in groups if len({cam[p] for p in m}) >= 3]
    if not groups:
        return flipped
    offsets = np.cumsum([0] + [len(m) for m in groups], dtype=np.intp)
    members = np.concatenate(groups).astype(np.intp)
    for g, name in enumerate(names):
        flipped[:, g] = _kernels.swaps.consensus_groups(
            views.centers, views.dirs, views.valid, members, offsets, skeleton.limb_pairs[name].astype(np.int64),
            float(tau_m), float(params.tau_flip_3d), int(params.consensus_poses))
    return flipped


# Moved in 0.1 (issue 14: one module per step of a frame); removed in 0.2.
__getattr__ = deprecated_names(__name__, {
    "guide_seeds": "skeletrack.guidance.guide_seeds", "guide_costs": "skeletrack.guidance.guide_costs",
    "guide_match": "skeletrack.guidance.guide_match", "near_tracks": "skeletrack.guidance.near_tracks",
    "group_observations": "skeletrack.triangulation.group_observations",
    "groups_observations": "skeletrack.triangulation.groups_observations",
    "triangulate_groups": "skeletrack.triangulation.triangulate_groups",
    "adopt_orphans": "skeletrack.triangulation.adopt_orphans",
    "frame_result": "skeletrack.frame.frame_result",
})

def associate(rig, skeleton: Skeleton, views: PoseViews, params: AssociationParams = AssociationParams(),
              tri_params=None, correction: CorrectionParams | None = None, predicted: np.ndarray | None = None,
              guide_gate_m: float = 0.1) -> FrameAssociation:
    """Deprecated (removed in 0.2): :func:`skeletrack.frame.associate_views` with a
    :class:`~skeletrack.frame.FrameParams`."""
    warn_moved("skeletrack.association.associate", "skeletrack.frame.associate_views")
    from .frame import FrameParams, associate_views

    return associate_views(rig, skeleton, views, FrameParams.of(correction, params, tri_params, guide_gate_m), predicted)


def associate_frame(rig, skeleton: Skeleton, frame, params: AssociationParams = AssociationParams(), tri_params=None,
                    correction: CorrectionParams | None = None, predicted: np.ndarray | None = None,
                    guide_gate_m: float = 0.1):
    """Deprecated (removed in 0.2): :func:`skeletrack.frame.reconstruct_frame` with a
    :class:`~skeletrack.frame.FrameParams`."""
    warn_moved("skeletrack.association.associate_frame", "skeletrack.frame.reconstruct_frame")
    from .frame import FrameParams, reconstruct_frame

    return reconstruct_frame(rig, skeleton, frame, FrameParams.of(correction, params, tri_params, guide_gate_m),
                             predicted)
