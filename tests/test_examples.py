"""Every example runs as a user runs it and shows what it says.

Each example is run in a fresh process (``python examples/X.py [options]``) from an empty working
directory, so that none depends on the folder it is started from; runs without ``--out`` get a
``TMPDIR`` inside the test's folder, which exercises the default output folder and cleans it up.
The checks parse the figures each example prints and hold them to its claims (the refinement
beats plain triangulation, the floor factor lowers the feet...) with margins that a change of
algorithm should not cross unnoticed, and look at the files it writes. The scenes are seeded.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from helpers import data_dir
from skeletrack.io import read_trc
from skeletrack.project import write_scene
from skeletrack.skeleton import get_skeleton
from skeletrack.synthetic import make_scene

EXAMPLES_DIR = Path(__file__).resolve().parents[1] / "examples"
TESTED = ("custom_factor.py", "evaluate_against_truth.py", "pose2sim_project.py", "refinement_vs_triangulation.py",
          "self_calibration.py", "triangulate_one_frame.py")
NUMBER = r"(-?\d+(?:\.\d+)?)"
CELL = r"\s+" + NUMBER  # one number of a table row


def run(tmp_path: Path, name: str, *args) -> str:
    """Run an example in a new process from an empty folder; its standard output."""
    cwd, tmp = tmp_path / "cwd", tmp_path / "tmp"
    cwd.mkdir(exist_ok=True)
    tmp.mkdir(exist_ok=True)
    proc = subprocess.run([sys.executable, str(EXAMPLES_DIR / name), *map(str, args)], cwd=cwd,
                          env={**os.environ, "TMPDIR": str(tmp)}, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, f"{name} {args} exited with {proc.returncode}:\n{proc.stdout}\n{proc.stderr}"
    assert not any(cwd.iterdir()), f"{name} wrote into the working directory"
    return proc.stdout


def default_out(tmp_path: Path) -> Path:
    """The output folder an example run without --out made (a new temporary folder)."""
    made = list((tmp_path / "tmp").glob("skeletrack-example-*"))
    assert len(made) == 1, made
    return made[0]


def figures(text: str, pattern: str) -> list[tuple[float, ...]]:
    """Every match of ``pattern`` in ``text``, its groups as numbers; fails when there is none."""
    found = [tuple(float(g) for g in m.groups()) for m in re.finditer(pattern, text)]
    assert found, f"no line matches {pattern!r} in:\n{text}"
    return found


def figure(text: str, pattern: str) -> tuple[float, ...]:
    """The one match of ``pattern`` in ``text``, its groups as numbers."""
    found = figures(text, pattern)
    assert len(found) == 1, f"{len(found)} lines match {pattern!r} in:\n{text}"
    return found[0]


def table_row(text: str, name: str, columns: int) -> list[float]:
    """The numbers of the row starting with ``name`` of a printed table."""
    return list(figure(text, rf"(?m)^{re.escape(name)}{CELL * columns}\s*$"))


def test_every_example_is_tested():
    assert sorted(p.name for p in EXAMPLES_DIR.glob("*.py")) == sorted(TESTED)


@pytest.mark.parametrize("name", TESTED)
def test_docstring_says_how_to_run(name):
    doc = (EXAMPLES_DIR / name).read_text().split('"""')[1]
    assert f"Run: python examples/{name}" in doc


def test_triangulate_one_frame(tmp_path):
    out = run(tmp_path, "triangulate_one_frame.py")
    k, = figure(out, r"(\d+) skeletons")
    people = figures(out, r"person (\d+): skeleton (\d+), mean joint error (\d+) mm")
    assert sorted(int(p) for p, _, _ in people) == [0, 1, 2, 3]  # every person matched to a skeleton
    assert len({s for _, s, _ in people}) == 4 and all(err < 60 for _, _, err in people)
    saved = np.load(default_out(tmp_path) / "frame.npz")
    assert saved["points"].shape == (int(k), 25, 3) and saved["status"].shape == (int(k), 25)
    # The printed joint tables are the triangulated points ('-' where NaN), skeleton by skeleton.
    joints = get_skeleton("body25").joints
    printed = {j: [] for j in joints}
    for line in out.splitlines():
        name, *cells = line.split() or [""]
        if name in printed:
            while cells:
                printed[name].append([np.nan] * 3 if cells[0] == "-" else [float(v) for v in cells[:3]])
                cells = cells[1:] if cells[0] == "-" else cells[3:]
    table = np.array([printed[j] for j in joints]).transpose(1, 0, 2)  # (K, J, 3)
    np.testing.assert_allclose(table, saved["points"], atol=6e-4)


def test_triangulate_one_frame_on_own_files(tmp_path):
    paths = write_scene(make_scene("demo", seed=2, frames=3), tmp_path / "project")
    out = run(tmp_path, "triangulate_one_frame.py", "--calibration", paths["calibration"],
              "--detections", paths["detections"], "--frame", 2, "--out", tmp_path / "out")
    assert figure(out, r"frame (\d+): \d+ 2D poses in (\d+) cameras") == (2, 4)
    assert "person" not in out  # no truth to compare with
    k, = figure(out, r"(\d+) skeletons")
    assert k == 3 and np.load(tmp_path / "out" / "frame.npz")["points"].shape == (3, 25, 3)


def test_pose2sim_project(tmp_path):
    out = run(tmp_path, "pose2sim_project.py")
    pose3d = default_out(tmp_path) / "Demo_MultiPerson" / "pose-3d"
    tracks, files = figure(out, rf"(\d+) tracks, (\d+) \.trc files in {re.escape(str(pose3d))}\n")
    trc_files = sorted(pose3d.glob("Demo_MultiPerson_P*_0-60.trc"))
    assert tracks == files == len(trc_files) == 3 and (pose3d / "skeletrack.json").is_file()
    assert read_trc(trc_files[0]).points.shape == (60, 25, 3)
    # Distances walked and nose heights against the truth of the scene the example writes.
    scene = make_scene("demo", seed=0)
    hip, nose = (scene.truth.points[:, :, scene.skeleton.index(j)] for j in ("MidHip", "Nose"))
    true_m = np.linalg.norm(np.diff(hip[..., :2], axis=0), axis=-1).sum(axis=0)
    people = figures(out, r"hips moved ([\d.]+) m \(([\d.]+) m/s\), nose ([\d.]+) m above the floor")
    np.testing.assert_allclose(sorted(d for d, _, _ in people), sorted(true_m), rtol=0.05)
    np.testing.assert_allclose(sorted(n for _, _, n in people), sorted(np.median(nose[..., 2], axis=0)), atol=0.03)
    assert all(abs(s - d / (59 / 30)) < 0.02 for d, s, _ in people)  # speed = distance / duration


def test_pose2sim_project_on_own_project(tmp_path):
    project = tmp_path / "MyTrial"
    write_scene(make_scene("demo", seed=1, frames=30), project)
    out = run(tmp_path, "pose2sim_project.py", "--project", project)
    assert figure(out, r"MyTrial: (\d+) cameras, (\d+) frames at ([\d.]+) fps") == (4, 30, 30)
    tracks, files = figure(out, r"(\d+) tracks, (\d+) \.trc files")
    assert tracks == files == len(list((project / "pose-3d").glob("MyTrial_P*_*-*.trc"))) > 0


def test_refinement_vs_triangulation(tmp_path):
    out = run(tmp_path, "refinement_vs_triangulation.py", "--frames", 60, "--out", tmp_path / "out")
    assert "frames=60" in out
    plain = table_row(out, "plain triangulation", 4)  # MPJPE mm, bone sd mm, jitter, seconds
    refined = table_row(out, "refined", 4)
    truth = table_row(out, "truth", 2)  # bone sd, jitter
    assert refined[0] < 0.75 * plain[0]
    assert refined[1] < 0.3 * plain[1]
    assert 0.6 * truth[1] < refined[2] < plain[2]  # smoother than plain, accelerations not flattened
    assert (tmp_path / "out" / "plain.json").is_file() and (tmp_path / "out" / "refined.json").is_file()


def test_refinement_vs_triangulation_on_own_files(tmp_path):
    paths = write_scene(make_scene("demo", seed=0, frames=30), tmp_path / "project")
    out = run(tmp_path, "refinement_vs_triangulation.py", "--calibration", paths["calibration"],
              "--detections", paths["detections"], "--out", tmp_path / "out")
    plain = figure(out, rf"(?m)^plain triangulation\s+-{CELL * 3}\s*$")  # no truth: no MPJPE
    refined = figure(out, rf"(?m)^refined\s+-{CELL * 3}\s*$")
    assert refined[0] < 0.3 * plain[0] and refined[1] < plain[1] and "truth" not in out


def test_self_calibration(tmp_path):
    import ast

    from skeletrack.io import read_calibration

    out = run(tmp_path, "self_calibration.py", "--frames", 90, "--out", tmp_path / "out")
    true = ast.literal_eval(re.search(r"true time offsets \(frames\): (\[.*\])", out).group(1))
    found = ast.literal_eval(re.search(r"found time offsets \(frames\): (\[.*\])", out).group(1))
    assert np.count_nonzero(true) >= 3 and np.array_equal(np.rint(found), true)
    given = table_row(out, "given calibration", 4)  # MPJPE mm, F1, rotation max deg, centre max cm
    refined = table_row(out, "self-calibrated", 4)
    exact = table_row(out, "true, with offsets", 2)
    assert given[0] > 5 * refined[0] and given[1] < 0.6 and given[2] > 1.5
    assert refined[0] <= 1.1 * exact[0] + 1.0 and refined[1] >= exact[1] - 0.005
    assert refined[2] < 0.2 and refined[3] < 1.5
    rig = read_calibration(tmp_path / "out" / "refined.toml")
    np.testing.assert_allclose([c.time_offset_frames for c in rig], found, atol=0.006)  # printed to 2 decimals


def test_self_calibration_on_own_files(tmp_path):
    from skeletrack.cli import main

    project = tmp_path / "project"
    assert main(["synth", "--preset", "demo", "--frames", "60", "--calibration-error", "1,0.05", "-q",
                 "--out", str(project)]) == 0
    out = run(tmp_path, "self_calibration.py", "--calibration", project / "calibration" / "Calib_scene.toml",
              "--detections", project / "pose", "--sync")
    before, after = figure(out, rf"reprojection error of held-out poses \(median\):{CELL} px ->{CELL} px")
    assert "self-calibration: refined" in out and after < 0.6 * before and "MPJPE" not in out  # no truth
    assert (default_out(tmp_path) / "refined.toml").is_file()


def test_custom_factor(tmp_path):
    out = run(tmp_path, "custom_factor.py")
    added, = figure(out, r"\+ (\d+) floor factors")
    plain = table_row(out, "triangulation", 3)  # MPJPE, feet and lowest-foot height error, mm
    refined = table_row(out, "refined", 3)
    floor = table_row(out, "refined + floor", 3)
    assert added == 60  # one per frame: the hook's factors reached the graph
    assert refined[0] < 0.75 * plain[0]
    assert floor[2] < 0.6 * refined[2]  # the factor does what it says...
    assert floor[0] <= refined[0] + 0.2  # ...without costing accuracy elsewhere
    saved = np.load(default_out(tmp_path) / "floor.npz")
    assert saved["floor"].shape == saved["refined"].shape == saved["truth"].shape == (60, 25, 3)
    assert not np.array_equal(saved["floor"], saved["refined"])


def test_evaluate_against_truth(tmp_path):
    out = run(tmp_path, "evaluate_against_truth.py")
    mpjpe, = figure(out, r"MPJPE: ([\d.]+) mm")
    f1, = figure(out, r"association \(pairs of 2D poses\): F1 ([\d.]+)")
    idf1, = figure(out, r"IDF1 ([\d.]+) %")
    switches, = figure(out, r"ID switches (\d+)")
    average, strict = figure(out, r"PCP of 4 people: average ([\d.]+) %, strict ([\d.]+) %")
    repaired, swapped, _, wrong = figure(
        out, r"(\d+) of (\d+) injected limb-pair swaps undone \(([\d.]+) %\), (\d+) limb pairs flipped")
    from_files = figure(out, r"from the files: MPJPE ([\d.]+) mm, association F1 ([\d.]+)")
    # Golden (measured: 12.2 mm, F1 0.9920, IDF1 100 %, PCP 100 / 100, 76 of 87 swaps undone, 3 wrong).
    assert mpjpe <= 12.6 and f1 >= 0.990 and idf1 == 100.0 and switches == 0
    assert 99 <= strict <= average <= 100
    assert swapped > 0 and repaired >= 0.85 * swapped and wrong <= 0.05 * swapped
    assert from_files == (mpjpe, f1)  # the files score as the objects
    worst = re.search(r"largest joint errors: (\w+) ([\d.]+) mm, (\w+) ([\d.]+) mm, (\w+) ([\d.]+) mm", out)
    assert worst, out
    names, errors = worst.groups()[::2], [float(e) for e in worst.groups()[1::2]]
    assert set(names) <= set(get_skeleton("body25").joints)
    assert errors == sorted(errors, reverse=True) and errors[-1] >= mpjpe  # worst joints: above the mean
    out_dir = default_out(tmp_path)
    assert (out_dir / "reconstruction.json").is_file() and (out_dir / "truth.json").is_file()


def test_evaluate_against_truth_without_shelf(tmp_path):
    out = run(tmp_path, "evaluate_against_truth.py", "--shelf", tmp_path / "no-shelf-here", "--out", tmp_path / "out")
    assert f"Shelf: no 4da/gt.txt in {tmp_path / 'no-shelf-here'}; skipped" in out
    assert "MPJPE: " in out and not (tmp_path / "out" / "shelf.json").exists()


def test_evaluate_against_truth_on_shelf(tmp_path):
    data = data_dir()
    if data is None or not (data / "shelf" / "4da" / "gt.txt").is_file():
        pytest.skip("the Shelf data (shared/data/shelf, or SKELETRACK_DATA) is absent")
    out = run(tmp_path, "evaluate_against_truth.py", "--shelf", data / "shelf", "--out", tmp_path / "out")
    frames, tracks = figure(out, r"Shelf \((\d+) frames, (\d+) tracks\)")
    average, strict, mpjpe = figure(out, r"Shelf actors 1-3: average PCP ([\d.]+) %, strict ([\d.]+) %, "
                                         r"MPJPE ([\d.]+) mm")
    idf1, switches = figure(out, r"annotated people: IDF1 ([\d.]+) %, ID switches (\d+)")
    assert frames == 301 and tracks >= 4
    # Golden (measured: average 96.7 %, strict 92.2 %, MPJPE 51.6 mm, IDF1 100 %, no switch).
    assert average >= 96.5 and strict >= 92.0 and mpjpe <= 52.5
    assert idf1 == 100.0 and switches == 0
    assert (tmp_path / "out" / "shelf.json").is_file()
