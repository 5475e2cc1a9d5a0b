"""Where a value sits in its search box: the one rule of every result's ``on_bound``
(pure NumPy; docs/model.md#reading_a_result)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

#: A winner is on a bound when it lies within this fraction of the box width of it.
BOUND_RTOL = 1e-3


def on_bound_of(values, lower, upper, names: Sequence[str]) -> dict:
    """``{name: "lower" | "upper"}`` for each dimension whose value lies within
    :data:`BOUND_RTOL` x (upper - lower) of a bound ({} when none); the one rule of every
    result's and record's ``on_bound``. values, lower, upper: (D,)."""
    v, lo, hi = (np.asarray(a, float).reshape(-1) for a in (values, lower, upper))
    if not v.shape == lo.shape == hi.shape == (len(names),):
        raise ValueError(f"on_bound needs {len(names)} values and bounds, got shapes "
                         f"{v.shape}, {lo.shape}, {hi.shape}")
    tol = BOUND_RTOL * (hi - lo)
    out = {}
    for name, x, a, b, t in zip(names, v, lo, hi, tol):
        if x <= a + t:
            out[str(name)] = "lower"
        elif x >= b - t:
            out[str(name)] = "upper"
    return out
