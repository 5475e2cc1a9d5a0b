"""Benchmark problems for testing optimisers (kept apart from the optimisers themselves).

* Shifted test functions (minimum 0 at ``x = shift``): every function maps ``(P, D) -> (P,)``.
  ``shifted_optimum`` puts the optimum neither at the origin nor at the centre of the box, so
  an optimiser biased towards either is caught; ``shifted(name, shift)`` gives one of
  ``PROBLEMS`` shifted, ``box`` its bounds and ``switch_fitness`` all of them behind one
  compilation.
* COCO's 24 noiseless BBOB functions (module ``ieho_jax.problems.bbob``):
  ``bbob(function_id, dimension, instance)`` gives ``(fitness_fn, f_opt)``, ``bbob_problem``
  the whole instance, ``bbob_data`` / ``bbob_switch_fitness`` / ``make_switch_fitness`` every
  function behind one compilation. The suite's tables (``NAMES``, ``GROUPS``,
  ``GROUP_TITLES``, ``FUNCTION_GROUPS``, ``NUM_FUNCTIONS``, COCO's box ``LOWER``, ``UPPER``)
  are in the module. As in ``ieho_jax.tuning`` (``tune``), the package attribute ``bbob`` is
  the function: import the module's names with ``from ieho_jax.problems.bbob import ...``.

Layering: this package imports only ``ieho_jax.util`` (never ``ieho_jax.sim`` or
``ieho_jax.physics``: ``lint-imports`` checks it), and ``ieho_jax.optimizers`` may import it.
``ieho_jax.optimizers.problems`` and ``ieho_jax.optimizers.bbob`` are deprecated aliases of
this package and of its ``bbob`` module, kept for one release.
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from ieho_jax.problems.bbob import (
    BBOBData,
    BBOBProblem,
    bbob,
    bbob_data,
    bbob_problem,
    bbob_switch_fitness,
    make_switch_fitness,
)

__all__ = [
    "PROBLEMS",
    "BBOBData",
    "BBOBProblem",
    "bbob",
    "bbob_data",
    "bbob_problem",
    "bbob_switch_fitness",
    "box",
    "make_switch_fitness",
    "shifted",
    "shifted_optimum",
    "switch_fitness",
]

DEFAULT_BOUNDS = (-5.0, 10.0)  # per dimension; centre 2.5, origin at one third of the width


def sphere(z):
    """``sum z^2``."""
    return jnp.sum(z**2, axis=-1)


def rosenbrock(z):
    """Rosenbrock of ``y = z + 1`` (minimum at ``z = 0``)."""
    y = z + 1.0
    return jnp.sum(100.0 * (y[..., 1:] - y[..., :-1] ** 2) ** 2 + (y[..., :-1] - 1.0) ** 2, axis=-1)


def rastrigin(z):
    """``10 D + sum (z^2 - 10 cos 2 pi z)``."""
    return 10.0 * z.shape[-1] + jnp.sum(z**2 - 10.0 * jnp.cos(2.0 * jnp.pi * z), axis=-1)


def ackley(z):
    """Ackley: ``-20 exp(-0.2 rms(z)) - exp(mean cos 2 pi z) + 20 + e``."""
    rms = jnp.sqrt(jnp.mean(z**2, axis=-1))
    mean_cos = jnp.mean(jnp.cos(2.0 * jnp.pi * z), axis=-1)
    return -20.0 * jnp.exp(-0.2 * rms) - jnp.exp(mean_cos) + 20.0 + jnp.e


#: Name -> shifted test function ``(P, D) -> (P,)`` (minimum 0 at ``z = 0``), in the
#: order ``switch_fitness`` indexes them.
PROBLEMS: dict[str, Callable] = {
    "sphere": sphere,
    "rosenbrock": rosenbrock,
    "rastrigin": rastrigin,
    "ackley": ackley,
}


def box(num_dims: int, bounds=DEFAULT_BOUNDS):
    """``(lower (D,), upper (D,))`` NumPy arrays."""
    return np.full(num_dims, bounds[0], np.float32), np.full(num_dims, bounds[1], np.float32)


def shifted_optimum(num_dims: int, bounds=DEFAULT_BOUNDS) -> np.ndarray:
    """``(D,)`` optimum far from the origin and the centre: even dimensions at 0.72-0.82 of the
    box width, odd ones at 0.12-0.24 (the default box has its origin at 1/3, centre at 1/2)."""
    i = np.arange(num_dims)
    spread = (i * 0.6180339887) % 1.0
    frac = np.where(i % 2 == 0, 0.72 + 0.10 * spread, 0.12 + 0.12 * spread)
    return (bounds[0] + (bounds[1] - bounds[0]) * frac).astype(np.float32)


def shifted(name: str, shift) -> Callable:
    """``x -> PROBLEMS[name](x - shift)``: ``(P, D) -> (P,)``."""
    f = PROBLEMS[name]
    shift = jnp.asarray(shift)
    return lambda x: f(x - jnp.broadcast_to(shift, x.shape))


def switch_fitness(population, data):
    """``fitness_fn(population, (problem_index, shift))`` choosing among ``PROBLEMS`` by index.

    For ``make_run(..., fitness_takes_data=True)``: one compilation serves every problem.
    """
    index, shift = data
    z = population - jnp.broadcast_to(shift, population.shape)
    return jax.lax.switch(index, [lambda z, f=f: f(z) for f in PROBLEMS.values()], z)
