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

``executor=`` (any :class:`concurrent.futures.Executor`: a ``ProcessPoolExecutor`` with the
spawn start method, Dask's ``Client.get_executor()``, ...) runs each missing batch as one
task, :func:`run_batch_remote`, which rebuilds the batch from its JSON config in the worker
and returns its records; the calling process alone appends them to the file, under the same
lock, as the tasks finish. A task that fails (a killed worker) is reported by
:class:`SweepError` once every other task has finished and been written; rerunning the same
sweep runs only the missing runs.
"""

from __future__ import annotations

import concurrent.futures
import itertools
import json
import os
import pickle
import time
from typing import Any, Callable, Iterable, Mapping, NamedTuple, Sequence

import jax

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
from ieho_jax.util.processes import alone, process_count, process_index, writer_choice
from ieho_jax.util.progress import ProgressBar, progress_callback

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
    devices: Any = None  # the devices= given (None: all local devices)
    imports: tuple = ()  # the user modules imported for the sweep (workers import them too)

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
    its own file (e.g. ``part=(jax.process_index(), jax.process_count())``); under
    ``jax.distributed`` each then runs alone on its own devices
    (:func:`ieho_jax.util.processes.alone`) and writes its own file. ``imports``:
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
    num_generations = _restarts.budget_generations(algorithms, budget, population_size,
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
        if devices is None and process_count() > 1:
            devices = jax.local_devices()  # each process its own share, on its own devices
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
    return SweepSetup(out, tuple(batches), seeds, the_task, common, devices, imports)


# ----------------------------------------------------------------------------------------
# Running


class SweepError(RuntimeError):
    """Batches of a sweep run on an executor failed (a worker died, a task raised).

    Raised once every other batch has finished and its records are in the file (whole
    lines: the file stays a valid record store); rerunning the same sweep runs only the
    missing runs. ``failures`` holds ``(label, exception)`` per failed batch.
    """

    def __init__(self, message: str, failures: list):
        super().__init__(message)
        self.failures = failures


class _Store:
    """The records file of one sweep run, open for appending, and the runs known in it."""

    def __init__(self, path: str):
        self.path = path
        self.fd = open_append(path)
        self.existing: dict = {}
        self.first, self.offset = True, 0

    def refresh(self) -> None:
        """Read what every writer has appended since the last call (call under the lock)."""
        fd = self.fd
        size = os.fstat(fd).st_size
        if self.first or size < self.offset:  # the whole file (again, if it was cut)
            found = read_records(self.path, repair=True, warn=self.first, _locked_fd=fd)
            self.offset = os.fstat(fd).st_size
        elif size > self.offset:  # only what the other writers appended since
            found, self.offset = read_appended(self.path, fd, self.offset, size)
        else:
            found = []
        for r in found:
            for rid in record_ids(r):
                self.existing.setdefault(rid, r)
        self.first = False

    def missing(self, batch: SweepBatch, seeds) -> list:
        """The seeds of ``batch`` not in the file (under jax.distributed: process 0's view,
        the same on every process)."""
        return writer_choice(seeds, [batch.ids[s] not in self.existing for s in seeds])

    def append(self, records: list) -> list:
        """Append the records not in the file yet (call under the lock, after refresh);
        returns the records of the file for these runs."""
        out = []
        for record in records:
            rid = record["run_id"]
            if rid not in self.existing:  # another writer may have finished it meanwhile
                append_record(self.fd, record)
                self.existing[rid] = record
            out.append(self.existing[rid])
        self.offset = os.fstat(self.fd).st_size  # our own lines: already known
        return out

    def close(self) -> None:
        os.close(self.fd)


def run_sweep(
    setup: SweepSetup,
    *,
    progress: bool | Callable | None = None,
    on_batch: Callable[[str, list], None] | None = None,
    executor: concurrent.futures.Executor | None = None,
) -> list[dict]:
    """Run a prepared sweep, appending one record per run to ``setup.out``.

    Records already in the file (same ``run_id``) are skipped; each batch is re-checked
    against the file, run and appended under the file's lock, so a concurrent sweep of the
    same file on this machine never runs it again. ``on_batch(label, records)``
    is called after each (algorithm, grid point, scenario) batch has been written;
    ``progress``: None/False, True (a tqdm bar per batch) or ``progress(label, done, total,
    best)`` between chunks. Returns the sweep's records in batch then seed order.

    ``executor``: a :class:`concurrent.futures.Executor` (e.g. ``ProcessPoolExecutor(
    mp_context=multiprocessing.get_context("spawn"))`` or dask.distributed's
    ``Client.get_executor()``); None runs the batches here, one after the other. With an
    executor, every batch missing from the file is submitted at once as one task
    (:func:`run_batch_remote`); this process appends each task's records under the file's
    lock as it completes (a run another writer appended meanwhile is not written twice) and
    ``on_batch`` is called then; ``progress`` is then called (True: a bar) per finished
    batch, ``progress(label, batches_done, batches, best)``. A failed task raises
    :class:`SweepError` after all the others have been written. The executor is not shut
    down.
    """
    if executor is not None:
        return _run_on_executor(setup, executor, progress, on_batch)
    # a part under jax.distributed: this process's own share, run and written by itself
    with alone(setup.config.get("part") is not None):
        return _run_sweep(setup, progress, on_batch)


def _run_sweep(setup: SweepSetup, progress, on_batch) -> list[dict]:
    store = _Store(setup.out)
    try:
        for batch in setup.batches:
            # Under the file's lock: read what every writer has appended so far, skip those
            # runs, run the rest and append them. A concurrent sweep of the same file waits
            # here and then finds this batch done: each run is written once.
            with locked(store.fd):
                store.refresh()
                missing = store.missing(batch, setup.seeds)
                if not missing:
                    continue
                label = _label(batch, len(missing))
                records = store.append(_batch_records(batch, missing, progress, label))
            if on_batch is not None:
                on_batch(label, records)
    finally:
        store.close()
    unseen = [batch.ids[s] for batch in setup.batches for s in setup.seeds
              if batch.ids[s] not in store.existing]
    if unseen:  # another process ran them: this one cannot read the file process 0 resumed
        raise ValueError(f"process {process_index()} cannot read the finished runs of "
                         f"{setup.out!r} that process 0 found there (run {unseen[0]}): put the "
                         "sweep file on a file system every process reads")
    return [store.existing[batch.ids[s]] for batch in setup.batches for s in setup.seeds]


def _batch_records(batch: SweepBatch, missing: list, progress, label: str) -> list[dict]:
    """Run the missing seeds of one batch (one compiled call); their records."""
    if callable(progress):
        def callback(d, n, b, lab=label):
            progress(lab, d, n, b)

        def close():
            pass
    else:
        callback, close = progress_callback(progress, label)
    winners, best_fitness, history, compile_s, run_s, extra = _restarts.run_plan_seeds(
        batch.plan, missing, callback, close)
    rows, c = engine.evaluate_values(winners, batch.plan.task, backend=batch.plan.backend)
    compile_s += c
    reevaluations, c = reliability.reevaluate(winners, batch.plan.task, with_compile_time=True)
    compile_s += c
    records = []
    for i, s in enumerate(missing):
        records.append({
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
        })
    return records


# ----------------------------------------------------------------------------------------
# Running on an executor: one task per batch, the records appended here


def batch_spec(setup: SweepSetup, batch: SweepBatch, seeds: Sequence[int]) -> dict:
    """What :func:`run_batch_remote` needs to run ``seeds`` of ``batch`` in another process:
    the runs' JSON configs and ids, the rollout backend, ``devices`` (None or a count: the
    worker's own devices), the user modules to import and the optimiser (its registered
    name, or the factory itself when it is not registered: it must then pickle)."""
    factory = batch.plan.factory
    try:
        registered = (batch.plan.kind == "restart"
                      or get_factory(batch.plan.algorithm) is factory)
    except ValueError:
        registered = False
    return {
        "algorithm": batch.plan.algorithm if registered else factory,
        "point": batch.point,
        "scenario": batch.scenario,
        "seeds": [int(s) for s in seeds],
        "configs": {int(s): batch.configs[s] for s in seeds},
        "ids": {int(s): batch.ids[s] for s in seeds},
        "backend": batch.plan.backend,
        "devices": setup.devices,
        "imports": list(setup.imports),
    }


def _rebuild(spec: Mapping) -> SweepBatch:
    """The batch of a :func:`batch_spec`, rebuilt from its configs (nothing compiles); a
    RuntimeError when the rebuilt runs are not the ones recorded (other run ids)."""
    imports = import_modules(spec["imports"])
    seeds = list(spec["seeds"])
    config = spec["configs"][seeds[0]]
    extra = {}
    if _restarts.is_restart_algorithm(spec["algorithm"]):
        extra = {"max_evaluations": config["max_evaluations"]}
        plan = _restarts.plan_restart(spec["algorithm"], make_task(config["task"]),
                                      config["max_evaluations"], config["hyperparams"],
                                      spec["backend"])
    else:
        plan = engine.plan_strategy(spec["algorithm"], make_task(config["task"]),
                                    config["population_size"], config["num_generations"],
                                    config["hyperparams"], spec["devices"], spec["backend"])
    for s in seeds:
        if run_id(tune_config(plan, s, imports, **extra)) != spec["ids"][s]:
            raise RuntimeError(
                f"the sweep batch {spec['algorithm']!r} {spec['point']} on {spec['scenario']} "
                "rebuilt from its config is another run in this process (another ieho_jax "
                "version, or plug-in modules that register other values?)")
    return SweepBatch(plan.algorithm, spec["point"], spec["scenario"], plan,
                      dict(spec["configs"]), dict(spec["ids"]))


def run_batch_remote(spec: Mapping) -> list[dict]:
    """Run one sweep batch in this process (an executor's worker) and return its records.

    ``spec`` is a :func:`batch_spec`: the worker imports its modules, rebuilds the batch's
    task and optimiser from the recorded configs, checks that they are the same runs (same
    run ids), runs all its seeds as one compiled call and returns one record per seed, as
    a serial sweep writes them. It writes no file: the sweep's caller appends the records.
    Compiled programs stay cached in the worker, so the grid points of one algorithm that a
    worker runs compile once there.
    """
    batch = _rebuild(spec)
    seeds = list(spec["seeds"])
    return _batch_records(batch, seeds, None, _label(batch, len(seeds)))


def _check_executor(executor, setup: SweepSetup) -> None:
    if not isinstance(executor, concurrent.futures.Executor):
        raise ParameterTypeError(
            f"{{executor}} must be a concurrent.futures.Executor (e.g. ProcessPoolExecutor, "
            f"or dask.distributed's Client.get_executor()), got {type(executor).__name__}",
            "executor")
    devices = setup.devices
    if devices is not None and not (isinstance(devices, int) and not isinstance(devices, bool)):
        raise ParameterError(f"with an {{executor}}, devices must be None or a count (each "
                             f"worker uses its own devices), got {devices!r}", "executor")


def _check_spec(spec: dict, label: str) -> None:
    """A ParameterError, before anything is submitted, when a batch cannot be sent."""
    if not isinstance(spec["algorithm"], str):
        try:
            pickle.dumps(spec["algorithm"])
        except Exception as exc:
            raise ParameterError(
                f"{label}: the optimiser factory {spec['algorithm']!r} cannot be sent to an "
                f"{{executor}}'s workers ({type(exc).__name__}: {exc}); register it in a "
                "module and pass that module in imports=", "executor") from None
    _rebuild(spec)


def _run_on_executor(setup: SweepSetup, executor, progress, on_batch) -> list[dict]:
    _check_executor(executor, setup)
    for batch in setup.batches:  # every batch can be sent: checked before the file is opened
        _check_spec(batch_spec(setup, batch, setup.seeds), _label(batch, len(setup.seeds)))
    store = _Store(setup.out)
    try:
        with locked(store.fd):
            store.refresh()
        todo = []
        for batch in setup.batches:
            missing = store.missing(batch, setup.seeds)
            if missing:
                todo.append((_label(batch, len(missing)), batch_spec(setup, batch, missing)))
        report, close_bar = _batch_bar(progress, len(todo))
        futures = {}
        try:
            for label, spec in todo:
                futures[executor.submit(run_batch_remote, spec)] = label
            failures, done, best = [], 0, float("inf")
            for future in concurrent.futures.as_completed(futures):
                label = futures[future]
                try:
                    records = future.result()
                except Exception as exc:  # a killed worker, a task that raised
                    failures.append((label, exc))
                    continue
                with locked(store.fd):
                    store.refresh()
                    records = store.append(records)
                done += 1
                best = min([best] + [r["best_fitness"] for r in records])
                if report is not None:
                    report(label, done, len(todo), best)
                if on_batch is not None:
                    on_batch(label, records)
        except BaseException:
            for future in futures:  # interrupted: what has not started will not
                future.cancel()
            raise
        finally:
            close_bar()
    finally:
        store.close()
    if failures:
        shown = "; ".join(f"{label}: {_one_line(exc)}" for label, exc in failures[:3])
        more = f"; and {len(failures) - 3} more" if len(failures) > 3 else ""
        raise SweepError(
            f"{len(failures)} of {len(todo)} sweep batch{'es' if len(todo) != 1 else ''} failed "
            f"on the executor ({shown}{more}); the records of the others are in {setup.out}: "
            "run the same sweep again to run only the missing runs", failures)
    return [store.existing[batch.ids[s]] for batch in setup.batches for s in setup.seeds]


def _one_line(exc: BaseException, limit: int = 300) -> str:
    text = " ".join(f"{type(exc).__name__}: {exc}".split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _batch_bar(progress, total: int):
    """(report or None, close) over the executor's finished batches: ``progress`` itself
    when callable, a bar of ``total`` batches for progress=True (open at once)."""
    if callable(progress):
        return progress, lambda: None
    if progress and total:
        bar = ProgressBar("sweep", unit="batch")
        bar(0, total)
        return (lambda label, done, n, best: bar(done, n, best)), bar.close
    return None, lambda: None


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
    executor: concurrent.futures.Executor | None = None,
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
      executor: None (run here) or a :class:`concurrent.futures.Executor`: each
        (algorithm, grid point, scenario) batch runs as one task on it and this process
        appends the records (see :func:`run_sweep`); e.g. ``ProcessPoolExecutor(2,
        mp_context=multiprocessing.get_context("spawn"))`` or, with ``dask[distributed]``,
        ``Client("tcp://host:8786").get_executor()``.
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
    return run_sweep(setup, progress=progress, on_batch=on_batch, executor=executor)
