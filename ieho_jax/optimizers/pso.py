"""Particle swarm optimisation with inertia weight (Shi & Eberhart 1998).

One update (the ``t``-th, ``t >= 1``), for every particle and dimension::

    v = w v + c1 r1 (p_best - x) + c2 r2 (g_best - x)
    v = clip(v, -v_max, v_max),   v_max = vmax_fraction (x_max - x_min)   (0.2 by default)
    x = clip(x + v, x_min, x_max)

``p_best`` is each particle's best evaluated position, ``g_best`` the swarm's best-so-far.
Velocities start uniform in ``[-v_max, v_max)``; row ``i`` of every asked population is
particle ``i``. Table 3: w = 0.9, c1 = 0.9, c2 = 1.4.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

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
    uniform_draws,
)

PSO_RANGES = {
    # inertia: w >= 1 lets velocities grow without bound (the clip to v_max then decides)
    "w": Range(0.0, 1.0, hi_open=True,
               why="an inertia weight: >= 1 makes velocities grow, < 0 flips them"),
    # acceleration coefficients: c1 + c2 <= 4 is the classical stability region, each <= 4
    "c1": Range(0.0, 4.0, why="the cognitive pull of Kennedy-Eberhart PSO"),
    "c2": Range(0.0, 4.0, why="the social pull of Kennedy-Eberhart PSO"),
    "vmax_fraction": Range(0.0, 1.0, lo_open=True,
                           why="v_max is this fraction of the box width"),
}


class PSOParams(NamedTuple):
    """PSO's numeric hyper-parameters; their meaningful ranges are :data:`PSO_RANGES`."""


    w: jax.Array  # () inertia weight (Table 3: 0.9)
    c1: jax.Array  # () cognitive coefficient (Table 3: 0.9)
    c2: jax.Array  # () social coefficient (Table 3: 1.4)
    vmax_fraction: jax.Array  # () v_max as a fraction of the box width (0.2)


class PSOState(NamedTuple):
    position: jax.Array  # (P, D) last asked positions
    velocity: jax.Array  # (P, D) their velocities
    pbest_solution: jax.Array  # (P, D) each particle's best evaluated position
    pbest_fitness: jax.Array  # (P,) its fitness (+inf before the first evaluation)
    best_solution: jax.Array  # (D,) swarm best-so-far (written by the run)
    best_fitness: jax.Array  # () (written by the run)
    generation: jax.Array  # () int32, generations told so far (written by the run)
    lower: jax.Array  # (D,)
    upper: jax.Array  # (D,)


class PSONoise(NamedTuple):
    r1: jax.Array  # (P, D) uniform [0, 1)
    r2: jax.Array  # (P, D)


def sample_noise(key, population_size: int, num_dims: int, dtype=None) -> PSONoise:
    """The draws of one PSO update (one flat draw: r1, r2)."""
    shape = (population_size, num_dims)
    return PSONoise(*uniform_draws(key, [shape, shape], dtype))


def make_pso(
    population_size: int = DEFAULT_POPULATION_SIZE, num_dims: int = 3, *,
    num_generations: int = DEFAULT_NUM_GENERATIONS,
) -> Strategy:
    """Build inertia-weight PSO for static sizes.

    Args:
      population_size: P, number of particles (Table 3: 400).
      num_dims: D.
      num_generations: G (unused by PSO; accepted for a uniform interface).

    Returns:
      A ``Strategy`` whose params are ``PSOParams(w, c1, c2, vmax_fraction)``.
    """
    p, d, num_generations = check_sizes(population_size, num_dims, num_generations)
    default_params = PSOParams(
        w=scalar(0.9), c1=scalar(0.9), c2=scalar(1.4), vmax_fraction=scalar(0.2)
    )

    def init(key, lower, upper, params) -> PSOState:
        lower, upper = check_bounds(lower, upper, d)
        u_pos, u_vel = uniform_draws(key, [(p, d), (p, d)], lower.dtype)
        position = lower[None] + (upper - lower)[None] * u_pos
        v_max = params.vmax_fraction * (upper - lower)
        velocity = v_max[None] * (2.0 * u_vel - 1.0)
        return PSOState(
            position=position,
            velocity=velocity,
            pbest_solution=position,
            pbest_fitness=jnp.full((p,), jnp.inf, lower.dtype),
            best_solution=position[0],
            best_fitness=jnp.full((), jnp.inf, lower.dtype),
            generation=jnp.zeros((), jnp.int32),
            lower=lower,
            upper=upper,
        )

    def ask(key, state: PSOState, params):
        x, v = state.position, state.velocity
        noise = sample_noise(key, p, d, x.dtype)
        v = (
            params.w * v
            + params.c1 * noise.r1 * (state.pbest_solution - x)
            + params.c2 * noise.r2 * (state.best_solution[None] - x)
        )
        v_max = jnp.broadcast_to(params.vmax_fraction * (state.upper - state.lower), v.shape)
        v = jnp.clip(v, -v_max, v_max)
        position = clip(x + v, state.lower, state.upper)
        return position, state._replace(position=position, velocity=v)

    def tell(population, fitness, state: PSOState, params) -> PSOState:
        del params
        improved = fitness < state.pbest_fitness
        return state._replace(
            position=population,
            pbest_solution=jnp.where(improved[:, None], population, state.pbest_solution),
            pbest_fitness=jnp.where(improved, fitness, state.pbest_fitness),
        )

    return Strategy("pso", p, d, num_generations, default_params, init, ask, tell,
                    param_ranges=PSO_RANGES, initial=first_population("position"))
