"""How far a person's next skeleton lies from each constant-velocity prediction, and what each
jump test drops: the measurements behind the predicted link rule's defaults (issue 17).

Per scene, the per-frame skeletons (unguided) are matched to the true people (Hungarian, mean joint
distance below 0.5 m); along each person's skeletons, every skeleton is predicted ``gap`` frames
ahead from the ones before it, and the Eq. 12 cost to the person's skeleton there is recorded:

- ``last``: no motion (what the paper's speed rule measures);
- ``joint``: every joint at its own velocity from the last two skeletons (``IncrementalTracker.predict``);
- ``mean W``: the whole skeleton at the mean joint displacement from the oldest skeleton within
  W frames (the predicted rule, ``velocity_window_frames = W``).

It prints the median, 99th percentile and maximum per gap, and for ``mean 4`` the 99.9th
percentile by the person's true speed next to the rule's tolerance, and then, on the tracks the
default tracker makes, the share of joints each rule's jump test drops and the error of what the
filters keep.

Usage::

    python benchmarks/motion_prediction.py [--scenes athletes pitch-sprint lab] [--seed 0]
"""

from __future__ import annotations

import argparse
import dataclasses
import sys

import numpy as np
from scipy.optimize import linear_sum_assignment

from _common import machine, source_state
from sprint import SCENES
from skeletrack.config import Config, apply_overrides
from skeletrack.pipeline import per_frame
from skeletrack.synthetic import make_scene
from skeletrack.tracking import IncrementalTracker, TrackingParams, postprocess_track, skeleton_cost
from skeletrack.tracking.filters import _drop_jumps

GAPS = (1, 2, 3, 5, 7, 10)
PREDICTORS = ("last", "joint", "mean 1", "mean 2", "mean 4", "mean 6")
SPEED_BINS = (0, 2, 4, 6, 8, 10, 13)


def people_skeletons(scene, results) -> dict[int, dict[int, np.ndarray]]:
    """person -> frame -> (J, 3) skeleton matched to that person."""
    out: dict = {}
    for r in results:
        if not len(r.points):
            continue
        cost, _ = skeleton_cost(r.points, scene.truth[r.frame].points)
        cost = np.where(np.isfinite(cost), cost, 1e9)
        for k, p in zip(*linear_sum_assignment(cost)):
            if cost[k, p] < 0.5:
                out.setdefault(int(p), {})[r.frame] = r.points[k]
    return out


def predict(kind: str, history: list, gap: int) -> np.ndarray:
    """Skeleton ``gap`` frames after the last of ``history`` [(frame, (J, 3)), ...]."""
    f, X = history[-1]
    if kind == "last" or len(history) < 2:
        return X
    if kind == "joint":
        f0, X0 = history[-2]
        v = (X - X0) / (f - f0)
        return np.where(np.isfinite(v), X + v * gap, X)
    window = int(kind.split()[1])
    older = [h for h in history[:-1] if f - h[0] <= window] or [history[-2]]
    for f0, X0 in older:  # the oldest sharing joints, as the tracker takes it
        both = np.isfinite(X[:, 0]) & np.isfinite(X0[:, 0])
        if both.any():
            return X + (X[both] - X0[both]).mean(axis=0) / (f - f0) * gap
    return X


def prediction_errors(scene, people) -> tuple[dict, dict]:
    """(predictor, gap) -> errors, and (speed bin, gap) -> errors of ``mean 4``."""
    errors: dict = {}
    by_speed: dict = {}
    first = scene.detections.frames[0]
    for p, skeletons in people.items():
        history: list = []
        for f in sorted(skeletons):
            history = (history + [(f, skeletons[f])])[-12:]
            if len(history) < 2:
                continue
            speed = scene.truth.speed_mps[f - first, p]
            b = int(np.searchsorted(SPEED_BINS, speed, side="right") - 1)
            for gap in GAPS:
                if f + gap not in skeletons:
                    continue
                target = skeletons[f + gap][None]
                for kind in PREDICTORS:
                    c = skeleton_cost(predict(kind, history, gap)[None], target)[0][0, 0]
                    errors.setdefault((kind, gap), []).append(c)
                    if kind == "mean 4":
                        by_speed.setdefault((b, gap), []).append(c)
    return errors, by_speed


def jump_tests(scene, config) -> None:
    """Joints dropped by each rule's jump test on the default tracker's tracks, and the error of
    the filtered joints (no smoothing) against the truth."""
    tracker = IncrementalTracker(config.tracking, scene.fps, release=False)
    for r in per_frame(scene.detections, config, predict=lambda f: tracker.predict(f)[1]):
        tracker.push(r)
    p = config.tracking
    first = scene.detections.frames[0]
    for name, params in (("predicted", p), ("speed", dataclasses.replace(p, link_rule="speed")),
                         ("none", dataclasses.replace(p, drop_jumps=False))):
        dropped = total = 0
        errors = []
        for t in tracker._tracks.values():  # noqa: SLF001 - a benchmark looks inside
            if len(t.frames) < p.min_length_frames:
                continue
            frames, raw = np.array(t.frames), np.stack(t.raw)
            kept = _drop_jumps(frames, raw, params, scene.fps) if params.drop_jumps else raw
            present = np.isfinite(raw[..., 0])
            dropped += int((present & ~np.isfinite(kept[..., 0])).sum())
            total += int(present.sum())
            full, X, _ = postprocess_track(frames, raw, dataclasses.replace(params, smooth=False), scene.fps)
            truth = scene.truth.points[full - first]
            person = int(np.nanargmin(np.nanmean(np.linalg.norm(X[:, None] - truth, axis=-1), axis=(0, 2))))
            e = np.linalg.norm(X - truth[:, person], axis=-1)
            errors.append(e[np.isfinite(e)])
        e = np.concatenate(errors)
        print(f"  jump test {name:9s}: drops {100 * dropped / max(total, 1):5.2f} % of the joints; filtered joints "
              f"kept {len(e)}, error {1e3 * e.mean():.1f} mm (p99 {1e3 * np.percentile(e, 99):.0f} mm)")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", nargs="+", default=["athletes", "pitch-sprint", "lab"], help=", ".join(SCENES))
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    print(f"# {machine()}; {source_state()}")
    config = apply_overrides(Config(), ["refinement.enabled=false"])
    unguided = apply_overrides(config, ["tracking.guide_association=false"])
    p = TrackingParams()
    for name in args.scenes:
        preset, kw = SCENES[name]
        scene = make_scene(preset, seed=args.seed, **kw)
        errors, by_speed = prediction_errors(scene, people_skeletons(scene, list(per_frame(scene.detections, unguided))))
        print(f"\n## {name} (seed {args.seed}, {scene.fps:g} fps): Eq. 12 cost of the prediction to the person's "
              "skeleton, median / p99 / max, metres")
        print("gap  " + " ".join(f"{k:>18s}" for k in PREDICTORS))
        for gap in GAPS:
            cells = []
            for kind in PREDICTORS:
                e = np.array(errors.get((kind, gap), []))
                cells.append(f"{np.median(e):.2f}/{np.percentile(e, 99):.2f}/{e.max():.2f}" if len(e) else "-")
            print(f"{gap:3d}  " + " ".join(f"{c:>18s}" for c in cells))
        print(f"mean 4 by the person's speed: p99.9 of the cost <= the tolerance at the bin's lower speed (velocity over 4 frames)")
        print("m/s    " + " ".join(f"{'gap ' + str(g):>13s}" for g in GAPS))
        for b in range(len(SPEED_BINS) - 1):
            cells = []
            for gap in GAPS:
                e = np.array(by_speed.get((b, gap), []))
                t = gap / scene.fps
                tol = float(p.motion_tolerance_m(t, SPEED_BINS[b], t * (t + 4 / scene.fps)))
                cells.append(f"{np.percentile(e, 99.9):.2f} <= {tol:.2f}" if len(e) > 50 else "-")
            print(f"{SPEED_BINS[b]:2d}-{SPEED_BINS[b + 1]:2d}  " + " ".join(f"{c:>13s}" for c in cells))
        jump_tests(scene, config)
    return 0


if __name__ == "__main__":
    sys.exit(main())
