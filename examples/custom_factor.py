"""Add a factor of your own to the refinement: the feet touch the floor.

``reconstruct(..., extra_factors=fn)`` (or ``refine_track``) calls ``fn(track_id, frames, key)``
for every window of every track's graph: ``frames`` are the window's frame numbers, ``key(frame,
joint)`` the GTSAM key of that joint's ``Point3`` (``key.has`` says whether it exists), and the
factors ``fn`` returns join the reprojection, smoothness and bone factors. Here, per frame, a
``PriorFactorPoint3`` holds the lowest foot keypoint (found by a run without it) at the sole's
height above the floor, z alone (zero precision on x and y). Tracks may be refined in worker
processes, so ``fn`` must be picklable: a module-level function, its data bound with
``functools.partial``. Use GTSAM's built-in C++ factors: a Python ``CustomFactor`` is orders of
magnitude slower in graphs of this size (``factors/README.md``).

Run: python examples/custom_factor.py [--out DIR]
(writes DIR/floor.npz with the refined joints without and with the floor, and the truth; DIR
defaults to a new temporary folder)
"""

import argparse
import functools
import tempfile
from pathlib import Path

import gtsam
import numpy as np

from skeletrack.config import Config
from skeletrack.pipeline import reconstruct
from skeletrack.refinement import RefinementParams
from skeletrack.synthetic import make_scene

SOLE_M = 0.015  # foot keypoints sit about 1.5 cm above the sole


def floor_factors(track_id: int, frames: np.ndarray, key, *, lowest: dict, height_m: float = SOLE_M,
                  sigma_m: float = 0.01) -> list:
    """The hook: hold joint ``lowest[track_id][frame]`` of every frame of the window at z = height_m."""
    z_only = gtsam.noiseModel.Diagonal.Precisions(np.array([0.0, 0.0, 1.0 / sigma_m**2]))
    foot = lowest.get(track_id, {})
    return [gtsam.PriorFactorPoint3(key(f, foot[f]), np.array([0.0, 0.0, height_m]), z_only)
            for f in frames.tolist() if f in foot and key.has(f, foot[f])]


def lowest_feet(tracks, feet: list[int]) -> dict[int, dict[int, int]]:
    """Track id -> frame -> the lowest of the ``feet`` joints in that frame."""
    out = {}
    for tr in tracks:
        z = np.where(np.isfinite(tr.points[:, feet, 2]), tr.points[:, feet, 2], np.inf)
        out[tr.id] = {int(f): feet[int(np.argmin(zt))] for f, zt in zip(tr.frames, z) if np.isfinite(zt).any()}
    return out


def main(out_dir: Path) -> None:
    scene = make_scene("lab", seed=0, people=1, frames=60)  # one person walking, 5 cameras, 2 s
    feet = [j for j, name in enumerate(scene.skeleton.joints) if name.endswith(("BigToe", "SmallToe", "Heel"))]
    plain = reconstruct(scene.detections, Config(refinement=RefinementParams(enabled=False)))
    refined = reconstruct(scene.detections, Config())
    hook = functools.partial(floor_factors, lowest=lowest_feet(refined.tracks, feet))
    floor = reconstruct(scene.detections, Config(), extra_factors=hook)

    # The longest track is the person; the other rows are the same track, refined without and
    # with the floor (the refinement changes the joints, never the tracks).
    k = max(range(len(refined.tracks)), key=lambda i: len(refined.tracks[i].frames))
    person = refined.tracks[k]
    truth = scene.truth.points[np.searchsorted(scene.truth.frames, person.frames), 0]  # (T, J, 3)
    base, with_floor = refined.refinement[k], floor.refinement[k]
    print(f"track {person.id}: {len(person.frames)} frames, {base.variables} joint variables, {base.factors} "
          f"factors + {with_floor.factors - base.factors} floor factors")
    print(f"{'':16s} {'MPJPE (mm)':>10s} {'feet (mm)':>9s} {'lowest foot z (mm)':>18s}")
    lowest_true = truth[:, feet, 2].min(axis=1)
    rows = {"triangulation": plain.tracks[k], "refined": person, "refined + floor": floor.tracks[k]}
    for name, track in rows.items():
        assert track.id == person.id and np.array_equal(track.frames, person.frames)
        X = track.points
        err = np.linalg.norm(X - truth, axis=-1) * 1e3
        lowest = np.abs(np.nanmin(X[:, feet, 2], axis=1) - lowest_true) * 1e3
        print(f"{name:16s} {np.nanmean(err):10.1f} {np.nanmean(err[:, feet]):9.1f} {np.nanmean(lowest):18.1f}")
    out_dir.mkdir(parents=True, exist_ok=True)
    np.savez(out_dir / "floor.npz", frames=person.frames, refined=person.points, floor=floor.tracks[k].points,
             truth=truth)
    print(f"wrote {out_dir / 'floor.npz'}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, help="output folder (default: a new temporary folder)")
    main(parser.parse_args().out or Path(tempfile.mkdtemp(prefix="skeletrack-example-")))
