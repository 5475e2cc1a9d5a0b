"""Large sweeps: algorithms x hyper-parameter grids x scenarios x seeds, streamed to disk.

:func:`sweep` runs every combination and appends one JSON-lines record per finished run to
one file. Runs that share shapes share compiled programs:

* all seeds of one (algorithm, grid point, scenario) run as ONE seed-vmapped compiled call;
* numeric hyper-parameters (IEHO gamma, beta, r0; PSO w, c1, c2, ...) are traced, so every
  grid point of an algorithm reuses that call's compiled program (only static options such
  as ``num_clans``, a new scenario or a new seed count compile again).

Records are appended to the file as each batch finishes; a rerun with the same file skips
the runs already there, and concurrent sweeps of one file on one machine take turns batch by
batch under the file's lock. The file format, its repair and its guarantees are those of the
record store, :mod:`ieho_jax.tuning.records`.
"""

from __future__ import annotations

import itertools
import json
import os
import time
from typing import Any, Callable, Iterable, Mapping, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from ieho_jax.optimizers.registry import algorithm_name, get_factory, static_option_names
from ieho_jax.sharding import num_devices
from ieho_jax.sim.kernel import DEFAULT_BACKEND, check_backend
from ieho_jax.sim.task import make_task, option_names, task_options
from ieho_jax.tuning import engine, reliability
from ieho_jax.tuning import restarts as _restarts
from ieho_jax.tuning.budget import Budget
from ieho_jax.tuning.compare import check_algorithms, check_scenarios
from ieho_jax.tuning.records import (
    append_record,
    open_append,
    read_appended,
    read_records,
    record_ids,
    run_id,
)
from ieho_jax.tuning.tune import tune_config
from ieho_jax.util.checks import jsonable
from ieho_jax.util.errors import ParameterError, ParameterTypeError
from ieho_jax.util.files import check_out_file, locked
from ieho_jax.util.plugins import import_modules, with_imports
from ieho_jax.util.progress import progress_callback

# ----------------------------------------------------------------------------------------
# Validation


def grid_names(algorithm) -> tuple[list[str], list[str]]:
    """(numeric hyper-parameters, static options) an algorithm's grid may vary."""
    if _restarts.is_restart_algorithm(algorithm):
        return _restarts.grid_names(algorithm)
    numeric = list(get_factory(algorithm)(400, 3).default_params._fields)  # names only
    options = [k for k in static_option_names(algorithm) if k != "num_generations"]
    return numeric, options


def grid_points(algorithms: Sequence[str], grid: Mapping[str, Sequence] | None) -> dict:
    """{algorithm: [point dict, ...]}: the product of the grid names each algorithm has.

    A name no algorithm has is a ValueError (listing the valid names); an algorithm that has
    none of the names gets one point, its defaults.
    """
    grid = dict(grid or {})
    valid = {_restarts.name_of(a) or algorithm_name(a): sum(grid_names(a), [])
             for a in algorithms}
    known = set().union(*valid.values()) if valid else set()
    for name, values in grid.items():
        if name not in known:
            listing = "; ".join(f"{a}: {', '.join(v) or 'none'}" for a, v in valid.items())
            raise ValueError(f"unknown grid name {name!r} for {', '.join(valid)} "
                             f"(valid names: {listing})")
        if isinstance(values, (str, bytes)) or not isinstance(values, Iterable):
            raise ValueError(f"grid {name!r} must be a list of values, got {values!r}")
        values = list(values)
        if not values:
            raise ValueError(f"grid {name!r} has no values")
        if len({json.dumps(v) for v in values}) != len(values):
            raise ValueError(f"grid {name!r} repeats a value: {values}")
        grid[name] = values
    out = {}
    for a in valid:
        names = [n for n in grid if n in valid[a]]
        out[a] = [dict(zip(names, combo)) for combo in itertools.product(*(grid[n] for n in names))]
    return out


class SweepBatch(NamedTuple):
    """All seeds of one (algorithm, grid point, scenario): one compiled, seed-vmapped call."""

    algorithm: str
    point: dict  # the grid values of this batch
    scenario: str
    plan: Any  # engine.Plan
    configs: dict  # seed -> full run config
    ids: dict  # seed -> run_id


class SweepSetup(NamedTuple):
    """A validated sweep (nothing compiled): its batches, file and common settings."""

    out: str
    batches: tuple  # SweepBatch, ...
    seeds: tuple
    task: Any  # the common Task (each batch's plan holds its own scenario)
    config: dict  # the sweep's common settings (JSON)

    @property
    def tasks(self) -> tuple:
        """The batches (this field's former name, kept for code that reads it)."""
        return self.batches

    @property
    def num_runs(self) -> int:
        return len(self.batches) * len(self.seeds)


def prepare_sweep(
    out: str,
    algorithms: Sequence = ("ieho",),
    grid: Mapping[str, Sequence] | None = None,
    scenarios: Sequence = ("scenario1",),
    seeds: int | Iterable[int] = 1,
    *,
    population_size: int | None = None,
    num_generations: int | None = None,
    budget: Budget | None = None,
    hyperparams: Mapping[str, Mapping[str, Any]] | None = None,
    devices=None,
    part: tuple[int, int] | None = None,
    task=None,
    backend: str = DEFAULT_BACKEND,
    imports: Sequence[str] | None = None,
    max_evaluations: int | None = None,
    **task_opts,
) -> SweepSetup:
    """Check every input of :func:`sweep` and that ``out`` is writable; nothing compiles.

    ``part=(i, n)`` keeps every n-th (algorithm, grid point, scenario) batch starting at the
    i-th: n processes (hosts) given parts 0..n-1 run disjoint shares of one sweep, each to
    its own file (e.g. ``part=(jax.process_index(), jax.process_count())``). ``imports``:
    modules imported first (they register user values); recorded in every run's config.
    """
    imports = import_modules(imports)  # before any name is looked up in a registry
    if not isinstance(out, (str, os.PathLike)):
        raise ParameterTypeError(f"{{out}} must be a file path, got {out!r}", "out")
    out = os.fspath(out)
    algorithms = check_algorithms(algorithms)
    check_backend(backend)
    # a scenario named twice is tuned on once (as compare evaluates it once)
    scenarios = tuple(dict.fromkeys(check_scenarios(scenarios)))
    restart = [a for a in algorithms if _restarts.is_restart_algorithm(a)]
    if restart:
        _restarts.check_restart_budget(restart[0], num_generations, max_evaluations)
    if max_evaluations is not None and not all(_restarts.is_restart_algorithm(a)
                                               for a in algorithms):
        # G = max_evaluations // P for the fixed-P algorithms
        num_generations = _restarts.fixed_generations(
            Budget.of(budget, population_size=population_size).population_size,
            num_generations, max_evaluations)
    budget = Budget.of(budget, population_size=population_size,
                       num_generations=num_generations, seeds=seeds)
    seeds = budget.seeds
    if part is not None:
        try:
            index, count = (int(v) for v in part)
        except (TypeError, ValueError):
            raise ParameterError(f"{{part}} must be a pair (index, count), got {part!r}",
                                 "part") from None
        if not 0 <= index < count:
            raise ParameterError(f"{{part}} must satisfy 0 <= index < count, got {part!r}",
                                 "part")
    opts, unknown = task_options(task_opts)
    if unknown:
        raise TypeError(f"unknown option(s) {', '.join(sorted(unknown))} for sweep; task "
                        f"options are {', '.join(option_names())}")
    if "scenario" in opts:
        raise TypeError("sweep tunes on every scenario of scenarios=[...]; scenario= is not used")
    the_task = make_task(task, scenario=scenarios[0], **opts)
    backend = engine.task_backend(backend, the_task)
    names = [_restarts.name_of(a) or algorithm_name(a) for a in algorithms]
    fixed = dict(hyperparams or {})
    stray = sorted(set(fixed) - set(names))
    if stray:
        raise ValueError(f"hyper-parameters given for algorithm(s) not swept: {stray}")
    points = grid_points(algorithms, grid)
    batches = []
    for a, name in zip(algorithms, names):
        for point in points[name]:
            overlap = set(point) & set(fixed.get(name, {}))
            if overlap:
                raise ValueError(f"{name}: {sorted(overlap)} both fixed and swept")
            hp = {**fixed.get(name, {}), **point}
            for sc in scenarios:
                extra = {}
                if _restarts.is_restart_algorithm(a):
                    plan = _restarts.plan_restart(a, the_task.replace(scenario=sc),
                                                  max_evaluations, hp, backend)
                    extra = {"max_evaluations": max_evaluations}
                else:
                    plan = engine.plan_strategy(a, the_task.replace(scenario=sc),
                                                budget.population_size, budget.num_generations,
                                                hp, devices, backend)
                configs, ids = {}, {}
                for s in seeds:
                    configs[s] = tune_config(plan, s, imports, **extra)
                    ids[s] = run_id(configs[s])
                batches.append(SweepBatch(name, jsonable(point), sc, plan, configs, ids))
    reliability.guard_reevaluation(the_task, len(seeds))
    batches_all = batches
    if part is not None:
        batches = batches[index::count]
        if not batches:
            n = len(batches_all)
            raise ValueError(f"part {index}/{count} of this sweep holds no runs (the sweep has "
                             f"{n} batch{'es' if n != 1 else ''} of seeds: use at most that "
                             "many parts)")
    # The output file last: every other input error comes first, and nothing is created. A
    # file there must be a sweep's records (read now: a wrong file fails before compiling).
    check_out_file(out, "sweep output", "sweep.jsonl")
    read_records(out, repair=False, warn=False)
    common = jsonable({"algorithms": names, "grid": dict(grid or {}),
                       "scenarios": list(scenarios), "seeds": list(seeds),
                       "population_size": budget.population_size,
                       "num_generations": budget.num_generations,
                       "part": None if part is None else [index, count],
                       "task": the_task.to_config(),
                       **({"max_evaluations": max_evaluations}
                          if max_evaluations is not None else {})})
    common = with_imports(common, imports)
    return SweepSetup(out, tuple(batches), seeds, the_task, common)


# ----------------------------------------------------------------------------------------
# Running


def run_sweep(
    setup: SweepSetup,
    *,
    progress: bool | Callable | None = None,
    on_batch: Callable[[str, list], None] | None = None,
) -> list[dict]:
    """Run a prepared sweep, appending one record per run to ``setup.out``.

    Records already in the file (same ``run_id``) are skipped; each batch is re-checked
    against the file, run and appended under the file's lock, so a concurrent sweep of the
    same file on this machine never runs it again. ``on_batch(label, records)``
    is called after each (algorithm, grid point, scenario) batch has been written;
    ``progress``: None/False, True (a tqdm bar per batch) or ``progress(label, done, total,
    best)`` between chunks. Returns the sweep's records in batch then seed order.
    """
    existing: dict = {}
    fd = open_append(setup.out)
    first, offset = True, 0
    try:
        for batch in setup.batches:
            # Under the file's lock: read what every writer has appended so far, skip those
            # runs, run the rest and append them. A concurrent sweep of the same file waits
            # here and then finds this batch done: each run is written once.
            with locked(fd):
                size = os.fstat(fd).st_size
                if first or size < offset:  # the whole file (again, if it was cut)
                    found = read_records(setup.out, repair=True, warn=first, _locked_fd=fd)
                    offset = os.fstat(fd).st_size
                elif size > offset:  # only what the other writers appended since
                    found, offset = read_appended(setup.out, fd, offset, size)
                else:
                    found = []
                for r in found:
                    for rid in record_ids(r):
                        existing.setdefault(rid, r)
                first = False
                missing = [s for s in setup.seeds if batch.ids[s] not in existing]
                if not missing:
                    continue
                label, records = _run_batch(batch, missing, progress, fd)
                offset = os.fstat(fd).st_size  # our own lines: already known
            for record in records:
                existing[record["run_id"]] = record
            if on_batch is not None:
                on_batch(label, records)
    finally:
        os.close(fd)
    return [existing[batch.ids[s]] for batch in setup.batches for s in setup.seeds]


def _run_batch(batch: SweepBatch, missing: list, progress, fd: int) -> tuple[str, list]:
    """Run the missing seeds of one batch (one compiled call); append their records."""
    label = _label(batch, len(missing))
    if callable(progress):
        def callback(d, n, b, lab=label):
            progress(lab, d, n, b)

        def close():
            pass
    else:
        callback, close = progress_callback(progress, label)
    extra: list = [{} for _ in missing]
    if batch.plan.kind == "restart":  # one host-looped restart run per seed
        try:
            runs = _restarts.run_restart_seeds(batch.plan, missing, callback)
        finally:
            close()
        winners = np.stack([r["best"] for r in runs])
        best_fitness = np.asarray([r["best_fitness"] for r in runs], dtype=float)
        history = [r["history"] for r in runs]
        compile_s, run_s = 0.0, sum(r["run_s"] for r in runs)
        extra = [{"num_evaluations": r["evaluations"], "restarts": r["restarts"]}
                 for r in runs]
    else:
        keys = jnp.stack([jax.random.key(s) for s in missing])
        try:
            state, history, compile_s, run_s = engine.run_generations(batch.plan, keys,
                                                                      callback)
        finally:
            close()
        winners = engine.natural(batch.plan, state.best_solution)
        best_fitness = np.asarray(state.best_fitness, dtype=float)
    rows, c = engine.evaluate_values(winners, batch.plan.task, backend=batch.plan.backend)
    compile_s += c
    reevaluations, c = reliability.reevaluate(winners, batch.plan.task, with_compile_time=True)
    compile_s += c
    records = []
    for i, s in enumerate(missing):
        record = {
            "run_id": batch.ids[s],
            "algorithm": batch.algorithm,
            "scenario": batch.scenario,
            "seed": s,
            "grid": batch.point,
            "objective": batch.plan.task.objective.name,
            "tuned": list(batch.plan.task.tuned),
            "best_gains": winners[i].tolist(),
            "best_fitness": float(best_fitness[i]),
            "history": history[i].tolist(),
            "metrics": rows[i],
            "on_bound": reliability.bound_report(winners[i], batch.plan.task),
            "reevaluation": reevaluations[i],
            "num_evaluations": (None if batch.plan.kind == "restart" else
                                batch.plan.population_size * batch.plan.num_generations),
            "run_time_s": run_s / len(missing),
            "batch_run_time_s": run_s,
            "batch_compile_time_s": compile_s,
            "batch_seeds": list(missing),
            "num_devices": num_devices(batch.plan.mesh),
            "backend": batch.plan.backend,
            "finished_at": time.time(),
            "config": batch.configs[s],
            **extra[i],
        }
        append_record(fd, record)
        records.append(record)
    return label, records


def _label(batch: SweepBatch, n: int) -> str:
    point = " ".join(f"{k}={v}" for k, v in batch.point.items())
    return f"{batch.algorithm}{' ' + point if point else ''} {batch.scenario} x{n} seeds"


def sweep(
    out: str,
    algorithms: Sequence[str] = ("ieho",),
    grid: Mapping[str, Sequence] | None = None,
    scenarios: Sequence[str] = ("scenario1",),
    seeds: int | Iterable[int] = 1,
    *,
    progress: bool | Callable | None = None,
    on_batch: Callable[[str, list], None] | None = None,
    **kwargs,
) -> list[dict]:
    """Tune every algorithm x grid point x scenario x seed; stream the records to ``out``.

    Args:
      out: a ``.jsonl`` file; created if missing, appended to (and resumed from) if not.
      algorithms: registry names ("ieho", "eho", "pso", "gwo") or strategy factories.
      grid: {name: [values]}: hyper-parameters (e.g. ``{"gamma": [0.3, 0.5], "w": [0.5,
        0.7]}``) or static options (``num_clans``); each algorithm sweeps the product of the
        names it has and ignores the others; a name no algorithm has is a ValueError.
      scenarios: tuning scenarios; each run's metrics are re-evaluated on its own scenario
        at ``eval_dt``.
      seeds: a count N (seeds 0..N-1) or a list of ints.
      progress, on_batch: see :func:`run_sweep`.
      **kwargs: population_size, num_generations (or budget=, a
        :class:`~ieho_jax.tuning.budget.Budget`), hyperparams ({algorithm: {name: value}}
        held fixed), devices, backend ("auto", "xla" or "pallas", as in
        :func:`~ieho_jax.tuning.tune.tune`), part (see :func:`prepare_sweep`), task, and
        every setting of :class:`~ieho_jax.Task` (objective, dt, eval_dt, bounds,
        controller, tuned, T, robot, ...).

    Returns:
      One record per run (also the lines of ``out``): ``run_id, algorithm, scenario, seed,
      grid, objective, best_gains, best_fitness, history, metrics, on_bound, reevaluation,
      num_evaluations, run_time_s`` (batch time / seeds), batch timings, ``num_devices``,
      ``finished_at`` and ``config`` (``ieho_jax.tune(**config)`` reruns that run alone).
      ``on_bound`` and ``reevaluation`` are those of :class:`~ieho_jax.TuneResult`
      (:mod:`ieho_jax.tuning.reliability`); lines of earlier versions lack them. Every
      input, and that ``out`` is writable, is checked before anything compiles.
    """
    setup = prepare_sweep(out, algorithms, grid, scenarios, seeds, **kwargs)
    return run_sweep(setup, progress=progress, on_batch=on_batch)
