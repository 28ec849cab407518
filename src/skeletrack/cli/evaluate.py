"""``evaluate``, ``synth`` and ``demo``: ground truth, the synthetic scenes that have it, and a
reconstruction scored against it."""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from ..errors import InputError
from .flags import Parents
from .inputs import configuration
from .run import run_reconstruct, summary_lines

__all__ = ["add_evaluate", "add_synth", "add_demo"]


def add_evaluate(sub, shared: Parents) -> None:
    """The ``evaluate`` subcommand's parser."""
    e = sub.add_parser("evaluate", parents=[shared.common],
                       help="score a reconstruction against ground truth",
                       description="Score OUT.json against ground truth: a skeletrack truth file (from "
                       "`skeletrack synth`) gives MPJPE and association F1; Shelf/Campus ground truth "
                       "(gt.txt or actorsGT.mat) gives PCP per actor and part.")
    e.add_argument("reconstruction", metavar="OUT.json")
    e.add_argument("--truth", required=True, metavar="TRUTH")
    e.add_argument("--frame-offset", type=int, default=0, metavar="N",
                   help="truth frame = reconstruction frame + N (300 for actorsGT.mat with 4D Association's detections)")
    e.add_argument("--head", choices=("facing", "axis"), default="facing",
                   help="Shelf/Campus head model (skeletrack.skeleton.HeadModel): 'facing' (the field's, default) or 'axis'")
    e.set_defaults(func=cmd_evaluate)


def cmd_evaluate(args) -> int:
    from ..evaluation import evaluate_files
    from ..skeleton import HEAD_MODELS

    report = evaluate_files(args.reconstruction, args.truth, frame_offset=args.frame_offset, head=HEAD_MODELS[args.head])
    print(_report_text(report))
    return 0


def _report_text(report) -> str:
    return report.format_table() if hasattr(report, "format_table") else str(report)


def add_synth(sub, shared: Parents) -> None:
    """The ``synth`` subcommand's parser."""
    s = sub.add_parser("synth", parents=[shared.common],
                       help="write a synthetic scene (Pose2Sim layout + truth)",
                       description="Write a seeded synthetic scene: calibration/*.toml, pose/<camera>_json/*.json and truth.json.")
    s.add_argument("--preset", default="demo", help="table1, lab, pitch, sprint, demo or clean")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--people", type=int)
    s.add_argument("--cameras", type=int)
    s.add_argument("--frames", type=int)
    s.add_argument("--fps", type=float, metavar="HZ", help="frame rate of the scene (written to its Config.toml)")
    s.add_argument("--run-speed", type=_speed_range, metavar="MIN,MAX", help="speeds of the running bouts, m/s")
    s.add_argument("--max-accel", type=float, metavar="MPS2",
                   help="largest acceleration of a person (speeding up, braking, turning), m/s^2")
    s.add_argument("--out", required=True, metavar="DIR")
    s.set_defaults(func=cmd_synth)


def _speed_range(text: str) -> tuple[float, float]:
    """``MIN,MAX`` (m/s) for ``--run-speed``."""
    try:
        low, high = (float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected MIN,MAX in m/s (e.g. 8,9.5); got {text!r}") from None
    return low, high


def cmd_synth(args) -> int:
    from ..project import write_scene
    from ..synthetic import make_scene

    overrides = {}
    for key, name in (("people", "people"), ("cameras", "cameras"), ("frames", "frames"), ("fps", "fps"),
                      ("run_speed", "run_speed_mps"), ("max_accel", "max_accel_mps2")):
        value = getattr(args, key)
        if value is not None:
            overrides[name] = value
    try:
        scene = make_scene(args.preset, seed=args.seed, **overrides)
    except ValueError as exc:
        raise InputError(str(exc)) from None
    paths = write_scene(scene, args.out)
    print(f"wrote preset {args.preset!r} (seed {args.seed}): {len(scene.rig)} cameras, "
          f"{len(scene.detections)} frames, {len(scene.person_ids)} people")
    for what, path in paths.items():
        print(f"  {what}: {path}")
    return 0


def add_demo(sub, shared: Parents) -> None:
    """The ``demo`` subcommand's parser."""
    d = sub.add_parser("demo", parents=[shared.common, shared.configuration],
                       help="run the whole pipeline on a bundled synthetic scene",
                       description="Generate a small synthetic scene, reconstruct it from disk and score it.")
    d.add_argument("--out", metavar="DIR", help="keep the scene and results here (default: a temporary folder)")
    d.add_argument("--seed", type=int, default=0)
    d.set_defaults(func=cmd_demo)


def cmd_demo(args) -> int:
    from ..evaluation import evaluate_files
    from ..io import read_calibration, read_detections
    from ..io.reconstruction import write_reconstruction
    from ..project import write_scene
    from ..synthetic import make_scene

    t0 = time.perf_counter()
    tmp = None
    if args.out is None:
        tmp = tempfile.TemporaryDirectory(prefix="skeletrack-demo-")
        out_dir = Path(tmp.name)
    else:
        out_dir = Path(args.out)
    try:
        scene = make_scene("demo", seed=args.seed)
        paths = write_scene(scene, out_dir)
        print(f"skeletrack demo: a synthetic scene of {len(scene.person_ids)} people walking, seen by "
              f"{len(scene.rig)} cameras for {len(scene.detections)} frames, with detector noise, "
              f"missing joints, swaps, splits and false positives")
        print(f"  written as a Pose2Sim project in {out_dir}")
        rig = read_calibration(paths["calibration"])
        seq = read_detections(paths["detections"], rig)
        seq.fps = scene.fps  # the project's Config.toml gives it, as reconstruct PROJECT reads it
        rec, seconds = run_reconstruct(seq, configuration(args), args.quiet)
        out = out_dir / "reconstruction.json"
        write_reconstruction(rec, out)
        print("reconstruction:")
        for line in summary_lines(rec, seconds):
            print("  " + line)
        print("accuracy against the scene's ground truth:")
        for line in _report_text(evaluate_files(out, paths["truth"])).splitlines():
            print("  " + line)
        if tmp is None:
            print(f"  output: {out}")
        print(f"demo finished in {time.perf_counter() - t0:.1f} s")
    finally:
        if tmp is not None:
            tmp.cleanup()
    return 0
