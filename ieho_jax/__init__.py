"""ieho_jax: JAX-vectorised batch tuning of trajectory-tracking controllers for a mobile robot.

Public API (re-exports only):

* :func:`evaluate`, :func:`simulate` — the batched closed-loop rollout
  (docs/model.md#discretisation);
* :func:`make_task`, :class:`Task` — the model (plant, controller, scenario, objective), the
  simulation settings and the tuned parameters as one declarative, validated value;
* :class:`Controller` (built-ins :data:`STSM`, :data:`SMC`, :data:`PID`), :class:`Gain`,
  :class:`Scenario`, :class:`Objective`, :class:`Strategy` and their registries
  (``register_controller``, ``register_scenario``, ``register_objective``,
  ``register_optimizer``): a user's own values are accepted wherever a name is;
* :func:`minimize`, :func:`get_optimizer`, ``OPTIMIZERS`` — IEHO, EHO, PSO, GWO and the
  reference optimisers (docs/model.md#optimisers);
* :func:`tune`, :func:`compare`, :class:`TuneResult`, :class:`Budget` — whole tuning runs
  (docs/model.md#optimisers);
* :func:`sweep` — algorithms × grids × scenarios × seeds, streamed to a JSON-lines file;
* :class:`ParameterError` — the error of bad input, naming the parameter it is about;
* :func:`use_cpu_cores` — one XLA host device per CPU core (call before JAX starts).
"""

from ieho_jax.optimizers import (
    OPTIMIZERS,
    OptimizeResult,
    Strategy,
    get_optimizer,
    make_run,
    minimize,
    register_optimizer,
)
from ieho_jax.physics import (
    CONTROLLERS,
    PID,
    PRESETS,
    ROBOT,
    SCENARIOS,
    SMC,
    STSM,
    Controller,
    ControllerContext,
    ControllerInput,
    DisturbanceParams,
    Gain,
    KinematicParams,
    Plant,
    RobotParams,
    Scenario,
    register_controller,
    register_scenario,
    zeros_init,
)
from ieho_jax.sharding import use_cpu_cores
from ieho_jax.sim import (
    METRIC_NAMES,
    OBJECTIVES,
    Metrics,
    Objective,
    Task,
    Trajectory,
    evaluate,
    from_config,
    make_task,
    register_objective,
    simulate,
)
from ieho_jax.tuning import Budget, TuneResult, compare, sweep, tune
from ieho_jax.util import paper
from ieho_jax.util.errors import ParameterError

__version__ = "0.2.0"

__all__ = [
    "Budget",
    "CONTROLLERS",
    "Controller",
    "ControllerContext",
    "ControllerInput",
    "DisturbanceParams",
    "Gain",
    "KinematicParams",
    "METRIC_NAMES",
    "Metrics",
    "OBJECTIVES",
    "OPTIMIZERS",
    "Objective",
    "OptimizeResult",
    "PID",
    "PRESETS",
    "ParameterError",
    "Plant",
    "ROBOT",
    "RobotParams",
    "SCENARIOS",
    "SMC",
    "STSM",
    "Scenario",
    "Strategy",
    "Task",
    "Trajectory",
    "TuneResult",
    "compare",
    "evaluate",
    "from_config",
    "get_optimizer",
    "make_run",
    "make_task",
    "minimize",
    "paper",
    "register_controller",
    "register_objective",
    "register_optimizer",
    "register_scenario",
    "simulate",
    "sweep",
    "tune",
    "use_cpu_cores",
    "zeros_init",
]
