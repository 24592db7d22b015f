"""The flight record: a folder written incrementally and crash-safe, and its reader.

Layout (schema version 1, documented in docs/RECORD.md):

- `record.json`   written first: schema version, sample period, column names, the code
                  tables of the categorical columns (`mode`, `phase`, rule status), metadata
- `samples.f64`   one row per monitor sample, little-endian float64 in column order,
                  appended through a buffer flushed at least every `flush_s`; a row cut by
                  a crash is ignored by the reader
- `events.jsonl`  one JSON object per line (`t_s`, `kind`, ...), flushed at once
- `plans.jsonl`   every planning round: candidate paths, classification, robustness
- `costmaps/NNN_<why>.npz`  cost-map snapshots (at mode switches and at the end)

The writer does no allocation-heavy work per sample (a struct pack into a bytearray), so
it can run inside the monitor task at 10 Hz and far beyond.
"""

from __future__ import annotations

import json
import math
import os
import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

SCHEMA_VERSION = 1
STATUS_CODES = ("undecided", "satisfied", "violated")


class RecordError(ValueError):
    """A record folder that cannot be read (names the file and what is wrong)."""


def jsonable(v: Any) -> Any:
    """`v` with numpy values made plain and non-finite floats made JSON-safe: NaN -> null,
    +-inf -> "inf"/"-inf" (the one convention of records, summaries and the ground link)."""
    if isinstance(v, float) and not math.isfinite(v):
        return None if math.isnan(v) else ("inf" if v > 0 else "-inf")
    if isinstance(v, np.ndarray):
        return jsonable(v.tolist())
    if isinstance(v, np.generic):
        return jsonable(v.item())
    if isinstance(v, dict):
        return {str(k): jsonable(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [jsonable(x) for x in v]
    return v


class Recorder:
    """`rec = Recorder(dir, columns, codes, dt_s, meta)`; `rec.sample(t, values)` per sample
    (`values` in column order, floats; categorical columns as their codes); `rec.event(...)`;
    `rec.close()` (also on `with`)."""

    def __init__(
        self,
        path: str | Path,
        columns: Sequence[str],
        codes: Mapping[str, Sequence[str]],
        dt_s: float,
        meta: Mapping[str, Any] | None = None,
        flush_s: float = 1.0,
    ) -> None:
        self.path = Path(path)
        self.path.mkdir(parents=True, exist_ok=True)
        (self.path / "costmaps").mkdir(exist_ok=True)
        self.columns = tuple(columns)
        if len(set(self.columns)) != len(self.columns):
            raise ValueError("duplicate column names")
        self.codes = {k: tuple(v) for k, v in codes.items()}
        self.dt_s = dt_s
        header = {
            "schema_version": SCHEMA_VERSION,
            "dt_s": dt_s,
            "columns": list(self.columns),
            "codes": {k: list(v) for k, v in self.codes.items()},
            "meta": jsonable(dict(meta or {})),
        }
        tmp = self.path / "record.json.tmp"
        tmp.write_text(json.dumps(header, indent=1))
        os.replace(tmp, self.path / "record.json")
        self._row = struct.Struct("<" + "d" * len(self.columns))
        self._buf = bytearray()
        self._samples = open(self.path / "samples.f64", "wb")  # noqa: SIM115
        self._events = open(self.path / "events.jsonl", "w", encoding="utf-8")  # noqa: SIM115
        self._plans = open(self.path / "plans.jsonl", "w", encoding="utf-8")  # noqa: SIM115
        self.flush_s = flush_s
        self._last_flush_t = -math.inf
        self.rows = 0
        self._snapshots = 0
        self.closed = False

    def code(self, column: str, value: str) -> float:
        return float(self.codes[column].index(value))

    def sample(self, t_s: float, values: Sequence[float]) -> None:
        self._buf += self._row.pack(*values)
        self.rows += 1
        if t_s - self._last_flush_t >= self.flush_s:
            self.flush()
            self._last_flush_t = t_s

    def event(self, t_s: float, kind: str, **fields: Any) -> None:
        self._events.write(json.dumps(jsonable({"t_s": t_s, "kind": kind, **fields})) + "\n")
        self._events.flush()

    def plan(
        self,
        t_s: float,
        reason: str,
        mode: str,
        candidates: list[dict[str, Any]],
        **route: Any,
    ) -> None:
        """One planning round; `route`: what the chosen route was planned with (its stops)."""
        obj = {"t_s": t_s, "reason": reason, "mode": mode, "candidates": candidates, **route}
        self._plans.write(json.dumps(jsonable(obj)) + "\n")
        self._plans.flush()

    def costmap(self, why: str, **arrays: Any) -> Path:
        p = self.path / "costmaps" / f"{self._snapshots:03d}_{why}.npz"
        self._snapshots += 1
        np.savez_compressed(p, **arrays)
        return p

    def flush(self) -> None:
        if self._buf:
            self._samples.write(self._buf)
            self._buf.clear()
        self._samples.flush()

    def close(self) -> None:
        if self.closed:
            return
        self.flush()
        for f in (self._samples, self._events, self._plans):
            f.close()
        self.closed = True

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass
class Record:
    path: Path
    dt: float
    samples: dict[str, np.ndarray]
    events: list[dict[str, Any]]
    plans: list[dict[str, Any]]
    meta: dict[str, Any]
    costmaps: list[Path] = field(default_factory=list)
    truncated: bool = False  # the last row or line was cut (the writer did not close)
    # perception accuracy against the simulator's truth (perception.json, simulated runs)
    perception: dict[str, Any] | None = None

    def events_of(self, kind: str) -> list[dict[str, Any]]:
        return [e for e in self.events if e.get("kind") == kind]

    def __len__(self) -> int:
        return len(self.samples.get("t_s", ()))


def _read_jsonl(p: Path) -> tuple[list[dict[str, Any]], bool]:
    out: list[dict[str, Any]] = []
    if not p.exists():
        return out, False
    lines = p.read_text(encoding="utf-8").split("\n")
    cut = False
    for k, line in enumerate(lines):
        if not line.strip():
            continue
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError as e:
            if k == len(lines) - 1:  # the last line, cut by a crash
                cut = True
                break
            raise RecordError(f"{p}:{k + 1}: not JSON: {e}") from None
    return out, cut


def load_record(path: str | Path) -> Record:
    """Read a record folder (also one whose writer was killed mid-write)."""
    root = Path(path)
    head_p = root / "record.json"
    if not head_p.exists():
        raise RecordError(f"{root}: not a flight record (no record.json)")
    try:
        head = json.loads(head_p.read_text())
    except json.JSONDecodeError as e:
        raise RecordError(f"{head_p}: not JSON: {e}") from None
    if head.get("schema_version") != SCHEMA_VERSION:
        raise RecordError(
            f"{head_p}: schema_version {head.get('schema_version')!r}, "
            f"this reader reads {SCHEMA_VERSION}"
        )
    cols: list[str] = head["columns"]
    raw = (root / "samples.f64").read_bytes() if (root / "samples.f64").exists() else b""
    width = 8 * len(cols)
    rows = len(raw) // width
    truncated = len(raw) % width != 0
    table = np.frombuffer(raw[: rows * width], dtype="<f8").reshape(rows, len(cols))
    codes: dict[str, list[str]] = head.get("codes", {})
    samples: dict[str, np.ndarray] = {}
    for k, name in enumerate(cols):
        col = table[:, k].copy()
        if name in codes:
            names = np.array(codes[name] + ["?"])
            idx = np.where(np.isfinite(col), col, len(names) - 1).astype(int)
            samples[name] = names[np.clip(idx, 0, len(names) - 1)]
        else:
            samples[name] = col
    events, cut_e = _read_jsonl(root / "events.jsonl")
    plans, cut_p = _read_jsonl(root / "plans.jsonl")
    return Record(
        root,
        float(head["dt_s"]),
        samples,
        events,
        plans,
        head.get("meta", {}),
        sorted((root / "costmaps").glob("*.npz")),
        truncated or cut_e or cut_p,
        _read_perception(root / "perception.json"),
    )


def _read_perception(p: Path) -> dict[str, Any] | None:
    if not p.exists():
        return None
    try:
        data = json.loads(p.read_text())
    except json.JSONDecodeError as e:
        raise RecordError(f"{p}: not JSON: {e}") from None
    return data if isinstance(data, dict) else None
