"""Self-calibration: a rig a few degrees off and out of step, refined from the people it sees.

Without arguments the input is synthetic: the ``lab`` preset (4 people, 5 cameras, 150 frames at
30 fps, a detector with noise, swaps, splits and false positives) whose calibration is wrong, every
camera turned by 2 deg and moved by 10 cm, and whose cameras are out of step by up to 6 frames;
the true cameras and offsets are kept aside. The script reconstructs with the wrong calibration as
given, then calibrates (``skeletrack.selfcal.calibrate`` with ``sync=True``: camera poses, focal
lengths where the data contradict the given ones, and time offsets), reconstructs with the refined
rig, and prints for both runs MPJPE, association F1 and the cameras' errors against the truth,
beside the true cameras with the true offsets. A
refined rig keeps the starting calibration's mean position, orientation and scale, so its
skeletons are carried into the truth's frame first (``align_reconstruction``).

With ``--calibration`` and ``--detections`` it is your own data, which has no truth: the script
prints the report (per camera: how far it moved, the reprojection error of held-out poses before
and after, what it held) and, with ``--sync``, the time offsets. Either way it writes the refined
cameras as a Pose2Sim / anipose TOML, ``time_offset_frames`` in each camera's table; hand that file
to ``skeletrack reconstruct --calibration``, which applies the offsets.

Run: python examples/self_calibration.py [--frames N] [--calibration CALIB --detections DET [--sync]] [--out DIR]
(writes DIR/refined.toml; DIR defaults to a new temporary folder)
"""

import argparse
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

from skeletrack.camera import Rig
from skeletrack.evaluation import evaluate_scene
from skeletrack.io import read_calibration, read_detections, write_calibration_toml
from skeletrack.pipeline import reconstruct
from skeletrack.project import truth_reconstruction
from skeletrack.selfcal import align_reconstruction, calibrate, rig_errors, with_rig
from skeletrack.synthetic import make_scene


def main(args) -> None:
    if args.calibration:
        given = read_calibration(args.calibration)
        detections = read_detections(args.detections, given)  # its rig: the cameras with detections
        if args.frames:
            detections = detections.select(detections.frames[:args.frames])
        result = calibrate(detections, sync=args.sync)
        print(result.format())
        # A camera without detections is not refined: written as given, in the input's order.
        rig = Rig(result.rig[n] if n in result.rig.names else given[n] for n in given.names)
    else:
        scene = make_scene("lab", seed=0, frames=args.frames or 150, rotation_error_deg=2.0,
                           translation_error_m=0.10, time_offset_max_frames=6)
        detections, truth, true_rig = scene.detections, truth_reconstruction(scene), scene.truth.rig
        print(f"{scene!r}")
        print(f"true time offsets (frames): {scene.truth.time_offsets_frames.astype(int).tolist()}")
        result = calibrate(detections, sync=True)
        print(f"found time offsets (frames): {np.round(result.time_offsets_frames, 2).tolist()}")
        print(f"{'':22s} {'MPJPE (mm)':>10s} {'F1':>6s} {'rot max (deg)':>13s} {'centre max (cm)':>15s}")
        # The calibration as given, which takes the cameras as in step.
        rec = reconstruct(detections)
        given = rig_errors(detections.rig, true_rig)
        report = evaluate_scene(rec, truth)
        print(f"{'given calibration':22s} {report.mpjpe_m * 1e3:10.1f} {report.association.f1:6.3f} "
              f"{given['rotation_deg'].max():13.3f} {100 * given['centre_m'].max():15.2f}")
        # The refined one, its time offsets applied: frames in the first camera's timeline.
        rec = reconstruct(with_rig(detections, result.rig))
        rec, _, refined = align_reconstruction(rec, result.rig, true_rig)
        report = evaluate_scene(rec, truth)
        print(f"{'self-calibrated':22s} {report.mpjpe_m * 1e3:10.1f} {report.association.f1:6.3f} "
              f"{refined['rotation_deg'].max():13.3f} {100 * refined['centre_m'].max():15.2f}")
        true_in_step = Rig(replace(c, time_offset_frames=float(d))
                           for c, d in zip(true_rig, scene.truth.time_offsets_frames))
        rec = reconstruct(with_rig(detections, true_in_step))
        report = evaluate_scene(rec, truth)
        print(f"{'true, with offsets':22s} {report.mpjpe_m * 1e3:10.1f} {report.association.f1:6.3f}")
        print(f"self-calibration took {result.timings['total']:.1f} s: {result.status}")
        rig = result.rig
    write_calibration_toml(rig, args.out / "refined.toml")
    print(f"wrote {args.out / 'refined.toml'}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, help="frames to use (synthetic: 150; your data: all)")
    parser.add_argument("--calibration", type=Path, help="your rough calibration (with --detections)")
    parser.add_argument("--detections", type=Path, help="your 2D detections, any format skeletrack reads")
    parser.add_argument("--sync", action="store_true", help="your data: also find each camera's time offset")
    parser.add_argument("--out", type=Path, help="output folder (default: a new temporary folder)")
    args = parser.parse_args()
    if (args.calibration is None) != (args.detections is None):
        parser.error("give both --calibration and --detections, or neither (synthetic scene)")
    if args.sync and args.calibration is None:
        parser.error("--sync is for your data; on the synthetic scene the time offsets are always searched for")
    args.out = args.out or Path(tempfile.mkdtemp(prefix="skeletrack-example-"))
    main(args)
