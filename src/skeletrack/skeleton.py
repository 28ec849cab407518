"""Keypoint layouts of common 2D detectors and of the Shelf/Campus ground truth.

A :class:`Skeleton` is a named, ordered list of joints with bones and left/right pairs. Joint names
are shared across layouts (OpenPose spelling: ``RShoulder``, ``LKnee``...), so converting between
layouts is a lookup by name. Every layout also has nominal bone lengths, taken from one reference
body (:data:`REFERENCE_BODY_M`, a 1.75 m adult standing upright), used to reject implausible
triangulations and to build synthetic people.

Layouts: ``body25`` (OpenPose BODY_25), ``body25b`` (OpenPose's experimental BODY_25B, Pose2Sim's
default), ``coco17``, ``halpe26``, ``coco133`` (COCO-WholeBody: the 23 body and foot joints are used,
the face and hand points are carried along) and ``shelf14`` (the TUM Shelf/Campus ground truth).
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

__all__ = [
    "Skeleton",
    "SKELETONS",
    "REFERENCE_BODY_M",
    "get_skeleton",
    "guess_skeleton",
    "convert",
    "to_shelf14",
    "HEAD_MODEL",
    "HEAD_MODELS",
]

# Reference body in metres, z up, facing +x, left side at +y (a 1.75 m adult, arms hanging).
# Proportions follow common anthropometric tables (Winter, "Biomechanics and Motor Control of
# Human Movement", segment lengths as fractions of height).
REFERENCE_BODY_M: dict[str, tuple[float, float, float]] = {
    "HeadTop": (0.00, 0.0, 1.75),
    "Nose": (0.10, 0.0, 1.62),
    "REye": (0.08, -0.033, 1.665),
    "LEye": (0.08, 0.033, 1.665),
    "REar": (0.00, -0.075, 1.635),
    "LEar": (0.00, 0.075, 1.635),
    "HeadBottom": (0.02, 0.0, 1.53),
    "UpperNeck": (0.00, 0.0, 1.53),
    "Neck": (0.00, 0.0, 1.45),
    "RShoulder": (0.00, -0.185, 1.44),
    "LShoulder": (0.00, 0.185, 1.44),
    "RElbow": (0.00, -0.205, 1.14),
    "LElbow": (0.00, 0.205, 1.14),
    "RWrist": (0.03, -0.215, 0.89),
    "LWrist": (0.03, 0.215, 0.89),
    "MidHip": (0.00, 0.0, 0.94),
    "RHip": (0.00, -0.095, 0.94),
    "LHip": (0.00, 0.095, 0.94),
    "RKnee": (0.01, -0.10, 0.50),
    "LKnee": (0.01, 0.10, 0.50),
    "RAnkle": (-0.01, -0.10, 0.085),
    "LAnkle": (-0.01, 0.10, 0.085),
    "RHeel": (-0.06, -0.10, 0.025),
    "LHeel": (-0.06, 0.10, 0.025),
    "RBigToe": (0.16, -0.08, 0.015),
    "LBigToe": (0.16, 0.08, 0.015),
    "RSmallToe": (0.14, -0.135, 0.015),
    "LSmallToe": (0.14, 0.135, 0.015),
}

_ARM = ("Shoulder", "Elbow", "Wrist")
_LEG = ("Hip", "Knee", "Ankle", "BigToe", "SmallToe", "Heel")


@dataclass(frozen=True)
class Skeleton:
    """An ordered keypoint layout.

    Parameters
    ----------
    name : str
        Registry name (``"body25"``).
    joints : tuple of str
        Joint names in the detector's order.
    bones : tuple of (int, int)
        Pairs of joint indices joined by a rigid segment (a tree over the body joints).
    extra : int
        Number of further keypoints carried after the named joints (face and hands of
        whole-body layouts); they are passed through but never triangulated as body joints.
    """

    name: str
    joints: tuple[str, ...]
    bones: tuple[tuple[int, int], ...]
    extra: int = 0
    description: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        # Tuples whatever a script passes: a skeleton is hashable (stage caches are keyed on it).
        object.__setattr__(self, "joints", tuple(self.joints))
        object.__setattr__(self, "bones", tuple((int(a), int(b)) for a, b in self.bones))
        if len(set(self.joints)) != len(self.joints):
            raise ValueError(f"skeleton {self.name}: duplicate joint names")
        for a, b in self.bones:
            if not (0 <= a < len(self.joints) and 0 <= b < len(self.joints)) or a == b:
                raise ValueError(f"skeleton {self.name}: bad bone ({a}, {b})")

    @property
    def num_joints(self) -> int:
        """Number of named joints J."""
        return len(self.joints)

    @property
    def num_keypoints(self) -> int:
        """Number of keypoints a detector writes per person (named joints plus extras)."""
        return len(self.joints) + self.extra

    def index(self, joint: str) -> int:
        """Index of a joint by name; ``KeyError`` with the nearest names if unknown."""
        try:
            return self.joints.index(joint)
        except ValueError:
            near = difflib.get_close_matches(joint, self.joints, n=3)
            raise KeyError(f"skeleton {self.name} has no joint {joint!r}; did you mean {near}?") from None

    def has(self, joint: str) -> bool:
        return joint in self.joints

    @cached_property
    def flip_index(self) -> np.ndarray:
        """(J,) int: index of each joint's mirror image (itself for central joints)."""
        out = np.arange(self.num_joints)
        for j, name in enumerate(self.joints):
            if name[:1] in "LR" and name[1:2].isupper():
                twin = ("R" if name[0] == "L" else "L") + name[1:]
                if twin in self.joints:
                    out[j] = self.joints.index(twin)
        return out

    @cached_property
    def limb_pairs(self) -> dict[str, np.ndarray]:
        """Left/right limb groups for swap correction (paper 3.2, Eq. 7).

        Returns ``{"arms": (P, 2) int, "legs": (P, 2) int}``: pairs (left index, right index) of the
        joints that a left/right limb swap exchanges. A group is absent when the layout lacks it.
        """
        groups = {}
        for label, parts in (("arms", _ARM), ("legs", _LEG)):
            pairs = [
                (self.joints.index("L" + p), self.joints.index("R" + p))
                for p in parts
                if "L" + p in self.joints and "R" + p in self.joints
            ]
            if pairs:
                groups[label] = np.asarray(pairs, dtype=np.intp)
        return groups

    def limb_orientations(self, groups: tuple[str, ...] | None = None) -> np.ndarray:
        """Joint permutations exchanging every combination of left/right limb groups.

        Parameters
        ----------
        groups : tuple of names of :attr:`limb_pairs`, default all of them in its order

        Returns
        -------
        (2 ** G, J) int: row v maps each joint to the one it faces when the groups g whose bit
        ``1 << g`` is set in v are exchanged (row 0 is the identity). Each row is its own inverse.
        """
        groups = tuple(self.limb_pairs) if groups is None else tuple(groups)
        cache = self._orientations
        if groups not in cache:
            perms = np.tile(np.arange(self.num_joints, dtype=np.intp), (2 ** len(groups), 1))
            for v in range(len(perms)):
                for g, name in enumerate(groups):
                    if (v >> g) & 1:
                        pairs = self.limb_pairs[name]
                        perms[v, pairs[:, 0]], perms[v, pairs[:, 1]] = pairs[:, 1], pairs[:, 0]
            perms.flags.writeable = False
            cache[groups] = perms
        return cache[groups]

    @cached_property
    def _orientations(self) -> dict[tuple[str, ...], np.ndarray]:
        return {}

    @cached_property
    def nominal_bone_lengths_m(self) -> np.ndarray:
        """(B,) float64, metres: each bone's length on :data:`REFERENCE_BODY_M`; NaN if unknown."""
        out = np.full(len(self.bones), np.nan)
        for i, (a, b) in enumerate(self.bones):
            pa = REFERENCE_BODY_M.get(self.joints[a])
            pb = REFERENCE_BODY_M.get(self.joints[b])
            if pa is not None and pb is not None:
                out[i] = float(np.linalg.norm(np.subtract(pa, pb)))
        return out

    @cached_property
    def bone_array(self) -> np.ndarray:
        """(B, 2) int: the bones as an array."""
        return np.asarray(self.bones, dtype=np.intp).reshape(-1, 2)

    def reference_pose(self) -> np.ndarray:
        """(J, 3) float64, metres: the reference body in this layout (NaN where unknown)."""
        return np.array([REFERENCE_BODY_M.get(n, (np.nan,) * 3) for n in self.joints], dtype=float)


def _bones(joints: tuple[str, ...], pairs: list[tuple[str, str]]) -> tuple[tuple[int, int], ...]:
    return tuple((joints.index(a), joints.index(b)) for a, b in pairs)


_LIMB_BONES = [
    ("RShoulder", "RElbow"), ("RElbow", "RWrist"),
    ("LShoulder", "LElbow"), ("LElbow", "LWrist"),
    ("RHip", "RKnee"), ("RKnee", "RAnkle"),
    ("LHip", "LKnee"), ("LKnee", "LAnkle"),
]
_FEET_BONES = [
    ("RAnkle", "RBigToe"), ("RBigToe", "RSmallToe"), ("RAnkle", "RHeel"),
    ("LAnkle", "LBigToe"), ("LBigToe", "LSmallToe"), ("LAnkle", "LHeel"),
]

_BODY25 = (
    "Nose", "Neck", "RShoulder", "RElbow", "RWrist", "LShoulder", "LElbow", "LWrist", "MidHip",
    "RHip", "RKnee", "RAnkle", "LHip", "LKnee", "LAnkle", "REye", "LEye", "REar", "LEar",
    "LBigToe", "LSmallToe", "LHeel", "RBigToe", "RSmallToe", "RHeel",
)
_BODY25B = (
    "Nose", "LEye", "REye", "LEar", "REar", "LShoulder", "RShoulder", "LElbow", "RElbow", "LWrist",
    "RWrist", "LHip", "RHip", "LKnee", "RKnee", "LAnkle", "RAnkle", "UpperNeck", "HeadTop",
    "LBigToe", "LSmallToe", "LHeel", "RBigToe", "RSmallToe", "RHeel",
)
_COCO17 = (
    "Nose", "LEye", "REye", "LEar", "REar", "LShoulder", "RShoulder", "LElbow", "RElbow", "LWrist",
    "RWrist", "LHip", "RHip", "LKnee", "RKnee", "LAnkle", "RAnkle",
)
_HALPE26 = _COCO17 + (
    "HeadTop", "Neck", "MidHip", "LBigToe", "RBigToe", "LSmallToe", "RSmallToe", "LHeel", "RHeel",
)
_COCO133_BODY = _COCO17 + ("LBigToe", "LSmallToe", "LHeel", "RBigToe", "RSmallToe", "RHeel")
_SHELF14 = (
    "RAnkle", "RKnee", "RHip", "LHip", "LKnee", "LAnkle", "RWrist", "RElbow", "RShoulder",
    "LShoulder", "LElbow", "LWrist", "HeadBottom", "HeadTop",
)
_COCO_FACE = [
    ("Nose", "LEye"), ("Nose", "REye"), ("LEye", "LEar"), ("REye", "REar"),
]

SKELETONS: dict[str, Skeleton] = {
    s.name: s
    for s in (
        Skeleton(
            "body25",
            _BODY25,
            _bones(
                _BODY25,
                [("Neck", "MidHip"), ("Neck", "RShoulder"), ("Neck", "LShoulder"),
                 ("MidHip", "RHip"), ("MidHip", "LHip"), ("Neck", "Nose"),
                 ("Nose", "REye"), ("REye", "REar"), ("Nose", "LEye"), ("LEye", "LEar")]
                + _LIMB_BONES + _FEET_BONES,
            ),
            description="OpenPose BODY_25",
        ),
        Skeleton(
            "body25b",
            _BODY25B,
            _bones(
                _BODY25B,
                [("UpperNeck", "RShoulder"), ("UpperNeck", "LShoulder"), ("UpperNeck", "HeadTop"),
                 ("UpperNeck", "Nose"), ("RShoulder", "RHip"), ("LShoulder", "LHip"),
                 ("RHip", "LHip")] + _COCO_FACE + _LIMB_BONES + _FEET_BONES,
            ),
            description="OpenPose BODY_25B (experimental model; Pose2Sim's default)",
        ),
        Skeleton(
            "coco17",
            _COCO17,
            _bones(
                _COCO17,
                [("LShoulder", "RShoulder"), ("RShoulder", "RHip"), ("LShoulder", "LHip"),
                 ("RHip", "LHip")] + _COCO_FACE + _LIMB_BONES,
            ),
            description="COCO-17 keypoints (mmpose, rtmlib, Detectron2, YOLO-pose, HRNet)",
        ),
        Skeleton(
            "halpe26",
            _HALPE26,
            _bones(
                _HALPE26,
                [("Neck", "HeadTop"), ("Neck", "Nose"), ("Neck", "RShoulder"),
                 ("Neck", "LShoulder"), ("Neck", "MidHip"), ("MidHip", "RHip"),
                 ("MidHip", "LHip")] + _COCO_FACE + _LIMB_BONES + _FEET_BONES,
            ),
            description="HALPE-26 (AlphaPose, RTMPose body+feet)",
        ),
        Skeleton(
            "coco133",
            _COCO133_BODY,
            _bones(
                _COCO133_BODY,
                [("LShoulder", "RShoulder"), ("RShoulder", "RHip"), ("LShoulder", "LHip"),
                 ("RHip", "LHip")] + _COCO_FACE + _LIMB_BONES + _FEET_BONES,
            ),
            extra=133 - 23,
            description="COCO-WholeBody 133 (body and feet used; 68 face and 42 hand points carried)",
        ),
        Skeleton(
            "shelf14",
            _SHELF14,
            _bones(
                _SHELF14,
                [("HeadBottom", "HeadTop"), ("HeadBottom", "RShoulder"),
                 ("HeadBottom", "LShoulder"), ("RShoulder", "RHip"), ("LShoulder", "LHip"),
                 ("RHip", "LHip")] + _LIMB_BONES,
            ),
            description="TUM Shelf / Campus ground truth (14 joints)",
        ),
    )
}

_ALIASES = {
    "body_25": "body25", "openpose": "body25", "body_25b": "body25b", "coco": "coco17",
    "coco_17": "coco17", "halpe": "halpe26", "halpe_26": "halpe26", "coco_133": "coco133",
    "wholebody": "coco133", "shelf": "shelf14", "campus": "shelf14", "shelf_14": "shelf14",
}


def get_skeleton(name: str | Skeleton) -> Skeleton:
    """Look a layout up by name (case-insensitive, ``BODY_25`` and ``body25`` alike).

    Raises
    ------
    ValueError
        If the name is unknown; the message suggests the nearest names and lists the known ones.
    """
    if isinstance(name, Skeleton):
        return name
    typed = str(name).strip().lower().replace("-", "_")
    key = _ALIASES.get(typed, typed)
    if key not in SKELETONS:
        matches = difflib.get_close_matches(typed, sorted(SKELETONS) + sorted(_ALIASES), n=4, cutoff=0.6)
        near = list(dict.fromkeys(_ALIASES.get(m, m) for m in matches))[:3]  # aliases as their layout
        hint = f"did you mean {' or '.join(repr(n) for n in near)}? " if near else ""
        raise ValueError(f"unknown skeleton {name!r}; {hint}known: {', '.join(sorted(SKELETONS))}")
    return SKELETONS[key]


def guess_skeleton(num_keypoints: int) -> Skeleton:
    """The layout a detector writing ``num_keypoints`` points per person uses.

    25 points are ambiguous (BODY_25 and BODY_25B) and resolve to BODY_25, the OpenPose default;
    pass the skeleton explicitly for BODY_25B.

    Raises
    ------
    ValueError
        If no layout has that many keypoints.
    """
    by_count = {17: "coco17", 25: "body25", 26: "halpe26", 133: "coco133", 14: "shelf14"}
    if num_keypoints not in by_count:
        known = ", ".join(f"{n} ({by_count[n]})" for n in sorted(by_count))
        raise ValueError(f"{num_keypoints} keypoints per person match no known skeleton; known: {known}")
    return SKELETONS[by_count[num_keypoints]]


def _mean_of(points: np.ndarray, skel: Skeleton, names: tuple[str, ...]) -> np.ndarray:
    """Mean of the named joints that exist and are finite; NaN where none is. (..., 3)."""
    idx = [skel.index(n) for n in names if skel.has(n)]
    if not idx:
        return np.full(points.shape[:-2] + (points.shape[-1],), np.nan)
    sub = points[..., idx, :]
    ok = np.all(np.isfinite(sub), axis=-1)
    count = ok.sum(axis=-1)
    total = np.where(ok[..., None], sub, 0.0).sum(axis=-2)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count[..., None] > 0, total / count[..., None], np.nan)


def _derived(points: np.ndarray, skel: Skeleton, name: str) -> np.ndarray:
    """A joint the source layout may lack, from the ones it has (..., 3); NaN if impossible."""
    if skel.has(name):
        return points[..., skel.index(name), :]
    if name == "MidHip":
        both = _mean_of(points, skel, ("LHip",)), _mean_of(points, skel, ("RHip",))
        return np.where(np.isfinite(both[0]) & np.isfinite(both[1]), (both[0] + both[1]) / 2, np.nan)
    if name == "Neck":
        both = _mean_of(points, skel, ("LShoulder",)), _mean_of(points, skel, ("RShoulder",))
        return np.where(np.isfinite(both[0]) & np.isfinite(both[1]), (both[0] + both[1]) / 2, np.nan)
    return np.full(points.shape[:-2] + (points.shape[-1],), np.nan)


def convert(points: np.ndarray, source: Skeleton | str, target: Skeleton | str) -> np.ndarray:
    """Re-order keypoints from one layout to another by joint name.

    Joints the target has and the source lacks are derived where the body defines them (MidHip
    from the hips, Neck from the shoulders) and NaN otherwise. Use :func:`to_shelf14` for the
    Shelf layout, whose head joints need a model.

    Parameters
    ----------
    points : (..., J_source, D) float
        Keypoints (any trailing dimension: 2D, 3D, or with confidence).
    source, target : Skeleton or str

    Returns
    -------
    (..., J_target, D) float64
    """
    src, dst = get_skeleton(source), get_skeleton(target)
    points = np.asarray(points, dtype=float)
    if points.shape[-2] < src.num_joints:
        raise ValueError(f"points must have {src.num_joints} joints for {src.name}; got shape {points.shape}")
    out = [_derived(points, src, name) for name in dst.joints]
    return np.stack(out, axis=-2)


@dataclass(frozen=True)
class HeadModel:
    """How the Shelf/Campus head joints are built from a detector's face keypoints.

    Shelf annotates a "bottom of head" (about where head meets neck) and a "top of head"; BODY_25
    and COCO have neither. The default is the literature's heuristic that the Shelf data's README
    gives (``style="facing"``), in metres:

    - shoulder centre ``S`` = midpoint of the shoulders (else BODY_25's Neck); ear centre ``E`` =
      midpoint of the ears (else of the eyes, else the nose);
    - bottom of head = ``S + bottom_fraction * (E - S)`` (halfway);
    - facing direction ``f`` = horizontal unit vector from ``E`` to the nose (else the normal of
      the shoulder line, forwards by the nose or the eyes), ``up`` = world +z;
    - top of head = bottom + ``top_forward_m * f`` + ``top_up_m * up`` (0.125 m and 0.145 m).

    ``style="axis"`` instead puts the top ``top_up_m`` beyond ``E`` along the line from ``S`` through
    ``E`` (a model that follows a bent-over head, for scenes whose z axis is not up).
    A layout that has ``HeadTop`` (BODY_25B, HALPE-26) uses it directly, and BODY_25B's
    ``UpperNeck`` stands for the bottom of the head. The head is one of the ten PCP parts, so the
    model moves the headline figure: BENCHMARKS.md compares the two.
    """

    style: str = "facing"
    bottom_fraction: float = 0.5
    top_forward_m: float = 0.125
    top_up_m: float = 0.145

    def __post_init__(self) -> None:
        if self.style not in ("facing", "axis"):
            raise ValueError(f"head model style must be 'facing' or 'axis'; got {self.style!r}")


HEAD_MODEL = HeadModel()

#: The head models by name, as ``skeletrack evaluate --head`` and ``benchmarks/shelf.py --head`` offer them.
HEAD_MODELS = {"facing": HEAD_MODEL, "axis": HeadModel(style="axis", top_up_m=0.12)}


def _facing(points: np.ndarray, skel: Skeleton, centre: np.ndarray) -> np.ndarray:
    """Horizontal unit facing direction (..., 3): ears to nose, else the shoulder line's normal."""
    nose = _mean_of(points, skel, ("Nose",))
    f = nose - centre
    f[..., 2] = 0.0
    left, right = _mean_of(points, skel, ("LShoulder",)), _mean_of(points, skel, ("RShoulder",))
    across = left - right
    # With z up, a body facing +x has its left shoulder at +y: (y, -x) of (L - R) faces forwards.
    normal = np.stack([across[..., 1], -across[..., 0], np.zeros_like(across[..., 0])], axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        n_f = np.linalg.norm(f, axis=-1, keepdims=True)
        f = np.where(np.isfinite(n_f) & (n_f > 1e-6), f / n_f, np.nan)
        n_n = np.linalg.norm(normal, axis=-1, keepdims=True)
        normal = normal / n_n
    return np.where(np.isfinite(f), f, normal)


def to_shelf14(points: np.ndarray, source: Skeleton | str, head: HeadModel = HEAD_MODEL) -> np.ndarray:
    """Convert 3D joints to the 14-joint Shelf/Campus layout for evaluation.

    Parameters
    ----------
    points : (..., J, 3) float, metres
        Joints in the ``source`` layout, NaN where missing.
    source : Skeleton or str
    head : HeadModel
        The head-joint model (see :class:`HeadModel`).

    Returns
    -------
    (..., 14, 3) float64, metres; NaN where a joint cannot be formed.
    """
    src = get_skeleton(source)
    points = np.asarray(points, dtype=float)
    if src.name == "shelf14":
        return points.copy()
    out = convert(points, src, "shelf14")
    left, right = _mean_of(points, src, ("LShoulder",)), _mean_of(points, src, ("RShoulder",))
    shoulders = np.where(np.isfinite(left) & np.isfinite(right), (left + right) / 2, _mean_of(points, src, ("Neck",)))
    centre = _mean_of(points, src, ("LEar", "REar"))
    for fallback in (("LEye", "REye"), ("Nose",)):
        centre = np.where(np.isfinite(centre), centre, _mean_of(points, src, fallback))
    bottom = shoulders + head.bottom_fraction * (centre - shoulders)
    with np.errstate(invalid="ignore", divide="ignore"):
        if head.style == "axis":
            axis = centre - shoulders
            axis = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
            top = centre + head.top_up_m * axis
        else:
            top = bottom + head.top_forward_m * _facing(points, src, centre) + head.top_up_m * np.array([0.0, 0.0, 1.0])
    if src.has("UpperNeck"):
        upper = points[..., src.index("UpperNeck"), :]
        bottom = np.where(np.isfinite(upper), upper, bottom)
    if src.has("HeadTop"):
        given = points[..., src.index("HeadTop"), :]
        top = np.where(np.isfinite(given), given, top)
    out[..., 12, :] = bottom
    out[..., 13, :] = top
    return out
