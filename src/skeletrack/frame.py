"""One frame, from 2D poses to 3D skeletons: the per-frame step, read as the method does.

:func:`associate_views` is the method, one named call per step, each in its stage's module and
with its stage's Params:

1. track guidance (:func:`skeletrack.guidance.guide_from_tracks`): the tracked people predicted
   into the frame claim their poses, and pairs of poses claimed by two different people are no
   longer compared (after Chen et al. 2020);
2. swap correction (:func:`skeletrack.correction.correct_swaps`, paper 3.2, Eq. 7-10);
3. Algorithm 1 (:func:`skeletrack.association.associate_poses`, paper 3.1, Eq. 1-6), the tracked
   people's poses seeding their groups; then the second swap pass, every person's views made to
   agree on left and right (:func:`skeletrack.association.agree_on_limbs`);
4. robust triangulation (:func:`skeletrack.triangulation.triangulate_people`, paper 3.3, Eq. 11);
   then the poses left alone are offered to the skeletons in every orientation
   (:func:`skeletrack.triangulation.adopt_lone_poses`).

:func:`reconstruct_frame` wraps it for one :class:`~skeletrack.structures.FrameDetections` and
returns the frame's :class:`~skeletrack.structures.FrameResult`; :func:`frames` runs it over a
sequence with a tracker's predictions, as :func:`skeletrack.pipeline.reconstruct`,
:func:`skeletrack.pipeline.stream` and the chunked runs of :mod:`skeletrack.execution` do.
"""

from __future__ import annotations

import gc
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Iterable, Iterator, Sequence

import numpy as np

from . import _kernels
from .association import AssociationParams, FrameAssociation, agree_on_limbs, associate_poses
from .camera import Rig
from .correction import CorrectionParams, correct_swaps
from .costs import PoseViews
from .guidance import guide_from_tracks
from .io.read_ahead import read_ahead, worth_reading_ahead
from .skeleton import Skeleton
from .structures import SWAP_BITS, FrameDetections, FrameResult
from .triangulation import TriangulationParams, adopt_lone_poses, measured_skeletons, triangulate_people

__all__ = ["FrameParams", "associate_views", "reconstruct_frame", "frame_result", "frames"]


@dataclass(frozen=True)
class FrameParams:
    """The Params of every step of a frame.

    Attributes
    ----------
    correction : CorrectionParams
        Swap correction (both passes).
    association : AssociationParams
        Algorithm 1, and the matching rules the guidance and the adoption of lone poses share.
    triangulation : TriangulationParams
    guide_gate_m : float
        The track guidance's gate, metres (``tracking.guide_gate_m``).
    """

    correction: CorrectionParams = field(default_factory=CorrectionParams)
    association: AssociationParams = field(default_factory=AssociationParams)
    triangulation: TriangulationParams = field(default_factory=TriangulationParams)
    guide_gate_m: float = 0.1

    def __post_init__(self) -> None:
        if not self.guide_gate_m > 0:
            raise ValueError(f"guide_gate_m must be > 0; got {self.guide_gate_m}")

    @classmethod
    def from_config(cls, config) -> "FrameParams":
        """The per-frame part of a :class:`skeletrack.config.Config`."""
        return cls(config.correction, config.association, config.triangulation, config.tracking.guide_gate_m)

    @classmethod
    def of(cls, correction: CorrectionParams | None = None, association: AssociationParams | None = None,
           triangulation: TriangulationParams | None = None, guide_gate_m: float = 0.1) -> "FrameParams":
        """Defaults for whichever stage's Params is None."""
        return cls(correction or CorrectionParams(), association or AssociationParams(),
                   triangulation or TriangulationParams(), guide_gate_m)


def associate_views(rig: Rig, skeleton: Skeleton, views: PoseViews, params: FrameParams = FrameParams(),
                    predicted: np.ndarray | None = None) -> FrameAssociation:
    """Guide, correct, associate and triangulate one frame's poses (the module docstring's steps).

    Parameters
    ----------
    rig : Rig
    skeleton : Skeleton
    views : PoseViews
        The frame's poses (``PoseViews.from_frame``); not modified.
    params : FrameParams
    predicted : (K, J, 3) float64, metres, optional
        Tracked skeletons extrapolated to this frame; None or empty: no guidance.

    Returns
    -------
    FrameAssociation
        Its ``views`` are the corrected poses, ``flipped`` the limb groups exchanged by all passes.
    """
    C, a = len(rig), params.association
    guidance = guide_from_tracks(views, predicted, skeleton, a, params.guide_gate_m)
    swaps = correct_swaps(guidance.views, skeleton, C, params.correction, a.joint_cost_cap_m)
    assoc = associate_poses(swaps, guidance, skeleton, C, a)
    assoc = agree_on_limbs(assoc, skeleton, a.tau_m, params.correction)
    assoc = triangulate_people(assoc, rig, skeleton, params.triangulation)
    return adopt_lone_poses(assoc, rig, skeleton, a, params.triangulation, turn_limbs=params.correction.swaps)


def reconstruct_frame(rig: Rig, skeleton: Skeleton, frame: FrameDetections, params: FrameParams = FrameParams(),
                      predicted: np.ndarray | None = None) -> FrameResult:
    """One frame's 2D poses to its 3D skeletons (:func:`associate_views`).

    Parameters
    ----------
    rig : Rig
        Cameras, in the order of ``frame.poses``.
    skeleton : Skeleton
        Layout of the keypoints.
    frame : FrameDetections
    params : FrameParams
    predicted : (K, J, 3) float64, metres, optional
        Track guidance (see :func:`associate_views`).

    Returns
    -------
    FrameResult
        One skeleton per group seen by at least two cameras with at least
        ``params.association.min_skeleton_joints`` triangulated joints; ``labels`` maps each
        detection to it.

    Raises
    ------
    ValueError
        ``frame.poses`` does not hold one (D, J, 3) array per camera (the message names the frame
        and the camera); the values are not checked (see :func:`skeletrack.structures.check_keypoints`).

    Example
    -------
    >>> result = reconstruct_frame(scene.rig, scene.skeleton, scene.detections[0])
    >>> result.points.shape  # (people, joints, xyz)
    (4, 25, 3)
    """
    if len(frame.poses) != len(rig):
        raise ValueError(f"frame {frame.frame} has poses for {len(frame.poses)} cameras; the rig has {len(rig)}")
    a = params.association
    with _old_objects_frozen():
        views = PoseViews.from_frame(rig, frame.poses, skeleton.num_joints, a.min_confidence,
                                     what=f"frame {frame.frame} poses")
        assoc = associate_views(rig, skeleton, views, params, predicted)
        return frame_result(rig, frame.frame, frame.poses, assoc, skeleton.num_joints, a.min_skeleton_joints)


def frame_result(rig: Rig, frame: int, poses, assoc: FrameAssociation, num_joints: int,
                 min_skeleton_joints: int) -> FrameResult:
    """The per-frame record of an association: its skeletons, and each detection's skeleton and swaps."""
    labels = tuple(np.full(len(p), -1, dtype=np.intp) for p in poses)
    swapped = tuple(np.zeros(len(p), dtype=np.uint8) for p in poses)
    v = assoc.views
    if assoc.flipped is not None and assoc.flipped.size:
        bits = np.array([SWAP_BITS.get(g, 0) for g in assoc.swap_groups], dtype=np.uint8)
        masks = (assoc.flipped.astype(np.uint8) * bits).sum(axis=1).astype(np.uint8)
        for n in np.flatnonzero(masks):
            swapped[int(v.cam[n])][int(v.det[n])] = masks[n]
    out = measured_skeletons(assoc, rig, num_joints, min_skeleton_joints)
    for k, root in enumerate(out.roots):
        for m in assoc.groups[root]:
            labels[int(v.cam[m])][int(v.det[m])] = k
    return FrameResult(frame, out.points, out.status, labels, out.reproj_px, out.inliers.sum(axis=-1).astype(np.int16),
                       swapped, out.obs_px.astype(np.float32), out.obs_conf.astype(np.float32))


def frames(detections: Iterable[FrameDetections], numbers: Sequence[int], rig: Rig, skeleton: Skeleton,
           params: FrameParams = FrameParams(), tracker=None, guided: bool = True,
           timings: dict[str, float] | None = None) -> Iterator[tuple[FrameResult, object]]:
    """:func:`reconstruct_frame` over a sequence, each frame guided by the tracks of the ones before.

    Parameters
    ----------
    detections : iterable of FrameDetections
        The frames, in order.
    numbers : sequence of int
        Their frame numbers, known ahead (``DetectionSequence.frames``): the tracker predicts the
        next frame as soon as it has taken this one, so that a frame's step never goes back to
        tracking before its skeletons exist.
    rig, skeleton, params
        As :func:`reconstruct_frame`.
    tracker : optional
        Anything with ``push(result)`` and ``predict(frame) -> (ids, points)``
        (:class:`skeletrack.tracking.IncrementalTracker`): every result is pushed into it. None:
        no tracking.
    guided : bool
        The tracker's predictions guide the frames (a tracker that already holds tracks guides the
        first frame too).
    timings : dict, optional
        Accumulates seconds in ``"read"`` (when the files are read ahead, the wait for them),
        ``"associate"`` and ``"track"`` (and ``"compile"``, the first run's compilation of the
        kernels).

    Yields
    ------
    (FrameResult, pushed)
        ``pushed`` is what ``tracker.push`` returned for it (the frames an incremental tracker
        released), None without a tracker.
    """
    numbers = list(numbers)
    # Files read in a second process while the kernels load and the frames are associated here.
    reader = read_ahead(detections) if worth_reading_ahead(detections, len(numbers)) else None
    try:
        yield from _frames(reader if reader is not None else iter(detections), numbers, rig, skeleton, params,
                           tracker, guided, timings)
    finally:
        if reader is not None:
            reader.close()


def _frames(it: Iterator[FrameDetections], numbers: list[int], rig: Rig, skeleton: Skeleton, params: FrameParams,
            tracker, guided: bool, timings: dict[str, float] | None) -> Iterator[tuple[FrameResult, object]]:
    clock = time.perf_counter
    t0 = clock()
    compiled = _kernels.warm_up()
    # The first run compiles the kernels, once; later runs load them (0.5-0.8 s, numba's own start
    # mostly), which is not reported as compilation. A stale cache (other sources) compiles again.
    if timings is not None and (compiled or clock() - t0 > 3.0):
        timings["compile"] = clock() - t0
    guided = guided and tracker is not None
    predicted = tracker.predict(numbers[0])[1] if guided and numbers else None
    for i in range(len(numbers)):
        t0 = clock()
        try:
            frame = next(it)
        except StopIteration:
            break
        if frame.frame != numbers[i]:
            raise ValueError(f"frame {frame.frame} came where frame {numbers[i]} was announced")
        t1 = clock()
        result = reconstruct_frame(rig, skeleton, frame, params, predicted)
        t2 = clock()
        pushed = None
        if tracker is not None:
            pushed = tracker.push(result)
            if guided:
                predicted = tracker.predict(numbers[i + 1])[1] if i + 1 < len(numbers) else None
        if timings is not None:
            timings["read"] = timings.get("read", 0.0) + (t1 - t0)
            timings["associate"] = timings.get("associate", 0.0) + (t2 - t1)
            timings["track"] = timings.get("track", 0.0) + (clock() - t2)
        yield result, pushed


@contextmanager
def _old_objects_frozen():
    """Keep the objects that existed before a frame out of the cyclic garbage collector's scans.

    Each frame allocates thousands of short-lived containers (the association graph, groups,
    candidate lists); they trigger collections, and every full collection traverses all objects
    of the process, some 10^5 once numba, scipy, networkx and GTSAM are imported: 3 of 24 ms per
    frame at 32 cameras. ``gc.freeze`` sets them aside while the frame is associated and
    ``gc.unfreeze`` gives them back (both move whole generation lists, O(1)); objects made
    meanwhile are collected as usual, and nothing stays frozen between frames, when the caller
    runs. Left alone when the collector is off or the caller froze objects itself.
    """
    if not gc.isenabled() or gc.get_freeze_count():
        yield
        return
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()
