"""Plain triangulation against factor-graph refinement, on the same tracks.

Variants (all link skeletons into tracks with Algorithm 2, so that bone lengths and jitter can be
measured along a person):

- ``DLT``: per-frame least-squares triangulation, no RANSAC, no bone check, no filtering;
- ``RANSAC``: the robust per-frame triangulation (the "plain triangulation" baseline);
- ``RANSAC + filters``: the paper's tracking filters on top (jumps, interpolation, triangle filter);
- ``refined``: skeletrack's GTSAM refinement of every track (the default pipeline).

Metrics: MPJPE against the truth (synthetic presets), PCP (Shelf), the standard deviation of each
bone's length within a track (mean over bones and tracks), jitter (mean joint acceleration
``|x[t-1] - 2 x[t] + x[t+1]| * fps^2`` over consecutive frames, m/s^2; the truth's own beside it),
and the time of the refinement per person-frame.

Usage::

    python benchmarks/refinement.py [--presets lab pitch] [--seeds 3] [--shelf DATA_DIR] [--json out.json]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time

import numpy as np

from _common import add_config_args, config_from_args, jitter, machine, read_shelf, shelf_root
from skeletrack.evaluation import evaluate_scene
from skeletrack.pipeline import reconstruct
from skeletrack.project import truth_reconstruction
from skeletrack.synthetic import make_scene

RAW_TRACKING = {"drop_jumps": False, "joint_gap_frames": 0, "smooth": False, "fill_gaps": False}


def variants(base):
    """The configurations compared, by name."""
    rep = dataclasses.replace
    raw_tracks = rep(base.tracking, **RAW_TRACKING)
    off = rep(base.refinement, enabled=False)
    return {
        "DLT": rep(base, tracking=raw_tracks, refinement=off,
                   triangulation=rep(base.triangulation, ransac=False, reject_bones=False)),
        "RANSAC": rep(base, tracking=raw_tracks, refinement=off),
        "RANSAC + filters": rep(base, refinement=off),
        "refined": rep(base, refinement=rep(base.refinement, enabled=True)),
    }


def bone_std(tracks, skeleton) -> float:
    """Mean over tracks and bones of the standard deviation of the bone's length, metres."""
    b = skeleton.bone_array
    out = []
    for t in tracks:
        L = np.linalg.norm(t.points[:, b[:, 0]] - t.points[:, b[:, 1]], axis=-1)  # (T, B)
        ok = np.isfinite(L).sum(axis=0) >= 3
        if np.any(ok):
            out.append(np.nanstd(L[:, ok], axis=0).mean())
    return float(np.mean(out)) if out else float("nan")


def truth_stats(scene):
    tr = truth_reconstruction(scene)
    return bone_std(tr.tracks, scene.skeleton), jitter(tr.tracks, scene.fps)


def _cpu_ms(rec, person_frames) -> float:
    """CPU ms per person-frame of the refinement: the tracks' own CPU time, in whichever process."""
    return sum(r.cpu_seconds for r in rec.refinement) * 1e3 / max(person_frames, 1)


def run_synthetic(preset, seeds, frames, base):
    rows = {name: [] for name in variants(base)}
    truth_rows = []
    for seed in range(seeds):
        kw = {"frames": frames} if frames else {}
        scene = make_scene(preset, seed=seed, **kw)
        truth_rows.append(truth_stats(scene))
        truth = truth_reconstruction(scene)
        for name, config in variants(base).items():
            t0 = time.perf_counter()
            rec = reconstruct(scene.detections, config)
            total = time.perf_counter() - t0
            person_frames = sum(len(t) for t in rec.tracks)
            rep = evaluate_scene(rec, truth)
            rows[name].append({
                "mpjpe_mm": rep.mpjpe_m * 1e3,
                "bone_std_mm": bone_std(rec.tracks, scene.skeleton) * 1e3,
                "jitter_mps2": jitter(rec.tracks, scene.fps),
                "refine_ms_per_person_frame": rec.timings.get("refine", 0.0) * 1e3 / max(person_frames, 1),
                "refine_cpu_ms_per_person_frame": _cpu_ms(rec, person_frames),
                "total_s": total,
                "idf1": rep.identity.idf1 if rep.identity else float("nan"),
            })
            print(f"  [{preset} seed {seed}] {name}: {rows[name][-1]['mpjpe_mm']:.1f} mm", file=sys.stderr, flush=True)
    return rows, truth_rows


def run_shelf(data_dir, base):
    from skeletrack.evaluation import evaluate_shelf

    root = shelf_root(data_dir)
    seq = read_shelf(data_dir)
    out = {}
    for name, config in variants(base).items():
        t0 = time.perf_counter()
        rec = reconstruct(seq, config)
        total = time.perf_counter() - t0
        rep = evaluate_shelf(rec, root / "gt.txt")
        person_frames = sum(len(t) for t in rec.tracks)
        out[name] = {
            "pcp_average": rep.pcp.headline_average_total_pct, "pcp_strict": rep.pcp.headline_strict_total_pct,
            "actors_average": [float(x) for x in rep.pcp.average_total_pct[:3]],
            "bone_std_mm": bone_std(rec.tracks, seq.skeleton) * 1e3, "jitter_mps2": jitter(rec.tracks, rec.fps),
            "refine_ms_per_person_frame": rec.timings.get("refine", 0.0) * 1e3 / max(person_frames, 1),
            "refine_cpu_ms_per_person_frame": _cpu_ms(rec, person_frames),
            "total_s": total,
        }
        print(f"  [shelf] {name}: {out[name]['pcp_average']:.2f}", file=sys.stderr, flush=True)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--presets", nargs="+", default=["lab", "pitch"])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--frames", type=int, help="frames per scene (default: the preset's)")
    ap.add_argument("--shelf", metavar="DATA_DIR", help="also Shelf (the folder holding shelf/4da)")
    ap.add_argument("--json", metavar="FILE")
    add_config_args(ap)
    args = ap.parse_args(argv)
    base = config_from_args(args)
    print(f"# {machine()}")
    report = {}
    header = (f"{'variant':18s} {'MPJPE mm':>9s} {'bone sd mm':>10s} {'jitter m/s2':>11s} "
              f"{'refine ms/pf':>12s} {'CPU ms/pf':>9s} {'IDF1':>6s} {'run s':>6s}")
    for preset in args.presets:
        rows, truth_rows = run_synthetic(preset, args.seeds, args.frames, base)
        tb, tj = np.mean(truth_rows, axis=0)
        print(f"\n## {preset}, {args.seeds} seeds (accuracy: mean, times: median); truth: bone sd {tb * 1e3:.2f} mm, jitter {tj:.1f} m/s^2")
        print(header)
        print("-" * len(header))
        summary = {}
        for name, rs in rows.items():
            # Accuracy: the mean over seeds; times: the median.
            m = {k: float((np.median if "ms" in k or k.endswith("_s") else np.mean)([r[k] for r in rs]))
                 for k in rs[0]}
            summary[name] = m
            print(f"{name:18s} {m['mpjpe_mm']:9.1f} {m['bone_std_mm']:10.2f} {m['jitter_mps2']:11.1f} "
                  f"{m['refine_ms_per_person_frame']:12.2f} {m['refine_cpu_ms_per_person_frame']:9.2f} "
                  f"{m['idf1']:6.3f} {m['total_s']:6.1f}")
        r, b = summary["refined"], summary["RANSAC"]
        print(f"refined vs RANSAC: MPJPE {100 * (1 - r['mpjpe_mm'] / b['mpjpe_mm']):.0f} % lower, bone sd "
              f"{b['bone_std_mm'] / r['bone_std_mm']:.1f}x lower, jitter {b['jitter_mps2'] / r['jitter_mps2']:.1f}x lower")
        report[preset] = {"variants": summary, "truth_bone_std_mm": tb * 1e3, "truth_jitter_mps2": tj}
    if args.shelf:
        shelf = run_shelf(args.shelf, base)
        print("\n## Shelf (4D Association's detections), actors 1-3")
        print(f"{'variant':18s} {'PCP avg':>8s} {'strict':>7s} {'actors 1/2/3':>18s} {'bone sd mm':>10s} "
              f"{'jitter':>7s} {'refine ms/pf':>12s} {'CPU ms/pf':>9s}")
        for name, m in shelf.items():
            a = "/".join(f"{x:.1f}" for x in m["actors_average"])
            print(f"{name:18s} {m['pcp_average']:8.2f} {m['pcp_strict']:7.2f} {a:>18s} {m['bone_std_mm']:10.2f} "
                  f"{m['jitter_mps2']:7.1f} {m['refine_ms_per_person_frame']:12.2f} "
                  f"{m['refine_cpu_ms_per_person_frame']:9.2f}")
        report["shelf"] = shelf
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(report, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
