"""Parameters of the factor-graph refinement (the solver's; where it runs is
:class:`skeletrack.execution.PoolParams`)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from .._compat import warn_moved
from ..factors import FactorNoise

__all__ = ["RefinementParams", "LAMBDA_UPPER_BOUND"]

# GTSAM's LevenbergMarquardtParams lambdaUpperBound default: LM gives up on a step beyond it.
LAMBDA_UPPER_BOUND = 1e5


@dataclass(frozen=True)
class RefinementParams:
    """Parameters of the factor-graph refinement.

    Attributes
    ----------
    enabled : bool
        Refine every track (off: the plain triangulation, filtered by the tracker).
    noise : FactorNoise
        Noise and robust kernel of every factor family (:class:`skeletrack.factors.FactorNoise`).
    smoothness : bool
        Add the constant-velocity factors.
    bones : bool
        Add the constant-bone-length factors.
    symmetric_bones : bool
        Give a left bone and its right twin one length (their mean).
    reestimate_bones : bool
        Measure the bones on a first solve without bone factors (reprojection and smoothness
        only), then solve with them. Off: the bones are measured on the initial triangulation,
        whose noise makes them longer (by about 3 mm per bone, 11 mm on the toes, on the ``lab``
        preset), and a single solve follows.
    max_iterations : int
        Levenberg-Marquardt iterations per solve.
    first_pass_iterations : int
        Iterations of that first solve: it only has to smooth the joints enough to measure the
        bones (more changed nothing measurable on the synthetic presets).
    adaptive_smoothness : bool
        After the first solve, set the smoothness factors' acceleration sigma of the second solve to
        the track's own mean joint acceleration measured on the first solve, clipped to
        ``[adaptive_min_mps2, adaptive_max_mps2]``: tight for people standing or walking, loose for
        sprints (beyond the paper; needs ``reestimate_bones``, whose two solves it uses). Lower
        MPJPE on noisy input, but a tighter prior: more bias on clean input and accelerations
        shrunk below the truth's (factors/smoothness.md), so off by default.
    adaptive_min_mps2, adaptive_max_mps2 : float
        Bounds of that sigma, m/s^2.
    relative_error_tol, absolute_error_tol : float
        LM stops when an iteration lowers the error by less than this fraction of it, or by less
        than this absolute amount (GTSAM's relative and absolute decrease tolerances).
    lambda_floor : float
        LM's first damping and the lowest it goes (GTSAM's ``lambdaInitial`` and
        ``lambdaLowerBound``; 0: GTSAM's own, 1e-5 and 0); below 1e5, GTSAM's upper bound. The
        whitened normal equations' diagonal is about 1/sigma^2 = 1,100 per view of a joint (sigma =
        0.03 m), so damping of 0.01 leaves every step nearly a Gauss-Newton one; what it saves is
        LM's climb, after each rejected step, from damping of 1e-6 or less (one linear solve per
        factor of 10) up to the 10-1000 where the step is accepted.
    window_frames : int
        Longest window solved at once, frames; longer tracks are cut into overlapping windows.
    overlap_frames : int
        Frames two consecutive windows share; the result switches window in the middle.
    covariance : bool
        Also compute each joint's 3x3 marginal covariance (costly: several times the solve).
    workers, parallel_min_person_frames : int or None
        Deprecated (removed in 0.2): where the tracks are refined is the execution's business,
        :class:`skeletrack.execution.PoolParams` (``workers``, ``min_person_frames``). Set here, they
        are still honoured, with a DeprecationWarning.
    """

    enabled: bool = True
    noise: FactorNoise = field(default_factory=FactorNoise)
    smoothness: bool = True
    bones: bool = True
    symmetric_bones: bool = False
    reestimate_bones: bool = True
    max_iterations: int = 30
    first_pass_iterations: int = 2
    adaptive_smoothness: bool = False
    adaptive_min_mps2: float = 5.0
    adaptive_max_mps2: float = 40.0
    relative_error_tol: float = 1e-3
    absolute_error_tol: float = 1e-6
    lambda_floor: float = 0.01
    window_frames: int = 300
    overlap_frames: int = 30
    covariance: bool = False
    workers: int | None = field(default=None, metadata={"deprecated": "skeletrack.execution.PoolParams.workers"})
    parallel_min_person_frames: int | None = field(
        default=None, metadata={"deprecated": "skeletrack.execution.PoolParams.min_person_frames"})

    def __post_init__(self) -> None:
        if self.max_iterations < 1 or self.first_pass_iterations < 1:
            raise ValueError("max_iterations and first_pass_iterations must be >= 1")
        if self.window_frames < 3:
            raise ValueError(f"window_frames must be >= 3; got {self.window_frames}")
        if not 0 <= self.overlap_frames < self.window_frames // 2:
            raise ValueError(f"overlap_frames must be in [0, window_frames / 2); got {self.overlap_frames}")
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if "deprecated" in f.metadata and value is not None:
                warn_moved(f"RefinementParams.{f.name}", f.metadata["deprecated"], stacklevel=4)
                if value < 0:
                    raise ValueError(f"{f.name} must be >= 0 (0: automatic); got {value}")
        if not 0 <= self.lambda_floor < LAMBDA_UPPER_BOUND:
            raise ValueError(f"lambda_floor must be in [0, {LAMBDA_UPPER_BOUND:g}) (GTSAM's upper bound on the "
                             f"damping); got {self.lambda_floor}")
        if not 0 < self.adaptive_min_mps2 <= self.adaptive_max_mps2:
            raise ValueError("adaptive_min_mps2 and adaptive_max_mps2 must satisfy 0 < min <= max; got "
                             f"{self.adaptive_min_mps2} and {self.adaptive_max_mps2}")
