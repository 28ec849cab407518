"""Correspondence costs between joints and poses, all measured in 3-space (paper 3.1.1).

- Eq. 1, 2D-2D: length of the common perpendicular of the two back-projected rays;
- Eq. 2, 2D-3D: distance from a 3D joint to a ray;
- Eq. 3, 3D-3D: distance between two 3D joints;
- Eq. 4, pose cost: the mean of a joint cost over the joints both poses have.

Rays are half-lines starting at the camera centre: two rays that would meet behind a camera are
measured between their nearest points in front of it, so they do not look like a match.
Everything is vectorised over leading axes; metres throughout. The formulas themselves live once,
in :mod:`skeletrack._kernels.geometry`; the functions here broadcast NumPy arrays over them.

:class:`PoseViews` holds one frame's poses as rays, with their pair costs cached: every stage of
the per-frame step reads it.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from . import _kernels

__all__ = [
    "ray_ray_distance",
    "signed_line_distance",
    "point_ray_distance",
    "point_point_distance",
    "pose_cost",
    "PoseViews",
    "pairwise_2d2d",
    "partner_offsets",
    "check_pose_shapes",
]


def _rows(*arrays: np.ndarray) -> tuple[tuple[int, ...], list[np.ndarray]]:
    """Broadcast (..., 3) arrays together and flatten them to (P, 3) rows for the kernels."""
    b = np.broadcast_arrays(*[np.asarray(a, dtype=float) for a in arrays])
    shape = b[0].shape[:-1]
    return shape, [np.ascontiguousarray(a.reshape(-1, 3)) for a in b]


def ray_ray_distance(o1: np.ndarray, d1: np.ndarray, o2: np.ndarray, d2: np.ndarray) -> np.ndarray:
    """Eq. 1: distance between two half-line rays ``o + s d`` (s >= 0).

    Two rays that would meet behind a camera are measured between their nearest points in front
    of it. Computed by the kernel the pipeline uses (:func:`skeletrack._kernels.geometry.ray_ray`).

    Parameters
    ----------
    o1, o2 : (..., 3) float64, metres
        Ray origins (camera centres).
    d1, d2 : (..., 3) float64
        Unit directions.

    Returns
    -------
    (...,) float64, metres; NaN where a direction is NaN.
    """
    shape, (o1, d1, o2, d2) = _rows(o1, d1, o2, d2)
    return _kernels.geometry.ray_ray_rows(o1, d1, o2, d2).reshape(shape)


def signed_line_distance(o1: np.ndarray, d1: np.ndarray, o2: np.ndarray, d2: np.ndarray) -> np.ndarray:
    """Signed distance between the lines ``o1 + s d1`` and ``o2 + t d2`` along their unit common
    normal ``d1 x d2``: Eq. 1's perpendicular with the sign of the side (whole lines, not rays).

    For the rays of one joint in two cameras the sign is that camera pair's, so the joints of one
    pose can be compared with each other (:func:`skeletrack.selfcal.sync.articulation_costs`).

    Parameters
    ----------
    o1, o2 : (..., 3) float64, metres
    d1, d2 : (..., 3) float64, unit directions

    Returns
    -------
    (...,) float64, metres; NaN where a direction is NaN or the lines are parallel.
    """
    shape, (o1, d1, o2, d2) = _rows(o1, d1, o2, d2)
    return _kernels.geometry.line_line_signed_rows(o1, d1, o2, d2).reshape(shape)


def point_ray_distance(X: np.ndarray, o: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Eq. 2: distance from points ``X`` to half-line rays ``o + s d`` (s >= 0); behind the camera,
    the distance to its centre.

    Parameters
    ----------
    X, o : (..., 3) float64, metres
    d : (..., 3) float64, unit

    Returns
    -------
    (...,) float64, metres
    """
    shape, (X, o, d) = _rows(X, o, d)
    return _kernels.geometry.point_ray_rows(X, o, d).reshape(shape)


def point_point_distance(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Eq. 3: Euclidean distance between 3D joints, (..., 3) -> (...,), metres."""
    r = np.asarray(A, dtype=float) - np.asarray(B, dtype=float)
    return np.sqrt(np.einsum("...i,...i->...", r, r))


def pose_cost(joint_costs: np.ndarray, cap_m: float | None = None,
              agree_m: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eq. 4: mean joint cost over the joints both poses have.

    Parameters
    ----------
    joint_costs : (..., J) float64, metres
        NaN where either pose lacks the joint.
    cap_m : float, optional
        Clip each joint's cost at this value before averaging, so one wrong joint cannot veto
        a match (None = the paper's plain mean).
    agree_m : float, optional
        Gate for ``agree``.

    Returns
    -------
    cost : (...,) float64, metres; ``inf`` where no joint is shared.
    shared : (...,) int, the number of shared joints (the paper's omega).
    agree : (...,) int, shared joints whose cost is below ``agree_m`` (all of them without it).
    """
    d = np.asarray(joint_costs, dtype=float)
    shape = d.shape[:-1]
    mean, capped, shared, agree = _kernels.pairs.pair_summary(np.ascontiguousarray(d.reshape(-1, d.shape[-1])),
                                                      np.inf if cap_m is None else float(cap_m),
                                                      np.inf if agree_m is None else float(agree_m))
    cost = mean if cap_m is None else capped
    if agree_m is None:
        agree = shared
    return cost.reshape(shape), shared.reshape(shape), agree.reshape(shape)


def check_pose_shapes(rig, poses, num_joints: int, what: str = "poses") -> None:
    """Check that ``poses`` holds one (D_c, J, 3) array per camera of ``rig`` (at most).

    One shape test per camera, no pass over the joints: the values are the readers' and
    :func:`skeletrack.structures.check_keypoints`' business. An empty array is a camera that saw
    nobody, whatever its shape.

    Raises
    ------
    ValueError
        ``poses[cam_02] must be (D, 25, 3); got (3, 17, 3)``.
    """
    if len(poses) > len(rig):
        raise ValueError(f"{what} has arrays for {len(poses)} cameras; the rig has {len(rig)}")
    for c, kp in enumerate(poses):
        shape = np.shape(kp)
        if len(shape) != 3 or shape[1:] != (num_joints, 3):
            if len(shape) >= 1 and shape[0] == 0:
                continue
            raise ValueError(f"{what}[{rig[c].name}] must be (D, {num_joints}, 3); got {shape}")


def _upper_pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    """``np.triu_indices(n, 1)``, cached (read-only) for the small pose counts every frame repeats.

    Larger frames are computed afresh: an entry holds n^2 indices, and a large rig's pose count
    varies from frame to frame, so caching those would hold hundreds of MB.
    """
    return _small_upper_pairs(n) if n <= 128 else np.triu_indices(n, 1)


@lru_cache(maxsize=128)
def _small_upper_pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    i, k = np.triu_indices(n, 1)
    i.flags.writeable = k.flags.writeable = False
    return i, k


@lru_cache(maxsize=64)
def partner_offsets(max_poses: int, partners: int) -> np.ndarray:
    """Which other poses of a person each of its poses is compared with (see
    :meth:`PoseViews.only_pairs_within`).

    Returns
    -------
    (max_poses + 1, max(max_poses, 1)) bool, read-only: ``table[m, d]`` says whether, of a person's m poses
    in camera order, pose ``a`` and pose ``(a + d) mod m`` form a pair. All pairs when ``m <=
    partners + 1``; otherwise the offsets ``round(k m / (partners + 1))`` for k = 1..partners and
    their negatives, i.e. ``partners`` others spread evenly around the rig (a few more where the
    rounding is uneven).
    """
    table = np.zeros((max_poses + 1, max(max_poses, 1)), dtype=bool)
    for m in range(2, max_poses + 1):
        if m <= partners + 1:
            table[m, 1:m] = True
        else:
            d = np.rint(np.arange(1, partners + 1) * m / (partners + 1)).astype(np.intp) % m
            table[m, d] = table[m, (m - d) % m] = True
            table[m, 0] = False
    table.flags.writeable = False
    return table


class PoseViews:
    """All 2D poses of one frame, flattened over cameras, as rays.

    Parameters
    ----------
    cam : (N,) int
        Camera index of each pose.
    det : (N,) int
        Index of each pose within its camera's detections.
    uv : (N, J, 2) float64, px (distorted, as detected; NaN where missing)
    conf : (N, J) float64, 0 where missing
    xy : (N, J, 2) float64, undistorted normalised coordinates
    dirs : (N, J, 3) float64, unit ray directions in the world frame (NaN where missing)
    centers : (N, 3) float64, metres, the centre of each pose's camera
    """

    __slots__ = ("cam", "det", "uv", "conf", "xy", "dirs", "centers", "valid", "_pairs", "_stale", "_summary",
                 "_people", "_partners", "_near")

    def __init__(self, cam, det, uv, conf, xy, dirs, centers):
        self.cam = cam
        self.det = det
        self.uv = uv
        self.conf = conf
        self.xy = xy
        self.dirs = dirs
        self.centers = centers
        self.valid = conf > 0
        self._pairs = None
        self._stale = None  # poses edited since _pairs was computed (recomputed when next asked for)
        self._summary = {}
        self._people = None
        self._partners = 0
        self._near = None

    def copy(self) -> "PoseViews":
        """An independent copy (arrays copied; cached pair distances shared until edited)."""
        out = PoseViews(self.cam.copy(), self.det.copy(), self.uv.copy(), self.conf.copy(), self.xy.copy(),
                        self.dirs.copy(), self.centers.copy())
        out._pairs = self._pairs
        out._stale = self._stale
        out._summary = dict(self._summary)
        out._people = self._people
        out._partners = self._partners
        out._near = self._near
        return out

    def only_pairs_within(self, people: np.ndarray, max_partners: int = 0,
                          near: np.ndarray | None = None) -> "PoseViews":
        """A copy whose pairs skip poses already given to two different people.

        Parameters
        ----------
        people : (N,) int
            The person each pose was given to (a tracked person, :func:`association.guide_seeds`),
            -1 where none. Pairs of poses of one person, and pairs with a pose of none, remain;
            the others count as not sharing a joint (cost inf). With every pose of a crowd given
            to its track, this keeps the pairs that can still change an association and drops the
            rest, which are most of them.
        max_partners : int
            A person with more than ``max_partners + 1`` poses (a large rig) keeps, of the pairs of
            its own poses, those of each pose with ``max_partners`` others spread evenly over the
            person's poses in camera order (:func:`partner_offsets`); 0 keeps them all. Its
            poses' pairs then grow linearly with the cameras instead of as their square.
        near : (N, K) bool, optional
            On such a large rig (and with ``max_partners``), a pose of nobody keeps its pairs with
            the poses of person k only where ``near[pose, k]`` (its rays pass near k's predicted
            skeleton): the poses no track took (split parts, false positives) grow in number with
            the cameras, and compared with every pose they made the frame's cost quadratic.

        Raises
        ------
        ValueError
            ``people`` is not one integer >= -1 per pose, or ``near`` not one row per pose and one
            column per person.
        """
        n = len(self)
        people = np.asarray(people)
        if people.shape != (n,) or (n and not np.issubdtype(people.dtype, np.integer)) or (n and people.min() < -1):
            raise ValueError(f"people must be ({n},) integers >= -1 (one per pose); got shape {people.shape}, "
                             f"dtype {people.dtype}")
        if near is not None:
            near = np.asarray(near, dtype=bool)
            persons = int(people.max()) + 1 if n else 0
            if near.ndim != 2 or near.shape[0] != n or near.shape[1] < persons:
                raise ValueError(f"near must be ({n}, K) with K >= {persons} (one column per person); got "
                                 f"{near.shape}")
        out = self.copy()
        out._people = people.astype(np.intp)
        out._partners = int(max_partners)
        out._near = near
        if self._pairs is not None:  # keep the distances already computed of the pairs that remain
            i, k, d = self._pairs
            ki, kk = out._kept_pairs()
            keep = np.isin(i * n + k, ki * n + kk)
            out._pairs = (i[keep], k[keep], d[keep])
            out._summary = {}
        return out

    def _kept_pairs(self) -> tuple[np.ndarray, np.ndarray]:
        """The pairs of poses of different cameras :meth:`only_pairs_within` keeps, listed without
        going through all n^2 pairs (compiled: each person's own pairs, those of a pose of nobody
        with the poses of the people it may belong to, and those of two poses of nobody); (i, k),
        i < k, in ``np.triu_indices`` order."""
        people = self._people.astype(np.int64)
        top = int(np.bincount(people[people >= 0]).max()) if np.any(people >= 0) else 0
        limit = 0 < self._partners < top - 1
        table = partner_offsets(max(top, 1), max(self._partners, 1))  # read-only, whether used or not
        near = self._near if limit and self._near is not None and self._near.size else np.zeros((0, 0), bool)
        i, k = _kernels.pairs.guided_pairs(people, self.cam.astype(np.int64), limit, table,
                                        np.ascontiguousarray(near, dtype=bool))
        return i.astype(np.intp), k.astype(np.intp)

    def reset_cache(self, rows: np.ndarray | None = None) -> None:
        """Note that the poses ``rows`` (default: all) were edited in place.

        The pair distances of those poses are recomputed when next asked for (often never: the
        edits after the association are read by no pair cost), the others kept.
        """
        self._summary = {}
        if self._pairs is None:
            return
        if rows is None:
            self._pairs = self._stale = None
            return
        rows = np.asarray(rows, dtype=np.intp)
        self._stale = rows if self._stale is None else np.union1d(self._stale, rows)

    def exchange_limbs(self, rows: np.ndarray, pairs: np.ndarray) -> None:
        """Exchange, in place, the joints of ``pairs`` ((P, 2) left/right indices) in poses ``rows``
        (a left/right swap repaired); their pair distances are recomputed when next asked for."""
        left, right = pairs[:, 0], pairs[:, 1]
        for name in ("uv", "conf", "xy", "dirs", "valid"):
            arr = getattr(self, name)
            a = arr[rows[:, None], left[None, :]].copy()
            arr[rows[:, None], left[None, :]] = arr[rows[:, None], right[None, :]]
            arr[rows[:, None], right[None, :]] = a
        self.reset_cache(rows)

    def exchange_groups(self, flipped: np.ndarray, limb_pairs, groups: tuple[str, ...]) -> None:
        """Exchange, in place, limb group ``groups[g]`` (``limb_pairs[name]``: (P, 2) joints, as
        ``Skeleton.limb_pairs``) of the poses where ``flipped[:, g]`` ((N, G) bool)."""
        for g, name in enumerate(groups):
            rows = np.flatnonzero(flipped[:, g])
            if len(rows):
                self.exchange_limbs(rows, limb_pairs[name])

    def _joint_distances(self, i: np.ndarray, k: np.ndarray) -> np.ndarray:
        """Eq. 1 for every joint of the pose pairs (i, k): (P, J), NaN where either lacks it."""
        every = np.arange(self.valid.shape[1], dtype=np.intp)
        return _kernels.pairs.joint_distances(self.centers, self.dirs, self.valid, np.asarray(i, np.intp),
                                           np.asarray(k, np.intp), every, every)

    def pair_distances(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Eq. 1 for every joint of every pair of poses seen by different cameras (see
        :meth:`only_pairs_within` for the pairs a guided frame skips).

        Returns
        -------
        i, k : (P,) int, the pairs (i < k)
        d : (P, J) float64, metres; NaN where either pose lacks the joint.
        """
        if self._pairs is None:
            if self._people is None:
                i, k = _upper_pairs(len(self))
                keep = self.cam[i] != self.cam[k]
                i, k = i[keep], k[keep]
            else:
                i, k = self._kept_pairs()
            self._pairs = (i, k, self._joint_distances(i, k))
        elif self._stale is not None:
            i, k, d = self._pairs
            stale = np.zeros(len(self), dtype=bool)
            stale[self._stale] = True
            touched = np.flatnonzero(stale[i] | stale[k])
            if len(touched):
                d = d.copy()  # the array may be shared with a copy of these views
                d[touched] = self._joint_distances(i[touched], k[touched])
                self._pairs = (i, k, d)
        self._stale = None
        return self._pairs

    def pair_summary(self, cap_m: float | None = None, agree_m: float | None = None
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Eq. 4 for every pair of :meth:`pair_distances`, cached per ``(cap_m, agree_m)``.

        Returns
        -------
        i, k : (P,) int, the pairs
        mean : (P,) float64, metres, the plain mean over shared joints (inf where none)
        cost : (P,) float64, metres, the mean with each joint clipped at ``cap_m``
        shared : (P,) int, shared joints
        agree : (P,) int, shared joints below ``agree_m`` (all of them without it)
        """
        key = (cap_m, agree_m)
        if key not in self._summary:
            i, k, d = self.pair_distances()
            cap = np.inf if cap_m is None else float(cap_m)
            gate = np.inf if agree_m is None else float(agree_m)
            mean, cost, shared, agree = _kernels.pairs.pair_summary(np.ascontiguousarray(d), cap, gate)
            if agree_m is None:
                agree = shared
            self._summary[key] = (i, k, mean, cost, shared, agree)
        return self._summary[key]

    def __len__(self) -> int:
        return int(len(self.cam))

    @classmethod
    def from_frame(cls, rig, poses, num_joints: int, min_confidence: float = 0.0, *,
                   what: str = "poses") -> "PoseViews":
        """Build from per-camera keypoints.

        Parameters
        ----------
        rig : Rig
        poses : sequence of (D_c, J, 3) float64 per camera in rig order (x px, y px, confidence),
            J = ``num_joints``; an empty array is a camera that saw nobody.
        num_joints : int
        min_confidence : float
            Joints with a lower confidence count as undetected.
        what : str
            Name of ``poses`` in error messages.

        Raises
        ------
        ValueError
            More arrays than cameras, or an array that is not (D, J, 3), naming its camera.
        """
        check_pose_shapes(rig, poses, num_joints, what)
        seen = [c for c, kp in enumerate(poses) if len(kp)]
        if not seen:
            e = np.zeros((0, num_joints))
            return cls(np.zeros(0, np.intp), np.zeros(0, np.intp), np.zeros((0, num_joints, 2)), e,
                       np.zeros((0, num_joints, 2)), np.zeros((0, num_joints, 3)), np.zeros((0, 3)))
        kp = np.concatenate([np.asarray(poses[c], dtype=float) for c in seen])
        cam = np.concatenate([np.full(len(poses[c]), c, dtype=np.intp) for c in seen])
        det = np.concatenate([np.arange(len(poses[c]), dtype=np.intp) for c in seen])
        conf = np.where((kp[..., 2] > min_confidence) & np.isfinite(kp[..., 0]) & np.isfinite(kp[..., 1]),
                        kp[..., 2], 0.0)
        uv = np.where((conf > 0)[..., None], kp[..., :2], np.nan)
        xy = rig.normalize(uv, cam)
        xy1 = np.concatenate([xy, np.ones(xy.shape[:-1] + (1,))], axis=-1)
        dirs = np.einsum("nji,nik->njk", xy1, rig.rotations[cam])
        dirs /= np.linalg.norm(dirs, axis=-1, keepdims=True)
        return cls(cam, det, uv, conf, xy, dirs, rig.centers[cam])


def pairwise_2d2d(views: PoseViews, cap_m: float | None = None,
                  agree_m: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eq. 1 and 4 for every pair of poses seen by different cameras.

    Returns
    -------
    cost : (N, N) float64, metres, symmetric; ``inf`` on the diagonal, for pairs of one camera and
        for pairs without a shared joint.
    shared : (N, N) int, joints shared by each pair (the paper's omega), 0 where undefined.
    agree : (N, N) int, shared joints whose cost is below ``agree_m`` (see :func:`pose_cost`).
    """
    n = len(views)
    cost = np.full((n, n), np.inf)
    shared = np.zeros((n, n), dtype=np.intp)
    agree = np.zeros((n, n), dtype=np.intp)
    if n < 2:
        return cost, shared, agree
    i, k, _, c, s, a = views.pair_summary(cap_m, agree_m)
    if len(i) == 0:
        return cost, shared, agree
    cost[i, k] = cost[k, i] = c
    shared[i, k] = shared[k, i] = s
    agree[i, k] = agree[k, i] = a
    return cost, shared, agree
