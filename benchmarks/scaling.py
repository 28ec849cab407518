"""Time per frame of every stage as the cameras and the people grow (issue 7: measure first).

Two sweeps over synthetic scenes: cameras grow with the people fixed (default 2, 4, 8, 12, 16, 24,
32 cameras, 10 people), then people grow with the cameras fixed (2, 5, 10, 20, 40 people, 8
cameras). A few frames per grid point (default 20), so the whole run stays under ten minutes on a
2-core machine; ``--quick`` runs a smaller grid.

Scene family (``--family``):

- ``ring`` (default): the ``lab`` preset (its detector errors: 5 % swaps, 3 % splits, 3 % fusions,
  0.1 false positives per image; 60 % of the lenses mildly distorted; 30 fps) with a larger room so
  that 40 people fit: people inside a circle of radius 5 m, cameras on a ring of radius 10 m at
  3-4 m height, all aimed at the centre. Every camera sees nearly everyone, so the poses per frame
  grow as cameras x people: the worst case for the association.
- ``pitch``: the ``pitch`` preset on a 30 x 20 m pitch (cameras around it, each aimed at a part
  of it, so each camera sees a subset of the players).

The table gives, per grid point, the poses per frame, the share of person-frames seen by at least
two cameras (truth labels), and the median time per frame of each stage, ms:

- ``read``: the scene written as a Pose2Sim project (``project.write_scene``, untimed) and read
  back from disk: ``io.read_calibration`` + ``io.read_detections`` + parsing every frame (the
  reader is lazy), divided by the frames;
- ``rays``: ``PoseViews.from_frame`` (undistortion, rays);
- ``correct``: swap correction, Eq. 7-10 before the association and the second swap pass after
  it (``correction.correct_swaps``, ``association.agree_on_limbs``);
- ``assoc``: Algorithm 1 (``association.associate_poses``: pairwise 2D-2D costs, then the compiled
  greedy loop) and the offer of lone poses to the skeletons, with the re-triangulation of the
  groups that take one (``triangulation.adopt_lone_poses``);
- ``tri``: robust triangulation (``triangulation.triangulate_people``);
- ``other``: ``frame.reconstruct_frame`` timed on the same frame minus the stages above (building
  the per-frame record: reprojection errors, observations); a large value means the
  decomposition no longer mirrors ``frame.associate_views``;
- ``track``: tracking as ``reconstruct`` runs it (``IncrementalTracker``: Algorithm 2 frame by
  frame, then gap filling and the filters in ``finish``) on the frames' results, divided by the
  frames;
- ``refine``: the refinement inside the default ``reconstruct`` (GTSAM, ``PoolParams(workers=1)``: one
  process, no pool), timed around ``pipeline.refine_tracks``, divided by the frames;
- ``total``: the sum of the columns; ``pipeline``: ``read`` plus the wall time of the default
  ``pipeline.reconstruct`` (track-guided association, tracking, refinement) divided by the frames;
  ``guided``: the per-frame step (correction + association + triangulation) inside that run, where
  each tracked person is predicted into the frame and takes its poses first, so that fewer pose
  pairs are compared than in the unguided stages of the table: the median over the frames that
  had tracks to guide them (the run's first frames have none and run the unguided step; the JSON
  also has the mean over all frames, ``pipeline_associate_mean_ms``).

The per-frame stages run one after the other on every frame after two warm-up frames (numba
compiles the association kernels on first use), each in this process. ``--repeat N`` measures each
grid point N times and keeps each figure's minimum; the share of wall time the process had a core
is printed, as other work on the machine inflates every figure; ``--clock cpu`` times by the
process's CPU time instead of the wall clock, which such work disturbs much less. Growth exponents are the
least-squares slopes of log time against log cameras (or people), over the whole sweep and over
its upper half (where fixed costs matter less), for every column including ``pipeline`` and
``guided``. Then the slowest stage at the largest grid point of
each sweep is profiled (cProfile, only while that stage runs): numba-compiled kernels show as one
entry whose own time is all the compiled work.

Usage::

    python benchmarks/scaling.py [--quick] [--frames 20] [--family ring|pitch] [--seed 0] [--repeat 1]
        [--clock wall|cpu]
        [--cameras 2 4 8 12 16 24 32] [--people 2 5 10 20 40] [--fixed-people 10]
        [--fixed-cameras 8] [--profile STAGE ...] [--profile-top 18] [--no-profile] [--json out.json]
"""

from __future__ import annotations

import argparse
import contextlib
import cProfile
import io
import json
import pstats
import sys
import tempfile
import time
import warnings

import numpy as np

from _common import add_config_args, config_from_args, machine, source_state
from skeletrack.association import agree_on_limbs, associate_poses
from skeletrack.correction import correct_swaps
from skeletrack.execution import PoolParams
from skeletrack.frame import FrameParams, reconstruct_frame
from skeletrack.guidance import guide_from_tracks
from skeletrack.triangulation import adopt_lone_poses, triangulate_people
from skeletrack.costs import PoseViews
from skeletrack.io import read_calibration, read_detections
from skeletrack.pipeline import per_frame, reconstruct
from skeletrack.project import write_scene
from skeletrack.synthetic import make_scene
from skeletrack.tracking import IncrementalTracker

FRAME_STAGES = ("rays", "correct", "assoc", "tri", "other")
STAGES = ("read",) + FRAME_STAGES + ("track", "refine")

FAMILIES = {
    "ring": ("lab", {"region_radius_m": 5.0, "ring_radius_m": 10.0, "camera_height_m": (3.0, 4.0)}),
    "pitch": ("pitch", {"pitch_size_m": (30.0, 20.0)}),
}

GRID = {"cameras": (2, 4, 8, 12, 16, 24, 32), "people": (2, 5, 10, 20, 40)}
QUICK_GRID = {"cameras": (2, 4, 8, 16), "people": (2, 5, 10, 20)}

clock = time.perf_counter


class _Sections:
    """Accumulates seconds per stage name; runs a profiler only inside one stage."""

    def __init__(self, profile_stage: str | None = None, profiler: cProfile.Profile | None = None):
        self.seconds: dict[str, float] = {}
        self.profile_stage = profile_stage
        self.profiler = profiler

    @contextlib.contextmanager
    def __call__(self, name: str):
        on = self.profiler is not None and name == self.profile_stage
        if on:
            self.profiler.enable()
        t0 = clock()
        try:
            yield
        finally:
            dt = clock() - t0
            if on:
                self.profiler.disable()
            self.seconds[name] = self.seconds.get(name, 0.0) + dt


def frame_stages(rig, skeleton, frame, config, sections: _Sections) -> None:
    """One frame through the steps of ``skeletrack.frame.associate_views`` (unguided), each timed."""
    a, tp, cp = config.association, config.triangulation, config.correction
    C = len(rig)
    with sections("rays"):
        views = PoseViews.from_frame(rig, frame.poses, skeleton.num_joints, a.min_confidence)
        guidance = guide_from_tracks(views, None, skeleton, a, config.tracking.guide_gate_m)
    with sections("correct"):
        swaps = correct_swaps(guidance.views, skeleton, C, cp, a.joint_cost_cap_m)
    with sections("assoc"):
        assoc = associate_poses(swaps, guidance, skeleton, C, a)
    with sections("correct"):
        assoc = agree_on_limbs(assoc, skeleton, a.tau_m, cp)
    with sections("tri"):
        assoc = triangulate_people(assoc, rig, skeleton, tp)
    with sections("assoc"):
        adopt_lone_poses(assoc, rig, skeleton, a, tp, turn_limbs=cp.swaps)


def make_family_scene(family: str, people: int, cameras: int, frames: int, seed: int):
    preset, overrides = FAMILIES[family]
    return make_scene(preset, seed=seed, people=people, cameras=cameras, frames=frames, **overrides)


def visibility(scene) -> tuple[float, float]:
    """Poses per frame and the share of person-frames seen by >= 2 cameras (truth labels)."""
    P = len(scene.person_ids)
    seen2 = poses = 0
    for ft in scene.truth:
        count = np.zeros(P, dtype=int)
        for ct in ft.cameras:
            poses += len(ct.labels)
            count[np.unique(ct.labels[ct.labels >= 0])] += 1
        seen2 += int((count >= 2).sum())
    T = len(scene.truth.frames)
    return poses / T, seen2 / (P * T)


def time_reading(scene, tmp: str, profiler: cProfile.Profile | None = None) -> float:
    """Seconds to read the project back: calibration, detection listing and every frame parsed."""
    paths = write_scene(scene, tmp)
    if profiler is not None:
        profiler.enable()
    t0 = clock()
    rig = read_calibration(paths["calibration"])
    seq = read_detections(paths["detections"], rig)
    n = sum(1 for _ in seq)
    dt = clock() - t0
    if profiler is not None:
        profiler.disable()
    if n != len(scene.detections) or len(seq.rig) != len(scene.rig):
        raise RuntimeError(f"read back {n} frames and {len(seq.rig)} cameras; wrote {len(scene.detections)} "
                           f"and {len(scene.rig)}")
    return dt


#: Refinement in this process (no pool: one process, timed alone).
ONE_PROCESS = PoolParams(workers=1)


def pipeline_config(config):
    """The configuration the pipeline rows run (refined in one process: ``pool=ONE_PROCESS``)."""
    return config


def measure(scene, config, warmup: int = 2) -> dict:
    """Every stage's times on one scene; returns per-stage medians (ms per frame) and more."""
    rig, sk = scene.rig, scene.skeleton
    frames = list(scene.detections)
    T = len(frames)
    for frame in frames[:warmup]:
        reconstruct_frame(rig, sk, frame, FrameParams.from_config(config))
    rows, results = [], []
    for frame in frames:
        sec = _Sections()
        frame_stages(rig, sk, frame, config, sec)
        t0 = clock()
        results.append(reconstruct_frame(rig, sk, frame, FrameParams.from_config(config)))
        whole = clock() - t0
        parts = [sec.seconds.get(s, 0.0) for s in FRAME_STAGES[:-1]]
        rows.append(parts + [whole - sum(parts), whole])
    rows = np.array(rows) * 1e3  # (T, 6) ms
    with tempfile.TemporaryDirectory(prefix="skeletrack-scaling-") as tmp:
        read_ms = time_reading(scene, tmp) * 1e3 / T
    # Tracking as reconstruct runs it (Algorithm 2, incremental, then the filters), on these frames.
    tracker = IncrementalTracker(config.tracking, scene.detections.fps or config.tracking.fps, release=False)
    t0 = clock()
    for res in results:
        tracker.push(res)
    tracker.finish()
    track_s = clock() - t0
    # The default pipeline, with its refinement and its per-frame step timed by this script's clock.
    import skeletrack.pipeline as pl

    cfg = pipeline_config(config)
    refine_s, step_s, steps = [0.0], [0.0], []
    with _timing(pl, "refine_tracks", refine_s) as has_refine, \
            _timing(pl, "associate_configured", step_s, steps) as has_step:
        t0 = clock()
        rec = reconstruct(scene.detections, cfg, pool=ONE_PROCESS)
        whole = clock() - t0
    if not has_step:
        raise RuntimeError("skeletrack.pipeline no longer calls associate_configured: update this benchmark")
    # The guided step: frames where tracked people were predicted into the frame (the first frames
    # of a run have no tracks yet and run the unguided step).
    guided = [t for t, (args, kwargs) in steps if _predicted(args, kwargs)]
    tm = rec.timings
    out = {"read": read_ms}
    for i, s in enumerate(FRAME_STAGES):
        out[s] = float(np.median(rows[:, i]))
    out["track"] = track_s * 1e3 / T
    out["refine"] = (refine_s[0] if has_refine else tm.get("refine", 0.0)) * 1e3 / T
    out["total"] = float(sum(out[s] for s in STAGES))
    out["pipeline"] = read_ms + whole * 1e3 / T
    out["reconstruct_frame_median"] = float(np.median(rows[:, -1]))
    out["pipeline_associate_ms"] = float(np.median(guided)) * 1e3 if guided else float("nan")
    out["pipeline_associate_mean_ms"] = step_s[0] * 1e3 / T  # every frame, the unguided first ones too
    out["guided_frames"] = len(guided)
    out["pipeline_track_ms"] = tm.get("track", 0.0) * 1e3 / T  # wall clock, the library's own
    out["tracks"] = len(rec.tracks)
    return out


def _predicted(args, kwargs) -> bool:
    """Was ``associate_configured(rig, skeleton, frame, config, predicted)`` given tracked people?"""
    predicted = kwargs.get("predicted", args[4] if len(args) > 4 else None)
    return predicted is not None and len(predicted) > 0


@contextlib.contextmanager
def _timing(module, name: str, acc: list, calls: list | None = None):
    """Add the time spent in ``module.name`` (a function the pipeline calls by that name) to acc[0];
    with ``calls``, also append ``(seconds, (args, kwargs))`` of every call.

    Yields False, and measures nothing, when the module has no such function any more.
    """
    original = getattr(module, name, None)
    if original is None:
        yield False
        return

    def wrapped(*args, **kwargs):
        t0 = clock()
        try:
            return original(*args, **kwargs)
        finally:
            dt = clock() - t0
            acc[0] += dt
            if calls is not None:
                calls.append((dt, (args, kwargs)))

    setattr(module, name, wrapped)
    try:
        yield True
    finally:
        setattr(module, name, original)


def fit_exponent(x, y) -> float:
    """Least-squares slope of log y against log x (NaN with fewer than two positive points)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    ok = (x > 0) & (y > 0) & np.isfinite(y)
    if ok.sum() < 2:
        return float("nan")
    return float(np.polyfit(np.log(x[ok]), np.log(y[ok]), 1)[0])


def exponents(rows: list[dict], var: str) -> dict[str, dict[str, float]]:
    """Per stage: the slope over the whole sweep and over its upper half."""
    xs = np.array([r[var] for r in rows], float)
    upper = xs >= np.median(xs)
    out = {}
    columns = {s: s for s in ("poses",) + STAGES + ("total", "pipeline")}
    columns["guided"] = "pipeline_associate_ms"
    for name, key in columns.items():
        ys = np.array([r[key] for r in rows], float)
        out[name] = {"all": fit_exponent(xs, ys), "upper": fit_exponent(xs[upper], ys[upper])}
    return out


HEADER = (f"{'cams':>4s} {'ppl':>4s} {'poses':>6s} {'seen2':>5s} | " + " ".join(f"{s:>7s}" for s in STAGES)
          + f" | {'total':>8s} {'pipeline':>8s} {'guided':>7s}")


def row_line(r: dict) -> str:
    return (f"{r['cameras']:4d} {r['people']:4d} {r['poses']:6.1f} {r['seen2']:5.3f} | "
            + " ".join(f"{r[s]:7.2f}" for s in STAGES)
            + f" | {r['total']:8.2f} {r['pipeline']:8.2f} {r['pipeline_associate_ms']:7.2f}")


def print_exponents(name: str, exps: dict, lo: float, mid: float, hi: float) -> None:
    print(f"\ngrowth exponents against {name} (log-log least squares; whole sweep {lo:g}-{hi:g}, "
          f"upper half {mid:g}-{hi:g}):")
    print("  " + " ".join(f"{s:>8s}" for s in exps))
    print("  " + " ".join(f"{e['all']:8.2f}" for e in exps.values()) + "   whole sweep")
    print("  " + " ".join(f"{e['upper']:8.2f}" for e in exps.values()) + "   upper half")


def profile_stage(scene, config, stage: str, top: int) -> str:
    """cProfile of one stage over every frame of the scene (profiler on only inside the stage)."""
    prof = cProfile.Profile()
    rig, sk = scene.rig, scene.skeleton
    frames = list(scene.detections)
    t0 = clock()
    if stage == "read":
        with tempfile.TemporaryDirectory(prefix="skeletrack-scaling-") as tmp:
            time_reading(scene, tmp, prof)
    elif stage in FRAME_STAGES[:-1]:
        for frame in frames:
            frame_stages(rig, sk, frame, config, _Sections(stage, prof))
    elif stage == "other":
        prof.enable()
        for frame in frames:
            reconstruct_frame(rig, sk, frame, FrameParams.from_config(config))
        prof.disable()
    elif stage == "track":
        results = list(per_frame(scene.detections, config))
        tracker = IncrementalTracker(config.tracking, scene.detections.fps or config.tracking.fps, release=False)
        prof.enable()
        for res in results:
            tracker.push(res)
        tracker.finish()
        prof.disable()
    elif stage == "refine":
        prof = _profile_refinement(scene, pipeline_config(config))
    else:
        raise ValueError(f"unknown stage {stage!r}")
    elapsed = clock() - t0
    buf = io.StringIO()
    st = pstats.Stats(prof, stream=buf)
    total = sum(v[2] for v in st.stats.values())  # own times add up to the profiled time
    st.sort_stats("tottime").print_stats(top)
    buf.write("  (cumulative)\n")
    st.sort_stats("cumulative").print_stats(top)
    head = f"profiled {stage!r} over {len(frames)} frames: {total:.2f} s of own time in profiled code ({elapsed:.1f} s wall)\n"
    return head + _trim(buf.getvalue())


def _profile_refinement(scene, config) -> cProfile.Profile:
    """Profile ``reconstruct`` only while it refines (``pipeline.refine_tracks`` wrapped at run time)."""
    import skeletrack.pipeline as pl

    prof = cProfile.Profile()
    original = getattr(pl, "refine_tracks", None)
    if original is None:  # the pipeline changed: profile all of reconstruct instead
        prof.enable()
        reconstruct(scene.detections, config, pool=ONE_PROCESS)
        prof.disable()
        return prof

    def wrapped(*args, **kwargs):
        prof.enable()
        try:
            return original(*args, **kwargs)
        finally:
            prof.disable()

    pl.refine_tracks = wrapped
    try:
        reconstruct(scene.detections, config, pool=ONE_PROCESS)
    finally:
        pl.refine_tracks = original
    return prof


def _trim(text: str) -> str:
    """pstats output without its blank lines and preamble, paths shortened."""
    out = []
    for line in text.splitlines():
        if not line.strip() or "Ordered by" in line or "due to restriction" in line:
            continue
        for marker in ("site-packages/", "/src/"):
            if marker in line:
                i = line.index(marker)
                j = line.rfind(" ", 0, i) + 1
                line = line[:j] + line[i + len(marker):]
        out.append("  " + line.rstrip())
    return "\n".join(out) + "\n"


def run_sweep(var: str, values, fixed: dict, args, config) -> list[dict]:
    rows = []
    for v in values:
        size = dict(fixed, **{var: v})
        t0 = time.perf_counter()
        scene = make_family_scene(args.family, size["people"], size["cameras"], args.frames, args.seed)
        gen = time.perf_counter() - t0
        poses, seen2 = visibility(scene)
        t0, c0 = time.perf_counter(), time.process_time()
        runs = [measure(scene, config) for _ in range(args.repeat)]
        wall = time.perf_counter() - t0
        # On a shared machine the least disturbed of the repeats is the best estimate of each figure.
        r = {k: (min(x[k] for x in runs) if isinstance(v, float) else v) for k, v in runs[0].items()}
        r["total"] = float(sum(r[s] for s in STAGES))
        # Share of the wall time this process had a core: well under 1 when other work ran alongside.
        r.update(size, poses=poses, seen2=seen2, generate_s=gen, measure_s=wall,
                 cpu_share=(time.process_time() - c0) / wall)
        rows.append(r)
        print(row_line(r), flush=True)
        print(f"  [{size['cameras']} cameras x {size['people']} people: generated in {gen:.1f} s, measured in "
              f"{wall:.1f} s at {100 * r['cpu_share']:.0f} % CPU; {r['tracks']} tracks]", file=sys.stderr, flush=True)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="smaller grid, 10 frames")
    ap.add_argument("--frames", type=int, help="frames per grid point (default 20; 10 with --quick)")
    ap.add_argument("--family", choices=sorted(FAMILIES), default="ring")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--clock", choices=("wall", "cpu"), default="wall",
                    help="time by the wall clock, or by this process's CPU time (steadier on a shared machine)")
    ap.add_argument("--repeat", type=int, default=1,
                    help="measure each grid point this many times and keep each figure's minimum (shared machines)")
    ap.add_argument("--cameras", type=int, nargs="+", help="the camera sweep")
    ap.add_argument("--people", type=int, nargs="+", help="the people sweep")
    ap.add_argument("--fixed-people", type=int, default=10, help="people during the camera sweep")
    ap.add_argument("--fixed-cameras", type=int, default=8, help="cameras during the people sweep")
    ap.add_argument("--profile-top", type=int, default=18, help="functions listed per profile")
    ap.add_argument("--profile", nargs="+", choices=STAGES, default=[], metavar="STAGE",
                    help=f"also profile these stages at the same grid points ({', '.join(STAGES)})")
    ap.add_argument("--no-profile", action="store_true")
    ap.add_argument("--json", metavar="FILE")
    add_config_args(ap)
    args = ap.parse_args(argv)
    # Short scenes leave some bone unmeasured in a track: numpy warns, the refinement copes.
    warnings.filterwarnings("ignore", "All-NaN slice", RuntimeWarning)
    grid = QUICK_GRID if args.quick else GRID
    args.frames = args.frames or (10 if args.quick else 20)
    cam_values = tuple(args.cameras or grid["cameras"])
    ppl_values = tuple(args.people or grid["people"])
    config = config_from_args(args)
    global clock
    clock = time.process_time if args.clock == "cpu" else time.perf_counter
    start = time.perf_counter()
    preset, overrides = FAMILIES[args.family]
    print(f"# {machine()}")
    print(f"# skeletrack source: {source_state()}")
    print(f"# family {args.family!r}: preset {preset!r} with {overrides}; seed {args.seed}, {args.frames} frames "
          f"per grid point; ms per frame (medians over frames; track, refine: totals / frames)"
          + (f"; minimum of {args.repeat} repeats" if args.repeat > 1 else "")
          + ("; CPU time of this process" if args.clock == "cpu" else "; wall clock"))
    report: dict = {"machine": machine(), "source": source_state(), "family": args.family, "preset": preset,
                    "overrides": {k: list(v) if isinstance(v, tuple) else v for k, v in overrides.items()},
                    "frames": args.frames, "seed": args.seed, "repeat": args.repeat, "clock": args.clock, "sweeps": {}}
    # Compile the numba kernels and import GTSAM's paths before anything is timed.
    warm = make_family_scene(args.family, 2, 2, 5, args.seed)
    for frame in warm.detections:
        reconstruct_frame(warm.rig, warm.skeleton, frame, FrameParams.from_config(config))
    reconstruct(warm.detections, pipeline_config(config), pool=ONE_PROCESS)

    sweeps = (("cameras", cam_values, {"people": args.fixed_people}),
              ("people", ppl_values, {"cameras": args.fixed_cameras}))
    for var, values, fixed in sweeps:
        other = next(iter(fixed.items()))
        print(f"\n## {var} grow ({other[1]} {other[0]})")
        print(HEADER)
        print("-" * len(HEADER))
        rows = run_sweep(var, values, fixed, args, config)
        exps = exponents(rows, var)
        xs = [r[var] for r in rows]
        print_exponents(var, exps, min(xs), float(np.median(xs)), max(xs))
        report["sweeps"][var] = {"fixed": fixed, "rows": rows, "exponents": exps}

    if not args.no_profile:
        report["profiles"] = {}
        for var, values, fixed in sweeps:
            r = max(report["sweeps"][var]["rows"], key=lambda r: r[var])
            slowest = max(STAGES, key=lambda s: r[s])
            scene = make_family_scene(args.family, r["people"], r["cameras"], args.frames, args.seed)
            for stage in [slowest] + [s for s in args.profile if s != slowest]:
                what = "slowest stage" if stage == slowest else "stage"
                print(f"\n## profile: {what} at {r['cameras']} cameras x {r['people']} people: {stage!r} "
                      f"({r[stage]:.1f} of {r['total']:.1f} ms per frame)")
                text = profile_stage(scene, config, stage, args.profile_top)
                print(text, end="")
                report["profiles"][f"{r['cameras']}x{r['people']} {stage}"] = {"stage": stage, "text": text}
        print("  (numba-compiled kernels appear as one entry each, e.g. skeletrack/_kernels/greedy.py _run: its "
              "own time is all the compiled loop, with no breakdown inside)")
    report["run_s"] = time.perf_counter() - start
    shares = [r["cpu_share"] for sw in report["sweeps"].values() for r in sw["rows"]]
    print(f"\nrun time {report['run_s']:.0f} s; this process had a core for {100 * min(shares):.0f}-"
          f"{100 * max(shares):.0f} % of each grid point's wall time"
          + ((" (below 90 %: other processes competed, or it waited on the disk; CPU times suffer much less than "
              "wall times, though shared caches still slow them)" if args.clock == "cpu" else
              " (below 90 %: other processes competed, or it waited on the disk, and times are inflated)")
             if min(shares) < 0.9 else ""))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(report, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
