"""skeletrack against Pose2Sim: multi-person association + triangulation, time and accuracy.

The same synthetic Pose2Sim project for both tools, one per camera count (default 4, 8 and 16): a
seeded scene of the ``demo`` preset (``--preset``; people on a 2.5 m circle, cameras on a ring of
radius 5 m, 30 fps; its simulated detector makes 3 % left/right swaps, 2 % splits, 2 % fusions
and 0.05 false positives per image on top of noise, occlusion and missed joints), written by
``project.write_scene``, which is what ``skeletrack synth`` runs::

    skeletrack synth --preset demo --cameras N --people 4 --frames 30 --out DIR

except that the lenses are distortion-free by default (``distorted_fraction=0``): Pose2Sim's
multi-person association casts rays from the raw pixels (``compute_rays`` ignores distortion), so a
distorted rig would cost it accuracy for a reason unrelated to its strategy. ``--keep-distortion``
keeps the preset's lenses (one in four mildly distorted, exactly the ``skeletrack synth`` project)
and sets Pose2Sim's ``undistort_points = true``.

Pose2Sim (``pip install pose2sim``) lives in its own virtual environment; this script runs in
skeletrack's and calls ``benchmarks/_pose2sim_worker.py`` with the other one's Python. The worker
writes ``Config.toml`` from Pose2Sim's multi-person template (``Demo_MultiPerson/Config.toml``):
``multi_person = true``, ``pose_model = 'BODY_25'``, ``frame_range = [0, frames]``, the scene's
frame rate, and the template's thresholds otherwise (association: lines within
``reconstruction_error_threshold = 0.1`` m, ``min_affinity = 0.2``; triangulation: confidences
below ``likelihood_threshold_triangulation = 0.3`` ignored, ``reproj_error_threshold_triangulation
= 15`` px, ``min_cameras_for_triangulation = 2``; linear interpolation of gaps under 20 frames);
``--p2s-set SECTION.KEY=VALUE`` changes any of them. Then it runs ``Pose2Sim.personAssociation()``
and ``Pose2Sim.triangulation()`` from inside the project, each in its own process with a timeout
(``--timeout-min``, default 20 per step), timing the call alone (imports excluded). A step that
times out is reported as "did not finish" with the frames its progress bar had reached.

skeletrack runs the per-frame pipeline on the same frames, from the same files: ``read_calibration``
+ ``read_detections`` + ``reconstruct`` with tracking off (correction, association,
triangulation), after an untimed warm-up that compiles the numba kernels. The full default
pipeline (tracking and refinement too) is a second row, for reference.

Accuracy against the project's ``truth.json``: skeletrack's own ``evaluate_scene`` (25 joints,
association F1), and, for both tools alike, MPJPE over the 21 joints Pose2Sim's BODY_25 model
triangulates (no eyes or ears), each frame's skeletons matched to the true people by the Hungarian
method (``skeletrack.metrics.mpjpe``, 0.5 m gate on the mean joint distance); Pose2Sim's people
are read from its ``pose-3d/*.trc`` files (``benchmarks/_pose2sim_trc.py``). Matched, missed and
false-positive person-frames and the share of the true joints given a value come with it (Pose2Sim
interpolates gaps under 20 frames and fills longer ones with the last value, so its share counts
filled joints; skeletrack's per-frame row fills nothing).

``--p2s-set project.multi_person=false`` runs Pose2Sim's single-person mode instead, which tries
every combination of one pose per camera (``itertools.product`` over the cameras' poses, built in
memory before the first frame is processed): it is then scored against all the scene's people,
so only its one person can match.

Install Pose2Sim (once)::

    python3 -m venv /work/pose2sim-venv
    /work/pose2sim-venv/bin/pip install pose2sim

Usage (from the repository root, in skeletrack's environment)::

    python benchmarks/pose2sim_compare.py [--cameras 4 8 16] [--people 4] [--frames 30]
        [--preset demo] [--seed 0] [--scene-set NAME=VALUE ...] [--keep-distortion] [--timeout-min 20] [--threads 1]
        [--pose2sim-python /work/pose2sim-venv/bin/python] [--workdir DIR] [--json out.json]

``--pose2sim-python`` defaults to ``$POSE2SIM_PYTHON`` or ``/work/pose2sim-venv/bin/python``.
``--threads`` sets OMP/OPENBLAS/MKL_NUM_THREADS for Pose2Sim's processes (skeletrack's stages are
single-threaded); ``--threads 0`` leaves the environment as it is.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import re
import shutil
import statistics
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from _common import add_config_args, config_from_args, machine, parse_assignments, source_state
from _pose2sim_trc import read_pose3d
from skeletrack.execution import PoolParams
from skeletrack.evaluation import evaluate_scene
from skeletrack.io import read_calibration, read_detections
from skeletrack.io.reconstruction import read_reconstruction
from skeletrack.metrics import mpjpe, pool
from skeletrack.pipeline import reconstruct
from skeletrack.project import write_scene
from skeletrack.synthetic import make_scene

HERE = Path(__file__).resolve().parent
WORKER = HERE / "_pose2sim_worker.py"
GATE_M = 0.5
# The joints of Pose2Sim's BODY_25 model (skeletrack's body25 without eyes and ears).
POSE2SIM_JOINTS = ("Nose", "Neck", "RShoulder", "RElbow", "RWrist", "LShoulder", "LElbow", "LWrist", "MidHip",
                   "RHip", "RKnee", "RAnkle", "LHip", "LKnee", "LAnkle", "LBigToe", "LSmallToe", "LHeel",
                   "RBigToe", "RSmallToe", "RHeel")


def default_python() -> str:
    return os.environ.get("POSE2SIM_PYTHON", "/work/pose2sim-venv/bin/python")


def worker_env(threads: int) -> dict:
    env = dict(os.environ)
    if threads > 0:
        for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
            env[k] = str(threads)
    env.setdefault("MPLBACKEND", "Agg")
    return env


def run_step(python: str, project: Path, step: str, timeout_s: float, env: dict, frames: int) -> dict:
    """One Pose2Sim step in its own process group; killed (by its id) at the timeout."""
    out_json = project / f"_{step}_time.json"
    log_out, log_err = project / f"_{step}.stdout.log", project / f"_{step}.stderr.log"
    cmd = [python, str(WORKER), "run", str(project), step, "--json", str(out_json)]
    t0 = time.perf_counter()
    with open(log_out, "w") as fo, open(log_err, "w") as fe:
        proc = subprocess.Popen(cmd, stdout=fo, stderr=fe, env=env, start_new_session=True)
        try:
            rc = proc.wait(timeout=timeout_s)
            timed_out = False
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
            rc, timed_out = None, True
    wall = time.perf_counter() - t0
    done = _progress(log_err)
    res = {"step": step, "wall_s": wall, "frames_done": done, "log": str(log_err)}
    if timed_out:
        res.update(status="did not finish", seconds=None,
                   message=f"killed after {timeout_s / 60:.0f} min; progress bar at {done} of {frames} frames")
    elif rc != 0 or not out_json.exists():
        if rc is not None and rc < 0:
            why = f"killed by signal {-rc}" + (" (SIGKILL: the kernel's out-of-memory killer, or another process)"
                                               if -rc == signal.SIGKILL else "")
        else:
            why = f"exit code {rc}: {_last_error(log_err)}"
        res.update(status="failed", seconds=None, returncode=rc,
                   message=f"{why}; progress bar at {done} of {frames} frames")
    else:
        res.update(status="ok", **json.loads(out_json.read_text()))
    return res


def _progress(log: Path) -> int | None:
    """The last ``n/N`` of a tqdm progress bar in a log (frames done), or None."""
    try:
        text = log.read_text(errors="replace")
    except OSError:
        return None
    hits = re.findall(r"\|\s*(\d+)/(\d+)\s*\[", text)
    return int(hits[-1][0]) if hits else None


def _last_error(log: Path) -> str:
    try:
        lines = [ln.strip() for ln in log.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return ""
    errs = [ln for ln in lines if re.match(r"^\w*(Error|Exception)\b", ln)]
    return (errs or lines or [""])[-1][:300]


def common_joint_scores(pred_by_frame: dict, truth, frames, joint_idx: np.ndarray) -> dict:
    """MPJPE over the given joints with per-frame Hungarian matching, pooled over frames."""
    true_by_frame = truth.by_frame()
    J = truth.skeleton.num_joints
    results = []
    for f in frames:
        true = true_by_frame.get(f, (None, np.zeros((0, J, 3))))[1][:, joint_idx]
        pred = pred_by_frame.get(f, np.zeros((0, J, 3)))
        pred = pred[:, joint_idx] if len(pred) else np.zeros((0, len(joint_idx), 3))
        results.append(mpjpe(pred, true, gate_m=GATE_M))
    r = pool(results)
    matched = int(r.errors_m.shape[0])
    true_joints = sum(int(np.isfinite(true_by_frame[f][1][:, joint_idx, 0]).sum()) for f in frames if f in true_by_frame)
    return {
        "mpjpe_mm": r.mpjpe_m * 1e3, "matched": matched, "missed": int(r.num_true) - matched,
        "false_positives": int(r.num_pred) - matched,
        "joint_coverage": float(np.isfinite(r.errors_m).sum() / max(true_joints, 1)),
    }


def skeletrack_points(rec) -> dict[int, np.ndarray]:
    return {f: pts for f, (_, pts) in rec.by_frame().items()}


def run_skeletrack(paths: dict, config, full_config, truth, frames, joint_idx) -> dict:
    out = {}
    for name, cfg in (("per-frame", config), ("full pipeline", full_config)):
        t0 = time.perf_counter()
        rig = read_calibration(paths["calibration"])
        seq = read_detections(paths["detections"], rig)
        t1 = time.perf_counter()
        rec = reconstruct(seq, cfg, pool=PoolParams(workers=1))
        t2 = time.perf_counter()
        rep = evaluate_scene(rec, truth)
        row = {"seconds": t2 - t0, "read_s": rec.timings.get("read", 0.0), "list_s": t1 - t0,
               "compute_s": t2 - t1, "frames": len(rec.frames),
               "mpjpe25_mm": rep.mpjpe_m * 1e3, "association_f1": rep.association.f1,
               "timings": dict(rec.timings)}
        row.update(common_joint_scores(skeletrack_points(rec), truth, frames, joint_idx))
        out[name] = row
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cameras", type=int, nargs="+", default=[4, 8, 16])
    ap.add_argument("--people", type=int, default=4)
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--preset", default="demo")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--scene-set", action="append", default=[], metavar="NAME=VALUE",
                    help="a make_scene override, e.g. region_radius_m=5.0 (repeatable)")
    ap.add_argument("--keep-distortion", action="store_true",
                    help="the preset's lenses as they are (Pose2Sim then undistorts: undistort_points = true)")
    ap.add_argument("--timeout-min", type=float, default=20.0, help="per Pose2Sim step")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--pose2sim-python", default=default_python())
    ap.add_argument("--p2s-set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    ap.add_argument("--workdir", metavar="DIR", help="keep the projects here (default: a temporary folder)")
    ap.add_argument("--json", metavar="FILE")
    ap.add_argument("--whole-process", type=int, default=0, metavar="N",
                    help="also time both tools as whole processes, N runs each (median): `skeletrack reconstruct "
                         "PROJECT --no-refine` against a Python running Pose2Sim's personAssociation() and "
                         "triangulation(), imports included; and the import time of skeletrack.pipeline")
    add_config_args(ap)
    args = ap.parse_args(argv)
    if args.frames <= 10:
        ap.error("--frames must be > 10: Pose2Sim deletes people with 10 valid frames in a row or fewer")
    base = config_from_args(args)
    per_frame_cfg = dataclasses.replace(base, tracking=dataclasses.replace(base.tracking, enabled=False))
    full_cfg = base  # refined in this process: run_skeletrack passes PoolParams(workers=1)
    env = worker_env(args.threads)
    if not Path(args.pose2sim_python).exists():
        print(f"error: no Pose2Sim Python at {args.pose2sim_python} (see the install step in --help)", file=sys.stderr)
        return 2
    version = subprocess.run([args.pose2sim_python, "-c", "import importlib.metadata as m; print(m.version('pose2sim'))"],
                             capture_output=True, text=True, env=env)
    if version.returncode != 0:
        print(f"error: Pose2Sim cannot be imported: {version.stderr.strip().splitlines()[-1:]}", file=sys.stderr)
        return 2
    tmp = None
    if args.workdir:
        root = Path(args.workdir)
        root.mkdir(parents=True, exist_ok=True)
    else:
        tmp = tempfile.TemporaryDirectory(prefix="skeletrack-p2s-")
        root = Path(tmp.name)
    overrides = {} if args.keep_distortion else {"distorted_fraction": 0.0}
    overrides.update(parse_assignments(args.scene_set))
    print(f"# {machine()}")
    print(f"# skeletrack source: {source_state()}")
    print(f"# Pose2Sim {version.stdout.strip()} ({args.pose2sim_python}, {args.threads or 'default'} thread(s)); "
          f"preset {args.preset!r} seed {args.seed}, {args.people} people, {args.frames} frames, overrides {overrides}")
    report = {"machine": machine(), "source": source_state(), "pose2sim_version": version.stdout.strip(), "preset": args.preset,
              "seed": args.seed, "people": args.people, "frames": args.frames, "overrides": overrides,
              "timeout_min": args.timeout_min, "runs": []}
    # Warm-up: numba compiles the association kernels once per process.
    warm = make_scene(args.preset, seed=args.seed, frames=3, cameras=2)
    reconstruct(warm.detections, per_frame_cfg)
    try:
        for C in args.cameras:
            scene = make_scene(args.preset, seed=args.seed, people=args.people, cameras=C, frames=args.frames,
                               **overrides)
            project = root / f"{args.preset}_c{C:02d}_p{args.people:02d}"
            if project.exists():
                shutil.rmtree(project)
            paths = write_scene(scene, project)
            truth = read_reconstruction(paths["truth"])
            frames = list(truth.frames)
            joint_idx = np.array([truth.skeleton.joints.index(n) for n in POSE2SIM_JOINTS])
            poses = np.mean([f.num_poses for f in scene.detections])
            cfg_out = subprocess.run([args.pose2sim_python, str(WORKER), "config", str(project), "--frames",
                                      str(args.frames), "--fps", str(scene.fps)]
                                     + (["--undistort"] if args.keep_distortion else [])
                                     + sum((["--set", s] for s in args.p2s_set), []),
                                     capture_output=True, text=True, env=env, check=True)
            p2s_config = json.loads(cfg_out.stdout.strip().splitlines()[-1])
            print(f"\n## {C} cameras, {args.people} people, {args.frames} frames ({poses:.1f} poses per frame): {project}",
                  flush=True)
            if C == args.cameras[0]:
                print("  Pose2Sim settings: " + ", ".join(f"{k} {v}" for k, v in p2s_config.items() if k != "template"),
                      flush=True)
            sk = run_skeletrack(paths, per_frame_cfg, full_cfg, truth, frames, joint_idx)
            for name, row in sk.items():
                print(f"  skeletrack {name}: {row['seconds']:.2f} s ({1e3 * row['seconds'] / args.frames:.1f} ms per frame; "
                      f"reading {row['list_s'] + row['read_s']:.2f} s), MPJPE {row['mpjpe_mm']:.1f} mm (21 joints), "
                      f"{row['mpjpe25_mm']:.1f} mm (25), association F1 {row['association_f1']:.4f}", flush=True)
            steps = {}
            timeout_s = args.timeout_min * 60
            for step in ("personAssociation", "triangulation"):
                if step == "triangulation" and steps["personAssociation"]["status"] != "ok":
                    steps[step] = {"step": step, "status": "not run", "seconds": None,
                                   "message": "the association did not finish"}
                    continue
                steps[step] = run_step(args.pose2sim_python, project, step, timeout_s, env, args.frames)
                s = steps[step]
                print(f"  Pose2Sim {step}: {s['status']}" + (f", {s['seconds']:.2f} s" if s["seconds"] is not None else "")
                      + (f" ({s['message']})" if s.get("message") else ""), flush=True)
            p2s = {"config": p2s_config, "steps": steps}
            if all(steps[s]["status"] == "ok" for s in steps):
                p2s["seconds"] = sum(steps[s]["seconds"] for s in steps)
                people3d = read_pose3d(project / "pose-3d", truth.skeleton.joints)
                p2s.update(common_joint_scores(people3d, truth, frames, joint_idx))
                p2s["trc_files"] = len(list((project / "pose-3d").glob("*.trc")))
                print(f"  Pose2Sim: {p2s['seconds']:.2f} s, MPJPE {p2s['mpjpe_mm']:.1f} mm (21 joints), "
                      f"{p2s['trc_files']} people written", flush=True)
            run = {"cameras": C, "people": args.people, "frames": args.frames, "poses_per_frame": poses,
                   "project": str(project), "skeletrack": sk, "pose2sim": p2s}
            if args.whole_process:
                run["whole_process"] = whole_process(project, args.pose2sim_python, env, args.whole_process)
                w = run["whole_process"]
                print(f"  whole process (median of {args.whole_process}): skeletrack reconstruct --no-refine "
                      f"{w['skeletrack_s']:.2f} s, Pose2Sim personAssociation + triangulation {w['pose2sim_s']:.2f} s: "
                      f"{w['pose2sim_s'] / w['skeletrack_s']:.1f}x (run by run {min(w['ratio_pairs']):.1f}-"
                      f"{max(w['ratio_pairs']):.1f}x)", flush=True)
            report["runs"].append(run)
    finally:
        if tmp is not None:
            tmp.cleanup()

    print("\n## time (seconds for all frames; ms per frame in brackets)")
    head = (f"{'cams':>4s} {'poses':>6s} | {'skeletrack':>16s} | {'P2S assoc':>12s} {'P2S triang':>12s} "
            f"{'P2S total':>16s} | {'ratio':>7s}")
    print(head)
    print("-" * len(head))
    for r in report["runs"]:
        sk = r["skeletrack"]["per-frame"]
        st = r["pose2sim"]["steps"]
        F = r["frames"]

        def cell(s):
            if s["status"] == "ok":
                return f"{s['seconds']:12.2f}"
            done = s.get("frames_done")
            return f"{'DNF' if s['status'] == 'did not finish' else s['status']:>7s}" + (
                f"{done:>3d}/{F:<2d}" if done is not None else "     ")
        total = r["pose2sim"].get("seconds")
        ratio = f"{total / sk['seconds']:7.0f}x" if total else "      -"
        tot = f"{total:8.2f} ({1e3 * total / F:5.0f})" if total else f"{'did not finish':>16s}"
        print(f"{r['cameras']:4d} {r['poses_per_frame']:6.1f} | {sk['seconds']:7.2f} ({1e3 * sk['seconds'] / F:5.1f}) | "
              f"{cell(st['personAssociation'])} {cell(st['triangulation'])} {tot} | {ratio}")
    print("(skeletrack: reading + correction + association + triangulation, per-frame pipeline; Pose2Sim: its two "
          "steps, each timed around the call; DNF n/F: killed at the timeout with its progress bar at frame n)")

    print("\n## accuracy against truth.json (21 joints of Pose2Sim's BODY_25, Hungarian per frame, 0.5 m gate)")
    head = (f"{'cams':>4s} {'method':24s} {'MPJPE mm':>9s} {'matched':>8s} {'missed':>7s} {'false +':>7s} "
            f"{'coverage':>8s} {'F1 (25 j)':>9s}")
    print(head)
    print("-" * len(head))
    for r in report["runs"]:
        rows = [("skeletrack per-frame", r["skeletrack"]["per-frame"]),
                ("skeletrack full pipeline", r["skeletrack"]["full pipeline"]),
                ("Pose2Sim", r["pose2sim"])]
        for name, m in rows:
            if "mpjpe_mm" not in m:
                print(f"{r['cameras']:4d} {name:24s} {'(no output: did not finish)':>40s}")
                continue
            f1 = f"{m['association_f1']:9.4f}" if "association_f1" in m else f"{'-':>9s}"
            print(f"{r['cameras']:4d} {name:24s} {m['mpjpe_mm']:9.1f} {m['matched']:8d} {m['missed']:7d} "
                  f"{m['false_positives']:7d} {m['joint_coverage']:8.3f} {f1}")
    if args.whole_process:
        imports = import_time(args.whole_process)
        report["import_pipeline_s"] = imports
        print(f"\nimport skeletrack.pipeline: {statistics.median(imports):.3f} s (python -X importtime, median of "
              f"{len(imports)}: {min(imports):.3f}-{max(imports):.3f})")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(report, fh, indent=1, default=float)
    return 0


def whole_process(project: Path, pose2sim_python: str, env: dict, runs: int) -> dict:
    """Median wall seconds of each tool run as a whole process on ``project`` (skeletrack on a copy,
    so that the two never read each other's outputs).

    Both run from compiled bytecode, as ``pip install`` leaves a package: Pose2Sim's environment
    has its ``.pyc`` files, and skeletrack's are compiled here first, since an editable install
    under ``PYTHONDONTWRITEBYTECODE`` would otherwise compile its sources on every run.
    One untimed run of each loads the files into the page cache (and, for skeletrack, makes sure
    numba's kernel cache is in place); then the two alternate, run by run."""
    copy = project.with_name(project.name + "_skeletrack")
    if copy.exists():
        shutil.rmtree(copy)
    shutil.copytree(project, copy, ignore=shutil.ignore_patterns("pose-3d", "pose-associated"))
    sk_cmd = [sys.executable, "-m", "skeletrack", "reconstruct", str(copy), "--no-refine", "-q"]
    p2s_cmd = [pose2sim_python, "-c", "from Pose2Sim import Pose2Sim; Pose2Sim.personAssociation(); "
                                      "Pose2Sim.triangulation()"]

    def timed(cmd, cwd):
        t0 = time.perf_counter()
        subprocess.run(cmd, cwd=cwd, env=env, check=True, capture_output=True)
        return time.perf_counter() - t0

    import skeletrack

    subprocess.run([sys.executable, "-m", "compileall", "-q", str(Path(skeletrack.__file__).parent)], check=True)
    timed(sk_cmd, copy)
    timed(p2s_cmd, project)
    sk, p2s = [], []
    for _ in range(runs):  # alternating: a shared machine's speed drifts between runs
        sk.append(timed(sk_cmd, copy))
        p2s.append(timed(p2s_cmd, project))
    return {"skeletrack_s": statistics.median(sk), "pose2sim_s": statistics.median(p2s), "skeletrack_runs": sk,
            "pose2sim_runs": p2s, "ratio_pairs": [b / a for a, b in zip(sk, p2s)]}


def import_time(runs: int) -> list[float]:
    """``python -X importtime -c "import skeletrack.pipeline"``: the total, seconds, per run."""
    out = []
    for _ in range(max(runs, 3)):
        done = subprocess.run([sys.executable, "-X", "importtime", "-c", "import skeletrack.pipeline"],
                              capture_output=True, text=True, check=True)
        last = [ln for ln in done.stderr.splitlines() if ln.rstrip().endswith("| skeletrack.pipeline")][-1]
        out.append(int(last.split("|")[1]) / 1e6)
    return out


if __name__ == "__main__":
    sys.exit(main())
