"""Associate and triangulate the 2D poses of one frame, and print the 3D joints.

``reconstruct_frame`` is the per-frame step in one call: it undoes left/right swaps, groups the
frame's 2D poses across cameras into people and triangulates each person's joints (with a
tracker's predictions it lets tracked people claim their poses first; none here). It returns a
``FrameResult``: ``points`` (K, J, 3) in metres, world frame; ``status`` (K, J), a ``JointStatus``
per joint (a joint that could not be triangulated is NaN with a reason, never an exception); and
``labels``, per camera the skeleton each 2D pose went to (-1: none).

Without arguments the frame is synthetic (4 people, 5 cameras, a detector with noise and errors)
and the skeletons are also matched to the truth. With ``--calibration`` and ``--detections`` it is
a frame of your own data, in any format ``skeletrack reconstruct`` reads.

Run: python examples/triangulate_one_frame.py [--calibration CALIB --detections DET [--frame N]] [--out DIR]
(writes DIR/frame.npz with the skeletons; DIR defaults to a new temporary folder)
"""

import argparse
import tempfile
from collections import Counter
from pathlib import Path

import numpy as np

from skeletrack.frame import reconstruct_frame
from skeletrack.io import read_calibration, read_detections
from skeletrack.metrics import match_skeletons
from skeletrack.structures import JointStatus
from skeletrack.synthetic import make_scene


def load_frame(args):
    """The rig, the keypoint layout, one frame's 2D poses (FrameDetections) and its truth (or None)."""
    if args.calibration:
        detections = read_detections(args.detections, read_calibration(args.calibration))  # formats from content
        frame = detections.frames[0] if args.frame is None else args.frame
        if frame not in detections.frames:
            raise SystemExit(f"no frame {frame} in {args.detections}: {detections.frames[0]}..{detections.frames[-1]}")
        # detections.rig: the calibration's cameras that have detections, in the order of frame.poses
        return detections.rig, detections.skeleton, detections[frame], None
    scene = make_scene("lab", seed=4, frames=1)
    frame = scene.detections[scene.frames[0]]  # per camera a (D_c, 25, 3) array: x px, y px, confidence
    return scene.rig, scene.skeleton, frame, scene.truth[frame.frame]


def main(args) -> None:
    rig, skeleton, frame, truth = load_frame(args)
    print(f"frame {frame.frame}: {frame.num_poses} 2D poses in {len(rig)} cameras")

    result = reconstruct_frame(rig, skeleton, frame)  # default FrameParams; see `skeletrack config`
    print(f"{result.num_skeletons} skeletons")
    for k in range(result.num_skeletons):
        ok = result.status[k] == JointStatus.OK
        failed = Counter(JointStatus(s).name for s in result.status[k][~ok])
        views = [c for c, labels in enumerate(result.labels) if k in labels]
        print(f"  skeleton {k}: {ok.sum()} of {skeleton.num_joints} joints"
              + (f" ({', '.join(f'{n} {s}' for s, n in failed.items())})" if failed else "")
              + f", from cameras {views}, mean reprojection error {np.nanmean(result.reproj_px[k]):.1f} px")

    # The 3D joints, four skeletons per table.
    for first in range(0, result.num_skeletons, 4):
        ks = range(first, min(first + 4, result.num_skeletons))
        print(f"\n{'joint (m)':11s}" + "".join(f"  {f'skeleton {k}: x y z':>20s}" for k in ks))
        for j, name in enumerate(skeleton.joints):
            cells = [" ".join(f"{v:6.3f}" for v in result.points[k, j]) if np.all(np.isfinite(result.points[k, j]))
                     else "-" for k in ks]
            print(f"{name:11s}" + "".join(f"  {cell:>20s}" for cell in cells))

    if truth is not None:  # one-to-one matching (Hungarian) of skeletons to the true people
        match = match_skeletons(result.points, truth.points, gate_m=0.5)
        print()
        for k, p, cost in zip(match.pred_index, match.true_index, match.cost_m):
            print(f"person {truth.person_ids[p]}: skeleton {k}, mean joint error {cost * 1e3:.0f} mm")

    args.out.mkdir(parents=True, exist_ok=True)
    np.savez(args.out / "frame.npz", points=result.points, status=result.status, joints=skeleton.joints)
    print(f"wrote {args.out / 'frame.npz'}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--calibration", type=Path, help="a calibration file (Pose2Sim TOML, 4D Association JSON...)")
    parser.add_argument("--detections", type=Path, help="2D detections (folder of OpenPose JSON folders...)")
    parser.add_argument("--frame", type=int, help="frame number (default: the first)")
    parser.add_argument("--out", type=Path, help="output folder (default: a new temporary folder)")
    args = parser.parse_args()
    if (args.calibration is None) != (args.detections is None):
        parser.error("give both --calibration and --detections, or neither (synthetic frame)")
    args.out = args.out or Path(tempfile.mkdtemp(prefix="skeletrack-example-"))
    main(args)
