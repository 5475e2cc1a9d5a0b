"""User modules that register values: ``imports=`` / ``--import MODULE`` and entry points.

A user's controller, scenario, objective or optimiser is registered when its module is
imported (``register_controller(...)`` at module level, docs/model.md). Two ways to reach
them without writing Python:

* ``imports=("mymodule",)`` (:func:`~ieho_jax.tune`, ``compare``, ``study``, ``sweep``;
  ``ieho-jax --import mymodule ...`` on the command line) imports the named modules before
  anything else is checked, and the run's config records them under ``"imports"`` (only when
  there are some: configs of runs without imports are unchanged), so ``tune(**config)`` and
  a resumed run import them again.
* An installed package may declare an entry point in the group :data:`ENTRY_POINT_GROUP`
  (``[project.entry-points."ieho_jax.plugins"] mine = "mymodule"``); the command line loads
  every such plugin at start-up (:func:`load_entry_points`): an entry point naming a module
  imports it, one naming a callable (``"mymodule:register"``) imports the module and calls
  it with no arguments.
"""

from __future__ import annotations

import importlib
from collections.abc import Iterable, Sequence

from ieho_jax.util.errors import ParameterError, ParameterTypeError

#: The entry-point group the command line loads (importlib.metadata).
ENTRY_POINT_GROUP = "ieho_jax.plugins"


def check_imports(imports) -> tuple[str, ...]:
    """``imports`` as a tuple of module names (None or empty: ()); a one-line error else."""
    if imports is None:
        return ()
    if isinstance(imports, str):
        imports = (imports,)
    try:
        names = tuple(imports)
    except TypeError:
        raise ParameterTypeError(f"{{imports}} must be a sequence of module names, got "
                                 f"{type(imports).__name__}", "imports") from None
    for name in names:
        if not isinstance(name, str):
            raise ParameterTypeError(f"{{imports}} must hold module names (str), got "
                                     f"{type(name).__name__} {name!r}", "imports")
        parts = name.split(".")
        if not all(p.isidentifier() for p in parts):
            raise ParameterError(f"{{imports}}: {name!r} is not a module name (e.g. "
                                 "mypackage.controllers)", "imports")
    return tuple(dict.fromkeys(names))


def import_modules(imports) -> tuple[str, ...]:
    """Import every module of ``imports`` (they register their values); returns the names.

    A module that cannot be imported is a one-line ParameterError naming it (its own errors
    are not hidden: an exception raised while it runs is reported with its type).
    """
    names = check_imports(imports)
    for name in names:
        try:
            importlib.import_module(name)
        except ModuleNotFoundError as exc:
            where = "" if exc.name == name else f" ({exc})"
            raise ParameterError(f"{{imports}}: cannot import module {name!r}{where}; it "
                                 "must be importable (on PYTHONPATH or installed)",
                                 "imports") from None
        except Exception as exc:  # the module's own error, named
            raise ParameterError(f"{{imports}}: importing module {name!r} failed: "
                                 f"{type(exc).__name__}: {exc}", "imports") from None
    return names


def with_imports(config: dict, imports: Sequence[str]) -> dict:
    """``config`` with ``"imports"`` added when there are any (else ``config`` unchanged)."""
    return {**config, "imports": list(imports)} if imports else config


def load_entry_points(group: str = ENTRY_POINT_GROUP) -> tuple[str, ...]:
    """Load every installed plugin of the entry-point ``group``; returns their names.

    A plugin that fails to load is a one-line ValueError naming it and its distribution.
    """
    from importlib.metadata import entry_points

    loaded = []
    for ep in _unique(entry_points(group=group)):
        try:
            value = ep.load()
            if ep.attr is not None and callable(value):
                value()
        except Exception as exc:
            dist = getattr(getattr(ep, "dist", None), "name", None)
            source = f" of {dist}" if dist else ""
            raise ValueError(f"plugin {ep.name!r}{source} ({ENTRY_POINT_GROUP} entry point "
                             f"{ep.value!r}) failed to load: {type(exc).__name__}: "
                             f"{exc}") from None
        loaded.append(ep.name)
    return tuple(loaded)


def _unique(eps: Iterable) -> list:
    """Entry points once each (a distribution found twice on sys.path is loaded once)."""
    seen, out = set(), []
    for ep in eps:
        if (ep.name, ep.value) not in seen:
            seen.add((ep.name, ep.value))
            out.append(ep)
    return out
