"""2D pose error correction before association (paper 3.2).

**Left/right swaps** (Eq. 7-10). A detector sometimes labels a person's left arm as the right one
(or the legs): the pose then matches the other views badly. For pose p of camera a and each other
camera b, let M(p, b) be the smallest 2D-2D pose cost (Eq. 4 with Eq. 1 joint costs) between p and
the poses of b (Eq. 9), phi(M) = 1 when M < tau_m_match (Eq. 10), and

    L(p) = sum_b phi(M(p, b)) M(p, b) / (sum_b phi(M(p, b)))^2             (Eq. 8)

the average minimum cost, its squared denominator favouring poses that match in many views. A limb
pair (arms, legs) of p is exchanged when L(p with the pair swapped) / L(p) < tau_flip (Eq. 7), both
computed over the same views. Arms and legs are tested independently against the other poses as
detected. After the association, every person's views are made to agree on each limb pair
(the second swap pass, :func:`skeletrack.association.agree_on_limbs`, beyond the paper).

**Split people** are repaired inside the association (its split rule): two poses of one image that
share no joint may join one person when both match a third pose of another view.

**Fused people** are not repaired explicitly (as in the paper): a fused pose either fails to
associate or joins the person owning most of its joints, the rest being rejected as outliers by
the robust pose cost and by RANSAC in triangulation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._compat import deprecated_names
from . import _kernels
from .costs import PoseViews
from .skeleton import Skeleton

__all__ = ["CorrectionParams", "SwapResult", "swap_scores", "correct_swaps", "exchange_flipped", "exchange_limbs"]


@dataclass(frozen=True)
class CorrectionParams:
    """Parameters of the 2D error correction (paper 3.2).

    Attributes
    ----------
    swaps : bool
        Repair left/right limb swaps (Eq. 7-10).
    tau_m_match : float
        The paper's tau_M: a view counts in L(p) when p's best pose cost there is below it, metres
        (paper: 0.2).
    tau_flip : float
        Swap a limb pair when it lowers L(p) to below this fraction (Eq. 7; empirical in the paper).
    swaps_3d : bool
        After association, test every pose's limb pairs again against its person's skeleton
        triangulated from the other views (beyond the paper; see
        :func:`skeletrack.association.limb_consensus`).
    tau_flip_3d : float
        Swap when the limb pair's mean distance to that skeleton (Eq. 2) falls below this fraction.
    consensus_poses : int
        The poses whose pairs make that test's hypotheses: the ones seeing most of the limb pair
        (all of them up to this many). Every pose is still scored against each hypothesis, so the
        test's cost grows linearly with a person's views beyond this number, not with their cube.
    """

    swaps: bool = True
    tau_m_match: float = 0.2
    tau_flip: float = 0.5
    swaps_3d: bool = True
    tau_flip_3d: float = 0.5
    consensus_poses: int = 5

    def __post_init__(self) -> None:
        if self.consensus_poses < 2:
            raise ValueError(f"consensus_poses must be >= 2; got {self.consensus_poses}")
        if not self.tau_m_match > 0:
            raise ValueError(f"tau_m_match must be > 0; got {self.tau_m_match}")
        if not 0 < self.tau_flip <= 1:
            raise ValueError(f"tau_flip must be in (0, 1]; got {self.tau_flip}")
        if not 0 < self.tau_flip_3d <= 1:
            raise ValueError(f"tau_flip_3d must be in (0, 1]; got {self.tau_flip_3d}")


@dataclass(frozen=True)
class SwapResult:
    """Outcome of swap correction for one frame.

    Attributes
    ----------
    views : PoseViews
        The poses with the flipped limb pairs exchanged (a new object; the input is unchanged).
    flipped : (N, G) bool
        Which limb group (``groups``, e.g. arms and legs) of each pose was exchanged.
    groups : tuple of str
    score : (N,) float64
        The smallest L(p) of each pose's limb pairs before correction (Eq. 8, limb joints only;
        inf where no view matches).
    """

    views: PoseViews
    flipped: np.ndarray
    groups: tuple[str, ...]
    score: np.ndarray


def swap_scores(views: PoseViews, skeleton: Skeleton, num_cameras: int,
                tau_m_match: float, cap_m: float | None = None) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """L(p) of every pose's limb pairs as detected and swapped (Eq. 8-10).

    For pose p and camera b, the matching pose q*(p, b) is the one of least 2D-2D pose cost
    (Eq. 9), and the view counts when that cost is below ``tau_m_match`` (Eq. 10). L(p) (Eq. 8)
    then averages, over the counted views, the cost of the limb pair's joints only: the rest of
    the pose is the same either way and would only dilute the comparison (with both pairs swapped,
    the other pair's error would hide this one's).

    ``cap_m`` does not change the scores (they use the plain mean over shared joints); it is the
    association's per-joint cap, so that the pair summary computed here is the one Algorithm 1
    asks for next (:meth:`PoseViews.pair_summary` caches it per cap).

    Returns
    -------
    dict group -> (original, swapped), each (N,) float64, metres (inf where no view counts).
        Compiled: :func:`skeletrack._kernels.swaps.swap_scores`.
    """
    n = len(views)
    groups = skeleton.limb_pairs
    out = {g: (np.full(n, np.inf), np.full(n, np.inf)) for g in groups}
    i, k, mean, _, _, _ = views.pair_summary(cap_m)
    if len(i) == 0:
        return out
    best, best_cost = _kernels.swaps.best_matches(views.cam.astype(np.int64), int(num_cameras), i.astype(np.int64),
                                                   k.astype(np.int64), np.ascontiguousarray(mean))
    for g, pairs in groups.items():
        limb = pairs.ravel().astype(np.int64)
        swap = pairs[:, ::-1].ravel().astype(np.int64)  # each left joint faces the right one and vice versa
        out[g] = _kernels.swaps.swap_scores(views.centers, views.dirs, views.valid, best, best_cost,
                                             float(tau_m_match), limb, swap)
    return out


def exchange_flipped(views: PoseViews, flipped: np.ndarray, skeleton: Skeleton, groups: tuple[str, ...]) -> None:
    """Exchange, in place, the limb groups ``groups[g]`` of the poses where ``flipped[:, g]`` ((N, G) bool)
    (:meth:`PoseViews.exchange_groups`)."""
    views.exchange_groups(flipped, skeleton.limb_pairs, groups)


def exchange_limbs(views: PoseViews, rows: np.ndarray, pairs: np.ndarray) -> None:
    """Exchange the joints of ``pairs`` ((P, 2) left/right indices) in poses ``rows``, in place
    (:meth:`PoseViews.exchange_limbs`)."""
    views.exchange_limbs(rows, pairs)


def correct_swaps(views: PoseViews, skeleton: Skeleton, num_cameras: int,
                  params: CorrectionParams = CorrectionParams(), cap_m: float | None = None) -> SwapResult:
    """Repair left/right limb swaps of one frame's poses (Eq. 7-10).

    Parameters
    ----------
    views : PoseViews
        The frame's poses (not modified).
    skeleton : Skeleton
        Gives the left/right limb groups (:attr:`Skeleton.limb_pairs`).
    num_cameras : int
    params : CorrectionParams
    cap_m : float, optional
        The association's per-joint cost cap (see :func:`swap_scores`).

    Returns
    -------
    SwapResult
        Its ``views`` share the pair distances computed here (updated for the exchanged poses).
    """
    groups = tuple(skeleton.limb_pairs)
    n = len(views)
    flipped = np.zeros((n, len(groups)), dtype=bool)
    score = np.full(n, np.inf)
    if not params.swaps or n < 2:
        return SwapResult(views.copy(), flipped, groups, score)
    scores = swap_scores(views, skeleton, num_cameras, params.tau_m_match, cap_m)
    out = views.copy()  # after the scores: the copy shares their pair distances and summary
    for g, name in enumerate(groups):
        original, swapped = scores[name]
        with np.errstate(invalid="ignore", divide="ignore"):
            ratio = swapped / original
        # Eq. 7, over the views where both orientations can be compared.
        flipped[:, g] = np.isfinite(swapped) & np.isfinite(original) & (ratio < params.tau_flip)
        score = np.minimum(score, original) if g else original
    out.exchange_groups(flipped, skeleton.limb_pairs, groups)
    return SwapResult(out, flipped, groups, score)


# Moved in 0.1 (issue 14: the second swap pass is a step of the association); removed in 0.2.
__getattr__ = deprecated_names(__name__, {"swaps_against_skeletons": "skeletrack.association.limb_consensus"})
