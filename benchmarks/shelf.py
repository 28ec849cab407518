"""Shelf with real OpenPose detections (4D Association's published files), scored with the field's PCP.

Reads ``DATA_DIR/shelf/4da/{calibration.json,detection/,gt.txt}`` in place (never copied), runs
every pipeline variant that exists, and prints per variant the per-actor, per-part table (average
and strict PCP), MPJPE, false positives and the time per frame of each stage.

Usage::

    python benchmarks/shelf.py DATA_DIR [--analyse] [--json out.json] [--set stage.key=value ...]

``DATA_DIR`` is the folder holding ``shelf/`` (``../shared/data`` from the repository root).
``--analyse`` classifies every failed part of actors 1-3 by its cause.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

from _common import add_config_args, config_from_args, machine, shelf_root
from skeletrack.frame import FrameParams, reconstruct_frame
from skeletrack.io import read_calibration, read_detections
from skeletrack.io.shelf import read_shelf_gt
from skeletrack.metrics import PART_JOINTS, PART_NAMES, evaluate_pcp
from skeletrack.skeleton import HEAD_MODELS, to_shelf14
from skeletrack.structures import JointStatus

SHELF_JOINTS_FROM_BODY25 = {  # Shelf joint -> BODY_25 joint, for looking at the 2D detections
    0: "RAnkle", 1: "RKnee", 2: "RHip", 3: "LHip", 4: "LKnee", 5: "LAnkle", 6: "RWrist", 7: "RElbow",
    8: "RShoulder", 9: "LShoulder", 10: "LElbow", 11: "LWrist",
}


def run_per_frame(rig, seq, config):
    """The per-frame pipeline: per frame, the FrameResult and the seconds spent."""
    results, t_read, t_assoc = [], 0.0, 0.0
    it = iter(seq)
    while True:
        t0 = time.perf_counter()
        try:
            frame = next(it)
        except StopIteration:
            break
        t1 = time.perf_counter()
        results.append((frame, reconstruct_frame(rig, seq.skeleton, frame, FrameParams.from_config(config))))
        t2 = time.perf_counter()
        t_read += t1 - t0
        t_assoc += t2 - t1
    return results, {"read + group": t_read, "correct + associate + triangulate": t_assoc}


def run_tracking(rig, seq, config, guided=False):
    """The pipeline with tracking: per frame, the tracked skeletons as a FrameResult-like record."""
    import dataclasses

    from skeletrack.pipeline import reconstruct
    from skeletrack.structures import FrameResult

    config = dataclasses.replace(config, tracking=dataclasses.replace(config.tracking, enabled=True,
                                                                       guide_association=guided))
    rec = reconstruct(seq, config)
    by_frame = rec.by_frame()
    J = seq.skeleton.num_joints
    results = []
    for f in rec.frames:
        ids, pts = by_frame.get(f, (np.zeros(0, np.int64), np.zeros((0, J, 3))))
        K = len(pts)
        results.append((None, FrameResult(f, pts, np.zeros((K, J), np.int8), (), np.zeros((K, J)),
                                          np.zeros((K, J), np.int16))))
    timings = {k: v for k, v in rec.timings.items() if k != "compile"}
    return results, timings, rec


def analyse(rig, seq, results, gt, head, actors=(0, 1, 2)):
    """Why parts fail: one cause per failed (person-frame, part)."""
    sk = seq.skeleton
    causes = Counter()
    per_part = {a: Counter() for a in actors}
    for i, (frame, res) in enumerate(results):
        for pid, g in zip(gt.person_ids[i], gt.joints[i]):
            if pid not in actors:
                continue
            if res.num_skeletons == 0:
                for p in range(len(PART_NAMES)):
                    causes["no skeleton in the frame"] += 1
                    per_part[pid][PART_NAMES[p]] += 1
                continue
            p14 = to_shelf14(res.points, sk, head)
            with np.errstate(invalid="ignore"):
                d = np.nanmean(np.linalg.norm(p14 - g, axis=-1), axis=1)
            k = int(np.nanargmin(d))
            pred = p14[k]
            g15 = np.vstack([g, (g[2] + g[3]) / 2])
            p15 = np.vstack([pred, (pred[2] + pred[3]) / 2])
            for p, (a, b) in enumerate(PART_JOINTS):
                ea, eb = np.linalg.norm(p15[a] - g15[a]), np.linalg.norm(p15[b] - g15[b])
                half = 0.5 * np.linalg.norm(g15[a] - g15[b])
                if (ea + eb) / 2 <= half:
                    continue
                per_part[pid][PART_NAMES[p]] += 1
                if d[k] > 0.3:
                    causes["matched skeleton is another person or a fragment"] += 1
                    continue
                missing = [j for j in (a, b) if not np.all(np.isfinite(p15[j]))]
                if missing:
                    j = missing[0]
                    if j >= 12:
                        causes["head/torso joint not formed (face or hips missing)"] += 1
                        continue
                    st = JointStatus(int(res.status[k, sk.index(SHELF_JOINTS_FROM_BODY25[j])]))
                    causes[f"endpoint not triangulated: {st.name.lower()}"] += 1
                    continue
                worst = a if ea > eb else b
                if worst >= 12:
                    causes["head model (bottom or top of head off)"] += 1
                    continue
                # Is the 2D detection itself off? Median distance of the views' detections to the truth.
                jj = sk.index(SHELF_JOINTS_FROM_BODY25[worst])
                offs = []
                for c, cam in enumerate(rig):
                    dets = np.flatnonzero(res.labels[c] == k)
                    for det in dets:
                        kp = frame.poses[c][det, jj]
                        if kp[2] > 0:
                            offs.append(np.linalg.norm(kp[:2] - cam.project(g15[worst])))
                if offs and np.median(offs) > 25:
                    causes["2D detections off the truth (> 25 px median)"] += 1
                else:
                    causes["triangulation or association (2D detections near the truth)"] += 1
    return causes, per_part


def _identity(rec, gt):
    """Identity metrics against the actor ids (annotated people only, then every track)."""
    from skeletrack.evaluation import shelf_identity

    try:
        annotated, every = shelf_identity(rec, gt)
    except ImportError as exc:
        return f"(identity metrics skipped: {exc})", None
    text = ("identity, skeletons near an annotated person (the ground truth does not annotate everyone):\n"
            + annotated.format()
            + "\nidentity, every track:\n" + every.format())
    return text, {"annotated": annotated.to_dict(), "all": every.to_dict()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("data_dir", metavar="DATA_DIR")
    ap.add_argument("--analyse", action="store_true", help="classify the failed parts of actors 1-3")
    ap.add_argument("--json", metavar="FILE")
    ap.add_argument("--head", choices=("facing", "axis"), default="facing",
                    help="head model for the Shelf head joints (skeletrack.skeleton.HeadModel)")
    add_config_args(ap)
    args = ap.parse_args(argv)
    root = shelf_root(args.data_dir)
    if not root.is_dir():
        print(f"shelf.py: {root} not found (DATA_DIR must hold shelf/4da)", file=sys.stderr)
        return 2
    config = config_from_args(args)
    t0 = time.perf_counter()
    rig = read_calibration(root / "calibration.json")
    seq = read_detections(root / "detection", rig)
    t_open = time.perf_counter() - t0
    gt = read_shelf_gt(root / "gt.txt")
    gt_frames = [(gt.person_ids[i], gt.joints[i]) for i in range(len(gt.frames))]
    print(f"# {machine()}")
    print(f"# Shelf, 4D Association's OpenPose detections: {len(seq)} frames, {len(rig)} cameras; "
          f"opening the files (parse all, group lazily) {t_open:.2f} s; head model {args.head!r}")
    out = {}
    variants = {
        "per-frame (association + triangulation)": lambda: run_per_frame(rig, seq, config) + (None,),
        "with tracking (Algorithm 2, gap filling, filtering)": lambda: run_tracking(rig, seq, config),
        "with tracking, track-guided association": lambda: run_tracking(rig, seq, config, guided=True),
    }
    for name, run in variants.items():
        results, times, rec = run()
        head = HEAD_MODELS[args.head]
        preds = [to_shelf14(r.points, seq.skeleton, head) for _, r in results]
        report = evaluate_pcp(preds, gt_frames)
        n = len(results)
        print(f"\n## {name}")
        print(report.format_table())
        total = t_open + sum(times.values())
        print("time per frame: " + ", ".join(f"{k} {v * 1e3 / n:.2f} ms" for k, v in times.items())
              + f"; whole run with reading {total:.2f} s")
        out[name] = {"pcp": report.to_dict(), "ms_per_frame": {k: v * 1e3 / n for k, v in times.items()},
                     "total_s": total}
        if rec is not None:
            out[name]["tracks"] = len(rec.tracks)
            print(f"tracks: {len(rec.tracks)}")
            text, identity = _identity(rec, gt)
            print(text)
            out[name]["identity"] = identity
        if args.analyse and rec is None:
            causes, per_part = analyse(rig, seq, results, gt, head)
            print("\nfailed parts of actors 1-3 by cause (average PCP):")
            for cause, count in causes.most_common():
                print(f"  {count:4d}  {cause}")
            for a, parts in per_part.items():
                print(f"  actor {a + 1}: " + ", ".join(f"{p} {c}" for p, c in parts.most_common()))
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
