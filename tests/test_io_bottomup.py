"""4D Association bottom-up detections (io.bottomup) and Shelf ground truth (io.shelf)."""

import json
import logging
import os
from pathlib import Path

import numpy as np
import pytest

from skeletrack.camera import Camera, Rig
from skeletrack.errors import InputError
from skeletrack.grouping import BODY25_PAF_LIMBS, GroupingParams
from skeletrack.io.bottomup import is_bottomup, read_bottomup, read_bottomup_file
from skeletrack.io.shelf import read_actors_gt_mat, read_shelf_gt
from skeletrack.structures import check_keypoints

log = logging.getLogger(__name__)

DATA = Path(os.environ.get("SKELETRACK_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))
SHELF = DATA / "shelf" / "4da"
ACTORS_GT = DATA / "shelf" / "tum" / "actorsGT.mat"
needs_shelf = pytest.mark.skipif(not (SHELF / "detection" / "0.txt").is_file(), reason=f"no Shelf data in {DATA}")
needs_actors = pytest.mark.skipif(not ACTORS_GT.is_file(), reason=f"no {ACTORS_GT}")

W, H = 101, 51  # pixels = normalised * (W - 1, H - 1): exact in binary for the values below


# ----- a constructed file ----------------------------------------------------------------------
def person_frame(xs, missing=()):
    """Frame of people at normalised x positions ``xs``: one candidate per person and joint,
    affinities linking each person's own candidates; joints in ``missing`` have no candidates."""
    n = [0 if j in missing else len(xs) for j in range(25)]
    cands = []
    for j in range(25):
        rows = [(x, 0.02 * (j + 1), 0.5 + 0.01 * j) for x in xs] if n[j] else []
        cands.append(np.array(rows, dtype=float).reshape(-1, 3))
    affs = [0.8 * np.eye(n[a], n[b]) for a, b in BODY25_PAF_LIMBS]
    return cands, affs


def write_detections(path, frames, header=None):
    """Write frames of (candidates, affinities) in the 4D Association layout."""
    lines = [header or f"4 {len(frames)}"]
    for cands, affs in frames:
        for c in cands:
            lines.append(str(len(c)))
            lines.extend(" ".join(f"{v:g}" for v in row) for row in np.asarray(c).reshape(-1, 3).T)
        for m in affs:
            lines.extend(" ".join(f"{v:g}" for v in row) for row in m)
    Path(path).write_text("\n".join(lines) + "\n")
    return Path(path)


def camera(name, size=(W, H)):
    return Camera(name, np.array([[100.0, 0, 50], [0, 100.0, 25], [0, 0, 1]]), np.eye(3), [0, 0, 5], size=size)


@pytest.fixture
def folder(tmp_path):
    d = tmp_path / "detection"
    d.mkdir()
    write_detections(d / "0.txt", [person_frame([0.25, 0.75]), person_frame([0.5], missing=range(19, 25))])
    write_detections(d / "1.txt", [person_frame([0.5]), person_frame([])])
    return d


def test_reads_and_groups_a_constructed_folder(folder, caplog):
    rig = Rig([camera("cam_00"), camera("cam_01"), camera("cam_02")])
    with caplog.at_level(logging.WARNING):
        seq = read_bottomup(folder, rig)
    assert "cam_02" in caplog.text  # no 2.txt: left out, with a log line
    assert seq.rig.names == ("cam_00", "cam_01")
    assert seq.frames == [0, 1] and seq.skeleton.name == "body25"
    f0, f1 = list(seq)
    assert [len(p) for p in f0.poses] == [2, 1] and [len(p) for p in f1.poses] == [1, 0]
    two = f0.poses[0]
    np.testing.assert_array_equal(two[:, :, 0], [[25.0] * 25, [75.0] * 25])  # x * (W - 1)
    np.testing.assert_allclose(two[0, :, 1], 0.02 * np.arange(1, 26) * (H - 1))
    np.testing.assert_allclose(two[0, :, 2], 0.5 + 0.01 * np.arange(25))
    feetless = f1.poses[0][0]
    assert np.all(feetless[19:, 2] == 0) and np.all(np.isnan(feetless[19:, :2]))
    assert np.all(feetless[:19, 2] > 0)
    for p in f0.poses + f1.poses:
        np.testing.assert_array_equal(check_keypoints(p, 25), p)
    assert seq[1].poses[1].shape == (0, 25, 3)
    with pytest.raises(KeyError):
        seq[2]


def test_cameras_named_by_the_files_numbers_and_parameters_reach_the_grouping(folder):
    rig = Rig([camera("1"), camera("0")])
    seq = read_bottomup(folder, rig, GroupingParams(min_joints=26))
    assert seq.rig.names == ("1", "0")
    assert all(len(p) == 0 for f in seq for p in f.poses)
    single = read_bottomup(folder / "1.txt", rig)
    assert single.rig.names == ("1",) and len(single[0].poses[0]) == 1


def test_read_bottomup_file_keeps_candidates_in_pixels(folder):
    frames = read_bottomup_file(folder / "0.txt", (W, H))
    assert len(frames) == 2
    assert len(frames[0].candidates) == 25 and len(frames[0].affinities) == 26
    np.testing.assert_array_equal(frames[0].candidates[3][:, 0], [25.0, 75.0])
    assert frames[1].affinities[BODY25_PAF_LIMBS.index((14, 19))].shape == (1, 0)


def test_is_bottomup(folder, tmp_path):
    assert is_bottomup(folder) and is_bottomup(folder / "0.txt")
    (tmp_path / "gt.txt").write_text("15 3\n0\n")
    assert not is_bottomup(tmp_path / "gt.txt")
    (tmp_path / "7.txt").write_text('{"json": 1}\n')
    assert not is_bottomup(tmp_path / "7.txt") and not is_bottomup(tmp_path)
    assert not is_bottomup(tmp_path / "absent")


def test_matching_errors(folder):
    with pytest.raises(InputError, match=r"1\.txt.*no camera"):
        read_bottomup(folder, Rig([camera("cam_00")]))
    with pytest.raises(InputError, match=r"several cameras"):
        read_bottomup(folder, Rig([camera("0"), camera("a1"), camera("b1")]))
    with pytest.raises(InputError, match=r"0\.txt.*no image size"):
        read_bottomup(folder, Rig([camera("0", size=(0, 0)), camera("1")]))
    with pytest.raises(InputError, match="no <camera>.txt"):
        read_bottomup(folder.parent, Rig([camera("0")]))


def _file_text(folder):
    return (folder / "0.txt").read_text()


@pytest.mark.parametrize(
    "edit, match",
    [
        (lambda t: t[: int(len(t) * 0.8)], r"truncated: ran out of numbers in frame 1"),
        (lambda t: t.replace("0.8", "abc", 1), r"'abc', not a finite number \(in frame 0\)"),
        (lambda t: t[: t.rindex("0.8")] + "nan" + t[t.rindex("0.8") + 3:], r"'nan'.*in frame 1"),
        (lambda t: "4\n", r"missing header"),
        (lambda t: t.replace("4 2", "4 2.5", 1), r"header must be two integers"),
        (lambda t: t.replace("4 2", "3 2", 1), r"unsupported skeleton type 3 \(COCO18\)"),
        (lambda t: t.replace("4 2", "4 3", 1), r"header says 3 frames but the file ends after 2"),
        (lambda t: t.replace("4 2", "4 1", 1), r"header says 1 frames but \d+ more numbers follow"),
        (lambda t: t.replace("4 2\n2", "4 2\n-2", 1), r"count of joint 0 in frame 0 is -2"),
        (lambda t: t.replace("4 2\n2", "4 2\n1.5", 1), r"count of joint 0 in frame 0 is 1.5"),
        (lambda t: t.replace("0.5 0.5", "0.5 2", 1), r"frame 0, joint 0: candidate scores"),
    ],
)
def test_malformed_files_raise_input_error_naming_file_and_frame(folder, edit, match):
    bad = folder / "0.txt"
    bad.write_text(edit(_file_text(folder)))
    with pytest.raises(InputError, match=match) as info:
        read_bottomup(folder, Rig([camera("0"), camera("1")]))
    assert info.value.path == str(bad)


def test_files_disagreeing_on_frames(folder):
    write_detections(folder / "1.txt", [person_frame([0.5])])
    with pytest.raises(InputError, match=r"disagree on the number of frames \(0.txt: 2, 1.txt: 1\)"):
        read_bottomup(folder, Rig([camera("0"), camera("1")]))


# ----- Shelf ground truth, constructed ---------------------------------------------------------
def write_gt(path, frames):
    """frames: list of [(id, (15, 3) xyz, (15,) valid), ...]."""
    lines = [f"15 {len(frames)}"]
    for people in frames:
        lines.append(str(len(people)))
        for pid, xyz, valid in people:
            lines.append(str(pid))
            block = np.vstack([np.asarray(xyz).T, valid])
            lines.extend(" ".join(f"{v:g}" for v in row) for row in block)
    Path(path).write_text("\n".join(lines) + "\n")
    return Path(path)


def test_read_shelf_gt_constructed(tmp_path):
    xyz = np.arange(45, dtype=float).reshape(15, 3)
    valid = np.ones(15)
    valid[13] = 0
    path = write_gt(tmp_path / "gt.txt", [[(2, xyz, valid), (0, xyz + 1, np.ones(15))], []])
    gt = read_shelf_gt(path)
    assert gt.frames.tolist() == [0, 1] and gt.person_frames() == 2
    ids, joints, hip = gt.at(0)
    assert ids.tolist() == [2, 0] and joints.shape == (2, 14, 3) and hip.shape == (2, 3)
    np.testing.assert_array_equal(joints[0, :13], xyz[:13])
    assert np.all(np.isnan(joints[0, 13]))
    np.testing.assert_array_equal(hip[1], xyz[14] + 1)
    assert gt.at(1)[1].shape == (0, 14, 3)
    assert gt.shifted(300).frames.tolist() == [300, 301]
    assert gt.skeleton.name == "shelf14"
    with pytest.raises(KeyError):
        gt.at(5)


@pytest.mark.parametrize(
    "edit, match",
    [
        (lambda t: t.replace("15 2", "14 2", 1), "header must be '15 <frame count>'"),
        (lambda t: t.replace("15 2", "15 3", 1), "the file ends in frame 2"),
        (lambda t: t[: len(t) // 2], "ran out of numbers in frame 0"),
        (lambda t: t.replace("\n2\n", "\nx\n", 1), "non-numeric token 'x'"),
        (lambda t: t.replace("\n0\n", "\n2\n", 1), "frame 0: repeated person id"),
        (lambda t: t + "1\n", "1 more numbers follow"),
    ],
)
def test_read_shelf_gt_malformed(tmp_path, edit, match):
    xyz = np.arange(45, dtype=float).reshape(15, 3)
    path = write_gt(tmp_path / "gt.txt", [[(2, xyz, np.ones(15)), (0, xyz, np.ones(15))], []])
    path.write_text(edit(path.read_text()))
    with pytest.raises(InputError, match=match) as info:
        read_shelf_gt(path)
    assert info.value.path == str(path)


def test_read_actors_gt_mat_errors(tmp_path):
    from scipy.io import savemat

    bad = tmp_path / "x.mat"
    bad.write_text("not a mat file")
    with pytest.raises(InputError, match="x.mat"):
        read_actors_gt_mat(bad)
    other = tmp_path / "other.mat"
    savemat(other, {"foo": np.ones(3)})
    with pytest.raises(InputError, match="no 'actor3D'"):
        read_actors_gt_mat(other)
    cells = np.empty((1, 1), dtype=object)
    frames = np.empty((2, 1), dtype=object)
    frames[0, 0] = np.ones((14, 3))
    frames[1, 0] = np.zeros((0, 0))
    cells[0, 0] = frames
    small = tmp_path / "small.mat"
    savemat(small, {"actor3D": cells})
    gt = read_actors_gt_mat(small, frames=[0, 1])
    assert [i.tolist() for i in gt.person_ids] == [[0], []]
    with pytest.raises(InputError, match="frames 0..1; asked for 0..5"):
        read_actors_gt_mat(small, frames=range(6))


# ----- the real Shelf data ---------------------------------------------------------------------
def shelf_rig():
    """The 4D Association Shelf cameras, built here from calibration.json (x_cam = R X + t)."""
    cal = json.loads((SHELF / "calibration.json").read_text())
    cams = []
    for name, c in cal.items():
        RT = np.array(c["RT"], dtype=float).reshape(3, 4)
        cams.append(Camera(name, np.array(c["K"], dtype=float).reshape(3, 3), RT[:, :3], RT[:, 3],
                           size=tuple(c["imgSize"])))
    return Rig(cams)


@needs_shelf
def test_shelf_detections_read_and_group():
    seq = read_bottomup(SHELF / "detection", shelf_rig())
    frames = list(seq)
    assert seq.frames == list(range(301)) and seq.rig.names == ("0", "1", "2", "3", "4")
    counts = np.array([[len(p) for p in f.poses] for f in frames])  # (301, 5)
    sizes = np.concatenate([(p[..., 2] > 0).sum(axis=1) for f in frames for p in f.poses])
    log.info("poses per view and frame: %s (mean %.2f)", np.bincount(counts.ravel()).tolist(), counts.mean())
    log.info("joints per pose: %s", np.bincount(sizes, minlength=26).tolist())
    assert counts.min() >= 1 and 2 <= np.median(counts) <= 4
    assert np.all(sizes >= 3)
    for f in frames[::50]:
        for p in f.poses:
            np.testing.assert_array_equal(check_keypoints(p, 25), p)
            xy = p[..., :2][p[..., 2] > 0]
            assert np.all((xy >= 0) & (xy <= [1031, 775]))


@needs_shelf
def test_shelf_grouped_poses_lie_on_the_projected_ground_truth():
    rig = shelf_rig()
    seq = read_bottomup(SHELF / "detection", rig)
    gt = read_shelf_gt(SHELF / "gt.txt")
    shelf = [0, 5, 6, 11, 8, 9]  # R/L ankle, R/L wrist, R/L shoulder in shelf14
    body = [11, 14, 4, 7, 2, 5]  # the same joints in BODY_25
    found = []
    for k in seq.frames:
        _, joints, _ = gt.at(k)
        poses = seq[k].poses
        for c, cam in enumerate(rig):
            uv = cam.project(joints[:, shelf])  # (P, 6, 2) px
            for p in range(len(uv)):
                if len(poses[c]) == 0:
                    found.append(False)
                    continue
                d = np.linalg.norm(poses[c][:, body, :2] - uv[p], axis=-1)  # (D, 6) px, NaN if undetected
                med = [np.median(row[np.isfinite(row)]) for row in d if np.isfinite(row).sum() >= 3]
                found.append(bool(med) and min(med) <= 30.0)
    share = float(np.mean(found))
    log.info("GT people x views with a grouped pose within 30 px: %.3f of %d", share, len(found))
    assert len(found) == 2550  # 510 person-frames x 5 views
    assert share > 0.8  # 0.91 measured; misses are mostly occlusions


@needs_shelf
def test_shelf_gt_txt():
    gt = read_shelf_gt(SHELF / "gt.txt")
    assert len(gt) == 301 and gt.person_frames() == 510
    assert np.bincount([len(i) for i in gt.person_ids]).tolist() == [22, 92, 143, 44]
    for joints, hip in zip(gt.joints, gt.mid_hip):
        np.testing.assert_allclose(hip, joints[:, [2, 3]].mean(axis=1), atol=1e-5)


@needs_shelf
@needs_actors
def test_shelf_gt_txt_equals_actors_gt_mat():
    gt = read_shelf_gt(SHELF / "gt.txt")
    mat = read_actors_gt_mat(ACTORS_GT)
    assert mat.frames.tolist() == list(range(300, 601))
    assert gt.shifted(300).frames.tolist() == mat.frames.tolist()
    for k in range(301):
        np.testing.assert_array_equal(gt.person_ids[k], mat.person_ids[k])
        np.testing.assert_allclose(gt.joints[k], mat.joints[k], atol=1e-5)
        np.testing.assert_allclose(gt.mid_hip[k], mat.mid_hip[k], atol=1e-5)
