"""Self-calibration against its own floor and a peer's: the bundle adjustment handed the true association.

Issue 15's criteria 1 and 2 bound every lab camera's centre at 1 and 1.5 cm with the focal lengths
free. Are those bounds within what the recording holds? Per seed of a criterion's scene (the lab,
300 frames, its detector errors on), camera errors gauge-free as in ``selfcal.py``:

- ``pipeline``: ``calibrate`` as a user runs it, and how many of its final association's grouped
  tracklet poses belong to another person than their group's majority (``wrong``, by the scene's
  truth labels: each tracklet's person is the majority of its poses');
- ``skeletrack BA, true association, given rig``: the same tracklets grouped by their true person
  (no association error at all, and one person-track per person), then four of the pipeline's
  bundle adjustments (``calibration._adjust``: misfits left out, limb swaps exchanged; the first with
  the focal lengths held, as the pipeline's first rounds) from the perturbed rig;
- ``... true rig``: the same four adjustments started from the true cameras: the estimator's own
  floor on this recording (no convergence question left);
- ``aniposelib bundle_adjust_iter``: aniposelib 0.8.0's calibration refinement from 2D points
  (``CameraGroup.bundle_adjust_iter``: rotation, translation, one focal length and the first radial
  term per camera, iteratively re-weighted least squares with its own outlier thresholds, no
  bone or person structure) handed the same true association: the person-frames skeletrack's
  adjustment uses (every k-th frame, ``ba_person_frames``), each joint a 3D point seen by the
  cameras that detected it, undistorted pixels, from the perturbed rig. ``defaults``: its own
  sampling (``n_samp_iter=200, n_samp_full=1000`` points); ``every point``: both set to all the
  points. aniposelib has no cross-view association of people: without the truth handed over it
  cannot run on these scenes at all. It lives in its own virtual environment (``anipose_compare.py``
  says how to make it) and runs through ``_anipose_calibrate_worker.py`` on one thread.

``--mpjpe`` also reconstructs the scene with each row's rig (aligned) and with the true rig.

Usage (from the repository root, in skeletrack's environment)::

    python benchmarks/selfcal_oracle.py [--criteria 1 2] [--seeds 0 1 2 3 4 5 6 7] [--mpjpe]
        [--fix-intrinsics] [--param NAME=VALUE] [--anipose-python /work/anipose-venv/bin/python | --no-anipose]
        [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from _common import machine, source_state, write_json
from selfcal import BOUNDS, MPJPE_BOUNDS, SEED_CASES, _param, _scene, score, truth_recon
from skeletrack.camera import Camera
from skeletrack.selfcal import SelfCalParams, align_rig, calibrate, rig_errors
from skeletrack.selfcal import calibration as selfcal_calibration
from skeletrack.selfcal.matching import person_frames, tracklet_index
from skeletrack.selfcal.report import grouping_errors, tracklet_people
from skeletrack.structures import Rig

WORKER = Path(__file__).with_name("_anipose_calibrate_worker.py")
ROUNDS = 4


def errors(rig: Rig, truth: Rig) -> dict:
    e = rig_errors(rig, truth)
    return {"rot_max_deg": float(e["rotation_deg"].max()), "centre_max_cm": float(100 * e["centre_m"].max()),
            "centre_cm": np.round(100 * e["centre_m"], 3).tolist(), "focal_max_pct": float(100 * e["focal"].max())}


def true_groups(index, people: np.ndarray) -> list[list[int]]:
    """The tracklets grouped by their true person (false positives' tracklets left out), each group
    seen by two cameras or more."""
    groups = [np.flatnonzero(people == p).tolist() for p in np.unique(people) if p >= 0]
    return [g for g in groups if len({index.tracklets[k].camera for k in g}) >= 2]


def oracle_rounds(index, groups, init: Rig, start: Rig, skeleton, params: SelfCalParams, fix: bool):
    """The pipeline's bundle adjustments on a fixed association, ``ROUNDS`` times, the focal lengths
    held in the first (as the pipeline holds them until its association has nearly settled)."""
    C = len(start)
    rig, warm, flips = init, {}, {}
    free = np.full(C, not fix)
    d = np.zeros(C, dtype=np.int64)
    for r in range(ROUNDS):
        ba, *_ = selfcal_calibration._adjust(index, groups, d, rig, start, skeleton.bone_array, params,
                                             free & (r > 0), np.zeros(C, dtype=bool), f"oracle round {r + 1}",
                                             warm, skeleton, flips, None)
        rig = ba.rig
    return rig, ba


def anipose_points(index, groups, C: int, params: SelfCalParams) -> np.ndarray:
    """(C, N, 2) undistorted px of the person-frames skeletrack's adjustment uses, one point per joint."""
    problem, _, _ = person_frames(index, groups, np.zeros(C, dtype=np.int64), C, params.ba_person_frames)
    obs = np.where((problem.obs_conf > 0)[..., None], problem.obs_px, np.nan)[problem.use]  # (n, J, C, 2)
    pts = obs.transpose(2, 0, 1, 3).reshape(C, -1, 2)
    seen = (~np.isnan(pts[..., 0])).sum(axis=0)
    return pts[:, seen >= 2]


def run_anipose(python: str, start: Rig, points: np.ndarray, fix: bool) -> list[dict]:
    N = points.shape[1]
    base = {"only_extrinsics": True} if fix else {}
    variants = [{"name": "defaults", "kwargs": base},
                {"name": "every point", "kwargs": {**base, "n_samp_iter": N, "n_samp_full": N}}]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
           "NUMBA_NUM_THREADS": "1"}
    with tempfile.TemporaryDirectory() as tmp:
        src, dst = Path(tmp) / "in.npz", Path(tmp) / "out.npz"
        np.savez(src, K=np.stack([c.K for c in start]), R=np.stack([c.R for c in start]),
                 t=np.stack([c.t for c in start]), size=np.array([c.size for c in start]), points=points,
                 variants=json.dumps(variants))
        proc = subprocess.run([python, str(WORKER), str(src), str(dst)], capture_output=True, text=True, env=env,
                              cwd=WORKER.parent)
        if proc.returncode != 0:
            raise RuntimeError(f"aniposelib worker failed:\n{proc.stderr[-2000:]}")
        out = np.load(dst)
        info = json.loads(str(out["info"]))
        rows = []
        for v, variant in enumerate(variants):
            rig = Rig(Camera(c.name, out[f"K_{v}"][i], out[f"R_{v}"][i], out[f"t_{v}"][i], np.zeros(5), c.size)
                      for i, c in enumerate(start))
            rows.append({"name": variant["name"], "rig": rig, "seconds": float(out[f"seconds_{v}"]),
                         "k1": out[f"dist_{v}"][:, 0].tolist(), "info": info["variants"][v]})
        return rows


def undistorted(rig: Rig) -> Rig:
    """The rig's cameras without distortion (the points handed to aniposelib are undistorted)."""
    return Rig(Camera(c.name, c.K, c.R, c.t, np.zeros(5), c.size) for c in rig)


def run_seed(crit: str, seed: int, args) -> dict:
    scene = _scene(crit, seed)
    det, truth = scene.detections, scene.truth.rig
    params = SelfCalParams(**dict(args.param))
    fix = args.fix_intrinsics
    out = {"criterion": crit, "seed": seed, "rows": {}}
    captured = {}
    attempt = selfcal_calibration._attempt

    def spy(*a, **k):  # the pipeline's final association, to grade it
        res = attempt(*a, **k)
        captured["groups"] = res[0].groups
        return res

    selfcal_calibration._attempt = spy
    try:
        t0 = time.perf_counter()
        result = calibrate(det, params, fix_intrinsics=fix)
        seconds = time.perf_counter() - t0
    finally:
        selfcal_calibration._attempt = attempt
    index = tracklet_index(det, params)
    people = tracklet_people(index, scene.truth.per_frame)
    q = grouping_errors(captured["groups"], index, people)
    rigs = {"pipeline": result.rig}
    out["rows"]["pipeline"] = {**errors(result.rig, truth), "seconds": seconds, "wrong": q["wrong"],
                               "grouped": q["grouped"], "groups": q["groups"]}
    groups = true_groups(index, people)
    for name, init in (("skeletrack BA, true association, given rig", det.rig),
                       ("skeletrack BA, true association, true rig", truth)):
        t0 = time.perf_counter()
        rig, ba = oracle_rounds(index, groups, init, det.rig, det.skeleton, params, fix)
        std = ba.gauge_free_std()
        rigs[name] = rig
        out["rows"][name] = {**errors(rig, truth), "seconds": time.perf_counter() - t0,
                             "std_centre_max_cm": float(100 * np.nanmax(std["centre_m"])), "groups": len(groups)}
    if args.anipose_python:
        points = anipose_points(index, groups, len(truth), params)
        for row in run_anipose(args.anipose_python, undistorted(det.rig), points, fix):
            name = f"aniposelib bundle_adjust_iter ({row['name']}), true association"
            # aniposelib's cameras carry its own k1 (it refines it): compared on the pinhole part
            rigs[name] = row["rig"]
            out["rows"][name] = {**errors(row["rig"], truth), "seconds": row["seconds"], "points": points.shape[1],
                                 "k1": row["k1"], "kwargs": row["info"]["kwargs"]}
    if args.mpjpe:
        truth_rec = truth_recon(scene)
        out["true_rig"] = score(det, truth, truth_rec)
        for name, rig in rigs.items():
            if name.startswith("aniposelib"):
                continue  # its k1 is not the lab's distortion model: reconstructing with it would not be fair
            out["rows"][name]["mpjpe_mm"] = score(det, align_rig(rig, truth), truth_rec)["mpjpe_mm"]
    rot_b, cen_b, foc_b = BOUNDS[crit]
    for name, r in out["rows"].items():
        ok = r["rot_max_deg"] <= rot_b and r["centre_max_cm"] <= cen_b and (
            foc_b is None or fix or r["focal_max_pct"] <= foc_b)
        r["meets"] = bool(ok)
        text = (f"  {name:62s} rot {r['rot_max_deg']:.3f} deg, centre {r['centre_max_cm']:.2f} cm, "
                f"focal {r['focal_max_pct']:.2f} % {'(meets)' if ok else ''}")
        if "mpjpe_mm" in r:
            text += f" | MPJPE {r['mpjpe_mm']:.1f} mm"
        if "wrong" in r:
            text += f" | association wrong {100 * r['wrong']:.2f} %, {r['groups']} person-tracks"
        if "std_centre_max_cm" in r:
            text += f" | std {r['std_centre_max_cm']:.2f} cm"
        text += f" | {r['seconds']:.1f} s"
        print(text, flush=True)
    if args.mpjpe:
        f, mm = MPJPE_BOUNDS[crit]
        print(f"  true rig: MPJPE {out['true_rig']['mpjpe_mm']:.1f} mm (bound {f * out['true_rig']['mpjpe_mm'] + mm:.2f})",
              flush=True)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--criteria", nargs="+", default=["1", "2"], choices=["1", "2"])
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(8)))
    ap.add_argument("--fix-intrinsics", action="store_true")
    ap.add_argument("--mpjpe", action="store_true", help="also reconstruct with each row's rig")
    ap.add_argument("--anipose-python", default=os.environ.get("ANIPOSE_PYTHON", "/work/anipose-venv/bin/python"))
    ap.add_argument("--no-anipose", dest="anipose_python", action="store_const", const=None)
    ap.add_argument("--param", type=_param, action="append", default=[], metavar="NAME=VALUE",
                    help="a SelfCalParams field for every row's skeletrack runs (repeatable), e.g. kernel=tukey")
    ap.add_argument("--json", metavar="FILE")
    args = ap.parse_args(argv)
    if args.anipose_python and not Path(args.anipose_python).exists():
        ap.error(f"no aniposelib environment at {args.anipose_python} (see anipose_compare.py; or --no-anipose)")
    print(f"# {machine()}; {source_state()}" + (f"; SelfCalParams {dict(args.param)}" if args.param else ""))
    seeds = []
    for crit in args.criteria:
        preset, frames, rot, trans, focal, _ = SEED_CASES[crit]
        print(f"\n## criterion {crit}: {preset}, {frames} frames, {rot:g} deg / {100 * trans:g} cm"
              + (f" / {100 * focal:g} % focal" if focal else "") + (", K fixed" if args.fix_intrinsics else ", focal free")
              + f"; bounds {BOUNDS[crit]}", flush=True)
        rows = []
        for seed in args.seeds:
            print(f"seed {seed}", flush=True)
            rows.append(run_seed(crit, seed, args))
        print(f"\ncriterion {crit}, seeds {args.seeds[0]}-{args.seeds[-1]}: seeds meeting the camera bounds, "
              "worst centre (median over seeds):")
        for name in rows[0]["rows"]:
            met = sum(r["rows"][name]["meets"] for r in rows)
            worst = [r["rows"][name]["centre_max_cm"] for r in rows]
            print(f"  {name:62s} {met} of {len(rows)}, worst centre {max(worst):.2f} cm (median {np.median(worst):.2f})")
        seeds.extend(rows)
    write_json(args.json, args, seeds=seeds)
    return 0


if __name__ == "__main__":
    sys.exit(main())
