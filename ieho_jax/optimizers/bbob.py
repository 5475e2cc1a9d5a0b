"""Deprecated alias of the module ``ieho_jax.problems.bbob``, kept for one release: import
from there (``from ieho_jax.problems.bbob import ...``; the entry points are also in
:mod:`ieho_jax.problems`).

COCO's BBOB suite moved to ``ieho_jax/problems/bbob.py`` (benchmark problems are not
optimisers). Every name of that module is reachable here as the same object; importing this
module emits a ``DeprecationWarning``. Nothing in ``ieho_jax`` imports it, and it declares no
``__all__`` (the API reference documents the names once, at ``ieho_jax.problems``).
"""

import importlib as _importlib
import warnings as _warnings

from ieho_jax.problems.bbob import (  # noqa: F401  (re-exported for old imports)
    FUNCTION_GROUPS,
    GROUP_TITLES,
    GROUPS,
    LOWER,
    MAX_PEAKS,
    NAMES,
    NUM_FUNCTIONS,
    UPPER,
    BBOBData,
    BBOBProblem,
    bbob,
    bbob_data,
    bbob_problem,
    bbob_switch_fitness,
    make_switch_fitness,
)

# The module itself (the attribute ``ieho_jax.problems.bbob`` is the function of that name).
_bbob = _importlib.import_module("ieho_jax.problems.bbob")


def __getattr__(name: str):
    """The module's other names (``FUNCTIONS``, ``f1_sphere``, ``t_osz``, ...), as before."""
    if name.startswith("__"):
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(_bbob, name)


_warnings.warn(
    "ieho_jax.optimizers.bbob is a deprecated alias kept for one release: import from "
    "ieho_jax.problems.bbob (or ieho_jax.problems) instead", DeprecationWarning, stacklevel=2)
