"""The README and docs stay true to the tool: every `swmrctl` command in the README's code blocks parses against
the real command line (an unknown command or option fails), every option of every command appears in the README
or docs/, and docs/files.md's key tables and the config models name the same keys."""

from __future__ import annotations

import re
import shlex
import typing
from pathlib import Path

import pytest
from pydantic import BaseModel
from typer.main import get_command

from swmrctl.cli import app
from swmrctl.config import RobotConfig, TrajectoryConfig

try:  # Typer >= 0.20 carries its own copy of click
    from typer._click.exceptions import UsageError
except ImportError:  # pragma: no cover
    from click import UsageError

REPO = Path(__file__).resolve().parents[1]
README = (REPO / "README.md").read_text(encoding="utf-8")
DOCS = "\n".join(path.read_text(encoding="utf-8") for path in sorted((REPO / "docs").glob("*.md")))
CLI = get_command(app)


def _code_blocks(text: str) -> list[str]:
    return re.findall(r"^```(?:sh|bash|console)?\n(.*?)^```", text, flags=re.S | re.M)


def readme_commands() -> list[list[str]]:
    """Every `swmrctl ...` (or `.venv/bin/swmrctl ...`) of the README's code blocks, as its arguments."""
    commands = []
    for block in _code_blocks(README):
        for line in block.splitlines():
            for part in re.split(r"&&|;|\|", line.split(" #")[0]):
                if not part.split() or Path(part.split()[0]).name != "swmrctl":
                    continue  # another program's line (ros2 topic pub ...): its quoting is its own
                commands.append(shlex.split(part.strip())[1:])
    return commands


def parse(args: list[str]) -> None:
    """Parse `swmrctl ARGS` as the command line would, without running it; click's UsageError when it is wrong."""
    if args in (["--version"], ["-h"], ["--help"]):  # eager: they print and exit before any command
        return
    with CLI.make_context("swmrctl", list(args)) as ctx:
        rest = [*getattr(ctx, "_protected_args", getattr(ctx, "protected_args", [])), *ctx.args]
        if not rest:
            return
        name, command, rest = CLI.resolve_command(ctx, rest)
        if command is None:
            raise UsageError(f"no such command '{name}'")
        with command.make_context(name, rest, parent=ctx):
            pass


def test_the_readme_has_commands_and_the_quick_start():
    commands = readme_commands()
    assert len(commands) >= 8
    assert [] in commands or ["track"] in commands  # `.venv/bin/swmrctl track`, the default job
    assert "./setup.sh && .venv/bin/swmrctl track" in README
    assert "./setup.sh test && .venv/bin/python -m pytest -q" in README


@pytest.mark.parametrize("args", readme_commands(), ids=lambda args: " ".join(args) or "(none)")
def test_every_readme_command_parses(args):
    parse(args)


@pytest.mark.parametrize("args", [["trak"], ["track", "--no-such-option"], ["report", "DIR", "--colour", "red"]])
def test_the_parse_refuses_what_the_command_line_refuses(args):
    with pytest.raises(UsageError):
        parse(args)


def _options() -> list[tuple[str, str]]:
    """(command, long option) of every command's options, the root's included."""
    found = []
    for name, command in [("swmrctl", CLI), *CLI.commands.items()]:
        for param in command.params:
            if getattr(param, "param_type_name", "") == "option":
                found += [(name, opt) for opt in (*param.opts, *param.secondary_opts) if opt.startswith("--")]
    return found


@pytest.mark.parametrize("command,option", _options())
def test_every_option_is_documented(command, option):
    text = README + DOCS
    assert re.search(re.escape(option) + r"(?![\w-])", text), f"{command} {option} is in neither README.md nor docs/"


def test_the_readme_is_a_short_page():
    assert len(README.splitlines()) <= 300


# --- docs/files.md against the config models -------------------------------------------------------------


def _models() -> list[type[BaseModel]]:
    seen: list[type[BaseModel]] = []

    def visit(annotation):
        if isinstance(annotation, type) and issubclass(annotation, BaseModel):
            if annotation not in seen:
                seen.append(annotation)
                for field in annotation.model_fields.values():
                    visit(field.annotation)
            return
        for arg in typing.get_args(annotation):
            visit(arg)

    visit(RobotConfig)
    visit(TrajectoryConfig)
    return seen


def model_keys() -> set[str]:
    return {field.alias or name for model in _models() for name, field in model.model_fields.items()}


def model_values() -> set[str]:
    """The fixed values of the models' Literal fields (a path's `type`, an orientation's `mode`, ...)."""
    values = set()

    def literals(annotation):
        if typing.get_origin(annotation) is typing.Literal:
            values.update(str(value) for value in typing.get_args(annotation))
        for arg in typing.get_args(annotation):
            literals(arg)

    for model in _models():
        for field in model.model_fields.values():
            literals(field.annotation)
    return values


def _input_file_sections() -> str:
    files = (REPO / "docs" / "files.md").read_text(encoding="utf-8")
    return files[files.index("## Robot file"):files.index("## Run folder")]


def documented_keys() -> set[str]:
    """The keys docs/files.md's tables of the robot and trajectory files name: the first column's backticked
    names (dotted paths and `[i]` split), and the path table's "keys" column."""
    keys = set()
    keys_column = None
    for line in _input_file_sections().splitlines():
        if not line.startswith("|") or set(line) <= set("|-: "):
            continue
        cells = [cell.strip() for cell in line.strip("|").split("|")]
        if cells[0] in ("key", "`type`", "column"):
            if cells[0] == "`type`":  # the path table: one row per value of `type`
                keys.add("type")
            keys_column = cells.index("keys (default)") if "keys (default)" in cells else None
            continue
        texts = [cells[0]] + ([cells[keys_column]] if keys_column is not None and len(cells) > keys_column else [])
        for text in texts:
            for span in re.findall(r"`([^`]+)`", text):
                keys.update(part for part in re.split(r"[.\[\]\s,]+", span) if re.fullmatch(r"[a-z_][a-z0-9_]*", part)
                            and part != "i")
    return keys


def test_every_key_of_docs_files_is_a_config_key():
    unknown = documented_keys() - model_keys() - model_values()
    assert not unknown, f"docs/files.md names keys the config models do not have: {sorted(unknown)}"


def test_every_config_key_is_in_docs_files():
    missing = model_keys() - documented_keys()
    assert not missing, f"config keys docs/files.md does not document: {sorted(missing)}"
