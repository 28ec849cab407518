"""The whole pipeline, stage by stage: :func:`reconstruct` reads like its table of contents."""

from __future__ import annotations

import logging
import os
import time
from collections import deque
from typing import Callable, Iterator

import numpy as np

from . import _kernels
from .config import Config
from .execution import ChunkParams, associate_configured, chunked_per_frame
from .refinement import TrackProblem, refine_tracks
from .structures import DetectionSequence, FrameResult, Reconstruction, Track
from .tracking import IncrementalTracker, ReleasedFrame

__all__ = ["reconstruct", "per_frame", "stream", "track_problems", "frame_observations"]

log = logging.getLogger(__name__)


def _frame_rate(detections: DetectionSequence, config: Config) -> float:
    """The input's frame rate, else ``tracking.fps``, saying so: tracking's thresholds are speeds."""
    if detections.fps:
        return float(detections.fps)
    if config.tracking.enabled:
        log.info("the input states no frame rate: tracking and refinement assume tracking.fps = %g Hz "
                 "(give --fps, or set tracking.fps)", config.tracking.fps)
    return float(config.tracking.fps)


def per_frame(detections: DetectionSequence, config: Config = Config(),
              on_frame: Callable[[FrameResult], None] | None = None,
              timings: dict[str, float] | None = None,
              predict: Callable[[int], np.ndarray] | None = None):
    """Correct, associate and triangulate every frame (stages 1-3), yielding :class:`FrameResult`.

    Parameters
    ----------
    detections : DetectionSequence
    config : Config
    on_frame : callable, optional
        Called with each frame's result (progress reporting).
    timings : dict, optional
        Accumulates seconds spent in ``"read"`` and ``"associate"`` (and ``"compile"`` on the very
        first run, when numba compiles the association kernel).
    predict : callable(frame) -> (K, J, 3), optional
        Tracked skeletons extrapolated to a frame, to guide its association.
    """
    rig, skeleton = detections.rig, detections.skeleton
    clock = time.perf_counter
    t0 = clock()
    _kernels.warm_up()
    if timings is not None and clock() - t0 > 0.5:
        timings["compile"] = clock() - t0  # the first run compiles the association kernel, once
    it = iter(detections)
    while True:
        t0 = clock()
        try:
            frame = next(it)
        except StopIteration:
            break
        t1 = clock()
        predicted = predict(frame.frame) if predict is not None else None
        result = associate_configured(rig, skeleton, frame, config, predicted)
        t2 = clock()
        if timings is not None:
            timings["read"] = timings.get("read", 0.0) + (t1 - t0)
            timings["associate"] = timings.get("associate", 0.0) + (t2 - t1)
        if on_frame is not None:
            on_frame(result)
        yield result


def reconstruct(detections: DetectionSequence, config: Config = Config(),
                on_frame: Callable[[FrameResult], None] | None = None,
                on_track: Callable[[object], None] | None = None, *,
                executor=None, workers: int = 1, chunks: ChunkParams | None = None,
                checkpoint: str | os.PathLike | None = None) -> Reconstruction:
    """Reconstruct tracked 3D skeletons from multi-view 2D detections.

    Stages: 2D error correction, cross-view association and triangulation per frame, then
    tracking with gap filling and filtering, then the refinement of every track in a factor
    graph (see ``config``; ``config.refinement.enabled = False`` gives the plain triangulation).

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
        Run the per-frame stages in chunks and refine the tracks on it: a
        :class:`concurrent.futures.Executor` (:func:`skeletrack.execution.local_executor`) or a
        ``dask.distributed.Client``; the output is the serial run's (:mod:`skeletrack.execution`).
    workers : int
        The executor's workers (how many chunks run ahead).
    chunks : ChunkParams, optional
        How to split the frames (with an executor or a checkpoint).
    checkpoint : folder, optional
        Save each finished chunk there; a rerun with the same input and configuration resumes
        from the saved chunks and gives the same output.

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
    timings: dict[str, float] = {}
    one_camera = len(detections.rig) < 2
    if one_camera:
        log.warning("the rig has one camera (%s): a single camera cannot triangulate: the output will be empty",
                    detections.rig.names[0])
    fps = _frame_rate(detections, config)
    tracking = config.tracking.enabled
    tracker = IncrementalTracker(config.tracking, fps, release=False) if tracking else None
    guided = config.tracking.guided
    predict = (lambda f: tracker.predict(f)[1]) if guided else None
    frames: list[int] = []
    labels: list[tuple[int, tuple[np.ndarray, ...]]] = []
    refine = tracking and config.refinement.enabled
    measured: dict[tuple[int, int], tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
    per_frame_tracks: list[Track] = []
    t_track = 0.0
    reproj_sum, reproj_n = 0.0, 0
    chunked = executor is not None or checkpoint is not None
    if chunked:
        chunk_stats: dict = {}
        t_start = time.perf_counter()
        stream = chunked_per_frame(detections, config, executor, chunks or ChunkParams(), checkpoint, workers,
                                   on_frame, chunk_stats)
    else:
        stream = per_frame(detections, config, on_frame, timings, predict)
    for result in stream:
        frames.append(result.frame)
        ok = np.isfinite(result.reproj_px)
        reproj_sum += float(result.reproj_px[ok].sum())
        reproj_n += int(ok.sum())
        if refine:
            measured.update(frame_observations([result]))
        if tracker is not None:
            t0 = time.perf_counter()
            tracker.push(result)
            t_track += time.perf_counter() - t0
            labels.append((result.frame, result.labels, result.swapped))
        else:
            first = len(per_frame_tracks)
            for k in range(result.num_skeletons):
                per_frame_tracks.append(Track(first + k, np.array([result.frame]), result.points[k:k + 1].copy()))
            labels.append((result.frame, tuple(np.where(lab >= 0, lab + first, -1) for lab in result.labels),
                           result.swapped))
    if chunked:
        timings["associate"] = time.perf_counter() - t_start - t_track  # wall time, all workers together
    with_poses = {c for _, per_cam, _ in labels for c, lab in enumerate(per_cam) if len(lab)}
    if not one_camera and len(with_poses) == 1:
        log.warning("only camera %s has detections: a single camera cannot triangulate: the output will be empty",
                    detections.rig.names[with_poses.pop()])
    if tracker is not None:
        t0 = time.perf_counter()
        tracks, membership = tracker.finish()
        timings["track"] = t_track + time.perf_counter() - t0
    else:
        tracks, membership = per_frame_tracks, None
    refined = []
    if refine and tracks:
        t0 = time.perf_counter()
        tracks, refined, refined_px = _refine(tracks, membership, measured, detections, config, fps, on_track,
                                              executor)
        timings["refine"] = time.perf_counter() - t0
    rows, swaps = [], []
    for frame, per_cam, swapped in labels:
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
    log.info("reconstructed %d frames: %d tracks", len(frames), len(tracks))
    rec = Reconstruction(detections.skeleton, detections.rig.names, frames, tracks, assignments, fps, timings,
                         swapped)
    rec.refinement = refined
    if reproj_n:
        rec.stats["reprojection_px"] = reproj_sum / reproj_n
    if refined:
        rec.stats["refined_reprojection_px"] = refined_px
    if chunked:
        rec.stats.update({"chunks": float(chunk_stats["chunks"]), "chunks_rerun": float(chunk_stats["rerun"]),
                          "chunks_from_checkpoint": float(chunk_stats["from_checkpoint"]),
                          "chunks_task_seconds": float(chunk_stats["seconds"])})
    return rec


def stream(detections: DetectionSequence, config: Config = Config(),
           on_frame: Callable[[FrameResult], None] | None = None,
           stats: dict | None = None) -> Iterator[ReleasedFrame]:
    """Reconstruct frame by frame in bounded memory, yielding each frame once its tracks are final.

    Correction, association (guided by the tracks, as in :func:`reconstruct`), triangulation,
    tracking, gap filling and the filters, with a :class:`~skeletrack.tracking.IncrementalTracker`
    that forgets what no later frame needs: memory stays flat however long the sequence, as long
    as the reader streams (the OpenPose and synthetic readers do). Frames come out in order, a few
    dozen frames behind the input (``max_gap_frames``, more while a new track waits for its cull).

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
    fps = _frame_rate(detections, config)
    tracking = config.tracking.enabled
    tracker = IncrementalTracker(config.tracking, fps, release=True, bounded=True) if tracking else None
    predict = (lambda f: tracker.predict(f)[1]) if config.tracking.guided else None
    waiting: deque[ReleasedFrame] = deque()  # released, but a track in it has no cull verdict yet
    newest = -1  # track ids grow with a track's first frame, and frames come out in order
    reproj_sum, reproj_n = 0.0, 0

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

    for result in per_frame(detections, config, on_frame, None, predict):
        stats["frames"] += 1
        ok = np.isfinite(result.reproj_px)
        reproj_sum += float(result.reproj_px[ok].sum())
        reproj_n += int(ok.sum())
        stats["reprojection_px"] = reproj_sum / reproj_n if reproj_n else float("nan")
        if tracker is None:
            K = result.num_skeletons
            stats["released"] += 1
            yield ReleasedFrame(result.frame, np.full(K, -1, np.int64), result.points, np.ones(K, bool),
                                np.zeros(K, bool), np.arange(K))
            continue
        waiting.extend(tracker.push(result))
        while waiting and ready(waiting[0]):
            yield emit(waiting.popleft())
    if tracker is not None:
        waiting.extend(tracker.flush())
        while waiting:
            yield emit(waiting.popleft())


def frame_observations(results) -> dict[tuple[int, int], tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """What :func:`track_problems` needs of per-frame results: for each ``(frame, skeleton)`` its
    robust triangulation ``(J, 3)``, undistorted 2D joints ``(J, C, 2)`` and confidences ``(J, C)``."""
    return {(r.frame, k): (r.points[k], r.obs_px[k], r.obs_conf[k]) for r in results for k in range(r.num_skeletons)}


def track_problems(tracks: list[Track], membership: dict[tuple[int, int], int], measured: dict, rig,
                   skeleton, fps: float) -> list[TrackProblem]:
    """One :class:`~skeletrack.refinement.TrackProblem` per track, as the pipeline refines them.

    Parameters
    ----------
    tracks : list of Track
        From the tracker (``tracking.track`` or ``IncrementalTracker.finish``).
    membership : dict (frame, skeleton index) -> track id
    measured : dict (frame, skeleton index) -> (points, obs_px, obs_conf), see :func:`frame_observations`
    rig : Rig
    skeleton : Skeleton
    fps : float

    Returns
    -------
    list of TrackProblem: initial joints from the robust per-frame triangulation (the tracker's
    values where it had none: interpolated joints and frames), and the 2D joints behind them.
    """
    J, C = skeleton.num_joints, len(rig)
    K = np.stack([c.K for c in rig])
    R, t = rig.rotations, rig.translations
    by_track: dict[int, dict[int, int]] = {}
    for (f, k), tid in membership.items():
        by_track.setdefault(tid, {})[f] = k
    problems = []
    for tr in tracks:
        T = len(tr.frames)
        init = tr.points.copy()
        obs_px = np.full((T, J, C, 2), np.nan, dtype=np.float32)
        obs_conf = np.zeros((T, J, C), dtype=np.float32)
        mine = by_track.get(tr.id, {})
        for i, f in enumerate(tr.frames.tolist()):
            k = mine.get(f)
            if k is None:
                continue
            raw, px, conf = measured[(f, k)]
            init[i] = np.where(np.isfinite(raw), raw, init[i])
            obs_px[i], obs_conf[i] = px, conf
        problems.append(TrackProblem(tr.id, tr.frames, init, obs_px, obs_conf, K, R, t, skeleton.bone_array,
                                     skeleton.flip_index, float(fps)))
    return problems


def _refine(tracks, membership, measured, detections, config, fps, on_track=None, executor=None):
    """Refine every track: the refined tracks, their RefinementResults, and the mean distance (px)
    of the refined joints' projections to the detections they came from."""
    rig, skeleton = detections.rig, detections.skeleton
    problems = track_problems(tracks, membership, measured, rig, skeleton, fps)
    out = refine_tracks(problems, config.refinement, on_track, executor)
    refined_tracks = [Track(tr.id, tr.frames, pts) for tr, (pts, _, _) in zip(tracks, out)]
    results = [r for _, r, _ in out]
    failed = sum(r.status == "failed" for r in results)
    if failed:
        log.warning("refinement failed for %d of %d tracks (kept their plain triangulation)", failed, len(results))
    total, count = 0.0, 0
    for prob, (pts, _, _) in zip(problems, out):
        px = np.moveaxis(rig.project(pts, distort=False), 0, 2)  # (T, J, C, 2), undistorted as obs_px
        d = np.linalg.norm(px - prob.obs_px, axis=-1)
        seen = (prob.obs_conf > 0) & np.isfinite(d)
        total += float(d[seen].sum())
        count += int(seen.sum())
    return refined_tracks, results, (total / count if count else float("nan"))
