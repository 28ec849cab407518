"""Self-calibration's MPJPE: how much of it is the frame the cameras' centres put the skeletons in?

Issue 15 measures MPJPE after the Umeyama similarity that maps the refined cameras' centres onto
the true ones (``selfcal.py``'s route, ``align_rig``). The centres are allowed errors of 1-1.5 cm
each, so that similarity may itself place the people off by some millimetres. This benchmark
splits a self-calibrated reconstruction's MPJPE, per criterion and seed, into:

- ``centres``: MPJPE after the centres' similarity (the issue's figure, as ``selfcal.py``);
- ``people``: MPJPE after the similarity (rotation, translation, scale; Umeyama) that maps the
  reconstruction's matched joints onto the truth's, which seven parameters fitted to thousands of
  joints can fix only as a whole: what is left is the skeletons' own error;
- the same two for the true rig's reconstruction (its ``people`` figure shows that the fit gains
  nothing where the frame is right), and how far the people similarity moves the joints from the
  centres' (mean, mm) and its rotation.

Usage (from the repository root, in skeletrack's environment)::

    python benchmarks/selfcal_frame.py [--criteria 2 1 4] [--seeds 0 1 2 3 4 5 6 7] [--json out.json]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import sys
import time

import numpy as np

from _common import machine, source_state
from selfcal import MPJPE_BOUNDS, SEED_CASES, _scene, truth_recon
from skeletrack.evaluation import evaluate_scene
from skeletrack.metrics.matching import match_skeletons
from skeletrack.pipeline import reconstruct
from skeletrack.selfcal import align_rig, calibrate, rig_errors, umeyama, with_rig
from skeletrack.structures import Rig

GATE_M = 0.5  # matching gate of the pairs the people similarity is fitted to


def people_similarity(rec, truth_rec) -> tuple[float, np.ndarray, np.ndarray, float]:
    """The Umeyama similarity of ``rec``'s matched joints onto the truth's, and how far it moves them
    on average (m)."""
    pred_by, true_by = rec.by_frame(), truth_rec.by_frame()
    src, dst = [], []
    for f in sorted(set(pred_by) & set(true_by)):
        pred, true = pred_by[f][1], true_by[f][1]
        for a, b in match_skeletons(pred, true, gate_m=GATE_M).pairs:
            ok = np.isfinite(pred[a]).all(axis=1) & np.isfinite(true[b]).all(axis=1)
            src.append(pred[a][ok])
            dst.append(true[b][ok])
    src, dst = np.concatenate(src), np.concatenate(dst)
    s, Q, p = umeyama(src, dst)
    return s, Q, p, float(np.linalg.norm(s * src @ Q.T + p - src, axis=1).mean())


def carried(rec, s: float, Q: np.ndarray, p: np.ndarray):
    return dataclasses.replace(rec, tracks=[dataclasses.replace(t, points=s * t.points @ Q.T + p) for t in rec.tracks])


def split(rec, truth_rec) -> dict:
    s, Q, p, moved = people_similarity(rec, truth_rec)
    angle = float(np.degrees(np.arccos(np.clip((np.trace(Q) - 1.0) / 2.0, -1.0, 1.0))))
    return {"centres_mm": 1e3 * evaluate_scene(rec, truth_rec).mpjpe_m,
            "people_mm": 1e3 * evaluate_scene(carried(rec, s, Q, p), truth_rec).mpjpe_m,
            "people_moves_mm": 1e3 * moved, "people_rotation_deg": angle, "people_scale": s}


def run(crit: str, seed: int) -> dict:
    scene = _scene(crit, seed)
    truth, truth_rec = scene.truth, truth_recon(scene)
    offsets = SEED_CASES[crit][5]
    t0 = time.perf_counter()
    result = calibrate(scene.detections, sync=offsets > 0)
    seconds = time.perf_counter() - t0
    aligned = align_rig(result.rig, truth.rig)  # keeps the estimated offsets
    true_rig = Rig(dataclasses.replace(c, time_offset_frames=float(d))
                   for c, d in zip(truth.rig, truth.time_offsets_frames)) if offsets else truth.rig
    self_split = split(reconstruct(with_rig(scene.detections, aligned)), truth_rec)
    true_split = split(reconstruct(with_rig(scene.detections, true_rig)), truth_rec)
    factor, mm = MPJPE_BOUNDS[crit]
    bound = factor * true_split["centres_mm"] + mm
    e = rig_errors(aligned, truth.rig)
    row = {"criterion": crit, "seed": seed, "self": self_split, "true": true_split, "bound_mm": bound,
           "rot_max_deg": float(e["rotation_deg"].max()), "centre_max_cm": float(100 * e["centre_m"].max()),
           "focal_max_pct": float(100 * e["focal"].max()), "calibrate_s": seconds}
    print(f"criterion {crit} seed {seed}: self-calibrated {self_split['centres_mm']:.2f} mm after the centres' similarity, "
          f"{self_split['people_mm']:.2f} after the people's (it moves the joints {self_split['people_moves_mm']:.1f} mm, "
          f"{self_split['people_rotation_deg']:.3f} deg, scale {self_split['people_scale']:.5f}); true rig "
          f"{true_split['centres_mm']:.2f} / {true_split['people_mm']:.2f} mm; bound {bound:.2f} mm: "
          f"{'met' if self_split['centres_mm'] <= bound else 'NOT met'} after the centres', "
          f"{'met' if self_split['people_mm'] <= bound else 'NOT met'} after the people's | cameras "
          f"{row['rot_max_deg']:.3f} deg, {row['centre_max_cm']:.2f} cm, {row['focal_max_pct']:.2f} %", flush=True)
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--criteria", nargs="+", default=["2", "1", "4"], choices=sorted(SEED_CASES))
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(8)))
    ap.add_argument("--json", metavar="FILE")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)
    print(f"# self-calibration's MPJPE: the centres' frame against the people's\n# {machine()}\n# {source_state()}")
    rows = []
    for crit in args.criteria:
        print(f"\n## criterion {crit}")
        group = [run(crit, seed) for seed in args.seeds]
        rows += group
        diff = [r["self"]["people_mm"] - r["true"]["centres_mm"] for r in group]
        print(f"criterion {crit}: bound met for {sum(r['self']['centres_mm'] <= r['bound_mm'] for r in group)} of "
              f"{len(group)} seeds after the centres' similarity, {sum(r['self']['people_mm'] <= r['bound_mm'] for r in group)} "
              f"after the people's; mean MPJPE {np.mean([r['self']['centres_mm'] for r in group]):.2f} / "
              f"{np.mean([r['self']['people_mm'] for r in group]):.2f} mm (true rig {np.mean([r['true']['centres_mm'] for r in group]):.2f}); "
              f"people-aligned minus the true rig's: {min(diff):+.2f} to {max(diff):+.2f} mm")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"machine": machine(), "source": source_state(), "rows": rows}, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
