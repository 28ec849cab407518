"""``reconstruct``, ``compare`` and ``config``: the pipeline on an input, and its configuration."""

from __future__ import annotations

import argparse
import logging
import time
from pathlib import Path

from ..errors import InputError
from .calibrate import add_calibration_flags, refine_calibration
from .flags import LAYOUT, Parents
from .inputs import configuration, load_inputs
from .run import progress, run_reconstruct, summary_lines

__all__ = ["add_reconstruct", "add_compare", "add_config"]

log = logging.getLogger("skeletrack")


def add_reconstruct(sub, shared: Parents) -> None:
    """The ``reconstruct`` subcommand's parser."""
    r = sub.add_parser("reconstruct", parents=[shared.common, shared.inputs, shared.configuration, shared.execution],
                       help="2D detections + calibration -> 3D skeletons (OUT.json)",
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       description="Associate, triangulate and write 3D skeletons.",
                       epilog=LAYOUT + "\nexamples:\n"
                       "  skeletrack reconstruct --calibration calib.toml --detections pose/ -o out.json\n"
                       "  skeletrack reconstruct my_pose2sim_project/\n"
                       "  skeletrack reconstruct S00_Demo_Session/   # every trial of a Pose2Sim session\n")
    r.add_argument("project", nargs="?", metavar="PROJECT_DIR",
                   help="a Pose2Sim trial folder, or a session or participant folder (each trial in it)")
    r.add_argument("--no-refine", action="store_true", help="skip the factor-graph refinement: plain triangulation")
    r.add_argument("--stream", action="store_true",
                   help="write -o OUT.csv frame by frame in bounded memory (tracking and filters, no refinement)")
    r.add_argument("--fps", type=float, metavar="HZ",
                   help="frame rate of the input (default: from the input, or a project's Config.toml or videos)")
    r.add_argument("-o", "--output", metavar="OUT.json", help="output file (default for a project: pose-3d/skeletrack.json)")
    r.add_argument("--trc", metavar="DIR", help="also write one OpenSim .trc per track into DIR (needs the frame rate)")
    r.add_argument("--c3d", metavar="FILE", help="also write all tracks as one .c3d (pip install \"skeletrack[c3d]\")")
    r.add_argument("--csv", metavar="FILE", help="also write frame,time,track,joint,x,y,z rows")
    r.add_argument("--npz", metavar="FILE", help="also write NumPy arrays (frames, tracks, joints, points)")
    r.add_argument("--rerun", metavar="FILE.rrd", help="also write a Rerun recording (pip install \"skeletrack[rerun]\")")
    r.add_argument("--no-pose3d", action="store_true",
                   help="for a Pose2Sim project: do not write its pose-3d/*.trc files")
    r.add_argument("--refine-calibration", action="store_true",
                   help="first refine the calibration from the people (skeletrack calibrate), write it beside the "
                   "output as OUT.calibration.toml, and reconstruct with it")
    add_calibration_flags(r)
    r.set_defaults(func=cmd_reconstruct)


def cmd_reconstruct(args) -> int:
    if args.project:  # a Pose2Sim session or participant folder: each trial below it
        from ..io.session import find_trials

        trials = find_trials(args.project)
        if len(trials) > 1:
            return _reconstruct_session(args, trials)
        args = argparse.Namespace(**{**vars(args), "project": str(trials[0])})
    return _reconstruct(args)


def _reconstruct_session(args, trials) -> int:
    """``reconstruct SESSION_DIR``: every trial in turn, each into its own pose-3d/."""
    single = [flag for flag, value in (("-o", args.output), ("--trc", args.trc), ("--c3d", args.c3d),
                                       ("--csv", args.csv), ("--npz", args.npz), ("--rerun", args.rerun),
                                       ("--checkpoint", args.checkpoint), ("--stream", args.stream)) if value]
    if single:
        raise InputError(f"{args.project} holds {len(trials)} trials, each written into its own pose-3d/: "
                         f"drop {', '.join(single)}, or give one trial")
    if args.refine_calibration and not args.sync:
        args = _session_refined_calibration(args, trials)
    for k, trial in enumerate(trials, 1):
        print(f"trial {k}/{len(trials)}: {trial}")
        _reconstruct(argparse.Namespace(**{**vars(args), "project": str(trial)}))
    return 0


def _session_refined_calibration(args, trials) -> argparse.Namespace:
    """``reconstruct SESSION_DIR --refine-calibration`` without ``--sync``: the cameras refined once
    from every trial at once (as ``calibrate SESSION_DIR``: short trials fix them better together),
    written into each trial's ``pose-3d/skeletrack.calibration.toml``; the arguments for the trials,
    which then reconstruct with that file. With ``--sync`` each trial is refined on its own, its
    time offsets being its own."""
    import shutil

    from .calibrate import _session_inputs

    seq, rig = _session_inputs(args)
    first = trials[0] / "pose-3d" / "skeletrack.calibration.toml"
    result = refine_calibration(seq, False, args.fix_intrinsics, first, given=rig, quiet=args.quiet)
    for line in result.format().splitlines():
        print(line)
    for trial in trials:
        written = trial / "pose-3d" / "skeletrack.calibration.toml"
        if written != first:
            written.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(first, written)
        print(f"wrote {written}")
    return argparse.Namespace(**{**vars(args), "calibration": str(first), "refine_calibration": False,
                                 "fix_intrinsics": False})


def _reconstruct(args) -> int:
    from ..io.reconstruction import write_reconstruction

    config = configuration(args)  # before reading inputs: a typo in the config fails at once
    if (args.sync or args.fix_intrinsics) and not args.refine_calibration:
        raise InputError("--sync and --fix-intrinsics belong to --refine-calibration (or to skeletrack calibrate)")
    seq, rig = load_inputs(args, full_rig=True)
    fps = _fps(args, seq)
    seq.fps = fps
    out = args.output
    if out is None and not args.stream:
        if not args.project:
            raise InputError("give the output file with -o OUT.json")
        out = Path(args.project) / "pose-3d" / "skeletrack.json"
    if args.refine_calibration:
        if out is None:
            raise InputError("--refine-calibration writes OUT.calibration.toml beside the output: give -o")
        seq = _with_refined_calibration(args, seq, Path(out), rig)
    if args.stream:
        return _stream_reconstruct(args, config, seq, fps)
    pose3d = bool(args.project) and not args.no_pose3d
    timed = [flag for flag, value in (("--trc", args.trc), ("--c3d", args.c3d)) if value]
    timed += ["a project's pose-3d/*.trc files (--no-pose3d skips them)"] if pose3d else []
    if timed and fps is None:
        hint = " or [project] frame_rate in the project's Config.toml" if args.project else ""
        raise InputError(f"{' and '.join(timed)} need the frame rate: give --fps HZ{hint}")
    if args.c3d:
        _require("ezc3d", "c3d", "--c3d")
    if args.rerun:
        _require("rerun", "rerun", "--rerun")
        if Path(args.rerun).suffix.lower() != ".rrd":
            raise InputError(f"--rerun writes a Rerun recording: the name must end in .rrd; got {args.rerun!r}")
    log.info("%d frames, %d cameras (%s), skeleton %s, %s fps", len(seq), len(seq.rig), ", ".join(seq.rig.names),
             seq.skeleton.name, f"{fps:g}" if fps else "unknown")
    rec, seconds = run_reconstruct(seq, config, args.quiet, args)
    written = [write_reconstruction(rec, out)]
    written += _write_exports(rec, seq, args, fps, pose3d)
    for line in summary_lines(rec, seconds):
        print(line)
    if pose3d:
        from ..io.export import pose2sim_persons

        print("Pose2Sim persons: " + ", ".join(f"P{n} = track {t}" for t, n in
                                                sorted(pose2sim_persons(rec).items(), key=lambda kv: kv[1])))
    for path in written:
        print(f"wrote {path}")
    return 0


def _with_refined_calibration(args, seq, out: Path, rig):
    """``--refine-calibration``: calibrate, write ``OUT.calibration.toml`` (``rig``'s cameras without
    detections as given), and hand the detections on with the refined rig (its time offsets, with
    --sync, are applied by the pipeline)."""
    from ..selfcal import with_rig

    written = out.with_name(out.stem + ".calibration.toml")
    result = refine_calibration(seq, args.sync, args.fix_intrinsics, written, given=rig, quiet=args.quiet)
    for line in result.format().splitlines():
        print(line)
    print(f"wrote {written}")
    return with_rig(seq, result.rig)


def _fps(args, seq) -> float | None:
    """The input's frame rate (:func:`skeletrack.structures.decide_frame_rate`): --fps, else the
    detections', else a Pose2Sim trial's (``project_frame_rate``: its Config.toml chain or its
    videos); None when none gives one (the pipeline then assumes ``tracking.fps`` and warns at the
    start of the run)."""
    from ..project import project_frame_rate
    from ..structures import decide_frame_rate

    given = getattr(args, "fps", None)
    project = getattr(args, "project", None)
    sources = [(given, "--fps"), (seq.fps, "the detections")]
    if given is None and not seq.fps and project:  # a Pose2Sim trial's rate, and where it comes from
        rate = project_frame_rate(project)
        log.info("frame rate %g fps: %s", rate.hz, rate.source)
        sources.append((rate.hz, rate.source))
    try:
        rate = decide_frame_rate(*sources, default=1.0, default_source="none")
    except ValueError as exc:
        raise InputError(str(exc)) from None
    return None if rate.assumed else rate.hz


def _require(module: str, extra: str, what: str) -> None:
    """Fail before the long run when an optional dependency is missing."""
    import importlib.util

    if importlib.util.find_spec(module) is None:
        raise InputError(f"{what} needs {module}: pip install \"skeletrack[{extra}]\"")


def _stream_reconstruct(args, config, seq, fps) -> int:
    """``reconstruct --stream``: frames in, CSV rows out, in bounded memory (pipeline.stream)."""
    from ..io.export import CsvStream
    from ..pipeline import stream

    out = args.output
    if out is None or Path(out).suffix.lower() != ".csv":
        raise InputError("--stream writes a CSV as frames finish: give -o OUT.csv")
    others = [flag for flag, value in (("--trc", args.trc), ("--c3d", args.c3d), ("--csv", args.csv),
                                      ("--npz", args.npz), ("--rerun", args.rerun), ("--scheduler", args.scheduler),
                                      ("--dask-local", args.dask_local), ("--checkpoint", args.checkpoint))
              if value]
    if args.workers not in (None, 1):
        others.append("--workers")
    if others:
        raise InputError(f"--stream writes only the CSV, in one process; drop {', '.join(others)}")
    bar = progress(len(seq), "stream", args.quiet)
    stats: dict = {}
    t0 = time.perf_counter()
    try:
        with CsvStream(out, seq.skeleton.joints, fps=fps) as csv:
            for done in stream(seq, config, on_frame=lambda _: bar.update(1), stats=stats):
                csv.write_frame(done.frame, done.ids, done.points)
    finally:
        bar.close()
    seconds = time.perf_counter() - t0
    print(f"frames: {stats['frames']}   tracks: {stats['tracks_kept']} ({stats['tracks_culled']} culled)   "
          f"mean reprojection: {stats['reprojection_px']:.2f} px   time: {seconds:.1f} s "
          f"({stats['frames'] / max(seconds, 1e-9):.0f} frames/s)")
    print(f"wrote {out} ({csv.rows} rows)")
    return 0


def _write_exports(rec, seq, args, fps, pose3d: bool) -> list[Path]:
    """The outputs besides OUT.json that the flags ask for."""
    from ..io.export import write_c3d, write_csv, write_npz, write_pose2sim_outputs, write_trc_files

    written: list[Path] = []
    if pose3d:
        written += write_pose2sim_outputs(rec, args.project, fps)
    if args.trc:
        written += write_trc_files(rec, args.trc, fps)
    if args.c3d:
        written.append(write_c3d(rec, args.c3d, fps))
    if args.csv:
        written.append(write_csv(rec, args.csv, fps))
    if args.npz:
        written.append(write_npz(rec, args.npz, fps))
    if args.rerun:
        from ..viz.rerun import record_rerun

        written.append(record_rerun(rec, seq.rig, args.rerun, detections=seq))
    return written


def add_compare(sub, shared: Parents) -> None:
    """The ``compare`` subcommand's parser."""
    m = sub.add_parser("compare", parents=[shared.common, shared.inputs, shared.configuration, shared.workers],
                       help="plain triangulation against refinement on one input",
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       description="Reconstruct the input twice, without and with the factor-graph refinement, "
                       "and print how they differ (bone-length spread, jitter, time; accuracy with --truth).",
                       epilog=LAYOUT + "\nexample:\n  skeletrack compare my_project/ --truth my_project/truth.json\n")
    m.add_argument("project", nargs="?", metavar="PROJECT_DIR")
    m.add_argument("--truth", metavar="TRUTH", help="also score both (truth.json, gt.txt or actorsGT.mat)")
    m.add_argument("--frame-offset", type=int, default=0, metavar="N")
    m.add_argument("--output-dir", metavar="DIR", help="also write plain.json and refined.json here")
    m.set_defaults(func=cmd_compare)


def cmd_compare(args) -> int:
    import numpy as np

    from ..config import update_config
    from ..io.reconstruction import write_reconstruction

    config = configuration(args)
    seq = load_inputs(args)
    runs = {}
    for name, enabled in (("plain triangulation", False), ("refined", True)):
        cfg = update_config(config, refinement={"enabled": enabled})
        rec, seconds = run_reconstruct(seq, cfg, args.quiet, args)
        runs[name] = (rec, seconds)
        if args.output_dir:
            out = Path(args.output_dir) / f"{name.split()[0]}.json"
            write_reconstruction(rec, out)
    (plain, t_plain), (refined, t_ref) = runs["plain triangulation"], runs["refined"]
    moved = []
    by_id = {t.id: t for t in plain.tracks}
    for t in refined.tracks:
        p = by_id.get(t.id)
        if p is not None and len(p.frames) == len(t.frames):
            moved.append(np.nanmean(np.linalg.norm(p.points - t.points, axis=-1)))
    print(f"{'':22s} {'plain triangulation':>20s} {'refined':>10s}")
    a, b = _track_stats(plain), _track_stats(refined)
    print(f"{'tracks':22s} {len(plain.tracks):20d} {len(refined.tracks):10d}")
    print(f"{'bone length sd (mm)':22s} {a['bone_sd_mm']:20.2f} {b['bone_sd_mm']:10.2f}")
    print(f"{'jitter (m/s^2)':22s} {a['jitter']:20.1f} {b['jitter']:10.1f}")
    print(f"{'time (s)':22s} {t_plain:20.2f} {t_ref:10.2f}")
    if moved:
        print(f"refinement moved the joints by {np.mean(moved) * 1e3:.1f} mm on average")
    if args.truth:
        from ..evaluation import ShelfReport, evaluate_files

        for name, (rec, _) in runs.items():
            rep = evaluate_files(rec, args.truth, args.frame_offset)
            if isinstance(rep, ShelfReport):
                pcp = rep.pcp
                print(f"{name}: PCP {pcp.headline_average_total_pct:.2f} average, {pcp.headline_strict_total_pct:.2f} strict")
            else:
                print(f"{name}: MPJPE {rep.mpjpe_m * 1e3:.1f} mm, association F1 {rep.association.f1:.4f}")
    return 0


def _track_stats(rec) -> dict:
    """Bone-length spread within tracks (mm) and jitter (m/s^2) of a reconstruction."""
    import numpy as np

    b = rec.skeleton.bone_array
    spread, acc = [], []
    fps = rec.fps or 30.0
    for t in rec.tracks:
        L = np.linalg.norm(t.points[:, b[:, 0]] - t.points[:, b[:, 1]], axis=-1)
        if len(t) >= 3:
            spread.append(np.nanmean(np.nanstd(L, axis=0)))
            d = np.linalg.norm(t.points[:-2] - 2 * t.points[1:-1] + t.points[2:], axis=-1) * fps * fps
            acc.append(d[np.isfinite(d)])
    return {"bone_sd_mm": float(np.nanmean(spread)) * 1e3 if spread else float("nan"),
            "jitter": float(np.concatenate(acc).mean()) if acc else float("nan")}


def add_config(sub, shared: Parents) -> None:
    """The ``config`` subcommand's parser."""
    c = sub.add_parser("config", parents=[shared.common, shared.configuration],
                       help="print the configuration (defaults, or --config FILE merged)")
    c.set_defaults(func=cmd_config)


def cmd_config(args) -> int:
    from ..config import config_to_toml

    print(config_to_toml(configuration(args)), end="")
    return 0
