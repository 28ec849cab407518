"""What self-calibration reports: per-camera changes and reprojection errors, and the result record.

Also the gauge-free comparison of two rigs (Umeyama similarity on the camera centres), which the
benchmarks and the "carry into the published frame" step use.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field, replace

import numpy as np

from ..camera import Camera, Rig
from ..errors import InputError
from ..structures import Reconstruction, Track
from .bundle import project, triangulate_problem

__all__ = ["CameraReport", "SelfCalResult", "reprojection_by_camera", "rotation_angle_deg", "umeyama",
           "transform_rig", "align_rig", "rig_errors", "tracklet_people", "grouping_errors"]

#: Status values of a :class:`SelfCalResult`.
STATUSES = ("refined", "not_improved")


@dataclass(frozen=True)
class CameraReport:
    """How one camera moved and fits.

    Attributes
    ----------
    name : str
    rotation_deg : float, angle between the starting and refined orientations.
    centre_cm : float, distance between the starting and refined centres.
    focal_pct : float, relative change of the mean focal length, per cent.
    reproj_before_px, reproj_after_px : float
        Median reprojection error of the held-out associated poses, starting and refined rig.
    frames : int, person-frames of this camera in the bundle adjustment.
    people : int, person-tracks (tracklet groups) it saw there.
    time_offset_frames : float, its estimated offset (0 without ``sync``).
    held : tuple of str, parameters held at their start: ``"pose"``, ``"focal"`` (with why in
        :attr:`SelfCalResult.notes`).
    std_rotation_deg, std_centre_m, std_focal : float, gauge-free standard deviations.
    """

    name: str
    rotation_deg: float
    centre_cm: float
    focal_pct: float
    reproj_before_px: float
    reproj_after_px: float
    frames: int
    people: int
    time_offset_frames: float = 0.0
    held: tuple[str, ...] = ()
    std_rotation_deg: float = float("nan")
    std_centre_m: float = float("nan")
    std_focal: float = float("nan")


@dataclass(frozen=True)
class SelfCalResult:
    """The outcome of :func:`skeletrack.selfcal.calibrate`.

    Attributes
    ----------
    rig : Rig
        The refined cameras (names, order, distortion and sizes of the input), carrying
        ``time_offset_frames`` when synchronised; the input rig itself when ``kept_input``.
    time_offsets_frames : (C,) float64
        Per camera, d: its frame f shows the first camera's frame ``f + d`` (sub-frame estimate;
        ``round`` them for whole frames). Zeros without ``sync``.
    cameras : tuple of CameraReport
    status : {"refined", "not_improved"}
    kept_input : bool
        True when the refined calibration did not lower the held-out reprojection error (the
        input is returned, with the offsets when ``sync``).
    reproj_before_px, reproj_after_px : float, over all cameras.
    rounds : int, association-calibration rounds run (those of a restart included).
    converged : bool, the last round's association equalled the previous one's.
    person_frames : int, rows of the bundle adjustment.
    people : int, person-tracks used.
    notes : tuple of str, what was unobservable and held, and other warnings.
    timings : dict stage -> seconds
    """

    rig: Rig
    time_offsets_frames: np.ndarray
    cameras: tuple[CameraReport, ...]
    status: str
    kept_input: bool
    reproj_before_px: float
    reproj_after_px: float
    rounds: int
    converged: bool
    person_frames: int
    people: int
    notes: tuple[str, ...] = ()
    timings: dict = field(default_factory=dict)

    def format(self) -> str:
        """The report as text, one line per camera (what ``skeletrack calibrate`` prints)."""
        lines = [f"self-calibration: {self.status}" + (" (input calibration kept)" if self.kept_input else "")
                 + f"; {self.rounds} round(s){'' if self.converged else ', association still changing'}; "
                 f"{self.person_frames} person-frames of {self.people} person-tracks",
                 f"reprojection error of held-out poses (median): {self.reproj_before_px:.2f} px -> "
                 f"{self.reproj_after_px:.2f} px",
                 f"{'camera':>10s} {'rot deg':>8s} {'centre cm':>9s} {'focal %':>8s} {'before px':>9s} {'after px':>8s} "
                 f"{'frames':>6s} {'people':>6s} {'offset':>7s}  held"]
        for c in self.cameras:
            lines.append(f"{c.name:>10s} {c.rotation_deg:8.3f} {c.centre_cm:9.2f} {c.focal_pct:8.3f} "
                         f"{c.reproj_before_px:9.2f} {c.reproj_after_px:8.2f} {c.frames:6d} {c.people:6d} "
                         f"{c.time_offset_frames:7.2f}  {', '.join(c.held) or '-'}")
        lines += [f"note: {n}" for n in self.notes]
        return "\n".join(lines)


def reprojection_by_camera(rig: Rig, obs_px: np.ndarray, obs_conf: np.ndarray) -> tuple[float, np.ndarray]:
    """Median reprojection error of rows triangulated under ``rig`` (same observations for any rig).

    Parameters
    ----------
    rig : Rig
    obs_px : (n, J, C, 2) undistorted px; obs_conf : (n, J, C)

    Returns
    -------
    overall : float, px, the median over every view that observed a triangulated joint
    per_camera : (C,) float64, px, the same per camera (NaN where none)
    """
    X, _ = triangulate_problem(rig, obs_px, obs_conf)
    uv, _ = project(rig, X)
    err = np.linalg.norm(uv - obs_px, axis=-1)  # (n, J, C)
    seen = (obs_conf > 0) & np.isfinite(err)
    if not seen.any():
        return float("nan"), np.full(len(rig), np.nan)
    per = np.array([float(np.median(err[..., c][seen[..., c]])) if seen[..., c].any() else float("nan")
                    for c in range(len(rig))])
    return float(np.median(err[seen])), per


def rotation_angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> float:
    """Angle of ``Ra Rb^T``, degrees."""
    c = (np.trace(np.asarray(Ra) @ np.asarray(Rb).T) - 1.0) / 2.0
    return math.degrees(math.acos(float(np.clip(c, -1.0, 1.0))))


def umeyama(src: np.ndarray, dst: np.ndarray, with_scale: bool = True) -> tuple[float, np.ndarray, np.ndarray]:
    """The similarity ``x -> s Q x + p`` minimising ``sum |s Q src_i + p - dst_i|^2`` (Umeyama 1991).

    Parameters
    ----------
    src, dst : (N, 3) float, N >= 3 points not on one line

    Returns
    -------
    s : float, Q : (3, 3) rotation, p : (3,)
    """
    src, dst = np.asarray(src, float), np.asarray(dst, float)
    ms, md = src.mean(axis=0), dst.mean(axis=0)
    a, b = src - ms, dst - md
    U, S, Vt = np.linalg.svd(b.T @ a / len(src))
    sign = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt)) or 1.0])
    Q = U @ sign @ Vt
    s = float(np.trace(np.diag(S) @ sign) / (a * a).sum(axis=1).mean()) if with_scale else 1.0
    return s, Q, md - s * Q @ ms


def transform_rig(rig: Rig, s: float, Q: np.ndarray, p: np.ndarray) -> Rig:
    """The rig in the frame ``x' = s Q x + p``: centres mapped, ``R' = R Q^T``; its images unchanged."""
    out = []
    for cam in rig:
        R = cam.R @ Q.T
        centre = s * Q @ cam.center + p
        out.append(Camera(cam.name, cam.K, R, -R @ centre, cam.dist, cam.size, cam.fisheye, cam.time_offset_frames))
    return Rig(out)


def align_rig(estimate: Rig, reference: Rig) -> Rig:
    """``estimate`` carried into ``reference``'s frame by the Umeyama similarity of the centres."""
    s, Q, p = umeyama(estimate.centers, reference.centers)
    return transform_rig(estimate, s, Q, p)


def align_reconstruction(rec: Reconstruction, estimate: Rig, reference: Rig,
                         ) -> tuple[Reconstruction, tuple[float, np.ndarray, np.ndarray], dict[str, np.ndarray]]:
    """``rec``, reconstructed with the cameras ``estimate``, carried into ``reference``'s frame.

    A self-calibrated rig keeps its starting calibration's mean position, orientation and scale
    (the gauge), so its skeletons are in that frame, not the truth's or a published calibration's.
    The similarity is the Umeyama one that maps ``estimate``'s camera centres onto ``reference``'s,
    the cameras matched by name; the skeletons' points (metres) go through it.

    Returns
    -------
    ``(Reconstruction, (s, Q, p), errors)``: the carried reconstruction, the similarity ``x -> s Q x + p``
    and :func:`rig_errors` of the estimate after it (in ``reference``'s camera order).

    Raises
    ------
    InputError
        If the two rigs name different cameras, or their centres cannot fix a similarity (fewer
        than three cameras, or all on one line).
    """
    missing, extra = sorted(set(reference.names) - set(estimate.names)), sorted(set(estimate.names) - set(reference.names))
    if missing or extra:
        raise InputError("the two calibrations name different cameras: "
                         + "; ".join(t for t in (f"only the reference has {missing}" if missing else "",
                                                 f"only the estimate has {extra}" if extra else "") if t))
    est = Rig(estimate[n] for n in reference.names)
    centres = est.centers - est.centers.mean(axis=0)
    sv = np.linalg.svd(centres, compute_uv=False) if len(est) >= 3 else np.zeros(1)
    if len(est) < 3 or sv[1] <= 1e-9 * max(sv[0], 1e-12):
        raise InputError(f"aligning two calibrations needs three cameras or more whose centres are not on one "
                         f"line; these have {len(est)}")
    s, Q, p = umeyama(est.centers, reference.centers)
    tracks = [Track(t.id, t.frames, s * t.points @ Q.T + p) for t in rec.tracks]
    return replace(rec, tracks=tracks), (s, Q, p), rig_errors(transform_rig(est, s, Q, p), reference, align=False)


def rig_errors(estimate: Rig, reference: Rig, align: bool = True) -> dict[str, np.ndarray]:
    """Per camera: rotation angle (deg), centre distance (m) and relative focal error of ``estimate``
    against ``reference``, after :func:`align_rig` when ``align`` (gauge-free)."""
    est = align_rig(estimate, reference) if align else estimate
    return {"rotation_deg": np.array([rotation_angle_deg(a.R, b.R) for a, b in zip(est, reference)]),
            "centre_m": np.linalg.norm(est.centers - reference.centers, axis=1),
            "focal": np.abs(est.focal_px / reference.focal_px - 1.0)}


def tracklet_people(index, truth_frames) -> np.ndarray:
    """(K,) the true person of each tracklet of ``index`` (a :class:`.matching.TrackletIndex`): the
    majority label of its poses in ``truth_frames`` (a synthetic scene's ``truth.per_frame``, whose
    ``cameras[c].labels[d]`` is the person of detection d)."""
    frames = {int(ft.frame): ft for ft in truth_frames}
    out = []
    for t in index.tracklets:
        p = index.poses[t.camera]
        labels = [int(frames[int(p.frame[r])].cameras[t.camera].labels[int(p.det[r])]) for r in t.poses]
        out.append(Counter(labels).most_common(1)[0][0])
    return np.array(out, dtype=np.int64)


def grouping_errors(groups: list[list[int]], index, people: np.ndarray) -> dict:
    """How right a grouping of tracklets into people is, against :func:`tracklet_people`'s ``people``.

    Returns
    -------
    dict: ``wrong`` (share of the grouped tracklet poses whose person is not their group's
    majority), ``grouped`` (share of all tracklet poses in a group), ``groups`` (their number) and
    ``wrong_by_camera`` (per camera the wrong share, None where it has nothing grouped).
    """
    C = len(index.poses)
    wrong, grouped = np.zeros(C), np.zeros(C)
    for g in groups:
        major = Counter(people[k] for k in g).most_common(1)[0][0]
        for k in g:
            c, n = index.tracklets[k].camera, len(index.tracklets[k].poses)
            grouped[c] += n
            wrong[c] += n * (people[k] != major)
    total = sum(len(t.poses) for t in index.tracklets)
    return {"wrong": float(wrong.sum() / max(grouped.sum(), 1)), "grouped": float(grouped.sum() / max(total, 1)),
            "groups": len(groups),
            "wrong_by_camera": [round(float(w / n), 4) if n else None for w, n in zip(wrong, grouped)]}
