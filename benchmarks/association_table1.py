"""The paper's Table 1: accuracy of cross-view pose association on synthetic scenes.

People in a circle of radius 2.5 m, cameras on a circle of radius 5 m, 10 degrees apart (narrow) or
equally spaced (wide); 2, 4, 6, 8 people by 2, 4, 8 cameras; several seeds of ten frames a cell.
Accuracy is the paper's: agreement of the binary "same person" matrix over all pairs of 2D poses
of a frame with the truth; pairwise precision, recall and F1 are reported beside it. Also the
median time per frame of association + triangulation.

Usage::

    python benchmarks/association_table1.py [--seeds 5] [--frames 10] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import Counter

import numpy as np

from _common import add_config_args, config_from_args, machine
from skeletrack.frame import FrameParams, reconstruct_frame
from skeletrack.config import Config
from skeletrack.metrics import association_scores, pool
from skeletrack.synthetic import TABLE1_GRID, ErrorFlag, make_scene

# Paper Table 1 (rows = people, columns = 2, 4, 8 cameras), percent.
PAPER = {
    "narrow": {2: (100.0, 100.0, 100.0), 4: (96.50, 97.55, 99.08), 6: (95.78, 96.33, 98.15), 8: (94.60, 98.41, 98.34)},
    "wide": {2: (100.0, 100.0, 100.0), 4: (97.78, 96.36, 98.47), 6: (97.71, 98.03, 98.56), 8: (97.68, 98.55, 98.44)},
}


def _pair_causes(pred, truth, lost: Counter, false: Counter) -> None:
    """Count lost and false pairs of one frame by the detector errors of their two poses."""
    lab = truth.flat_labels
    errs = np.concatenate([c.errors for c in truth.cameras]) if truth.cameras else np.zeros(0, int)
    i, k = np.triu_indices(len(lab), 1)
    same = (lab[i] == lab[k]) & (lab[i] >= 0)
    said = (pred[i] == pred[k]) & (pred[i] >= 0)
    for counter, rows in ((lost, same & ~said), (false, said & ~same)):
        for a, b in zip(i[rows], k[rows]):
            bits = int(errs[a] | errs[b])
            names = [f.name.lower() for f in ErrorFlag if f.value and bits & f.value]
            counter["+".join(names) or "no detector error"] += 1


def run_cell(people: int, cameras: int, baseline: str, seeds: int, frames: int, config: Config,
             lost: Counter | None = None, false: Counter | None = None):
    scores, times = [], []
    for seed in range(seeds):
        scene = make_scene("table1", seed=seed, people=people, cameras=cameras, baseline=baseline, frames=frames)
        for frame, truth in zip(scene.detections, scene.truth):
            t0 = time.perf_counter()
            result = reconstruct_frame(scene.rig, scene.skeleton, frame, FrameParams.from_config(config))
            times.append(time.perf_counter() - t0)
            pred = np.concatenate(result.labels) if result.labels else np.zeros(0, int)
            scores.append(association_scores(pred, truth.flat_labels))
            if lost is not None:
                _pair_causes(pred, truth, lost, false)
    return pool(scores), float(np.median(times))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--frames", type=int, default=10)
    ap.add_argument("--json", metavar="FILE", help="also write the figures as JSON")
    ap.add_argument("--only", metavar="BASELINE", help="run one baseline (narrow or wide)")
    ap.add_argument("--diagnose", action="store_true",
                    help="after each cell, count lost and false pairs by the detector errors of their poses")
    add_config_args(ap)
    args = ap.parse_args(argv)
    config = config_from_args(args)
    print(f"# Table 1 reproduction: {args.seeds} seeds x {args.frames} frames per cell; {machine()}")
    if args.set:
        print(f"# overrides: {' '.join(args.set)}")
    header = f"{'baseline':8s} {'people':>6s} {'cams':>4s} {'paper %':>8s} {'ours %':>8s} {'F1':>7s} {'prec':>7s} {'recall':>7s} {'ms/frame':>9s}"
    print(header)
    print("-" * len(header))
    rows = []
    worst_gap, worst_f1 = np.inf, np.inf
    for baseline in ([args.only] if args.only else TABLE1_GRID["baseline"]):
        for people in TABLE1_GRID["people"]:
            for ci, cameras in enumerate(TABLE1_GRID["cameras"]):
                lost, false = (Counter(), Counter()) if args.diagnose else (None, None)
                s, ms = run_cell(people, cameras, baseline, args.seeds, args.frames, config, lost, false)
                paper = PAPER[baseline][people][ci]
                ours = 100 * s.accuracy
                worst_gap = min(worst_gap, ours - paper)
                if cameras >= 4:
                    worst_f1 = min(worst_f1, s.f1)
                rows.append({"baseline": baseline, "people": people, "cameras": cameras, "paper_pct": paper,
                             "accuracy_pct": ours, "f1": s.f1, "precision": s.precision, "recall": s.recall,
                             "ms_per_frame": ms * 1e3})
                print(f"{baseline:8s} {people:6d} {cameras:4d} {paper:8.2f} {ours:8.2f} {s.f1:7.4f} "
                      f"{s.precision:7.4f} {s.recall:7.4f} {ms * 1e3:9.2f}", flush=True)
                if args.diagnose and (lost or false):
                    print(f"    lost pairs: {dict(lost.most_common())}; false pairs: {dict(false.most_common())}")
    print("-" * len(header))
    print(f"smallest (ours - paper) accuracy: {worst_gap:+.2f} points; smallest F1 with >= 4 cameras: {worst_f1:.4f}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"rows": rows, "seeds": args.seeds, "frames": args.frames}, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
