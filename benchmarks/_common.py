"""Helpers shared by the benchmark scripts."""

from __future__ import annotations

import os
import platform
from pathlib import Path

import numpy as np

from skeletrack.config import Config, apply_overrides, load_config


def add_config_args(parser) -> None:
    parser.add_argument("--config", metavar="FILE", help="TOML configuration (see `skeletrack config`)")
    parser.add_argument("--set", metavar="STAGE.KEY=VALUE", action="append", default=[],
                        help="override one parameter, e.g. --set association.joint_cost_cap_m=0.2")


def config_from_args(args) -> Config:
    """The configuration of --config with every --set applied (``stage.key=value`` or
    ``stage.table.key=value`` for nested parameters such as ``refinement.noise.kernel``)."""
    base = load_config(args.config) if args.config else Config()
    return apply_overrides(base, args.set)


def machine() -> str:
    """One line describing this machine, for the figures' provenance."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}"


def source_state() -> str:
    """The library's git commit, and the files of src/ changed since (others may be editing them)."""
    import subprocess
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True,
                             check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "src"], cwd=root, capture_output=True,
                               text=True, check=True).stdout.split("\n")
    except (OSError, subprocess.CalledProcessError):
        return "unknown (not a git checkout)"
    changed = [ln[3:] for ln in dirty if ln.strip()]
    return f"commit {rev}" + (f" + uncommitted changes in {', '.join(changed)}" if changed else " (clean)")


def write_json(path, args, **fields) -> None:
    """A benchmark's figures as JSON to ``path`` (nothing when it is None), with the machine, the
    source state and the command's arguments (``args``, an argparse namespace) beside them."""
    if path is None:
        return
    import json

    with open(path, "w") as fh:
        json.dump({"machine": machine(), "source": source_state(), "args": vars(args), **fields}, fh, indent=1)


def parse_assignments(items) -> dict:
    """``["key=value", ...]`` to a dict, each value read as a Python literal when it is one
    (``3``, ``0.5``, ``True``, ``(3.0, 4.0)``), else kept as the string."""
    import ast

    out = {}
    for item in items:
        key, _, value = item.partition("=")
        try:
            out[key] = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            out[key] = value
    return out


def jitter(tracks, fps: float) -> float:
    """Mean joint acceleration |x[t-1] - 2 x[t] + x[t+1]| * fps^2 over consecutive frames of the
    tracks (anything with ``frames`` and ``points``), m/s^2."""
    acc = []
    for t in tracks:
        if len(t.frames) < 3:
            continue
        consecutive = (np.diff(t.frames)[:-1] == 1) & (np.diff(t.frames)[1:] == 1)
        a = np.linalg.norm(t.points[:-2] - 2 * t.points[1:-1] + t.points[2:], axis=-1)[consecutive] * fps * fps
        acc.append(a[np.isfinite(a)])
    return float(np.concatenate(acc).mean()) if acc else float("nan")


def shelf_root(data_dir) -> Path:
    """Where Shelf's 4D Association files are under the shared data folder ``data_dir``."""
    return Path(data_dir) / "shelf" / "4da"


def read_shelf(data_dir):
    """Shelf's calibration and OpenPose detections (4D Association's files) as a DetectionSequence."""
    from skeletrack.io import read_calibration, read_detections

    root = shelf_root(data_dir)
    return read_detections(root / "detection", read_calibration(root / "calibration.json"))


def pipeline_problems(seq, config):
    """The refinement problems of the default pipeline's tracks on ``seq`` (per-frame stages, guided
    when ``config.tracking.guided``, then tracking), as ``reconstruct`` builds them."""
    from skeletrack.pipeline import per_frame
    from skeletrack.refinement import frame_observations, track_problems
    from skeletrack.tracking import IncrementalTracker

    fps = seq.fps or config.tracking.fps
    tracker = IncrementalTracker(config.tracking, fps, release=False)
    predict = (lambda f: tracker.predict(f)[1]) if config.tracking.guided else None
    measured = {}
    for result in per_frame(seq, config, predict=predict):
        measured.update(frame_observations([result]))
        tracker.push(result)
    tracks, membership = tracker.finish()
    return track_problems(tracks, membership, measured, seq.rig, seq.skeleton, fps)
