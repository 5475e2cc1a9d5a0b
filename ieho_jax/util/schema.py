"""Checks of data read back from files: one small vocabulary shared by every file kind.

Each reader (compare records, sweep lines, checkpoints) describes the shape of what it reads
with these functions; each returns a one-line reason (a ``str``) when the value is wrong, or
None when it is right, so a reader can name the file, the entry and what is wrong with it.

:func:`shortest_float32` maps numbers an earlier version stored after a float32 round trip
(``0.8999999761581421``) back to the value the user gave (``0.9``), so stored configurations
of float32 runs compare equal to the configurations of the same runs today.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

Check = Callable[[Any], "str | None"]


def _kind(value) -> str:
    return "null" if value is None else type(value).__name__


def is_int(value) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def is_number(value, finite: bool = True) -> bool:
    """A real number (bools excluded); ``finite``: neither NaN nor infinite."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        return False
    return not finite or math.isfinite(value)


def integer(minimum: int | None = None) -> Check:
    def check(value):
        if not is_int(value):
            return f"is {_kind(value)} {value!r}, not an integer"[:120]
        if minimum is not None and value < minimum:
            return f"is {value}, below {minimum}"
        return None
    return check


def number(finite: bool = True, optional: bool = False) -> Check:
    """A real number; ``optional``: null is allowed too."""
    def check(value):
        if value is None and optional:
            return None
        if not is_number(value, finite=False):
            return f"is {_kind(value)} {value!r}, not a number"[:120]
        if finite and not math.isfinite(value):
            return f"is {value!r}, not a finite number"
        return None
    return check


def text(choices: Sequence[str] | None = None) -> Check:
    def check(value):
        if not isinstance(value, str):
            return f"is {_kind(value)} {value!r}, not a string"[:120]
        if choices is not None and value not in choices:
            return f"is {value!r}, not one of {', '.join(map(str, choices))}"[:160]
        return None
    return check


def boolean(value) -> str | None:
    return None if isinstance(value, bool) else f"is {_kind(value)} {value!r}, not a boolean"


def sequence(item: Check, length: int | None = None, min_length: int = 0) -> Check:
    """A JSON list whose every item passes ``item`` (and of ``length`` items if given)."""
    def check(value):
        if not isinstance(value, list):
            return f"is {_kind(value)}, not a list"
        if length is not None and len(value) != length:
            return f"holds {len(value)} values, not {length}"
        if len(value) < min_length:
            return f"holds {len(value)} values, fewer than {min_length}"
        for i, v in enumerate(value):
            why = item(v)
            if why:
                return f"[{i}] {why}"
        return None
    return check


def mapping(values: Check | None = None) -> Check:
    """A JSON object (string keys), every value passing ``values`` if given."""
    def check(value):
        if not isinstance(value, Mapping):
            return f"is {_kind(value)}, not an object"
        if values is not None:
            for k, v in value.items():
                why = values(v)
                if why:
                    return f"[{k!r}] {why}"
        return None
    return check


def one_of(*checks: Check) -> Check:
    def check(value):
        reasons = [c(value) for c in checks]
        return None if any(r is None for r in reasons) else reasons[0]
    return check


def fields(record, required: Mapping[str, Check],
           optional: Mapping[str, Check] | None = None) -> str | None:
    """The first problem of a JSON object: not an object, a missing key, a wrong value."""
    if not isinstance(record, Mapping):
        return f"is {_kind(record)}, not a JSON object"
    missing = [k for k in required if k not in record]
    if missing:
        return f"lacks {', '.join(missing)}"
    for table in (required, optional or {}):
        for key, check in table.items():
            if key in record:
                why = check(record[key])
                if why:
                    return f"{key} {why}"
    return None


def shortest_float32(value):
    """``value`` with every float that is exactly a float32 number but was written from one
    (``0.8999999761581421``) replaced by the shortest decimal of that float32 (``0.9``);
    recursive over dicts and lists; everything else unchanged."""
    if isinstance(value, Mapping):
        return {k: shortest_float32(v) for k, v in value.items()}
    if isinstance(value, list):
        return [shortest_float32(v) for v in value]
    if isinstance(value, float) and math.isfinite(value):
        f32 = np.float32(value)
        if float(f32) == value:
            return float(str(f32))
    return value


def stored_float(value) -> float:
    """A parameter value as a Python float, written as the user would write it: a concrete
    value as given; a float32 array as its shortest decimal (``0.9``, not ``0.89999997``)."""
    a = np.asarray(value)
    if a.dtype == np.float32:
        return float(str(a[()]))
    return float(a.astype(np.float64)[()])
