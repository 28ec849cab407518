"""Self-calibration from several short trials of one session, joined, against one trial alone.

A Pose2Sim session holds several trials recorded by the same cameras, each often a few seconds
long; ``skeletrack calibrate SESSION_DIR`` (without ``--sync``) calibrates from all of them at once
(``structures.join_recordings``). This benchmark cuts a lab scene (4 people, 5 cameras, a
detector with noise, swaps, splits and false positives; the calibration ``--rotation`` deg and
``--translation`` m off) into trials of ``--trial-frames`` frames, joins the first 1, 2, 3 ... of
them as separate recordings (no tracklet links one to the next), calibrates each set, and prints
the worst camera's gauge-free errors against the truth (``rig_errors``), the status, the
person-frames used and the seconds; and, for reference, the same frames as one recording.

Usage (from the repository root, in skeletrack's environment)::

    python benchmarks/selfcal_trials.py [--seeds 0 1 2 3 4 5 6 7] [--trials 1 2 3 5] [--trial-frames 40]
        [--scene-trials 5] [--rotation 2] [--translation 0.1] [--json out.json]
"""

from __future__ import annotations

import argparse
import logging
import sys
import time

import numpy as np

from _common import write_json
from skeletrack.selfcal import calibrate, rig_errors
from skeletrack.structures import join_recordings
from skeletrack.synthetic import make_scene


def run(detections, truth_rig) -> dict:
    t0 = time.perf_counter()
    res = calibrate(detections)
    e = rig_errors(res.rig, truth_rig)
    return {"rot_max_deg": float(e["rotation_deg"].max()), "centre_max_cm": 100 * float(e["centre_m"].max()),
            "focal_max_pct": 100 * float(e["focal"].max()), "status": res.status,
            "focal_held": any(n.startswith("focal lengths held at the given") for n in res.notes),
            "person_frames": res.person_frames, "seconds": time.perf_counter() - t0}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(8)))
    ap.add_argument("--trials", type=int, nargs="+", default=[1, 2, 3, 5], help="how many trials to join")
    ap.add_argument("--trial-frames", type=int, default=40)
    ap.add_argument("--scene-trials", type=int, default=5, help="the scene is this many trials long")
    ap.add_argument("--rotation", type=float, default=2.0, help="every camera's rotation error, deg")
    ap.add_argument("--translation", type=float, default=0.1, help="every camera's centre error, m")
    ap.add_argument("--json")
    args = ap.parse_args(argv)
    if max(args.trials) > args.scene_trials:
        ap.error(f"--trials asks for {max(args.trials)} trials; the scene holds --scene-trials {args.scene_trials}")
    logging.basicConfig(level=logging.ERROR, format="%(levelname)s %(name)s: %(message)s")
    rows = []
    n = args.trial_frames
    print(f"lab, {args.rotation:g} deg / {100 * args.translation:g} cm off, trials of {n} frames; worst camera "
          "against the truth (gauge-free)")
    for seed in args.seeds:
        # The scene's length is fixed, so that a trial's frames do not depend on how many are joined.
        scene = make_scene("lab", seed=seed, frames=n * args.scene_trials, rotation_error_deg=args.rotation,
                           translation_error_m=args.translation)
        frames = scene.detections.frames
        trials = [scene.detections.select(frames[i * n:(i + 1) * n]) for i in range(max(args.trials))]
        for k in args.trials:
            for joined in (True, False) if k > 1 else (True,):
                seq = join_recordings(trials[:k], scene.detections.rig) if joined else scene.detections.select(frames[:k * n])
                row = {"seed": seed, "trials": k, "joined": joined, **run(seq, scene.truth.rig)}
                rows.append(row)
                label = f"{k} trial{'s' if k > 1 else ''}" + (" joined" if joined and k > 1 else "") if joined \
                    else f"one recording of {k * n} frames"
                print(f"seed {seed}: {label:28s} {row['rot_max_deg']:.3f} deg, {row['centre_max_cm']:.2f} cm, focal "
                      f"{row['focal_max_pct']:.2f} %{' (held)' if row['focal_held'] else ''}; {row['status']}; "
                      f"{row['person_frames']} person-frames; {row['seconds']:.1f} s", flush=True)
    print("\nmedian over seeds (worst camera):")
    for k in args.trials:
        for joined in (True, False) if k > 1 else (True,):
            sel = [r for r in rows if r["trials"] == k and r["joined"] == joined]
            label = (f"{k} trial{'s' if k > 1 else ''}" + (" joined" if k > 1 else "")) if joined else f"one recording of {k * n} frames"
            print(f"  {label:28s} {np.median([r['rot_max_deg'] for r in sel]):.3f} deg, "
                  f"{np.median([r['centre_max_cm'] for r in sel]):.2f} cm (worst seed {max(r['rot_max_deg'] for r in sel):.3f} "
                  f"deg, {max(r['centre_max_cm'] for r in sel):.2f} cm)")
    write_json(args.json, args, rows=rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
