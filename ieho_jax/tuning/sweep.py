"""Large sweeps: algorithms x hyper-parameter grids x scenarios x seeds, streamed to disk.

:func:`sweep` runs every combination and appends one JSON-lines record per finished run to
one file. Runs that share shapes share compiled programs:

* all seeds of one (algorithm, grid point, scenario) run as ONE seed-vmapped compiled call;
* numeric hyper-parameters (IEHO gamma, beta, r0; PSO w, c1, c2, ...) are traced, so every
  grid point of an algorithm reuses that call's compiled program (only static options such
  as ``num_clans``, a new scenario or a new seed count compile again).

The file is append-only. Each record is one line written by a single ``os.write`` on a
file opened with ``O_APPEND``, then ``fsync``: an interrupted sweep leaves whole lines and at
worst one partial trailing line, which the next run cuts off (:func:`read_records`). A rerun
with the same file skips every run whose ``run_id`` is already there: the id is a hash of the
run's full configuration (``record["config"]``, which ``ieho_jax.tune(**config)`` reruns), so
a record is only reused by the run that produced it. A line that is not a valid record
(corrupt, a record with missing keys or wrong values) is reported and its run redone.

Several processes on one machine may write one file: each batch is checked against the file
and run under an exclusive ``fcntl.flock`` of the file (a kernel lock, released however the
process ends), so concurrent sweeps take turns batch by batch and write every run once.
Locks are not reliable on network file systems (NFS, SMB, ...): there, and to run shares of a
sweep in parallel, give each process its own file (``part=``, one ``--out`` per process).
"""

from __future__ import annotations

import hashlib
import itertools
import json
import os
import time
from typing import Any, Callable, Iterable, Mapping, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from ieho_jax.optimizers.registry import (
    algorithm_name,
    get_optimizer,
    static_option_names,
)
from ieho_jax.sharding import num_devices
from ieho_jax.sim.kernel import DEFAULT_BACKEND, resolve_backend
from ieho_jax.sim.task import make_task, option_names, task_options
from ieho_jax.tuning import engine
from ieho_jax.tuning.budget import Budget
from ieho_jax.tuning.compare import check_algorithms, check_scenarios
from ieho_jax.tuning.compat import upgrade_run_config
from ieho_jax.tuning.tune import tune_config
from ieho_jax.util import schema
from ieho_jax.util.checks import jsonable
from ieho_jax.util.files import check_out_file, locked, try_lock, unlock, warn_file
from ieho_jax.util.progress import progress_callback
from ieho_jax.util.schema import shortest_float32

# ----------------------------------------------------------------------------------------
# The JSON-lines file


def check_record(record) -> str | None:
    """What is wrong with one sweep line's record (None: nothing): keys, types, finite
    numbers and shapes (one gain per tuned name, one history value per generation)."""
    finite = schema.number()
    why = schema.fields(record, {
        "run_id": schema.text(),
        "algorithm": schema.text(),
        "scenario": schema.text(),
        "seed": schema.integer(0),
        "grid": schema.mapping(),
        "best_gains": schema.sequence(finite, min_length=1),
        "best_fitness": finite,
        "history": schema.sequence(finite, min_length=1),
        "metrics": schema.mapping(schema.one_of(schema.number(finite=False, optional=True),
                                                schema.boolean)),
        "config": schema.mapping(),
    }, {
        "tuned": schema.sequence(schema.text()),
        "objective": schema.text(),
        "num_evaluations": schema.integer(0),
        "run_time_s": finite,
        "batch_run_time_s": finite,
        "batch_compile_time_s": finite,
        "batch_seeds": schema.sequence(schema.integer(0)),
        "num_devices": schema.integer(1),
        "finished_at": finite,
    })
    if why:
        return why
    if len(record.get("tuned") or record["best_gains"]) != len(record["best_gains"]):
        return f"best_gains holds {len(record['best_gains'])} values for tuned {record['tuned']}"
    generations = record["config"].get("num_generations")
    if schema.is_int(generations) and len(record["history"]) != generations:
        return f"history holds {len(record['history'])} values, not {generations}"
    if record["config"].get("seed", record["seed"]) != record["seed"]:
        return "seed differs from its config's"
    return None


def _is_record_line(line: bytes) -> bool:
    return line.lstrip().startswith(b"{")


def read_records(path: str, repair: bool = True, *, warn: bool = True,
                 _locked_fd: int | None = None) -> list[dict]:
    """The valid records of a sweep file, each run once ([] if the file does not exist).

    * A trailing partial line (an append cut short by a crash) is dropped and, with
      ``repair``, cut off the file so the next append starts on a fresh line (only while no
      other process is appending: the cut is made under the file's lock).
    * A line that is not a valid record (not JSON, not an object, missing keys, wrong types,
      non-finite numbers, wrong shapes) is left out with a
      :class:`~ieho_jax.util.files.FileWarning` naming the file and the line: its run is
      redone by the next sweep. A file none of whose lines is a record (random bytes, another
      kind of file) is a ValueError.
    * A run found twice (concurrent writers of an earlier version) counts once (the first),
      with one warning.
    """
    try:
        with open(path, "rb") as f:
            data = f.read()
    except FileNotFoundError:
        return []
    except IsADirectoryError:
        raise ValueError(f"sweep file {path!r} is a directory; give a file "
                         "(e.g. sweep.jsonl)") from None
    except OSError as exc:
        raise ValueError(f"cannot read sweep file {path!r}: {exc.strerror or exc}") from None
    keep = data.rfind(b"\n") + 1  # bytes up to and including the last newline
    tail = data[keep:]
    if tail and not _is_record_line(tail) and not data[:keep].strip():
        raise ValueError(f"{path!r} is not a sweep records file (it holds no JSON lines): "
                         "use another --out or delete it")
    if tail and repair:
        _cut_partial_line(path, len(data), keep, _locked_fd)
    records, bad, seen, dupes = [], [], set(), 0
    for record in _parse_lines(data[:keep], bad):
        if record["run_id"] in seen:
            dupes += 1
            continue
        seen.add(record["run_id"])
        records.append(record)
    if bad and not records and not any(_is_record_line(line) for line in data.split(b"\n")):
        raise ValueError(f"{path!r} is not a sweep records file (line {bad[0][0]} "
                         f"{bad[0][1]}): use another --out or delete it")
    if warn and tail:
        warn_file(f"{path}: dropped a partial last line (an interrupted append); its run is "
                  "redone")
    if warn and bad:
        where = "; ".join(f"line {i} {why}" for i, why in bad[:3])
        warn_file(f"{path}: left out {len(bad)} bad line(s) ({where}"
                  f"{' ...' if len(bad) > 3 else ''}); their runs are redone")
    if warn and dupes:
        warn_file(f"{path}: {dupes} duplicate line(s) of runs already in the file (two "
                  "sweeps wrote it at once); each run is counted once")
    return records


def _parse_lines(data: bytes, bad: list) -> list[dict]:
    """The valid records of whole lines ``data``; (line number, reason) of the others are
    added to ``bad``."""
    records = []
    for i, line in enumerate(data.split(b"\n"), 1):
        if not line.strip():
            continue
        try:
            record = json.loads(line)
        except (json.JSONDecodeError, UnicodeDecodeError):
            why = "is not JSON"
        else:
            why = check_record(record)
        if why:
            bad.append((i, why))
        else:
            records.append(record)
    return records


def _read_appended(path: str, fd: int, offset: int, size: int) -> tuple[list[dict], int]:
    """The records appended to ``path`` beyond ``offset`` (its lock held on ``fd``) and the
    new offset. A partial last line there is a crashed writer's: cut off, with a warning."""
    try:
        with open(path, "rb") as f:
            f.seek(offset)
            data = f.read(size - offset)
    except OSError as exc:
        raise ValueError(f"cannot read sweep file {path!r}: {exc.strerror or exc}") from None
    keep = data.rfind(b"\n") + 1
    if keep < len(data):
        os.ftruncate(fd, offset + keep)
        warn_file(f"{path}: dropped a partial last line (an interrupted append); its run is "
                  "redone")
    return _parse_lines(data[:keep], []), offset + keep


def _cut_partial_line(path: str, size: int, keep: int, locked_fd: int | None) -> None:
    """Cut a crashed append's partial line, under the lock and only if it is still there
    (``locked_fd``: the caller's descriptor of ``path``, whose lock it holds)."""
    try:
        if locked_fd is not None:
            if os.fstat(locked_fd).st_size == size:
                os.ftruncate(locked_fd, keep)
            return
        fd = os.open(path, os.O_WRONLY)
    except OSError as exc:
        raise ValueError(f"cannot repair partial last line of {path!r}: "
                         f"{exc.strerror}") from None
    try:
        if not try_lock(fd):
            return  # another process is appending: it repairs under its lock first
        try:
            if os.fstat(fd).st_size == size:  # nothing appended since it was read
                os.ftruncate(fd, keep)
        finally:
            unlock(fd)
    except OSError as exc:
        raise ValueError(f"cannot repair partial last line of {path!r}: "
                         f"{exc.strerror}") from None
    finally:
        os.close(fd)


def open_append(path: str) -> int:
    """Open (create) ``path`` for atomic appends; a file descriptor. ValueError if unwritable."""
    check_out_file(path, "sweep output", "sweep.jsonl")
    try:
        return os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o666)
    except OSError as exc:
        raise ValueError(f"cannot write sweep output {path!r}: {exc.strerror or exc}") from None


def append_record(fd: int, record: Mapping) -> None:
    """Append ``record`` as one line: one os.write of the whole line, then fsync."""
    data = (json.dumps(record, separators=(",", ":"), allow_nan=True) + "\n").encode("utf-8")
    written = os.write(fd, data)
    while written < len(data):  # regular files write everything at once; be safe anyway
        written += os.write(fd, data[written:])
    os.fsync(fd)


def run_id(config: Mapping) -> str:
    """Stable id of a run: the first 16 hex digits of SHA-256 of its canonical config JSON."""
    text = json.dumps(config, sort_keys=True, separators=(",", ":"), allow_nan=True)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]


def record_ids(record: Mapping) -> list[str]:
    """The ids a stored record answers to: its own and, for an earlier format, the current one."""
    ids = [record.get("run_id")]
    config = record.get("config")
    if isinstance(config, Mapping) and "task" not in config:
        try:
            config = upgrade_run_config(config)
        except (KeyError, TypeError, ValueError, AttributeError):
            return ids  # a record this version cannot read back is simply not reused
    if isinstance(config, Mapping):
        # an earlier version stored hyper-parameters float32-rounded (0.8999999761581421):
        # the run of the value the user gave (0.9)
        ids.append(run_id(shortest_float32(dict(config))))
    return ids


# ----------------------------------------------------------------------------------------
# Validation


def grid_names(algorithm) -> tuple[list[str], list[str]]:
    """(numeric hyper-parameters, static options) an algorithm's grid may vary."""
    numeric = list(get_optimizer(algorithm).default_params._fields)
    options = [k for k in static_option_names(algorithm) if k != "num_generations"]
    return numeric, options


def grid_points(algorithms: Sequence[str], grid: Mapping[str, Sequence] | None) -> dict:
    """{algorithm: [point dict, ...]}: the product of the grid names each algorithm has.

    A name no algorithm has is a ValueError (listing the valid names); an algorithm that has
    none of the names gets one point, its defaults.
    """
    grid = dict(grid or {})
    valid = {algorithm_name(a): sum(grid_names(a), []) for a in algorithms}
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
    """A validated sweep (nothing compiled): its tasks, file and common settings."""

    out: str
    tasks: tuple  # SweepBatch, ...
    seeds: tuple
    task: Any  # the common Task (each batch's plan holds its own scenario)
    config: dict  # the sweep's common settings (JSON)

    @property
    def num_runs(self) -> int:
        return len(self.tasks) * len(self.seeds)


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
    **task_opts,
) -> SweepSetup:
    """Check every input of :func:`sweep` and that ``out`` is writable; nothing compiles.

    ``part=(i, n)`` keeps every n-th (algorithm, grid point, scenario) batch starting at the
    i-th: n processes (hosts) given parts 0..n-1 run disjoint shares of one sweep, each to
    its own file (e.g. ``part=(jax.process_index(), jax.process_count())``).
    """
    if not isinstance(out, (str, os.PathLike)):
        raise TypeError(f"out must be a file path, got {out!r}")
    out = os.fspath(out)
    algorithms = check_algorithms(algorithms)
    backend = resolve_backend(backend)
    scenarios = check_scenarios(scenarios)
    if len(set(scenarios)) != len(scenarios):
        raise ValueError(f"scenarios must not repeat, got {list(scenarios)}")
    budget = Budget.of(budget, population_size=population_size,
                       num_generations=num_generations, seeds=seeds)
    seeds = budget.seeds
    if part is not None:
        try:
            index, count = (int(v) for v in part)
        except (TypeError, ValueError):
            raise ValueError(f"part must be a pair (index, count), got {part!r}") from None
        if not 0 <= index < count:
            raise ValueError(f"part must satisfy 0 <= index < count, got {part!r}")
    opts, unknown = task_options(task_opts)
    if unknown:
        raise TypeError(f"unknown option(s) {', '.join(sorted(unknown))} for sweep; task "
                        f"options are {', '.join(option_names())}")
    if "scenario" in opts:
        raise TypeError("sweep tunes on every scenario of scenarios=[...]; scenario= is not used")
    the_task = make_task(task, scenario=scenarios[0], **opts)
    names = [algorithm_name(a) for a in algorithms]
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
                plan = engine.plan_strategy(a, the_task.replace(scenario=sc),
                                            budget.population_size, budget.num_generations, hp,
                                            devices, backend)
                configs, ids = {}, {}
                for s in seeds:
                    configs[s] = tune_config(plan, s)
                    ids[s] = run_id(configs[s])
                batches.append(SweepBatch(name, jsonable(point), sc, plan, configs, ids))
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
                       "task": the_task.to_config()})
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
    best)`` between chunks. Returns the sweep's records in task then seed order.
    """
    existing: dict = {}
    fd = open_append(setup.out)
    first, offset = True, 0
    try:
        for task in setup.tasks:
            # Under the file's lock: read what every writer has appended so far, skip those
            # runs, run the rest and append them. A concurrent sweep of the same file waits
            # here and then finds this batch done: each run is written once.
            with locked(fd):
                size = os.fstat(fd).st_size
                if first or size < offset:  # the whole file (again, if it was cut)
                    found = read_records(setup.out, repair=True, warn=first, _locked_fd=fd)
                    offset = os.fstat(fd).st_size
                elif size > offset:  # only what the other writers appended since
                    found, offset = _read_appended(setup.out, fd, offset, size)
                else:
                    found = []
                for r in found:
                    for rid in record_ids(r):
                        existing.setdefault(rid, r)
                first = False
                missing = [s for s in setup.seeds if task.ids[s] not in existing]
                if not missing:
                    continue
                label, batch = _run_batch(task, missing, progress, fd)
                offset = os.fstat(fd).st_size  # our own lines: already known
            for record in batch:
                existing[record["run_id"]] = record
            if on_batch is not None:
                on_batch(label, batch)
    finally:
        os.close(fd)
    return [existing[task.ids[s]] for task in setup.tasks for s in setup.seeds]


def _run_batch(task: SweepBatch, missing: list, progress, fd: int) -> tuple[str, list]:
    """Run the missing seeds of one batch (one compiled call); append their records."""
    label = _label(task, len(missing))
    if callable(progress):
        def callback(d, n, b, lab=label):
            progress(lab, d, n, b)

        def close():
            pass
    else:
        callback, close = progress_callback(progress, label)
    keys = jnp.stack([jax.random.key(s) for s in missing])
    try:
        state, history, compile_s, run_s = engine.run_generations(task.plan, keys, callback)
    finally:
        close()
    winners = np.asarray(state.best_solution, dtype=float)
    best_fitness = np.asarray(state.best_fitness, dtype=float)
    rows, c = engine.evaluate_values(winners, task.plan.task, backend=task.plan.backend)
    compile_s += c
    batch = []
    for i, s in enumerate(missing):
        record = {
            "run_id": task.ids[s],
            "algorithm": task.algorithm,
            "scenario": task.scenario,
            "seed": s,
            "grid": task.point,
            "objective": task.plan.task.objective.name,
            "tuned": list(task.plan.task.tuned),
            "best_gains": winners[i].tolist(),
            "best_fitness": float(best_fitness[i]),
            "history": history[i].tolist(),
            "metrics": rows[i],
            "num_evaluations": task.plan.population_size * task.plan.num_generations,
            "run_time_s": run_s / len(missing),
            "batch_run_time_s": run_s,
            "batch_compile_time_s": compile_s,
            "batch_seeds": list(missing),
            "num_devices": num_devices(task.plan.mesh),
            "backend": task.plan.backend,
            "finished_at": time.time(),
            "config": task.configs[s],
        }
        append_record(fd, record)
        batch.append(record)
    return label, batch


def _label(task: SweepBatch, n: int) -> str:
    point = " ".join(f"{k}={v}" for k, v in task.point.items())
    return f"{task.algorithm}{' ' + point if point else ''} {task.scenario} x{n} seeds"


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
      grid, objective, best_gains, best_fitness, history, metrics, num_evaluations,
      run_time_s`` (batch time / seeds), batch timings, ``num_devices``, ``finished_at`` and
      ``config`` (``ieho_jax.tune(**config)`` reruns that run alone). Every input, and that
      ``out`` is writable, is checked before anything compiles.
    """
    setup = prepare_sweep(out, algorithms, grid, scenarios, seeds, **kwargs)
    return run_sweep(setup, progress=progress, on_batch=on_batch)
