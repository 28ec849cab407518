"""Stream a long synthetic sequence through the pipeline and print the memory (issue 7, criterion 4).

A seeded scene of ``--preset`` (default ``demo``: 3 people, 4 cameras, 30 fps) with
``--base-frames`` frames is generated once; the sequence then plays it forwards and backwards
(frame ``f`` shows base frame ``f mod 2B`` mirrored in the second half), so that ``--frames``
frames (default 100,000) of continuous motion come from a fixed amount of memory, as a streaming
reader's would. Every frame goes through :func:`skeletrack.pipeline.stream` (correction,
track-guided association, triangulation, tracking, gap filling, filters; a bounded tracker) and
its skeletons into a CSV written row by row (:class:`skeletrack.io.export.CsvStream`).

At each checkpoint (``--report-at``, default 1k, 10k, 100k frames) it prints frames per second,
the process's resident memory now (``VmRSS``) and its peak so far (``VmHWM``), read from
``/proc/self/status``. Flat memory means the peak at 100k frames equals the peak at 10k within a
few MB (the CSV goes to disk; Python's allocator keeps some slack).

``--offline N`` also runs the default :func:`skeletrack.pipeline.reconstruct` (whole tracks in
memory, refinement off) on the first N frames in a child process and prints its peak, for contrast.

Usage::

    python benchmarks/streaming.py [--frames 100000] [--base-frames 600] [--preset demo] [--seed 0]
        [--report-at 1000 10000 100000] [--csv OUT.csv] [--offline 10000]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from skeletrack.config import Config
from skeletrack.io.export import CsvStream
from skeletrack.pipeline import reconstruct, stream
from skeletrack.structures import DetectionSequence, FrameDetections
from skeletrack.synthetic import make_scene


def memory_mb() -> tuple[float, float]:
    """(resident now, peak resident) of this process, MB."""
    values = {}
    with open("/proc/self/status") as f:
        for line in f:
            key, _, rest = line.partition(":")
            if key in ("VmRSS", "VmHWM"):
                values[key] = int(rest.split()[0]) / 1024
    return values["VmRSS"], values["VmHWM"]


def looping_sequence(preset: str, seed: int, base_frames: int, frames: int) -> DetectionSequence:
    """``frames`` frames of the base scene played forwards and backwards, generated once."""
    base = make_scene(preset, seed=seed, frames=base_frames).detections
    period = 2 * base_frames - 2
    originals = list(base.frames)
    load = base._loader

    def loader(f: int) -> FrameDetections:
        i = f % period
        j = i if i < base_frames else period - i
        return FrameDetections(f, load(originals[j]).poses)

    return DetectionSequence(base.rig, base.skeleton, range(frames), loader, source=f"looped {preset}", fps=base.fps)


def machine() -> str:
    cpu = "unknown CPU"
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}"


def offline_peak(args) -> None:
    """Child process: the default reconstruct (refinement off) on the first N frames; print its peak."""
    seq = looping_sequence(args.preset, args.seed, args.base_frames, args.offline)
    cfg = Config()
    cfg = dataclasses.replace(cfg, refinement=dataclasses.replace(cfg.refinement, enabled=False))
    rec = reconstruct(seq, cfg)
    print(f"{len(rec.frames)} {memory_mb()[1]:.1f}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=100_000)
    ap.add_argument("--base-frames", type=int, default=600)
    ap.add_argument("--preset", default="demo")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--report-at", type=int, nargs="+", default=[1000, 10_000, 100_000])
    ap.add_argument("--csv", help="keep the CSV here (default: a temporary file, deleted)")
    ap.add_argument("--offline", type=int, default=0, metavar="N",
                    help="also measure reconstruct's peak memory on the first N frames (child process)")
    ap.add_argument("--_offline-child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args._offline_child:
        offline_peak(args)
        return 0

    print(f"# {machine()}")
    seq = looping_sequence(args.preset, args.seed, args.base_frames, args.frames)
    cfg = Config()
    print(f"# preset {args.preset!r} seed {args.seed}: {len(seq.rig)} cameras, base scene of {args.base_frames} "
          f"frames played forwards and backwards to {args.frames} frames; pipeline.stream + CsvStream")
    tmp = None
    if args.csv is None:
        tmp = tempfile.NamedTemporaryFile(suffix=".csv", delete=False)
        tmp.close()
    out = Path(args.csv or tmp.name)
    rss0, _ = memory_mb()
    print(f"resident after generating the base scene: {rss0:.1f} MB")
    print(f"{'frames':>8} {'s':>8} {'fps':>7} {'RSS MB':>8} {'peak MB':>8} {'tracks':>7} {'CSV MB':>8}")
    stats: dict = {}
    marks = sorted(set(m for m in args.report_at if m <= args.frames) | {args.frames})
    t0 = time.perf_counter()
    n = 0
    peaks = {}
    try:
        with CsvStream(out, seq.skeleton.joints, fps=seq.fps) as csv:
            for done in stream(seq, cfg, stats=stats):
                csv.write_frame(done.frame, done.ids, done.points)
                n += 1
                if n in marks:
                    csv._f.flush()
                    rss, peak = memory_mb()
                    peaks[n] = peak
                    dt = time.perf_counter() - t0
                    size = os.path.getsize(csv._f.name) / 1e6
                    print(f"{n:8d} {dt:8.1f} {n / dt:7.0f} {rss:8.1f} {peak:8.1f} {stats['tracks_kept']:7d} {size:8.1f}",
                          flush=True)
        print(f"{stats['frames']} frames in, {stats['released']} out; tracks kept {stats['tracks_kept']}, culled "
              f"{stats['tracks_culled']}; mean reprojection {stats['reprojection_px']:.2f} px; CSV rows {csv.rows}")
        lo, hi = (10_000 if 10_000 in peaks else min(peaks)), max(peaks)
        if lo != hi:
            print(f"peak resident memory: {peaks[lo]:.1f} MB at {lo} frames, {peaks[hi]:.1f} MB at {hi} frames "
                  f"({peaks[hi] - peaks[lo]:+.1f} MB)")
    finally:
        if tmp is not None:
            out.unlink(missing_ok=True)
    if args.offline:
        child = subprocess.run([sys.executable, __file__, "--_offline-child", "--offline", str(args.offline),
                                "--preset", args.preset, "--seed", str(args.seed), "--base-frames",
                                str(args.base_frames)], capture_output=True, text=True, check=True)
        frames, peak = child.stdout.split()[-2:]
        print(f"for contrast, reconstruct (whole tracks in memory, refinement off) on {frames} frames: "
              f"peak {float(peak):.1f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
