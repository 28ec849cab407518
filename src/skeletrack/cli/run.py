"""Running the pipeline for a command: progress bars, the executor the flags ask for, the summary."""

from __future__ import annotations

import logging
import os
import sys
import time

from ..errors import InputError

__all__ = ["progress", "run_reconstruct", "summary_lines"]

log = logging.getLogger("skeletrack")


class _Silent:
    """The progress bar of ``-q``: nothing to draw, and tqdm not even imported."""

    def update(self, n: int = 1) -> None:
        pass

    def set_description_str(self, desc: str, refresh: bool = True) -> None:
        pass

    def close(self) -> None:
        pass


def progress(total: int | None, desc: str, quiet: bool, unit: str = "frame", bar_format: str | None = None):
    """A tqdm bar on stderr, with its rate (silent with -q); ``bar_format`` as tqdm's."""
    if quiet:
        return _Silent()
    from tqdm import tqdm

    # No monitor thread (tqdm starts one even for a disabled bar): the refinement forks its pool
    # only from a process without other threads.
    tqdm.monitor_interval = 0
    # disable=None: tqdm stays silent when stderr is not a terminal (logs, CI).
    return tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, disable=True if quiet else None, leave=False,
                dynamic_ncols=True, bar_format=bar_format)


def run_reconstruct(seq, config, quiet: bool, args=None):
    from ..execution import ChunkParams
    from ..pipeline import reconstruct

    if not quiet and not _kernel_cached():
        print("skeletrack: compiling the kernels (first run only: about 11 s on 2 cores, then cached)",
              file=sys.stderr)
    bar = progress(len(seq), "associate", quiet)
    bars = [bar]

    def on_track(_result):
        if len(bars) == 1:  # the per-frame stages are done: a bar for the refinement
            bars[0].close()
            bars.append(progress(None, "refine", quiet, unit="track"))
        bars[-1].update(1)

    t0 = time.perf_counter()
    chunk_frames = getattr(args, "chunk_frames", None)
    if chunk_frames is not None and chunk_frames < 1:
        raise InputError(f"--chunk-frames must be at least 1; got {chunk_frames}")
    chunks = ChunkParams(chunk_frames=chunk_frames) if chunk_frames else None
    checkpoint = getattr(args, "checkpoint", None)
    executor, workers = _executor(args) if args is not None else (None, 1)
    try:
        rec = reconstruct(seq, config, on_frame=lambda _: bar.update(1), on_track=on_track, executor=executor,
                          workers=workers, chunks=chunks, checkpoint=checkpoint)
    except ValueError as exc:
        raise InputError(str(exc)) from None
    finally:
        for b in bars:
            b.close()
        if executor is not None:
            (executor.close() if hasattr(executor, "close") else executor.shutdown())
    if "chunks" in rec.stats:
        log.info("%d chunks on %d workers: %d run again from the previous chunk, %d from the checkpoint",
                 rec.stats["chunks"], workers, rec.stats["chunks_rerun"], rec.stats["chunks_from_checkpoint"])
    return rec, time.perf_counter() - t0


def _executor(args):
    """The executor the flags ask for: (executor or None, workers)."""
    from ..execution import DaskExecutor, local_executor

    scheduler, local = getattr(args, "scheduler", None), getattr(args, "dask_local", None)
    workers = getattr(args, "workers", None)
    if scheduler and local is not None:
        raise InputError("give --scheduler or --dask-local, not both")
    if scheduler or local is not None:
        if local is not None and local < 1:
            raise InputError(f"--dask-local needs at least 1 worker; got {local}")
        ex = DaskExecutor(scheduler=scheduler, local_workers=local)
        return ex, ex.workers
    if workers is not None and workers < 0:
        raise InputError(f"--workers must be >= 0; got {workers}")
    if workers is not None and workers != 1:
        n = workers or (os.cpu_count() or 1)
        return local_executor(n), n
    return None, 1


def _kernel_cached() -> bool:
    """Has numba cached the compiled kernels next to the package?"""
    from .._kernels import cached

    return cached()


def summary_lines(rec, seconds: float) -> list[str]:
    import numpy as np

    n_frames = len(rec.frames)
    per_frame = np.bincount(np.concatenate([t.frames for t in rec.tracks]) - min(rec.frames), minlength=n_frames) \
        if rec.tracks and n_frames else np.zeros(max(n_frames, 1))
    a = rec.assignments
    assigned = int((a[:, 3] >= 0).sum()) if len(a) else 0
    lines = [
        f"frames: {n_frames}   2D poses: {len(a)} ({assigned} assigned to a skeleton)",
        f"skeletons per frame: mean {per_frame.mean():.2f}, max {int(per_frame.max()) if len(per_frame) else 0}"
        f"   tracks: {len(rec.tracks)}",
    ]
    if "reprojection_px" in rec.stats:
        text = f"mean reprojection error: {rec.stats['reprojection_px']:.2f} px (triangulation, its inlier views)"
        if "refined_reprojection_px" in rec.stats:
            text += f", {rec.stats['refined_reprojection_px']:.2f} px (refined, every detection used)"
        lines.append(text)
    if rec.refinement:
        status = {}
        for r in rec.refinement:
            status[r.status] = status.get(r.status, 0) + 1
        lines.append("refinement: " + ", ".join(f"{n} {k}" for k, n in sorted(status.items())))
    timings = dict(rec.timings)
    compile_s = timings.pop("compile", None)
    if timings:
        stages = ", ".join(f"{k} {v * 1e3 / max(n_frames, 1):.2f}" for k, v in timings.items())
        lines.append(f"time per frame (ms): {stages}")
    if compile_s:
        lines.append(f"one-time compilation of the kernels: {compile_s:.1f} s (cached for later runs)")
    lines.append(f"total time: {seconds:.2f} s")
    return lines
