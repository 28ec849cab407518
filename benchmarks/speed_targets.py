"""The speed targets of issue 7, measured as the pipeline runs them (one process).

- Shelf (5 cameras, 4D Association's OpenPose detections, up to 4 people, frames 0-300):
  association + triangulation per frame, i.e. ``reconstruct_frame`` (swap correction, track-guided
  Algorithm 1, robust triangulation, the adoption of lone poses) with the tracker's predictions, as
  :func:`skeletrack.pipeline.reconstruct` runs it. Target: median <= 1 ms.
- The ``pitch`` preset with 12 cameras and 24 players (``--pitch-frames`` frames): the same step,
  and the tracking (CPU time of ``IncrementalTracker.push``) beside it. Target: median <= 15 ms per frame.

Each frame's step is timed by the wall clock and by this thread's CPU time (``thread_time``; other
work on a shared machine inflates the first much more than the second). Medians over the frames,
after two warm-up frames (numba loads its compiled kernels on first use). The unguided step
(``guide_association = false``: Algorithm 1 over all pose pairs) is printed for reference.

Usage::

    python benchmarks/speed_targets.py [DATA_DIR] [--pitch-frames 100] [--seed 0] [--repeat 3]

``DATA_DIR`` is the folder holding ``shelf/4da`` (``../shared/data``); without it Shelf is skipped.
``--repeat N`` runs each measurement N times and keeps each frame's minimum.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time

import numpy as np

from _common import machine, read_shelf
from skeletrack.config import Config
from skeletrack.frame import FrameParams, reconstruct_frame
from skeletrack.synthetic import make_scene
from skeletrack.tracking import IncrementalTracker


def step_times(seq, config: Config, guided: bool):
    """Per frame: (wall s, CPU s) of reconstruct_frame, and (CPU s) of the tracker's push."""
    rig, sk = seq.rig, seq.skeleton
    tracker = IncrementalTracker(config.tracking, seq.fps or config.tracking.fps, release=False)
    wall, cpu, track = [], [], []
    params = FrameParams.from_config(config)
    for frame in seq:
        predicted = tracker.predict(frame.frame)[1] if guided else None
        t0, c0 = time.perf_counter(), time.thread_time()
        result = reconstruct_frame(rig, sk, frame, params, predicted)
        t1, c1 = time.perf_counter(), time.thread_time()
        tracker.push(result)
        c2 = time.thread_time()
        wall.append(t1 - t0)
        cpu.append(c1 - c0)
        track.append(c2 - c1)
    return np.array(wall[2:]), np.array(cpu[2:]), np.array(track[2:])


def measure(seq, config, guided, repeat):
    runs = [step_times(seq, config, guided) for _ in range(repeat)]
    return tuple(np.min([r[i] for r in runs], axis=0) for i in range(3))


def report(name, seq, config, target_ms, repeat):
    print(f"\n## {name}: {len(seq.rig)} cameras, {len(seq)} frames, "
          f"{np.mean([f.num_poses for f in seq]):.1f} poses per frame")
    print(f"{'variant':10s} {'wall ms':>8s} {'quartiles':>13s} {'CPU ms':>7s} {'CPU + track':>11s}  target")
    unguided = dataclasses.replace(config, tracking=dataclasses.replace(config.tracking, guide_association=False))
    out = {}
    for label, cfg, guided in (("guided", config, True), ("unguided", unguided, False)):
        wall, cpu, track = measure(seq, cfg, guided, repeat)
        q1, med, q3 = np.percentile(wall, [25, 50, 75]) * 1e3
        c = np.median(cpu) * 1e3
        tot = np.median(cpu + track) * 1e3
        verdict = (f"<= {target_ms:g} ms: wall {'met' if med <= target_ms else 'missed'}, CPU "
                   f"{'met' if c <= target_ms else 'missed'}") if label == "guided" else ""
        print(f"{label:10s} {med:8.2f} {q1:6.2f}-{q3:6.2f} {c:7.2f} {tot:11.2f}  {verdict}", flush=True)
        out[label] = (med, c, tot)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("data_dir", nargs="?")
    ap.add_argument("--pitch-frames", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    print(f"# {machine()}; medians over frames, minimum of {args.repeat} repeats per frame")
    config = Config()
    if args.data_dir:
        seq = read_shelf(args.data_dir)
        seq = type(seq).from_frames(seq.rig, seq.skeleton, list(seq), source=seq.source)  # read once, untimed
        report("Shelf (association + triangulation)", seq, config, 1.0, args.repeat)
    scene = make_scene("pitch", seed=args.seed, cameras=12, people=24, frames=args.pitch_frames)
    report("pitch, 24 players (association + triangulation)", scene.detections, config, 15.0, args.repeat)
    return 0


if __name__ == "__main__":
    sys.exit(main())
