"""The whole pipeline, stage by stage: :func:`reconstruct` reads like its table of contents."""

from __future__ import annotations

import logging
import time
from typing import Callable

import numpy as np

from . import _algorithm1
from .association import associate_frame
from .config import Config
from .structures import DetectionSequence, FrameResult, Reconstruction, Track

__all__ = ["reconstruct", "per_frame"]

log = logging.getLogger(__name__)


def per_frame(detections: DetectionSequence, config: Config = Config(),
              on_frame: Callable[[FrameResult], None] | None = None,
              timings: dict[str, float] | None = None):
    """Associate and triangulate every frame (stages 3 and 4), yielding :class:`FrameResult`.

    Parameters
    ----------
    detections : DetectionSequence
    config : Config
    on_frame : callable, optional
        Called with each frame's result (progress reporting).
    timings : dict, optional
        Accumulates seconds spent in ``"read"`` and ``"associate"`` (and ``"compile"`` on the very
        first run, when numba compiles the association kernel).
    """
    rig, skeleton = detections.rig, detections.skeleton
    clock = time.perf_counter
    t0 = clock()
    _algorithm1.warm_up()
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
        result = associate_frame(rig, skeleton, frame, config.association, config.triangulation,
                                 config.correction)
        t2 = clock()
        if timings is not None:
            timings["read"] = timings.get("read", 0.0) + (t1 - t0)
            timings["associate"] = timings.get("associate", 0.0) + (t2 - t1)
        if on_frame is not None:
            on_frame(result)
        yield result


def reconstruct(detections: DetectionSequence, config: Config = Config(),
                on_frame: Callable[[FrameResult], None] | None = None) -> Reconstruction:
    """Reconstruct 3D skeletons from multi-view 2D detections.

    Parameters
    ----------
    detections : DetectionSequence
        2D poses per camera and frame with their rig and skeleton (``skeletrack.io.read_detections``).
    config : Config
        Parameters of every stage.
    on_frame : callable, optional
        Called once per processed frame with its :class:`FrameResult` (for progress bars).

    Returns
    -------
    Reconstruction
        Until tracking links them, each frame's skeletons are tracks of one frame.

    Example
    -------
    >>> from skeletrack.synthetic import make_scene
    >>> scene = make_scene("demo", seed=0)
    >>> rec = reconstruct(scene.detections)
    >>> len(rec.frames)
    60
    """
    timings: dict[str, float] = {}
    tracks: list[Track] = []
    rows: list[np.ndarray] = []
    frames: list[int] = []
    for result in per_frame(detections, config, on_frame, timings):
        frames.append(result.frame)
        first = len(tracks)
        for k in range(result.num_skeletons):
            tracks.append(Track(first + k, np.array([result.frame]), result.points[k:k + 1].copy()))
        for c, labels in enumerate(result.labels):
            if len(labels) == 0:
                continue
            ids = np.where(labels >= 0, labels + first, -1)
            rows.append(np.stack([np.full(len(labels), result.frame), np.full(len(labels), c),
                                  np.arange(len(labels)), ids], axis=1))
    assignments = np.concatenate(rows).astype(np.int64) if rows else np.zeros((0, 4), np.int64)
    log.info("reconstructed %d frames: %d skeletons", len(frames), len(tracks))
    return Reconstruction(detections.skeleton, detections.rig.names, frames, tracks, assignments,
                          detections.fps, timings)
