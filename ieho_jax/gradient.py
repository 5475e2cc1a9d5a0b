"""Gradient tuning with optax through the differentiable rollout, and an IEHO + gradient hybrid.

* :func:`make_gradient_run` — projected multi-start gradient descent, one jitted ``lax.scan``
  over steps. ``S`` starting points (``population_size``) move independently: the optax
  transformation is ``vmap``-ed over starts, so even non-elementwise optimisers never couple
  them. The search runs in a log-scaled latent space per gain,

      z = log(x - lower + delta),  delta = DELTA_FRACTION * (upper - lower),

  so a step moves small gains (k2 near 0) by small amounts and large ones by large amounts;
  after every update ``z`` is clipped to ``[log delta, log(upper - lower + delta)]``, which is
  exactly the box in ``x`` (``space="linear"`` searches ``x`` itself, clipped to the box).
* :func:`minimize_gradient` — the ``minimize`` API for a differentiable ``fitness_fn``
  ``(P, D) -> (P,)`` (``optimizers.minimize`` dispatches here for optax names).
* :func:`tune_gradient` — ``tune(algorithm="adam" | "<optax name>" | "ieho+adam")``: the
  gradient is taken through the SMOOTH surrogate of the STSM law (``rollout(..., smooth=True)``,
  width ``smooth_eps``); the final candidates are re-scored with the EXACT model and the
  reported ``best_fitness`` is the exact fitness of ``best_gains`` at the tuning dt.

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

import inspect
import math
import time
from typing import Any, Callable, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np
import optax

from ieho_jax.optimizers.base import check_bounds, check_int, float_dtype, sanitize_fitness

GRAD_COST = 15.0  # forward-equivalents of one value_and_grad of the rollout (CPU, see below)
DELTA_FRACTION = 1e-3  # log-space offset as a fraction of the box width
DEFAULT_LEARNING_RATE = 0.05  # in latent units (log-gain for space="log")
DEFAULT_SMOOTH_EPS = 1e-2
HYBRID_PREFIX = "ieho+"
CLI_CHOICES = ("adam", "adamw", "sgd", "ieho+adam")  # accepted by ``ieho-jax tune --algorithm``
SPACES = ("log", "linear")
GRADIENT_OPTIONS = ("learning_rate", "space", "smooth_eps", "hybrid_fraction", "refine_top_k",
                    "grad_cost")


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
    from ieho_jax.optimizers.registry import OPTIMIZERS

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
    """An ``optax.GradientTransformation`` from a name (``optax.<name>(learning_rate)``) or one."""
    if isinstance(optimizer, optax.GradientTransformation):
        return optimizer
    _, name = split_algorithm(optimizer)
    return getattr(optax, name)(learning_rate)


def _check_space(space: str) -> str:
    if space not in SPACES:
        raise ValueError(f"space must be one of {list(SPACES)}, got {space!r}")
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


class GradientRun(NamedTuple):
    init: Callable  # (key, lower, upper[, starts (S, D)]) -> (key, GradientState)
    run: Callable  # (key, state, data, num_steps) -> ((key, state), history (num_steps,))


def value_and_grad_rows(fitness_fn: Callable, x, *args):
    """``(values (P,), grads (P, D))`` of a row-wise fitness ``(P, D) -> (P,)`` (one VJP).

    Non-finite values become +inf and non-finite gradients 0 (a diverged start stays put).
    """
    values, pullback = jax.vjp(lambda x: fitness_fn(x, *args), x)
    (grads,) = pullback(jnp.ones_like(values))
    return sanitize_fitness(values), jnp.where(jnp.isfinite(grads), grads, 0.0)


def make_gradient_run(fitness_fn: Callable, tx: optax.GradientTransformation, num_starts: int,
                      *, space: str = "log", fitness_takes_key: bool = False,
                      fitness_takes_data: bool = False) -> GradientRun:
    """Jitted projected multi-start gradient descent of ``fitness_fn``.

    Args:
      fitness_fn: differentiable ``(S, D) -> (S,)``, row-wise independent; called
        ``fitness_fn([key,] x[, data])``.
      tx: the optax transformation, applied per start (``vmap``).
      num_starts: S (static).
      space: "log" (default) or "linear" latent coordinates.

    Returns ``GradientRun(init, run)``; ``run`` is one ``lax.scan`` of ``num_steps`` (static)
    steps, each one value_and_grad of the whole batch, and returns the best-so-far fitness
    after each step.
    """
    _check_space(space)
    s = check_int("num_starts", num_starts, 1)

    def f(key, x, data):
        args = (key, x) if fitness_takes_key else (x,)
        return fitness_fn(*args, data) if fitness_takes_data else fitness_fn(*args)

    def init(key, lower, upper, starts=None):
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
        return k_run, state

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
        return (key, st), st.best_fitness

    def run(key, state, data, num_steps: int):
        return jax.lax.scan(lambda c, _: step(data, c, _), (key, state), None, length=num_steps)

    return GradientRun(init=init, run=run)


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
    from ieho_jax.optimizers.minimize import OptimizeResult, _resolve_keys

    hybrid, _ = split_algorithm(algorithm)
    if hybrid:
        raise ValueError("minimize does not run the ieho+<optax> hybrid; use tune() for it")
    if unknown:
        raise ValueError(f"unknown hyper-parameter(s) {sorted(unknown)} for gradient optimiser "
                         f"{algorithm!r}; valid: learning_rate, space, grad_cost")
    population_size = check_int("population_size", population_size, 1)
    num_generations = check_int("num_generations", num_generations, 1)
    try:
        lower, upper = bounds
    except (TypeError, ValueError):
        raise ValueError("bounds must be a pair (lower, upper) of arrays of shape (D,)") from None
    lower, upper = check_bounds(lower, upper)
    tx = resolve_optimizer(algorithm, learning_rate)
    gr = make_gradient_run(fitness_fn, tx, population_size, space=_check_space(space))
    keys, batched = _resolve_keys(seed, key)

    def whole(k):
        k, st = gr.init(k, lower, upper)
        (_, st), history = gr.run(k, st, None, num_generations)
        return st, history

    fn = jax.jit(jax.vmap(whole) if batched else whole)
    st, history = fn(keys)
    n = jnp.round(grad_cost * population_size * st.generation.astype(float_dtype()))
    return OptimizeResult(best_solution=st.best_solution, best_fitness=st.best_fitness,
                          history=history, num_evaluations=n.astype(jnp.int32), state=st)


# ----------------------------------------------------------------------------------------
# tune backend


def _smooth_fitness(objective) -> Callable:
    """``(key, gains, params, scenario, num_steps) -> (P,)`` of the smooth surrogate."""
    from ieho_jax.objectives import single_rollout_fitness
    from ieho_jax.rollout import rollout

    try:
        takes_smooth = "smooth" in inspect.signature(objective.fitness).parameters
    except (TypeError, ValueError):  # pragma: no cover
        takes_smooth = False
    if takes_smooth:
        return lambda *a: objective.fitness(*a, smooth=True)
    if objective.fitness is single_rollout_fitness:
        return lambda key, g, p, sc, n: rollout(g, p, sc, n, key, smooth=True)[0].fitness
    raise ValueError(f"objective {objective.name!r} has no smooth surrogate for gradient "
                     "tuning (its fitness takes no smooth=... argument)")


def _gradient_options(hp: dict, hybrid: bool) -> tuple[dict, dict]:
    """(gradient options, the rest: IEHO hyper-parameters of the hybrid)."""
    hp = dict(hp)
    hp.pop("gradient", None)  # the informational record of an earlier result's config
    opts = {
        "learning_rate": float(hp.pop("learning_rate", DEFAULT_LEARNING_RATE)),
        "space": _check_space(hp.pop("space", "log")),
        "smooth_eps": float(hp.pop("smooth_eps", DEFAULT_SMOOTH_EPS)),
        "grad_cost": float(hp.pop("grad_cost", GRAD_COST)),
    }
    if hybrid:
        opts["hybrid_fraction"] = float(hp.pop("hybrid_fraction", 0.5))
        opts["refine_top_k"] = int(hp.pop("refine_top_k", 8))
        if not 0.0 < opts["hybrid_fraction"] < 1.0:
            raise ValueError(f"hybrid_fraction must be in (0, 1), got {opts['hybrid_fraction']}")
        check_int("refine_top_k", opts["refine_top_k"], 1)
    for k in ("learning_rate", "smooth_eps", "grad_cost"):
        if not (math.isfinite(opts[k]) and opts[k] > 0):
            raise ValueError(f"{k} must be a positive finite number, got {opts[k]}")
    if not hybrid and hp:
        valid = ["learning_rate", "space", "smooth_eps", "grad_cost"]
        raise ValueError(f"gradient optimisers have no hyper-parameter {', '.join(sorted(hp))};"
                         f" theirs are {valid}")
    return opts, hp


def refine_budget(population_size: int, num_generations: int, hybrid_fraction: float,
                  refine_top_k: int, grad_cost: float) -> tuple[int, int]:
    """(IEHO generations G1, gradient steps) splitting ``P * G`` forward-equivalents."""
    g1 = min(num_generations - 1, max(1, round(hybrid_fraction * num_generations)))
    left = population_size * (num_generations - g1) - refine_top_k  # minus the exact re-score
    steps = max(1, int(left // (refine_top_k * grad_cost)))
    return g1, steps


def tune_gradient(algorithm, scenario, obj, population_size, num_generations, seed, dt, bounds,
                  eval_dt, hp, cfg, progress, t0):
    """The ``tune`` path of gradient algorithms (called by ``tuning.tune``; see the module doc).

    adam etc.: ``population_size`` starts, ``num_generations`` gradient steps; cost
    ``grad_cost * P * G + P`` forward-equivalents. ieho+adam: IEHO with ``P`` elephants for
    ``G1 = hybrid_fraction * G`` generations, then ``refine_top_k`` starts (the IEHO best and
    the best of its last population) refined with the steps the remaining ``P * (G - G1)``
    forward-equivalents buy; the IEHO best is kept unless a refined candidate is better on
    the exact fitness. History: best-so-far per IEHO generation, then per gradient step.
    """
    from ieho_jax import tuning as tu
    from ieho_jax.rollout import num_steps_for, rollout
    from ieho_jax.scenarios import get_scenario

    hybrid, opt_name = split_algorithm(algorithm)
    label = (HYBRID_PREFIX if hybrid else "") + (opt_name if isinstance(opt_name, str)
                                                 else "optax")
    population_size = check_int("population_size", population_size, 2 if hybrid else 1)
    num_generations = check_int("num_generations", num_generations, 2 if hybrid else 1)
    opts, ieho_hp = _gradient_options(hp, hybrid)
    get_scenario(scenario)
    lower, upper = tu._check_bounds(bounds)
    num_steps = num_steps_for(cfg["T"], dt)
    params = tu._params(cfg, dt, scenario)
    params = params._replace(smooth_eps=np.asarray(opts["smooth_eps"], params.dt.dtype))
    dtype = params.dt.dtype
    lo, up = jnp.asarray(lower, dtype), jnp.asarray(upper, dtype)
    tx = resolve_optimizer(opt_name, opts["learning_rate"])
    smooth = _smooth_fitness(obj)
    key = jax.random.key(seed)
    compile_s = run_s = 0.0
    history: list = []
    ieho_record: dict = {}

    if hybrid:
        g1, steps = refine_budget(population_size, num_generations, opts["hybrid_fraction"],
                                  opts["refine_top_k"], opts["grad_cost"])
        plan = tu._plan("ieho", scenario, obj, population_size, g1, dt, bounds, ieho_hp, cfg,
                        None)
        ieho_record = plan.hyper_record
        callback, close = tu._progress_callback(progress, f"{label} {scenario} (ieho)")
        try:
            st, h, c, r = tu._run_generations(plan, key, callback)
        finally:
            close()
        compile_s, run_s = c, r
        history.extend(np.asarray(h, float).tolist())
        k = min(opts["refine_top_k"], population_size)
        order = np.argsort(np.asarray(st.fitness))
        starts = np.concatenate([np.asarray(st.best_solution)[None],
                                 np.asarray(st.population)[order[: k - 1]]])
        starts = jnp.asarray(starts, dtype)
        ieho_best = np.asarray(st.best_solution, float)
        num_starts, key = k, jax.random.fold_in(key, 1)
        evaluations = population_size * g1
    else:
        steps, num_starts, ieho_best = num_generations, population_size, None
        k_starts, key = jax.random.split(key)
        u = jax.random.uniform(k_starts, (num_starts, 3), dtype)
        starts = lo[None] + (up - lo)[None] * u  # uniform in the box, like the metaheuristics
        evaluations = 0

    gr = make_gradient_run(lambda k_, x, p: smooth(k_, x, p, scenario, num_steps), tx,
                           num_starts, space=opts["space"], fitness_takes_key=True,
                           fitness_takes_data=True)

    def whole(key, starts, p):
        k_run, st = gr.init(key, lo, up, starts)
        (_, st), h = gr.run(k_run, st, p, steps)
        return st.start_best_solution, st.start_best_fitness, h

    # adam and ieho+adam with equal (starts, steps) share one compiled program.
    name = ("gradient", opt_name if isinstance(opt_name, str) else id(opt_name), num_starts,
            steps, scenario, num_steps, obj.name, opts["space"], opts["learning_rate"])
    fn, c = tu._compiled(name, whole, key, starts, params)
    compile_s += c
    t = time.perf_counter()
    cand, cand_f, h = jax.block_until_ready(fn(key, starts, params))
    run_s += time.perf_counter() - t
    evaluations += opts["grad_cost"] * num_starts * steps

    # Exact re-score at the tuning dt (one fixed noise key): the per-start bests (+ IEHO best).
    cand = np.asarray(cand, float)
    if ieho_best is not None:
        cand = np.concatenate([ieho_best[None], cand])
    size = cand.shape[0]
    padded = jnp.asarray(np.concatenate([cand, np.repeat(cand[-1:], (-size) % tu.EVAL_BATCH, 0)]),
                         dtype)  # one program for every small batch
    exact_fn, c = tu._compiled(
        ("gradient-exact", scenario, num_steps, obj.name),
        lambda g, p, k_: obj.fitness(k_, g, p, scenario, num_steps), padded, params,
        tu._eval_key())
    compile_s += c
    exact = np.asarray(sanitize_fitness(exact_fn(padded, params, tu._eval_key())), float)[:size]
    evaluations += size
    i = int(np.argmin(exact))  # ties keep index 0 = the IEHO best in the hybrid
    best = cand[i]
    surrogate = np.minimum.accumulate(np.asarray(h, float))
    if history:
        surrogate = np.minimum(surrogate, history[-1])
    history.extend(surrogate.tolist())
    if progress is not None and callable(progress) and progress is not True:
        progress(num_generations, num_generations, float(exact[i]))

    (metrics,), c = tu._evaluate_gains(best[None], scenario, cfg, eval_dt, True)
    compile_s += c
    hyper_record = {**ieho_record, **opts}
    config = {
        "algorithm": label,
        "scenario": scenario,
        "objective": obj.name,
        "population_size": population_size,
        "num_generations": num_generations,
        "seed": seed,
        "dt": dt,
        "bounds": [lower.tolist(), upper.tolist()],
        "eval_dt": eval_dt,
        "hyperparams": hyper_record,
        # informational (tune ignores it when rerun from this config)
        "gradient": {"steps": steps, "surrogate_best_fitness": float(np.min(cand_f)),
                     "ieho_phase_fitness": None if ieho_best is None else float(exact[0])},
        **cfg,
    }
    return tu.TuneResult(
        algorithm=label,
        scenario=scenario,
        objective=obj.name,
        seed=seed,
        best_gains=tuple(float(v) for v in best),
        best_fitness=float(exact[i]),
        history=tuple(float(v) for v in history),
        metrics=metrics,
        wall_time_s=time.perf_counter() - t0,
        compile_time_s=compile_s,
        run_time_s=run_s,
        num_devices=1,
        num_evaluations=int(round(evaluations)),
        config=config,
    )
