"""A synthetic scene: people, a rig, detections and the truth, all from one seed."""

from __future__ import annotations

import dataclasses
import difflib
import logging
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..camera import Rig
from ..skeleton import Skeleton, get_skeleton
from ..structures import DetectionSequence
from .detector import DetectorParams, simulate_detections
from .motion import MotionParams, simulate_people
from .rigs import RigParams, build_rig, draw_time_offsets, perturb_rig
from .truth import SceneTruth

__all__ = ["SceneParams", "Scene", "generate_scene"]

log = logging.getLogger(__name__)

_GROUPS = {"motion": MotionParams, "rig": RigParams, "detector": DetectorParams}


@dataclass(frozen=True)
class SceneParams:
    """Everything that defines a scene besides its seed.

    Attributes
    ----------
    motion : MotionParams
    rig : RigParams
    detector : DetectorParams
    """

    motion: MotionParams = field(default_factory=MotionParams)
    rig: RigParams = field(default_factory=RigParams)
    detector: DetectorParams = field(default_factory=DetectorParams)

    def __post_init__(self) -> None:
        for name, cls in _GROUPS.items():
            if not isinstance(getattr(self, name), cls):
                raise ValueError(f"{name} must be a {cls.__name__}; got {type(getattr(self, name)).__name__}")

    @staticmethod
    def override_names() -> tuple[str, ...]:
        """Every name :meth:`with_overrides` accepts (the groups' fields, and the groups)."""
        names = [f.name for cls in _GROUPS.values() for f in dataclasses.fields(cls)]
        return tuple(names) + tuple(_GROUPS)

    def with_overrides(self, **overrides: Any) -> "SceneParams":
        """A copy with some fields changed, by their flat names (``people=8``, ``swap_rate=0.1``).

        A whole group can be replaced too (``detector=DetectorParams(...)``); flat names apply after.

        Raises
        ------
        ValueError
            For an unknown name (the message suggests the nearest valid ones) or an invalid value.
        """
        owner = {f.name: g for g, cls in _GROUPS.items() for f in dataclasses.fields(cls)}
        groups = {g: getattr(self, g) for g in _GROUPS}
        flat: dict[str, dict[str, Any]] = {g: {} for g in _GROUPS}
        for name, value in overrides.items():
            if name in _GROUPS:
                groups[name] = value
            elif name in owner:
                flat[owner[name]][name] = value
            else:
                near = difflib.get_close_matches(name, self.override_names(), n=3, cutoff=0.5)
                hint = f"; did you mean {' or '.join(repr(n) for n in near)}?" if near else ""
                raise ValueError(f"unknown scene parameter {name!r}{hint}")
        for g in _GROUPS:
            if flat[g]:
                groups[g] = dataclasses.replace(groups[g], **flat[g])
        return SceneParams(**groups)

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """Plain nested dict (for reports and file headers)."""
        return {g: dataclasses.asdict(getattr(self, g)) for g in _GROUPS}


@dataclass(frozen=True, eq=False)
class Scene:
    """A synthetic multi-camera scene.

    Attributes
    ----------
    preset : str
        Preset name (``"custom"`` for :func:`generate_scene` on own parameters).
    seed : int
    params : SceneParams
    rig : Rig
        The calibration handed to the pipeline: the exact cameras unless the rig parameters ask
        for calibration error or time offsets (then perturbed, and carrying no offsets: finding
        them is the user's problem; the exact rig and offsets are in ``truth``).
    skeleton : Skeleton (body25)
    detections : DetectionSequence
        The simulated detector output, ``fps`` set.
    truth : SceneTruth
    """

    preset: str
    seed: int
    params: SceneParams
    rig: Rig
    skeleton: Skeleton
    detections: DetectionSequence
    truth: SceneTruth

    @property
    def fps(self) -> float:
        return float(self.params.motion.fps)

    @property
    def person_ids(self) -> np.ndarray:
        """(P,) int64 person ids, as in the truth's labels."""
        return self.truth.person_ids

    @property
    def frames(self) -> list[int]:
        return list(self.detections.frames)

    def __repr__(self) -> str:
        m = self.params.motion
        return (f"Scene({self.preset!r}, seed={self.seed}, people={m.people}, cameras={len(self.rig)}, "
                f"frames={m.frames}, fps={m.fps:g})")


def generate_scene(params: SceneParams, seed: int = 0, preset: str = "custom") -> Scene:
    """Generate a scene from explicit parameters.

    The seed feeds independent streams for the people, the rig and the detector, so that, for one
    seed, changing the detector's parameters keeps the people and cameras, and changing the rig
    keeps the people.

    Parameters
    ----------
    params : SceneParams
    seed : int
    preset : str
        Recorded name.

    Returns
    -------
    Scene
    """
    start = time.perf_counter()
    skel = get_skeleton("body25")
    # A fourth stream for the calibration error and offsets: the first three are spawn(3)'s, so
    # scenes without either are as before.
    motion_rng, rig_rng, det_rng, error_rng = (np.random.default_rng(s)
                                               for s in np.random.SeedSequence(seed).spawn(4))
    margin = int(params.rig.time_offset_max_frames)
    motion = params.motion
    if margin:  # the people live `margin` frames longer on each side, for the cameras out of step
        motion = dataclasses.replace(motion, frames=motion.frames + 2 * margin)
    people = simulate_people(motion, motion_rng, skel)
    rig: Rig = build_rig(params.rig, params.motion.pitch_size_m, rig_rng)
    offset_rng, calib_rng = error_rng.spawn(2)  # so that asking for offsets keeps the calibration error
    offsets = draw_time_offsets(len(rig), margin, offset_rng)
    T, P = params.motion.frames, people.points.shape[1]
    frames = params.motion.first_frame + np.arange(T, dtype=np.int64)
    person_ids = np.arange(P, dtype=np.int64)
    # Camera c's frame f shows the first camera's frame f + d_c (rows of the longer people arrays).
    camera_time = (margin + np.arange(T)[None, :] + offsets[:, None]) if margin else None
    dets, per_frame = simulate_detections(rig, skel, people.points, people.heights_m, person_ids, frames,
                                          params.detector, det_rng, camera_time=camera_time)
    bones = skel.bone_array
    lengths = np.linalg.norm(people.rest[:, bones[:, 0]] - people.rest[:, bones[:, 1]], axis=-1)
    ref = slice(margin, margin + T)
    truth = SceneTruth(frames, person_ids, people.points[ref], people.heights_m, lengths, people.heading_rad[ref],
                       people.speed_mps[ref], people.activity[ref], tuple(per_frame), rig,
                       offsets.astype(float))
    _freeze(truth)
    given = rig
    rp = params.rig
    if rp.rotation_error_deg or rp.translation_error_m or rp.focal_error:
        given = perturb_rig(rig, rp.rotation_error_deg, rp.translation_error_m, rp.focal_error, calib_rng)
    sequence = DetectionSequence.from_frames(given, skel, dets, source=f"synthetic:{preset}:{seed}",
                                             fps=float(params.motion.fps))
    scene = Scene(preset, int(seed), params, given, skel, sequence, truth)
    log.debug("generated %r in %.3f s", scene, time.perf_counter() - start)
    return scene


def _freeze(truth: SceneTruth) -> None:
    """Make every truth array read-only: fixtures shared between tests cannot be altered."""
    records: list = [truth, *truth.per_frame]
    records += [ct for ft in truth.per_frame for ct in ft.cameras]
    for rec in records:
        for f in dataclasses.fields(rec):
            value = getattr(rec, f.name)
            if isinstance(value, np.ndarray):
                value.setflags(write=False)
