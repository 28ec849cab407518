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
from .costs import PoseViews, pairwise_2d2d, point_point_distance, point_ray_distance, pose_cost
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
        Cap on each joint's cost inside a pose cost (None = the paper's plain mean).
    min_skeleton_joints : int
        Skeletons with fewer triangulated joints are not reported (their poses stay unassigned).
    """

    tau_m: float = 0.1
    min_shared_joints: int = 3
    rank_joint_exponent: float = 1.0
    rank_group_exponent: float = 1.0
    check_implied: bool = True
    split_rule: bool = True
    split_identical_px: float = 2.0
    min_confidence: float = 0.0
    joint_cost_cap_m: float | None = None
    min_skeleton_joints: int = 3

    def __post_init__(self) -> None:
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
    """

    views: PoseViews
    labels: np.ndarray
    groups: dict[int, np.ndarray]
    triangulations: dict[int, GroupTriangulation]
    graph: nx.Graph
    iterations: int = 0
    rejected: int = 0
    splits: list[tuple[int, int]] = field(default_factory=list)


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
        self.members: dict[int, list[int]] = {i: [i] for i in range(n)}
        self.cams: dict[int, int] = {i: 1 << int(views.cam[i]) for i in range(n)}
        self.normal: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self.skel: dict[int, np.ndarray] = {}
        self.graph = nx.Graph()
        self.graph.add_nodes_from(range(n))
        self.d2, self.w2 = pairwise_2d2d(views, params.joint_cost_cap_m)
        self.cost = self.d2.copy()
        self.shared = self.w2.copy()
        zeros = np.zeros(n)
        self.rank = self._rank(self.cost, self.shared, zeros[:, None], zeros[None, :])
        np.fill_diagonal(self.rank, np.inf)
        self.accepted = 0
        self.rejected = 0
        self.splits: list[tuple[int, int]] = []

    # ----- Eq. 6 ---------------------------------------------------------------------------
    def _rank(self, cost, shared, nu_a, nu_b):
        p = self.p
        ok = (cost < p.tau_m) & (shared >= p.min_shared_joints)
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

    # ----- merging -------------------------------------------------------------------------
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
        self.skel.pop(other, None)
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
        if np.any(single):
            # Eq. 2: skeleton joint to the ray of the other pose's joint.
            s = roots[single]
            d[single] = np.where(v.valid[s], point_ray_distance(pts, v.centers[s][:, None, :], v.dirs[s]), np.nan)
        if not np.all(single):
            # Eq. 3: joint to joint.
            other = np.stack([self.skel[r] for r in roots[~single]])
            d[~single] = point_point_distance(pts, other)
        cost, shared = pose_cost(d, self.p.joint_cost_cap_m)
        self.cost[root, roots] = self.cost[roots, root] = cost
        self.shared[root, roots] = self.shared[roots, root] = shared
        r = self._rank(cost, shared, len(self.members[root]) - 1, sizes - 1)
        self.rank[root, roots] = self.rank[roots, root] = r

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
            if self.valid(a, b):
                self.merge(a, b)
            else:
                self.rank[a, b] = self.rank[b, a] = np.inf
                self.rejected += 1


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
              tri_params: TriangulationParams = TriangulationParams()) -> FrameAssociation:
    """Run Algorithm 1 on the poses of one frame.

    Parameters
    ----------
    rig : Rig
    skeleton : Skeleton
    views : PoseViews
        The frame's poses (``PoseViews.from_frame``).
    params : AssociationParams
    tri_params : TriangulationParams

    Returns
    -------
    FrameAssociation
    """
    state = _Groups(views, rig, skeleton, params)
    state.run()
    labels = np.arange(len(views), dtype=np.intp)
    groups = {}
    for comp in nx.connected_components(state.graph):
        members = np.array(sorted(comp), dtype=np.intp)
        labels[members] = members[0]
        groups[int(members[0])] = members
    multi = [r for r, m in groups.items() if len(set(views.cam[m].tolist())) >= 2]
    tris = dict(zip(multi, triangulate_groups(views, [groups[r] for r in multi], rig, skeleton, tri_params)))
    return FrameAssociation(views, labels, groups, tris, state.graph, state.accepted, state.rejected, state.splits)


def associate_frame(rig: Rig, skeleton: Skeleton, frame: FrameDetections,
                    params: AssociationParams = AssociationParams(),
                    tri_params: TriangulationParams = TriangulationParams()) -> FrameResult:
    """Associate and triangulate one frame: the per-frame pipeline (stages 3 and 4).

    Parameters
    ----------
    rig : Rig
        Cameras, in the order of ``frame.poses``.
    skeleton : Skeleton
        Layout of the keypoints.
    frame : FrameDetections
    params, tri_params : stage parameters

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
    assoc = associate(rig, skeleton, views, params, tri_params)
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
