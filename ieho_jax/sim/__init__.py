"""The simulation: the composed rollout, ensembles, objectives, tasks and evaluate/simulate."""

from ieho_jax.sim.api import evaluate, evaluate_ensemble, simulate
from ieho_jax.sim.ensemble import Ensemble
from ieho_jax.sim.kernel import BACKENDS
from ieho_jax.sim.objectives import (
    OBJECTIVES,
    FitnessFn,
    Objective,
    get_objective,
    register_objective,
    robust_objective,
)
from ieho_jax.sim.rollout import METRIC_NAMES, Metrics, Trajectory, rollout
from ieho_jax.sim.task import Task, from_config, make_task

__all__ = [
    "BACKENDS",
    "Ensemble",
    "FitnessFn",
    "METRIC_NAMES",
    "Metrics",
    "OBJECTIVES",
    "Objective",
    "Task",
    "Trajectory",
    "evaluate",
    "evaluate_ensemble",
    "from_config",
    "get_objective",
    "make_task",
    "register_objective",
    "robust_objective",
    "rollout",
    "simulate",
]
