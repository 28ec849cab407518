"""The flags several subcommands share, each defined once, as argparse parent parsers.

A subcommand takes the families it needs (``parents=[shared.common, shared.inputs, ...]``) and
adds its own flags after them.
"""

from __future__ import annotations

import argparse
import sys
from typing import NamedTuple

__all__ = ["LAYOUT", "Parser", "Parents", "parents"]


#: The input layout: the epilog of the commands that read detections.
LAYOUT = """\
input layout:
  --calibration  a Pose2Sim/anipose TOML, OpenCV intri.yml+extri.yml (a folder or either
                 file), a folder of 3x4 P*.txt matrices, 4D Association calibration.json,
                 VoxelPose or CMU Panoptic calibration JSON (recognised from content)
  --detections   a folder with one subfolder of OpenPose JSON files per camera
                 (cam01_json/cam01.000012.json or *_000000000012_keypoints.json; subfolders
                 are matched to calibration cameras by name), COCO-keypoint JSON from
                 mmpose/rtmlib (one file or one folder per camera; BODY_25 and BODY_25B
                 are told apart from the poses), a VoxelPose prediction .pkl, or a 4D
                 Association detection/ folder of bottom-up candidates
  PROJECT_DIR    a Pose2Sim trial (pose/<camera>_json/), its calibration in a folder named
                 *calib* in it or above it, its Config.toml chain (frame_rate, pose_model,
                 frame_range); the per-person .trc files go into PROJECT_DIR/pose-3d/ as
                 Pose2Sim names them. A session or participant folder: each trial in it
"""


class Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line and exit 2, as for input errors
        self.print_usage(sys.stderr)
        self.exit(2, f"{self.prog}: error: {message}\n")


class Parents(NamedTuple):
    """The parent parsers, one per family of flags."""

    common: argparse.ArgumentParser  # -q, -v: every subcommand
    calibration: argparse.ArgumentParser  # --calibration, --calibration-format
    inputs: argparse.ArgumentParser  # the calibration's, --detections, --format, --skeleton, --frames
    configuration: argparse.ArgumentParser  # --config, --set
    workers: argparse.ArgumentParser  # --workers
    execution: argparse.ArgumentParser  # --workers, --scheduler, --dask-local, --checkpoint, --chunk-frames


def parents() -> Parents:
    """Build the parent parsers (once per :func:`~skeletrack.cli.build_parser`)."""
    common = _family()
    common.add_argument("-q", "--quiet", action="store_true", help="no progress bars")
    common.add_argument("-v", "--verbose", action="count", default=0, help="log what happens (-vv for debug)")

    calibration = _family()
    calibration.add_argument("--calibration", metavar="PATH", help="the calibration (or give the PROJECT_DIR)")
    calibration.add_argument("--calibration-format", metavar="F",
                             help="force a calibration format (toml, opencv, pmat, 4da, voxelpose, panoptic)")

    inputs = _family(calibration)
    inputs.add_argument("--detections", metavar="PATH")
    inputs.add_argument("--format", metavar="F", help="force a detection format (openpose, coco, voxelpose, bottomup)")
    inputs.add_argument("--skeleton", metavar="NAME",
                        help="keypoint layout (body25, body25b, coco17, halpe26, coco133, shelf14); "
                        "default: from the keypoint count and, for 25, the poses")
    inputs.add_argument("--frames", metavar="A:B", help="process frames A..B-1 only")

    configuration = _family()
    configuration.add_argument("--config", metavar="FILE", help="TOML configuration (see `skeletrack config`)")
    configuration.add_argument("--set", action="append", default=[], metavar="STAGE.KEY=VALUE",
                               help="override one configuration parameter (repeatable), e.g. --set association.tau_m=0.12")

    workers = _family()
    workers.add_argument("--workers", type=int, metavar="N",
                         help="processes running frames and tracks in parallel (0: one per core; output identical to 1)")

    execution = _family(workers)
    execution.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                           help="run on a Dask cluster (pip install \"skeletrack[dask]\")")
    execution.add_argument("--dask-local", type=int, metavar="N", help="run on a local Dask cluster of N workers")
    execution.add_argument("--checkpoint", metavar="DIR",
                           help="save finished chunks in DIR; rerun the same command to resume after an interruption")
    execution.add_argument("--chunk-frames", type=int, metavar="N",
                           help="frames per chunk of a parallel or checkpointed run (500)")
    return Parents(common, calibration, inputs, configuration, workers, execution)


def _family(*included: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """A parent parser: no -h of its own, the flags of ``included`` first."""
    return argparse.ArgumentParser(add_help=False, parents=list(included))
