"""Reference trajectories and start states (docs/model.md#scenarios) as values, and a registry by
name.

A :class:`Scenario` is a reference ``t -> (x_d, y_d, ẋ_d, ẏ_d)`` (pure, elementwise in t) and
the robot's start pose (at rest). ``register_scenario`` adds a user's scenario, which is then
available by name everywhere (``evaluate``, ``tune``, ``compare``, ``sweep``, the CLI).
"""

from __future__ import annotations

import functools
import math
from typing import Callable, NamedTuple, Protocol

import jax
import jax.numpy as jnp
import numpy as np

from ieho_jax.util.registry import Registry
from ieho_jax.util.warn import warn_user


class Reference(Protocol):
    """``reference(t) -> (x_d, y_d, ẋ_d, ẏ_d)``, m and m/s, each shaped like ``t`` (pure,
    elementwise in t)."""

    def __call__(self, t: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]: ...


class Scenario(NamedTuple):
    """A reference x_d(t), y_d(t) with its velocity, and the robot's start pose (at rest)."""

    name: str
    reference: Callable  # Reference: t -> (x_d, y_d, x_d_dot, y_d_dot), m and m/s
    start: tuple[float, float, float]  # (x, y, psi), m, m, rad
    description: str = ""


def _fixed_point(t):
    z = jnp.zeros_like(t)
    return z + 2.0, z + 2.0, z, z


def _circle(t):
    w = 0.1
    return jnp.cos(w * t), jnp.sin(w * t), -w * jnp.sin(w * t), w * jnp.cos(w * t)


def _figure_eight(t):
    return (
        1.5 * jnp.sin(0.1 * t),
        0.75 * jnp.sin(0.2 * t),
        0.15 * jnp.cos(0.1 * t),
        0.15 * jnp.cos(0.2 * t),
    )


_BUILT_IN = [
    Scenario(
        "fixed_point", _fixed_point, (0.0, 0.0, 0.0), "reach the point (2, 2) m (paper §6.1)"
    ),
    Scenario(
        "scenario1",
        _circle,
        (0.28, -0.23, 0.0),
        "unit circle x_d = cos(0.1 t), y_d = sin(0.1 t)",
    ),
    Scenario(
        "scenario2",
        _figure_eight,
        (-0.25, -0.27, 0.0),
        "figure-eight x_d = 1.5 sin(0.1 t), y_d = 0.75 sin(0.2 t)",
    ),
]


_BUILT_IN_REFERENCES = tuple(s.reference for s in _BUILT_IN)


class BroadcastReference:
    """A reference some of whose parts are numbers (``return 1.0, 1.0, 0.0, 0.0``, a fixed
    point): each part broadcast to the shape and dtype of ``t``. :func:`check_scenario` wraps
    such a reference in one; two wrappers of the same function are equal (and hash alike)."""

    def __init__(self, reference: Callable):
        self.__wrapped__ = reference

    def __call__(self, t):
        t = jnp.asarray(t)
        return tuple(jnp.broadcast_to(jnp.asarray(part, t.dtype), t.shape)
                     for part in self.__wrapped__(t))

    def __eq__(self, other):
        return isinstance(other, BroadcastReference) and self.__wrapped__ == other.__wrapped__

    def __hash__(self):
        return hash((BroadcastReference, self.__wrapped__))

    def __repr__(self):
        return f"BroadcastReference({self.__wrapped__!r})"


def check_scenario(scenario: Scenario) -> Scenario:
    """Validate a Scenario's reference and start pose (the registry checks its type and name).

    Returns the scenario as the package holds it: a reference returning plain numbers for some
    parts is wrapped in a :class:`BroadcastReference`."""
    if not callable(scenario.reference):
        raise TypeError(f"scenario {scenario.name!r}: reference must be a function of t")
    try:
        start = tuple(float(v) for v in scenario.start)
    except (TypeError, ValueError):
        raise ValueError(f"scenario {scenario.name!r}: start must be (x, y, psi)") from None
    if len(start) != 3 or not all(math.isfinite(v) for v in start):
        raise ValueError(f"scenario {scenario.name!r}: start must be a finite (x, y, psi), "
                         f"got {scenario.start!r}")
    try:
        broadcast = _check_reference(scenario.name, scenario.reference)
    except TypeError as exc:
        if "unhashable" not in str(exc):
            raise
        broadcast = _check_reference.__wrapped__(scenario.name, scenario.reference)
    if scenario.reference not in _BUILT_IN_REFERENCES:  # those are exact (and tested)
        try:
            _check_velocities(scenario.name, scenario.reference)
        except TypeError as exc:
            if "unhashable" not in str(exc):
                raise
            _check_velocities.__wrapped__(scenario.name, scenario.reference)
    if broadcast:
        return scenario._replace(reference=BroadcastReference(scenario.reference))
    return scenario


#: The velocity check of :func:`check_scenario`: times 0, 1, ..., 63 s, central differences
#: over +-10 ms, and the largest difference allowed, relative to the largest speed.
VELOCITY_CHECK_TIMES = np.arange(64.0)
VELOCITY_CHECK_H = 1e-2
VELOCITY_CHECK_TOLERANCE = 1e-2


@functools.lru_cache(maxsize=256)
def _check_velocities(name: str, reference) -> float:
    """Warn (once per reference: cached) when ``x_d_dot, y_d_dot`` disagree with the central
    difference of ``x_d, y_d`` (a flipped sign or a wrong unit is otherwise silent).

    The reference runs on float32 times as in a rollout; the differences are taken in float64
    NumPy over the times actually passed. Returns the largest difference relative to the
    largest speed (0 for a reference at rest); a reference that fails on concrete times
    returns NaN without a word (the rollout will say what is wrong)."""
    t = VELOCITY_CHECK_TIMES.astype(np.float32)
    t_minus = (t - np.float32(VELOCITY_CHECK_H)).astype(np.float32)
    t_plus = (t + np.float32(VELOCITY_CHECK_H)).astype(np.float32)
    n = len(t)
    try:
        out = reference(jnp.asarray(np.concatenate([t, t_minus, t_plus])))
        x, y, xd, yd = (np.broadcast_to(np.asarray(v, dtype=np.float64), (3 * n,))
                        for v in out)
    except Exception:  # noqa: BLE001 - the shape checks above already passed abstractly
        return math.nan
    span = t_plus.astype(np.float64) - t_minus.astype(np.float64)
    worst, where, scale = 0.0, None, 0.0
    for label, pos, vel in (("x_d_dot", x, xd), ("y_d_dot", y, yd)):
        fd = (pos[2 * n:] - pos[n:2 * n]) / span
        scale = max(scale, float(np.max(np.abs(vel[:n]))), float(np.max(np.abs(fd))))
        gap = np.abs(fd - vel[:n])
        i = int(np.argmax(gap))
        if not np.isfinite(gap).all():
            return math.nan  # not finite on the grid: nothing to compare
        if gap[i] > worst:
            worst, where = float(gap[i]), (label, float(t[i]), float(vel[i]), float(fd[i]))
    if scale == 0.0:
        return 0.0
    rel = worst / scale
    if rel > VELOCITY_CHECK_TOLERANCE:
        label, ti, vel, fd = where
        warn_user(
            f"scenario {name!r}: reference(t)'s velocities disagree with its positions: at "
            f"t = {ti:g} s {label} is {vel:.4g} m/s but the difference quotient of the position "
            f"is {fd:.4g} m/s ({rel:.0%} of the largest speed {scale:.3g} m/s); x_d_dot and "
            "y_d_dot must be the time derivatives of x_d and y_d (check their signs and "
            "units)")
    return rel


def _describe(part) -> str:
    if hasattr(part, "shape") and hasattr(part, "dtype"):
        return f"shape {tuple(part.shape)} {part.dtype}"
    return type(part).__name__


@functools.lru_cache(maxsize=256)
def _check_reference(name: str, reference) -> bool:
    """What a reference returns for a vector of times and for one time, traced abstractly
    (nothing compiles), once per reference: four real floating arrays shaped like ``t``, or
    numbers (True: broadcast them, see :class:`BroadcastReference`)."""
    broadcast = False
    for shape in ((3,), ()):
        t = jax.ShapeDtypeStruct(shape, jnp.float32)
        what = "a vector of times" if shape else "a scalar time (it must be elementwise in t)"
        try:
            out = jax.eval_shape(reference, t)
        except Exception as exc:  # noqa: BLE001 - any failure of the user's reference
            raise TypeError(f"scenario {name!r}: reference(t) fails on {what}: "
                            f"{type(exc).__name__}: {' '.join(str(exc).split())[:160]}") from None
        if not (isinstance(out, (tuple, list)) and len(out) == 4):
            raise TypeError(f"scenario {name!r}: reference(t) must return (x_d, y_d, x_d_dot, "
                            f"y_d_dot), got {type(out).__name__}"
                            f"{f' of {len(out)}' if isinstance(out, (tuple, list)) else ''}")
        for label, part in zip(("x_d", "y_d", "x_d_dot", "y_d_dot"), out):
            dtype = getattr(part, "dtype", None)
            number = getattr(part, "weak_type", False) and part.shape == ()  # a Python number
            if dtype is None or not (jnp.issubdtype(dtype, jnp.floating) or (
                    number and jnp.issubdtype(dtype, jnp.integer))):
                raise TypeError(f"scenario {name!r}: reference(t) must return real floating "
                                f"values, got {label} of {_describe(part)}")
            if part.shape != shape:
                if part.shape != ():
                    raise ValueError(f"scenario {name!r}: reference(t) must return arrays "
                                     f"shaped like t {shape} (or numbers), got {label} of "
                                     f"{_describe(part)}")
                broadcast = True
    return broadcast


#: The scenarios by name (``fixed_point``, ``scenario1``, ``scenario2`` and any registered
#: with :func:`register_scenario`); see docs/model.md#scenarios.
SCENARIOS: Registry[Scenario] = Registry("scenario", Scenario, check_scenario, _BUILT_IN)
register_scenario = SCENARIOS.register
get_scenario = SCENARIOS.resolve
