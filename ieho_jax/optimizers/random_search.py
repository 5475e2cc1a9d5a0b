"""Random search: the baseline every other optimiser must beat (docs/model.md#random_search).

Every generation asks for ``P`` new points drawn uniformly in the box, independently of
everything evaluated before; the only memory is the best-so-far. Generation 0 asks for the
initial uniform population drawn by ``init`` (as every optimiser does), generation ``t >= 1``
for a fresh uniform population from the generation's key, so ``G`` generations evaluate
``P * G`` independent uniform points.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from .base import (
    DEFAULT_NUM_GENERATIONS,
    DEFAULT_POPULATION_SIZE,
    Strategy,
    check_bounds,
    check_sizes,
    first_population,
    uniform_population,
)


class RandomSearchParams(NamedTuple):
    """Random search has no numeric hyper-parameters."""


class RandomSearchState(NamedTuple):
    population: jax.Array  # (P, D) last asked points
    best_solution: jax.Array  # (D,) best-so-far (written by the run)
    best_fitness: jax.Array  # () its fitness, +inf before the first evaluation (by the run)
    generation: jax.Array  # () int32, generations told so far (written by the run)
    lower: jax.Array  # (D,)
    upper: jax.Array  # (D,)


def make_random_search(
    population_size: int = DEFAULT_POPULATION_SIZE, num_dims: int = 3, *,
    num_generations: int = DEFAULT_NUM_GENERATIONS,
) -> Strategy:
    """Build uniform random search for static sizes.

    Args:
      population_size: P, points per generation.
      num_dims: D.
      num_generations: G (unused; accepted for a uniform interface).

    Returns:
      A ``Strategy`` whose params are the empty ``RandomSearchParams()``.
    """
    p, d, num_generations = check_sizes(population_size, num_dims, num_generations)

    def init(key, lower, upper, params) -> RandomSearchState:
        del params
        lower, upper = check_bounds(lower, upper, d)
        population = uniform_population(key, lower, upper, p)
        return RandomSearchState(
            population=population,
            best_solution=population[0],
            best_fitness=jnp.full((), jnp.inf, lower.dtype),
            generation=jnp.zeros((), jnp.int32),
            lower=lower,
            upper=upper,
        )

    def ask(key, state: RandomSearchState, params):
        del params
        population = uniform_population(key, state.lower, state.upper, p)
        return population, state._replace(population=population)

    def tell(population, fitness, state: RandomSearchState, params) -> RandomSearchState:
        del fitness, params  # the only memory is the best-so-far, which the run keeps
        return state._replace(population=population)

    return Strategy("random", p, d, num_generations, RandomSearchParams(), init, ask, tell,
                    initial=first_population())
