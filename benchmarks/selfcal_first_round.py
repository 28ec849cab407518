"""The first round of self-calibration: how many of the tracklets it groups belong to someone else?

Self-calibration (issue 15) first groups the cameras' tracklets into people with costs that do not
trust the starting extrinsics (``SelfCalParams.first_round``): ``ground``, the feet transferred by
a ground-plane homography per camera pair (``skeletrack.selfcal.ground``, the default), or
``epipolar``, distances to epipolar lines under an essential matrix per camera pair
(``skeletrack.selfcal.epipolar``); for comparison also the ray-to-ray costs of the given rig
(``rays``, what every later round uses under the refined rig). Every bundle adjustment starts from
these groups. Per seed and cost, with the scene's truth labels (each tracklet's person is the
majority of its poses'):

- wrong: the share of the grouped tracklet poses whose person is not their group's majority;
- grouped: the share of all tracklet poses that are in a group;
- per camera, the wrong share (``--cameras``);
- the time of the costs and the grouping.

    python benchmarks/selfcal_first_round.py --preset pitch --seeds 0 1 2 3
    python benchmarks/selfcal_first_round.py --preset lab --rotation 3 --translation 0.15 --frames 300 --seeds 0 1

Defaults: the pitch of criterion 3 (250 frames, every camera 1 deg / 50 cm off).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time

import numpy as np

from _common import machine, source_state, write_json
from skeletrack.selfcal import SelfCalParams
from skeletrack.selfcal import calibration as selfcal_calibration
from skeletrack.selfcal.matching import cluster_tracklets, tracklet_costs, tracklet_index
from skeletrack.selfcal.report import grouping_errors, tracklet_people
from skeletrack.synthetic import make_scene

MODES = ("ground", "epipolar", "rays")


def run_seed(args, seed: int) -> dict:
    scene = make_scene(args.preset, seed=seed, frames=args.frames, rotation_error_deg=args.rotation,
                       translation_error_m=args.translation)
    params = SelfCalParams()
    rig = scene.detections.rig
    index = tracklet_index(scene.detections, params)
    people = tracklet_people(index, scene.truth.per_frame)
    d = np.zeros(len(rig), np.int64)
    rays = tracklet_costs(index, rig, d, params)
    out = {"seed": seed, "tracklets": len(index.tracklets)}
    for mode in args.modes:
        t0 = time.perf_counter()
        if mode == "rays":
            groups, _ = cluster_tracklets(index, rays, d, params)
        else:
            p = dataclasses.replace(params, first_round=mode)
            costs, bounds = selfcal_calibration._first_round_costs(index, rig, d, rays, scene.detections.skeleton, p)
            groups, _ = cluster_tracklets(index, costs, d, p, bounds)
        q = grouping_errors(groups, index, people)
        q["seconds"] = time.perf_counter() - t0
        out[mode] = q
        line = (f"seed {seed} {mode:9s}: wrong {100 * q['wrong']:5.1f} % of the grouped poses, grouped "
                f"{100 * q['grouped']:5.1f} %, {q['groups']} groups, {q['seconds']:.1f} s")
        if args.cameras:
            line += " | by camera: " + " ".join("-" if w is None else f"{100 * w:.1f}" for w in q["wrong_by_camera"])
        print(line, flush=True)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--preset", default="pitch")
    ap.add_argument("--frames", type=int, default=250)
    ap.add_argument("--rotation", type=float, default=1.0, help="every camera's rotation error, deg")
    ap.add_argument("--translation", type=float, default=0.5, help="every camera's centre error, m")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3])
    ap.add_argument("--modes", nargs="+", default=list(MODES), choices=MODES)
    ap.add_argument("--cameras", action="store_true", help="print the wrong share per camera")
    ap.add_argument("--json", metavar="FILE")
    args = ap.parse_args(argv)
    print(f"# {machine()}; {source_state()}")
    print(f"# {args.preset}, {args.frames} frames, every camera {args.rotation:g} deg / {100 * args.translation:g} cm off")
    rows = [run_seed(args, s) for s in args.seeds]
    for mode in args.modes:
        w = [100 * r[mode]["wrong"] for r in rows]
        g = [100 * r[mode]["grouped"] for r in rows]
        print(f"{mode:9s}: wrong {min(w):.1f}-{max(w):.1f} % over seeds {args.seeds[0]}-{args.seeds[-1]}, "
              f"grouped {min(g):.1f}-{max(g):.1f} %")
    write_json(args.json, args, rows=rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
