"""Identities through time on synthetic scenes: ID switches, IDF1, MOTA, MPJPE, per variant.

Variants: the per-frame pipeline (no tracking), tracking (Algorithm 2 with gap filling and
filtering), and tracking with track-guided association. Presets ``lab`` (4 people, 5 cameras, 300
frames, swaps and splits injected) and ``pitch`` (22 players, 12 cameras), several seeds each;
prints every seed and the median.

Usage::

    python benchmarks/tracking.py [--presets lab pitch] [--seeds 5] [--pitch-frames 100] [--json out.json]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time

import numpy as np

from _common import add_config_args, config_from_args, machine
from skeletrack.evaluation import evaluate_scene
from skeletrack.pipeline import reconstruct
from skeletrack.project import truth_reconstruction
from skeletrack.synthetic import make_scene

VARIANTS = {
    "per-frame": {"enabled": False},
    "tracking": {"enabled": True, "guide_association": False},
    "tracking + guided association": {"enabled": True, "guide_association": True},
}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--presets", nargs="+", default=["lab", "pitch"])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--pitch-frames", type=int, default=100)
    ap.add_argument("--json", metavar="FILE")
    add_config_args(ap)
    args = ap.parse_args(argv)
    base = config_from_args(args)
    print(f"# {machine()}")
    out = {}
    for preset in args.presets:
        kw = {"frames": args.pitch_frames} if preset == "pitch" else {}
        print(f"\n## {preset} ({args.seeds} seeds)")
        print(f"{'variant':32s} {'seed':>4s} {'IDF1':>7s} {'switches':>8s} {'/1000':>6s} {'MOTA':>7s} "
              f"{'MPJPE mm':>8s} {'tracks':>6s} {'people':>6s} {'ms/frame':>8s}")
        for name, tp in VARIANTS.items():
            config = dataclasses.replace(base, tracking=dataclasses.replace(base.tracking, **tp))
            rows = []
            for seed in range(args.seeds):
                scene = make_scene(preset, seed=seed, **kw)
                t0 = time.perf_counter()
                rec = reconstruct(scene.detections, config)
                ms = (time.perf_counter() - t0) * 1e3 / len(rec.frames)
                rep = evaluate_scene(rec, truth_reconstruction(scene))
                ident = rep.identity
                row = {"seed": seed, "idf1": ident.idf1, "switches": ident.num_switches,
                       "switches_per_1000": ident.switches_per_1000, "mota": ident.mota, "mpjpe_mm": rep.mpjpe_m * 1e3,
                       "tracks": len(rec.tracks), "people": len(scene.person_ids), "ms_per_frame": ms,
                       "association_f1": rep.association.f1}
                rows.append(row)
                print(f"{name:32s} {seed:4d} {row['idf1']:7.4f} {row['switches']:8d} {row['switches_per_1000']:6.2f} "
                      f"{row['mota']:7.4f} {row['mpjpe_mm']:8.1f} {row['tracks']:6d} {row['people']:6d} {ms:8.1f}",
                      flush=True)
            med = {k: float(np.median([r[k] for r in rows])) for k in rows[0] if k != "seed"}
            print(f"{name + ' (median)':32s} {'':4s} {med['idf1']:7.4f} {med['switches']:8.1f} "
                  f"{med['switches_per_1000']:6.2f} {med['mota']:7.4f} {med['mpjpe_mm']:8.1f} {med['tracks']:6.1f} "
                  f"{med['people']:6.0f} {med['ms_per_frame']:8.1f}")
            print(f"{'':37s} total switches over the seeds: {sum(r['switches'] for r in rows)}; "
                  f"smallest IDF1 {min(r['idf1'] for r in rows):.4f}")
            out.setdefault(preset, {})[name] = {"seeds": rows, "median": med}
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
