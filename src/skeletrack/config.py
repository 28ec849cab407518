"""The pipeline's configuration: one frozen Params dataclass per stage, loaded from TOML.

A configuration file has one table per stage (``[association]``, ``[triangulation]``...) whose
keys are the fields of that stage's Params. An unknown table or key is an error that names the
nearest valid one; values are type-checked against the defaults.
"""

from __future__ import annotations

import dataclasses
import difflib
import os
import tomllib
import typing
from dataclasses import dataclass, field, fields, is_dataclass

from .association import AssociationParams
from .correction import CorrectionParams
from .errors import InputError
from .refinement import RefinementParams
from .tracking import TrackingParams
from .triangulation import TriangulationParams

__all__ = ["Config", "load_config", "config_from_dict", "config_to_toml", "update_config", "apply_overrides"]


@dataclass(frozen=True)
class Config:
    """All parameters of :func:`skeletrack.pipeline.reconstruct`, one field per stage."""

    correction: CorrectionParams = field(default_factory=CorrectionParams)
    association: AssociationParams = field(default_factory=AssociationParams)
    triangulation: TriangulationParams = field(default_factory=TriangulationParams)
    tracking: TrackingParams = field(default_factory=TrackingParams)
    refinement: RefinementParams = field(default_factory=RefinementParams)


def _suggest(name: str, options) -> str:
    near = difflib.get_close_matches(name, list(options), n=1, cutoff=0.5)
    return f"; did you mean {near[0]!r}?" if near else f"; valid: {', '.join(sorted(options))}"


def _coerce(value, default, hint, where: str):
    """Check a TOML value against a field's type (taken from its default and annotation)."""
    hint_s = str(hint)
    optional = "None" in hint_s
    if value is None or (optional and isinstance(value, str) and value.lower() == "none"):
        if optional:
            return None
        raise ValueError(f"{where} cannot be none")
    if isinstance(default, bool) or hint_s == "bool":
        if not isinstance(value, bool):
            raise ValueError(f"{where} must be true or false; got {value!r}")
        return value
    if isinstance(default, tuple):
        if not isinstance(value, (list, tuple)) or len(value) != len(default):
            raise ValueError(f"{where} must be a list of {len(default)} values; got {value!r}")
        return tuple(_coerce(v, d, type(d).__name__, where) for v, d in zip(value, default))
    if isinstance(default, int) and not isinstance(default, bool) and "float" not in hint_s:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"{where} must be an integer; got {value!r}")
        return value
    if isinstance(default, float) or "float" in hint_s:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{where} must be a number; got {value!r}")
        return float(value)
    if isinstance(default, str) or hint_s == "str":
        if not isinstance(value, str):
            raise ValueError(f"{where} must be a string; got {value!r}")
        return value
    return value


def _build(cls, table: dict, where: str):
    hints = typing.get_type_hints(cls)
    known = {f.name: f for f in fields(cls)}
    defaults = cls()
    kwargs = {}
    for key, value in table.items():
        if key not in known:
            raise ValueError(f"unknown key {where}.{key}{_suggest(key, known)}")
        default = getattr(defaults, key)
        if is_dataclass(default):
            if not isinstance(value, dict):
                raise ValueError(f"{where}.{key} must be a table")
            kwargs[key] = _build(type(default), value, f"{where}.{key}")
        else:
            kwargs[key] = _coerce(value, default, hints.get(key, type(default)), f"{where}.{key}")
    return cls(**kwargs)


def config_from_dict(data: dict) -> Config:
    """Build a :class:`Config` from nested dicts (a parsed TOML file).

    Raises
    ------
    ValueError
        For an unknown table or key (naming the nearest valid one), a value of the wrong type, or a
        value a stage's Params rejects.
    """
    stages = {f.name: f for f in fields(Config)}
    kwargs = {}
    for name, table in data.items():
        if name not in stages:
            raise ValueError(f"unknown section [{name}]{_suggest(name, stages)}")
        if not isinstance(table, dict):
            raise ValueError(f"[{name}] must be a table of parameters")
        kwargs[name] = _build(type(getattr(Config(), name)), table, name)
    return Config(**kwargs)


def load_config(path: str | os.PathLike) -> Config:
    """Read a TOML configuration file.

    Raises
    ------
    InputError
        Naming the file, for unreadable or invalid TOML, unknown keys and bad values.
    """
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise InputError("configuration file not found", path) from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"not valid TOML ({exc})", path) from None
    try:
        return config_from_dict(data)
    except ValueError as exc:
        raise InputError(str(exc), path) from None


def update_config(config: Config, **stages: dict) -> Config:
    """A copy of ``config`` with some stage parameters replaced: ``update_config(c, tracking={"max_speed_mps": 8.0})``."""
    kwargs = {}
    for name, changes in stages.items():
        if not changes:
            continue
        current = getattr(config, name)
        kwargs[name] = dataclasses.replace(current, **changes)
    return dataclasses.replace(config, **kwargs)


def apply_overrides(config: Config, items: list[str]) -> Config:
    """``config`` with ``stage.key=value`` overrides applied (the CLI's ``--set``).

    Keys may name nested tables (``refinement.noise.kernel=cauchy``); values are read as Python
    literals (numbers, booleans, tuples, quoted strings) and otherwise as plain strings, then
    checked like a configuration file's.

    Raises
    ------
    InputError
        For a malformed item, an unknown key (naming the nearest valid one) or a bad value.
    """
    import ast

    data: dict = {}
    for item in items:
        key, eq, value = item.partition("=")
        if not eq or "." not in key or not value.strip():
            raise InputError(f"--set needs STAGE.KEY=VALUE (e.g. association.tau_m=0.12); got {item!r}")
        try:
            parsed = ast.literal_eval(value.strip())
        except (ValueError, SyntaxError):
            parsed = value.strip()
        if isinstance(parsed, str) and parsed.lower() in ("true", "false"):
            parsed = parsed.lower() == "true"
        *path, name = key.strip().split(".")
        node = data
        for part in path:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise InputError(f"--set {item!r} conflicts with an earlier --set of {part}")
        node[name] = parsed
    if not data:
        return config
    # The overrides go into the configuration as a file would hold it, and the whole result is
    # built and checked once: names (with suggestions for typos), types and the stages' own
    # checks see the values as they will be, not the overrides against the defaults.
    merged = tomllib.loads(config_to_toml(config))
    _deep_update(merged, data)
    try:
        return config_from_dict(merged)
    except ValueError as exc:
        raise InputError(f"--set: {exc}") from None


def _deep_update(target: dict, changes: dict) -> None:
    """Apply nested ``changes`` to the nested dict ``target`` in place."""
    for name, value in changes.items():
        if isinstance(value, dict) and isinstance(target.get(name), dict):
            _deep_update(target[name], value)
        else:
            target[name] = value


def _toml_value(value) -> str:
    if value is None:
        return '"none"'
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} to TOML")


def _field_docs(cls) -> dict[str, str]:
    """Attribute descriptions from a numpydoc ``Attributes`` section."""
    doc = cls.__doc__ or ""
    out: dict[str, str] = {}
    if "Attributes" not in doc:
        return out
    body = doc.split("Attributes", 1)[1].split("\n")
    current: list[str] = []
    lines: list[str] = []
    for line in body[2:]:
        stripped = line.strip()
        if not stripped:
            continue
        indent = len(line) - len(line.lstrip())
        if " : " in stripped and indent <= 4:
            for name in current:
                out[name] = " ".join(lines)
            current = [n.strip() for n in stripped.split(" : ")[0].split(",")]
            lines = []
        elif current:
            lines.append(stripped)
    for name in current:
        out[name] = " ".join(lines)
    return out


def _table_lines(name: str, params) -> list[str]:
    """One TOML table of parameters (and sub-tables for nested parameter groups), commented."""
    docs = _field_docs(type(params))
    summary = (type(params).__doc__ or "").strip().splitlines()[0]
    lines = [f"[{name}]  # {summary}"]
    nested = []
    for pf in fields(params):
        if "deprecated" in pf.metadata:  # still read from a file, with a warning; no longer printed
            continue
        value = getattr(params, pf.name)
        if is_dataclass(value):
            nested.append((f"{name}.{pf.name}", value))
            continue
        doc = docs.get(pf.name, "")
        if doc:
            lines.append(f"# {doc}")
        lines.append(f"{pf.name} = {_toml_value(value)}")
    lines.append("")
    for sub_name, sub in nested:
        lines += _table_lines(sub_name, sub)
    return lines


def config_to_toml(config: Config = Config()) -> str:
    """The configuration as a TOML document, every parameter commented with its meaning."""
    parts = ["# skeletrack configuration: one table per pipeline stage.",
             "# `skeletrack config` prints the defaults; pass a file with --config FILE.", ""]
    for f in fields(config):
        parts += _table_lines(f.name, getattr(config, f.name))
    return "\n".join(parts)
