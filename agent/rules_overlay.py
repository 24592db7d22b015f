"""Rules files that change another one (`extends:`), and where each merged part was written.

An overlay names its base, relative to its own folder, and lists only what it changes:

    version: 1
    extends: rules.yaml
    definitions:
      stopped: speed_kph < 1.5

`signals`, `labels`, `definitions` and `modes` merge entry by entry (an overlay entry
replaces the base's entry of that name whole); a rule with the id of a base rule replaces
that rule whole, in its place, and other rules are added after the base's. Bases may extend
further. Errors keep naming the file and line an operator wrote: a merged part is located
in the file it came from.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, TypeVar

from .yamlio import FileError, Loc, Marks, field_name, load_yaml

SECTIONS = ("signals", "labels", "definitions", "modes")
E = TypeVar("E", bound=FileError)
MAX_DEPTH = 8


class Origins:
    """Where the parts of a (merged) rules document were written: by a part's path in the
    document, the document it came from and its path there (the longest path known wins)."""

    def __init__(self, path: str, marks: Marks) -> None:
        self.path, self.marks = path, marks
        self.parts: dict[Loc, tuple[Origins, Loc]] = {}

    def locate(self, loc: Loc) -> tuple[str, int | None, Loc]:
        """(file, line, path in that file) of `loc`."""
        loc = tuple(loc)
        for n in range(len(loc), 0, -1):
            hit = self.parts.get(loc[:n])
            if hit is not None:
                doc, at = hit
                return doc.locate((*at, *loc[n:]))
        return self.path, self.marks.line(loc), loc

    def error(self, error: type[E], loc: Loc, message: str) -> E:
        path, line, real = self.locate(loc)
        return error(path, line, field_name(real), message)


def read_document(
    path: str | Path, error: type[FileError], chain: tuple[Path, ...] = ()
) -> tuple[Any, Origins, tuple[str, ...]]:
    """The rules document at `path` with its bases merged in: (data, origins, the files read,
    this one first)."""
    data, marks = load_yaml(path, error)
    doc = Origins(str(path), marks)
    if not isinstance(data, dict) or "extends" not in data:
        return data, doc, (str(path),)
    ref = data.pop("extends")
    if not isinstance(ref, str) or not ref.strip():
        raise doc.error(error, ("extends",), "expected the path of the rules file this one changes")
    base_path = Path(path).parent / ref
    here = Path(path).resolve()
    if base_path.resolve() in (*chain, here):
        names = " -> ".join(str(p) for p in (*chain, here, base_path.resolve()))
        raise doc.error(error, ("extends",), f"rules files extend each other in a cycle: {names}")
    if len(chain) >= MAX_DEPTH:
        raise doc.error(error, ("extends",), f"more than {MAX_DEPTH} levels of `extends`")
    if not base_path.is_file():
        raise doc.error(
            error, ("extends",), f"'{ref}' is not a file (looked for {base_path}, relative "
            "to this file's folder)"
        )  # fmt: skip
    base, base_doc, read = read_document(base_path, error, (*chain, here))
    if not isinstance(base, dict):
        raise base_doc.error(error, (), "the extended rules file must be a mapping")
    merged, origins = _merge(base, base_doc, data, doc)
    return merged, origins, (str(path), *read)


def _merge(
    base: dict[str, Any], base_doc: Origins, over: dict[str, Any], over_doc: Origins
) -> tuple[dict[str, Any], Origins]:
    out = Origins(over_doc.path, over_doc.marks)  # the overlay's own keys stay where written
    merged: dict[str, Any] = {}
    for key in (*base, *(k for k in over if k not in base)):
        if key not in over:
            merged[key] = base[key]
            out.parts[(key,)] = (base_doc, (key,))
        elif key in SECTIONS and isinstance(base.get(key), dict) and isinstance(over[key], dict):
            merged[key] = {**base[key], **over[key]}
            out.parts[(key,)] = (base_doc, (key,))
            for name in over[key]:
                out.parts[(key, name)] = (over_doc, (key, name))
        elif key == "rules" and isinstance(base.get(key), list) and isinstance(over[key], list):
            merged[key] = _merge_rules(base[key], base_doc, over[key], over_doc, out)
        else:
            merged[key] = over[key]
    return merged, out


def _merge_rules(
    base: list[Any], base_doc: Origins, over: list[Any], over_doc: Origins, out: Origins
) -> list[Any]:
    rules = list(base)
    for i in range(len(base)):
        out.parts[("rules", i)] = (base_doc, ("rules", i))
    ids = [r.get("id") if isinstance(r, dict) else None for r in base]
    for j, rule in enumerate(over):
        rid = rule.get("id") if isinstance(rule, dict) else None
        i = ids.index(rid) if rid is not None and rid in ids else len(rules)
        if i == len(rules):
            rules.append(rule)
            ids.append(rid)
        else:
            rules[i] = rule
        out.parts[("rules", i)] = (over_doc, ("rules", j))
    return rules
