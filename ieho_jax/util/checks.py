"""Input checks shared by every layer (plain Python, run before anything compiles)."""

from __future__ import annotations

import math
import numbers
import re
from typing import Any, Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from ieho_jax.util.errors import ParameterError, ParameterTypeError


def float_dtype():
    """The default float dtype (float32 unless ``jax_enable_x64``)."""
    return jax.dtypes.canonicalize_dtype(jnp.float64)


def labelled(label: str, param: str | None = None) -> tuple[str, tuple]:
    """(message template, parameters) naming ``label``: the parameter ``param`` (default:
    ``label`` itself when it is a Python name) becomes the placeholder ``{param}``
    (:class:`~ieho_jax.util.errors.ParameterError`), e.g. ``("{rho} (effort weight)",
    ("rho",))``; a label that names no parameter (``"gain k1"``) is plain text."""
    if param is None:
        param = label if label.isidentifier() else None
    if param is None:
        return label, ()
    pattern = rf"(?<![\w.]){re.escape(param)}(?![\w])"
    if not re.search(pattern, label):
        return label, ()
    return re.sub(pattern, "{" + param + "}", label, count=1), (param,)


def check_int(name: str, value, minimum: int, *, param: str | None = None) -> int:
    """A Python int ``>= minimum`` (bools rejected); errors name the parameter ``param``
    (default ``name``) as data (:class:`~ieho_jax.util.errors.ParameterError`)."""
    label, params = labelled(name, param)
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ParameterTypeError(f"{label} must be an int, got {type(value).__name__} "
                                 f"{value!r}", *params)
    value = int(value)
    if value < minimum:
        raise ParameterError(f"{label} must be >= {minimum}, got {value}", *params)
    return value


def check_choice(name: str, value, choices: Sequence[Any], *, param: str | None = None):
    """``value`` must be one of ``choices``."""
    if value not in choices:
        label, params = labelled(name, param)
        raise ParameterError(f"{label} must be one of {list(choices)}, got {value!r}", *params)
    return value


def check_real(name: str, value, *, minimum: float | None = None, positive: bool = False,
               unit: str = "", param: str | None = None) -> float:
    """A finite real number (bools rejected); optionally > 0 or >= ``minimum``. Errors name
    the parameter ``param`` (default: ``name`` when it is a Python name) as data."""
    label, params = labelled(name, param)
    if isinstance(value, bool) or not isinstance(value, (numbers.Real, np.ndarray, jax.Array)):
        raise ParameterTypeError(f"{label} must be a number{f' ({unit})' if unit else ''}, "
                                 f"got {value!r}", *params)
    if np.ndim(value) != 0:
        raise ParameterTypeError(f"{label} must be a number, got an array of shape "
                                 f"{np.shape(value)}", *params)
    if isinstance(value, (np.ndarray, jax.Array)) and not (
            np.issubdtype(value.dtype, np.floating) or np.issubdtype(value.dtype, np.integer)):
        raise ParameterTypeError(f"{label} must be a real number, got a 0-d array of dtype "
                                 f"{value.dtype}", *params)
    v = float(value)
    shown = plain_number(value)
    if not math.isfinite(v):
        raise ParameterError(f"{label} must be finite, got {shown!r}", *params)
    if positive and v <= 0:
        raise ParameterError(f"{label} must be > 0, got {shown!r}", *params)
    if minimum is not None and v < minimum:
        raise ParameterError(f"{label} must be >= {minimum:g}, got {shown!r}", *params)
    return v


def plain_number(value):
    """A NumPy/JAX scalar (or 0-d array) as the Python number it holds, for messages
    (``-1.0``, not ``np.float64(-1.0)``); anything else unchanged."""
    if isinstance(value, (np.generic, np.ndarray, jax.Array)) and np.ndim(value) == 0:
        return np.asarray(value).item()
    return value


SEED_RULE = "an int in [0, 2**32)"


def is_integer_scalar(value) -> bool:
    """A Python/NumPy int or a 0-d integer array (bools excluded)."""
    if isinstance(value, (bool, np.bool_)):
        return False
    if isinstance(value, numbers.Integral):
        return True
    return (isinstance(value, (np.ndarray, jax.Array)) and value.ndim == 0
            and jnp.issubdtype(value.dtype, jnp.integer))


def check_seed(seed, name: str = "seed") -> int:
    """The one rule for seeds everywhere (tune, compare, sweep, minimize, ``key=`` given as an
    int): an int (Python, NumPy or a 0-d integer array; not a bool) in [0, 2**32). JAX folds
    larger or negative seeds onto this range silently (2**40 and 0 give the same key), so they
    are refused rather than repeated."""
    label, params = labelled(name, "seed" if name == "every seed" else None)
    if not is_integer_scalar(seed):
        raise ParameterTypeError(f"{label} must be {SEED_RULE}, got {type(seed).__name__} "
                                 f"{seed!r}", *params)
    value = int(seed)
    if not 0 <= value < 2**32:
        raise ParameterError(f"{label} must be {SEED_RULE}, got {value}", *params)
    return value


def resolve_key(key, *, required: bool = False, what: str = "noise"):
    """A typed PRNG key from a key, a raw uint32[2] key or an int seed (:func:`check_seed`).

    ``key=None`` is an error when ``required`` (e.g. noise is on) and a fixed dummy key
    otherwise.
    """
    if key is None:
        if required:
            raise ValueError(f"{what} needs an explicit PRNG key: pass key=jax.random.key(seed)")
        return jax.random.key(0)
    if is_integer_scalar(key):
        return jax.random.key(check_seed(key, "key"))
    if isinstance(key, jax.Array) and jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        if key.shape != ():
            raise ValueError(f"key must be a single PRNG key, got shape {key.shape}")
        return key
    if isinstance(key, (jax.Array, np.ndarray)) and key.shape == (2,) and key.dtype == np.uint32:
        return jax.random.wrap_key_data(jnp.asarray(key))
    raise TypeError(f"key must be a jax.random.key, a raw uint32[2] key or {SEED_RULE}, "
                    f"got {type(key).__name__} {key!r}"[:200])


def jsonable(value):
    """Tuples/arrays/NumPy scalars -> lists and Python numbers (recursively)."""
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, (np.floating, float)):
        return float(value)
    return value


def unavailable_as_none(value):
    """A metric value (or list/tuple/dict of them) for JSON: a non-finite float (an
    unavailable metric, e.g. peak_error when T < 15 s) becomes None, so JSON holds null,
    never NaN."""
    if isinstance(value, Mapping):
        return {k: unavailable_as_none(v) for k, v in value.items()}
    if isinstance(value, list):
        return [unavailable_as_none(v) for v in value]
    if isinstance(value, tuple):
        return tuple(unavailable_as_none(v) for v in value)
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def differences(old: Mapping, new: Mapping, prefix: str = "") -> list[str]:
    """Human-readable list of the keys whose values differ (nested mappings recursed)."""
    out = []
    for k in sorted(set(old) | set(new)):
        a, b = old.get(k, "<missing>"), new.get(k, "<missing>")
        if isinstance(a, Mapping) and isinstance(b, Mapping):
            out += differences(a, b, f"{prefix}{k}.")
        elif a != b:
            out.append(f"{prefix}{k} ({a!r} there, {b!r} now)"[:160])
    return out


def differences_text(old: Mapping, new: Mapping, limit: int) -> tuple[str, tuple]:
    """(message template, parameters) listing the first ``limit`` of :func:`differences`;
    each differing top-level key (a parameter of the run, e.g. ``num_generations``) is the
    placeholder ``{key}`` of a :class:`~ieho_jax.util.errors.ParameterError`."""
    diff = differences(old, new)
    shown, params = [], []
    for line in diff[:limit]:
        key = line.split(" ", 1)[0]
        if key.isidentifier():
            line = "{" + key + "}" + line[len(key):]
            params.append(key)
        shown.append(line)
    text = "; ".join(shown) + (" ..." if len(diff) > limit else "")
    return text, tuple(params)


def merge_params(kind: str, cls, value, defaults):
    """None | an instance of the NamedTuple ``cls`` | a dict of overrides -> an instance."""
    if value is None:
        return defaults
    if isinstance(value, cls):
        return value
    if isinstance(value, Mapping):
        unknown = sorted(set(value) - set(cls._fields))
        if unknown:
            raise ValueError(
                f"unknown {kind} parameter(s) {', '.join(unknown)}; valid: {', '.join(cls._fields)}"
            )
        return defaults._replace(**value)
    raise TypeError(f"{kind} must be a {cls.__name__}, a dict of overrides or None, got {value!r}")


def check_finite_fields(kind: str, params) -> None:
    """Every field of a NamedTuple of numbers is a finite scalar."""
    for name, v in params._asdict().items():
        if isinstance(v, bool) or not (isinstance(v, (numbers.Real, np.floating, np.integer))
                                       or (hasattr(v, "shape") and np.ndim(v) == 0)):
            raise TypeError(f"{kind} parameter {name} must be a number, got {v!r}")
        if not math.isfinite(float(v)):
            raise ValueError(f"{kind} parameter {name} must be finite, got "
                             f"{plain_number(v)!r}")
