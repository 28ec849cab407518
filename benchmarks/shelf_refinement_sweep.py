"""How much do the refinement's noise settings move Shelf's PCP? One reconstruction per setting.

The default pipeline (guided association, tracking, refinement) on 4D Association's Shelf
detections, with one refinement parameter changed at a time (``--set`` syntax of the CLI), scored
with the field's PCP protocol (actors 1-3, head model 'facing'). A sensitivity check, not a
tuning: the defaults stay the paper's and the synthetic presets' choices.

Usage::

    python benchmarks/shelf_refinement_sweep.py DATA_DIR [--set-list "refinement.noise.kernel=cauchy" ...]
"""

from __future__ import annotations

import argparse
import logging
import sys

from _common import machine, read_shelf, shelf_root
from skeletrack.config import Config, apply_overrides
from skeletrack.evaluation import evaluate_shelf
from skeletrack.pipeline import reconstruct

DEFAULT_SETTINGS = [
    "refinement.enabled=false",
    "",
    "refinement.symmetric_bones=true",
    "refinement.noise.kernel=cauchy",
    "refinement.noise.acceleration_sigma_mps2=10",
    "refinement.noise.acceleration_sigma_mps2=40",
    "refinement.noise.reprojection_sigma_m=0.02",
    "refinement.noise.reprojection_sigma_m=0.05",
    "refinement.noise.bone_sigma_m=0.03",
]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("data_dir")
    ap.add_argument("--set-list", nargs="+", default=DEFAULT_SETTINGS, metavar="STAGE.KEY=VALUE",
                    help="one setting per run ('' for the defaults)")
    args = ap.parse_args(argv)
    logging.getLogger("skeletrack").setLevel(logging.ERROR)
    root = shelf_root(args.data_dir)
    seq = read_shelf(args.data_dir)
    print(f"# {machine()}")
    print(f"{'setting':46s} {'PCP avg':>8s} {'strict':>7s} {'actors 1/2/3':>18s}")
    for setting in args.set_list:
        config = apply_overrides(Config(), [setting] if setting else [])
        pcp = evaluate_shelf(reconstruct(seq, config), root / "gt.txt").pcp
        actors = "/".join(f"{x:.1f}" for x in pcp.average_total_pct[:3])
        print(f"{setting or '(defaults)':46s} {pcp.headline_average_total_pct:8.2f} {pcp.headline_strict_total_pct:7.2f} "
              f"{actors:>18s}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
