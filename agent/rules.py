"""Operator rules file -> per-mode STL specs, label costs, clearance and speed limit.

The file format is documented in config/rules.yaml and the README. Loading validates the
structure (pydantic), then the meaning: declared signals with units that match their names,
known labels, non-negative costs, defined modes, parsable formulas, unique ids. Every problem
is a `RulesError` naming the file, the line and the field. A file may change another one
(`extends:`, `agent.rules_overlay`); errors then name the file each part was written in.
"""

from __future__ import annotations

import difflib
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from .rules_overlay import Origins, read_document
from .stl import Const, Formula, Pred, STLSyntaxError, parse, signals_of, unbounded_memory
from .stl.parser import resolve_definitions
from .stl.syntax import subformulas
from .stl.tighten import tighten
from .yamlio import FileError, Loc, first_validation_error

REQUIRED_MODES = ("normal", "low_battery")
UNITS = ("km/h", "m", "m/s", "s", "deg", "percent", "V", "probability")
# name suffix -> the unit it promises (longest first)
SUFFIX_UNITS = (
    ("_m_s", "m/s"),
    ("_kph", "km/h"),
    ("_deg", "deg"),
    ("_pct", "percent"),
    ("_v", "V"),
    ("_m", "m"),
    ("_s", "s"),
)
_PARAM = re.compile(r"\{([A-Za-z_][A-Za-z0-9_]*)\}")
# "stopped" where a rules file does not define it (a measured speed is never exactly zero)
DEFAULT_STOPPED_KPH = 0.2


class RulesError(FileError):
    """A rules file that cannot be used."""


# -- the file's structure ------------------------------------------------------------------
class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=False)


NonNeg = Annotated[float, Field(ge=0)]


class SignalDecl(_Strict):
    unit: str
    range: tuple[float, float] | None = None
    label: str | None = None
    description: str = ""


class LabelDecl(_Strict):
    prompt: str
    obstacle: bool = False


class ModeDecl(_Strict):
    description: str = ""
    base_cost_per_m: NonNeg = 1.0
    label_costs: dict[str, NonNeg] = Field(default_factory=dict)


class RuleDecl(_Strict):
    id: Annotated[str, Field(min_length=1)]
    name: Annotated[str, Field(pattern=r"^[a-z][a-z0-9_]*$")]
    text: Annotated[str, Field(min_length=1)]
    kind: Literal["hard", "map", "soft"]
    priority: Annotated[int, Field(ge=1, strict=True)]
    formula: str | None = None
    params: dict[str, dict[str, float]]
    costs: dict[str, dict[str, NonNeg]] = Field(default_factory=dict)
    # per mode: screened with its deadlines this many seconds earlier and its durations this
    # much longer (`agent.stl.tighten`), for the vehicle's lag behind a planned route and the
    # belief's timing error; monitored and reported as written
    screen_margin_s: dict[str, Annotated[float, Field(ge=0, le=60, allow_inf_nan=False)]] = Field(
        default_factory=dict
    )


class RulesFile(_Strict):
    version: Literal[1]
    signals: dict[str, SignalDecl]
    labels: dict[str, LabelDecl]
    definitions: dict[str, str] = Field(default_factory=dict)
    modes: dict[str, ModeDecl]
    rules: list[RuleDecl]


# -- what the agent uses -------------------------------------------------------------------
@dataclass(frozen=True)
class Spec:
    """One rule instantiated for one mode."""

    rule_id: str
    name: str
    text: str
    kind: str
    priority: int
    formula: Formula
    formula_text: str
    params: dict[str, float] = field(default_factory=dict)
    screen_formula: Formula | None = None  # what screening judges (None: `formula`)

    @property
    def screened(self) -> Formula:
        """The formula a planned trajectory is judged by (the rule, time-tightened by its
        `screen_margin_s`)."""
        return self.formula if self.screen_formula is None else self.screen_formula


@dataclass(frozen=True)
class ModeRules:
    name: str
    description: str
    specs: tuple[Spec, ...]  # hard and map rules: screened and monitored
    soft: tuple[Spec, ...]  # preferences: in the costs, formulas reported only
    label_costs: dict[str, float]
    base_cost_per_m: float
    speed_limit_kph: float
    clearance_m: float
    # the `stopped` definition's speed (the stop-sign signals use it: `agent.signals`)
    stopped_kph: float = DEFAULT_STOPPED_KPH

    def spec(self, rule_id: str) -> Spec:
        for s in (*self.specs, *self.soft):
            if s.rule_id == rule_id:
                return s
        raise KeyError(f"mode {self.name} has no rule {rule_id}")


@dataclass(frozen=True)
class RuleSet:
    path: str
    signals: dict[str, SignalDecl]
    labels: dict[str, LabelDecl]
    modes: dict[str, ModeRules]
    rules: tuple[RuleDecl, ...]
    definitions: dict[str, str] = field(default_factory=dict)  # as written, e.g. stopped
    sources: tuple[str, ...] = ()  # the files read: this one, then what it extends

    @property
    def signal_ranges(self) -> dict[str, tuple[float, float]]:
        out = {}
        for name, s in self.signals.items():
            if s.range is not None:
                out[name] = s.range
            elif s.unit == "probability":
                out[name] = (0.0, 1.0)
        return out

    @property
    def obstacle_labels(self) -> tuple[str, ...]:
        return tuple(n for n, lab in self.labels.items() if lab.obstacle)


def load_rules(path: str | Path) -> RuleSet:
    """Load and validate a rules file, with the files it extends (raises RulesError)."""
    data, origins, sources = read_document(path, RulesError)
    if not isinstance(data, dict):
        raise RulesError(
            path,
            origins.marks.line(()),
            "",
            "the file must be a mapping with keys "
            "version, signals, labels, definitions, modes, rules (and optionally extends)",
        )
    try:
        raw = RulesFile.model_validate(data)
    except ValidationError as e:
        loc, msg = first_validation_error(e)
        raise origins.error(RulesError, loc, msg) from None
    return _Checker(raw, str(path), origins, sources).build()


class _Checker:
    def __init__(
        self, raw: RulesFile, path: str, origins: Origins, sources: tuple[str, ...]
    ) -> None:
        self.raw, self.path, self.origins, self.sources = raw, path, origins, sources

    def fail(self, loc: Loc, message: str) -> RulesError:
        return self.origins.error(RulesError, loc, message)

    def build(self) -> RuleSet:
        raw = self.raw
        self._check_signals()
        self._check_modes()
        defs = self._definitions()
        seen: dict[str, int] = {}
        for i, rule in enumerate(raw.rules):
            if rule.id in seen:
                raise self.fail(
                    ("rules", i, "id"),
                    f"duplicate rule id '{rule.id}' (first used by rules[{seen[rule.id]}])",
                )
            seen[rule.id] = i
        stopped = self._stopped_kph(defs)
        modes = {m: self._mode(m, defs, stopped) for m in raw.modes}
        return RuleSet(
            self.path,
            dict(raw.signals),
            dict(raw.labels),
            modes,
            tuple(raw.rules),
            dict(raw.definitions),
            self.sources,
        )

    def _check_signals(self) -> None:
        for name, s in self.raw.signals.items():
            loc: Loc = ("signals", name)
            if s.unit not in UNITS:
                raise self.fail(
                    (*loc, "unit"), f"unknown unit '{s.unit}'; expected one of {list(UNITS)}"
                )
            want = next((u for suf, u in SUFFIX_UNITS if name.endswith(suf)), "probability")
            if s.unit != want:
                hint = (
                    f"its name promises {want}"
                    if want != "probability"
                    else "a name without a unit suffix (_kph, _m, _m_s, _s, ...) is a probability"
                )
                raise self.fail((*loc, "unit"), f"signal '{name}' declared in {s.unit}, but {hint}")
            if s.range is not None and not s.range[0] <= s.range[1]:
                raise self.fail(
                    (*loc, "range"), f"range {list(s.range)} must be [low, high] with low <= high"
                )
            if s.label is not None and s.label not in self.raw.labels:
                raise self.fail((*loc, "label"), self._unknown("label", s.label, self.raw.labels))

    def _check_modes(self) -> None:
        for m in REQUIRED_MODES:
            if m not in self.raw.modes:
                raise self.fail(
                    ("modes",), f"missing mode '{m}'; the agent needs modes {list(REQUIRED_MODES)}"
                )
        for m, decl in self.raw.modes.items():
            for label in decl.label_costs:
                if label not in self.raw.labels:
                    raise self.fail(
                        ("modes", m, "label_costs", label),
                        self._unknown("label", label, self.raw.labels),
                    )

    def _definitions(self) -> dict[str, Formula]:
        defs = self.raw.definitions
        for name in defs:
            if name in self.raw.signals:
                raise self.fail(("definitions", name), f"'{name}' is already a signal")
        for n, text in defs.items():  # syntax first, each definition on its own
            try:
                parse(text, {k: Const(True) for k in defs if k != n})
            except STLSyntaxError as e:
                raise self.fail(
                    ("definitions", n),
                    f"does not parse: {e.message} (column {e.column} of '{text}')",
                ) from None
        try:
            resolved = resolve_definitions(defs)
        except STLSyntaxError as e:
            raise self.fail(("definitions",), e.message) from None
        for n, f in resolved.items():
            self._check_signal_names(("definitions", n), f, defs[n])
            self._check_units(("definitions", n), f, defs[n])
        return resolved

    def _stopped_kph(self, defs: dict[str, Formula]) -> float:
        """The speed under which `at_stop` counts the vehicle as stopped at a sign: the
        `stopped` definition's, which must then read `speed_kph < X`."""
        f = defs.get("stopped")
        if f is None:
            return DEFAULT_STOPPED_KPH
        if (
            isinstance(f, Pred)
            and f.terms == (("speed_kph", 1.0),)
            and f.op in ("<", "<=")
            and f.threshold > 0
        ):
            return float(f.threshold)
        raise self.fail(
            ("definitions", "stopped"),
            f"'{self.raw.definitions['stopped']}': `stopped` must read `speed_kph < X` with X "
            "> 0 (the stop-sign signal at_stop counts the vehicle as stopped under that speed)",
        )

    def _check_signal_names(self, loc: Loc, f: Formula, text: str = "") -> None:
        for s in sorted(signals_of(f)):
            if s not in self.raw.signals:
                msg = self._unknown("signal", s, self.raw.signals, self.raw.definitions)
                raise self.fail(loc, msg + _column_of(text, s))

    def _check_units(self, loc: Loc, f: Formula, text: str) -> None:
        """A linear expression adds quantities of one unit only (`speed_kph - dist_o_m`
        mixes km/h and m)."""
        for g in subformulas(f):
            if not isinstance(g, Pred) or len(g.terms) < 2:
                continue
            units = {n: self.raw.signals[n].unit for n, _ in g.terms}
            if len(set(units.values())) > 1:
                mix = ", ".join(f"{n} in {u}" for n, u in units.items())
                raise self.fail(
                    loc,
                    f"'{g}' adds quantities of different units ({mix}); compare signals of "
                    "one unit, or write two comparisons" + _column_of(text, g.terms[0][0]),
                )

    def _check_memory(self, loc: Loc, f: Formula) -> None:
        hit = unbounded_memory(f)
        if hit is not None:
            raise self.fail(
                loc,
                f"'{hit}' cannot be monitored in bounded memory in flight (an unbounded U, "
                "or an unbounded G/F under another temporal operator, needs every sample "
                "of the flight); give it a finite upper bound",
            )

    def _unknown(self, what: str, name: str, known: Any, also: Any = ()) -> str:
        close = difflib.get_close_matches(name, [*known, *also], n=1, cutoff=0.6)
        hint = f"did you mean '{close[0]}'? " if close else ""
        return f"unknown {what} '{name}'; {hint}declared {what}s: {sorted(known)}"

    def _mode(self, mode: str, defs: dict[str, Formula], stopped_kph: float) -> ModeRules:
        decl = self.raw.modes[mode]
        specs: list[Spec] = []
        soft: list[Spec] = []
        costs = dict(decl.label_costs)
        limits: dict[str, float] = {}
        for i, rule in enumerate(self.raw.rules):
            loc: Loc = ("rules", i)
            for m in (*rule.params, *rule.costs, *rule.screen_margin_s):
                if m not in self.raw.modes:
                    where = next(
                        w for w in ("params", "costs", "screen_margin_s") if m in getattr(rule, w)
                    )
                    raise self.fail((*loc, where, m), self._unknown("mode", m, self.raw.modes))
            for m in rule.screen_margin_s:
                if rule.kind == "soft" or m not in rule.params:
                    why = (
                        "a soft rule is not screened"
                        if rule.kind == "soft"
                        else (f"the rule has no params for mode {m}, so it does not apply there")
                    )
                    raise self.fail((*loc, "screen_margin_s", m), why)
            if mode not in rule.params:
                continue
            params = rule.params[mode]
            for key, value in params.items():
                if not math.isfinite(value):
                    raise self.fail(
                        (*loc, "params", mode, key),
                        f"parameter must be a finite number, got {value}",
                    )
                if key in ("speed_limit_kph", "clearance_m"):
                    if key in limits:
                        raise self.fail(
                            (*loc, "params", mode, key),
                            f"mode {mode} already has {key} from another rule",
                        )
                    if value <= 0:
                        raise self.fail(
                            (*loc, "params", mode, key), f"{key} must be positive, got {value}"
                        )
                    limits[key] = value
            if rule.kind == "soft":
                for label, c in rule.costs.get(mode, {}).items():
                    if label not in self.raw.labels:
                        raise self.fail(
                            (*loc, "costs", mode, label),
                            self._unknown("label", label, self.raw.labels),
                        )
                    costs[label] = costs.get(label, 0.0) + c
            elif rule.costs:
                raise self.fail((*loc, "costs"), "only soft rules carry label costs")
            if rule.formula is None:
                if rule.kind != "soft":
                    raise self.fail((*loc, "formula"), f"a {rule.kind} rule needs an STL formula")
                continue
            spec = self._spec(rule, loc, mode, params, defs)
            (soft if rule.kind == "soft" else specs).append(spec)
        for key in ("speed_limit_kph", "clearance_m"):
            if key not in limits:
                raise self.fail(
                    ("rules",),
                    f"no rule gives mode {mode} a '{key}' parameter "
                    "(the speed shield and the obstacle buffer need it)",
                )
        return ModeRules(
            mode,
            decl.description,
            tuple(specs),
            tuple(soft),
            costs,
            decl.base_cost_per_m,
            limits["speed_limit_kph"],
            limits["clearance_m"],
            stopped_kph,
        )

    def _spec(
        self,
        rule: RuleDecl,
        loc: Loc,
        mode: str,
        params: dict[str, float],
        defs: dict[str, Formula],
    ) -> Spec:
        assert rule.formula is not None
        used = set(_PARAM.findall(rule.formula))
        for name in sorted(used - set(params)):
            raise self.fail((*loc, "formula"), f"uses {{{name}}} but params.{mode} has no '{name}'")
        for name in sorted(set(params) - used):
            raise self.fail(
                (*loc, "params", mode, name), f"parameter '{name}' is not used by the formula"
            )
        text, columns = _substitute(rule.formula, params)
        try:
            phi = parse(text, defs)
        except STLSyntaxError as e:
            col = columns[min(e.column, len(columns)) - 1]
            raise self.fail(
                (*loc, "formula"),
                f"does not parse: {e.message} at column {col} of '{rule.formula}'",
            ) from None
        self._check_signal_names((*loc, "formula"), phi, rule.formula)
        self._check_units((*loc, "formula"), phi, rule.formula)
        self._check_memory((*loc, "formula"), phi)
        margin = rule.screen_margin_s.get(mode, 0.0)
        tight = tighten(phi, margin) if margin > 0 else None
        return Spec(
            rule.id, rule.name, rule.text, rule.kind, rule.priority, phi, text, dict(params), tight
        )


def _substitute(text: str, params: dict[str, float]) -> tuple[str, list[int]]:
    """Replace `{name}` by the parameter's value; for every column (1-based) of the result,
    the column of the text as written that produced it (plus one past the end)."""
    out: list[str] = []
    cols: list[int] = []
    pos = 0
    for m in _PARAM.finditer(text):
        out.append(text[pos : m.start()])
        cols += range(pos + 1, m.start() + 1)
        value = _num(params[m.group(1)])
        out.append(value)
        cols += [m.start() + 1] * len(value)
        pos = m.end()
    out.append(text[pos:])
    cols += range(pos + 1, len(text) + 2)
    return "".join(out), cols


def _column_of(text: str, name: str) -> str:
    """' (column N)' of the first use of `name` in the formula as written, if found."""
    m = re.search(rf"(?<![A-Za-z0-9_]){re.escape(name)}(?![A-Za-z0-9_])", text)
    return f" (column {m.start() + 1} of '{text}')" if m else ""


def _num(x: float) -> str:
    return str(int(x)) if float(x).is_integer() else repr(float(x))
