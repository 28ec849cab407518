"""Identities at sprint speeds: the predicted link rule against the paper's speed rule (issue 17).

Scenes (each seeded; ``--seeds`` of them):

- ``pitch-sprint``: the ``pitch`` preset (22 players, 12 cameras, detector errors) with sprints at
  8-9.5 m/s, 250 frames at 25 fps; ``--max-accel`` bounds the players' acceleration (none by
  default: the preset's motion model, whose turns at sprint speeds exceed what a human can do);
- ``athletes``: the ``sprint`` preset (8 athletes at 10.5-12 m/s, accelerating at up to 9 m/s^2,
  12 cameras, 250 frames at 25 fps);
- ``pitch``, ``lab``: the presets as they are (5.5 m/s at most), for "nothing gets worse";
- ``athletes-gaps``, ``pitch-sprint-gaps``: the same with fewer cameras (4 and 8) and a detector
  that misses 30 % of the poses, so that tracks have gaps to bridge (pitch-sprint-gaps with
  accelerations bounded at 9 m/s^2);
- ``sweep``: the pitch's 22 players, 25 fps, 250 frames, accelerations up to 9 m/s^2, every
  running bout at 0.9 v to v m/s, for v in ``--speeds``.

Each scene runs under each of ``--rules`` (``tracking.link_rule``) with the default pipeline
(guided association, tracking, refinement; ``--no-refine`` skips the refinement, which does not
decide identities) and prints IDF1, ID switches, pairwise association F1, the share of true 2D
poses left without a track, recall (true person-frames with a skeleton), MPJPE and time per frame.
The frame rate is given, as ``--fps 25`` would.

Usage::

    python benchmarks/sprint.py [--scenes pitch-sprint athletes] [--rules predicted speed] [--seeds 3]
        [--speeds 2 4 6 8 10 12] [--max-accel MPS2] [--no-refine] [--set STAGE.KEY=VALUE] [--json FILE]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time

import numpy as np

from _common import add_config_args, config_from_args, machine, source_state
from skeletrack.evaluation import evaluate_scene
from skeletrack.pipeline import reconstruct
from skeletrack.project import truth_reconstruction
from skeletrack.synthetic import make_scene

SCENES = {
    "pitch-sprint": ("pitch", {"run_speed_mps": (8.0, 9.5), "fps": 25.0, "frames": 250}),
    "athletes": ("sprint", {}),
    "pitch": ("pitch", {}),
    "lab": ("lab", {}),
    # Gaps: 4 cameras and a detector that misses 30 % of the poses (a person is then seen by fewer
    # than two cameras in about 8 % of the frames).
    "athletes-gaps": ("sprint", {"cameras": 4, "miss_rate": 0.3}),
    "pitch-sprint-gaps": ("pitch", {"run_speed_mps": (8.0, 9.5), "fps": 25.0, "frames": 250, "max_accel_mps2": 9.0,
                                    "cameras": 8, "miss_rate": 0.3}),
}


def sweep_scene(speed_mps: float) -> tuple[str, dict]:
    """The sweep's scene at running speed ``speed_mps``."""
    return "pitch", {"run_speed_mps": (0.9 * speed_mps, speed_mps), "fps": 25.0, "frames": 250,
                     "max_accel_mps2": 9.0}


def unassigned_share(rec, truth) -> float:
    """Share of the true people's 2D poses (truth label >= 0) that no track of ``rec`` holds."""
    tracked = {(f, c, d) for f, c, d, t in rec.assignments.tolist() if t >= 0}
    true = [(f, c, d) for f, c, d, t in truth.assignments.tolist() if t >= 0]
    return sum(key not in tracked for key in true) / max(len(true), 1)


def run_one(preset: str, overrides: dict, seed: int, config) -> dict:
    scene = make_scene(preset, seed=seed, **overrides)
    t0 = time.perf_counter()
    rec = reconstruct(scene.detections, config)
    ms = (time.perf_counter() - t0) * 1e3 / len(rec.frames)
    truth = truth_reconstruction(scene)
    rep = evaluate_scene(rec, truth)
    ident = rep.identity
    return {"seed": seed, "idf1": ident.idf1, "switches": ident.num_switches, "association_f1": rep.association.f1,
            "unassigned": unassigned_share(rec, truth), "recall": rep.matched / max(rep.matched + rep.missed, 1),
            "mpjpe_mm": rep.mpjpe_m * 1e3, "tracks": len(rec.tracks), "people": len(scene.person_ids),
            "ms_per_frame": ms}


HEADER = (f"{'scene':24s} {'rule':9s} {'seed':>4s} {'IDF1':>6s} {'switch':>6s} {'assocF1':>7s} {'unassig%':>8s} "
          f"{'recall':>6s} {'MPJPEmm':>7s} {'tracks':>6s} {'ms/fr':>6s}")


def fmt(name: str, rule: str, seed, r: dict) -> str:
    return (f"{name:24s} {rule:9s} {seed:>4} {r['idf1']:6.3f} {r['switches']:6.1f} {r['association_f1']:7.4f} "
            f"{100 * r['unassigned']:8.2f} {r['recall']:6.3f} {r['mpjpe_mm']:7.1f} {r['tracks']:6.1f} "
            f"{r['ms_per_frame']:6.1f}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", nargs="+", default=["pitch-sprint", "athletes"],
                    help=f"of {', '.join(SCENES)}, sweep")
    ap.add_argument("--rules", nargs="+", default=["predicted", "speed"])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--speeds", nargs="+", type=float, default=[2, 4, 6, 8, 10, 12])
    ap.add_argument("--max-accel", type=float, metavar="MPS2",
                    help="bound the players' acceleration in pitch-sprint (the sprint preset has 9)")
    ap.add_argument("--no-refine", action="store_true", help="skip the refinement (identities do not depend on it)")
    ap.add_argument("--json", metavar="FILE")
    add_config_args(ap)
    args = ap.parse_args(argv)
    base = config_from_args(args)
    if args.no_refine:
        base = dataclasses.replace(base, refinement=dataclasses.replace(base.refinement, enabled=False))
    print(f"# {machine()}; {source_state()}")
    print(f"# refinement {'off' if args.no_refine else 'on'}; seeds {args.first_seed}..{args.first_seed + args.seeds - 1}")
    jobs = []
    for name in args.scenes:
        if name == "sweep":
            jobs += [(f"sweep {v:g} m/s", *sweep_scene(v)) for v in args.speeds]
        else:
            preset, kw = SCENES[name]
            kw = dict(kw)
            if name == "pitch-sprint" and args.max_accel is not None:
                kw["max_accel_mps2"] = args.max_accel
            jobs.append((name, preset, kw))
    out = {}
    print(HEADER)
    for label, preset, kw in jobs:
        for rule in args.rules:
            config = dataclasses.replace(base, tracking=dataclasses.replace(base.tracking, link_rule=rule))
            rows = []
            for seed in range(args.first_seed, args.first_seed + args.seeds):
                rows.append(run_one(preset, kw, seed, config))
                print(fmt(label, rule, seed, rows[-1]), flush=True)
            keys = [k for k in rows[0] if k != "seed"]
            mean = {k: float(np.mean([r[k] for r in rows])) for k in keys}
            mean["switches"] = float(np.sum([r["switches"] for r in rows]))
            print(fmt(label, rule, "all", mean) + f"   (mean over seeds; switches summed; min IDF1 "
                  f"{min(r['idf1'] for r in rows):.3f}, min F1 {min(r['association_f1'] for r in rows):.4f}, "
                  f"min recall {min(r['recall'] for r in rows):.3f})", flush=True)
            out.setdefault(label, {})[rule] = {"seeds": rows, "mean": mean}
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
