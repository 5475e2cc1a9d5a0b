"""Multi-objective tuning: ``tune("nsga2", objectives=(...), constraints={...})`` returns the
Pareto set of a task (docs/model.md#nsga2).

The fitness of a population is one rollout per candidate on the task's model, with the
task's noise, torque limit and effort weight (its objective's options), read as the named
metrics ``(P, M)`` (:data:`~ieho_jax.sim.constraints.OBJECTIVE_METRICS`: ``ise`` = ISE_x +
ISE_y and every metric of a rollout) and the total violation of the metric bounds ``(P,)``
(:mod:`ieho_jax.sim.constraints`); NSGA-II (:func:`~ieho_jax.optimizers.nsga2.make_mo_run`)
runs the whole budget as one compiled scan. The Pareto set is the feasible rank-0 points of
the final population (duplicates dropped), in natural units, ordered by the first objective.

Reported: the set's values ``(n, D)``, its objective metrics ``(n, M)`` as the run evaluated
them (tuning dt, the generation's noise), every metric of each point re-evaluated at
``eval_dt`` on the fixed noise key (as :func:`~ieho_jax.tune` reports a winner), and the
hypervolume of the ``(n, M)`` metrics with its reference point: the user's
``reference_point`` or, by default, 1.1 times the front's nadir (the largest value of each
objective over the set; :data:`REFERENCE_RULE`).
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Mapping

import jax
import jax.numpy as jnp
import numpy as np

from ieho_jax.optimizers import nsga2
from ieho_jax.sim.constraints import (
    CONSTRAINT_RULE,
    check_constraints,
    check_objective_names,
    metric_objectives,
    violation_of,
)
from ieho_jax.sim.objectives import single_rollout_fitness
from ieho_jax.sim.task import Task
from ieho_jax.tuning import engine
from ieho_jax.util.checks import jsonable, unavailable_as_none
from ieho_jax.util.errors import ParameterError, ParameterTypeError

#: How the default reference point of the hypervolume is chosen.
REFERENCE_RULE = "1.1 x nadir of the front (the largest value of each objective over the set)"
#: The algorithms that take ``objectives=``.
MULTI_OBJECTIVE = ("nsga2",)


@dataclasses.dataclass(frozen=True)
class ParetoResult:
    """Outcome of ``tune("nsga2", objectives=...)``: the Pareto set found.

    ``values`` holds one row per point of the set, one value per tuned name (``tuned``
    order, natural units); ``metrics`` the point's objective metrics (``objectives`` order)
    at the tuning dt, as the run evaluated them, on which ``hypervolume`` is computed with
    ``reference_point``; ``eval_metrics`` every metric of each point re-evaluated at the
    task's eval_dt on the fixed noise key (None for an unavailable one). ``config`` reruns
    it: ``tune(**result.config)``.
    """

    algorithm: str
    scenario: str
    objective: str
    controller: str
    seed: int
    objectives: tuple  # the metric names, M of them
    constraints: dict  # {metric: bound}
    tuned: tuple
    values: tuple  # (n, D)
    metrics: tuple  # (n, M)
    eval_metrics: tuple  # n dicts
    hypervolume: float
    reference_point: tuple | None  # (M,), None for an empty set
    reference_rule: str
    num_feasible: int  # feasible points of the final population (P of them)
    num_evaluations: int
    wall_time_s: float
    compile_time_s: float
    run_time_s: float
    config: dict
    backend: str = "xla"
    constraint_rule: str = "constraint-domination"

    @property
    def size(self) -> int:
        """The number of points of the Pareto set."""
        return len(self.values)

    def front(self) -> np.ndarray:
        """The objective metrics as an (n, M) float array."""
        return np.asarray(self.metrics, float).reshape(-1, len(self.objectives))

    def hypervolume_at(self, reference_point) -> float:
        """The hypervolume of the set's metrics for another reference point (e.g. one shared
        by several fronts)."""
        return nsga2.hypervolume(self.front(), reference_point)

    def to_dict(self) -> dict:
        """A plain JSON-serialisable dict (lists for tuples)."""
        out = dataclasses.asdict(self)
        for k in ("objectives", "tuned", "reference_point"):
            out[k] = None if out[k] is None else list(out[k])
        out["values"] = [list(v) for v in self.values]
        out["metrics"] = [list(v) for v in self.metrics]
        out["eval_metrics"] = [unavailable_as_none(dict(m)) for m in self.eval_metrics]
        out["kind"] = "pareto"
        return out

    @classmethod
    def from_dict(cls, data: Mapping) -> "ParetoResult":
        """The result of a :meth:`to_dict` (a ``pareto.json``)."""
        known = {f.name for f in dataclasses.fields(cls)}
        kw = {k: v for k, v in data.items() if k in known}
        for k in ("objectives", "tuned"):
            kw[k] = tuple(kw[k])
        kw["values"] = tuple(tuple(v) for v in kw["values"])
        kw["metrics"] = tuple(tuple(v) for v in kw["metrics"])
        kw["eval_metrics"] = tuple(dict(m) for m in kw["eval_metrics"])
        if kw.get("reference_point") is not None:
            kw["reference_point"] = tuple(kw["reference_point"])
        return cls(**kw)


def default_reference(front: np.ndarray) -> np.ndarray:
    """:data:`REFERENCE_RULE`: 1.1 x the nadir, ``nadir + 0.1 |nadir|`` per objective (a
    nadir of 0 gets 1e-12, so the reference stays beyond every point)."""
    nadir = np.max(front, axis=0)
    ref = nadir + 0.1 * np.abs(nadir)
    return np.where(ref > nadir, ref, nadir + 1e-12)


def check_reference(reference_point, m: int):
    """None, or M finite numbers."""
    if reference_point is None:
        return None
    try:
        ref = np.asarray(reference_point, float)
    except (TypeError, ValueError):
        raise ParameterTypeError(f"{{reference_point}} must be {m} numbers, got "
                                 f"{reference_point!r}", "reference_point") from None
    if ref.shape != (m,) or not np.all(np.isfinite(ref)):
        raise ParameterError(f"{{reference_point}} must be {m} finite numbers (one per "
                             f"objective), got {reference_point!r}", "reference_point")
    return ref


def check_multi_task(task: Task, objectives, constraints) -> tuple:
    """(names, constraints) checked against the task, before anything compiles."""
    if task.objective.fitness is not single_rollout_fitness:
        raise ParameterError(f"{{objectives}} reads the metrics of one rollout: objective "
                             f"{task.objective.name!r} is not a single-rollout objective "
                             "(use paper, realistic or hardware)", "objectives", "objective")
    return check_objective_names(objectives, task.T), check_constraints(constraints, task.T)


def _search_fitness(task: Task, names, cons, noisy: bool, backend: str):
    objectives = metric_objectives(task.model, names, cons, noisy=noisy, backend=backend)
    num_steps = task.num_steps()
    to_natural = task.to_natural if "log" in task.scales else None

    def fitness(key, population, params):
        if to_natural is not None:
            population = to_natural(population)
        return objectives(key, population, params, num_steps)

    return fitness


def tune_pareto(plan: engine.Plan, names, cons, seed: int, reference_point, t0: float,
                progress=None, config_fn=None) -> ParetoResult:
    """Run ``plan`` (an ``nsga2`` plan: its sizes, hyper-parameters and task) on the metric
    objectives ``names`` under the checked constraints ``cons``; see the module docstring.
    ``config_fn(plan, seed, **extra)`` writes the config (tune's)."""
    task = plan.task
    m = len(names)
    ref = check_reference(reference_point, m)
    if plan.mesh is not None and engine.num_devices(plan.mesh) > 1:
        raise ParameterError("{objectives}: multi-objective runs use one device (plan it "
                             "with devices=1)", "devices")
    engine.guard_run(plan)
    engine.guard_reports(task, plan.population_size)
    p, d, g = plan.population_size, task.num_dims, plan.num_generations
    fitness = _search_fitness(task, names, cons, plan.noisy, plan.backend)
    run = nsga2.make_mo_run(fitness, p, d, m, g, fitness_takes_key=True,
                            fitness_takes_data=True)
    dtype = plan.params.dt.dtype
    lower, upper = (jnp.asarray(b, dtype) for b in task.search_box)
    key = jax.random.key(seed)
    name = ("nsga2-run", task.model, names, cons, plan.noisy, plan.num_steps, p, g,
            plan.backend, task.scales)
    program, compile_s = engine.compiled(name, run, key, lower, upper, plan.hyper, plan.params)
    start = time.perf_counter()
    out = jax.block_until_ready(program(key, lower, upper, plan.hyper, plan.params))
    run_s = time.perf_counter() - start
    mask = np.asarray(out.pareto_mask())
    values = engine.natural(plan, np.asarray(out.population)[mask])
    front = np.asarray(out.objectives, float)[mask]
    values, keep = np.unique(values, axis=0, return_index=True)
    front = front[keep]
    order = np.lexsort(front.T[::-1])
    values, front = values[order], front[order]
    eval_metrics, c = (engine.evaluate_values(values, task, backend=plan.backend)
                       if len(values) else ([], 0.0))
    compile_s += c
    if ref is None and len(front):
        ref = default_reference(front)
    hv = nsga2.hypervolume(front, ref) if len(front) else 0.0
    if callable(progress):
        progress(g, g, hv)
    extra = {"objectives": list(names), "constraints": dict(cons),
             **({} if reference_point is None else {"reference_point": ref.tolist()})}
    for row in eval_metrics:
        row["violation"] = violation_of(row, cons) if cons else 0.0
    return ParetoResult(
        algorithm=plan.algorithm, scenario=task.scenario.name, objective=task.objective.name,
        controller=task.controller.name, seed=seed, objectives=tuple(names),
        constraints=dict(cons), tuned=tuple(task.tuned),
        values=tuple(tuple(float(v) for v in row) for row in values),
        metrics=tuple(tuple(float(v) for v in row) for row in front),
        eval_metrics=tuple(eval_metrics), hypervolume=float(hv),
        reference_point=None if ref is None else tuple(float(v) for v in ref),
        reference_rule="given" if reference_point is not None else REFERENCE_RULE,
        num_feasible=int(np.sum(np.asarray(out.violation) <= 0)),
        num_evaluations=int(out.num_evaluations), wall_time_s=time.perf_counter() - t0,
        compile_time_s=compile_s, run_time_s=run_s,
        config=jsonable(config_fn(plan, seed, **extra)), backend=plan.backend)


def constraint_report(metrics: Mapping, cons) -> dict:
    """The winner's constraints at eval_dt: {"bounds", "rule", "violation", "feasible"}."""
    v = violation_of(metrics, cons)
    return {"bounds": dict(cons), "rule": CONSTRAINT_RULE,
            "violation": v if math.isfinite(v) else None, "feasible": v == 0.0}


def read_pareto(data: Mapping) -> ParetoResult:
    """A ParetoResult from its dict, checking it is one."""
    if data.get("kind") != "pareto":
        raise ParameterError("{data} is not a Pareto result (no kind: pareto)", "data")
    return ParetoResult.from_dict(data)


__all__ = ["MULTI_OBJECTIVE", "REFERENCE_RULE", "ParetoResult", "check_multi_task",
           "constraint_report", "default_reference", "read_pareto", "tune_pareto"]
