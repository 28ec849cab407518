"""Algorithm 2 frame by frame: :class:`IncrementalTracker` (paper 3.3).

**Offline and incremental.** :class:`IncrementalTracker` takes frames one at a time and makes,
when frame T arrives, the links that end at T, gap 1 first; :func:`~skeletrack.tracking.track`
makes them in the same order over the whole sequence, so the two give the same links. With the
predicted link rule the order matters: a link from frame S depends on the velocity of S's
skeletons, so on the links into S (all made when S arrived). The paper's offline order (every
gap-1 link of the sequence, then every gap-2 link...) would link from S before a longer link into
S exists. With the speed rule both orders give the same links: candidates of one gap for
different frame pairs never compete (one uses the successor slot of the earlier frame's
skeletons, the other the predecessor slot of the later frame's), and a link from frame S to T
only depends on links inside [S, T]. A frame's links are
final once ``max_gap_frames`` newer frames have arrived; the incremental tracker then releases it
with its track ids and filtered joints, which never change afterwards (filtering only looks
``joint_gap_frames + 2`` measured frames around a frame, and a filled frame only at the measured
frames around it). Only the cull of short or sparse tracks needs a whole track: released skeletons
of a track that has not ended are marked provisional, and :meth:`IncrementalTracker.finish` gives
the final tracks.

**Bounded memory.** ``IncrementalTracker(bounded=True)`` forgets what no later frame can need (the
skeletons older than ``max_gap_frames``, the measured frames of a track beyond the filters' reach,
tracks that have ended), so its memory stays flat however long the sequence. It cannot give whole
tracks; its released frames carry them, and :meth:`IncrementalTracker.verdict` decides the cull
early: on a track's first ``min_length_frames`` frames, or on all of it if it ends sooner.
"""

from __future__ import annotations

from bisect import bisect_left
from collections import deque
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from ..structures import FrameResult, Track
from .filters import _cull_ok, _final_track, postprocess_track
from .linking import _link_into
from .params import TrackingParams

__all__ = ["IncrementalTracker", "ReleasedFrame", "TrackerFootprint"]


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


class TrackerFootprint(NamedTuple):
    """What an :class:`IncrementalTracker` holds, as counts (:meth:`IncrementalTracker.memory_footprint`).

    Attributes
    ----------
    frames : int, frame numbers kept for linking.
    skeleton_frames : int, frames whose skeletons are kept.
    skeletons : int, skeletons whose track id is kept.
    tracks : int, tracks held: open, or ended and not forgotten yet.
    longest_track : int, measured frames kept of the longest held track (0 without tracks).
    """

    frames: int
    skeleton_frames: int
    skeletons: int
    tracks: int
    longest_track: int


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
        self._motion: dict = {}  # (frame, k) -> Motion, the predicted rule's velocities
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
        _link_into(self._succ, self._pred, self._motion, self._points, f, self.p, self.fps)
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
            for d in (self._succ, self._pred, self._tid, self._motion):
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

    def memory_footprint(self) -> TrackerFootprint:
        """How much the tracker holds, as counts; flat over any length when ``bounded``.

        Example
        -------
        >>> IncrementalTracker().memory_footprint()
        TrackerFootprint(frames=0, skeleton_frames=0, skeletons=0, tracks=0, longest_track=0)
        """
        return TrackerFootprint(len(self._frames), len(self._points), len(self._tid), len(self._tracks),
                                max((len(t.frames) for t in self._tracks.values()), default=0))

    def predict(self, frame: int) -> tuple[np.ndarray, np.ndarray]:
        """Skeletons of the tracks that may continue into ``frame``, extrapolated to it.

        Constant velocity from the last two measured frames of each track, every joint at its own
        (its last position when it has one skeleton), under either link rule. The links of the
        predicted rule move the whole skeleton at the track's velocity instead, which is twice as
        accurate beyond one frame; a prediction for the next frame, which is what the guidance
        asks for, is as good either way, and per joint the guidance claims a few more of a
        gesturing arm's poses (BENCHMARKS, "Motion-predicted linking"). Returns ids (K,) and
        points (K, J, 3), metres.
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

        That is: the skeletons of the last ``max_gap_frames`` frames (their points, whether each
        already has a successor, and their velocities under the predicted rule) and, for every
        track that may continue, its last two measured skeletons. Two trackers with equal window
        states predict and link every later frame alike, whatever came before; a chunked run uses
        this to check that a chunk started from a few frames of warm-up has caught up with the
        serial run.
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
            moving = tuple((k, m.span, m.velocity.tobytes()) for k in range(len(pts))
                           if (m := self._motion.get((f, k))) is not None)
            window.append((f, pts.shape, np.ascontiguousarray(pts).tobytes(), free, moving))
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
        out._motion = {key: m for key, m in self._motion.items() if key[0] in kept}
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
