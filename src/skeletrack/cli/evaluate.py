"""``evaluate``, ``synth`` and ``demo``: ground truth, the synthetic scenes that have it, and a
reconstruction scored against it."""

from __future__ import annotations

import argparse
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
    e.add_argument("--align", nargs=2, metavar=("USED", "REFERENCE"),
                   help="first carry the skeletons from the frame of the calibration USED for the reconstruction "
                   "(e.g. OUT.calibration.toml from --refine-calibration) into REFERENCE's (the true or "
                   "published calibration): the similarity that maps USED's camera centres onto REFERENCE's")
    e.set_defaults(func=cmd_evaluate)


def cmd_evaluate(args) -> int:
    from ..evaluation import evaluate_files
    from ..skeleton import HEAD_MODELS

    rec, out = args.reconstruction, Path(args.reconstruction)
    if args.align:
        rec, line = _aligned(out, *args.align)
        print(line)
    report = evaluate_files(rec, args.truth, frame_offset=args.frame_offset, head=HEAD_MODELS[args.head])
    print(_report_text(report))
    refined = out.with_name(out.stem + ".calibration.toml")
    if not args.align and refined.is_file():
        print(f"note: {refined} beside it is a self-calibrated rig, which keeps its starting calibration's "
              f"position, orientation and scale; to score in the truth's frame: --align {refined} REFERENCE")
    return 0


def _aligned(out: Path, used: str, reference: str):
    """``--align USED REFERENCE``: OUT.json's reconstruction carried into REFERENCE's frame, and a
    line saying by what similarity and how far USED's cameras are from REFERENCE's after it."""
    import numpy as np

    from ..io import read_calibration
    from ..io.reconstruction import read_reconstruction
    from ..selfcal import align_reconstruction
    from ..selfcal.report import rotation_angle_deg

    rigs = []
    for path in (used, reference):
        if not Path(path).exists():
            raise InputError(f"{path}: --align: no such calibration")
        rigs.append(read_calibration(path))
    rec = read_reconstruction(out)
    if set(rec.cameras) != set(rigs[0].names):
        raise InputError(f"--align {used}: its cameras {list(rigs[0].names)} are not those {out} was "
                         f"reconstructed with ({list(rec.cameras)})")
    try:
        rec, (s, Q, p), err = align_reconstruction(rec, *rigs)
    except InputError as exc:
        raise InputError(f"--align {used} {reference}: {exc}") from None
    angle = rotation_angle_deg(Q, np.eye(3))
    return rec, (f"aligned: the skeletons carried from {used}'s frame into {reference}'s (scale {s:.4f}, "
                 f"rotation {angle:.3f} deg, translation {100 * np.linalg.norm(p):.1f} cm); {used}'s cameras are "
                 f"then within {err['rotation_deg'].max():.3f} deg, {100 * err['centre_m'].max():.2f} cm and "
                 f"focal {100 * err['focal'].max():.2f} % of {reference}'s")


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
    s.add_argument("--calibration-error", metavar="DEG,METRES[,FOCAL]",
                   help="write the calibration wrong: every camera turned by DEG degrees and moved by METRES, "
                   "its focal length scaled by 1 +- FOCAL (e.g. 2,0.1,0.03); the true one goes to "
                   "truth_calibration.toml")
    s.add_argument("--time-offsets", type=int, metavar="MAX_FRAMES",
                   help="put the cameras out of step: each but the first by a whole number of frames in "
                   "[-MAX_FRAMES, MAX_FRAMES] (the true offsets go to truth_calibration.toml)")
    s.add_argument("--out", required=True, metavar="DIR")
    s.set_defaults(func=cmd_synth)


def _speed_range(text: str) -> tuple[float, float]:
    """``MIN,MAX`` (m/s) for ``--run-speed``."""
    try:
        low, high = (float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected MIN,MAX in m/s (e.g. 8,9.5); got {text!r}") from None
    return low, high
def _calibration_error(text: str | None) -> dict:
    """``--calibration-error DEG,METRES[,FOCAL]`` as make_scene's keyword arguments."""
    if text is None:
        return {}
    parts = text.split(",")
    try:
        values = [float(p) for p in parts]
    except ValueError:
        values = []
    if len(values) not in (2, 3) or not all(v >= 0 and v == v and v != float("inf") for v in values):
        raise InputError(f"--calibration-error wants DEG,METRES[,FOCAL], numbers >= 0 (e.g. 2,0.1,0.03); got {text!r}")
    keys = ("rotation_error_deg", "translation_error_m", "focal_error")
    return dict(zip(keys, values))


def cmd_synth(args) -> int:
    from ..project import write_scene
    from ..synthetic import make_scene

    overrides = {}
    for key, name in (("people", "people"), ("cameras", "cameras"), ("frames", "frames"), ("fps", "fps"),
                      ("run_speed", "run_speed_mps"), ("max_accel", "max_accel_mps2")):
        value = getattr(args, key)
        if value is not None:
            overrides[name] = value
    overrides.update(_calibration_error(args.calibration_error))
    if args.time_offsets is not None:
        if args.time_offsets < 0:
            raise InputError(f"--time-offsets wants a whole number of frames >= 0; got {args.time_offsets}")
        overrides["time_offset_max_frames"] = args.time_offsets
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


#: The file that marks a folder as written by ``skeletrack demo`` (which may then write it again).
DEMO_MARK = "skeletrack-demo.txt"
DEMO_DIR = "skeletrack-demo"


def add_demo(sub, shared: Parents) -> None:
    """The ``demo`` subcommand's parser."""
    d = sub.add_parser("demo", parents=[shared.common, shared.configuration],
                       help="run the whole pipeline on a bundled synthetic scene",
                       description="Generate a small synthetic scene, write it as a Pose2Sim project, reconstruct it "
                       "from disk, score it, and draw one frame; the folder stays, with the commands that render "
                       "and plot the whole sequence.")
    d.add_argument("--out", metavar="DIR", default=DEMO_DIR,
                   help=f"the folder to write (default: ./{DEMO_DIR}/); new, empty, or a previous demo's")
    d.add_argument("--seed", type=int, default=0)
    d.set_defaults(func=cmd_demo)


def cmd_demo(args) -> int:
    import shlex

    from ..evaluation import evaluate_files
    from ..io import read_calibration, read_detections
    from ..io.reconstruction import write_reconstruction
    from ..project import write_scene
    from ..synthetic import make_scene

    t0 = time.perf_counter()
    out_dir = Path(args.out)
    _check_demo_folder(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / DEMO_MARK).write_text("A folder written by `skeletrack demo` (which may write it again).\n")
    scene = make_scene("demo", seed=args.seed)
    paths = write_scene(scene, out_dir)
    print(f"skeletrack demo: a synthetic scene of {len(scene.person_ids)} people walking, seen by "
          f"{len(scene.rig)} cameras for {len(scene.detections)} frames, with detector noise, "
          f"missing joints, swaps, splits and false positives")
    print(f"  written as a Pose2Sim project in {out_dir}/")
    rig = read_calibration(paths["calibration"])
    seq = read_detections(paths["detections"], rig)
    seq.fps = scene.fps  # the project's Config.toml gives it, as reconstruct PROJECT reads it
    rec, seconds = run_reconstruct(seq, configuration(args), args.quiet)
    out = write_reconstruction(rec, out_dir / "reconstruction.json")
    print("reconstruction:")
    for line in summary_lines(rec, seconds):
        print("  " + line)
    print("accuracy against the scene's ground truth:")
    for line in _report_text(evaluate_files(out, paths["truth"])).splitlines():
        print("  " + line)
    frame = rec.frames[len(rec.frames) // 2]
    picture = _demo_picture(rec, rig, frame, out_dir / f"frame{frame}.png")
    q = shlex.quote
    plot_note = "" if _has("matplotlib") else '  # needs matplotlib: pip install "skeletrack[viz]"'
    commands = [f"skeletrack render {q(str(out))} {q(str(out_dir))} -o {q(str(out_dir / 'demo.mp4'))}",
                f"skeletrack plot skeletons {q(str(out))} {q(str(out_dir))} -o {q(str(out_dir / 'skeletons.png'))}"
                + plot_note]
    print(f"look at it: {picture} (frame {frame}, every camera, the skeletons reprojected with their ids);")
    print("the whole sequence as a video, and the 3D skeletons of three frames:")
    for command in commands:
        print("  " + command)
    (out_dir / DEMO_MARK).write_text(
        "A folder written by `skeletrack demo` (which may write it again):\n"
        f"  calibration/, pose/, Config.toml: the scene as a Pose2Sim project; truth.json: its ground truth\n"
        f"  reconstruction.json: skeletrack's reconstruction; {picture.name}: one frame drawn\n"
        "Render and plot it:\n" + "".join(f"  {c}\n" for c in commands))
    print(f"demo finished in {time.perf_counter() - t0:.1f} s")
    return 0


def _check_demo_folder(out_dir: Path) -> None:
    """A new or empty folder, or a previous demo's: never someone else's files."""
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError("the demo writes a folder, and this is a file: give another --out DIR", out_dir)
    if out_dir.is_dir() and any(out_dir.iterdir()) and not (out_dir / DEMO_MARK).is_file():
        raise InputError(f"not empty and not a previous demo's folder (no {DEMO_MARK}): give a new or empty "
                         "--out DIR", out_dir)


def _demo_picture(rec, rig, frame: int, path: Path) -> Path:
    """The grid of every camera at one frame, skeletons reprojected (viz.render.render_grid), as PNG."""
    import cv2

    from ..io.export import atomic_write_bytes
    from ..viz.render import render_grid

    ok, data = cv2.imencode(".png", render_grid(rec, rig, frame, width=480))
    if not ok:
        raise InputError("could not encode the picture", path)
    return atomic_write_bytes(path, data.tobytes())


def _has(module: str) -> bool:
    import importlib.util

    return importlib.util.find_spec(module) is not None
