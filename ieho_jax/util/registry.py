"""A registry of named values (controllers, scenarios, objectives): a dict with checks.

``resolve(value_or_name)`` returns a registered value by name, or checks and returns a value
passed directly, so every entry point accepts either; ``register(value)`` makes a value
available by its ``name`` everywhere (the CLI's choices included).

A registered name becomes part of file names (a study's ``<controller>/`` directory, a
figure's ``fig_<scenario>.png``, ``records/<algorithm>.json``), so it must be a safe name
(:func:`check_name`): a letter or ``_`` first, then letters, digits, ``_``, ``-`` and ``.``,
no ``..``, at most 64 characters. A value passed directly, unregistered, may carry any name;
every path built from a name is checked where it is built
(:func:`ieho_jax.util.files.out_path`).

A name alone does not identify a value: :meth:`Registry.identity` is None for the built-in
value of a name (the values the registry starts with) and the value's fingerprint
(:mod:`ieho_jax.util.fingerprint`) for any other (a user's value, registered or not, or a
replaced registration); configs record it, and :meth:`Registry.check_recorded` refuses a
config whose recorded identity is not that of the value registered under its name now.
"""

from __future__ import annotations

import re
from typing import Callable, Generic, TypeVar

from ieho_jax.util.errors import ParameterError, ParameterTypeError
from ieho_jax.util.fingerprint import definition_hash

T = TypeVar("T")

_SAFE_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_.\-]{0,63}")


def check_name(name, kind: str) -> str:
    """``name`` if it is a safe name to register (see the module docstring); a one-line
    :class:`~ieho_jax.util.errors.ParameterError` naming ``{name}`` otherwise."""
    article = "an" if kind[0] in "aeiou" else "a"
    if not isinstance(name, str):
        raise ParameterTypeError(f"{article} {kind}'s {{name}} must be a str, got "
                                 f"{type(name).__name__} {name!r}", "name")
    if not _SAFE_NAME.fullmatch(name) or ".." in name:
        raise ParameterError(
            f"{article} {kind}'s {{name}} must start with a letter or '_' and hold only "
            f"letters, digits, '_', '-' and '.' (no '..', at most 64 characters: it becomes "
            f"part of file names), got {name!r}", "name")
    return name


def _same(a, b) -> bool:
    try:
        return a is b or bool(a == b)
    except Exception:  # noqa: BLE001 - values whose == is not a bool
        return False


class Registry(dict, Generic[T]):
    """name -> value, for values of ``value_type`` that have a ``name``."""

    def __init__(self, kind: str, value_type: type, check: Callable[[T], T], initial=(), *,
                 exclude: tuple = ("description",),
                 like_builtin: Callable[[T, T], T] | None = None):
        """``initial``: the built-in values; ``exclude``: fields left out of a value's
        fingerprint; ``like_builtin(builtin, value)``: the built-in of ``value``'s name set up
        as ``value`` is (e.g. an objective with the same settings), which ``value`` is
        compared with to tell whether it is that built-in."""
        super().__init__()
        self.kind = kind
        self.value_type = value_type
        self.check = check
        self.exclude = tuple(exclude)
        self.like_builtin = like_builtin
        self.builtin: dict = {}
        for value in initial:
            self[check_name(value.name, kind)] = value
            self.builtin[value.name] = value

    def validate(self, value: T) -> T:
        """The registry's type and a non-empty name, then the kind's own ``check`` (which
        returns the value as the package holds it, e.g. with its capabilities declared)."""
        article = "an" if self.kind[0] in "aeiou" else "a"
        if not isinstance(value, self.value_type):
            raise TypeError(f"{self.kind} must be a name or an ieho_jax "
                            f"{self.value_type.__name__}, got {value!r}")
        if not isinstance(value.name, str) or not value.name:
            raise ValueError(f"{article} {self.kind} needs a non-empty name")
        return self.check(value)

    def register(self, value: T, *, replace: bool = False) -> T:
        """Make ``value`` available by its name wherever a name of this kind is accepted
        (a safe name: :func:`check_name`)."""
        value = self.validate(value)
        check_name(value.name, self.kind)
        existing = super().get(value.name)
        if existing is not None and not replace and not _same(existing, value):
            raise ValueError(f"a {self.kind} named {value.name!r} is already registered "
                             "(pass replace=True to replace it)")
        self[value.name] = value
        return value

    def fingerprint(self, value: T) -> str:
        """The fingerprint of a value's definition (:mod:`ieho_jax.util.fingerprint`)."""
        return definition_hash(value, self.exclude)

    def identity(self, value: T) -> str | None:
        """None when ``value`` is the built-in value of its name (set up as it is), else its
        fingerprint: what a config records besides the name."""
        builtin = self.builtin.get(value.name)
        if builtin is None:
            return self.fingerprint(value)
        if value is builtin:
            return None
        mine = self.fingerprint(value)
        try:
            ref = builtin if self.like_builtin is None else self.like_builtin(builtin, value)
            if ref is value or mine == self.fingerprint(ref):
                return None
            if mine == self.fingerprint(self.validate(ref)):  # as the package holds it
                return None
        except (TypeError, ValueError):  # not set up like any form of the built-in
            pass
        return mine

    def check_registered(self, name, recorded: str | None, param: str) -> None:
        """Before a config is read: its value's ``name`` must be registered (one line saying
        to register it otherwise)."""
        if isinstance(name, str) and name in self:
            return
        how = f"register_{self.kind.replace('optimiser', 'optimizer')}"
        was = " (the run used an unregistered value)" if recorded is not None else ""
        raise ParameterError(
            f"the config's {{{param}}} {name!r} is not registered{was}: register the same "
            f"{self.kind} ({how}) before using the config", param)

    def check_recorded(self, value: T, recorded: str | None, param: str) -> None:
        """After a config is read: a one-line ParameterError when the value registered under
        the config's name now is not the one the config recorded (``recorded``: the
        identity stored, None for a built-in)."""
        actual = self.identity(value)
        if actual == recorded:
            return
        name = value.name
        if recorded is None:
            raise ParameterError(
                f"the config's {{{param}}} {name!r} is the built-in one, but {name!r} is now "
                f"registered with another definition (fingerprint {actual}): register the "
                f"built-in back under {name!r}, or register yours under a new name", param)
        now = "the built-in" if actual is None else f"fingerprint {actual}"
        raise ParameterError(
            f"the config's {{{param}}} {name!r} (fingerprint {recorded}) is not the {self.kind} "
            f"registered under that name now ({now}): register the same definition under "
            f"{name!r}, or give it a new name", param)

    def resolve(self, value) -> T:
        """A registered value by name, or a value of the registry's type itself (checked)."""
        if isinstance(value, self.value_type):
            return self.validate(value)
        type_name = self.value_type.__name__
        article = "an" if type_name[:1].lower() in "aeiou" else "a"
        if not isinstance(value, str):  # named by its type, not printed whole
            raise TypeError(f"{self.kind} must be a name ({', '.join(sorted(self))}) or "
                            f"{article} {type_name}, got {type(value).__name__}")
        if value not in self:
            raise ValueError(f"unknown {self.kind} {value!r}; choose one of "
                             f"{', '.join(sorted(self))} or pass {article} {type_name}")
        return self[value]
