"""Self-calibration and synchronisation from the people: the orchestration.

1. per camera, 2D tracklets (:mod:`.tracklets`; no calibration needed);
2. with ``sync``, the time offsets from the accumulated costs scanned over shifts (:mod:`.sync`);
3. cross-view matching of the tracklets: in the first round by the feet's transfer under ground
   homographies (:mod:`.ground`, seeded by the starting rig's floor and ray costs) and epipolar
   distances under essential matrices (:mod:`.epipolar`), both fitted to the likely matches, then
   by the ray-to-ray costs of the refined rig (:mod:`.matching`);
4. bundle adjustment of the cameras on every k-th frame of the matched people (:mod:`.bundle`),
   each round's joints starting from the last round's, the views whose left/right limbs fit its
   joints better swapped taken so by the next round's;
5. back to 2 (offsets re-estimated once, with the refined rig) until the association no longer
   changes; an association that never came close to settling within ``max_rounds`` starts the
   rounds again from the refined rig (``restarts``). A pose that the data does not fix with its
   focal length free starts them again from the given rig with that focal length held at the
   given. Then what the data does not fix is held at its start, and the result is kept only if it
   lowers the reprojection error of the held-out frames.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from scipy.stats import chi2

from ..camera import Camera, Rig
from ..errors import InputError
from ..skeleton import Skeleton
from ..structures import DetectionSequence
from .bundle import bundle_adjust
from .epipolar import epipolar_costs
from .ground import ground_costs
from .matching import (PairCosts, TrackletIndex, cluster_tracklets, distinctive_pairs, person_frames, tracklet_costs,
                       tracklet_index)
from .params import SelfCalParams
from .bundle import BundleProblem, BundleResult, joint_noise_scale, limb_swaps, project, triangulate_problem
from .report import CameraReport, SelfCalResult, reprojection_by_camera, rotation_angle_deg
from .resection import grouped_share, lost_cameras, resect_camera
from .sync import estimate_offsets
from .sync_refine import refine_offsets

__all__ = ["calibrate"]

log = logging.getLogger(__name__)


def calibrate(detections: DetectionSequence, params: SelfCalParams = SelfCalParams(), *, sync: bool = False,
              fix_intrinsics: bool = False, on_step: Callable[[str], None] | None = None) -> SelfCalResult:
    """Refine a rig's cameras (and, with ``sync``, find their time offsets) from the people it sees.

    Parameters
    ----------
    detections : DetectionSequence
        2D poses with the starting calibration as ``detections.rig`` (any error up to a few
        degrees and decimetres; distortion is used as given and kept). Offsets already on the
        rig (``time_offset_frames``) are used when ``sync`` is False.
    params : SelfCalParams
    sync : bool
        Estimate each camera's time offset relative to the first camera.
    fix_intrinsics : bool
        Keep K as given (else the focal lengths are refined, skew and principal point held; refined
        focal lengths within chance of the given ones are then held at the given:
        ``SelfCalParams.focal_hold_level``).
    on_step : callable, optional
        Called with a short description of each step as it starts (progress reporting): "tracklets",
        then per round "round N: associate", "round N: time offsets" (with ``sync``), "round N:
        adjust", and the steps after the rounds ("final adjustment", "sub-frame time offsets" or
        "out-of-step check", "held-out check").

    Returns
    -------
    SelfCalResult
        ``rig``: the refined cameras (or the input, ``kept_input``, when the refined calibration
        does not lower the held-out reprojection error; logged as a WARNING), per-camera report,
        offsets, and notes on what was unobservable and held.

    Raises
    ------
    InputError
        Fewer than two cameras, or nothing associable: no camera pair shares a person followed
        for ``min_tracklet_frames`` frames.

    Example
    -------
    >>> from skeletrack.synthetic import make_scene
    >>> scene = make_scene("lab", seed=0, frames=120, rotation_error_deg=2, translation_error_m=0.1)
    >>> result = calibrate(scene.detections)  # doctest: +SKIP
    >>> print(result.format())  # doctest: +SKIP
    """
    clock = time.perf_counter
    t0 = clock()
    timings: dict[str, float] = {}
    start = detections.rig
    C = len(start)
    if C < 2:
        raise InputError(f"self-calibration needs at least two cameras; the rig has {C} ({start.names[0]})")
    step = on_step or (lambda text: None)
    step("tracklets")
    index = tracklet_index(detections, params)
    timings["tracklets"] = clock() - t0
    if len({t.camera for t in index.tracklets}) < 2:
        raise InputError("nothing to calibrate from: fewer than two cameras followed a person for "
                         f"{params.min_tracklet_frames} frames in a row (min_tracklet_frames)")
    notes: list[str] = []
    free = np.full(C, not fix_intrinsics)
    if not fix_intrinsics and C < 3:
        free[:] = False
        notes.append("two cameras: their focal lengths are not observable from people (the optical axes "
                     "meet near the people, a degenerate configuration for two-view focal lengths): held")
    hold = np.zeros(C, dtype=bool)
    bones = detections.skeleton.bone_array
    run, rounds, free, run_notes = _attempt(index, detections.skeleton, start, bones, params, sync, free, timings, step)
    std = run.ba.gauge_free_std()
    unobs_pose, unobs_focal = _unobservable(std, run.ba, run.rig, free, params)
    # A pose the data does not fix with its focal length free lies along the focal-distance valley,
    # and the given focal length (the user's own prior) picks a point in it: the rounds are run
    # again with those focal lengths held at the given, as with fix_intrinsics (Pose2Sim's demo
    # session, 100 frames: every pose unobservable with the focal lengths free, three of four
    # observable with them held). A focal length is never refined under a pose held at its start:
    # it takes up that pose's error (the demo from 2 deg / 10 cm off: every pose held, two focal
    # lengths moved by -13 and -14 %, and the held-out reprojection still fell).
    retry = free & unobs_pose & (std["component"] == 0)
    if retry.any():
        many = int(retry.sum()) > 1
        text = (f"with the focal lengths free, the pose{'s' if many else ''} of "
                + ", ".join(f"{start.names[c]} (std {std['rotation_deg'][c]:.2f} deg, {100 * std['centre_m'][c]:.1f} cm)"
                            for c in np.flatnonzero(retry))
                + f" {'are' if many else 'is'} unobservable: the rounds were run again with the focal lengths of "
                + _names(start, retry | unobs_focal) + " held at the given")
        log.info("%s", text)
        notes.append(text)
        run, more, free, run_notes = _attempt(index, detections.skeleton, start, bones, params, sync,
                                              free & ~(retry | unobs_focal), timings, step)
        rounds += more
        std = run.ba.gauge_free_std()
        unobs_pose, unobs_focal = _unobservable(std, run.ba, run.rig, free, params)
    notes.extend(run_notes)
    rig, ba, problem, held_out, groups = run.rig, run.ba, run.problem, run.held_out, run.groups
    converged, offsets = run.converged, run.offsets
    if run.wandered:
        text = ("the association moved by more than focal_tolerance every round"
                + (f", after {params.restarts} restart(s) too" if params.restarts else "")
                + ": the refined calibration may be wrong (check how far each camera moved; a longer recording helps)")
        _warn(notes, text)
    # Still free with its pose unobservable (split off the rig, or left so by the second attempt):
    # its focal length is held with its pose.
    with_pose = free & unobs_pose & ~unobs_focal
    unobs_focal |= with_pose
    moved = np.array([e.focal_px / s.focal_px - 1.0 for e, s in zip(rig, start)])
    consistent, d2, bound = _consistent_focal(moved, std, free & ~unobs_focal, params)
    if unobs_pose.any() or unobs_focal.any() or consistent.any():
        for c in np.flatnonzero(unobs_pose):
            if std["component"][c] > 0:  # split off: its pose relative to the rig is unobservable
                text = (f"{start.names[c]}: shares no person-frame with {_names(start, std['component'] == 0)} in "
                        "the adjustment (the association split the rig): its pose relative to them is unobservable: "
                        "held at its start")
                _warn(notes, text)
                continue
            # A WARNING: the rig is then a mix of refined cameras and this one as given (lab, 100
            # frames, 50 cm off, seed 1: it ended 11 deg off with this as its only sign).
            text = (f"{start.names[c]}: pose unobservable (gauge-free std {std['rotation_deg'][c]:.2f} deg, "
                    f"{100 * std['centre_m'][c]:.1f} cm): held at its start")
            _warn(notes, text)
        for c in np.flatnonzero(unobs_focal & ~with_pose):
            notes.append(f"{start.names[c]}: focal length unobservable (std {100 * std['focal'][c]:.1f} %): held")
        for c in np.flatnonzero(with_pose):
            notes.append(f"{start.names[c]}: focal length held with its pose")
        if consistent.any():
            notes.append("focal lengths held at the given: their refined values ("
                         + ", ".join(f"{start.names[c]} {100 * moved[c]:+.2f} %" for c in np.flatnonzero(consistent))
                         + f") are {d2:.1f} from it in the adjustment's covariance (squared Mahalanobis distance), "
                         f"within the chi-square bound {bound:.1f} (focal_hold_level {params.focal_hold_level:g}): "
                         "the data do not contradict the given focal lengths")
        hold |= unobs_pose
        free &= ~(unobs_focal | consistent)
        reset = Rig(s if (unobs_pose[c] or unobs_focal[c])
                    else replace(rig[c], K=s.K) if consistent[c] else rig[c] for c, s in enumerate(start))
        t1 = clock()
        step("final adjustment")
        ba = bundle_adjust(problem, reset, start, bones, params, free_focal=free, hold_pose=hold,
                           joint_scale=run.joint_scale)
        timings["bundle"] += clock() - t1
        rig = ba.rig
        _hold_runaway(ba, free, start, notes)
        std = ba.gauge_free_std()  # of the cameras as they are now adjusted
    still = lost_cameras(index, groups, params)
    if still.any():
        share = grouped_share(index, groups)
        for c in np.flatnonzero(still):
            text = (f"{start.names[c]}: the association grouped only {100 * share[c]:.0f} % of its tracked poses "
                    f"(median camera {100 * float(np.nanmedian(share)):.0f} %): its calibration rests on few "
                    "matches, which may be wrong")
            _warn(notes, text)
    if sync:  # to a fraction of a frame, under the final rig and association
        t1 = clock()
        step("sub-frame time offsets")
        fine, _ = refine_offsets(index, groups, rig, offsets, params)
        if not np.array_equal(np.rint(fine), np.rint(offsets)):
            log.info("time offsets moved by whole frames after the last round: %s -> %s", np.rint(offsets).tolist(),
                     np.rint(fine).tolist())
        offsets = fine
        timings["sync"] += clock() - t1
    elif params.step_check_frames > 0:
        t1 = clock()
        step("out-of-step check")
        _check_in_step(index, groups, rig, offsets, start, params, notes, len(problem))
        timings["step_check"] = clock() - t1
    # The "no worse" rule, on the frames between those the bundle adjustment used.
    step("held-out check")
    rows = held_out if held_out.any() else np.ones(len(problem), dtype=bool)
    before, before_c = reprojection_by_camera(start, problem.obs_px[rows], problem.obs_conf[rows])
    after, after_c = reprojection_by_camera(rig, problem.obs_px[rows], problem.obs_conf[rows])
    improved = bool(after < (1.0 - params.min_improvement) * before)
    final_offsets = offsets if sync else np.array([c.time_offset_frames for c in start], dtype=float)
    if improved:
        for c in np.flatnonzero(free):
            moved = rig[c].focal_px / start[c].focal_px - 1.0
            if abs(moved) > params.prior_focal:  # beyond the prior's sigma: rarely a camera, often a wrong match
                text = (f"{start.names[c]}: its focal length moved by {100 * moved:+.0f} % from the given, more than "
                        f"prior_focal ({100 * params.prior_focal:.0f} %): the association may be wrong; with a "
                        "trusted focal length, fix the intrinsics")
                _warn(notes, text)
        out_rig = Rig(Camera(c.name, c.K, c.R, c.t, c.dist, c.size, c.fisheye, float(o))
                      for c, o in zip(rig, final_offsets))
    else:
        log.warning("self-calibration did not lower the reprojection error of the associated poses "
                    "(%.2f px -> %.2f px): the input calibration is kept", before, after)
        notes.append(f"the refined calibration did not lower the reprojection error ({before:.2f} -> {after:.2f} px): "
                     "input kept")
        out_rig = Rig(Camera(c.name, c.K, c.R, c.t, c.dist, c.size, c.fisheye, float(o))
                      for c, o in zip(start, final_offsets)) if sync else start
    used = problem.use
    obs_by_cam = (problem.obs_conf[used] > 0).any(axis=1)  # (n_used, C)
    reports = []
    for c, (s, e) in enumerate(zip(start, rig)):
        held = tuple(n for n, flag in (("pose", hold[c]), ("focal", not free[c] and not fix_intrinsics)) if flag)
        reports.append(CameraReport(
            s.name, rotation_angle_deg(e.R, s.R), 100.0 * float(np.linalg.norm(e.center - s.center)),
            100.0 * (e.focal_px / s.focal_px - 1.0), float(before_c[c]), float(after_c[c]),
            int(obs_by_cam[:, c].sum()), int(np.unique(problem.group[used][obs_by_cam[:, c]]).size),
            float(final_offsets[c]), held, float(std["rotation_deg"][c]), float(std["centre_m"][c]),
            float(std["focal"][c])))
    timings["total"] = clock() - t0
    result = SelfCalResult(out_rig, final_offsets, tuple(reports), "refined" if improved else "not_improved",
                           not improved, before, after, rounds, converged, int(used.sum()),
                           int(np.unique(problem.group[used]).size),
                           tuple(dict.fromkeys(notes)), timings)
    log.info("self-calibration %s in %.1f s: held-out reprojection %.2f -> %.2f px", result.status,
             timings["total"], before, after)
    return result


@dataclass
class _Run:
    """The state the rounds of :func:`_rounds` end in."""

    rig: Rig
    ba: BundleResult
    problem: BundleProblem
    held_out: np.ndarray
    groups: list
    converged: bool
    near: bool  # some round's association came within focal_tolerance of the previous round's
    rounds: int
    focal_on: bool
    offsets: np.ndarray
    joint_scale: np.ndarray | None  # each joint type's noise scale, from the last adjustment (none: unsettled)

    @property
    def wandered(self) -> bool:
        """Unsettled at ``max_rounds``, and never within ``focal_tolerance`` of the previous round."""
        return not (self.converged or self.near)


def _attempt(index: TrackletIndex, skeleton: Skeleton, start: Rig, bones: np.ndarray, params: SelfCalParams,
             sync: bool, free: np.ndarray, timings: dict, step: Callable[[str], None]
             ) -> tuple[_Run, int, np.ndarray, list[str]]:
    """The rounds from the given rig (:func:`_rounds`), and again from the refined rig while they
    wander (``restarts``), with the focal lengths ``free`` may join.

    Returns the last run, the rounds of them all, the focal lengths free in its last adjustment
    (none when the association never settled enough for them to join) and its notes.
    """
    notes: list[str] = []
    given, free = free.copy(), free.copy()
    run = _rounds(index, skeleton, start, start, bones, params, sync, free, notes, timings, step)
    rounds = run.rounds
    for _ in range(params.restarts):
        if not run.wandered:
            break
        # Still moving after max_rounds, by more than focal_tolerance every round: from 100 frames of
        # the lab 50 cm to 2 m off, 4 of the 5 runs that ended so were tens of degrees off (their
        # first round matched several cameras to the wrong people), and the rounds run again from
        # the refined rig, its floor and essential matrices refitted, bring 2 of them back
        # (BENCHMARKS, "A restart"). The priors stay at the given rig.
        text = (f"the association did not settle within max_rounds = {params.max_rounds}, moving by more than "
                f"focal_tolerance ({100 * params.focal_tolerance:.0f} %) every round: the rounds were run again "
                "from the refined rig")
        log.info("%s", text)
        notes.append(text)
        free = given.copy()
        run = _rounds(index, skeleton, start, run.rig, bones, params, sync, free, notes, timings, step)
        rounds += run.rounds
    if free.any() and not run.focal_on:  # (an association back to an earlier one lets them join: _rounds)
        notes.append(f"the association did not settle within max_rounds = {params.max_rounds}: focal lengths "
                     "not refined (held)")
        free[:] = False
    return run, rounds, free, notes


def _rounds(index: TrackletIndex, skeleton: Skeleton, start: Rig, init: Rig, bones: np.ndarray, params: SelfCalParams,
            sync: bool, free: np.ndarray, notes: list[str], timings: dict, step: Callable[[str], None]) -> _Run:
    """Association and bundle adjustment in turn (steps 2-5 of the module's docstring), from the rig
    ``init`` with the priors at ``start``, until the association settles or ``max_rounds``. ``free``
    (cameras whose focal length may join), ``notes`` and ``timings`` are updated in place; ``step``
    is told each step as it starts (:func:`calibrate`'s ``on_step``)."""
    clock = time.perf_counter
    C = len(start)
    hold = np.zeros(C, dtype=bool)
    offsets = np.array([c.time_offset_frames for c in start], dtype=float)
    rig, prev, ba, converged, rounds = init, None, None, False, 0
    problem, held_out = None, None
    near = False  # some round's association within focal_tolerance of the previous round's
    # The focal lengths join once the association agrees with the extrinsics: estimated from a
    # wrong association they run away along the focal-distance ambiguity (the pitch: 50 %).
    focal_on = False
    groups: list[list[int]] = []
    warm: dict = {}  # the joints of the person-frames adjusted so far (_adjust)
    flips: dict = {}  # the views' left/right limb groups exchanged so far (_adjust)
    # Each joint type's noise scale, measured on the last adjustment (_adjust) and used once the
    # association has nearly settled: before, the residuals hold the rig's error as much as the
    # detector's (lab, 100 frames, 50 cm off, seed 1: used from the second round, the restart
    # ended 9.4 deg off instead of 0.1).
    scale = None
    seen: set = set()  # the associations of the rounds since the focal lengths joined (or since the start)
    resected: set = set()  # cameras placed again by resection (once each)
    for r in range(params.max_rounds + 1):
        t1 = clock()
        if sync and r == 0:  # the tracklet scores, under the rig the rounds start from
            est, _ = estimate_offsets(index, rig, params)
            lost = [start.names[c] for c in np.flatnonzero(~np.isfinite(est))]
            if lost:
                notes.append(f"no time offset found for {', '.join(lost)} (no person moving in view of it and "
                             "another camera): 0 assumed")
            offsets = np.where(np.isfinite(est), est, 0.0)
            timings["sync"] = timings.get("sync", 0.0) + clock() - t1
        elif sync:  # the reprojection error under the refined rig, with the last association
            step(f"round {r + 1}: time offsets")
            offsets, _ = refine_offsets(index, groups, rig, offsets, params, subframe=False)
            timings["sync"] = timings.get("sync", 0.0) + clock() - t1
        d = np.rint(offsets).astype(np.int64)
        t1 = clock()
        step(f"round {r + 1}: associate")
        costs = tracklet_costs(index, rig, d, params)
        if r == 0:
            first, bounds = _first_round_costs(index, rig, d, costs, skeleton, params)
            groups, _ = cluster_tracklets(index, first, d, params, bounds)
        else:
            groups, _ = cluster_tracklets(index, costs, d, params)
        timings["match"] = timings.get("match", 0.0) + clock() - t1
        if not groups:
            if ba is None:
                raise InputError("nothing could be associated: no person followed in one camera matched one in "
                                 "another (check that the cameras overlap and the calibration is roughly right)")
            break
        state = frozenset(frozenset(g) for g in groups)
        close = prev is not None and _agree(groups, prev, params.focal_tolerance)
        if not close and prev is not None and state in seen and free.any() and not focal_on:
            # Back to an earlier round's grouping, never within focal_tolerance of the last: a few
            # tracklets go back and forth between two person-tracks (the lab's criterion 2 under a
            # noise draw: about 6 of 144, 13 % of the pairs, the focal lengths then held 3 % off). The
            # focal lengths join on the pairs of tracklets that both groupings put together.
            common = _common(groups, prev, index)
            text = (f"the association alternated between groupings ({100 * _change(groups, prev):.0f} % of the "
                    f"tracklet pairs differ; focal_tolerance {100 * params.focal_tolerance:.0f} %): the focal "
                    f"lengths joined on the tracklets both put together ({sum(map(len, common))} of "
                    f"{len({k for g in groups + prev for k in g})})")
            log.info("%s", text)
            notes.append(text)
            groups, close = common, True
        near |= close
        if close and free.any() and not focal_on:
            focal_on = True  # the association has nearly settled: the focal lengths join
            seen = set()
            # ... in an adjustment started cold: from the joints of one with the focal lengths held,
            # LM can fail to take a first step (lab criterion 2, seed 3, 1200 person-frames: 0
            # iterations, the focal lengths left 3 % off).
            warm.clear()
        elif prev is not None and rounds >= params.min_rounds and (
                _agree(groups, prev, params.association_tolerance) or state in seen):
            converged = True  # settled, or back to an association of an earlier round (a tracklet or two flipping)
            break
        elif r == params.max_rounds:
            break
        seen.add(state)
        prev = groups
        rounds += 1
        t1 = clock()
        step(f"round {r + 1}: adjust")
        ba, problem, held_out, groups, scale = _adjust(index, groups, d, rig, start, bones,
                                                       replace(params, kernel=params.first_kernel) if r == 0 else params,
                                                       free & focal_on, hold, f"round {r + 1}", warm, skeleton, flips,
                                                       scale if near else None)
        timings["bundle"] = timings.get("bundle", 0.0) + clock() - t1
        rig = ba.rig
        _hold_runaway(ba, free, start, notes)
        if r + 1 < params.max_rounds:  # a round is left to associate a camera placed again
            t1 = clock()
            rig, found = _place_lost(index, groups, d, rig, start, params, ba.components, resected, notes)
            timings["resect"] = timings.get("resect", 0.0) + clock() - t1
            if found:  # the association starts afresh under the new rig
                prev, seen = None, set()
    return _Run(rig, ba, problem, held_out, groups, converged, near, rounds, focal_on, offsets,
                scale if near else None)


def _first_round_costs(index: TrackletIndex, rig: Rig, offsets: np.ndarray, costs: PairCosts, skeleton: Skeleton,
                       params: SelfCalParams) -> tuple[PairCosts, tuple[float, float]]:
    """The first round's tracklet costs, which do not trust the starting extrinsics, and the bounds of
    their clustering thresholds.

    ``first_round = "ground"``: per camera pair, the feet's transfer under a ground homography
    (:func:`.ground.ground_costs`, its candidates from the given rig's ray costs ``costs`` and its
    floor homographies) and
    the epipolar distance under an essential matrix fitted to the likely matches of those transfer
    costs, both as shares of the pose size; a tracklet pair's cost is the larger of the transfer
    and ``k`` times the epipolar distance, ``k`` the ratio of their medians over the likely matches
    of all camera pairs (4-5 on the pitch: a stride lifts the feet off the plane by more than the
    detector's noise moves a joint off its epipolar line). Both cues must hold: a wrong pair whose
    feet happen to transfer well lies off the epipolar lines with its head, and two people on one
    epipolar line stand apart on the ground. A camera with no ground homography at all (no feet
    seen together with any other camera) keeps epipolar distances alone to the others.
    ``first_round = "epipolar"``: epipolar distances (px) everywhere, under essential matrices
    fitted to the likely matches of ``costs``.
    """
    rng = np.random.default_rng(0)
    if params.first_round == "epipolar":
        epi, _ = epipolar_costs(index, rig, offsets, costs, params, rng)
        return epi, (params.tau_min_px, params.tau_max_px)
    ground, quality = ground_costs(index, rig, offsets, costs, skeleton, params, rng)
    C = len(rig)
    with_ground = {p for p, q in quality.items() if q > 0.0}
    if with_ground:
        epi, _ = epipolar_costs(index, rig, offsets, ground, params, rng, camera_pairs=with_ground, per_size=True)
        K = max(len(index.tracklets), 1)
        _, gi, ei = np.intersect1d(ground.a * K + ground.b, epi.a * K + epi.b, return_indices=True)
        likely = distinctive_pairs(index, ground, offsets, params.match_ratio)[gi]
    if not with_ground or not likely.any():
        log.info("first round: no camera pair sees enough feet together for a ground homography: epipolar costs")
        epi, _ = epipolar_costs(index, rig, offsets, costs, params, rng)
        return epi, (params.tau_min_px, params.tau_max_px)
    k = float(np.median(ground.cost[gi][likely])) / max(float(np.median(epi.cost[ei][likely])), 1e-12)
    parts = [PairCosts(ground.a[gi], ground.b[gi], np.maximum(ground.cost[gi], k * epi.cost[ei]),
                       np.minimum(ground.count[gi], epi.count[ei]))]
    covered = {c for p in with_ground for c in p}
    alone = {(a, b) for a in range(C) for b in range(a + 1, C) if a not in covered or b not in covered}
    if alone:
        log.info("first round: %s see no feet together with any other camera: epipolar costs alone there",
                 ", ".join(rig.names[c] for c in range(C) if c not in covered))
        rest, _ = epipolar_costs(index, rig, offsets, costs, params, rng, camera_pairs=alone, per_size=True)
        parts.append(PairCosts(rest.a, rest.b, k * rest.cost, rest.count))
    log.debug("first round: ground and epipolar costs of %d tracklet pairs, epipolar weight %.2f", len(gi), k)
    both = PairCosts(*(np.concatenate([getattr(x, f) for x in parts]) for f in ("a", "b", "cost", "count")))
    return both, (params.tau_min_share, params.tau_max_share)


def _adjust(index: TrackletIndex, groups: list[list[int]], offsets: np.ndarray, rig: Rig, start: Rig, bones: np.ndarray,
            params: SelfCalParams, free_focal: np.ndarray, hold: np.ndarray, label: str, warm: dict,
            skeleton: Skeleton, flips: dict, joint_scale: np.ndarray | None):
    """One bundle adjustment of the person-tracks ``groups`` on ``ba_person_frames``, and
    again without the views the refined rig cannot explain (:func:`_misfits`: wrong matches).

    ``warm`` maps a person-frame's views (the bytes of its row of pose indices) to its joints in
    the last adjustment that had it: those start there instead of triangulated afresh (the
    rounds after the first mostly adjust the same person-frames again). Updated in place.
    ``flips`` maps a view (camera, pose index) to the left/right limb groups exchanged in it, as a
    row of ``skeleton.limb_orientations()``: the adjustment's views are taken so, and the views
    whose limb groups fit its joints better exchanged (:func:`.bundle.limb_swaps`) are added for
    the next adjustment. Updated in place. ``joint_scale`` scales each joint type's sigmas in both
    adjustments (an earlier adjustment's :func:`.bundle.joint_noise_scale`; none: 1).

    Returns ``(BundleResult, BundleProblem, held-out rows, groups, joint scale)``, the groups
    without the misfits and the joint scale measured on the first adjustment here (None with
    ``joint_noise_range`` 1).
    """
    C = len(rig)
    perms = skeleton.limb_orientations()

    def run(groups):
        problem, views, held_out = person_frames(index, groups, offsets, C, params.ba_person_frames)
        _exchange_views(problem, views, flips, perms)
        used = views[problem.use]
        J = problem.obs_px.shape[1]
        init = np.stack([warm.get(v.tobytes(), np.full((J, 3), np.nan)) for v in used]) if len(used) else None
        ba = bundle_adjust(problem, rig, start, bones, params, free_focal=free_focal, hold_pose=hold,
                           init_points=init, joint_scale=joint_scale)
        return problem, used, held_out, ba

    problem, used, held_out, ba = run(groups)
    measured = None  # the option off (joint_noise_range 1): nothing to measure, no copies of the rows
    if params.joint_noise_range > 1:
        rows = np.flatnonzero(problem.use)
        measured = joint_noise_scale(problem.obs_px[rows], problem.obs_conf[rows], ba.points_m, ba.rig, params)
        log.debug("%s: joint noise scales %s", label, np.round(measured, 2).tolist())
    if params.swap_ratio > 0:
        _find_swaps(problem, used, ba, skeleton, flips, perms, params, label)
    wrong = _misfits(problem, ba.rig, params)
    if wrong:
        log.info("%s: %d views of %d person-tracks do not fit the refined rig: left out", label, len(wrong),
                 len(groups))
        groups = _without(groups, index, wrong)
        problem, used, held_out, ba = run(groups)
    warm.update((v.tobytes(), X) for v, X in zip(used, ba.points_m))
    log.info("%s: %d person-tracks, %d person-frames; bundle error %.4g -> %.4g", label, len(groups),
             int(problem.use.sum()), ba.initial_error, ba.final_error)
    return ba, problem, held_out, groups, measured


def _exchange_views(problem: BundleProblem, views: np.ndarray, flips: dict, perms: np.ndarray) -> None:
    """Exchange, in ``problem`` (in place), the limb groups ``flips`` holds for its views ((n, C)
    pose rows, -1 where unseen): row ``flips[(c, pose)]`` of ``perms``."""
    if not flips:
        return
    for c in range(views.shape[1]):
        for r in np.flatnonzero(views[:, c] >= 0).tolist():
            v = flips.get((c, int(views[r, c])), 0)
            if v:
                _exchange(problem, r, c, perms[v])


def _exchange(problem: BundleProblem, row: int, camera: int, perm: np.ndarray) -> None:
    """Camera ``camera``'s view of row ``row`` of ``problem`` with its joints permuted by ``perm``, in place."""
    problem.obs_px[row, :, camera] = problem.obs_px[row, perm, camera]
    problem.obs_conf[row, :, camera] = problem.obs_conf[row, perm, camera]


def _find_swaps(problem: BundleProblem, used: np.ndarray, ba: BundleResult, skeleton: Skeleton, flips: dict,
                perms: np.ndarray, params: SelfCalParams, label: str) -> None:
    """The used views whose limb groups fit the adjustment ``ba`` better exchanged
    (:func:`.bundle.limb_swaps`): recorded in ``flips`` and exchanged in ``problem``, in place.
    A left/right swap the detector made pulls the cameras with every joint it moves (Huber's
    kernel weighs a gross error linearly); the adjustment's joints, fixed by the other views,
    show which way round the limbs are."""
    rows = np.flatnonzero(problem.use)
    swap = limb_swaps(problem.obs_px[rows], problem.obs_conf[rows], ba.points_m, ba.rig, skeleton.limb_pairs,
                      params.swap_ratio, params.misfit_min_px)
    r, c, g = np.nonzero(swap)
    for i, cam, bit in zip(r.tolist(), c.tolist(), g.tolist()):
        key = (cam, int(used[i, cam]))
        flips[key] = flips.get(key, 0) ^ (1 << bit)
        _exchange(problem, rows[i], cam, perms[1 << bit])
    if len(r):
        log.info("%s: %d limb groups of %d views exchanged (left/right swaps)", label, len(r),
                 len({(i, cam) for i, cam in zip(r.tolist(), c.tolist())}))


def _unobservable(std: dict, ba: BundleResult, rig: Rig, free: np.ndarray,
                  params: SelfCalParams) -> tuple[np.ndarray, np.ndarray]:
    """(C,) bool each: the poses and the free focal lengths whose gauge-free standard deviations
    (``std``, of the adjustment ``ba``) exceed the bounds of ``params``."""
    centre_bound = params.max_centre_std * _distance_to_people(ba.points_m, rig)
    pose = (std["rotation_deg"] > params.max_rotation_std_deg) | ~(std["centre_m"] <= centre_bound)
    return pose, free & (np.nan_to_num(std["focal"], nan=0.0) > params.max_focal_std)


def _consistent_focal(moved: np.ndarray, std: dict, free: np.ndarray,
                      params: SelfCalParams) -> tuple[np.ndarray, float, float]:
    """The free focal lengths to hold at the given: all of them when their refined values are no
    further from it than the data's own uncertainty says chance takes them, none otherwise.

    ``moved`` (C,) relative moves from the given, ``std`` the adjustment's :func:`.bundle.gauge_free_std`,
    ``free`` the focal lengths to test (those of the rig's component with a covariance). The
    statistic is the squared Mahalanobis distance of the moves under ``std["focal_cov"]``, chi-square
    with one degree of freedom per focal length if the given ones are right; they are held when it
    is within the quantile ``params.focal_hold_level`` (0: never).

    Returns ``(hold (C,) bool, distance, bound)`` (NaN, NaN when nothing was tested).
    """
    hold = np.zeros(len(moved), dtype=bool)
    cams = np.flatnonzero(free & np.isfinite(np.diag(std["focal_cov"])))
    if params.focal_hold_level == 0 or len(cams) == 0:
        return hold, math.nan, math.nan
    cov = std["focal_cov"][np.ix_(cams, cams)]
    d2 = float(moved[cams] @ np.linalg.pinv(cov, hermitian=True) @ moved[cams])
    bound = float(chi2.ppf(params.focal_hold_level, len(cams)))
    log.info("focal lengths: refined %s %% from the given, squared Mahalanobis distance %.1f, chi-square bound %.1f",
             np.round(100 * moved[cams], 2).tolist(), d2, bound)
    hold[cams] = d2 <= bound
    return hold, d2, bound


def _hold_runaway(ba, free: np.ndarray, start: Rig, notes: list[str]) -> None:
    """Cameras whose focal length the adjustment ``ba`` had to hold (it went through zero) stay
    held from now on (``free`` updated in place), with a note."""
    for c in np.flatnonzero(ba.focal_held & free):
        notes.append(f"{start.names[c]}: its focal length went through zero in the adjustment (a wrong "
                     "association, or a start far off): held at its start")
        free[c] = False


def _place_lost(index: TrackletIndex, groups: list[list[int]], offsets: np.ndarray, rig: Rig, start: Rig,
                params: SelfCalParams, components: np.ndarray, done: set, notes: list[str]) -> tuple[Rig, bool]:
    """Cameras the association lost (:func:`.resection.lost_cameras`) or split off the rig (outside
    the last adjustment's main component, ``components`` > 0: no person-frame shared with the rig,
    so nothing fixed their pose relative to it), each placed again once by
    :func:`.resection.resect_camera` (K as at the start; a split-off camera from the people the
    main component's cameras see, those not lost themselves), with a note. Returns the rig and
    whether any camera moved. (A camera resection cannot place may still be found by the next
    round's association; :func:`calibrate` warns about those still lost or split off at the end.)"""
    lost_now = lost_cameras(index, groups, params)
    components = np.asarray(components)
    # Split-off cameras are placed from the people of the main component's cameras that are not
    # lost themselves, two at least (lab, 100 frames, 2 m off, seed 4: a main component of two
    # cameras, one with 8 % of its poses grouped, placed the other three 74 deg off).
    main = (components == 0) & ~lost_now
    split = (components > 0) & (main.sum() >= 2)
    lost = [c for c in np.flatnonzero(lost_now | split).tolist() if c not in done]
    if not lost:
        return rig, False
    share = grouped_share(index, groups)
    median = float(np.nanmedian(share))
    cams, found = list(rig), False
    for c in lost:
        done.add(c)
        if split[c]:
            cam, score, now = resect_camera(index, groups, offsets, rig, start[c], c, params, reference=main)
            what = (f"{rig.names[c]}: shares no person-frame with {_names(rig, components == 0)} "
                    "(the association split the rig)")
            source = f"the people {_names(rig, main)} see"
        else:
            cam, score, now = resect_camera(index, groups, offsets, rig, start[c], c, params)
            what = (f"{rig.names[c]}: the association grouped {100 * share[c]:.0f} % of its tracked poses "
                    f"(median camera {100 * median:.0f} %)")
            source = "the people the other cameras see"
        if cam is None:
            log.info("%s; resection from %s found no better pose", what, source)
            continue
        log.info("%s: placed again by resection (%d of its tracked poses explained, %d before)", what, score, now)
        notes.append(f"{what}: placed again by resection from {source} "
                     f"({score:.0f} of its tracked poses explained, {now:.0f} before)")
        cams[c], found = cam, True
    return Rig(cams), found


def _check_in_step(index: TrackletIndex, groups: list[list[int]], rig: Rig, offsets: np.ndarray, start: Rig,
                   params: SelfCalParams, notes: list[str], person_frames: int) -> None:
    """Without ``sync``: a WARNING (and a note) when cameras look out of step with the time offsets
    the calibration gives (none: in step).

    Each camera's whole offset within ``step_check_frames`` of the given one is scored by its
    reprojection error against the others' people under the refined rig, its pose refitted at each
    (:func:`.sync_refine.refine_offsets`, one sweep, whole frames), on about twice
    ``ba_person_frames`` of the ``person_frames`` (every k-th frame). Cameras out of step by a frame
    or more fit best elsewhere; the calibration refined with them in step has absorbed part of it.
    Against others that are out of step themselves a camera may fit best elsewhere too: the warning
    says that the rig is out of step, not by how much each camera is (``sync`` finds that).
    """
    step = max(1, math.ceil(person_frames / (2 * params.ba_person_frames)))
    found, _ = refine_offsets(index, groups, rig, offsets, replace(params, max_offset_frames=params.step_check_frames),
                              subframe=False, max_sweeps=1, frame_step=step)
    off = np.flatnonzero(np.isfinite(found) & (np.rint(found) != np.rint(offsets)))
    if off.size:
        _warn(notes, "the cameras look out of step: taken one at a time against the others as given, "
              + ", ".join(f"{start.names[c]} {np.rint(found[c] - offsets[c]):+.0f}" for c in off)
              + f" frame(s) from the given time offsets fit their people best (searched within "
              f"{params.step_check_frames} frames; with several cameras out of step these are not their offsets); "
              "this calibration took the given offsets and is the worse for it: rerun with --sync, which finds them")


def _warn(notes: list[str], text: str) -> None:
    """``text`` logged as a WARNING and added to the report's ``notes``."""
    log.warning("%s", text)
    notes.append(text)


def _names(rig: Rig, which: np.ndarray) -> str:
    """The names of the cameras ``which`` ((C,) bool), comma-separated."""
    return ", ".join(rig.names[c] for c in np.flatnonzero(which))


def _distance_to_people(points: np.ndarray, rig: Rig) -> np.ndarray:
    """(C,) distance of each camera's centre to the centroid of the adjustment's joints ``points``
    (n, J, 3; NaN where not a variable), m (inf when there are none)."""
    X = points.reshape(-1, 3)
    X = X[np.all(np.isfinite(X), axis=1)]
    if not len(X):
        return np.full(len(rig), np.inf)
    return np.linalg.norm(rig.centers - X.mean(axis=0), axis=1)


def _change(a: list[list[int]], b: list[list[int]]) -> float:
    """Share of the pairs of tracklets that two associations put together which only one of them does."""
    def pairs(groups):
        return {(x, y) for g in groups for i, x in enumerate(g) for y in g[i + 1:]}

    pa, pb = pairs(a), pairs(b)
    return len(pa ^ pb) / max(len(pa | pb), 1)


def _common(a: list[list[int]], b: list[list[int]], index: TrackletIndex) -> list[list[int]]:
    """The tracklets that two associations put together: each group of ``a`` split by the groups
    of ``b`` (the parts seen by one camera only go)."""
    where = {k: i for i, g in enumerate(b) for k in g}
    out = []
    for g in a:
        parts: dict[int, list[int]] = {}
        for k in g:
            if k in where:
                parts.setdefault(where[k], []).append(k)
        out.extend(p for p in parts.values() if len({int(index.camera[k]) for k in p}) >= 2)
    return out


def _agree(a: list[list[int]], b: list[list[int]], tolerance: float) -> bool:
    """Two associations agree when the pairs of tracklets they put together differ by at most
    ``tolerance`` of the pairs (a tracklet or two that flip between rounds do not keep it going)."""
    return _change(a, b) <= tolerance


def _misfits(problem: BundleProblem, rig: Rig, params: SelfCalParams) -> list[tuple[int, int]]:
    """(group, camera) pairs whose views do not fit ``rig``: the median reprojection error of the
    group's joints seen by that camera (used rows) exceeds ``misfit_factor`` times the median over
    all views and ``misfit_min_px``. A wrong tracklet in a group shows in its own camera only."""
    rows = problem.use
    X, w = triangulate_problem(rig, problem.obs_px[rows], problem.obs_conf[rows])
    uv, _ = project(rig, X)
    err = np.linalg.norm(uv - problem.obs_px[rows], axis=-1)  # (n, J, C)
    ok = (problem.obs_conf[rows] > 0) & np.isfinite(err)
    if not ok.any():
        return []
    n, J, C = err.shape
    group = np.broadcast_to(problem.group[rows][:, None, None], err.shape)[ok]
    cam = np.broadcast_to(np.arange(C)[None, None, :], err.shape)[ok]
    e = err[ok]
    gate = max(params.misfit_factor * float(np.median(e)), params.misfit_min_px)
    key = group * C + cam
    order = np.lexsort((e, key))
    k, v = key[order], e[order]
    uniq, starts, counts = np.unique(k, return_index=True, return_counts=True)
    med = 0.5 * (v[starts + (counts - 1) // 2] + v[starts + counts // 2])
    return [(int(u // C), int(u % C)) for u in uniq[med > gate]]


def _without(groups: list[list[int]], index: TrackletIndex, misfits: list[tuple[int, int]]) -> list[list[int]]:
    """The groups without the tracklets of their misfitting cameras (a group left with one camera goes)."""
    drop = set(misfits)
    out = []
    for g, members in enumerate(groups):
        kept = [k for k in members if (g, int(index.camera[k])) not in drop]
        if len({int(index.camera[k]) for k in kept}) >= 2:
            out.append(kept)
    return out
