"""The run engine behind :func:`tune`, :func:`compare` and :func:`sweep`.

A :class:`Plan` is one validated (algorithm, task, sizes) run, ready to compile. Its run is the
optimiser's scanned generation loop (the run protocol of :mod:`ieho_jax.optimizers.run`, for
metaheuristics and gradient runs alike) whose fitness is the task's objective over the batched
rollout of the whole population:

    fitness(key, population (P, D), params) = objective.fitness(key, population, params, model, N)

The optimisers search the task's search box (:attr:`~ieho_jax.Task.search_box`: log10 of the
bounds of the dimensions whose ``scale`` is "log"); the fitness maps the population to natural
units first and :func:`natural` converts the points of a run's state.

``params`` (:class:`~ieho_jax.sim.task.RolloutParams`) go in as traced ``data``, so new
robot, disturbance or option values reuse the compiled run; only the sizes (population P,
generations per chunk, rollout steps N, seeds S), the algorithm's static options, the model
(plant, controller, scenario, tuned names) and the objective select a compiled program.
Compiled programs are cached (the cache key holds the objects themselves, so a key can never
be reused by another object; the least recently used of more than :data:`CACHE_SIZE` programs
is dropped), and compilation is timed apart from running (ahead-of-time
``jit(...).lower(...).compile()``).

Generations run in chunks of equal length (about ten per run) so the host can report
progress between them; chunked runs equal one long scan bitwise (``make_run``'s guarantee).

Devices: the population axis is split over the local devices (``population_mesh``) with
``constrain_population`` inside the fitness. A population that the device count does not
divide is padded inside the fitness by repeating its last candidate; the padded rows'
fitness is dropped before the optimiser sees it, so P and the results do not depend on the
device count (up to float rounding). Under ``jax.distributed`` the mesh holds the devices of
every process (:func:`~ieho_jax.sharding.resolve_devices`) and every process runs the same
chunks; the programs' outputs (the carry: the optimiser's state, and the history) are then
replicated over the mesh, so every process holds them whole and identical.

Backends: a plan's ``backend`` ("xla": the scan of :func:`~ieho_jax.sim.rollout.rollout`;
"pallas": the kernel of :mod:`ieho_jax.sim.kernel`) goes to the objective's fitness as
``backend=`` when the objective declares it (:meth:`~ieho_jax.Objective.bind`); with several
devices the kernel runs on each device's slice (``shard_map``).
It selects a compiled program but is not part of a run's config: both backends compute the
same fitness to float32 rounding.

Nothing here prints, reads or writes files (the report layer and the CLI do).
"""

from __future__ import annotations

import collections
import math
import time
from collections.abc import Mapping
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ieho_jax.optimizers import gradient as _grad
from ieho_jax.optimizers.base import sanitize_fitness
from ieho_jax.optimizers.registry import algorithm_identity, build_strategy, get_factory
from ieho_jax.optimizers.run import make_run
from ieho_jax.sharding import (
    constrain_population,
    num_devices,
    per_device,
    population_mesh,
    replicated,
    spans_processes,
)
from ieho_jax.sim.constraints import constrained_fitness
from ieho_jax.sim.kernel import check_resolved, resolve_for, rollout_metrics
from ieho_jax.sim.limits import check_memory, guard_rollout
from ieho_jax.sim.rollout import METRIC_NAMES
from ieho_jax.sim.task import RolloutParams, Task
from ieho_jax.util.checks import check_int, unavailable_as_none
from ieho_jax.util.errors import ParameterError

EVAL_NOISE_SEED = 2024  # the fixed noise sequence of reported metrics (when noise is on)
EVAL_BATCH = 8  # winners are re-evaluated in batches padded to a multiple of this
TARGET_CHUNKS = 10  # generations run in about this many chunks (progress reports)


def eval_key():
    """The fixed PRNG key of every reported (re-)evaluation."""
    return jax.random.key(EVAL_NOISE_SEED)


def chunk_sizes(num_generations: int, target: int = TARGET_CHUNKS) -> tuple[int, ...]:
    """Split G generations into about ``target`` equal chunks (one compiled chunk length).

    Prefers a divisor of G giving 5-20 chunks; otherwise equal chunks plus one remainder.
    """
    g = num_generations
    if g <= target:
        return (1,) * g
    # The chunk counts k in 5..20 that divide G (chunk length G / k): O(1), not O(G).
    counts = [k for k in range(5, 21) if g % k == 0]
    if counts:
        k = min(counts, key=lambda k: (abs(k - target), g // k))
        return (g // k,) * k
    c = math.ceil(g / target)
    return (c,) * (g // c) + ((g % c,) if g % c else ())


MAX_GENERATIONS = 2**31 - 1  # the scanned generation loop counts in int32


def check_generations(num_generations: int, seeds: int = 1) -> None:
    """Refuse, before anything compiles, a generation count the int32 loop counter cannot
    hold or whose best-so-far history ((S, G) floats, on the device and on the host) does
    not fit in memory."""
    if num_generations > MAX_GENERATIONS:
        raise ParameterError(f"{{num_generations}}={num_generations:,} exceeds "
                             f"{MAX_GENERATIONS:,} (the generation loop counts in int32)",
                             "num_generations")
    check_memory(12.0 * num_generations * seeds,
                 f"the history of {num_generations:,} generations x {seeds} seed(s)")


class Plan(NamedTuple):
    """One validated run, ready to compile (see the module docstring)."""

    algorithm: str  # the recorded name ("ieho", "adam", ...)
    kind: str  # "strategy" (a metaheuristic) or "gradient" (optax through the surrogate)
    strategy: Any  # the Strategy (kind "strategy") or None
    tx: Any  # the optax GradientTransformation (kind "gradient") or None
    hyper: Any  # traced hyper-parameters (a strategy's params; () for gradient runs)
    hyper_record: dict  # JSON record of every hyper-parameter and option
    task: Task
    population_size: int  # P (the number of starts for gradient runs)
    num_generations: int  # G (gradient steps for gradient runs)
    num_steps: int  # rollout steps N at the tuning dt
    params: RolloutParams  # at the tuning dt
    mesh: Any
    chunks: tuple
    space: str = "log"  # gradient runs: latent coordinates
    backend: str = "xla"  # rollouts: "xla" (the scan) or "pallas" (the kernel), resolved
    factory: Any = None  # the strategy's factory (identifies its compiled programs)
    # the optimiser's fingerprint when it is not the built-in of its name (registry.
    # algorithm_identity; configs record it), else None
    identity: str | None = None
    # checked metric bounds ((name, bound), ...): the fitness under Deb's feasibility rule
    # (:mod:`ieho_jax.sim.constraints`); () for none
    constraints: tuple = ()

    @property
    def noisy(self) -> bool:
        """Whether the fitness needs the noise path (noise on, or an ensemble objective)."""
        return needs_noise(self.task)


def needs_noise(task: Task) -> bool:
    """Whether the task's fitness is random: measurement noise, or an objective that draws
    realisations from its key (then the best-so-far fitness of a run is biased low)."""
    return bool(task.noisy or task.objective.needs_noise_key)


def task_backend(backend, task: Task, **kwargs) -> str:
    """The resolved rollout backend of runs of ``task`` (kwargs: ``needs_gradients``):
    "auto" takes the scan for an objective that does not support the kernel (a warning,
    once per objective), e.g. a user's objective written without ``backend=``."""
    objective = task.objective
    return resolve_for(backend, objective.backends or ("xla",), f"objective {objective.name!r}",
                       **kwargs)


def plan_strategy(algorithm, task: Task, population_size: int, num_generations: int,
                  hyperparams=None, devices=None, backend: str = "xla") -> Plan:
    """The plan of a metaheuristic run (name or factory) on ``task``; nothing compiles.

    backend: the resolved rollout backend, "xla" or "pallas"
    (:func:`~ieho_jax.sim.kernel.resolve_backend` turns "auto" into one of them)."""
    name, strategy, hyper, record = build_strategy(algorithm, population_size, task.num_dims,
                                                   num_generations, hyperparams)
    return Plan(name, "strategy", strategy, None, hyper, record, task,
                strategy.population_size, strategy.num_generations, task.num_steps(),
                task.params(), population_mesh(devices), chunk_sizes(strategy.num_generations),
                backend=check_resolved(backend), factory=get_factory(algorithm),
                identity=algorithm_identity(algorithm))


def plan_gradient(name: str, tx, task: Task, num_starts: int, num_steps: int, *,
                  record: dict, space: str = "log") -> Plan:
    """The plan of a projected multi-start gradient run of the smooth surrogate."""
    if not task.objective.smooth or not task.controller.smooth:
        what = (f"objective {task.objective.name!r}" if not task.objective.smooth
                else f"controller {task.controller.name!r}")
        raise ValueError(f"{what} has no smooth surrogate for gradient tuning")
    num_starts = check_int("population_size", num_starts, 1)
    num_steps = check_int("num_generations", num_steps, 1)
    return Plan(name, "gradient", None, tx, (), record, task, num_starts, num_steps,
                task.num_steps(), task.params(), None, (num_steps,), space)


# ----------------------------------------------------------------------------------------
# Compilation cache (ahead of time, so compile time is measured apart from run time)

#: The most compiled programs the cache keeps (the least recently used is dropped).
CACHE_SIZE = 512
_COMPILED: collections.OrderedDict = collections.OrderedDict()


def _signature(args) -> tuple:
    leaves, tree = jax.tree.flatten(args)
    return (str(tree),) + tuple((jnp.shape(a), str(jnp.result_type(a))) for a in leaves)


def compiled(name: tuple, fn: Callable, *args, mesh=None):
    """``jit(fn)`` compiled for ``args``, cached under ``name`` + their shapes/dtypes.

    ``name`` must identify everything ``fn`` closes over (it holds the objects themselves).
    ``mesh``: a mesh spanning several processes (``jax.distributed``) replicates the outputs
    over it (every process holds them whole); otherwise ignored.
    Returns (compiled, seconds spent compiling; 0.0 on a cache hit).
    """
    out = replicated(mesh) if spans_processes(mesh) else None
    key = (name, _signature(args), bool(jax.config.jax_enable_x64), out is not None)
    hit = _COMPILED.get(key)
    if hit is not None:
        _COMPILED.move_to_end(key)
        return hit, 0.0
    start = time.perf_counter()
    jitted = jax.jit(fn) if out is None else jax.jit(fn, out_shardings=out)
    program = jitted.lower(*args).compile()
    seconds = time.perf_counter() - start
    _COMPILED[key] = program
    while len(_COMPILED) > CACHE_SIZE:
        _COMPILED.popitem(last=False)
    return program, seconds


def _mesh_id(mesh) -> tuple:
    return () if mesh is None else tuple(d.id for d in mesh.devices.flat)


def objective_fitness(task: Task, *, smooth: bool = False, noisy: bool = True,
                      backend: str = "xla") -> Callable:
    """``(key, values (P, D), params, num_steps) -> (P,)`` of the task's objective, called
    with the flags its declared capabilities allow (:meth:`~ieho_jax.Objective.bind`)."""
    return task.objective.bind(task.model, smooth=smooth, noisy=noisy,
                               backend=check_resolved(backend))


def population_fitness(plan: Plan, smooth: bool = False) -> Callable:
    """fitness(key, population (P, D), params) -> (P,), the population split over devices."""
    size = plan.population_size
    pad = (-size) % num_devices(plan.mesh)
    mesh, num_steps = plan.mesh, plan.num_steps
    # Without noise the rollout compiles without its noise path (about 20 % faster).
    if plan.constraints:
        objective = constrained_fitness(plan.task.model, plan.constraints, noisy=plan.noisy,
                                        backend=plan.backend)
    else:
        objective = objective_fitness(plan.task, smooth=smooth, noisy=plan.noisy,
                                      backend=plan.backend)
    if plan.backend == "pallas" and mesh is not None:
        objective = per_shard(objective, mesh)
    # The optimiser searches the task's search box: log dimensions are mapped to natural
    # units first (every dimension linear: no map, the program of earlier versions).
    to_natural = plan.task.to_natural if "log" in plan.task.scales else None

    def fitness(key, population, params):
        if to_natural is not None:
            population = to_natural(population)
        if pad:
            population = jnp.concatenate([population, jnp.repeat(population[-1:], pad, axis=0)])
        population = constrain_population(population, mesh)
        return objective(key, population, params, num_steps)[:size]

    return fitness


def per_shard(objective: Callable, mesh) -> Callable:
    """``objective`` run on each device's slice of the population
    (:func:`~ieho_jax.sharding.per_device`): a Pallas kernel is one custom call that XLA
    cannot split over devices by itself."""

    def fitness(key, population, params, num_steps):
        local = per_device(lambda k, pop, prm: objective(k, pop, prm, num_steps), mesh, 1, 3)
        return local(key, population, params)

    return fitness


def _run_name(plan: Plan, batched: bool) -> tuple:
    task = plan.task
    if plan.strategy is not None:
        # the factory too: a user's strategy may share a built-in's name and options
        ident = (plan.factory, plan.strategy.name, tuple(sorted(plan.strategy.options.items())))
    else:
        ident = (plan.tx, plan.space)
    return ("run", plan.kind, plan.algorithm, ident, plan.population_size,
            plan.num_generations, task.model, task.objective.name, task.objective.fitness,
            plan.noisy, plan.num_steps, _mesh_id(plan.mesh), batched, plan.backend,
            task.scales, plan.constraints)


def build_run(plan: Plan, batched: bool):
    """The plan's Run (run protocol), its fitness bound to the task's objective."""
    if plan.kind == "strategy":
        return make_run(population_fitness(plan), plan.strategy, batched=batched,
                        fitness_takes_key=True, fitness_takes_data=True)
    return _grad.make_gradient_run(population_fitness(plan, smooth=True), plan.tx,
                                   plan.population_size, space=plan.space, batched=batched,
                                   fitness_takes_key=True, fitness_takes_data=True)


def guard_run(plan: Plan, seeds: int = 1) -> None:
    """Refuse, before anything compiles, a run of ``seeds`` seeds whose history or rollouts
    would not fit in memory."""
    ndev = num_devices(plan.mesh)
    check_generations(plan.num_generations, seeds)
    guard_rollout(f"{plan.algorithm} run", plan.num_steps, -(-plan.population_size // ndev),
                  plan.params.dt.dtype, noisy=plan.noisy, devices=ndev, seeds=seeds,
                  grad=plan.kind == "gradient", realisations=plan.task.objective.realisations)


def run_generations(plan: Plan, keys, progress: Callable | None = None, checkpoint=None,
                    starts=None):
    """Run the plan's generations in chunks. keys: () or (S,) typed keys.

    checkpoint: a :class:`~ieho_jax.tuning.checkpoint.RunCheckpoint` or None; the run starts
    from its saved carry (if any) and saves the carry between chunks.
    starts: (P, D) starting points of a gradient run in search coordinates (None: uniform
    in the box).

    The optimiser searches the task's :attr:`~ieho_jax.Task.search_box` (log10 of the
    bounds of its log dimensions): the state's points (``best_solution`` ...) are in search
    coordinates; :func:`natural` converts them.

    Returns (state, history (G,) or (S, G) NumPy, compile seconds, run seconds).
    """
    batched = keys.ndim == 1
    guard_run(plan, keys.shape[0] if batched else 1)
    name = _run_name(plan, batched)
    dtype = plan.params.dt.dtype
    lower, upper = (jnp.asarray(b, dtype) for b in plan.task.search_box)
    run = build_run(plan, batched)
    if starts is None:
        init, compile_s = compiled(name + ("init",), run.init, keys, lower, upper, plan.hyper,
                                   mesh=plan.mesh)
        carry = init(keys, lower, upper, plan.hyper)
    else:
        starts = jnp.asarray(starts, dtype)
        init, compile_s = compiled(name + ("init", "starts"), run.init, keys, lower, upper,
                                   plan.hyper, starts, mesh=plan.mesh)
        carry = init(keys, lower, upper, plan.hyper, starts)
    history, done, run_s = [], 0, 0.0
    total = plan.num_generations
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
        chunk, c = compiled(
            name + ("chunk", n),
            lambda carry, hyper, data, n=n: run.run_chunk(carry, hyper, n, data),
            carry, plan.hyper, plan.params, mesh=plan.mesh,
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


def natural(plan: Plan, x) -> np.ndarray:
    """Points (..., D) of a run's state (search coordinates, e.g. ``state.best_solution``)
    in natural units, float64 NumPy: 10**x in the log dimensions, clipped into the task's
    box (against the rounding of 10**log10(bound)); the points themselves when every
    dimension is linear."""
    task = plan.task
    x = np.asarray(x, dtype=float)
    if "log" not in task.scales:
        return x
    lower, upper = task.box
    return np.clip(task.to_natural(x), lower, upper)


# ----------------------------------------------------------------------------------------
# Re-evaluation of winners (one fixed noise key, batches padded to EVAL_BATCH)


def _padded(values: np.ndarray, dtype) -> jax.Array:
    size = values.shape[0]
    return jnp.asarray(np.concatenate([values, np.repeat(values[-1:], (-size) % EVAL_BATCH, 0)]),
                       dtype)


def evaluate_values(values: np.ndarray, task: Task, dt: float | None = None,
                    backend: str = "xla"):
    """Metrics dicts of values (n, D) on the task at ``dt`` (default eval_dt); a metric that
    is unavailable (peak_error when T < 15 s) is None.

    backend: the resolved rollout backend ("xla" or "pallas").

    Returns (list of n dicts, compile seconds). One compiled program serves every small
    batch (padded to a multiple of EVAL_BATCH by repeating the last row).
    """
    dt = task.eval_dt if dt is None else dt
    num_steps = task.num_steps(dt)
    params = task.params(dt)
    model = task.model_at(dt)  # eval_dt refines the plant; the controller keeps control_dt
    g = _padded(np.asarray(values, float), params.dt.dtype)
    backend = check_resolved(backend)
    guard_rollout("re-evaluation", num_steps, g.shape[0], params.dt.dtype, noisy=True)
    fn, compile_s = compiled(
        ("metrics", model, num_steps, backend),
        lambda g, p, k: rollout_metrics(g, p, model, num_steps, k, backend=backend),
        g, params, eval_key(),
    )
    m = fn(g, params, eval_key())
    columns = {k: np.asarray(m[k]) for k in METRIC_NAMES + ("diverged",)}
    out = []
    for i in range(values.shape[0]):
        # an unavailable metric (NaN: peak_error when T < 15 s) is None, null in JSON
        row = unavailable_as_none({k: float(v[i]) for k, v in columns.items() if k != "diverged"})
        row["diverged"] = bool(columns["diverged"][i])
        out.append(row)
    return out, compile_s


#: The relative difference between the winner's fitness at eval_dt and at the tuning step above
#: which a result is flagged (the tuner may be exploiting the integration step).
DISCRETISATION_RTOL = 0.02


def discretisation_check(best: np.ndarray, task: Task, at_eval_dt: Mapping,
                         tuning_fitness: float | None = None, backend: str = "xla") -> dict:
    """How much the winner's fitness moves when the plant step is refined from dt to eval_dt.

    at_eval_dt: the winner's metrics at eval_dt (fixed noise key). The fitness at dt is
    ``tuning_fitness`` where that is the same number (a noise-free task: the tuning fitness
    is deterministic), else the winner re-evaluated at dt with the same fixed key, so noise
    cancels and only the step differs. Returns {"dt", "eval_dt", "fitness_at_dt",
    "fitness_at_eval_dt", "relative_difference", "flagged", "compile_time_s"}; flagged when
    the difference exceeds :data:`DISCRETISATION_RTOL`.
    """
    compile_s = 0.0
    if tuning_fitness is None:
        (at_dt,), compile_s = evaluate_values(np.asarray(best, float)[None], task, dt=task.dt,
                                              backend=backend)
        f_dt = at_dt["fitness"]
    else:
        f_dt = tuning_fitness
    f_eval = at_eval_dt["fitness"]
    finite = f_dt is not None and f_eval is not None and np.isfinite(f_dt) and np.isfinite(f_eval)
    rel = abs(f_eval - f_dt) / max(abs(f_dt), np.finfo(float).tiny) if finite else None
    return {"dt": task.dt, "eval_dt": task.eval_dt, "fitness_at_dt": f_dt,
            "fitness_at_eval_dt": f_eval, "relative_difference": rel,
            "flagged": bool(rel is not None and rel > DISCRETISATION_RTOL),
            "compile_time_s": compile_s}


def guard_reports(task: Task, rows: int, *, heldout: int | None = None,
                  record: bool = False) -> None:
    """Refuse, before a run compiles, the report of its ``rows`` winners when it would not
    fit: their re-evaluation at the task's eval_dt (:func:`evaluate_values`, in batches
    padded to EVAL_BATCH; ``record``: with trajectories, as a study's evaluation) and, with
    ``heldout``, the held-out ensemble of that many realisations (``tune``'s robust report,
    a study's held-out evaluation)."""
    num_steps = task.num_steps(task.eval_dt)
    dtype = task.params(task.eval_dt).dt.dtype
    batch = rows + (-rows) % EVAL_BATCH
    guard_rollout("re-evaluation", num_steps, batch, dtype, noisy=True, record=record)
    if heldout is not None:
        guard_rollout("held-out evaluation", num_steps, rows, dtype, noisy=True, record=True,
                      realisations=heldout, fewer=("a smaller {heldout}", "heldout"))


def exact_fitness(values: np.ndarray, task: Task):
    """The task objective's exact fitness of values (n, D) at the tuning dt, fixed key.

    Returns (fitness (n,) NumPy with non-finite values as +inf, compile seconds).
    """
    params = task.params()
    num_steps = task.num_steps()
    g = _padded(np.asarray(values, float), params.dt.dtype)
    guard_rollout("exact re-score", num_steps, g.shape[0], params.dt.dtype, noisy=True,
                  realisations=task.objective.realisations)
    objective = objective_fitness(task)
    fn, compile_s = compiled(
        ("exact", task.model, task.objective.name, task.objective.fitness, num_steps),
        lambda g, p, k: objective(k, g, p, num_steps), g, params, eval_key(),
    )
    out = np.asarray(sanitize_fitness(fn(g, params, eval_key())), float)
    return out[: values.shape[0]], compile_s
