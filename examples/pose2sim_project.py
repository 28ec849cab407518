"""Reconstruct a Pose2Sim project folder and write the pose-3d/*.trc files Pose2Sim's next steps read.

A Pose2Sim project (a trial) holds ``pose/<camera>_json/`` (OpenPose JSON, one file per frame), its
calibration in a folder named ``*calib*`` (``calibration/Calib*.toml``, or one level up in a
session) and ``Config.toml`` (the frame rate, the pose model). Without arguments this script writes a small
synthetic one (3 people, 4 cameras, 2 s; ``skeletrack synth --preset demo --out DIR`` writes the
same), then treats it as you would your own: find the inputs, read them, reconstruct, and write one
``.trc`` per person into ``pose-3d/``, named ``<trial>_P<n>_<first>-<end>.trc``, y up, with the
marker names of Pose2Sim's OpenSim models, where Pose2Sim's filtering, marker augmentation and
kinematics look for them. It then reads each file back and prints what a biomechanist checks
first: how far and how fast each person walked, and the height of the nose.

The command line does the same in one go: ``skeletrack reconstruct PROJECT_DIR``.

Run: python examples/pose2sim_project.py [--project PROJECT_DIR [--fps HZ]] [--out DIR]
(without --project the project is DIR/Demo_MultiPerson; DIR defaults to a new temporary folder.
With --project, its pose-3d/ folder receives the files, as with `skeletrack reconstruct`)
"""

import argparse
import tempfile
from pathlib import Path

import numpy as np

from skeletrack.io import read_calibration, read_detections, read_trc, write_pose2sim_outputs
from skeletrack.io.reconstruction import write_reconstruction
from skeletrack.pipeline import reconstruct
from skeletrack.project import find_project_inputs, project_frame_rate, write_scene
from skeletrack.synthetic import make_scene


def main(project: Path, fps: float | None) -> None:
    calibration, pose = find_project_inputs(project)  # a *calib* folder in or above the trial, pose/
    rig = read_calibration(calibration)
    detections = read_detections(pose, rig)  # camera folders matched to calibration cameras by name
    # OpenPose files carry no frame rate: take the project's (Config.toml's, or its videos' for
    # 'auto'; Pose2Sim's 30 fps, with a warning, without either). Tracking thresholds are speeds and
    # the smoothness factors scale with the frame interval, so a wrong rate changes the result, and
    # the .trc times need it.
    rate = project_frame_rate(project)  # FrameRate(hz, source)
    detections.fps = fps or rate.hz
    print(f"{project.name}: {len(detections.rig)} cameras, {len(detections)} frames at {detections.fps:g} fps")

    rec = reconstruct(detections)
    write_reconstruction(rec, project / "pose-3d" / "skeletrack.json")  # tracks and 2D assignments
    trc_files = write_pose2sim_outputs(rec, project, detections.fps)
    print(f"{len(rec.tracks)} tracks, {len(trc_files)} .trc files in {project / 'pose-3d'}")

    for path in trc_files:
        trc = read_trc(path)  # points (N, M, 3) in the file's frame: metres, y up
        # Pose2Sim's mid-hip marker: CHip (BODY_25), Hip (HALPE_26); other layouts: the mean of the hips.
        names = [n for n in ("CHip", "Hip") if n in trc.markers] or ["RHip", "LHip"]
        hip = np.mean([trc.points[:, trc.markers.index(n)] for n in names], axis=0)
        hip = hip[np.all(np.isfinite(hip), axis=1)]  # a joint never triangulated stays empty (NaN)
        nose = trc.points[:, trc.markers.index("Nose")]
        step = np.linalg.norm(np.diff(hip[:, [0, 2]], axis=0), axis=1)  # horizontal: X and Z
        distance_m = float(step.sum())
        duration_s = float(trc.times[-1] - trc.times[0])
        print(f"  {path.name}: {len(trc.markers)} markers, {len(trc.frame_numbers)} frames "
              f"({trc.times[0]:.2f}-{trc.times[-1]:.2f} s); hips moved {distance_m:.2f} m "
              f"({distance_m / max(duration_s, 1e-9):.2f} m/s), nose {np.nanmedian(nose[:, 1]):.2f} m above the floor")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--project", type=Path, help="your own Pose2Sim project (default: a synthetic one)")
    parser.add_argument("--fps", type=float, help="frame rate, Hz (default: the project's Config.toml)")
    parser.add_argument("--out", type=Path, help="folder for the synthetic project (default: a new temporary folder)")
    args = parser.parse_args()
    project = args.project
    if project is None:
        project = (args.out or Path(tempfile.mkdtemp(prefix="skeletrack-example-"))) / "Demo_MultiPerson"
        write_scene(make_scene("demo", seed=0), project)  # calibration/, pose/, Config.toml, truth.json
    main(project, args.fps)
