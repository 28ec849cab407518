"""Property tests (issue 8): random valid input to the readers, and the symmetries of the per-frame
pipeline.

- Readers: random valid OpenPose JSON folders, Pose2Sim TOML and OpenCV YAML calibrations, and
  reconstruction files read back to what was written, without error.
- Symmetries: the order of the 2D poses within a frame, the names and order of the cameras, and
  a rigid motion of the world (with the calibration) change only indices, or move the 3D result
  with the world.
- Geometry: project -> triangulate recovers the points; degenerate geometry (coincident or
  nearly colinear cameras, near-parallel rays, points behind a camera) gives a failure status and
  NaN for the joint, never an exception or a wrong point.

Every test is bounded (``max_examples``) so that the file runs in well under a minute; the scenes
come from seeded :func:`skeletrack.synthetic.make_scene`.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import tempfile
from pathlib import Path

import cv2
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.optimize import linear_sum_assignment

from helpers import look_at
from skeletrack.frame import reconstruct_frame
from skeletrack.camera import Camera, Rig
from skeletrack.config import Config
from skeletrack.errors import InputError
from skeletrack.io import read_calibration, read_openpose, write_calibration_toml
from skeletrack.io.reconstruction import read_reconstruction, write_reconstruction
from skeletrack.pipeline import reconstruct
from skeletrack.skeleton import get_skeleton
from skeletrack.structures import DetectionSequence, FrameDetections, JointStatus, Reconstruction, Track
from skeletrack.synthetic import make_scene
from skeletrack.triangulation import TriangulationParams, triangulate_poses

BODY25 = get_skeleton("body25")
SOME = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
MORE = settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.too_slow])
NO_REFINE = dataclasses.replace(Config(), refinement=dataclasses.replace(Config().refinement, enabled=False))
# Plain geometry: random points are no body, so the bone-length check is off.
GEOMETRY = TriangulationParams(reject_bones=False)


def rotation(seed: int) -> np.ndarray:
    """A uniformly random rotation (from a random unit quaternion)."""
    a, b, c, d = (q := np.random.default_rng(seed).normal(size=4)) / np.linalg.norm(q)
    return np.array([
        [a * a + b * b - c * c - d * d, 2 * (b * c - a * d), 2 * (b * d + a * c)],
        [2 * (b * c + a * d), a * a - b * b + c * c - d * d, 2 * (c * d - a * b)],
        [2 * (b * d - a * c), 2 * (c * d + a * b), a * a - b * b - c * c + d * d],
    ])


# ================================================================================================
# Readers: random valid files read back
# ================================================================================================

finite = functools.partial(st.floats, allow_nan=False, allow_infinity=False)
names = st.text(alphabet=st.characters(categories=["L", "N"]) | st.sampled_from(" _-."), min_size=1, max_size=12)


@st.composite
def openpose_person(draw) -> tuple[list[float], np.ndarray]:
    """One person of an OpenPose file and the (25, 3) pose the reader must give for it."""
    if draw(st.integers(0, 9)) == 0:
        return [], np.column_stack([np.full((25, 2), np.nan), np.zeros(25)])  # an empty person
    flat, expected = [], np.zeros((25, 3))
    for j in range(25):
        kind = draw(st.sampled_from(["seen", "seen", "seen", "undetected", "zero-confidence"]))
        if kind == "undetected":
            x = y = c = 0.0
        else:
            x, y = draw(finite(-1e5, 1e5)), draw(finite(-1e5, 1e5))
            c = 0.0 if kind == "zero-confidence" else draw(finite(0.0, 1.5, exclude_min=True))
        flat += [x, y, draw(st.sampled_from([c, int(c)])) if c in (0.0, 1.0) else c]
        missing = c <= 0 or (x == 0 and y == 0)
        expected[j] = (np.nan, np.nan, 0.0) if missing else (x, y, c)
    return flat, expected


@MORE
@given(data=st.data(), cameras=st.integers(1, 3), give_skeleton=st.booleans())
def test_random_openpose_folders_read_back(data, cameras, give_skeleton):
    rig = Rig(look_at(f"cam{i:02d}", (5 * np.cos(i), 5 * np.sin(i), 2)) for i in range(3))
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "pose"
        expected = {}  # (camera, frame) -> (D, 25, 3)
        for cam in rig.names[:cameras]:
            frames = data.draw(st.sets(st.integers(0, 999), min_size=1, max_size=4), label=f"frames of {cam}")
            for f in frames:
                people = data.draw(st.lists(openpose_person(), max_size=4), label=f"{cam} frame {f}")
                doc = {"version": 1.3, "people": [{"person_id": [-1], "pose_keypoints_2d": kp,
                                                   "face_keypoints_2d": []} for kp, _ in people]}
                (root / f"{cam}_json").mkdir(parents=True, exist_ok=True)
                (root / f"{cam}_json" / f"{cam}_{f:012d}_keypoints.json").write_text(json.dumps(doc))
                expected[(cam, f)] = np.array([e for _, e in people]).reshape(-1, 25, 3)
        try:
            seq = read_openpose(root, rig, "body25" if give_skeleton else None)
        except InputError as exc:  # random poses may look like BODY_25B, or like both (skeletrack.io.layout)
            assert "not body25 as asked" in exc.message or "do not agree on one" in exc.message, exc
            return
        assert seq.rig.names == rig.names[:cameras]
        assert seq.skeleton.name in (("body25",) if give_skeleton else ("body25", "body25b"))
        assert seq.frames == sorted({f for _, f in expected})
        for f in seq.frames:
            for cam, poses in zip(seq.rig.names, seq[f].poses):
                want = expected.get((cam, f), np.zeros((0, 25, 3)))
                np.testing.assert_array_equal(poses, want)


@st.composite
def cameras(draw, names_strategy=names, max_cameras: int = 4) -> list[Camera]:
    labels = draw(st.lists(names_strategy, min_size=1, max_size=max_cameras, unique=True))
    out = []
    for name in labels:
        fx, fy = draw(finite(100, 5000)), draw(finite(100, 5000))
        K = np.array([[fx, 0, draw(finite(0, 4000))], [0, fy, draw(finite(0, 4000))], [0, 0, 1.0]])
        fisheye = draw(st.booleans())
        n_dist = draw(st.sampled_from([0, 4] if fisheye else [0, 4, 5, 8]))
        dist = np.array([draw(finite(-0.5, 0.5)) for _ in range(n_dist)])
        size = (draw(st.integers(0, 8000)), draw(st.integers(0, 8000)))
        t = np.array([draw(finite(-100, 100)) for _ in range(3)])
        out.append(Camera(name, K, rotation(draw(st.integers(0, 2**32 - 1))), t, dist, size, fisheye))
    return out


def assert_same_cameras(got: Rig, want: list[Camera]) -> None:
    assert got.names == tuple(c.name for c in want)
    for a, b in zip(got, want):
        np.testing.assert_allclose(a.K, b.K, rtol=1e-12)
        np.testing.assert_allclose(a.R, b.R, atol=1e-9)
        np.testing.assert_allclose(a.t, b.t, atol=1e-9)
        assert a.size == b.size and a.fisheye == b.fisheye


def _toml_floats(values) -> str:
    return "[" + ", ".join(repr(float(v)) for v in np.ravel(values)) + "]"


@MORE
@given(cams=cameras(), data=st.data())
def test_random_toml_calibrations_read_back(cams, data):
    """Hand-written Pose2Sim / anipose TOML with every optional form the reader accepts."""
    lines = []
    for i, cam in enumerate(cams):
        rvec = cv2.Rodrigues(cam.R)[0].ravel()
        as_matrix = data.draw(st.booleans(), label="rotation as a 3x3 matrix")
        lines += [f"[cam_{i}]", f'name = "{cam.name}"',
                  "matrix = [" + ", ".join(_toml_floats(row) for row in cam.K) + "]",
                  "rotation = " + ("[" + ", ".join(_toml_floats(r) for r in cam.R) + "]" if as_matrix
                                   else _toml_floats(rvec)),
                  f"translation = {_toml_floats(cam.t)}"]
        if cam.dist.size or data.draw(st.booleans(), label="empty distortions written"):
            lines.append(f"distortions = {_toml_floats(cam.dist)}")
        if cam.size != (0, 0) or data.draw(st.booleans(), label="size 0 0 written"):
            lines.append(f"size = [{cam.size[0]}, {cam.size[1]}]")
        if cam.fisheye or data.draw(st.booleans(), label="fisheye = false written"):
            lines.append(f"fisheye = {str(cam.fisheye).lower()}")
        lines.append("")
    lines += ["[metadata]", "adjusted = false", "error = 0.0", ""]
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "calib.toml"
        path.write_text("\n".join(lines))
        assert_same_cameras(read_calibration(path), cams)


@SOME
@given(cams=cameras(names_strategy=st.text(min_size=1, max_size=12).filter(lambda s: s.isprintable())))
def test_write_calibration_toml_reads_back(cams):
    """Any printable camera name (quotes, backslashes, 'metadata', non-ASCII) survives the writer."""
    with tempfile.TemporaryDirectory() as tmp:
        assert_same_cameras(read_calibration(write_calibration_toml(Rig(cams), Path(tmp) / "c.toml")), cams)


def _yml(key: str, m) -> str:
    m = np.atleast_2d(np.asarray(m, dtype=float))
    data = ", ".join(repr(float(v)) for v in m.ravel())
    return f"{key}: !!opencv-matrix\n   rows: {m.shape[0]}\n   cols: {m.shape[1]}\n   dt: d\n   data: [ {data} ]\n"


@SOME
@given(cams=cameras(names_strategy=st.from_regex(r"[A-Za-z0-9_]{1,8}", fullmatch=True)), data=st.data())
def test_random_opencv_calibrations_read_back(cams, data):
    cams = [Camera(c.name, c.K, c.R, c.t, c.dist, c.size) for c in cams]  # EasyMocap has no fisheye flag
    head = "%YAML:1.0\n---\nnames:\n" + "".join(f'   - "{c.name}"\n' for c in cams)
    intri, extri = head, head
    for c in cams:
        intri += _yml(f"K_{c.name}", c.K)
        if c.dist.size:
            column = data.draw(st.booleans(), label="distortion as a column")
            intri += _yml(f"dist_{c.name}", c.dist.reshape(-1, 1) if column else c.dist.reshape(1, -1))
        if c.size != (0, 0):
            intri += _yml(f"H_{c.name}", [[c.size[1]]]) + _yml(f"W_{c.name}", [[c.size[0]]])
        if data.draw(st.booleans(), label="R as a Rodrigues vector"):
            extri += _yml(f"R_{c.name}", cv2.Rodrigues(c.R)[0])
        else:
            extri += _yml(f"Rot_{c.name}", c.R)
        extri += _yml(f"T_{c.name}", c.t.reshape(3, 1))
    with tempfile.TemporaryDirectory() as tmp:
        (Path(tmp) / "intri.yml").write_text(intri)
        (Path(tmp) / "extri.yml").write_text(extri)
        assert_same_cameras(read_calibration(tmp), cams)


@st.composite
def reconstructions(draw) -> Reconstruction:
    skeleton = get_skeleton(draw(st.sampled_from(["body25", "coco17"])))
    J = skeleton.num_joints
    cams = tuple(draw(st.lists(names, min_size=1, max_size=4, unique=True)))
    frames = sorted(draw(st.sets(st.integers(-10, 10**6), max_size=6)))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    tracks = []
    for tid in draw(st.sets(st.integers(0, 10**6), max_size=4)):
        tf = np.array(sorted(rng.choice(frames, size=rng.integers(0, len(frames) + 1), replace=False))
                      if frames else [], dtype=np.int64)
        pts = rng.uniform(-1e3, 1e3, size=(len(tf), J, 3))
        pts[rng.random((len(tf), J)) < 0.2] = np.nan
        tracks.append(Track(tid, tf, pts))
    n = draw(st.integers(0, 8))
    assignments = np.column_stack([rng.integers(-5, 10**6, n), rng.integers(0, len(cams), n),
                                   rng.integers(0, 50, n), rng.integers(-1, 10**6, n)]).astype(np.int64)
    fps = draw(st.none() | finite(0.1, 1000))
    return Reconstruction(skeleton, cams, frames, tracks, assignments.reshape(-1, 4), fps,
                          swapped=rng.integers(0, 4, n).astype(np.uint8))


@MORE
@given(rec=reconstructions())
def test_random_reconstructions_read_back(rec):
    with tempfile.TemporaryDirectory() as tmp:
        got = read_reconstruction(write_reconstruction(rec, Path(tmp) / "out.json"))
    assert (got.skeleton.name, got.cameras, got.frames, got.fps) == (rec.skeleton.name, rec.cameras, rec.frames,
                                                                      rec.fps)
    np.testing.assert_array_equal(got.assignments, rec.assignments)
    np.testing.assert_array_equal(got.swapped, rec.swapped)
    assert [t.id for t in got.tracks] == [t.id for t in rec.tracks]
    for a, b in zip(got.tracks, rec.tracks):
        np.testing.assert_array_equal(a.frames, b.frames)
        np.testing.assert_allclose(a.points, b.points, atol=6e-7)  # written to the micrometre


# ================================================================================================
# Symmetries of the per-frame pipeline
# ================================================================================================

@functools.lru_cache(maxsize=None)
def scene(preset: str, seed: int):
    return make_scene(preset, seed=seed, frames=3)


scenes = st.tuples(st.sampled_from(["clean", "lab", "demo"]), st.integers(0, 7), st.integers(0, 2))


def skeleton_matching(a: np.ndarray, b: np.ndarray, atol: float = 1e-6) -> np.ndarray:
    """``perm`` with ``b[perm[k]]`` equal to ``a[k]`` (same NaN joints, coordinates within
    ``atol``) for every skeleton k; fails when the two sets of skeletons differ."""
    assert a.shape == b.shape, f"{len(a)} skeletons against {len(b)}"
    if not len(a):
        return np.zeros(0, dtype=np.intp)
    cost = np.empty((len(a), len(b)))
    for i, x in enumerate(a):
        for k, y in enumerate(b):
            same_nan = np.array_equal(np.isnan(x), np.isnan(y))
            cost[i, k] = np.nanmax(np.abs(x - y), initial=0.0) if same_nan else np.inf
    rows, cols = linear_sum_assignment(np.where(np.isfinite(cost), cost, 1e12))
    worst = cost[rows, cols].max()
    assert worst <= atol, f"skeletons differ by {worst:.3g} m"
    return cols


def relabel(labels: np.ndarray, perm: np.ndarray) -> np.ndarray:
    return np.where(labels >= 0, perm[np.maximum(labels, 0)], -1)


@MORE
@given(which=scenes, seed=st.integers(0, 2**32 - 1))
def test_pose_order_within_a_frame_changes_only_the_indices(which, seed):
    preset, scene_seed, t = which
    sc = scene(preset, scene_seed)
    frame = sc.detections[sc.frames[t]]
    rng = np.random.default_rng(seed)
    orders = [rng.permutation(len(p)) for p in frame.poses]
    shuffled = FrameDetections(frame.frame, tuple(p[o] for p, o in zip(frame.poses, orders)))
    base = reconstruct_frame(sc.rig, sc.skeleton, frame)
    out = reconstruct_frame(sc.rig, sc.skeleton, shuffled)
    perm = skeleton_matching(base.points, out.points)
    np.testing.assert_array_equal(out.status[perm], base.status)
    for lab, new, order in zip(base.labels, out.labels, orders):
        np.testing.assert_array_equal(new, relabel(lab[order], perm))  # pose i of out is pose order[i]


@MORE
@given(which=scenes, seed=st.integers(0, 2**32 - 1), new_names=st.lists(names, min_size=5, max_size=5, unique=True))
def test_camera_names_and_order_do_not_change_the_result(which, seed, new_names):
    preset, scene_seed, t = which
    sc = scene(preset, scene_seed)
    frame = sc.detections[sc.frames[t]]
    order = np.random.default_rng(seed).permutation(len(sc.rig))
    rig = Rig(dataclasses.replace(sc.rig[int(c)], name=new_names[i]) for i, c in enumerate(order))
    base = reconstruct_frame(sc.rig, sc.skeleton, frame)
    out = reconstruct_frame(rig, sc.skeleton, FrameDetections(frame.frame, tuple(frame.poses[c] for c in order)))
    perm = skeleton_matching(base.points, out.points)
    np.testing.assert_array_equal(out.status[perm], base.status)
    for i, c in enumerate(order):
        np.testing.assert_array_equal(out.labels[i], relabel(base.labels[c], perm))


@MORE
@given(which=scenes, rot_seed=st.integers(0, 2**32 - 1),
       shift_m=st.tuples(finite(-50, 50), finite(-50, 50), finite(-50, 50)))
def test_rigid_motion_of_the_world_moves_the_result_with_it(which, rot_seed, shift_m):
    """World points X -> Q X + s, cameras R -> R Q^T, t -> t - R Q^T s: the same images."""
    preset, scene_seed, t = which
    sc = scene(preset, scene_seed)
    frame = sc.detections[sc.frames[t]]
    Q, s = rotation(rot_seed), np.array(shift_m)
    rig = Rig(c.with_pose(c.R @ Q.T, c.t - c.R @ Q.T @ s) for c in sc.rig)
    base = reconstruct_frame(sc.rig, sc.skeleton, frame)
    out = reconstruct_frame(rig, sc.skeleton, frame)
    perm = skeleton_matching(base.points @ Q.T + s, out.points, atol=1e-6)
    np.testing.assert_array_equal(out.status[perm], base.status)
    for lab, new in zip(base.labels, out.labels):
        np.testing.assert_array_equal(new, relabel(lab, perm))


def track_matching(base: Reconstruction, out: Reconstruction) -> dict[int, int]:
    """``{base track id: out track id}`` pairing tracks over the same frames with the same points."""
    assert len(out.tracks) == len(base.tracks)
    perm = {}
    for frames in {tuple(tr.frames.tolist()) for tr in base.tracks}:
        a = [tr for tr in base.tracks if tuple(tr.frames.tolist()) == frames]
        b = [tr for tr in out.tracks if tuple(tr.frames.tolist()) == frames]
        match = skeleton_matching(np.stack([tr.points for tr in a]), np.stack([tr.points for tr in b]))
        perm.update({x.id: b[k].id for x, k in zip(a, match)})
    return perm


@SOME
@given(preset=st.sampled_from(["clean", "demo"]), scene_seed=st.integers(0, 3), seed=st.integers(0, 2**32 - 1))
def test_reconstruct_pose_order_changes_only_the_assignment_indices(preset, scene_seed, seed):
    """The whole pipeline (tracking included): the same tracks, and each pose keeps its track."""
    sc = scene(preset, scene_seed)
    rng = np.random.default_rng(seed)
    frames, orders = [], {}
    for f in sc.detections:
        orders[f.frame] = [rng.permutation(len(p)) for p in f.poses]
        frames.append(FrameDetections(f.frame, tuple(p[o] for p, o in zip(f.poses, orders[f.frame]))))
    base = reconstruct(sc.detections, NO_REFINE)
    out = reconstruct(DetectionSequence.from_frames(sc.rig, sc.skeleton, frames, fps=sc.detections.fps), NO_REFINE)
    perm = track_matching(base, out)
    track_of = {(f, c, d): k for f, c, d, k in out.assignments.tolist()}
    assert len(track_of) == len(base.assignments)
    for f, c, d, k in base.assignments.tolist():
        moved_to = int(np.flatnonzero(orders[f][c] == d)[0])  # where pose d of camera c went
        assert track_of[(f, c, moved_to)] == (perm[k] if k >= 0 else -1)


# ================================================================================================
# Geometry: round trips and degenerate configurations
# ================================================================================================

@st.composite
def ring_cameras(draw, distortion: bool = True) -> Rig:
    """2-6 cameras around the origin, spread in azimuth, looking at it (the ray angles stay wide)."""
    n = draw(st.integers(2, 6))
    start = draw(finite(0, 2 * np.pi))
    out = []
    for i in range(n):
        azimuth = start + 2 * np.pi * (i + 0.3 * draw(finite(-0.5, 0.5))) / max(n, 3)
        radius, height = draw(finite(3, 30)), draw(finite(-3, 8))
        cam = look_at(f"c{i}", (radius * np.cos(azimuth), radius * np.sin(azimuth), height), (0, 0, 0),
                      f=draw(finite(300, 3000)))
        if distortion and draw(st.booleans()):
            k1, k2 = draw(finite(-0.05, 0.05)), draw(finite(-0.01, 0.01))
            cam = Camera(cam.name, cam.K, cam.R, cam.t, [k1, k2, 0.0, 0.0, 0.0], cam.size)
        out.append(cam)
    return Rig(out)


@MORE
@given(rig=ring_cameras(), seed=st.integers(0, 2**32 - 1))
def test_project_then_triangulate_gives_the_points_back(rig, seed):
    X = np.random.default_rng(seed).uniform(-1, 1, size=(25, 3))
    poses = {c: np.column_stack([cam.project(X), np.ones(25)]) for c, cam in enumerate(rig)}
    out = triangulate_poses(rig, BODY25, poses, GEOMETRY)
    assert np.all(out.status == JointStatus.OK)
    np.testing.assert_allclose(out.points, X, atol=1e-6)
    assert np.all(out.inliers)


def assert_status_or_exact(out, X: np.ndarray, atol: float) -> None:
    """Each joint: OK and at its true place, or a failure status with NaN (never a wild point)."""
    ok = out.status == JointStatus.OK
    assert np.all(np.isin(out.status, [s.value for s in JointStatus]))
    assert np.all(np.isnan(out.points[~ok])) and not np.any(out.inliers[~ok])
    err = np.linalg.norm(out.points[ok] - X[ok], axis=1)
    assert np.all(err <= atol), f"OK joints off by up to {err.max():.3g} m"


@MORE
@given(distance_m=finite(2, 20), offset_m=finite(0, 5), lateral_m=finite(0, 0.05), seed=st.integers(0, 2**32 - 1))
def test_nearly_colinear_cameras(distance_m, offset_m, lateral_m, seed):
    """Camera b behind camera a on nearly the same line of sight (the same pose when both offsets
    are 0): joints whose rays meet at less than the minimum angle are DEGENERATE and NaN."""
    X = np.random.default_rng(seed).uniform(-0.3, 0.3, size=(25, 3))
    a = look_at("a", (distance_m, 0, 0), (0, 0, 0))
    b = look_at("b", (distance_m + offset_m, lateral_m, 0), (0, 0, 0))
    rig = Rig([a, b])
    poses = {c: np.column_stack([cam.project(X), np.ones(25)]) for c, cam in enumerate(rig)}
    out = triangulate_poses(rig, BODY25, poses, GEOMETRY)
    assert_status_or_exact(out, X, atol=1e-6)
    if offset_m == 0 and lateral_m == 0:
        assert np.all(out.status == JointStatus.DEGENERATE)


@MORE
@given(distance_m=st.floats(10, 1e7), baseline_m=finite(0.01, 2), seed=st.integers(0, 2**32 - 1))
def test_near_parallel_rays_of_a_far_point(distance_m, baseline_m, seed):
    X = np.random.default_rng(seed).uniform(-1, 1, size=(25, 3)) + [distance_m, 0, 0]
    target = (distance_m, 0, 0)
    rig = Rig([look_at("a", (0, -baseline_m / 2, 0), target), look_at("b", (0, baseline_m / 2, 0), target)])
    poses = {c: np.column_stack([cam.project(X), np.ones(25)]) for c, cam in enumerate(rig)}
    out = triangulate_poses(rig, BODY25, poses, GEOMETRY)
    assert_status_or_exact(out, X, atol=1e-6 * distance_m)
    angle_deg = np.degrees(baseline_m / distance_m)
    if angle_deg < 0.5:
        assert np.all(out.status == JointStatus.DEGENERATE)


@MORE
@given(distance_m=finite(2, 20), side_m=finite(1, 10), views_behind=st.integers(1, 2), seed=st.integers(0, 2**32 - 1))
def test_points_behind_a_camera(distance_m, side_m, views_behind, seed):
    """Cameras a (and c) see the mirror image of the points through their centre: the lines of
    sight meet behind them. Every joint is a failure with NaN, whatever the views in front say."""
    rng = np.random.default_rng(seed)
    X = rng.uniform(-0.3, 0.3, size=(25, 3)) + [distance_m, 0, 0]  # in front of a and c
    behind = -X  # behind a and c (at the origin), where the lines of sight meet
    a = look_at("a", (0, 0, 0), (1, 0, 0))
    b = look_at("b", (-distance_m, side_m, 0), (-distance_m, 0, 0))  # sees the points behind a
    cams = [a, b] + ([look_at("c", (0, 0, 1e-3), (1, 0, 1e-3))] if views_behind == 2 else [])
    rig = Rig(cams)
    poses = {0: np.column_stack([a.project(X), np.ones(25)]),
             1: np.column_stack([b.project(behind), np.ones(25)])}
    if views_behind == 2:
        poses[2] = np.column_stack([cams[2].project(X + [0, 0, 1e-3]), np.ones(25)])
    assert all(np.all(np.isfinite(p)) for p in poses.values())
    out = triangulate_poses(rig, BODY25, poses, GEOMETRY)
    assert np.all(out.status != JointStatus.OK)
    assert np.all(np.isnan(out.points)) and not np.any(out.inliers)
