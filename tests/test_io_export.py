"""Exports for other tools: OpenSim .trc (layout as OpenSim parses it, y-up rotation, names), C3D
through ezc3d, CSV and NPZ round trips, Pose2Sim's pose-3d naming, fps checks, atomic writes."""

from __future__ import annotations

import logging
import os
import re
from pathlib import Path

import numpy as np
import pytest

import skeletrack.io.export as export
from skeletrack.errors import InputError
from skeletrack.io import (
    read_c3d,
    read_csv,
    read_npz,
    read_trc,
    write_c3d,
    write_csv,
    write_npz,
    write_pose2sim_outputs,
    write_trc,
    write_trc_files,
)
from skeletrack.io.export import POSE2SIM_MARKERS, TRC_FROM_WORLD, point_table, pose2sim_persons
from skeletrack.skeleton import get_skeleton
from skeletrack.structures import Reconstruction, Track

FPS = 30.0


def make_rec(skeleton="halpe26", seed: int = 0, n_tracks: int = 2) -> Reconstruction:
    """Tracks with gaps, missing joints (the last joint too) and different frame ranges."""
    sk = get_skeleton(skeleton)
    rng = np.random.default_rng(seed)
    J = sk.num_joints
    tracks = []
    for k in range(n_tracks):
        frames = np.array([3, 4, 6, 7, 8][: 5 - (k % 2)], dtype=np.int64) + 2 * k
        points = sk.reference_pose()[None] + rng.normal(scale=0.05, size=(len(frames), J, 3)) + [k, 0.5 * k, 0]
        points[rng.random((len(frames), J)) < 0.15] = np.nan
        points[1, -1] = np.nan  # a missing last marker: the row must keep its width
        tracks.append(Track(k * 3 + 1, frames, points))
    frames = list(range(3, 3 + 2 * n_tracks + 6))
    return Reconstruction(sk, ("cam01", "cam02"), frames, tracks, np.zeros((0, 4), dtype=np.int64), FPS)


def opensim_tokenize(line: str, delims: str = "\t\r") -> list[str]:
    """OpenSim's FileAdapter::tokenize (4.x): empty fields kept, a trailing empty one dropped."""
    tokens, start = [], 0
    for i, ch in enumerate(line):
        if ch in delims:
            tokens.append(line[start:i].strip())
            start = i + 1
    if len(line) > start:
        tokens.append(line[start:].strip())
    return tokens


# ----- TRC --------------------------------------------------------------------------------------

def test_trc_layout_is_what_opensim_parses(tmp_path):
    rec = make_rec()
    track = rec.tracks[0]
    path = write_trc(track, rec.skeleton, tmp_path / "walk.trc", FPS)
    lines = path.read_text().split("\n")
    names = [POSE2SIM_MARKERS["halpe26"].get(j, j) for j in rec.skeleton.joints]
    M = len(names)
    n_rows = int(track.frames[-1] - track.frames[0] + 1)
    assert lines[0] == "PathFileType\t4\t(X/Y/Z)\twalk.trc"
    assert lines[1].split("\t") == ["DataRate", "CameraRate", "NumFrames", "NumMarkers", "Units", "OrigDataRate",
                                    "OrigDataStartFrame", "OrigNumFrames"]
    assert lines[2].split("\t") == ["30", "30", str(n_rows), str(M), "m", "30", str(track.frames[0]), str(n_rows)]
    # OpenSim drops empty labels, then wants Frame#, Time and NumMarkers names, then X1 Y1 Z1 ...
    assert [c for c in opensim_tokenize(lines[3]) if c] == ["Frame#", "Time"] + names
    assert [c for c in opensim_tokenize(lines[4]) if c] == [f"{a}{i}" for i in range(1, M + 1) for a in "XYZ"]
    assert lines[5] == ""
    rows = [ln for ln in lines[6:] if ln]
    assert len(rows) == n_rows and lines[-1] == ""
    for r, row in enumerate(rows):
        tokens = opensim_tokenize(row)
        assert len(tokens) == 2 + 3 * M  # OpenSim's RowLengthMismatch check, even with the last marker empty
        assert tokens[0] == str(r + 1)
        assert float(tokens[1]) == pytest.approx((track.frames[0] + r) / FPS, abs=1e-9)
    gap = int(np.setdiff1d(np.arange(track.frames[0], track.frames[-1] + 1), track.frames)[0] - track.frames[0])
    assert opensim_tokenize(rows[gap])[2:] == [""] * (3 * M)  # a frame the track skips: all markers empty
    assert opensim_tokenize(rows[1])[-3:] == ["", "", ""]


def test_trc_round_trip_in_the_y_up_frame(tmp_path):
    rec = make_rec()
    for track in rec.tracks:
        path = write_trc(track, rec.skeleton, tmp_path / f"t{track.id}.trc", FPS)
        got = read_trc(path)
        assert got.markers[rec.skeleton.index("MidHip")] == "Hip"
        assert got.markers[rec.skeleton.index("HeadTop")] == "Head"
        assert got.rate == FPS and got.units == "m" and got.orig_start_frame == track.frames[0]
        rows = track.frames - track.frames[0]
        np.testing.assert_array_equal(got.frame_numbers, np.arange(1, len(got.times) + 1))
        np.testing.assert_allclose(got.times, (track.frames[0] + np.arange(len(got.times))) / FPS, atol=1e-9)
        want = track.points @ TRC_FROM_WORLD.T
        np.testing.assert_allclose(got.points[rows], want, rtol=0, atol=5.1e-7)  # 6 decimals
        np.testing.assert_array_equal(np.isnan(got.points[rows]), np.isnan(want))
        skipped = np.setdiff1d(np.arange(len(got.times)), rows)
        assert np.all(np.isnan(got.points[skipped]))


def test_trc_axes_follow_pose2sim_zup2yup(tmp_path):
    assert np.allclose(TRC_FROM_WORLD @ TRC_FROM_WORLD.T, np.eye(3)) and np.linalg.det(TRC_FROM_WORLD) == 1.0
    sk = get_skeleton("coco17")
    pts = np.full((1, sk.num_joints, 3), np.nan)
    pts[0, 0] = [1.0, 2.0, 3.0]  # world z up
    track = Track(0, np.array([10]), pts)
    got = read_trc(write_trc(track, sk, tmp_path / "a.trc", 25))
    np.testing.assert_allclose(got.points[0, 0], [2.0, 3.0, 1.0])  # (X, Y, Z) = (y, z, x): height is Y
    got = read_trc(write_trc(track, sk, tmp_path / "b.trc", 25, y_up=False, marker_names="joints"))
    np.testing.assert_allclose(got.points[0, 0], [1.0, 2.0, 3.0])
    assert got.markers == sk.joints and got.times[0] == pytest.approx(0.4)


@pytest.mark.parametrize("skeleton, renamed", [
    ("body25", {"MidHip": "CHip"}), ("body25b", {"UpperNeck": "Neck", "HeadTop": "Head"}),
    ("halpe26", {"MidHip": "Hip", "HeadTop": "Head"}), ("coco133", {}),
])
def test_trc_marker_names(tmp_path, skeleton, renamed):
    rec = make_rec(skeleton, n_tracks=1)
    got = read_trc(write_trc(rec.tracks[0], skeleton, tmp_path / "a.trc", FPS))
    assert got.markers == tuple(renamed.get(j, j) for j in get_skeleton(skeleton).joints)
    got = read_trc(write_trc(rec.tracks[0], skeleton, tmp_path / "b.trc", FPS, marker_names={"Nose": "NOSE"}))
    assert got.markers[0] == "NOSE"
    with pytest.raises(ValueError, match="marker names must be unique"):
        write_trc(rec.tracks[0], skeleton, tmp_path / "c.trc", FPS, marker_names={"Nose": "LEye"})


@pytest.mark.parametrize("fps", [None, 0, -30, float("nan"), float("inf"), "30", True])
def test_writers_check_fps(tmp_path, fps):
    rec = make_rec()
    with pytest.raises(ValueError, match="fps"):
        write_trc(rec.tracks[0], rec.skeleton, tmp_path / "a.trc", fps)
    with pytest.raises(ValueError, match="fps"):
        write_trc_files(rec, tmp_path, fps)
    with pytest.raises(ValueError, match="fps"):
        write_pose2sim_outputs(rec, tmp_path, fps)
    with pytest.raises(ValueError, match="fps"):
        write_c3d(rec, tmp_path / "a.c3d", fps)
    if fps is not None:  # optional for CSV and NPZ, but checked when given
        with pytest.raises(ValueError, match="fps"):
            write_csv(rec, tmp_path / "a.csv", fps)
        with pytest.raises(ValueError, match="fps"):
            write_npz(rec, tmp_path / "a.npz", fps)
    assert not any(tmp_path.iterdir())


def test_malformed_tracks(tmp_path):
    sk = get_skeleton("coco17")
    with pytest.raises(ValueError, match=r"track 4: points must be \(2, 17, 3\); got \(2, 25, 3\)"):
        write_trc(Track(4, np.array([0, 1]), np.zeros((2, 25, 3))), sk, tmp_path / "a.trc", FPS)
    with pytest.raises(ValueError, match="strictly increasing"):
        write_trc(Track(4, np.array([1, 1]), np.zeros((2, 17, 3))), sk, tmp_path / "a.trc", FPS)
    with pytest.raises(ValueError, match="no frame"):
        write_trc(Track(4, np.zeros(0, dtype=np.int64), np.zeros((0, 17, 3))), sk, tmp_path / "a.trc", FPS)
    rec = make_rec()
    rec.tracks[1].id = rec.tracks[0].id
    with pytest.raises(ValueError, match="track ids must be unique"):
        write_npz(rec, tmp_path / "a.npz")


def test_trc_files_one_per_track(tmp_path, caplog):
    rec = make_rec(n_tracks=3)
    rec.tracks[2].points[:] = np.nan
    with caplog.at_level(logging.INFO):
        paths = write_trc_files(rec, tmp_path / "out", FPS, stem="walk")
    assert [p.name for p in paths] == ["walk_track1.trc", "walk_track4.trc"]
    assert "track 7 has no triangulated point" in caplog.text
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["walk_track1.trc", "walk_track4.trc"]


def test_pose2sim_outputs(tmp_path, caplog):
    project = tmp_path / "Demo_MultiPerson"
    (project / "pose-3d").mkdir(parents=True)
    (project / "pose-3d" / "old_P9_0-5.trc").write_text("x")
    rec = make_rec()
    with caplog.at_level(logging.WARNING):
        paths = write_pose2sim_outputs(rec, project, FPS)
    # Pose2Sim's names: persons from 1 (no assignments: by first frame), the range end-exclusive.
    assert [p.name for p in paths] == ["Demo_MultiPerson_P1_3-9.trc", "Demo_MultiPerson_P2_5-10.trc"]
    assert all(p.parent == project / "pose-3d" for p in paths)
    assert "1 other .trc files (old_P9_0-5.trc" in caplog.text
    got = read_trc(paths[1])
    assert got.orig_start_frame == 5 and got.name == "Demo_MultiPerson_P2_5-10.trc"
    assert (project / "pose-3d" / "old_P9_0-5.trc").read_text() == "x"


def test_pose2sim_persons_most_observed_first():
    """P1 is the track most 2D poses fed; ties go to the earlier first frame, then the lower id."""
    rec = make_rec(n_tracks=3)  # ids 1, 4, 7; first frames 3, 5, 7
    assert pose2sim_persons(rec) == {1: 1, 4: 2, 7: 3}
    rec.assignments = np.array([[5, 0, 0, 4], [6, 0, 0, 4], [7, 1, 0, 7], [7, 1, 1, -1]], dtype=np.int64)
    assert pose2sim_persons(rec) == {4: 1, 7: 2, 1: 3}
    rec.tracks[2].points[:] = np.nan  # no point: no person, no file
    assert pose2sim_persons(rec) == {4: 1, 1: 2}


def test_read_trc_rejects_other_files(tmp_path):
    path = tmp_path / "a.trc"
    path.write_text("hello\nworld\n\n\n\n")
    with pytest.raises(InputError, match=re.escape(str(path)) + ".*PathFileType"):
        read_trc(path)
    good = write_trc(make_rec().tracks[0], "halpe26", tmp_path / "b.trc", FPS)
    lines = good.read_text().split("\n")
    lines[7] = lines[7].replace("\t", "\t\t", 1)
    good.write_text("\n".join(lines))
    with pytest.raises(InputError, match="row 2 has"):
        read_trc(good)


# ----- C3D --------------------------------------------------------------------------------------

def test_c3d_round_trip(tmp_path):
    ezc3d = pytest.importorskip("ezc3d")
    rec = make_rec()
    path = write_c3d(rec, tmp_path / "out.c3d", FPS)
    raw = ezc3d.c3d(str(path))
    point = raw["parameters"]["POINT"]
    assert point["UNITS"]["value"] == ["mm"]
    assert point["RATE"]["value"][0] == pytest.approx(FPS)
    assert point["X_SCREEN"]["value"] == ["+X"] and point["Y_SCREEN"]["value"] == ["+Z"]
    assert raw["header"]["points"]["first_frame"] == rec.frames[0]  # C3D frame = input frame + 1
    labels = [f"track{t.id}_{j}" for t in rec.tracks for j in rec.skeleton.joints]
    assert list(point["LABELS"]["value"]) == labels
    table = point_table(rec)
    residuals = raw["data"]["meta_points"]["residuals"][0]  # (P, F)
    got = read_c3d(path)
    assert got.labels == tuple(labels) and got.fps == pytest.approx(FPS) and got.units == "mm"
    np.testing.assert_array_equal(got.frames, np.arange(rec.frames[0], rec.frames[-1] + 1))
    want = table.points.reshape(len(table.frames), -1, 3)
    np.testing.assert_allclose(got.points, want, rtol=0, atol=1e-6)  # float32 millimetres
    missing = np.isnan(want).any(axis=2)
    np.testing.assert_array_equal(np.isnan(got.points).any(axis=2), missing)
    np.testing.assert_array_equal(residuals.T < 0, missing)  # missing joints are invalid, residual -1
    np.testing.assert_allclose(raw["data"]["points"][:3].transpose(2, 1, 0)[~missing], want[~missing] * 1000,
                               rtol=1e-6)


def test_c3d_more_than_255_points(tmp_path):
    pytest.importorskip("ezc3d")
    rec = make_rec("body25", n_tracks=12)  # 300 points: C3D's LABELS2 continuation
    got = read_c3d(write_c3d(rec, tmp_path / "many.c3d", 25))
    assert len(got.labels) == 300 and got.labels[-1] == "track34_RHeel"
    np.testing.assert_allclose(got.points, point_table(rec).points.reshape(len(got.frames), 300, 3), atol=1e-6)


def test_c3d_without_ezc3d(tmp_path, monkeypatch):
    import builtins
    real_import = builtins.__import__

    def no_ezc3d(name, *args, **kwargs):
        if name == "ezc3d":
            raise ImportError("no module named ezc3d")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_ezc3d)
    with pytest.raises(ImportError, match=re.escape('pip install "skeletrack[c3d]"')):
        write_c3d(make_rec(), tmp_path / "a.c3d", FPS)
    assert not any(tmp_path.iterdir())


# ----- CSV and NPZ ------------------------------------------------------------------------------

def test_csv_round_trip(tmp_path):
    rec = make_rec()
    path = write_csv(rec, tmp_path / "out.csv", FPS)
    lines = path.read_text().splitlines()
    J = rec.skeleton.num_joints
    assert lines[0] == "frame,time,track,joint,x,y,z"
    assert len(lines) - 1 == sum(len(t) for t in rec.tracks) * J
    first = rec.tracks[0]
    assert lines[1].startswith(f"{first.frames[0]},{first.frames[0] / FPS:.9f},{first.id},Nose,")
    missing_row = 1 + J * 1 + (J - 1)  # track 1, its second frame, last joint: empty x, y, z
    assert lines[missing_row].endswith(f",{first.id},RHeel,,,")
    got, want = read_csv(path), point_table(rec)
    np.testing.assert_array_equal(got.frames, want.frames[want.present.any(axis=1)])
    np.testing.assert_array_equal(got.track_ids, want.track_ids)
    assert got.joints == want.joints and got.fps == pytest.approx(FPS)
    keep = want.present.any(axis=1)
    np.testing.assert_array_equal(got.present, want.present[keep])
    np.testing.assert_allclose(got.points, want.points[keep], rtol=0, atol=5.1e-7)
    np.testing.assert_array_equal(np.isnan(got.points), np.isnan(want.points[keep]))


def test_csv_without_fps_has_no_time(tmp_path):
    rec = make_rec()
    path = write_csv(rec, tmp_path / "out.csv")
    assert path.read_text().splitlines()[0] == "frame,track,joint,x,y,z"
    got = read_csv(path)
    assert got.fps is None
    np.testing.assert_allclose(got.points, point_table(rec).points[point_table(rec).present.any(axis=1)], atol=5.1e-7)


def test_npz_round_trip(tmp_path):
    rec = make_rec()
    path = write_npz(rec, tmp_path / "out.npz", fps=25)
    with np.load(path, allow_pickle=False) as z:
        assert z["points"].shape == (len(rec.frames), 2, rec.skeleton.num_joints, 3)
        assert z["points"].dtype == np.float64 and str(z["units"]) == "m" and float(z["fps"]) == 25
        assert list(z["joints"]) == list(rec.skeleton.joints)
    got, want = read_npz(path), point_table(rec, 25)
    for name in ("frames", "track_ids", "points", "present"):
        np.testing.assert_array_equal(getattr(got, name), getattr(want, name))  # exact, NaN == NaN
    assert got.joints == want.joints and got.fps == 25 and got.skeleton == "halpe26"
    rec.fps = None
    assert read_npz(write_npz(rec, tmp_path / "nofps.npz")).fps is None
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(InputError, match="bad.npz.*not a readable .npz"):
        read_npz(tmp_path / "bad.npz")


def test_point_table_grid():
    rec = make_rec()
    table = point_table(rec)
    np.testing.assert_array_equal(table.frames, np.arange(3, 13))
    assert table.present.sum() == sum(len(t) for t in rec.tracks)
    t = rec.tracks[1]
    np.testing.assert_array_equal(table.points[np.searchsorted(table.frames, t.frames), 1], t.points)
    assert not table.present[0, 1] and np.all(np.isnan(table.points[0, 1]))


# ----- atomic writes ----------------------------------------------------------------------------

WRITERS = {
    "trc": lambda rec, p: write_trc(rec.tracks[0], rec.skeleton, p, FPS),
    "csv": lambda rec, p: write_csv(rec, p, FPS),
    "npz": lambda rec, p: write_npz(rec, p),
    "c3d": lambda rec, p: write_c3d(rec, p, FPS),
}


@pytest.mark.parametrize("fmt", sorted(WRITERS))
def test_interrupted_write_keeps_the_old_file(tmp_path, monkeypatch, fmt):
    if fmt == "c3d":
        pytest.importorskip("ezc3d")
    write = WRITERS[fmt]
    path = tmp_path / "out.file"
    path.write_text("old")

    def fail(src, dst):
        raise KeyboardInterrupt

    monkeypatch.setattr(os, "replace", fail)  # what every atomic write ends with (io._util)
    with pytest.raises(KeyboardInterrupt):
        write(make_rec(), path)
    assert path.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["out.file"]  # no temporary file left


def test_atomic_write_bytes_keeps_mode(tmp_path):
    path = tmp_path / "a.bin"
    path.write_bytes(b"old")
    path.chmod(0o640)
    export.atomic_write_bytes(path, b"new")
    assert path.read_bytes() == b"new" and (path.stat().st_mode & 0o777) == 0o640
    assert Path(export.atomic_write_bytes(tmp_path / "sub" / "b.bin", b"x")).read_bytes() == b"x"
