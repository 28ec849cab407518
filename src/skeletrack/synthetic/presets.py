"""Named scenes: the paper's Table 1 setup, a lab, a football pitch, sprinters, the demo, and a clean scene.

``PRESETS`` maps each name to a function returning its :class:`~.scene.SceneParams`; the
function's docstring describes the scene. :func:`make_scene` builds one, with overrides by flat
parameter name.
"""

from __future__ import annotations

import dataclasses
import difflib
from typing import Any, Callable

from .detector import DetectorParams
from .motion import MotionParams
from .rigs import RigParams
from .scene import Scene, SceneParams, generate_scene

__all__ = ["PRESETS", "TABLE1_GRID", "preset_params", "make_scene"]

#: The grid of the paper's Table 1: people x cameras x baselines.
TABLE1_GRID: dict[str, tuple] = {"people": (2, 4, 6, 8), "cameras": (2, 4, 8), "baseline": ("narrow", "wide")}


def table1() -> SceneParams:
    """The paper's Table 1 (4.1): people in a circle of radius 2.5 m, cameras on a circle of radius 5 m.

    Cameras look at the centre from 1.8-2.2 m, 80 degree field of view, 1920x1080, no distortion
    (the paper rendered its images). ``baseline="narrow"`` puts them 10 degrees apart,
    ``"wide"`` (default) spaces them equally. ``people`` (default 4) and ``cameras`` (default 4)
    take the paper's values in :data:`TABLE1_GRID`. Ten frames half a second apart: varied poses of
    people standing and walking. A moderate detector error rate stands in for the real detector the
    paper ran on its renders: 3 % swaps, 2 % splits, 3 % fusions, 0.05 false positives per image.
    """
    return SceneParams(
        MotionParams(people=4, frames=10, fps=2.0, region="circle", region_radius_m=2.5,
                     activity=(0.4, 0.6, 0.0), personal_space_m=0.7),
        RigParams(layout="ring", cameras=4, baseline="wide", spacing_deg=10.0, ring_radius_m=5.0,
                  camera_height_m=(1.8, 2.2), hfov_deg=(80.0, 80.0)),
        DetectorParams(swap_rate=0.03, split_rate=0.02, fuse_rate=0.03, fp_rate=0.05),
    )


def lab() -> SceneParams:
    """A capture room: 4 people, 5 cameras, 300 frames at 30 fps (10 s).

    People stand and walk inside a 2.5 m circle; cameras on a 4.5 m ring at 2.2-2.8 m, with jittered
    positions and aim, 70-85 degree lenses, three of five with mild radial distortion. The detector
    makes the errors the correction stage repairs at meaningful rates: 5 % of poses swapped, 3 %
    split (a quarter of the splits repeat the cut joint), 3 % fused, 0.1 false positives per image.
    """
    return SceneParams(
        MotionParams(people=4, frames=300, fps=30.0, region="circle", region_radius_m=2.5,
                     activity=(0.35, 0.65, 0.0)),
        RigParams(layout="ring", cameras=5, baseline="wide", ring_radius_m=4.5, camera_height_m=(2.2, 2.8),
                  angle_jitter_deg=8.0, aim_jitter_m=0.3, hfov_deg=(70.0, 85.0), distorted_fraction=0.6),
        DetectorParams(swap_rate=0.05, split_rate=0.03, split_shared_joint=0.25, fuse_rate=0.03,
                       fp_rate=0.1),
    )


def pitch() -> SceneParams:
    """A football match: 22 players on a 105 x 68 m pitch, 12 cameras around it, 100 frames at 30 fps.

    Players stand, jog and run (up to 5.5 m/s), drawn towards a wandering ball so that they bunch.
    Cameras 6-15 m behind the pitch edges (40-70 m from the centre) at 10-20 m height, 45-60 degree
    lenses (f 1660-2320 px) at 1920x1080, aimed across the pitch (:func:`~.rigs.pitch_rig`); a
    quarter with mild distortion. Players are 25-200 px tall (median about 55 px). Errors: 3 %
    swaps, 2 % splits, 2 % fusions (rare here: players seldom overlap in the image), 0.2 false
    positives per image (crowd, mostly small). ``people`` and ``cameras`` (8-16) are the usual overrides.
    """
    return SceneParams(
        MotionParams(people=22, frames=100, fps=30.0, region="pitch", pitch_size_m=(105.0, 68.0),
                     edge_margin_m=1.0, activity=(0.15, 0.35, 0.5), walk_speed_mps=(1.0, 2.0),
                     run_speed_mps=(2.5, 5.5), bout_s=5.0, turn_noise_rad_s=0.4, personal_space_m=1.5,
                     follow_ball=1.0),
        RigParams(layout="pitch", cameras=12, camera_height_m=(10.0, 20.0), standoff_m=(6.0, 15.0),
                  angle_jitter_deg=4.0, hfov_deg=(45.0, 60.0), distorted_fraction=0.25,
                  k1_range=(-0.05, -0.01), k2_range=(0.0, 0.01)),
        DetectorParams(swap_rate=0.03, split_rate=0.02, fuse_rate=0.02, fp_rate=0.2, ghost_fraction=0.7),
    )


def sprint() -> SceneParams:
    """Sprinters on the pitch: 8 athletes at 10.5-12 m/s, 12 cameras, 250 frames at 25 fps (10 s).

    The ``pitch`` rig and detector errors. The athletes start standing and sprint, in bouts of
    10.5-12 m/s, and nobody accelerates (speeding up, braking or turning) by more than 9 m/s^2:
    they reach their speed in about 1.3 s and turn in wide arcs away from the pitch's edge. They
    keep 1 m apart and are drawn to a wandering ball, so they meet. ``run_speed_mps`` and ``max_accel_mps2`` are the
    usual overrides (on ``pitch`` too: ``run_speed_mps=(8.0, 9.5), max_accel_mps2=9.0``).
    """
    base = pitch()
    return SceneParams(
        dataclasses.replace(base.motion, people=8, frames=250, fps=25.0, activity=(0.0, 0.0, 1.0),
                            run_speed_mps=(10.5, 12.0), max_accel_mps2=9.0, personal_space_m=1.0,
                            follow_ball=0.5),
        base.rig, base.detector)


def demo() -> SceneParams:
    """Small and quick, for ``skeletrack demo``: 3 people, 4 cameras, 60 frames at 30 fps.

    A wide ring of radius 5 m around a 2.5 m circle, one camera with mild distortion; 3 % swaps,
    2 % splits, 2 % fusions, 0.05 false positives per image.
    """
    return SceneParams(
        MotionParams(people=3, frames=60, fps=30.0, region="circle", region_radius_m=2.5,
                     activity=(0.2, 0.8, 0.0)),
        RigParams(layout="ring", cameras=4, baseline="wide", ring_radius_m=5.0, angle_jitter_deg=5.0,
                  hfov_deg=(75.0, 85.0), distorted_fraction=0.25),
        DetectorParams(swap_rate=0.03, split_rate=0.02, fuse_rate=0.02, fp_rate=0.05),
    )


def clean() -> SceneParams:
    """A small Table 1 scene with a perfect detector, for exact-recovery tests.

    3 people, 4 cameras (wide ring), 10 frames at 10 fps, no distortion. Every joint inside an
    image is detected at its exact projection with confidence 1, nothing is occluded, missed or
    wrong; the only missing joints are those outside the image (and poses are still shuffled).
    """
    return SceneParams(
        MotionParams(people=3, frames=10, fps=10.0, region="circle", region_radius_m=2.5),
        RigParams(layout="ring", cameras=4, baseline="wide", ring_radius_m=5.0, hfov_deg=(80.0, 80.0)),
        DetectorParams(noise_scale=0.0, outlier_rate=0.0, occlusion=False, joint_miss_rate=0.0, miss_rate=0.0,
                       min_joints=1, min_height_px=0.0, conf_max=1.0, confidence_jitter=0.0),
    )


PRESETS: dict[str, Callable[[], SceneParams]] = {
    "table1": table1, "lab": lab, "pitch": pitch, "sprint": sprint, "demo": demo, "clean": clean,
}


def preset_params(preset: str, **overrides: Any) -> SceneParams:
    """The parameters of a preset with overrides applied (see :meth:`SceneParams.with_overrides`).

    Raises
    ------
    ValueError
        Unknown preset or parameter name (with the nearest valid names), or an invalid value.
    """
    if preset not in PRESETS:
        near = difflib.get_close_matches(str(preset), PRESETS, n=2, cutoff=0.4)
        hint = f"; did you mean {' or '.join(map(repr, near))}?" if near else ""
        raise ValueError(f"unknown preset {preset!r}{hint} (presets: {', '.join(PRESETS)})")
    return PRESETS[preset]().with_overrides(**overrides)


def make_scene(preset: str, seed: int = 0, **overrides: Any) -> Scene:
    """Build a preset scene, deterministically from ``seed``.

    Parameters
    ----------
    preset : str
        A name of :data:`PRESETS`: ``"table1"``, ``"lab"``, ``"pitch"``, ``"sprint"``, ``"demo"``,
        ``"clean"``.
    seed : int
    **overrides
        Flat parameter names of :class:`~.motion.MotionParams`, :class:`~.rigs.RigParams` and
        :class:`~.detector.DetectorParams` (``people``, ``cameras``, ``frames``, ``fps``,
        ``baseline``, ``noise_scale``, ``swap_rate``...), or whole groups (``detector=...``).

    Returns
    -------
    Scene

    Raises
    ------
    ValueError
        Unknown preset or parameter (with a suggestion), or an invalid value.

    Example
    -------
    >>> scene = make_scene("table1", seed=3, people=8, cameras=2, baseline="narrow")
    >>> scene.truth.points.shape
    (10, 8, 25, 3)
    """
    return generate_scene(preset_params(preset, **overrides), seed=seed, preset=preset)
