"""Add a factor of your own to a track's factor graph: the feet touch the floor.

``refine_track`` takes no extra factors, so this script rebuilds its graph for one person from the
builders of ``skeletrack.factors`` (reprojection, constant velocity, bone lengths), adds per frame
a built-in ``PriorFactorPoint3`` holding the lowest foot keypoint at the sole's height above the
floor (z = 0) on z alone (zero precision on x and y), and solves with GTSAM's Levenberg-Marquardt.
Use GTSAM's built-in C++ factors like this one: a Python ``CustomFactor`` is orders of magnitude
slower in graphs of this size (``factors/README.md``, "Why no Python custom factors").

Run: python examples/custom_factor.py [--out DIR]
(writes DIR/floor.npz with the joints of both solves; DIR defaults to a new temporary folder)
"""

import argparse
import dataclasses
import tempfile
from pathlib import Path

import gtsam
import numpy as np

from skeletrack import factors
from skeletrack.config import Config
from skeletrack.pipeline import frame_observations, per_frame, track_problems
from skeletrack.refinement import bone_lengths, refine_track
from skeletrack.synthetic import make_scene
from skeletrack.tracking import track

SOLE_M = 0.015  # foot keypoints sit about 1.5 cm above the sole


def add_floor_factors(graph, points: np.ndarray, feet: list[int], height_m: float, sigma_m: float = 0.01) -> int:
    """Hold the lowest of the ``feet`` joints of every frame of ``points`` (T, J, 3) at z = height_m."""
    z_only = gtsam.noiseModel.Diagonal.Precisions(np.array([0.0, 0.0, 1.0 / sigma_m**2]))
    z = np.where(np.isfinite(points[:, feet, 2]), points[:, feet, 2], np.inf)
    frames = np.flatnonzero(np.isfinite(z).any(axis=1))
    for t in frames:
        key = factors.joint_key(t, feet[int(np.argmin(z[t]))], points.shape[1])
        graph.add(gtsam.PriorFactorPoint3(key, np.array([0.0, 0.0, height_m]), z_only))
    return len(frames)


def optimize(graph, values, present: np.ndarray) -> np.ndarray:
    """Levenberg-Marquardt from ``values``: the joints (T, J, 3), metres, NaN where no variable."""
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(30)
    params.setRelativeErrorTol(1e-3)
    result = gtsam.LevenbergMarquardtOptimizer(graph, values, params).optimize()
    out = np.full(present.shape + (3,), np.nan)
    out[present] = gtsam.utilities.extractPoint3(result)  # keys t * J + j: row-major order of present
    return out


def main(out_dir: Path) -> None:
    scene = make_scene("lab", seed=0, people=1, frames=60)  # one person walking, 5 cameras, 2 s
    skeleton, config = scene.skeleton, Config()
    results = list(per_frame(scene.detections, config))
    tracks, membership = track(results, config.tracking, scene.fps)
    person = max(tracks, key=len)
    # The track's data for the graph, as the pipeline builds it: initial joints from the robust
    # per-frame triangulation (the tracker's where it had none) and the 2D joints behind them.
    problem = track_problems([person], membership, frame_observations(results), scene.rig, skeleton, scene.fps)[0]
    truth = scene.truth.points[np.searchsorted(scene.truth.frames, person.frames), 0]  # (T, J, 3)
    feet = [j for j, name in enumerate(skeleton.joints) if name.endswith(("BigToe", "SmallToe", "Heel"))]

    # Rows scored against the truth: the per-frame triangulation the graph starts from, skeletrack's
    # own refinement for reference, the same graph from the builders, and that graph plus the floor.
    refined, result, _ = refine_track(problem, config.refinement)
    rows = {"per-frame": problem.initial, "refine_track": refined}
    # refine_track's graph (one window, one pass) from the builders, bones measured on its result,
    # with its last solve's smoothness sigma (by default the track's own acceleration).
    init = problem.initial
    noise = dataclasses.replace(config.refinement.noise, acceleration_sigma_mps2=result.acceleration_sigma_mps2)
    present = np.all(np.isfinite(init), axis=-1)  # one Point3 variable per (frame, joint) with a value
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    cameras = factors.make_cameras(problem.K, problem.R, problem.t)
    factors.add_reprojection_factors(graph, cameras, problem.obs_px, problem.obs_conf, present, noise, init)
    factors.add_smoothness_factors(graph, present, 1.0 / problem.fps, noise)
    factors.add_bone_factors(graph, present, problem.bones, bone_lengths(refined, problem.bones), noise)
    for t, j in zip(*np.nonzero(present)):
        values.insertPoint3(factors.joint_key(t, j, skeleton.num_joints), init[t, j])
    rows["builders"] = optimize(graph, values, present)
    added = add_floor_factors(graph, refined, feet, SOLE_M)  # the lowest foot as refine_track has it
    rows["builders + floor"] = optimize(graph, values, present)

    print(f"track {person.id}: {len(person.frames)} frames, {values.size()} joint variables, "
          f"{graph.size() - added} factors from the builders + {added} floor factors")
    print(f"{'':22s} {'MPJPE (mm)':>10s} {'feet (mm)':>9s} {'lowest foot z (mm)':>18s}")
    lowest_true = truth[:, feet, 2].min(axis=1)
    for name, X in rows.items():
        err = np.linalg.norm(X - truth, axis=-1) * 1e3
        lowest = np.abs(np.nanmin(X[:, feet, 2], axis=1) - lowest_true) * 1e3
        print(f"{name:22s} {np.nanmean(err):10.1f} {np.nanmean(err[:, feet]):9.1f} {np.nanmean(lowest):18.1f}")
    out_dir.mkdir(parents=True, exist_ok=True)
    np.savez(out_dir / "floor.npz", frames=person.frames, builders=rows["builders"], floor=rows["builders + floor"],
             truth=truth)
    print(f"wrote {out_dir / 'floor.npz'}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, help="output folder (default: a new temporary folder)")
    main(parser.parse_args().out or Path(tempfile.mkdtemp(prefix="skeletrack-example-")))
