"""Score a reconstruction against ground truth: MPJPE, PCP, association, identities, swap repairs.

A synthetic scene knows everything: where every person is, and which person and joint every 2D
keypoint shows, with the detector errors it injected (``scene.truth``). This script reconstructs
the ``lab`` preset (4 people, 5 cameras, 2 s) and scores it with ``evaluate_scene``: MPJPE after
Hungarian matching, the paper's Table 1 association scores over pairs of 2D poses, people found,
identity metrics (IDF1, MOTA, ID switches); then PCP with the Shelf protocol (``evaluate_pcp`` on
the 14 Shelf joints), the joints with the largest errors, and how many injected left/right swaps
the correction stage undid. It writes ``reconstruction.json`` and ``truth.json`` and scores the
files, as ``skeletrack evaluate reconstruction.json --truth truth.json`` does.

With ``--shelf SHELF_DIR`` (the folder holding ``4da/``, ``../shared/data/shelf`` from the
repository root) it also reconstructs Shelf from 4D Association's real OpenPose detections, read in
place and never written to, and prints the field's PCP table (actors 1-3 averaged) with MPJPE,
false positives and identity metrics. The Shelf head joints come from BODY_25's face keypoints by
``to_shelf14``'s default ``HeadModel``: bottom of head halfway from the shoulder centre to the ear
centre, top 0.125 m forward and 0.145 m up from it. A missing folder is reported and skipped.

Run: python examples/evaluate_against_truth.py [--shelf SHELF_DIR] [--out DIR]
(writes DIR/reconstruction.json, DIR/truth.json and, with --shelf, DIR/shelf.json; DIR defaults to a new
temporary folder)
"""

import argparse
import tempfile
from pathlib import Path

import numpy as np

from skeletrack.evaluation import evaluate_files, evaluate_scene, evaluate_shelf
from skeletrack.io import read_calibration, read_detections
from skeletrack.io.reconstruction import write_reconstruction
from skeletrack.metrics import evaluate_pcp
from skeletrack.pipeline import reconstruct
from skeletrack.project import truth_reconstruction
from skeletrack.skeleton import to_shelf14
from skeletrack.structures import SWAP_BITS
from skeletrack.synthetic import ErrorFlag, make_scene


def synthetic(out_dir: Path) -> None:
    scene = make_scene("lab", seed=1, frames=60)
    rec = reconstruct(scene.detections)
    truth = truth_reconstruction(scene)  # the truth as a Reconstruction: one track per person
    report = evaluate_scene(rec, truth)
    print(report)

    # PCP: per frame each true person against its closest skeleton, ten parts of the Shelf layout.
    pred, true = rec.by_frame(), truth.by_frame()  # frame -> (ids (K,), points (K, J, 3))
    empty = (None, np.zeros((0, scene.skeleton.num_joints, 3)))
    pcp = evaluate_pcp([to_shelf14(pred.get(f, empty)[1], scene.skeleton) for f in truth.frames],
                       [(true[f][0], to_shelf14(true[f][1], scene.skeleton)) for f in truth.frames],
                       actors=scene.person_ids)
    print(f"PCP of {len(pcp.actor_ids)} people: average {pcp.headline_average_total_pct:.1f} %, "
          f"strict {pcp.headline_strict_total_pct:.1f} %")

    per_joint = report.mpjpe_result.per_joint_m  # (J,) metres, over matched person-frames
    worst = np.argsort(per_joint)[::-1][:3]
    print("largest joint errors: " + ", ".join(f"{scene.skeleton.joints[j]} {per_joint[j] * 1e3:.1f} mm"
                                              for j in worst))

    # Left/right swaps: injected per 2D pose (truth errors) against undone (rec.swapped, per assignment row).
    swapped = repaired = wrong = 0
    for (frame, c, d, _), undone in zip(rec.assignments.tolist(), rec.swapped.tolist()):
        errors = scene.truth[frame].cameras[c].errors[d]
        for limbs, flag in (("arms", ErrorFlag.SWAP_ARMS), ("legs", ErrorFlag.SWAP_LEGS)):
            injected, flipped = bool(errors & flag), bool(undone & SWAP_BITS[limbs])
            swapped += injected
            repaired += injected and flipped
            wrong += flipped and not injected
    print(f"swap correction: {repaired} of {swapped} injected limb-pair swaps undone "
          f"({100 * repaired / max(swapped, 1):.1f} %), {wrong} limb pairs flipped that were not swapped")

    # The same scores from files: what `skeletrack evaluate` reads.
    write_reconstruction(rec, out_dir / "reconstruction.json")
    write_reconstruction(truth, out_dir / "truth.json")
    from_files = evaluate_files(out_dir / "reconstruction.json", out_dir / "truth.json")
    print(f"from the files: MPJPE {from_files.mpjpe_m * 1e3:.1f} mm, association F1 {from_files.association.f1:.4f}")


def shelf(folder: Path, out_dir: Path) -> None:
    root = next((d for d in (folder / "4da", folder) if (d / "gt.txt").is_file()), None)
    if root is None:
        print(f"\nShelf: no 4da/gt.txt in {folder}; skipped")
        return
    rig = read_calibration(root / "calibration.json")  # 5 cameras, metres
    detections = read_detections(root / "detection", rig)  # bottom-up OpenPose, grouped into people here
    # The files carry no frame rate: the tracker's default applies (tracking.fps).
    rec = reconstruct(detections)
    write_reconstruction(rec, out_dir / "shelf.json")
    report = evaluate_shelf(rec, root / "gt.txt")  # gt.txt frame k is detection frame k
    pcp, identity = report.pcp, report.identity_annotated
    print(f"\nShelf ({len(detections)} frames, {len(rec.tracks)} tracks):\n{pcp.format_table()}")
    print(f"Shelf actors 1-3: average PCP {pcp.headline_average_total_pct:.1f} %, strict "
          f"{pcp.headline_strict_total_pct:.1f} %, MPJPE {pcp.headline_mpjpe_m * 1e3:.1f} mm"
          + (f"; annotated people: IDF1 {identity.idf1 * 100:.1f} %, ID switches {identity.num_switches}"
             if identity is not None else f"; {report.note}"))


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--shelf", type=Path, help="the Shelf folder holding 4da/ (read only)")
    parser.add_argument("--out", type=Path, help="output folder (default: a new temporary folder)")
    args = parser.parse_args()
    out_dir = args.out or Path(tempfile.mkdtemp(prefix="skeletrack-example-"))
    synthetic(out_dir)
    if args.shelf is not None:
        shelf(args.shelf, out_dir)
    print(f"wrote the reconstructions to {out_dir}")
