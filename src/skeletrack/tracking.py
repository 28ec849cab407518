"""Tracking skeletons through time, filling gaps, filtering (paper 3.3, Algorithm 2).

**Linking.** The cost between skeletons of frames t1 < t2 is the mean distance of the joints both
have (Eq. 12); candidates are ranked by that cost divided by the intersection-over-union of their
joint sets. Links are made greedily, first between consecutive frames, then for gaps of 2, 3, ...
up to ``max_gap_frames``, accepting a candidate when its cost is below tau_S (the largest
plausible change over the gap) and never giving a skeleton two successors or predecessors.
tau_S is really a speed: ``noise_m + max_speed_mps * gap / fps``.

**Tracks.** Chains of links. A track shorter than ``min_length_frames`` or with fewer than
``min_mean_joints`` joints on average is culled (paper: 30 frames, 5 joints).

**Filtering.** tau_S is reused to drop joints that jump against both neighbouring frames; a joint
missing for up to ``joint_gap_frames`` frames is interpolated linearly when the frames around the
gap agree within tau_S; frames a link skipped are filled by linear interpolation between the
skeletons at its ends; every track is smoothed with a 3-frame triangle filter (1/4, 1/2, 1/4) when
the frames are at video rate (``smooth_max_interval_s``).

**Offline and incremental.** :func:`track` runs the paper's offline order (every gap-1 link of the
sequence, then every gap-2 link...). :class:`IncrementalTracker` takes frames one at a time and
makes, when frame T arrives, the links that end at T, gap 1 first. The two give the same links:
candidates of one gap for different frame pairs never compete (one uses the successor slot of the
earlier frame's skeletons, the other the predecessor slot of the later frame's), and a link from
frame S to T only depends on links inside [S, T]. A frame's links are final once ``max_gap_frames``
newer frames have arrived; the incremental tracker then releases it with its track ids and
filtered joints, which never change afterwards (filtering only looks ``joint_gap_frames + 2``
measured frames around a frame, and a filled frame only at the measured frames around it). Only
the cull of short or sparse tracks needs a whole track: released skeletons of a track that has
not ended are marked provisional, and :meth:`IncrementalTracker.finish` gives the final tracks.

**Bounded memory.** ``IncrementalTracker(bounded=True)`` forgets what no later frame can need (the
skeletons older than ``max_gap_frames``, the measured frames of a track beyond the filters' reach,
tracks that have ended), so its memory stays flat however long the sequence. It cannot give whole
tracks; its released frames carry them, and :meth:`IncrementalTracker.verdict` decides the cull
early: on a track's first ``min_length_frames`` frames, or on all of it if it ends sooner.
"""

from __future__ import annotations

import logging
from bisect import bisect_left
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from .structures import FrameResult, Track, check_fps

__all__ = ["TrackingParams", "track", "link_offline", "IncrementalTracker", "ReleasedFrame",
           "postprocess_track", "skeleton_cost"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class TrackingParams:
    """Parameters of tracking (paper 3.3, Algorithm 2).

    Attributes
    ----------
    enabled : bool
        Link skeletons into tracks (off: every skeleton is a track of one frame).
    max_gap_frames : int
        The paper's delta_max: the longest gap a link may bridge, frames. It is also the latency
        of the incremental tracker.
    max_speed_mps : float
        The fastest plausible mean joint speed, metres per second (tau_S grows with the gap).
    noise_m : float
        Part of tau_S that does not grow with the gap: triangulation noise, metres.
    fps : float
        Frame rate used when the input does not state one.
    min_length_frames : int
        The paper's tau_L: shorter tracks are culled (30); a sequence shorter than that keeps the
        tracks that span all of it.
    min_mean_joints : float
        The paper's tau_J: tracks with fewer joints per frame on average are culled (5).
    drop_jumps : bool
        Drop joints farther than tau_S from the same joint in both neighbouring frames.
    joint_gap_frames : int
        Interpolate a joint missing for up to this many consecutive frames (the paper: 1).
    fill_gaps : bool
        Fill the frames a link skipped by linear interpolation between its ends.
    smooth : bool
        Apply the 3-frame triangle filter (1/4, 1/2, 1/4).
    smooth_max_interval_s : float
        The filter only runs when frames are at most this far apart, seconds: it is a video-rate
        filter, and at a few frames per second it would average poses half a second apart.
    guide_association : bool
        Predict every track into the next frame and give it the 2D poses that match it (2D-3D cost,
        one pose per camera) before the pairwise search, as Chen et al. (2020) do.
    guide_gate_m : float
        Largest mean 2D-3D distance (Eq. 2) of a pose to a predicted skeleton that it may join, metres.
    """

    enabled: bool = True
    max_gap_frames: int = 10
    max_speed_mps: float = 6.0
    noise_m: float = 0.1
    fps: float = 30.0
    min_length_frames: int = 30
    min_mean_joints: float = 5.0
    drop_jumps: bool = True
    joint_gap_frames: int = 1
    fill_gaps: bool = True
    smooth: bool = True
    smooth_max_interval_s: float = 0.05
    guide_association: bool = True
    guide_gate_m: float = 0.1

    @property
    def guided(self) -> bool:
        """Tracks guide the association: tracking on and ``guide_association``."""
        return self.enabled and self.guide_association

    def __post_init__(self) -> None:
        if self.max_gap_frames < 1:
            raise ValueError(f"max_gap_frames must be >= 1; got {self.max_gap_frames}")
        if self.joint_gap_frames < 0:
            raise ValueError(f"joint_gap_frames must be >= 0; got {self.joint_gap_frames}")
        if self.max_gap_frames < self.joint_gap_frames + 2:
            raise ValueError("max_gap_frames must be at least joint_gap_frames + 2 (the filters' reach); "
                             f"got {self.max_gap_frames} and {self.joint_gap_frames}")
        for name in ("max_speed_mps", "noise_m", "fps", "guide_gate_m", "smooth_max_interval_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0; got {getattr(self, name)}")
        if self.min_length_frames < 1 or self.min_mean_joints < 0:
            raise ValueError("min_length_frames must be >= 1 and min_mean_joints >= 0")

    def tau_s(self, gap_frames, fps: float | None = None):
        """tau_S for a gap of this many frames, metres."""
        return self.noise_m + self.max_speed_mps * np.asarray(gap_frames, dtype=float) / (fps or self.fps)

    @property
    def reach(self) -> int:
        """How many measured frames around a frame its filtered value depends on."""
        return self.joint_gap_frames + 2


def skeleton_cost(A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 12 and the intersection-over-union of joint sets, for all pairs.

    Parameters
    ----------
    A : (K, J, 3), B : (L, J, 3) float64, metres, NaN where missing

    Returns
    -------
    cost : (K, L) float64, metres (inf where no joint is shared)
    iou : (K, L) float64
    """
    pa = np.isfinite(A[..., 0])
    pb = np.isfinite(B[..., 0])
    both = pa[:, None] & pb[None]
    union = (pa[:, None] | pb[None]).sum(axis=-1)
    d = np.linalg.norm(A[:, None] - B[None], axis=-1)
    n = both.sum(axis=-1)
    total = np.where(both, d, 0.0).sum(axis=-1)
    cost = np.divide(total, n, out=np.full(n.shape, np.inf), where=n > 0)
    iou = np.divide(n, union, out=np.zeros(n.shape), where=union > 0)
    return cost, iou


def _link_pair(A: np.ndarray, B: np.ndarray, free_a: np.ndarray, free_b: np.ndarray, tau: float) -> list[tuple[int, int]]:
    """Greedy links between two frames' free skeletons (one gap level, one frame pair)."""
    if not (np.any(free_a) and np.any(free_b)):
        return []
    cost, iou = skeleton_cost(A, B)
    with np.errstate(invalid="ignore", divide="ignore"):
        rank = np.where(iou > 0, cost / iou, np.inf)
    ok = (cost < tau) & free_a[:, None] & free_b[None] & np.isfinite(rank)
    ia, ib = np.nonzero(ok)
    if len(ia) == 0:
        return []
    order = np.lexsort((ib, ia, rank[ia, ib]))
    used_a, used_b, out = set(), set(), []
    for k in order:
        a, b = int(ia[k]), int(ib[k])
        if a in used_a or b in used_b:
            continue
        used_a.add(a)
        used_b.add(b)
        out.append((a, b))
    return out


def link_offline(frames: list[int], points: list[np.ndarray], params: TrackingParams = TrackingParams(),
                 fps: float | None = None) -> tuple[dict, dict]:
    """Algorithm 2's links, in the paper's offline order (all gap-1 links, then gap 2, ...).

    Parameters
    ----------
    frames : list of int, ascending frame numbers
    points : list of (K_t, J, 3) float64, metres, the skeletons of each frame

    Returns
    -------
    succ, pred : dict (frame, k) -> (frame, k)
    """
    succ: dict = {}
    pred: dict = {}
    index = {f: i for i, f in enumerate(frames)}
    for gap in range(1, params.max_gap_frames + 1):
        tau = float(params.tau_s(gap, fps))
        for f in frames:
            g = f + gap
            if g not in index:
                continue
            _link_frames(succ, pred, f, points[index[f]], g, points[index[g]], tau)
    return succ, pred


def _link_frames(succ: dict, pred: dict, s: int, A: np.ndarray, f: int, B: np.ndarray, tau: float) -> None:
    """Link the skeletons ``A`` of frame ``s`` to ``B`` of a later frame ``f`` (greedy, Eq. 12),
    among those without a successor or predecessor yet; ``succ`` and ``pred`` are updated.
    The offline and incremental trackers share it, so that they make the same links."""
    free_a = np.array([(s, k) not in succ for k in range(len(A))], dtype=bool)
    free_b = np.array([(f, k) not in pred for k in range(len(B))], dtype=bool)
    for a, b in _link_pair(A, B, free_a, free_b, tau):
        succ[(s, a)] = (f, b)
        pred[(f, b)] = (s, a)


def _chains(frames: list[int], points: list[np.ndarray], pred: dict, succ: dict) -> list[list[tuple[int, int]]]:
    """Tracks as chains of (frame, k), in the order of their first skeleton (frame, then k)."""
    out = []
    for f, P in zip(frames, points):
        for k in range(len(P)):
            if (f, k) in pred:
                continue
            chain = [(f, k)]
            while chain[-1] in succ:
                chain.append(succ[chain[-1]])
            out.append(chain)
    return out


# ----- filtering ---------------------------------------------------------------------------------

def _drop_jumps(frames: np.ndarray, X: np.ndarray, params: TrackingParams, fps: float | None) -> np.ndarray:
    """Drop joints farther than tau_S from both neighbouring measured frames."""
    X = X.copy()
    T = len(frames)
    if T < 3:
        return X
    gap_prev = np.diff(frames)[:-1]
    gap_next = np.diff(frames)[1:]
    d_prev = np.linalg.norm(X[1:-1] - X[:-2], axis=-1)  # (T-2, J)
    d_next = np.linalg.norm(X[1:-1] - X[2:], axis=-1)
    tp = params.tau_s(gap_prev, fps)[:, None]
    tn = params.tau_s(gap_next, fps)[:, None]
    jump = (d_prev > tp) & (d_next > tn)  # NaN comparisons are False: needs both neighbours
    X[1:-1][jump] = np.nan
    return X


def _interpolate_joints(frames: np.ndarray, X: np.ndarray, params: TrackingParams, fps: float | None) -> np.ndarray:
    """Fill a joint missing for up to joint_gap_frames measured frames when its ends agree."""
    X = X.copy()
    g = params.joint_gap_frames
    if g == 0:
        return X
    T, J, _ = X.shape
    present = np.isfinite(X[..., 0])
    for j in range(J):
        idx = np.flatnonzero(present[:, j])
        if len(idx) < 2:
            continue
        holes = np.diff(idx) - 1
        for h in np.flatnonzero((holes >= 1) & (holes <= g)):
            a, b = idx[h], idx[h + 1]
            if np.linalg.norm(X[a, j] - X[b, j]) >= params.tau_s(frames[b] - frames[a], fps):
                continue
            w = (frames[a + 1:b] - frames[a]) / (frames[b] - frames[a])
            X[a + 1:b, j] = X[a, j] + w[:, None] * (X[b, j] - X[a, j])
    return X


def _smooth(frames: np.ndarray, X: np.ndarray) -> np.ndarray:
    """3-frame triangle filter over consecutive frames; weights renormalised at gaps and ends."""
    out = X.copy()
    T = len(frames)
    if T < 2:
        return out
    w_c = np.where(np.isfinite(X[..., :1]), 0.5, 0.0)
    acc = np.where(np.isfinite(X), X, 0.0) * w_c
    wsum = w_c.copy()
    consecutive = np.diff(frames) == 1
    for shift, sl_to, sl_from in ((1, slice(1, None), slice(None, -1)), (-1, slice(None, -1), slice(1, None))):
        nb = X[sl_from]
        ok = np.isfinite(nb[..., :1]) & consecutive[:, None, None]
        acc[sl_to] += np.where(ok, nb, 0.0) * 0.25
        wsum[sl_to] += np.where(ok, 0.25, 0.0)
    smoothed = np.divide(acc, wsum, out=np.full_like(acc, np.nan), where=wsum > 0)
    return np.where(np.isfinite(X), smoothed, np.nan)


def _fill_frames(frames: np.ndarray, raw: np.ndarray, filtered: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Insert the frames a link skipped, interpolated between the raw skeletons at its ends.

    Returns the full frame range, the points, and a (T,) bool mask of measured frames.
    """
    if len(frames) < 2 or np.all(np.diff(frames) == 1):
        return frames, filtered, np.ones(len(frames), dtype=bool)
    full = np.arange(frames[0], frames[-1] + 1)
    pos = frames - frames[0]
    X = np.full((len(full),) + filtered.shape[1:], np.nan)
    X[pos] = filtered
    measured = np.zeros(len(full), dtype=bool)
    measured[pos] = True
    for i in np.flatnonzero(np.diff(frames) > 1):
        a, b = frames[i], frames[i + 1]
        w = ((np.arange(a + 1, b) - a) / (b - a))[:, None, None]
        X[a + 1 - frames[0]:b - frames[0]] = raw[i] + w * (raw[i + 1] - raw[i])
    return full, X, measured


def postprocess_track(frames: np.ndarray, raw: np.ndarray, params: TrackingParams = TrackingParams(),
                      fps: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Jump removal, joint interpolation, triangle smoothing and gap filling of one track.

    Parameters
    ----------
    frames : (T,) int, ascending (the measured frames)
    raw : (T, J, 3) float64, metres, NaN where missing

    Returns
    -------
    frames : (T',) int, with the frames links skipped filled in when ``fill_gaps``
    points : (T', J, 3) float64, metres
    measured : (T',) bool, frames that had a skeleton
    """
    frames = np.asarray(frames, dtype=np.int64)
    X = raw
    if params.drop_jumps:
        X = _drop_jumps(frames, X, params, fps)
    X = _interpolate_joints(frames, X, params, fps)
    if params.smooth and 1.0 / (fps or params.fps) <= params.smooth_max_interval_s:
        X = _smooth(frames, X)
    if params.fill_gaps:
        return _fill_frames(frames, raw, X)
    return frames, X, np.ones(len(frames), dtype=bool)


def _cull_ok(count: int, joint_sum: int, params: TrackingParams, num_frames: int | None = None) -> bool:
    """The paper's cull on a track of ``count`` skeletons holding ``joint_sum`` joints: long enough
    and with enough joints on average. ``num_frames`` (frames in the sequence) caps the length
    asked for."""
    need = params.min_length_frames if num_frames is None else min(params.min_length_frames, num_frames)
    return count >= need and count > 0 and joint_sum / count >= params.min_mean_joints


def _keep(points: np.ndarray, params: TrackingParams, num_frames: int | None = None) -> bool:
    """:func:`_cull_ok` of a track's stacked (T, J, 3) skeletons."""
    return _cull_ok(len(points), int(np.isfinite(points[..., 0]).sum()), params, num_frames)


def _final_track(tid: int, frames, raw: np.ndarray, params: TrackingParams, fps: float | None,
                 num_frames: int) -> Track | None:
    """A linked chain's final track (culled: None): post-processed as both trackers finish."""
    if not _keep(raw, params, num_frames):
        return None
    full, X, _ = postprocess_track(np.asarray(frames, dtype=np.int64), raw, params, fps)
    return Track(tid, full, X)


def track(results: list[FrameResult], params: TrackingParams = TrackingParams(),
          fps: float | None = None) -> tuple[list[Track], dict[tuple[int, int], int]]:
    """Link per-frame skeletons into tracks, cull and filter them (offline, Algorithm 2).

    Parameters
    ----------
    results : list of FrameResult, in frame order
    params : TrackingParams
    fps : float, optional
        Frame rate of the sequence (default ``params.fps``).

    Returns
    -------
    tracks : list of Track, ids in the order of their first skeleton
    membership : dict (frame, skeleton index) -> track id, for the skeletons of kept tracks

    Raises
    ------
    ValueError
        ``fps`` is not a positive finite number, or a frame number appears twice in ``results``.
    """
    check_fps(fps, "fps (or None for params.fps)")
    frames = [r.frame for r in results]
    if len(set(frames)) != len(frames):
        numbers, counts = np.unique(frames, return_counts=True)
        repeated, times = numbers[counts > 1][0], counts[counts > 1][0]
        raise ValueError(f"results hold frame {repeated} {times} times; each frame must appear once")
    points = [r.points for r in results]
    succ, pred = link_offline(frames, points, params, fps)
    tracks, membership = [], {}
    at = {f: i for i, f in enumerate(frames)}
    for tid, chain in enumerate(_chains(frames, points, pred, succ)):
        kept = _final_track(tid, [f for f, _ in chain], np.stack([points[at[f]][k] for f, k in chain]), params,
                            fps, len(frames))
        if kept is None:
            continue
        tracks.append(kept)
        for f, k in chain:
            membership[(f, k)] = tid
    log.info("tracking: %d tracks kept", len(tracks))
    return tracks, membership


@dataclass
class ReleasedFrame:
    """A frame whose track ids and filtered joints are final.

    Attributes
    ----------
    frame : int
    ids : (K,) int64, track ids (measured skeletons first, in skeleton order, then filled-in tracks)
    points : (K, J, 3) float64, metres
    measured : (K,) bool, False for skeletons filled in between a link's ends
    provisional : (K,) bool, the track has not ended yet, or fails the cull so far: the cull of short
        or sparse tracks needs the whole track, so :meth:`IncrementalTracker.finish` decides it
    skeleton : (K,) int, index of the measured skeleton in the frame's FrameResult, -1 if filled
    """

    frame: int
    ids: np.ndarray
    points: np.ndarray
    measured: np.ndarray
    provisional: np.ndarray
    skeleton: np.ndarray


@dataclass
class _Open:
    tid: int
    frames: list[int] = field(default_factory=list)
    raw: list[np.ndarray] = field(default_factory=list)
    keys: list[tuple[int, int]] = field(default_factory=list)
    count: int = 0  # skeletons so far (also those a bounded tracker forgot)
    joint_sum: int = 0  # their measured joints
    verdict: bool | None = None  # the early cull decision of a bounded tracker


class IncrementalTracker:
    """Algorithm 2 frame by frame: push frames, get frames back once their tracks are final.

    Parameters
    ----------
    params : TrackingParams
    fps : float, optional
    release : bool
        Build the :class:`ReleasedFrame` records that :meth:`push` returns (off when only the final
        tracks are wanted: :meth:`finish` does not need them).
    bounded : bool
        Forget what no later frame needs, so memory stays flat over any length (module docstring);
        :meth:`finish` is then unavailable: the released frames are the output.

    Example
    -------
    >>> tracker = IncrementalTracker()
    >>> for result in per_frame_results:
    ...     for done in tracker.push(result):
    ...         print(done.frame, done.ids)
    >>> tracks, membership = tracker.finish()
    """

    def __init__(self, params: TrackingParams = TrackingParams(), fps: float | None = None, release: bool = True,
                 bounded: bool = False):
        self.p = params
        self.fps = fps
        self.release = release
        self.bounded = bounded
        self._open: set[int] = set()  # tracks that may still overlap a frame not yet released
        self._frames: list[int] = []  # a bounded tracker keeps the last max_gap_frames
        self._num_frames = 0
        self._num_joints = 0
        self._points: dict[int, np.ndarray] = {}
        self._succ: dict = {}
        self._pred: dict = {}
        self._tid: dict = {}  # (frame, k) -> track id
        self._tracks: dict[int, _Open] = {}
        self._next_id = 0
        self._pending: deque[int] = deque()  # frames not released yet
        self._verdicts: dict[int, tuple[int, bool]] = {}  # forgotten track -> (last frame, verdict)

    # ----- state ------------------------------------------------------------------------------
    def push(self, result: FrameResult) -> list[ReleasedFrame]:
        """Add the next frame (frame numbers must increase); return the frames now final."""
        f = int(result.frame)
        if self._frames and f <= self._frames[-1]:
            raise ValueError(f"frames must arrive in increasing order; got {f} after {self._frames[-1]}")
        self._frames.append(f)
        self._num_frames += 1
        self._num_joints = result.points.shape[1]
        self._pending.append(f)
        self._points[f] = result.points
        for gap in range(1, self.p.max_gap_frames + 1):
            s = f - gap
            if s not in self._points:
                continue
            _link_frames(self._succ, self._pred, s, self._points[s], f, result.points,
                         float(self.p.tau_s(gap, self.fps)))
        for k in range(len(result.points)):
            key = (f, k)
            if key in self._pred:
                tid = self._tid[self._pred[key]]
            else:
                tid = self._next_id
                self._next_id += 1
                self._tracks[tid] = _Open(tid)
                self._open.add(tid)
            self._tid[key] = tid
            t = self._tracks[tid]
            t.frames.append(f)
            t.raw.append(result.points[k])
            t.keys.append(key)
            t.count += 1
            t.joint_sum += int(np.isfinite(result.points[k][:, 0]).sum())
            if t.verdict is None and t.count == self.p.min_length_frames:
                t.verdict = self._passes(t)
        released = self._release(f - self.p.max_gap_frames) if self.release else []
        # A track whose last skeleton is more than max_gap_frames old can neither grow nor overlap
        # a frame still to be released.
        ended = {tid for tid in self._open if f - self._tracks[tid].frames[-1] > self.p.max_gap_frames}
        for tid in ended:
            t = self._tracks[tid]
            if t.verdict is None:
                t.verdict = self._passes(t)
        self._open -= ended
        if self.bounded:
            self._forget(ended)
        return released

    def verdict(self, tid: int) -> bool | None:
        """The early cull decision on a track: kept (True), culled (False) or not decided yet (None).

        Decided on the track's first ``min_length_frames`` skeletons, or on all of them when it
        ends sooner (:meth:`flush` decides the rest, as :meth:`finish` would). :meth:`finish`
        decides on whole tracks instead, and may differ for a long track whose joints thin out.
        """
        t = self._tracks.get(tid)
        if t is not None:
            return t.verdict
        return self._verdicts[tid][1] if tid in self._verdicts else None

    def _passes(self, t: _Open, num_frames: int | None = None) -> bool:
        """:func:`_keep` from the track's running counts."""
        return _cull_ok(t.count, t.joint_sum, self.p, num_frames)

    def _forget(self, ended: set[int]) -> None:
        """Drop what no later frame can need (``bounded``); see the module docstring."""
        last, gap = self._frames[-1], self.p.max_gap_frames
        for tid in ended:
            t = self._tracks.pop(tid)
            self._verdicts[tid] = (t.frames[-1], bool(t.verdict))
        if len(self._frames) > 2 * gap + 2:
            # Links reach max_gap_frames back; the released frames' filters never reach beyond the
            # oldest unreleased frame's window, kept per track below.
            keep_from = last - gap
            self._frames = [f for f in self._frames if f >= keep_from]
            for f in [f for f in self._points if f < keep_from]:
                del self._points[f]
            for d in (self._succ, self._pred, self._tid):
                for key in [key for key in d if key[0] < keep_from]:
                    del d[key]
            horizon = last - self.p.min_length_frames - 3 * gap - 2
            for tid in [tid for tid, (end, _) in self._verdicts.items() if end < horizon]:
                del self._verdicts[tid]
        first = self._pending[0] if self._pending else last + 1
        for tid in self._open:
            t = self._tracks[tid]
            drop = min(bisect_left(t.frames, first) - self.p.reach - 3, len(t.frames) - 2)
            if drop > 64:  # in blocks, so that the copying costs O(1) per frame
                del t.frames[:drop], t.raw[:drop], t.keys[:drop]

    def predict(self, frame: int) -> tuple[np.ndarray, np.ndarray]:
        """Skeletons of the tracks that may continue into ``frame``, extrapolated to it.

        Constant velocity from the last two measured frames of each track (its last position when
        it has one). Returns ids (K,) and points (K, J, 3), metres.
        """
        ids, pts = [], []
        # In the order of the tracks' last skeletons, not of their ids: the prediction then depends
        # only on the recent frames (see window_state), as a chunked run needs.
        for tid in sorted(self._open, key=lambda i: self._tracks[i].keys[-1]):
            t = self._tracks[tid]
            last = t.frames[-1]
            if t.keys[-1] in self._succ or not (0 < frame - last <= self.p.max_gap_frames):
                continue
            X = t.raw[-1]
            if len(t.frames) >= 2:
                v = (t.raw[-1] - t.raw[-2]) / (t.frames[-1] - t.frames[-2])
                X = np.where(np.isfinite(v), X + v * (frame - last), X)
            ids.append(tid)
            pts.append(X)
        return np.array(ids, dtype=np.int64), (np.stack(pts) if pts else np.zeros((0, self._num_joints, 3)))

    def window_state(self) -> tuple:
        """What the next frames' predictions and links depend on, without track ids.

        That is: the skeletons of the last ``max_gap_frames`` frames (their points and whether each
        already has a successor) and, for every track that may continue, its last two measured
        skeletons. Two trackers with equal window states predict and link every later frame alike,
        whatever came before; a chunked run uses this to check that a chunk started from a few
        frames of warm-up has caught up with the serial run.
        """
        if not self._frames:
            return ()
        last = self._frames[-1]
        window = []
        for f in self._frames[::-1]:
            if f <= last - self.p.max_gap_frames:
                break
            pts = self._points[f]
            free = tuple((f, k) not in self._succ for k in range(len(pts)))
            window.append((f, pts.shape, np.ascontiguousarray(pts).tobytes(), free))
        tracks = []
        for tid in self._open:
            t = self._tracks[tid]
            prev = (t.frames[-2], np.ascontiguousarray(t.raw[-2]).tobytes()) if len(t.frames) >= 2 else None
            tracks.append((t.keys[-1], np.ascontiguousarray(t.raw[-1]).tobytes(), prev))
        return last, tuple(window), tuple(sorted(tracks, key=lambda x: x[0]))

    def trimmed(self) -> "IncrementalTracker":
        """A copy holding only what :meth:`window_state` describes (for predicting and linking on).

        It predicts and links every later frame as this tracker would (its track ids go on from
        this one's), but knows nothing of older frames: :meth:`finish` on it gives fragments.
        """
        out = IncrementalTracker(self.p, self.fps, release=False)
        if not self._frames:
            return out
        last = self._frames[-1]
        keep = [f for f in self._frames if f > last - self.p.max_gap_frames]
        out._frames = list(keep)
        out._num_frames = len(keep)
        out._num_joints = self._num_joints
        out._points = {f: self._points[f] for f in keep}
        kept = set(keep)
        out._succ = {a: b for a, b in self._succ.items() if a[0] in kept}
        out._pred = {b: a for b, a in self._pred.items() if b[0] in kept}
        out._tid = {key: tid for key, tid in self._tid.items() if key[0] in kept}
        for tid in self._open:
            t = self._tracks[tid]
            n = max(2, sum(1 for f in t.frames if f in kept))
            out._tracks[tid] = _Open(tid, t.frames[-n:], t.raw[-n:], t.keys[-n:], count=len(t.frames[-n:]),
                                     joint_sum=int(sum(np.isfinite(x[:, 0]).sum() for x in t.raw[-n:])))
            for key in t.keys[-n:]:
                out._tid.setdefault(key, tid)
        out._open = set(self._open)
        out._next_id = self._next_id
        return out

    def finish(self) -> tuple[list[Track], dict[tuple[int, int], int]]:
        """No more frames: the final tracks and memberships (as :func:`track` gives them).

        Raises
        ------
        RuntimeError
            On a ``bounded`` tracker, which keeps no whole tracks.
        """
        if self.bounded:
            raise RuntimeError("a bounded IncrementalTracker keeps no whole tracks: use its released frames")
        tracks, membership = [], {}
        for tid in sorted(self._tracks):
            t = self._tracks[tid]
            kept = _final_track(tid, t.frames, np.stack(t.raw), self.p, self.fps, self._num_frames)
            if kept is None:
                continue
            tracks.append(kept)
            for key in t.keys:
                membership[key] = tid
        return tracks, membership

    def flush(self) -> list[ReleasedFrame]:
        """Release every frame still held (end of the stream)."""
        for tid in self._open:
            t = self._tracks[tid]
            if t.verdict is None:
                t.verdict = self._passes(t, self._num_frames)
        if not self.release:
            return []
        return self._release(self._frames[-1] if self._frames else -1, final=True)

    def _ended(self, t: _Open) -> bool:
        """No later frame can link to this track any more."""
        return t.keys[-1] not in self._succ and self._frames[-1] - t.frames[-1] >= self.p.max_gap_frames

    def _release(self, upto: int, final: bool = False) -> list[ReleasedFrame]:
        out = []
        while self._pending and self._pending[0] <= upto:
            out.append(self._frame_view(self._pending.popleft(), final))
        return out

    def _frame_view(self, f: int, final: bool) -> ReleasedFrame:
        ids, pts, measured, prov, sk = [], [], [], [], []
        for tid in sorted(self._open):
            t = self._tracks[tid]
            if not (t.frames[0] <= f <= t.frames[-1]):
                continue
            # Only the measured frames within the filters' reach (and a skipped gap's two ends)
            # decide frame f; use a window around it so that the cost stays bounded.
            i = bisect_left(t.frames, f)
            lo = max(0, i - self.p.reach - 1)
            hi = min(len(t.frames), i + self.p.reach + 2)
            full, X, meas = postprocess_track(np.array(t.frames[lo:hi], dtype=np.int64), np.stack(t.raw[lo:hi]),
                                              self.p, self.fps)
            j = np.searchsorted(full, f)
            if j >= len(full) or full[j] != f:
                continue
            ids.append(tid)
            pts.append(X[j])
            measured.append(bool(meas[j]))
            prov.append(not self._passes(t) or (not final and not self._ended(t)))
            sk.append(t.keys[i][1] if meas[j] and i < len(t.keys) and t.keys[i][0] == f else -1)
        J = self._num_joints
        order = np.lexsort((np.array(ids), ~np.array(measured, dtype=bool))) if ids else np.zeros(0, int)
        return ReleasedFrame(
            f, np.array(ids, dtype=np.int64)[order],
            np.stack(pts)[order] if pts else np.zeros((0, J, 3)),
            np.array(measured, dtype=bool)[order], np.array(prov, dtype=bool)[order],
            np.array(sk, dtype=np.int64)[order])
