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
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import networkx as nx
import numpy as np

from ._kernels import greedy as _greedy
from ._kernels import guidance as _guidance
from ._kernels import observations as _observations
from .camera import Rig
from .costs import PoseViews
from .correction import CorrectionParams, correct_swaps, exchange_flipped, swaps_against_skeletons
from .skeleton import Skeleton
from .structures import SWAP_BITS, FrameDetections, FrameResult, JointStatus
from .triangulation import (
    GroupTriangulation,
    TriangulationParams,
    implausible_bones,
    reject_bone_outliers,
    reprojection_and_observations,
    triangulate_views,
)

__all__ = ["AssociationParams", "FrameAssociation", "associate", "associate_frame", "group_observations", "groups_observations",
           "guide_costs", "guide_match", "guide_seeds", "near_tracks", "run_algorithm1", "triangulate_groups"]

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
        Skeletons of the groups seen by at least two cameras.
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
    triangulations: dict[int, GroupTriangulation]
    graph: nx.Graph
    iterations: int = 0
    rejected: int = 0
    flipped: np.ndarray | None = None
    swap_groups: tuple[str, ...] = ()

    @property
    def split_groups(self) -> list[int]:
        """Roots of the groups holding two poses of one camera (a split person rejoined)."""
        cam = self.views.cam
        return [r for r, m in self.groups.items() if len(set(cam[m].tolist())) < len(m)]


def group_observations(views: PoseViews, members, num_cameras: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Observations of one group, camera by camera.

    Split parts of one camera are merged joint by joint, keeping the more confident detection.

    Returns
    -------
    dirs : (J, C, 3) float64, unit world rays (NaN where unseen)
    w : (J, C) float64, confidences (0 where unseen)
    xy : (J, C, 2) float64, undistorted normalised coordinates
    """
    dirs, w, xy = groups_observations(views, [members], num_cameras)
    return dirs[0], w[0], xy[0]


def groups_observations(views: PoseViews, groups, num_cameras: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`group_observations` of several groups at once: (G, J, C, 3), (G, J, C), (G, J, C, 2)."""
    sizes = np.array([len(g) for g in groups], dtype=np.intp)
    offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.intp)
    members = (np.concatenate([np.asarray(g, dtype=np.intp) for g in groups]) if len(groups)
               else np.zeros(0, np.intp))
    return _observations.gather_groups(views.cam.astype(np.intp), views.conf, views.dirs, views.xy, members, offsets,
                                     int(num_cameras))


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
    edges, stats = _greedy.algorithm1(
        cam=views.cam, num_cameras=num_cameras, centers=views.centers, dirs=views.dirs, valid=views.valid,
        conf=views.conf, uv=views.uv, flip=skeleton.flip_index, pairs_i=i, pairs_k=k, pair_costs=cost,
        pair_shared=shared, tau=params.tau_m, min_shared=params.min_shared_joints,
        alpha=params.rank_joint_exponent, beta=params.rank_group_exponent, check_implied=params.check_implied,
        split_rule=params.split_rule, eps_px=params.split_identical_px, cap=cap,
        min_agreement=params.min_agreement, agreement_m=params.agreement_m, confirm_seeds=params.confirm_seeds,
        points_mode=params.group_cost == "points", seeds=seeds)
    graph = nx.Graph()
    graph.add_nodes_from(range(n))
    graph.add_edges_from(edges.tolist())
    return graph, {"accepted": int(stats[0]), "rejected": int(stats[1]), "deferred": int(stats[2])}


def guide_seeds(views: PoseViews, predicted: np.ndarray, gate_m: float, min_shared: int = 3,
                cap_m: float | None = 0.15, orientations: np.ndarray | None = None
                ) -> tuple[np.ndarray, np.ndarray]:
    """Give tracked people their poses before the pairwise search (after Chen et al. 2020).

    Each camera's poses are matched one-to-one to the predicted skeletons by the mean Eq. 2
    distance of their joint rays to the skeleton's joints (Hungarian, per camera); a pose joins a
    skeleton when that distance is below ``gate_m`` over at least ``min_shared`` joints.

    With ``orientations`` the poses are measured against each skeleton in every left/right
    orientation of its limb groups, and count with the best, so that a pose whose limbs the
    detector swapped still finds its person before swap correction.

    Parameters
    ----------
    views : PoseViews
    predicted : (K, J, 3) float64, metres
        Tracked skeletons extrapolated to this frame.
    gate_m : float
    min_shared : int
    cap_m : float or None
        Per-joint cost cap (as in the association).
    orientations : (V, J) int, optional
        Joint permutations, ``Skeleton.limb_orientations()``; None measures the poses as detected.

    Returns
    -------
    seeds : (S, 2) int, pose index pairs to associate (the poses of one skeleton, chained)
    matched : (N,) int, the predicted skeleton each pose was given, -1 if none
    """
    if len(views) == 0 or len(predicted) == 0:
        return np.zeros((0, 2), np.int64), np.full(len(views), -1, dtype=np.intp)
    cost_all, shared_all = guide_costs(views, predicted, cap_m, orientations)
    return guide_match(views, cost_all, shared_all, None, gate_m, min_shared)


def guide_costs(views: PoseViews, predicted: np.ndarray, cap_m: float | None = 0.15,
                orientations: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The costs of :func:`guide_seeds`: every pose against every predicted skeleton in every
    orientation.

    Returns
    -------
    cost : (N, V, K) float64, metres, the capped mean Eq. 2 distance (inf where no joint is shared)
    shared : (N, V, K) int, the joints it is over
        Orientation v is the skeleton's joints permuted by ``orientations[v]`` (as predicted
        without ``orientations``: V = 1).
    """
    perms = np.arange(views.valid.shape[1])[None] if orientations is None else np.asarray(orientations)
    return _oriented_costs(views.centers, views.dirs, views.valid, predicted, perms, cap_m)


def _oriented_costs(centers, dirs, valid, skeletons, perms, cap_m):
    """Capped mean Eq. 2 distance of poses ``(centers, dirs, valid)`` (N of them) to skeletons
    (K, J, 3) with their joints permuted by each of ``perms`` (V, J): cost (N, V, K), metres, and
    shared joints (N, V, K)."""
    n, K, V = len(valid), len(skeletons), len(perms)
    variants = np.asarray(skeletons, dtype=float)[:, perms].transpose(1, 0, 2, 3).reshape(V * K, -1, 3)
    cost, shared = _guidance.skeleton_costs(centers, dirs, valid, np.ascontiguousarray(variants),
                                              np.inf if cap_m is None else float(cap_m))
    return cost.reshape(n, V, K), shared.reshape(n, V, K)


def guide_match(views: PoseViews, cost_all: np.ndarray, shared_all: np.ndarray, variant: np.ndarray | None,
                gate_m: float, min_shared: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """The matching of :func:`guide_seeds` on costs from :func:`guide_costs`.

    Parameters
    ----------
    variant : (N,) int, optional
        The orientation (row of :func:`guide_costs`'s ``orientations``) each pose is measured in:
        a pose whose limb groups were exchanged faces the skeleton permuted alike (with
        ``Skeleton.limb_orientations``, bit g of the row for group g); None for each pose's best.

    Returns
    -------
    seeds, matched : as :func:`guide_seeds`
    """
    matched = _guidance.match_poses(cost_all, shared_all, views.cam, variant, gate_m, min_shared)
    return _guidance.seeds_of(matched), matched


def near_tracks(cost_all: np.ndarray, shared_all: np.ndarray, params: AssociationParams) -> np.ndarray:
    """(N, K) bool: which predicted skeletons each pose could belong to, from :func:`guide_costs`.

    Near means a capped mean Eq. 2 distance, in the pose's best orientation over at least
    ``min_shared_joints`` joints, below ``tau_m``: what Algorithm 1 asks of a pose joining a group,
    here against the prediction instead of the frame's skeleton.
    """
    gate = float(params.tau_m)
    if cost_all.size == 0:
        return np.zeros(cost_all.shape[::2], dtype=bool)
    best = np.argmin(cost_all, axis=1)[:, None]
    cost = np.take_along_axis(cost_all, best, axis=1)[:, 0]
    shared = np.take_along_axis(shared_all, best, axis=1)[:, 0]
    return (cost < gate) & (shared >= params.min_shared_joints)


def triangulate_groups(views: PoseViews, groups: list[np.ndarray], rig: Rig, skeleton: Skeleton,
                       params: TriangulationParams = TriangulationParams()) -> list[GroupTriangulation]:
    """Robust triangulation (paper 3.3) of several groups at once, batched over their joints."""
    if not groups:
        return []
    C, J = len(rig), skeleton.num_joints
    dirs, w, _ = groups_observations(views, groups, C)
    tri = triangulate_views(dirs.reshape(-1, C, 3), w.reshape(-1, C), rig.centers, rig.focal_px, params)
    G = len(groups)
    points, status, inliers = tri.points.reshape(G, J, 3), tri.status.reshape(G, J), tri.inliers.reshape(G, J, C)
    check = implausible_bones(points, skeleton, params) if params.reject_bones else np.zeros(G, dtype=bool)
    out = []
    for i in range(G):
        pts, st, inl = points[i], status[i], inliers[i]
        if check[i]:
            pts, st = reject_bone_outliers(pts, st, skeleton, params)
            inl = inl & (st == JointStatus.OK)[:, None]
        out.append(GroupTriangulation(pts, st, inl))
    return out


def associate(rig: Rig, skeleton: Skeleton, views: PoseViews,
              params: AssociationParams = AssociationParams(),
              tri_params: TriangulationParams = TriangulationParams(),
              correction: CorrectionParams = CorrectionParams(),
              predicted: np.ndarray | None = None, guide_gate_m: float = 0.1) -> FrameAssociation:
    """Correct swaps, run Algorithm 1 and triangulate the groups of one frame.

    Parameters
    ----------
    rig : Rig
    skeleton : Skeleton
    views : PoseViews
        The frame's poses (``PoseViews.from_frame``); not modified.
    params : AssociationParams
    tri_params : TriangulationParams
    correction : CorrectionParams
        Swap correction before (Eq. 7-10) and after (against the skeletons) the association.
    predicted : (K, J, 3) float64, optional
        Tracked skeletons extrapolated to this frame: each takes its matching poses first
        (:func:`guide_seeds`, after swap correction); pairs of poses that match two different
        skeletons are not compared at all (:meth:`PoseViews.only_pairs_within`); then Algorithm 1
        runs as usual.
    guide_gate_m : float
        Gate of that matching, metres.

    Returns
    -------
    FrameAssociation
        Its ``views`` are the corrected poses.
    """
    guided = predicted is not None and len(predicted) > 0
    if guided:
        # A first match, in any left/right orientation, only tells which poses are whose: pairs
        # of poses of two different tracked people are then never compared (neither for swaps
        # nor by Algorithm 1), which is most pairs of a crowd.
        cost_all, shared_all = guide_costs(views, predicted, params.joint_cost_cap_m, skeleton.limb_orientations())
        _, owner = guide_match(views, cost_all, shared_all, None, guide_gate_m, params.min_shared_joints)
        views = views.only_pairs_within(owner, params.guided_partner_views,
                                        near_tracks(cost_all, shared_all, params))
    swap = correct_swaps(views, skeleton, len(rig), correction, params.joint_cost_cap_m)
    views, flipped = swap.views, swap.flipped
    seeds = None
    if guided:  # the seeds: the match again, on the corrected poses (a corrected pose's costs are
        # those of the as-detected pose against the skeletons mirrored alike)
        variant = flipped.astype(np.int64) @ (1 << np.arange(flipped.shape[1], dtype=np.int64))
        seeds, _ = guide_match(views, cost_all, shared_all, variant, guide_gate_m, params.min_shared_joints)
    graph, stats = run_algorithm1(views, len(rig), skeleton, params, seeds)
    labels = np.arange(len(views), dtype=np.intp)
    groups = {}
    for comp in nx.connected_components(graph):
        members = np.array(sorted(comp), dtype=np.intp)
        labels[members] = members[0]
        groups[int(members[0])] = members
    multi = [r for r, m in groups.items() if len(set(views.cam[m].tolist())) >= 2]
    if correction.swaps and correction.swaps_3d:
        again = swaps_against_skeletons(views, [groups[r] for r in multi], skeleton, params.tau_m, correction)
        if np.any(again):
            views = views.copy()
            exchange_flipped(views, again, skeleton, swap.groups)
            flipped = flipped ^ again
    tris = dict(zip(multi, triangulate_groups(views, [groups[r] for r in multi], rig, skeleton, tri_params)))
    if params.adopt_orphans and tris:
        adopted, turn = adopt_orphans(views, groups, tris, skeleton, params, swap.groups if correction.swaps else ())
        if adopted:
            if np.any(turn):
                views = views.copy()
                exchange_flipped(views, turn, skeleton, swap.groups)
                flipped = flipped ^ turn
            changed = sorted({root for _, root in adopted})
            for pose, root in adopted:
                graph.add_edge(int(groups[root][0]), int(pose))
                del groups[int(pose)]
                groups[root] = np.sort(np.append(groups[root], pose))
                labels[pose] = root
            tris.update(zip(changed, triangulate_groups(views, [groups[r] for r in changed], rig, skeleton, tri_params)))
    return FrameAssociation(views, labels, groups, tris, graph, stats["accepted"], stats["rejected"], flipped,
                            swap.groups)


def adopt_orphans(views: PoseViews, groups: dict[int, np.ndarray], tris: dict[int, GroupTriangulation],
                  skeleton: Skeleton, params: AssociationParams, swap_groups: tuple[str, ...] = ()
                  ) -> tuple[list[tuple[int, int]], np.ndarray]:
    """Offer the poses left alone by Algorithm 1 to the skeletons, in every left/right orientation.

    A pose whose limbs are all swapped (a mirror image: arms and legs) costs just above ``tau_m``
    against its own person and never joins it, so no swap check can see it. Here every single
    pose is measured against every skeleton whose group lacks its camera (Eq. 2, capped mean over
    at least ``min_shared_joints`` joints), as detected and with each combination of its limb
    pairs exchanged, and joins the best skeleton below ``tau_m`` (one pose per camera and
    skeleton, best pairs first). Beyond the paper.

    Returns
    -------
    adopted : list of (pose, group root)
    turn : (N, G) bool, limb groups to exchange in the adopted poses (``swap_groups`` order)
    """
    n = len(views)
    turn = np.zeros((n, len(swap_groups)), dtype=bool)
    single = [int(m[0]) for m in groups.values() if len(m) == 1]
    roots = [r for r in tris if np.isfinite(tris[r].points[:, 0]).sum() >= params.min_skeleton_joints]
    if not single or not roots:
        return [], turn
    # Orientations: as detected, then every combination of exchanged limb groups (bit g: group g).
    perms = skeleton.limb_orientations(swap_groups)
    S = np.stack([tris[r].points for r in roots])  # (R, J, 3)
    sp = np.asarray(single)
    # In orientation o the pose's joint perm[j] faces the skeleton's joint j: measure the poses as
    # detected against the skeletons with their joints permuted alike (perm is its own inverse).
    cost_all, shared_all = _oriented_costs(views.centers[sp], views.dirs[sp], views.valid[sp], S, perms,
                                           params.joint_cost_cap_m)  # (S, O, R)
    cand = []
    ok = (cost_all < params.tau_m) & (shared_all >= params.min_shared_joints)
    for i, o, k in zip(*np.nonzero(ok)):
        cand.append((float(cost_all[i, o, k]), int(o), int(sp[i]), roots[k]))
    cand.sort()
    taken: set[tuple[int, int]] = set()
    done: set[int] = set()
    adopted = []
    cams = {r: set(views.cam[groups[r]].tolist()) for r in roots}
    for cost, o, pose, root in cand:
        c = int(views.cam[pose])
        if pose in done or c in cams[root] or (root, c) in taken:
            continue
        done.add(pose)
        taken.add((root, c))
        adopted.append((pose, root))
        turn[pose] = [(o >> g) & 1 for g in range(len(swap_groups))]
    return adopted, turn



def associate_frame(rig: Rig, skeleton: Skeleton, frame: FrameDetections,
                    params: AssociationParams = AssociationParams(),
                    tri_params: TriangulationParams = TriangulationParams(),
                    correction: CorrectionParams = CorrectionParams(),
                    predicted: np.ndarray | None = None, guide_gate_m: float = 0.1) -> FrameResult:
    """Associate and triangulate one frame: the per-frame pipeline (stages 3 and 4).

    Parameters
    ----------
    rig : Rig
        Cameras, in the order of ``frame.poses``.
    skeleton : Skeleton
        Layout of the keypoints.
    frame : FrameDetections
    params, tri_params, correction : stage parameters
    predicted, guide_gate_m : optional track guidance (see :func:`associate`)

    Returns
    -------
    FrameResult
        One skeleton per group seen by at least two cameras with at least
        ``params.min_skeleton_joints`` triangulated joints; ``labels`` maps each detection to it.

    Raises
    ------
    ValueError
        ``frame.poses`` does not hold one (D, J, 3) array per camera (the message names the frame
        and the camera); the values are not checked (see :func:`skeletrack.structures.check_keypoints`).

    Example
    -------
    >>> result = associate_frame(scene.rig, scene.skeleton, scene.detections[0])
    >>> result.points.shape  # (people, joints, xyz)
    (4, 25, 3)
    """
    if len(frame.poses) != len(rig):
        raise ValueError(f"frame {frame.frame} has poses for {len(frame.poses)} cameras; the rig has {len(rig)}")
    views = PoseViews.from_frame(rig, frame.poses, skeleton.num_joints, params.min_confidence,
                                 what=f"frame {frame.frame} poses")
    assoc = associate(rig, skeleton, views, params, tri_params, correction, predicted, guide_gate_m)
    return frame_result(rig, frame.frame, frame.poses, assoc, skeleton.num_joints, params.min_skeleton_joints)


def frame_result(rig: Rig, frame: int, poses, assoc: FrameAssociation, num_joints: int,
                 min_skeleton_joints: int) -> FrameResult:
    """Turn an association into the per-frame record (skeletons and per-camera labels)."""
    labels = tuple(np.full(len(p), -1, dtype=np.intp) for p in poses)
    swapped = tuple(np.zeros(len(p), dtype=np.uint8) for p in poses)
    v = assoc.views
    if assoc.flipped is not None and assoc.flipped.size:
        bits = np.array([SWAP_BITS.get(g, 0) for g in assoc.swap_groups], dtype=np.uint8)
        masks = (assoc.flipped.astype(np.uint8) * bits).sum(axis=1).astype(np.uint8)
        for n in np.flatnonzero(masks):
            swapped[int(v.cam[n])][int(v.det[n])] = masks[n]
    kept = [root for root in sorted(assoc.triangulations)
            if np.count_nonzero(assoc.triangulations[root].status == JointStatus.OK) >= min_skeleton_joints]
    J, C = num_joints, len(rig)
    if kept:
        _, w, xy = groups_observations(v, [assoc.groups[root] for root in kept], C)
        for k, root in enumerate(kept):
            for m in assoc.groups[root]:
                labels[int(v.cam[m])][int(v.det[m])] = k
        tris = [assoc.triangulations[root] for root in kept]
        pts = np.stack([t.points for t in tris])
        inliers = np.stack([t.inliers for t in tris])
        reproj, obs_px = reprojection_and_observations(rig, pts, inliers, xy)  # obs_px: undistorted pixels
        return FrameResult(frame, pts, np.stack([t.status for t in tris]).astype(np.int8), labels,
                           reproj, inliers.sum(axis=-1).astype(np.int16),
                           swapped, obs_px.astype(np.float32), w.astype(np.float32))
    return FrameResult(frame, np.zeros((0, J, 3)), np.zeros((0, J), np.int8), labels,
                       np.zeros((0, J)), np.zeros((0, J), np.int16), swapped,
                       np.zeros((0, J, C, 2), np.float32), np.zeros((0, J, C), np.float32))
