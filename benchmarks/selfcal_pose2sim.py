"""Self-calibration on a second real recording: Pose2Sim's multi-person demo session.

The trial ``S00_P01_T02_Participants1-2`` of ``DATA_DIR/pose2sim_demo`` (4 portrait cameras of
1088 x 1920 px, 100 frames at 60 fps, OpenPose BODY_25B, two participants and a bystander; a
Qualisys calibration), read as ``skeletrack calibrate PROJECT_DIR`` reads it. There is no 3D truth:
the published calibration is the reference, and the reprojection error is also measured on frames
that the calibration did not see.

1. ``calibrate`` from the published calibration, and from it moved by 1 deg / 5 cm and 2 deg / 10
   cm on every camera (``perturb_rig``, generator ``[seed, 15]`` as for Shelf), focal free and with
   ``fix_intrinsics``: status, the cameras held, how far each ends from the published (gauge-free:
   the Umeyama similarity of the centres first), and calibrate's held-out reprojection before and
   after.
2. The rigs refined from the three starts against each other: how closely the recording
   determines the rig.
3. Two halves: calibrate from the published on frames 0-49 and score on 50-99, and the other way
   round. The score is the median reprojection error of the other half's associated poses (the
   association of ``reconstruct`` under the published calibration, the same rows for every rig),
   each joint triangulated under the rig scored.
4. With ``--pose2sim-python PY`` (Pose2Sim 0.10.x in its own virtual environment; never a
   dependency), the same halves scored by Pose2Sim itself: a copy of the session, its trial's
   ``frame_range`` set to the scored half, its calibration the published one or the one
   ``calibrate`` (the default, focal free) refined on the other half; ``Pose2Sim.personAssociation()``
   and ``triangulation()`` run in the trial folder, and the mean reprojection error it reports for
   each person it triangulated. The person the demo injected (every confidence exactly 1.0,
   ``pose2sim_demo/PROVENANCE.md``) is told apart by the confidences of Pose2Sim's own
   ``pose-associated`` files. Pose2Sim 0.10.49 looks for the calibration folder next to the trial
   only, so the copy has ``S00_Calibration`` in the participant folder too.

Usage::

    python benchmarks/selfcal_pose2sim.py DATA_DIR [--seed 0] [--pose2sim-python PY] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import logging
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from _common import machine, source_state
from _pose2sim_trc import ALIASES, _person_number, read_trc
from skeletrack.io import read_calibration, read_detections, write_calibration_toml
from skeletrack.io.session import read_trial
from skeletrack.pipeline import reconstruct
from skeletrack.selfcal import SelfCalParams, calibrate, rig_errors, with_rig
from skeletrack.selfcal.report import reprojection_by_camera
from skeletrack.skeleton import get_skeleton
from skeletrack.synthetic import perturb_rig

TRIAL = Path("pose2sim_demo/S00_Demo_Session/S00_P01_MultiParticipants/S00_P01_T02_Participants1-2")


def read_demo(data_dir):
    trial = read_trial(Path(data_dir) / TRIAL)
    rig = read_calibration(trial.calibration)
    return read_detections(trial.pose, rig, skeleton=get_skeleton(trial.skeleton))


def cameras(estimate, reference) -> dict:
    e = rig_errors(estimate, reference)
    return {"rot_deg": [round(float(v), 3) for v in e["rotation_deg"]],
            "centre_cm": [round(100 * float(v), 2) for v in e["centre_m"]],
            "focal_pct": [round(100 * float(v), 2) for v in e["focal"]]}


def held_of(result) -> dict[str, list[str]]:
    """camera -> what ``calibrate`` held of it (pose, focal), for the cameras it held anything of."""
    return {c.name: list(c.held) for c in result.cameras if c.held}


def associated_rows(seq, rig, min_confidence: float) -> tuple[np.ndarray, np.ndarray]:
    """The person-frames of ``reconstruct`` under ``rig`` seen by two cameras or more.

    Returns obs_px (n, J, C, 2) undistorted px and obs_conf (n, J, C) (0: unseen or below
    ``min_confidence``), as :func:`skeletrack.selfcal.report.reprojection_by_camera` takes them.
    """
    rec = reconstruct(with_rig(seq, rig))
    C, J = len(rig), seq.skeleton.num_joints
    rows: dict[tuple[int, int], dict[int, int]] = {}
    for frame, cam, det, track in rec.assignments.tolist():
        if track >= 0:
            rows.setdefault((frame, track), {})[cam] = det
    rows = {k: v for k, v in rows.items() if len(v) >= 2}
    obs = np.full((len(rows), J, C, 2), np.nan)
    conf = np.zeros((len(rows), J, C))
    for i, ((frame, _), views) in enumerate(sorted(rows.items())):
        poses = seq[frame].poses
        for c, d in views.items():
            p = poses[c][d]
            ok = np.isfinite(p[:, :2]).all(axis=1) & (p[:, 2] >= min_confidence)
            uv = rig[c].undistort(p[ok, :2]) if rig[c].has_distortion else p[ok, :2]
            obs[i, ok, c] = uv
            conf[i, ok, c] = p[ok, 2]
    return obs, conf


PERSON_ERROR = re.compile(r"Mean reprojection error for all points on frames \d+ to \d+ is ([0-9.na]+) px")


def injected_person(trial: Path, rig, seq) -> tuple[int | None, list[float]]:
    """Index, in Pose2Sim's person order (``pose-3d/*_P<n>_*.trc``), of the person the demo injected,
    and each person's median distance (px) to it.

    The injected person's 2D poses are those whose confidences are all 0 or exactly 1; each
    person's markers, averaged per frame, are projected into every camera by ``rig`` and compared
    with the centre of that camera's injected pose.
    """
    files = sorted((trial / "pose-3d").glob("*.trc"), key=_person_number)
    medians = []
    for path in files:
        markers = [m for m in path.read_text().splitlines()[3].split("\t")[2:] if m.strip()]
        frames, points, _ = read_trc(path, [ALIASES.get(m, m) for m in markers])
        dist = []
        for frame, pts in zip(frames.tolist(), points):
            centre = np.nanmean(pts, axis=0)
            if not np.isfinite(centre).all() or frame not in seq.frames:
                continue
            for cam, poses in zip(rig, seq[frame].poses):
                for p in poses:
                    conf = p[:, 2]
                    if (conf > 0).any() and np.all((conf == 0) | (conf == 1)):
                        dist.append(float(np.linalg.norm(cam.project(centre[None])[0] - p[conf == 1, :2].mean(axis=0))))
        medians.append(float(np.median(dist)) if dist else float("inf"))
    best = int(np.argmin(medians)) if medians and np.isfinite(min(medians)) else None
    return best, [round(m, 1) for m in medians]


def pose2sim_scores(data_dir, seq, calibration, frames: tuple[int, int], python: str) -> dict:
    """Pose2Sim's association and triangulation of the demo trial's ``frames`` (start, end) with
    ``calibration`` (a Rig) in place of the published: its per-person mean reprojection errors."""
    with tempfile.TemporaryDirectory(prefix="selfcal_p2s_") as tmp:
        session = Path(tmp) / TRIAL.parts[1]
        shutil.copytree(Path(data_dir) / TRIAL.parts[0] / TRIAL.parts[1], session,
                        ignore=shutil.ignore_patterns("pose-3d", "pose-associated"))
        calib = session / "S00_Calibration" / "Calib_qualisys.toml"
        write_calibration_toml(calibration, calib)
        shutil.copytree(session / "S00_Calibration", session / TRIAL.parts[2] / "S00_Calibration")
        trial = session.joinpath(*TRIAL.parts[2:])
        config = trial / "Config.toml"
        text, n = re.subn(r"^# frame_range = \[\].*$", f"frame_range = [{frames[0]}, {frames[1]}]",
                          config.read_text(), flags=re.M)
        if n != 1:
            raise SystemExit(f"{config}: no commented frame_range line to set")
        config.write_text(text)
        code = "from Pose2Sim import Pose2Sim; Pose2Sim.personAssociation(); Pose2Sim.triangulation()"
        t0 = time.perf_counter()
        proc = subprocess.run([python, "-c", code], cwd=trial, capture_output=True, text=True, timeout=1800)
        if proc.returncode != 0:
            raise SystemExit(f"Pose2Sim failed ({python}):\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}")
        errors = [float(v) for v in PERSON_ERROR.findall(proc.stdout + proc.stderr)]
        injected, distances = injected_person(trial, calibration, seq)
        return {"frames": list(frames), "person_px": errors, "injected": injected,
                "distance_to_injected_px": distances, "seconds": round(time.perf_counter() - t0, 1)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("data_dir", help="the shared data folder (holding pose2sim_demo/)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--pose2sim-python", metavar="PY", help="Pose2Sim's own interpreter: step 4")
    ap.add_argument("--json", metavar="FILE")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)
    print(f"# {machine()}; {source_state()}")
    seq = read_demo(args.data_dir)
    published = seq.rig
    params = SelfCalParams()
    report = {"machine": machine(), "source": source_state(), "runs": [], "agreement": [], "halves": []}
    print(f"\n## {TRIAL.name}: {len(seq)} frames, cameras {', '.join(published.names)}")
    starts = {"published": published}
    for rot, trans in ((1.0, 0.05), (2.0, 0.10)):
        starts[f"moved {rot:g} deg / {100 * trans:g} cm"] = perturb_rig(published, rot, trans, 0.0,
                                                                      np.random.default_rng([args.seed, 15]))
    refined: dict[tuple[str, bool], object] = {}
    for fix in (False, True):
        for label, start in starts.items():
            t0 = time.perf_counter()
            res = calibrate(with_rig(seq, start), params, fix_intrinsics=fix)
            seconds = time.perf_counter() - t0
            refined[label, fix] = res.rig
            run = {"start": label, "fix_intrinsics": fix, "status": res.status, "calibrate_s": round(seconds, 2),
                   "start_vs_published": cameras(start, published), "refined_vs_published": cameras(res.rig, published),
                   "held": held_of(res),
                   "reproj_before_px": round(res.reproj_before_px, 2), "reproj_after_px": round(res.reproj_after_px, 2),
                   "person_frames": res.person_frames, "person_tracks": res.people, "notes": list(res.notes)}
            report["runs"].append(run)
            e = run["refined_vs_published"]
            print(f"{label:24s} {'K fixed' if fix else 'focal free'}: {res.status}, {seconds:.1f} s; "
                  f"held {run['held'] or 'nothing'}; from the published: rot {e['rot_deg']} deg, centre "
                  f"{e['centre_cm']} cm, focal {e['focal_pct']} %; held-out reprojection "
                  f"{res.reproj_before_px:.2f} -> {res.reproj_after_px:.2f} px")
    print("\n## the refined rigs from the three starts against each other (rot max deg, centre max cm)")
    labels = list(starts)
    for fix in (False, True):
        for i, a in enumerate(labels):
            for b in labels[i + 1:]:
                e = cameras(refined[a, fix], refined[b, fix])
                row = {"fix_intrinsics": fix, "a": a, "b": b, **e}
                report["agreement"].append(row)
                print(f"{'K fixed' if fix else 'focal free'}: {a} / {b}: rot {e['rot_deg']} deg, centre "
                      f"{e['centre_cm']} cm")
    print("\n## two halves: calibrated on one half (from the published), scored on the other")
    frames = seq.frames
    half = len(frames) // 2
    parts = {"0-49": frames[:half], "50-99": frames[half:]}
    for train, test in (("0-49", "50-99"), ("50-99", "0-49")):
        obs, conf = associated_rows(seq.select(parts[test]), published, params.min_confidence)
        base, base_c = reprojection_by_camera(published, obs, conf)
        for fix in (False, True):
            res = calibrate(with_rig(seq.select(parts[train]), published), params, fix_intrinsics=fix)
            score, score_c = reprojection_by_camera(res.rig, obs, conf)
            row = {"train": train, "test": test, "fix_intrinsics": fix, "status": res.status,
                   "held": held_of(res),
                   "refined_vs_published": cameras(res.rig, published), "test_rows": int(len(obs)),
                   "published_px": round(base, 2), "refined_px": round(score, 2),
                   "published_px_per_camera": [round(float(v), 2) for v in base_c],
                   "refined_px_per_camera": [round(float(v), 2) for v in score_c]}
            report["halves"].append(row)
            e = row["refined_vs_published"]
            print(f"frames {train} -> {test}, {'K fixed' if fix else 'focal free'}: {res.status}, held "
                  f"{row['held'] or 'nothing'}; rot {e['rot_deg']} deg, centre {e['centre_cm']} cm from the published; "
                  f"{len(obs)} person-frames of {test}: published {base:.2f} px {row['published_px_per_camera']}, "
                  f"refined {score:.2f} px {row['refined_px_per_camera']}")
            if args.pose2sim_python and not fix:
                span = (int(parts[test][0]), int(parts[test][-1]) + 1)
                row["pose2sim_published"] = pose2sim_scores(args.data_dir, seq, published, span, args.pose2sim_python)
                row["pose2sim_refined"] = pose2sim_scores(args.data_dir, seq, res.rig, span, args.pose2sim_python)
                for key in ("pose2sim_published", "pose2sim_refined"):
                    p = row[key]
                    print(f"    Pose2Sim on frames {test}, {key.split('_')[1]} calibration: mean reprojection error "
                          f"per person {p['person_px']} px (the injected person: index {p['injected']}; median distances to it "
                          f"{p['distance_to_injected_px']} px)")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(report, fh, indent=1, default=float)
    return 0


if __name__ == "__main__":
    sys.exit(main())
