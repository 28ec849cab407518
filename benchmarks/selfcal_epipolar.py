"""The first round of self-calibration, camera pair by camera pair: how good are its essential matrices?

Self-calibration (issue 15) first matches the cameras' tracklets by epipolar distances under an
essential matrix per camera pair, fitted by RANSAC to the joints of the likely tracklet pairs
(``skeletrack.selfcal.epipolar``). On the pitch that first round decides whether the run ends
right (BENCHMARKS, "Self-calibration": one seed of four succeeds). This script measures, on the
scenes of the self-calibration criteria, each camera pair's model against the truth:

- the rotation of the model (the one of its two decompositions nearest the truth) against the
  true relative rotation, and the given calibration's, degrees;
- the median epipolar distance of *true* correspondences (the same person's detected joints, by
  the scene's truth labels, every third frame) under the model, under the true relative pose and
  under the given one, px; and of false ones (two different people at the same frame);
- the inlier share at RANSAC's threshold, among the candidate correspondences RANSAC was given,
  of the model and of the true essential matrix. Where the truth's share is higher, RANSAC's
  search stopped short of a better model (a search failure, not a data one).

    python benchmarks/selfcal_epipolar.py --preset pitch --seeds 0 1 2 3
    python benchmarks/selfcal_epipolar.py --preset pitch --seeds 0 1 2 3 --iterations 20000
    python benchmarks/selfcal_epipolar.py --preset lab --rotation 3 --translation 0.15 --frames 300

Defaults: the pitch of criterion 3 (250 frames, every camera 1 deg / 50 cm off). ``--pairs``
prints every camera pair.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time

import numpy as np

from _common import machine, source_state
from skeletrack.selfcal import SelfCalParams
from skeletrack.selfcal.report import rotation_angle_deg
from skeletrack.selfcal import epipolar as ep
from skeletrack.selfcal.matching import tracklet_costs, tracklet_index
from skeletrack.selfcal.tracklets import pixels_to_normalised
from skeletrack.synthetic import make_scene


def relative(cam1, cam2):
    R = cam2.R @ cam1.R.T
    t = cam2.t - R @ cam1.t
    return R, t / np.linalg.norm(t)


def essential(cam1, cam2):
    R, t = relative(cam1, cam2)
    return np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]]) @ R


def model_rotation_error(E, R_true):
    U, _, Vt = np.linalg.svd(E)
    U, Vt = U * np.sign(np.linalg.det(U)), Vt * np.sign(np.linalg.det(Vt))
    W = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]])
    return min(rotation_angle_deg(R, R_true) for R in (U @ W @ Vt, U @ W.T @ Vt))


def correspondences(scene, c1, c2, same: bool, step: int = 3, min_conf: float = 0.2):
    """Detected joints of the same person (``same``) or of two different people, px."""
    a, b = [], []
    for ft in scene.truth.per_frame[::step]:
        frame = scene.detections[int(ft.frame)]
        l1, l2 = ft.cameras[c1].labels, ft.cameras[c2].labels
        for d1, k1 in enumerate(l1):
            for d2, k2 in enumerate(l2):
                if k1 < 0 or k2 < 0 or (k1 == k2) != same:
                    continue
                p1, p2 = frame.poses[c1][d1], frame.poses[c2][d2]
                ok = (p1[:, 2] > min_conf) & (p2[:, 2] > min_conf)
                if ok.sum() >= 5:
                    a.append(p1[ok, :2])
                    b.append(p2[ok, :2])
    return (np.concatenate(a), np.concatenate(b)) if a else (None, None)


def run_seed(args, seed: int) -> dict:
    scene = make_scene(args.preset, seed=seed, frames=args.frames, rotation_error_deg=args.rotation,
                       translation_error_m=args.translation)
    params = SelfCalParams(epipolar_iterations=args.iterations)
    rig, truth = scene.detections.rig, scene.truth.rig
    t0 = time.perf_counter()
    index = tracklet_index(scene.detections, params)
    offsets = np.zeros(len(rig), np.int64)
    costs = tracklet_costs(index, rig, offsets, params)
    fits = {}
    original = ep.fit_essential

    def recording(x1, x2, threshold, rng, max_points=4000, iterations=1000):
        E, share = original(x1, x2, threshold, rng, max_points, iterations)
        fits[len(fits)] = (E, x1, x2, threshold)
        return E, share

    ep.fit_essential = recording
    try:
        _, quality = ep.epipolar_costs(index, rig, offsets, costs, params, np.random.default_rng(0))
    finally:
        ep.fit_essential = original
    seconds = time.perf_counter() - t0
    rows = []
    for (c1, c2), (E, x1, x2, thr) in zip(quality, fits.values()):
        R_true, _ = relative(truth[c1], truth[c2])
        R_given, _ = relative(rig[c1], rig[c2])
        row = {"pair": [c1, c2], "given_rot_deg": rotation_angle_deg(R_given, R_true), "candidates": len(x1)}
        if E is not None:
            E_true, E_given = essential(truth[c1], truth[c2]), essential(rig[c1], rig[c2])
            f = 0.5 * (rig[c1].focal_px + rig[c2].focal_px)
            row["model_rot_deg"] = model_rotation_error(E, R_true)
            row["share_model"] = float(np.mean(ep._epipolar_distance(E, x1, x2) < thr))
            row["share_true"] = float(np.mean(ep._epipolar_distance(E_true, x1, x2) < thr))
            T1, T2 = correspondences(scene, c1, c2, True)
            F1, F2 = correspondences(scene, c1, c2, False)
            if T1 is not None:
                n1, n2 = pixels_to_normalised(rig[c1].K, T1), pixels_to_normalised(rig[c2].K, T2)
                for name, M in (("model", E), ("true", E_true), ("given", E_given)):
                    row[f"true_pairs_px_{name}"] = float(np.median(ep._epipolar_distance(M, n1, n2)) * f)
            if F1 is not None:
                m1, m2 = pixels_to_normalised(rig[c1].K, F1), pixels_to_normalised(rig[c2].K, F2)
                row["false_pairs_px_model"] = float(np.median(ep._epipolar_distance(E, m1, m2)) * f)
        rows.append(row)
        if args.pairs:
            print(f"  {c1:2d}-{c2:2d} " + ", ".join(f"{k} {v:.3g}" for k, v in row.items() if k != "pair"))
    fitted = [r for r in rows if "model_rot_deg" in r]
    px = [r for r in fitted if "true_pairs_px_model" in r]
    summary = {
        "seed": seed, "camera_pairs": len(rows), "with_model": len(fitted), "seconds": seconds,
        "model_rot_median_deg": float(np.median([r["model_rot_deg"] for r in fitted])),
        "given_rot_median_deg": float(np.median([r["given_rot_deg"] for r in rows])),
        "models_worse_than_given": sum(r["model_rot_deg"] > r["given_rot_deg"] for r in fitted),
        "models_over_3deg": sum(r["model_rot_deg"] > 3 for r in fitted),
        "true_pairs_px_median": {k: float(np.median([r[f"true_pairs_px_{k}"] for r in px]))
                                 for k in ("model", "true", "given")},
        "pairs_model_3x_truth": sum(r["true_pairs_px_model"] > 3 * r["true_pairs_px_true"] + 1 for r in px),
        "search_failures": sum(r["share_true"] > r["share_model"] for r in fitted),
        "pairs": rows,
    }
    s = summary
    print(f"seed {seed}: {s['with_model']} of {s['camera_pairs']} camera pairs with a model; rotation against the truth "
          f"median {s['model_rot_median_deg']:.2f} deg (the given calibration's {s['given_rot_median_deg']:.2f}), "
          f"{s['models_worse_than_given']} worse than the given, {s['models_over_3deg']} over 3 deg; true pairs' "
          f"epipolar distance median {s['true_pairs_px_median']['model']:.1f} px under the models, "
          f"{s['true_pairs_px_median']['true']:.1f} under the truth, {s['true_pairs_px_median']['given']:.1f} under "
          f"the given rig; {s['pairs_model_3x_truth']} of {len(px)} pairs over 3x the truth's; the true E has more "
          f"inliers than RANSAC's among the candidates in {s['search_failures']} of {len(fitted)} "
          f"({s['seconds']:.1f} s)", flush=True)
    return summary


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", default="pitch")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--frames", type=int, default=250)
    ap.add_argument("--rotation", type=float, default=1.0, help="every camera off by this many degrees")
    ap.add_argument("--translation", type=float, default=0.5, help="... and this many metres")
    ap.add_argument("--iterations", type=int, default=SelfCalParams().epipolar_iterations,
                    help="RANSAC iterations per essential matrix (SelfCalParams.epipolar_iterations)")
    ap.add_argument("--pairs", action="store_true", help="print every camera pair")
    ap.add_argument("--json", metavar="FILE")
    args = ap.parse_args(argv)
    print(f"# {machine()}; {source_state()}; {args.preset}, "
          f"{args.frames} frames, every camera {args.rotation:g} deg / {100 * args.translation:g} cm off, RANSAC "
          f"iterations {args.iterations}")
    report = {"machine": machine(), "source": source_state(), "args": vars(args),
              "seeds": [run_seed(args, s) for s in args.seeds]}
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(report, fh, indent=1, default=lambda o: dataclasses.asdict(o) if dataclasses.is_dataclass(o)
                      else str(o))
    return 0


if __name__ == "__main__":
    sys.exit(main())
