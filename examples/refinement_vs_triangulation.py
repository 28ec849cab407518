"""Factor-graph refinement against plain triangulation, on the same input.

The same capture is reconstructed twice: with ``RefinementParams(enabled=False)``, the robust
per-frame triangulation linked into tracks and filtered by the tracker, and with the default GTSAM
refinement of every track (reprojection, constant velocity, constant bone lengths). For each it
prints MPJPE against the truth, the spread of each bone's length within a track (a rigid bone has
none), jitter (mean joint acceleration: detector noise raises it above the truth's, the smoothness
prior lowers it, below the truth's where the prior is tight: an estimate that minimises position
error also shrinks the accelerations) and the seconds per run.

Without arguments the input is synthetic: the ``lab`` preset (4 people, 5 cameras, 3 s at 30 fps,
a detector with noise, swaps, splits and false positives). With ``--calibration`` and
``--detections`` it is your own data, which has no truth: no MPJPE, but bone spread and jitter
still tell the two apart. ``skeletrack compare PROJECT_DIR --truth truth.json`` prints a similar
table for a project on disk.

Run: python examples/refinement_vs_triangulation.py [--frames N] [--calibration CALIB --detections DET] [--out DIR]
(writes DIR/plain.json and DIR/refined.json; DIR defaults to a new temporary folder)
"""

import argparse
import tempfile
from pathlib import Path

import numpy as np

from skeletrack.config import Config
from skeletrack.evaluation import evaluate_scene
from skeletrack.io import read_calibration, read_detections
from skeletrack.io.reconstruction import write_reconstruction
from skeletrack.pipeline import reconstruct
from skeletrack.project import truth_reconstruction
from skeletrack.refinement import RefinementParams
from skeletrack.synthetic import make_scene


def bone_length_sd_m(tracks, bones: np.ndarray) -> float:
    """Standard deviation of each bone's length within a track, mean over bones and tracks, metres."""
    sd = []
    for track in tracks:
        lengths = np.linalg.norm(track.points[:, bones[:, 0]] - track.points[:, bones[:, 1]], axis=-1)  # (T, B)
        seen = np.isfinite(lengths).sum(axis=0) >= 3
        if seen.any():
            sd.append(np.nanstd(lengths[:, seen], axis=0).mean())
    return float(np.mean(sd))


def jitter_mps2(tracks, fps: float) -> float:
    """Mean joint acceleration |x[t-1] - 2 x[t] + x[t+1]| * fps^2 over consecutive frames, m/s^2."""
    acc = []
    for track in tracks:
        steps = np.diff(track.frames)
        consecutive = (steps[:-1] == 1) & (steps[1:] == 1)
        second_diff = track.points[:-2] - 2 * track.points[1:-1] + track.points[2:]
        a = np.linalg.norm(second_diff[consecutive], axis=-1) * fps**2
        acc.append(a[np.isfinite(a)])
    return float(np.concatenate(acc).mean())


def main(args) -> None:
    if args.calibration:
        detections, truth = read_detections(args.detections, read_calibration(args.calibration)), None
        detections = detections.select(detections.frames[:args.frames])
    else:
        scene = make_scene("lab", seed=0, frames=args.frames or 90)
        detections, truth = scene.detections, truth_reconstruction(scene)
        print(f"{scene!r}")
    fps = detections.fps or Config().tracking.fps  # the input's rate, else the tracker's default
    bones = detections.skeleton.bone_array
    print(f"{'':20s} {'MPJPE (mm)':>10s} {'bone sd (mm)':>12s} {'jitter (m/s^2)':>14s} {'time (s)':>8s}")
    for name, enabled in (("plain triangulation", False), ("refined", True)):
        rec = reconstruct(detections, Config(refinement=RefinementParams(enabled=enabled)))
        # Seconds per stage (read, associate, track, refine), without the one-time compilation of
        # the association kernel.
        seconds = sum(t for stage, t in rec.timings.items() if stage != "compile")
        mpjpe = f"{evaluate_scene(rec, truth).mpjpe_m * 1e3:10.1f}" if truth is not None else f"{'-':>10s}"
        write_reconstruction(rec, args.out / f"{name.split()[0]}.json")
        print(f"{name:20s} {mpjpe} {bone_length_sd_m(rec.tracks, bones) * 1e3:12.2f} "
              f"{jitter_mps2(rec.tracks, fps):14.1f} {seconds:8.2f}")
    if truth is not None:
        print(f"{'truth':20s} {'':10s} {bone_length_sd_m(truth.tracks, bones) * 1e3:12.2f} "
              f"{jitter_mps2(truth.tracks, fps):14.1f}")
    print(f"wrote {args.out / 'plain.json'} and {args.out / 'refined.json'}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, help="frames to reconstruct (synthetic: 90; your data: all)")
    parser.add_argument("--calibration", type=Path, help="your calibration (with --detections)")
    parser.add_argument("--detections", type=Path, help="your 2D detections, any format skeletrack reads")
    parser.add_argument("--out", type=Path, help="output folder (default: a new temporary folder)")
    args = parser.parse_args()
    if (args.calibration is None) != (args.detections is None):
        parser.error("give both --calibration and --detections, or neither (synthetic scene)")
    args.out = args.out or Path(tempfile.mkdtemp(prefix="skeletrack-example-"))
    main(args)
