"""skeletrack's track refinement against aniposelib's ``CameraGroup.triangulate_optim``, one person.

Both tools get the same input: one person of a synthetic ``lab`` scene (5 cameras, 300 frames at
30 fps, ``people=1``), seen by pinhole cameras (``distorted_fraction=0``, so undistorted pixels are
the detections themselves), BODY_25. Per camera and frame the person's pose is kept by the truth's
labels (false positives dropped); the preset's limb swaps and split poses are switched off
(``swap_rate=0, split_rate=0``) so that each camera has at most one pose of the person and neither
tool needs its own repair of such errors. What both see, joint by joint: the 2D point (NaN where
not detected) and its confidence (aniposelib's ``scores``). The detector's own noise, occlusion,
misses and 1 % gross errors stay in. Conditions:

- ``detector``: that input as it is;
- ``outliers``: also 5 % of the detected 2D joints (``--outlier-fraction``) moved 50-200 px
  (``--outlier-px``) in a random direction, confidence unchanged.

Methods (rows), each started as the tool does it:

- ``truth``: the reference's own jitter (its bones are constant by construction);
- ``per-frame triangulation``: skeletrack's robust per-frame step (``reconstruct_frame``: RANSAC over
  views, bone check) on the person's poses, no gap filling; "init s" is that whole per-frame step;
- ``aniposelib DLT init``: ``CameraGroup.triangulate``, triangulate_optim's own start (all views,
  DLT, no RANSAC; ``init_ransac=False`` is its default);
- ``skeletrack refine``: ``refine_track(problem, RefinementParams())``, problem built as
  ``pipeline._refine`` builds it: the per-frame triangulation as initial values, the tracker's
  (``tracking.track``) interpolation where a joint or frame was missing, the 2D observations of the
  poses the skeleton came from; "optim s" is ``refine_track`` alone;
- ``aniposelib triangulate_optim``: with its defaults (``scale_smooth=4, scale_length=2,
  scale_length_weak=0.5, reproj_error_threshold=15, reproj_loss='soft_l1', n_deriv_smooth=1``,
  ``init_ransac=False``), ``constraints`` = the 24 BODY_25 bones, no weak constraints, ``scores`` =
  the confidences; "optim s" is the timed ``triangulate_optim`` call minus its DLT init.
  ``--anipose-ransac`` adds a row with ``init_ransac=True`` (its per-point RANSAC is a Python loop:
  about 2.5 minutes per 300 frames);
- ``--skeletrack-params KEY=VALUE ...`` adds a skeletrack row with those :class:`RefinementParams`
  fields changed (e.g. ``adaptive_smoothness=True``);
- ``--skeletrack-noise KEY=VALUE ...`` adds a skeletrack row with those :class:`FactorNoise` fields
  changed (e.g. ``acceleration_sigma_mps2=5``).

Metrics, per seed, then the mean over seeds (times: the median): MPJPE (mm, mean over frames and
joints where the method gives a value), the share of those joint-frames more than 10 cm off,
coverage (share of the T x 25 joint-frames with a value), bone-length standard deviation within
the track (mm, mean over the 24 bones), bone-length error (mm, mean over the bones of
``|median length - true length|``), jitter (m/s^2, mean over joints and frames of
``|x[t-1] - 2 x[t] + x[t+1]| * fps^2``), times (s) and the optimisation's ms per frame. Both tools
run on the same machine, one after the other, each after an untimed warm-up (JAX and numba compile
on first use), each on one thread: skeletrack's ``refine_track`` is single-threaded (GTSAM without
TBB, called in this process: no pool), and aniposelib's process gets
``OMP/OPENBLAS/MKL/NUMBA_NUM_THREADS=1`` (``--threads``; with the default thread pools, OpenBLAS's
threads spin against each other on a 2-core machine and its time grows 2-4x when anything else runs).

aniposelib lives in its own virtual environment (it must not enter skeletrack's); this script
runs in skeletrack's and calls ``benchmarks/_anipose_worker.py`` in the other one through a
subprocess, exchanging ``.npz`` files. Install (once)::

    python3 -m venv /work/anipose-venv
    /work/anipose-venv/bin/pip install aniposelib==0.8.0
    # brings numpy 2.4.6, scipy 1.17.1, opencv-contrib-python 5.1.0.95, numba 0.68.1, jax 0.10.2

Usage (from the repository root, in skeletrack's environment)::

    python benchmarks/anipose_compare.py [--seeds 5] [--frames 300] [--preset lab]
        [--conditions detector outliers] [--anipose-python /work/anipose-venv/bin/python]
        [--threads 1] [--anipose-ransac] [--skeletrack-params KEY=VALUE ...] [--skeletrack-noise KEY=VALUE ...] [--per-seed] [--json out.json]

``--anipose-python`` defaults to ``$ANIPOSE_PYTHON`` or ``/work/anipose-venv/bin/python``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from _common import machine, parse_assignments
from skeletrack.frame import FrameParams, reconstruct_frame
from skeletrack.config import Config
from skeletrack.refinement import RefinementParams, TrackProblem, frame_observations, refine_track, track_problems
from skeletrack.structures import FrameDetections
from skeletrack.synthetic import make_scene
from skeletrack.tracking import track

HERE = Path(__file__).resolve().parent
WORKER = HERE / "_anipose_worker.py"
CONDITIONS = ("detector", "outliers")


# ----- input ---------------------------------------------------------------------------------
def person_keypoints(scene, person: int) -> np.ndarray:
    """The person's 2D joints, by the truth's labels.

    Returns
    -------
    (T, C, J, 3) float64: x px, y px, confidence; NaN and 0 where the camera has no such joint.
    With several poses of the person in one camera (split poses), each joint comes from the most
    confident of them.
    """
    C, J = len(scene.rig), scene.skeleton.num_joints
    out = np.full((len(scene.detections), C, J, 3), np.nan)
    out[..., 2] = 0.0
    for i, (frame, truth) in enumerate(zip(scene.detections, scene.truth)):
        for c, (poses, ct) in enumerate(zip(frame.poses, truth.cameras)):
            for d in np.flatnonzero(ct.labels == person):
                p = poses[d]
                better = np.isfinite(p[:, 0]) & (p[:, 2] > out[i, c, :, 2])
                out[i, c, better] = p[better]
    return out


def inject_outliers(kp: np.ndarray, fraction: float, px: tuple[float, float], rng) -> tuple[np.ndarray, int]:
    """A copy of ``kp`` with ``fraction`` of the detected joints moved ``px`` pixels (uniform), any direction."""
    rng = np.random.default_rng(rng)
    out = kp.copy()
    where = np.argwhere(np.isfinite(kp[..., 0]) & (kp[..., 2] > 0))
    n = int(round(fraction * len(where)))
    pick = where[rng.choice(len(where), size=n, replace=False)]
    ang = rng.uniform(0, 2 * np.pi, n)
    r = rng.uniform(px[0], px[1], n)
    idx = tuple(pick.T)
    out[idx + (0,)] += r * np.cos(ang)
    out[idx + (1,)] += r * np.sin(ang)
    return out, n


# ----- skeletrack ----------------------------------------------------------------------------
def skeletrack_side(scene, kp: np.ndarray, config: Config):
    """The person's per-frame triangulation, and its tracks' problems as ``pipeline._refine`` builds them.

    Returns
    -------
    raw : (T, J, 3) per-frame triangulation (NaN where none)
    seconds_frames : float, the per-frame step (``reconstruct_frame``) over all frames
    problems : list of TrackProblem
    info : dict (tracks, frames with a skeleton)
    """
    rig, sk = scene.rig, scene.skeleton
    T, C, J, _ = kp.shape
    frames = [int(f) for f in scene.truth.frames]
    dets = [FrameDetections(f, tuple(kp[i, c][None] if np.isfinite(kp[i, c, :, 0]).any() else np.zeros((0, J, 3))
                                     for c in range(C)))
            for i, f in enumerate(frames)]
    reconstruct_frame(rig, sk, dets[0], FrameParams.from_config(config))  # warm-up
    t0 = time.perf_counter()
    results = [reconstruct_frame(rig, sk, d, FrameParams.from_config(config)) for d in dets]
    seconds_frames = time.perf_counter() - t0
    raw = np.full((T, J, 3), np.nan)
    skeletons = []
    for i, r in enumerate(results):
        skeletons.append(r.num_skeletons)
        if r.num_skeletons:
            k = int(np.argmax(np.isfinite(r.points[..., 0]).sum(axis=1)))
            raw[i] = r.points[k]
    # As the pipeline refines: the tracker's tracks, the raw triangulation where it has a joint.
    tracks, membership = track(results, config.tracking, scene.fps)
    problems = track_problems(tracks, membership, frame_observations(results), rig, sk, float(scene.fps))
    info = {"tracks": len(tracks), "track_frames": [len(p.frames) for p in problems],
            "frames_with_skeleton": int(np.sum(np.array(skeletons) > 0)),
            "frames_with_2_skeletons": int(np.sum(np.array(skeletons) > 1))}
    return raw, seconds_frames, problems, info


def refine_all(problems: list[TrackProblem], frames: np.ndarray, params: RefinementParams):
    """``refine_track`` on every problem, after an untimed warm-up on a short slice.

    Returns
    -------
    refined : (T, J, 3) over ``frames`` (NaN where no track)
    seconds : float, the sum of ``RefinementResult.seconds``
    info : dict (statuses, iterations, errors)
    """
    T, J = len(frames), problems[0].initial.shape[1] if problems else 0
    at = {int(f): i for i, f in enumerate(frames)}
    if problems:
        p = problems[0]
        s = slice(0, min(30, len(p.frames)))
        refine_track(TrackProblem(p.track_id, p.frames[s], p.initial[s], p.obs_px[s], p.obs_conf[s], p.K, p.R, p.t,
                                  p.bones, p.flip, p.fps), params)
    refined = np.full((T, J, 3), np.nan)
    filled = np.zeros(T, dtype=bool)
    seconds, info = 0.0, {"status": [], "iterations": 0, "initial_error": 0.0, "final_error": 0.0}
    # Longest track first: a frame two tracks share keeps the longer track's joints.
    for p in sorted(problems, key=lambda p: -len(p.frames)):
        res = refine_track(p, params)
        pts = res.points
        seconds += res.seconds
        info["status"].append(res.status)
        info["iterations"] += res.iterations
        info["initial_error"] += res.initial_error
        info["final_error"] += res.final_error
        for i, f in enumerate(p.frames.tolist()):
            if f in at and not filled[at[f]]:
                refined[at[f]] = pts[i]
                filled[at[f]] = True
    return refined, seconds, info


# ----- aniposelib ----------------------------------------------------------------------------
THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")


def anipose_side(python: str, scene, kp: np.ndarray, options: dict, check_points: np.ndarray,
                 threads: int = 1) -> dict:
    """Run ``_anipose_worker.py`` in aniposelib's environment on the same input, ``threads`` BLAS threads."""
    rig = scene.rig
    points = np.transpose(kp[..., :2], (1, 0, 2, 3)).copy()  # (C, T, J, 2)
    scores = np.transpose(kp[..., 2], (1, 0, 2)).copy()
    with tempfile.TemporaryDirectory(prefix="anipose_compare_") as tmp:
        src, dst = Path(tmp) / "in.npz", Path(tmp) / "out.npz"
        np.savez(src, K=np.stack([c.K for c in rig]), R=rig.rotations, t=rig.translations,
                 size=np.array([c.size for c in rig]), points=points, scores=scores,
                 constraints=scene.skeleton.bone_array, check_points=check_points, options=json.dumps(options))
        env = dict(os.environ, **{v: str(threads) for v in THREAD_VARS}) if threads > 0 else None
        proc = subprocess.run([python, str(WORKER), str(src), str(dst)], capture_output=True, text=True, env=env)
        if proc.returncode != 0:
            raise RuntimeError(f"aniposelib worker failed ({proc.returncode}):\n{proc.stderr[-3000:]}")
        with np.load(dst) as out:
            res = {k: out[k] for k in out.files}
    res["info"] = json.loads(str(res["info"]))
    for k in ("seconds_total", "seconds_init", "seconds_warmup"):
        res[k] = float(res[k])
    # The cameras must be the same: aniposelib's projection equals skeletrack's, to the micro-pixel.
    ours = rig.project(check_points, distort=False)
    gap = float(np.nanmax(np.abs(res["check_px"] - ours)))
    if not gap < 1e-6:
        raise RuntimeError(f"camera conversion: aniposelib projects {gap:.3g} px away from skeletrack")
    res["camera_gap_px"] = gap
    return res


# ----- metrics -------------------------------------------------------------------------------
def metrics(pred: np.ndarray, truth: np.ndarray, bones: np.ndarray, fps: float, lengths_m: np.ndarray) -> dict:
    """MPJPE, gross errors, coverage, bone lengths (spread, error of the median) and jitter of a (T, J, 3) track."""
    err = np.linalg.norm(pred - truth, axis=-1)
    ok = np.isfinite(err)
    L = np.linalg.norm(pred[:, bones[:, 0]] - pred[:, bones[:, 1]], axis=-1)  # (T, B)
    with np.errstate(all="ignore"):
        bone_sd = np.nanmean([np.nanstd(col) for col in L.T if np.isfinite(col).sum() > 1])
        bone_err = np.nanmean(np.abs(np.nanmedian(L, axis=0) - lengths_m))
    acc = np.linalg.norm(pred[:-2] - 2 * pred[1:-1] + pred[2:], axis=-1) * fps ** 2  # (T-2, J)
    return {"mpjpe_mm": 1e3 * float(err[ok].mean()) if ok.any() else float("nan"),
            "gross_pct": 100.0 * float((err[ok] > 0.10).mean()) if ok.any() else float("nan"),
            "coverage_pct": 100.0 * float(ok.mean()),
            "bone_sd_mm": 1e3 * float(bone_sd),
            "bone_err_mm": 1e3 * float(bone_err),
            "jitter_mps2": float(np.nanmean(acc)) if np.isfinite(acc).any() else float("nan")}


# ----- driver --------------------------------------------------------------------------------
def method_order(names) -> list[str]:
    """Rows in table order: references, the two starts, skeletrack's refinements, aniposelib's."""
    rank = {"truth": 0, "per-frame triangulation": 1, "aniposelib DLT init": 2}
    return sorted(names, key=lambda m: rank.get(m, 3 if m.startswith("skeletrack") else 4))


def run_case(scene, condition: str, seed: int, args, config, params) -> dict:
    truth = scene.truth.points[:, 0]
    bones = scene.skeleton.bone_array
    kp = person_keypoints(scene, int(scene.person_ids[0]))
    injected = 0
    if condition == "outliers":
        kp, injected = inject_outliers(kp, args.outlier_fraction, tuple(args.outlier_px), rng=10_000 + seed)
    fps, T = scene.fps, len(truth)
    rows: dict[str, dict] = {}
    lengths = scene.truth.bone_lengths_m[0]
    rows["truth"] = metrics(truth, truth, bones, fps, lengths)
    # skeletrack first, then aniposelib, on the same machine.
    raw, s_frames, problems, sk_info = skeletrack_side(scene, kp, config)
    rows["per-frame triangulation"] = dict(metrics(raw, truth, bones, fps, lengths), init_s=s_frames)
    for name, prm in params.items():
        refined, s_refine, info = refine_all(problems, scene.truth.frames, prm)
        rows[name] = dict(metrics(refined, truth, bones, fps, lengths), init_s=s_frames, optim_s=s_refine,
                          optim_ms_per_frame=1e3 * s_refine / T)
        sk_info[name] = info
    check = truth[0]
    variants = [("aniposelib triangulate_optim", {})]
    if args.anipose_ransac:
        variants.append(("aniposelib triangulate_optim (init_ransac)", {"init_ransac": True}))
    an_info = {}
    for name, options in variants:
        res = anipose_side(args.anipose_python, scene, kp, options, check, args.threads)
        optim = res["seconds_total"] - res["seconds_init"]
        if not options:
            rows["aniposelib DLT init"] = dict(metrics(res["init3d"], truth, bones, fps, lengths),
                                               init_s=res["seconds_init"])
        rows[name] = dict(metrics(res["points3d"], truth, bones, fps, lengths), init_s=res["seconds_init"],
                          optim_s=optim,
                          optim_ms_per_frame=1e3 * optim / T)
        an_info[name] = {k: res[k] for k in ("info", "seconds_total", "seconds_warmup", "camera_gap_px")}
    obs = np.isfinite(kp[..., 0])
    motion = {"walking_pct": 100.0 * float(np.mean(scene.truth.activity[:, 0] == 1)),
              "speed_mps": float(np.mean(scene.truth.speed_mps[:, 0]))}
    return {"seed": seed, "condition": condition, "frames": T, "fps": fps, "cameras": len(scene.rig), **motion,
            "observed_2d_joints": int(obs.sum()), "injected_outliers": injected,
            "rows": rows, "skeletrack": sk_info, "aniposelib": an_info}


def summarise(cases: list[dict]) -> dict[str, dict]:
    out = {}
    for m in method_order(cases[0]["rows"]):
        got = [c["rows"][m] for c in cases if m in c["rows"]]
        s = {}
        for k in got[0]:
            vals = np.array([g[k] for g in got], dtype=float)
            s[k] = float(np.median(vals)) if k.endswith(("_s", "_per_frame")) else float(np.mean(vals))
        out[m] = s
    return out


def fmt(v, spec):
    return "-" if v is None or not np.isfinite(v) else format(v, spec)


def print_table(title: str, summary: dict[str, dict]) -> None:
    print(f"\n## {title}")
    head = ("method", "MPJPE mm", ">10cm %", "cover %", "bone sd mm", "bone err mm", "jitter m/s2", "init s",
            "optim s", "optim ms/frame")
    print("| " + " | ".join(head) + " |")
    print("|" + "|".join(["---"] * len(head)) + "|")
    for m in method_order(summary):
        s = summary[m]
        mp = None if m == "truth" else s["mpjpe_mm"]
        gross = None if m == "truth" else s["gross_pct"]
        cells = (m, fmt(mp, ".1f"), fmt(gross, ".2f"), fmt(s["coverage_pct"], ".1f"), fmt(s["bone_sd_mm"], ".2f"),
                 fmt(None if m == "truth" else s["bone_err_mm"], ".2f"), fmt(s["jitter_mps2"], ".2f"),
                 fmt(s.get("init_s"), ".3f"), fmt(s.get("optim_s"), ".3f"),
                 fmt(s.get("optim_ms_per_frame"), ".2f"))
        print("| " + " | ".join(cells) + " |")


def print_seeds(cases: list[dict]) -> None:
    """One line per seed: the person's motion and each method's MPJPE (mm)."""
    methods = [m for m in method_order(cases[0]["rows"]) if m != "truth"]
    head = ("seed", "walking %", "speed m/s", "truth jitter") + tuple(methods)
    print("\nMPJPE mm per seed:")
    print("| " + " | ".join(head) + " |")
    print("|" + "|".join(["---"] * len(head)) + "|")
    for c in cases:
        cells = (str(c["seed"]), f"{c['walking_pct']:.0f}", f"{c['speed_mps']:.2f}",
                 f"{c['rows']['truth']['jitter_mps2']:.2f}")
        cells += tuple(fmt(c["rows"][m]["mpjpe_mm"], ".1f") for m in methods)
        print("| " + " | ".join(cells) + " |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", default="lab")
    ap.add_argument("--seeds", type=int, default=5, help="seeds 0 .. N-1")
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--conditions", nargs="+", default=list(CONDITIONS), choices=CONDITIONS)
    ap.add_argument("--outlier-fraction", type=float, default=0.05)
    ap.add_argument("--outlier-px", type=float, nargs=2, default=(50.0, 200.0), metavar=("MIN", "MAX"))
    ap.add_argument("--anipose-python", default=os.environ.get("ANIPOSE_PYTHON", "/work/anipose-venv/bin/python"))
    ap.add_argument("--threads", type=int, default=1,
                    help="BLAS/OpenMP/numba threads of the aniposelib process (0: leave the environment as it is)")
    ap.add_argument("--anipose-ransac", action="store_true", help="also run triangulate_optim(init_ransac=True)")
    ap.add_argument("--skeletrack-params", nargs="+", metavar="KEY=VALUE", default=[],
                    help="add a skeletrack row with these RefinementParams fields changed, e.g. adaptive_smoothness=True")
    ap.add_argument("--skeletrack-noise", nargs="+", metavar="KEY=VALUE", default=[],
                    help="add a skeletrack row with these FactorNoise fields changed, "
                         "e.g. acceleration_sigma_mps2=5")
    ap.add_argument("--per-seed", action="store_true", help="print every seed's table too")
    ap.add_argument("--json", metavar="FILE", help="write every case and the summaries as JSON")
    args = ap.parse_args(argv)
    if not Path(args.anipose_python).exists():
        print(f"error: no aniposelib environment at {args.anipose_python} (see the install lines in --help)",
              file=sys.stderr)
        return 2
    config, default = Config(), RefinementParams()
    params = {"skeletrack refine": default}
    if args.skeletrack_noise:
        changes = parse_assignments(args.skeletrack_noise)
        try:
            noise = dataclasses.replace(default.noise, **changes)
        except TypeError as exc:
            fields = ", ".join(f.name for f in dataclasses.fields(default.noise))
            print(f"error: --skeletrack-noise: {exc} (fields: {fields})", file=sys.stderr)
            return 2
        label = ", ".join(f"{k}={v!r}" for k, v in changes.items())
        params[f"skeletrack refine ({label})"] = dataclasses.replace(default, noise=noise)
    if args.skeletrack_params:
        changes = parse_assignments(args.skeletrack_params)
        try:
            changed = dataclasses.replace(default, **changes)
        except (TypeError, ValueError) as exc:
            fields = ", ".join(f.name for f in dataclasses.fields(default) if f.name != "noise")
            print(f"error: --skeletrack-params: {exc} (fields: {fields})", file=sys.stderr)
            return 2
        label = ", ".join(f"{k}={v!r}" for k, v in changes.items())
        params[f"skeletrack refine ({label})"] = changed
    t_start = time.perf_counter()
    cases = []
    for seed in range(args.seeds):
        scene = make_scene(args.preset, seed=seed, people=1, frames=args.frames, distorted_fraction=0.0,
                           swap_rate=0.0, split_rate=0.0)
        for condition in args.conditions:
            case = run_case(scene, condition, seed, args, config, params)
            cases.append(case)
            sk, an = case["rows"]["skeletrack refine"], case["rows"]["aniposelib triangulate_optim"]
            print(f"seed {seed} {condition}: skeletrack {sk['mpjpe_mm']:.1f} mm {sk['optim_s']:.2f} s, "
                  f"aniposelib {an['mpjpe_mm']:.1f} mm {an['optim_s']:.2f} s", file=sys.stderr)
    info = cases[0]["aniposelib"]["aniposelib triangulate_optim"]["info"]
    print(f"# {machine()}")
    print(f"# preset {args.preset!r}, people=1, {args.frames} frames at {cases[0]['fps']:g} fps, "
          f"{cases[0]['cameras']} pinhole cameras; seeds 0-{args.seeds - 1}; means over seeds, times medians")
    print(f"# aniposelib {info['aniposelib']} (numpy {info['numpy']}, scipy {info['scipy']}, jax {info['jax']}), "
          f"triangulate_optim kwargs: " + ", ".join(f"{k}={v!r}" for k, v in info["kwargs"].items()
                                                     if k not in ("verbose", "n_fixed")) + ", scores=confidences")
    print(f"# skeletrack RefinementParams() defaults: {default.noise}")
    print(f"# one after the other on the same machine; aniposelib with {args.threads or 'default'} BLAS thread(s), "
          f"skeletrack single-threaded")
    summaries = {}
    for condition in args.conditions:
        sel = [c for c in cases if c["condition"] == condition]
        summaries[condition] = summarise(sel)
        extra = ""
        if condition == "outliers":
            lo, hi = args.outlier_px
            extra = (f", {args.outlier_fraction:.0%} of 2D joints moved {lo:g}-{hi:g} px "
                     f"({np.mean([c['injected_outliers'] for c in sel]):.0f} per seed)")
        print_table(f"{condition}{extra}", summaries[condition])
        print_seeds(sel)
        if args.per_seed:
            for c in sel:
                print_table(f"{condition}, seed {c['seed']}", c["rows"])
    elapsed = time.perf_counter() - t_start
    print(f"\n# whole run {elapsed:.0f} s")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"machine": machine(), "args": vars(args), "cases": cases, "summaries": summaries,
                       "seconds": elapsed}, fh, indent=1, default=str)
    return 0


if __name__ == "__main__":
    sys.exit(main())
