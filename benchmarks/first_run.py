"""The first minute of a new user: a fresh virtual environment, ``pip install .``, then the first
``skeletrack demo`` (which compiles the kernels) and a second one (cached), each timed as a whole
process; and the import time of ``skeletrack.pipeline`` there.

Usage::

    python benchmarks/first_run.py [--keep DIR] [--runs 2] [--compile-jobs N]

The virtual environment is made in a temporary folder (or DIR with ``--keep``) from this checkout;
pip takes its packages from its cache or the index. The figures: wall seconds of each demo run
(the first includes numba's one-time compilation, which the demo's summary reports), and the
``python -X importtime`` total of ``import skeletrack.pipeline`` (median of five).
``--compile-jobs 1`` compiles in one process (``SKELETRACK_COMPILE_JOBS``), as on a one-core machine.
"""

from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _common import machine, source_state

ROOT = Path(__file__).resolve().parent.parent


def _run(cmd: list[str], cwd: Path, env=None) -> tuple[float, str]:
    t0 = time.perf_counter()
    done = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, env=env)
    seconds = time.perf_counter() - t0
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(map(str, cmd))} failed ({done.returncode}):\n{done.stdout[-2000:]}\n"
                         f"{done.stderr[-2000:]}")
    return seconds, done.stdout + done.stderr


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--keep", type=Path, help="make the environment here and keep it")
    ap.add_argument("--runs", type=int, default=2, help="demo runs (the first compiles)")
    ap.add_argument("--compile-jobs", type=int, help="SKELETRACK_COMPILE_JOBS for the demo runs (default: the package's)")
    args = ap.parse_args(argv)
    print(f"# {machine()}; {source_state()}" + (f"; SKELETRACK_COMPILE_JOBS={args.compile_jobs}" if args.compile_jobs else ""))
    env = dict(os.environ)
    if args.compile_jobs:
        env["SKELETRACK_COMPILE_JOBS"] = str(args.compile_jobs)
    with tempfile.TemporaryDirectory(prefix="skeletrack-first-run-") as tmp:
        base = args.keep or Path(tmp)
        base.mkdir(parents=True, exist_ok=True)
        venv = base / "venv"
        t_venv, _ = _run([sys.executable, "-m", "venv", str(venv)], base)
        py = venv / "bin" / "python"
        t_pip, _ = _run([str(py), "-m", "pip", "install", "-q", str(ROOT)], base)
        print(f"venv {t_venv:.1f} s, pip install . {t_pip:.1f} s")
        work = base / "work"
        work.mkdir(exist_ok=True)
        for i in range(args.runs):
            out = work / f"demo-{i}"
            seconds, text = _run([str(venv / "bin" / "skeletrack"), "demo", "--out", str(out), "-q"], work, env)
            compile_s = re.search(r"compilation of the kernels: ([\d.]+) s", text)
            print(f"skeletrack demo run {i + 1}: {seconds:.1f} s"
                  + (f" (of which compilation {compile_s.group(1)} s)" if compile_s else ""))
        times = []
        for _ in range(5):
            _, text = _run([str(py), "-X", "importtime", "-c", "import skeletrack.pipeline"], work)
            last = [ln for ln in text.splitlines() if ln.rstrip().endswith("| skeletrack.pipeline")][-1]
            times.append(int(last.split("|")[1]) / 1e6)
        print(f"import skeletrack.pipeline: {statistics.median(times):.3f} s (median of 5, "
              f"{min(times):.3f}-{max(times):.3f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
