"""Runs one of Pose2Sim's steps after triangulation on a trial, in Pose2Sim's own virtual environment.

Called by ``benchmarks/pose2sim_steps.py`` through a subprocess; it imports Pose2Sim only (never
skeletrack, which lives in another environment)::

    python _pose2sim_steps_worker.py TRIAL STEP --json OUT

``STEP`` is ``filtering``, ``markerAugmentation`` or ``kinematics``. From inside the trial folder,
as Pose2Sim is documented to run, it calls ``Pose2Sim.<STEP>(config)`` with ``config`` the trial's
``Config.toml`` chain (the trial's file and those of the folders above it while each has one,
merged table by table, the deeper file winning) and ``project_dir`` the trial: Pose2Sim 0.10 merges
two levels only, and its multi-person demo session keeps ``display_figures = false`` in the session's
file, three levels up (without it ``filtering()`` waits for a window to be closed). It writes to OUT
whether the call returned, its wall time, the error if any, and the files it created or changed in
the trial.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import traceback
from pathlib import Path

STEPS = ("filtering", "markerAugmentation", "kinematics")


def merged_config(trial: Path) -> tuple[dict, list[str]]:
    """The Config.toml chain of ``trial``, top first, merged with the deeper file winning."""
    import rtoml

    chain, here = [], trial
    while (here / "Config.toml").is_file():
        chain.append(here / "Config.toml")
        here = here.parent
    merged: dict = {}

    def merge(base: dict, deeper: dict) -> None:
        for key, value in deeper.items():
            if isinstance(value, dict) and isinstance(base.get(key), dict):
                merge(base[key], value)
            else:
                base[key] = value

    for path in reversed(chain):
        merge(merged, rtoml.load(path))
    merged.setdefault("project", {})["project_dir"] = str(trial)
    return merged, [str(p) for p in reversed(chain)]


def snapshot(folder: Path) -> dict[str, float]:
    return {str(p.relative_to(folder)): p.stat().st_mtime for p in folder.rglob("*") if p.is_file()}


def run(trial: Path, step: str) -> dict:
    trial = trial.resolve()
    os.chdir(trial)
    before = snapshot(trial)
    config, chain = merged_config(trial)
    out = {"step": step, "trial": str(trial), "configs": chain}
    t0 = time.perf_counter()
    try:
        from Pose2Sim import Pose2Sim

        getattr(Pose2Sim, step)(config)
        out.update(ran=True, error=None)
    except Exception as exc:  # noqa: BLE001 - any failure of the step is the result reported
        out.update(ran=False, error=f"{type(exc).__name__}: {exc}", traceback=traceback.format_exc(limit=4))
    out["seconds"] = time.perf_counter() - t0
    after = snapshot(trial)
    out["written"] = sorted(p for p, t in after.items() if before.get(p) != t and not p.startswith("logs"))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("trial", type=Path)
    ap.add_argument("step", choices=STEPS)
    ap.add_argument("--json", type=Path, required=True)
    args = ap.parse_args(argv)
    out = args.json.resolve()  # before run() enters the trial
    result = run(args.trial, args.step)
    out.write_text(json.dumps(result, indent=1))
    return 0 if result["ran"] else 1


if __name__ == "__main__":
    sys.exit(main())
