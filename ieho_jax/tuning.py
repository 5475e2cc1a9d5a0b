"""Whole tuning runs: :func:`tune` (one algorithm, one seed) and :func:`compare` (many of both).

A run is the optimiser's scanned generation loop (``optimizers.make_run``) whose fitness is the
batched rollout of the whole population:

    fitness(key, population (P, 3), params) = objective.fitness(key, population, params, ...)

``params`` (the :class:`~ieho_jax.rollout.RolloutParams`) go in as traced ``data``, so new
robot, disturbance or option values reuse the compiled run; only the sizes (population P,
generations per chunk, rollout steps N, seeds S), the algorithm's static options, the
objective and the scenario select a compiled program. Compiled programs are cached for the
life of the process, and compilation is timed apart from running (ahead-of-time
``jit(...).lower(...).compile()``).

Generations run in chunks of equal length (about ten per run) so the host can report
progress between them; chunked runs equal one long scan bitwise (``make_run``'s guarantee).

Devices: the population axis is split over the local devices (``population_mesh``) with
``constrain_population`` inside the fitness. A population that the device count does not
divide is padded inside the fitness by repeating its last candidate; the padded rows'
fitness is dropped before the optimiser sees it, so P and the results do not depend on
the device count (up to float rounding).

Nothing here prints, reads or writes files (cli.py and io.py do).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import time
from typing import Any, Callable, Iterable, Mapping, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from ieho_jax.objectives import Objective, get_objective, single_rollout_fitness
from ieho_jax.optimizers import Strategy, make_run
from ieho_jax.optimizers.base import check_bounds, check_int, replace_params
from ieho_jax.optimizers.registry import get_factory, static_option_names
from ieho_jax.rollout import (
    DEFAULT_PENALTY,
    DEFAULT_T,
    METRIC_NAMES,
    RolloutParams,
    make_params,
    num_steps_for,
    resolve_disturbance,
    resolve_kinematic,
    resolve_robot,
    rollout,
    simulate,
)
from ieho_jax.scenarios import get_scenario
from ieho_jax.sharding import constrain_population, num_devices, population_mesh

GAIN_NAMES = ("k1", "lam", "k2")
DEFAULT_BOUNDS = ((0.01, 0.01, 0.0), (30.0, 30.0, 1.0))  # MODEL.md §11, (k1, lam, k2)
DEFAULT_DT = 5e-3  # s, tuning step (MODEL.md §6)
EVAL_DT = 1e-3  # s, step of reported metrics, tables and figures
EVAL_NOISE_SEED = 2024  # the fixed noise sequence of reported metrics (when noise is on)
EVAL_BATCH = 8  # winners are re-evaluated in batches padded to a multiple of this
TARGET_CHUNKS = 10  # generations run in about this many chunks (progress reports)
FIXED_POINT = "fixed_point"
DEFAULT_ALGORITHMS = ("ieho", "eho", "pso", "gwo")
DEFAULT_SCENARIOS = ("scenario1", "scenario2")

ROLLOUT_OPTION_NAMES = (
    "T",
    "robot",
    "kinematic",
    "disturbance",
    "tau_max",
    "literal_k2_sign",
    "start",
    "penalty",
    "noise",
    "rho",
)


@dataclasses.dataclass(frozen=True)
class TuneResult:
    """Outcome of :func:`tune`.

    ``metrics`` are the MODEL.md §9 metrics of ``best_gains`` re-evaluated at
    ``config["eval_dt"]`` (1e-3 s) on the tuning scenario with the objective's options.
    ``wall_time_s`` is the whole call; ``compile_time_s`` the part spent compiling (0 when
    every program came from the cache); ``run_time_s`` the generations alone.
    ``config`` holds every argument needed to rerun: ``tune(**result.config)``.
    """

    algorithm: str
    scenario: str
    objective: str
    seed: int
    best_gains: tuple  # (k1, lam, k2)
    best_fitness: float  # best-so-far fitness at the tuning dt
    history: tuple  # (G,) best-so-far fitness after each generation, non-increasing
    metrics: dict  # metric name -> float (diverged -> bool)
    wall_time_s: float
    compile_time_s: float
    run_time_s: float
    num_devices: int
    num_evaluations: int
    config: dict
    # objective="robust": {"heldout": n, "risk", "cvar_alpha", metric: {mean, worst, cvar}}
    # over the fixed held-out realisations (ieho_jax.ensemble) at eval_dt; None otherwise.
    robust_metrics: dict | None = None

    def to_dict(self) -> dict:
        """Plain JSON-serialisable dict (lists for tuples)."""
        out = dataclasses.asdict(self)
        out["best_gains"] = list(self.best_gains)
        out["history"] = list(self.history)
        return out


# ----------------------------------------------------------------------------------------
# Validation (Python only: everything here runs before anything compiles)


def _check_seed(seed) -> int:
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral):
        raise TypeError(f"seed must be an int, got {seed!r}")
    if not 0 <= int(seed) < 2**32:
        raise ValueError(f"seed must be in [0, 2**32), got {seed}")
    return int(seed)


def _check_dt(name: str, dt, T: float) -> float:
    if isinstance(dt, bool) or not isinstance(dt, numbers.Real):
        raise TypeError(f"{name} must be a number (seconds), got {dt!r}")
    num_steps_for(T, float(dt))  # raises for dt <= 0, dt > T, non-finite
    return float(dt)


def _check_bounds(bounds) -> tuple[np.ndarray, np.ndarray]:
    try:
        lower, upper = bounds
    except (TypeError, ValueError):
        raise ValueError("bounds must be a pair (lower, upper) of 3 values (k1, lam, k2)") from None
    lo, up = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    if lo.shape != (3,) or up.shape != (3,):
        raise ValueError(f"bounds must be two arrays of shape (3,), got {lo.shape} and {up.shape}")
    check_bounds(lo, up, 3)  # finite, lower < upper
    return lo, up


def _jsonable(value):
    """Tuples/arrays/NumPy scalars -> lists and Python numbers."""
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.floating, float)):
        return float(value)
    return value


def rollout_config(objective: Objective, **options) -> dict:
    """Validated, JSON-serialisable rollout options with the objective's defaults filled in.

    ``noise``, ``tau_max`` and ``rho`` left as None take the objective's values.
    """
    unknown = sorted(set(options) - set(ROLLOUT_OPTION_NAMES))
    if unknown:
        raise TypeError(
            f"unknown option(s) {', '.join(unknown)}; rollout options are "
            f"{', '.join(ROLLOUT_OPTION_NAMES)}"
        )
    T = options.get("T", DEFAULT_T)
    if isinstance(T, bool) or not isinstance(T, numbers.Real) or not math.isfinite(T) or T <= 0:
        raise ValueError(f"T must be a positive number of seconds, got {T!r}")
    defaults = dict(objective.options)
    noise = options.get("noise")
    noise = defaults.get("noise") if noise is None else noise
    tau_max = options.get("tau_max")
    tau_max = defaults.get("tau_max") if tau_max is None else tau_max
    rho = options.get("rho")
    rho = defaults.get("rho", 0.0) if rho is None else rho
    start = options.get("start")
    cfg = {
        "T": float(T),
        "robot": resolve_robot(options.get("robot"))._asdict(),
        "kinematic": resolve_kinematic(options.get("kinematic"))._asdict(),
        "disturbance": resolve_disturbance(options.get("disturbance", True))._asdict(),
        "tau_max": None if tau_max is None else float(tau_max),
        "literal_k2_sign": options.get("literal_k2_sign", False),
        "start": None if start is None else np.asarray(start, dtype=float).tolist(),
        "penalty": options.get("penalty", DEFAULT_PENALTY),
        "noise": None if noise is None else np.asarray(noise, dtype=float).tolist(),
        "rho": rho,
    }
    # make_params checks the remaining values (types, signs, shapes).
    make_params(DEFAULT_DT, **_param_kwargs(cfg))
    return _jsonable(cfg)


def _param_kwargs(cfg: Mapping) -> dict:
    """make_params keyword arguments from a rollout_config dict (everything except T)."""
    return {k: cfg[k] for k in ROLLOUT_OPTION_NAMES if k != "T"}


def _params(cfg: Mapping, dt: float, scenario: str, *, own_start: bool = True) -> RolloutParams:
    kwargs = _param_kwargs(cfg)
    if not own_start:
        kwargs["start"] = None  # other scenarios start from their own pose
    return make_params(dt, scenario=scenario, **kwargs)


def _strategy(algorithm, population_size, num_generations, hyperparams) -> tuple:
    """(name, Strategy, params, JSON hyper-parameter dict) from user hyper-parameters."""
    factory = get_factory(algorithm)  # ValueError listing the algorithms
    name = algorithm.lower()
    population_size = check_int("population_size", population_size, 2)
    num_generations = check_int("num_generations", num_generations, 1)
    hyperparams = dict(hyperparams or {})
    options = [k for k in static_option_names(name) if k != "num_generations"]
    static = {k: v for k, v in hyperparams.items() if k in options}
    numeric = {k: v for k, v in hyperparams.items() if k not in options}
    strategy: Strategy = factory(population_size, 3, num_generations=num_generations, **static)
    valid = list(strategy.default_params._fields)
    unknown = [k for k in numeric if k not in valid]
    if unknown:
        raise ValueError(
            f"{name} has no hyper-parameter {', '.join(unknown)}; its hyper-parameters are "
            f"{valid or 'none'} and its options {options}"
        )
    for k, v in numeric.items():
        if np.ndim(v) != 0:
            raise ValueError(f"hyper-parameter {k} must be a scalar, got shape {np.shape(v)}")
    params = replace_params(strategy.default_params, numeric)
    record = {k: float(v) for k, v in params._asdict().items()}
    record.update(_jsonable(dict(strategy.options)))
    return name, strategy, params, record


def chunk_sizes(num_generations: int, target: int = TARGET_CHUNKS) -> tuple[int, ...]:
    """Split G generations into about ``target`` equal chunks (one compiled chunk length).

    Prefers a divisor of G giving 5-20 chunks; otherwise equal chunks plus one remainder.
    """
    g = num_generations
    if g <= target:
        return (1,) * g
    divisors = [d for d in range(1, g + 1) if g % d == 0 and 5 <= g // d <= 20]
    if divisors:
        d = min(divisors, key=lambda d: (abs(g // d - target), d))
        return (d,) * (g // d)
    c = math.ceil(g / target)
    return (c,) * (g // c) + ((g % c,) if g % c else ())


class _Plan(NamedTuple):
    """One validated (algorithm, sizes, objective, scenario) run, ready to compile."""

    algorithm: str
    strategy: Strategy
    hyper: Any  # the strategy's params (NamedTuple of scalar arrays)
    hyper_record: dict
    lower: np.ndarray  # (3,)
    upper: np.ndarray  # (3,)
    objective: Objective
    scenario: str
    num_steps: int
    params: RolloutParams  # at the tuning dt
    mesh: Any
    chunks: tuple


def _plan(algorithm, scenario, objective, population_size, num_generations, dt, bounds,
          hyperparams, rollout_cfg, devices) -> _Plan:
    name, strategy, hyper, record = _strategy(algorithm, population_size, num_generations,
                                              hyperparams)
    get_scenario(scenario)
    lower, upper = _check_bounds(bounds)
    num_steps = num_steps_for(rollout_cfg["T"], dt)
    params = _params(rollout_cfg, dt, scenario)
    return _Plan(name, strategy, hyper, record, lower, upper, objective, scenario, num_steps,
                 params, population_mesh(devices), chunk_sizes(strategy.num_generations))


# ----------------------------------------------------------------------------------------
# Compilation cache (ahead of time, so compile time is measured apart from run time)

_COMPILED: dict = {}
_COUNTS = {"compiles": 0}


def compile_count() -> int:
    """How many programs tune/compare have compiled in this process (for tests)."""
    return _COUNTS["compiles"]


def _signature(args) -> tuple:
    leaves, tree = jax.tree.flatten(args)
    return (str(tree),) + tuple((jnp.shape(a), str(jnp.result_type(a))) for a in leaves)


def _compiled(name: tuple, fn: Callable, *args):
    """``jit(fn)`` compiled for ``args``, cached under ``name`` + their shapes/dtypes.

    Returns (compiled, seconds spent compiling; 0.0 on a cache hit).
    """
    key = (name, _signature(args), bool(jax.config.jax_enable_x64))
    hit = _COMPILED.get(key)
    if hit is not None:
        return hit, 0.0
    start = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    seconds = time.perf_counter() - start
    _COMPILED[key] = compiled
    _COUNTS["compiles"] += 1
    return compiled, seconds


def _mesh_id(mesh) -> tuple:
    return () if mesh is None else tuple(d.id for d in mesh.devices.flat)


def _noisy(plan: _Plan) -> bool:
    """Whether the plan's fitness needs the noise path (a robust objective or sigma > 0)."""
    if plan.objective.fitness is not single_rollout_fitness:
        return True
    return bool(np.any(np.asarray(plan.params.noise_sigma) > 0))


def _noiseless_fitness(key, gains, params, scenario, num_steps):
    del key
    return rollout(gains, params, scenario, num_steps, noisy=False)[0].fitness


def _population_fitness(plan: _Plan) -> Callable:
    """fitness(key, population (P, 3), params) -> (P,), the population split over devices."""
    size = plan.strategy.population_size
    pad = (-size) % num_devices(plan.mesh)
    objective, scenario, num_steps, mesh = plan.objective, plan.scenario, plan.num_steps, plan.mesh
    objective_fitness = objective.fitness
    if not _noisy(plan):
        # Without noise the rollout compiles without its noise path (about 20 % faster).
        objective_fitness = _noiseless_fitness

    def fitness(key, population, params):
        if pad:
            population = jnp.concatenate([population, jnp.repeat(population[-1:], pad, axis=0)])
        population = constrain_population(population, mesh)
        return objective_fitness(key, population, params, scenario, num_steps)[:size]

    return fitness


def _run_generations(plan: _Plan, keys, progress: Callable | None, checkpoint=None):
    """Run the plan's generations in chunks. keys: () or (S,) typed keys.

    checkpoint: an ``ieho_jax.checkpoint.RunCheckpoint`` or None; the run starts from its
    saved carry (if any) and saves the carry between chunks.

    Returns (state, history (G,) or (S, G) NumPy, compile seconds, run seconds).
    """
    batched = keys.ndim == 1
    s = plan.strategy
    name = ("run", plan.algorithm, tuple(sorted(s.options.items())), s.population_size,
            s.num_generations, plan.objective.fitness, _noisy(plan), plan.scenario,
            plan.num_steps, _mesh_id(plan.mesh), batched)
    lower = jnp.asarray(plan.lower, plan.params.dt.dtype)
    upper = jnp.asarray(plan.upper, plan.params.dt.dtype)

    run = make_run(_population_fitness(plan), s, batched=batched,
                   fitness_takes_key=True, fitness_takes_data=True)
    init, compile_s = _compiled(name + ("init",), run.init, keys, lower, upper, plan.hyper)
    carry = init(keys, lower, upper, plan.hyper)
    history, done, run_s = [], 0, 0.0
    total = s.num_generations
    restored = checkpoint.restore(carry) if checkpoint is not None else None
    if restored is not None:
        carry, h0, done = restored
        history.append(h0)
        if progress is not None and done:
            progress(done, total, float(np.min(h0[..., -1])))
    ends = np.cumsum(plan.chunks)
    if done and done not in ends:
        raise ValueError(f"checkpoint at generation {done} is not a chunk boundary of this run")
    for n, end in zip(plan.chunks, ends):
        if end <= done:
            continue  # restored from the checkpoint
        chunk, c = _compiled(
            name + ("chunk", n),
            lambda carry, hyper, data, n=n: run.run_chunk(carry, hyper, n, data),
            carry, plan.hyper, plan.params,
        )
        compile_s += c
        start = time.perf_counter()
        carry, h = chunk(carry, plan.hyper, plan.params)
        h = np.asarray(h)  # waits for the chunk: the host reports between chunks
        run_s += time.perf_counter() - start
        history.append(h)
        done += n
        if checkpoint is not None:
            checkpoint.maybe_save(carry, np.concatenate(history, axis=-1), done, total)
        if progress is not None:
            progress(done, total, float(np.min(h[..., -1])))
    return carry.state, np.concatenate(history, axis=-1), compile_s, run_s


def _eval_key():
    return jax.random.key(EVAL_NOISE_SEED)


def _evaluate_gains(gains: np.ndarray, scenario: str, cfg: Mapping, eval_dt: float,
                    own_start: bool):
    """Metrics dicts of gains (n, 3) on a scenario at eval_dt; (list of dicts, compile s)."""
    num_steps = num_steps_for(cfg["T"], eval_dt)
    params = _params(cfg, eval_dt, scenario, own_start=own_start)
    # Pad to a multiple of EVAL_BATCH (repeating the last row): one compiled program serves
    # every small batch, and 8 lanes cost about what one does.
    size = gains.shape[0]
    padded = np.concatenate([gains, np.repeat(gains[-1:], (-size) % EVAL_BATCH, axis=0)])
    g = jnp.asarray(padded, params.dt.dtype)
    fn, compile_s = _compiled(
        ("metrics", scenario, num_steps),
        lambda g, p, k: rollout(g, p, scenario, num_steps, k)[0],
        g, params, _eval_key(),
    )
    m = fn(g, params, _eval_key())
    columns = {k: np.asarray(m[k]) for k in METRIC_NAMES + ("diverged",)}
    out = []
    for i in range(gains.shape[0]):
        row = {k: float(v[i]) for k, v in columns.items() if k != "diverged"}
        row["diverged"] = bool(columns["diverged"][i])
        out.append(row)
    return out, compile_s


def _progress_callback(progress, desc: str):
    """(callback or None, closer) from progress=None/False/True/callable."""
    if progress is None or progress is False:
        return None, lambda: None
    if progress is True:
        from ieho_jax.io import ProgressBar  # the only place that writes to the terminal

        bar = ProgressBar(desc)
        return bar, bar.close
    if callable(progress):
        return progress, lambda: None
    raise TypeError(f"progress must be None, a bool or a callable, got {progress!r}")


# ----------------------------------------------------------------------------------------
# tune


def tune(
    algorithm: str = "ieho",
    scenario: str = "scenario1",
    objective: str = "paper",
    population_size: int = 400,
    num_generations: int = 60,
    seed: int = 0,
    dt: float = DEFAULT_DT,
    bounds: Sequence = DEFAULT_BOUNDS,
    *,
    eval_dt: float = EVAL_DT,
    hyperparams: Mapping[str, Any] | None = None,
    progress: bool | Callable | None = None,
    devices=None,
    checkpoint=None,
    checkpoint_every: int | None = None,
    T: float = DEFAULT_T,
    robot=None,
    kinematic=None,
    disturbance=True,
    tau_max=None,
    literal_k2_sign: bool = False,
    start=None,
    penalty: float = DEFAULT_PENALTY,
    noise=None,
    rho=None,
    ensemble=None,
    risk=None,
    cvar_alpha=None,
    ranges=None,
    heldout=None,
    **more_hyperparams,
) -> TuneResult:
    """Tune the STSM gains (k1, λ, k2) with one optimiser run (MODEL.md §9-§12).

    Args:
      algorithm: "ieho" (default), "eho", "pso" or "gwo"; gradient tuning through the smooth
        surrogate: "adam" or any optax optimiser name (or an optax.GradientTransformation),
        population_size = starts, num_generations = steps; "ieho+adam" (hybrid) — see
        :func:`ieho_jax.gradient.tune_gradient` (options learning_rate, space, smooth_eps,
        hybrid_fraction, refine_top_k, grad_cost).
      scenario: tuning scenario, "scenario1" (circle, default), "scenario2" or "fixed_point".
      objective: "paper" (ISE_x + ISE_y, eq. 28), "realistic" (MODEL.md §10) or "robust"
        (the realistic fitness over an ensemble of noise/disturbance realisations).
      population_size: P (Table 3: 400); generations: G (60). Cost: P·G rollouts.
      seed: int seed of the run (initial population, updates, per-generation noise keys).
      dt: tuning Euler step, s (5e-3).
      bounds: (lower (3,), upper (3,)) of (k1, λ, k2); default MODEL.md §11.
      eval_dt: step of the final re-evaluation of the best gains, s (1e-3).
      hyperparams, **more_hyperparams: the algorithm's numeric hyper-parameters (IEHO: gamma,
        beta, r0; EHO: alpha, beta; PSO: w, c1, c2, vmax_fraction; GWO: none; defaults
        Table 3) and static options (num_clans, elitism, clan_layout, ...). A name the
        algorithm does not have is a ValueError.
      progress: None/False (silent), True (a tqdm bar on stderr) or a callable
        ``progress(done_generations, num_generations, best_fitness)`` called between chunks.
      devices: None (all local devices), an int n or a list: the population is split over them.
      checkpoint: None or a ``.npz`` path: the optimiser's carry is saved there (atomically)
        between chunks, and a call finding a checkpoint of the same run resumes from it; the
        result is bitwise identical to an uninterrupted run (same seed, same devices).
      checkpoint_every: save at the first chunk boundary >= this many generations after the
        last save (None: every chunk); the finished run is always saved.
      T, robot, kinematic, disturbance, tau_max, literal_k2_sign, start, penalty, noise, rho:
        rollout options as in :func:`ieho_jax.evaluate`; noise, tau_max and rho left as None
        take the objective's values (realistic: (0.01, 0.02), 20 N·m, 1e-3).
      ensemble, risk, cvar_alpha, ranges, heldout: objective="robust" only (MODEL.md §10):
        K realisations per generation (8), the aggregate "mean" | "worst" | "cvar" (mean),
        the CVaR fraction (0.2), {u_amp, w_amp, u_start, w_start: (lo, hi)} (ieho_jax.ensemble
        DEFAULT_RANGES) and the size of the fixed held-out report ensemble (16); the result's
        ``robust_metrics`` hold mean, worst and CVaR of every metric over it.

    Returns:
      TuneResult. All input is checked before anything compiles. Noise (if any) is drawn
      afresh each generation while tuning; the final metrics use one fixed noise sequence
      (key EVAL_NOISE_SEED), the same for every call.
    """
    t0 = time.perf_counter()
    hp = dict(hyperparams or {})
    overlap = set(hp) & set(more_hyperparams)
    if overlap:
        raise ValueError(f"hyper-parameter(s) {sorted(overlap)} given twice")
    hp.update(more_hyperparams)
    obj = get_objective(objective, ensemble=ensemble, risk=risk, cvar_alpha=cvar_alpha,
                        ranges=ranges)
    if heldout is not None and obj.robust is None:
        raise ValueError(f"heldout applies only to objective='robust', not {objective!r}")
    if obj.robust is not None:
        from ieho_jax import ensemble as _ens

        heldout = _ens.check_ensemble(_ens.DEFAULT_HELDOUT if heldout is None else heldout,
                                      "heldout")
    seed = _check_seed(seed)
    cfg = rollout_config(obj, T=T, robot=robot, kinematic=kinematic, disturbance=disturbance,
                         tau_max=tau_max, literal_k2_sign=literal_k2_sign, start=start,
                         penalty=penalty, noise=noise, rho=rho)
    dt = _check_dt("dt", dt, cfg["T"])
    eval_dt = _check_dt("eval_dt", eval_dt, cfg["T"])
    from ieho_jax import gradient  # adam / any optax name / "ieho+adam" (issue 8)

    if gradient.is_gradient_algorithm(algorithm):
        if checkpoint is not None:
            raise ValueError("checkpoint is not supported for gradient algorithms")
        return gradient.tune_gradient(algorithm, scenario, obj, population_size,
                                      num_generations, seed, dt, bounds, eval_dt, hp, cfg,
                                      progress, t0)
    plan = _plan(algorithm, scenario, obj, population_size, num_generations, dt, bounds, hp,
                 cfg, devices)
    from ieho_jax import checkpoint as _ckpt

    saver = _ckpt.for_tune(checkpoint, checkpoint_every, plan, seed, cfg)
    callback, close = _progress_callback(progress, f"{plan.algorithm} {scenario}")
    try:
        state, history, compile_s, run_s = _run_generations(
            plan, jax.random.key(seed), callback, saver
        )
    finally:
        close()
    best = np.asarray(state.best_solution, dtype=float)
    (metrics,), eval_compile_s = _evaluate_gains(best[None], scenario, cfg, eval_dt, True)
    robust_metrics = None
    if obj.robust is not None:
        robust_metrics = _robust_report(best, scenario, cfg, eval_dt, obj.robust, heldout)
    config = {
        "algorithm": plan.algorithm,
        "scenario": scenario,
        "objective": obj.name,
        "population_size": plan.strategy.population_size,
        "num_generations": plan.strategy.num_generations,
        "seed": seed,
        "dt": dt,
        "bounds": [plan.lower.tolist(), plan.upper.tolist()],
        "eval_dt": eval_dt,
        "hyperparams": plan.hyper_record,
        **cfg,
    }
    if obj.robust is not None:
        config.update(_jsonable(obj.robust), heldout=heldout)
    return TuneResult(
        algorithm=plan.algorithm,
        scenario=scenario,
        objective=obj.name,
        seed=seed,
        best_gains=tuple(float(v) for v in best),
        best_fitness=float(state.best_fitness),
        history=tuple(float(v) for v in history),
        metrics=metrics,
        wall_time_s=time.perf_counter() - t0,
        compile_time_s=compile_s + eval_compile_s,
        run_time_s=run_s,
        num_devices=num_devices(plan.mesh),
        num_evaluations=plan.strategy.population_size * plan.strategy.num_generations,
        config=config,
        robust_metrics=robust_metrics,
    )


def _robust_report(best, scenario: str, cfg: Mapping, eval_dt: float, robust: Mapping,
                   heldout: int) -> dict:
    """Mean, worst and CVaR of every metric of ``best`` over the fixed held-out ensemble."""
    from ieho_jax import ensemble as _ens

    kwargs = _param_kwargs(cfg)
    per = _ens.evaluate_ensemble(best, scenario, eval_dt, num_realisations=heldout,
                                 ranges=robust["ranges"], T=cfg["T"], **kwargs)
    alpha = robust["cvar_alpha"]
    out = {"heldout": heldout, "risk": robust["risk"], "cvar_alpha": alpha,
           "eval_dt": eval_dt}
    out.update(_ens.summarize(per, alpha))
    out["objective"] = float(np.asarray(_ens.aggregate(per["fitness"], robust["risk"], alpha)))
    return out


# ----------------------------------------------------------------------------------------
# compare


def check_algorithms(algorithms) -> tuple:
    """One name or a sequence of registered algorithm names, lower-cased, none repeated."""
    if isinstance(algorithms, str):
        algorithms = (algorithms,)
    algorithms = tuple(a.lower() if isinstance(a, str) else a for a in algorithms)
    if not algorithms:
        raise ValueError("algorithms must name at least one algorithm")
    for a in algorithms:
        get_factory(a)
    if len(set(algorithms)) != len(algorithms):
        raise ValueError(f"algorithms must not repeat, got {list(algorithms)}")
    return algorithms


class CompareSetup(NamedTuple):
    """A validated :func:`compare` run: one plan per algorithm, the seeds and the config."""

    plans: dict  # algorithm -> _Plan
    seeds: tuple
    eval_scenarios: tuple  # fixed_point first, then the tracking scenarios
    rollout_cfg: dict
    eval_dt: float
    config: dict  # JSON-serialisable; equal configs mean resumable runs


def prepare_compare(
    algorithms: Sequence[str] = DEFAULT_ALGORITHMS,
    scenarios: Sequence[str] = DEFAULT_SCENARIOS,
    seeds: Iterable[int] = range(5),
    *,
    tuning_scenario: str = "scenario1",
    objective: str = "paper",
    population_size: int = 400,
    num_generations: int = 60,
    dt: float = DEFAULT_DT,
    eval_dt: float = EVAL_DT,
    bounds: Sequence = DEFAULT_BOUNDS,
    hyperparams: Mapping[str, Mapping[str, Any]] | None = None,
    devices=None,
    **rollout_options,
) -> CompareSetup:
    """Check every input of :func:`compare` (nothing compiles) and return its setup."""
    algorithms = check_algorithms(algorithms)
    if isinstance(scenarios, str):
        scenarios = (scenarios,)
    scenarios = tuple(scenarios)
    for sc in scenarios + (tuning_scenario,):
        get_scenario(sc)
    eval_scenarios = (FIXED_POINT,) + tuple(s for s in dict.fromkeys(scenarios) if s != FIXED_POINT)
    seeds = tuple(_check_seed(s) for s in seeds)
    if not seeds:
        raise ValueError("seeds must hold at least one seed")
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"seeds must not repeat, got {list(seeds)}")
    if "start" in rollout_options and rollout_options["start"] is not None:
        raise ValueError("compare evaluates several scenarios: each starts from its own pose")
    hyperparams = dict(hyperparams or {})
    stray = sorted(set(hyperparams) - set(algorithms))
    if stray:
        raise ValueError(f"hyper-parameters given for algorithm(s) not compared: {stray}")
    obj = get_objective(objective)
    cfg = rollout_config(obj, **rollout_options)
    dt = _check_dt("dt", dt, cfg["T"])
    eval_dt = _check_dt("eval_dt", eval_dt, cfg["T"])
    plans = {
        a: _plan(a, tuning_scenario, obj, population_size, num_generations, dt, bounds,
                 hyperparams.get(a), cfg, devices)
        for a in algorithms
    }
    first = next(iter(plans.values()))
    config = {
        "algorithms": list(algorithms),
        "scenarios": list(scenarios),
        "seeds": list(seeds),
        "tuning_scenario": tuning_scenario,
        "objective": obj.name,
        "population_size": first.strategy.population_size,
        "num_generations": first.strategy.num_generations,
        "dt": dt,
        "eval_dt": eval_dt,
        "bounds": [first.lower.tolist(), first.upper.tolist()],
        "hyperparams": {a: p.hyper_record for a, p in plans.items()},
        **cfg,
    }
    return CompareSetup(plans, seeds, eval_scenarios, cfg, eval_dt, _jsonable(config))


def run_compare(
    setup: CompareSetup,
    *,
    done: Iterable[Mapping] = (),
    progress: bool | Callable | None = None,
    on_batch: Callable[[str, list], None] | None = None,
) -> list[dict]:
    """Run a prepared comparison, skipping the (algorithm, seed) records in ``done``.

    Each algorithm's missing seeds run as ONE compiled, seed-vmapped call; its winners are then
    evaluated (batched) on the fixed point and every scenario at ``eval_dt``. ``on_batch(
    algorithm, records)`` is called after each batch (to save it); ``progress(algorithm, done,
    total, best)`` between chunks. Returns every record (``done`` ones included), ordered by
    algorithm then seed.
    """
    finished = {(r["algorithm"], int(r["seed"])): dict(r) for r in done}
    for algorithm, plan in setup.plans.items():
        missing = [s for s in setup.seeds if (algorithm, s) not in finished]
        if not missing:
            continue
        if callable(progress):
            callback, close = (lambda d, t, b, a=algorithm: progress(a, d, t, b)), (lambda: None)
        else:
            callback, close = _progress_callback(progress, f"{algorithm} x{len(missing)} seeds")
        keys = jnp.stack([jax.random.key(s) for s in missing])
        try:
            state, history, compile_s, run_s = _run_generations(plan, keys, callback)
        finally:
            close()
        winners = np.asarray(state.best_solution, dtype=float)
        best_fitness = np.asarray(state.best_fitness, dtype=float)
        per_scenario = {}
        for sc in setup.eval_scenarios:
            own_start = sc == plan.scenario
            rows, c = _evaluate_gains(winners, sc, setup.rollout_cfg, setup.eval_dt, own_start)
            per_scenario[sc] = rows
            compile_s += c
        batch = []
        for i, seed in enumerate(missing):
            record = {
                "algorithm": algorithm,
                "seed": seed,
                "best_gains": winners[i].tolist(),
                "best_fitness": float(best_fitness[i]),
                "history": history[i].tolist(),
                "metrics": {sc: rows[i] for sc, rows in per_scenario.items()},
                "run_time_s": run_s / len(missing),  # the batch's run time, per seed
                "batch_run_time_s": run_s,
                "batch_compile_time_s": compile_s,
                "batch_seeds": list(missing),
                "num_devices": num_devices(plan.mesh),
            }
            batch.append(record)
            finished[(algorithm, seed)] = record
        if on_batch is not None:
            on_batch(algorithm, batch)
    return [finished[(a, s)] for a in setup.plans for s in setup.seeds]


def compare(
    algorithms: Sequence[str] = DEFAULT_ALGORITHMS,
    scenarios: Sequence[str] = DEFAULT_SCENARIOS,
    seeds: Iterable[int] = range(5),
    *,
    done: Iterable[Mapping] = (),
    progress: bool | Callable | None = None,
    on_batch: Callable[[str, list], None] | None = None,
    **kwargs,
) -> list[dict]:
    """Tune with every algorithm over every seed and evaluate every winner.

    Args:
      algorithms: registry names (default IEHO, EHO, PSO, GWO).
      scenarios: tracking scenarios every winner is evaluated on (the fixed point is always
        added, first).
      seeds: int seeds; each algorithm runs all of them in ONE compiled call (vmap).
      done: records of an earlier, interrupted call with the same arguments: skipped.
      progress, on_batch: see :func:`run_compare`.
      **kwargs: tuning_scenario ("scenario1"), objective ("paper"), population_size,
        num_generations, dt, eval_dt, bounds, hyperparams ({algorithm: {name: value}}),
        devices and the rollout options of :func:`tune` (except start).

    Returns:
      Tidy records, one dict per (algorithm, seed): ``algorithm, seed, best_gains,
      best_fitness, history (G,), metrics {scenario: {metric: value}}, run_time_s`` (the
      batch's generation time divided by its seeds), batch timings and ``num_devices``.
    """
    setup = prepare_compare(algorithms, scenarios, seeds, **kwargs)
    return run_compare(setup, done=done, progress=progress, on_batch=on_batch)


# ----------------------------------------------------------------------------------------
# Summaries of compare records (pure NumPy/SciPy; io.py formats them)


def representative_seed(records: Sequence[Mapping]) -> int:
    """The median seed: the seed whose best fitness ranks ceil(S / 2)-th (lower median)."""
    ordered = sorted(records, key=lambda r: (r["best_fitness"], r["seed"]))
    return int(ordered[(len(ordered) - 1) // 2]["seed"])


def _quartiles(values) -> dict:
    v = np.asarray(values, dtype=float)
    q25, med, q75 = np.percentile(v, [25, 50, 75])
    return {"median": float(med), "q25": float(q25), "q75": float(q75)}


def _metric(record: Mapping, scenario: str, name: str) -> float:
    if name == "c_t":
        return float(record["run_time_s"])
    m = record["metrics"][scenario]
    if name == "ise":
        return float(m["ise_x"] + m["ise_y"])
    if name == "iae":
        return float(m["iae_x"] + m["iae_y"])
    return float(m[name])


def summarize(records: Sequence[Mapping], algorithms: Sequence[str],
              scenarios: Sequence[str], reference: str = "ieho") -> dict:
    """Numbers of the compare tables: representative winners, quartiles, rank-sum tests.

    Returns a dict with ``representative`` {algorithm: seed}, ``gains`` {algorithm: {name:
    {ours, median, q25, q75}}}, ``scenarios`` {scenario: {algorithm: {metric: {...}}}} for
    C_T, ISE and IAE, and ``ranksum``: two-sided Mann-Whitney U tests of ``reference``
    against every other algorithm on the tuning fitness and on ISE_x+ISE_y, IAE_x+IAE_y
    per scenario.
    """
    from scipy.stats import mannwhitneyu

    from ieho_jax.paper import TABLE5_METRICS

    by_alg = {a: [r for r in records if r["algorithm"] == a] for a in algorithms}
    rep = {a: representative_seed(rs) for a, rs in by_alg.items() if rs}
    rep_rec = {a: next(r for r in by_alg[a] if r["seed"] == s) for a, s in rep.items()}
    gains = {}
    for a, rs in by_alg.items():
        if not rs:
            continue
        g = np.asarray([r["best_gains"] for r in rs], dtype=float)
        gains[a] = {
            name: {"ours": float(rep_rec[a]["best_gains"][i]), **_quartiles(g[:, i])}
            for i, name in enumerate(GAIN_NAMES)
        }
        f = [r["best_fitness"] for r in rs]
        gains[a]["fitness"] = {"ours": float(rep_rec[a]["best_fitness"]), **_quartiles(f)}
    per_scenario = {}
    for sc in scenarios:
        per_scenario[sc] = {}
        for a, rs in by_alg.items():
            if not rs:
                continue
            per_scenario[sc][a] = {
                name: {"ours": _metric(rep_rec[a], sc, name),
                       **_quartiles([_metric(r, sc, name) for r in rs])}
                for name in TABLE5_METRICS
            }
    tests = []
    if reference in by_alg and by_alg[reference]:
        quantities = [("tuning fitness", None, "fitness")]
        for sc in scenarios:
            quantities += [(f"ISE_x+ISE_y {sc}", sc, "ise"), (f"IAE_x+IAE_y {sc}", sc, "iae")]
        for label, sc, name in quantities:
            def values(rs):
                if name == "fitness":
                    return [float(r["best_fitness"]) for r in rs]
                return [_metric(r, sc, name) for r in rs]

            ref = values(by_alg[reference])
            for a, rs in by_alg.items():
                if a == reference or not rs:
                    continue
                other = values(rs)
                if np.allclose(ref, ref[0]) and np.allclose(other, ref[0]):
                    u, p = len(ref) * len(other) / 2.0, 1.0  # all equal: no evidence either way
                else:
                    res = mannwhitneyu(ref, other, alternative="two-sided")
                    u, p = float(res.statistic), float(res.pvalue)
                tests.append({
                    "quantity": label,
                    "reference": reference,
                    "other": a,
                    "reference_median": float(np.median(ref)),
                    "other_median": float(np.median(other)),
                    "n_reference": len(ref),
                    "n_other": len(other),
                    "U": u,
                    "p_value": p,
                })
    return {"representative": rep, "gains": gains, "scenarios": per_scenario, "ranksum": tests}


def simulate_config(config: Mapping, gains, scenario: str, *, every: int = 10):
    """:func:`ieho_jax.simulate` of ``gains`` on ``scenario`` with a run config's options.

    Uses the config's ``eval_dt`` and, when noise is on, the fixed evaluation noise key.
    The config's ``start`` applies only to its own tuning scenario.
    """
    own = scenario == config.get("scenario", config.get("tuning_scenario"))
    kwargs = _param_kwargs(config)
    if not own:
        kwargs["start"] = None
    noisy = kwargs.get("noise") is not None and any(v > 0 for v in kwargs["noise"])
    return simulate(gains, scenario, config["eval_dt"], every=every, T=config["T"],
                    key=_eval_key() if noisy else None, **kwargs)
