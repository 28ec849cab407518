"""``export``, ``render`` and ``plot``: from a reconstruction (OUT.json) to 2D poses and pictures."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..errors import InputError
from .flags import Parents
from .inputs import frame_range, load_inputs
from .run import progress

__all__ = ["add_export", "add_render", "add_plot"]


def add_export(sub, shared: Parents) -> None:
    """The ``export`` subcommand's parser."""
    x = sub.add_parser("export", parents=[shared.common, shared.inputs],
                       help="write each track's 2D poses as OpenPose JSON (person_id = track id)",
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       description="Write the corresponding 2D poses of every track, as corrected, as OpenPose JSON "
                       "per camera with person_id set to the track id.",
                       epilog="example:\n  skeletrack export out.json --openpose pose-tracked/ "
                       "--calibration calib.toml --detections pose/\n")
    x.add_argument("reconstruction", metavar="OUT.json")
    x.add_argument("project", nargs="?", metavar="PROJECT_DIR", help="a Pose2Sim-layout project folder")
    x.add_argument("--openpose", required=True, metavar="DIR", help="output folder (one <camera>_json folder per camera)")
    x.set_defaults(func=cmd_export)


def cmd_export(args) -> int:
    from ..io.reconstruction import read_reconstruction
    from ..project import export_openpose

    rec = read_reconstruction(args.reconstruction)
    seq = load_inputs(args)
    folders = export_openpose(rec, seq, args.openpose)
    print(f"wrote the 2D poses of {len(rec.tracks)} tracks (person_id = track id) for {len(folders)} cameras "
          f"into {args.openpose}")
    return 0


def add_render(sub, shared: Parents) -> None:
    """The ``render`` subcommand's parser."""
    v = sub.add_parser("render", parents=[shared.common, shared.calibration],
                       help="draw the skeletons over the camera images",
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


def cmd_render(args) -> int:
    import cv2

    from ..io.export import atomic_write_bytes
    from ..io.reconstruction import read_reconstruction
    from ..viz.render import Backgrounds, render_frame, render_grid, render_sequence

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
    frames = frame_range(args.frames, rec.frames) if args.frames else None
    bar = progress(len(frames) if frames else len(rec.frames), "render", args.quiet)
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


def _rig_for(args):
    """The calibration of --calibration or of a Pose2Sim PROJECT_DIR."""
    from ..io import read_calibration
    from ..project import find_project_inputs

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


def add_plot(sub, shared: Parents) -> None:
    """The ``plot`` subcommand's parser."""
    pl = sub.add_parser("plot", parents=[shared.common, shared.calibration],
                        help="plots: 3D skeletons, trajectories, timeline, errors",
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


def cmd_plot(args) -> int:
    from ..io.reconstruction import read_reconstruction
    from ..viz import plot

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
            from ..evaluation import evaluate_files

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


def _part_report(report):
    """What plot_part_errors draws from an evaluation: PCP for Shelf/Campus, per-joint MPJPE else."""
    if hasattr(report, "pcp") or hasattr(report, "headline_average_total_pct"):
        return report
    if getattr(report, "mpjpe_result", None) is not None:
        return report.mpjpe_result
    raise InputError("this evaluation has no per-part figures to plot")
