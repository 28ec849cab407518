"""The documentation in docs/ kept in step with the code.

What is checked, page by page:

- every field of every stage's Params dataclass (``skeletrack.config.Config``) is a row of that
  stage's **Parameters** table, with the default exactly as ``skeletrack config`` prints it, and no
  row names a field that does not exist (likewise ``ChunkParams`` in parallel.md and
  ``GroupingParams`` in input.md);
- every ``stage.key`` in inline code and every ``--set STAGE.KEY=VALUE`` names a real parameter
  (and the value is accepted);
- every ``--flag`` in inline code exists in the CLI parser (the subcommand's, when the span starts
  with ``skeletrack COMMAND``); every ``skeletrack ...`` line of a code block parses; the flags table
  of docs/README.md lists exactly the options of ``skeletrack reconstruct``; every subcommand is
  in README.md;
- every ``skeletrack.x.y`` reference, ``module.name`` / ``Class.attr`` span, and the names listed
  after a module on the pages' ``Code:`` lines exist; every python block parses and its
  ``from skeletrack... import`` lines resolve;
- python blocks preceded by ``<!-- test: run -->`` run in a synthetic demo project (``out.json``
  being its reconstruction), and where a block says ``# on the demo scene this prints:`` the
  comment lines that follow are its exact output;
- ``$ skeletrack ...`` lines in code blocks are run and the lines shown after them appear in the
  output (``/tmp/x`` standing for the demo project; times are not compared);
- the tables of formats, skeletons and joint statuses match the code, and the OUT.json, CSV and
  NPZ layouts in outputs.md match files written by the code;
- relative links and their #anchors resolve, and every page is in the index.
"""

from __future__ import annotations

import argparse
import ast
import contextlib
import dataclasses
import importlib
import inspect
import io
import json
import pkgutil
import re
import shlex
import shutil
import tomllib
from pathlib import Path

import numpy as np
import pytest

import skeletrack
from skeletrack.cli import build_parser, main
from skeletrack.config import Config, apply_overrides, config_from_dict, config_to_toml

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
PAGES = sorted(DOCS.glob("*.md"))
STAGES = tuple(f.name for f in dataclasses.fields(Config))
STAGE_PAGES = {stage: DOCS / f"{stage}.md" for stage in STAGES}
DEMO = "/tmp/x"  # how the pages name the demo project (`skeletrack synth --preset demo --out /tmp/x`)
RUN_MARK = re.compile(r"^\s*<!--\s*test:\s*run\s*-->\s*$")
PRINTS = "# on the demo scene this prints:"
FILE_EXTENSIONS = {"json", "toml", "md", "trc", "c3d", "csv", "npz", "rrd", "txt", "pkl", "yml", "yaml", "png",
                   "mp4", "jpg", "mat", "py", "pdf", "svg"}
# Flags of other programs that the pages quote, with the program.
FOREIGN_FLAGS = {"--write_json": "OpenPose"}


# ----- reading the pages ----------------------------------------------------------------------

@dataclasses.dataclass
class Block:
    page: Path
    line: int
    info: str
    body: str
    runnable: bool


def _text(page: Path) -> str:
    return page.read_text(encoding="utf-8")


def _blocks(page: Path) -> list[Block]:
    lines = _text(page).split("\n")
    out, i = [], 0
    while i < len(lines):
        m = re.match(r"^```(.*)$", lines[i])
        if not m:
            i += 1
            continue
        start, body = i, []
        i += 1
        while i < len(lines) and not lines[i].startswith("```"):
            body.append(lines[i])
            i += 1
        prev = next((lines[k] for k in range(start - 1, -1, -1) if lines[k].strip()), "")
        out.append(Block(page, start + 1, m.group(1).strip(), "\n".join(body) + "\n", bool(RUN_MARK.match(prev))))
        i += 1
    return out


def _prose(page: Path) -> str:
    """The page without its fenced blocks (their lines blanked, so line numbers stay)."""
    out, fenced = [], False
    for line in _text(page).split("\n"):
        if line.startswith("```"):
            fenced = not fenced
            out.append("")
        else:
            out.append("" if fenced else line)
    return "\n".join(out)


def _spans(text: str) -> list[str]:
    """Inline code spans, whitespace normalised (a span may break across lines)."""
    return [" ".join(m.group(1).split()) for m in re.finditer(r"`([^`]+)`", text)]


def _cells(row: str) -> list[str]:
    """The cells of a table row; a '|' inside a code span does not split."""
    cells, cur, code = [], [], False
    for ch in row.strip().strip("|"):
        if ch == "`":
            code = not code
        if ch == "|" and not code:
            cells.append("".join(cur).strip())
            cur = []
        else:
            cur.append(ch)
    cells.append("".join(cur).strip())
    return cells


def _tables(text: str) -> list[tuple[list[str], list[list[str]]]]:
    tables, rows = [], []
    for line in text.split("\n") + [""]:
        if line.startswith("|"):
            rows.append(_cells(line))
            continue
        if len(rows) >= 2:
            tables.append((rows[0], [r for r in rows[2:]]))
        rows = []
    return tables


def _section(text: str, heading: str) -> str:
    """The text under a heading, up to the next heading of the same or a higher level."""
    lines = text.split("\n")
    for i, line in enumerate(lines):
        m = re.match(r"^(#+) (.*)$", line)
        if m and m.group(2).strip() == heading:
            level = len(m.group(1))
            body = []
            for rest in lines[i + 1:]:
                n = re.match(r"^(#+) ", rest)
                if n and len(n.group(1)) <= level:
                    break
                body.append(rest)
            return "\n".join(body)
    raise AssertionError(f"no heading {heading!r}")


def _unquote(cell: str) -> str:
    cell = cell.strip()
    return cell[1:-1] if cell.startswith("`") and cell.endswith("`") else cell


def _where(page: Path) -> str:
    return page.relative_to(ROOT).as_posix()


# ----- the code's side ------------------------------------------------------------------------

def _toml_defaults(config: Config = Config()) -> dict[str, dict[str, str]]:
    """Section -> key -> value text, as `skeletrack config` prints them."""
    out: dict[str, dict[str, str]] = {}
    section = None
    for line in config_to_toml(config).splitlines():
        m = re.match(r"^\[([\w.]+)\]", line)
        if m:
            section = m.group(1)
            out[section] = {}
            continue
        m = re.match(r"^(\w+) = (.*)$", line)
        if m and section:
            out[section][m.group(1)] = m.group(2)
    return out


def _modules() -> dict[str, object]:
    names = {"skeletrack"} | {m.name for m in pkgutil.walk_packages(skeletrack.__path__, "skeletrack.")
                              if not m.name.endswith("__main__")}  # that one runs the command line
    return {name: importlib.import_module(name) for name in sorted(names)}


MODULES = _modules()
_short: dict[str, list[str]] = {}
for _full in MODULES:
    _short.setdefault(_full.rsplit(".", 1)[-1], []).append(_full)
SHORT_MODULES = {k: v[0] for k, v in _short.items() if len(v) == 1 and k != "skeletrack"}
CLASSES = {name: obj for mod in MODULES.values() for name, obj in vars(mod).items()
           if inspect.isclass(obj) and getattr(obj, "__module__", "").startswith("skeletrack") and not name.startswith("_")}


def _attr(obj, name: str):
    """getattr, also for dataclass fields without a default (not class attributes)."""
    if hasattr(obj, name):
        return getattr(obj, name)
    if inspect.isclass(obj) and dataclasses.is_dataclass(obj) and name in {f.name for f in dataclasses.fields(obj)}:
        return object()
    if inspect.ismodule(obj):
        sub = f"{obj.__name__}.{name}"
        if sub in MODULES:
            return MODULES[sub]
    raise AttributeError(name)


def _resolve(obj, parts: list[str]) -> bool:
    for part in parts:
        try:
            obj = _attr(obj, part)
        except AttributeError:
            return False
    return True


def _config_path(parts: list[str]) -> bool:
    obj = Config()
    for part in parts:
        if not (dataclasses.is_dataclass(obj) and part in {f.name for f in dataclasses.fields(obj)}):
            return False
        obj = getattr(obj, part)
    return not dataclasses.is_dataclass(obj)


def _subparsers() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


SUBPARSERS = _subparsers()
ALL_FLAGS = {flag for sub in SUBPARSERS.values() for flag in sub._option_string_actions} | {"--version"}


def _flag(token: str) -> str | None:
    token = token.strip("[](),;")
    m = re.match(r"^(--?[A-Za-z][\w-]*)", token)
    if not m:
        return None
    flag = m.group(1)
    return "-v" if flag == "-vv" else flag


# ----- the demo project the examples run in ---------------------------------------------------

_outputs: dict[tuple[str, ...], str] = {}


def _run_cli(argv: list[str]) -> str:
    key = tuple(argv)
    if key not in _outputs:
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            rc = main(list(argv))
        assert rc == 0, f"skeletrack {' '.join(argv)} exited with {rc}"
        _outputs[key] = buf.getvalue()
    return _outputs[key]


@pytest.fixture(scope="module")
def project(tmp_path_factory) -> Path:
    """`skeletrack synth --preset demo --out /tmp/x`, `skeletrack reconstruct /tmp/x`, out.json."""
    x = tmp_path_factory.mktemp("docs") / "x"
    _run_cli(["synth", "--preset", "demo", "--out", str(x)])
    _run_cli(["reconstruct", str(x)])
    shutil.copy(x / "pose-3d" / "skeletrack.json", x / "out.json")
    return x


# ----- parameters -----------------------------------------------------------------------------

def _param_rows(text: str) -> dict[str, str]:
    rows: dict[str, str] = {}
    for header, body in _tables(text):
        if [h.lower() for h in header[:2]] != ["key", "default"]:
            continue
        for cells in body:
            key, default = _unquote(cells[0]), _unquote(cells[1])
            assert key not in rows, f"{key} is in two parameter tables"
            assert cells[-1].strip(), f"{key}: empty meaning"
            rows[key] = default
    return rows


@pytest.mark.parametrize("stage", STAGES)
def test_parameter_tables_match_the_dataclasses_and_skeletrack_config(stage):
    page = STAGE_PAGES[stage]
    assert page.is_file(), f"no page for the {stage} stage"
    defaults = _toml_defaults()
    params = getattr(Config(), stage)
    # `skeletrack config` prints every field (nested Params as their own table).
    for section, values in defaults.items():
        if section == stage or section.startswith(stage + "."):
            obj = Config()
            for part in section.split("."):
                obj = getattr(obj, part)
            fields = {f.name for f in dataclasses.fields(obj)
                      if not dataclasses.is_dataclass(getattr(obj, f.name)) and "deprecated" not in f.metadata}
            assert set(values) == fields, f"`skeletrack config` [{section}] is not {type(obj).__name__}"
    expected = {}
    for section, values in defaults.items():
        if section == stage:
            expected.update(values)
        elif section.startswith(stage + "."):
            prefix = section[len(stage) + 1:] + "."
            expected.update({prefix + k: v for k, v in values.items()})
    text = _text(page)
    documented = _param_rows(text)
    missing = sorted(set(expected) - set(documented))
    unknown = sorted(set(documented) - set(expected))
    assert not missing, f"{_where(page)}: {type(params).__name__} fields missing from the table: {missing}"
    assert not unknown, f"{_where(page)}: table rows that are no {type(params).__name__} field: {unknown}"
    wrong = {k: (documented[k], expected[k]) for k in expected if documented[k] != expected[k]}
    assert not wrong, f"{_where(page)}: defaults (documented, `skeletrack config`): {wrong}"
    for section in defaults:
        if section == stage or section.startswith(stage + "."):
            assert f"`[{section}]`" in text, f"{_where(page)} never names its table [{section}]"
    assert f"`{type(params).__name__}`" in text or f".{type(params).__name__}`" in text


def test_chunk_params_table_in_parallel_md():
    from skeletrack.execution import ChunkParams

    documented = _param_rows(_text(DOCS / "parallel.md"))
    expected = {f.name: repr(getattr(ChunkParams(), f.name)) for f in dataclasses.fields(ChunkParams)}
    assert documented == expected


def test_grouping_params_in_input_md():
    from skeletrack.grouping import GroupingParams

    text = " ".join(_prose(DOCS / "input.md").split())
    for f in dataclasses.fields(GroupingParams):
        value = getattr(GroupingParams(), f.name)
        assert f"`{f.name}` {value!r}" in text, f"input.md: GroupingParams.{f.name} (default {value!r})"


def _stage_spans():
    for page in PAGES:
        for span in _spans(_prose(page)):
            m = re.match(rf"^((?:{'|'.join(STAGES)})(?:\.[a-z_][a-z0-9_]*)+)(?:\s*=\s*(.+))?$", span)
            if m:
                yield page, span, m.group(1), m.group(2)


def test_stage_key_spans_name_real_parameters():
    seen = 0
    for page, span, path, value in _stage_spans():
        parts = path.split(".")
        if parts[-1] in FILE_EXTENSIONS:
            continue
        seen += 1
        is_param = _config_path(parts)
        is_code = _resolve(MODULES[f"skeletrack.{parts[0]}"], parts[1:])
        assert is_param or (is_code and value is None), f"{_where(page)}: `{span}` is no parameter"
        if value is not None:
            data: dict = {}
            node = data
            for part in parts[:-1]:
                node = node.setdefault(part, {})
            node[parts[-1]] = tomllib.loads(f"v = {value}")["v"]
            config_from_dict(data)  # raises for a value the stage rejects
    assert seen > 25


def test_set_examples_are_accepted():
    items = []
    for page in PAGES:
        for m in re.finditer(r"--set[ =]([^\s`|)]+)", _text(page)):
            item = m.group(1).rstrip(".,;")
            if item and "=" in item and "STAGE" not in item:
                items.append((page, item))
    assert len(items) > 10
    for page, item in items:
        try:
            apply_overrides(Config(), [item])
        except Exception as exc:  # noqa: BLE001 - any failure is a wrong example
            pytest.fail(f"{_where(page)}: --set {item}: {exc}")


# ----- command line ---------------------------------------------------------------------------

def test_inline_flags_exist_in_the_parser():
    checked = 0
    for page in PAGES:
        for span in _spans(_prose(page)):
            if span.startswith("skeletrack "):
                try:
                    tokens = shlex.split(span)
                except ValueError:
                    tokens = span.split()
                command = tokens[1].strip("[]")
                if command.startswith("-"):
                    assert _flag(command) in ALL_FLAGS | {"-h", "--help"}, f"{_where(page)}: `{span}`"
                    continue
                assert command in SUBPARSERS, f"{_where(page)}: `{span}`: no command {command!r}"
                options = SUBPARSERS[command]._option_string_actions
                for token in tokens[2:]:
                    flag = _flag(token)
                    if flag:
                        checked += 1
                        assert flag in options, f"{_where(page)}: `{span}`: skeletrack {command} has no {flag}"
            elif span.startswith("-"):
                for token in span.split():
                    flag = _flag(token)
                    if flag and flag not in FOREIGN_FLAGS:
                        checked += 1
                        assert flag in ALL_FLAGS, f"{_where(page)}: `{span}`: no command has {flag}"
    assert checked > 60


def _command_lines():
    for page in PAGES:
        for block in _blocks(page):
            if block.info.startswith("python"):
                continue
            for k, line in enumerate(block.body.split("\n")):
                text = line[2:] if line.startswith("$ ") else line
                if text.startswith("skeletrack "):
                    yield page, block, k, text


def test_command_lines_in_code_blocks_parse():
    n = 0
    for page, block, _, text in _command_lines():
        argv = shlex.split(text.split(" | ")[0], comments=True)[1:]
        err = io.StringIO()
        try:
            with contextlib.redirect_stderr(err):
                build_parser().parse_args(argv)
        except SystemExit:
            pytest.fail(f"{_where(page)}:{block.line}: {text}: {err.getvalue().strip()}")
        n += 1
    assert n >= 6


def test_readme_flag_table_is_every_reconstruct_option():
    table = _section(_text(DOCS / "README.md"), "`skeletrack reconstruct` flags")
    documented = set()
    for _, rows in _tables(table):
        for cells in rows:
            for span in _spans(cells[0]):
                documented |= {f for f in map(_flag, span.split()) if f}
    options = set(SUBPARSERS["reconstruct"]._option_string_actions) - {"-h", "--help"}
    assert documented == options, (f"missing: {sorted(options - documented)}; "
                                   f"not options of reconstruct: {sorted(documented - options)}")


def test_readme_names_every_command():
    spans = _spans(_prose(DOCS / "README.md"))
    named = {s.split()[1] for s in spans if s.startswith("skeletrack ") and len(s.split()) > 1}
    assert set(SUBPARSERS) <= named, f"commands not in docs/README.md: {sorted(set(SUBPARSERS) - named)}"


def test_shell_sessions_print_what_the_pages_show(project):
    n = 0
    for page in PAGES:
        for block in _blocks(page):
            lines = block.body.rstrip("\n").split("\n")
            starts = [i for i, line in enumerate(lines) if line.startswith("$ skeletrack ")]
            for s, i in enumerate(starts):
                end = starts[s + 1] if s + 1 < len(starts) else len(lines)
                command = lines[i][2:].split(" | ")[0].replace(DEMO, str(project))
                output = _run_cli(shlex.split(command)[1:]).split("\n")
                actual = {line.rstrip() for line in output}
                for line in lines[i + 1:end]:
                    if re.search(r"time per frame|total time", line):
                        continue  # the machine's
                    want = line.replace(DEMO, str(project)).rstrip()
                    assert want in actual, f"{_where(page)}:{block.line}: `{lines[i]}` does not print {line!r}"
                n += 1
    assert n >= 3


# ----- references to the library --------------------------------------------------------------

def _is_identifier_path(text: str) -> bool:
    return bool(re.fullmatch(r"[A-Za-z_]\w*(\.[A-Za-z_]\w*)*", text))


def test_dotted_references_exist():
    checked = 0
    for page in PAGES:
        for span in _spans(_prose(page)):
            name = re.sub(r"\(.*\)$", "", span)
            if not _is_identifier_path(name) or "." not in name or name.rsplit(".", 1)[-1] in FILE_EXTENSIONS:
                continue
            parts = name.split(".")
            head = parts[0]
            if head == "skeletrack":
                ok = _resolve(skeletrack, parts[1:])
            elif head in STAGES:
                ok = _config_path(parts) or _resolve(MODULES[f"skeletrack.{head}"], parts[1:])
            elif head in SHORT_MODULES:
                ok = _resolve(MODULES[SHORT_MODULES[head]], parts[1:])
            elif head in CLASSES:
                ok = _resolve(CLASSES[head], parts[1:])
            else:
                continue
            checked += 1
            assert ok, f"{_where(page)}: `{span}` does not exist"
    assert checked > 40


def test_names_after_a_module_exist():
    """``Code: `skeletrack.x` (`a`, `b`)``: a and b are in skeletrack.x."""
    checked = 0
    for page in PAGES:
        text = _prose(page)
        for m in re.finditer(r"`(skeletrack(?:\.\w+)*)` \(([^()]*)\)", text):
            module = MODULES.get(m.group(1))
            if module is None:  # a function with its arguments named: it must exist
                assert _resolve(skeletrack, m.group(1).split(".")[1:]), f"{_where(page)}: no {m.group(1)}"
                continue
            for name in _spans(m.group(2)):
                if not _is_identifier_path(name) or name.rsplit(".", 1)[-1] in FILE_EXTENSIONS:
                    continue
                checked += 1
                assert _resolve(module, name.split(".")), f"{_where(page)}: {m.group(1)} has no {name}"
    assert checked > 30


def test_named_params_result_and_executor_classes_exist():
    for page in PAGES:
        for span in _spans(_prose(page)):
            name = re.sub(r"\(.*\)$", "", span)
            if re.fullmatch(r"[A-Z][a-z]+[A-Za-z]*(Params|Result|Problem|Noise|Executor|Tracker|Status)", name):
                assert name in CLASSES, f"{_where(page)}: no class {name}"


def test_python_blocks_parse_and_their_imports_resolve():
    n = 0
    for page in PAGES:
        for block in _blocks(page):
            if not block.info.startswith("python"):
                continue
            n += 1
            try:
                tree = ast.parse(block.body)
            except SyntaxError as exc:
                pytest.fail(f"{_where(page)}:{block.line}: {exc}")
            for node in ast.walk(tree):
                if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("skeletrack"):
                    module = importlib.import_module(node.module)
                    for alias in node.names:
                        assert _resolve(module, [alias.name]), f"{_where(page)}: {node.module} has no {alias.name}"
                elif isinstance(node, ast.Import):
                    for alias in node.names:
                        if alias.name.startswith("skeletrack"):
                            importlib.import_module(alias.name)
    assert n >= 8


def _runnable():
    return [b for page in PAGES for b in _blocks(page) if b.runnable]


@pytest.mark.parametrize("block", _runnable(), ids=lambda b: f"{b.page.name}:{b.line}")
def test_runnable_blocks_run_in_the_demo_project(block, project, monkeypatch):
    assert block.info.startswith("python"), "only python blocks are run"
    monkeypatch.chdir(project)
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(block.body, f"{block.page.name}:{block.line}", "exec"), {"__name__": "__docs__"})
    lines = block.body.rstrip("\n").split("\n")
    if PRINTS in lines:
        expected = [line[2:] if line.startswith("# ") else line[1:] for line in lines[lines.index(PRINTS) + 1:]]
        assert all(line.startswith("#") for line in lines[lines.index(PRINTS) + 1:])
        assert out.getvalue().rstrip("\n").split("\n") == expected


def test_some_blocks_are_runnable():
    pages = {b.page.name for b in _runnable()}
    assert {"input.md", "association.md", "correction.md", "triangulation.md", "tracking.md", "outputs.md",
            "parallel.md"} <= pages


# ----- tables that restate the code -----------------------------------------------------------

def test_joint_status_table():
    from skeletrack.structures import JointStatus

    text = _section(_text(DOCS / "triangulation.md"), "Joint statuses")
    rows = {_unquote(c[0]): int(c[1]) for _, body in _tables(text) for c in body}
    assert rows == {s.name: int(s.value) for s in JointStatus}


def test_calibration_and_detection_formats():
    from skeletrack.io import DETECTION_FORMATS
    from skeletrack.io.calibration import _FORMAT_ALIASES, CALIBRATION_FORMATS

    text = _section(_text(DOCS / "input.md"), "Calibrations")
    formats = {}
    for header, body in _tables(text):
        if header[0] != "`--calibration-format`":
            continue
        for cells in body:
            names = _spans(cells[0])
            formats[names[0]] = names[1:]
    assert set(formats) == set(CALIBRATION_FORMATS)
    for fmt, aliases in formats.items():
        for alias in aliases:
            assert _FORMAT_ALIASES.get(alias) == fmt, f"input.md: {alias} is no alias of {fmt}"
    detection = set(re.findall(r"^\*\*`(\w+)`\*\*:", _section(_text(DOCS / "input.md"), "2D detections"), re.M))
    assert detection == set(DETECTION_FORMATS)


def test_skeleton_table():
    from skeletrack.skeleton import SKELETONS, get_skeleton

    text = _section(_text(DOCS / "input.md"), "Skeletons")
    (header, body), = [t for t in _tables(text) if t[0][0] == "`--skeleton`"]
    names = set()
    for cells in body:
        name = _unquote(cells[0])
        sk = get_skeleton(name)
        names.add(sk.name)
        assert sk.name == name
        assert int(cells[1]) == sk.num_joints, name
        assert int(cells[2]) == sk.num_keypoints, name
        pairs = dict(re.findall(r"(\w+) (\d+)", cells[4]))
        assert {g: int(n) for g, n in pairs.items()} == {g: len(p) for g, p in sk.limb_pairs.items()}, name
    assert names == {get_skeleton(n).name for n in SKELETONS}


def test_outputs_layouts_match_written_files(project, tmp_path):
    from skeletrack.io import write_csv, write_npz, write_trc_files
    from skeletrack.io.reconstruction import read_reconstruction

    text = _text(DOCS / "outputs.md")
    doc = json.loads((project / "out.json").read_text())
    # The schema block and the field table of OUT.json.
    section = _section(text, "OUT.json")
    schema = next(b.body for b in _blocks(DOCS / "outputs.md") if '"schema"' in b.body)
    shown = set(re.findall(r'"(\w+)":', schema))
    present = set(doc) | set(doc["skeleton"]) | set(doc["tracks"][0]) | {k for a in doc["assignments"] for k in a}
    assert shown <= present, f"outputs.md shows keys the file does not have: {sorted(shown - present)}"
    assert set(doc) <= shown and set(doc["tracks"][0]) <= shown
    assert {k for a in doc["assignments"] for k in a} <= shown
    for _, body in _tables(section):
        for cells in body:
            for span in _spans(cells[0]):
                parts = span.split("[].")
                node = doc[parts[0]]
                if len(parts) == 2:
                    assert any(parts[1] in item for item in node), span
    # CSV and NPZ.
    rec = read_reconstruction(project / "out.json")
    npz_row = next(c for _, body in _tables(_section(text, "Other formats")) for c in body if c[0].startswith("`--npz"))
    keys = {s.split()[0] for s in _spans(npz_row[2]) if re.match(r"^\w+( \(|$)", s)}
    assert keys == set(np.load(write_npz(rec, tmp_path / "a.npz", 30.0)).files)
    lines = write_csv(rec, tmp_path / "a.csv", 30.0).read_text().split("\n")
    csv_block = next(b.body for b in _blocks(DOCS / "outputs.md") if b.body.startswith("frame,time,"))
    assert csv_block.strip().split("\n") == lines[:len(csv_block.strip().split("\n"))]
    assert "`frame,track,joint,x,y,z`" in text
    assert write_csv(rec, tmp_path / "b.csv").read_text().startswith("frame,track,joint,x,y,z\n")
    names = [p.name for p in write_trc_files(rec, tmp_path / "trc", 30.0)]
    assert names == [f"skeletrack_track{t.id}.trc" for t in sorted(rec.tracks, key=lambda t: t.id)]
    assert "`DIR/skeletrack_track<id>.trc`" in text


# ----- links ----------------------------------------------------------------------------------

def _slugs(page: Path) -> set[str]:
    out, seen = set(), {}
    for line in _prose(page).split("\n"):
        m = re.match(r"^#+ (.*)$", line)
        if m:
            slug = re.sub(r"[^\w\- ]", "", m.group(1).strip().lower()).replace(" ", "-")
            n = seen.get(slug, 0)
            seen[slug] = n + 1
            out.add(slug if n == 0 else f"{slug}-{n}")
    return out


def test_links_and_anchors_resolve():
    n = 0
    for page in PAGES:
        for m in re.finditer(r"\[[^\]]*\]\(([^)\s]+)\)", _prose(page)):
            target = m.group(1)
            if re.match(r"^[a-z]+:", target):
                continue
            path, _, anchor = target.partition("#")
            file = (page.parent / path).resolve() if path else page
            assert file.exists(), f"{_where(page)}: broken link {target}"
            if anchor:
                assert file.suffix == ".md" and anchor in _slugs(file), f"{_where(page)}: no #{anchor} in {path or page.name}"
            n += 1
    assert n > 50


def test_every_page_is_in_the_index():
    index = _text(DOCS / "README.md")
    for page in PAGES:
        if page.name != "README.md":
            assert f"]({page.name})" in index, f"{page.name} is not linked from docs/README.md"


def test_how_a_frame_flows_lists_the_steps_as_associate_views_calls_them():
    """docs/README.md's table of a frame's steps is associate_views' calls, in its order."""
    import ast
    import importlib
    import inspect

    from skeletrack import frame

    text = _text(DOCS / "README.md")
    table = text.split("<!-- frame-steps -->", 1)[1].split("\n\n", 1)[0]
    documented = re.findall(r"^\| \d+ \| `([\w.]+)` \|", table, re.M)
    tree = ast.parse(inspect.getsource(frame.associate_views))
    called = [node.func.id for node in ast.walk(tree) if isinstance(node, ast.Call) and isinstance(node.func, ast.Name)]
    steps = []
    for name in called:
        obj = getattr(frame, name, None)
        module = getattr(obj, "__module__", "")
        if callable(obj) and module.startswith("skeletrack.") and module != "skeletrack.frame":
            steps.append(f"{module}.{name}")
    assert documented == steps
    for dotted in documented:  # and each names a real function
        module, _, name = dotted.rpartition(".")
        assert callable(getattr(importlib.import_module(module), name))
