"""An optimiser's runs on COCO's ``bbob`` suite written in COCO's own data format, for ``cocopp``.

``write_coco_data(folder, algorithm, dimensions, functions, instances)`` runs the optimiser on
every (function, dimension, instance) of COCO's noiseless ``bbob`` suite (our JAX functions,
:mod:`ieho_jax.problems.bbob`, equal to COCO's) and *replays* each generation's candidates, in
the order they were evaluated, through a ``cocoex.Problem`` with a ``cocoex.Observer("bbob")``
attached. COCO therefore counts the evaluations and writes its ``.info`` / ``.dat`` /
``.tdat`` / ``.rdat`` files itself, with exact evaluation numbers, and
``python -m cocopp FOLDER`` post-processes them. A restart (of a restart strategy, see below)
is signalled to the observer (``observer.signal_restart``) before the first candidate of the
restarted run.

How a run is replayed: the generations run in jitted chunks of ``chunk_generations`` (a
``lax.scan`` that, besides the best-so-far, returns every generation's population and our
fitness values); each chunk is pulled to the host and its candidates are fed one by one, in
order, to the COCO problem. The optimiser only ever sees our fitness; COCO's value of every
candidate is compared with ours (float64) and a relative difference above ``tolerance``
raises (a wrong instance, a wrong dtype), so the files describe exactly the run we made. The
generations are the run protocol's (:func:`ieho_jax.optimizers.make_run`, same keys, same
order of ``ask`` / evaluate / ``tell``); the best-so-far history returned with each run is the
one ``make_run`` gives for the same key.

Keys: the run of (function ``f``, instance ``i``, seed ``s``) uses
``fold_in(key(1000 f + i), s)`` (:func:`coco_run_key`), the key ``benchmarks/bbob.py`` gives
the same run, so the COCO data and that benchmark's tables describe the same runs.

Costs: one compilation per (algorithm, dimension) (the function id and the instance's data are
traced); the replay costs one Python call into COCO per evaluation (a few microseconds: about
1 s per 10^5 evaluations), on top of the run itself, which is not batched over instances.

``cocoex`` is imported when the function is called (``pip install coco-experiment``); without
it a clear ImportError says so.
"""

from __future__ import annotations

import functools
import math
import os
from collections.abc import Sequence as SequenceABC
from typing import Any, Callable, Mapping, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from ieho_jax.problems.bbob import (
    LOWER,
    UPPER,
    BBOBData,
    bbob_data,
    bbob_problem,
    make_switch_fitness,
)
from ieho_jax.util.checks import check_int
from ieho_jax.util.errors import ParameterError, ParameterTypeError

from . import restart as _restart
from .base import Strategy, check_strategy, with_invariants
from .registry import algorithm_name, get_factory, static_option_names

__all__ = ["COCO_DIMENSIONS", "FINAL_TARGET", "RESTART_OPTIONS", "CocoExport", "CocoRun",
           "coco_run_key", "write_coco_data"]

#: The dimensions of COCO's ``bbob`` suite (the observer accepts no others).
COCO_DIMENSIONS = (2, 3, 5, 10, 20, 40)


class CocoRun(NamedTuple):
    """One run as written to the COCO folder, with what COCO counted and what we recorded."""

    function: int  # BBOB function id
    dimension: int
    instance: int  # COCO's instance id
    seed: int
    evaluations: int  # evaluations COCO counted (problem.evaluations)
    best_f: float  # the best f COCO observed (best_observed_fvalue1)
    f_opt: float  # COCO's optimal value of the instance
    history: np.ndarray  # (G,) our best-so-far f after each generation (float64)
    population_sizes: np.ndarray  # (G,) candidates evaluated in each generation
    restarts: np.ndarray  # generation indices at which a restart was signalled (before them)
    max_relative_difference: float  # max |ours - COCO| / max(1, |COCO|) over all evaluations


class CocoExport(NamedTuple):
    """What :func:`write_coco_data` wrote: the folder (the one to give ``cocopp``), the
    algorithm's label (``algorithm_name`` in the ``.info`` files) and every run."""

    folder: str
    label: str
    runs: tuple


def coco_run_key(function_id: int, instance: int, seed: int) -> jax.Array:
    """The typed key of the run of (function, instance, seed): ``fold_in(key(1000 f + i), s)``
    (``benchmarks/bbob.py`` uses the same, common random numbers for every optimiser)."""
    return jax.random.fold_in(jax.random.key(1000 * int(function_id) + int(instance)), int(seed))


#: COCO's final target, ``f_opt + 1e-8``: a restart CMA-ES stops there (pycma's ``ftarget``;
#: COCO records nothing of a run beyond it); a fixed-size run spends its generations.
FINAL_TARGET = 1e-8

#: Keyword arguments of ``restart_minimize`` that a restart CMA-ES's ``options`` may set.
RESTART_OPTIONS = ("sigma0", "bound_penalty", "max_restarts", "tolerances")


def _import_cocoex():
    try:
        import cocoex
    except ImportError as error:  # pragma: no cover - depends on the environment
        raise ImportError("writing COCO data needs cocoex, COCO's experiment module: "
                          "pip install coco-experiment") from error
    return cocoex


def _check_ids(name: str, values, lo: int, hi: int | None = None) -> list[int]:
    if isinstance(values, (int, np.integer)):
        values = [values]
    if isinstance(values, (str, bytes)) or not isinstance(values, (SequenceABC, np.ndarray)):
        raise ParameterTypeError(f"{{{name}}} must be a sequence of integers, got {values!r}",
                                 name)
    out = [check_int(name, v, lo) for v in values]
    if hi is not None and any(v > hi for v in out):
        raise ParameterError(f"{{{name}}} must lie in {lo}..{hi}, got {out}", name)
    if not out or len(set(out)) != len(out):
        raise ParameterError(f"{{{name}}} must be distinct and non-empty, got {out}", name)
    return out


def _check_folder(folder) -> str:
    if not isinstance(folder, (str, os.PathLike)):
        raise ParameterTypeError(f"{{folder}} must be a path, got {folder!r}", "folder")
    path = os.path.abspath(os.fspath(folder))
    if os.path.exists(path) and (not os.path.isdir(path) or os.listdir(path)):
        raise ParameterError(f"{{folder}} {path!r} exists and is not an empty folder: COCO "
                             "would write beside it (give a new folder)", "folder")
    if any(c.isspace() for c in path):
        raise ParameterError(f"{{folder}} {path!r} contains white space, which COCO's option "
                             "string cannot carry", "folder")
    return path


def _observer_options(path: str, label: str, info: str) -> str:
    outer, name = os.path.split(path)
    info = info.replace('"', "'")
    return (f"outer_folder: {outer} result_folder: {name} algorithm_name: {label} "
            f'algorithm_info: "{info}"')


def _strategy_runner(strategy: Strategy, functions, chunk: int) -> Callable:
    """``run(key, lower, upper, data, generations) -> iterator of (candidates (n, D), our
    fitness (n,), best-so-far after the generation, restart before it)``: the generations of
    ``make_run`` (the same key splits, ask / evaluate / tell), in jitted chunks of ``chunk``
    generations that keep every population."""
    fitness_fn = make_switch_fitness(functions)
    params = strategy.default_params

    @jax.jit
    def init(key, lower, upper):
        k_init, k_run = jax.random.split(key)
        return k_run, strategy.init(k_init, lower, upper, params)

    @jax.jit
    def run_chunk(carry, data):
        def generation(carry, _):
            key, state = carry
            key, k_ask, k_fitness = jax.random.split(key, 3)
            del k_fitness  # (the BBOB functions are deterministic; make_run splits it too)
            population, state = strategy.ask(k_ask, state, params)
            fitness = fitness_fn(population, data)
            state = strategy.tell(population, fitness, state, params)
            return (key, state), (population, fitness, state.best_fitness)

        return jax.lax.scan(generation, carry, None, length=chunk)

    def run(key, lower, upper, data, generations, target):
        del target  # a fixed number of generations
        carry = init(key, lower, upper)
        done = 0
        while done < generations:
            carry, (populations, fitness, best) = run_chunk(carry, data)
            populations, fitness, best = (np.asarray(a, np.float64)
                                          for a in (populations, fitness, best))
            for g in range(min(chunk, generations - done)):  # extra generations: dropped
                yield populations[g], fitness[g], float(best[g]), False
            done += chunk

    return run


def _from_bits(bits, dtype) -> np.ndarray:
    """Float64 values from ``bitcast_convert_type(x, uint32)`` of an ``x`` of ``dtype``
    (float64: pairs of words, ``(..., 2)``)."""
    bits = np.ascontiguousarray(bits)
    if np.dtype(dtype) == np.float64:
        return bits.view(np.float64)[..., 0]
    return bits.view(np.dtype(dtype)).astype(np.float64)


def _restart_runner(variant: str, dimension: int, functions, options: Mapping) -> Callable:
    """The same iterator for a restart CMA-ES run (:mod:`ieho_jax.optimizers.restart`):
    every evaluated population is sent to the host by an ordered ``io_callback`` inside the
    fitness (one fitness object per runner, so its compiled chunks are reused by every run);
    the padded candidates beyond a generation's evaluation count are dropped and the restart
    boundaries come from the run's log."""
    from jax.experimental import io_callback

    fitness_fn = make_switch_fitness(functions)
    records: list = []

    def record(population_bits, fitness_bits, dtype):
        records.append((_from_bits(population_bits, dtype), _from_bits(fitness_bits, dtype)))

    def fitness_and_record(population, data):
        fitness = fitness_fn(population, data)
        # as raw bits: a float64 callback argument can reach the host as float32 when x64 is
        # on only in a context (seen inside the restart's scan and cond)
        io_callback(functools.partial(record, dtype=population.dtype), None,
                    jax.lax.bitcast_convert_type(population, jnp.uint32),
                    jax.lax.bitcast_convert_type(fitness, jnp.uint32), ordered=True)
        return fitness

    def run(key, lower, upper, data, max_evaluations, target):
        records.clear()
        result = _restart.restart_minimize(
            fitness_and_record, (lower, upper), variant, max_evaluations=max_evaluations,
            key=key, fitness_args=(data,), target_fitness=target, **options)
        evaluations = np.asarray(result.evaluation_history[:, 0], np.int64)
        counts = np.diff(np.concatenate([[0], evaluations]))
        starts = np.cumsum([0] + [r["generations"] for r in result.restarts])[:-1]
        if len(records) != len(counts) or starts[-1] >= max(len(counts), 1):
            raise RuntimeError(f"restart run: {len(records)} evaluated generations recorded, "
                               f"{len(counts)} in its history")  # pragma: no cover
        history = np.asarray(result.history, np.float64)
        restarted = set(starts[1:].tolist())
        for g, ((population, fitness), n) in enumerate(zip(records, counts)):
            yield population[:n], fitness[:n], float(history[g]), g in restarted
        records.clear()

    return run


def write_coco_data(
    folder,
    algorithm,
    dimensions: Sequence[int],
    functions: Sequence[int] = tuple(range(1, 25)),
    instances: Sequence[int] = (1, 2, 3, 4, 5),
    *,
    budget_multiplier: float = 1e4,
    population_size: int | None = None,
    seeds: Sequence[int] = (0,),
    options: Mapping[str, Any] | None = None,
    label: str | None = None,
    algorithm_info: str = "",
    chunk_generations: int = 250,
    tolerance: float = 1e-6,
    progress: Callable[[CocoRun], None] | None = None,
) -> CocoExport:
    """Run ``algorithm`` on COCO's ``bbob`` problems and write its runs in COCO's data format.

    Args:
      folder: a new (or empty) folder; COCO writes its ``bbobexp_f<F>.info`` files and
        ``data_f<F>/`` there. ``python -m cocopp folder`` post-processes it.
      algorithm: a registered optimiser name or a factory (as ``get_optimizer`` takes), or a
        restart CMA-ES, ``"ipop-cmaes"`` / ``"bipop-cmaes"``
        (:mod:`ieho_jax.optimizers.restart`), which runs on ``max_evaluations`` = budget x D
        and whose restarts are signalled to COCO's observer.
      dimensions: some of COCO's ``bbob`` dimensions (:data:`COCO_DIMENSIONS`).
      functions: BBOB function ids (1-24).
      instances: COCO instance ids (1-5 are COCO's first five).
      budget_multiplier: evaluations per run / D; a run is ``G = floor(budget D / P)``
        generations of ``P`` candidates (a restart run: at most ``budget D`` evaluations).
      population_size: P (default 40); of a restart CMA-ES its first λ (default its own,
        ``4 + floor(3 ln D)``).
      seeds: runs per instance (each a separate COCO trial of that instance).
      options: static options of the optimiser's factory (e.g. ``num_clans``); of a restart
        CMA-ES, keyword arguments of ``restart_minimize`` (``sigma0``, ``max_restarts``, ...).
      label: the algorithm's name in the COCO files (``algorithm_name``; cocopp's legend);
        default the algorithm's name. No white space.
      algorithm_info: the ``.info`` files' comment line.
      chunk_generations: generations per jitted chunk pulled to the host.
      tolerance: the largest relative difference ``|ours - COCO| / max(1, |COCO|)`` allowed
        between our fitness and COCO's for any candidate (a RuntimeError above it).
      progress: called with each finished :class:`CocoRun`.

    Returns:
      :class:`CocoExport` (the folder, the label and one :class:`CocoRun` per run, in the order
      function, dimension... as COCO's suite orders them: dimension, function, instance, seed).

    The runs are in float64 (``jax.enable_x64`` inside): COCO's targets go to ``f_opt + 1e-8``.
    """
    path = _check_folder(folder)
    restart_variant = _restart.restart_variant(algorithm)
    if restart_variant is None:
        factory = get_factory(algorithm)
        name = algorithm_name(algorithm)
    else:
        name = algorithm.lower()
    label = name if label is None else label
    if not isinstance(label, str) or not label or any(c.isspace() for c in label):
        raise ParameterError(f"{{label}} must be a non-empty name without white space, got "
                             f"{label!r}", "label")
    if not isinstance(algorithm_info, str):
        raise ParameterTypeError(f"{{algorithm_info}} must be a string, got "
                                 f"{algorithm_info!r}", "algorithm_info")
    dims = _check_ids("dimensions", dimensions, 2)
    bad = [d for d in dims if d not in COCO_DIMENSIONS]
    if bad:
        raise ParameterError(f"{{dimensions}} must be COCO's bbob dimensions "
                             f"{list(COCO_DIMENSIONS)}, got {bad}", "dimensions")
    functions = _check_ids("functions", functions, 1, 24)
    instances = _check_ids("instances", instances, 1)
    seeds = _check_ids("seeds", seeds, 0)
    if population_size is not None or restart_variant is None:
        population_size = check_int("population_size",
                                    40 if population_size is None else population_size, 2)
    chunk = check_int("chunk_generations", chunk_generations, 1)
    if isinstance(budget_multiplier, bool) or not isinstance(
            budget_multiplier, (int, float, np.integer, np.floating)) or not (
            math.isfinite(budget_multiplier) and budget_multiplier > 0):
        raise ParameterError(f"{{budget_multiplier}} must be a positive number, got "
                             f"{budget_multiplier!r}", "budget_multiplier")
    for d in dims:
        if budget_multiplier * d < (population_size or 1):
            raise ParameterError(f"{{budget_multiplier}} {budget_multiplier:g} x D = {d} is "
                                 f"less than one generation of P = {population_size}",
                                 "budget_multiplier")
    if not (isinstance(tolerance, (int, float)) and tolerance >= 0):
        raise ParameterError(f"{{tolerance}} must be a number >= 0, got {tolerance!r}",
                             "tolerance")
    options = dict(options or {})
    valid = (RESTART_OPTIONS if restart_variant is not None else
             [k for k in static_option_names(algorithm) if k != "num_generations"])
    unknown = [k for k in options if k not in valid]
    if unknown:
        raise ParameterError(f"unknown {{options}} {unknown} for {name!r}; valid: {valid}",
                             "options")
    if progress is not None and not callable(progress):
        raise ParameterTypeError(f"{{progress}} must be callable, got {progress!r}", "progress")
    cocoex = _import_cocoex()

    runs = []
    with jax.enable_x64(True):
        suite = cocoex.Suite(
            "bbob", "instances: " + ",".join(map(str, instances)),
            "dimensions: " + ",".join(map(str, dims))
            + " function_indices: " + ",".join(map(str, functions)))
        if os.path.isdir(path):
            os.rmdir(path)  # empty: COCO would otherwise write to "<folder>-0001"
        observer = cocoex.Observer("bbob", _observer_options(path, label, algorithm_info))
        written = os.path.abspath(observer.result_folder)
        if written != path:  # pragma: no cover - only if COCO changes its naming
            raise RuntimeError(f"COCO writes to {written!r}, not to {path!r}")
        for d in dims:
            lower, upper = np.full(d, LOWER), np.full(d, UPPER)
            if restart_variant is not None:
                budget = int(budget_multiplier * d)
                run = _restart_runner(restart_variant, d, functions, {
                    **options, **({} if population_size is None
                                  else {"population_size": population_size})})
            else:
                budget = int(budget_multiplier * d // population_size)  # generations
                strategy = with_invariants(check_strategy(factory(
                    population_size, d, num_generations=budget, **options)))
                run = _strategy_runner(strategy, functions, chunk)
            for f in functions:
                for i in instances:
                    f_opt = float(bbob_problem(f, d, i).f_opt)
                    data = (jnp.asarray(f, jnp.int32),
                            BBOBData(*map(jnp.asarray, bbob_data(f, d, i))))
                    for s in seeds:
                        problem = suite.get_problem_by_function_dimension_instance(f, d, i)
                        problem.observe_with(observer)
                        try:
                            replayed = _replay(problem, observer, run(
                                coco_run_key(f, i, s), lower, upper, data, budget,
                                f_opt + FINAL_TARGET), tolerance)
                        finally:
                            problem.free()
                        record = CocoRun(function=f, dimension=d, instance=i, seed=s,
                                         f_opt=f_opt, **replayed)
                        runs.append(record)
                        if progress is not None:
                            progress(record)
        del observer, suite
    return CocoExport(folder=path, label=label, runs=tuple(runs))


def _replay(problem, observer, generations, tolerance: float) -> dict:
    """Feed every candidate of ``generations`` (the runner's iterator), in order, to the
    observed ``problem``; a restart is signalled before its first candidate."""
    history, sizes, restarts = [], [], []
    worst = 0.0
    for g, (candidates, ours, best, restarted) in enumerate(generations):
        if restarted:
            observer.signal_restart(problem)
            restarts.append(g)
        coco = np.array([problem(x) for x in candidates])
        difference = np.abs(coco - ours) / np.maximum(1.0, np.abs(coco))
        worst = max(worst, float(np.max(difference, initial=0.0)))
        if worst > tolerance:
            raise RuntimeError(
                f"our fitness and COCO's differ by {worst:.3g} (relative) on {problem.id} at "
                f"generation {g}: is x64 on and the instance right?")
        history.append(best)
        sizes.append(len(candidates))
    return dict(evaluations=int(problem.evaluations),
                best_f=float(problem.best_observed_fvalue1),
                history=np.asarray(history, np.float64),
                population_sizes=np.asarray(sizes, np.int64),
                restarts=np.asarray(restarts, np.int64), max_relative_difference=worst)
