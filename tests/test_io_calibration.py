"""Calibration readers and the TOML writer: every format from a file written here from known
cameras, round trips, real-data cross-checks (skipped without the data folder) and malformed input.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

import cv2
import numpy as np
import pytest

from skeletrack.camera import Camera, Rig
from skeletrack.errors import InputError
from skeletrack.io import CALIBRATION_FORMATS, read_calibration, write_calibration_toml

DATA = Path(os.environ.get("SKELETRACK_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))


def _rotation(rng: np.random.Generator) -> np.ndarray:
    return cv2.Rodrigues(rng.normal(size=3) * 1.2)[0]


@pytest.fixture
def rig() -> Rig:
    """Three cameras on a circle looking at the origin, with distortion and distinct intrinsics."""
    rng = np.random.default_rng(0)
    cams = []
    for i in range(3):
        K = np.array([[1000.0 + 37 * i, 0.5 * i, 960.0 + i], [0.0, 1010.0 + 11 * i, 540.0 - 3 * i], [0, 0, 1]])
        R = _rotation(rng)
        t = rng.normal(size=3) + [0, 0, 4]
        dist = rng.normal(size=4) * 0.01
        cams.append(Camera(f"cam_{i + 1:02d}", K, R, t, dist, (1920, 1080)))
    return Rig(cams)


def _points(n: int = 50, seed: int = 1) -> np.ndarray:
    """(n, 3) world points in front of the test cameras (metres)."""
    rng = np.random.default_rng(seed)
    return rng.uniform(-1, 1, size=(n, 3))


def assert_same_cameras(a: Rig, b: Rig, *, atol: float = 1e-9, dist: bool = True, size: bool = True) -> None:
    assert a.names == b.names
    for ca, cb in zip(a, b):
        np.testing.assert_allclose(ca.K, cb.K, atol=atol * 1e3)
        np.testing.assert_allclose(ca.R, cb.R, atol=atol)
        np.testing.assert_allclose(ca.t, cb.t, atol=atol)
        if dist:
            n = max(ca.dist.size, cb.dist.size)
            np.testing.assert_allclose(np.pad(ca.dist, (0, n - ca.dist.size)),
                                       np.pad(cb.dist, (0, n - cb.dist.size)), atol=atol)
        if size:
            assert ca.size == cb.size
        assert ca.fisheye == cb.fisheye


def raises(path: Path, what: str):
    """``pytest.raises(InputError)`` whose message names the file ``path`` and matches ``what``."""
    return pytest.raises(InputError, match=re.escape(path.name) + ".*" + what)


# ----- sample writers (from known cameras) -------------------------------------------------------

def write_opencv(rig: Rig, folder: Path, *, rodrigues_only: bool = False, sizes: bool = False) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    fi = cv2.FileStorage(str(folder / "intri.yml"), cv2.FILE_STORAGE_WRITE)
    fe = cv2.FileStorage(str(folder / "extri.yml"), cv2.FILE_STORAGE_WRITE)
    fi.write("names", list(rig.names))
    fe.write("names", list(rig.names))
    for cam in rig:
        fi.write(f"K_{cam.name}", cam.K)
        fi.write(f"dist_{cam.name}", np.r_[cam.dist, 0.0].reshape(1, 5))
        if sizes:
            fi.write(f"H_{cam.name}", cam.size[1])
            fi.write(f"W_{cam.name}", cam.size[0])
        fe.write(f"R_{cam.name}", cv2.Rodrigues(np.ascontiguousarray(cam.R))[0])
        if not rodrigues_only:
            fe.write(f"Rot_{cam.name}", cam.R)
        fe.write(f"T_{cam.name}", cam.t.reshape(3, 1))
    fi.release()
    fe.release()


def four_da(rig: Rig) -> dict:
    return {
        str(i): {"K": cam.K.reshape(-1).tolist(), "RT": np.hstack([cam.R, cam.t[:, None]]).reshape(-1).tolist(),
                 "imgSize": list(cam.size)}
        for i, cam in enumerate(rig)
    }


def voxelpose(rig: Rig) -> dict:
    out = {}
    for cam in rig:
        k1, k2, p1, p2 = cam.dist
        out[cam.name] = {
            "R": cam.R.tolist(), "T": (cam.center * 1000).reshape(3, 1).tolist(),
            "fx": cam.K[0, 0], "fy": cam.K[1, 1], "cx": cam.K[0, 2], "cy": cam.K[1, 2],
            "k": [[k1], [k2], [0.0]], "p": [[p1], [p2]],
        }
    return out


def panoptic(rig: Rig) -> dict:
    return {"calibDataSource": "test", "cameras": [
        {"name": cam.name, "type": "hd", "resolution": list(cam.size), "K": cam.K.tolist(),
         "distCoef": np.r_[cam.dist, 0.0].tolist(), "R": cam.R.tolist(), "t": (cam.t * 100).reshape(3, 1).tolist()}
        for cam in rig
    ]}


def zero_skew(rig: Rig) -> Rig:
    """The rig with K[0, 1] = 0 (formats that store fx, fy, cx, cy only)."""
    out = []
    for c in rig:
        K = c.K.copy()
        K[0, 1] = 0
        out.append(Camera(c.name, K, c.R, c.t, c.dist, c.size))
    return Rig(out)


# ----- round trips and every format --------------------------------------------------------------

def test_toml_round_trip(rig, tmp_path):
    path = write_calibration_toml(rig, tmp_path / "calib" / "Calib_board.toml")
    assert path == tmp_path / "calib" / "Calib_board.toml"
    assert [p.name for p in path.parent.iterdir()] == ["Calib_board.toml"]  # no temporary file left
    text = path.read_text()
    assert "[metadata]" in text and "adjusted = false" in text and "error = 0.0" in text
    back = read_calibration(path)
    assert_same_cameras(rig, back)
    for fmt in (None, "toml"):  # the folder holding it works too
        assert_same_cameras(rig, read_calibration(path.parent, format=fmt))


def test_toml_round_trip_odd_names_and_fisheye(tmp_path):
    K = np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]])
    cams = [
        Camera("metadata", K, np.eye(3), [0, 0, 1], [0.1, 0.01, 0.001, 1e-4], (640, 480), fisheye=True),
        Camera('cam "2" / left', K, np.eye(3), [0, 0, 2], np.zeros(8), (640, 480)),
        Camera("cam_00", K, np.eye(3), [0, 0, 3], [0.1, 0, 0, 0, 0.2], (640, 480)),
    ]
    rig = Rig(cams)
    back = read_calibration(write_calibration_toml(rig, tmp_path / "c.toml"))
    assert_same_cameras(rig, back)
    assert back["cam_00"].dist.size == 5 and back['cam "2" / left'].dist.size == 4


def test_toml_overwrite_is_atomic(rig, tmp_path, monkeypatch):
    path = write_calibration_toml(rig, tmp_path / "c.toml")
    before = path.read_text()

    def crash(*args):
        raise KeyboardInterrupt

    monkeypatch.setattr(os, "replace", crash)
    with pytest.raises(KeyboardInterrupt):
        write_calibration_toml(rig[:1], path)
    assert path.read_text() == before
    assert [p.name for p in tmp_path.iterdir()] == ["c.toml"]


def test_pose2sim_toml_written_by_hand(tmp_path):
    path = tmp_path / "Calib_scene.toml"
    path.write_text(
        '[cam_01]\nname = "cam01"\nsize = [ 1920.0, 1080.0]\n'
        "matrix = [ [ 1500.0, 0.0, 959.5], [ 0.0, 1500.0, 539.5], [ 0.0, 0.0, 1.0]]\n"
        "distortions = [ -0.05, 0.01, 0.0, 0.0]\nrotation = [ 0.0, 0.0, 0.0]\n"
        "translation = [ 0.1, 0.2, 3.0]\nfisheye = false\n\n"
        "[cam_02]\nsize = [ 1920.0, 1080.0]\n"
        "matrix = [ [ 1500.0, 0.0, 959.5], [ 0.0, 1500.0, 539.5], [ 0.0, 0.0, 1.0]]\n"
        "distortions = [ 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]\n"
        "rotation = [ 0.0, 1.5707963267948966, 0.0]\ntranslation = [ 0.0, 0.0, 3.0]\nfisheye = false\n\n"
        "[metadata]\nadjusted = false\nerror = 0.0\n"
    )
    rig = read_calibration(path)
    assert rig.names == ("cam01", "cam_02")  # the name key, else the section name
    assert rig[0].size == (1920, 1080)
    np.testing.assert_allclose(rig[0].t, [0.1, 0.2, 3.0])
    np.testing.assert_allclose(rig[1].R, [[0, 0, 1], [0, 1, 0], [-1, 0, 0]], atol=1e-12)
    assert rig[1].dist.size == 8


@pytest.mark.parametrize("variant", ["both", "rodrigues_only", "sizes"])
def test_opencv_yaml(rig, tmp_path, variant):
    write_opencv(rig, tmp_path / "calib", rodrigues_only=variant == "rodrigues_only", sizes=variant == "sizes")
    for path in (tmp_path / "calib", tmp_path / "calib" / "intri.yml", tmp_path / "calib" / "extri.yml"):
        back = read_calibration(path)
        assert_same_cameras(rig, back, atol=1e-7, size=False)
        assert all(c.size == ((1920, 1080) if variant == "sizes" else (0, 0)) for c in back)
    assert_same_cameras(rig, read_calibration(tmp_path / "calib", format="opencv"), atol=1e-7, size=False)


def test_opencv_yaml_easymocap_header(tmp_path):
    """A file as EasyMocap writes it (``%YAML:1.0``), read by cv2.FileStorage."""
    (tmp_path / "intri.yml").write_text(
        '%YAML:1.0\n---\nnames:\n  - "01"\nK_01: !!opencv-matrix\n  rows: 3\n  cols: 3\n  dt: d\n'
        "  data: [1000., 0., 640., 0., 1000., 360., 0., 0., 1.]\n"
        "dist_01: !!opencv-matrix\n  rows: 5\n  cols: 1\n  dt: d\n  data: [0.1, 0.01, 0., 0., 0.]\n"
    )
    (tmp_path / "extri.yml").write_text(
        '%YAML:1.0\n---\nnames:\n  - "01"\nR_01: !!opencv-matrix\n  rows: 3\n  cols: 1\n  dt: d\n'
        "  data: [0., 0., 0.]\nT_01: !!opencv-matrix\n  rows: 3\n  cols: 1\n  dt: d\n  data: [0.5, 0., 2.]\n"
    )
    rig = read_calibration(tmp_path)
    assert rig.names == ("01",)
    np.testing.assert_allclose(rig[0].t, [0.5, 0, 2])
    np.testing.assert_allclose(rig[0].dist, [0.1, 0.01, 0, 0, 0])


@pytest.mark.parametrize("sep", [",", " ", "\t"])
def test_projection_matrices(rig, tmp_path, sep):
    rig = Rig(c.with_pose(c.R, c.t) for c in zero_skew(rig))
    for i, cam in enumerate(rig):
        P = cam.P * (-2.5 if i == 1 else 1.0)  # any scale and sign
        (tmp_path / f"P{i * 5}.txt").write_text("\n".join(sep.join(f"{v:.17g}" for v in row) for row in P) + "\n")
    (tmp_path / "Camera0.cal").write_text("ignored")
    back = read_calibration(tmp_path)
    assert back.names == ("0", "5", "10")  # sorted by number, leading P dropped
    X = _points()
    for a, b in zip(rig, back):
        np.testing.assert_allclose(a.project(X, distort=False), b.project(X), atol=1e-6)
        np.testing.assert_allclose(a.center, b.center, atol=1e-9)
        assert b.size == (0, 0)
    one = read_calibration(tmp_path / "P5.txt")
    assert one.names == ("5",)
    (tmp_path / "P5.txt").rename(tmp_path / "Pleft.txt")
    assert read_calibration(tmp_path / "Pleft.txt", format="pmat").names == ("Pleft",)


def test_4d_association_json(rig, tmp_path):
    data = four_da(rig)
    data["2"]["distCoeff"] = rig[2].dist.tolist()
    path = tmp_path / "calibration.json"
    path.write_text(json.dumps(data, indent=1))
    for fmt in (None, "4da"):
        back = read_calibration(path, format=fmt)
        assert back.names == ("0", "1", "2")
        expected = Rig(Camera(str(i), c.K, c.R, c.t, c.dist if i == 2 else (), c.size) for i, c in enumerate(rig))
        assert_same_cameras(expected, back)
    assert_same_cameras(expected, read_calibration(tmp_path))  # folder with one JSON file


def test_voxelpose_json(rig, tmp_path):
    rig = zero_skew(rig)
    path = tmp_path / "calibration_x.json"
    path.write_text(json.dumps(voxelpose(rig)))
    back = read_calibration(path)
    assert_same_cameras(rig, back, size=False)
    X = _points()
    np.testing.assert_allclose(rig.project(X), back.project(X), atol=1e-6)
    assert back[0].dist.size == 5


def test_panoptic_json(rig, tmp_path):
    path = tmp_path / "calibration_171204_pose1.json"
    path.write_text(json.dumps(panoptic(rig)))
    for fmt in (None, "panoptic"):
        assert_same_cameras(rig, read_calibration(path, format=fmt))


# ----- real data ----------------------------------------------------------------------------------

def _shelf_points(rig: Rig, n: int = 2000) -> np.ndarray:
    """Random points of the shelf volume (x, y in [-2, 2] m, z in [0, 2] m) seen by every camera.

    The box's corners lie behind camera 0 or a few centimetres from it, where the 5 significant
    digits of the TUM P*.txt files alone move the projection by up to 0.4 px.
    """
    rng = np.random.default_rng(7)
    X = np.column_stack([rng.uniform(-2, 2, n), rng.uniform(-2, 2, n), rng.uniform(0, 2, n)])
    seen = np.all([c.in_front(X) & c.in_image(c.project(X)) for c in rig], axis=0)
    assert seen.sum() > 200
    return X[seen]


@pytest.mark.skipif(not (DATA / "shelf").is_dir(), reason="shared evaluation data not available")
def test_shelf_calibrations_agree():
    four = read_calibration(DATA / "shelf" / "4da" / "calibration.json")
    pmat = read_calibration(DATA / "shelf" / "tum" / "Calibration")
    vox = read_calibration(DATA / "shelf" / "voxelpose" / "calibration_shelf.json")
    assert four.names == pmat.names == vox.names == ("0", "1", "2", "3", "4")
    assert all(c.size == (1032, 776) for c in four)
    assert not any(c.has_distortion for c in vox)
    X = _shelf_points(four)
    ref = four.project(X)
    assert np.all(np.isfinite(ref))
    for other in (pmat, vox):
        err = np.linalg.norm(other.project(X) - ref, axis=-1)
        assert err.max() < 0.1, err.max()


@pytest.mark.skipif(not (DATA / "campus").is_dir(), reason="shared evaluation data not available")
def test_campus_calibrations_agree():
    pmat = read_calibration(DATA / "campus" / "tum" / "Calibration")
    vox = read_calibration(DATA / "campus" / "voxelpose" / "calibration_campus.json")
    assert pmat.names == vox.names == ("0", "1", "2")
    np.testing.assert_allclose(pmat.centers, vox.centers, atol=0.01)


# ----- malformed input -----------------------------------------------------------------------------

def _json_file(tmp_path: Path, data, name: str = "calibration.json") -> Path:
    path = tmp_path / name
    path.write_text(data if isinstance(data, str) else json.dumps(data))
    return path


def test_missing_file_and_folder(tmp_path):
    with raises(tmp_path / "nope.json", "not found"):
        read_calibration(tmp_path / "nope.json")
    (tmp_path / "empty_folder").mkdir()
    with raises(tmp_path / "empty_folder", "no calibration file"):
        read_calibration(tmp_path / "empty_folder")


def test_truncated_json(rig, tmp_path):
    text = json.dumps(four_da(rig))
    path = _json_file(tmp_path, text[: len(text) // 2])
    with raises(path, "truncated JSON at line 1"):
        read_calibration(path)
    with raises(path, "JSON"):
        read_calibration(path, format="voxelpose")


def test_invalid_toml(rig, tmp_path):
    path = write_calibration_toml(rig, tmp_path / "c.toml")
    path.write_text(path.read_text().replace("fisheye = false", "fisheye = fals", 1))
    with raises(path, "invalid TOML"):
        read_calibration(path)


def test_truncated_yaml(rig, tmp_path):
    write_opencv(rig, tmp_path)
    text = (tmp_path / "intri.yml").read_text()
    (tmp_path / "intri.yml").write_text(text[: len(text) // 2 + 7])
    with raises(tmp_path / "intri.yml", "OpenCV YAML|opencv-matrix"):
        read_calibration(tmp_path)


def test_opencv_missing_key_and_sibling(rig, tmp_path):
    write_opencv(rig, tmp_path, rodrigues_only=True)
    text = (tmp_path / "extri.yml").read_text()
    start = text.index("R_cam_02")
    end = text.index("T_cam_02")
    (tmp_path / "extri.yml").write_text(text[:start] + text[end:])
    with raises(tmp_path / "extri.yml", "'R_cam_02' or 'Rot_cam_02'"):
        read_calibration(tmp_path)
    (tmp_path / "extri.yml").unlink()
    with raises(tmp_path / "extri.yml", "missing extri.yml"):
        read_calibration(tmp_path / "intri.yml")


@pytest.mark.parametrize("key", ["K", "RT"])
def test_missing_key(rig, tmp_path, key):
    data = four_da(rig)
    del data["1"][key]
    path = _json_file(tmp_path, data)
    with raises(path, f"camera '1' has no '{key}' key"):
        read_calibration(path)


def test_missing_key_voxelpose_and_panoptic(rig, tmp_path):
    data = voxelpose(zero_skew(rig))
    del data["cam_02"]["fy"]
    path = _json_file(tmp_path, data, "vox.json")
    with raises(path, "camera 'cam_02' has no 'fy' key"):
        read_calibration(path)
    data = panoptic(rig)
    del data["cameras"][2]["t"]
    path = _json_file(tmp_path, data, "pan.json")
    with raises(path, "camera 'cam_03' has no 't' key"):
        read_calibration(path)


def test_missing_key_toml(rig, tmp_path):
    path = write_calibration_toml(rig, tmp_path / "c.toml")
    path.write_text(re.sub(r"translation = .*\n", "", path.read_text(), count=1))
    with raises(path, "camera 'cam_01' has no 'translation' key"):
        read_calibration(path)


def test_non_numeric_value(rig, tmp_path):
    data = four_da(rig)
    data["0"]["K"][2] = "960"
    path = _json_file(tmp_path, data)
    with raises(path, r"camera '0': 'K' must hold numbers; found '960'"):
        read_calibration(path)
    data["0"]["K"][2] = None
    path = _json_file(tmp_path, data)
    with raises(path, "must hold numbers; found None"):
        read_calibration(path)


def test_non_numeric_projection(tmp_path):
    path = tmp_path / "P0.txt"
    path.write_text("1,0,0,0\n0,1,0,x\n0,0,1,1\n")
    with raises(path, "line 2: 'x' is not a number"):
        read_calibration(tmp_path)


def test_wrong_shapes(rig, tmp_path):
    data = four_da(rig)
    data["1"]["RT"] = data["1"]["RT"][:9]
    path = _json_file(tmp_path, data)
    with raises(path, r"camera '1': 'RT' must be 3x4"):
        read_calibration(path)
    path = tmp_path / "P0.txt"
    path.write_text("1 0 0 0\n0 1 0 0\n")
    with raises(path, "3 lines of 4 numbers"):
        read_calibration(path, format="pmat")


def test_non_utf8_file(rig, tmp_path):
    path = write_calibration_toml(rig, tmp_path / "c.toml")
    path.write_bytes(path.read_bytes().replace(b"cam_01", b"cam_\xe9\xff", 1))
    with raises(path, "not UTF-8"):
        read_calibration(path)


@pytest.mark.parametrize("name", ["calibration.json", "c.toml", "P0.txt"])
def test_empty_file(tmp_path, name):
    path = tmp_path / name
    path.write_text("  \n")
    with raises(path, "empty"):
        read_calibration(path)


def test_singular_K(rig, tmp_path):
    data = four_da(rig)
    data["2"]["K"][4] = 0.0  # fy = 0
    path = _json_file(tmp_path, data)
    with raises(path, "camera '2'.*singular"):
        read_calibration(path)


def test_singular_projection(tmp_path):
    path = tmp_path / "P3.txt"
    path.write_text("1 2 3 4\n2 4 6 8\n0 0 1 1\n")
    with raises(path, "singular"):
        read_calibration(path)


def test_non_orthonormal_R(rig, tmp_path):
    data = voxelpose(zero_skew(rig))
    data["cam_01"]["R"][0][0] += 0.1
    path = _json_file(tmp_path, data)
    with raises(path, "camera 'cam_01'.*not a rotation"):
        read_calibration(path)


@pytest.mark.parametrize("fmt", ["4da", "toml"])
def test_nan_in_calibration(rig, tmp_path, fmt):
    if fmt == "4da":
        text = json.dumps(four_da(rig)).replace(repr(float(rig[0].t[2])), "NaN", 1)
        path = _json_file(tmp_path, text)
    else:
        path = write_calibration_toml(rig, tmp_path / "c.toml")
        path.write_text(path.read_text().replace(repr(float(rig[0].t[2])), "nan", 1))
    with raises(path, "camera '(0|cam_01)'.*NaN"):
        read_calibration(path)


def test_unknown_format(tmp_path):
    path = tmp_path / "calib.xyz"
    path.write_text("hello: world\n")
    with raises(path, "cannot recognise.*toml, opencv, pmat, 4da, voxelpose, panoptic"):
        read_calibration(path)
    with raises(path, "unknown calibration format 'bundler'; known: " + ", ".join(CALIBRATION_FORMATS)):
        read_calibration(path, format="bundler")
    json_path = _json_file(tmp_path, {"0": {"focal": 1}}, "other.json")
    with raises(json_path, "unknown layout"):
        read_calibration(json_path)


def test_empty_calibration(tmp_path):
    for name, text in (("a.json", "{}"), ("b.json", '{"cameras": []}'), ("c.toml", "[metadata]\nadjusted = false\n")):
        path = _json_file(tmp_path, text, name)
        with raises(path, "no camera"):
            read_calibration(path)


def test_duplicate_names(rig, tmp_path):
    data = panoptic(rig)
    data["cameras"][1]["name"] = "cam_01"
    path = _json_file(tmp_path, data)
    with raises(path, "unique"):
        read_calibration(path)


def test_several_candidates_in_folder(rig, tmp_path):
    write_calibration_toml(rig, tmp_path / "a.toml")
    write_calibration_toml(rig, tmp_path / "b.toml")
    with raises(tmp_path, "several candidate files"):
        read_calibration(tmp_path)
