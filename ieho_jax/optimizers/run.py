"""The run protocol: a whole optimisation run as one jitted ``lax.scan`` over generations.

``make_run`` builds a :class:`Run` (``init`` / ``run_chunk``; chunked runs for progress bars,
bitwise equal to one scan) from a fitness function and a ``Strategy``; the gradient runner
(:func:`ieho_jax.optimizers.gradient.make_gradient_run`) builds a Run with the same protocol,
so the tuning engine drives both the same way.

One scanned generation: ``key -> (key, k_ask, k_fitness)``; ``ask(k_ask)``; evaluate the whole
population in one batched call; ``tell``; record the best-so-far fitness. See
``ieho_jax.optimizers.base`` for the generation/evaluation convention (``G`` generations cost
exactly ``P * G`` evaluations for every algorithm).
"""

from __future__ import annotations

import functools
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp

from ieho_jax.util.checks import SEED_RULE, check_int, check_seed, is_integer_scalar
from ieho_jax.util.errors import ParameterError, ParameterTypeError

from .base import (
    Strategy,
    check_bounds,
    check_strategy,
    with_invariants,
)


class RunCarry(NamedTuple):
    key: jax.Array  # () typed PRNG key for the remaining generations ((S,) when batched)
    state: Any  # the strategy's state (leading (S,) on every leaf when batched)


class Run(NamedTuple):
    """Jitted pieces of a run; ``run_chunk`` called repeatedly equals one long scan bitwise.

    ``init(key, lower (D,), upper (D,), params[, starts]) -> RunCarry`` and
    ``run_chunk(carry, params, num_steps[, data]) -> (carry, best-so-far (num_steps,))``; the
    carry's ``state`` has at least ``best_solution``, ``best_fitness`` and ``generation``.
    ``starts`` (gradient runs only) are given starting points ``(P, D)``.
    """

    init: Callable[..., RunCarry]
    run_chunk: Callable[..., tuple]
    strategy: Any  # the Strategy (None for gradient runs)


class OptimizeResult(NamedTuple):
    best_solution: jax.Array  # (D,) best position found ((S, D) for S seeds)
    best_fitness: jax.Array  # () its fitness, +inf if nothing finite was evaluated ((S,))
    history: jax.Array  # (G,) best-so-far fitness after each generation ((S, G))
    num_evaluations: jax.Array  # () int32, exactly population_size * num_generations ((S,))
    state: Any  # the final strategy state (leading (S,) when batched)


def make_run(
    fitness_fn: Callable,
    strategy: Strategy,
    *,
    batched: bool = False,
    fitness_takes_key: bool = False,
    fitness_takes_data: bool = False,
) -> Run:
    """Build jitted ``init`` and ``run_chunk`` for ``fitness_fn`` and ``strategy``.

    Args:
      fitness_fn: ``(P, D) -> (P,)`` to minimise, jax-traceable; with ``fitness_takes_key``
        it is called ``fitness_fn(key, population)`` with a fresh key each generation (the same
        key for every candidate: common random numbers).
      strategy: from ``get_optimizer`` or a factory; checked (:func:`check_strategy`) and
        run with the rules every strategy obeys applied (:func:`with_invariants`).
      batched: if True, ``init`` takes keys of shape ``(S,)`` (typed) and everything carries a
        leading seed axis ``S``; params (and data) are shared by all seeds.
      fitness_takes_data: if True, ``run_chunk`` takes a fourth argument ``data`` (any pytree
        of arrays, traced: new values never recompile) and the fitness is called
        ``fitness_fn(population, data)`` (``fitness_fn(key, population, data)`` with a key).

    Returns:
      ``Run(init, run_chunk, strategy)``:
      ``init(key, lower, upper, params) -> RunCarry`` splits ``key`` into the key of
      ``strategy.init`` and the key of the generations;
      ``run_chunk(carry, params, num_steps[, data])`` runs ``num_steps`` (static) generations and
      returns the new carry and the best-so-far fitness after each of them, ``(num_steps,)``
      (``(S, num_steps)``). Changing params values
      never recompiles; each new ``num_steps`` compiles once.
    """
    if not callable(fitness_fn):
        raise TypeError(f"fitness_fn must be callable, got {type(fitness_fn).__name__}")
    if not strategy.invariants:  # (get_optimizer's strategies are checked already)
        strategy = with_invariants(check_strategy(strategy))
    p = strategy.population_size

    def init(key, lower, upper, params) -> RunCarry:
        k_init, k_run = jax.random.split(key)
        return RunCarry(key=k_run, state=strategy.init(k_init, lower, upper, params))

    def evaluate(key, population, data):
        args = (key, population) if fitness_takes_key else (population,)
        fitness = fitness_fn(*args, data) if fitness_takes_data else fitness_fn(*args)
        if jnp.shape(fitness) != (p,):
            raise ValueError(
                f"fitness_fn must map a ({p}, {strategy.num_dims}) population to shape ({p},), "
                f"got shape {jnp.shape(fitness)}"
            )
        return fitness

    def generation(params, data, carry: RunCarry, _):
        key, k_ask, k_fitness = jax.random.split(carry.key, 3)
        population, state = strategy.ask(k_ask, carry.state, params)
        fitness = evaluate(k_fitness, population, data)
        state = strategy.tell(population, fitness, state, params)
        return RunCarry(key=key, state=state), state.best_fitness

    def run_chunk(carry: RunCarry, params, data, num_steps: int):
        step = functools.partial(generation, params, data)
        return jax.lax.scan(step, carry, None, length=num_steps)

    if batched:
        init_fn = jax.vmap(init, in_axes=(0, None, None, None))
        chunk_fn = jax.vmap(run_chunk, in_axes=(0, None, None, None))
    else:
        init_fn, chunk_fn = init, run_chunk
    init_jit = jax.jit(init_fn)
    chunk_jit = jax.jit(chunk_fn, static_argnums=3)

    def init_checked(key, lower, upper, params, starts=None) -> RunCarry:
        if starts is not None:
            raise ValueError(f"{strategy.name} draws its own initial population: starts "
                             "apply to gradient runs only")
        lower, upper = check_bounds(lower, upper, strategy.num_dims)
        return init_jit(as_typed_key(key, batched), lower, upper, params)

    def run_chunk_checked(carry: RunCarry, params, num_steps: int, data=None):
        num_steps = check_int("num_steps", num_steps, 1)
        check_data(fitness_takes_data, data)
        return chunk_jit(carry, params, data, num_steps)

    return Run(init=init_checked, run_chunk=run_chunk_checked, strategy=strategy)


def check_data(fitness_takes_data: bool, data) -> None:
    """``data`` is given exactly when the run was built with ``fitness_takes_data``."""
    if fitness_takes_data and data is None:
        raise ValueError("this run was built with fitness_takes_data=True: pass data")
    if not fitness_takes_data and data is not None:
        raise ValueError("data given but the run was built with fitness_takes_data=False")


def as_typed_key(key, batched: bool):
    """Accept typed keys (``()`` / ``(S,)``) or raw uint32 keys (``(2,)`` / ``(S, 2)``)."""
    if isinstance(key, jax.core.Tracer):
        return key
    key = jnp.asarray(key) if not hasattr(key, "dtype") else key
    if not jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        if key.dtype != jnp.uint32 or key.ndim < 1 or key.shape[-1] != 2:
            raise TypeError(
                f"key must be a jax.random.key or raw uint32 key(s) of shape (2,) / (S, 2), "
                f"got dtype {key.dtype} shape {key.shape}"
            )
        key = jax.random.wrap_key_data(key)
    want = 1 if batched else 0
    if key.ndim != want:
        raise ValueError(
            f"expected {'a batch of keys (S,)' if batched else 'a single key'}, "
            f"got key array of shape {key.shape}"
        )
    return key


def resolve_keys(seed, key):
    """``(keys, batched)`` from ``key`` (takes precedence) or ``seed`` (int or ints)."""
    if key is not None:
        if is_integer_scalar(key):  # an int key is a seed: the same rule
            return jax.random.key(check_seed(key, "key")), False
        if isinstance(key, (str, bytes, bool, float, complex)):
            raise TypeError(f"key must be a jax.random.key, raw uint32 key(s) or {SEED_RULE}, "
                            f"got {key!r}")
        try:
            k = key if hasattr(key, "dtype") else jnp.asarray(key)
        except (TypeError, ValueError, OverflowError):
            raise TypeError(f"key must be a jax.random.key, raw uint32 key(s) or {SEED_RULE}, "
                            f"got {type(key).__name__} {key!r}"[:200]) from None
        if jnp.issubdtype(k.dtype, jax.dtypes.prng_key):
            batched = k.ndim == 1
        else:
            batched = jnp.ndim(k) == 2
        return as_typed_key(k, batched), batched
    if isinstance(seed, (str, bytes)) or seed is None:
        raise ParameterTypeError(f"{{seed}} must be {SEED_RULE} or a sequence of them, got "
                                 f"{seed!r}", "seed")
    if is_integer_scalar(seed):
        return jax.random.key(check_seed(seed)), False
    try:
        seeds = list(seed)
    except TypeError:
        raise ParameterTypeError(f"{{seed}} must be {SEED_RULE} or a sequence of them, got "
                                 f"{type(seed).__name__} {seed!r}", "seed") from None
    if not seeds:
        raise ParameterError(f"{{seed}} must be {SEED_RULE} or a non-empty sequence of them, "
                             "got an empty one", "seed")
    seeds = [check_seed(s, "every seed") for s in seeds]
    return jnp.stack([jax.random.key(s) for s in seeds]), True
