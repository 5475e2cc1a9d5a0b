"""``minimize``: any batched fitness, any registered optimiser, one jitted scan over generations."""

from __future__ import annotations

import functools
from typing import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from ieho_jax.util.errors import ParameterError, ParameterTypeError

from . import gradient, restart
from .base import DEFAULT_NUM_GENERATIONS, DEFAULT_POPULATION_SIZE, check_box
from .registry import build_strategy, get_factory, static_option_names
from .run import OptimizeResult, make_run, resolve_keys


@functools.lru_cache(maxsize=64)
def _cached_run(fitness_fn, factory, population_size, num_dims, num_generations, static, batched):
    strategy = factory(population_size, num_dims, num_generations=num_generations, **dict(static))
    return make_run(fitness_fn, strategy, batched=batched)


def check_scale(scale, lower, upper) -> tuple[bool, ...]:
    """``scale`` ("linear", "log" or one of them per dimension) as a per-dimension tuple of
    "is log", after checking that every log dimension has ``lower > 0``."""
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    d = lower.shape[0]
    words = (scale,) * d if isinstance(scale, str) else scale
    try:
        words = tuple(words)
    except TypeError:
        raise ParameterTypeError(f"{{scale}} must be 'linear', 'log' or a sequence of them per "
                                 f"dimension, got {scale!r}", "scale") from None
    if len(words) != d:
        raise ParameterError(f"{{scale}} needs one entry per dimension ({d}), got {len(words)}",
                             "scale")
    out = []
    for i, word in enumerate(words):
        if not isinstance(word, str) or word.lower() not in ("linear", "log"):
            raise ParameterError(f"{{scale}} of dimension {i} must be 'linear' or 'log', got "
                                 f"{word!r}", "scale")
        log = word.lower() == "log"
        if log and not lower[i] > 0:
            raise ParameterError(f"{{scale}} of dimension {i} is 'log', which needs a lower "
                                 f"bound > 0, got ({lower[i]:g}, {upper[i]:g})", "scale",
                                 "bounds")
        out.append(log)
    return tuple(out)


def _to_natural(x, mask: tuple):
    m = np.broadcast_to(np.asarray(mask), jnp.shape(x))
    return jnp.where(m, jnp.power(10.0, jnp.where(m, x, 0.0)), x)


@functools.lru_cache(maxsize=64)
def _in_search(fitness_fn, mask: tuple) -> Callable:
    """``fitness_fn`` of points in search coordinates (one wrapper per (function, scales), so
    the compiled runs stay cached)."""

    def fitness(x):
        return fitness_fn(_to_natural(x, mask))

    return fitness


def minimize(
    fitness_fn: Callable,
    bounds: Sequence,
    algorithm="ieho",
    population_size: int | None = None,
    num_generations: int | None = None,
    seed: int | Sequence[int] = 0,
    key: jax.Array | None = None,
    *,
    scale="linear",
    max_evaluations: int | None = None,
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
      population_size: P (Table 3: 400; the default). For "ipop-cmaes" / "bipop-cmaes" the
        first run's λ0 (default ``4 + ⌊3 ln D⌋``).
      num_generations: G (Table 3: 60; the default); the run evaluates exactly ``P * G``
        candidates. Not for the restart algorithms (they take ``max_evaluations``).
      max_evaluations: the evaluation budget. Required by the restart CMA-ES variants
        "ipop-cmaes" and "bipop-cmaes" (the total over all restarts; docs/model.md#restart_cma_es;
        the result is a :class:`~ieho_jax.optimizers.restart.RestartResult` with the
        per-evaluation history and the restart log). For a fixed-population algorithm it means
        ``G = max_evaluations // P`` generations (give it or ``num_generations``, not both).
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
      scale: the search scale, "linear" (default: the box itself), "log" (every dimension:
        the optimiser searches log10 of the box, uniform over decades; every lower bound
        must be > 0) or a sequence with one of them per dimension. ``fitness_fn`` still
        sees natural values; docs/model.md#search_scale.

    Returns:
      ``OptimizeResult(best_solution, best_fitness, history, num_evaluations, state)``;
      ``best_solution`` in natural units (with a log scale: 10**x of the optimiser's point,
      clipped into the box), ``state`` in the optimiser's (search) coordinates.
      Compiled runs are cached per (fitness_fn, algorithm, sizes, static options, scale).
    """
    if not callable(fitness_fn):
        raise TypeError(f"fitness_fn must be callable, got {type(fitness_fn).__name__}")
    population_size, num_generations = resolve_budget(
        algorithm, population_size, num_generations, max_evaluations)
    if restart.is_restart_algorithm(algorithm):
        hyperparams = dict(hyperparams, max_evaluations=max_evaluations)
    lower, upper = check_box(bounds)
    mask = check_scale(scale, lower, upper)
    if any(mask):
        natural_box = (lower, upper)
        m = np.asarray(mask)
        lower, upper = (jnp.where(m, jnp.log10(jnp.where(m, b, 1.0)), b) for b in natural_box)
        try:
            fitness_fn = _in_search(fitness_fn, mask)
        except TypeError:  # an unhashable fitness_fn: an uncached wrapper
            fitness_fn = _in_search.__wrapped__(fitness_fn, mask)
        result = _minimize(fitness_fn, (lower, upper), algorithm, population_size,
                           num_generations, seed, key, hyperparams)
        best = _to_natural(result.best_solution, mask)
        best = jnp.clip(best, *(jnp.broadcast_to(b, best.shape) for b in natural_box))
        return result._replace(best_solution=best)
    return _minimize(fitness_fn, (lower, upper), algorithm, population_size, num_generations,
                     seed, key, hyperparams)


def resolve_budget(algorithm, population_size, num_generations, max_evaluations):
    """(population_size, num_generations) of a ``minimize`` call, checked: a restart algorithm
    takes ``max_evaluations`` (not ``num_generations``); a fixed-population one takes either,
    ``max_evaluations`` meaning ``G = max_evaluations // P``."""
    if restart.is_restart_algorithm(algorithm):
        restart.check_restart_budget(algorithm, num_generations, max_evaluations)
        return population_size, None
    if population_size is None:
        population_size = DEFAULT_POPULATION_SIZE
    if max_evaluations is None:
        return population_size, (DEFAULT_NUM_GENERATIONS if num_generations is None
                                 else num_generations)
    if num_generations is not None:
        raise ParameterError("give {max_evaluations} or {num_generations}, not both",
                             "max_evaluations", "num_generations")
    from ieho_jax.util.checks import check_int

    max_evaluations = check_int("max_evaluations", max_evaluations, 1)
    population_size = check_int("population_size", population_size, 2)
    return population_size, restart.generations_of_budget(population_size, max_evaluations)


def _minimize(fitness_fn, bounds, algorithm, population_size, num_generations, seed, key,
              hyperparams) -> OptimizeResult:
    if restart.is_restart_algorithm(algorithm):
        return restart.minimize_restart(fitness_fn, bounds, algorithm, population_size, seed,
                                        key, hyperparams)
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
