"""Chunked runs of the per-frame stages: parallel processes, a Dask cluster, checkpoints.

The per-frame stages (correction, association, triangulation) of one frame depend on the frames
before it only through the tracker's predictions (track-guided association), and those depend only
on the last ``max_gap_frames`` frames (:meth:`IncrementalTracker.window_state`). A chunked run
splits the frames into chunks and starts every chunk ``warmup_frames`` early with a fresh tracker:
after a few frames its window state is, almost always, the serial run's, and from there on every
result is the serial run's too. Chunk k is accepted when its window state at its first frame
equals the state the accepted chunk k - 1 ended with; otherwise it is run again from that state
(one chunk in sequence: slower, never different). Without guidance the frames are independent and
nothing needs checking. The output of a chunked run is therefore bit for bit the serial one
(tests check it), on any number of workers.

Executors are anything with ``submit(fn, *args) -> future`` whose futures have ``result()``:
:class:`concurrent.futures.ProcessPoolExecutor` (``--workers N``) and
``dask.distributed.Client`` (``--scheduler``, ``--dask-local``). Tasks get the frames' detections
themselves (read here, in order, a chunk at a time), so any input format works and a worker
needs no access to the input files.

With ``checkpoint``, every accepted chunk is saved there (written to a temporary name and
renamed); a rerun with the same input and configuration loads the saved chunks instead of
computing them and gives the same output as an uninterrupted run.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import pickle
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator

import numpy as np

from . import __version__
from .config import Config, config_to_toml
from .errors import InputError
from .frame import FrameParams, frames as frame_steps
from .io.export import atomic_write_bytes
from .refinement import PoolParams  # the refinement pool's settings: part of the execution's configuration
from .structures import DetectionSequence, FrameDetections, FrameResult, decide_frame_rate
from .tracking import IncrementalTracker

__all__ = ["ChunkParams", "PoolParams", "DaskExecutor", "chunked_per_frame", "local_executor", "run_chunk"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ChunkParams:
    """How a chunked run splits the frames.

    Attributes
    ----------
    chunk_frames : int
        Frames per chunk (the unit of work, of checkpoints and of the fallback).
    warmup_frames : int
        Frames a chunk runs before its first one, to build the tracker's state (at least
        ``tracking.max_gap_frames + 2``; with fewer, more chunks fail the check and run again).
    in_flight : int
        Chunks submitted ahead of the one being accepted (bounds the memory of a long run);
        0: twice the executor's workers.
    """

    chunk_frames: int = 500
    warmup_frames: int = 40
    in_flight: int = 0

    def __post_init__(self) -> None:
        if self.chunk_frames < 1:
            raise ValueError(f"chunk_frames must be >= 1; got {self.chunk_frames}")
        if self.warmup_frames < 0:
            raise ValueError(f"warmup_frames must be >= 0; got {self.warmup_frames}")
        if self.in_flight < 0:
            raise ValueError(f"in_flight must be >= 0; got {self.in_flight}")


@dataclass
class ChunkOutput:
    """What a chunk task returns."""

    results: list[FrameResult]
    start_state: tuple  # the tracker's window state before the chunk's first frame (after warm-up)
    end: IncrementalTracker | None  # trimmed tracker after the chunk's last frame (guided runs)
    seconds: float = 0.0


def run_chunk(rig, skeleton, config: Config, fps: float, frames: list[FrameDetections], first: int,
              tracker: IncrementalTracker | None = None) -> ChunkOutput:
    """The per-frame stages of ``frames[first:]``, after ``frames[:first]`` as warm-up.

    ``tracker`` (trimmed) continues an earlier chunk exactly; without it a fresh tracker starts at
    ``frames[0]``. A task function: everything it needs comes in its arguments.
    """
    t0 = time.perf_counter()
    guided = config.tracking.guided
    if guided and tracker is None:
        tracker = IncrementalTracker(config.tracking, fps, release=False)
    results, start_state = [], ()
    if guided and first == 0:
        start_state = tracker.window_state()
    steps = frame_steps(frames, [f.frame for f in frames], rig, skeleton, FrameParams.from_config(config),
                        tracker if guided else None, guided)
    for i, (result, _) in enumerate(steps):
        if i >= first:
            results.append(result)
        if guided and i + 1 == first:  # the tracker's state before the chunk's first frame
            start_state = tracker.window_state()
    end = tracker.trimmed() if guided else None
    return ChunkOutput(results, start_state, end, time.perf_counter() - t0)


def _fingerprint(detections: DetectionSequence, config: Config, params: ChunkParams) -> str:
    """Identifies a run: input, calibration, configuration, chunking and version."""
    h = hashlib.sha256()
    h.update(f"skeletrack {__version__}\n{detections.source}\n{detections.skeleton.name}\n{detections.fps!r}\n".encode())
    h.update(json.dumps(detections.frames).encode())
    for cam in detections.rig:
        h.update(cam.name.encode())
        for arr in (cam.K, cam.R, cam.t, cam.dist):
            h.update(np.ascontiguousarray(arr, dtype=float).tobytes())
    h.update(config_to_toml(config).encode())
    h.update(f"{params.chunk_frames} {params.warmup_frames}".encode())
    return h.hexdigest()


class _Checkpoint:
    """Accepted chunks saved in a folder: ``manifest.json`` and ``chunk-NNNNN.pkl``."""

    def __init__(self, folder: str | os.PathLike, fingerprint: str, num_chunks: int):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        manifest = self.folder / "manifest.json"
        doc = {"skeletrack_checkpoint": 1, "fingerprint": fingerprint, "chunks": num_chunks}
        if manifest.exists():
            try:
                old = json.loads(manifest.read_text())
            except (OSError, ValueError):
                raise InputError("not a skeletrack checkpoint (unreadable manifest.json)", manifest) from None
            if old.get("fingerprint") != fingerprint:
                raise InputError("this checkpoint belongs to another run (other input, configuration or version); "
                                 "give an empty folder or remove it", self.folder)
        else:
            atomic_write_bytes(manifest, json.dumps(doc).encode())

    def path(self, k: int) -> Path:
        return self.folder / f"chunk-{k:05d}.pkl"

    def load(self, k: int) -> ChunkOutput | None:
        path = self.path(k)
        if not path.exists():
            return None
        try:
            with open(path, "rb") as fh:
                return pickle.load(fh)
        except Exception as exc:  # a damaged file is recomputed, not trusted
            log.warning("checkpoint %s unreadable (%s); computing the chunk again", path, exc)
            return None

    def save(self, k: int, out: ChunkOutput) -> None:
        atomic_write_bytes(self.path(k), pickle.dumps(out, protocol=pickle.HIGHEST_PROTOCOL))


def _chunks_of(detections: DetectionSequence, size: int, warmup: int) -> Iterator[tuple[list[FrameDetections], int]]:
    """Read the frames in order; yield each chunk's frames (warm-up first) and its warm-up count."""
    tail: deque[FrameDetections] = deque(maxlen=warmup)  # the last ``warmup`` frames read
    chunk: list[FrameDetections] = []
    for frame in detections:
        chunk.append(frame)
        if len(chunk) == size:
            yield list(tail) + chunk, len(tail)
            tail.extend(chunk)
            chunk = []
    if chunk:
        yield list(tail) + chunk, len(tail)


def chunked_per_frame(detections: DetectionSequence, config: Config, executor, params: ChunkParams = ChunkParams(),
                      checkpoint: str | os.PathLike | None = None, workers: int = 1,
                      on_frame: Callable[[FrameResult], None] | None = None,
                      stats: dict | None = None, fps: float | None = None) -> Iterator[FrameResult]:
    """The per-frame results of every frame, in order, computed in chunks on ``executor``.

    Parameters
    ----------
    detections : DetectionSequence
    config : Config
    executor : object with ``submit``, or None to run the chunks in this process
    params : ChunkParams
    checkpoint : folder, optional
        Save accepted chunks there, and reuse the ones a previous run of the same input and
        configuration saved.
    workers : int
        The executor's workers (sets how many chunks run ahead).
    on_frame : callable, optional
        Called with each result as it is accepted.
    stats : dict, optional
        Filled with ``chunks``, ``rerun`` (chunks run again from the previous one's state),
        ``from_checkpoint`` and ``seconds`` (summed task time).
    fps : float, optional
        The run's frame rate (:func:`skeletrack.pipeline.frame_rate`); None decides it here the
        same way.

    Yields
    ------
    FrameResult, identical to what the serial run (:func:`skeletrack.frame.frames`) gives.
    """
    rig, skeleton = detections.rig, detections.skeleton
    if fps is None:
        fps = decide_frame_rate((detections.fps, "the input"), default=config.tracking.fps,
                                default_source="tracking.fps").hz
    guided = config.tracking.guided
    warmup = params.warmup_frames if guided else 0
    n_chunks = -(-len(detections) // params.chunk_frames)
    store = _Checkpoint(checkpoint, _fingerprint(detections, config, params), n_chunks) if checkpoint else None
    stats = stats if stats is not None else {}
    stats.update(chunks=n_chunks, rerun=0, from_checkpoint=0, seconds=0.0)
    ahead = params.in_flight or 2 * max(workers, 1)

    def submit(frames, first, tracker=None):
        if executor is None:
            return _Done(run_chunk(rig, skeleton, config, fps, frames, first, tracker))
        return executor.submit(run_chunk, rig, skeleton, config, fps, frames, first, tracker)

    pending: deque = deque()  # (k, future or saved output, frames, first, from the checkpoint)
    source = _chunks_of(detections, params.chunk_frames, warmup)
    k_next = 0
    previous: IncrementalTracker | None = None
    for k in range(n_chunks):
        while k_next < n_chunks and len(pending) < ahead:
            frames, first = next(source)
            saved = store.load(k_next) if store is not None else None
            if saved is not None:
                pending.append((k_next, _Done(saved), frames, first, True))
            else:  # (the first chunk, and every chunk of an unguided run, has no warm-up)
                pending.append((k_next, submit(frames, first), frames, first, False))
            k_next += 1
        _, future, frames, first, from_store = pending.popleft()  # chunk k: they come out in order
        out = future.result()
        if from_store:
            stats["from_checkpoint"] += 1
        elif guided and k > 0 and out.start_state != previous.window_state():
            # The warm-up did not reach the serial state: run this chunk on from the previous one's.
            log.info("chunk %d: warm-up state differs from the serial run's; running it from chunk %d's end", k, k - 1)
            stats["rerun"] += 1
            out = submit(frames[first:], 0, previous).result()
        stats["seconds"] += out.seconds
        if store is not None and not from_store:
            store.save(k, out)
        previous = out.end
        for result in out.results:
            if on_frame is not None:
                on_frame(result)
            yield result


class _Done:
    """A finished computation with the interface of a future."""

    def __init__(self, value):
        self._value = value

    def result(self):
        return self._value


def local_executor(workers: int):
    """A process pool of ``workers`` processes (spawned: safe with the numba and GTSAM state)."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    return ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"))


class DaskExecutor:
    """A ``dask.distributed`` client behind the ``submit``/``result`` interface (pip install
    "skeletrack[dask]").

    Parameters
    ----------
    scheduler : str, optional
        Address of a running scheduler (``tcp://HOST:PORT``: ``dask scheduler`` and ``dask worker``
        on a cluster, or dask-jobqueue on an HPC scheduler).
    local_workers : int, optional
        Start a local cluster of this many single-threaded worker processes instead.
    """

    def __init__(self, scheduler: str | None = None, local_workers: int | None = None):
        try:
            from dask.distributed import Client, LocalCluster
        except ImportError:
            raise InputError('the Dask executor needs dask.distributed: pip install "skeletrack[dask]"') from None
        self._cluster = None
        if scheduler:
            try:
                self.client = Client(scheduler, timeout="20s")
            except (OSError, TimeoutError) as exc:
                raise InputError(f"cannot reach the Dask scheduler at {scheduler} ({exc})") from None
        else:
            n = int(local_workers or 2)
            self._cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None)
            self.client = Client(self._cluster)
        self.workers = max(1, len(self.client.scheduler_info().get("workers", {})))

    def submit(self, fn, *args):
        # pure=False: a task run again with the same arguments (a chunk's fallback) is new work.
        return self.client.submit(fn, *args, pure=False)

    def close(self) -> None:
        self.client.close()
        if self._cluster is not None:
            self._cluster.close()

    def __enter__(self) -> "DaskExecutor":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
