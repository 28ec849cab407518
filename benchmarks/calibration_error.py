"""Imperfect calibration: accuracy and identities when the calibration given to skeletrack is wrong.

The 2D detections are those of the true cameras (``make_scene``); only the rig handed to the
pipeline is perturbed, one error type at a time:

- **rotation**: every camera turned about its own centre by the same angle (degrees), about an
  axis drawn at random per camera (uniform on the sphere). The centre stays where it is, so
  ``t`` changes with ``R`` (``t' = -R' c``); ``R'`` is a product of rotations, orthonormal.
- **translation**: every camera centre moved by the same distance (cm) in a direction drawn at
  random per camera, ``R`` unchanged. (With ``R`` fixed, moving the centre by ``u`` moves ``t`` by
  ``-R u``, of the same length, so perturbing ``t`` instead would draw from the same distribution.)

The axes and directions depend on the seed only: every magnitude scales the same draws.

Metrics against the truth (``skeletrack.evaluation.evaluate_scene``): MPJPE, association F1 (pairs
of 2D poses), IDF1 of the tracks, and the share of true person-frames that a skeleton matches
(0.5 m gate). A perturbed rig moves the whole reconstruction as well as distorting it, so the joint
error is given three ways, always over the same matched pairs:

- ``MPJPE``: plain, in the world frame of the true cameras;
- ``scene-aligned``: after the one rigid transform (rotation + translation, no scale; Kabsch) that
  best aligns all the matched joints of the sequence to the truth: what is left once the world
  frame error is removed;
- ``per-skeleton``: after the best rigid alignment of each skeleton on its own (PA-MPJPE without
  scale): the error of the body's shape alone.

Also printed: the mean reprojection error of the per-frame triangulation (px; it needs no ground
truth, so it is what a user sees of a bad calibration), and, as the mechanism, the share of true
same-person pairs of 2D poses (different cameras, at least ``min_shared_joints`` joints in common)
whose Eq. 4 pose cost under the perturbed rig is at or above ``association.tau_m`` (every 5th frame).

Variants: ``default`` (tracking with guided association, gap filling, filters and the GTSAM
refinement) and ``per-frame`` (correction + association + triangulation alone; its IDF1 means
nothing and is not shown).

Usage::

    python benchmarks/calibration_error.py [--presets lab pitch] [--seeds 3] [--lab-frames 150]
        [--pitch-frames 60] [--rotations-deg 0.05 0.1 0.25 0.5 1 2] [--translations-cm 1 2 5 10]
        [--variants default per-frame] [--set STAGE.KEY=VALUE] [--plot PNG] [--json out.json]
    python benchmarks/calibration_error.py --replot out.json --plot PNG [--compare other.json]   # the figure from saved runs
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time

import numpy as np

from _common import add_config_args, config_from_args, machine
from skeletrack.camera import Camera, Rig
from skeletrack.costs import PoseViews
from skeletrack.evaluation import MATCH_GATE_M, evaluate_scene
from skeletrack.metrics.matching import match_skeletons
from skeletrack.pipeline import reconstruct
from skeletrack.project import truth_reconstruction
from skeletrack.structures import DetectionSequence
from skeletrack.synthetic import make_scene

KINDS = {"rotation": "deg", "translation": "cm"}
#: Separate random streams per error type, so that adding a level or a type changes no other draw.
STREAM = {"rotation": 1, "translation": 2}
BREAK_BELOW = 0.95
VARIANT_NAMES = ("default", "per-frame")
PAIR_FRAME_STEP = 5


# ----- perturbed calibration ---------------------------------------------------------------
def axis_angle_matrix(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    """(3, 3) rotation by ``angle_rad`` about the unit ``axis`` (Rodrigues)."""
    a = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    k = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + np.sin(angle_rad) * k + (1.0 - np.cos(angle_rad)) * (k @ k)


def rotate_camera(cam: Camera, axis: np.ndarray, angle_rad: float) -> Camera:
    """The camera turned about its own centre: ``R' = dR R``, ``t' = -R' c`` (intrinsics kept)."""
    R = axis_angle_matrix(axis, angle_rad) @ cam.R
    return cam.with_pose(R, -R @ cam.center)


def shift_camera(cam: Camera, offset_m: np.ndarray) -> Camera:
    """The camera with its centre moved by ``offset_m`` (3,), metres, ``R`` kept: ``t' = -R (c + u)``."""
    return cam.with_pose(cam.R, -cam.R @ (cam.center + np.asarray(offset_m, dtype=float)))


def unit_vectors(n: int, rng) -> np.ndarray:
    """(n, 3) directions uniform on the sphere."""
    v = rng.standard_normal((n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def perturbed_rig(rig: Rig, kind: str, magnitude: float, seed: int) -> Rig:
    """``rig`` with every camera rotated by ``magnitude`` degrees or shifted by ``magnitude`` cm."""
    if magnitude == 0:
        return rig
    dirs = unit_vectors(len(rig), np.random.default_rng([seed, STREAM[kind]]))
    if kind == "rotation":
        return Rig(rotate_camera(c, d, np.radians(magnitude)) for c, d in zip(rig, dirs))
    return Rig(shift_camera(c, d * magnitude / 100.0) for c, d in zip(rig, dirs))


def with_rig(detections: DetectionSequence, rig: Rig) -> DetectionSequence:
    """The same 2D detections handed over with another calibration of the same cameras."""
    return DetectionSequence.from_frames(rig, detections.skeleton, list(detections),
                                         source=f"{detections.source} (perturbed rig)", fps=detections.fps)


# ----- metrics beyond evaluate_scene ---------------------------------------------------------
def kabsch(P: np.ndarray, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The rotation R and translation t minimising ``sum |R p + t - q|^2`` over rows (no scale)."""
    mp, mq = P.mean(axis=0), Q.mean(axis=0)
    u, _, vt = np.linalg.svd((P - mp).T @ (Q - mq))
    d = np.sign(np.linalg.det(vt.T @ u.T))
    R = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return R, mq - R @ mp


def aligned_errors(rec, truth) -> dict:
    """Plain, scene-aligned and per-skeleton-aligned MPJPE (metres) over the matched skeletons.

    Skeletons are matched per frame as ``evaluate_scene`` does (Hungarian, 0.5 m gate); joints
    missing in either are left out; per-skeleton alignment needs three joints.
    """
    pred_f, true_f = rec.by_frame(), truth.by_frame()
    P, Q, shape = [], [], []
    for f in sorted(set(rec.frames) & set(truth.frames)):
        pred, true = pred_f.get(f, (None, None))[1], true_f.get(f, (None, None))[1]
        if pred is None or true is None or not len(pred) or not len(true):
            continue
        m = match_skeletons(pred, true, gate_m=MATCH_GATE_M)
        for k, p in zip(m.pred_index, m.true_index):
            ok = np.all(np.isfinite(pred[k]), axis=1) & np.all(np.isfinite(true[p]), axis=1)
            a, b = pred[k][ok], true[p][ok]
            P.append(a)
            Q.append(b)
            if len(a) >= 3:
                R, t = kabsch(a, b)
                shape.append(np.linalg.norm(a @ R.T + t - b, axis=1))
    if not P:
        return {"plain_m": float("nan"), "scene_aligned_m": float("nan"), "per_skeleton_m": float("nan")}
    P, Q = np.concatenate(P), np.concatenate(Q)
    R, t = kabsch(P, Q)
    return {"plain_m": float(np.linalg.norm(P - Q, axis=1).mean()),
            "scene_aligned_m": float(np.linalg.norm(P @ R.T + t - Q, axis=1).mean()),
            "per_skeleton_m": float(np.concatenate(shape).mean()) if shape else float("nan")}


def true_pair_costs(scene, truth, rig: Rig, params, step: int = PAIR_FRAME_STEP) -> np.ndarray:
    """Eq. 4 pose costs (metres, capped as the association caps them) of the true same-person pairs
    of 2D poses seen by different cameras, under ``rig``, every ``step``-th frame."""
    label = {(f, c, d): p for f, c, d, p in truth.assignments.tolist()}
    J = scene.skeleton.num_joints
    out = []
    for frame in list(scene.detections)[::step]:
        views = PoseViews.from_frame(rig, frame.poses, J, params.min_confidence)
        if len(views) < 2:
            continue
        i, k, _, cost, shared, _ = views.pair_summary(params.joint_cost_cap_m)
        li = np.array([label.get((frame.frame, c, d), -1) for c, d in zip(views.cam[i], views.det[i])])
        lk = np.array([label.get((frame.frame, c, d), -1) for c, d in zip(views.cam[k], views.det[k])])
        same = (li >= 0) & (li == lk) & (shared >= params.min_shared_joints)
        out.append(cost[same])
    return np.concatenate(out) if out else np.zeros(0)


# ----- the benchmark -------------------------------------------------------------------------
def variants(base) -> dict:
    rep = dataclasses.replace
    return {"default": base, "per-frame": rep(base, tracking=rep(base.tracking, enabled=False))}


def run_one(scene, truth, rig, config, with_identity: bool) -> dict:
    rec = reconstruct(with_rig(scene.detections, rig), config)
    rep = evaluate_scene(rec, truth)
    err = aligned_errors(rec, truth)
    total = rep.matched + rep.missed
    return {"mpjpe_mm": rep.mpjpe_m * 1e3, "scene_aligned_mm": err["scene_aligned_m"] * 1e3,
            "per_skeleton_mm": err["per_skeleton_m"] * 1e3, "f1": rep.association.f1,
            "precision": rep.association.precision, "recall": rep.association.recall,
            "idf1": rep.identity.idf1 if (with_identity and rep.identity is not None) else float("nan"),
            "switches": int(rep.identity.num_switches) if (with_identity and rep.identity is not None) else -1,
            "found_pct": 100.0 * rep.matched / max(total, 1),
            "fp_per_frame": rep.false_positives / max(rep.frames, 1),
            "reproj_px": float(rec.stats.get("reprojection_px", float("nan"))), "tracks": len(rec.tracks)}


def median_rows(rows: list[dict]) -> dict:
    keys = [k for k in rows[0] if k != "seed"]
    out = {k: float(np.median([r[k] for r in rows])) for k in keys}
    out["f1_min"] = float(min(r["f1"] for r in rows))
    out["idf1_min"] = float(min(r["idf1"] for r in rows))
    return out


def print_table(preset, kind, levels, res, variant_names, tau_m) -> None:
    unit = KINDS[kind]
    print(f"\n## {preset}: {kind} error ({unit}), median over seeds (min over seeds in brackets); MPJPE in mm")
    print(f"{'error':>6s} {'variant':10s} {'MPJPE':>7s} {'scene-al.':>9s} {'per-skel.':>9s} {'F1':>15s} "
          f"{'prec.':>6s} {'recall':>6s} {'IDF1':>15s} {'found %':>7s} {'FP/frame':>8s} {'reproj px':>9s} "
          f"{'pairs>=tau':>10s} {'pair cost mm':>12s}")
    for lev in levels:
        cell = res[lev]
        for name in variant_names:
            m = cell["variants"][name]["median"]
            idf1 = "-" if name == "per-frame" else f"{m['idf1']:.4f} ({m['idf1_min']:.3f})"
            print(f"{lev:6g} {name:10s} {m['mpjpe_mm']:7.1f} {m['scene_aligned_mm']:9.1f} {m['per_skeleton_mm']:9.1f} "
                  f"{m['f1']:.4f} ({m['f1_min']:.3f}) {m['precision']:6.3f} {m['recall']:6.3f} {idf1:>15s} {m['found_pct']:7.1f} {m['fp_per_frame']:8.2f} "
                  f"{m['reproj_px']:9.2f} {100 * cell['pairs_over_tau']:9.1f}% {1e3 * cell['pair_cost_median_m']:12.1f}")
    for name in variant_names:
        broken = [lev for lev in levels if lev > 0 and (
            res[lev]["variants"][name]["median"]["f1"] < BREAK_BELOW
            or (name != "per-frame" and res[lev]["variants"][name]["median"]["idf1"] < BREAK_BELOW))]
        where = f"first at {broken[0]:g} {unit}" if broken else f"not within {max(levels):g} {unit}"
        print(f"   {name}: median F1 or IDF1 under {BREAK_BELOW}: {where}")
    print(f"   (pairs>=tau: true same-person pose pairs whose pose cost is >= tau_m = {tau_m:g} m under the "
          f"perturbed rig; pair cost: their median)")


def run(args, base) -> dict:
    chosen = {name: cfg for name, cfg in variants(base).items() if name in args.variants}
    report = {"machine": machine(), "overrides": list(args.set), "seeds": args.seeds,
              "levels": {"rotation": [0.0] + list(args.rotations_deg), "translation": [0.0] + list(args.translations_cm)},
              "presets": {}}
    for preset in args.presets:
        frames = {"lab": args.lab_frames, "pitch": args.pitch_frames}.get(preset)
        kw = {"frames": frames} if frames else {}
        pres = report["presets"][preset] = {"frames": frames, "kinds": {}}
        cells: dict = {}  # (kind, level) -> per variant rows, pair costs
        for seed in range(args.seeds):
            scene = make_scene(preset, seed=seed, **kw)
            truth = truth_reconstruction(scene)
            pres.update(people=len(scene.person_ids), cameras=len(scene.rig), frames=len(scene.detections))
            todo = [("rotation", 0.0)] + [(k, float(v)) for k in KINDS for v in report["levels"][k] if v > 0]
            for kind, lev in todo:
                rig = perturbed_rig(scene.rig, kind, lev, seed)
                cell = cells.setdefault((kind, lev), {"rows": {n: [] for n in chosen}, "costs": []})
                cell["costs"].append(true_pair_costs(scene, truth, rig, base.association))
                for name, cfg in chosen.items():
                    row = {"seed": seed, **run_one(scene, truth, rig, cfg, with_identity=name != "per-frame")}
                    cell["rows"][name].append(row)
                    print(f"  [{preset} seed {seed}] {kind} {lev:g} {KINDS[kind]} {name}: MPJPE {row['mpjpe_mm']:.1f} mm, "
                          f"F1 {row['f1']:.4f}, IDF1 {row['idf1']:.4f}", file=sys.stderr, flush=True)
        cells[("translation", 0.0)] = cells[("rotation", 0.0)]  # the unperturbed rig, shared
        for kind in KINDS:
            levels = report["levels"][kind]
            if len(levels) < 2:
                continue
            res = {}
            for lev in levels:
                cell = cells[(kind, lev)]
                costs = np.concatenate(cell["costs"])
                res[lev] = {"variants": {n: {"seeds": rows, "median": median_rows(rows)} for n, rows in cell["rows"].items()},
                            "pairs_over_tau": float(np.mean(costs >= base.association.tau_m)) if len(costs) else float("nan"),
                            "pair_cost_median_m": float(np.median(costs)) if len(costs) else float("nan"),
                            "pairs": int(len(costs))}
            print_table(preset, kind, levels, res, list(chosen), base.association.tau_m)
            pres["kinds"][kind] = {"unit": KINDS[kind], "levels": levels,
                                   "cells": [dict(level=lev, **res[lev]) for lev in levels]}
    return report


# ----- the figure ----------------------------------------------------------------------------
def plot(report: dict, path: str, compare: dict | None = None, compare_label: str | None = None) -> None:
    """MPJPE, F1 and IDF1 against rotation and translation error, per preset (Agg, no pyplot).

    ``compare``: another saved run (e.g. with ``--set association.tau_m=...``) whose default-variant
    F1 and IDF1 are drawn as thin dash-dot lines, labelled ``compare_label``.
    """
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.ticker import FixedLocator, NullFormatter, NullLocator

    presets = list(report["presets"])
    colours = dict(zip(presets, ["tab:blue", "tab:orange", "tab:green", "tab:red"]))
    fig = Figure(figsize=(13, 8.2), layout="constrained")
    axes = fig.subplots(2, 3)

    def medians(rep, preset, kind):
        k = rep["presets"].get(preset, {}).get("kinds", {}).get(kind)
        if k is None:
            return None, None
        return k["levels"], {n: [c["variants"][n]["median"] for c in k["cells"]] for n in k["cells"][0]["variants"]}

    for row, kind in enumerate(KINDS):
        levels = None
        for preset in presets:
            levels, med = medians(report, preset, kind)
            if levels is None:
                continue
            x = np.arange(len(levels))  # evenly spaced: the levels roughly double
            c = colours[preset]
            for name, style in (("default", "-"), ("per-frame", "--")):
                if name not in med:
                    continue
                mp = np.array([m["mpjpe_mm"] for m in med[name]], dtype=float)
                axes[row, 0].plot(x, mp, style, color=c, marker="o")
                axes[row, 1].plot(x, [m["f1"] for m in med[name]], style, color=c, marker="o")
                if name == "default":
                    axes[row, 2].plot(x, [m["idf1"] for m in med[name]], style, color=c, marker="o")
                    axes[row, 0].plot(x, [m["per_skeleton_mm"] for m in med[name]], ":", color=c, marker="s",
                                      markersize=4)
                    gone = np.flatnonzero(~np.isfinite(mp))
                    if len(gone) and np.isfinite(mp).any():
                        last = np.flatnonzero(np.isfinite(mp))[-1]
                        axes[row, 0].annotate(f"{preset} from {levels[gone[0]]:g} {KINDS[kind]}:\nno skeleton within\n"
                                              f"{MATCH_GATE_M:g} m of the truth", xy=(x[last], mp[last]),
                                              xytext=(x[last] + 0.25, mp[last] * 0.55), fontsize=7.5, color=c,
                                              arrowprops=dict(arrowstyle="-", color=c, linewidth=0.6))
            if compare is not None:
                lv, cm = medians(compare, preset, kind)
                if lv is not None and "default" in cm:
                    xi = [levels.index(v) for v in lv if v in levels]
                    keep = [i for i, v in enumerate(lv) if v in levels]
                    for col, key in ((1, "f1"), (2, "idf1")):
                        axes[row, col].plot(xi, [cm["default"][i][key] for i in keep], "-.", color=c, linewidth=1.1,
                                            alpha=0.6, marker="^", markersize=4)
        unit = KINDS[kind]
        for col in range(3):
            ax = axes[row, col]
            ax.set_xticks(np.arange(len(levels)), [f"{v:g}" for v in levels])
            ax.set_xlabel(f"camera {kind} error, {unit}")
            ax.grid(True, alpha=0.3)
        ax = axes[row, 0]
        ax.set_yscale("log")
        ax.yaxis.set_major_locator(FixedLocator([10, 20, 50, 100, 200, 500]))
        ax.yaxis.set_major_formatter(lambda v, _: f"{v:g}")
        ax.yaxis.set_minor_locator(NullLocator())
        ax.yaxis.set_minor_formatter(NullFormatter())
        ax.set_ylim(8, 600)
        ax.set_ylabel("MPJPE, mm (log scale)")
        for col, name in ((1, "association F1 (pairs of 2D poses)"), (2, "IDF1 (tracking + refinement)")):
            axes[row, col].set_ylabel(name)
            axes[row, col].set_ylim(-0.03, 1.03)
            axes[row, col].axhline(BREAK_BELOW, color="grey", linewidth=0.8, linestyle=":")
    handles = [Line2D([], [], color=colours[p], marker="o", label=p) for p in presets]
    handles += [Line2D([], [], color="k", linestyle="-", label="tracking + refinement (default)"),
                Line2D([], [], color="k", linestyle="--", label="per frame (no tracking)"),
                Line2D([], [], color="k", linestyle=":", marker="s", markersize=4,
                       label="default, per-skeleton aligned (MPJPE panels)")]
    if compare is not None:
        handles.append(Line2D([], [], color="k", linestyle="-.", marker="^", markersize=4, alpha=0.6,
                              label=f"default, {compare_label or 'comparison run'} (F1, IDF1)"))
    handles.append(Line2D([], [], color="grey", linestyle=":", linewidth=0.8, label=f"F1 / IDF1 = {BREAK_BELOW:g} (breakdown criterion)"))
    fig.legend(handles=handles, loc="outside lower center", ncol=4, fontsize=8.5, frameon=False)
    seeds = report["seeds"]
    frames = ", ".join(f"{p} {report['presets'][p]['frames']} frames" for p in presets)
    fig.suptitle("skeletrack with a perturbed calibration: every camera rotated about a random axis (top) or moved in a "
                 f"random direction (bottom)\ndetections from the true cameras; median of {seeds} seeds; {frames}",
                 fontsize=10.5)
    fig.savefig(path, dpi=110)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--presets", nargs="+", default=["lab", "pitch"])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--lab-frames", type=int, default=150)
    ap.add_argument("--pitch-frames", type=int, default=60)
    ap.add_argument("--rotations-deg", type=float, nargs="*", default=[0.05, 0.1, 0.25, 0.5, 1.0, 2.0])
    ap.add_argument("--translations-cm", type=float, nargs="*", default=[1.0, 2.0, 5.0, 10.0])
    ap.add_argument("--variants", nargs="+", default=["default", "per-frame"], choices=VARIANT_NAMES)
    ap.add_argument("--plot", metavar="PNG", help="write the figure (e.g. docs/images/calibration_error.png)")
    ap.add_argument("--replot", metavar="JSON", help="only draw the figure of a saved --json run")
    ap.add_argument("--compare", metavar="JSON", help="with --replot: also draw this saved run's default F1 and IDF1")
    ap.add_argument("--compare-label", metavar="TEXT", help="legend label of --compare (default: its overrides)")
    ap.add_argument("--json", metavar="FILE")
    add_config_args(ap)
    args = ap.parse_args(argv)
    if args.replot:
        with open(args.replot) as fh:
            report = json.load(fh)
        compare = None
        if args.compare:
            with open(args.compare) as fh:
                compare = json.load(fh)
        label = args.compare_label or (" ".join(compare["overrides"]) if compare else None)
        plot(report, args.plot or "calibration_error.png", compare, label)
        return 0
    base = config_from_args(args)
    print(f"# {machine()}")
    if args.set:
        print(f"# overrides: {' '.join(args.set)}")
    t0 = time.perf_counter()
    report = run(args, base)
    print(f"\n# run took {(time.perf_counter() - t0) / 60:.1f} min")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(report, fh, indent=1)
    if args.plot:
        plot(report, args.plot)
    return 0


if __name__ == "__main__":
    sys.exit(main())
