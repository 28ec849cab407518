"""Helpers shared by the benchmark scripts."""

from __future__ import annotations

import ast
import os
import platform

from skeletrack.config import Config, config_from_dict, load_config


def add_config_args(parser) -> None:
    parser.add_argument("--config", metavar="FILE", help="TOML configuration (see `skeletrack config`)")
    parser.add_argument("--set", metavar="STAGE.KEY=VALUE", action="append", default=[],
                        help="override one parameter, e.g. --set association.joint_cost_cap_m=0.2")


def config_from_args(args) -> Config:
    """The configuration of --config with every --set applied."""
    base = load_config(args.config) if args.config else Config()
    data: dict = {}
    for item in args.set:
        key, _, value = item.partition("=")
        stage, _, name = key.partition(".")
        try:
            parsed = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            parsed = value
        data.setdefault(stage, {})[name] = parsed
    if not data:
        return base
    import dataclasses

    override = config_from_dict(data)
    changes = {stage: dataclasses.replace(getattr(base, stage), **{k: getattr(getattr(override, stage), k) for k in keys})
               for stage, keys in data.items()}
    return dataclasses.replace(base, **changes)


def machine() -> str:
    """One line describing this machine, for the figures' provenance."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}"
