"""Differential evolution, DE/rand/1/bin (Storn & Price 1997; docs/model.md#de).

One update (the ``t``-th, ``t >= 1``), for every target vector ``x_i`` of the population::

    r1, r2, r3  distinct, all different from i, uniform        (one draw per target)
    v_i   = x_r1 + F (x_r2 - x_r3)                              (mutation)
    u_ij  = v_ij if U_ij < CR or j == j_rand_i else x_ij        (binomial crossover)
    u_i   = clip(u_i, x_min, x_max)

and, once the trials are evaluated (``tell``), greedy selection: ``u_i`` replaces ``x_i`` when
``f(u_i) <= f(x_i)`` (Storn & Price's rule). Generation 0 asks for the initial uniform population
and its ``tell`` is the same rule against targets of fitness +inf, so every target gets its
evaluated fitness. All targets are updated synchronously from the previous population (what
scipy calls ``updating="deferred"``). Row ``i`` of every asked population is the trial of target
``i``. Defaults F = 0.5, CR = 0.9.

Distinct indices without a permutation per target: draw ``k1 ~ U{0..P-2}``, ``k2 ~ U{0..P-3}``,
``k3 ~ U{0..P-4}`` and map each through the increasing bijection onto ``{0..P-1}`` minus the
indices already taken (:func:`skip_taken`: add one for every taken index ``<=`` the running
value, the taken ones in increasing order). ``r1`` is then uniform over the ``P - 1`` others,
``r2`` over the ``P - 2`` left given ``r1``, ``r3`` over the ``P - 3`` left given both: every
ordered triple of distinct indices different from ``i`` has probability
``1 / ((P-1)(P-2)(P-3))``, as with a shuffled index list (scipy), at O(P) instead of O(P²) cost.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ieho_jax.util.checks import float_dtype

from .base import (
    DEFAULT_NUM_GENERATIONS,
    DEFAULT_POPULATION_SIZE,
    Range,
    Strategy,
    check_bounds,
    check_sizes,
    clip,
    first_population,
    scalar,
    uniform_population,
)

DE_RANGES = {
    "F": Range(0.0, 2.0, lo_open=True, why="Storn and Price's differential weight, (0, 2]"),
    "CR": Range(0.0, 1.0, why="a crossover probability"),
}


class DEParams(NamedTuple):
    """DE's numeric hyper-parameters; their meaningful ranges are :data:`DE_RANGES`."""


    F: jax.Array  # () differential weight (0.5)
    CR: jax.Array  # () crossover rate (0.9)


class DEState(NamedTuple):
    population: jax.Array  # (P, D) target vectors (each the best of its line so far)
    fitness: jax.Array  # (P,) their fitness (+inf before the first evaluation)
    best_solution: jax.Array  # (D,) best-so-far (written by the run)
    best_fitness: jax.Array  # () (written by the run)
    generation: jax.Array  # () int32, generations told so far (written by the run)
    lower: jax.Array  # (D,)
    upper: jax.Array  # (D,)


class DENoise(NamedTuple):
    r1: jax.Array  # (P,) int32 base vector index
    r2: jax.Array  # (P,) int32 difference vector indices
    r3: jax.Array  # (P,) int32
    j_rand: jax.Array  # (P,) int32 the coordinate always taken from the mutant
    crossover: jax.Array  # (P, D) uniform [0, 1), compared with CR


def skip_taken(k, taken):
    """Map ``k`` in ``{0..P-1-n}`` onto ``{0..P-1}`` minus ``taken`` (``(n, P)``, increasing)."""
    for row in taken:
        k = k + (k >= row)
    return k


def sample_noise(key, population_size: int, num_dims: int, dtype=None) -> DENoise:
    """The draws of one DE update: distinct ``r1, r2, r3 != i`` per target, ``j_rand``, ``U``."""
    p, d = population_size, num_dims
    k_int, k_cross = jax.random.split(key)
    counts = jnp.array([[p - 1], [p - 2], [p - 3], [d]], jnp.int32)
    k1, k2, k3, j_rand = jax.random.randint(k_int, (4, p), 0, counts, dtype=jnp.int32)
    i = jnp.arange(p, dtype=jnp.int32)
    r1 = skip_taken(k1, i[None])
    r2 = skip_taken(k2, jnp.sort(jnp.stack([i, r1]), axis=0))
    r3 = skip_taken(k3, jnp.sort(jnp.stack([i, r1, r2]), axis=0))
    crossover = jax.random.uniform(k_cross, (p, d), dtype=dtype or float_dtype())
    return DENoise(r1=r1, r2=r2, r3=r3, j_rand=j_rand, crossover=crossover)


def make_de(
    population_size: int = DEFAULT_POPULATION_SIZE, num_dims: int = 3, *,
    num_generations: int = DEFAULT_NUM_GENERATIONS,
) -> Strategy:
    """Build DE/rand/1/bin for static sizes.

    Args:
      population_size: P, number of target vectors (>= 4: each needs three distinct others).
      num_dims: D.
      num_generations: G (unused by DE; accepted for a uniform interface).

    Returns:
      A ``Strategy`` whose params are ``DEParams(F, CR)`` (defaults 0.5, 0.9).
    """
    p, d, num_generations = check_sizes(population_size, num_dims, num_generations, 4)
    default_params = DEParams(F=scalar(0.5), CR=scalar(0.9))

    def init(key, lower, upper, params) -> DEState:
        del params
        lower, upper = check_bounds(lower, upper, d)
        population = uniform_population(key, lower, upper, p)
        return DEState(
            population=population,
            fitness=jnp.full((p,), jnp.inf, lower.dtype),
            best_solution=population[0],
            best_fitness=jnp.full((), jnp.inf, lower.dtype),
            generation=jnp.zeros((), jnp.int32),
            lower=lower,
            upper=upper,
        )

    def ask(key, state: DEState, params):
        x = state.population
        noise = sample_noise(key, p, d, x.dtype)
        mutant = x[noise.r1] + params.F * (x[noise.r2] - x[noise.r3])
        forced = jnp.arange(d)[None] == noise.j_rand[:, None]
        take = (noise.crossover < params.CR) | forced
        return clip(jnp.where(take, mutant, x), state.lower, state.upper), state

    def tell(population, fitness, state: DEState, params) -> DEState:
        del params
        replace = fitness <= state.fitness  # greedy selection, trial wins ties
        return state._replace(
            population=jnp.where(replace[:, None], population, state.population),
            fitness=jnp.where(replace, fitness, state.fitness),
        )

    return Strategy("de", p, d, num_generations, default_params, init, ask, tell,
                    param_ranges=DE_RANGES, initial=first_population())
