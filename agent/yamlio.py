"""YAML files with line numbers, and the typed error every bad file turns into.

Errors name the file, the line and the field (`config/rules.yaml:12: rules[0].formula: ...`)
so an operator can fix a rules or config file without reading a traceback.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

Loc = tuple[str | int, ...]


class FileError(ValueError):
    """A file that cannot be used: where (file, line, field) and what was expected."""

    def __init__(self, path: str | Path, line: int | None, field: str, message: str) -> None:
        self.path = str(path)
        self.line = line
        self.field = field
        self.message = message
        where = f"{self.path}:{line}" if line else self.path
        super().__init__(f"{where}: {field + ': ' if field else ''}{message}")


def field_name(loc: Iterable[str | int]) -> str:
    """('rules', 0, 'formula') -> 'rules[0].formula'."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += f".{part}" if out else str(part)
    return out


class Marks:
    """Line of every mapping key and sequence item, by path."""

    def __init__(self, lines: dict[Loc, int]) -> None:
        self._lines = lines

    def line(self, loc: Loc) -> int | None:
        """The line of `loc`, or of its nearest ancestor the file has."""
        loc = tuple(loc)
        while loc:
            if loc in self._lines:
                return self._lines[loc]
            loc = loc[:-1]
        return self._lines.get((), None)

    def has(self, loc: Loc) -> bool:
        return tuple(loc) in self._lines


def load_yaml(path: str | Path, error: type[FileError] = FileError) -> tuple[Any, Marks]:
    """Parse a YAML file into plain data plus the line of each key; duplicate keys are errors."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise error(p, None, "", "file not found") from None
    except (OSError, UnicodeDecodeError) as e:
        raise error(p, None, "", f"cannot read: {e}") from None
    try:
        node, data = _parse(text)
    except yaml.MarkedYAMLError as e:
        mark = e.problem_mark or e.context_mark
        line = mark.line + 1 if mark else None
        what = (e.problem or "invalid YAML").strip()
        raise error(
            p, line, "", f"invalid YAML: {what} (truncated or mis-indented file?)"
        ) from None
    except yaml.YAMLError as e:
        raise error(p, None, "", f"invalid YAML: {e}") from None
    lines: dict[Loc, int] = {}
    if node is not None:
        lines[()] = node.start_mark.line + 1
        _walk(node, (), lines, p, error)
    return data, Marks(lines)


# libyaml's parser where PyYAML was built with it (about 8x the pure-Python one's speed on a
# palette); the same resolver and safe constructor either way, so the same data
_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def _parse(text: str) -> tuple[yaml.Node | None, Any]:
    """The document's node tree (for the lines) and its data, made from that tree: one
    parse, not one for each."""
    loader = _LOADER(text)
    try:
        node = loader.get_single_node()
        return node, (loader.construct_document(node) if node is not None else None)
    finally:
        loader.dispose()


def _walk(
    node: yaml.Node, loc: Loc, lines: dict[Loc, int], path: Path, error: type[FileError]
) -> None:
    if isinstance(node, yaml.MappingNode):
        seen: set[str] = set()
        for key_node, value_node in node.value:
            key = str(key_node.value)
            here = (*loc, key)
            if key in seen:
                raise error(path, key_node.start_mark.line + 1, field_name(here), "duplicate key")
            seen.add(key)
            lines[here] = key_node.start_mark.line + 1
            _walk(value_node, here, lines, path, error)
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            here = (*loc, i)
            lines[here] = item.start_mark.line + 1
            _walk(item, here, lines, path, error)


def from_validation(
    e: ValidationError, path: str | Path, marks: Marks, error: type[FileError] = FileError
) -> FileError:
    """The first pydantic error as a FileError with its line; the rest are counted."""
    loc, msg = first_validation_error(e)
    return error(path, marks.line(loc), field_name(loc), msg)


def first_validation_error(e: ValidationError) -> tuple[Loc, str]:
    """The most useful of pydantic's errors (where, what), the rest counted in the text."""
    # a misspelt key shows up as "unknown" plus "missing": the unknown one is the useful one
    errs = sorted(e.errors(), key=lambda x: x["type"] != "extra_forbidden")
    first = errs[0]
    loc = tuple(p for p in first["loc"] if not (isinstance(p, str) and p.startswith("function-")))
    msg = _describe(first)
    if len(errs) > 1:
        msg += f" (and {len(errs) - 1} more error{'s' if len(errs) > 2 else ''})"
    return loc, msg


def _describe(err: Any) -> str:
    kind = err["type"]
    got = err.get("input")
    if kind == "extra_forbidden":
        return "unknown key (check its spelling; see the documented keys)"
    if kind == "missing":
        return "required key is missing"
    shown = repr(got) if not isinstance(got, (dict, list)) else type(got).__name__
    return f"{err['msg']}; got {shown}"


def write_yaml(path: str | Path, data: Any) -> None:
    """Write plain data (dicts, lists, numbers, strings) as block YAML, keys in order."""
    Path(path).write_text(yaml.safe_dump(data, sort_keys=False))
