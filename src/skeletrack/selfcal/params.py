"""The parameters of self-calibration (one frozen record, validated)."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

__all__ = ["SelfCalParams"]


@dataclass(frozen=True)
class SelfCalParams:
    """Parameters of :func:`skeletrack.selfcal.calibrate`.

    Attributes
    ----------
    min_confidence : float
        Joints of lower detector confidence are ignored.
    min_joints : int
        Poses with fewer such joints are ignored.
    link_gate : float
        Per-camera tracklets: two poses of consecutive frames can be one person when the median
        displacement of their shared joints is below this share of the pose's size (diagonal of
        its bounding box), per frame of gap.
    link_ambiguity : float
        A link is refused (both tracklets end) when its cost exceeds this share of the second
        best candidate's, in its row or its column: crossing people in the image.
    max_gap_frames : int
        A tracklet may skip this many frames without a pose.
    min_tracklet_frames : int
        Shorter tracklets are dropped.
    cost_frame_step : int
        Cross-view costs are sampled on every n-th frame of the first camera's timeline.
    joint_cap_m : float
        Cap on each joint's ray-to-ray distance (Eq. 1) inside a pose cost, metres.
    min_shared_joints : int
        Pose pairs sharing fewer joints give no cost.
    min_overlap_samples : int
        Tracklet pairs with fewer sampled frames in common are not compared.
    epipolar_threshold : float
        RANSAC threshold of the per-camera-pair essential matrices, as a share of the median pose
        size (bounding-box diagonal) in the two cameras: the detector errs by a share of the
        person (1.5 % of a 550 px lab person is 8 px).
    epipolar_min_px : float
        Floor of that threshold, px.
    epipolar_iterations : int
        RANSAC iterations of each essential matrix, at most (OpenCV's default). On the pitch the
        candidate pairs' inlier shares are 0.1-0.5 and RANSAC often stops short of the best model
        (BENCHMARKS, ``benchmarks/selfcal_epipolar.py``).
    first_round : str
        Costs of the first round's matching, which cannot trust the starting extrinsics:
        ``"ground"`` (the feet transferred by a ground-plane homography per camera pair, falling
        back to epipolar distances for camera pairs that see too few feet together) or
        ``"epipolar"`` (essential matrices for every camera pair: the first round before the ground
        costs, kept for comparison).
    ground_threshold : float
        RANSAC threshold of the ground homographies, as a share of the median pose size in the two
        cameras (a foot lifted 0.3 m by a stride is off the plane by more: the median over the
        frames absorbs it).
    ground_passes : int
        Fits of the ground homographies, each on the likely matches of the previous one's costs
        (the first on those of the starting rig's ray-to-ray costs and of its floor homographies).
    ground_support : float
        A ground homography explains a tracklet pair whose feet transfer within this share of the
        pose size in more than half of their shared frames; of a camera pair's candidate
        homographies, the one explaining the most tracklets is kept.
    ground_min_tracklets : int
        A camera pair whose best homography explains fewer tracklets has no ground costs.
    floor_threshold_m : float
        RANSAC threshold of the floor plane fitted to the feet triangulated under the starting rig,
        metres (its homographies seed the ground costs).
    floor_iterations : int
        RANSAC iterations of that plane.
    match_ratio : float
        Ratio test of the tracklet matching: a pair is a candidate when its cost is at most this
        share of every simultaneous alternative's, on both sides.
    tau_factor : float
        Threshold of the tracklet clustering, per camera pair: this times the median cost of its
        candidate pairs (adaptive: costs under a wrong calibration are systematically larger),
        clipped to ``[tau_min_m, tau_max_m]`` for ray-to-ray costs and to
        ``[tau_min_px, tau_max_px]`` for epipolar ones and to ``[tau_min_share, tau_max_share]``
        for the first round's (shares of the pose size).
    tau_min_m, tau_max_m, tau_min_px, tau_max_px, tau_min_share, tau_max_share : float
    max_offset_frames : int
        With ``sync``: the largest time offset searched, frames.
    sync_cost_scale : float
        With ``sync``: scale of the Cauchy cost of the reprojection errors that refine the offsets,
        as a share of the pose's size (bounding-box diagonal): the detector's error is about 1.5 %,
        a frame of walking at 30 fps about 3 %.
    step_check_frames : int
        Without ``sync``, each camera's whole time offset within this many frames of the given one
        is scored under the refined rig (its pose refitted at each); a camera that fits best at
        another gets a WARNING to rerun with ``sync``. 0: no check.
    ba_person_frames : int
        Budget of person-frames (one person seen by >= 2 cameras at one frame) in the bundle
        adjustment; every k-th frame is used, and the frames in between are held out to decide
        whether the refined calibration is better.
    reprojection_sigma_m, reprojection_min_px : float
        Image noise, as in :class:`skeletrack.factors.FactorNoise` (metres across the ray at the
        joint's depth, floor in px), divided by the detector's confidence.
    kernel : str
        Robust kernel of the reprojection factors: ``"huber"`` or one of
        :class:`skeletrack.factors.FactorNoise`'s (at its own default threshold).
    first_kernel : str
        Robust kernel of the first round's adjustment (the later rounds use ``kernel``), with the
        same choices. Its association comes from costs that cannot trust the starting extrinsics
        and holds most of a run's wrong matches, which Huber's kernel pulls on linearly. Tukey's
        there is not the default: over the lab's 100-frame levels (``benchmarks/selfcal.py --only
        6s-lab --curve-frames lab=100,pitch=250 --param first_kernel=tukey``) it recovered 8 deg
        for 8 seeds of 8 (7 with Huber's) but 1 m for 3 and 2 m for 5 (6 each with Huber's).
        With ``restarts`` those losses come back (69 of the 72 runs hold, 68 with Huber's; at 150
        frames 71 against 72) and lab criterion 2 is met at seed 0, but it costs time: an extra
        round and a slower first adjustment on the lab (``--only 7``: calibrate twice as long, as
        long as reconstruct) and minutes on the pitch seeds where it leaves a
        camera for resection (BENCHMARKS, "Resection made fast, and Tukey's first round measured
        as the default").
    swap_ratio : float
        After each adjustment, a view's left/right limb group (arms, legs) is exchanged when that
        lowers the group's reprojection error under the adjusted joints and cameras to below this
        fraction (the paper's tau_flip, Eq. 7, with reprojection errors), and its error exceeds
        ``misfit_min_px`` per joint pair; the next adjustment takes the view so. 0: never.
    joint_noise_range : float
        1 (the default): the same noise model for every joint type. Above 1: after each adjustment,
        each joint type's image noise relative to the others' is measured on its reprojection
        errors (:func:`.bundle.joint_noise_scale`), and once the association has nearly settled
        the adjustments' sigmas are scaled by it, within [1 / this, this] (2 is the setting
        measured). It finds the lab detector's factors (an eye 0.6, a hip 1.3 times the mean) and
        lowers the mean camera errors on the lab, the pitch and Shelf, but not every seed's; not
        the default (BENCHMARKS, "Each joint's noise, measured (option)").
    huber_k : float
        Huber threshold of the reprojection factors, in sigmas.
    bone_sigma_m : float
        Deviation of a bone from its median length over the person-track, metres (0: no bone
        factors).
    prior_rotation_deg, prior_centre_m : float
        The gauge: a weak prior holds every camera near its starting pose with these sigmas;
        what the images do not fix (the similarity of the whole rig) stays at the starting
        rig's mean position, orientation and scale.
    prior_focal : float
        Relative sigma of the prior on each focal length at its starting value. A refined focal
        length further than this from the given one gets a WARNING: from 100 frames of the lab
        (8 deg, 1 m and 2 m off) the runs whose focal lengths moved by 16-55 % were 6-36 deg
        off, while the runs that came right moved them by 4 % at most, on Shelf too.
    focal_hold_level : float
        After the rounds, the refined focal lengths are held at the given ones and the cameras
        adjusted once more when the moves from the given are within what chance explains: their
        squared Mahalanobis distance under the adjustment's gauge-free covariance is below the
        chi-square quantile at this level (one degree of freedom per focal length). Estimating
        focal lengths the data do not move costs the poses their precision along the
        focal-distance valley; given ones that are wrong are moved by far more than chance (lab,
        300 frames, every focal length 3 % off: each by 9-18 of its standard deviations). 0: never
        held so.
    misfit_factor, misfit_min_px : float
        After each bundle adjustment, a camera's views of a person-track whose median reprojection
        error exceeds both this many times the overall median and this many pixels are a wrong
        match: that camera's tracklets leave the person-track and the adjustment is run again.
    min_improvement : float
        The refined calibration replaces the input only if it lowers the held-out median
        reprojection error by at least this share.
    association_tolerance : float
        Association and calibration agree (the rounds stop) when the tracklet pairs put together
        differ from the previous round's by at most this share.
    focal_tolerance : float
        The focal lengths join the adjustment once the association differs from the previous
        round's by at most this share (looser than ``association_tolerance``: with every focal
        length 3 % off and held, the association keeps 7-9 % of its pairs moving between rounds,
        which only the focal lengths settle; from a grossly wrong association, 25-30 % of the
        pairs move, and focal lengths fitted to it run away).
    lost_share : float
        After a round, a camera whose share of tracked poses in a person-track is below this times
        the median camera's has been lost by the association (its few matches likely wrong): it is
        placed again by resection from the people the other cameras see
        (:mod:`.resection`), once, when a round is left to associate it. 0: never.
    resect_gate : float
        A resected pose explains a tracklet whose joints it projects within this share of the
        camera's median pose size of a person-track's (median over their shared frames).
    min_rounds : int
        At least this many rounds (bundle adjustments) even when the association agrees at once:
        an adjustment from a rig degrees off stops at LM's relative tolerance short of the minimum,
        and the next one, started there, goes on (Shelf from 2 deg / 10 cm, K fixed: the first
        round's association held, and one adjustment left the rig 0.2 deg from where two land).
    max_rounds : int
        Association and calibration alternate until the association no longer changes, at most
        this many times.
    restarts : int
        When the association has not settled after ``max_rounds`` and never came within
        ``focal_tolerance`` of the previous round's (it wandered), the rounds are run again from the
        refined rig (the first round's floor, ground homographies and essential matrices refitted
        under it, the priors still at the given rig), at most this many times; still wandering, the
        result is reported as possibly wrong (a WARNING). From 100 frames of the lab 50 cm to 2 m
        off, 4 of the 5 runs that wandered were tens of degrees off, and one restart brought 2 of
        them back (``benchmarks/selfcal.py --only 6s-lab --curve-frames lab=100,pitch=250``). An
        association that came within ``focal_tolerance`` but not within ``association_tolerance``
        (lab criterion 2, seed 0) is not restarted: its rig is right.
    lm_iterations : int
        Levenberg-Marquardt iterations per bundle adjustment, at most.
    lm_relative_tol : float
        It stops when an iteration lowers the error by less than this share.
    max_rotation_std_deg, max_centre_std, max_focal_std : float
        A camera parameter whose gauge-free standard deviation (from the reduced camera system of
        the data factors) exceeds this is unobservable: it is reported and held at its start. A
        pose unobservable with its focal length free is first tried with that focal length held
        at the given (the rounds run again so); a focal length is held with a held pose.
        ``max_centre_std`` is a share of the camera's distance to the people (the centroid of the
        joints the adjustment used): 5 cm in a lab, 40-65 cm for the pitch's cameras 40-65 m away,
        whose well-observed centres have stds of 5-18 cm.
    """

    min_confidence: float = 0.2
    min_joints: int = 6
    link_gate: float = 0.08
    link_ambiguity: float = 0.7
    max_gap_frames: int = 2
    min_tracklet_frames: int = 10
    cost_frame_step: int = 2
    joint_cap_m: float = 3.0
    min_shared_joints: int = 5
    min_overlap_samples: int = 5
    epipolar_threshold: float = 0.015
    epipolar_min_px: float = 1.5
    epipolar_iterations: int = 1000
    first_round: str = "ground"
    ground_threshold: float = 0.03
    ground_passes: int = 2
    ground_support: float = 0.1
    ground_min_tracklets: int = 2
    floor_threshold_m: float = 0.3
    floor_iterations: int = 2000
    match_ratio: float = 0.6
    tau_factor: float = 3.0
    tau_min_m: float = 0.05
    tau_max_m: float = 2.0
    tau_min_px: float = 4.0
    tau_max_px: float = 30.0
    tau_min_share: float = 0.02
    tau_max_share: float = 0.3
    max_offset_frames: int = 15
    sync_cost_scale: float = 0.02
    step_check_frames: int = 2
    ba_person_frames: int = 400
    reprojection_sigma_m: float = 0.02
    reprojection_min_px: float = 1.0
    kernel: str = "huber"
    first_kernel: str = "huber"
    swap_ratio: float = 0.5
    joint_noise_range: float = 1.0
    huber_k: float = 1.345
    bone_sigma_m: float = 0.02
    prior_rotation_deg: float = 10.0
    prior_centre_m: float = 1.0
    prior_focal: float = 0.1
    focal_hold_level: float = 0.99
    misfit_factor: float = 3.0
    misfit_min_px: float = 3.0
    min_improvement: float = 0.01
    association_tolerance: float = 0.05
    focal_tolerance: float = 0.12
    lost_share: float = 0.5
    resect_gate: float = 0.05
    min_rounds: int = 2
    max_rounds: int = 4
    restarts: int = 1
    lm_iterations: int = 50
    lm_relative_tol: float = 1e-3
    max_rotation_std_deg: float = 0.3
    max_centre_std: float = 0.01
    max_focal_std: float = 0.02

    def __post_init__(self) -> None:
        whole = {"min_joints": 1, "max_gap_frames": 0, "min_tracklet_frames": 2, "cost_frame_step": 1,
                 "min_shared_joints": 1, "min_overlap_samples": 1, "max_offset_frames": 0, "ba_person_frames": 10,
                 "step_check_frames": 0,
                 "min_rounds": 1, "max_rounds": 1, "restarts": 0, "lm_iterations": 1, "epipolar_iterations": 1,
                 "ground_passes": 1, "floor_iterations": 1, "ground_min_tracklets": 1}
        for name, low in whole.items():
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < low:
                raise ValueError(f"SelfCalParams.{name} must be a whole number >= {low}; got {v!r}")
        for name in ("kernel", "first_kernel"):
            if getattr(self, name) not in ("huber", "cauchy", "tukey", "geman_mcclure"):
                raise ValueError(f"SelfCalParams.{name} must be huber, cauchy, tukey or geman_mcclure; "
                                 f"got {getattr(self, name)!r}")
        if self.first_round not in ("ground", "epipolar"):
            raise ValueError(f"SelfCalParams.first_round must be ground or epipolar; got {self.first_round!r}")
        for f in fields(self):
            if f.name in whole or f.name in ("kernel", "first_kernel", "first_round"):
                continue
            v = getattr(self, f.name)
            zero_ok = f.name in ("min_confidence", "bone_sigma_m", "lost_share", "swap_ratio", "focal_hold_level")
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                    or v < 0 or (v == 0 and not zero_ok):
                raise ValueError(f"SelfCalParams.{f.name} must be a finite number > 0; got {v!r}")
        for name in ("min_confidence", "link_ambiguity", "match_ratio", "min_improvement", "association_tolerance",
                     "focal_tolerance", "lost_share", "focal_hold_level"):
            if getattr(self, name) >= 1:
                raise ValueError(f"SelfCalParams.{name} must be < 1; got {getattr(self, name)!r}")
        if self.joint_noise_range < 1:
            raise ValueError(f"SelfCalParams.joint_noise_range must be >= 1; got {self.joint_noise_range!r}")
        if self.swap_ratio > 1:
            raise ValueError(f"SelfCalParams.swap_ratio must be in [0, 1]; got {self.swap_ratio!r}")
        if self.min_rounds > self.max_rounds:
            raise ValueError(f"SelfCalParams: min_rounds ({self.min_rounds}) must not exceed max_rounds "
                             f"({self.max_rounds})")
        for unit in ("px", "share", "m"):
            lo, hi = getattr(self, f"tau_min_{unit}"), getattr(self, f"tau_max_{unit}")
            if lo > hi:
                raise ValueError(f"SelfCalParams: tau_min_{unit} ({lo}) must not exceed tau_max_{unit} ({hi})")
