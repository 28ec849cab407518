"""Pose2Sim's multi-person demo session with skeletrack in place of association and triangulation,
then Pose2Sim's own next steps on skeletrack's files.

1. The demo session (``../shared/data/pose2sim_demo/S00_Demo_Session``, ``--session``) is copied as
   it is into a work folder, less Pose2Sim's results (``pose-associated/``, ``pose-3d/``), and
   ``skeletrack reconstruct <trial>`` runs on each trial with no flag, as a whole process: the
   calibration one folder above the participant, the frame rate and the pose model from the
   session's ``Config.toml``, the layout checked against the poses.
2. Participants 1 and 2 of skeletrack's ``.trc`` are compared with Pose2Sim's own ``.trc`` of the
   same names, which the session ships: per marker of Pose2Sim's model and frame, the distance
   (mean, median, 95th percentile); criterion 1 of issue 16 is a mean under 50 mm.
3. In Pose2Sim's own virtual environment (``--pose2sim-python``, default ``$POSE2SIM_PYTHON`` or
   ``/work/pose2sim-venv/bin/python``; see ``benchmarks/_pose2sim_steps_worker.py``), on two copies
   of the reconstructed session: ``Pose2Sim.filtering()`` then ``Pose2Sim.markerAugmentation()``,
   and ``markerAugmentation()`` alone on skeletrack's unfiltered files (skeletrack's refinement
   already smooths). For each step: whether it ran, its time, the files it wrote or changed.
   ``kinematics()`` needs OpenSim, which pip does not install, and is not run.

Install Pose2Sim (once; never a dependency of skeletrack)::

    python3 -m venv /work/pose2sim-venv && /work/pose2sim-venv/bin/pip install pose2sim==0.10.49

Usage (from the repository root, in skeletrack's environment)::

    python benchmarks/pose2sim_steps.py [--session DIR] [--pose2sim-python PY] [--workdir DIR]
        [--timeout-min 10] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from _common import machine, source_state
from skeletrack.io import read_trc
from skeletrack.io.session import find_trials

HERE = Path(__file__).resolve().parent
WORKER = HERE / "_pose2sim_steps_worker.py"
DEFAULT_SESSION = HERE.parent.parent / "shared" / "data" / "pose2sim_demo" / "S00_Demo_Session"
LIMIT_MM = 50.0


def default_python() -> str:
    return os.environ.get("POSE2SIM_PYTHON", "/work/pose2sim-venv/bin/python")


def reconstruct(trial: Path) -> dict:
    """``skeletrack reconstruct TRIAL`` as a whole process, with no flag."""
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "skeletrack", "reconstruct", "-q", str(trial)], capture_output=True,
                       text=True)
    seconds = time.perf_counter() - t0
    persons = next((ln for ln in r.stdout.splitlines() if ln.startswith("Pose2Sim persons:")), "")
    return {"trial": str(trial), "exit_code": r.returncode, "seconds": seconds, "persons": persons,
            "stderr": r.stderr.strip()[-2000:], "trc": sorted(p.name for p in (trial / "pose-3d").glob("*.trc"))}


def compare(ours: Path, theirs: Path) -> dict:
    """Distances between two .trc files over the markers of ``theirs``, frame by input frame."""
    a, b = read_trc(ours), read_trc(theirs)
    missing = [m for m in b.markers if m not in a.markers]
    if missing:
        return {"ours": ours.name, "theirs": theirs.name, "error": f"markers missing from ours: {missing}"}
    fa = a.orig_start_frame + np.arange(len(a.frame_numbers))
    fb = b.orig_start_frame + np.arange(len(b.frame_numbers))
    common, ia, ib = np.intersect1d(fa, fb, return_indices=True)
    idx = [a.markers.index(m) for m in b.markers]
    d_mm = np.linalg.norm(a.points[ia][:, idx] - b.points[ib], axis=-1) * 1e3  # (F, M)
    finite = d_mm[np.isfinite(d_mm)]
    per_marker = {m: float(np.nanmean(d_mm[:, k])) for k, m in enumerate(b.markers)}
    return {"ours": ours.name, "theirs": theirs.name, "frames": int(len(common)), "markers": len(b.markers),
            "rate": [a.rate, b.rate], "mean_mm": float(finite.mean()), "median_mm": float(np.median(finite)),
            "p95_mm": float(np.percentile(finite, 95)), "missing_share": float(1 - finite.size / d_mm.size),
            "worst_marker": max(per_marker, key=per_marker.get), "worst_marker_mm": max(per_marker.values())}


def pose2sim_step(python: str, trial: Path, step: str, timeout_s: float) -> dict:
    """One Pose2Sim step in its own process group (killed by its id at the timeout)."""
    out_json = trial.parent / f"_{trial.name}_{step}.json"
    log = trial.parent / f"_{trial.name}_{step}.log"
    env = dict(os.environ, MPLBACKEND="Agg", QT_QPA_PLATFORM="offscreen")
    with open(log, "w") as fh:
        proc = subprocess.Popen([python, str(WORKER), str(trial), step, "--json", str(out_json)], stdout=fh,
                                stderr=subprocess.STDOUT, env=env, start_new_session=True)
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
            return {"step": step, "ran": False, "error": f"did not finish in {timeout_s / 60:.0f} min", "log": str(log)}
    if not out_json.exists():
        tail = log.read_text(errors="replace").strip().splitlines()[-1:] or ["no output"]
        return {"step": step, "ran": False, "error": f"the worker failed (exit {proc.returncode}): {tail[0]}",
                "log": str(log)}
    res = json.loads(out_json.read_text())
    res["log"] = str(log)
    return res


def _rows(path: Path) -> str:
    """``"99 rows, NumFrames 100"`` of a .trc (Pose2Sim's own writer may disagree with itself)."""
    lines = path.read_text().split("\n")
    rows = sum(1 for ln in lines[5:] if ln.strip())
    declared = lines[2].split("\t")[2] if len(lines) > 2 and len(lines[2].split("\t")) > 2 else "?"
    return f"{rows} rows, NumFrames {declared}"


def describe(res: dict, trial: Path) -> list[str]:
    lines = [f"  {res['step']}(): {'ran' if res.get('ran') else 'FAILED'}"
             + (f" in {res['seconds']:.1f} s" if res.get("seconds") is not None else "")
             + (f" -- {res['error']}" if res.get("error") else "")]
    written = res.get("written", [])
    plots = [w for w in written if w.endswith(".png")]
    for w in written:
        if w.endswith(".trc"):
            lines.append(f"    wrote {w} ({_rows(trial / w)})")
        elif not w.endswith(".png"):
            lines.append(f"    wrote {w}")
    if plots:
        lines.append(f"    wrote {len(plots)} plots in {Path(plots[0]).parent}/")
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--session", type=Path, default=DEFAULT_SESSION)
    ap.add_argument("--pose2sim-python", default=default_python())
    ap.add_argument("--workdir", type=Path, help="keep the work here (default: a temporary folder, removed)")
    ap.add_argument("--timeout-min", type=float, default=10.0)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    if not args.session.is_dir():
        print(f"no session at {args.session}: pass --session (Pose2Sim's demo, see ../shared/data/README.md)")
        return 2
    tmp = None if args.workdir else tempfile.TemporaryDirectory(prefix="skeletrack-p2s-steps-")
    work = args.workdir or Path(tmp.name)
    report: dict = {"machine": machine(), "source": source_state(), "session": str(args.session)}
    print(f"pose2sim_steps: {machine()}; skeletrack {source_state()}")
    try:
        session = work / args.session.name
        if session.exists():
            shutil.rmtree(session)
        shutil.copytree(args.session, session, ignore=shutil.ignore_patterns("pose-associated", "pose-3d", "logs.txt"))
        report["trials"] = []
        ok = True
        for trial in find_trials(session):
            rel = trial.relative_to(session)
            print(f"\n{rel}: skeletrack reconstruct {rel} (no flags)")
            run = reconstruct(trial)
            print(f"  exit code {run['exit_code']} in {run['seconds']:.1f} s (whole process); {run['persons']}")
            if run["exit_code"] != 0:
                print(f"  {run['stderr']}")
                ok = False
                report["trials"].append({"reconstruct": run})
                continue
            entry = {"reconstruct": run, "against_pose2sim": []}
            reference = args.session / rel / "pose-3d"
            for n in (1, 2):
                theirs = sorted(p for p in reference.glob(f"{trial.name}_P{n}_*.trc") if "filt" not in p.name)
                ours = sorted((trial / "pose-3d").glob(f"{trial.name}_P{n}_*.trc"))
                if not theirs or not ours:
                    print(f"  participant {n}: no .trc to compare (ours {len(ours)}, Pose2Sim's {len(theirs)})")
                    ok = False
                    continue
                c = compare(ours[0], theirs[0])
                entry["against_pose2sim"].append(c)
                if "error" in c:
                    print(f"  participant {n}: {c['error']}")
                    ok = False
                    continue
                within = c["mean_mm"] < LIMIT_MM
                ok &= within
                print(f"  participant {n}: {c['ours']} vs Pose2Sim's {c['theirs']}: {c['frames']} frames, "
                      f"{c['markers']} markers, rate {c['rate'][0]:g}/{c['rate'][1]:g} Hz; distance mean "
                      f"{c['mean_mm']:.1f} mm, median {c['median_mm']:.1f}, p95 {c['p95_mm']:.1f} "
                      f"(worst marker {c['worst_marker']} {c['worst_marker_mm']:.1f}) -> "
                      f"{'within' if within else 'NOT within'} {LIMIT_MM:g} mm")
            report["trials"].append(entry)
            if not Path(args.pose2sim_python).exists():
                print(f"  Pose2Sim is not installed at {args.pose2sim_python}: filtering() and markerAugmentation() "
                      "not run (see the module docstring)")
                entry["pose2sim"] = "not installed"
                continue
            entry["pose2sim"] = {}
            runs = (("filtering, then markerAugmentation", ("filtering", "markerAugmentation")),
                    ("markerAugmentation on the unfiltered files", ("markerAugmentation",)))
            for k, (name, steps) in enumerate(runs, 1):
                base = work / f"pose2sim_run{k}"
                if base.exists():
                    shutil.rmtree(base)
                # The whole reconstructed session: Pose2Sim reads the trial's Config.toml chain.
                shutil.copytree(session, base / session.name)
                copy = base / session.name / rel
                print(f"  Pose2Sim {name} (in {args.pose2sim_python}):")
                results = []
                for step in steps:
                    res = pose2sim_step(args.pose2sim_python, copy, step, args.timeout_min * 60)
                    results.append(res)
                    print("\n".join(describe(res, copy)))
                    ok &= bool(res.get("ran"))
                entry["pose2sim"][name] = results
        report["ok"] = bool(ok)
        print(f"\n{'all ran, participants within' if ok else 'NOT all ran or within'} {LIMIT_MM:g} mm")
        if args.json:
            args.json.write_text(json.dumps(report, indent=1))
            print(f"wrote {args.json}")
        return 0 if ok else 1
    finally:
        if tmp is not None:
            tmp.cleanup()


if __name__ == "__main__":
    sys.exit(main())
