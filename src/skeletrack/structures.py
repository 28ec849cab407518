"""Records passed between pipeline stages.

Arrays follow one convention everywhere: index letters c camera, d detection, j joint, t frame,
k skeleton or track; pixels are ``px``, world coordinates metres; a missing coordinate is NaN,
a missing index -1, and an undetected joint has confidence 0.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum
from typing import Iterable, Iterator, Sequence

import numpy as np

from .camera import Rig
from .skeleton import Skeleton

__all__ = [
    "FrameDetections",
    "DetectionSequence",
    "join_recordings",
    "JointStatus",
    "FrameResult",
    "Track",
    "Reconstruction",
    "check_keypoints",
    "check_fps",
    "FrameRate",
    "decide_frame_rate",
    "SWAP_BITS",
]


def check_fps(fps, what: str = "fps", *, required: bool = False) -> float | None:
    """A frame rate as a float: the one check of every stage and writer that takes one.

    Parameters
    ----------
    fps : number or None
    what : str
        Its name in the message (``"track 3: fps"``).
    required : bool
        Whether None is an error (else it is returned).

    Raises
    ------
    ValueError
        ``fps`` is not a positive, finite number (booleans and strings are not numbers here), or is
        None when required.
    """
    if fps is None:
        if required:
            raise ValueError(f"{what} is required (the frame rate, Hz)")
        return None
    if isinstance(fps, (bool, np.bool_)) or not isinstance(fps, (int, float, np.integer, np.floating)) \
            or not 0 < fps < np.inf:
        raise ValueError(f"{what} must be a positive, finite number of frames per second; got {fps!r}")
    return float(fps)

@dataclass(frozen=True)
class FrameRate:
    """The frame rate a run uses, and where it comes from.

    Attributes
    ----------
    hz : float
    source : str
        What gave it (``"--fps"``, ``"the detections"``, ``"the project's Config.toml"``...), or
        the setting it was assumed from.
    assumed : bool
        No input gave a rate: ``hz`` is a default.
    """

    hz: float
    source: str
    assumed: bool = False


def decide_frame_rate(*sources: tuple[object, str], default: float, default_source: str) -> FrameRate:
    """The frame rate of a run: the first of ``sources`` that gives one, else ``default``.

    The one place every frame rate is decided (the command line, the pipeline, chunked runs):
    tracking's thresholds are speeds, so a wrong rate is a wrong threshold.

    Parameters
    ----------
    *sources : (value, name) pairs, in order of precedence; a value None gives nothing
    default : float
        Assumed when no source gives a rate (``tracking.fps``).
    default_source : str
        How to name the assumption (``"tracking.fps"``).

    Raises
    ------
    ValueError
        A source's value is not a positive, finite rate (naming the source).
    """
    for value, name in sources:
        hz = check_fps(value, name)
        if hz is not None:
            return FrameRate(hz, name)
    return FrameRate(check_fps(default, default_source, required=True), default_source, assumed=True)


#: Bits of a swap mask: which left/right limb pairs swap correction exchanged in a 2D pose.
SWAP_BITS = {"arms": 1, "legs": 2}


def check_keypoints(keypoints: np.ndarray, num_joints: int, what: str = "keypoints") -> np.ndarray:
    """Validate one camera's poses and return them cleaned.

    Parameters
    ----------
    keypoints : (D, J, 3) array-like
        Per detection and joint: x px, y px, confidence. ``(0, 0, 0)`` (OpenPose's "not detected")
        or a NaN coordinate marks a missing joint.
    num_joints : int
        Expected J.
    what : str
        Name used in error messages (``"keypoints[cam_01]"``).

    Returns
    -------
    (D, J, 3) float64, a new array: missing joints have NaN coordinates and confidence 0.

    Raises
    ------
    ValueError
        Non-numeric (strings, None, booleans) or ragged input, wrong shape, infinite values, NaN
        confidences, or confidences outside [0, 1.5] (detectors such as OpenPose exceed 1
        slightly; anything beyond is not a confidence).
    """
    try:
        raw = np.asarray(keypoints)
    except (TypeError, ValueError):
        raw = None
    # Not converted with dtype=float, which would read "12.5" strings and None (as NaN) silently.
    if raw is None or raw.dtype.kind not in "iuf":
        got = "ragged rows" if raw is None else f"dtype {raw.dtype}"
        raise ValueError(f"{what} must be a (D, {num_joints}, 3) array of numbers; got {got}")
    arr = np.array(raw, dtype=float, copy=True)
    if arr.size == 0:
        return np.zeros((0, num_joints, 3))
    if arr.ndim != 3 or arr.shape[1:] != (num_joints, 3):
        raise ValueError(f"{what} must be (D, {num_joints}, 3); got {arr.shape}")
    xy, conf = arr[..., :2], arr[..., 2]
    if np.any(np.isinf(arr)):
        raise ValueError(f"{what} contains infinite values")
    if np.any(np.isnan(conf)):
        raise ValueError(f"{what} contains NaN confidences")
    if np.any(conf < 0) or np.any(conf > 1.5):
        raise ValueError(
            f"{what} has confidences outside [0, 1.5] (min {conf.min():.3g}, max {conf.max():.3g})"
        )
    missing = (conf <= 0) | np.any(np.isnan(xy), axis=-1) | np.all(xy == 0, axis=-1)
    xy[missing] = np.nan
    conf[missing] = 0.0
    return arr


@dataclass(frozen=True)
class FrameDetections:
    """The 2D poses of every camera at one frame.

    Attributes
    ----------
    frame : int
        Frame number as in the input files.
    poses : tuple of (D_c, J, 3) float64
        One array per camera in rig order: x px, y px, confidence (see :func:`check_keypoints`).
        Index d along the first axis is the detection's index in its source file.
    """

    frame: int
    poses: tuple[np.ndarray, ...]

    @property
    def num_poses(self) -> int:
        return int(sum(len(p) for p in self.poses))


class DetectionSequence:
    """Frames of 2D detections for one rig, read lazily.

    Parameters
    ----------
    rig : Rig
        The cameras, in the order of each frame's ``poses``.
    skeleton : Skeleton
        Keypoint layout of the detections.
    frames : sequence of int
        Frame numbers available, ascending.
    loader : callable(int) -> FrameDetections
        Reads one frame on demand; called in frame order by iteration.
    source : str
        Where the detections come from (for messages).
    fps : float or None
        Frame rate, when the input states it.
    from_files : bool
        ``loader`` reads files on each call (per-frame JSON files): the per-frame step then reads
        ahead in a second process (:mod:`skeletrack.io.read_ahead`).
    """

    def __init__(self, rig: Rig, skeleton: Skeleton, frames: Sequence[int], loader, source: str = "",
                 fps: float | None = None, from_files: bool = False):
        self.rig = rig
        self.skeleton = skeleton
        self.frames = [int(f) for f in frames]
        self._loader = loader
        self.source = source
        self.fps = fps
        self.from_files = from_files

    @classmethod
    def from_frames(cls, rig: Rig, skeleton: Skeleton, frames: Iterable[FrameDetections],
                    source: str = "memory", fps: float | None = None) -> "DetectionSequence":
        """A sequence over frames already in memory (tests, synthetic scenes, library calls).

        Raises
        ------
        ValueError
            A frame with poses for another number of cameras than the rig's, or poses that
            :func:`check_keypoints` rejects (the message names the frame and the camera).
        """
        by_frame = {f.frame: f for f in frames}
        for f in by_frame.values():
            if len(f.poses) != len(rig):
                raise ValueError(f"frame {f.frame} has poses for {len(f.poses)} cameras; the rig has {len(rig)}")
            for cam, poses in zip(rig, f.poses):
                # Checked, not cleaned: the frames are kept as given.
                check_keypoints(poses, skeleton.num_joints, what=f"frame {f.frame}: poses[{cam.name}]")
        return cls(rig, skeleton, sorted(by_frame), by_frame.__getitem__, source=source, fps=fps)

    def __len__(self) -> int:
        return len(self.frames)

    def __iter__(self) -> Iterator[FrameDetections]:
        for f in self.frames:
            yield self._loader(f)

    def __getitem__(self, frame: int) -> FrameDetections:
        return self._loader(int(frame))

    def select(self, frames: Iterable[int]) -> "DetectionSequence":
        """The same sequence restricted to some frame numbers (kept in ascending order)."""
        wanted = set(int(f) for f in frames)
        return DetectionSequence(self.rig, self.skeleton, [f for f in self.frames if f in wanted],
                                 self._loader, self.source, self.fps, self.from_files)


def join_recordings(sequences: Sequence[DetectionSequence], rig: Rig, gap_frames: int = 10_000) -> DetectionSequence:
    """Several recordings of one rig as one sequence, for a step that pools them (self-calibration
    from every trial of a session).

    Recording k's frame f becomes ``base_k + f``: the first keeps its numbers, and each next one
    starts ``gap_frames`` after the previous one ends, so nothing that links frames over short gaps
    (tracklets, time-offset searches) links two recordings. Frames are read lazily, from each
    recording's own loader.

    Parameters
    ----------
    sequences : sequence of DetectionSequence
        The recordings, in order; each one's rig holds the cameras it has detections for.
    rig : Rig
        The calibration they share: each recording's cameras must be cameras of it, with the same
        parameters. The joined sequence has its cameras, poses empty where a recording has none.
    gap_frames : int
        Frames left between two recordings (more than any gap or offset the consumer searches;
        self-calibration links over a few frames and searches offsets of up to
        ``max_offset_frames``, 15).

    Raises
    ------
    ValueError
        No recording, another skeleton than the first's, two stated frame rates that differ (the
        joined sequence has the one they state, or none), a camera that is not ``rig``'s or
        differs from it, its time offset included (the message names the recording and the
        camera), or ``gap_frames`` under 1.
    """
    if not sequences:
        raise ValueError("no recording to join")
    if int(gap_frames) != gap_frames or gap_frames < 1:
        raise ValueError(f"gap_frames must be a whole number of frames >= 1; got {gap_frames!r}")
    first = sequences[0]
    where: dict[int, tuple[int, int]] = {}  # joined frame -> (recording, its frame)
    base, end, fps = 0, None, None
    for k, seq in enumerate(sequences):
        if seq.skeleton.name != first.skeleton.name:
            raise ValueError(f"recording {k + 1} ({seq.source}) has {seq.skeleton.name} poses; the first has "
                             f"{first.skeleton.name}")
        if seq.fps is not None and fps is not None and seq.fps != fps:
            raise ValueError(f"recording {k + 1} ({seq.source}) is at {seq.fps:g} fps; an earlier one at {fps:g}")
        fps = fps if fps is not None else seq.fps
        for cam in seq.rig:
            if cam.name not in rig.names:
                raise ValueError(f"recording {k + 1} ({seq.source}): camera {cam.name} is not in the rig {list(rig.names)}")
            ref = rig[cam.name]
            if not cam.same_calibration(ref):
                raise ValueError(f"recording {k + 1} ({seq.source}): camera {cam.name} is not calibrated as the rig's"
                                 + (" (another time offset)" if cam.time_offset_frames != ref.time_offset_frames else ""))
        if not seq.frames:
            continue
        lo, hi = min(seq.frames), max(seq.frames)
        if end is not None:
            base = end + int(gap_frames) - lo
        where.update((base + f, (k, f)) for f in seq.frames)
        end = base + hi
    columns = [[seq.rig.names.index(n) if n in seq.rig.names else -1 for n in rig.names] for seq in sequences]
    empty = np.zeros((0, first.skeleton.num_joints, 3))

    def load(frame: int) -> FrameDetections:
        k, f = where[frame]
        poses = sequences[k][f].poses
        return FrameDetections(frame, tuple(poses[c] if c >= 0 else empty for c in columns[k]))

    source = " + ".join(seq.source for seq in sequences)
    return DetectionSequence(rig, first.skeleton, sorted(where), load, source, fps,
                             any(seq.from_files for seq in sequences))


class JointStatus(IntEnum):
    """Outcome of triangulating one joint (expected failures are results, not exceptions)."""

    OK = 0
    TOO_FEW_VIEWS = 1  # fewer than two views saw it
    DEGENERATE = 2  # the rays are too close to parallel to fix a depth
    BEHIND_CAMERA = 3  # the solution lies behind a camera that saw it
    NO_CONSENSUS = 4  # RANSAC found no two views that agree
    BONE_LENGTH = 5  # rejected: a bone to it has an implausible length
    NOT_DETECTED = 6  # no view detected it at all


@dataclass(frozen=True)
class FrameResult:
    """Skeletons of one frame and the detections that made them.

    Attributes
    ----------
    frame : int
    points : (K, J, 3) float64, metres; NaN where a joint was not triangulated.
    status : (K, J) int8, :class:`JointStatus` codes.
    labels : tuple of (D_c,) intp, per camera: the skeleton index k of each detection, -1 if none.
    reproj_px : (K, J) float64, mean reprojection error over the views used, NaN if none.
    views : (K, J) int16, number of views used for each joint.
    swapped : tuple of (D_c,) uint8, per camera: the limb pairs swap correction exchanged in each
        detection, as bits (1 arms, 2 legs; :data:`SWAP_BITS`). Empty tuple when not recorded.
    obs_px : (K, J, C, 2) float32, optional
        Per skeleton, the undistorted pixel coordinates of every 2D joint of the poses it came
        from, as corrected (NaN where a camera did not see the joint): what refinement fits.
    obs_conf : (K, J, C) float32, optional
        Their detector confidences (0 where unseen).
    """

    frame: int
    points: np.ndarray
    status: np.ndarray
    labels: tuple[np.ndarray, ...]
    reproj_px: np.ndarray
    views: np.ndarray
    swapped: tuple[np.ndarray, ...] = ()
    obs_px: np.ndarray | None = None
    obs_conf: np.ndarray | None = None

    @property
    def num_skeletons(self) -> int:
        return int(self.points.shape[0])


@dataclass
class Track:
    """A person through time.

    Attributes
    ----------
    id : int
        Identity, stable over the sequence.
    frames : (T,) int64, ascending frame numbers.
    points : (T, J, 3) float64, metres, NaN where missing.
    """

    id: int
    frames: np.ndarray
    points: np.ndarray

    def __len__(self) -> int:
        return int(len(self.frames))


@dataclass
class Reconstruction:
    """The result of a run: tracks and the 2D detections each one came from.

    Attributes
    ----------
    skeleton : Skeleton
    cameras : tuple of str, camera names in calibration order.
    frames : list of int, the frame numbers processed.
    tracks : list of Track
    assignments : (A, 4) int64
        One row per input 2D pose: frame, camera index, detection index, track id (-1 = none).
    fps : float or None
    timings : dict stage -> seconds
    swapped : (A,) uint8
        Per assignment row, the limb pairs swap correction exchanged (:data:`SWAP_BITS`).
    refinement : list
        One :class:`skeletrack.refinement.RefinementResult` per refined track (empty otherwise).
    stats : dict name -> float
        Summary figures of the run: ``"reprojection_px"``, the per-frame triangulation's mean
        reprojection error over the joints it triangulated; ``"refined_reprojection_px"``, the
        refined tracks' mean distance to the detections they came from (undistorted pixels).
    time_offsets_frames : tuple of float, or None
        The whole-frame time offsets the run applied (the calibration's ``time_offset_frames``):
        frames, tracks and assignments are then in the first camera's timeline, and camera c's
        own frame of a row is ``frame - time_offsets_frames[c]``. None: the cameras were in step.
    """

    skeleton: Skeleton
    cameras: tuple[str, ...]
    frames: list[int]
    tracks: list[Track]
    assignments: np.ndarray
    fps: float | None = None
    timings: dict[str, float] = field(default_factory=dict)
    swapped: np.ndarray | None = None
    refinement: list = field(default_factory=list)
    stats: dict[str, float] = field(default_factory=dict)
    time_offsets_frames: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if self.swapped is None:
            self.swapped = np.zeros(len(self.assignments), dtype=np.uint8)

    def track(self, track_id: int) -> Track:
        for t in self.tracks:
            if t.id == track_id:
                return t
        raise KeyError(f"no track {track_id}")

    def frame_points(self, frame: int) -> tuple[np.ndarray, np.ndarray]:
        """Skeletons present at one frame: ids (K,) and points (K, J, 3), metres."""
        ids, pts = [], []
        for t in self.tracks:
            i = np.searchsorted(t.frames, frame)
            if i < len(t.frames) and t.frames[i] == frame:
                ids.append(t.id)
                pts.append(t.points[i])
        J = self.skeleton.num_joints
        return np.array(ids, dtype=np.int64), (np.stack(pts) if pts else np.zeros((0, J, 3)))

    def by_frame(self) -> dict[int, tuple[np.ndarray, np.ndarray]]:
        """All frames at once: frame -> (ids (K,), points (K, J, 3)); cheaper than frame_points in a loop."""
        acc: dict[int, tuple[list, list]] = {f: ([], []) for f in self.frames}
        for t in self.tracks:
            for i, f in enumerate(t.frames.tolist()):
                ids, pts = acc.setdefault(f, ([], []))
                ids.append(t.id)
                pts.append(t.points[i])
        J = self.skeleton.num_joints
        return {f: (np.array(ids, dtype=np.int64), np.stack(pts) if pts else np.zeros((0, J, 3)))
                for f, (ids, pts) in acc.items()}
