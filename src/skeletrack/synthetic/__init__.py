"""Seeded synthetic multi-camera scenes: moving people, camera rigs, a simulated 2D detector, truth.

The generator that tests, examples, benchmarks and the demo share::

    from skeletrack.synthetic import make_scene
    scene = make_scene("table1", seed=0, people=6, cameras=8, baseline="narrow")
    scene.detections            # DetectionSequence: per frame, per camera (D_c, 25, 3) poses
    truth = scene.truth[0]      # FrameTruth of frame 0
    truth.cameras[c].labels     # (D_c,) true person of each pose of camera c (negative: unique)
    truth.points                # (P, 25, 3) metres

Presets (:data:`PRESETS`): ``table1`` (the paper's Table 1 setup), ``lab``, ``pitch``, ``sprint``,
``demo``, ``clean``. Everything is deterministic from the seed (``numpy.random.default_rng``; no global
state) and no function does I/O. Modules: :mod:`.body` (kinematic tree, gait), :mod:`.motion`
(people over time), :mod:`.rigs` (cameras), :mod:`.detector` (2D detector simulation),
:mod:`.truth` (ground-truth records), :mod:`.scene` and :mod:`.presets`.
"""

from .body import ANGLE_NAMES, BODY_TREE, articulate, gait_angles, place_on_ground, rest_pose
from .detector import CAPSULES, DetectorParams, capsule_occlusion, simulate_detections
from .motion import MotionParams, PeopleMotion, initial_positions, simulate_people
from .presets import PRESETS, TABLE1_GRID, make_scene, preset_params
from .rigs import (RigParams, build_rig, draw_time_offsets, intrinsics_from_fov, look_at, perturb_rig, pitch_rig,
                   ring_angles_deg, ring_rig, rotation_about)
from .scene import Scene, SceneParams, generate_scene
from .truth import CameraTruth, ErrorFlag, FrameTruth, SceneTruth, majority_labels

__all__ = [
    "make_scene", "PRESETS", "TABLE1_GRID", "preset_params", "generate_scene",
    "Scene", "SceneParams", "MotionParams", "RigParams", "DetectorParams",
    "SceneTruth", "FrameTruth", "CameraTruth", "ErrorFlag", "majority_labels",
    "PeopleMotion", "simulate_people", "initial_positions",
    "BODY_TREE", "ANGLE_NAMES", "rest_pose", "articulate", "gait_angles", "place_on_ground",
    "intrinsics_from_fov", "look_at", "ring_angles_deg", "ring_rig", "pitch_rig", "build_rig",
    "perturb_rig", "draw_time_offsets", "rotation_about",
    "CAPSULES", "capsule_occlusion", "simulate_detections",
]
