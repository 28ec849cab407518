"""The ``skeletrack`` command line: thin subcommands over the library.

Errors in the input print one line (``skeletrack: error: FILE: what is wrong``) and exit with
status 2; progress goes to stderr, results to stdout.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from . import __version__
from .errors import InputError

log = logging.getLogger("skeletrack")

_LAYOUT = """\
input layout:
  --calibration  a Pose2Sim/anipose TOML, OpenCV intri.yml+extri.yml (a folder or either
                 file), a folder of 3x4 P*.txt matrices, 4D Association calibration.json,
                 VoxelPose or CMU Panoptic calibration JSON (recognised from content)
  --detections   a folder with one subfolder of OpenPose JSON files per camera
                 (cam01_json/cam01.000012.json or *_000000000012_keypoints.json; subfolders
                 are matched to calibration cameras by name), COCO-keypoint JSON from
                 mmpose/rtmlib (one file or one folder per camera; 25-point files need
                 --skeleton), a VoxelPose prediction .pkl, or a 4D Association detection/
                 folder of bottom-up candidates
  PROJECT_DIR    a Pose2Sim project: calibration/Calib*.toml and pose/<camera>_json/; the
                 frame rate comes from its Config.toml, and the per-person .trc files go
                 into PROJECT_DIR/pose-3d/ as Pose2Sim writes them
"""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line and exit 2, as for input errors
        self.print_usage(sys.stderr)
        self.exit(2, f"{self.prog}: error: {message}\n")


def _progress(total: int | None, desc: str, quiet: bool, unit: str = "frame"):
    """A tqdm bar on stderr, with its rate (silent with -q)."""
    from tqdm import tqdm

    # No monitor thread (tqdm starts one even for a disabled bar): the refinement forks its pool
    # only from a process without other threads.
    tqdm.monitor_interval = 0
    # disable=None: tqdm stays silent when stderr is not a terminal (logs, CI).
    return tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, disable=True if quiet else None, leave=False,
                dynamic_ncols=True)


# ----- reconstruct ---------------------------------------------------------------------------

def _load_inputs(args):
    from .io import read_calibration, read_detections
    from .project import find_project_inputs
    from .skeleton import get_skeleton

    skeleton = None
    if args.skeleton:  # before any file is read: a typo costs nothing
        try:
            skeleton = get_skeleton(args.skeleton)
        except ValueError as exc:
            raise InputError(f"--skeleton: {exc}") from None
    calibration, detections = args.calibration, args.detections
    if args.project:
        calib_p, pose_p = find_project_inputs(args.project)
        calibration = calibration or calib_p
        detections = detections or pose_p
    if not calibration or not detections:
        raise InputError("give --calibration and --detections, or a Pose2Sim PROJECT_DIR")
    rig = read_calibration(calibration, format=args.calibration_format)
    seq = read_detections(detections, rig, format=args.format, skeleton=skeleton)
    if args.frames:
        seq = seq.select(_frame_range(args.frames, seq.frames))
    return seq


def _frame_range(text: str, available: list[int]) -> list[int]:
    try:
        if ":" in text:
            lo, hi = text.split(":", 1)
            lo_i = int(lo) if lo else min(available, default=0)
            hi_i = int(hi) if hi else max(available, default=-1) + 1
            wanted = [f for f in available if lo_i <= f < hi_i]
        else:
            wanted = [f for f in available if f == int(text)]
    except ValueError:
        raise InputError(f"--frames must be N or A:B (frames A..B-1); got {text!r}") from None
    if not wanted:
        raise InputError(f"--frames {text} selects none of the {len(available)} frames available")
    return wanted


def _config(args):
    from .config import Config, apply_overrides, load_config, update_config

    config = load_config(args.config) if getattr(args, "config", None) else Config()
    config = apply_overrides(config, getattr(args, "set", None) or [])
    if getattr(args, "no_refine", False):
        config = update_config(config, refinement={"enabled": False})
    return config


def _summary_lines(rec, seconds: float) -> list[str]:
    n_frames = len(rec.frames)
    per_frame = np.bincount(np.concatenate([t.frames for t in rec.tracks]) - min(rec.frames), minlength=n_frames) \
        if rec.tracks and n_frames else np.zeros(max(n_frames, 1))
    a = rec.assignments
    assigned = int((a[:, 3] >= 0).sum()) if len(a) else 0
    lines = [
        f"frames: {n_frames}   2D poses: {len(a)} ({assigned} assigned to a skeleton)",
        f"skeletons per frame: mean {per_frame.mean():.2f}, max {int(per_frame.max()) if len(per_frame) else 0}"
        f"   tracks: {len(rec.tracks)}",
    ]
    if "reprojection_px" in rec.stats:
        text = f"mean reprojection error: {rec.stats['reprojection_px']:.2f} px (triangulation, its inlier views)"
        if "refined_reprojection_px" in rec.stats:
            text += f", {rec.stats['refined_reprojection_px']:.2f} px (refined, every detection used)"
        lines.append(text)
    if rec.refinement:
        status = {}
        for r in rec.refinement:
            status[r.status] = status.get(r.status, 0) + 1
        lines.append("refinement: " + ", ".join(f"{n} {k}" for k, n in sorted(status.items())))
    timings = dict(rec.timings)
    compile_s = timings.pop("compile", None)
    if timings:
        stages = ", ".join(f"{k} {v * 1e3 / max(n_frames, 1):.2f}" for k, v in timings.items())
        lines.append(f"time per frame (ms): {stages}")
    if compile_s:
        lines.append(f"one-time compilation of the association kernel: {compile_s:.1f} s (cached for later runs)")
    lines.append(f"total time: {seconds:.2f} s")
    return lines


def _executor(args):
    """The executor the flags ask for: (executor or None, workers)."""
    from .execution import DaskExecutor, local_executor

    scheduler, local = getattr(args, "scheduler", None), getattr(args, "dask_local", None)
    workers = getattr(args, "workers", None)
    if scheduler and local is not None:
        raise InputError("give --scheduler or --dask-local, not both")
    if scheduler or local is not None:
        if local is not None and local < 1:
            raise InputError(f"--dask-local needs at least 1 worker; got {local}")
        ex = DaskExecutor(scheduler=scheduler, local_workers=local)
        return ex, ex.workers
    if workers is not None and workers < 0:
        raise InputError(f"--workers must be >= 0; got {workers}")
    if workers is not None and workers != 1:
        n = workers or (os.cpu_count() or 1)
        return local_executor(n), n
    return None, 1


def _run_reconstruct(seq, config, quiet: bool, args=None):
    from .execution import ChunkParams
    from .pipeline import reconstruct

    if not quiet and not _kernel_cached():
        print("skeletrack: compiling the association kernel (first run only: about half a minute on 2 cores, "
              "then cached)", file=sys.stderr)
    bar = _progress(len(seq), "associate", quiet)
    bars = [bar]

    def on_track(_result):
        if len(bars) == 1:  # the per-frame stages are done: a bar for the refinement
            bars[0].close()
            bars.append(_progress(None, "refine", quiet, unit="track"))
        bars[-1].update(1)

    t0 = time.perf_counter()
    chunk_frames = getattr(args, "chunk_frames", None)
    if chunk_frames is not None and chunk_frames < 1:
        raise InputError(f"--chunk-frames must be at least 1; got {chunk_frames}")
    chunks = ChunkParams(chunk_frames=chunk_frames) if chunk_frames else None
    checkpoint = getattr(args, "checkpoint", None)
    executor, workers = _executor(args) if args is not None else (None, 1)
    try:
        rec = reconstruct(seq, config, on_frame=lambda _: bar.update(1), on_track=on_track, executor=executor,
                          workers=workers, chunks=chunks, checkpoint=checkpoint)
    except ValueError as exc:
        raise InputError(str(exc)) from None
    finally:
        for b in bars:
            b.close()
        if executor is not None:
            (executor.close() if hasattr(executor, "close") else executor.shutdown())
    if "chunks" in rec.stats:
        log.info("%d chunks on %d workers: %d run again from the previous chunk, %d from the checkpoint",
                 rec.stats["chunks"], workers, rec.stats["chunks_rerun"], rec.stats["chunks_from_checkpoint"])
    return rec, time.perf_counter() - t0


def _kernel_cached() -> bool:
    """Has numba cached the compiled association kernel next to the package?"""
    from pathlib import Path

    from . import _algorithm1

    cache = Path(_algorithm1.__file__).parent / "__pycache__"
    return any(cache.glob("_algorithm1.run-*.nbi")) if cache.is_dir() else False


def _fps(args, seq) -> float | None:
    """The input's frame rate: --fps, else the detections', else a Pose2Sim project's Config.toml."""
    from .project import project_frame_rate

    if getattr(args, "fps", None) is not None:
        if not args.fps > 0:
            raise InputError(f"--fps must be a positive number of frames per second; got {args.fps}")
        return float(args.fps)
    if seq.fps:
        return float(seq.fps)
    if getattr(args, "project", None):
        return project_frame_rate(args.project)
    return None


def _require(module: str, extra: str, what: str) -> None:
    """Fail before the long run when an optional dependency is missing."""
    import importlib.util

    if importlib.util.find_spec(module) is None:
        raise InputError(f"{what} needs {module}: pip install \"skeletrack[{extra}]\"")


def _stream_reconstruct(args, config, seq, fps) -> int:
    """``reconstruct --stream``: frames in, CSV rows out, in bounded memory (pipeline.stream)."""
    from .io.export import CsvStream
    from .pipeline import stream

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
    bar = _progress(len(seq), "stream", args.quiet)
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
    if fps is None and config.tracking.enabled:
        print(f"frame rate: not given by the input; tracking assumed {config.tracking.fps:g} Hz "
              "(tracking.fps; --fps HZ sets it)")
    print(f"wrote {out} ({csv.rows} rows)")
    return 0


def cmd_reconstruct(args) -> int:
    from .io.reconstruction import write_reconstruction

    config = _config(args)  # before reading inputs: a typo in the config fails at once
    seq = _load_inputs(args)
    fps = _fps(args, seq)
    seq.fps = fps
    if args.stream:
        return _stream_reconstruct(args, config, seq, fps)
    out = args.output
    if out is None:
        if not args.project:
            raise InputError("give the output file with -o OUT.json")
        out = Path(args.project) / "pose-3d" / "skeletrack.json"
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
    rec, seconds = _run_reconstruct(seq, config, args.quiet, args)
    written = [write_reconstruction(rec, out)]
    written += _write_exports(rec, seq, args, fps, pose3d)
    for line in _summary_lines(rec, seconds):
        print(line)
    if fps is None and config.tracking.enabled:
        print(f"frame rate: not given by the input; tracking and refinement assumed {config.tracking.fps:g} Hz "
              "(tracking.fps; --fps HZ sets it)")
    for path in written:
        print(f"wrote {path}")
    return 0


def _write_exports(rec, seq, args, fps, pose3d: bool) -> list[Path]:
    """The outputs besides OUT.json that the flags ask for."""
    from .io.export import write_c3d, write_csv, write_npz, write_pose2sim_outputs, write_trc_files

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
        from .viz.rerun import record_rerun

        written.append(record_rerun(rec, seq.rig, args.rerun, detections=seq))
    return written


# ----- evaluate ------------------------------------------------------------------------------

def cmd_evaluate(args) -> int:
    from .evaluation import evaluate_files
    from .skeleton import HEAD_MODELS

    report = evaluate_files(args.reconstruction, args.truth, frame_offset=args.frame_offset, head=HEAD_MODELS[args.head])
    print(_report_text(report))
    return 0


def _report_text(report) -> str:
    return report.format_table() if hasattr(report, "format_table") else str(report)


# ----- synth and demo ------------------------------------------------------------------------

def cmd_synth(args) -> int:
    from .project import write_scene
    from .synthetic import make_scene

    overrides = {}
    for key in ("people", "cameras", "frames"):
        value = getattr(args, key)
        if value is not None:
            overrides[key] = value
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


def cmd_demo(args) -> int:
    from .evaluation import evaluate_files
    from .io import read_calibration, read_detections
    from .io.reconstruction import write_reconstruction
    from .project import write_scene
    from .synthetic import make_scene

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
        rec, seconds = _run_reconstruct(seq, _config(args), args.quiet)
        out = out_dir / "reconstruction.json"
        write_reconstruction(rec, out)
        print("reconstruction:")
        for line in _summary_lines(rec, seconds):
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


def cmd_export(args) -> int:
    from .io.reconstruction import read_reconstruction
    from .project import export_openpose

    rec = read_reconstruction(args.reconstruction)
    seq = _load_inputs(args)
    folders = export_openpose(rec, seq, args.openpose)
    print(f"wrote the 2D poses of {len(rec.tracks)} tracks (person_id = track id) for {len(folders)} cameras "
          f"into {args.openpose}")
    return 0


def _track_stats(rec) -> dict:
    """Bone-length spread within tracks (mm) and jitter (m/s^2) of a reconstruction."""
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


def cmd_compare(args) -> int:
    from .config import update_config
    from .io.reconstruction import write_reconstruction

    config = _config(args)
    seq = _load_inputs(args)
    runs = {}
    for name, enabled in (("plain triangulation", False), ("refined", True)):
        cfg = update_config(config, refinement={"enabled": enabled})
        rec, seconds = _run_reconstruct(seq, cfg, args.quiet, args)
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
        from .evaluation import ShelfReport, evaluate_files

        for name, (rec, _) in runs.items():
            rep = evaluate_files(rec, args.truth, args.frame_offset)
            if isinstance(rep, ShelfReport):
                pcp = rep.pcp
                print(f"{name}: PCP {pcp.headline_average_total_pct:.2f} average, {pcp.headline_strict_total_pct:.2f} strict")
            else:
                print(f"{name}: MPJPE {rep.mpjpe_m * 1e3:.1f} mm, association F1 {rep.association.f1:.4f}")
    return 0


def _rig_for(args):
    """The calibration of --calibration or of a Pose2Sim PROJECT_DIR."""
    from .io import read_calibration
    from .project import find_project_inputs

    calibration = args.calibration
    if not calibration and args.project:
        calibration = find_project_inputs(args.project)[0]
    if not calibration:
        raise InputError("give --calibration, or the Pose2Sim PROJECT_DIR the reconstruction came from")
    return read_calibration(calibration, format=args.calibration_format)


def _check_cameras(rec, rig, where) -> None:
    if tuple(rec.cameras) != tuple(rig.names):
        raise InputError(f"the reconstruction's cameras ({', '.join(rec.cameras)}) are not the calibration's "
                         f"({', '.join(rig.names)})", where)


def cmd_render(args) -> int:
    import cv2

    from .io.export import atomic_write_bytes
    from .io.reconstruction import read_reconstruction
    from .viz.render import Backgrounds, render_frame, render_grid, render_sequence

    rec = read_reconstruction(args.reconstruction)
    rig = _rig_for(args)
    _check_cameras(rec, rig, args.reconstruction)
    out = Path(args.output)
    if out.suffix.lower() in (".png", ".jpg", ".jpeg"):
        frame = args.frame if args.frame is not None else rec.frames[0]
        images = Backgrounds.from_path(args.images, rig.names, frame_offset=args.frame_offset) if args.images else None
        try:
            if args.camera is not None:
                bg = images.get(args.camera, frame) if images is not None else None
                picture = render_frame(rec, rig, frame, args.camera, bg, width=args.width)
            else:
                bgs = images.at(frame, rig.names) if images is not None else None
                picture = render_grid(rec, rig, frame, bgs, width=args.width or 640)
        finally:
            if images is not None:
                images.close()
        ok, data = cv2.imencode(out.suffix.lower(), picture)
        if not ok:
            raise InputError("could not encode the picture", out)
        atomic_write_bytes(out, data.tobytes())
        print(f"wrote {out} (frame {frame}, {picture.shape[1]}x{picture.shape[0]})")
        return 0
    frames = _frame_range(args.frames, rec.frames) if args.frames else None
    bar = _progress(len(frames) if frames else len(rec.frames), "render", args.quiet)
    try:
        paths = render_sequence(rec, rig, out, frames, grid=not args.per_camera, camera=args.camera,
                                images=args.images, fps=args.fps, width=args.width, frame_offset=args.frame_offset,
                                on_frame=lambda _: bar.update(1))
    except ValueError as exc:
        raise InputError(str(exc), out) from None
    finally:
        bar.close()
    shown = paths if len(paths) <= 3 else [paths[0], "...", paths[-1]]
    print(f"wrote {len(paths)} file(s): " + ", ".join(str(p) for p in shown))
    return 0


def _frame_list(text: str, available: list[int]) -> list[int]:
    try:
        frames = [int(f) for f in text.split(",") if f.strip()]
    except ValueError:
        raise InputError(f"--frames must be a comma-separated list of frame numbers; got {text!r}") from None
    missing = [f for f in frames if f not in set(available)]
    if missing or not frames:
        raise InputError(f"--frames {text}: frames {missing or 'none'} are not in the reconstruction "
                         f"(frames {min(available)}..{max(available)})")
    return frames


def cmd_plot(args) -> int:
    from .io.reconstruction import read_reconstruction
    from .viz import plot

    rec = read_reconstruction(args.reconstruction)
    rig = _rig_for(args) if (args.calibration or args.project) else None
    if rig is not None:
        _check_cameras(rec, rig, args.reconstruction)
    try:
        if args.kind == "skeletons":
            if args.frames:
                frames = _frame_list(args.frames, rec.frames)
            else:
                frames = [rec.frames[int(round(q * (len(rec.frames) - 1)))] for q in (0.0, 0.5, 1.0)]
                frames = sorted(set(frames))
            path = plot.plot_skeletons_3d(rec, frames, args.output, rig=rig, up=args.up)
        elif args.kind == "trajectories":
            path = plot.plot_trajectories(rec, args.output, rig=rig, up=args.up)
        elif args.kind == "timeline":
            path = plot.plot_timeline(rec, args.output, style=args.style)
        else:
            from .evaluation import evaluate_files

            if not args.truth:
                raise InputError("plot parts needs --truth (the ground truth to score against)")
            report = evaluate_files(rec, args.truth, frame_offset=args.frame_offset)
            path = plot.plot_part_errors(_part_report(report), args.output, skeleton=rec.skeleton)
    except ImportError as exc:
        raise InputError(str(exc)) from None
    except ValueError as exc:
        raise InputError(str(exc), args.output) from None
    print(f"wrote {path}")
    return 0


def _part_report(report):
    """What plot_part_errors draws from an evaluation: PCP for Shelf/Campus, per-joint MPJPE else."""
    if hasattr(report, "pcp") or hasattr(report, "headline_average_total_pct"):
        return report
    if getattr(report, "mpjpe_result", None) is not None:
        return report.mpjpe_result
    raise InputError("this evaluation has no per-part figures to plot")


def cmd_config(args) -> int:
    from .config import config_to_toml

    print(config_to_toml(_config(args)), end="")
    return 0


# ----- parser --------------------------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("-q", "--quiet", action="store_true", help="no progress bars")
    common.add_argument("-v", "--verbose", action="count", default=0, help="log what happens (-vv for debug)")

    p = _Parser(prog="skeletrack", description="Tracked 3D skeletons of many people from multi-view 2D detections.",
                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--version", action="version", version=f"skeletrack {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    r = sub.add_parser("reconstruct", parents=[common], help="2D detections + calibration -> 3D skeletons (OUT.json)",
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       description="Associate, triangulate and write 3D skeletons.",
                       epilog=_LAYOUT + "\nexamples:\n"
                       "  skeletrack reconstruct --calibration calib.toml --detections pose/ -o out.json\n"
                       "  skeletrack reconstruct my_pose2sim_project/\n")
    r.add_argument("project", nargs="?", metavar="PROJECT_DIR", help="a Pose2Sim-layout project folder")
    r.add_argument("--calibration", metavar="PATH")
    r.add_argument("--calibration-format", metavar="F", help="force a calibration format (toml, opencv, pmat, 4da, voxelpose, panoptic)")
    r.add_argument("--detections", metavar="PATH")
    r.add_argument("--format", metavar="F", help="force a detection format (openpose, coco, voxelpose, bottomup)")
    r.add_argument("--skeleton", metavar="NAME", help="keypoint layout (body25, body25b, coco17, halpe26, coco133, shelf14); guessed when unambiguous")
    r.add_argument("--config", metavar="FILE", help="TOML configuration (see `skeletrack config`)")
    r.add_argument("--frames", metavar="A:B", help="process frames A..B-1 only")
    r.add_argument("--no-refine", action="store_true", help="skip the factor-graph refinement: plain triangulation")
    r.add_argument("--workers", type=int, metavar="N",
                   help="processes running frames and tracks in parallel (0: one per core; output identical to 1)")
    r.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="run on a Dask cluster (pip install \"skeletrack[dask]\")")
    r.add_argument("--dask-local", type=int, metavar="N", help="run on a local Dask cluster of N workers")
    r.add_argument("--checkpoint", metavar="DIR",
                   help="save finished chunks in DIR; rerun the same command to resume after an interruption")
    r.add_argument("--stream", action="store_true",
                   help="write -o OUT.csv frame by frame in bounded memory (tracking and filters, no refinement)")
    r.add_argument("--chunk-frames", type=int, metavar="N", help="frames per chunk of a parallel or checkpointed run (500)")
    r.add_argument("--set", action="append", default=[], metavar="STAGE.KEY=VALUE",
                   help="override one configuration parameter (repeatable), e.g. --set association.tau_m=0.12")
    r.add_argument("--fps", type=float, metavar="HZ",
                   help="frame rate of the input (default: from the input or the project's Config.toml)")
    r.add_argument("-o", "--output", metavar="OUT.json", help="output file (default for a project: pose-3d/skeletrack.json)")
    r.add_argument("--trc", metavar="DIR", help="also write one OpenSim .trc per track into DIR (needs the frame rate)")
    r.add_argument("--c3d", metavar="FILE", help="also write all tracks as one .c3d (pip install \"skeletrack[c3d]\")")
    r.add_argument("--csv", metavar="FILE", help="also write frame,time,track,joint,x,y,z rows")
    r.add_argument("--npz", metavar="FILE", help="also write NumPy arrays (frames, tracks, joints, points)")
    r.add_argument("--rerun", metavar="FILE.rrd", help="also write a Rerun recording (pip install \"skeletrack[rerun]\")")
    r.add_argument("--no-pose3d", action="store_true",
                   help="for a Pose2Sim project: do not write its pose-3d/*.trc files")
    r.set_defaults(func=cmd_reconstruct)

    m = sub.add_parser("compare", parents=[common], help="plain triangulation against refinement on one input",
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       description="Reconstruct the input twice, without and with the factor-graph refinement, "
                       "and print how they differ (bone-length spread, jitter, time; accuracy with --truth).",
                       epilog=_LAYOUT + "\nexample:\n  skeletrack compare my_project/ --truth my_project/truth.json\n")
    m.add_argument("project", nargs="?", metavar="PROJECT_DIR")
    m.add_argument("--calibration", metavar="PATH")
    m.add_argument("--calibration-format", metavar="F")
    m.add_argument("--detections", metavar="PATH")
    m.add_argument("--format", metavar="F")
    m.add_argument("--skeleton", metavar="NAME")
    m.add_argument("--config", metavar="FILE")
    m.add_argument("--frames", metavar="A:B")
    m.add_argument("--workers", type=int, metavar="N", help="processes running frames and tracks in parallel")
    m.add_argument("--set", action="append", default=[], metavar="STAGE.KEY=VALUE", help="override one parameter")
    m.add_argument("--truth", metavar="TRUTH", help="also score both (truth.json, gt.txt or actorsGT.mat)")
    m.add_argument("--frame-offset", type=int, default=0, metavar="N")
    m.add_argument("--output-dir", metavar="DIR", help="also write plain.json and refined.json here")
    m.set_defaults(func=cmd_compare)

    e = sub.add_parser("evaluate", parents=[common], help="score a reconstruction against ground truth",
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

    s = sub.add_parser("synth", parents=[common], help="write a synthetic scene (Pose2Sim layout + truth)",
                       description="Write a seeded synthetic scene: calibration/*.toml, pose/<camera>_json/*.json and truth.json.")
    s.add_argument("--preset", default="demo", help="table1, lab, pitch, demo or clean")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--people", type=int)
    s.add_argument("--cameras", type=int)
    s.add_argument("--frames", type=int)
    s.add_argument("--out", required=True, metavar="DIR")
    s.set_defaults(func=cmd_synth)

    d = sub.add_parser("demo", parents=[common], help="run the whole pipeline on a bundled synthetic scene",
                       description="Generate a small synthetic scene, reconstruct it from disk and score it.")
    d.add_argument("--out", metavar="DIR", help="keep the scene and results here (default: a temporary folder)")
    d.add_argument("--seed", type=int, default=0)
    d.add_argument("--config", metavar="FILE")
    d.set_defaults(func=cmd_demo)

    x = sub.add_parser("export", parents=[common], help="write each track's 2D poses as OpenPose JSON (person_id = track id)",
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       description="Write the corresponding 2D poses of every track, as corrected, as OpenPose JSON "
                       "per camera with person_id set to the track id.",
                       epilog="example:\n  skeletrack export out.json --openpose pose-tracked/ "
                       "--calibration calib.toml --detections pose/\n")
    x.add_argument("reconstruction", metavar="OUT.json")
    x.add_argument("project", nargs="?", metavar="PROJECT_DIR", help="a Pose2Sim-layout project folder")
    x.add_argument("--openpose", required=True, metavar="DIR", help="output folder (one <camera>_json folder per camera)")
    x.add_argument("--calibration", metavar="PATH")
    x.add_argument("--calibration-format", metavar="F")
    x.add_argument("--detections", metavar="PATH")
    x.add_argument("--format", metavar="F")
    x.add_argument("--skeleton", metavar="NAME")
    x.add_argument("--frames", metavar="A:B")
    x.set_defaults(func=cmd_export)

    calib_args = argparse.ArgumentParser(add_help=False)
    calib_args.add_argument("--calibration", metavar="PATH", help="the calibration (or give the PROJECT_DIR)")
    calib_args.add_argument("--calibration-format", metavar="F")

    v = sub.add_parser("render", parents=[common, calib_args], help="draw the skeletons over the camera images",
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       description="Reproject every track into the cameras, with its id and colour, over the camera "
                       "images or videos (--images) or blank frames of each camera's size: a grid of all cameras "
                       "(default), one camera (--camera) or one output per camera (--per-camera).",
                       epilog="examples:\n  skeletrack render out.json my_project/ -o out.mp4\n"
                       "  skeletrack render out.json --calibration calib.toml -o frames/ --frames 0:100\n"
                       "  skeletrack render out.json my_project/ -o frame30.png --frame 30 --images videos/\n")
    v.add_argument("reconstruction", metavar="OUT.json")
    v.add_argument("project", nargs="?", metavar="PROJECT_DIR", help="the Pose2Sim project (for its calibration)")
    v.add_argument("-o", "--output", required=True, metavar="OUT.mp4|DIR|FILE.png",
                   help="an MP4 video, a folder of PNG files, or one picture (.png/.jpg) of --frame")
    v.add_argument("--frames", metavar="A:B", help="render frames A..B-1 only")
    v.add_argument("--frame", type=int, metavar="N", help="the frame of a single picture (default: the first)")
    v.add_argument("--camera", metavar="NAME", help="render this camera alone")
    v.add_argument("--per-camera", action="store_true", help="one video or folder per camera instead of a grid")
    v.add_argument("--images", metavar="PATH", help="backgrounds: a folder of one image folder or video per camera")
    v.add_argument("--frame-offset", type=int, default=0, metavar="N", help="background image = frame + N")
    v.add_argument("--width", type=int, metavar="PX", help="width of each camera's picture")
    v.add_argument("--fps", type=float, metavar="HZ", help="video frame rate (default: the reconstruction's)")
    v.set_defaults(func=cmd_render)

    pl = sub.add_parser("plot", parents=[common, calib_args], help="plots: 3D skeletons, trajectories, timeline, errors",
                        formatter_class=argparse.RawDescriptionHelpFormatter,
                        description="Plots of a reconstruction (matplotlib: pip install \"skeletrack[viz]\"): "
                        "skeletons - 3D skeletons at chosen frames; trajectories - top view of every track; "
                        "timeline - which frames and cameras saw each track; parts - per-part (PCP) or per-joint "
                        "errors against --truth.",
                        epilog="examples:\n  skeletrack plot skeletons out.json -o skel.png --frames 0,30,59\n"
                        "  skeletrack plot trajectories out.json my_project/ -o top.png\n"
                        "  skeletrack plot parts out.json --truth truth.json -o errors.png\n")
    pl.add_argument("kind", choices=("skeletons", "trajectories", "timeline", "parts"))
    pl.add_argument("reconstruction", metavar="OUT.json")
    pl.add_argument("project", nargs="?", metavar="PROJECT_DIR", help="the Pose2Sim project (for its cameras)")
    pl.add_argument("-o", "--output", required=True, metavar="FILE.png|.pdf|.svg")
    pl.add_argument("--frames", metavar="F1,F2,...", help="skeletons: frames to draw (default: first, middle, last)")
    pl.add_argument("--up", default="z", choices=("z", "-z", "y", "-y", "x", "-x"), help="the world's up axis")
    pl.add_argument("--style", default="count", choices=("count", "cameras"), help="timeline: camera count or strips")
    pl.add_argument("--truth", metavar="TRUTH", help="parts: ground truth (truth.json, gt.txt or actorsGT.mat)")
    pl.add_argument("--frame-offset", type=int, default=0, metavar="N")
    pl.set_defaults(func=cmd_plot)

    c = sub.add_parser("config", parents=[common], help="print the configuration (defaults, or --config FILE merged)")
    c.add_argument("--config", metavar="FILE")
    c.add_argument("--set", action="append", default=[], metavar="STAGE.KEY=VALUE", help="override one parameter")
    c.set_defaults(func=cmd_config)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return 2
    level = logging.WARNING - 10 * min(getattr(args, "verbose", 0), 2)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    try:
        return int(args.func(args) or 0)
    except InputError as exc:
        print(f"skeletrack: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("skeletrack: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 1


if __name__ == "__main__":
    sys.exit(main())
