"""Pictures: skeletons drawn where the cameras see them, videos of the right length, plots not blank."""

from __future__ import annotations

import sys

import cv2
import numpy as np
import pytest

from helpers import look_at, place
from skeletrack.camera import Rig
from skeletrack.errors import InputError
from skeletrack.skeleton import get_skeleton
from skeletrack.structures import Reconstruction, Track
from skeletrack.viz import (
    BACKGROUND_BGR,
    PALETTE,
    Backgrounds,
    render_frame,
    render_grid,
    render_sequence,
    track_color,
)

SK = get_skeleton("body25")
FRAMES = [10, 11, 12, 13, 14]
SIZE = (640, 360)


def _rig() -> Rig:
    return Rig([
        look_at("cam_01", (6.0, 0.0, 1.5), f=500.0, size=SIZE),
        look_at("cam_02", (0.0, 6.0, 1.5), f=500.0, size=SIZE),
        look_at("cam_03", (-6.0, 0.5, 2.0), f=500.0, size=SIZE),
    ])


def _rec() -> Reconstruction:
    """Two people walking apart along y, track ids 3 and 7, seen by every camera."""
    body = SK.reference_pose()
    tracks = []
    for tid, x0 in ((3, -0.8), (7, 0.8)):
        pts = np.stack([place(body, x0, 0.1 * (f - 10) * np.sign(x0), 0.0) for f in FRAMES])
        tracks.append(Track(tid, np.array(FRAMES), pts))
    rows = [(f, c, d, tid) for f in FRAMES for c in range(3) for d, tid in enumerate((3, 7))]
    rows.append((12, 0, 2, -1))
    return Reconstruction(SK, ("cam_01", "cam_02", "cam_03"), list(FRAMES), tracks, np.array(rows, dtype=np.int64),
                          fps=25.0)


@pytest.fixture(scope="module")
def scene():
    return _rec(), _rig()


def _joint_px(rec, rig, tid, frame, joint, camera="cam_01"):
    X = rec.track(tid).points[list(rec.track(tid).frames).index(frame), SK.index(joint)]
    return rig[camera].project(X)


def _bgr(tid):
    r, g, b = track_color(tid)
    return np.array([b, g, r], dtype=np.uint8)


def test_track_colours_are_stable_and_distinct():
    assert track_color(3) == track_color(3) == track_color(3 + len(PALETTE))
    assert len({track_color(i) for i in range(len(PALETTE))}) == len(PALETTE)


def test_render_frame_draws_the_skeleton_where_it_projects(scene):
    rec, rig = scene
    img = render_frame(rec, rig, 12, "cam_01")
    assert img.shape == (SIZE[1], SIZE[0], 3) and img.dtype == np.uint8
    for tid in (3, 7):
        u, v = np.round(_joint_px(rec, rig, tid, 12, "RKnee")).astype(int)
        assert 0 <= u < SIZE[0] and 0 <= v < SIZE[1]
        np.testing.assert_array_equal(img[v, u], _bgr(tid))  # the centre of the joint's dot
    # Far from both people: untouched background.
    np.testing.assert_array_equal(img[5, SIZE[0] - 5], BACKGROUND_BGR)
    np.testing.assert_array_equal(img[SIZE[1] - 3, 3], BACKGROUND_BGR)
    changed = np.any(img != np.array(BACKGROUND_BGR, np.uint8), axis=-1)
    assert 0.005 < changed.mean() < 0.2


def test_render_frame_over_an_image_keeps_it_elsewhere_and_does_not_modify_it(scene):
    rec, rig = scene
    image = np.random.default_rng(0).integers(0, 255, (SIZE[1], SIZE[0], 3), dtype=np.uint8)
    before = image.copy()
    img = render_frame(rec, rig, 12, "cam_02", image)
    np.testing.assert_array_equal(image, before)
    np.testing.assert_array_equal(img[3, 3], image[3, 3])
    u, v = np.round(_joint_px(rec, rig, 7, 12, "RKnee", "cam_02")).astype(int)
    np.testing.assert_array_equal(img[v, u], _bgr(7))
    # A half-size image (a downscaled video) is scaled up to the calibration's size first.
    small = render_frame(rec, rig, 12, "cam_02", image[::2, ::2])
    assert small.shape == img.shape


def test_render_frame_at_another_width_scales_the_drawing(scene):
    rec, rig = scene
    img = render_frame(rec, rig, 12, 0, width=320)
    assert img.shape == (180, 320, 3)
    u, v = np.round((_joint_px(rec, rig, 3, 12, "RKnee") + 0.5) / 2 - 0.5).astype(int)
    np.testing.assert_array_equal(img[v, u], _bgr(3))


def test_render_frame_rejects_bad_arguments(scene):
    rec, rig = scene
    with pytest.raises(InputError, match="camera 'cam_09' is not in the calibration; cameras: cam_01"):
        render_frame(rec, rig, 12, "cam_09")
    with pytest.raises(InputError, match="camera index 5 is out of range"):
        render_frame(rec, rig, 12, 5)
    with pytest.raises(InputError, match=r"frame 99 is not in the reconstruction \(frames 10..14\)"):
        render_frame(rec, rig, 99, "cam_01")
    with pytest.raises(InputError, match=r"must be an \(H, W, 3\) image"):
        render_frame(rec, rig, 12, "cam_01", np.zeros((4, 4, 2), np.uint8))
    with pytest.raises(ValueError, match="width must be a positive"):
        render_frame(rec, rig, 12, "cam_01", width=0)


def test_render_grid_tiles_every_camera(scene):
    rec, rig = scene
    grid = render_grid(rec, rig, 12, width=320)
    assert grid.shape == (2 * 180, 2 * 320, 3)
    assert not grid[190:, 330:].any()  # the fourth tile is empty: black
    for c, (r0, c0) in enumerate([(0, 0), (0, 320), (180, 0)]):
        tile = grid[r0:r0 + 180, c0:c0 + 320]
        assert np.any(tile != np.array(BACKGROUND_BGR, np.uint8), axis=-1).mean() > 0.005, rig.names[c]
    with pytest.raises(InputError, match="cameras not in the calibration"):
        render_grid(rec, rig, 12, {"cam_9": None})
    with pytest.raises(InputError, match="not in the reconstruction"):
        render_grid(rec, rig, 9)


def _count_frames(path) -> int:
    cap = cv2.VideoCapture(str(path))
    assert cap.isOpened()
    n = 0
    while cap.read()[0]:
        n += 1
    cap.release()
    return n


def test_render_sequence_writes_an_mp4_of_every_frame(scene, tmp_path):
    rec, rig = scene
    out = render_sequence(rec, rig, tmp_path / "grid.mp4", width=160)
    assert out == [tmp_path / "grid.mp4"]
    assert _count_frames(out[0]) == len(FRAMES)
    cap = cv2.VideoCapture(str(out[0]))
    assert (cap.get(cv2.CAP_PROP_FRAME_WIDTH), cap.get(cv2.CAP_PROP_FRAME_HEIGHT)) == (320, 180)
    assert cap.get(cv2.CAP_PROP_FPS) == pytest.approx(25.0)
    cap.release()
    assert [p.name for p in tmp_path.iterdir()] == ["grid.mp4"]  # no temporary file left


def test_render_sequence_png_folder_single_and_per_camera(scene, tmp_path):
    rec, rig = scene
    seen = []
    out = render_sequence(rec, rig, tmp_path / "pngs", frames=[13, 11], camera="cam_03", on_frame=seen.append)
    assert [p.name for p in out] == ["frame_000013.png", "frame_000011.png"] and seen == [13, 11]
    assert cv2.imread(str(out[0])).shape == (SIZE[1], SIZE[0], 3)
    out = render_sequence(rec, rig, tmp_path / "each.mp4", frames=[10, 11, 12], grid=False, width=160)
    assert [p.name for p in out] == ["each_cam_01.mp4", "each_cam_02.mp4", "each_cam_03.mp4"]
    assert [_count_frames(p) for p in out] == [3, 3, 3]
    with pytest.raises(ValueError, match="must be a .mp4 file or a folder"):
        render_sequence(rec, rig, tmp_path / "x.gif")
    with pytest.raises(InputError, match=r"frames \[99\] are not in the reconstruction"):
        render_sequence(rec, rig, tmp_path / "y", frames=[10, 99])
    with pytest.raises(InputError, match="not in the calibration"):
        render_sequence(rec, rig, tmp_path / "z", camera="nope")


def test_backgrounds_from_image_folders_and_videos_by_name_and_frame(scene, tmp_path):
    rec, rig = scene
    root = tmp_path / "media"
    (root / "cam01").mkdir(parents=True)
    for f in range(8, 16):  # images numbered like the frames, grey level 10 * number
        cv2.imwrite(str(root / "cam01" / f"img_{f:04d}.png"), np.full((SIZE[1], SIZE[0], 3), 10 * f, np.uint8))
    writer = cv2.VideoWriter(str(root / "cam_02.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 25, SIZE)
    for f in range(16):
        writer.write(np.full((SIZE[1], SIZE[0], 3), 10 * f, np.uint8))
    writer.release()
    with Backgrounds.from_path(root, rig.names) as bg:
        assert bg.get("cam_01", 12)[0, 0, 0] == 120
        assert bg.get("cam_01", 30) is None
        assert abs(int(bg.get("cam_02", 12)[0, 0, 0]) - 120) <= 4
        assert abs(int(bg.get("cam_02", 3)[0, 0, 0]) - 30) <= 4  # a jump back re-positions the video
        assert bg.get("cam_03", 12) is None
    out = render_sequence(rec, rig, tmp_path / "out", frames=[11], images=root, width=320)
    grid = cv2.imread(str(out[0]))
    assert grid[170, 310, 0] == 110 and abs(int(grid[170, 630, 0]) - 110) <= 4
    np.testing.assert_array_equal(grid[350, 310], BACKGROUND_BGR)  # cam_03: no background
    with Backgrounds.from_path(root, rig.names, frame_offset=8) as bg:
        assert bg.get("cam_01", 4)[0, 0, 0] == 120
    # One camera's own image folder or video.
    with Backgrounds.from_path(root / "cam01", ["cam_01"]) as bg:
        assert bg.get("cam_01", 9)[0, 0, 0] == 90
    with pytest.raises(InputError, match="one video or image folder for 3 cameras"):
        Backgrounds.from_path(root / "cam_02.mp4", rig.names)
    (root / "other").mkdir()
    with pytest.raises(InputError, match="matches no camera"):
        Backgrounds.from_path(root, rig.names)
    with pytest.raises(InputError, match="not found"):
        Backgrounds.from_path(tmp_path / "missing", rig.names)


# ----- plots ------------------------------------------------------------------------------------
def _not_blank(path, min_std: float = 8.0) -> np.ndarray:
    img = cv2.imread(str(path))
    assert img is not None and img.shape[0] > 200 and img.shape[1] > 300
    assert img.std() > min_std  # not a blank page
    return img


def test_plots_write_pictures(scene, tmp_path):
    pytest.importorskip("matplotlib")
    from skeletrack.viz import plot_skeletons_3d, plot_timeline, plot_trajectories, track_roots

    rec, rig = scene
    roots = track_roots(rec)
    np.testing.assert_allclose(roots[3][1][0], [-0.8, 0.0, 0.94], atol=1e-9)  # the mid-hip
    _not_blank(plot_skeletons_3d(rec, [10, 14], tmp_path / "3d.png", rig=rig))
    _not_blank(plot_skeletons_3d(rec, 12, tmp_path / "one.png", up="-y"))
    _not_blank(plot_trajectories(rec, tmp_path / "top.png", rig=rig))
    _not_blank(plot_timeline(rec, tmp_path / "count.png"))
    _not_blank(plot_timeline(rec, tmp_path / "cams.png", style="cameras"))
    assert (tmp_path / "top.svg").exists() is False
    plot_trajectories(rec, tmp_path / "top.svg")
    assert (tmp_path / "top.svg").read_text().lstrip().startswith("<?xml")
    with pytest.raises(InputError, match="not in the reconstruction"):
        plot_skeletons_3d(rec, [10, 99], tmp_path / "bad.png")
    with pytest.raises(ValueError, match="up must be one of"):
        plot_skeletons_3d(rec, 10, tmp_path / "bad.png", up="w")
    with pytest.raises(ValueError, match="style must be"):
        plot_timeline(rec, tmp_path / "bad.png", style="bars")
    with pytest.raises(ValueError, match="path must end in"):
        plot_trajectories(rec, tmp_path / "bad.jpg")
    assert not (tmp_path / "bad.png").exists()


def test_timeline_colours_frames_by_the_cameras_that_saw_a_track(tmp_path):
    pytest.importorskip("matplotlib")
    from skeletrack.viz import plot_timeline

    rec = _rec()
    rec.assignments = rec.assignments[~((rec.assignments[:, 0] == 12) & (rec.assignments[:, 3] == 7))]
    img = _not_blank(plot_timeline(rec, tmp_path / "cams.png", style="cameras"))
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 5


def test_part_error_charts(tmp_path):
    pytest.importorskip("matplotlib")
    from skeletrack.metrics import MPJPEResult, evaluate_pcp
    from skeletrack.viz import plot_part_errors

    gt = get_skeleton("shelf14").reference_pose()
    rng = np.random.default_rng(0)
    preds = [np.stack([place(gt, 0, 0, 0) + rng.normal(scale=0.04, size=gt.shape), place(gt, 2, 0, 0)])
             for _ in range(5)]
    truths = [(np.array([0, 1]), np.stack([place(gt, 0, 0, 0), place(gt, 2, 0, 0)])) for _ in range(5)]
    report = evaluate_pcp(preds, truths, actors=(0, 1))
    _not_blank(plot_part_errors(report, tmp_path / "pcp.png"))
    errors = np.abs(rng.normal(scale=0.03, size=(20, SK.num_joints)))
    errors[:, 3] = np.nan
    _not_blank(plot_part_errors(MPJPEResult(errors, 20, 20), tmp_path / "joints.png", skeleton=SK))
    with pytest.raises(TypeError, match="report must be a PCPReport"):
        plot_part_errors({"pcp": 1}, tmp_path / "x.png")
    with pytest.raises(ValueError, match="joint_names must name the 25 joints"):
        plot_part_errors(MPJPEResult(errors, 20, 20), tmp_path / "x.png", joint_names=["a"])


def test_plots_say_how_to_install_matplotlib(scene, tmp_path, monkeypatch):
    from skeletrack.metrics import MPJPEResult
    from skeletrack.viz import plot_part_errors, plot_skeletons_3d, plot_timeline, plot_trajectories

    for name in [m for m in sys.modules if m == "matplotlib" or m.startswith("matplotlib.")] + ["matplotlib"]:
        monkeypatch.setitem(sys.modules, name, None)  # None in sys.modules: importing it fails
    rec = scene[0]
    for plot in (lambda p: plot_trajectories(rec, p), lambda p: plot_skeletons_3d(rec, 10, p),
                 lambda p: plot_timeline(rec, p), lambda p: plot_part_errors(MPJPEResult(np.zeros((1, 2)), 1, 1), p)):
        with pytest.raises(ImportError, match=r'pip install "skeletrack\[viz\]"'):
            plot(tmp_path / "t.png")


def test_rerun_recording(scene, tmp_path):
    pytest.importorskip("rerun")
    from skeletrack.structures import DetectionSequence, FrameDetections
    from skeletrack.viz import record_rerun

    rec, rig = scene
    frames = []
    for f in FRAMES:
        poses = []
        for cam in rig:
            kp = [np.concatenate([cam.project(t.points[f - 10]), np.ones((SK.num_joints, 1))], axis=1)
                  for t in rec.tracks]
            poses.append(np.stack(kp))
        frames.append(FrameDetections(f, tuple(poses)))
    seq = DetectionSequence.from_frames(rig, SK, frames)
    path = record_rerun(rec, rig, tmp_path / "run.rrd", detections=seq)
    assert path.stat().st_size > 1000
    assert [p.name for p in tmp_path.iterdir()] == ["run.rrd"]
    with pytest.raises(ValueError, match="must end in .rrd"):
        record_rerun(rec, rig, tmp_path / "run.txt")
