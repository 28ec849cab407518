"""Track guidance: the tracked people predicted into a frame claim their poses first (after Chen
et al. 2020; beyond the paper). The first step of a frame (:mod:`skeletrack.frame`).

Each camera's poses are matched one-to-one to the predicted skeletons by the mean Eq. 2 distance of
their joint rays to the skeleton's joints, in every left/right orientation of the skeleton's limb
groups (a pose whose limbs the detector swapped still finds its person). That first match only says
which poses are whose: pairs of poses given to two different people are then never compared, by
swap correction or by Algorithm 1, which is most pairs of a crowd. After swap correction the match
is made again on the corrected poses and becomes Algorithm 1's seeds (:mod:`skeletrack.association`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import _kernels
from .costs import PoseViews
from .skeleton import Skeleton

__all__ = ["Guidance", "guide_from_tracks", "guide_costs", "guide_match", "guide_seeds", "near_tracks"]


@dataclass(frozen=True)
class Guidance:
    """What the track guidance found in one frame.

    Attributes
    ----------
    views : PoseViews
        The frame's poses, comparing only the pairs that can still change an association
        (:meth:`PoseViews.only_pairs_within`); the input views when nothing is tracked.
    cost, shared : (N, V, K) float64 metres, int
        Every pose against every predicted skeleton in every orientation (:func:`guide_costs`);
        (N, V, 0) without guidance.
    owner : (N,) intp
        The predicted skeleton each pose was given, -1 for none.
    gate_m : float
        The matching's gate, metres (Algorithm 1's seeds are matched alike).
    active : bool
        Were there tracked people to guide the frame (and poses)?
    """

    views: PoseViews
    cost: np.ndarray
    shared: np.ndarray
    owner: np.ndarray
    gate_m: float = 0.1
    active: bool = False


def guide_from_tracks(views: PoseViews, predicted: np.ndarray | None, skeleton: Skeleton, params,
                      gate_m: float) -> Guidance:
    """Which tracked person each pose belongs to, and the pose pairs left to compare.

    Parameters
    ----------
    views : PoseViews
        The frame's poses (not modified).
    predicted : (K, J, 3) float64, metres, or None
        The tracked skeletons extrapolated to this frame (``IncrementalTracker.predict``).
    skeleton : Skeleton
    params : AssociationParams
        The association's cost cap, shared-joint minimum, ``tau_m`` and ``guided_partner_views``.
    gate_m : float
        A pose is given to a skeleton within this mean distance (``tracking.guide_gate_m``), metres.

    Returns
    -------
    Guidance
    """
    n = len(views)
    if predicted is None or len(predicted) == 0 or n == 0:
        return Guidance(views, np.zeros((n, 1, 0)), np.zeros((n, 1, 0), np.int64), np.full(n, -1, np.intp), gate_m,
                        active=False)
    cost, shared = guide_costs(views, predicted, params.joint_cost_cap_m, skeleton.limb_orientations())
    owner = _kernels.guidance.match_poses(cost, shared, views.cam, None, gate_m, params.min_shared_joints)
    restricted = views.only_pairs_within(owner, params.guided_partner_views, near_tracks(cost, shared, params))
    return Guidance(restricted, cost, shared, owner, float(gate_m), active=True)


def guide_costs(views: PoseViews, predicted: np.ndarray, cap_m: float | None = 0.15,
                orientations: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Every pose against every predicted skeleton in every orientation.

    Returns
    -------
    cost : (N, V, K) float64, metres, the capped mean Eq. 2 distance (inf where no joint is shared)
    shared : (N, V, K) int, the joints it is over
        Orientation v is the skeleton's joints permuted by ``orientations[v]`` (as predicted
        without ``orientations``: V = 1).
    """
    perms = np.arange(views.valid.shape[1])[None] if orientations is None else np.asarray(orientations)
    return _kernels.guidance.oriented_costs(views.centers, views.dirs, views.valid, predicted, perms, cap_m)


def guide_match(views: PoseViews, cost_all: np.ndarray, shared_all: np.ndarray, variant: np.ndarray | None,
                gate_m: float, min_shared: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """The one-to-one matching of each camera's poses to the skeletons, on :func:`guide_costs`.

    Parameters
    ----------
    variant : (N,) int, optional
        The orientation (row of :func:`guide_costs`'s ``orientations``) each pose is measured in:
        a pose whose limb groups were exchanged faces the skeleton permuted alike (with
        ``Skeleton.limb_orientations``, bit g of the row for group g); None for each pose's best.

    Returns
    -------
    seeds : (S, 2) int, pose index pairs to associate (the poses of one skeleton, chained)
    matched : (N,) int, the predicted skeleton each pose was given, -1 if none
    """
    matched = _kernels.guidance.match_poses(cost_all, shared_all, views.cam, variant, gate_m, min_shared)
    return _kernels.guidance.seeds_of(matched), matched


def guide_seeds(views: PoseViews, predicted: np.ndarray, gate_m: float, min_shared: int = 3,
                cap_m: float | None = 0.15, orientations: np.ndarray | None = None
                ) -> tuple[np.ndarray, np.ndarray]:
    """Match the poses to the predicted skeletons and chain each skeleton's poses into seeds.

    Each camera's poses are matched one-to-one to the predicted skeletons by the mean Eq. 2
    distance of their joint rays to the skeleton's joints (Hungarian, per camera); a pose joins a
    skeleton when that distance is below ``gate_m`` over at least ``min_shared`` joints. With
    ``orientations`` each pose counts in its best orientation.

    Parameters
    ----------
    views : PoseViews
    predicted : (K, J, 3) float64, metres
    gate_m : float
    min_shared : int
    cap_m : float or None
        Per-joint cost cap (as in the association).
    orientations : (V, J) int, optional
        Joint permutations, ``Skeleton.limb_orientations()``; None measures the poses as detected.

    Returns
    -------
    seeds, matched : as :func:`guide_match`
    """
    if len(views) == 0 or len(predicted) == 0:
        return np.zeros((0, 2), np.int64), np.full(len(views), -1, dtype=np.intp)
    cost_all, shared_all = guide_costs(views, predicted, cap_m, orientations)
    return guide_match(views, cost_all, shared_all, None, gate_m, min_shared)


def near_tracks(cost_all: np.ndarray, shared_all: np.ndarray, params) -> np.ndarray:
    """(N, K) bool: which predicted skeletons each pose could belong to, from :func:`guide_costs`.

    Near means a capped mean Eq. 2 distance, in the pose's best orientation over at least
    ``params.min_shared_joints`` joints, below ``params.tau_m``: what Algorithm 1 asks of a pose
    joining a group, here against the prediction instead of the frame's skeleton.
    """
    gate = float(params.tau_m)
    if cost_all.size == 0:
        return np.zeros(cost_all.shape[::2], dtype=bool)
    best = np.argmin(cost_all, axis=1)[:, None]
    cost = np.take_along_axis(cost_all, best, axis=1)[:, 0]
    shared = np.take_along_axis(shared_all, best, axis=1)[:, 0]
    return (cost < gate) & (shared >= params.min_shared_joints)
