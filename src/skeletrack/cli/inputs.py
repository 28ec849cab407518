"""What the flags name, read: the detections and calibration, the frames, the configuration."""

from __future__ import annotations

from ..errors import InputError

__all__ = ["load_inputs", "frame_range", "configuration"]


def load_inputs(args):
    from ..io import read_calibration, read_detections
    from ..io.layout import LayoutError
    from ..project import find_project_inputs
    from ..skeleton import get_skeleton

    skeleton = origin = None
    if args.skeleton:  # before any file is read: a typo costs nothing
        try:
            skeleton = get_skeleton(args.skeleton)
        except ValueError as exc:
            raise InputError(f"--skeleton: {exc}") from None
        origin = f"--skeleton {args.skeleton}"
    calibration, detections = args.calibration, args.detections
    if args.project:
        calib_p, pose_p = find_project_inputs(args.project)
        calibration = calibration or calib_p
        detections = detections or pose_p
    if not calibration or not detections:
        raise InputError("give --calibration and --detections, or a Pose2Sim PROJECT_DIR")
    rig = read_calibration(calibration, format=args.calibration_format)
    try:
        seq = read_detections(detections, rig, format=args.format, skeleton=skeleton)
    except LayoutError as exc:  # say which setting the poses contradict
        raise InputError(f"{origin} contradicts the detections, which are {exc.found}: {exc.evidence.describe()}",
                         exc.path) from None
    if args.frames:
        seq = seq.select(frame_range(args.frames, seq.frames))
    return seq


def frame_range(text: str, available: list[int]) -> list[int]:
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


def configuration(args):
    from ..config import Config, apply_overrides, load_config, update_config

    config = load_config(args.config) if getattr(args, "config", None) else Config()
    config = apply_overrides(config, getattr(args, "set", None) or [])
    if getattr(args, "no_refine", False):
        config = update_config(config, refinement={"enabled": False})
    return config
