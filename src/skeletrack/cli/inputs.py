"""What the flags name, read: the detections and calibration, the frames, the configuration."""

from __future__ import annotations

from ..errors import InputError

__all__ = ["load_inputs", "frame_range", "configuration"]


def load_inputs(args, full_rig: bool = False):
    """The detections the arguments name (a DetectionSequence over the cameras that have some);
    with ``full_rig``, also the whole calibration read, ``(seq, rig)``."""
    from ..io import read_calibration, read_detections
    from ..io.layout import LayoutError
    from ..io.session import read_trial
    from ..skeleton import get_skeleton

    skeleton = origin = None
    if args.skeleton:  # before any file is read: a typo costs nothing
        try:
            skeleton = get_skeleton(args.skeleton)
        except ValueError as exc:
            raise InputError(f"--skeleton: {exc}") from None
        origin = f"--skeleton {args.skeleton}"
    calibration, detections, frames, frames_from = args.calibration, args.detections, None, None
    if args.project:
        trial = read_trial(args.project, pose_model=skeleton is None)  # --skeleton replaces pose_model
        calibration = calibration or trial.calibration
        detections = detections or trial.pose
        if trial.skeleton is not None:
            skeleton, origin = get_skeleton(trial.skeleton), trial.sources["skeleton"]
        frames, frames_from = trial.frame_range, trial.sources.get("frame_range")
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
    elif frames is not None:
        wanted = [f for f in seq.frames if frames[0] <= f < frames[1]]
        if not wanted:
            raise InputError(f"{frames_from} selects none of the frames {seq.frames[0]}..{seq.frames[-1]}")
        seq = seq.select(wanted)
    return (seq, rig) if full_rig else seq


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
