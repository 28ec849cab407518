"""Why the refinement uses GTSAM's built-in C++ factors only: a Python ``CustomFactor`` against the
built-in form of the same factor, in graphs of growing size (one process, same machine).

The factor is a prior on each of N ``Point3`` variables (``PriorFactorPoint3`` against a
``CustomFactor`` computing the same residual and Jacobian), plus a chain of built-in
``BetweenFactorPoint3`` so that the graph is connected as a track's is. Each graph is solved by
Levenberg-Marquardt (5 iterations); the script prints the seconds of each and their ratio, and the
time to build the built-in graph per factor with plain integer keys.

Usage::

    python benchmarks/gtsam_custom_factor.py [--points 100 1000 5100]
"""

from __future__ import annotations

import argparse
import sys
import time

import gtsam
import numpy as np

from _common import machine


def _graph(n: int, custom: bool, rng) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values]:
    prior_model = gtsam.noiseModel.Isotropic.Sigma(3, 0.01)
    between_model = gtsam.noiseModel.Isotropic.Sigma(3, 0.05)
    targets = np.cumsum(rng.normal(scale=0.03, size=(n, 3)), axis=0)
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    for k in range(n):
        values.insertPoint3(k, targets[k] + rng.normal(scale=0.02, size=3))
        if custom:
            def error(this, v, H, target=targets[k]):
                key = this.keys()[0]
                if H is not None:
                    H[0] = np.eye(3)
                return v.atPoint3(key) - target
            graph.add(gtsam.CustomFactor(prior_model, [k], error))
        else:
            graph.add(gtsam.PriorFactorPoint3(k, targets[k], prior_model))
        if k:
            graph.add(gtsam.BetweenFactorPoint3(k - 1, k, targets[k] - targets[k - 1], between_model))
    return graph, values


def _solve(graph, values) -> float:
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(5)
    t0 = time.perf_counter()
    gtsam.LevenbergMarquardtOptimizer(graph, values, params).optimize()
    return time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--points", type=int, nargs="+", default=[100, 1000, 5100])
    args = ap.parse_args(argv)
    print(f"# {machine()}; gtsam {getattr(gtsam, '__version__', '?')}")
    print(f"{'points':>7s} {'built-in s':>11s} {'CustomFactor s':>15s} {'ratio':>7s} {'build us/factor':>16s}")
    for n in args.points:
        rng = np.random.default_rng(0)
        t0 = time.perf_counter()
        graph, values = _graph(n, False, rng)
        build = (time.perf_counter() - t0) / graph.size()
        builtin = _solve(graph, values)
        custom = _solve(*_graph(n, True, np.random.default_rng(0)))
        print(f"{n:7d} {builtin:11.3f} {custom:15.3f} {custom / builtin:7.0f} {build * 1e6:16.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
