""":func:`compare`: every algorithm over every seed on one task, every winner evaluated.

Each algorithm's seeds run as ONE compiled, seed-vmapped call (:func:`engine.run_generations`);
its winners are then evaluated (batched) on the fixed point and every evaluation scenario at
the task's eval_dt. The setup's ``config`` (format ``ieho_jax.compare/2``) holds the task's
config; a compare directory written before tasks existed (a flat config) is read through
:func:`ieho_jax.tuning.compat.upgrade_compare_config`.
"""

from __future__ import annotations

from typing import Any, Callable, Iterable, Mapping, NamedTuple, Sequence

import numpy as np

from ieho_jax.optimizers.gradient import is_gradient_algorithm
from ieho_jax.optimizers.registry import OPTIMIZERS, algorithm_name, get_factory
from ieho_jax.physics.scenarios import get_scenario
from ieho_jax.sharding import num_devices
from ieho_jax.sim.api import simulate
from ieho_jax.sim.kernel import DEFAULT_BACKEND, check_backend
from ieho_jax.sim.task import Task, make_task, option_names, task_options
from ieho_jax.tuning import engine, reliability
from ieho_jax.tuning import restarts as _restarts
from ieho_jax.tuning.budget import Budget
from ieho_jax.util.checks import float_dtype, jsonable
from ieho_jax.util.errors import ParameterError, ParameterTypeError
from ieho_jax.util.plugins import import_modules, with_imports
from ieho_jax.util.processes import process_index, writer_choice
from ieho_jax.util.progress import progress_callback

FORMAT = "ieho_jax.compare/2"
FIXED_POINT = "fixed_point"
DEFAULT_ALGORITHMS = ("ieho", "eho", "pso", "gwo")
DEFAULT_SCENARIOS = ("scenario1", "scenario2")


def check_algorithms(algorithms) -> tuple:
    """One algorithm or a sequence of registered names / factories, none repeated.

    Only the population algorithms of the registry can be compared (and swept): a gradient
    optimiser (``"adam"``, ``"ieho+adam"``, an optax transformation) runs with ``tune`` only.
    """
    if isinstance(algorithms, str) or callable(algorithms):
        algorithms = (algorithms,)
    try:
        algorithms = tuple(algorithms)
    except TypeError:
        raise ParameterTypeError(f"{{algorithms}} must be a name or a sequence of names, got "
                                 f"{type(algorithms).__name__} {algorithms!r}",
                                 "algorithms") from None
    if not algorithms:
        raise ParameterError("{algorithms} must name at least one algorithm", "algorithms")
    valid = ", ".join(sorted(OPTIMIZERS)) + (
        f" (and with max_evaluations: {', '.join(_restarts.RESTART_ALGORITHMS)})")
    for a in algorithms:
        if _restarts.is_restart_algorithm(a):
            continue
        if isinstance(a, str) and a.lower() not in OPTIMIZERS or is_gradient_algorithm(a):
            why = (f"{a!r} is a gradient optimiser, which runs with tune only"
                   if is_gradient_algorithm(a) else f"unknown algorithm {a!r}")
            raise ValueError(f"{why}; the algorithms that can be compared: {valid}")
        get_factory(a)
    names = [a.lower() if _restarts.is_restart_algorithm(a) else algorithm_name(a)
             for a in algorithms]
    if len(set(names)) != len(names):
        raise ParameterError(f"{{algorithms}} must not repeat, got {names}", "algorithms")
    return algorithms


def check_scenarios(scenarios) -> tuple:
    if isinstance(scenarios, str) or not isinstance(scenarios, Iterable):
        scenarios = (scenarios,)
    out = tuple(get_scenario(s).name for s in scenarios)
    if not out:
        raise ParameterError("{scenarios} must name at least one scenario", "scenarios")
    return out


class CompareSetup(NamedTuple):
    """A validated :func:`compare` run: one plan per algorithm, the seeds and the config."""

    plans: dict  # algorithm name -> engine.Plan
    seeds: tuple
    eval_scenarios: tuple  # fixed_point first, then the tracking scenarios
    task: Task
    config: dict  # JSON-serialisable; equal configs mean resumable runs


class TuningScenarioWarning(UserWarning):
    """A comparison given evaluation ``scenarios=`` but no tuning scenario: it says which
    scenario it tunes on (``tuning_scenario=``, or ``scenario=``, sets it)."""


def _caller_stacklevel() -> int:
    """The stacklevel of the first frame outside this package (the user's call)."""
    import os
    import sys

    package = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    frame, level = sys._getframe(1), 1
    while frame is not None and os.path.abspath(frame.f_code.co_filename).startswith(package):
        frame, level = frame.f_back, level + 1
    return level


def prepare_compare(
    algorithms: Sequence = DEFAULT_ALGORITHMS,
    scenarios: Sequence | None = None,
    seeds: Iterable[int] | int = range(5),
    *,
    tuning_scenario=None,
    population_size: int | None = None,
    num_generations: int | None = None,
    budget: Budget | None = None,
    hyperparams: Mapping[str, Mapping[str, Any]] | None = None,
    devices=None,
    task=None,
    backend: str = DEFAULT_BACKEND,
    imports: Sequence[str] | None = None,
    max_evaluations: int | None = None,
    **task_opts,
) -> CompareSetup:
    """Check every input of :func:`compare` (nothing compiles) and return its setup.

    ``scenarios`` (default scenario1, scenario2) are the evaluation scenarios; the scenario
    tuned on is ``tuning_scenario=`` (or ``scenario=``; default the task's, scenario1): given
    ``scenarios`` but neither, a :class:`TuningScenarioWarning` says which one it tunes on.
    ``imports``: modules imported first (they register user values); recorded in the config.
    """
    imports = import_modules(imports)  # before any name is looked up in a registry
    algorithms = check_algorithms(algorithms)
    check_backend(backend)
    num_generations = _restarts.budget_generations(algorithms, budget, population_size,
                                                   num_generations, max_evaluations)
    budget = Budget.of(budget, population_size=population_size,
                       num_generations=num_generations, seeds=seeds)
    opts, unknown = task_options(task_opts)
    if unknown:
        raise TypeError(f"unknown option(s) {', '.join(sorted(unknown))} for compare; task "
                        f"options are {', '.join(option_names())}")
    if opts.get("start") is not None:
        raise ParameterError("compare evaluates several scenarios: each starts from its own "
                             "pose ({start} not allowed)", "start")
    if "scenario" in opts:  # the task's own spelling (e.g. from an earlier config)
        given = opts.pop("scenario")
        if tuning_scenario is not None and given is not None:
            raise ValueError("give the tuning scenario once: tuning_scenario= (or scenario=)")
        tuning_scenario = given if tuning_scenario is None else tuning_scenario
    the_task = make_task(task, scenario=tuning_scenario, **opts)
    if scenarios is None:
        scenarios = DEFAULT_SCENARIOS
    elif tuning_scenario is None and task is None:
        import warnings

        warnings.warn(f"compare tunes on {the_task.scenario.name} (the default tuning "
                      f"scenario): scenarios={list(check_scenarios(scenarios))} sets only the "
                      "evaluation scenarios; give tuning_scenario= (or scenario=) to tune on "
                      "another", TuningScenarioWarning, stacklevel=_caller_stacklevel())
    if the_task.start is not None:
        raise ParameterError("compare evaluates several scenarios: each starts from its own "
                             "pose ({start} not allowed)", "start")
    backend = engine.task_backend(backend, the_task)
    scenarios = check_scenarios(scenarios)
    eval_scenarios = (FIXED_POINT,) + tuple(s for s in dict.fromkeys(scenarios)
                                            if s != FIXED_POINT)
    hyperparams = dict(hyperparams or {})
    names = [a.lower() if _restarts.is_restart_algorithm(a) else algorithm_name(a)
             for a in algorithms]
    stray = sorted(set(hyperparams) - set(names))
    if stray:
        raise ValueError(f"hyper-parameters given for algorithm(s) not compared: {stray}")
    plans = {
        name: _restarts.plan_restart(a, the_task, max_evaluations, hyperparams.get(name),
                                     backend)
        if _restarts.is_restart_algorithm(a) else
        engine.plan_strategy(a, the_task, budget.population_size, budget.num_generations,
                             hyperparams.get(name), devices, backend)
        for a, name in zip(algorithms, names)
    }
    engine.guard_reports(the_task, len(budget.seeds))
    reliability.guard_reevaluation(the_task, len(budget.seeds))
    first = next((p for p in plans.values() if p.kind != "restart"), None)
    if first is None:  # restart algorithms only: the budget's P and G as given
        first = engine.Plan("", "restart", None, None, (), {}, the_task,
                            budget.population_size, budget.num_generations, 0, None, None, ())
    fingerprints = {a: p.identity for a, p in plans.items() if p.identity is not None}
    config = jsonable({
        "format": FORMAT,
        "algorithms": names,
        "scenarios": list(scenarios),
        "seeds": list(budget.seeds),
        "population_size": first.population_size,
        "num_generations": first.num_generations,
        "hyperparams": {a: p.hyper_record for a, p in plans.items()},
        "task": the_task.to_config(),
        # optimisers that are not the built-in of their name, by fingerprint (written only
        # for them: configs of built-in optimisers stay as earlier versions wrote them)
        **({"algorithm_fingerprints": fingerprints} if fingerprints else {}),
        # written only when given: configs without it stay as earlier versions wrote them
        **({"max_evaluations": max_evaluations} if max_evaluations is not None else {}),
    })
    config = with_imports(config, imports)
    if float_dtype() == np.float64:  # recorded only when x64: float32 configs are unchanged
        config["x64"] = True
    return CompareSetup(plans, budget.seeds, eval_scenarios, the_task, config)


def run_compare(
    setup: CompareSetup,
    *,
    done: Iterable[Mapping] = (),
    progress: bool | Callable | None = None,
    on_batch: Callable[[str, list], None] | None = None,
) -> list[dict]:
    """Run a prepared comparison, skipping the (algorithm, seed) records in ``done``.

    Each algorithm's missing seeds run as ONE compiled, seed-vmapped call; its winners are
    then evaluated (batched) on the fixed point and every scenario at the task's eval_dt.
    ``on_batch(algorithm, records)`` is called after each batch (to save it);
    ``progress(algorithm, done, total, best)`` between chunks. Returns every record
    (``done`` ones included), ordered by algorithm then seed.
    """
    finished = {(r["algorithm"], int(r["seed"])): dict(r) for r in done}
    for algorithm, plan in setup.plans.items():
        # under jax.distributed: the seeds process 0 found missing, on every process
        missing = writer_choice(setup.seeds, [(algorithm, s) not in finished
                                              for s in setup.seeds])
        if not missing:
            continue
        if callable(progress):
            callback, close = (lambda d, t, b, a=algorithm: progress(a, d, t, b)), (lambda: None)
        else:
            callback, close = progress_callback(progress, f"{algorithm} x{len(missing)} seeds")
        winners, best_fitness, history, compile_s, run_s, extra = _restarts.run_plan_seeds(
            plan, missing, callback, close)
        per_scenario = {}
        for sc in setup.eval_scenarios:
            rows, c = engine.evaluate_values(winners, setup.task.replace(scenario=sc),
                                             backend=plan.backend)
            per_scenario[sc] = rows
            compile_s += c
        reevaluations, c = reliability.reevaluate(winners, setup.task, with_compile_time=True)
        compile_s += c
        batch = []
        for i, seed in enumerate(missing):
            record = {
                "algorithm": algorithm,
                "seed": seed,
                "tuned": list(setup.task.tuned),
                "best_gains": winners[i].tolist(),
                "best_fitness": float(best_fitness[i]),
                "history": history[i].tolist(),
                "metrics": {sc: rows[i] for sc, rows in per_scenario.items()},
                "on_bound": reliability.bound_report(winners[i], setup.task),
                "reevaluation": reevaluations[i],
                "run_time_s": run_s / len(missing),  # the batch's run time, per seed
                "batch_run_time_s": run_s,
                "batch_compile_time_s": compile_s,
                "batch_seeds": list(missing),
                "num_devices": num_devices(plan.mesh),
                "backend": plan.backend,
                **extra[i],
            }
            batch.append(record)
            finished[(algorithm, seed)] = record
        if on_batch is not None:
            on_batch(algorithm, batch)
    unseen = [(a, s) for a in setup.plans for s in setup.seeds if (a, s) not in finished]
    if unseen:  # under jax.distributed: process 0 resumed records this process cannot read
        raise ValueError(f"process {process_index()} lacks the finished records process 0 "
                         f"resumed ({unseen[0][0]} seed {unseen[0][1]}): put the output "
                         "directory on a file system every process reads")
    return [finished[(a, s)] for a in setup.plans for s in setup.seeds]


def compare(
    algorithms: Sequence = DEFAULT_ALGORITHMS,
    scenarios: Sequence | None = None,
    seeds: Iterable[int] | int = range(5),
    *,
    done: Iterable[Mapping] = (),
    progress: bool | Callable | None = None,
    on_batch: Callable[[str, list], None] | None = None,
    controllers: Sequence | None = None,
    **kwargs,
) -> list[dict] | dict:
    """Tune with every algorithm over every seed and evaluate every winner.

    Args:
      algorithms: registry names or strategy factories (default IEHO, EHO, PSO, GWO).
      scenarios: tracking scenarios every winner is evaluated on (default scenario1,
        scenario2; the fixed point is always added, first). They are not the scenario tuned
        on: that is ``tuning_scenario=`` (or ``scenario=``), default scenario1; given
        ``scenarios`` without it, a :class:`TuningScenarioWarning` says so.
      seeds: int seeds (or a count N: 0..N-1); each algorithm runs all of them in ONE
        compiled call (vmap).
      done: records of an earlier, interrupted call with the same arguments: skipped.
      progress, on_batch: see :func:`run_compare`.
      controllers: a controller study instead (``compare --controllers``): every listed
        controller tuned and evaluated the same way, through
        :func:`ieho_jax.tuning.study.prepare_study` and :func:`~ieho_jax.tuning.study.run_study`
        (``bounds`` may then name ``"stsm.k2"``, or ``"k2"`` for every controller that tunes
        it; ``tuned`` names only added kinematic constants; ``done`` is {controller:
        records}, ``on_batch(controller, algorithm, records)``); returns {controller:
        records}.
      **kwargs: tuning_scenario (or scenario: the scenario tuned on, "scenario1"),
        imports (modules registering user values, recorded in the config), population_size,
        num_generations (or budget=, a :class:`~ieho_jax.tuning.budget.Budget`),
        hyperparams ({algorithm: {name: value}}), devices, backend ("auto", "xla" or
        "pallas", as in :func:`tune`; an execution choice, not part of the config), task,
        and every setting of :class:`~ieho_jax.Task` (objective, dt, eval_dt, bounds,
        controller, tuned, T, robot, ... except start).

    Returns:
      Tidy records, one dict per (algorithm, seed): ``algorithm, seed, tuned, best_gains,
      best_fitness, history (G,), metrics {scenario: {metric: value}}, on_bound, reevaluation,
      run_time_s`` (the batch's generation time divided by its seeds), batch timings and
      ``num_devices``. ``on_bound``: {tuned name: "lower" | "upper"} of the winner's values
      on a bound of the search box; ``reevaluation``: None for a noise-free objective, else
      the winner's tuning fitness on fresh noise keys
      (:func:`ieho_jax.tuning.reliability.reevaluate`). Records of earlier versions lack
      both keys.
    """
    if controllers is not None:
        from ieho_jax.tuning import study  # it builds on this module

        setup = study.prepare_study(controllers, algorithms, scenarios, seeds, **kwargs)
        return study.run_study(setup, done=dict(done or {}), progress=progress,
                               on_batch=on_batch)
    setup = prepare_compare(algorithms, scenarios, seeds, **kwargs)
    return run_compare(setup, done=done, progress=progress, on_batch=on_batch)


def config_task(config: Mapping) -> Task:
    """The task of a tune or compare config (either format)."""
    return make_task(config["task"] if "task" in config else config)


def simulate_config(config: Mapping, gains, scenario, *, every: int = 10):
    """:func:`ieho_jax.simulate` of ``gains`` on ``scenario`` with a run config's task.

    Uses the task's eval_dt and, when noise is on, the fixed evaluation noise key. The
    config's ``start`` applies only to its own tuning scenario.
    """
    task = config_task(config).replace(scenario=scenario)
    task = task.replace(dt=task.eval_dt)
    return simulate(gains, task=task, every=every, key=engine.eval_key() if task.noisy else None)
