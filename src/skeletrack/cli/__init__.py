"""The ``skeletrack`` command line: thin subcommands over the library.

Errors in the input print one line (``skeletrack: error: FILE: what is wrong``) and exit with
status 2; progress goes to stderr, results to stdout.

Layout: :mod:`~skeletrack.cli.flags` defines the flags several subcommands share, once each, as
parent parsers; each subcommand has a small function adding its parser, beside the command itself,
in a module by what the commands do: :mod:`~skeletrack.cli.reconstruct` (reconstruct, compare,
config), :mod:`~skeletrack.cli.calibrate` (calibrate), :mod:`~skeletrack.cli.evaluate` (evaluate, synth, demo) and
:mod:`~skeletrack.cli.outputs` (export, render, plot). What commands share when they run is in
:mod:`~skeletrack.cli.inputs` (reading what the flags name) and :mod:`~skeletrack.cli.run` (the
pipeline with progress bars, the summary). The library is imported inside the commands, so that
``skeletrack --help`` starts at once.
"""

from __future__ import annotations

import argparse
import atexit
import logging
import os
import sys
import threading

from .. import __version__
from ..errors import InputError
from . import calibrate, evaluate, outputs, reconstruct
from .flags import Parser, parents

__all__ = ["main", "run", "build_parser"]

# The subcommands, in the order of --help.
_SUBCOMMANDS = (reconstruct.add_reconstruct, calibrate.add_calibrate, reconstruct.add_compare, evaluate.add_evaluate,
                evaluate.add_synth, evaluate.add_demo, outputs.add_export, outputs.add_render, outputs.add_plot,
                reconstruct.add_config)


def build_parser() -> argparse.ArgumentParser:
    p = Parser(prog="skeletrack", description="Tracked 3D skeletons of many people from multi-view 2D detections.",
               formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--version", action="version", version=f"skeletrack {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    shared = parents()
    for add in _SUBCOMMANDS:
        add(sub, shared)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return 2
    level = logging.WARNING - 10 * min(getattr(args, "verbose", 0), 2)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    try:
        return int(args.func(args) or 0)
    except InputError as exc:
        print(f"skeletrack: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("skeletrack: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 1


def run() -> None:
    """The ``skeletrack`` command (and ``python -m skeletrack``): :func:`main`, then the end of the
    process without the interpreter's teardown.

    Tearing down the modules a run imported (numba's compiled code, the 10^5 objects of numpy,
    networkx, OpenCV...) takes a quarter of a second, longer than a short run's frames; nothing of
    it reaches a file. So once :func:`main` has returned, every output file is closed (they are
    written whole, then moved into place), and the exit handlers have run (``logging``'s flush,
    Dask's and the process pools' shut-downs), the process ends with ``os._exit``. Where another
    thread still runs, or a profiler or tracer (cProfile, coverage) waits to write its report at
    exit, it ends as any Python program does.
    """
    code = main()
    if threading.active_count() > 1 or sys.getprofile() is not None or sys.gettrace() is not None:
        sys.exit(code)
    atexit._run_exitfuncs()  # noqa: SLF001 - what the normal exit would run first, in its order
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed or broken pipe: nothing left to say on it
            code = code or 1
    os._exit(code)
