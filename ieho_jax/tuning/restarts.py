"""Restart CMA-ES (``ipop-cmaes``, ``bipop-cmaes``) in ``tune``, ``compare`` and ``sweep``.

A restart run is not one scanned Strategy run: it is a host loop over restarts
(:func:`ieho_jax.optimizers.restart.restart_minimize`), each a compiled program per padded
population size, so it runs here through the task's fitness (the same
:func:`~ieho_jax.tuning.engine.population_fitness` as every other run, on one device) and its
budget is ``max_evaluations`` (the total over all restarts), not ``num_generations``. The
config records ``max_evaluations`` and the restart log (``"restarts"``: λ, regime,
evaluations, generations and the stopping rule of each restart; informational, ignored when
the config is rerun). Checkpoints are refused (a restart run is short; rerun it).
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np

from ieho_jax.optimizers import restart as _restart
from ieho_jax.util.checks import check_int
from ieho_jax.util.errors import ParameterError

from . import engine
from .budget import Budget

__all__ = [
    "RESTART_HYPERPARAMETERS",
    "budget_generations",
    "check_restart_budget",
    "fixed_generations",
    "plan_restart",
    "run_restart",
]

#: Hyper-parameters (numeric) and options of the restart algorithms.
RESTART_HYPERPARAMETERS = ("sigma0", "bound_penalty", "max_restarts")
#: The restart algorithms' names (``ieho_jax.optimizers.restart.RESTART_ALGORITHMS``).
RESTART_ALGORITHMS = _restart.RESTART_ALGORITHMS
is_restart_algorithm = _restart.is_restart_algorithm


#: ``max_evaluations`` of a restart run, checked (``num_generations`` refused).
check_restart_budget = _restart.check_restart_budget


def fixed_generations(population_size: int, num_generations, max_evaluations):
    """``num_generations`` of a fixed-population run given ``max_evaluations`` instead:
    ``G = max_evaluations // P`` (both given: a ParameterError unless they agree)."""
    if max_evaluations is None:
        return num_generations
    max_evaluations = check_int("max_evaluations", max_evaluations, 1)
    if num_generations is not None and num_generations != max_evaluations // population_size:
        raise ParameterError("give {max_evaluations} or {num_generations}, not both (or "
                             "consistent ones, as a config holds them)", "max_evaluations",
                             "num_generations")
    return _restart.generations_of_budget(population_size, max_evaluations)


def budget_generations(algorithms, budget, population_size, num_generations,
                       max_evaluations):
    """``num_generations`` of a compare / sweep of ``algorithms``: the restart algorithms'
    budget checked (:func:`check_restart_budget`: ``max_evaluations`` needed,
    ``num_generations`` refused) and, given ``max_evaluations``, ``G = max_evaluations // P``
    for the fixed-population ones (:func:`fixed_generations`, P from ``budget`` /
    ``population_size``)."""
    restart = [a for a in algorithms if is_restart_algorithm(a)]
    if restart:
        check_restart_budget(restart[0], num_generations, max_evaluations)
    if max_evaluations is not None and len(restart) < len(algorithms):
        num_generations = fixed_generations(
            Budget.of(budget, population_size=population_size).population_size,
            num_generations, max_evaluations)
    return num_generations


def check_hyperparams(algorithm: str, hp: dict) -> dict:
    unknown = sorted(set(hp) - set(RESTART_HYPERPARAMETERS))
    if unknown:
        raise ValueError(f"{algorithm} has no hyper-parameter {', '.join(unknown)}; its "
                         f"hyper-parameters are {list(RESTART_HYPERPARAMETERS)}")
    return dict(hp)


_FITNESS: dict = {}


def _task_fitness(task, backend: str):
    """(a Plan binding the task, ``fitness(key, population, params)``), one per (task,
    backend) so the compiled restart chunks are reused by later runs of the same task."""
    try:
        hit = _FITNESS.get((task, backend))
    except TypeError:  # an unhashable task value: no reuse
        hit = None
    if hit is not None:
        return hit
    # a Plan only to bind the task's fitness (one device; the population is sliced to its own
    # size, so population_size here is an upper bound of every padded size)
    plan = engine.plan_strategy("cmaes", task, 2, 1, {}, None, backend)
    plan = plan._replace(population_size=1 << 30, mesh=None)
    objective = engine.population_fitness(plan)

    def fitness(key, population, params):
        return objective(key, population, params)

    try:
        if len(_FITNESS) > 32:
            _FITNESS.clear()
        _FITNESS[(task, backend)] = (plan, fitness)
    except TypeError:
        pass
    return plan, fitness


def run_restart(algorithm: str, task, population_size, max_evaluations: int, seed: int,
                hp: dict, progress=None, backend: str = "xla") -> dict:
    """One restart run of ``algorithm`` on ``task``: a dict with the natural best values,
    best fitness, per-generation history, evaluations, restart log, hyper-parameter record,
    compile and run seconds (no compile/run split: both are in ``run_time_s``)."""
    hp = dict(hp)
    given = hp.pop("population_size", None)  # a compare / sweep record's λ0
    population_size = given if population_size is None else population_size
    hp = check_hyperparams(algorithm, hp)
    variant = _restart.restart_variant(algorithm)
    lam0 = (_restart.default_population_size(task.num_dims) if population_size is None
            else check_int("population_size", population_size, 2))
    plan, fitness = _task_fitness(task, backend)

    lower, upper = task.search_box
    start = time.perf_counter()
    result = _restart.restart_minimize(
        fitness, (np.asarray(lower), np.asarray(upper)), variant, max_evaluations,
        population_size,
        key=jax.random.key(seed), fitness_args=(task.params(),), fitness_takes_key=True,
        progress=progress, **hp)
    run_s = time.perf_counter() - start
    record = {"sigma0": float(hp.get("sigma0", 0.3)),
              "bound_penalty": float(hp.get("bound_penalty", 1.0)),
              "max_restarts": int(hp.get("max_restarts", 9))}
    return dict(plan=plan._replace(algorithm=algorithm.lower(), population_size=lam0,
                                   num_generations=len(result.history), hyper_record=record,
                                   strategy=None, factory=None),
                best=engine.natural(plan, result.best_solution),
                best_fitness=float(result.best_fitness),
                history=np.asarray(result.history, float),
                evaluations=int(result.num_evaluations), restarts=result.restarts,
                run_s=run_s)


def plan_restart(algorithm: str, task, max_evaluations: int, hyperparams=None,
                 backend: str = "xla"):
    """The compare / sweep plan of a restart run (a Plan of kind "restart").

    Its population_size is λ0 (``population_size`` among the hyper-parameters, default
    ``4 + ⌊3 ln D⌋``) and its ``chunks`` hold ``max_evaluations`` (the plan has no generation
    count)."""
    hp = dict(hyperparams or {})
    lam0 = hp.pop("population_size", None)
    lam0 = (_restart.default_population_size(task.num_dims) if lam0 is None
            else check_int("population_size", lam0, 2))
    hp = check_hyperparams(algorithm, hp)
    record = {"sigma0": float(hp.get("sigma0", 0.3)),
              "bound_penalty": float(hp.get("bound_penalty", 1.0)),
              "max_restarts": int(hp.get("max_restarts", 9)), "population_size": lam0}
    return engine.Plan(algorithm.lower(), "restart", None, None, hp, record, task, lam0, None,
                       task.num_steps(), task.params(), None, (max_evaluations,),
                       backend=backend)


def run_restart_seeds(plan, seeds, progress=None) -> list[dict]:
    """One restart run per seed of a ``"restart"`` plan (one after the other)."""
    return [run_restart(plan.algorithm, plan.task, plan.population_size, plan.chunks[0], seed,
                        dict(plan.hyper), progress, plan.backend) for seed in seeds]


def grid_names(algorithm: str) -> tuple[list[str], list[str]]:
    """(numeric hyper-parameters, options) a sweep grid of a restart algorithm may vary."""
    del algorithm
    return ["sigma0", "bound_penalty"], ["max_restarts"]


def name_of(algorithm) -> str | None:
    """A restart algorithm's recorded name, else None."""
    return algorithm.lower() if is_restart_algorithm(algorithm) else None


def run_plan_seeds(plan, seeds, callback, close) -> tuple:
    """Run ``seeds`` of a compare / sweep plan, a restart plan (one host-looped run per seed)
    or a fixed-population one (one compiled call): ``(winners (S, D) natural, best_fitness (S,),
    histories, compile_s, run_s, extra)``, ``extra`` holding per seed what a restart run's
    record adds (its evaluation count and restart log; ``{}`` otherwise). ``close()`` is
    called once the runs end (the progress bar's)."""
    seeds = list(seeds)
    try:
        if plan.kind == "restart":
            runs = run_restart_seeds(plan, seeds, callback)
            return (np.stack([r["best"] for r in runs]),
                    np.asarray([r["best_fitness"] for r in runs], dtype=float),
                    [r["history"] for r in runs], 0.0, sum(r["run_s"] for r in runs),
                    [{"num_evaluations": r["evaluations"], "restarts": r["restarts"]}
                     for r in runs])
        keys = jnp.stack([jax.random.key(s) for s in seeds])
        state, history, compile_s, run_s = engine.run_generations(plan, keys, callback)
    finally:
        close()
    return (engine.natural(plan, state.best_solution),
            np.asarray(state.best_fitness, dtype=float), history, compile_s, run_s,
            [{} for _ in seeds])
