"""Shelf: where do the OpenPose detections put each camera when handed the annotated 3D joints?

Issue 15's criterion 5 asks self-calibration to bring Shelf's cameras back within 0.3 deg of the
published calibration; from the moved calibration and from the published one alike it lands on
one rig up to about 0.5 deg from it (``selfcal.py --only 5``). That rig is either self-calibration
going wrong, or where these detections say the cameras are. This benchmark separates the two
without any association or self-calibration: it pairs each camera's OpenPose poses with the
ground truth's annotated people (``gt.txt``: 3D joints, in the published frame), and resects each
camera from those 2D-3D pairs alone (its pose, K and distortion as published; Huber loss on the
pixel residuals, from the published pose).

Per camera it prints:

- the pairs (limb joints: shoulders, elbows, wrists, knees, ankles; ``--hips`` adds the hips), and
  their median reprojection error under the published camera, with its median residual vector
  (a shift the detections share);
- the camera resected from the truth (``truth``): its angle and centre distance from the published
  one, its residual, and the same resection from each of ``--blocks`` contiguous blocks of frames
  (their angles from the published camera, and the largest from the camera resected from all):
  how much it depends on where the people were;
- ``calibrate``'s rig refined from the published one (``--fix-intrinsics``; carried onto the
  published frame by the Umeyama similarity of the centres, as criterion 5 does): its distance from
  the published camera and from the ``truth`` camera.

Then the same published error with the truth's frames paired with the detections' a frame or two
earlier or later (``--shifts``: is ``gt.txt`` in step with the detections?); the cameras resected
together with one world-frame offset per joint (the annotators' joint against OpenPose's, their
mean held at zero), in case the two place a joint differently; and average PCP with each rig
(``reconstruct`` and ``evaluate_shelf``, as ``selfcal.py``).

If the detections, handed the annotated 3D joints, place the cameras as far from the published
calibration as self-calibration does, the published calibration is not what these detections
support to within that angle, and a bound below it asks for a rig they cannot give.

Usage (from the repository root, in skeletrack's environment)::

    python benchmarks/selfcal_shelf_truth.py DATA_DIR [--hips] [--min-confidence 0.3] [--shifts -2 -1 1 2] [--json out.json]
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
import warnings

import cv2
import numpy as np
from scipy.optimize import least_squares, linear_sum_assignment

from _common import read_shelf, shelf_root, write_json
from skeletrack.camera import Rig
from skeletrack.evaluation import evaluate_shelf
from skeletrack.io.shelf import read_shelf_gt
from skeletrack.pipeline import reconstruct
from skeletrack.selfcal import align_rig, calibrate, rig_errors, with_rig
from skeletrack.selfcal.report import rotation_angle_deg
from skeletrack.skeleton import get_skeleton

LIMBS = ("RAnkle", "RKnee", "LKnee", "LAnkle", "RWrist", "RElbow", "RShoulder", "LShoulder", "LElbow", "LWrist")
HIPS = ("RHip", "LHip")
GATE_PX = 40.0  # a detection pairs with an annotated person when its median joint distance is within this
HUBER_PX = 5.0


def pairs(seq, truth, names, min_conf: float, shift: int = 0) -> list[dict]:
    """Per camera, the 2D-3D pairs ``{"X": (n, 3) m, "uv": (n, 2) px, "frame": (n,)}``: each
    annotated person matched to one detection of the camera (Hungarian on the median distance of
    the published projection of its joints to the detection's, within ``GATE_PX``); the truth's
    frame f with the detections' frame f + ``shift``."""
    rig = seq.rig
    gi = [get_skeleton("shelf14").joints.index(n) for n in names]
    di = [seq.skeleton.joints.index(n) for n in names]
    out = [{"X": [], "uv": [], "frame": [], "joint": []} for _ in rig]
    for f in truth.frames:
        if f + shift not in seq.frames:
            continue
        _, joints, _ = truth.at(int(f))
        if not len(joints):
            continue
        X = joints[:, gi]  # (P, J, 3)
        fd = seq[int(f) + shift]
        for c, cam in enumerate(rig):
            poses = fd.poses[c]
            if not len(poses):
                continue
            det = poses[:, di]  # (D, J, 3): u, v, confidence
            proj = cam.project(X)  # (P, J, 2)
            ok = (det[None, :, :, 2] >= min_conf) & np.isfinite(proj[:, None, :, 0]) & np.isfinite(X[:, None, :, 0])
            dist = np.linalg.norm(proj[:, None] - det[None, :, :, :2], axis=-1)
            with np.errstate(invalid="ignore"), warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # a pair without a joint in common: inf below
                cost = np.where(ok.sum(axis=-1) >= 4, np.nanmedian(np.where(ok, dist, np.nan), axis=-1), np.inf)
            rows, cols = linear_sum_assignment(np.where(np.isfinite(cost), cost, 1e9))
            for p, d in zip(rows, cols):
                if cost[p, d] <= GATE_PX:
                    keep = ok[p, d]
                    out[c]["X"].append(X[p][keep])
                    out[c]["uv"].append(det[d][keep, :2])
                    out[c]["frame"].append(np.full(int(keep.sum()), int(f)))
                    out[c]["joint"].append(np.flatnonzero(keep))
    empty = {"X": np.zeros((0, 3)), "uv": np.zeros((0, 2)), "frame": np.zeros(0, int), "joint": np.zeros(0, int)}
    return [{k: np.concatenate(v) if v else empty[k] for k, v in o.items()} for o in out]


def resect(cam, X: np.ndarray, uv: np.ndarray):
    """``cam`` with its pose refitted to the pairs (Huber on the pixel residuals), from its own pose."""
    def camera(x):
        R, _ = cv2.Rodrigues(x[:3])
        return cam.with_pose(R, x[3:])

    def residual(x):
        r = camera(x).project(X) - uv
        return np.nan_to_num(r, nan=1e3).ravel()

    x0 = np.concatenate([cv2.Rodrigues(cam.R)[0].ravel(), cam.t])
    fit = least_squares(residual, x0, loss="huber", f_scale=HUBER_PX, x_scale="jac")
    return camera(fit.x)


def resect_with_joint_offsets(rig, got, n_joints: int):
    """Every camera's pose and one world-frame offset per joint (the annotators' joint against
    OpenPose's, (J, 3) m, their mean held at 0: a common shift is the rig's translation), fitted
    together to the pairs (Huber on the pixel residuals), from the published poses."""
    C = len(rig)

    def unpack(x):
        cams = Rig(cam.with_pose(cv2.Rodrigues(x[6 * c:6 * c + 3])[0], x[6 * c + 3:6 * c + 6]) for c, cam in enumerate(rig))
        return cams, x[6 * C:].reshape(n_joints, 3)

    def residual(x):
        cams, d = unpack(x)
        r = [np.nan_to_num(cam.project(g["X"] + d[g["joint"]]) - g["uv"], nan=1e3).ravel() for cam, g in zip(cams, got)]
        return np.concatenate(r + [1e3 * d.mean(axis=0)])  # the gauge: 1 mm of mean offset costs 1 px

    x0 = np.concatenate([np.concatenate([cv2.Rodrigues(cam.R)[0].ravel(), cam.t]) for cam in rig]
                        + [np.zeros(3 * n_joints)])
    fit = least_squares(residual, x0, loss="huber", f_scale=HUBER_PX, x_scale="jac")
    return unpack(fit.x)


def median_error(cam, X, uv) -> tuple[float, np.ndarray]:
    r = cam.project(X) - uv
    return float(np.nanmedian(np.linalg.norm(r, axis=1))), np.nanmedian(r, axis=0)


def pcp(seq, rig, gt_path) -> float:
    return float(evaluate_shelf(reconstruct(with_rig(seq, rig)), gt_path).pcp.headline_average_total_pct)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("data_dir", help="the shared data folder (shelf/4da)")
    ap.add_argument("--hips", action="store_true", help="pair the hips too (their definitions differ most)")
    ap.add_argument("--min-confidence", type=float, default=0.3)
    ap.add_argument("--blocks", type=int, default=5, help="also resect each camera from this many contiguous "
                    "blocks of frames")
    ap.add_argument("--shifts", type=int, nargs="*", default=[-2, -1, 1, 2],
                    help="also the published cameras' median error with the truth's frame f paired with the "
                    "detections' f + N (is gt.txt in step with the detections?)")
    ap.add_argument("--json")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    t0 = time.perf_counter()
    seq = read_shelf(args.data_dir)
    gt_path = shelf_root(args.data_dir) / "gt.txt"
    truth = read_shelf_gt(gt_path)
    published = seq.rig
    names = LIMBS + (HIPS if args.hips else ())
    got = pairs(seq, truth, names, args.min_confidence)
    shifted = {}
    for n in args.shifts:
        other = pairs(seq, truth, names, args.min_confidence, n)
        shifted[n] = [median_error(cam, g["X"], g["uv"])[0] for cam, g in zip(published, other)]
    own = calibrate(seq, fix_intrinsics=True)
    refined = align_rig(own.rig, published)
    resected, blocks = [], []
    edges = np.linspace(truth.frames.min(), truth.frames.max() + 1, args.blocks + 1)
    for cam, g in zip(published, got):
        if not len(g["X"]):
            raise SystemExit(f"camera {cam.name}: no detection paired with an annotated person")
        full = resect(cam, g["X"], g["uv"])
        resected.append(full)
        # Contiguous blocks of frames (neighbouring frames hold nearly the same poses, so an even/odd
        # split would only show that the fit repeats): how much the camera depends on the part of
        # the recording it is resected from.
        parts = [resect(cam, g["X"][m], g["uv"][m]) for m in
                 ((g["frame"] >= lo) & (g["frame"] < hi) for lo, hi in zip(edges[:-1], edges[1:])) if m.sum() >= 50]
        blocks.append([rotation_angle_deg(b.R, cam.R) for b in parts] + [max(rotation_angle_deg(b.R, full.R) for b in parts)])
    truth_rig = Rig(resected)
    offset_rig, offsets = resect_with_joint_offsets(published, got, len(names))
    # The mean offset is held at zero, so the rig stays in the published frame: compared directly,
    # as the resected cameras are.
    offset_e = rig_errors(offset_rig, published, align=False)
    offset_self = rig_errors(refined, offset_rig, align=False)
    print(f"Shelf, OpenPose detections paired with gt.txt's annotated people ({len(names)} joints: {', '.join(names)}; "
          f"confidence >= {args.min_confidence:g}; gate {GATE_PX:g} px; Huber {HUBER_PX:g} px)")
    print(f"{'camera':>6s} {'pairs':>6s} {'pub px':>7s} {'shift px':>13s} | {'truth: deg':>10s} {'cm':>6s} {'px':>5s} "
          f"{'blocks deg':>11s} {'vs all':>6s} | {'self: deg':>9s} {'cm':>6s} {'px':>5s} | {'self-truth deg':>14s} {'cm':>6s}")
    rows = []
    for c, (cam, g) in enumerate(zip(published, got)):
        pub_px, shift = median_error(cam, g["X"], g["uv"])
        row = {"camera": cam.name, "pairs": int(len(g["X"])), "published_px": pub_px, "shift_px": shift.tolist(),
               "truth_rot_deg": rotation_angle_deg(resected[c].R, cam.R),
               "truth_centre_cm": 100 * float(np.linalg.norm(resected[c].center - cam.center)),
               "truth_px": median_error(resected[c], g["X"], g["uv"])[0],
               "blocks_rot_deg": blocks[c][:-1], "blocks_from_all_max_deg": blocks[c][-1],
               "self_rot_deg": rotation_angle_deg(refined[c].R, cam.R),
               "self_centre_cm": 100 * float(np.linalg.norm(refined[c].center - cam.center)),
               "self_px": median_error(refined[c], g["X"], g["uv"])[0],
               "self_truth_rot_deg": rotation_angle_deg(refined[c].R, resected[c].R),
               "self_truth_centre_cm": 100 * float(np.linalg.norm(refined[c].center - resected[c].center)),
               "offsets_rot_deg": float(offset_e["rotation_deg"][c]), "offsets_centre_cm": 100 * float(offset_e["centre_m"][c]),
               "offsets_px": median_error(offset_rig[c], g["X"] + offsets[g["joint"]], g["uv"])[0],
               "self_offsets_rot_deg": float(offset_self["rotation_deg"][c]),
               "self_offsets_centre_cm": 100 * float(offset_self["centre_m"][c])}
        rows.append(row)
        print(f"{cam.name:>6s} {row['pairs']:6d} {pub_px:7.2f} {shift[0]:+6.2f},{shift[1]:+6.2f} | "
              f"{row['truth_rot_deg']:10.3f} {row['truth_centre_cm']:6.2f} {row['truth_px']:5.2f} "
              f"{min(blocks[c][:-1]):5.2f}-{max(blocks[c][:-1]):5.2f} {blocks[c][-1]:6.2f} | {row['self_rot_deg']:9.3f} "
              f"{row['self_centre_cm']:6.2f} {row['self_px']:5.2f} | {row['self_truth_rot_deg']:14.3f} "
              f"{row['self_truth_centre_cm']:6.2f}", flush=True)
    for n, px in sorted(shifted.items()):
        print(f"  the truth's frame f against the detections' f {n:+d}: median error under the published cameras "
              + ", ".join(f"{v:.2f}" for v in px) + " px")
    print("with one world-frame offset per joint fitted beside the cameras (the annotators' joints against OpenPose's):")
    print("  joint offsets, cm: " + "; ".join(f"{n} {100 * o[0]:+.1f},{100 * o[1]:+.1f},{100 * o[2]:+.1f}"
                                          for n, o in zip(names, offsets)))
    for row in rows:
        print(f"  {row['camera']:>6s}: {row['offsets_rot_deg']:.3f} deg, {row['offsets_centre_cm']:.2f} cm from the "
              f"published (residual {row['offsets_px']:.2f} px); self-calibrated against it {row['self_offsets_rot_deg']:.3f} "
              f"deg, {row['self_offsets_centre_cm']:.2f} cm")
    scores = {"published": pcp(seq, published, gt_path), "truth": pcp(seq, truth_rig, gt_path),
              "truth_offsets": pcp(seq, align_rig(offset_rig, published), gt_path), "self": pcp(seq, refined, gt_path)}
    print(f"average PCP: published {scores['published']:.2f}, resected from the truth {scores['truth']:.2f} "
          f"(with the joint offsets {scores['truth_offsets']:.2f}), "
          f"self-calibrated (from the published, K fixed) {scores['self']:.2f}; {time.perf_counter() - t0:.0f} s")
    write_json(args.json, args, cameras=rows, joint_offsets_m=dict(zip(names, offsets.tolist())),
               shifted_published_px={str(k): v for k, v in shifted.items()}, pcp=scores)
    return 0


if __name__ == "__main__":
    sys.exit(main())
