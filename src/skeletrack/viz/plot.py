"""Plots of a reconstruction with matplotlib: 3D skeletons, trajectories, a timeline, part errors.

matplotlib is optional (``pip install "skeletrack[viz]"``) and imported only when a plot is made.
Figures are drawn with the Agg canvas directly (no ``pyplot``, no change to the session's backend)
and written atomically; the format follows the suffix (``.png``, ``.pdf``, ``.svg``). Tracks have
the colours of :func:`skeletrack.viz.track_color`, as in the rendered videos.

Axes are world metres with ``up`` (default ``"z"``) drawn upwards; the top view looks down it.
"""

from __future__ import annotations

import math
import os
import warnings
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from ..camera import Rig
from ..errors import InputError
from ..skeleton import Skeleton
from ..structures import Reconstruction
from ..io._util import atomic_path
from .render import _check_frames, _left_bones, track_color

__all__ = ["track_roots", "plot_skeletons_3d", "plot_trajectories", "plot_timeline", "plot_part_errors"]

_SUFFIXES = (".png", ".pdf", ".svg")

# Rotations taking the world's ``up`` axis to the plot's z (rows: plot x, y, z in world axes).
_UP = {
    "z": ((1, 0, 0), (0, 1, 0), (0, 0, 1)),
    "-z": ((1, 0, 0), (0, -1, 0), (0, 0, -1)),
    "y": ((1, 0, 0), (0, 0, -1), (0, 1, 0)),
    "-y": ((1, 0, 0), (0, 0, 1), (0, -1, 0)),
    "x": ((0, 1, 0), (0, 0, 1), (1, 0, 0)),
    "-x": ((0, -1, 0), (0, 0, 1), (-1, 0, 0)),
}


def _require_matplotlib() -> None:
    try:
        import matplotlib  # noqa: F401
        from matplotlib.backends import backend_agg  # noqa: F401
    except ImportError as exc:
        raise ImportError('plots need matplotlib: pip install "skeletrack[viz]"') from exc


def _figure(width_in: float, height_in: float):
    _require_matplotlib()
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _check_path(path: str | os.PathLike) -> Path:
    path = Path(path)
    if path.suffix.lower() not in _SUFFIXES:
        raise ValueError(f"path must end in {', '.join(_SUFFIXES)}; got {str(path)!r}")
    return path


def _save(fig, path: Path, dpi: float) -> Path:
    """Write the figure atomically (a temporary file in the same folder, then ``os.replace``)."""
    with atomic_path(path, suffix=path.suffix) as tmp:
        fig.savefig(tmp, dpi=dpi, format=path.suffix.lower()[1:], facecolor="white")
    return path


def _up_matrix(up: str) -> np.ndarray:
    if up not in _UP:
        raise ValueError(f"up must be one of {', '.join(_UP)}; got {up!r}")
    return np.array(_UP[up], dtype=float)


def _axis_labels(M: np.ndarray) -> list[str]:
    """World-axis names of the plot's x, y and z (``-z`` when flipped)."""
    out = []
    for row in M:
        i = int(np.argmax(np.abs(row)))
        out.append(("" if row[i] > 0 else "-") + "xyz"[i] + " (m)")
    return out


def _rgb(track_id: int, lighten: float = 0.0) -> tuple[float, float, float]:
    c = np.array(track_color(track_id), dtype=float) / 255.0
    return tuple(c + lighten * (1.0 - c))  # type: ignore[return-value]


def track_roots(rec: Reconstruction) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Each track's root point per frame: the mid-hip, else the mean of the hips, else of all joints.

    Returns
    -------
    dict of track id to ``(frames (T,) int64, roots (T, 3) float64 metres)``; NaN where a frame
    has no joint at all.
    """
    sk = rec.skeleton
    hips = [sk.index(n) for n in ("LHip", "RHip") if sk.has(n)]
    out = {}
    for t in rec.tracks:
        pts = t.points
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # an all-NaN frame gives NaN, as meant
            root = np.nanmean(pts, axis=1) if pts.size else np.zeros((0, 3))
            if len(hips) == 2:
                both = pts[:, hips].mean(axis=1)
                root = np.where(np.isfinite(both), both, root)
            if sk.has("MidHip"):
                mid = pts[:, sk.index("MidHip")]
                root = np.where(np.isfinite(mid), mid, root)
        out[int(t.id)] = (t.frames.copy(), root)
    return out


def _limits(points: np.ndarray, pad_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(lo (3,), hi (3,)) around the finite ``points`` (N, 3), padded; a unit cube if none."""
    ok = np.all(np.isfinite(points), axis=1)
    if not ok.any():
        return np.array([-1.0, -1.0, 0.0]), np.array([1.0, 1.0, 2.0])
    lo, hi = points[ok].min(axis=0) - pad_m, points[ok].max(axis=0) + pad_m
    # No axis thinner than a metre, so that a lone skeleton is not squashed flat.
    grow = np.maximum(1.0 - (hi - lo), 0.0) / 2
    return lo - grow, hi + grow


def _draw_skeleton_3d(ax, skeleton: Skeleton, track_id: int, X: np.ndarray) -> None:
    left = _left_bones(skeleton)
    color, light = _rgb(track_id), _rgb(track_id, 0.45)
    for (a, b), is_left in zip(skeleton.bone_array.tolist(), left.tolist()):
        if np.all(np.isfinite(X[[a, b]])):
            ax.plot(*X[[a, b]].T, color=light if is_left else color, lw=2.0, solid_capstyle="round")
    ok = np.all(np.isfinite(X), axis=1)
    if ok.any():
        ax.scatter(*X[ok].T, color=color, s=8, depthshade=False, edgecolors="none")
        top = X[ok][np.argmax(X[ok][:, 2])]
        ax.text(top[0], top[1], top[2] + 0.12, str(track_id), color=color, fontsize=10,
                fontweight="bold", ha="center", va="bottom")


def plot_skeletons_3d(rec: Reconstruction, frames: int | Iterable[int], path: str | os.PathLike, *,
                      rig: Rig | None = None, up: str = "z", columns: int | None = None,
                      elev: float = 20.0, azim: float = -60.0, dpi: float = 110.0) -> Path:
    """3D skeletons of every track at some frames, one panel per frame, equal scale on every axis.

    Parameters
    ----------
    rec : Reconstruction
    frames : int or iterable of int
        Frame numbers of ``rec.frames``.
    path : path
        ``.png``, ``.pdf`` or ``.svg`` file to write.
    rig : Rig, optional
        Also draw the camera centres (black triangles, with names).
    up : str
        World axis pointing up: ``"z"`` (skeletrack's synthetic scenes, Shelf, Pose2Sim), ``"-y"``
        (CMU Panoptic), ``"y"``, ``"x"``, ``"-x"``, ``"-z"``.
    columns : int, optional
        Panels per row; default up to 3.
    elev, azim : float, degrees
        Viewing angles (matplotlib's).
    dpi : float

    Returns
    -------
    Path, the file written.

    Raises
    ------
    InputError
        For frames not in the reconstruction.
    ImportError
        Without matplotlib (``pip install "skeletrack[viz]"``).
    """
    path = _check_path(path)
    frames = _check_frames(rec, [frames] if isinstance(frames, (int, np.integer)) else frames)
    M = _up_matrix(up)
    fig_cols = int(columns) if columns else min(len(frames), 3)
    if fig_cols <= 0:
        raise ValueError(f"columns must be positive; got {columns}")
    fig_rows = int(math.ceil(len(frames) / fig_cols))
    panels = [rec.frame_points(f) for f in frames]
    every = [pts.reshape(-1, 3) @ M.T for _, pts in panels]
    centers = None
    if rig is not None:
        centers = rig.centers @ M.T
        every.append(centers)
    lo, hi = _limits(np.concatenate(every) if every else np.zeros((0, 3)), 0.3)
    lo[2] = min(lo[2], 0.0) if hi[2] > 0 else lo[2]  # keep the floor in view
    size = hi - lo
    # A flat scene (people on a wide floor) needs less height than a cube: trim the empty margins.
    flat = float(np.clip(0.45 + 0.55 * size[2] / max(size[0], size[1]), 0.65, 1.0))
    fig = _figure(4.6 * fig_cols, 4.6 * flat * fig_rows)
    labels = _axis_labels(M)
    for i, (f, (ids, pts)) in enumerate(zip(frames, panels)):
        ax = fig.add_subplot(fig_rows, fig_cols, i + 1, projection="3d")
        for tid, X in zip(ids.tolist(), pts):
            _draw_skeleton_3d(ax, rec.skeleton, int(tid), X @ M.T)
        if centers is not None:
            ax.scatter(*centers.T, marker="^", color="black", s=30, depthshade=False)
            for name, c in zip(rig.names, centers):
                ax.text(c[0], c[1], c[2] + 0.1, name, fontsize=7, color="0.25", ha="center")
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_zlim(lo[2], hi[2])
        ax.set_box_aspect(tuple(size), zoom=1.15)  # equal scale: a metre is as long on every axis
        ax.view_init(elev=elev, azim=azim)
        ax.set_xlabel(labels[0], fontsize=8)
        ax.set_ylabel(labels[1], fontsize=8)
        ax.set_zlabel(labels[2], fontsize=8)
        ax.tick_params(labelsize=7)
        ax.set_title(f"frame {f}: {len(ids)} skeleton{'s' if len(ids) != 1 else ''}", fontsize=10)
    return _save(fig, path, dpi)


def _segments(frames: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """(T, 2) points with NaN rows inserted at gaps in ``frames``, so that lines break there."""
    if len(frames) < 2:
        return xy
    gaps = np.flatnonzero(np.diff(frames) > 1) + 1
    return np.insert(xy, gaps, np.nan, axis=0)


def plot_trajectories(rec: Reconstruction, path: str | os.PathLike, *, rig: Rig | None = None, up: str = "z",
                      dpi: float = 110.0) -> Path:
    """Top view of every track's root (:func:`track_roots`), labelled with its id.

    A line per track, broken where the track has gaps, a dot where it starts (with the id) and a
    square where it ends; equal scale on both axes.

    Parameters
    ----------
    rec : Reconstruction
    path : path
        ``.png``, ``.pdf`` or ``.svg``.
    rig : Rig, optional
        Also draw the camera centres.
    up : str
        World axis pointing up (see :func:`plot_skeletons_3d`); the view looks down it.
    dpi : float

    Returns
    -------
    Path

    Raises
    ------
    ImportError
        Without matplotlib.
    """
    path = _check_path(path)
    M = _up_matrix(up)
    roots = {tid: (f, r @ M.T) for tid, (f, r) in track_roots(rec).items()}
    fig = _figure(6.4, 5.6)
    ax = fig.add_subplot(1, 1, 1)
    for tid, (frames, r) in sorted(roots.items()):
        ok = np.all(np.isfinite(r), axis=1)
        if not ok.any():
            continue
        color = _rgb(tid)
        seg = _segments(frames[ok], r[ok, :2])
        ax.plot(seg[:, 0], seg[:, 1], color=color, lw=1.6)
        start, end = r[ok][0], r[ok][-1]
        ax.plot(*start[:2], "o", color=color, ms=6)
        ax.plot(*end[:2], "s", color=color, ms=5, mfc="white", mew=1.5)
        ax.annotate(str(tid), start[:2], xytext=(4, 4), textcoords="offset points", color=color,
                    fontsize=10, fontweight="bold")
    if rig is not None:
        c = rig.centers @ M.T
        ax.plot(c[:, 0], c[:, 1], "^", color="black", ms=7)
        for name, p in zip(rig.names, c):
            ax.annotate(name, p[:2], xytext=(0, -12), textcoords="offset points", fontsize=7, color="0.3",
                        ha="center")
    labels = _axis_labels(M)
    ax.set_xlabel(labels[0])
    ax.set_ylabel(labels[1])
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, color="0.9")
    ax.set_title(f"trajectories of {len(rec.tracks)} tracks (top view; o start, \u25a1 end)", fontsize=10)
    return _save(fig, path, dpi)


def _seen_by(rec: Reconstruction) -> dict[int, dict[int, set[int]]]:
    """Track id -> frame -> camera indices whose 2D poses joined it (from ``rec.assignments``)."""
    out: dict[int, dict[int, set[int]]] = {}
    for f, c, _, t in np.asarray(rec.assignments, dtype=np.int64).reshape(-1, 4).tolist():
        if t >= 0:
            out.setdefault(t, {}).setdefault(f, set()).add(c)
    return out


def plot_timeline(rec: Reconstruction, path: str | os.PathLike, *, style: str = "count",
                  dpi: float = 110.0) -> Path:
    """When each track exists and which cameras saw it.

    Parameters
    ----------
    rec : Reconstruction
    path : path
        ``.png``, ``.pdf`` or ``.svg``.
    style : str
        ``"count"``: one row per track, coloured by the number of cameras whose 2D poses joined it
        at each frame (light grey: the track exists, filled in, but no camera saw it; white: no
        track). ``"cameras"``: per track one strip per camera, in the track's colour where that
        camera saw it, pale where the track exists unseen by it.
    dpi : float

    Returns
    -------
    Path

    Raises
    ------
    ValueError
        For an unknown style.
    ImportError
        Without matplotlib.
    """
    if style not in ("count", "cameras"):
        raise ValueError(f"style must be 'count' or 'cameras'; got {style!r}")
    path = _check_path(path)
    _require_matplotlib()
    tracks = sorted(rec.tracks, key=lambda t: (int(t.frames[0]) if len(t) else 0, t.id))
    all_frames = sorted(set(rec.frames).union(*[set(t.frames.tolist()) for t in tracks]))
    if not all_frames:
        raise InputError("the reconstruction has no frames to plot")
    f0, f1 = all_frames[0], all_frames[-1]
    T = f1 - f0 + 1
    C = len(rec.cameras)
    K = len(tracks)
    seen = _seen_by(rec)
    extent = (f0 - 0.5, f1 + 0.5)
    if style == "count":
        from matplotlib.colors import BoundaryNorm, ListedColormap

        grid = np.full((max(K, 1), T), np.nan)
        for k, t in enumerate(tracks):
            grid[k, t.frames - f0] = 0
            for f, cams in seen.get(t.id, {}).items():
                if f0 <= f <= f1:
                    grid[k, f - f0] = len(cams)
        import matplotlib

        levels = matplotlib.colormaps["viridis"](np.linspace(0.0, 1.0, max(C, 1)))
        cmap = ListedColormap(np.vstack([[0.82, 0.82, 0.82, 1.0], levels])).with_extremes(bad="white")
        norm = BoundaryNorm(np.arange(-0.5, C + 1.0), cmap.N)
        fig = _figure(8.0, min(1.6 + 0.28 * K, 14.0))
        ax = fig.add_subplot(1, 1, 1)
        im = ax.imshow(grid, aspect="auto", interpolation="nearest", cmap=cmap, norm=norm,
                       extent=(extent[0], extent[1], K - 0.5, -0.5))
        bar = fig.colorbar(im, ax=ax, ticks=range(C + 1), fraction=0.04, pad=0.01)
        bar.set_label("cameras that saw it")
        ax.set_yticks(range(K))
        ax.set_yticklabels([str(t.id) for t in tracks])
        for tick, t in zip(ax.get_yticklabels(), tracks):
            tick.set_color(_rgb(t.id))
            tick.set_fontweight("bold")
        if K > 40:
            ax.tick_params(axis="y", labelsize=6)
        ax.set_ylabel("track id")
        ax.set_title(f"{K} tracks over frames {f0}..{f1}: cameras whose 2D poses joined each", fontsize=10)
    else:
        rows = K * (C + 1)
        img = np.ones((max(rows, 1), T, 3))
        for k, t in enumerate(tracks):
            top = k * (C + 1)
            pale = np.array(_rgb(t.id, 0.8))
            img[top:top + C, t.frames - f0] = pale[None, None] if len(t) else pale
            for f, cams in seen.get(t.id, {}).items():
                if f0 <= f <= f1:
                    for c in cams:
                        img[top + c, f - f0] = _rgb(t.id)
        fig = _figure(8.0, min(1.4 + 0.11 * rows, 20.0))
        ax = fig.add_subplot(1, 1, 1)
        ax.imshow(img, aspect="auto", interpolation="nearest", extent=(extent[0], extent[1], rows - 0.5, -0.5))
        ax.set_yticks([k * (C + 1) + (C - 1) / 2 for k in range(K)])
        ax.set_yticklabels([str(t.id) for t in tracks])
        for tick, t in zip(ax.get_yticklabels(), tracks):
            tick.set_color(_rgb(t.id))
            tick.set_fontweight("bold")
        if K:
            # Camera names once, beside the first track's strips.
            for c, name in enumerate(rec.cameras):
                ax.text(extent[1] + 0.01 * T, c, name, fontsize=6, va="center", ha="left", color="0.3",
                        clip_on=False)
        ax.set_ylabel("track id (one strip per camera)")
        ax.set_title(f"{K} tracks over frames {f0}..{f1}: which cameras saw each (pale: unseen)", fontsize=10)
    ax.set_xlabel("frame")
    return _save(fig, path, dpi)


def _joint_names(skeleton, joint_names, J: int) -> list[str]:
    if joint_names is not None:
        names = [str(n) for n in joint_names]
    elif skeleton is not None:
        names = list(getattr(skeleton, "joints", skeleton))
    else:
        names = [f"joint {j}" for j in range(J)]
    if len(names) != J:
        raise ValueError(f"joint_names must name the {J} joints of the errors; got {len(names)}")
    return names


def plot_part_errors(report, path: str | os.PathLike, *, skeleton: Skeleton | None = None,
                     joint_names: Sequence[str] | None = None, dpi: float = 110.0) -> Path:
    """Per-part error charts of an evaluated run.

    Parameters
    ----------
    report : PCPReport, ShelfReport or MPJPEResult
        A :class:`skeletrack.metrics.PCPReport` (or the :class:`skeletrack.evaluation.ShelfReport`
        holding one): average and strict PCP per part, a bar per actor, the headline actors' mean
        marked; the legend gives each actor's total and MPJPE. A
        :class:`skeletrack.metrics.MPJPEResult` (pooled over frames, e.g. ``sum(mpjpe(...) for ...)``
        of a synthetic scene), or any report with ``per_joint_m`` (J,) and ``mpjpe_m``: the mean
        error of each joint, mm.
    path : path
        ``.png``, ``.pdf`` or ``.svg``.
    skeleton : Skeleton, optional
        Joint names for an MPJPEResult (``rec.skeleton``).
    joint_names : sequence of str, optional
        Or the names themselves.
    dpi : float

    Returns
    -------
    Path

    Raises
    ------
    TypeError
        For another kind of report.
    ImportError
        Without matplotlib.
    """
    path = _check_path(path)
    _require_matplotlib()
    pcp = getattr(report, "pcp", report)
    if hasattr(pcp, "average_pct") and hasattr(pcp, "strict_pct"):
        return _plot_pcp(pcp, path, dpi)
    if hasattr(report, "per_joint_m"):
        return _plot_joint_errors(report, path, _joint_names(skeleton, joint_names, len(report.per_joint_m)), dpi)
    raise TypeError("report must be a PCPReport, ShelfReport or MPJPEResult (per-joint errors); "
                    f"got {type(report).__name__}")


def _plot_pcp(pcp, path: Path, dpi: float) -> Path:
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    parts = list(pcp.part_names)
    actors = list(pcp.actor_ids)
    A, P = len(actors), len(parts)
    fig = _figure(11.0, 6.4)
    x = np.arange(P)
    width = 0.8 / max(A, 1)
    head_rows = [i for i, a in enumerate(actors) if a in pcp.headline_actors]
    tables = (("average PCP", pcp.average_pct, pcp.headline_average_pct),
              ("strict PCP", pcp.strict_pct, pcp.headline_strict_pct))
    low = np.nanmin(np.concatenate([pcp.average_pct.ravel(), pcp.strict_pct.ravel(), [100.0]]))
    floor = max(0.0, 10.0 * math.floor((low - 5.0) / 10.0))
    for panel, (name, table, headline) in enumerate(tables):
        ax = fig.add_subplot(2, 1, panel + 1)
        for i, a in enumerate(actors):
            ax.bar(x - 0.4 + width * (i + 0.5), np.nan_to_num(table[i], nan=0.0), width * 0.92,
                   color=_rgb(a), alpha=1.0 if i in head_rows else 0.4)
        if head_rows:
            ax.hlines(headline, x - 0.42, x + 0.42, color="black", lw=2, zorder=3)
        ax.set_ylim(floor, 101)
        ax.set_xticks(x)
        ax.set_xticklabels(parts, fontsize=8)
        ax.set_ylabel(f"{name} (%)")
        ax.grid(True, axis="y", color="0.9")
        ax.set_axisbelow(True)
        ax.set_title(f"{name} per part over {pcp.num_frames} frames", fontsize=10)
    handles, labels = [], []
    for i, a in enumerate(actors):
        mm = pcp.mpjpe_m[i] * 1e3
        handles.append(Patch(color=_rgb(a), alpha=1.0 if i in head_rows else 0.4))
        labels.append(f"Actor {a + 1}{'' if i in head_rows else ' (not in the mean)'}\n"
                      f"average {pcp.average_total_pct[i]:.1f} %, strict {pcp.strict_total_pct[i]:.1f} %"
                      + (f"\nMPJPE {mm:.0f} mm" if np.isfinite(mm) else "")
                      + f", {int(pcp.num_person_frames[i])} frames")
    if head_rows:
        handles.append(Line2D([], [], color="black", lw=2))
        labels.append(f"{pcp._headline_title()}\naverage {pcp.headline_average_total_pct:.1f} %, "
                      f"strict {pcp.headline_strict_total_pct:.1f} %")
    fig.legend(handles, labels, loc="outside right upper", fontsize=8, frameon=False, labelspacing=1.2)
    return _save(fig, path, dpi)


def _plot_joint_errors(result, path: Path, names: list[str], dpi: float) -> Path:
    per_joint = np.asarray(result.per_joint_m, dtype=float) * 1e3
    J = len(per_joint)
    fig = _figure(6.4, 1.2 + 0.24 * J)
    ax = fig.add_subplot(1, 1, 1)
    y = np.arange(J)
    ok = np.isfinite(per_joint)
    ax.barh(y[ok], per_joint[ok], color=[_rgb(2)] * int(ok.sum()))
    mean = result.mpjpe_m * 1e3
    if np.isfinite(mean):
        ax.axvline(mean, color="black", lw=1.2, ls="--", label=f"MPJPE {mean:.1f} mm")
        ax.legend(fontsize=8, loc="lower right")
    ax.set_yticks(y)
    ax.set_yticklabels(names, fontsize=8)
    ax.invert_yaxis()
    ax.set_xlabel("mean error (mm)")
    ax.grid(True, axis="x", color="0.9")
    ax.set_axisbelow(True)
    count = getattr(result, "num_matched", getattr(result, "matched", None))
    ax.set_title("per-joint error" + (f" over {count} matched skeletons" if count is not None else ""), fontsize=10)
    return _save(fig, path, dpi)
