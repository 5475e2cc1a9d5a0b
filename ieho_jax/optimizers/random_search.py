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
    check_int,
    sanitize_fitness,
    uniform_population,
    update_best,
)


class RandomSearchParams(NamedTuple):
    """Random search has no numeric hyper-parameters."""


class RandomSearchState(NamedTuple):
    population: jax.Array  # (P, D) last asked points
    best_solution: jax.Array  # (D,) best-so-far
    best_fitness: jax.Array  # () its fitness (+inf before the first evaluation)
    generation: jax.Array  # () int32, generations told so far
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
    p = check_int("population_size", population_size, 2)
    d = check_int("num_dims", num_dims, 1)
    num_generations = check_int("num_generations", num_generations, 1)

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

        def first():
            return state.population

        def fresh():
            return uniform_population(key, state.lower, state.upper, p)

        population = jax.lax.cond(state.generation == 0, first, fresh)
        return population, state._replace(population=population)

    def tell(population, fitness, state: RandomSearchState, params) -> RandomSearchState:
        del params
        fitness = sanitize_fitness(fitness)
        best_solution, best_fitness = update_best(
            state.best_solution, state.best_fitness, population, fitness
        )
        return state._replace(
            population=population,
            best_solution=best_solution,
            best_fitness=best_fitness,
            generation=state.generation + 1,
        )

    return Strategy(
        name="random",
        population_size=p,
        num_dims=d,
        num_generations=num_generations,
        default_params=RandomSearchParams(),
        init=init,
        ask=ask,
        tell=tell,
        options={},
    )
