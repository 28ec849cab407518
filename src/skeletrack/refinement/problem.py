"""A track's refinement problem: its frames, initial joints, the 2D joints behind them and the
cameras, as plain arrays (picklable for worker processes), and how the pipeline builds it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..camera import Rig
from ..skeleton import Skeleton
from ..structures import Track, check_fps

__all__ = ["TrackProblem", "frame_observations", "track_problems"]


@dataclass
class TrackProblem:
    """One track's data, as plain arrays (picklable for worker processes).

    Attributes
    ----------
    track_id : int
    frames : (T,) int, contiguous frame numbers
    initial : (T, J, 3) float64, metres, NaN where a joint has no value
    obs_px : (T, J, C, 2) float32, undistorted pixels, NaN where unseen
    obs_conf : (T, J, C) float32
    K, R, t : (C, 3, 3), (C, 3, 3), (C, 3), the cameras
    bones : (B, 2) int; flip : (J,) int, each joint's mirror (symmetric bones)
    fps : float, > 0

    :meth:`check` tells whether the arrays agree; :func:`refine_track` calls it first.
    """

    track_id: int
    frames: np.ndarray
    initial: np.ndarray
    obs_px: np.ndarray
    obs_conf: np.ndarray
    K: np.ndarray
    R: np.ndarray
    t: np.ndarray
    bones: np.ndarray
    flip: np.ndarray
    fps: float

    def check(self) -> None:
        """Check that the arrays agree with each other (T frames, J joints, C cameras) and that
        ``fps`` is a frame rate.

        Not run on construction: a problem is built by the pipeline or edited with
        ``dataclasses.replace`` and checked where it is solved, by :func:`refine_track`.

        Raises
        ------
        ValueError
            Naming the first array that disagrees, what it should be and what it is:
            ``track 3: obs_px must be (T, J, C, 2) = (4, 17, 4, 2) ...; got (4, 25, 4, 2)``.
        """
        what = f"track {self.track_id}"
        check_fps(self.fps, f"{what}: fps", required=True)
        frames = np.shape(self.frames)
        if len(frames) != 1:
            raise ValueError(f"{what}: frames must be (T,); got {frames}")
        T = frames[0]
        initial = np.shape(self.initial)
        if len(initial) != 3 or initial[0] != T or initial[2] != 3:
            raise ValueError(f"{what}: initial must be (T, J, 3) with T = {T} (frames); got {initial}")
        J = initial[1]
        K = np.shape(self.K)
        if len(K) != 3 or K[1:] != (3, 3):
            raise ValueError(f"{what}: K must be (C, 3, 3); got {K}")
        C = K[0]
        expected = [("R", "(C, 3, 3)", (C, 3, 3)), ("t", "(C, 3)", (C, 3)), ("obs_px", "(T, J, C, 2)", (T, J, C, 2)),
                    ("obs_conf", "(T, J, C)", (T, J, C)), ("flip", "(J,)", (J,))]
        for name, letters, want in expected:
            got = np.shape(getattr(self, name))
            if got != want:
                raise ValueError(f"{what}: {name} must be {letters} = {want} for T = {T}, J = {J} (initial) and "
                                 f"C = {C} (K); got {got}")
        bones = np.asarray(self.bones)
        if bones.ndim != 2 or bones.shape[1] != 2:
            raise ValueError(f"{what}: bones must be (B, 2); got {bones.shape}")
        if bones.size and (bones.dtype.kind not in "iu" or bones.min() < 0 or bones.max() >= J):
            raise ValueError(f"{what}: bones must hold joint indices in [0, {J}) (J of initial)")


def frame_observations(results) -> dict[tuple[int, int], tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """What :func:`track_problems` needs of per-frame results: for each ``(frame, skeleton)`` its
    robust triangulation ``(J, 3)``, undistorted 2D joints ``(J, C, 2)`` and confidences ``(J, C)``.

    Parameters
    ----------
    results : iterable of FrameResult
    """
    return {(r.frame, k): (r.points[k], r.obs_px[k], r.obs_conf[k]) for r in results for k in range(r.num_skeletons)}


def track_problems(tracks: list[Track], membership: dict[tuple[int, int], int], measured: dict, rig: Rig,
                   skeleton: Skeleton, fps: float) -> list[TrackProblem]:
    """One :class:`~skeletrack.refinement.TrackProblem` per track, as the pipeline refines them.

    Parameters
    ----------
    tracks : list of Track
        From the tracker (``tracking.track`` or ``IncrementalTracker.finish``).
    membership : dict (frame, skeleton index) -> track id
    measured : dict (frame, skeleton index) -> (points, obs_px, obs_conf), see :func:`frame_observations`
    rig : Rig
    skeleton : Skeleton
    fps : float

    Returns
    -------
    list of TrackProblem: initial joints from the robust per-frame triangulation (the tracker's
    values where it had none: interpolated joints and frames), and the 2D joints behind them.
    """
    J, C = skeleton.num_joints, len(rig)
    K = np.stack([c.K for c in rig])
    R, t = rig.rotations, rig.translations
    by_track: dict[int, dict[int, int]] = {}
    for (f, k), tid in membership.items():
        by_track.setdefault(tid, {})[f] = k
    problems = []
    for tr in tracks:
        T = len(tr.frames)
        init = tr.points.copy()
        obs_px = np.full((T, J, C, 2), np.nan, dtype=np.float32)
        obs_conf = np.zeros((T, J, C), dtype=np.float32)
        mine = by_track.get(tr.id, {})
        for i, f in enumerate(tr.frames.tolist()):
            k = mine.get(f)
            if k is None:
                continue
            raw, px, conf = measured[(f, k)]
            init[i] = np.where(np.isfinite(raw), raw, init[i])
            obs_px[i], obs_conf[i] = px, conf
        problems.append(TrackProblem(tr.id, tr.frames, init, obs_px, obs_conf, K, R, t, skeleton.bone_array,
                                     skeleton.flip_index, float(fps)))
    return problems
