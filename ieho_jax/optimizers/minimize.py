"""``minimize``: any batched fitness, any registered optimiser, one jitted scan over generations."""

from __future__ import annotations

import functools
from typing import Callable, Sequence

import jax

from . import gradient
from .base import DEFAULT_NUM_GENERATIONS, DEFAULT_POPULATION_SIZE, check_box
from .registry import build_strategy, get_factory, static_option_names
from .run import OptimizeResult, make_run, resolve_keys


@functools.lru_cache(maxsize=64)
def _cached_run(fitness_fn, factory, population_size, num_dims, num_generations, static, batched):
    strategy = factory(population_size, num_dims, num_generations=num_generations, **dict(static))
    return make_run(fitness_fn, strategy, batched=batched)


def minimize(
    fitness_fn: Callable,
    bounds: Sequence,
    algorithm="ieho",
    population_size: int = DEFAULT_POPULATION_SIZE,
    num_generations: int = DEFAULT_NUM_GENERATIONS,
    seed: int | Sequence[int] = 0,
    key: jax.Array | None = None,
    **hyperparams,
) -> OptimizeResult:
    """Minimise ``fitness_fn`` over a box with one jitted scan over generations.

    Args:
      fitness_fn: ``(P, D) -> (P,)``, jax-traceable; NaN/inf fitness is treated as +inf.
      bounds: ``(lower, upper)``, each of shape ``(D,)``, finite, ``lower < upper``.
      algorithm: "ieho" (default), "eho", "pso", "gwo", the reference optimisers "cmaes",
        "de", "random", a registered name or a strategy
        factory ``(population_size, num_dims, *, num_generations, ...) -> Strategy``; or a
        gradient optimiser: an optax
        name ("adam", "sgd", "adamw", ...) or an ``optax.GradientTransformation``, which needs
        a DIFFERENTIABLE ``fitness_fn`` (see ``ieho_jax.gradient.minimize_gradient``:
        population_size = number of starts, num_generations = gradient steps,
        hyper-parameters learning_rate, space ("log"/"linear"), grad_cost).
      population_size: P (Table 3: 400).
      num_generations: G (Table 3: 60); the run evaluates exactly ``P * G`` candidates.
      seed: an int, or a sequence of ints to run one independent run per seed in the same
        compiled call (``vmap`` over keys; results get a leading axis ``S``).
      key: optional PRNG key(s) used instead of ``seed``: a typed key ``()`` / raw ``(2,)``
        for one run, ``(S,)`` / ``(S, 2)`` for S runs.
      **hyperparams: numeric hyper-parameters of the algorithm (IEHO: gamma, beta, r0;
        EHO: alpha, beta; PSO: w, c1, c2, vmax_fraction; DE: F, CR; CMA-ES: sigma0,
        bound_penalty; GWO and random: none) — traced, so new values do
        not recompile — and static options of its factory (e.g. ``num_clans``, ``elitism``,
        ``clan_layout``, ``center_mode``, ``r0_mode``, ``alpha_schedule``, ``plus_one``,
        ``preset="wang"`` for EHO).

    Returns:
      ``OptimizeResult(best_solution, best_fitness, history, num_evaluations, state)``.
      Compiled runs are cached per (fitness_fn, algorithm, sizes, static options).
    """
    if not callable(fitness_fn):
        raise TypeError(f"fitness_fn must be callable, got {type(fitness_fn).__name__}")
    if gradient.is_gradient_algorithm(algorithm):
        return gradient.minimize_gradient(fitness_fn, bounds, algorithm, population_size,
                                          num_generations, seed, key, **hyperparams)
    lower, upper = check_box(bounds)
    num_dims = lower.shape[0]
    name, strategy, params, _ = build_strategy(algorithm, population_size, num_dims,
                                               num_generations, hyperparams)
    option_names = [k for k in static_option_names(algorithm) if k != "num_generations"]
    static = {k: v for k, v in hyperparams.items() if k in option_names}
    keys, batched = resolve_keys(seed, key)
    args = (fitness_fn, get_factory(algorithm), strategy.population_size, num_dims,
            strategy.num_generations)
    static_key = tuple(sorted(static.items()))
    try:
        run = _cached_run(*args, static_key, batched)
    except TypeError:  # unhashable fitness_fn or option values: build without the cache
        run = make_run(fitness_fn, strategy, batched=batched)
    carry = run.init(keys, lower, upper, params)
    carry, history = run.run_chunk(carry, params, num_generations)
    state = carry.state
    return OptimizeResult(
        best_solution=state.best_solution,
        best_fitness=state.best_fitness,
        history=history,
        num_evaluations=state.generation * strategy.population_size,
        state=state,
    )
