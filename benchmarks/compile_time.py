"""CPU seconds of a cold compilation of the per-frame kernels, in one process.

numba's cache goes to a new empty folder (``NUMBA_CACHE_DIR``), then the greedy loop and the other
kernels are compiled as ``skeletrack._kernels.warm_up`` compiles them, each timed by this
process's CPU time (``time.process_time``), which other jobs on a shared machine disturb far less
than the wall clock. Run it on two checkouts alternately to compare them::

    python benchmarks/compile_time.py [--repeat 2]
    PYTHONPATH=<other checkout>/src python benchmarks/compile_time.py

Each repeat runs in a fresh Python process (a process compiles a function once).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time


def _one() -> None:
    from skeletrack._kernels import _compile

    t0 = time.process_time()
    _compile("greedy")
    t1 = time.process_time()
    _compile("rest")
    t2 = time.process_time()
    print(f"{t1 - t0:.2f} {t2 - t1:.2f}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=2, help="fresh processes, each with an empty cache")
    ap.add_argument("--_one", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args._one:
        _one()
        return 0
    import skeletrack

    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from _common import machine, source_state

    print(f"# {machine()}; {source_state()}; skeletrack from {os.path.dirname(skeletrack.__file__)}")
    for i in range(args.repeat):
        with tempfile.TemporaryDirectory(prefix="skeletrack-numba-cache-") as cache:
            env = dict(os.environ, NUMBA_CACHE_DIR=cache, SKELETRACK_COMPILE_JOBS="1")
            done = subprocess.run([sys.executable, os.path.abspath(__file__), "--_one"], env=env,
                                  capture_output=True, text=True, check=True)
        greedy, rest = (float(x) for x in done.stdout.split())
        print(f"run {i + 1}: greedy loop {greedy:.1f} s, other kernels {rest:.1f} s, total {greedy + rest:.1f} s CPU")
    return 0


if __name__ == "__main__":
    sys.exit(main())
