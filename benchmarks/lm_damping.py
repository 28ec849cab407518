"""Levenberg-Marquardt's damping floor (``refinement.lambda_floor``): linear solves, time, result.

Every LM try is one linear solve of a whole window, and a rejected try costs as much as an accepted
one. This script refines the same tracks with several floors, each track in this process (no pool,
so that the times compare), and prints per floor: the LM tries (linear solves) and how many were
rejected, the outer iterations, the solve time per person-frame (minimum of ``--repeat`` runs),
the final graph error summed over tracks, how far the refined joints move from the first floor's
(``--floors``' first value, default 0: GTSAM's own damping, 1e-5 falling to 0), the smallest
damping LM tried, and the range of damping at which it accepted a step right after a rejection.

The tracks are those of the default pipeline on Shelf (4D Association's detections; ``DATA_DIR``
holds ``shelf/4da``), or on a synthetic preset with ``--preset``.

Usage::

    python benchmarks/lm_damping.py DATA_DIR [--floors 0 0.01 0.1] [--repeat 2]
    python benchmarks/lm_damping.py --preset lab [--frames 300]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import re
import sys
import tempfile
import time

import numpy as np

from _common import add_config_args, config_from_args, machine, pipeline_problems, read_shelf, shelf_root, source_state
import skeletrack.refinement as refinement


def lm_trace(problem, params) -> tuple[list[float], list[bool]]:
    """The damping of every LM try over one track's solves and whether it was rejected, from
    GTSAM's TRYLAMBDA trace.

    GTSAM prints the trace from C++ to file descriptor 1 (each line ended with a flush); it is sent
    to a temporary file.
    """
    original = refinement._lm_params

    def traced(p, iterations):
        lm = original(p, iterations)
        lm.setVerbosityLM("TRYLAMBDA")
        return lm

    sys.stdout.flush()
    with tempfile.TemporaryFile(mode="w+") as tmp:
        saved = os.dup(1)
        os.dup2(tmp.fileno(), 1)
        refinement._lm_params = traced
        try:
            refinement.refine_track(problem, params)
        finally:
            refinement._lm_params = original
            sys.stdout.flush()
            os.dup2(saved, 1)
            os.close(saved)
        tmp.seek(0)
        text = tmp.read()
    lambdas, rejected = [], []
    for line in text.splitlines():
        m = re.match(r"trying lambda = (\S+)", line)
        if m:
            lambdas.append(float(m.group(1)))
            rejected.append(False)
        elif line.startswith("increasing lambda") and rejected:
            rejected[-1] = True
    return lambdas, rejected


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("data_dir", nargs="?", help="folder holding shelf/4da (or give --preset)")
    ap.add_argument("--preset", help="a synthetic preset instead of Shelf")
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--floors", type=float, nargs="+", default=[0.0, 0.01, 0.1])
    ap.add_argument("--repeat", type=int, default=2)
    add_config_args(ap)
    args = ap.parse_args(argv)
    if args.repeat < 1:
        ap.error("--repeat must be >= 1")
    if args.preset and args.data_dir:
        ap.error("give DATA_DIR (Shelf) or --preset, not both")
    config = config_from_args(args)
    try:
        variants = [dataclasses.replace(config.refinement, lambda_floor=f) for f in args.floors]
    except ValueError as e:
        ap.error(f"--floors: {e}")
    if args.preset:
        from skeletrack.synthetic import make_scene

        seq = make_scene(args.preset, seed=args.seed, frames=args.frames).detections
        where = f"preset {args.preset!r} seed {args.seed}, {args.frames} frames"
    elif args.data_dir:
        root = shelf_root(args.data_dir)
        if not root.is_dir():
            ap.error(f"{root} is not a folder: give the folder that holds shelf/4da, or --preset")
        seq = read_shelf(args.data_dir)
        where = "Shelf (4D Association's detections)"
    else:
        ap.error("give DATA_DIR (holding shelf/4da) or --preset")
    print(f"# {machine()}\n# {source_state()}\n# {where}; each track refined in this process; "
          f"time: minimum of {args.repeat} runs")
    problems = pipeline_problems(seq, config)
    person_frames = sum(len(p.frames) for p in problems)
    print(f"{len(problems)} tracks, {person_frames} person-frames")
    print(f"{'floor':>8s} {'tries':>6s} {'rejected':>8s} {'iters':>6s} {'ms/pf':>7s} {'final error':>12s} "
          f"{'max move mm':>11s} {'least tried':>11s} {'accepted after rejection':>24s}   "
          "per track: iterations / final error")
    reference = None
    for floor, params in zip(args.floors, variants):
        seconds, tries, rejected, iters, error, points, per_track = 0.0, 0, 0, 0, 0.0, [], []
        least, after = np.inf, []
        for problem in problems:
            best = np.inf
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                res = refinement.refine_track(problem, params)
                pts = res.points
                best = min(best, time.perf_counter() - t0)
            seconds += best
            lambdas, rej = lm_trace(problem, params)
            tries, rejected = tries + len(lambdas), rejected + sum(rej)
            iters, error = iters + res.iterations, error + res.final_error
            least = min([least, *lambdas])
            after += [lam for lam, r, before in zip(lambdas[1:], rej[1:], rej[:-1]) if before and not r]
            points.append(pts)
            per_track.append(f"{res.iterations}/{res.final_error:.0f}")
        if reference is None:
            reference = points
        move = max((float(np.nanmax(np.linalg.norm(p - q, axis=-1))) if np.isfinite(p).any() else 0.0)
                   for p, q in zip(points, reference)) * 1e3
        span = f"{min(after):g} - {max(after):g}" if after else "-"
        print(f"{floor:8g} {tries:6d} {rejected:8d} {iters:6d} {seconds * 1e3 / person_frames:7.2f} {error:12.1f} "
              f"{move:11.2f} {least:11g} {span:>24s}   {' '.join(per_track)}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
