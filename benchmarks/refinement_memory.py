"""Memory and time of refining one long track: windows keep the graph, and the memory, bounded.

For each track length, a fresh process builds one person's track (a synthetic walker seen by 5
cameras: true 2D projections plus 2 px noise and 5 % outliers, the initial joints the truth plus
3 cm noise) and refines it; it prints the process's resident memory before refining, its peak during
refinement, and the time per frame. The input arrays grow with the track (about 1.5 kB a frame);
the refinement's working memory should not.

Usage::

    python benchmarks/refinement_memory.py [--frames 1000 3000 10000] [--window 300]
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time

import numpy as np

from _common import machine


def _rss_mb() -> float:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return float(line.split()[1]) / 1024
    return float("nan")


def child(frames: int, window: int) -> dict:
    from skeletrack.refinement import RefinementParams, TrackProblem, refine_track
    from skeletrack.synthetic import make_scene

    # One walker: the synthetic motion repeats its 300 frames to reach any length (truth stays smooth).
    scene = make_scene("lab", seed=0, people=1, frames=300, distorted_fraction=0.0)
    rig, sk = scene.rig, scene.skeleton
    base = scene.truth.points[:, 0]  # (300, J, 3)
    reps = int(np.ceil(frames / 600))
    truth = np.concatenate([base, base[::-1]] * reps)[:frames]  # back and forth: continuous
    rng = np.random.default_rng(0)
    C = len(rig)
    obs = np.stack([rig[c].project(truth, distort=False) for c in range(C)], axis=2)  # (T, J, C, 2)
    obs = obs + rng.normal(scale=2.0, size=obs.shape)
    out = rng.random(obs.shape[:3]) < 0.05
    obs[out] += rng.uniform(50, 200, size=(out.sum(), 2)) * rng.choice([-1, 1], size=(out.sum(), 2))
    conf = np.where(np.isfinite(obs[..., 0]), 0.9, 0.0).astype(np.float32)
    init = truth + rng.normal(scale=0.03, size=truth.shape)
    problem = TrackProblem(0, np.arange(frames), init, obs.astype(np.float32), conf,
                           np.stack([c.K for c in rig]), rig.rotations, rig.translations, sk.bone_array,
                           sk.flip_index, 30.0)
    before = _rss_mb()
    t0 = time.perf_counter()
    res = refine_track(problem, RefinementParams(window_frames=window))
    pts = res.points
    seconds = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    err = float(np.nanmean(np.linalg.norm(pts - truth, axis=-1)))
    return {"frames": frames, "rss_before_mb": before, "peak_mb": peak, "ms_per_frame": seconds * 1e3 / frames,
            "windows": res.windows, "mpjpe_mm": err * 1e3, "status": res.status}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, nargs="+", default=[1000, 3000, 10000])
    ap.add_argument("--window", type=int, default=300)
    ap.add_argument("--child", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(child(args.child, args.window)))
        return 0
    print(f"# {machine()}")
    print(f"{'frames':>7s} {'windows':>7s} {'RSS before MB':>13s} {'peak MB':>8s} {'peak - before':>13s} "
          f"{'ms/frame':>8s} {'MPJPE mm':>8s}")
    for n in args.frames:
        r = subprocess.run([sys.executable, __file__, "--child", str(n), "--window", str(args.window)],
                           capture_output=True, text=True, check=True)
        d = json.loads(r.stdout.strip().splitlines()[-1])
        print(f"{d['frames']:7d} {d['windows']:7d} {d['rss_before_mb']:13.0f} {d['peak_mb']:8.0f} "
              f"{d['peak_mb'] - d['rss_before_mb']:13.0f} {d['ms_per_frame']:8.2f} {d['mpjpe_mm']:8.1f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
