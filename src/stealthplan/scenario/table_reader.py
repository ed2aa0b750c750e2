"""Typed access to one TOML table of a scenario (SPEC section 2): each value checked for its
type and range, every error a :class:`ScenarioError` naming the file and the dotted key, and
unknown keys refused with the nearest valid one ("did you mean").
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from ..errors import ScenarioError
from .keys import KEYS, doc_anchor, nearest, table_of


class TableReader:
    """Typed access to one TOML table, tracking the dotted key for messages."""

    def __init__(self, data: Mapping[str, Any], prefix: str, file: str,
                 table: str | None = None) -> None:
        self.data = data
        self.prefix = prefix
        self.file = file
        self.used: set[str] = set()
        # the table's name in the key lists and the docs (a threats file's feature is read
        # as a [radar] table under its own prefix)
        self.table_name = table_of(prefix) if table is None else table
        # every key this table may hold: the listed ones and each one the reader asks about
        self.asked: set[str] = set(KEYS.get(self.table_name, ()))

    def key(self, name: str) -> str:
        """The dotted key of ``name`` in this table."""
        return f"{self.prefix}{name}"

    def fail(self, name: str, message: str) -> ScenarioError:
        """The error for key ``name`` (file and dotted key attached)."""
        return ScenarioError(message, file=self.file, key=self.key(name))

    def has(self, name: str) -> bool:
        """Whether the table holds ``name`` (which then counts as a key it may hold)."""
        self.asked.add(name)
        return name in self.data

    def unknown_first(self) -> None:
        """Raise for the first key of this table that is not a valid one (before a "missing"
        error: a misspelled key is named as what it is, with the nearest valid key)."""
        unknown = sorted(set(self.data) - self.used - self.asked)
        if unknown:
            raise self.unknown(unknown[0])

    def unknown(self, name: str) -> ScenarioError:
        what = "table" if isinstance(self.data.get(name), dict) else "key"
        guess = nearest(name, self.asked | self.used)
        hint = ""
        if guess is not None:
            hint = f"; did you mean [{self.key(guess)}]?" if what == "table" \
                else f"; did you mean {guess}?"
        table = self.table_name
        where = f"the [{table}] keys" if table else "the tables and keys"
        anchor = doc_anchor(table if table in KEYS else self.prefix)
        return self.fail(name, f"unknown {what}{hint} ({where}: {anchor})")

    def missing(self, name: str, message: str) -> ScenarioError:
        """A required key is absent: unless an unknown key (a misspelling) explains it."""
        self.unknown_first()
        return self.fail(name, message)

    def raw(self, name: str) -> Any:
        """The value of ``name``, unchecked (marked as used)."""
        self.asked.add(name)
        self.used.add(name)
        return self.data[name]

    def number(self, name: str, default: float | None = None, *, gt: float | None = None,
               ge: float | None = None, le: float | None = None,
               lt: float | None = None) -> float:
        """A finite number (not a bool) within the bounds given; required unless ``default``."""
        if not self.has(name):
            if default is None:
                raise self.missing(name, "missing (a number is required)")
            return default
        v = self.raw(name)
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise self.fail(name, f"must be a number, got {show_value(v)}")
        try:
            v = float(v)
        except OverflowError:  # an integer beyond the float range
            raise self.fail(name, f"must be finite, got a {len(str(abs(v)))}-digit integer"
                            ) from None
        if not math.isfinite(v):
            raise self.fail(name, f"must be finite, got {v}")
        if gt is not None and not v > gt:
            raise self.fail(name, f"must be > {fmt_number(gt)}, got {fmt_number(v)}")
        if ge is not None and not v >= ge:
            raise self.fail(name, f"must be >= {fmt_number(ge)}, got {fmt_number(v)}")
        if lt is not None and not v < lt:
            raise self.fail(name, f"must be < {fmt_number(lt)}, got {fmt_number(v)}")
        if le is not None and not v <= le:
            raise self.fail(name, f"must be <= {fmt_number(le)}, got {fmt_number(v)}")
        return v

    def optional_number(self, name: str, *, gt: float | None = None,
                        ge: float | None = None, le: float | None = None) -> float | None:
        """A number in range, or None when absent."""
        if not self.has(name):
            return None
        return self.number(name, gt=gt, ge=ge, le=le)

    def integer(self, name: str, default: int, *, ge: int | None = None) -> int:
        """An integer (not a bool), ``default`` when absent."""
        if not self.has(name):
            return default
        v = self.raw(name)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.fail(name, f"must be an integer, got {show_value(v)}")
        if ge is not None and v < ge:
            raise self.fail(name, f"must be >= {ge}, got {v}")
        return int(v)

    def boolean(self, name: str, default: bool) -> bool:
        """true or false, ``default`` when absent."""
        if not self.has(name):
            return default
        v = self.raw(name)
        if not isinstance(v, bool):
            raise self.fail(name, f"must be true or false, got {show_value(v)}")
        return v

    def string(self, name: str, default: str | None = None,
               choices: tuple[str, ...] | None = None) -> str:
        """A string, one of ``choices`` if given; required unless ``default``."""
        if not self.has(name):
            if default is None:
                raise self.missing(name, "missing (a string is required)")
            return default
        v = self.raw(name)
        if not isinstance(v, str):
            raise self.fail(name, f"must be a string, got {show_value(v)}")
        if choices is not None and v not in choices:
            raise self.fail(name, f"must be one of {', '.join(map(repr, choices))}, got {v!r}")
        return v

    def table(self, name: str) -> TableReader:
        """The sub-table ``name``, read under its dotted prefix."""
        v = self.raw(name)
        if not isinstance(v, dict):
            raise self.fail(name, f"must be a table, got {show_value(v)}")
        return TableReader(v, f"{self.key(name)}.", self.file)

    def finish(self) -> None:
        """Raise for the first key of the table that no reader used."""
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            raise self.unknown(unknown[0])


def fmt_number(v: float) -> str:
    """``v`` as an error message shows it (``%g``)."""
    return f"{v:g}"


def show_value(v: Any) -> str:
    """A TOML value as an error message names it (its type, and its value if short)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return repr(v)
    if isinstance(v, dict):
        return "a table"
    if isinstance(v, list):
        return "an array"
    return f"{type(v).__name__} {v!r}"

