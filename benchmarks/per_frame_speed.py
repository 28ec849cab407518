"""Time per frame of the per-frame pipeline (correction + association + triangulation).

Default scene: the ``lab`` preset, 4 people seen by 5 cameras (with its false positives, splits
and swaps, about 21 poses a frame). Prints the median and quartiles of the whole per-frame step
and the median of each stage. Every stage is timed in the same process, frame by frame, so a
noisy machine shifts all figures alike.

Usage::

    python benchmarks/per_frame_speed.py [--preset lab] [--frames 300] [--seed 0] [--people N] [--cameras N]
"""

from __future__ import annotations

import argparse
import sys
import time

import networkx as nx
import numpy as np

from _common import add_config_args, config_from_args, machine
from skeletrack.association import limb_consensus, run_algorithm1
from skeletrack.correction import correct_swaps
from skeletrack.frame import FrameParams, reconstruct_frame
from skeletrack.triangulation import adopt_orphans, triangulate_groups
from skeletrack.costs import PoseViews
from skeletrack.synthetic import make_scene


def stage_times(scene, config):
    """Per frame: seconds of each stage, run one after the other as reconstruct_frame does."""
    rig, sk = scene.rig, scene.skeleton
    rows = []
    clock = time.perf_counter
    for frame in scene.detections:
        t0 = clock()
        views = PoseViews.from_frame(rig, frame.poses, sk.num_joints, config.association.min_confidence)
        t1 = clock()
        swapped = correct_swaps(views, sk, len(rig), config.correction)
        t2 = clock()
        graph, _ = run_algorithm1(swapped.views, len(rig), sk, config.association)
        t3 = clock()
        groups = [np.array(sorted(c)) for c in nx.connected_components(graph)
                  if len(set(swapped.views.cam[list(c)].tolist())) >= 2]
        limb_consensus(swapped.views, groups, sk, config.association.tau_m, config.correction)
        t4 = clock()
        tris = triangulate_groups(swapped.views, groups, rig, sk, config.triangulation)
        t5 = clock()
        by_root = {int(g[0]): g for g in (np.array(sorted(c)) for c in nx.connected_components(graph))}
        adopt_orphans(swapped.views, by_root, {int(g[0]): t for g, t in zip(groups, tris)}, sk, config.association,
                      swapped.groups)
        t6 = clock()
        rows.append((t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4, t6 - t5))
    return np.array(rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", default="lab")
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--people", type=int)
    ap.add_argument("--cameras", type=int)
    add_config_args(ap)
    args = ap.parse_args(argv)
    config = config_from_args(args)
    overrides = {k: v for k, v in (("people", args.people), ("cameras", args.cameras)) if v is not None}
    scene = make_scene(args.preset, seed=args.seed, frames=args.frames, **overrides)
    poses = np.mean([f.num_poses for f in scene.detections])
    # Warm up: the first frames compile the numba kernels and fill caches.
    for frame in list(scene.detections)[:3]:
        reconstruct_frame(scene.rig, scene.skeleton, frame, FrameParams.from_config(config))
    totals = []
    for frame in scene.detections:
        t0 = time.perf_counter()
        reconstruct_frame(scene.rig, scene.skeleton, frame, FrameParams.from_config(config))
        totals.append(time.perf_counter() - t0)
    totals = np.array(totals) * 1e3
    stages = stage_times(scene, config) * 1e3
    names = ("poses to rays", "swap correction (Eq. 7-10)", "Algorithm 1", "swap consensus in 3D",
             "robust triangulation", "offer lone poses to skeletons")
    print(f"# {machine()}")
    print(f"# preset {args.preset!r} seed {args.seed}: {len(scene.rig)} cameras, {len(scene.person_ids)} people, "
          f"{len(totals)} frames, {poses:.1f} poses per frame")
    q1, med, q3 = np.percentile(totals, [25, 50, 75])
    print(f"correction + association + triangulation: median {med:.2f} ms per frame (quartiles {q1:.2f} - {q3:.2f})")
    total_stage = np.median(stages.sum(axis=1))
    for name, col in zip(names, stages.T):
        m = np.median(col)
        print(f"  {name:28s} {m:6.2f} ms  ({100 * m / total_stage:4.1f} %)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
