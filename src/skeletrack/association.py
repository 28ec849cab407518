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
from dataclasses import dataclass, field

import networkx as nx
import numpy as np

from .camera import Rig
from .costs import (
    PoseViews,
    pairwise_2d2d,
    point_point_distance,
    point_ray_distance,
    pose_cost,
    ray_ray_distance,
)
from .correction import CorrectionParams, correct_swaps, exchange_limbs, swaps_against_skeletons
from .skeleton import Skeleton
from .structures import FrameDetections, FrameResult, JointStatus
from .triangulation import (
    GroupTriangulation,
    TriangulationParams,
    reject_bone_outliers,
    reprojection_errors,
    solve3,
    triangulate_views,
)

__all__ = ["AssociationParams", "FrameAssociation", "associate", "associate_frame", "group_observations",
           "triangulate_groups"]

log = logging.getLogger(__name__)

# Added to the rank of a deferred seed: larger than any rank a candidate can have.
_DEFERRED = 1e6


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
    splits: list[tuple[int, int]] = field(default_factory=list)
    flipped: np.ndarray | None = None


def group_observations(views: PoseViews, members, num_cameras: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Observations of one group, camera by camera.

    Split parts of one camera are merged joint by joint, keeping the more confident detection.

    Returns
    -------
    dirs : (J, C, 3) float64, unit world rays (NaN where unseen)
    w : (J, C) float64, confidences (0 where unseen)
    xy : (J, C, 2) float64, undistorted normalised coordinates
    """
    J = views.conf.shape[1]
    dirs = np.full((J, num_cameras, 3), np.nan)
    xy = np.full((J, num_cameras, 2), np.nan)
    w = np.zeros((J, num_cameras))
    for m in members:
        c = views.cam[m]
        better = views.conf[m] > w[:, c]
        dirs[better, c] = views.dirs[m][better]
        xy[better, c] = views.xy[m][better]
        w[better, c] = views.conf[m][better]
    return dirs, w, xy


class _Groups:
    """State of Algorithm 1: groups as roots, their cameras, skeletons and pair costs.

    Inside the loop a group's skeleton is the least-squares intersection of its rays, kept as
    summed normal equations so that a merge costs one addition and one 3x3 solve per joint; the
    robust triangulation (RANSAC, bone lengths) runs once on the final groups.
    """

    def __init__(self, views: PoseViews, rig: Rig, skeleton: Skeleton, params: AssociationParams):
        self.v = views
        self.rig = rig
        self.p = params
        n = len(views)
        self.n = n
        self.J = skeleton.num_joints
        self.flip = skeleton.flip_index
        self.members: dict[int, list[int]] = {i: [i] for i in range(n)}
        self.cams: dict[int, int] = {i: 1 << int(views.cam[i]) for i in range(n)}
        self.normal: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self.skel: dict[int, np.ndarray] = {}
        # Per group, the ray of each joint that only one view has seen (NaN elsewhere): Eq. 5
        # read per joint, so that a joint without a 3D point still counts, as a 2D term.
        self.lone_o: dict[int, np.ndarray] = {}
        self.lone_d: dict[int, np.ndarray] = {}
        self.graph = nx.Graph()
        self.graph.add_nodes_from(range(n))
        # Two single rays cannot tell a fused person from a swapped limb: the agreement test waits
        # for a skeleton (2D-3D and group costs).
        self.d2, self.w2, agree = pairwise_2d2d(views, params.joint_cost_cap_m)
        self.cost = self.d2.copy()
        self.shared = self.w2.copy()
        zeros = np.zeros(n)
        self.rank = self._rank(self.cost, self.shared, agree, zeros[:, None], zeros[None, :])
        np.fill_diagonal(self.rank, np.inf)
        self.accepted = 0
        self.rejected = 0
        self.deferred = 0
        self.checked: set[tuple[int, int]] = set()
        self.splits: list[tuple[int, int]] = []

    # ----- Eq. 6 ---------------------------------------------------------------------------
    def _rank(self, cost, shared, agree, nu_a, nu_b):
        p = self.p
        ok = (cost < p.tau_m) & (shared >= p.min_shared_joints) & (agree >= p.min_agreement * shared)
        with np.errstate(invalid="ignore", divide="ignore"):
            r = cost * (self.J / np.maximum(shared, 1)) ** p.rank_joint_exponent
            r = r / (1.0 + nu_a + nu_b) ** p.rank_group_exponent
        return np.where(ok, r, np.inf)

    # ----- validity ------------------------------------------------------------------------
    def _split_compatible(self, pa: int, pb: int, pool: list[int]) -> bool:
        """Paper 3.2: two poses of one image may be one person when they share no joint and
        both associate well with a third pose of another image."""
        v = self.v
        both = v.valid[pa] & v.valid[pb]
        if np.any(both):
            gap = np.linalg.norm(v.uv[pa][both] - v.uv[pb][both], axis=-1)
            if np.any(gap > self.p.split_identical_px):
                return False
        c = v.cam[pa]
        tau = self.p.tau_m
        return any(v.cam[r] != c and self.d2[pa, r] < tau and self.d2[pb, r] < tau for r in pool)

    def valid(self, a: int, b: int) -> bool:
        ma, mb = self.members[a], self.members[b]
        if self.cams[a] & self.cams[b]:
            if not self.p.split_rule:
                return False
            pool = ma + mb
            cam = self.v.cam
            for pa in ma:
                for pb in mb:
                    if cam[pa] == cam[pb] and not self._split_compatible(pa, pb, pool):
                        return False
        if self.p.check_implied and len(ma) + len(mb) > 2:
            sub = self.d2[np.ix_(ma, mb)]
            sub = sub[np.isfinite(sub)]
            if sub.size and sub.mean() >= self.p.tau_m:
                return False
        return True

    def confirmed(self, a: int, b: int) -> bool:
        """Does a third camera's pose agree with the skeleton of the single poses a and b?

        True also when no other camera has a pose to check with.
        """
        v = self.v
        others = np.flatnonzero((v.cam != v.cam[a]) & (v.cam != v.cam[b]))
        if len(others) == 0:
            return True
        Ma, ba, na = self._normal_of(a)
        Mb, bb, nb = self._normal_of(b)
        few = (na + nb) < 2
        pts = solve3(np.where(few[:, None, None], np.eye(3), Ma + Mb), ba + bb)
        pts[few] = np.nan
        d = point_ray_distance(pts, v.centers[others][:, None, :], v.dirs[others])
        d = np.where(v.valid[others], d, np.nan)
        cost, shared, _ = pose_cost(d, self.p.joint_cost_cap_m)
        return bool(np.any((cost < self.p.tau_m) & (shared >= self.p.min_shared_joints)))

    # ----- merging -------------------------------------------------------------------------
    def _lone_of(self, root: int) -> tuple[np.ndarray, np.ndarray]:
        if root not in self.lone_o:
            v = self.v
            ok = v.valid[root][:, None]
            self.lone_o[root] = np.where(ok, v.centers[root], np.nan)
            self.lone_d[root] = np.where(ok, v.dirs[root], np.nan)
        return self.lone_o[root], self.lone_d[root]

    def _normal_of(self, root: int):
        if root not in self.normal:
            M, b = self.v.normal_equations()
            self.normal[root] = (M[root], b[root], self.v.valid[root].astype(np.intp))
        return self.normal[root]

    def merge(self, a: int, b: int) -> int:
        root, other = min(a, b), max(a, b)
        self.graph.add_edge(a, b)
        # Re-issue labels: the new group is the connected component of the accepted edges.
        members = sorted(nx.node_connected_component(self.graph, root))
        self.members[root] = members
        del self.members[other]
        self.cams[root] |= self.cams.pop(other)
        if bin(self.cams[root]).count("1") < len(members):
            self.splits.append((a, b))
        Ma, ba, na = self._normal_of(root)
        Mb, bb, nb = self._normal_of(other)
        del self.normal[other]
        M, rhs, nv = Ma + Mb, ba + bb, na + nb
        self.normal[root] = (M, rhs, nv)
        few = nv < 2
        pts = solve3(np.where(few[:, None, None], np.eye(3), M), rhs)
        pts[few] = np.nan
        oa, da = self._lone_of(root)
        ob, db = self._lone_of(other)
        one = (nv == 1)[:, None]
        self.lone_o[root] = np.where(one, np.where(np.isfinite(oa), oa, ob), np.nan)
        self.lone_d[root] = np.where(one, np.where(np.isfinite(da), da, db), np.nan)
        for store in (self.lone_o, self.lone_d, self.skel):
            store.pop(other, None)
        self.skel[root] = pts
        self.rank[other, :] = self.rank[:, other] = np.inf
        self.cost[other, :] = self.cost[:, other] = np.inf
        self._refresh(root)
        self.accepted += 1
        return root

    def _refresh(self, root: int) -> None:
        """Recompute the costs of a changed group against every other group (Eq. 2, 3, 5)."""
        roots = np.fromiter((r for r in self.members if r != root), dtype=np.intp)
        if len(roots) == 0:
            return
        pts = self.skel[root]  # (J, 3)
        sizes = np.fromiter((len(self.members[r]) for r in roots), dtype=np.intp, count=len(roots))
        single = sizes == 1
        v = self.v
        d = np.empty((len(roots), self.J))
        agree = None
        if np.any(single):
            # Eq. 2: skeleton joint to the ray of the other pose's joint; Eq. 1 for the joints the
            # group has seen in one view only.
            s = roots[single]
            cs, ds_dirs = v.centers[s][:, None, :], v.dirs[s]
            ds = point_ray_distance(pts, cs, ds_dirs)
            lone_o, lone_d = self.lone_o[root], self.lone_d[root]
            lone = np.isfinite(lone_d[:, 0])
            if np.any(lone):
                ds[:, lone] = ray_ray_distance(lone_o[lone], lone_d[lone], cs, ds_dirs[:, lone])
            d[single] = np.where(v.valid[s], ds, np.nan)
            if self.p.min_agreement > 0:
                # A joint agrees when it or its mirror image is near: a swapped limb is the same
                # person, a fused person's limb is not.
                mirror = point_ray_distance(pts[self.flip], cs, ds_dirs)
                near = np.minimum(np.where(np.isfinite(ds), ds, np.inf), np.where(np.isfinite(mirror), mirror, np.inf))
                agree = np.zeros(len(roots), dtype=np.intp)
                agree[single] = (v.valid[s] & (near < self.p.agreement_m)).sum(axis=1)
        if not np.all(single):
            multi = roots[~single]
            if self.p.group_cost == "points":
                # Eq. 3: joint to joint.
                other = np.stack([self.skel[r] for r in multi])
                d[~single] = point_point_distance(pts, other)
            else:
                d[~single] = np.stack([self._ray_cost(root, r) for r in multi])
        cost, shared, _ = pose_cost(d, self.p.joint_cost_cap_m)
        if agree is None:
            agree = shared
        else:
            agree[~single] = shared[~single]
        self.cost[root, roots] = self.cost[roots, root] = cost
        self.shared[root, roots] = self.shared[roots, root] = shared
        r = self._rank(cost, shared, agree, len(self.members[root]) - 1, sizes - 1)
        self.rank[root, roots] = self.rank[roots, root] = r

    def _ray_cost(self, a: int, b: int) -> np.ndarray:
        """(J,) per-joint cost between two groups that both have skeletons.

        The skeleton of the group with more poses against the rays of the other (Eq. 2), both ways
        when they are the same size: a skeleton from few, close-together views is poorly fixed in
        depth and would be measured by that error. A joint that each group has seen in one view
        only is the distance between those two rays (Eq. 1).
        """
        v = self.v
        total = np.zeros(self.J)
        count = np.zeros(self.J)
        na, nb = len(self.members[a]), len(self.members[b])
        sides = []
        if na >= nb:
            sides.append((self.skel[a], self.members[b]))
        if nb >= na:
            sides.append((self.skel[b], self.members[a]))
        for pts, poses in sides:
            m = np.asarray(poses)
            d = point_ray_distance(pts, v.centers[m][:, None, :], v.dirs[m])
            ok = v.valid[m] & np.isfinite(d)
            total += np.where(ok, d, 0.0).sum(axis=0)
            count += ok.sum(axis=0)
        with np.errstate(invalid="ignore", divide="ignore"):
            out = np.where(count > 0, total / count, np.nan)
        both = np.isnan(out) & np.isfinite(self.lone_d[a][:, 0]) & np.isfinite(self.lone_d[b][:, 0])
        if np.any(both):
            out[both] = ray_ray_distance(self.lone_o[a][both], self.lone_d[a][both],
                                         self.lone_o[b][both], self.lone_d[b][both])
        return out

    def run(self) -> None:
        """Algorithm 1: while a valid association exists, take the best-ranked one."""
        n = self.n
        if n < 2:
            return
        flat = self.rank.reshape(-1)
        while True:
            k = int(np.argmin(flat))
            if not np.isfinite(flat[k]):
                break
            a, b = divmod(k, n)
            if not self.valid(a, b):
                self.rank[a, b] = self.rank[b, a] = np.inf
                self.rejected += 1
                continue
            if (self.p.confirm_seeds and len(self.members[a]) == 1 and len(self.members[b]) == 1
                    and (a, b) not in self.checked):
                self.checked.add((a, b))
                if not self.confirmed(a, b):
                    self.rank[a, b] = self.rank[b, a] = self.rank[a, b] + _DEFERRED
                    self.deferred += 1
                    continue
            self.merge(a, b)


def triangulate_groups(views: PoseViews, groups: list[np.ndarray], rig: Rig, skeleton: Skeleton,
                       params: TriangulationParams = TriangulationParams()) -> list[GroupTriangulation]:
    """Robust triangulation (paper 3.3) of several groups at once, batched over their joints."""
    if not groups:
        return []
    C, J = len(rig), skeleton.num_joints
    obs = [group_observations(views, g, C) for g in groups]
    dirs = np.concatenate([o[0] for o in obs])
    w = np.concatenate([o[1] for o in obs])
    tri = triangulate_views(dirs, w, rig.centers, rig.focal_px, params)
    out = []
    for i in range(len(groups)):
        sl = slice(i * J, (i + 1) * J)
        pts, st, inl = tri.points[sl], tri.status[sl], tri.inliers[sl]
        if params.reject_bones:
            pts, st = reject_bone_outliers(pts, st, skeleton, params)
            inl = inl & (st == JointStatus.OK)[:, None]
        out.append(GroupTriangulation(pts, st, inl))
    return out


def associate(rig: Rig, skeleton: Skeleton, views: PoseViews,
              params: AssociationParams = AssociationParams(),
              tri_params: TriangulationParams = TriangulationParams(),
              correction: CorrectionParams = CorrectionParams()) -> FrameAssociation:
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

    Returns
    -------
    FrameAssociation
        Its ``views`` are the corrected poses.
    """
    swap = correct_swaps(views, skeleton, len(rig), correction)
    views, flipped = swap.views, swap.flipped
    state = _Groups(views, rig, skeleton, params)
    state.run()
    labels = np.arange(len(views), dtype=np.intp)
    groups = {}
    for comp in nx.connected_components(state.graph):
        members = np.array(sorted(comp), dtype=np.intp)
        labels[members] = members[0]
        groups[int(members[0])] = members
    multi = [r for r, m in groups.items() if len(set(views.cam[m].tolist())) >= 2]
    if correction.swaps and correction.swaps_3d:
        again = swaps_against_skeletons(views, [groups[r] for r in multi], skeleton, params.tau_m, correction)
        if np.any(again):
            views = views.copy()
            for g, name in enumerate(swap.groups):
                exchange_limbs(views, np.flatnonzero(again[:, g]), skeleton.limb_pairs[name])
            flipped = flipped ^ again
    tris = dict(zip(multi, triangulate_groups(views, [groups[r] for r in multi], rig, skeleton, tri_params)))
    return FrameAssociation(views, labels, groups, tris, state.graph, state.accepted, state.rejected, state.splits,
                            flipped)


def associate_frame(rig: Rig, skeleton: Skeleton, frame: FrameDetections,
                    params: AssociationParams = AssociationParams(),
                    tri_params: TriangulationParams = TriangulationParams(),
                    correction: CorrectionParams = CorrectionParams()) -> FrameResult:
    """Associate and triangulate one frame: the per-frame pipeline (stages 3 and 4).

    Parameters
    ----------
    rig : Rig
        Cameras, in the order of ``frame.poses``.
    skeleton : Skeleton
        Layout of the keypoints.
    frame : FrameDetections
    params, tri_params, correction : stage parameters

    Returns
    -------
    FrameResult
        One skeleton per group seen by at least two cameras with at least
        ``params.min_skeleton_joints`` triangulated joints; ``labels`` maps each detection to it.

    Example
    -------
    >>> result = associate_frame(scene.rig, scene.skeleton, scene.detections[0])
    >>> result.points.shape  # (people, joints, xyz)
    (4, 25, 3)
    """
    if len(frame.poses) != len(rig):
        raise ValueError(f"frame {frame.frame} has poses for {len(frame.poses)} cameras; the rig has {len(rig)}")
    views = PoseViews.from_frame(rig, frame.poses, skeleton.num_joints, params.min_confidence)
    assoc = associate(rig, skeleton, views, params, tri_params, correction)
    return frame_result(rig, frame.frame, frame.poses, assoc, skeleton.num_joints, params.min_skeleton_joints)


def frame_result(rig: Rig, frame: int, poses, assoc: FrameAssociation, num_joints: int,
                 min_skeleton_joints: int) -> FrameResult:
    """Turn an association into the per-frame record (skeletons and per-camera labels)."""
    labels = tuple(np.full(len(p), -1, dtype=np.intp) for p in poses)
    pts, status, reproj, views = [], [], [], []
    for root in sorted(assoc.triangulations):
        tri = assoc.triangulations[root]
        if int((tri.status == JointStatus.OK).sum()) < min_skeleton_joints:
            continue
        k = len(pts)
        for m in assoc.groups[root]:
            labels[int(assoc.views.cam[m])][int(assoc.views.det[m])] = k
        pts.append(tri.points)
        status.append(tri.status)
        reproj.append(reprojection_errors(rig, tri.points, tri.inliers,
                                          group_observations(assoc.views, assoc.groups[root], len(rig))[2]))
        views.append(tri.views)
    J = num_joints
    if pts:
        return FrameResult(frame, np.stack(pts), np.stack(status).astype(np.int8), labels,
                           np.stack(reproj), np.stack(views).astype(np.int16))
    return FrameResult(frame, np.zeros((0, J, 3)), np.zeros((0, J), np.int8), labels,
                       np.zeros((0, J)), np.zeros((0, J), np.int16))
