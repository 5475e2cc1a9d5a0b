"""Gradient tuning with optax through the differentiable rollout, and an IEHO + gradient hybrid.

* :func:`make_gradient_run` — projected multi-start gradient descent behind the same run
  protocol as the metaheuristics (:class:`~ieho_jax.optimizers.run.Run`: ``init`` /
  ``run_chunk``), one jitted ``lax.scan`` over steps. ``S`` starting points
  (``population_size``) move independently: the optax
  transformation is ``vmap``-ed over starts, so even non-elementwise optimisers never couple
  them. The search runs in a log-scaled latent space per gain,

      z = log(x - lower + delta),  delta = DELTA_FRACTION * (upper - lower),

  so a step moves small gains (k2 near 0) by small amounts and large ones by large amounts;
  after every update ``z`` is clipped to ``[log delta, log(upper - lower + delta)]``, which is
  exactly the box in ``x`` (``space="linear"`` searches ``x`` itself, clipped to the box).
* :func:`minimize_gradient` — the ``minimize`` API for a differentiable ``fitness_fn``
  ``(P, D) -> (P,)`` (``optimizers.minimize`` dispatches here for optax names).
* ``tune(algorithm="adam" | "<optax name>" | "ieho+adam")`` (:mod:`ieho_jax.tuning`) drives
  these runs with the gradient of the SMOOTH surrogate of the controller law (width
  ``smooth_eps``), then re-scores the final candidates with the EXACT model;
  :mod:`ieho_jax.optimizers.hybrid` composes an IEHO run and a gradient run.

Costs are counted in forward-equivalents: one forward+backward pass of the rollout costs
``GRAD_COST`` forward rollouts (measured by ``benchmarks/gradient_tuning.py`` as
time(value_and_grad) / time(exact forward) on the same batch. On a shared 2-core CPU, T = 20 s:
12-28 at 16 starts and about 12 at 128 (8 against the smooth forward, itself 1.4x the exact
one): reverse mode through the 4000-step scan is far less fused than the forward. ``G`` steps
from ``S`` starts therefore cost ``GRAD_COST * S * G`` evaluations; the final exact
re-evaluation of the ``S`` per-start bests costs ``S`` more.

With measurement noise (``objective="realistic"``) each step draws a new noise sequence, the
same for every start (common random numbers, like the metaheuristics), so the gradient is a
stochastic gradient of one noise realisation; Adam's moment averaging smooths it. The exact
re-scoring uses one fixed key for every candidate.

Nothing here prints, reads or writes files.
"""

from __future__ import annotations

import functools
import inspect
from typing import Any, Callable, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import optax

from ieho_jax.optimizers.base import check_bounds, check_box, sanitize_fitness
from ieho_jax.optimizers.registry import OPTIMIZERS
from ieho_jax.optimizers.run import (
    OptimizeResult,
    Run,
    RunCarry,
    as_typed_key,
    check_data,
    resolve_keys,
)
from ieho_jax.util.checks import check_int, check_real, float_dtype
from ieho_jax.util.errors import ParameterError

GRAD_COST = 15.0  # forward-equivalents of one value_and_grad of the rollout (CPU, see below)
DELTA_FRACTION = 1e-3  # log-space offset as a fraction of the box width
DEFAULT_LEARNING_RATE = 0.05  # in latent units (log-gain for space="log")
HYBRID_PREFIX = "ieho+"
CLI_CHOICES = ("adam", "adamw", "sgd", "ieho+adam")  # accepted by ``ieho-jax tune --algorithm``
SPACES = ("log", "linear")


# ----------------------------------------------------------------------------------------
# Optimiser look-up


def _optax_names() -> list[str]:
    """Public optax factories that take a ``learning_rate`` (adam, sgd, adamw, ...)."""
    names = []
    for n in dir(optax):
        f = getattr(optax, n)
        if n.startswith("_") or not inspect.isfunction(f):
            continue
        try:
            params = inspect.signature(f).parameters
        except (TypeError, ValueError):  # pragma: no cover
            continue
        if "learning_rate" in params:
            names.append(n)
    return sorted(names)


def is_gradient_algorithm(algorithm) -> bool:
    """True for an ``optax.GradientTransformation``, an optax optimiser name or "ieho+<name>"."""
    if isinstance(algorithm, optax.GradientTransformation):
        return True
    if not isinstance(algorithm, str):
        return False
    name = algorithm.lower()
    if name.startswith(HYBRID_PREFIX):
        return True
    return name not in OPTIMIZERS and name in _optax_names()


def split_algorithm(algorithm) -> tuple[bool, Any]:
    """``(hybrid, optax name or transformation)``; ValueError for unknown names."""
    if isinstance(algorithm, optax.GradientTransformation):
        return False, algorithm
    if not isinstance(algorithm, str):
        raise TypeError(f"algorithm must be a string or an optax.GradientTransformation, "
                        f"got {type(algorithm).__name__}")
    name = algorithm.lower()
    hybrid = name.startswith(HYBRID_PREFIX)
    if hybrid:
        name = name[len(HYBRID_PREFIX):]
    if name not in _optax_names():
        raise ValueError(
            f"unknown gradient optimiser {name!r}: use an optax optimiser that takes a "
            f"learning_rate (e.g. adam, sgd, adamw, ...), 'ieho+<that name>' for the hybrid, "
            f"or an optax.GradientTransformation"
        )
    return hybrid, name


def resolve_optimizer(optimizer, learning_rate: float = DEFAULT_LEARNING_RATE):
    """An ``optax.GradientTransformation`` from a name (``optax.<name>(learning_rate)``) or one.

    Built once per (name, learning rate): the same transformation object selects the same
    compiled run, so repeated ``tune("adam", ...)`` calls do not compile again."""
    if isinstance(optimizer, optax.GradientTransformation):
        return optimizer
    _, name = split_algorithm(optimizer)
    return _named_optimizer(name, float(learning_rate))


@functools.lru_cache(maxsize=64)
def _named_optimizer(name: str, learning_rate: float):
    return getattr(optax, name)(learning_rate)


def check_space(space: str) -> str:
    """``space`` if it is one of :data:`SPACES` (a one-line error otherwise)."""
    if space not in SPACES:
        raise ParameterError(f"{{space}} must be one of {list(SPACES)}, got {space!r}", "space")
    return space


# ----------------------------------------------------------------------------------------
# Latent (log-scaled) coordinates


def _like(v, x):
    """``v (D,)`` broadcast to ``x (..., D)`` explicitly (rank promotion may be disabled)."""
    return jnp.broadcast_to(v, jnp.shape(x))


def latent_bounds(lower, upper, space: str = "log"):
    """``(z_lower (D,), z_upper (D,))`` of the latent box."""
    if space == "linear":
        return lower, upper
    delta = DELTA_FRACTION * (upper - lower)
    return jnp.log(delta), jnp.log(upper - lower + delta)


def to_latent(x, lower, upper, space: str = "log"):
    """Gains ``(..., D)`` -> latent ``z (..., D)``."""
    if space == "linear":
        return x
    lower, delta = _like(lower, x), _like(DELTA_FRACTION * (upper - lower), x)
    return jnp.log(jnp.clip(x - lower, 0.0, None) + delta)


def from_latent(z, lower, upper, space: str = "log"):
    """Latent ``z (..., D)`` -> gains in the box ``(..., D)``."""
    lower, upper = _like(lower, z), _like(upper, z)
    if space == "linear":
        return jnp.clip(z, lower, upper)
    delta = DELTA_FRACTION * (upper - lower)
    return jnp.clip(lower + jnp.exp(z) - delta, lower, upper)


# ----------------------------------------------------------------------------------------
# The scanned run


class GradientState(NamedTuple):
    z: jax.Array  # (S, D) current latent positions of the starts
    opt_state: Any  # optax state, leading (S,) on every leaf
    start_best_solution: jax.Array  # (S, D) best-so-far position of each start
    start_best_fitness: jax.Array  # (S,) its (differentiated) fitness
    best_solution: jax.Array  # (D,) best-so-far over all starts
    best_fitness: jax.Array  # ()
    generation: jax.Array  # () int32, gradient steps taken
    lower: jax.Array  # (D,)
    upper: jax.Array  # (D,)


def value_and_grad_rows(fitness_fn: Callable, x, *args):
    """``(values (P,), grads (P, D))`` of a row-wise fitness ``(P, D) -> (P,)`` (one VJP).

    Non-finite values become +inf and non-finite gradients 0 (a diverged start stays put).
    """
    values, pullback = jax.vjp(lambda x: fitness_fn(x, *args), x)
    (grads,) = pullback(jnp.ones_like(values))
    return sanitize_fitness(values), jnp.where(jnp.isfinite(grads), grads, 0.0)


def make_gradient_run(fitness_fn: Callable, tx: optax.GradientTransformation, num_starts: int,
                      *, space: str = "log", batched: bool = False,
                      fitness_takes_key: bool = False, fitness_takes_data: bool = False) -> Run:
    """Jitted projected multi-start gradient descent of ``fitness_fn`` (the run protocol).

    Args:
      fitness_fn: differentiable ``(S, D) -> (S,)``, row-wise independent; called
        ``fitness_fn([key,] x[, data])``.
      tx: the optax transformation, applied per start (``vmap``).
      num_starts: S (static).
      space: "log" (default) or "linear" latent coordinates.
      batched: leading seed axis on keys and carries, as in ``make_run``.

    Returns ``Run(init, run_chunk, strategy=None)``: ``init(key, lower, upper, params=(),
    starts=None)`` (starts (S, D) given, or uniform in the box from the key) and
    ``run_chunk(carry, params, num_steps[, data])``, one ``lax.scan`` of ``num_steps``
    (static) steps, each one value_and_grad of the whole batch, returning the best-so-far
    (differentiated) fitness after each step. ``params`` is unused (the learning rate is
    closed over in ``tx``).
    """
    check_space(space)
    s = check_int("num_starts", num_starts, 1)

    def f(key, x, data):
        args = (key, x) if fitness_takes_key else (x,)
        return fitness_fn(*args, data) if fitness_takes_data else fitness_fn(*args)

    def init(key, lower, upper, params, starts):
        del params
        k_init, k_run = jax.random.split(key)
        if starts is None:
            u = jax.random.uniform(k_init, (s, lower.shape[0]), lower.dtype)
            starts = lower[None] + (upper - lower)[None] * u  # uniform, like the metaheuristics
        z = to_latent(starts, lower, upper, space)
        state = GradientState(
            z=z,
            opt_state=jax.vmap(tx.init)(z),
            start_best_solution=starts,
            start_best_fitness=jnp.full((s,), jnp.inf, lower.dtype),
            best_solution=starts[0],
            best_fitness=jnp.asarray(jnp.inf, lower.dtype),
            generation=jnp.asarray(0, jnp.int32),
            lower=lower,
            upper=upper,
        )
        return RunCarry(key=k_run, state=state)

    def step(data, carry, _):
        key, st = carry
        key, k_fit = jax.random.split(key)
        z_lo, z_hi = latent_bounds(st.lower, st.upper, space)
        x = from_latent(st.z, st.lower, st.upper, space)

        def fz(z):
            return f(k_fit, from_latent(z, st.lower, st.upper, space), data)

        values, grads = value_and_grad_rows(fz, st.z)
        better = values < st.start_best_fitness
        sb_x = jnp.where(better[:, None], x, st.start_best_solution)
        sb_f = jnp.where(better, values, st.start_best_fitness)
        i = jnp.argmin(sb_f)
        improved = sb_f[i] < st.best_fitness
        updates, opt_state = jax.vmap(tx.update)(grads, st.opt_state, st.z)
        z = optax.apply_updates(st.z, updates)
        z = jnp.clip(z, _like(z_lo, z), _like(z_hi, z))  # the projection onto the box
        st = st._replace(
            z=z, opt_state=opt_state, start_best_solution=sb_x, start_best_fitness=sb_f,
            best_solution=jnp.where(improved, sb_x[i], st.best_solution),
            best_fitness=jnp.where(improved, sb_f[i], st.best_fitness),
            generation=st.generation + 1,
        )
        return RunCarry(key=key, state=st), st.best_fitness

    def run_chunk(carry, params, data, num_steps: int):
        del params
        return jax.lax.scan(lambda c, _: step(data, c, _), carry, None, length=num_steps)

    if batched:
        init_fn = jax.vmap(init, in_axes=(0, None, None, None, None))
        chunk_fn = jax.vmap(run_chunk, in_axes=(0, None, None, None))
    else:
        init_fn, chunk_fn = init, run_chunk
    init_jit = jax.jit(init_fn)
    chunk_jit = jax.jit(chunk_fn, static_argnums=3)

    def init_checked(key, lower, upper, params=(), starts=None) -> RunCarry:
        lower, upper = check_bounds(lower, upper)
        if starts is not None and jnp.shape(starts) != (s, lower.shape[0]):
            raise ValueError(f"starts must be shaped ({s}, {lower.shape[0]}), got "
                             f"{jnp.shape(starts)}")
        return init_jit(as_typed_key(key, batched), lower, upper, params, starts)

    def run_chunk_checked(carry, params, num_steps: int, data=None):
        num_steps = check_int("num_steps", num_steps, 1)
        check_data(fitness_takes_data, data)
        return chunk_jit(carry, params, data, num_steps)

    return Run(init=init_checked, run_chunk=run_chunk_checked, strategy=None)


# ----------------------------------------------------------------------------------------
# minimize API


def minimize_gradient(
    fitness_fn: Callable,
    bounds: Sequence,
    algorithm="adam",
    population_size: int = 16,
    num_generations: int = 100,
    seed: int | Sequence[int] = 0,
    key=None,
    *,
    learning_rate: float = DEFAULT_LEARNING_RATE,
    space: str = "log",
    grad_cost: float = 1.0,
    **unknown,
):
    """Projected multi-start gradient descent with an optax optimiser (``minimize`` backend).

    ``fitness_fn`` must be differentiable (``jax.vjp``-able) and row-wise: ``(P, D) -> (P,)``.
    ``population_size`` is the number of starts, ``num_generations`` the number of steps.
    ``num_evaluations`` counts ``grad_cost * P * G`` forward-equivalents (``grad_cost`` 1 by
    default for cheap analytic functions; pass ``GRAD_COST`` for the rollout).
    Returns ``OptimizeResult``; ``state`` is a :class:`GradientState`.
    """
    hybrid, _ = split_algorithm(algorithm)
    if hybrid:
        raise ValueError("minimize does not run the ieho+<optax> hybrid; use tune() for it")
    if unknown:
        raise ValueError(f"unknown hyper-parameter(s) {sorted(unknown)} for gradient optimiser "
                         f"{algorithm!r}; valid: learning_rate, space, grad_cost")
    population_size = check_int("population_size", population_size, 1)
    num_generations = check_int("num_generations", num_generations, 1)
    lower, upper = check_box(bounds)
    learning_rate = check_real("learning_rate", learning_rate, positive=True)
    grad_cost = check_real("grad_cost", grad_cost, positive=True)
    tx = resolve_optimizer(algorithm, learning_rate)
    keys, batched = resolve_keys(seed, key)
    gr = make_gradient_run(fitness_fn, tx, population_size, space=check_space(space),
                           batched=batched)
    carry, history = gr.run_chunk(gr.init(keys, lower, upper), (), num_generations)
    st = carry.state
    n = jnp.round(grad_cost * population_size * st.generation.astype(float_dtype()))
    return OptimizeResult(best_solution=st.best_solution, best_fitness=st.best_fitness,
                          history=history, num_evaluations=n.astype(jnp.int32), state=st)
