"""Runs one Pose2Sim step on a project, in Pose2Sim's own virtual environment.

Called by ``benchmarks/pose2sim_compare.py`` through a subprocess; it imports Pose2Sim only (never
skeletrack, which lives in another environment). Two commands:

- ``config PROJECT --frames F --fps FPS [--undistort] [--set SECTION.KEY=VALUE ...]``: write
  ``PROJECT/Config.toml`` from Pose2Sim's own multi-person template (``Demo_MultiPerson``) with the
  settings of the comparison (multi-person, BODY_25, frame range ``[0, F]``, the frame rate; the
  template's thresholds otherwise), and print the settings that matter as one JSON line;
- ``run PROJECT STEP --json OUT``: from inside PROJECT (as Pose2Sim is documented to run), call
  ``Pose2Sim.<STEP>()`` (``personAssociation`` or ``triangulation``) and write its wall time,
  measured around the call alone (imports excluded), to OUT.

Usage::

    python _pose2sim_worker.py config DIR --frames 30 --fps 30
    python _pose2sim_worker.py run DIR personAssociation --json out.json
"""

from __future__ import annotations

import argparse
import ast
import json
import os
import sys
import time
from pathlib import Path

STEPS = ("personAssociation", "triangulation")


def write_config(project: Path, frames: int, fps: float, undistort: bool, sets: list[str]) -> dict:
    import rtoml
    import Pose2Sim

    template = Path(Pose2Sim.__file__).resolve().parent / "Demo_MultiPerson" / "Config.toml"
    cfg = rtoml.load(template)
    cfg["project"]["multi_person"] = True
    cfg["project"]["frame_range"] = [0, int(frames)]
    cfg["project"]["frame_rate"] = int(round(fps))
    cfg["pose"]["pose_model"] = "BODY_25"
    cfg["triangulation"]["undistort_points"] = bool(undistort)
    for item in sets:
        key, _, value = item.partition("=")
        if value.strip().lower() in ("true", "false"):  # TOML's spelling
            parsed = value.strip().lower() == "true"
        else:
            try:
                parsed = ast.literal_eval(value)
            except (ValueError, SyntaxError):
                parsed = value
        *path, name = key.split(".")
        node = cfg
        for part in path:
            node = node.setdefault(part, {})
        node[name] = parsed
    with open(project / "Config.toml", "w") as fh:
        rtoml.dump(cfg, fh)
    tri, pa = cfg["triangulation"], cfg["personAssociation"]["multi_person"]
    return {
        "template": str(template), "pose2sim_version": Pose2Sim.__version__,
        "multi_person": cfg["project"]["multi_person"], "frame_range": cfg["project"]["frame_range"],
        "frame_rate": cfg["project"]["frame_rate"], "pose_model": cfg["pose"]["pose_model"],
        "reconstruction_error_threshold": pa.get("reconstruction_error_threshold"),
        "min_affinity": pa.get("min_affinity"),
        "reproj_error_threshold_triangulation": tri.get("reproj_error_threshold_triangulation"),
        "likelihood_threshold_triangulation": tri.get("likelihood_threshold_triangulation"),
        "min_cameras_for_triangulation": tri.get("min_cameras_for_triangulation"),
        "undistort_points": tri.get("undistort_points"), "handle_LR_swap": tri.get("handle_LR_swap", False),
        "interpolation": tri.get("interpolation"), "fill_large_gaps_with": tri.get("fill_large_gaps_with"),
        "min_chunk_size": tri.get("min_chunk_size"),
    }


def run_step(project: Path, step: str) -> dict:
    os.chdir(project)
    t0 = time.perf_counter()
    from Pose2Sim import Pose2Sim

    imported = time.perf_counter() - t0
    t0 = time.perf_counter()
    getattr(Pose2Sim, step)()
    seconds = time.perf_counter() - t0
    import resource

    max_rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # Linux: KiB
    return {"step": step, "seconds": seconds, "import_s": imported, "max_rss_mb": max_rss_mb}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True)
    c = sub.add_parser("config")
    c.add_argument("project", type=Path)
    c.add_argument("--frames", type=int, required=True)
    c.add_argument("--fps", type=float, required=True)
    c.add_argument("--undistort", action="store_true")
    c.add_argument("--set", action="append", default=[])
    r = sub.add_parser("run")
    r.add_argument("project", type=Path)
    r.add_argument("step", choices=STEPS)
    r.add_argument("--json", type=Path, required=True)
    args = ap.parse_args(argv)
    if args.command == "config":
        print(json.dumps(write_config(args.project, args.frames, args.fps, args.undistort, args.set)))
        return 0
    out = run_step(args.project.resolve(), args.step)
    args.json.write_text(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
