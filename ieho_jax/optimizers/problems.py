"""Deprecated alias of :mod:`ieho_jax.problems`, kept for one release: import from there.

The shifted test problems (``PROBLEMS``, ``box``, ``shifted``, ``shifted_optimum``,
``switch_fitness``, ...) and ``bbob`` moved to the package ``ieho_jax.problems`` (benchmark
problems are not optimisers). The names here are the same objects; importing this module
emits a ``DeprecationWarning``. Nothing in ``ieho_jax`` imports it, and it declares no
``__all__`` (the API reference documents the names once, at ``ieho_jax.problems``).
"""

import warnings as _warnings

from ieho_jax.problems import (  # noqa: F401  (re-exported for old imports)
    DEFAULT_BOUNDS,
    PROBLEMS,
    ackley,
    bbob,
    box,
    rastrigin,
    rosenbrock,
    shifted,
    shifted_optimum,
    sphere,
    switch_fitness,
)

_warnings.warn(
    "ieho_jax.optimizers.problems is a deprecated alias kept for one release: import from "
    "ieho_jax.problems instead", DeprecationWarning, stacklevel=2)
