"""Fingerprints of user values: what identifies a controller, scenario, objective or optimiser
by more than its name.

Configs, run ids (hashed from configs), compare and study directories and checkpoints name
their values. A built-in value is identified by its name alone (so every file earlier versions
wrote reads as before); any other value (a registered user value, an unregistered one, a
registration replaced with ``replace=True``) is also identified by :func:`fingerprint`, a hash
of its definition:

* numbers, strings, tuples, lists, dicts, NamedTuples (their type's name and fields; a field a
  newer version added, listed in the type's ``NEWER_FIELDS``, only when it is not at its
  default) and arrays (dtype, shape, bytes) by value;
* a function by its code (``co_code``, constants recursively, names, argument names), its
  defaults, the contents of its closure cells and the module-level values its code reads
  (functions of the user's own modules by their code, library functions and modules by name);
* ``functools.partial`` by its function and arguments; a wrapper with ``__wrapped__`` (a
  :class:`~ieho_jax.physics.scenarios.BroadcastReference`, ``jax.jit``) by what it wraps; a
  callable object by its type's ``__call__`` and its attributes; anything else by its type and
  ``inspect.getsource`` when there is one.

Nothing depends on memory addresses, ``id()`` or file positions of the code, so a fingerprint
is the same in every process (hashlib SHA-256, first 16 hex digits).
"""

from __future__ import annotations

import functools
import hashlib
import inspect
import sys
import types
from collections.abc import Iterable, Mapping

import numpy as np

#: Packages whose functions a user value's code refers to by name only (their code is the
#: installed version's, not part of the user's definition).
LIBRARIES = frozenset({"jax", "jaxlib", "numpy", "scipy", "optax", "ieho_jax", "chex", "flax",
                       "equinox", "builtins"}) | frozenset(sys.stdlib_module_names)

_MAX_DEPTH = 12


def _is_library(module: str | None) -> bool:
    return module is None or module.split(".")[0] in LIBRARIES


def _ref(x) -> tuple:
    return ("ref", getattr(x, "__module__", None) or "", getattr(x, "__qualname__", None)
            or getattr(x, "__name__", type(x).__name__))


def _code(code: types.CodeType, seen: set, depth: int) -> tuple:
    return ("code", code.co_code.hex(), code.co_argcount, code.co_kwonlyargcount,
            code.co_varnames, code.co_names, code.co_freevars,
            tuple(_canon(c, seen, depth + 1) for c in code.co_consts))


def _global_names(code: types.CodeType) -> set:
    names = set(code.co_names)
    for c in code.co_consts:
        if isinstance(c, types.CodeType):
            names |= _global_names(c)
    return names


def _function(f: types.FunctionType, seen: set, depth: int, root: bool) -> tuple:
    if not root and _is_library(f.__module__):
        return _ref(f)
    cells = tuple(_canon(c.cell_contents, seen, depth + 1) if _filled(c) else ("empty",)
                  for c in (f.__closure__ or ()))
    glob = f.__globals__
    used = tuple((n, _canon(glob[n], seen, depth + 1))
                 for n in sorted(_global_names(f.__code__)) if n in glob)
    return ("function", _code(f.__code__, seen, depth), _canon(f.__defaults__, seen, depth + 1),
            _canon(f.__kwdefaults__, seen, depth + 1), cells, used)


def _filled(cell) -> bool:
    try:
        cell.cell_contents
    except ValueError:
        return False
    return True


def _canon(x, seen: set, depth: int, root: bool = False):
    """A nested tuple of plain values standing for ``x`` (see the module docstring)."""
    if x is None or isinstance(x, (bool, int, str, bytes)):
        return (type(x).__name__, x)
    if isinstance(x, float):
        return ("float", repr(x))
    if isinstance(x, complex):
        return ("complex", repr(x))
    if depth > _MAX_DEPTH:
        return ("deep", type(x).__qualname__)
    if isinstance(x, types.ModuleType):
        return ("module", x.__name__)
    if isinstance(x, type):
        fields = getattr(x, "_fields", None)
        return ("type", x.__module__, x.__qualname__, tuple(fields) if fields else ())
    key = id(x)
    if key in seen:
        return ("cycle", type(x).__qualname__)
    seen = seen | {key}
    if isinstance(x, np.ndarray) or (hasattr(x, "dtype") and hasattr(x, "shape")
                                     and hasattr(x, "__array__")):
        try:
            a = np.asarray(x)
        except Exception:  # noqa: BLE001 - a traced or abstract array: by its type
            return ("array", type(x).__qualname__)
        return ("array", str(a.dtype), a.shape, a.tobytes().hex())
    if isinstance(x, np.generic):
        return ("scalar", str(x.dtype), x.tobytes().hex())
    if isinstance(x, tuple) and hasattr(x, "_fields"):
        return ("namedtuple", type(x).__qualname__,
                tuple((f, _canon(v, seen, depth + 1)) for f, v in _defined_fields(x)))
    if isinstance(x, (tuple, list)):
        return (type(x).__name__, tuple(_canon(v, seen, depth + 1) for v in x))
    if isinstance(x, (set, frozenset)):
        return ("set", tuple(sorted(repr(_canon(v, seen, depth + 1)) for v in x)))
    if isinstance(x, Mapping):
        return ("dict", tuple(sorted((repr(_canon(k, seen, depth + 1)),
                                      _canon(v, seen, depth + 1)) for k, v in x.items())))
    if isinstance(x, functools.partial):
        return ("partial", _canon(x.func, seen, depth + 1, root), _canon(x.args, seen, depth + 1),
                _canon(x.keywords, seen, depth + 1))
    if isinstance(x, types.FunctionType):
        return _function(x, seen, depth, root)
    if isinstance(x, types.MethodType):
        return ("method", _canon(x.__func__, seen, depth + 1, root),
                _canon(x.__self__, seen, depth + 1))
    if isinstance(x, types.CodeType):
        return _code(x, seen, depth)
    if isinstance(x, (types.BuiltinFunctionType, np.ufunc)):
        return _ref(x)
    wrapped = getattr(x, "__wrapped__", None)
    if callable(x) and wrapped is not None and wrapped is not x:
        return _canon(wrapped, seen, depth + 1, root)  # the function it wraps
    cls = type(x)
    if not root and _is_library(cls.__module__):
        return ("object", cls.__module__, cls.__qualname__)
    attrs = getattr(x, "__dict__", None)
    call = getattr(cls, "__call__", None) if callable(x) else None
    out = ("object", cls.__module__, cls.__qualname__,
           _canon(dict(attrs), seen, depth + 1) if isinstance(attrs, dict) else (),
           _canon(call, seen, depth + 1, True) if isinstance(call, types.FunctionType) else ())
    if out[3:] == ((), ()):
        try:
            return out + (inspect.getsource(cls),)
        except (OSError, TypeError):
            pass
    return out


def _defined_fields(x) -> list:
    """A NamedTuple's (field, value) pairs, less the fields a newer version added that hold
    their default (its type's ``NEWER_FIELDS`` {field: default}, e.g. ``Gain.scale``), so a
    value defined before them keeps its fingerprint."""
    newer = getattr(type(x), "NEWER_FIELDS", None) or {}
    return [(f, v) for f, v in zip(x._fields, x)
            if not (f in newer and isinstance(v, type(newer[f])) and v == newer[f])]


def definition_hash(value, exclude: Iterable[str] = ()) -> str:
    """The fingerprint (16 hex digits) of ``value``; for a NamedTuple, of its fields except
    ``exclude`` (e.g. a description, or settings written in the config anyway). Every function
    of the value is taken by its code, wherever it is defined."""
    exclude = tuple(exclude)
    if isinstance(value, tuple) and hasattr(value, "_fields"):
        canon = ("namedtuple", type(value).__qualname__,
                 tuple((f, _canon(v, {id(value)}, 1, root=True))
                       for f, v in zip(value._fields, value) if f not in exclude))
    else:
        canon = _canon(value, set(), 0, root=True)
    return hashlib.sha256(repr(canon).encode("utf-8")).hexdigest()[:16]


__all__ = ["LIBRARIES", "definition_hash"]
