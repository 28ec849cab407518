"""Pose2Sim-layout project folders: finding their inputs and writing synthetic scenes as one.

A Pose2Sim project (a trial) holds ``pose/<camera>_json/*.json`` (one OpenPose JSON file per
frame), its calibration in a folder whose name contains "calib" (``calibration/Calib*.toml``, or
one level up in a session), and ``Config.toml`` (:mod:`skeletrack.io.session` finds them as
Pose2Sim does; :func:`project_frame_rate` is its frame rate and where that comes from).
``skeletrack synth`` writes a scene in that layout plus ``truth.json``, the scene's ground truth in
the reconstruction schema (one track per person; the true person of every 2D pose in
``assignments``, null for false positives and fused poses without a 70 % majority).
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np

from .errors import InputError
from .io.session import FrameRate, project_frame_rate, read_trial
from .structures import Reconstruction, Track

__all__ = ["find_project_inputs", "project_frame_rate", "FrameRate", "truth_reconstruction", "write_scene",
           "export_openpose"]


def find_project_inputs(project: str | os.PathLike) -> tuple[Path, Path]:
    """The calibration and the pose folder of a Pose2Sim trial, found as Pose2Sim finds them.

    The calibration is in a folder whose name contains "calib", in the trial or above it up to its
    session (:func:`skeletrack.io.session.read_trial`, which also gives the configuration chain,
    the pose model and the frame range).

    Returns
    -------
    (calibration, pose)
        A ``.toml`` file (or a folder of ``intri.yml`` + ``extri.yml``), and ``pose/``.

    Raises
    ------
    InputError
        When the folder is missing, has no ``pose/`` folder, no calibration, or several.
    """
    trial = read_trial(project, pose_model=False)
    return trial.calibration, trial.pose


def truth_reconstruction(scene) -> Reconstruction:
    """A synthetic scene's ground truth as a :class:`Reconstruction` (tracks = people)."""
    truth = scene.truth
    frames = [int(f) for f in truth.frames]
    tracks = [Track(int(pid), np.asarray(truth.frames, dtype=np.int64), truth.points[:, p].copy())
              for p, pid in enumerate(truth.person_ids)]
    rows = []
    for ft in truth:
        for c, ct in enumerate(ft.cameras):
            for d, label in enumerate(ct.labels.tolist()):
                rows.append((ft.frame, c, d, label if label >= 0 else -1))
    assignments = np.array(rows, dtype=np.int64).reshape(-1, 4)
    return Reconstruction(scene.skeleton, scene.rig.names, frames, tracks, assignments, scene.fps)


def write_scene(scene, out_dir: str | os.PathLike) -> dict[str, Path]:
    """Write a synthetic scene as a Pose2Sim project plus its truth.

    Returns
    -------
    dict with the paths of ``"calibration"`` (the TOML), ``"detections"`` (the ``pose/`` folder),
    ``"truth"`` (``truth.json``) and ``"config"`` (``Config.toml``, holding the frame rate); for a
    scene whose calibration is wrong or whose cameras are out of step (``make_scene``'s
    ``rotation_error_deg``, ..., ``time_offset_max_frames``), also ``"truth_calibration"``
    (``truth_calibration.toml``: the true rig with the true ``time_offset_frames``, outside
    ``calibration/`` so that the project reads the given one).
    """
    from .io import write_calibration_toml, write_openpose
    from .io.reconstruction import write_reconstruction
    from .structures import Rig

    out = Path(out_dir)
    calib = write_calibration_toml(scene.rig, out / "calibration" / "Calib_scene.toml")
    paths = {"calibration": calib, "detections": out / "pose", "truth": out / "truth.json",
             "config": out / "Config.toml"}
    true_rig = scene.truth.rig
    offsets = scene.truth.time_offsets_frames
    if true_rig is not None and (true_rig is not scene.rig or (offsets is not None and np.any(offsets))):
        if offsets is not None:
            true_rig = Rig(dataclasses.replace(c, time_offset_frames=float(d)) for c, d in zip(true_rig, offsets))
        paths["truth_calibration"] = write_calibration_toml(true_rig, out / "truth_calibration.toml")
    write_openpose(scene.detections, scene.rig, paths["detections"])
    write_reconstruction(truth_reconstruction(scene), paths["truth"],
                         extra={"truth": {"preset": scene.preset, "seed": int(scene.seed)}})
    paths["config"].write_text("# Written by skeletrack synth: the scene's frame rate, read as Pose2Sim reads it.\n"
                      f"[project]\nframe_rate = {float(scene.fps)!r}\n")
    return paths


def export_openpose(rec: Reconstruction, detections, folder: str | os.PathLike) -> dict[str, Path]:
    """Write the 2D poses of every track as OpenPose JSON, ``person_id`` = track id.

    The paper's second output: temporally and spatially corresponding 2D poses. Every input pose is
    written, as corrected (limb pairs that swap correction exchanged are exchanged here too), with
    the id of the track it joined, or -1; one folder per camera, one file per frame.

    Parameters
    ----------
    rec : Reconstruction
        The reconstruction (``OUT.json``) of these detections.
    detections : DetectionSequence
        The 2D detections it was made from (same cameras and frames), in each camera's own frames:
        when the run applied time offsets (``rec.time_offsets_frames``), the files keep each
        camera's own frame numbers.
    folder : path-like

    Raises
    ------
    InputError
        If the detections do not match the reconstruction (cameras, frames or pose counts).
    """
    from .io import write_openpose
    from .structures import SWAP_BITS, FrameDetections

    rig = detections.rig
    if tuple(rig.names) != tuple(rec.cameras):
        raise InputError(f"the detections' cameras {list(rig.names)} are not the reconstruction's {list(rec.cameras)}")
    a = rec.assignments.copy()
    processed = [set(rec.frames)] * len(rig)
    if rec.time_offsets_frames is not None:
        # The run was in the first camera's timeline: camera c's own frame of a row is frame - d_c.
        d = np.rint(np.asarray(rec.time_offsets_frames, dtype=float)).astype(np.int64)
        a[:, 0] -= d[a[:, 1]]
        processed = [{f - int(d[c]) for f in rec.frames} for c in range(len(rig))]
    ids: dict[tuple[int, int], list[int]] = {}
    swaps: dict[tuple[int, int, int], int] = {}
    for (f, c, d, t), sw in zip(a.tolist(), rec.swapped.tolist()):
        ids.setdefault((f, c), []).append((d, t))
        if sw:
            swaps[(f, c, d)] = sw
    person_ids = {key: [t for _, t in sorted(v)] for key, v in ids.items()}
    skeleton = detections.skeleton

    every = set().union(*processed)

    def corrected():
        for frame in detections:
            if frame.frame not in every:
                continue
            poses = []
            for c, kp in enumerate(frame.poses):
                if frame.frame not in processed[c]:
                    poses.append(kp)  # a camera frame shifted out of the run: written with ids -1
                    continue
                n = len(person_ids.get((frame.frame, c), []))
                if n != len(kp):
                    raise InputError(f"frame {frame.frame}, camera {rig[c].name}: {len(kp)} poses in the detections, "
                                     f"{n} in the reconstruction")
                kp = kp.copy()
                for d in range(len(kp)):
                    mask = swaps.get((frame.frame, c, d), 0)
                    for name, bit in SWAP_BITS.items():
                        if mask & bit and name in skeleton.limb_pairs:
                            pairs = skeleton.limb_pairs[name]
                            kp[d, pairs[:, 0]], kp[d, pairs[:, 1]] = kp[d, pairs[:, 1]].copy(), kp[d, pairs[:, 0]].copy()
                poses.append(kp)
            yield FrameDetections(frame.frame, tuple(poses))

    return write_openpose(corrected(), rig, folder, person_ids=person_ids)
