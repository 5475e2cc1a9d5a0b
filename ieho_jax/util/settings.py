"""Declarative values: each setting is a dataclass field with its default, unit and check.

In the style of diffrax's ``SaveAt`` and gymnax's ``EnvParams``, a value such as
:class:`ieho_jax.Task` declares every setting once, as a field::

    dt: float = setting(5e-3, "tuning step", unit="s", check=positive, traced="dt")

and everything that needs the list of settings reads it from the fields — the keyword names a
function accepts, the JSON written and read, the command-line flags and the documentation
table — so adding a setting is adding one field (plus its use).

A field's :class:`Setting` (its ``metadata["setting"]``) holds

* ``doc`` and ``unit``: what it is, for the docs table, the flags' help and error messages;
* ``check(value, resolved) -> value``: validates a given value (and turns what the user may
  write, e.g. a name, into the value held); ``resolved`` maps the fields before it (in
  declaration order) to their checked values, so a check may depend on earlier settings;
* ``traced``: the name of the setting among the traced numbers of a rollout (None: it is not
  traced); ``to_param(value, resolved)`` its traced form;
* ``reset_with``: earlier fields whose change resets this one to its default when it is not
  given again (a new controller starts from its own gains); ``merge(given, prior,
  resolved)``: how a given value updates the base's (``prior``) when it was not reset;
  ``merge_with``: earlier fields whose change, when this one is not given, merges the base's
  value into the new value of those fields (``merge(None, prior, resolved)``: a new list of
  tuned names keeps the base's bounds of the names still tuned); ``prior(base)``: the base's
  value as ``merge`` sees it (default: the field's value; e.g. bounds as {name: (lo, hi)});
* ``follows``: the name of an earlier field whose value supplies this one's default (a
  setting left at that default follows it when it changes, e.g. an objective's noise);
* ``none_is_value``: whether ``None`` given for it is a value (else it means "not given");
* ``written``: ``"always"``, ``"when_set"`` (written to JSON only when it differs from its
  default, so configs — and the run ids hashed from them — of values that do not use a
  newer setting stay as they were) or a predicate ``written(value, values)`` (``values``:
  every field of the value, e.g. to compare with the controller's defaults);
  ``to_json(value, values)`` (``values``: every field of the value) / ``from_json(value)``
  convert for JSON;
  ``missing``: the value when a config lacks the key (default: the default);
* ``flag``: how the setting appears on the command line: None (not at all), ``"auto"``
  (a flag ``--name`` typed by the default: float, int, str), or a :class:`Flag`.

Nothing here knows the robot model; :mod:`ieho_jax.sim.task` declares the task's settings.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from typing import Any, NamedTuple


class Flag(NamedTuple):
    """A setting's command-line flag (argparse terms; built by the CLI, see ``ieho_jax.cli``).

    spelling: the flag (default ``--`` + the name with dashes); kind: "number" (a float),
    "int", "str", "names" (comma-separated), "pairs" (repeatable NAME=LO,HI), "factors"
    (repeatable NAME=FACTOR), "words" (repeatable NAME=WORD, the words ``choices``), "off" (a
    switch storing False), "on" (a switch storing True),
    "numbers" (``nargs`` floats); nargs, metavar: as argparse's; choices: a callable
    returning the valid values (read when the parser is built); group: "task" or
    "objective"; help: the help text, or a callable returning it (read when the parser is
    built; None: the setting's doc, unit and default).
    """

    spelling: str | None = None
    kind: str = "number"
    nargs: int | None = None
    metavar: Any = None
    choices: Callable[[], Any] | None = None
    group: str = "task"
    help: str | Callable[[], str] | None = None


class _NotGiven:
    def __repr__(self) -> str:
        return "NOT_GIVEN"


#: The ``missing`` of a setting that takes its default when a config lacks it.
NOT_GIVEN = _NotGiven()


class Setting(NamedTuple):
    """The declaration of one setting (see the module docstring)."""

    doc: str
    unit: str = ""
    check: Callable[[Any, Mapping], Any] | None = None
    traced: str | None = None
    to_param: Callable[[Any, Mapping], Any] | None = None
    reset_with: tuple = ()
    merge: Callable[[Any, Any, Mapping], Any] | None = None
    merge_with: tuple = ()
    prior: Callable[[Any], Any] | None = None
    follows: str | None = None
    none_is_value: bool = False
    written: str = "when_set"
    to_json: Callable[[Any, Mapping], Any] | None = None
    from_json: Callable[[Any], Any] | None = None
    missing: Any = NOT_GIVEN
    flag: Flag | str | None = "auto"


def setting(default: Any = None, doc: str = "", **declaration) -> dataclasses.Field:
    """A dataclass field holding ``default`` and its :class:`Setting` (``declaration`` are
    the Setting's other fields)."""
    return dataclasses.field(default=default, metadata={"setting": Setting(doc, **declaration)})


class Field(NamedTuple):
    """One declared setting of a class: its name, default and declaration."""

    name: str
    default: Any
    setting: Setting


def fields_of(cls) -> tuple[Field, ...]:
    """The declared settings of a dataclass, in declaration order."""
    return tuple(Field(f.name, f.default, f.metadata["setting"])
                 for f in dataclasses.fields(cls) if "setting" in f.metadata)


def names_of(cls) -> tuple[str, ...]:
    """The names of the declared settings of a dataclass."""
    return tuple(f.name for f in fields_of(cls))


def is_given(field: Field, value) -> bool:
    """Whether ``value`` given for ``field`` counts as given (None is "not given" unless the
    field declares ``none_is_value``)."""
    return value is not None or field.setting.none_is_value


def same(a, b) -> bool:
    """Whether two setting values are the same (identity, else equality; never raises)."""
    if a is b:
        return True
    try:
        return bool(type(a) is type(b) and a == b)
    except Exception:  # noqa: BLE001 - values whose == is not a bool (arrays)
        return False


def _prior(s: Setting, f: Field, base):
    """The base's value of a field as its ``merge`` sees it."""
    return s.prior(base) if s.prior is not None else getattr(base, f.name)


def resolve(cls, base, given: Mapping, default_of: Callable[[Field, Mapping], Any]) -> dict:
    """Every setting of ``cls`` checked, in declaration order: the given value (``merge``-d
    into the base's when the field declares it), else the base's (unless a field it resets
    with changed, or it follows a field that changed while it was at that field's default;
    merged into the new values of the fields it ``merge_with`` when they changed), else the
    default.

    ``default_of(field, resolved)`` gives a field's default (its declared default, or for a
    ``follows`` field the value its leader supplies). Returns {name: checked value}.
    """
    resolved: dict = {}
    changed: set = set()
    for f in fields_of(cls):
        s = f.setting
        check = s.check if s.check is not None else (lambda v, r: v)
        reset = base is None or bool(changed & set(s.reset_with))
        if f.name in given and is_given(f, given[f.name]):
            value = given[f.name]
            if s.merge is not None and not reset:
                value = s.merge(value, _prior(s, f, base), resolved)
        elif reset:
            value = default_of(f, resolved)
        elif s.merge is not None and changed & set(s.merge_with):
            value = s.merge(None, _prior(s, f, base), resolved)
        elif s.follows is not None and s.follows in changed:
            old = getattr(base, f.name)
            before = {**resolved, s.follows: getattr(base, s.follows)}
            was_default = same(old, check(default_of(f, before), before))
            value = default_of(f, resolved) if was_default else old
        else:
            value = getattr(base, f.name)
        resolved[f.name] = check(value, resolved)
        if base is not None and not same(resolved[f.name], getattr(base, f.name)):
            changed.add(f.name)
    return resolved


def build(cls, values: Mapping):
    """An instance of the frozen dataclass ``cls`` holding ``values`` (already checked: its
    ``__post_init__`` is not run again)."""
    new = object.__new__(cls)
    for name, value in values.items():
        object.__setattr__(new, name, value)
    return new


def check_fields(instance, default_of: Callable[[Field, Mapping], Any]) -> None:
    """For ``__post_init__``: check every setting of a frozen dataclass built directly
    (``Task(controller="pid")``) and hold the checked values."""
    given = {f.name: getattr(instance, f.name) for f in fields_of(type(instance))}
    for name, value in resolve(type(instance), None, given, default_of).items():
        object.__setattr__(instance, name, value)


def written(field: Field, value, values: Mapping | None = None) -> bool:
    """Whether a setting's value goes into its value's JSON (see ``Setting.written``;
    ``values``: every field of the value, for a predicate)."""
    rule = field.setting.written
    if rule == "always":
        return True
    if rule == "when_set":
        return not same(value, field.default)
    return bool(rule(value, {} if values is None else values))


def to_config(instance) -> dict:
    """The JSON of a declarative value: each setting that is ``written``, converted by its
    ``to_json``."""
    values = {f.name: getattr(instance, f.name) for f in fields_of(type(instance))}
    out = {}
    for f in fields_of(type(instance)):
        value = values[f.name]
        if written(f, value, values):
            out[f.name] = f.setting.to_json(value, values) if f.setting.to_json else value
    return out


def config_options(cls, config: Mapping, what: str) -> dict:
    """The options that rebuild a declarative value from its JSON: ``from_json`` applied, a
    missing key given its declared ``missing`` value; a key that is no setting is a
    ValueError (a config of a newer version)."""
    unknown = sorted(set(config) - set(names_of(cls)))
    if unknown:
        raise ValueError(f"the {what} config holds unknown setting(s) {', '.join(unknown)} "
                         "(written by a newer version?)")
    out = {}
    for f in fields_of(cls):
        if f.name in config:
            value = config[f.name]
            out[f.name] = f.setting.from_json(value) if f.setting.from_json else value
        elif f.setting.missing is not NOT_GIVEN:
            out[f.name] = f.setting.missing
    return out


def table(cls, default_text: Callable[[Field], str] | None = None) -> str:
    """A reST table of the declared settings of ``cls``: name, default, unit, meaning."""
    rows = [("setting", "default", "unit", "meaning")]
    for f in fields_of(cls):
        default = default_text(f) if default_text is not None else repr(f.default)
        rows.append((f"``{f.name}``", default, f.setting.unit or "–", f.setting.doc))
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    rule = " ".join("=" * w for w in widths)
    lines = [rule, " ".join(c.ljust(w) for c, w in zip(rows[0], widths)).rstrip(), rule]
    lines += [" ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in rows[1:]]
    return "\n".join(lines + [rule])


__all__ = ["NOT_GIVEN", "Field", "Flag", "Setting", "build", "check_fields", "config_options",
           "fields_of", "names_of", "resolve", "setting", "table", "to_config", "written"]
