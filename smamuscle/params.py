"""Typed scenario parameters: one frozen, validated set per scenario.

A :class:`Param` declares one parameter (name, type, default, unit, allowed range or
choices, one-line help); :class:`Parameters` is an immutable set of values for a tuple
of them. Scenarios build their plant, estimator and policy from a ``Parameters``; the
CLI (``--set NAME=VALUE``), ``smamuscle params`` and recordings all read the same set.

    >>> p = Parameters((Param("n_units", int, 50, "units", minimum=1),))
    >>> p.with_settings(["n_units=200"]).n_units
    200
"""
from __future__ import annotations

import dataclasses
import difflib
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

from .errors import ConfigError

TYPE_NAMES = {int: "an integer", float: "a number", str: "a string", bool: "true or false"}


class ParameterError(ConfigError):
    """A parameter name or value that the scenario does not accept (CLI exit code 2)."""


@dataclass(frozen=True)
class Param:
    """One scenario parameter.

    ``minimum``/``maximum`` are inclusive bounds; ``above`` is an exclusive lower bound
    (for values that must be > 0). ``choices`` lists the allowed values of a string.
    ``aliases`` are old names that still set (and read) this parameter.
    """

    name: str
    type: type
    default: object
    help: str
    unit: str | None = None
    minimum: float | None = None
    maximum: float | None = None
    above: float | None = None
    choices: tuple | None = None
    aliases: tuple[str, ...] = ()

    def __post_init__(self):
        if self.type not in TYPE_NAMES:
            raise TypeError(f"parameter {self.name}: type must be one of int, float, str, bool")
        self.convert(self.default)          # a default must itself be valid

    def allowed(self) -> str:
        """The allowed values in words, e.g. ``an integer >= 1``."""
        if self.choices is not None:
            return "one of " + ", ".join(map(str, self.choices))
        bounds = [f"> {self.above:g}"] if self.above is not None else []
        bounds += [f">= {self.minimum:g}"] if self.minimum is not None else []
        bounds += [f"<= {self.maximum:g}"] if self.maximum is not None else []
        kind = "a finite number" if self.type is float else TYPE_NAMES[self.type]
        return " ".join([kind, " and ".join(bounds)]).strip()

    def convert(self, value, shown: str | None = None):
        """``value`` as this parameter's type, or :class:`ParameterError` (quoting ``shown``,
        the text it was parsed from, if given)."""
        typed = _as_type(self.type, value)
        bad = typed is None
        if not bad and self.choices is not None:
            bad = typed not in self.choices
        elif not bad and self.type in (int, float):
            bad = ((self.type is float and not math.isfinite(typed))
                   or (self.above is not None and not typed > self.above)
                   or (self.minimum is not None and typed < self.minimum)
                   or (self.maximum is not None and typed > self.maximum))
        if bad:
            unit = f" ({self.unit})" if self.unit else ""
            given = repr(value) if shown is None else shown
            raise ParameterError(f"parameter {self.name}={given} is not allowed: it must be "
                                 f"{self.allowed()}{unit}")
        return typed

    def parse(self, text: str):
        """A value given on the command line."""
        text = text.strip()
        value: object
        if self.type is bool:
            value = {"true": True, "false": False, "1": True, "0": False}.get(text.lower(), text)
        elif self.type in (int, float):
            try:
                value = int(text) if self.type is int else float(text)
            except ValueError:
                value = text
        else:
            value = text
        return self.convert(value, shown=text)

    def describe(self) -> dict:
        """JSON-ready: default, unit, help, type and the allowed range or choices."""
        info = {"default": self.default, "unit": self.unit, "help": self.help,
                "type": self.type.__name__}
        for key in ("minimum", "maximum", "above", "choices", "aliases"):
            value = getattr(self, key)
            if value is not None and value != ():
                info[key] = list(value) if key in ("choices", "aliases") else value
        return info

    def replace(self, **changes) -> Param:
        """The same parameter with, e.g., another default for another rig."""
        return dataclasses.replace(self, **changes)


def _as_type(kind: type, value):
    """``value`` as ``kind`` if it is one without loss (an int for a float, not a bool for an int)."""
    if kind is bool:
        return value if isinstance(value, bool) else None
    if isinstance(value, bool):
        return None
    if kind is int:
        if isinstance(value, int):
            return value
        is_whole = isinstance(value, float) and value.is_integer()
        return int(value) if is_whole else None
    if kind is float:
        return float(value) if isinstance(value, (int, float)) else None
    return value if isinstance(value, str) else None


class Parameters(Mapping):
    """An immutable, validated set of parameter values (a read-only mapping; values are
    also attributes: ``parameters.n_units``). Equal sets hash equal."""

    __slots__ = ("_specs", "_values", "_aliases")

    def __init__(self, specs: Iterable[Param], values: Mapping | None = None):
        by_name = {p.name: p for p in specs}
        aliases = {old: p.name for p in by_name.values() for old in p.aliases}
        values = _canonical(dict(values or {}), aliases)
        unknown = sorted(set(values) - set(by_name))
        if unknown:
            raise ParameterError(_unknown_message(unknown[0], by_name))
        object.__setattr__(self, "_specs", by_name)
        object.__setattr__(self, "_aliases", aliases)
        object.__setattr__(self, "_values", {
            name: spec.convert(values[name]) if name in values else spec.default
            for name, spec in by_name.items()})

    def __getattr__(self, name):
        if name.startswith("_"):
            raise AttributeError(name)
        try:
            return self._values[self._aliases.get(name, name)]
        except KeyError:
            raise AttributeError(f"no parameter {name!r}; parameters are {', '.join(self._values)}") from None

    def __setattr__(self, name, value):
        raise AttributeError("Parameters are immutable; use with_values(...)")

    def __getitem__(self, name):
        return self._values[self._aliases.get(name, name)]

    def __iter__(self):
        return iter(self._values)

    def __len__(self):
        return len(self._values)

    def __reduce__(self):
        return Parameters, (self.specs, self._values)

    def __hash__(self):
        return hash(tuple(self._values.items()))

    def __eq__(self, other):
        return isinstance(other, Parameters) and self._values == other._values

    def __repr__(self):
        return "Parameters(" + ", ".join(f"{k}={v!r}" for k, v in self._values.items()) + ")"

    @property
    def specs(self) -> tuple[Param, ...]:
        return tuple(self._specs.values())

    def spec(self, name: str) -> Param:
        name = self._aliases.get(name, name)
        if name not in self._specs:
            raise ParameterError(_unknown_message(name, self._specs))
        return self._specs[name]

    def with_values(self, **values) -> Parameters:
        """A new set with some values changed (validated)."""
        return Parameters(self.specs, {**self._values, **_canonical(values, self._aliases)})

    def with_settings(self, settings: Iterable[str]) -> Parameters:
        """A new set from ``NAME=VALUE`` strings (the CLI's ``--set``), parsed by type."""
        values = {}
        for setting in settings:
            name, sep, text = setting.partition("=")
            name = name.strip()
            if not sep or not name:
                raise ParameterError(f"--set expects NAME=VALUE, got {setting!r}")
            values[name] = self.spec(name).parse(text)
        return self.with_values(**values)

    def with_defaults(self, **defaults) -> Parameters:
        """The same parameters with other defaults (and these as values)."""
        defaults = _canonical(defaults, self._aliases)
        specs = [p.replace(default=p.convert(defaults[p.name])) if p.name in defaults else p
                 for p in self.specs]
        unknown = sorted(set(defaults) - set(self._specs))
        if unknown:
            raise ParameterError(_unknown_message(unknown[0], self._specs))
        return Parameters(specs)

    def changed(self) -> dict:
        """The values that differ from their defaults."""
        return {k: v for k, v in self._values.items() if v != self._specs[k].default}

    def as_dict(self) -> dict:
        return dict(self._values)

    def describe(self) -> dict:
        """``{NAME: {"default", "unit", "help", ...}}`` for ``smamuscle params``."""
        return {name: spec.describe() for name, spec in self._specs.items()}


def _canonical(values: dict, aliases: Mapping) -> dict:
    """``values`` under the parameters' current names (an old name gives way to the new one)."""
    out: dict = {}
    for name, value in values.items():
        new = aliases.get(name, name)
        if new in out and out[new] != value:
            old = name if name != new else next(k for k, v in aliases.items() if v == new)
            raise ParameterError(f"parameter {new} is set twice with different values ({old} is its old "
                                 f"name); set it once, as {new}")
        out[new] = value
    return out


def _unknown_message(name: str, specs: Mapping) -> str:
    close = difflib.get_close_matches(name, list(specs), n=3, cutoff=0.5)
    hint = f"did you mean {' or '.join(close)}?" if close else f"valid names: {', '.join(specs)}"
    return f"unknown parameter {name!r}; {hint}"
