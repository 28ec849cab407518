"""A simulated 2D pose detector: noise, occlusion, misses and the errors of bottom-up detectors.

Per camera and frame, every person in view gives one pose unless too small, too occluded or
randomly missed. Then, at configurable rates, the detector errors the paper names (3.2) are
injected: left/right limb swaps, a person split into two poses along a lost limb connection, a
pose fused with a limb of a nearby person, and false positives. Poses are shuffled per camera.
Every keypoint's provenance is recorded (:class:`~.truth.CameraTruth`).

Noise model: pixel noise with ``sigma = max(noise_floor_px, noise_frac * height_px) * noise_scale``
(``height_px`` the person's apparent height in that view) times a per-joint factor, plus rare
gross outliers; confidence falls with the error relative to the person's size and with occlusion.
A joint is occluded when it projects inside a capsule around a bone (or the torso, head) of a
nearer body, and is then hidden with probability ``occlusion_prob`` (else detected, noisier).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..camera import Camera, Rig
from ..skeleton import Skeleton
from ..structures import FrameDetections
from .body import BODY_TREE
from .truth import CameraTruth, ErrorFlag, FrameTruth, majority_labels

__all__ = ["DetectorParams", "CAPSULES", "capsule_occlusion", "simulate_detections"]

_UNIT_HEIGHT_M = 1.75

#: Occluding volumes: (joint a, joint b, radius in metres on a 1.75 m body, part of the trunk or
#: head). Trunk and head capsules also hide the person's own joints behind them.
CAPSULES: tuple[tuple[str, str, float, bool], ...] = (
    ("Neck", "MidHip", 0.13, True),
    ("RShoulder", "RHip", 0.07, True),
    ("LShoulder", "LHip", 0.07, True),
    ("RShoulder", "LShoulder", 0.06, True),
    ("RHip", "LHip", 0.08, True),
    ("Neck", "Nose", 0.07, True),
    ("REar", "LEar", 0.08, True),
    ("RShoulder", "RElbow", 0.05, False),
    ("RElbow", "RWrist", 0.04, False),
    ("LShoulder", "LElbow", 0.05, False),
    ("LElbow", "LWrist", 0.04, False),
    ("RHip", "RKnee", 0.075, False),
    ("RKnee", "RAnkle", 0.055, False),
    ("LHip", "LKnee", 0.075, False),
    ("LKnee", "LAnkle", 0.055, False),
    ("RAnkle", "RBigToe", 0.04, False),
    ("LAnkle", "LBigToe", 0.04, False),
)

# Localisation difficulty relative to the average joint (hips and extremities are the hardest).
_JOINT_NOISE = {
    "Nose": 0.7, "REye": 0.6, "LEye": 0.6, "REar": 0.8, "LEar": 0.8, "Neck": 0.9, "MidHip": 1.1,
    "RShoulder": 0.9, "LShoulder": 0.9, "RElbow": 1.0, "LElbow": 1.0, "RWrist": 1.2, "LWrist": 1.2,
    "RHip": 1.3, "LHip": 1.3, "RKnee": 1.0, "LKnee": 1.0, "RAnkle": 1.1, "LAnkle": 1.1,
}

# Lost limb connections of a split: (parent joint, child joint, weight); the child's subtree
# becomes the second pose.
_SPLIT_CUTS = (
    ("MidHip", "Neck", 0.40), ("Neck", "Nose", 0.16), ("RHip", "RKnee", 0.12), ("LHip", "LKnee", 0.12),
    ("RShoulder", "RElbow", 0.10), ("LShoulder", "LElbow", 0.10),
)

_SWAP_BITS = np.uint16(ErrorFlag.SWAP_ARMS | ErrorFlag.SWAP_LEGS)

# Limbs a fused pose can take from a neighbour.
_FUSE_LIMBS = (
    ("RElbow", "RWrist"), ("LElbow", "LWrist"),
    ("RKnee", "RAnkle", "RBigToe", "RSmallToe", "RHeel"), ("LKnee", "LAnkle", "LBigToe", "LSmallToe", "LHeel"),
)


@dataclass(frozen=True)
class DetectorParams:
    """The simulated detector.

    Attributes
    ----------
    noise_frac : float
        Pixel noise sigma as a fraction of the person's apparent height.
    noise_floor_px : float
        Smallest sigma, px.
    noise_scale : float
        Multiplies every sigma (0: exact projections).
    outlier_rate : float
        Probability that a detected joint is a gross error of ``outlier_frac`` x height.
    outlier_frac : float
    occlusion : bool
        Simulate occlusion by other people (and, with ``self_occlusion``, by one's own trunk).
    self_occlusion : bool
    occlusion_prob : float
        Probability that an occluded joint is missing (else it is found, noisier, less confident).
    occluded_noise : float
        Noise multiplier of an occluded joint that is found.
    occlusion_margin_m : float
        An occluder must be this much nearer than the joint, metres.
    joint_miss_rate : float
        Probability that a visible joint is missing anyway.
    miss_rate : float
        Probability that a person in view gives no pose at all.
    min_joints : int
        Fewest visible joints of a pose; fewer and the person is missed.
    min_height_px : float
        People smaller than this in the image are missed, px.
    conf_max, conf_min : float
        Confidence of a perfect joint, and the floor of any detected joint.
    confidence_jitter : float
        Standard deviation of the random part of confidences.
    swap_rate : float
        Probability that a pose has a left/right swap.
    swap_kinds : (float, float, float)
        Relative frequencies of swapping the arms, the legs, or both.
    split_rate : float
        Probability that a pose is split in two along a lost limb connection.
    split_min_joints : int
        Fewest visible joints of each part of a split (3: OpenPose drops people with fewer parts).
    split_shared_joint : float
        Probability that the second part repeats the cut's parent joint at identical coordinates
        (bottom-up detectors do this; the method ignores such near-identical shared joints).
    fuse_rate : float
        Probability that a pose with a nearby person in the image takes a limb (sometimes two) from
        that person, who loses it.
    fuse_radius : float
        "Nearby": centres closer than this fraction of the larger apparent height.
    fp_rate : float
        Mean number of false positives per camera and frame.
    ghost_fraction : float
        Share of false positives that are small ghosts (15-40 % of a person's size).
    label_share : float
        The paper's 70 % rule for the true labels.
    shuffle : bool
        Shuffle the poses of each camera (detectors give them in no particular order).
    noise_seed : int or None
        Draw the joints' noise, outliers and confidence jitter from this seed instead of the
        scene's stream, everything else (people, rig, occlusion, misses, errors) as it was: one
        scene under independent draws of its detector noise (a Monte Carlo of an estimator's
        spread). None: the scene's own stream.
    """

    noise_frac: float = 0.015
    noise_floor_px: float = 0.5
    noise_scale: float = 1.0
    outlier_rate: float = 0.01
    outlier_frac: float = 0.08
    occlusion: bool = True
    self_occlusion: bool = True
    occlusion_prob: float = 0.85
    occluded_noise: float = 2.5
    occlusion_margin_m: float = 0.15
    joint_miss_rate: float = 0.02
    miss_rate: float = 0.01
    min_joints: int = 5
    min_height_px: float = 20.0
    conf_max: float = 0.95
    conf_min: float = 0.1
    confidence_jitter: float = 0.05
    swap_rate: float = 0.0
    swap_kinds: tuple[float, float, float] = (0.4, 0.4, 0.2)
    split_rate: float = 0.0
    split_min_joints: int = 3
    split_shared_joint: float = 0.0
    fuse_rate: float = 0.0
    fuse_radius: float = 0.6
    fp_rate: float = 0.0
    ghost_fraction: float = 0.5
    label_share: float = 0.7
    shuffle: bool = True
    noise_seed: int | None = None

    def __post_init__(self) -> None:
        if self.noise_seed is not None and (isinstance(self.noise_seed, bool) or not isinstance(self.noise_seed, int)
                                            or self.noise_seed < 0):
            raise ValueError(f"noise_seed must be None or a whole number >= 0; got {self.noise_seed!r}")
        for name in ("outlier_rate", "occlusion_prob", "joint_miss_rate", "miss_rate", "swap_rate",
                     "split_rate", "split_shared_joint", "fuse_rate", "ghost_fraction"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"{name} must be a probability in [0, 1]; got {v}")
        for name in ("noise_frac", "noise_floor_px", "noise_scale", "outlier_frac", "occluded_noise",
                     "occlusion_margin_m", "min_height_px", "confidence_jitter", "fuse_radius", "fp_rate"):
            v = getattr(self, name)
            if not (v >= 0 and math.isfinite(v)):
                raise ValueError(f"{name} must be finite and >= 0; got {v}")
        if not 0.0 < self.conf_min <= self.conf_max <= 1.0:
            raise ValueError(f"need 0 < conf_min <= conf_max <= 1; got {self.conf_min}, {self.conf_max}")
        if int(self.min_joints) < 1 or int(self.split_min_joints) < 1:
            raise ValueError(f"min_joints and split_min_joints must be >= 1; got {self.min_joints}, "
                             f"{self.split_min_joints}")
        if len(self.swap_kinds) != 3 or min(self.swap_kinds) < 0 or sum(self.swap_kinds) <= 0:
            raise ValueError(
                f"swap_kinds must be 3 non-negative weights (arms, legs, both); got {self.swap_kinds}")
        if not 0.5 < self.label_share <= 1.0:
            raise ValueError(f"label_share must be in (0.5, 1]; got {self.label_share}")


# ----- occlusion -------------------------------------------------------------------------------
def capsule_occlusion(uv: np.ndarray, depth: np.ndarray, heights_m: np.ndarray, focal_px: float,
                      skeleton: Skeleton, *, self_occlusion: bool = True, margin_m: float = 0.15,
                      chunk: int = 2048) -> np.ndarray:
    """Which joints are covered, in one image, by a nearer body part.

    A joint of person p is covered when its pixel lies within a capsule (a bone, the trunk, the
    head; :data:`CAPSULES`) of another person q, projected with a radius of
    ``radius_m * focal_px / depth``, at a point nearer to the camera than the joint by
    ``margin_m``. With ``self_occlusion`` p's own trunk and head capsules count too.

    Parameters
    ----------
    uv : (T, P, J, 2) float, px; NaN where the joint does not project.
    depth : (T, P, J) float, metres along the optical axis.
    heights_m : (P,) float, metres: scales the capsule radii.
    focal_px : float
    skeleton : Skeleton (body25)

    Returns
    -------
    (T, P, J) bool
    """
    T, P, J = depth.shape
    occ = np.zeros((T, P, J), dtype=bool)
    ia = np.array([skeleton.index(a) for a, _, _, _ in CAPSULES])
    ib = np.array([skeleton.index(b) for _, b, _, _ in CAPSULES])
    scale = np.asarray(heights_m, dtype=float) / _UNIT_HEIGHT_M
    radius = np.array([r for _, _, r, _ in CAPSULES])[None, :] * scale[:, None]  # (P, K), metres
    trunk = np.array([t for _, _, _, t in CAPSULES])
    ok = np.all(np.isfinite(uv), axis=-1) & (depth > 0)
    if not ok.any():
        return occ
    # Candidate pairs by padded bounding boxes: occludee p, occluder q (inf-filled, no warnings).
    lo = np.where(ok[..., None], uv, np.inf).min(axis=2)
    hi = np.where(ok[..., None], uv, -np.inf).max(axis=2)
    dmin = np.where(ok, depth, np.inf).min(axis=2)
    dmax = np.where(ok, depth, -np.inf).max(axis=2)
    pad = radius.max(axis=1)[None, :] * focal_px / np.where(np.isfinite(dmin), dmin, 1.0)
    lo, hi = lo - pad[..., None], hi + pad[..., None]
    overlap = (np.all(lo[:, :, None] <= hi[:, None, :], axis=-1)
               & np.all(lo[:, None, :] <= hi[:, :, None], axis=-1)
               & (dmin[:, None, :] + margin_m < dmax[:, :, None]))  # (T, p, q)
    idx = np.arange(P)
    overlap[:, idx, idx] = False
    _cover(occ, uv, depth, ok, np.nonzero(overlap), ia, ib, radius, focal_px, margin_m, chunk)
    if self_occlusion:
        t_i, p_i = np.nonzero(np.isfinite(dmin))
        _cover(occ, uv, depth, ok, (t_i, p_i, p_i), ia[trunk], ib[trunk], radius[:, trunk], focal_px,
               margin_m, chunk)
    return occ


def _cover(occ: np.ndarray, uv: np.ndarray, depth: np.ndarray, ok: np.ndarray, pairs: tuple,
           ia: np.ndarray, ib: np.ndarray, radius: np.ndarray, focal_px: float, margin_m: float,
           chunk: int) -> None:
    """Mark in ``occ`` the joints of p covered by capsules (ia, ib) of q, for (t, p, q) pairs."""
    t_i, p_i, q_i = pairs
    for s in range(0, t_i.size, chunk):
        t, p, q = t_i[s:s + chunk], p_i[s:s + chunk], q_i[s:s + chunk]
        pts, dj, okj = uv[t, p], depth[t, p], ok[t, p]  # (N, J, .)
        A, B = uv[t, q][:, ia], uv[t, q][:, ib]  # (N, K, 2)
        dA, dB = depth[t, q][:, ia], depth[t, q][:, ib]
        okc = ok[t, q][:, ia] & ok[t, q][:, ib]
        ab = B - A
        ap = pts[:, :, None, :] - A[:, None, :, :]  # (N, J, K, 2)
        with np.errstate(invalid="ignore", divide="ignore"):
            frac = np.einsum("njkc,nkc->njk", ap, ab) / np.maximum((ab * ab).sum(-1), 1e-12)[:, None]
            frac = np.clip(frac, 0.0, 1.0)
            gap = ap - frac[..., None] * ab[:, None]
            d2 = (gap * gap).sum(-1)
            dcap = dA[:, None] + frac * (dB - dA)[:, None]
            rpx = radius[q][:, None, :] * focal_px / dcap
            covered = ((d2 < rpx * rpx) & (dcap + margin_m < dj[..., None])
                       & okc[:, None, :] & okj[..., None])
        np.logical_or.at(occ, (t, p), covered.any(axis=2))


# ----- per camera: visibility, noise, confidence -----------------------------------------------
def _normalised_limits(cam: Camera, slack: float = 1.25) -> np.ndarray:
    """(2,) half extents of the image in undistorted normalised coordinates, with slack."""
    w, h = cam.size
    K = cam.K
    return slack * np.array([max(K[0, 2], w - 1 - K[0, 2]) / K[0, 0],
                             max(K[1, 2], h - 1 - K[1, 2]) / K[1, 1]])


def _view(cam: Camera, points: np.ndarray, heights_m: np.ndarray, skeleton: Skeleton,
          params: DetectorParams, noise_rng: np.random.Generator, occ_rng: np.random.Generator) -> dict:
    """Everything about the people in one camera that does not involve other detections."""
    T, P, J, _ = points.shape
    Xc = cam.to_camera(points)
    depth = Xc[..., 2]
    front = depth > 0.05
    uv_all = cam.project(points)
    with np.errstate(invalid="ignore", divide="ignore"):
        xn = Xc[..., :2] / np.where(front, depth, np.nan)[..., None]
    # The undistorted check keeps far off-axis points from folding into the image.
    in_view = front & cam.in_image(uv_all) & np.all(np.abs(xn) <= _normalised_limits(cam), axis=-1)
    uv = np.where(in_view[..., None], uv_all, np.nan)
    mid = skeleton.index("MidHip")
    with np.errstate(invalid="ignore", divide="ignore"):
        height_px = np.where(front[..., mid], cam.focal_px * heights_m[None, :] / depth[..., mid], np.nan)

    n_noise = noise_rng.standard_normal((T, P, J, 2))
    n_out = noise_rng.standard_normal((T, P, J, 2))
    u_out = noise_rng.uniform(0, 1, (T, P, J))
    n_conf = noise_rng.standard_normal((T, P, J))
    u_hide = occ_rng.uniform(0, 1, (T, P, J))
    u_jmiss = occ_rng.uniform(0, 1, (T, P, J))
    u_miss = occ_rng.uniform(0, 1, (T, P))

    if params.occlusion:
        occluded = capsule_occlusion(np.where(front[..., None], uv_all, np.nan),
                                     np.where(front, depth, np.nan), heights_m, cam.focal_px, skeleton,
                                     self_occlusion=params.self_occlusion, margin_m=params.occlusion_margin_m)
    else:
        occluded = np.zeros((T, P, J), dtype=bool)
    hidden = occluded & (u_hide < params.occlusion_prob)
    seen_occluded = occluded & ~hidden
    visible = in_view & ~hidden & ~(u_jmiss < params.joint_miss_rate)

    factor = np.array([_JOINT_NOISE.get(n, 1.1) for n in skeleton.joints])
    size = np.nan_to_num(height_px, nan=0.0)[..., None]
    sigma = np.maximum(params.noise_floor_px, params.noise_frac * size) * params.noise_scale * factor
    sigma = sigma * np.where(seen_occluded, params.occluded_noise, 1.0)
    err = sigma[..., None] * n_noise
    outlier = u_out < params.outlier_rate
    if params.noise_scale > 0:
        err = err + np.where(outlier[..., None], params.outlier_frac * size[..., None] * n_out, 0.0)
    uv_det = uv + err
    visible &= cam.in_image(uv_det)
    with np.errstate(invalid="ignore", divide="ignore"):
        rel = np.linalg.norm(err, axis=-1) / np.maximum(size, 1.0)
    conf = (params.conf_max - 3.0 * rel - 0.35 * seen_occluded + params.confidence_jitter * n_conf)
    conf = np.clip(conf, params.conf_min, 1.0)

    detected = (front[..., mid] & (np.nan_to_num(height_px) >= params.min_height_px)
                & (visible.sum(axis=2) >= params.min_joints) & ~(u_miss < params.miss_rate))
    return {
        "uv": uv, "uv_det": uv_det, "conf": conf, "visible": visible, "in_view": in_view,
        "occluded": occluded, "height_px": height_px, "detected": detected,
    }


# ----- pose rows and the errors ----------------------------------------------------------------
class _Rows:
    """The poses of one camera at one frame with their provenance, edited by the error injectors."""

    _FIELDS = ("kp", "owner", "jsrc", "uvt", "source", "height", "flags", "partner", "fused_with", "origin")

    def __init__(self, kp, owner, jsrc, uvt, source, height):
        n = kp.shape[0]
        self.kp, self.owner, self.jsrc, self.uvt = kp, owner, jsrc, uvt
        self.source = source
        self.height = height
        self.flags = np.zeros(n, dtype=np.uint16)
        self.partner = np.full(n, -1, dtype=np.int64)
        self.fused_with = np.full(n, -1, dtype=np.int64)
        self.origin = np.arange(n)  # row of the person in the frame's detected list; -1 for FPs

    def __len__(self) -> int:
        return self.kp.shape[0]

    def present(self) -> np.ndarray:
        return self.owner >= 0

    def clear(self, d: int, joints: np.ndarray) -> None:
        self.kp[d, joints, :2] = np.nan
        self.kp[d, joints, 2] = 0.0
        self.owner[d, joints] = -1
        self.jsrc[d, joints] = -1
        self.uvt[d, joints] = np.nan

    def copy_joints(self, dst: int, src: int, joints: np.ndarray) -> None:
        for arr in (self.kp, self.owner, self.jsrc, self.uvt):
            arr[dst, joints] = arr[src, joints]

    def append(self, d: int) -> int:
        """Duplicate row d at the end; returns the new row's index."""
        for name in self._FIELDS:
            arr = getattr(self, name)
            setattr(self, name, np.concatenate([arr, arr[d:d + 1]]))
        return len(self) - 1

    def extend(self, kp, owner, jsrc, uvt, flags) -> None:
        m = kp.shape[0]
        self.kp = np.concatenate([self.kp, kp])
        self.owner = np.concatenate([self.owner, owner])
        self.jsrc = np.concatenate([self.jsrc, jsrc])
        self.uvt = np.concatenate([self.uvt, uvt])
        self.source = np.concatenate([self.source, np.full(m, -1, np.int64)])
        self.height = np.concatenate([self.height, np.full(m, np.nan)])
        self.flags = np.concatenate([self.flags, np.asarray(flags, np.uint16)])
        self.partner = np.concatenate([self.partner, np.full(m, -1, np.int64)])
        self.fused_with = np.concatenate([self.fused_with, np.full(m, -1, np.int64)])
        self.origin = np.concatenate([self.origin, np.full(m, -1, np.int64)])

    def keep(self, rows: np.ndarray) -> None:
        """Keep (and reorder to) ``rows``; split partners follow."""
        rows = np.asarray(rows, dtype=np.intp)
        where = np.full(len(self), -1, dtype=np.int64)
        where[rows] = np.arange(rows.size)
        for name in self._FIELDS:
            setattr(self, name, getattr(self, name)[rows])
        self.partner = np.where(self.partner >= 0, where[np.maximum(self.partner, 0)], -1)


def _swap_permutations(skeleton: Skeleton) -> dict[int, np.ndarray]:
    """Joint permutation of each swap kind, by its flag bits."""
    pairs = skeleton.limb_pairs
    out = {}
    for bits, groups in ((int(ErrorFlag.SWAP_ARMS), ("arms",)), (int(ErrorFlag.SWAP_LEGS), ("legs",)),
                         (int(ErrorFlag.SWAP_ARMS | ErrorFlag.SWAP_LEGS), ("arms", "legs"))):
        perm = np.arange(skeleton.num_joints)
        for g in groups:
            left, right = pairs[g][:, 0], pairs[g][:, 1]
            perm[left], perm[right] = right, left
        out[bits] = perm
    return out


def _swap_bits(rows: _Rows, skeleton: Skeleton) -> np.ndarray:
    """(D,) swap flag bits read off the provenance (a part keeps only the swaps it shows)."""
    j = np.arange(skeleton.num_joints)
    own = (rows.owner == rows.source[:, None]) & (rows.owner >= 0)
    swapped = own & (rows.jsrc != j[None, :])
    bits = np.zeros(len(rows), dtype=np.uint16)
    for g, flag in (("arms", ErrorFlag.SWAP_ARMS), ("legs", ErrorFlag.SWAP_LEGS)):
        cols = skeleton.limb_pairs[g].reshape(-1)
        bits |= np.where(swapped[:, cols].any(axis=1), int(flag), 0).astype(np.uint16)
    return bits


def _subtrees(skeleton: Skeleton) -> list[tuple[int, np.ndarray, float]]:
    """(parent index, (J,) bool subtree mask of the child, weight) of each split cut."""
    children: dict[str, list[str]] = {}
    for joint, parent, _ in BODY_TREE:
        if parent is not None:
            children.setdefault(parent, []).append(joint)
    out = []
    for parent, child, weight in _SPLIT_CUTS:
        mask = np.zeros(skeleton.num_joints, dtype=bool)
        stack = [child]
        while stack:
            n = stack.pop()
            mask[skeleton.index(n)] = True
            stack.extend(children.get(n, []))
        out.append((skeleton.index(parent), mask, weight))
    return out


def _apply_swaps(rows: _Rows, u: np.ndarray, u_kind: np.ndarray, params: DetectorParams,
                 perms: dict[int, np.ndarray], skeleton: Skeleton) -> None:
    kinds = np.cumsum(params.swap_kinds) / sum(params.swap_kinds)
    bits = [int(ErrorFlag.SWAP_ARMS), int(ErrorFlag.SWAP_LEGS), int(ErrorFlag.SWAP_ARMS | ErrorFlag.SWAP_LEGS)]
    chosen = u < params.swap_rate
    if not chosen.any():
        return
    kind = np.minimum(np.searchsorted(kinds, u_kind, side="right"), 2)
    for k, b in enumerate(bits):
        sel = np.flatnonzero(chosen & (kind == k))
        if sel.size:
            perm = perms[b]
            for name in ("kp", "owner", "jsrc", "uvt"):
                arr = getattr(rows, name)
                arr[sel] = arr[sel][:, perm]
    rows.flags = (rows.flags & ~_SWAP_BITS) | _swap_bits(rows, skeleton)


def _apply_fusions(rows: _Rows, u: np.ndarray, u_limb: np.ndarray, u_two: np.ndarray,
                   params: DetectorParams, limbs: list[np.ndarray]) -> None:
    n = len(rows)
    chosen = np.flatnonzero(u < params.fuse_rate)
    if n < 2 or chosen.size == 0:
        return
    present = rows.present()
    count = np.maximum(present.sum(axis=1), 1)[:, None]
    centre = np.where(present[..., None], rows.kp[..., :2], 0.0).sum(axis=1) / count
    dist = np.linalg.norm(centre[:, None] - centre[None, :], axis=2)
    reach = params.fuse_radius * np.maximum(rows.height[:, None], rows.height[None, :])
    near = (dist < reach) & ~np.eye(n, dtype=bool)
    busy = np.zeros(n, dtype=bool)
    for d in chosen:
        cand = np.flatnonzero(near[d] & ~busy)
        if busy[d] or cand.size == 0:
            continue
        q = cand[np.argmin(dist[d, cand])]
        first = int(u_limb[d] * len(limbs)) % len(limbs)
        picked = [first]
        if u_two[d] < 0.3:
            # A second limb of the other kind (arm with leg), same side.
            picked.append((first + 2) % len(limbs))
        joints = np.concatenate([limbs[k] for k in picked])
        joints = joints[present[q, joints]]
        if joints.size == 0:
            continue
        rows.copy_joints(d, q, joints)
        rows.clear(q, joints)
        rows.flags[d] |= int(ErrorFlag.FUSED)
        rows.flags[q] |= int(ErrorFlag.DONOR)
        rows.fused_with[d] = rows.source[q]
        busy[[d, q]] = True


def _apply_splits(rows: _Rows, u: np.ndarray, u_cut: np.ndarray, u_share: np.ndarray,
                  params: DetectorParams, cuts: list[tuple[int, np.ndarray, float]]) -> bool:
    chosen = np.flatnonzero(u < params.split_rate)
    if chosen.size == 0:
        return False
    present = rows.present()
    split = False
    for d in chosen:
        feasible = [(a, m, w) for a, m, w in cuts
                    if (present[d] & m).sum() >= params.split_min_joints
                    and (present[d] & ~m).sum() >= params.split_min_joints]
        if not feasible:
            continue
        weights = np.cumsum([w for _, _, w in feasible])
        a, mask, _ = feasible[min(int(np.searchsorted(weights, u_cut[d] * weights[-1], side="right")),
                                  len(feasible) - 1)]
        e = rows.append(d)
        rows.clear(d, np.flatnonzero(mask))
        rows.clear(e, np.flatnonzero(~mask))
        rows.flags[[d, e]] |= int(ErrorFlag.SPLIT)
        if u_share[d] < params.split_shared_joint and present[d, a]:
            rows.copy_joints(e, d, np.array([a]))
            rows.flags[e] |= int(ErrorFlag.SHARED_JOINT)
        rows.partner[d], rows.partner[e] = e, d
        split = True
    return split


def _false_positives(count: int, cam: Camera, points_t: np.ndarray, typical_px: float,
                     params: DetectorParams, rng: np.random.Generator, J: int):
    """``count`` false poses: real body shapes seen from a random side, at random image places."""
    w, h = cam.size
    kp, flags = [], []
    for _ in range(count):
        body = points_t[rng.integers(points_t.shape[0])]
        ghost = rng.uniform() < params.ghost_fraction
        target = typical_px * (rng.uniform(0.15, 0.4) if ghost else rng.uniform(0.6, 1.3))
        yaw = rng.uniform(-np.pi, np.pi)
        centre = np.array([rng.uniform(0.1, 0.9) * w, rng.uniform(0.2, 0.8) * h])
        keep_p = rng.uniform(0.5, 1.0)
        keep = rng.uniform(0, 1, J) < keep_p
        noise = rng.standard_normal((J, 2))
        conf = rng.uniform(params.conf_min, 0.7, J)
        rel = body - body.mean(axis=0)
        side = -(np.sin(yaw) * rel[:, 0] + np.cos(yaw) * rel[:, 1])
        up = -rel[:, 2]
        span = max(np.ptp(rel[:, 2]), 1e-6)
        uv = centre + np.stack([side, up], axis=1) * (target / span) + 0.02 * target * noise
        keep &= cam.in_image(uv)
        if keep.sum() < max(3, int(params.min_joints)):
            continue
        arr = np.full((J, 3), np.nan)
        arr[:, 2] = 0.0
        arr[keep, :2] = uv[keep]
        arr[keep, 2] = conf[keep]
        kp.append(arr)
        flags.append(int(ErrorFlag.FALSE_POSITIVE) | (int(ErrorFlag.GHOST) if ghost else 0))
    if not kp:
        return np.zeros((0, J, 3)), []
    return np.stack(kp), flags


def simulate_detections(rig: Rig, skeleton: Skeleton, points: np.ndarray, heights_m: np.ndarray,
                        person_ids: np.ndarray, frames: np.ndarray, params: DetectorParams,
                        rng: np.random.Generator, camera_time: np.ndarray | None = None,
                        ) -> tuple[list[FrameDetections], list[FrameTruth]]:
    """Detect 2D poses of people in every camera and frame, with errors, and record the truth.

    Parameters
    ----------
    rig : Rig
    skeleton : Skeleton (body25)
    points : (T, P, J, 3) float, metres
        The people.
    heights_m : (P,) float, metres
        Standing heights (apparent size, capsule radii).
    person_ids : (P,) int >= 0
    frames : (T,) int, frame numbers
    params : DetectorParams
    rng : numpy.random.Generator
        The only source of randomness; independent streams serve noise, occlusion, errors, false
        positives and shuffling, so that changing an error rate leaves the noise as it was.
    camera_time : (C, T) int, optional
        Cameras out of step: camera c's frame t shows ``points[camera_time[c, t]]`` (rows of
        ``points``, which may then hold more than T instants); the truth's points are the first
        camera's, ``points[camera_time[0]]``. Default: every camera shows ``points[t]``.

    Returns
    -------
    detections : list of FrameDetections, one per frame: per camera (D_c, J, 3) x px, y px,
        confidence, NaN coordinates and confidence 0 where a joint is missing.
    truth : list of FrameTruth, aligned with ``detections``.
    """
    points = np.asarray(points, dtype=float)
    if camera_time is None:
        seen = [points] * len(rig)
    else:
        seen = [points[np.asarray(rows, dtype=np.intp)] for rows in camera_time]
    points = seen[0]
    T, P, J, _ = points.shape
    person_ids = np.asarray(person_ids, dtype=np.int64)
    heights_m = np.asarray(heights_m, dtype=float)
    noise_rng, occ_rng, err_rng, fp_rng, shuffle_rng = rng.spawn(5)
    if params.noise_seed is not None:
        noise_rng = np.random.default_rng(params.noise_seed)
    perms = _swap_permutations(skeleton)
    cuts = _subtrees(skeleton)
    limbs = [np.array([skeleton.index(n) for n in names]) for names in _FUSE_LIMBS]
    jidx = np.arange(J)

    views = [_view(cam, seen[c], heights_m, skeleton, params, noise_rng, occ_rng) for c, cam in enumerate(rig)]
    per_cam_rows: list[list[_Rows]] = []
    for c, cam in enumerate(rig):
        v = views[c]
        u = err_rng.uniform(0, 1, (8, T, P))
        fp_counts = fp_rng.poisson(params.fp_rate, T) if params.fp_rate > 0 else np.zeros(T, int)
        sizes = v["height_px"][v["detected"]]
        typical = float(np.median(sizes)) if sizes.size else 0.3 * cam.size[1]
        out = []
        for t in range(T):
            idx = np.flatnonzero(v["detected"][t])
            vis = v["visible"][t, idx]
            kp = np.concatenate([v["uv_det"][t, idx], v["conf"][t, idx][..., None]], axis=-1)
            kp[~vis] = (np.nan, np.nan, 0.0)
            rows = _Rows(kp, np.where(vis, person_ids[idx][:, None], -1), np.where(vis, jidx[None, :], -1),
                         np.where(vis[..., None], v["uv"][t, idx], np.nan), person_ids[idx].copy(),
                         v["height_px"][t, idx].copy())
            _apply_swaps(rows, u[0, t, idx], u[1, t, idx], params, perms, skeleton)
            _apply_fusions(rows, u[2, t, idx], u[3, t, idx], u[4, t, idx], params, limbs)
            nonempty = rows.present().any(axis=1)
            if not nonempty.all():
                rows.keep(np.flatnonzero(nonempty))  # donors left without a joint
            o = idx[rows.origin]
            if _apply_splits(rows, u[5, t, o], u[6, t, o], u[7, t, o], params, cuts):
                # A part keeps only the swaps and foreign joints it shows.
                own = rows.present() & (rows.owner != rows.source[:, None])
                fused = np.where(own.any(axis=1), int(ErrorFlag.FUSED), 0).astype(np.uint16)
                kept = rows.flags & ~_SWAP_BITS & ~np.uint16(ErrorFlag.FUSED)
                rows.flags = kept | _swap_bits(rows, skeleton) | fused
                rows.fused_with = np.where((rows.flags & int(ErrorFlag.FUSED)) != 0, rows.fused_with, -1)
            if fp_counts[t]:
                fkp, fflags = _false_positives(int(fp_counts[t]), cam, seen[c][t], typical, params, fp_rng, J)
                m = fkp.shape[0]
                rows.extend(fkp, np.full((m, J), -1, np.int64), np.full((m, J), -1, np.int64),
                            np.full((m, J, 2), np.nan), fflags)
            order = shuffle_rng.permutation(len(rows)) if params.shuffle else np.arange(len(rows))
            rows.keep(order)
            out.append(rows)
        per_cam_rows.append(out)

    detections, truth = [], []
    for t in range(T):
        next_unique = -1
        cams, poses = [], []
        for c in range(len(rig)):
            rows = per_cam_rows[c][t]
            labels = majority_labels(rows.owner, params.label_share)
            neg = np.flatnonzero(labels < 0)
            labels[neg] = next_unique - np.arange(neg.size)
            next_unique -= neg.size
            poses.append(rows.kp)
            cams.append(CameraTruth(labels, rows.source, rows.owner, rows.jsrc, rows.flags, rows.partner,
                                    rows.fused_with, rows.uvt))
        frame = int(frames[t])
        detections.append(FrameDetections(frame, tuple(poses)))
        truth.append(FrameTruth(
            frame, points[t], person_ids, tuple(cams),
            np.stack([v["in_view"][t] for v in views]), np.stack([v["occluded"][t] for v in views]),
            np.stack([v["detected"][t] for v in views]), np.stack([v["height_px"][t] for v in views]),
        ))
    return detections, truth
