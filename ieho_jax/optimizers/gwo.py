"""Grey wolf optimiser (Mirjalili, Mirjalili & Lewis 2014).

The leaders alpha, beta, delta are the three best positions found so far (over every evaluated
generation), refreshed in each ``tell``. One update (the ``t``-th, ``t >= 1``) uses
Mirjalili's 0-based iteration ``l = t - 1`` and ``a = 2 - 2 l / G`` (``G = num_generations``),
so the first update uses ``a = 2`` as in the reference code. For every wolf ``X`` and leader
``k`` (per wolf and dimension draws)::

    A = a (2 r1 - 1),  C = 2 r2,  D = |C X_k - X|,  X_k' = X_k - A D
    X_new = clip((X_alpha' + X_beta' + X_delta') / 3)

No greedy selection: the new positions replace the old ones. Row ``i`` is wolf ``i``.

The reference code updates the leaders wolf by wolf with strict inequalities and never demotes
an old alpha to beta; here the leaders are exactly the three best of (old leaders ∪ new
population), ties kept in favour of the older leader.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ieho_jax.util.checks import float_dtype

from .base import (
    DEFAULT_NUM_GENERATIONS,
    DEFAULT_POPULATION_SIZE,
    Strategy,
    check_bounds,
    check_sizes,
    clip,
    first_population,
    uniform_draws,
    uniform_population,
)


class GWOParams(NamedTuple):
    """GWO has no numeric hyper-parameters (``a`` follows the fixed schedule)."""


class GWOState(NamedTuple):
    population: jax.Array  # (P, D) last evaluated positions
    leader_solutions: jax.Array  # (3, D) alpha, beta, delta: best three found so far
    leader_fitness: jax.Array  # (3,) their fitness, ascending (+inf before evaluation)
    best_solution: jax.Array  # (D,) = leader_solutions[0] (written by the run)
    best_fitness: jax.Array  # () = leader_fitness[0] (written by the run)
    generation: jax.Array  # () int32, generations told so far (written by the run)
    lower: jax.Array  # (D,)
    upper: jax.Array  # (D,)


class GWONoise(NamedTuple):
    r1: jax.Array  # (3, P, D) uniform [0, 1), one slice per leader
    r2: jax.Array  # (3, P, D)


def sample_noise(key, population_size: int, num_dims: int, dtype=None) -> GWONoise:
    """The draws of one GWO update (one flat draw: r1, r2, each ``(3, P, D)``)."""
    shape = (3, population_size, num_dims)
    return GWONoise(*uniform_draws(key, [shape, shape], dtype))


def gwo_a(generation, num_generations: int):
    """``a = 2 - 2 l / G`` with ``l = generation - 1`` (Mirjalili's 0-based iteration)."""
    it = jnp.asarray(generation).astype(float_dtype()) - 1.0  # l of the reference code
    return 2.0 - 2.0 * it / num_generations


def make_gwo(
    population_size: int = DEFAULT_POPULATION_SIZE, num_dims: int = 3, *,
    num_generations: int = DEFAULT_NUM_GENERATIONS,
) -> Strategy:
    """Build GWO for static sizes.

    Args:
      population_size: P, number of wolves (>= 4; Table 3: 400).
      num_dims: D.
      num_generations: G, the length of the ``a`` schedule (Table 3: 60).

    Returns:
      A ``Strategy`` whose params are the empty ``GWOParams()``.
    """
    p, d, num_generations = check_sizes(population_size, num_dims, num_generations, 4)

    def init(key, lower, upper, params) -> GWOState:
        del params
        lower, upper = check_bounds(lower, upper, d)
        population = uniform_population(key, lower, upper, p)
        return GWOState(
            population=population,
            leader_solutions=population[:3],
            leader_fitness=jnp.full((3,), jnp.inf, lower.dtype),
            best_solution=population[0],
            best_fitness=jnp.full((), jnp.inf, lower.dtype),
            generation=jnp.zeros((), jnp.int32),
            lower=lower,
            upper=upper,
        )

    def ask(key, state: GWOState, params):
        del params
        x = state.population
        a = gwo_a(state.generation, num_generations)
        noise = sample_noise(key, p, d, x.dtype)
        leaders = state.leader_solutions[:, None, :]  # (3, 1, D)
        big_a = a * (2.0 * noise.r1 - 1.0)
        big_c = 2.0 * noise.r2
        dist = jnp.abs(big_c * leaders - x[None])
        x_k = leaders - big_a * dist  # (3, P, D)
        return clip(jnp.mean(x_k, axis=0), state.lower, state.upper), state

    def tell(population, fitness, state: GWOState, params) -> GWOState:
        # alpha = leaders[0] is the best-so-far the run keeps: the three best of (old leaders
        # ∪ population), ties to the older leader, whose first is the run's strict-improvement
        # best
        del params
        candidates = jnp.concatenate([state.leader_solutions, population])
        scores = jnp.concatenate([state.leader_fitness, fitness])
        top = jnp.argsort(scores, stable=True)[:3]
        return state._replace(
            population=population,
            leader_solutions=candidates[top],
            leader_fitness=scores[top],
        )

    return Strategy("gwo", p, d, num_generations, GWOParams(), init, ask, tell,
                    initial=first_population())
