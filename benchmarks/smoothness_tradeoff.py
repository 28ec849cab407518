"""The fixed against the adaptive smoothness prior (``refinement.adaptive_smoothness``).

The adaptive prior sets the second solve's acceleration sigma to the track's own mean joint
acceleration (clipped to 5-40 m/s^2) instead of the fixed 20 m/s^2. This benchmark shows what that
buys and costs on synthetic scenes with known truth, running the default pipeline twice per scene:

- MPJPE, and the error distribution of the feet (ankles, big toes, heels: the joints whose
  accelerations peak at each step) and wrists: mean, 95th and 99th percentile, worst;
- jitter (mean joint acceleration over consecutive frames, m/s^2) of the output and of the truth:
  a smoother that minimises position error shrinks accelerations, detector noise inflates them.

Skeletons are matched to the true people per frame (Hungarian on the mean joint distance, 0.5 m
gate). Presets ``lab`` (walking) and ``pitch`` (running players) by default.

Usage::

    python benchmarks/smoothness_tradeoff.py [--scenes lab:1:150,pitch:1:100,lab:0:300] [--json out.json]

``--scenes`` lists ``preset:seed:frames`` items.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys

import numpy as np
from scipy.optimize import linear_sum_assignment

from _common import jitter, machine, source_state
from skeletrack.config import Config
from skeletrack.pipeline import reconstruct
from skeletrack.project import truth_reconstruction
from skeletrack.synthetic import make_scene

FEET = ("LAnkle", "RAnkle", "LBigToe", "RBigToe", "LHeel", "RHeel")
WRISTS = ("LWrist", "RWrist")


def matched_errors(rec, scene) -> np.ndarray:
    """(M, J) joint errors, metres, of the skeletons matched to true people, over all frames."""
    by_frame: dict[int, list[np.ndarray]] = {}
    for t in rec.tracks:
        for f, pts in zip(t.frames.tolist(), t.points):
            by_frame.setdefault(f, []).append(pts)
    out = []
    for det, truth in zip(scene.detections, scene.truth):
        ests = by_frame.get(det.frame)
        if not ests or not len(truth.points):
            continue
        E, P = np.stack(ests), truth.points
        with np.errstate(invalid="ignore"):
            C = np.nanmean(np.linalg.norm(E[:, None] - P[None], axis=-1), axis=-1)
        C = np.where(np.isfinite(C), C, 1e3)
        for a, b in zip(*linear_sum_assignment(C)):
            if C[a, b] < 0.5:
                out.append(np.linalg.norm(E[a] - P[b], axis=-1))
    return np.array(out)


def summary(errors_m: np.ndarray, joints: list[int]) -> tuple[float, float, float, float]:
    e = errors_m[:, joints] * 1e3
    e = e[np.isfinite(e)]
    return float(e.mean()), float(np.percentile(e, 95)), float(np.percentile(e, 99)), float(e.max())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenes", default="lab:1:150,pitch:1:100,lab:0:300")
    ap.add_argument("--json", metavar="FILE")
    args = ap.parse_args(argv)
    print(f"# {machine()}\n# {source_state()}")
    print(f"{'scene':16s} {'prior':9s} {'MPJPE':>6s} | {'feet mean':>9s} {'p95':>6s} {'p99':>6s} {'max':>5s} | "
          f"{'wrists mean':>11s} {'p99':>6s} | {'jitter':>6s} {'truth':>6s}   (mm; jitter m/s^2)")
    rows = []
    for item in args.scenes.split(","):
        preset, seed, frames = item.split(":")
        scene = make_scene(preset, seed=int(seed), frames=int(frames))
        sk = scene.skeleton
        feet, wrists = [sk.index(n) for n in FEET], [sk.index(n) for n in WRISTS]
        fps = scene.fps
        truth_jitter = jitter(truth_reconstruction(scene).tracks, fps)
        for adaptive in (False, True):
            cfg = Config()
            cfg = dataclasses.replace(cfg, refinement=dataclasses.replace(cfg.refinement, adaptive_smoothness=adaptive))
            rec = reconstruct(scene.detections, cfg)
            err = matched_errors(rec, scene)
            mpjpe = float(np.nanmean(err)) * 1e3
            f = summary(err, feet)
            w = summary(err, wrists)
            jit = jitter(rec.tracks, fps)
            name = f"{preset} s{seed} {frames}f"
            prior = "adaptive" if adaptive else "fixed"
            print(f"{name:16s} {prior:9s} {mpjpe:6.1f} | {f[0]:9.1f} {f[1]:6.1f} {f[2]:6.1f} {f[3]:5.0f} | "
                  f"{w[0]:11.1f} {w[2]:6.1f} | {jit:6.1f} {truth_jitter:6.1f}", flush=True)
            rows.append(dict(scene=name, prior=prior, mpjpe_mm=mpjpe, feet_mm=f, wrists_mm=w, jitter=jit,
                             truth_jitter=truth_jitter))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
