"""Self-calibration and synchronisation from the people (issue 15's "Done when" list, criteria 1-7).

Every camera error is gauge-free: the estimated rig is first carried onto the true one by the
Umeyama similarity of the camera centres (``skeletrack.selfcal.align_rig``), then each camera's
rotation angle, centre distance and relative focal error are taken. MPJPE, association F1 and ID
switches come from ``reconstruct`` run with that aligned rig (``evaluate_scene``), beside the same
run with the true rig.

Criteria: 1 lab 3 deg / 15 cm; 2 lab 2 deg / 10 cm / 3 % focal; 3 pitch 1 deg / 50 cm; 4 lab out
of step by up to +-12 frames at 2 deg / 10 cm; 5 Shelf (needs DATA_DIR), the published calibration
moved by 2 deg / 10 cm, and the published calibration refined itself; 6 the breakdown curves
against rotation and translation error beside today's (the perturbed rig handed to reconstruct);
7 calibrate's time against reconstruct's (alternating runs, medians; 1-4 print single runs too).
``1s``-``4s``: criteria 1-4's scenes over ``--seed-count`` seeds, calibrate only (camera errors, and the
bundle adjustment's own gauge-free standard deviations of the centres and focal lengths; offsets):
one seed per cell hides how often a scene fails. ``1n``-``4n``: criteria 1-4's scene at ``--seed``
under ``--seed-count`` independent draws of the detector's noise (``noise_seed`` from ``--first-seed``;
people, cameras, occlusion and detector errors unchanged): each camera centre's RMS error over the
draws against the adjustment's std, i.e. whether that std is the spread of the errors (with
``--noise-mpjpe``, each draw also reconstructed with its refined rig, aligned, and its true one).
``6s-lab``, ``6s-pitch``: criterion 6's levels over ``--seed-count`` seeds (``--curve-frames``), calibrate only:
how many seeds hold at each level, and for each seed that does not, its camera errors, status,
held-out reprojection before and after, and notes (a silent failure is one whose reprojection fell).

Usage::

    python benchmarks/selfcal.py [DATA_DIR] [--only 1,2,3,4,5,6,7,1s,2s,3s,4s,1n,2n,3n,4n,6s-lab,6s-pitch] [--repeats 3] [--seed 0]
        [--seed-count 8] [--first-seed 0] [--seed-fix-intrinsics] [--noise-mpjpe] [--epipolar-iterations N] [--param NAME=VALUE]
        [--scene NAME=VALUE] [--numpy-ray-distance]
        [--json out.json]
        [--curve-presets lab,pitch] [--curve-frames lab=150,pitch=100] [--plot PNG]
    python benchmarks/selfcal.py --replot out.json --plot docs/images/selfcal_curves.png
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import sys
import time

import numpy as np

from _common import machine, read_shelf, shelf_root, source_state
from skeletrack.evaluation import evaluate_scene, evaluate_shelf
from skeletrack.pipeline import reconstruct
from skeletrack.project import truth_reconstruction
from skeletrack.selfcal import SelfCalParams, align_rig, calibrate, rig_errors, with_rig
from skeletrack.structures import Rig
from skeletrack.synthetic import make_scene, perturb_rig


def camera_errors(estimate, reference) -> dict:
    e = rig_errors(estimate, reference)
    return {"rot_max_deg": float(e["rotation_deg"].max()), "rot_mean_deg": float(e["rotation_deg"].mean()),
            "centre_max_cm": float(100 * e["centre_m"].max()), "centre_mean_cm": float(100 * e["centre_m"].mean()),
            "focal_max_pct": float(100 * e["focal"].max())}


def score(detections, rig, truth_rec) -> dict:
    t0 = time.perf_counter()
    rec = reconstruct(with_rig(detections, rig))
    seconds = time.perf_counter() - t0
    rep = evaluate_scene(rec, truth_rec)
    return {"mpjpe_mm": 1e3 * rep.mpjpe_m, "f1": rep.association.f1,
            "idf1": rep.identity.idf1 if rep.identity is not None else float("nan"),
            "switches": int(rep.identity.num_switches) if rep.identity is not None else -1,
            "reconstruct_s": seconds}


def line(label: str, cal, cams: dict, run: dict, ref: dict | None = None) -> str:
    s = (f"{label:42s} rot max {cams['rot_max_deg']:.3f} deg (mean {cams['rot_mean_deg']:.3f}), centre max "
         f"{cams['centre_max_cm']:.2f} cm (mean {cams['centre_mean_cm']:.2f}), focal max {cams['focal_max_pct']:.2f} %")
    if run:
        s += f" | MPJPE {run['mpjpe_mm']:.1f} mm, F1 {run['f1']:.4f}, IDF1 {run['idf1']:.4f}, switches {run['switches']}"
    if ref:
        s += f" (true rig: MPJPE {ref['mpjpe_mm']:.1f} mm, F1 {ref['f1']:.4f}, switches {ref['switches']})"
    if cal is not None:
        s += f" | calibrate {cal.timings['total']:.1f} s, {cal.rounds} rounds, status {cal.status}"
    return s


def synthetic_case(name: str, preset: str, seed: int, frames: int, rot: float, trans: float, focal: float,
                   offsets: int, fix: bool, params: SelfCalParams = SelfCalParams()) -> dict:
    scene = make_scene(preset, seed=seed, frames=frames, rotation_error_deg=rot, translation_error_m=trans,
                       focal_error=focal, time_offset_max_frames=offsets)
    truth = scene.truth
    result = calibrate(scene.detections, params, sync=offsets > 0, fix_intrinsics=fix)
    aligned = align_rig(result.rig, truth.rig)
    out = {"case": name, "preset": preset, "frames": frames, "seed": seed, "fix_intrinsics": fix,
           "given": camera_errors(scene.rig, truth.rig), "refined": camera_errors(result.rig, truth.rig),
           "calibrate_s": result.timings["total"], "rounds": result.rounds, "status": result.status,
           "notes": list(result.notes)}
    if offsets:
        est = result.time_offsets_frames
        out["offsets_true"] = truth.time_offsets_frames.tolist()
        out["offsets_est"] = np.round(est, 3).tolist()
        out["offsets_exact"] = bool(np.array_equal(np.rint(est), truth.time_offsets_frames))
        out["offsets_subframe_err_max"] = float(np.abs(est - truth.time_offsets_frames).max())
        # The product's path: the rig carries the offsets (as skeletrack calibrate --sync writes
        # them), reconstruct applies them, evaluate_scene moves the truth's 2D poses alike.
        true_rig = Rig(dataclasses.replace(c, time_offset_frames=float(d))
                       for c, d in zip(truth.rig, truth.time_offsets_frames))
        truth_rec = truth_recon(scene)
        out["true_rig"] = score(scene.detections, true_rig, truth_rec)  # synchronised, true calibration
        out["given_rig"] = score(scene.detections, scene.rig, truth_rec)  # today: unsynchronised, wrong rig
        out["self"] = score(scene.detections, aligned, truth_rec)  # aligned keeps the estimated offsets
    else:
        truth_rec = truth_recon(scene)
        out["true_rig"] = score(scene.detections, truth.rig, truth_rec)
        out["given_rig"] = score(scene.detections, scene.rig, truth_rec)
        out["self"] = score(scene.detections, aligned, truth_rec)
    print(f"\n## criterion {name}: {preset}, {frames} frames, seed {seed}, every camera {rot:g} deg / {100 * trans:g} cm"
          + (f" / {100 * focal:g} % focal" if focal else "") + (f", offsets up to +-{offsets}" if offsets else "")
          + (", --fix-intrinsics" if fix else ", focal free"))
    print(line("given rig (today)", None, out["given"], out["given_rig"]))
    print(line("self-calibrated, aligned", result, out["refined"], out["self"], out["true_rig"]))
    if offsets:
        print(f"offsets: true {out['offsets_true']}, estimated {out['offsets_est']} -> whole frames exact: "
              f"{out['offsets_exact']} (sub-frame error max {out['offsets_subframe_err_max']:.2f})")
    for n in result.notes:
        print(f"note: {n}")
    print(f"time: calibrate {out['calibrate_s']:.1f} s, reconstruct {out['true_rig']['reconstruct_s']:.1f} s")
    sys.stdout.flush()
    return out


SEED_CASES = {  # criterion -> (preset, frames, deg, metres, focal, offsets)
    "1": ("lab", 300, 3.0, 0.15, 0.0, 0), "2": ("lab", 300, 2.0, 0.10, 0.03, 0),
    "3": ("pitch", 250, 1.0, 0.50, 0.0, 0), "4": ("lab", 300, 2.0, 0.10, 0.0, 12)}


BOUNDS = {"1": (0.1, 1.0, None), "2": (0.15, 1.5, 0.5), "3": (0.05, 10.0, None), "4": (0.1, 1.0, None)}
"""Criterion -> the cameras' bounds: rotation deg, centre cm, focal % (None: not bounded)."""

MPJPE_BOUNDS = {"1": (1.1, 0.5), "2": (1.15, 0.5), "3": (1.15, 1.0), "4": (1.1, 0.5)}
"""Criterion -> its MPJPE bound: (factor, mm) on the true (synchronised) rig's MPJPE."""


def _case_title(crit: str, fix: bool) -> str:
    preset, frames, rot, trans, focal, offsets = SEED_CASES[crit]
    return (f"{preset}, {frames} frames, {rot:g} deg / {100 * trans:g} cm" + (f" / {100 * focal:g} % focal" if focal else "")
            + (f", offsets up to +-{offsets}" if offsets else "") + (", --fix-intrinsics" if fix else ", focal free")
            + "; calibrate only")


def _calibrate_row(crit: str, scene, params: SelfCalParams, fix: bool, mpjpe: bool = False) -> tuple[dict, str]:
    """Calibrate criterion ``crit``'s ``scene``: the row of camera errors (with the per-camera
    centre errors and stds), and its line of text (without the leading label). With ``mpjpe``,
    also reconstruct with the refined rig (aligned) and with the true one, as the criterion rows
    do, and score both."""
    offsets = SEED_CASES[crit][5]
    t0 = time.perf_counter()
    result = calibrate(scene.detections, params, sync=offsets > 0, fix_intrinsics=fix)
    row = {"fix_intrinsics": fix, **camera_errors(result.rig, scene.truth.rig), "calibrate_s": time.perf_counter() - t0,
           "rounds": result.rounds, "notes": list(result.notes)}
    # The adjustment's own gauge-free standard deviations (major axis of each centre's covariance):
    # how well the data determines what the errors measure.
    std_c = np.array([c.std_centre_m for c in result.cameras])
    std_f = np.array([c.std_focal for c in result.cameras])
    row.update(std_centre_max_cm=100 * float(np.nanmax(std_c)),
               std_focal_max_pct=100 * float(np.nanmax(std_f)) if np.isfinite(std_f).any() else None,
               centre_cm=(100 * rig_errors(result.rig, scene.truth.rig)["centre_m"]).tolist(),
               std_centre_cm=(100 * std_c).tolist())
    text = (f"rot max {row['rot_max_deg']:.3f} deg, centre max {row['centre_max_cm']:.2f} cm, "
            f"focal max {row['focal_max_pct']:.2f} % (adjustment's std: centre max {row['std_centre_max_cm']:.2f} cm"
            + (f", focal max {row['std_focal_max_pct']:.2f} %)" if row["std_focal_max_pct"] is not None else ")"))
    if offsets:
        est, true = result.time_offsets_frames, scene.truth.time_offsets_frames
        row.update(true=true.tolist(), estimated=np.round(est, 3).tolist(),
                   exact=bool(np.array_equal(np.rint(est), true)),
                   whole_frames_off_max=int(np.abs(np.rint(est) - true).max()),
                   subframe_err_max=float(np.abs(est - true).max()))
        text += (f"; offsets true {[int(v) for v in true]}, estimated {np.round(est, 2).tolist()} -> "
                 f"{'exact' if row['exact'] else 'WRONG by up to %d frames' % row['whole_frames_off_max']}, "
                 f"error max {row['subframe_err_max']:.2f} frame")
    if mpjpe:
        truth_rec = truth_recon(scene)
        true_rig = Rig(dataclasses.replace(c, time_offset_frames=float(d))
                       for c, d in zip(scene.truth.rig, scene.truth.time_offsets_frames))
        row["true_rig"] = score(scene.detections, true_rig, truth_rec)
        row["self"] = score(scene.detections, align_rig(result.rig, scene.truth.rig), truth_rec)
        factor, plus = MPJPE_BOUNDS[crit]
        row["mpjpe_bound_mm"] = factor * row["true_rig"]["mpjpe_mm"] + plus
        text += (f"; MPJPE {row['self']['mpjpe_mm']:.2f} mm (true rig {row['true_rig']['mpjpe_mm']:.2f}, bound "
                 f"{row['mpjpe_bound_mm']:.2f}), switches {row['self']['switches']}")
    text += (f"; calibrate {row['calibrate_s']:.1f} s, {row['rounds']} rounds"
             + (f"; notes: {'; '.join(row['notes'])}" if row["notes"] else ""))
    return row, text


def _scene(crit: str, seed: int, **overrides):
    """Criterion ``crit``'s scene at ``seed``; ``overrides`` (``--scene``) may change any
    ``make_scene`` parameter, the criterion's own errors too (e.g. ``focal_error=0.005``)."""
    preset, frames, rot, trans, focal, offsets = SEED_CASES[crit]
    kw = dict(frames=frames, rotation_error_deg=rot, translation_error_m=trans, focal_error=focal,
              time_offset_max_frames=offsets)
    return make_scene(preset, seed=seed, **{**kw, **overrides})


def _meets(crit: str, row: dict) -> bool:
    rot, cm, focal = BOUNDS[crit]
    return row["rot_max_deg"] <= rot and row["centre_max_cm"] <= cm and (focal is None or row["focal_max_pct"] <= focal)


def seed_table(crit: str, count: int, fix: bool = False, params: SelfCalParams = SelfCalParams(),
               first: int = 0, scene_overrides: dict | None = None) -> dict:
    """Criterion ``crit``'s scene at seeds first..first+count-1, calibrate only (focal free, the default, or
    ``fix``): the camera errors, and the offsets for criterion 4. ``scene_overrides``: more
    ``make_scene`` parameters (the detector's, e.g. ``swap_rate=0``)."""
    offsets = SEED_CASES[crit][5]
    print(f"\n## criterion {crit} over seeds {first}..{first + count - 1}: {_case_title(crit, fix)}")
    rows = []
    for seed in range(first, first + count):
        row, text = _calibrate_row(crit, _scene(crit, seed, **(scene_overrides or {})), params, fix)
        row = {"seed": seed, **row}
        print(f"seed {seed}: {text}", flush=True)
        rows.append(row)
    summary = (f"rotation max over seeds {max(r['rot_max_deg'] for r in rows):.3f} deg, centre max "
               f"{max(r['centre_max_cm'] for r in rows):.2f} cm, focal max {max(r['focal_max_pct'] for r in rows):.2f} %")
    if offsets:
        summary += f"; offsets exact in whole frames for {sum(r['exact'] for r in rows)} of {count}"
    print(summary)
    return {"case": f"{crit}s", "rows": rows}


def noise_table(crit: str, count: int, seed: int, fix: bool = False, params: SelfCalParams = SelfCalParams(),
                first: int = 0, scene_overrides: dict | None = None, mpjpe: bool = False) -> dict:
    """Criterion ``crit``'s scene at ``seed`` under ``count`` independent draws of its detector noise
    (``noise_seed`` first..first+count-1; people, cameras, occlusion and detector errors unchanged):
    whether the adjustment's gauge-free std of each camera centre is the spread of its errors (their
    RMS over the draws), and how many draws meet the criterion's bounds. With ``mpjpe``, each draw is also
    reconstructed with its refined and its true rig (the criterion's MPJPE bound, over the draws)."""
    print(f"\n## criterion {crit}, seed {seed}, under noise draws {first}..{first + count - 1}: {_case_title(crit, fix)}")
    rows = []
    for draw in range(first, first + count):
        row, text = _calibrate_row(crit, _scene(crit, seed, noise_seed=draw, **(scene_overrides or {})), params, fix,
                                   mpjpe)
        row = {"seed": seed, "noise_seed": draw, **row}
        print(f"noise draw {draw}: {text}; centres {np.round(row['centre_cm'], 2).tolist()} cm, "
              f"std {np.round(row['std_centre_cm'], 2).tolist()} cm", flush=True)
        rows.append(row)
    err = np.array([r["centre_cm"] for r in rows])
    std = np.array([r["std_centre_cm"] for r in rows])
    rms, mean_std = np.sqrt(np.mean(err ** 2, axis=0)), np.mean(std, axis=0)
    meets = sum(_meets(crit, r) for r in rows)
    print(f"per camera over the draws: centre error RMS {np.round(rms, 2).tolist()} cm against the adjustment's "
          f"std {np.round(mean_std, 2).tolist()} cm (mean; ratio {np.round(rms / mean_std, 2).tolist()}); "
          f"within the criterion's bounds: {meets} of {count} draws")
    out = {"case": f"{crit}n", "rows": rows, "centre_rms_cm": rms.tolist(), "std_centre_mean_cm": mean_std.tolist(),
           "meets": meets}
    if mpjpe:
        got = np.array([r["self"]["mpjpe_mm"] for r in rows])
        true = np.array([r["true_rig"]["mpjpe_mm"] for r in rows])
        within = np.array([r["self"]["mpjpe_mm"] <= r["mpjpe_bound_mm"] for r in rows])
        both = int(sum(w and _meets(crit, r) for w, r in zip(within, rows)))
        print(f"MPJPE over the draws: mean {got.mean():.2f} mm against the true rig's {true.mean():.2f} mm (ratio "
              f"{np.mean(got / true):.3f}, worst {np.max(got / true):.3f}); within the MPJPE bound: {int(within.sum())} "
              f"of {count} draws, within it and the cameras' bounds: {both}")
        out.update(mpjpe_mean_mm=float(got.mean()), true_mpjpe_mean_mm=float(true.mean()),
                   mpjpe_within=int(within.sum()), meets_all=both)
    return out


def _scene_param(text: str) -> tuple[str, object]:
    """``NAME=VALUE`` of a ``make_scene`` parameter: true/false, a whole number or a float
    (make_scene itself rejects unknown names, with a suggestion)."""
    name, _, value = text.partition("=")
    if not name or not value:
        raise SystemExit(f"--scene {text!r}: expected NAME=VALUE")
    if value.lower() in ("true", "false"):
        return name, value.lower() == "true"
    try:
        return name, int(value)
    except ValueError:
        try:
            return name, float(value)
        except ValueError:
            raise SystemExit(f"--scene {text!r}: VALUE must be a number or true/false") from None


def _param(text: str) -> tuple[str, object]:
    """``NAME=VALUE`` of a SelfCalParams field, VALUE parsed as the field's type."""
    name, _, value = text.partition("=")
    kinds = {f.name: type(getattr(SelfCalParams(), f.name)) for f in dataclasses.fields(SelfCalParams)}
    if name not in kinds or not value:
        raise SystemExit(f"--param {text!r}: expected NAME=VALUE with NAME one of {', '.join(sorted(kinds))}")
    return name, kinds[name](value)


def truth_recon(scene):
    return truth_reconstruction(scene)


def shelf_case(data_dir, seed: int, params: SelfCalParams = SelfCalParams()) -> dict:
    seq = read_shelf(data_dir)
    gt = shelf_root(data_dir) / "gt.txt"
    published = seq.rig

    def pcp(rig):
        rep = evaluate_shelf(reconstruct(with_rig(seq, rig)), gt)
        return float(rep.pcp.headline_average_total_pct), [round(float(v), 2) for v in rep.pcp.headline_average_pct]

    out = {"case": "5", "preset": "shelf", "variants": {}}
    moved = perturb_rig(published, 2.0, 0.10, 0.0, np.random.default_rng([seed, 15]))
    out["pcp_published"], out["pcp_published_actors"] = pcp(published)
    out["pcp_moved"], _ = pcp(moved)
    out["moved"] = camera_errors(moved, published)
    print("\n## criterion 5: Shelf, real OpenPose detections (4D Association's), frames 0..300")
    print(f"published calibration: PCP {out['pcp_published']:.2f} {out['pcp_published_actors']}")
    print(line("moved 2 deg / 10 cm (today)", None, out["moved"], {}) + f" | PCP {out['pcp_moved']:.2f}")
    for fix in (False, True):
        v = out["variants"]["fix_intrinsics" if fix else "focal_free"] = {}
        res = calibrate(with_rig(seq, moved), params, fix_intrinsics=fix)
        v["refined"] = camera_errors(res.rig, published)
        v["pcp_refined"], v["pcp_refined_actors"] = pcp(align_rig(res.rig, published))
        v["calibrate_s"], v["status"] = res.timings["total"], res.status
        own = calibrate(seq, params, fix_intrinsics=fix)
        v["published_refined"] = camera_errors(own.rig, published)
        v["pcp_published_refined"], _ = pcp(align_rig(own.rig, published))
        v["moved_vs_own"] = camera_errors(res.rig, own.rig)
        v["reproj_published_px"], v["reproj_own_px"] = own.reproj_before_px, own.reproj_after_px
        tag = "--fix-intrinsics" if fix else "focal free"
        print(line(f"self-calibrated from the moved one, {tag}", res, v["refined"], {})
              + f" | PCP {v['pcp_refined']:.2f} {v['pcp_refined_actors']} (carried into the published frame)")
        print(line(f"published refined itself, {tag}", own, v["published_refined"], {})
              + f" | PCP {v['pcp_published_refined']:.2f}; held-out reprojection {own.reproj_before_px:.2f} -> "
              f"{own.reproj_after_px:.2f} px")
        print(line("  the two refined rigs against each other", None, v["moved_vs_own"], {}))
        # How far the published calibration is from the rig the detections determine, against how
        # well they determine it (the adjustment's gauge-free standard deviations).
        own_e = rig_errors(own.rig, published)
        v["published_refined_cameras"] = [
            {"camera": c.name, "rot_deg": float(own_e["rotation_deg"][i]), "std_rot_deg": c.std_rotation_deg,
             "centre_cm": 100 * float(own_e["centre_m"][i]), "std_centre_cm": 100 * c.std_centre_m}
            for i, c in enumerate(own.cameras)]
        print("  published refined itself, per camera: " + "; ".join(
            f"{c['camera']} {c['rot_deg']:.3f} deg (std {c['std_rot_deg']:.3f}), {c['centre_cm']:.2f} cm "
            f"(std {c['std_centre_cm']:.2f})" for c in v["published_refined_cameras"]))
        print(res.format())
    sys.stdout.flush()
    return out


CURVE_LEVELS = {"lab": {"rotation": [0.5, 1.0, 2.0, 3.0, 5.0, 8.0, 12.0], "translation": [0.05, 0.1, 0.2, 0.5, 1.0, 2.0]},
                "pitch": {"rotation": [0.1, 0.25, 0.5, 1.0, 2.0], "translation": [0.1, 0.5, 1.0]}}


def curves(preset: str, frames: int, seed: int, params: SelfCalParams = SelfCalParams()) -> dict:
    levels = CURVE_LEVELS[preset]
    out = {"preset": preset, "frames": frames, "rows": []}
    print(f"\n## criterion 6: breakdown curves, {preset}, {frames} frames, seed {seed} (today = the perturbed rig "
          "handed to reconstruct; self = calibrate, then reconstruct with its rig aligned)")
    print(f"{'error':>14s} {'today MPJPE':>11s} {'F1':>7s} {'IDF1':>7s} | {'self MPJPE':>10s} {'F1':>7s} {'IDF1':>7s} "
          f"{'rot max':>8s} {'cm max':>7s} {'s':>5s}")
    for kind, values in levels.items():
        for v in values:
            kw = {"rotation_error_deg": v} if kind == "rotation" else {"translation_error_m": v}
            scene = make_scene(preset, seed=seed, frames=frames, **kw)
            truth_rec = truth_recon(scene)
            today = score(scene.detections, scene.rig, truth_rec)
            try:
                res = calibrate(scene.detections, params)
                aligned = align_rig(res.rig, scene.truth.rig)
                mine, cams, secs = score(scene.detections, aligned, truth_rec), camera_errors(res.rig, scene.truth.rig), \
                    res.timings["total"]
            except Exception as exc:  # a failure is a point of the curve, not the end of the run
                mine, cams, secs = {"mpjpe_mm": float("nan"), "f1": float("nan"), "idf1": float("nan")}, \
                    {"rot_max_deg": float("nan"), "centre_max_cm": float("nan")}, float("nan")
                print(f"   calibrate failed: {exc}")
            label = f"{v:g} deg" if kind == "rotation" else f"{100 * v:g} cm"
            print(f"{label:>14s} {today['mpjpe_mm']:11.1f} {today['f1']:7.4f} {today['idf1']:7.4f} | "
                  f"{mine['mpjpe_mm']:10.1f} {mine['f1']:7.4f} {mine['idf1']:7.4f} {cams['rot_max_deg']:8.3f} "
                  f"{cams['centre_max_cm']:7.2f} {secs:5.1f}")
            sys.stdout.flush()
            out["rows"].append({"kind": kind, "level": v, "today": today, "self": mine, "cameras": cams, "seconds": secs})
    return out


BREAKDOWN_LEVELS = {"lab": {"rotation": [2.0, 3.0, 5.0, 8.0, 12.0], "translation": [0.2, 0.5, 1.0, 2.0]},
                    "pitch": {"rotation": [0.5, 1.0, 2.0], "translation": [0.5, 1.0]}}
HOLDS = (0.5, 5.0)
"""A breakdown-table run holds when every camera ends within this rotation (deg) and centre (cm)."""


def breakdown_table(preset: str, frames: int, count: int, first: int = 0, params: SelfCalParams = SelfCalParams(),
                    scene_overrides: dict | None = None) -> dict:
    """Criterion 6's levels over seeds first..first+count-1, calibrate only: per level the worst
    camera's rotation and centre error of each seed, and how many seeds hold (``HOLDS``). The
    curves are one seed's; this says how often a level fails."""
    print(f"\n## criterion 6 over seeds {first}..{first + count - 1}: {preset}, {frames} frames, calibrate only; "
          f"holds = every camera within {HOLDS[0]:g} deg / {HOLDS[1]:g} cm")
    out = {"case": f"6s-{preset}", "frames": frames, "rows": []}
    for kind, values in BREAKDOWN_LEVELS[preset].items():
        for v in values:
            kw = {"rotation_error_deg": v} if kind == "rotation" else {"translation_error_m": v}
            cells = []
            for seed in range(first, first + count):
                scene = make_scene(preset, seed=seed, frames=frames, **kw, **(scene_overrides or {}))
                try:
                    res = calibrate(scene.detections, params)
                    cells.append({"seed": seed, **camera_errors(res.rig, scene.truth.rig), "status": res.status,
                                  "reproj_before_px": res.reproj_before_px, "reproj_after_px": res.reproj_after_px,
                                  "notes": list(res.notes)})
                except Exception as exc:  # a failure is a cell of the table, not the end of the run
                    cells.append({"seed": seed, "rot_max_deg": float("nan"), "centre_max_cm": float("nan"),
                                  "status": f"failed: {exc}", "notes": []})
            holds = [c for c in cells if c["rot_max_deg"] <= HOLDS[0] and c["centre_max_cm"] <= HOLDS[1]]
            label = f"{v:g} deg" if kind == "rotation" else f"{100 * v:g} cm"
            print(f"{label:>8s}: holds for {len(holds)} of {count}; rot max per seed "
                  f"{[round(c['rot_max_deg'], 2) for c in cells]} deg", flush=True)
            for c in cells:
                if c in holds or "reproj_after_px" not in c:
                    continue
                print(f"          seed {c['seed']}: {c['rot_max_deg']:.2f} deg, {c['centre_max_cm']:.1f} cm, focal "
                      f"{c['focal_max_pct']:.1f} %; {c['status']}, held-out reprojection {c['reproj_before_px']:.1f} -> "
                      f"{c['reproj_after_px']:.1f} px" + (f"; notes: {'; '.join(c['notes'])}" if c["notes"] else ""))
            out["rows"].append({"kind": kind, "level": v, "cells": cells, "holds": len(holds)})
    return out


def plot(curve_sets: list, path: str) -> None:
    """F1, IDF1 and MPJPE against rotation (top) and translation (bottom) error, today's rig against
    the self-calibrated one, per preset (Agg backend, no pyplot)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(13, 7.5), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 3)
    colours = {"lab": "tab:blue", "pitch": "tab:orange"}
    for r, kind in enumerate(("rotation", "translation")):
        for k, (metric, label) in enumerate((("f1", "association F1"), ("idf1", "IDF1"), ("mpjpe_mm", "MPJPE (mm)"))):
            ax = axes[r, k]
            for cs in curve_sets:
                rows = [x for x in cs["rows"] if x["kind"] == kind]
                xs = [x["level"] * (100 if kind == "translation" else 1) for x in rows]
                for which, style in (("today", "--"), ("self", "-")):
                    ax.plot(xs, [x[which][metric] for x in rows], style, marker="o", markersize=3,
                            color=colours.get(cs["preset"], "k"), label=f"{cs['preset']}, {which}")
            ax.set_xscale("log")
            ax.set_xlabel("rotation error (deg)" if kind == "rotation" else "translation error (cm)")
            ax.set_ylabel(label)
            if metric == "mpjpe_mm":
                ax.set_yscale("log")
            else:
                ax.set_ylim(-0.02, 1.02)
                ax.axhline(0.95, color="grey", linestyle=":", linewidth=0.8)
            ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    fig.suptitle("Perturbed calibration: today's rig (dashed) against skeletrack.selfcal.calibrate's (solid, aligned "
                 "to the truth); every camera off by the same amount, seed 0", fontsize=10.5)
    fig.savefig(path, dpi=110)


def timing(seed: int, repeats: int, params: SelfCalParams = SelfCalParams()) -> dict:
    """Criterion 7 on its own: calibrate and reconstruct on the same input, alternately, the median of
    ``repeats`` runs each (lab 300 frames, 3 deg / 15 cm; pitch 250 frames, 1 deg / 50 cm)."""
    out = {}
    print(f"\n## criterion 7: calibrate against reconstruct on the same input, median of {repeats} alternating runs")
    for preset, frames, rot, trans in (("lab", 300, 3.0, 0.15), ("pitch", 250, 1.0, 0.5)):
        scene = make_scene(preset, seed=seed, frames=frames, rotation_error_deg=rot, translation_error_m=trans)
        reconstruct(scene.detections.select(scene.detections.frames[:5]))  # compiled kernels, warm
        cal, rec = [], []
        for _ in range(repeats):
            t0 = time.perf_counter()
            calibrate(scene.detections, params)
            cal.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            reconstruct(scene.detections)
            rec.append(time.perf_counter() - t0)
        out[preset] = {"calibrate_s": float(np.median(cal)), "reconstruct_s": float(np.median(rec)),
                       "calibrate_runs": cal, "reconstruct_runs": rec}
        print(f"{preset}: calibrate {np.median(cal):.1f} s {np.round(cal, 1).tolist()}, reconstruct "
              f"{np.median(rec):.1f} s {np.round(rec, 1).tolist()}: ratio {np.median(cal) / np.median(rec):.1f}")
        sys.stdout.flush()
    return out


def numpy_ray_distance(o1, d1, o2, d2):
    """Eq. 1 (half-line rays) in NumPy, as skeletrack computed it before its compiled kernels
    (commit 4c05007): the same distances to about 1e-15 m. ``--numpy-ray-distance`` puts it in the
    self-calibration's tracklet costs, to see how much a rounding difference moves a run."""
    def dot(a, b):
        return np.einsum("...i,...i->...", a, b)

    w0 = o1 - o2
    b, d, e = dot(d1, d2), dot(d1, w0), dot(d2, w0)
    denom = 1.0 - b * b
    parallel = denom < 1e-12
    with np.errstate(invalid="ignore", divide="ignore"):
        inv = 1.0 / np.where(parallel, 1.0, denom)
        s = np.where(parallel, 0.0, (b * e - d) * inv)
        t = np.where(parallel, e, (e - b * d) * inv)
    inside = (s >= 0) & (t >= 0)
    r = w0 + s[..., None] * d1 - t[..., None] * d2
    free = np.sqrt(dot(r, r))
    if np.all(inside | np.isnan(b)):
        return free
    r = w0 - np.maximum(e, 0.0)[..., None] * d2
    at_s0 = dot(r, r)
    r = w0 + np.maximum(-d, 0.0)[..., None] * d1
    at_t0 = dot(r, r)
    return np.where(inside, free, np.sqrt(np.minimum(at_s0, at_t0)))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("data_dir", nargs="?", help="the shared data folder (for Shelf, criterion 5)")
    ap.add_argument("--only", default="1,2,3,4,5,6,7", help="criteria, comma-separated (1s, 2s, 3s, 4s: that "
                    "criterion's scene over --seed-count seeds, calibrate only; 1n-4n: at --seed over --seed-count "
                    "noise draws; 6s-lab, 6s-pitch: criterion 6's levels over --seed-count seeds; none in the default)")
    ap.add_argument("--seed-count", type=int, default=8)
    ap.add_argument("--first-seed", type=int, default=0, help="the seed tables start at this seed (the noise tables at this noise_seed)")
    ap.add_argument("--seed-fix-intrinsics", action="store_true", help="the seed and noise tables with fix_intrinsics=True")
    ap.add_argument("--noise-mpjpe", action="store_true",
                    help="the noise tables also reconstruct each draw with its refined and its true rig (MPJPE)")
    ap.add_argument("--epipolar-iterations", type=int, default=SelfCalParams().epipolar_iterations,
                    help="every calibrate of the run with SelfCalParams.epipolar_iterations = N (RANSAC's cap per essential matrix)")
    ap.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                    help="every calibrate of the run with this SelfCalParams field changed (repeatable), e.g. ba_person_frames=1200")
    ap.add_argument("--scene", action="append", default=[], metavar="NAME=VALUE",
                    help="the seed and noise tables' scenes with this make_scene parameter (repeatable; a number or "
                         "true/false), e.g. swap_rate=0 or occlusion=false")
    ap.add_argument("--numpy-ray-distance", action="store_true",
                    help="the tracklet costs with the NumPy Eq. 1 of commit 4c05007 (differs by ~1e-15 m)")
    ap.add_argument("--repeats", type=int, default=3, help="runs of each for criterion 7")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--curve-presets", default="lab", help="comma-separated: lab, pitch")
    ap.add_argument("--curve-frames", default="lab=150,pitch=100")
    ap.add_argument("--json", metavar="FILE")
    ap.add_argument("--plot", metavar="PNG", help="draw the curves of criterion 6")
    ap.add_argument("--replot", metavar="JSON", help="only draw --plot from a saved --json run")
    args = ap.parse_args(argv)
    if args.replot:
        with open(args.replot) as fh:
            plot(json.load(fh)["curves"], args.plot or "selfcal_curves.png")
        return 0
    logging.basicConfig(level=logging.WARNING)
    only = set(args.only.split(","))
    if args.numpy_ray_distance:
        import skeletrack.selfcal.matching as matching

        matching.ray_ray_distance = numpy_ray_distance
    print(f"# {machine()}; {source_state()}" + ("; NumPy ray distance in the tracklet costs" if args.numpy_ray_distance else ""))
    t0 = time.perf_counter()
    report = {"machine": machine(), "source": source_state(), "cases": []}
    s = args.seed
    calib_params = dataclasses.replace(SelfCalParams(epipolar_iterations=args.epipolar_iterations),
                                       **dict(_param(a) for a in args.param))
    if args.param:
        print(f"# every calibrate with {', '.join(args.param)}")
    scene_overrides = dict(_scene_param(a) for a in args.scene)
    if scene_overrides:
        print(f"# seed tables' scenes with {', '.join(args.scene)}")
    if "1" in only:
        report["cases"].append(synthetic_case("1", "lab", s, 300, 3.0, 0.15, 0.0, 0, fix=False, params=calib_params))
        report["cases"].append(synthetic_case("1", "lab", s, 300, 3.0, 0.15, 0.0, 0, fix=True, params=calib_params))
    if "2" in only:
        report["cases"].append(synthetic_case("2", "lab", s, 300, 2.0, 0.10, 0.03, 0, fix=False, params=calib_params))
    if "4" in only:
        report["cases"].append(synthetic_case("4", "lab", s, 300, 2.0, 0.10, 0.0, 12, fix=False, params=calib_params))
        report["cases"].append(synthetic_case("4", "lab", s, 300, 2.0, 0.10, 0.0, 12, fix=True, params=calib_params))
    for crit in "1234":
        if f"{crit}s" in only:
            report["cases"].append(seed_table(crit, args.seed_count, args.seed_fix_intrinsics, calib_params,
                                              args.first_seed, scene_overrides))
        if f"{crit}n" in only:
            report["cases"].append(noise_table(crit, args.seed_count, s, args.seed_fix_intrinsics, calib_params,
                                               args.first_seed, scene_overrides, args.noise_mpjpe))
    if "3" in only:
        report["cases"].append(synthetic_case("3", "pitch", s, 250, 1.0, 0.50, 0.0, 0, fix=False, params=calib_params))
    if "5" in only:
        if args.data_dir and shelf_root(args.data_dir).is_dir():
            report["cases"].append(shelf_case(args.data_dir, s, calib_params))
        else:
            print("\n## criterion 5: skipped (no DATA_DIR with shelf/4da)")
    for preset in ("lab", "pitch"):
        if f"6s-{preset}" in only:
            nframes = dict(item.split("=") for item in args.curve_frames.split(","))
            report["cases"].append(breakdown_table(preset, int(nframes[preset]), args.seed_count, args.first_seed,
                                                   calib_params, scene_overrides))
    if "7" in only:
        report["timing"] = timing(s, args.repeats, calib_params)
    if "6" in only:
        nframes = dict(item.split("=") for item in args.curve_frames.split(","))
        report["curves"] = [curves(p, int(nframes[p]), s, calib_params) for p in args.curve_presets.split(",")]
    print(f"\n# run took {(time.perf_counter() - t0) / 60:.1f} min")
    if args.plot and "curves" in report:
        plot(report["curves"], args.plot)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(report, fh, indent=1, default=float)
    return 0


if __name__ == "__main__":
    sys.exit(main())
