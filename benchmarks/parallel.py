"""Parallel and distributed runs: wall time, identical output, and the Dask overhead per chunk.

One seeded synthetic scene (``--preset lab``, ``--frames`` frames) reconstructed by
:func:`skeletrack.pipeline.reconstruct` in this process, first serially, then chunked
(:mod:`skeletrack.execution`) on

- a process pool of ``--workers`` processes (``skeletrack reconstruct --workers N``);
- a local Dask cluster of ``--workers`` single-threaded worker processes (``--dask-local N``);
- a local Dask cluster of one worker with ever smaller chunks (``--chunk-sizes``), to measure the
  cost of a chunk: ``(wall - serial wall) / chunks``, split into the re-run warm-up frames
  (``warmup_frames`` x the serial time per frame) and the rest (scheduling, shipping the frames'
  detections and results, the state check).

``--stage per-frame`` (default) switches refinement off so that the figures are about the
chunked per-frame stages; ``--stage full`` refines too (tracks are then refined on the same
executor). Every run's tracks are compared with the serial run's, array for array. Pools and
clusters are started before their clock starts (their start-up, with loading the compiled kernels in every worker, is printed apart).

Usage::

    python benchmarks/parallel.py [--frames 3000] [--preset lab] [--seed 0] [--workers 2]
        [--chunk-sizes 500 100 25] [--stage per-frame|full]
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time

import numpy as np

from _common import machine
from skeletrack.config import Config
from skeletrack.execution import ChunkParams, DaskExecutor, local_executor
from skeletrack.pipeline import reconstruct
from skeletrack.synthetic import make_scene


def warm_up(seconds: float = 0.0) -> None:
    """Import everything and load the compiled kernels in a worker, outside the clocks: a tiny
    reconstruction (with refinement, so GTSAM is loaded too)."""
    scene = make_scene("demo", seed=0, frames=35)
    reconstruct(scene.detections)
    time.sleep(seconds)


def same(a, b) -> bool:
    if [t.id for t in a.tracks] != [t.id for t in b.tracks]:
        return False
    return all(np.array_equal(x.frames, y.frames) and np.array_equal(x.points, y.points, equal_nan=True)
               for x, y in zip(a.tracks, b.tracks)) and np.array_equal(a.assignments, b.assignments)


def timed(detections, config, **kw):
    t0 = time.perf_counter()
    rec = reconstruct(detections, config, **kw)
    return rec, time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=3000)
    ap.add_argument("--preset", default="lab")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--chunk-sizes", type=int, nargs="+", default=[500, 100, 25])
    ap.add_argument("--stage", choices=("per-frame", "full"), default="per-frame")
    args = ap.parse_args(argv)

    config = Config()
    if args.stage == "per-frame":
        config = dataclasses.replace(config, refinement=dataclasses.replace(config.refinement, enabled=False))
    scene = make_scene(args.preset, seed=args.seed, frames=args.frames)
    det = scene.detections
    print(f"# {machine()}")
    print(f"# preset {args.preset!r} seed {args.seed}: {len(det.rig)} cameras, {args.frames} frames, "
          f"stage {args.stage}; warm-up {ChunkParams().warmup_frames} frames per chunk")
    reconstruct(det.select(det.frames[:5]), config)  # compile the kernels outside the clocks
    serial, t_serial = timed(det, config)
    per_frame_s = t_serial / len(det)
    print(f"\n{'run':42s} {'wall s':>7s} {'speed-up':>8s} {'chunks':>6s} {'rerun':>5s} {'task s':>7s}  identical")
    print(f"{'serial':42s} {t_serial:7.2f} {1.0:8.2f} {'-':>6s} {'-':>5s} {'-':>7s}  -")

    def row(name, rec, wall):
        s = rec.stats
        print(f"{name:42s} {wall:7.2f} {t_serial / wall:8.2f} {int(s['chunks']):6d} {int(s['chunks_rerun']):5d} "
              f"{s['chunks_task_seconds']:7.2f}  {'yes' if same(rec, serial) else 'NO'}", flush=True)

    chunks = ChunkParams(chunk_frames=args.chunk_sizes[0])
    t0 = time.perf_counter()
    pool = local_executor(args.workers)
    for f in [pool.submit(warm_up, 1.0) for _ in range(args.workers)]:
        f.result()
    start_pool = time.perf_counter() - t0
    with pool:
        rec, wall = timed(det, config, executor=pool, workers=args.workers, chunks=chunks)
    row(f"process pool, {args.workers} workers, chunks of {chunks.chunk_frames}", rec, wall)

    t0 = time.perf_counter()
    with DaskExecutor(local_workers=args.workers) as ex:
        ex.client.run(warm_up)
        start_dask = time.perf_counter() - t0
        rec, wall = timed(det, config, executor=ex, workers=ex.workers, chunks=chunks)
        row(f"Dask local, {ex.workers} workers, chunks of {chunks.chunk_frames}", rec, wall)

    overheads = []
    with DaskExecutor(local_workers=1) as ex:
        ex.client.run(warm_up)
        for size in args.chunk_sizes:
            rec, wall = timed(det, config, executor=ex, workers=1, chunks=ChunkParams(chunk_frames=size))
            row(f"Dask local, 1 worker, chunks of {size}", rec, wall)
            n = int(rec.stats["chunks"])
            warm = (n - 1) * ChunkParams().warmup_frames * per_frame_s
            overheads.append((size, n, (wall - t_serial) / n, warm / n, (wall - t_serial - warm) / n))
    print(f"\nstart-up (not in the walls above): process pool {start_pool:.2f} s, Dask local cluster {start_dask:.2f} s")
    print("\nDask cost per chunk, 1 worker (wall minus serial wall, over the chunks), ms:")
    print(f"{'chunk':>6s} {'chunks':>6s} {'per chunk':>9s} {'warm-up':>8s} {'rest':>8s}")
    for size, n, total, warm, rest in overheads:
        print(f"{size:6d} {n:6d} {total * 1e3:9.1f} {warm * 1e3:8.1f} {rest * 1e3:8.1f}")
    print(f"(serial: {per_frame_s * 1e3:.2f} ms per frame)")
    if len(overheads) >= 2:
        n = np.array([o[1] for o in overheads], dtype=float)
        extra = np.array([o[2] * o[1] for o in overheads])  # wall - serial wall, s
        slope, fixed = np.polyfit(n, extra, 1)
        print(f"least squares over the chunk sizes: wall - serial = {fixed:.2f} s + {slope * 1e3:.0f} ms x chunks "
              f"(warm-up alone: {ChunkParams().warmup_frames * per_frame_s * 1e3:.0f} ms per chunk); the fixed part is "
              f"per frame, not per chunk: shipping {len(det)} frames' detections and results, "
              f"{fixed / len(det) * 1e3:.2f} ms per frame")
    return 0


if __name__ == "__main__":
    sys.exit(main())
