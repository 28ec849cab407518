"""Robust triangulation of associated 2D joints (paper 3.3, Eq. 11): the "plain triangulation".

Every joint of a person is solved independently: a confidence-weighted linear triangulation
(DLT, solved as 3x3 normal equations in closed form, batched over joints) reweighted so that it
minimises the reprojection error in pixels, wrapped in RANSAC over views, followed by the paper's
rejection of joints whose bone lengths are implausible. Failures are statuses with NaN, never
exceptions (:class:`~skeletrack.structures.JointStatus`).

Observations are given in undistorted normalised image coordinates (``Camera.normalize``), so that
every camera is a plain ``[R | t]`` here.

In a frame (:mod:`skeletrack.frame`) this is the last step: every group the association formed is
triangulated (:func:`triangulate_people`), the poses left alone are offered to the skeletons in
every left/right orientation and the groups they join triangulated again (:func:`adopt_lone_poses`),
and the skeletons with enough joints are reported with the observations behind them
(:func:`measured_skeletons`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import lru_cache
from itertools import combinations

import numpy as np

from . import _kernels
from .association import AssociationParams, FrameAssociation
from .camera import Rig
from .costs import PoseViews
from .skeleton import Skeleton
from .structures import JointStatus

__all__ = [
    "TriangulationParams",
    "GroupTriangulation",
    "solve3",
    "triangulate_rays",
    "triangulate_views",
    "view_pairs",
    "reject_bone_outliers",
    "triangulate_poses",
    "reprojection_and_observations",
    "group_observations",
    "groups_observations",
    "triangulate_groups",
    "triangulate_people",
    "adopt_orphans",
    "adopt_lone_poses",
    "MeasuredSkeletons",
    "measured_skeletons",
    "reprojection_errors",
]


@dataclass(frozen=True)
class TriangulationParams:
    """Parameters of robust triangulation.

    Attributes
    ----------
    inlier_m : float
        RANSAC inlier gate: the largest distance, metres, from the triangulated point to the ray
        of an inlier view. Measured in 3-space like the association costs, so one value serves any
        resolution and camera distance. (The paper uses RANSAC without stating its gate.)
    ransac : bool
        Use RANSAC over views for joints seen by three or more views; otherwise plain DLT.
    max_hypotheses : int
        Most view pairs tried per joint (all pairs when there are fewer; a fixed subset else).
    min_ray_angle_deg : float
        A joint whose inlier rays span less than this angle is ``DEGENERATE`` (depth undefined).
    refine_iterations : int
        Reweighting passes that turn the algebraic DLT error into the reprojection error (px).
    reject_bones : bool
        Drop joints whose bones are implausibly short or long (paper 3.3).
    bone_ratio : (float, float)
        Plausible bone length as a fraction of the reference body's (people of 1.0-2.2 m).
    bone_slack_m : float
        Absolute slack added to both bounds, metres (short bones such as the toes).
    """

    inlier_m: float = 0.10
    ransac: bool = True
    max_hypotheses: int = 64
    min_ray_angle_deg: float = 1.0
    refine_iterations: int = 2
    reject_bones: bool = True
    bone_ratio: tuple[float, float] = (0.5, 1.6)
    bone_slack_m: float = 0.05

    def __post_init__(self) -> None:
        if not self.inlier_m > 0:
            raise ValueError(f"inlier_m must be > 0; got {self.inlier_m}")
        if self.max_hypotheses < 1:
            raise ValueError(f"max_hypotheses must be >= 1; got {self.max_hypotheses}")
        if not 0 <= self.min_ray_angle_deg < 90:
            raise ValueError(f"min_ray_angle_deg must be in [0, 90); got {self.min_ray_angle_deg}")
        if self.refine_iterations < 0:
            raise ValueError(f"refine_iterations must be >= 0; got {self.refine_iterations}")
        lo, hi = self.bone_ratio
        object.__setattr__(self, "bone_ratio", (float(lo), float(hi)))  # a list from a script: hashable like the rest
        if not 0 <= lo < hi:
            raise ValueError(f"bone_ratio must be (low, high) with 0 <= low < high; got {self.bone_ratio}")
        if self.bone_slack_m < 0:
            raise ValueError(f"bone_slack_m must be >= 0; got {self.bone_slack_m}")


def solve3(M: np.ndarray, b: np.ndarray, rcond: float = 1e-12) -> np.ndarray:
    """Solve batched 3x3 systems ``M x = b``; singular systems give NaN instead of raising.

    Parameters
    ----------
    M : (..., 3, 3) float64
    b : (..., 3) float64
    rcond : float
        In the fallback for exactly singular batches, systems with
        ``|det M| <= rcond * max|M|^3`` give NaN.

    Returns
    -------
    (..., 3) float64
    """
    try:
        return np.linalg.solve(M, b[..., None])[..., 0]
    except np.linalg.LinAlgError:
        pass
    det = np.linalg.det(M)
    ok = np.abs(det) > rcond * np.abs(M).max(axis=(-2, -1)) ** 3
    x = np.linalg.solve(np.where(ok[..., None, None], M, np.eye(3)), b[..., None])[..., 0]
    x[~ok] = np.nan
    return x


def triangulate_rays(centers: np.ndarray, dirs: np.ndarray, w: np.ndarray,
                     focal_px: np.ndarray | float = 1.0, iterations: int = 2) -> np.ndarray:
    """Weighted least-squares intersection of rays, batched; reweighted to pixel units.

    Minimises ``sum_v w_v (f_v / z_v)^2 dist(X, ray_v)^2``: a ray's distance divided by the
    point's depth ``z_v`` and multiplied by the focal length is its image distance in pixels, so
    after the reweighting passes this is the confidence-weighted reprojection error of Eq. 11
    (to first order), solved as 3x3 normal equations in closed form (the kernel
    :func:`skeletrack._kernels.ransac.triangulate_rays`, which robust triangulation uses).

    Parameters
    ----------
    centers : (..., V, 3) float64, metres
        Ray origins (camera centres); broadcastable against ``dirs``.
    dirs : (..., V, 3) float64
        Unit ray directions; rows with ``w == 0`` are ignored (may be NaN).
    w : (..., V) float64
        Non-negative weights (detector confidences); 0 = not observed.
    focal_px : float or (V,) float64
        Focal length of each view, px.
    iterations : int
        Reweighting passes by depth.

    Returns
    -------
    (..., 3) float64, metres; NaN where fewer than two views or the rays are parallel.
    """
    dirs = np.asarray(dirs, dtype=float)
    V = dirs.shape[-2]
    w = np.broadcast_to(np.asarray(w, dtype=float), dirs.shape[:-1])
    shape = dirs.shape[:-2]
    f2 = np.broadcast_to(np.asarray(focal_px, dtype=float) ** 2, (V,)).copy()
    flat_dirs = np.ascontiguousarray(dirs.reshape(-1, V, 3))
    flat_w = np.ascontiguousarray(w.reshape(-1, V))
    centers = np.asarray(centers, dtype=float)
    if centers.shape == (V, 3):  # one rig for every row
        X = _kernels.ransac.triangulate_rays(np.ascontiguousarray(centers), flat_dirs, flat_w, f2, int(iterations))
    else:
        each = np.ascontiguousarray(np.broadcast_to(centers, dirs.shape).reshape(-1, V, 3))
        X = _kernels.ransac.triangulate_rays_each(each, flat_dirs, flat_w, f2, int(iterations))
    return X.reshape(shape + (3,))


@dataclass(frozen=True)
class GroupTriangulation:
    """Triangulation of one person's joints.

    Attributes
    ----------
    points : (J, 3) float64, metres, NaN unless ``status == OK``.
    status : (J,) int8, :class:`JointStatus`.
    inliers : (J, C) bool, views used for each joint.
    """

    points: np.ndarray
    status: np.ndarray
    inliers: np.ndarray

    @property
    def views(self) -> np.ndarray:
        """(J,) int: number of views used per joint."""
        return self.inliers.sum(axis=1)


_PAIRS_CACHE: dict[tuple[int, int], np.ndarray] = {}


def view_pairs(num_views: int, max_pairs: int) -> np.ndarray:
    """(H, 2) int: the view pairs RANSAC tries (all, or a fixed subset of ``max_pairs`` drawn with
    seed 0; cached: do not modify it)."""
    key = (num_views, max_pairs)
    if key not in _PAIRS_CACHE:
        pairs = np.array(list(combinations(range(num_views), 2)), dtype=np.intp).reshape(-1, 2)
        if len(pairs) > max_pairs:
            pick = np.random.default_rng(0).choice(len(pairs), size=max_pairs, replace=False)
            pairs = pairs[np.sort(pick)]
        _PAIRS_CACHE[key] = pairs
    return _PAIRS_CACHE[key]


def triangulate_views(dirs: np.ndarray, w: np.ndarray, centers: np.ndarray, focal_px: np.ndarray,
                      params: TriangulationParams = TriangulationParams()) -> GroupTriangulation:
    """Triangulate J joints seen by up to C cameras, robustly (RANSAC over views).

    A joint seen by three views or more: every view pair of :func:`view_pairs` makes a hypothesis
    (the midpoint of the common perpendicular of its two rays), scored by MSAC over all its views
    (squared ray distance, truncated at ``inlier_m``); the best one's inliers are kept
    (``NO_CONSENSUS`` with fewer than two). The inliers are intersected by
    :func:`triangulate_rays` (least squares reweighted to pixels). Then: a point behind an inlier
    camera is ``BEHIND_CAMERA`` (also when the reweighting, which gives that camera weight 0, left
    a singular system: the last finite iterate is behind it), two views that disagree beyond the
    gate are ``NO_CONSENSUS`` (neither outvotes the other), inlier rays spanning less than
    ``min_ray_angle_deg`` (or another singular system) are ``DEGENERATE``. Compiled in one pass
    (:mod:`skeletrack._kernels.ransac`).

    Parameters
    ----------
    dirs : (J, C, 3) float64
        Unit world directions of the ray of each joint in each camera (ignored where ``w == 0``).
    w : (J, C) float64
        Confidence of each observation, 0 if unseen.
    centers : (C, 3) float64, metres
        Camera centres (``Rig.centers``).
    focal_px : (C,) float64
        Focal lengths (``Rig.focal_px``).
    params : TriangulationParams

    Returns
    -------
    GroupTriangulation (bone lengths are not checked here; see :func:`reject_bone_outliers`).
    """
    J, C = w.shape
    pairs = view_pairs(C, params.max_hypotheses)
    f2 = np.asarray(focal_px, dtype=float) ** 2
    if f2.shape != (C,):
        f2 = np.broadcast_to(f2, (C,)).copy()
    cos_min = np.cos(np.radians(params.min_ray_angle_deg)) if params.min_ray_angle_deg > 0 else 2.0
    X, status, inliers = _kernels.ransac.triangulate_joints(
        np.ascontiguousarray(dirs, dtype=float), np.ascontiguousarray(w, dtype=float),
        np.ascontiguousarray(centers, dtype=float), f2, pairs, float(params.inlier_m), bool(params.ransac),
        int(params.refine_iterations), float(cos_min))
    return GroupTriangulation(X, status, inliers)


@lru_cache(maxsize=64)
def _bone_bounds(skeleton: Skeleton, params: TriangulationParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The bones of known length, (B, 2), and their plausible lengths' bounds lo, hi (B,), metres
    (read-only: cached per skeleton and parameters)."""
    bones = skeleton.bone_array
    nominal = skeleton.nominal_bone_lengths_m
    known = np.isfinite(nominal)
    bones, nominal = bones[known], nominal[known]
    out = (bones, params.bone_ratio[0] * nominal - params.bone_slack_m,
           params.bone_ratio[1] * nominal + params.bone_slack_m)
    for a in out:
        a.flags.writeable = False
    return out


def implausible_bones(points: np.ndarray, skeleton: Skeleton,
                      params: TriangulationParams = TriangulationParams()) -> np.ndarray:
    """Whether any bone is implausibly short or long, for (..., J, 3) skeletons: (...,) bool."""
    bones, lo, hi = _bone_bounds(skeleton, params)
    if len(bones) == 0:
        return np.zeros(points.shape[:-2], dtype=bool)
    length = np.linalg.norm(points[..., bones[:, 0], :] - points[..., bones[:, 1], :], axis=-1)
    with np.errstate(invalid="ignore"):
        return np.any((length < lo) | (length > hi), axis=-1)


def reject_bone_outliers(points: np.ndarray, status: np.ndarray, skeleton: Skeleton,
                         params: TriangulationParams = TriangulationParams()) -> tuple[np.ndarray, np.ndarray]:
    """Drop joints that make bones implausibly short or long (paper 3.3).

    Joints are removed one at a time, the one with the most implausible bones first (ties: the
    larger share of its bones implausible), until every remaining bone is plausible.

    Parameters
    ----------
    points : (J, 3) float64, metres
    status : (J,) int8
    skeleton : Skeleton

    Returns
    -------
    points, status : new arrays with rejected joints NaN and ``BONE_LENGTH``.
    """
    points = points.copy()
    status = status.copy()
    bones, lo, hi = _bone_bounds(skeleton, params)
    if len(bones) == 0:
        return points, status
    J = len(points)
    for _ in range(J):
        length = np.linalg.norm(points[bones[:, 0]] - points[bones[:, 1]], axis=1)
        present = np.isfinite(length)
        bad = present & ((length < lo) | (length > hi))
        if not np.any(bad):
            break
        n_bad = np.bincount(bones[bad].ravel(), minlength=J)
        n_present = np.bincount(bones[present].ravel(), minlength=J)
        share = n_bad / np.maximum(n_present, 1)
        worst = np.lexsort((-share, -n_bad))[0]
        points[worst] = np.nan
        status[worst] = JointStatus.BONE_LENGTH
    return points, status


def triangulate_poses(rig: Rig, skeleton: Skeleton, poses: dict[int, np.ndarray],
                      params: TriangulationParams = TriangulationParams()) -> GroupTriangulation:
    """Triangulate one person from its 2D poses, one per camera (the library entry point).

    Parameters
    ----------
    rig : Rig
    skeleton : Skeleton
    poses : dict camera index -> (J, 3) float64
        x px, y px, confidence (0 = undetected) in each camera that saw the person.
    params : TriangulationParams

    Returns
    -------
    GroupTriangulation, bone-length outliers rejected when ``params.reject_bones``.

    Raises
    ------
    ValueError
        A key that is not a camera index of ``rig``, or a pose that is not (J, 3).

    Example
    -------
    >>> result = triangulate_poses(rig, get_skeleton("body25"), {0: pose_cam0, 2: pose_cam2})
    >>> result.points.shape
    (25, 3)
    """
    J, C = skeleton.num_joints, len(rig)
    dirs = np.full((J, C, 3), np.nan)
    w = np.zeros((J, C))
    for c, pose in poses.items():
        if isinstance(c, (bool, np.bool_)) or not isinstance(c, (int, np.integer)):
            raise ValueError(f"poses must be keyed by camera index; got the key {c!r}")
        if not 0 <= c < C:
            raise ValueError(f"camera index {c} in poses is out of range: the rig has {C} cameras (0 to {C - 1})")
        pose = np.asarray(pose, dtype=float)
        if pose.ndim != 2 or pose.shape[0] < J or pose.shape[1] != 3:
            raise ValueError(f"pose of camera {rig[c].name} must be ({J}, 3); got {pose.shape}")
        pose = pose[:J]
        seen = (pose[:, 2] > 0) & np.all(np.isfinite(pose[:, :2]), axis=1)
        dirs[seen, c] = rig[c].rays(pose[seen, :2])
        w[seen, c] = pose[seen, 2]
    out = triangulate_views(dirs, w, rig.centers, rig.focal_px, params)
    if params.reject_bones:
        pts, st = reject_bone_outliers(out.points, out.status, skeleton, params)
        out = GroupTriangulation(pts, st, out.inliers & (st == JointStatus.OK)[:, None])
    return out


def reprojection_errors(rig: Rig, points: np.ndarray, inliers: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Mean reprojection error of each joint over the views it used, px.

    Parameters
    ----------
    rig : Rig
    points : (..., J, 3) float64, metres
    inliers : (..., J, C) bool
    xy : (..., J, C, 2) float64, undistorted normalised coordinates of the observations

    Returns
    -------
    (..., J) float64, px; NaN for joints without views.
    """
    return reprojection_and_observations(rig, points, inliers, xy)[0]


def reprojection_and_observations(rig: Rig, points: np.ndarray, inliers: np.ndarray, xy: np.ndarray
                                  ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`reprojection_errors`, and the observations in undistorted pixels (..., J, C, 2), in
    one compiled pass (:func:`skeletrack._kernels.observations.reprojection`)."""
    C = len(rig)
    shape = np.shape(points)[:-1]
    err, obs = _kernels.observations.reprojection(rig.rotations, rig.translations, rig.focal_px, rig.intrinsics_2x2,
                                    rig.principal_points,
                                    np.ascontiguousarray(points, dtype=float).reshape(-1, 3),
                                    np.ascontiguousarray(inliers, dtype=np.bool_).reshape(-1, C),
                                    np.ascontiguousarray(xy, dtype=float).reshape(-1, C, 2))
    return err.reshape(shape), obs.reshape(shape + (C, 2))


# ----- the triangulation step of a frame -----------------------------------------------------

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
    return _kernels.observations.gather_groups(views.cam.astype(np.intp), views.conf, views.dirs, views.xy, members, offsets,
                                       int(num_cameras))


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


def triangulate_people(assoc: FrameAssociation, rig: Rig, skeleton: Skeleton,
                       params: TriangulationParams = TriangulationParams()) -> FrameAssociation:
    """Triangulate every group seen by at least two cameras: ``assoc`` with its ``triangulations``."""
    views = assoc.views
    multi = [r for r, m in assoc.groups.items() if len(set(views.cam[m].tolist())) >= 2]
    tris = dict(zip(multi, triangulate_groups(views, [assoc.groups[r] for r in multi], rig, skeleton, params)))
    return dataclasses.replace(assoc, triangulations=tris)


def adopt_orphans(views: PoseViews, groups: dict[int, np.ndarray], tris: dict[int, GroupTriangulation],
                  skeleton: Skeleton, params: AssociationParams, swap_groups: tuple[str, ...] = ()
                  ) -> tuple[list[tuple[int, int]], np.ndarray]:
    """Which poses left alone by Algorithm 1 join which skeleton, in which left/right orientation.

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
    cost_all, shared_all = _kernels.guidance.oriented_costs(views.centers[sp], views.dirs[sp], views.valid[sp], S, perms,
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


def adopt_lone_poses(assoc: FrameAssociation, rig: Rig, skeleton: Skeleton, params: AssociationParams,
                     tri_params: TriangulationParams = TriangulationParams(), turn_limbs: bool = True
                     ) -> FrameAssociation:
    """The poses Algorithm 1 left alone join the skeletons they fit (:func:`adopt_orphans`), and
    the groups they join are triangulated again. Off with ``params.adopt_orphans`` false.

    Parameters
    ----------
    assoc : FrameAssociation
        With its triangulations (:func:`triangulate_people`).
    turn_limbs : bool
        Try every left/right orientation of a lone pose (swap correction on), else as detected.

    Returns
    -------
    FrameAssociation
        ``assoc`` itself when no pose is adopted, else a new record (labels, groups, graph,
        views, flips and triangulations updated).
    """
    if not params.adopt_orphans or not assoc.triangulations:
        return assoc
    swap_groups = assoc.swap_groups if turn_limbs else ()
    adopted, turn = adopt_orphans(assoc.views, assoc.groups, assoc.triangulations, skeleton, params, swap_groups)
    if not adopted:
        return assoc
    views, flipped = assoc.views, assoc.flipped
    if np.any(turn):
        views = views.copy()
        views.exchange_groups(turn, skeleton.limb_pairs, assoc.swap_groups)
        flipped = flipped ^ turn
    groups, labels, graph = dict(assoc.groups), assoc.labels.copy(), assoc.graph.copy()
    changed = sorted({root for _, root in adopted})
    for pose, root in adopted:
        graph.add_edge(int(groups[root][0]), int(pose))
        del groups[int(pose)]
        groups[root] = np.sort(np.append(groups[root], pose))
        labels[pose] = root
    tris = dict(assoc.triangulations)
    tris.update(zip(changed, triangulate_groups(views, [groups[r] for r in changed], rig, skeleton, tri_params)))
    return dataclasses.replace(assoc, views=views, labels=labels, groups=groups, triangulations=tris, graph=graph,
                               flipped=flipped)


@dataclass(frozen=True)
class MeasuredSkeletons:
    """The skeletons a frame reports, and the observations behind them.

    Attributes
    ----------
    roots : list of int
        The group (root pose) of each skeleton k.
    points : (K, J, 3) float64, metres; status : (K, J) int8; inliers : (K, J, C) bool
    reproj_px : (K, J) float64, mean reprojection error over the views used (NaN if none)
    obs_px : (K, J, C, 2) float64, undistorted pixels of every 2D joint of the group's poses
    obs_conf : (K, J, C) float64, their confidences (0 where unseen)
    """

    roots: list[int]
    points: np.ndarray
    status: np.ndarray
    inliers: np.ndarray
    reproj_px: np.ndarray
    obs_px: np.ndarray
    obs_conf: np.ndarray


def measured_skeletons(assoc: FrameAssociation, rig: Rig, num_joints: int,
                       min_skeleton_joints: int) -> MeasuredSkeletons:
    """The skeletons with at least ``min_skeleton_joints`` triangulated joints, in root order, with
    their reprojection errors and observations."""
    kept = [root for root in sorted(assoc.triangulations)
            if np.count_nonzero(assoc.triangulations[root].status == JointStatus.OK) >= min_skeleton_joints]
    J, C = num_joints, len(rig)
    if not kept:
        return MeasuredSkeletons([], np.zeros((0, J, 3)), np.zeros((0, J), np.int8), np.zeros((0, J, C), bool),
                                 np.zeros((0, J)), np.zeros((0, J, C, 2)), np.zeros((0, J, C)))
    _, w, xy = groups_observations(assoc.views, [assoc.groups[root] for root in kept], C)
    tris = [assoc.triangulations[root] for root in kept]
    pts = np.stack([t.points for t in tris])
    inliers = np.stack([t.inliers for t in tris])
    reproj, obs_px = reprojection_and_observations(rig, pts, inliers, xy)  # obs_px: undistorted pixels
    return MeasuredSkeletons(kept, pts, np.stack([t.status for t in tris]).astype(np.int8), inliers, reproj, obs_px, w)
