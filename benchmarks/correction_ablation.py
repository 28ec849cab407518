"""Ablation of the detector-error correction (paper 3.2): left/right swaps and split people.

On synthetic scenes whose truth records every injected error (``skeletrack.synthetic.ErrorFlag``):

- **swaps**: the share of swapped poses repaired (a pose with ``SWAP_ARMS`` is repaired when its
  'arms' group is flipped, ``SWAP_LEGS`` likewise, a pose with both bits needs both flips) and the
  false repairs (flips of limb groups that were not swapped, as a share of the unswapped limb
  groups of real poses, false positives excluded), for the 2D pass alone (Eq. 7-10,
  ``correction.swaps_3d=False``) and for the full correction (2D pass plus the check against the
  skeletons after association, the default);
- **splits**: the share of split pairs (``ErrorFlag.SPLIT``, partner ``CameraTruth.split_partner``)
  whose two parts end up in one skeleton, and in the skeleton that holds most of their person's
  poses from the other cameras ("joined"); pairs whose person no other camera detected cannot
  be joined to anything and are left out;
- for four variants (everything on, ``correction.swaps=False``, ``association.split_rule=False``,
  both off): MPJPE and pairwise association F1 / precision / recall of
  ``skeletrack.pipeline.reconstruct`` scored by ``skeletrack.evaluation.evaluate_scene``, pooled over
  the seeds (association by summed pair counts; MPJPE weighted by matched person-frames). The
  tracking stage, where the pipeline has one, is off unless ``--tracking``: the correction acts per
  frame, and gap filling, smoothing and track culling would blur its effect.

With ``--shelf DATA_DIR`` (the folder holding ``shelf/4da``), also Shelf's average and strict PCP of
actors 1-3 for the four variants (per-frame pipeline, as ``benchmarks/shelf.py``), how many poses each
swap pass flipped and how many skeletons rejoin a split pose.

Usage::

    python benchmarks/correction_ablation.py [--preset lab,pitch,...] [--seeds N] [--frames N]
        [--shelf ../shared/data] [--tracking] [--json out.json] [--set stage.key=value ...]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

from _common import add_config_args, config_from_args, machine, shelf_root
from skeletrack.frame import FrameParams, associate_views
from skeletrack.config import Config, update_config
from skeletrack.costs import PoseViews
from skeletrack.evaluation import evaluate_scene
from skeletrack.metrics import AssociationScores
from skeletrack.pipeline import reconstruct
from skeletrack.project import truth_reconstruction
from skeletrack.synthetic import ErrorFlag, make_scene

# Synthetic cases: preset, overrides, default seeds and frames (pitch shortened to stay quick).
CASES = {
    "lab": ("lab", {}, 3, 300),
    "pitch": ("pitch", {}, 3, 60),
    "table1-narrow": ("table1", {"people": 8, "cameras": 4, "baseline": "narrow"}, 20, 10),
    "table1-wide": ("table1", {"people": 8, "cameras": 4, "baseline": "wide"}, 20, 10),
}
VARIANTS = ("everything on", "swaps off", "split rule off", "both off")
FLAGS = {"arms": int(ErrorFlag.SWAP_ARMS), "legs": int(ErrorFlag.SWAP_LEGS)}
KINDS = ("arms", "legs", "both")
PASSES = ("2D pass (Eq. 7-10)", "full (2D + 3D check)")
TARGET_REPAIRED, TARGET_FALSE = 0.90, 0.01


def scoring_config(base: Config, tracking: bool) -> Config:
    """``base`` with the tracking stage (where the pipeline has one) switched on or off.

    Off by default: the correction acts per frame, and tracking's gap filling, smoothing and culling
    of short tracks would blur its effect (Table 1 scenes are ten frames half a second apart).
    """
    if not hasattr(base, "tracking"):
        return base
    return update_config(base, tracking={"enabled": bool(tracking)})


def variant_configs(base: Config) -> dict[str, Config]:
    """The four variants, each a copy of ``base`` with the named parts switched off."""
    return {
        "everything on": base,
        "swaps off": update_config(base, correction={"swaps": False}),
        "split rule off": update_config(base, association={"split_rule": False}),
        "both off": update_config(base, correction={"swaps": False}, association={"split_rule": False}),
    }


def _pct(num: float, den: float) -> float:
    return 100.0 * num / den if den else float("nan")


def _fmt_pct(num: float, den: float, width: int = 6, digits: int = 1) -> str:
    return f"{_pct(num, den):{width}.{digits}f}" if den else "-".rjust(width)


# ---------------------------------------------------------------------------------------------
# Swaps


def _flat_errors(truth) -> tuple[np.ndarray, np.ndarray]:
    """Error bits of every pose of a frame and the offset of each camera's first pose."""
    sizes = [len(ct) for ct in truth.cameras]
    offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.intp)
    errs = np.concatenate([ct.errors for ct in truth.cameras]).astype(np.int64) if sizes else np.zeros(0, np.int64)
    return errs, offsets


def new_swap_tally() -> dict:
    return {"swapped": Counter(), "repaired": Counter(), "in_skeleton": Counter(), "repaired_in_skeleton": Counter(),
            "correct_groups": 0, "false_flips": 0, "false_by_group": Counter(), "flips_on_false_positives": 0}


def tally_swaps(tally: dict, flipped: np.ndarray, groups: tuple[str, ...], views: PoseViews, truth,
                multi_view: np.ndarray) -> None:
    """Add one frame's swap outcome to ``tally``.

    ``flipped`` is (N, G) over ``views`` (FrameAssociation.flipped), ``multi_view`` (N,) bool marks
    the poses that ended in a group seen by two or more cameras.
    """
    errs, offsets = _flat_errors(truth)
    e = errs[offsets[views.cam] + views.det]
    real = (e & int(ErrorFlag.FALSE_POSITIVE)) == 0
    swapped = np.stack([(e & FLAGS[g]) != 0 for g in groups], axis=1)  # (N, G)
    any_swap = swapped.any(axis=1)
    repaired = any_swap & np.all(~swapped | flipped, axis=1)
    arms, legs = swapped[:, groups.index("arms")], swapped[:, groups.index("legs")]
    kind = np.where(arms & legs, "both", np.where(arms, "arms", "legs"))
    for k in KINDS:
        sel = any_swap & real & (kind == k)
        tally["swapped"][k] += int(sel.sum())
        tally["repaired"][k] += int((sel & repaired).sum())
        tally["in_skeleton"][k] += int((sel & multi_view).sum())
        tally["repaired_in_skeleton"][k] += int((sel & multi_view & repaired).sum())
    correct = ~swapped & real[:, None]
    tally["correct_groups"] += int(correct.sum())
    tally["false_flips"] += int((flipped & correct).sum())
    for g, name in enumerate(groups):
        tally["false_by_group"][name] += int((flipped[:, g] & correct[:, g]).sum())
    tally["flips_on_false_positives"] += int(flipped[~real].any(axis=1).sum())


def tally_check(tally: Counter, two: np.ndarray, full: np.ndarray, groups: tuple[str, ...], views: PoseViews,
                truth) -> None:
    """What the check against the skeletons changed: both passes share the 2D pass and the
    association, so its flips are ``two ^ full`` (limb groups of real poses)."""
    errs, offsets = _flat_errors(truth)
    e = errs[offsets[views.cam] + views.det]
    real = ((e & int(ErrorFlag.FALSE_POSITIVE)) == 0)[:, None]
    swapped = np.stack([(e & FLAGS[g]) != 0 for g in groups], axis=1) & real
    correct = ~swapped & real
    again = two ^ full
    tally["swapped groups flipped"] += int((again & ~two & swapped).sum())
    tally["2D repairs undone"] += int((again & two & swapped).sum())
    tally["false repairs added"] += int((again & ~two & correct).sum())
    tally["2D false repairs undone"] += int((again & two & correct).sum())


def swap_rates(t: dict) -> dict:
    n, r = sum(t["swapped"].values()), sum(t["repaired"].values())
    m, rm = sum(t["in_skeleton"].values()), sum(t["repaired_in_skeleton"].values())
    return {
        "swapped_poses": n, "repaired_poses": r, "repaired_pct": _pct(r, n),
        "by_kind": {k: {"swapped": t["swapped"][k], "repaired": t["repaired"][k],
                        "repaired_pct": _pct(t["repaired"][k], t["swapped"][k])} for k in KINDS},
        "swapped_in_skeleton": m, "repaired_in_skeleton": rm, "repaired_in_skeleton_pct": _pct(rm, m),
        "correct_groups": t["correct_groups"], "false_repairs": t["false_flips"],
        "false_repairs_pct": _pct(t["false_flips"], t["correct_groups"]),
        "false_repairs_by_group": dict(t["false_by_group"]),
        "flips_on_false_positives": t["flips_on_false_positives"],
    }


# ---------------------------------------------------------------------------------------------
# Splits


def new_split_tally() -> dict:
    return {"pairs": 0, "unjoinable": 0, "together": 0, "joined": 0, "one_part": 0, "split_joins": 0,
            "wrong_split_joins": 0}


def tally_splits(tally: dict, labels: tuple[np.ndarray, ...], truth) -> None:
    """Add one frame's split outcome to ``tally``; ``labels`` are FrameResult.labels (skeleton per pose)."""
    cams = truth.cameras
    for c, ct in enumerate(cams):
        lab = labels[c]
        for d in np.flatnonzero(ct.split_partner > np.arange(len(ct))):
            e = int(ct.split_partner[d])
            person = int(ct.source[d])
            rest = np.concatenate([labels[c2][cams[c2].labels == person] for c2 in range(len(cams)) if c2 != c])
            if len(rest) == 0:
                tally["unjoinable"] += 1
                continue
            tally["pairs"] += 1
            assigned = rest[rest >= 0]
            main = int(np.bincount(assigned).argmax()) if len(assigned) else -2
            la, lb = int(lab[d]), int(lab[e])
            together = la >= 0 and la == lb
            tally["together"] += together
            tally["joined"] += together and la == main
            tally["one_part"] += (la == main) != (lb == main)
        # Skeletons holding two or more poses of this camera: a split rejoined, rightly or not.
        counts = np.bincount(lab[lab >= 0]) if np.any(lab >= 0) else np.zeros(0, int)
        for k in np.flatnonzero(counts >= 2):
            dets = np.flatnonzero(lab == k)
            tally["split_joins"] += 1
            ok = len(dets) == 2 and ct.split_partner[dets[0]] == dets[1]
            tally["wrong_split_joins"] += not ok


def split_rates(t: dict) -> dict:
    return {**t, "together_pct": _pct(t["together"], t["pairs"]), "joined_pct": _pct(t["joined"], t["pairs"]),
            "one_part_pct": _pct(t["one_part"], t["pairs"])}


# ---------------------------------------------------------------------------------------------
# Synthetic cases


def run_case(name: str, seeds: int, frames: int, base: Config) -> dict:
    """All measurements of one synthetic case, pooled over ``seeds`` seeds."""
    preset, overrides, _, _ = CASES[name]
    configs = variant_configs(base)
    pass_cfg = {PASSES[0]: dataclasses.replace(base.correction, swaps_3d=False), PASSES[1]: base.correction}
    swaps = {p: new_swap_tally() for p in PASSES}
    check: Counter = Counter()
    splits = {v: new_split_tally() for v in VARIANTS}
    scores = {v: [] for v in VARIANTS}
    injected: Counter = Counter()
    people = cameras = 0
    for seed in range(seeds):
        t0 = time.perf_counter()
        scene = make_scene(preset, seed=seed, frames=frames, **overrides)
        people, cameras = int(scene.params.motion.people), len(scene.rig)
        injected.update(scene.truth.error_counts())
        truth_rec = truth_reconstruction(scene)
        for v, cfg in configs.items():
            results = []
            rec = reconstruct(scene.detections, cfg, on_frame=results.append)
            scores[v].append(evaluate_scene(rec, truth_rec))
            for res, truth in zip(results, scene.truth):
                tally_splits(splits[v], res.labels, truth)
        # The flips themselves: FrameAssociation.flipped of each pass (same association for both).
        assoc = base.association
        limb_groups = tuple(scene.skeleton.limb_pairs)  # the columns of FrameAssociation.flipped
        for frame, truth in zip(scene.detections, scene.truth):
            views = PoseViews.from_frame(scene.rig, frame.poses, scene.skeleton.num_joints, assoc.min_confidence)
            flips = []
            for p, corr in pass_cfg.items():
                fa = associate_views(scene.rig, scene.skeleton, views, FrameParams(corr, assoc, base.triangulation))
                cams_per_group = {r: len(set(fa.views.cam[m].tolist())) for r, m in fa.groups.items()}
                multi = np.array([cams_per_group[int(r)] >= 2 for r in fa.labels], dtype=bool)
                tally_swaps(swaps[p], fa.flipped, limb_groups, fa.views, truth, multi)
                flips.append(fa.flipped)
            tally_check(check, flips[0], flips[1], limb_groups, views, truth)
        print(f"[{name}] seed {seed}: {len(scene.detections)} frames, 4 variants + 2 swap passes, "
              f"{time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
    variants = {}
    for v in VARIANTS:
        reps = scores[v]
        matched = sum(r.matched for r in reps)
        mp = sum(r.mpjpe_m * r.matched for r in reps if r.matched) / matched if matched else float("nan")
        a = sum((r.association for r in reps), AssociationScores())
        variants[v] = {"mpjpe_mm": 1e3 * mp, "f1": a.f1, "precision": a.precision, "recall": a.recall,
                       "accuracy": a.accuracy, "matched": matched, "missed": sum(r.missed for r in reps),
                       "false_positive_skeletons": sum(r.false_positives for r in reps),
                       "split": split_rates(splits[v])}
    return {"case": name, "preset": preset, "overrides": overrides, "people": people, "cameras": cameras,
            "seeds": seeds, "frames": frames, "injected": dict(injected),
            "swaps": {p: swap_rates(swaps[p]) for p in PASSES}, "check_3d": dict(check), "variants": variants}


def print_case(out: dict) -> None:
    inj = out["injected"]
    print(f"\n## {out['case']}: {out['people']} people x {out['cameras']} cameras, "
          f"{out['frames']} frames x {out['seeds']} seeds")
    print(f"injected over {inj['true_poses']} real poses: swapped arms {inj['swap_arms']}, legs {inj['swap_legs']}, "
          f"both {inj['swap_both']}; split pairs {inj['split_pairs']} ({inj['shared_joint']} repeat the cut joint); "
          f"fused {inj['fused']}; false positives {inj['false_positives']}")
    head = (f"{'swap correction':22s} {'repaired %':>18s} {'arms %':>7s} {'legs %':>7s} {'both %':>7s} "
            f"{'in skel. %':>10s} {'false repairs %':>22s}")
    print("\n" + head)
    print("-" * len(head))
    for p in PASSES:
        s = out["swaps"][p]
        k = s["by_kind"]
        frac = f"({s['repaired_poses']}/{s['swapped_poses']})"
        ffrac = f"({s['false_repairs']}/{s['correct_groups']})"
        print(f"{p:22s} {_fmt_pct(s['repaired_poses'], s['swapped_poses'])} {frac:>11s} "
              + " ".join(_fmt_pct(k[x]["repaired"], k[x]["swapped"], 7) for x in KINDS)
              + f" {_fmt_pct(s['repaired_in_skeleton'], s['swapped_in_skeleton'], 10)}"
              f" {_fmt_pct(s['false_repairs'], s['correct_groups'], 8, 2)} {ffrac:>13s}")
    c = out["check_3d"]
    print("3D check, limb groups of real poses: " + ", ".join(f"{k} {c.get(k, 0)}" for k in (
        "swapped groups flipped", "2D repairs undone", "false repairs added", "2D false repairs undone")))
    print("(in skel.: repaired share of the swapped poses that ended in a skeleton of >= 2 cameras)")
    head = (f"{'variant':15s} {'MPJPE mm':>8s} {'F1':>7s} {'prec':>7s} {'recall':>7s} {'matched':>8s} "
            f"{'missed':>7s} {'FP skel':>7s} | {'split pairs':>11s} {'joined %':>8s} {'together %':>10s} "
            f"{'one part %':>10s} {'split joins (wrong)':>19s}")
    print("\n" + head)
    print("-" * len(head))
    for v in VARIANTS:
        r = out["variants"][v]
        s = r["split"]
        print(f"{v:15s} {r['mpjpe_mm']:8.1f} {r['f1']:7.4f} {r['precision']:7.4f} {r['recall']:7.4f} "
              f"{r['matched']:8d} {r['missed']:7d} {r['false_positive_skeletons']:7d} | {s['pairs']:11d} "
              f"{_fmt_pct(s['joined'], s['pairs'], 8)} {_fmt_pct(s['together'], s['pairs'], 10)} "
              f"{_fmt_pct(s['one_part'], s['pairs'], 10)} {s['split_joins']:>12d} ({s['wrong_split_joins']})")
    unj = out["variants"][VARIANTS[0]]["split"]["unjoinable"]
    print(f"(split pairs: those whose person another camera detected; {unj} more had no other view. joined: both "
          f"parts in the skeleton holding most of the person's other poses; together: in one skeleton; one part: "
          f"exactly one part there. split joins: (skeleton, camera) pairs with two or more poses, wrong = not the "
          f"two parts of one split)")


def print_summary(cases: list[dict]) -> None:
    print("\n## Summary (targets: >= 90 % of swaps repaired with < 1 % false repairs)")
    head = (f"{'case':14s} {'swaps':>5s} {'rep. 2D %':>9s} {'rep. full %':>11s} {'false 2D %':>10s} "
            f"{'false full %':>12s} {'target':>6s} | {'joined on %':>11s} {'joined off %':>12s}")
    print(head)
    print("-" * len(head))
    for c in cases:
        s2, sf = c["swaps"][PASSES[0]], c["swaps"][PASSES[1]]
        ok = sf["repaired_pct"] >= 100 * TARGET_REPAIRED and sf["false_repairs_pct"] < 100 * TARGET_FALSE
        on, off = c["variants"]["everything on"]["split"], c["variants"]["split rule off"]["split"]
        print(f"{c['case']:14s} {sf['swapped_poses']:5d} {s2['repaired_pct']:9.1f} {sf['repaired_pct']:11.1f} "
              f"{s2['false_repairs_pct']:10.2f} {sf['false_repairs_pct']:12.2f} {'met' if ok else 'missed':>6s} | "
              f"{on['joined_pct']:11.1f} {off['joined_pct']:12.1f}")
    print()
    head = f"{'case':14s} " + " ".join(f"{v:>21s}" for v in VARIANTS)
    print(head + "\n" + f"{'':14s} " + " ".join(f"{'F1 / MPJPE mm':>21s}" for _ in VARIANTS))
    print("-" * len(head))
    for c in cases:
        print(f"{c['case']:14s} " + " ".join(
            f"{c['variants'][v]['f1']:>13.4f} / {c['variants'][v]['mpjpe_mm']:5.1f}" for v in VARIANTS))


# ---------------------------------------------------------------------------------------------
# Shelf


def run_shelf(data_dir: str, base: Config) -> dict | None:
    """The four variants on Shelf; None (with a note on stderr) when the data is not there."""
    root = shelf_root(data_dir)
    if not root.is_dir():
        print(f"correction_ablation.py: {root} not found; Shelf skipped", file=sys.stderr)
        return None
    from shelf import run_per_frame  # benchmarks/shelf.py, beside this script
    from skeletrack.io import read_calibration, read_detections
    from skeletrack.io.shelf import read_shelf_gt
    from skeletrack.metrics import evaluate_pcp
    from skeletrack.skeleton import HeadModel, to_shelf14

    t0 = time.perf_counter()
    rig = read_calibration(root / "calibration.json")
    seq = read_detections(root / "detection", rig)
    gt = read_shelf_gt(root / "gt.txt")
    gt_frames = [(gt.person_ids[i], gt.joints[i]) for i in range(len(gt.frames))]
    head = HeadModel()  # shelf.py's default ('facing')
    out = {"frames": len(seq), "cameras": len(rig), "variants": {}}
    for v, cfg in variant_configs(base).items():
        results, _ = run_per_frame(rig, seq, cfg)
        report = evaluate_pcp([to_shelf14(r.points, seq.skeleton, head) for _, r in results], gt_frames)
        splits = sum(int(np.sum(np.bincount(lab[lab >= 0]) >= 2)) for _, r in results for lab in r.labels
                     if np.any(lab >= 0))
        out["variants"][v] = {
            "average_pct": report.headline_average_total_pct, "strict_pct": report.headline_strict_total_pct,
            "average_by_actor": [float(x) for x in report.average_total_pct],
            "strict_by_actor": [float(x) for x in report.strict_total_pct],
            "mpjpe_mm": 1e3 * report.headline_mpjpe_m, "split_joins": splits,
        }
        print(f"[shelf] {v}: {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
    # Flips of each pass and split groups formed, from FrameAssociation.
    counts = {k: Counter() for k in ("2D pass", "3D check", "net")}
    split_groups = 0
    groups = tuple(seq.skeleton.limb_pairs)
    assoc = base.association
    for frame in seq:
        views = PoseViews.from_frame(rig, frame.poses, seq.skeleton.num_joints, assoc.min_confidence)
        two = associate_views(rig, seq.skeleton, views,
                              FrameParams(dataclasses.replace(base.correction, swaps_3d=False), assoc, base.triangulation))
        full = associate_views(rig, seq.skeleton, views, FrameParams(base.correction, assoc, base.triangulation))
        split_groups += len(full.split_groups)
        # Both runs share the 2D pass and the association, so the 3D check's flips are the difference.
        for k, f in (("2D pass", two.flipped), ("3D check", two.flipped ^ full.flipped), ("net", full.flipped)):
            counts[k]["poses"] += int(f.any(axis=1).sum())
            for g, name in enumerate(groups):
                counts[k][name] += int(f[:, g].sum())
        counts["net"]["all poses"] += len(views)
    out["flips"] = {k: dict(c) for k, c in counts.items()}
    out["split_groups"] = split_groups
    out["seconds"] = time.perf_counter() - t0
    print(f"[shelf] flips: {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
    return out


def print_shelf(out: dict) -> None:
    print(f"\n## Shelf (4D Association's OpenPose detections): {out['frames']} frames, {out['cameras']} cameras, "
          f"per-frame pipeline, head model 'facing'")
    head = (f"{'variant':15s} {'average PCP %':>13s} {'strict PCP %':>12s} {'avg actors 1/2/3':>18s} "
            f"{'strict actors 1/2/3':>20s} {'MPJPE mm':>8s} {'split joins':>11s}")
    print(head)
    print("-" * len(head))
    for v, r in out["variants"].items():
        avg = "/".join(f"{x:.1f}" for x in r["average_by_actor"][:3])
        st = "/".join(f"{x:.1f}" for x in r["strict_by_actor"][:3])
        print(f"{v:15s} {r['average_pct']:13.2f} {r['strict_pct']:12.2f} {avg:>18s} {st:>20s} "
              f"{r['mpjpe_mm']:8.1f} {r['split_joins']:11d}")
    f = out["flips"]
    total = f["net"]["all poses"]
    print(f"\nposes flipped (of {total} poses): " + "; ".join(
        f"{k} {c.get('poses', 0)} (arms {c.get('arms', 0)}, legs {c.get('legs', 0)})" for k, c in f.items()))
    print(f"split groups formed (FrameAssociation.split_groups, everything on): {out['split_groups']}")
    print("(3D check: flips the check after association changed, including 2D flips it undid; split joins: "
          "(skeleton, camera) pairs with two or more poses)")


# ---------------------------------------------------------------------------------------------


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", default=",".join(CASES), metavar="NAMES",
                    help=f"comma-separated cases among {', '.join(CASES)} (default all)")
    ap.add_argument("--seeds", type=int, help="seeds per case (default: 3 for lab and pitch, 20 for table1)")
    ap.add_argument("--frames", type=int, help="frames per scene (default: lab 300, pitch 60, table1 10)")
    ap.add_argument("--shelf", metavar="DATA_DIR", help="also run Shelf from DATA_DIR/shelf/4da")
    ap.add_argument("--json", metavar="FILE", help="also write every figure as JSON")
    ap.add_argument("--tracking", action="store_true",
                    help="score reconstruct() with its tracking stage on (default: per-frame skeletons)")
    add_config_args(ap)
    args = ap.parse_args(argv)
    names = [n.strip() for n in args.preset.split(",") if n.strip()]
    unknown = [n for n in names if n not in CASES]
    if unknown:
        print(f"correction_ablation.py: unknown case {unknown[0]!r}; cases: {', '.join(CASES)}", file=sys.stderr)
        return 2
    if (args.seeds is not None and args.seeds < 1) or (args.frames is not None and args.frames < 1):
        print("correction_ablation.py: --seeds and --frames must be >= 1", file=sys.stderr)
        return 2
    base = config_from_args(args)
    if args.tracking and not hasattr(base, "tracking"):
        print("correction_ablation.py: this skeletrack has no tracking stage (--tracking)", file=sys.stderr)
        return 2
    base = scoring_config(base, args.tracking)
    t_start = time.perf_counter()
    print(f"# Correction ablation (swaps and splits); {machine()}")
    scored = "tracked skeletons (reconstruct with tracking)" if args.tracking else "per-frame skeletons"
    print(f"# MPJPE and association scored on {scored}")
    if args.set:
        print(f"# overrides: {' '.join(args.set)}")
    cases = []
    for name in names:
        _, _, seeds, frames = CASES[name]
        out = run_case(name, args.seeds or seeds, args.frames or frames, base)
        print_case(out)
        sys.stdout.flush()
        cases.append(out)
    if cases:
        print_summary(cases)
    shelf = None
    if args.shelf:
        shelf = run_shelf(args.shelf, base)
        if shelf is not None:
            print_shelf(shelf)
    else:
        print("\n(Shelf skipped: pass --shelf DATA_DIR)", file=sys.stderr)
    elapsed = time.perf_counter() - t_start
    print(f"\nwhole run {elapsed:.0f} s")
    if args.json:
        Path(args.json).write_text(json.dumps({"cases": cases, "shelf": shelf, "machine": machine(),
                                               "overrides": args.set, "tracking": args.tracking,
                                               "seconds": elapsed}, indent=1, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
