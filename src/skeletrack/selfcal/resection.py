"""A camera the association lost, found again from the people the other cameras see.

When the first round matches a camera's tracklets to the wrong people (its start far off, few
people in its view), the bundle adjustment fits that camera to the wrong matches: its views
explain a single wrong person-track well enough, while the rest of its tracklets stay unmatched.
Lab, 150 frames, every camera 50 cm off, seed 1, without resection: the run ends with a camera
44 deg and a focal length 42 % off while the held-out reprojection falls from 67 to 5.8 px
(``benchmarks/selfcal.py --only 6s-lab --param lost_share=0``). :func:`lost_cameras` finds such a
camera by its small share of grouped poses; :func:`resect_camera` places it again from the joints
the other cameras triangulate: one PnP (RANSAC) per pairing of one of its tracklets with one
person-track, kept if it explains more of its tracklets than its current pose does. The next
round then associates it under the ray costs like any other camera.

A camera in a part of the rig the association split off (no person-frame shared with the main
part, :attr:`.bundle.BundleResult.components`) is placed the same way from the people of the
main part's cameras only (``reference``)."""

from __future__ import annotations

import logging

import cv2
import numpy as np

from ..camera import Camera, Rig
from .bundle import triangulate_problem
from .matching import TrackletIndex, person_frames
from .params import SelfCalParams

__all__ = ["grouped_share", "lost_cameras", "resect_camera"]

log = logging.getLogger(__name__)


def grouped_share(index: TrackletIndex, groups: list[list[int]]) -> np.ndarray:
    """(C,) per camera the share of its tracklets' poses that are in a group (NaN: no tracklet)."""
    C = len(index.poses)
    total, grouped = np.zeros(C), np.zeros(C)
    length = np.array([len(t.poses) for t in index.tracklets], dtype=float)
    np.add.at(total, index.camera, length)
    members = np.array([k for g in groups for k in g], dtype=np.int64)
    np.add.at(grouped, index.camera[members], length[members])
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(total > 0, grouped / total, np.nan)


def lost_cameras(index: TrackletIndex, groups: list[list[int]], params: SelfCalParams) -> np.ndarray:
    """(C,) bool: cameras whose grouped share (:func:`grouped_share`) is below ``lost_share`` times
    the median camera's. A camera that sees people no other camera sees has a low share too;
    :func:`resect_camera` then finds no pose that explains more of its tracklets, and it keeps its own."""
    share = grouped_share(index, groups)
    if not np.isfinite(share).any():
        return np.zeros(len(share), dtype=bool)
    return np.nan_to_num(share, nan=1.0) < params.lost_share * float(np.nanmedian(share))


def _correspondences(index: TrackletIndex, groups: list[list[int]], offsets: np.ndarray, rig: Rig, camera: int,
                     params: SelfCalParams, reference: np.ndarray | None = None):
    """Every 2D joint of ``camera``'s tracklets beside the 3D joint of each person-track (the other
    cameras' triangulation under ``rig``, only the ``reference`` cameras' when given: (C,) bool) at
    the same instant.

    Returns ``(pair, tracklet, X, uv)``: per correspondence its (tracklet, group) pairing id, the
    tracklet, (m, 3) metres and (m, 2) undistorted px.
    """
    C = len(rig)
    use = np.ones(C, dtype=bool) if reference is None else np.asarray(reference, bool).copy()
    use[camera] = False
    others = [[k for k in g if use[index.camera[k]]] for g in groups]
    problem, _, _ = person_frames(index, others, offsets, C, max(sum(len(t.frames) for t in index.tracklets), 1))
    none = (np.zeros(0, np.int64),) * 2 + (np.zeros((0, 3)), np.zeros((0, 2)))
    if not len(problem):
        return none
    X, _ = triangulate_problem(rig, problem.obs_px, problem.obs_conf)
    row = {(int(g), int(f)): i for i, (g, f) in enumerate(zip(problem.group, problem.frame))}
    G = len(groups)
    pairs, tracks, pts, img = [], [], [], []
    for k in np.flatnonzero(index.camera == camera):
        tr = index.tracklets[k]
        uv = index.poses[camera].uv[tr.poses]  # (m, J, 2)
        ref = tr.frames + int(offsets[camera])
        for g in range(G):
            hit = [(i, row[(g, f)]) for i, f in enumerate(ref.tolist()) if (g, f) in row]
            if len(hit) < params.min_overlap_samples:
                continue
            a, b = np.array(hit).T
            P, q = X[b].reshape(-1, 3), uv[a].reshape(-1, 2)
            ok = np.all(np.isfinite(P), axis=1) & np.all(np.isfinite(q), axis=1)
            if ok.sum() < 6:
                continue
            pairs.append(np.full(int(ok.sum()), int(k) * G + g))
            tracks.append(np.full(int(ok.sum()), int(k)))
            pts.append(P[ok])
            img.append(q[ok])
    if not pairs:
        return none
    return np.concatenate(pairs), np.concatenate(tracks), np.concatenate(pts), np.concatenate(img)


def _errors(cam: Camera, X: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """(m,) px between ``cam``'s undistorted projections of ``X`` (m, 3) and ``uv`` (m, 2); inf behind it."""
    return np.nan_to_num(np.linalg.norm(cam.project(X, distort=False) - uv, axis=1), nan=np.inf)


def _blocks(pair: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(starts, ends) of the runs of equal values of the sorted ``pair``."""
    starts = np.flatnonzero(np.r_[True, pair[1:] != pair[:-1]])
    return starts, np.r_[starts[1:], len(pair)]


def _median_within(starts: np.ndarray, err: np.ndarray, gate: float) -> np.ndarray:
    """(P,) bool per block ``err[starts[i]:starts[i + 1]]`` (the last to the end; none empty):
    whether its median (the mean of the two middle values of an even count) is within ``gate``.

    Decided from counts, without sorting: an odd block's middle value is within the gate when
    more than half its values are; an even block's two middle values are the largest value within
    the gate and the smallest beyond it when exactly half are within.
    """
    n = np.diff(np.r_[starts, len(err)])
    inside = err <= gate
    count = np.add.reduceat(inside.astype(np.int64), starts)
    ok = 2 * count > n
    tie = (2 * count == n) & (count > 0)
    if tie.any():
        below = np.maximum.reduceat(np.where(inside, err, -np.inf), starts)
        above = np.minimum.reduceat(np.where(inside, np.inf, err), starts)
        ok[tie] = below[tie] + above[tie] <= 2.0 * gate
    return ok


class _Scorer:
    """How many of the camera's tracklet poses a pose explains (see :func:`_explained`), decided
    tracklet by tracklet, longest first, so that a pose that can no longer win is left early.

    ``pair`` (sorted), ``track``, ``X``, ``uv``: the correspondences as :func:`_correspondences`
    gives them; ``length`` (tracklets,) poses per tracklet.
    """

    def __init__(self, pair, track, X, uv, length, gate, chunks: int = 8):
        starts, ends = _blocks(pair)
        owner = track[starts]
        tracks = np.unique(owner)
        size = length[tracks]
        rank = np.argsort(-size, kind="stable")
        # Tracklets, longest first, cut into about ``chunks`` parts of equal poses.
        cum = np.cumsum(size[rank])
        cut = np.minimum((chunks * (cum - size[rank]) / max(cum[-1], 1)).astype(np.int64), chunks - 1)
        self.gate = gate
        self.parts = []
        for c in np.unique(cut):
            mine = tracks[rank[cut == c]]
            blocks = np.flatnonzero(np.isin(owner, mine))
            idx = np.concatenate([np.arange(starts[b], ends[b]) for b in blocks])
            lens = ends[blocks] - starts[blocks]
            self.parts.append((X[idx], uv[idx], np.r_[0, np.cumsum(lens)[:-1]], owner[blocks],
                               float(length[mine].sum())))
        self.length = length
        self.total = float(sum(p[4] for p in self.parts))

    def score(self, cam: Camera, beat: float | None = None) -> float | None:
        """The poses ``cam`` explains; None as soon as it cannot reach ``beat`` (when given)."""
        got, left = 0.0, self.total
        for X, uv, starts, owner, poses in self.parts:
            ok = _median_within(starts, _errors(cam, X, uv), self.gate)
            got += float(self.length[np.unique(owner[ok])].sum())
            left -= poses
            if beat is not None and got + left < beat:
                return None
        return got


def _explained(cam: Camera, pair: np.ndarray, track: np.ndarray, X: np.ndarray, uv: np.ndarray, length: np.ndarray,
               gate_px: float) -> tuple[float, np.ndarray]:
    """How many of the camera's tracklet poses ``cam`` explains: the summed lengths of the tracklets
    with a person-track whose joints it projects within ``gate_px`` of theirs (median over their
    correspondences, ``pair`` sorted); and (m,) bool, the correspondences of those pairings."""
    starts, ends = _blocks(pair)
    good = np.repeat(_median_within(starts, _errors(cam, X, uv), gate_px), ends - starts)
    return float(length[np.unique(track[good])].sum()), good


def resect_camera(index: TrackletIndex, groups: list[list[int]], offsets: np.ndarray, rig: Rig, start: Camera,
                  camera: int, params: SelfCalParams, reference: np.ndarray | None = None
                  ) -> tuple[Camera | None, float, float]:
    """A new pose for ``camera`` (K as ``start``'s) from the people the other cameras of ``rig`` see
    (only the ``reference`` cameras, (C,) bool, when given).

    Each pairing of one of its tracklets with one person-track (groups without ``camera``'s
    tracklets, triangulated per frame under ``rig``) gives a pose by PnP with RANSAC; the pose that
    explains the most of its tracklet poses (:func:`_explained`, gate ``resect_gate`` x the
    camera's median pose size) wins, the first such pairing's on a tie.

    The poses are scored in the order of what they explain on a few correspondences per pairing,
    and each is left as soon as the tracklets still to score could not make it win
    (:class:`_Scorer`): the same winner as scoring all on every correspondence, in a fraction of
    the time (BENCHMARKS, "Resection made fast, and Tukey's first round measured as the default":
    the pitch's seeds whose first round loses a camera, with Tukey's first round).

    Returns ``(camera or None, poses explained by it, poses explained by the current camera)``;
    None when no pose explains more than the current one does.
    """
    pair, track, X, uv = _correspondences(index, groups, offsets, rig, camera, params, reference)
    current = start.with_pose(rig[camera].R, rig[camera].t)  # K as at the start
    if not len(pair):
        return None, 0.0, 0.0
    order = np.argsort(pair, kind="stable")
    pair, track, X, uv = pair[order], track[order], X[order], uv[order]
    length = np.array([len(t.poses) for t in index.tracklets], dtype=float)
    size = float(index.median_pose_size[camera])
    gate = params.resect_gate * size
    scorer = _Scorer(pair, track, X, uv, length, gate)
    now = scorer.score(current)
    starts, ends = _blocks(pair)
    cands = []
    for s, e in zip(starts, ends):
        if e - s < 12:
            continue
        ok, rvec, tvec, inliers = cv2.solvePnPRansac(X[s:e].astype(np.float64), uv[s:e].astype(np.float64), start.K,
                                                     None, iterationsCount=100, reprojectionError=gate,
                                                     flags=cv2.SOLVEPNP_EPNP)
        if not ok or inliers is None or len(inliers) < 0.5 * (e - s):
            continue
        R, _ = cv2.Rodrigues(rvec)
        cands.append(start.with_pose(R, tvec.ravel()))
    best, best_i, best_score = None, -1, now
    if cands:
        # A few correspondences per pairing rank the poses, so that the likely winner is scored first.
        few = np.concatenate([np.unique(np.linspace(s, e - 1, 9).astype(np.int64)) for s, e in zip(starts, ends)])
        rough = [_explained(c, pair[few], track[few], X[few], uv[few], length, gate)[0] for c in cands]
        for i in np.argsort(-np.asarray(rough), kind="stable").tolist():
            # To win, a pose must explain more than the best so far, or as many at an earlier pairing.
            tie = best is not None and i < best_i
            score = scorer.score(cands[i], beat=best_score if tie else np.nextafter(best_score, np.inf))
            if score is not None and (score > best_score or (tie and score == best_score)):
                best, best_i, best_score = cands[i], i, score
    if best is None:
        return None, best_score, now
    # Refined (Levenberg-Marquardt) on the correspondences of every pairing it explains: one
    # pairing's EPnP is off by most of a degree.
    _, best_pairs = _explained(best, pair, track, X, uv, length, gate)
    use = best_pairs & (_errors(best, X, uv) <= 2.0 * gate)
    rvec, tvec = cv2.Rodrigues(best.R)[0], best.t.reshape(3, 1).astype(np.float64)
    rvec, tvec = cv2.solvePnPRefineLM(X[use].astype(np.float64), uv[use].astype(np.float64), start.K, None, rvec, tvec)
    R, _ = cv2.Rodrigues(rvec)
    refined = start.with_pose(R, tvec.ravel())
    score, _ = _explained(refined, pair, track, X, uv, length, gate)
    return (refined, score, now) if score >= best_score else (best, best_score, now)
