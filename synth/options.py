"""One option schema: each law family (and reference kind, and experiment) declares its options once.

An :class:`Option` has a name, a default, a unit, bounds and a one-line
meaning; a :class:`Schema` is the tuple of a family's options. One
validator, :meth:`Schema.validate`, refuses unknown keys, wrong types and
out-of-range values with an :class:`OptionError` naming the key, the
allowed range and the meaning; the pipeline adds the design file and the
table. The options tables of ``docs/OPTIONS.md`` are generated from the
schemas (``make docs``) and a test holds the file to them.

Kinds of value:

``"float"``  a finite real number (an int is accepted; a bool is not)
``"int"``    an integer (a bool is not; 3.0 is accepted as 3)
``"bool"``   true or false only (not the string ``"false"``)
``"str"``    one of ``choices``
``"vector"`` a number or a list of numbers (the family broadcasts and checks the length)
``"matrix"`` a number, a list (a diagonal) or a list of lists
``"table"``  a TOML table (dict), checked by the family
``"any"``    passed through (for values built by the pipeline, such as the reference r(t))
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: marks an option without a default (the caller must give it)
REQUIRED = object()

KINDS = ("float", "int", "bool", "str", "vector", "matrix", "table", "any")


class OptionError(ValueError):
    """An option is unknown, missing, of the wrong type or out of range.

    ``key`` is the option's name (``None`` for unknown keys, whose names
    are in the message).
    """

    def __init__(self, message: str, key: str | None = None):
        super().__init__(message)
        self.key = key


@dataclass(frozen=True)
class Option:
    """One option of a family, a reference kind or an experiment.

    Attributes
    ----------
    name : str
    default : object
        :data:`REQUIRED` if the caller must give it; ``None`` if "not set"
        is a meaningful value (then ``None`` is always accepted).
    unit : str
        SI unit, ``"-"`` if dimensionless.
    doc : str
        One-line meaning, with its source (a seed and equation, or "ours").
    kind : str
        One of :data:`KINDS`.
    low, high : float or None
        Bounds on every number of the value (None: unbounded).
    low_open, high_open : bool
        Whether the bound itself is excluded (``low=0, low_open=True``: > 0).
    choices : tuple or None
        Allowed values of a ``"str"`` option.
    """

    name: str
    default: object
    unit: str
    doc: str
    kind: str = "float"
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    choices: tuple | None = None

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"option {self.name!r}: kind must be one of {KINDS}, got {self.kind!r}")
        if self.kind == "str" and not self.choices:
            raise ValueError(f"option {self.name!r}: a str option needs choices")

    @property
    def required(self) -> bool:
        return self.default is REQUIRED

    def range_text(self) -> str:
        """The allowed values in words (for messages and the docs)."""
        if self.kind == "str":
            return "one of " + ", ".join(repr(c) for c in self.choices)
        if self.kind == "bool":
            return "true or false"
        if self.kind in ("table", "any"):
            return "a table" if self.kind == "table" else "any value"
        parts = []
        if self.low is not None:
            parts.append(f"{'>' if self.low_open else '>='} {self.low:g}")
        if self.high is not None:
            parts.append(f"{'<' if self.high_open else '<='} {self.high:g}")
        what = {"float": "a finite number", "int": "an integer", "vector": "a number or a list of numbers",
                "matrix": "a number, a list (diagonal) or a list of lists"}[self.kind]
        return what + (" " + " and ".join(parts) if parts else "")

    def _fail(self, value, why: str):
        unit = "" if self.unit in ("", "-") else f" ({self.unit})"
        raise OptionError(f"option {self.name!r} = {value!r}: {why}; allowed: {self.range_text()}{unit} "
                          f"- {self.doc}", self.name)

    def _check_number(self, value, x) -> None:
        if isinstance(x, bool) or not isinstance(x, (int, float, np.integer, np.floating)):
            self._fail(value, f"{x!r} is not a number")
        x = float(x)
        if not math.isfinite(x):
            self._fail(value, "not finite")
        if self.low is not None and (x < self.low or (self.low_open and x == self.low)):
            self._fail(value, "below the range")
        if self.high is not None and (x > self.high or (self.high_open and x == self.high)):
            self._fail(value, "above the range")

    def check(self, value):
        """The value, validated and converted (float, int, bool, str, numpy array, dict)."""
        if value is None and self.default is None:
            return None
        k = self.kind
        if k == "any":
            return value
        if k == "table":
            if not isinstance(value, dict):
                self._fail(value, "not a table")
            return dict(value)
        if k == "bool":
            if not isinstance(value, (bool, np.bool_)):
                self._fail(value, "not true or false")
            return bool(value)
        if k == "str":
            if not isinstance(value, str) or value not in self.choices:
                self._fail(value, "not an allowed value")
            return value
        if k == "int":
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
                    or not math.isfinite(float(value)) or float(value) != int(value):
                self._fail(value, "not an integer")
            self._check_number(value, int(value))
            return int(value)
        if k == "float":
            self._check_number(value, value)
            return float(value)
        # vector / matrix: numbers, lists of numbers, lists of lists
        try:
            arr = np.array(value, dtype=object)
        except ValueError:
            self._fail(value, "ragged nesting")
        if any(isinstance(x, (list, tuple)) for x in arr.reshape(-1)):
            self._fail(value, "ragged nesting (rows of different lengths)")
        if arr.ndim > (1 if k == "vector" else 2) or arr.size == 0:
            self._fail(value, "wrong nesting or empty")
        for x in arr.reshape(-1):
            self._check_number(value, x)
        return np.array(arr.tolist(), dtype=float)


class Schema:
    """The options of one family, reference kind or experiment.

    Parameters
    ----------
    owner : str
        Who takes the options, for messages (e.g. ``"law family 'blf'"``).
    *options : Option
    """

    def __init__(self, owner: str, *options: Option):
        names = [o.name for o in options]
        if len(set(names)) != len(names):
            raise ValueError(f"{owner}: duplicate option names in {names}")
        self.owner = owner
        self.options = tuple(options)
        self._by_name = {o.name: o for o in options}

    def __iter__(self):
        return iter(self.options)

    def __getitem__(self, name: str) -> Option:
        return self._by_name[name]

    @property
    def names(self) -> tuple:
        return tuple(self._by_name)

    def defaults(self) -> dict:
        """The defaults of the options that have one."""
        return {o.name: o.default for o in self.options if not o.required}

    def validate(self, given: dict) -> dict:
        """Every option, given or default, validated.

        Raises
        ------
        OptionError
            Unknown key (names the allowed ones), missing required option,
            wrong type or out-of-range value (names the key and the range).
        """
        unknown = sorted(set(given) - set(self._by_name))
        if unknown:
            raise OptionError(f"{self.owner}: unknown option(s) {unknown}; allowed: {sorted(self._by_name)}")
        out = {}
        for o in self.options:
            if o.name in given:
                out[o.name] = o.check(given[o.name])
            elif o.required:
                raise OptionError(f"{self.owner}: option {o.name!r} is required ({o.range_text()}, "
                                  f"{o.unit}) - {o.doc}", o.name)
            else:
                out[o.name] = o.default if o.default is None else o.check(o.default)
        return out

    def markdown(self) -> str:
        """The options as a markdown table (for docs/OPTIONS.md)."""
        rows = ["| option | default | unit | allowed | meaning |", "|---|---|---|---|---|"]
        for o in self.options:
            d = "required" if o.required else ("-" if o.default is None else _fmt_default(o.default))
            rows.append(f"| `{o.name}` | {d} | {o.unit} | {o.range_text()} | {o.doc} |")
        return "\n".join(rows)


def _fmt_default(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_fmt_default(x) for x in (v.tolist() if isinstance(v, np.ndarray) else v)) + "]"
    return str(v)


#: the loop rate every family takes (upper bound: a 120 MHz MCU cannot run a
#: model-based step faster than ~100 kHz, and the simulators would build a
#: time grid of duration x rate samples)
RATE_HZ = Option("rate_hz", REQUIRED, "Hz", "controller loop rate", low=0.0, low_open=True, high=100e3)
