"""Articulated bodies in the BODY_25 layout: a kinematic tree, joint angles and gait curves.

A person is the reference body (:data:`~skeletrack.skeleton.REFERENCE_BODY_M`) scaled to their
height, cut into rigid segments. Every joint is its parent joint plus a fixed rest offset turned by
its segment's rotation, so every bone of ``body25`` keeps its length exactly over time (rotations
preserve length; the refinement stage relies on constant bones and the truth must have them).

Body frame: x forward, y left, z up, origin at the pelvis (``MidHip``). Angles are radians;
positive flexion swings a limb forward (knees: the shank backward), positive lean tilts the trunk
forward.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from ..skeleton import REFERENCE_BODY_M, Skeleton, get_skeleton

__all__ = [
    "BODY_TREE",
    "ANGLE_NAMES",
    "rest_pose",
    "articulate",
    "gait_angles",
    "place_on_ground",
]

_REFERENCE_HEIGHT_M = 1.75

# (joint, parent joint, segment whose rotation turns the rest offset parent -> joint), parents
# first. Every edge is a body25 bone, and every body25 bone is an edge.
BODY_TREE: tuple[tuple[str, str | None, str], ...] = (
    ("MidHip", None, "root"),
    ("RHip", "MidHip", "pelvis"),
    ("LHip", "MidHip", "pelvis"),
    ("Neck", "MidHip", "torso"),
    ("RShoulder", "Neck", "torso"),
    ("LShoulder", "Neck", "torso"),
    ("Nose", "Neck", "head"),
    ("REye", "Nose", "head"),
    ("LEye", "Nose", "head"),
    ("REar", "REye", "head"),
    ("LEar", "LEye", "head"),
    ("RElbow", "RShoulder", "r_upper_arm"),
    ("RWrist", "RElbow", "r_forearm"),
    ("LElbow", "LShoulder", "l_upper_arm"),
    ("LWrist", "LElbow", "l_forearm"),
    ("RKnee", "RHip", "r_thigh"),
    ("RAnkle", "RKnee", "r_shank"),
    ("RBigToe", "RAnkle", "r_foot"),
    ("RSmallToe", "RBigToe", "r_foot"),
    ("RHeel", "RAnkle", "r_foot"),
    ("LKnee", "LHip", "l_thigh"),
    ("LAnkle", "LKnee", "l_shank"),
    ("LBigToe", "LAnkle", "l_foot"),
    ("LSmallToe", "LBigToe", "l_foot"),
    ("LHeel", "LAnkle", "l_foot"),
)

#: Joint angles :func:`articulate` reads, radians, each (T, P); absent ones are 0.
ANGLE_NAMES: tuple[str, ...] = (
    "pelvis_yaw", "pelvis_roll", "torso_yaw", "torso_lean", "torso_roll", "head_yaw", "head_pitch",
    "r_shoulder_flex", "l_shoulder_flex", "r_shoulder_abd", "l_shoulder_abd", "r_elbow", "l_elbow",
    "r_hip_flex", "l_hip_flex", "r_hip_abd", "l_hip_abd", "r_knee", "l_knee", "r_ankle", "l_ankle",
)

_FEET = ("RHeel", "LHeel", "RBigToe", "LBigToe", "RSmallToe", "LSmallToe")


def _rot(axis: str, angle: np.ndarray) -> np.ndarray:
    """(...,) angles to (..., 3, 3) rotations about a body axis."""
    c, s = np.cos(angle), np.sin(angle)
    o, i = np.zeros_like(c), np.ones_like(c)
    if axis == "x":
        rows = ((i, o, o), (o, c, -s), (o, s, c))
    elif axis == "y":
        rows = ((c, o, s), (o, i, o), (-s, o, c))
    else:
        rows = ((c, -s, o), (s, c, o), (o, o, i))
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def rest_pose(heights_m: np.ndarray, width_factor: np.ndarray | None = None,
              skeleton: Skeleton | str = "body25") -> np.ndarray:
    """Reference bodies scaled to each person's height, standing upright, facing +x.

    Parameters
    ----------
    heights_m : (P,) float, metres
        Standing heights.
    width_factor : (P,) float, optional
        Extra scale of the lateral (y) extent, a per-person build (default 1).
    skeleton : Skeleton or str
        Must be ``body25``.

    Returns
    -------
    (P, J, 3) float64, metres, in the body frame with the feet at z = 0.
    """
    skel = get_skeleton(skeleton)
    if skel.name != "body25":
        raise ValueError(f"synthetic bodies are built in the body25 layout; got {skel.name}")
    heights_m = np.asarray(heights_m, dtype=float).reshape(-1)
    if np.any(~np.isfinite(heights_m)) or np.any(heights_m <= 0):
        raise ValueError(f"heights_m must be positive; got {heights_m.tolist()}")
    width = np.ones_like(heights_m) if width_factor is None else np.asarray(width_factor, float).reshape(-1)
    ref = np.array([REFERENCE_BODY_M[n] for n in skel.joints])
    scale = heights_m / _REFERENCE_HEIGHT_M
    out = ref[None] * scale[:, None, None]
    out[..., 1] *= width[:, None]
    return out


def _segment_rotations(heading: np.ndarray, a: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """World rotation of every segment, (T, P, 3, 3), from the heading and the joint angles."""
    zero = np.zeros_like(heading)

    def ang(name: str) -> np.ndarray:
        return a.get(name, zero)

    yaw = _rot("z", heading)
    seg = {
        "pelvis": yaw @ _rot("z", ang("pelvis_yaw")) @ _rot("x", ang("pelvis_roll")),
        "torso": (yaw @ _rot("z", ang("torso_yaw")) @ _rot("y", ang("torso_lean"))
                  @ _rot("x", ang("torso_roll"))),
    }
    seg["head"] = seg["torso"] @ _rot("z", ang("head_yaw")) @ _rot("y", ang("head_pitch"))
    for side, sign in (("r", -1.0), ("l", 1.0)):
        # Flexion is a rotation about -y (forward swing); abduction moves the limb outwards.
        upper = (seg["torso"] @ _rot("y", -ang(f"{side}_shoulder_flex"))
                 @ _rot("x", sign * ang(f"{side}_shoulder_abd")))
        seg[f"{side}_upper_arm"] = upper
        seg[f"{side}_forearm"] = upper @ _rot("y", -ang(f"{side}_elbow"))
        thigh = (seg["pelvis"] @ _rot("y", -ang(f"{side}_hip_flex"))
                 @ _rot("x", sign * ang(f"{side}_hip_abd")))
        seg[f"{side}_thigh"] = thigh
        shank = thigh @ _rot("y", ang(f"{side}_knee"))
        seg[f"{side}_shank"] = shank
        seg[f"{side}_foot"] = shank @ _rot("y", -ang(f"{side}_ankle"))
    return seg


def articulate(rest: np.ndarray, angles: Mapping[str, np.ndarray], heading: np.ndarray,
               root: np.ndarray, skeleton: Skeleton | str = "body25") -> np.ndarray:
    """Pose bodies with joint angles, turn them to a heading and put their pelvis at ``root``.

    Parameters
    ----------
    rest : (P, J, 3) float, metres
        Rest poses from :func:`rest_pose`.
    angles : mapping of str to (T, P) float, radians
        Joint angles named in :data:`ANGLE_NAMES`; missing names are 0.
    heading : (T, P) float, radians
        Facing direction, counter-clockwise from world +x.
    root : (T, P, 3) float, metres
        World position of ``MidHip``.

    Returns
    -------
    (T, P, J, 3) float64, metres.
    """
    skel = get_skeleton(skeleton)
    unknown = set(angles) - set(ANGLE_NAMES)
    if unknown:
        raise ValueError(f"unknown joint angles {sorted(unknown)}; known: {ANGLE_NAMES}")
    heading = np.asarray(heading, dtype=float)
    seg = _segment_rotations(heading, angles)
    T, P = heading.shape
    out = np.empty((T, P, skel.num_joints, 3))
    for joint, parent, segment in BODY_TREE:
        j = skel.index(joint)
        if parent is None:
            out[:, :, j] = root
            continue
        pj = skel.index(parent)
        offset = rest[:, j] - rest[:, pj]  # (P, 3), fixed per person: bones keep their length
        out[:, :, j] = out[:, :, pj] + np.einsum("tpab,pb->tpa", seg[segment], offset)
    return out


def place_on_ground(points: np.ndarray, heights_m: np.ndarray, lift_m: np.ndarray | None = None,
                    skeleton: Skeleton | str = "body25") -> np.ndarray:
    """Shift bodies vertically so that the lowest foot keypoint rests on the ground.

    The keypoints sit above the sole (toe keypoints 1.5 cm on the 1.75 m reference), so the
    lowest foot keypoint is put at that height, plus ``lift_m`` (a running flight phase).

    Parameters
    ----------
    points : (T, P, J, 3) float, metres
    heights_m : (P,) float, metres
    lift_m : (T, P) float, metres, optional

    Returns
    -------
    (T, P, J, 3) float64, a new array.
    """
    skel = get_skeleton(skeleton)
    feet = [skel.index(n) for n in _FEET]
    sole = REFERENCE_BODY_M["RBigToe"][2] / _REFERENCE_HEIGHT_M * np.asarray(heights_m, float)
    dz = sole[None, :] - points[:, :, feet, 2].min(axis=2)
    if lift_m is not None:
        dz = dz + lift_m
    out = points.copy()
    out[..., 2] += dz[..., None]
    return out


def _bump(phase: np.ndarray, centre: float, power: float) -> np.ndarray:
    """A smooth periodic pulse in [0, 1] peaking at ``centre``."""
    return (0.5 * (1.0 + np.cos(phase - centre))) ** power


def _lerp(a: float, b: float, w: np.ndarray) -> np.ndarray:
    return a + (b - a) * w


def gait_angles(phase: np.ndarray, walk: np.ndarray, run: np.ndarray, time_s: np.ndarray,
                style: Mapping[str, np.ndarray]) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Joint angles of walking, running and standing, blended per frame.

    Parameters
    ----------
    phase : (T, P) float, radians
        Gait phase of the right leg (the left leg is half a cycle later); the right hip is most
        flexed at ``pi / 2``.
    walk : (T, P) float in [0, 1]
        Gait amplitude (0 standing, 1 a full stride); scales every gait swing.
    run : (T, P) float in [0, 1]
        Blend from the walking to the running curves.
    time_s : (T,) float, seconds
        Time, for the slow idle motions.
    style : mapping of str to (P,) float
        Per-person constants: ``sway_hz``, ``sway_phase``, ``look_hz``, ``look_phase``,
        ``look_amp`` (rad), ``gesture_hz``, ``gesture_phase``, ``gesture_amp`` (rad),
        ``arm_abd`` (rad), ``elbow_rest`` (rad), ``stance_abd`` (rad).

    Returns
    -------
    angles : dict of str to (T, P) float, radians (see :data:`ANGLE_NAMES`)
    lift_m_per_m : (T, P) float
        Vertical flight of the pelvis as a fraction of height (running only).
    """
    deg = np.pi / 180.0
    t = np.asarray(time_s, dtype=float)[:, None]
    w = np.clip(walk, 0.0, 1.0)
    r = np.clip(run, 0.0, 1.0)
    idle = 1.0 - w
    sway = 2 * np.pi * style["sway_hz"] * t + style["sway_phase"]
    look = 2 * np.pi * style["look_hz"] * t + style["look_phase"]
    gest = 2 * np.pi * style["gesture_hz"] * t + style["gesture_phase"]

    hip_mean, hip_amp = _lerp(7.0, 15.0, r) * deg, _lerp(18.0, 32.0, r) * deg
    knee_min, knee_amp = _lerp(5.0, 15.0, r) * deg, _lerp(55.0, 85.0, r) * deg
    arm_amp = _lerp(16.0, 35.0, r) * deg
    elbow_gait = _lerp(15.0, 85.0, r) * deg
    out: dict[str, np.ndarray] = {}
    for side, ph in (("r", phase), ("l", phase + np.pi)):
        other = phase + np.pi if side == "r" else phase
        out[f"{side}_hip_flex"] = w * (hip_mean + hip_amp * np.sin(ph))
        # Peak knee flexion in early swing, just before the hip swings forward fastest.
        out[f"{side}_knee"] = knee_min * (0.4 + 0.6 * w) + w * knee_amp * _bump(ph, -0.3, 3.0)
        out[f"{side}_ankle"] = w * 10.0 * deg * np.sin(ph - 0.8)
        out[f"{side}_hip_abd"] = style["stance_abd"] * (1.0 - 0.5 * w)
        # Arms swing with the opposite leg; when standing, slow gestures replace the swing.
        gesture = style["gesture_amp"] * np.clip(np.sin(gest + (0.0 if side == "r" else 2.0)), 0.0, None)
        out[f"{side}_shoulder_flex"] = w * (5.0 * deg + arm_amp * np.sin(other)) + idle * gesture
        out[f"{side}_shoulder_abd"] = style["arm_abd"] * (1.0 + 0.5 * r) + idle * 0.3 * gesture
        out[f"{side}_elbow"] = (w * (elbow_gait + 8.0 * deg * np.sin(other))
                                + idle * (style["elbow_rest"] + 0.8 * gesture))
    out["pelvis_yaw"] = w * 5.0 * deg * np.sin(phase)
    out["torso_yaw"] = -w * 4.0 * deg * np.sin(phase)
    out["pelvis_roll"] = w * 3.0 * deg * np.sin(2 * phase) + idle * 1.5 * deg * np.sin(sway)
    out["torso_roll"] = idle * 1.5 * deg * np.sin(sway + 1.0)
    out["torso_lean"] = (w * (_lerp(3.0, 10.0, r) * deg + 1.0 * deg * np.sin(2 * phase))
                         + idle * (2.0 + 1.5 * np.sin(0.7 * sway)) * deg)
    out["head_yaw"] = style["look_amp"] * (1.0 - 0.6 * w) * np.sin(look)
    out["head_pitch"] = (5.0 + 4.0 * np.sin(0.5 * look + 1.0)) * deg
    lift = r * 0.03 * (0.5 - 0.5 * np.cos(2 * phase + 0.5))
    return out, lift
