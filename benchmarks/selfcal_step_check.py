"""Calibrating without ``sync``: does ``calibrate`` notice cameras that are out of step?

A user who does not know the cameras are out of step runs ``skeletrack calibrate`` without
``--sync``. The check (``SelfCalParams.step_check_frames``, 2 by default) scores each camera's whole
offset within 2 frames of the given one under the refined rig, on every k-th frame, and warns "the
cameras look out of step ... rerun with --sync" when one fits the others' people best elsewhere.
This benchmark counts, per scene and seed:

- true positives: issue 15's criterion 4 scene (lab, 300 frames, 2 deg / 10 cm, offsets up to
  +-12 frames; ``--small`` also offsets up to +-1 frame), calibrated without ``sync``: warned?
  which cameras, against the truth's offsets; and how far the unsynchronised calibration ends
  from the truth (gauge-free, as ``selfcal.py``) against the same scene calibrated with ``sync``;
- false positives: criteria 1-3's scenes (in step) and, with DATA_DIR, Shelf (the published
  calibration, and moved by 2 deg / 10 cm, ``fix_intrinsics``) and Pose2Sim's demo trial;
- the check's own time (``SelfCalResult.timings["step_check"]``) against the whole run's.

Usage (from the repository root, in skeletrack's environment)::

    python benchmarks/selfcal_step_check.py [DATA_DIR] [--seeds 0 1 2 3 4 5 6 7] [--cases 4,1,2,3]
        [--small] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import logging
import re
import sys
from pathlib import Path

import numpy as np

from _common import machine, read_shelf, source_state
from selfcal import SEED_CASES, _scene, camera_errors
from skeletrack.io import read_calibration, read_detections
from skeletrack.io.session import read_trial
from skeletrack.selfcal import SelfCalParams, calibrate, with_rig
from skeletrack.skeleton import get_skeleton
from skeletrack.synthetic import perturb_rig

WARNING = "the cameras look out of step"
DEMO_TRIAL = Path("pose2sim_demo/S00_Demo_Session/S00_P01_MultiParticipants/S00_P01_T02_Participants1-2")


def named(note: str | None, names: list[str]) -> dict[str, int]:
    """Camera name -> the frames the warning names it at (none when not named)."""
    if note is None:
        return {}
    out = {}
    for name in names:
        m = re.search(rf"\b{re.escape(name)} ([+-]\d+)\b", note)
        if m:
            out[name] = int(m.group(1))
    return out


def run(label: str, detections, truth_offsets, fix: bool, truth_rig=None, sync_too: bool = False) -> dict:
    """One calibrate without sync (and, with ``sync_too``, one with): warned, named cameras, timings."""
    res = calibrate(detections, SelfCalParams(), fix_intrinsics=fix)
    note = next((n for n in res.notes if n.startswith(WARNING)), None)
    names = list(res.rig.names)
    got = named(note, names)
    row = {"case": label, "warned": note is not None, "named": got, "check_s": res.timings.get("step_check", 0.0),
           "total_s": res.timings["total"], "status": res.status}
    text = f"{label:34s} warned {str(note is not None):5s}"
    if truth_offsets is not None:
        truth = {n: int(d) for n, d in zip(names, truth_offsets)}
        out_of_step = {n for n, d in truth.items() if d}
        row["truth"] = truth
        row["hits"] = sum(1 for n in out_of_step if n in got and np.sign(got[n]) == np.sign(truth[n]))
        row["out_of_step"] = len(out_of_step)
        row["wrongly_named"] = sum(1 for n in got if not truth[n] or np.sign(got[n]) != np.sign(truth[n]))
        text += (f" | out-of-step cameras named with their sign {row['hits']}/{row['out_of_step']}, wrongly named "
                 f"{row['wrongly_named']} | truth {list(truth.values())}, named {got}")
    else:
        row["wrongly_named"] = len(got)
        text += f" | named {got}" if got else ""
    if truth_rig is not None:
        row["refined"] = camera_errors(res.rig, truth_rig)
        text += (f" | without sync: rot max {row['refined']['rot_max_deg']:.3f} deg, centre max "
                 f"{row['refined']['centre_max_cm']:.2f} cm")
        if sync_too:
            synced = calibrate(detections, SelfCalParams(), sync=True, fix_intrinsics=fix)
            row["refined_sync"] = camera_errors(synced.rig, truth_rig)
            text += (f"; with sync: {row['refined_sync']['rot_max_deg']:.3f} deg, "
                     f"{row['refined_sync']['centre_max_cm']:.2f} cm")
    text += f" | check {row['check_s']:.2f} s of {row['total_s']:.1f} s"
    print(text, flush=True)
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("data_dir", nargs="?", help="the shared data folder (Shelf and Pose2Sim's demo; skipped without)")
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(8)))
    ap.add_argument("--cases", default="4,1,2,3", help="issue 15's criteria whose scenes to run, comma-separated")
    ap.add_argument("--small", action="store_true", help="also criterion 4's scene with offsets up to +-1 frame")
    ap.add_argument("--no-sync-compare", action="store_true", help="skip calibrating criterion 4's scenes with sync too")
    ap.add_argument("--json", metavar="FILE")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)  # the check's WARNING is read from the notes
    print(f"# calibrate without sync: the out-of-step check\n# {machine()}\n# {source_state()}")
    rows = []
    cases = [c for c in args.cases.split(",") if c]
    for crit in cases + (["4-small"] if args.small else []):
        base = crit.split("-")[0]
        overrides = {"time_offset_max_frames": 1} if crit == "4-small" else {}
        fix = False
        print(f"\n## criterion {crit}'s scene ({SEED_CASES[base][0]}, {SEED_CASES[base][1]} frames, "
              f"offsets up to +-{overrides.get('time_offset_max_frames', SEED_CASES[base][5])}), focal free, without sync")
        for seed in args.seeds:
            scene = _scene(base, seed, **overrides)
            offsets = scene.truth.time_offsets_frames if SEED_CASES[base][5] else None
            rows.append({"seed": seed, **run(f"criterion {crit} seed {seed}", scene.detections, offsets, fix,
                                             scene.truth.rig, sync_too=offsets is not None and not args.no_sync_compare)})
    if args.data_dir:
        print("\n## real detections (in step as far as known), --fix-intrinsics, without sync")
        seq = read_shelf(args.data_dir)
        rows.append(run("Shelf, published calibration", seq, None, True))
        moved = perturb_rig(seq.rig, 2.0, 0.10, 0.0, np.random.default_rng([0, 15]))
        rows.append(run("Shelf, moved 2 deg / 10 cm", with_rig(seq, moved), None, True))
        trial = read_trial(Path(args.data_dir) / DEMO_TRIAL)
        demo = read_detections(trial.pose, read_calibration(trial.calibration), skeleton=get_skeleton(trial.skeleton))
        rows.append(run("Pose2Sim demo, shipped calibration", demo, None, True))
    print("\n## summary")
    for crit in sorted({r["case"].rsplit(" seed", 1)[0] for r in rows}):
        group = [r for r in rows if r["case"].rsplit(" seed", 1)[0] == crit]
        warned = sum(r["warned"] for r in group)
        text = f"{crit}: warned {warned}/{len(group)}, cameras wrongly named {sum(r['wrongly_named'] for r in group)}"
        if "hits" in group[0]:
            text += f", out-of-step cameras named {sum(r['hits'] for r in group)}/{sum(r['out_of_step'] for r in group)}"
        checks = [r["check_s"] for r in group]
        text += f"; check {min(checks):.2f}-{max(checks):.2f} s, whole runs {min(r['total_s'] for r in group):.1f}-{max(r['total_s'] for r in group):.1f} s"
        print(text)
    if args.json:
        Path(args.json).write_text(json.dumps({"machine": machine(), "source": source_state(), "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
