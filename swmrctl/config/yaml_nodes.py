"""Reading a config file: YAML composed into nodes and walked by hand, so that every key and list item keeps
its line; pydantic then validates the plain data and its first error is mapped back to a ConfigError naming
the file, the dotted key (`limits.drive_velocity`, `wheels[2].x`) and the line.

Also the base of every section of a file (unknown keys rejected with "did you mean") and the lookup of a
file by path or by the name of a shipped one.

A hostile file is refused before it costs much: at most MAX_FILE_BYTES, nested at most MAX_DEPTH levels
(also through aliases, which catches recursive ones), and at most MAX_VALUES values once every alias is
expanded (which catches "billion laughs" alias bombs).
"""

from __future__ import annotations

import difflib
from importlib.resources import files
from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, ConfigDict, ValidationError, ValidationInfo, model_validator

from .errors import ConfigError, invalid, show

Loc = tuple[str | int, ...]

MAX_FILE_BYTES = 1_000_000  # the shipped files are 1 to 4 kB; 10 000 waypoints take about 250 kB
MAX_DEPTH = 20  # mappings and lists inside each other; the files use 4
MAX_VALUES = 100_000  # mapping keys, values and list items, every alias expanded


class Section(BaseModel):
    """One mapping of a config file. Unknown keys are rejected, naming the closest known one."""

    model_config = ConfigDict(extra="forbid", populate_by_name=True)

    @model_validator(mode="before")
    @classmethod
    def _known_keys(cls, data: Any) -> Any:
        if isinstance(data, dict):
            keys = [field.alias or name for name, field in cls.model_fields.items()]
            for key in data:
                if key in keys or key in cls.model_fields:
                    continue
                close = difflib.get_close_matches(str(key), keys, n=1)
                hint = f"did you mean `{close[0]}`?" if close else f"known keys: {', '.join(keys)}"
                raise invalid(f"unknown key; {hint}", key)
        return data


def source(info: ValidationInfo) -> str:
    """The file being validated, for a validator to keep."""
    return (info.context or {}).get("source", "<dict>")


def line_of(info: ValidationInfo, *loc: str | int) -> int | None:
    """The line of the key at `loc` in the file being validated (None for data that came from a dict)."""
    return lines_of(info).get(loc)


def lines_of(info: ValidationInfo) -> dict[Loc, int]:
    """The line of every key of the file being validated (empty for data that came from a dict)."""
    return (info.context or {}).get("lines", {})


def locate(lines: dict[Loc, int], loc: Loc) -> int | None:
    """The line of the key at `loc`, or where the file lacks it, of the closest mapping that holds it (line 1,
    the document, for a key of the top level); None for data that came from a dict."""
    return next((lines[loc[:k]] for k in range(len(loc), -1, -1) if loc[:k] in lines), None)


def _dotted(loc: Loc) -> str:
    text = ""
    for part in loc:
        text += f"[{part}]" if isinstance(part, int) else (f".{part}" if text else str(part))
    return text


class _Loader(yaml.SafeLoader):
    """PyYAML's safe loader, refusing to compose nodes nested deeper than MAX_DEPTH (its composer recurses,
    so a file of a thousand nested lists would otherwise end in a RecursionError)."""

    def __init__(self, text: str, fail):
        self._fail = fail
        self._depth = 0
        super().__init__(text)

    def compose_node(self, parent, index):
        if self._depth >= MAX_DEPTH:
            raise self._fail(f"nests lists and mappings deeper than {MAX_DEPTH} levels", self.peek_event().start_mark)
        self._depth += 1
        try:
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1


def _compose(text: str, file: str, kind: str) -> tuple[Any, dict[Loc, int]]:
    """Plain data from YAML text, and the line of every mapping key and list item (and () for the top)."""
    lines: dict[Loc, int] = {(): 1}
    values = 0

    def fail(message: str, mark: yaml.Mark | None = None, loc: Loc = ()) -> ConfigError:
        return ConfigError(file, message, _dotted(loc) or None, mark.line + 1 if mark else 1, kind)

    def build(node: yaml.Node, loc: Loc) -> Any:
        nonlocal values
        values += 1
        if values > MAX_VALUES:
            raise fail(f"holds more than {MAX_VALUES} values once its aliases are expanded", node.start_mark, loc)
        if len(loc) > MAX_DEPTH:
            raise fail(f"nests deeper than {MAX_DEPTH} levels through aliases (a recursive alias?)", node.start_mark)
        lines.setdefault(loc, node.start_mark.line + 1)
        if isinstance(node, yaml.MappingNode):
            loader.flatten_mapping(node)  # YAML merge keys (<<)
            mapping: dict[str, Any] = {}
            for key_node, value_node in node.value:
                line = key_node.start_mark.line + 1
                key = loader.construct_object(key_node) if isinstance(key_node, yaml.ScalarNode) else None
                if not isinstance(key, str):
                    shown = show(key) if isinstance(key_node, yaml.ScalarNode) else f"a {key_node.id}"
                    raise ConfigError(file, f"keys must be names, got {shown}", _dotted(loc) or None, line, kind)
                if key in mapping:
                    raise ConfigError(file, "duplicate key", _dotted(loc + (key,)), line, kind)
                lines[loc + (key,)] = line
                mapping[key] = build(value_node, loc + (key,))
            return mapping
        if isinstance(node, yaml.SequenceNode):
            return [build(item, loc + (i,)) for i, item in enumerate(node.value)]
        try:
            return loader.construct_object(node)
        except ValueError as err:  # a date that does not exist, an integer of more than 4300 digits
            raise fail(f"cannot be read as a value: {err}", node.start_mark, loc) from None

    loader = None
    try:
        loader = _Loader(text, fail)
        root = loader.get_single_node()
        return (None if root is None else build(root, ())), lines
    except yaml.MarkedYAMLError as err:
        mark = err.problem_mark or err.context_mark
        problem = err.problem or err.context
        if err.context and err.problem and err.context_mark:
            problem += f" ({err.context} on line {err.context_mark.line + 1})"
        raise ConfigError(file, f"malformed YAML: {problem}", None, mark.line + 1 if mark else None, kind) from None
    except yaml.reader.ReaderError as err:  # a character YAML does not allow, such as NUL
        line = text.count("\n", 0, err.position) + 1
        code = err.character if isinstance(err.character, int) else ord(err.character)
        raise ConfigError(file, f"malformed YAML: the character U+{code:04X} is not allowed", None, line, kind) from None
    except yaml.YAMLError as err:
        raise ConfigError(file, f"malformed YAML: {err}", None, 1, kind) from None
    finally:
        if loader is not None:
            loader.dispose()


def _describe(error: dict[str, Any], tags: tuple[str, ...]) -> str:
    ctx = error.get("ctx") or {}
    kind = error["type"]
    if kind == "swmrctl":
        return ctx["message"]
    if kind == "missing":
        return "required key is missing"
    if kind in ("model_type", "model_attributes_type", "dict_type"):
        return f"must be a mapping of keys, got {show(error['input'])}"
    if kind == "list_type":
        return f"must be a list, got {show(error['input'])}"
    if kind == "literal_error":
        return f"must be one of {ctx['expected']}, got {show(error['input'])}"
    if kind == "union_tag_invalid":
        return f"must be one of {', '.join(tags)}, got {show(error['input']['type'])}"
    if kind == "union_tag_not_found":
        return f"required key is missing (one of {', '.join(tags)})"
    return f"{error['msg'][0].lower()}{error['msg'][1:]}, got {show(error['input'])}"


def _config_error(
    err: ValidationError, data: Any, lines: dict[Loc, int], file: str, kind: str, tags: tuple[str, ...]
) -> ConfigError:
    """The first validation error, located in the file: pydantic's location without union tags."""
    error = err.errors(include_url=False)[0]
    loc: Loc = ()
    node = data
    for part in error["loc"]:
        if isinstance(node, dict) and part not in node and part == node.get("type") and part in tags:
            continue  # the discriminated union's tag, not a key of the file
        loc += (part,)
        node = node.get(part) if isinstance(node, dict) else None
    loc += tuple((error.get("ctx") or {}).get("at", ()))
    if error["type"] in ("union_tag_invalid", "union_tag_not_found"):
        loc += ("type",)
    return ConfigError(file, _describe(error, tags), _dotted(loc) or None, locate(lines, loc), kind)


def validate(
    model: type[Section],
    data: Any,
    file: str,
    kind: str,
    lines: dict[Loc, int],
    tags: tuple[str, ...] = (),
    **context: Any,
):
    """`data` validated as `model`, or the ConfigError of its first problem; `tags` are the values of the
    `type` keys that select a member of a discriminated union (the path types)."""
    if data is None:
        raise ConfigError(file, "is empty", None, lines.get(()), kind)
    if not isinstance(data, dict):
        raise ConfigError(file, f"the top level must be a mapping of keys, got {show(data)}", None, 1, kind)
    try:
        return model.model_validate(data, context={"source": file, "lines": lines, **context})
    except ValidationError as err:
        raise _config_error(err, data, lines, file, kind, tags) from None


def read_yaml(path: Path, kind: str) -> tuple[Any, dict[Loc, int]]:
    """The plain data of a YAML file and the line of every key in it."""
    try:
        text = read_text(path, MAX_FILE_BYTES, kind)
    except FileNotFoundError:
        raise ConfigError(path, "no such file", kind=kind) from None
    except IsADirectoryError:
        raise ConfigError(path, f"is a folder, not a {kind}", kind=kind) from None
    except OSError as err:
        raise ConfigError(path, f"cannot be read: {err}", kind=kind) from None
    return _compose(text, str(path), kind)


def read_text(path: Path, most: int, kind: str) -> str:
    """The UTF-8 text of a regular file of at most `most` bytes; ConfigError otherwise (naming the line of a
    byte that is not UTF-8). OSError as open() raises it."""
    if path.exists() and not path.is_dir() and not path.is_file():
        raise ConfigError(path, f"is not a regular file (a device or a pipe?), not a {kind}", kind=kind)
    with path.open("rb") as stream:
        data = stream.read(most + 1)
    if len(data) > most:
        raise ConfigError(path, f"is larger than {most // 1_000_000} MB: not a {kind}", kind=kind)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as err:
        line = data.count(b"\n", 0, err.start) + 1
        raise ConfigError(path, f"cannot be read: not UTF-8 text ({err.reason} at byte {err.start})", None, line,
                          kind) from None


def _shipped_dir(package: str) -> Path:
    return Path(str(files(package)))


def shipped(package: str) -> list[str]:
    """Names of the YAML files shipped in `package`, without .yaml."""
    return sorted(p.name.removesuffix(".yaml") for p in _shipped_dir(package).iterdir() if p.name.endswith(".yaml"))


def resolve(ref: str | Path, package: str, kind: str) -> Path:
    """A file path as given, or a bare name (with or without .yaml) of a file shipped in `package`.

    A bare name that is not a file here (absent, or a folder such as an earlier run's) is looked up
    among the shipped files.
    """
    path = Path(ref)
    try:
        if path.is_file() or path.parent != Path("."):
            return path
        shipped_file = _shipped_dir(package) / f"{path.name.removesuffix('.yaml')}.yaml"
        if shipped_file.is_file():
            return shipped_file
        folder = path.is_dir()
    except OSError as err:  # a name longer than the file system takes (ENAMETOOLONG), ...
        raise ConfigError(ref, f"cannot be read: {err.strerror or err}", kind=kind) from None
    here = f"is a folder, not a {kind}" if folder else "no such file"
    raise ConfigError(ref, f"{here}, and none of that name is shipped ({', '.join(shipped(package))})", kind=kind)
