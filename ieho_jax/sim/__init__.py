"""The simulation: the composed rollout, ensembles, objectives, tasks and evaluate/simulate."""

from ieho_jax.sim.api import evaluate, evaluate_ensemble, simulate
from ieho_jax.sim.kernel import BACKENDS, pallas_rollout, resolve_backend
from ieho_jax.sim.objectives import (
    OBJECTIVES,
    Objective,
    get_objective,
    register_objective,
    robust_objective,
)
from ieho_jax.sim.rollout import METRIC_NAMES, Metrics, Model, RolloutParams, Trajectory, rollout
from ieho_jax.sim.task import Task, from_config, make_task

__all__ = [
    "BACKENDS",
    "METRIC_NAMES",
    "Metrics",
    "Model",
    "OBJECTIVES",
    "Objective",
    "RolloutParams",
    "Task",
    "Trajectory",
    "evaluate",
    "evaluate_ensemble",
    "from_config",
    "get_objective",
    "make_task",
    "pallas_rollout",
    "register_objective",
    "resolve_backend",
    "robust_objective",
    "rollout",
    "simulate",
]
