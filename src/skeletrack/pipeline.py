"""The whole pipeline: :func:`reconstruct` reads as its table of contents.

collect (every frame's step, :mod:`skeletrack.frame`, each frame's skeletons pushed into the
tracker, whose predictions guide the next frame) -> track (cull, filter, fill) -> refine (every
track in a GTSAM factor graph, :mod:`skeletrack.refinement`) -> summarise (the
:class:`~skeletrack.structures.Reconstruction`). :func:`stream` shares the frame rate, the frames
and the tracker, in bounded memory.
"""

from __future__ import annotations

import logging
import os
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Callable, Iterator

import numpy as np

from ._compat import deprecated_names
from .config import Config
from .execution import ChunkParams, chunked_per_frame
from .frame import FrameParams, frames
from .refinement import ExtraFactors, PoolParams, RefinementResult, refine_tracks
from .refinement import problem as _problem
from .structures import DetectionSequence, FrameRate, FrameResult, Reconstruction, Track, decide_frame_rate
from .tracking import IncrementalTracker, ReleasedFrame

__all__ = ["reconstruct", "stream", "per_frame", "frame_rate", "in_first_timeline", "collect", "finish_tracks",
           "refine", "summarise", "Collected"]

log = logging.getLogger(__name__)


def frame_rate(detections: DetectionSequence, config: Config) -> FrameRate:
    """The run's frame rate: the input's, else ``tracking.fps``, announced as a warning at the start
    of the run (tracking's tolerances are speeds and accelerations: a wrong rate is a wrong
    tolerance). The command line sets the input's rate from ``--fps`` or a project's Config.toml
    before this, with the same :func:`skeletrack.structures.decide_frame_rate`."""
    rate = decide_frame_rate((detections.fps, "the input"), default=config.tracking.fps,
                             default_source="tracking.fps")
    if rate.assumed and config.tracking.enabled:
        log.warning("no frame rate given: tracking and refinement assume %g Hz (tracking.fps); give the "
                    "input's with --fps HZ", rate.hz)
    return rate


@dataclass
class Collected:
    """What the per-frame steps of a run leave for the rest of the pipeline.

    Attributes
    ----------
    frames : list of int, the frames processed
    labels : list of (frame, per-camera labels, per-camera swaps), as in ``FrameResult``
    measured : dict (frame, skeleton) -> (points, obs_px, obs_conf), for refinement
    tracker : IncrementalTracker or None (tracking off)
    per_frame_tracks : list of Track, with tracking off: each frame's skeletons as tracks of one frame
    reprojection : (sum, count) of the triangulated joints' reprojection errors, px
    timings : dict of seconds per stage
    chunk_stats : dict, the chunked run's counts (empty for a serial run)
    """

    frames: list[int] = field(default_factory=list)
    labels: list = field(default_factory=list)
    measured: dict = field(default_factory=dict)
    tracker: IncrementalTracker | None = None
    per_frame_tracks: list[Track] = field(default_factory=list)
    reprojection: list = field(default_factory=lambda: [0.0, 0])
    timings: dict = field(default_factory=dict)
    chunk_stats: dict = field(default_factory=dict)

    def add_reprojection(self, result: FrameResult) -> float:
        """Count a frame's reprojection errors; the mean so far, px (NaN before any)."""
        ok = np.isfinite(result.reproj_px)
        self.reprojection[0] += float(result.reproj_px[ok].sum())
        self.reprojection[1] += int(ok.sum())
        return self.reprojection[0] / self.reprojection[1] if self.reprojection[1] else float("nan")


def per_frame(detections: DetectionSequence, config: Config = Config(),
              on_frame: Callable[[FrameResult], None] | None = None,
              timings: dict[str, float] | None = None,
              predict: Callable[[int], np.ndarray] | None = None) -> Iterator[FrameResult]:
    """Every frame's step (:func:`skeletrack.frame.reconstruct_frame`), yielding :class:`FrameResult`.

    A calibration with time offsets puts the frames in the first camera's timeline first
    (:func:`in_first_timeline`), as :func:`reconstruct` does.

    Parameters
    ----------
    detections : DetectionSequence
    config : Config
    on_frame : callable, optional
        Called with each frame's result (progress reporting).
    timings : dict, optional
        Accumulates seconds spent in ``"read"`` and ``"associate"`` (and ``"compile"`` on the very
        first run, when numba compiles the kernels).
    predict : callable(frame) -> (K, J, 3), optional
        Tracked skeletons extrapolated to a frame, to guide it (the tracker of a script of its own;
        :func:`reconstruct` guides with its own tracker).
    """
    guide = _Predictor(predict) if predict is not None else None
    detections, _ = in_first_timeline(detections)
    for result, _ in frames(detections, detections.frames, detections.rig, detections.skeleton,
                            FrameParams.from_config(config), guide, True, timings):
        if on_frame is not None:
            on_frame(result)
        yield result


class _Predictor:
    """A prediction callable as the tracker :func:`skeletrack.frame.frames` asks for."""

    def __init__(self, predict: Callable[[int], np.ndarray]):
        self._predict = predict

    def predict(self, frame: int):
        return None, self._predict(frame)

    def push(self, result: FrameResult) -> None:
        return None


def collect(detections: DetectionSequence, config: Config, fps: float, *,
            on_frame: Callable[[FrameResult], None] | None = None, executor=None, workers: int = 1,
            chunks: ChunkParams | None = None, checkpoint: str | os.PathLike | None = None) -> Collected:
    """Run every frame's step, each frame's skeletons pushed into the tracker as they come.

    Serial: the tracker's predictions guide each next frame. Chunked (an executor or a
    checkpoint, :func:`skeletrack.execution.chunked_per_frame`): each chunk guides itself and the
    results, identical to the serial ones, are pushed here in order.
    """
    out = Collected()
    tracking = config.tracking.enabled
    tracker = IncrementalTracker(config.tracking, fps, release=False) if tracking else None
    out.tracker = tracker
    refine = tracking and config.refinement.enabled
    chunked = executor is not None or checkpoint is not None
    if chunked:
        t_start = time.perf_counter()
        results = ((r, None) for r in chunked_per_frame(detections, config, executor, chunks or ChunkParams(),
                                                         checkpoint, workers, None, out.chunk_stats, fps))
    else:
        results = frames(detections, detections.frames, detections.rig, detections.skeleton,
                         FrameParams.from_config(config), tracker, config.tracking.guided, out.timings)
    t_track = 0.0
    for result, _ in results:
        out.frames.append(result.frame)
        out.add_reprojection(result)
        if refine:
            out.measured.update(_problem.frame_observations([result]))
        if tracker is not None:
            if chunked:  # (the serial run's frames pushed it already)
                t0 = time.perf_counter()
                tracker.push(result)
                t_track += time.perf_counter() - t0
            out.labels.append((result.frame, result.labels, result.swapped))
        else:
            first = len(out.per_frame_tracks)
            for k in range(result.num_skeletons):
                out.per_frame_tracks.append(Track(first + k, np.array([result.frame]),
                                                  result.points[k:k + 1].copy()))
            out.labels.append((result.frame, tuple(np.where(lab >= 0, lab + first, -1) for lab in result.labels),
                               result.swapped))
        if on_frame is not None:
            on_frame(result)
    out.timings["track"] = out.timings.get("track", 0.0) + t_track
    if chunked:
        out.timings["associate"] = time.perf_counter() - t_start - t_track  # wall time, all workers together
    return out


def finish_tracks(collected: Collected) -> tuple[list[Track], dict | None]:
    """The tracks (culled, filtered, filled; :meth:`IncrementalTracker.finish`) and which track
    each (frame, skeleton) joined; with tracking off, each frame's skeletons and no membership."""
    if collected.tracker is None:
        return collected.per_frame_tracks, None
    t0 = time.perf_counter()
    tracks, membership = collected.tracker.finish()
    collected.timings["track"] = collected.timings.get("track", 0.0) + time.perf_counter() - t0
    return tracks, membership


def refine(tracks: list[Track], membership: dict, collected: Collected, detections: DetectionSequence, config: Config,
           fps: float, on_track: Callable[[RefinementResult], None] | None = None, executor=None,
           extra_factors: ExtraFactors | None = None, pool: PoolParams | None = None
           ) -> tuple[list[Track], list[RefinementResult], float]:
    """Refine every track (:func:`skeletrack.refinement.refine_tracks`).

    Returns
    -------
    tracks : the refined tracks
    results : one RefinementResult per track
    reprojection_px : the mean distance of the refined joints' projections to the detections they
        came from, px
    """
    rig, skeleton = detections.rig, detections.skeleton
    t0 = time.perf_counter()
    problems = _problem.track_problems(tracks, membership, collected.measured, rig, skeleton, fps)
    results = refine_tracks(problems, config.refinement, on_track, executor, pool=pool, extra_factors=extra_factors)
    refined_tracks = [Track(tr.id, tr.frames, r.points) for tr, r in zip(tracks, results)]
    failed = sum(r.status == "failed" for r in results)
    if failed:
        log.warning("refinement failed for %d of %d tracks (kept their plain triangulation)", failed, len(results))
    total, count = 0.0, 0
    for prob, r in zip(problems, results):
        px = np.moveaxis(rig.project(r.points, distort=False), 0, 2)  # (T, J, C, 2), undistorted as obs_px
        d = np.linalg.norm(px - prob.obs_px, axis=-1)
        seen = (prob.obs_conf > 0) & np.isfinite(d)
        total += float(d[seen].sum())
        count += int(seen.sum())
    collected.timings["refine"] = time.perf_counter() - t0
    return refined_tracks, results, (total / count if count else float("nan"))


def summarise(detections: DetectionSequence, collected: Collected, tracks: list[Track], membership: dict | None,
              refined: list[RefinementResult], refined_px: float, fps: float) -> Reconstruction:
    """The :class:`Reconstruction`: tracks, every 2D pose's track, timings and statistics."""
    rows, swaps = [], []
    for frame, per_cam, swapped in collected.labels:
        for c, lab in enumerate(per_cam):
            if len(lab) == 0:
                continue
            swaps.append(swapped[c] if swapped else np.zeros(len(lab), np.uint8))
            if membership is not None:
                ids = np.array([membership.get((frame, int(k)), -1) if k >= 0 else -1 for k in lab])
            else:
                ids = lab
            rows.append(np.stack([np.full(len(lab), frame), np.full(len(lab), c), np.arange(len(lab)), ids], axis=1))
    assignments = np.concatenate(rows).astype(np.int64) if rows else np.zeros((0, 4), np.int64)
    swapped = np.concatenate(swaps).astype(np.uint8) if swaps else np.zeros(0, np.uint8)
    log.info("reconstructed %d frames: %d tracks", len(collected.frames), len(tracks))
    rec = Reconstruction(detections.skeleton, detections.rig.names, collected.frames, tracks, assignments, fps,
                         collected.timings, swapped)
    rec.refinement = refined
    total, count = collected.reprojection
    if count:
        rec.stats["reprojection_px"] = total / count
    if refined:
        rec.stats["refined_reprojection_px"] = refined_px
    if collected.chunk_stats:
        s = collected.chunk_stats
        rec.stats.update({"chunks": float(s["chunks"]), "chunks_rerun": float(s["rerun"]),
                          "chunks_from_checkpoint": float(s["from_checkpoint"]),
                          "chunks_task_seconds": float(s["seconds"])})
    return rec


def reconstruct(detections: DetectionSequence, config: Config = Config(),
                on_frame: Callable[[FrameResult], None] | None = None,
                on_track: Callable[[RefinementResult], None] | None = None, *,
                executor=None, workers: int = 1, chunks: ChunkParams | None = None,
                checkpoint: str | os.PathLike | None = None, extra_factors: ExtraFactors | None = None,
                pool: PoolParams | None = None) -> Reconstruction:
    """Reconstruct tracked 3D skeletons from multi-view 2D detections.

    Stages: every frame's step (track guidance, 2D error correction, cross-view association,
    triangulation; :mod:`skeletrack.frame`), then tracking with gap filling and filtering, then the
    refinement of every track in a factor graph (see ``config``; ``config.refinement.enabled =
    False`` gives the plain triangulation).

    Parameters
    ----------
    detections : DetectionSequence
        2D poses per camera and frame with their rig and skeleton (``skeletrack.io.read_detections``).
    config : Config
        Parameters of every stage.
    on_frame : callable, optional
        Called once per processed frame with its :class:`FrameResult` (for progress bars).
    on_track : callable, optional
        Called once per refined track with its :class:`~skeletrack.refinement.RefinementResult`.
    executor : optional
        Run the per-frame steps in chunks and refine the tracks on it: a
        :class:`concurrent.futures.Executor` (:func:`skeletrack.execution.local_executor`) or a
        ``dask.distributed.Client``; the output is the serial run's (:mod:`skeletrack.execution`).
    workers : int
        The executor's workers (how many chunks run ahead).
    chunks : ChunkParams, optional
        How to split the frames (with an executor or a checkpoint).
    checkpoint : folder, optional
        Save each finished chunk there; a rerun with the same input and configuration resumes
        from the saved chunks and gives the same output.
    extra_factors : callable, optional
        ``fn(track_id, frames, key)`` returning GTSAM factors to add to each window's graph of the
        refinement (:func:`skeletrack.refinement.refine_track`); it runs in the worker processes
        too, so it must be picklable (a module-level function or a ``functools.partial`` of one).
    pool : PoolParams, optional
        The processes that refine the tracks when no ``executor`` is given (default: one per core
        from 200 person-frames where processes fork, :class:`skeletrack.execution.PoolParams`).

    Returns
    -------
    Reconstruction
        With tracking off, each frame's skeletons are tracks of one frame.

    Example
    -------
    >>> from skeletrack.synthetic import make_scene
    >>> scene = make_scene("demo", seed=0)
    >>> rec = reconstruct(scene.detections)
    >>> len(rec.tracks)
    3
    """
    if len(detections.rig) < 2:
        log.warning("the rig has one camera (%s): a single camera cannot triangulate: the output will be empty",
                    detections.rig.names[0])
    detections, offsets = in_first_timeline(detections)
    fps = frame_rate(detections, config).hz
    collected = collect(detections, config, fps, on_frame=on_frame, executor=executor, workers=workers,
                        chunks=chunks, checkpoint=checkpoint)
    _warn_single_camera(detections, collected)
    tracks, membership = finish_tracks(collected)
    refined, refined_px = [], float("nan")
    if config.tracking.enabled and config.refinement.enabled and tracks:
        tracks, refined, refined_px = refine(tracks, membership, collected, detections, config, fps, on_track,
                                             executor, extra_factors, pool)
    rec = summarise(detections, collected, tracks, membership, refined, refined_px, fps)
    rec.time_offsets_frames = offsets
    return rec


def in_first_timeline(detections: DetectionSequence) -> tuple[DetectionSequence, tuple[float, ...] | None]:
    """The detections in the first camera's timeline when the calibration holds time offsets
    (``Camera.time_offset_frames``, e.g. from ``skeletrack calibrate --sync``), and the whole-frame
    offsets applied (None when the cameras are in step: then the detections are returned as they
    are). See :func:`skeletrack.selfcal.apply_time_offsets`."""
    if not any(c.time_offset_frames for c in detections.rig):
        return detections, None
    from .selfcal import apply_time_offsets

    offsets = tuple(float(round(c.time_offset_frames)) for c in detections.rig)
    log.info("time offsets %s frames (the calibration's time_offset_frames): frames are the first camera's",
             list(offsets))
    return apply_time_offsets(detections), offsets


def _warn_single_camera(detections: DetectionSequence, collected: Collected) -> None:
    with_poses = {c for _, per_cam, _ in collected.labels for c, lab in enumerate(per_cam) if len(lab)}
    if len(detections.rig) >= 2 and len(with_poses) == 1:
        log.warning("only camera %s has detections: a single camera cannot triangulate: the output will be empty",
                    detections.rig.names[with_poses.pop()])


def stream(detections: DetectionSequence, config: Config = Config(),
           on_frame: Callable[[FrameResult], None] | None = None,
           stats: dict | None = None) -> Iterator[ReleasedFrame]:
    """Reconstruct frame by frame in bounded memory, yielding each frame once its tracks are final.

    The frames' steps (guided by the tracks, as in :func:`reconstruct`), tracking, gap filling and
    the filters, with a :class:`~skeletrack.tracking.IncrementalTracker` that forgets what no later
    frame needs: memory stays flat however long the sequence, as long as the reader streams (the
    OpenPose and synthetic readers do). Frames come out in order, a few dozen frames behind the
    input (``max_gap_frames``, more while a new track waits for its cull).

    Differences from :func:`reconstruct`: no refinement (it needs whole tracks: run
    :func:`reconstruct` for it), no 2D assignments, and the cull of short or sparse tracks is
    decided on a track's first ``min_length_frames`` frames (see
    :meth:`~skeletrack.tracking.IncrementalTracker.verdict`). With tracking off each frame's
    skeletons come out at once with id -1.

    Parameters
    ----------
    detections : DetectionSequence
    config : Config
    on_frame : callable, optional
        Called with each frame's per-frame result as it is processed (progress reporting).
    stats : dict, optional
        Filled while running: ``frames``, ``released``, ``tracks_kept``, ``tracks_culled``,
        ``reprojection_px`` (mean reprojection error of the triangulated joints).

    Yields
    ------
    ReleasedFrame
        ``ids`` the track ids, ``points (K, J, 3)`` metres, ``measured`` False for filled-in
        skeletons; culled tracks left out, ``provisional`` all False.
    """
    if config.refinement.enabled and config.tracking.enabled:
        log.info("streaming: the output is the tracked and filtered triangulation (refinement needs whole tracks)")
    stats = {} if stats is None else stats
    stats.update(frames=0, released=0, tracks_kept=0, tracks_culled=0, reprojection_px=float("nan"))
    detections, _ = in_first_timeline(detections)
    fps = frame_rate(detections, config).hz
    tracking = config.tracking.enabled
    tracker = IncrementalTracker(config.tracking, fps, release=True, bounded=True) if tracking else None
    waiting: deque[ReleasedFrame] = deque()  # released, but a track in it has no cull verdict yet
    newest = -1  # track ids grow with a track's first frame, and frames come out in order
    counts = Collected()

    def ready(done: ReleasedFrame) -> bool:
        return all(tracker.verdict(int(t)) is not None for t in done.ids)

    def emit(done: ReleasedFrame) -> ReleasedFrame:
        nonlocal newest
        keep = np.array([bool(tracker.verdict(int(t))) for t in done.ids], dtype=bool)
        for t, k in zip(done.ids.tolist(), keep.tolist()):
            if t > newest:
                stats["tracks_kept" if k else "tracks_culled"] += 1
        newest = max(newest, int(done.ids.max(initial=-1)))
        stats["released"] += 1
        return ReleasedFrame(done.frame, done.ids[keep], done.points[keep], done.measured[keep],
                             np.zeros(int(keep.sum()), dtype=bool), done.skeleton[keep])

    for result, released in frames(detections, detections.frames, detections.rig, detections.skeleton,
                                   FrameParams.from_config(config), tracker, config.tracking.guided):
        stats["frames"] += 1
        stats["reprojection_px"] = counts.add_reprojection(result)
        if on_frame is not None:
            on_frame(result)
        if tracker is None:
            K = result.num_skeletons
            stats["released"] += 1
            yield ReleasedFrame(result.frame, np.full(K, -1, np.int64), result.points, np.ones(K, bool),
                                np.zeros(K, bool), np.arange(K))
            continue
        waiting.extend(released)
        while waiting and ready(waiting[0]):
            yield emit(waiting.popleft())
    if tracker is not None:
        waiting.extend(tracker.flush())
        while waiting:
            yield emit(waiting.popleft())


# Moved in 0.1 (issue 14); removed in 0.2.
__getattr__ = deprecated_names(__name__, {"track_problems": "skeletrack.refinement.track_problems",
                                          "frame_observations": "skeletrack.refinement.frame_observations"})
