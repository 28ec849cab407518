"""``calibrate``: the rig refined (and synchronised) from the people it sees (``skeletrack.selfcal``)."""

from __future__ import annotations

import argparse
import logging
from contextlib import nullcontext
from pathlib import Path

from ..errors import InputError
from .flags import LAYOUT, Parents
from .inputs import load_inputs
from .run import progress

__all__ = ["add_calibrate", "refine_calibration"]

log = logging.getLogger("skeletrack")


def add_calibrate(sub, shared: Parents) -> None:
    """The ``calibrate`` subcommand's parser."""
    c = sub.add_parser("calibrate", parents=[shared.common, shared.inputs],
                       help="refine the calibration (and time offsets) from the people the cameras see",
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       description="Refine every camera's pose (and focal length) from the 2D detections of the "
                       "people walking through the rig, starting from the given calibration, and write the "
                       "refined cameras as a Pose2Sim / anipose TOML with the same camera names. With --sync, "
                       "also each camera's time offset to the first camera (time_offset_frames: its frame f "
                       "shows the first camera's frame f + d). Method and limits: docs/calibration.md.",
                       epilog=LAYOUT + "\nexamples:\n"
                       "  skeletrack calibrate --calibration calib.toml --detections pose/ -o refined.toml\n"
                       "  skeletrack calibrate my_pose2sim_project/ -o refined.toml --sync\n")
    c.add_argument("project", nargs="?", metavar="PROJECT_DIR", help="a Pose2Sim trial folder, or a session or participant folder (its trials at once; one with --sync)")
    c.add_argument("-o", "--output", required=True, metavar="REFINED.toml", help="the refined calibration")
    add_calibration_flags(c)
    c.set_defaults(func=cmd_calibrate)


def add_calibration_flags(parser) -> None:
    """--sync and --fix-intrinsics (``calibrate`` and ``reconstruct --refine-calibration``)."""
    parser.add_argument("--sync", action="store_true",
                        help="also find each camera's time offset to the first camera, from the people's motion")
    parser.add_argument("--fix-intrinsics", action="store_true",
                        help="keep every camera's K as given (else the focal lengths are refined, and kept as given "
                             "when the refined ones are within chance of them: a chi-square test)")


def cmd_calibrate(args) -> int:
    if args.project:  # a Pose2Sim session or participant folder: its trials, pooled
        seq, rig = _session_inputs(args)
    else:
        seq, rig = load_inputs(args, full_rig=True)
    result = refine_calibration(seq, args.sync, args.fix_intrinsics, args.output, given=rig, quiet=args.quiet)
    print(result.format())
    print(f"wrote {args.output}")
    return 0


def _session_inputs(args):
    """``(seq, rig)`` of ``calibrate PROJECT_DIR``: the trial's detections, or those of every trial
    of a session or participant folder joined into one sequence (``structures.join_recordings``).

    A session's trials share its calibration, so more of them fix the cameras better; they need not
    share their time offsets, so with ``--sync`` one run takes one trial, and the error lists them.
    """
    from ..io.session import find_trials
    from ..structures import join_recordings

    folder = Path(args.project)
    trials = find_trials(folder)
    if len(trials) == 1:
        if trials[0] != folder:
            print(f"calibrating from {trials[0]}, the one trial found in {folder}")
        return load_inputs(argparse.Namespace(**{**vars(args), "project": str(trials[0])}), full_rig=True)
    shown = ", ".join(str(t.relative_to(folder)) for t in trials[:5]) + (", ..." if len(trials) > 5 else "")
    if args.sync:
        raise InputError(f"holds {len(trials)} Pose2Sim trials ({shown}), whose time offsets may differ: with "
                         f"--sync, calibrate from one of them (skeletrack calibrate {trials[0]} -o REFINED.toml --sync); "
                         "without --sync, from all of them at once", folder)
    if args.detections:
        raise InputError(f"holds {len(trials)} Pose2Sim trials ({shown}): --detections names one recording's "
                         "poses; give a trial folder with it, or leave it out", folder)
    loaded = [load_inputs(argparse.Namespace(**{**vars(args), "project": str(t)}), full_rig=True) for t in trials]
    rig = loaded[0][1]
    for trial, (_, other) in zip(trials[1:], loaded[1:]):
        if other.names != rig.names or not all(a.same_calibration(b) for a, b in zip(other, rig)):
            raise InputError(f"{trial} is calibrated otherwise than {trials[0]} (cameras, poses or time offsets): "
                             "calibrate each trial on its own", folder)
    # The joined sequence has the cameras some trial has detections for; the others are written as
    # given (refine_calibration's `given`), as for one trial.
    seen = {n for s, _ in loaded for n in s.rig.names}
    try:
        seq = join_recordings([s for s, _ in loaded], rig.subset([n for n in rig.names if n in seen]))
    except ValueError as exc:  # another pose model in one trial
        raise InputError(str(exc), folder) from None
    print(f"calibrating from the {len(trials)} trials in {folder} at once ({shown}): "
          f"{sum(len(s.frames) for s, _ in loaded)} frames")
    return seq, rig


def refine_calibration(seq, sync: bool, fix_intrinsics: bool, output, given=None, quiet: bool = True) -> "object":
    """Calibrate (``selfcal.calibrate``) and write the refined rig as TOML to ``output``.

    ``given`` is the whole calibration read (``seq.rig`` holds only the cameras with detections):
    its cameras without any are written as given, in its order, with a note in the result. Unless
    ``quiet``, a progress bar on stderr names the step running (``calibrate``'s ``on_step``).
    Nothing is written when the run fails (one InputError line, exit 2). The report says when the
    input was kept (the refined calibration did not lower the held-out reprojection error).
    """
    from dataclasses import replace

    from ..camera import Rig
    from ..io import write_calibration_toml
    from ..selfcal import calibrate

    if Path(output).suffix.lower() != ".toml":
        raise InputError(f"the refined calibration is written as TOML: the name must end in .toml; got {str(output)!r}")
    bar = progress(None, "calibrate", quiet, unit="step", bar_format="{desc} [{elapsed}]")  # steps differ in length: no rate

    def step(text: str) -> None:
        bar.set_description_str(f"calibrate: {text}", refresh=False)
        bar.update(1)

    redirect = nullcontext()
    if not quiet:  # the WARNINGs of the run above the bar, not into its line
        from tqdm.contrib.logging import logging_redirect_tqdm

        redirect = logging_redirect_tqdm()
    with redirect:
        try:  # GTSAM's own prints go to the log
            result = calibrate(seq, sync=sync, fix_intrinsics=fix_intrinsics, on_step=step)
        finally:
            bar.close()
    written = result.rig
    absent = [] if given is None else [n for n in given.names if n not in result.rig.names]
    if absent:
        written = Rig(result.rig[n] if n in result.rig.names else given[n] for n in given.names)
        note = (f"{', '.join(absent)}: no detections, so not refined: written as given (the others were "
                "refined without them, in the same frame)")
        if sync and given.names[0] in absent:
            note += f"; the time offsets are relative to {result.rig.names[0]}, the first camera with detections"
        result = replace(result, notes=result.notes + (note,))
    write_calibration_toml(written, output)
    return result

