"""ieho_jax: JAX-vectorised batch tuning of super-twisting sliding-mode controllers.

Public API (re-exports only):

* :func:`evaluate`, :func:`simulate` — the batched closed-loop rollout (MODEL.md §6, §9);
* :func:`minimize`, :func:`get_optimizer`, ``OPTIMIZERS`` — IEHO, EHO, PSO, GWO (MODEL.md §12);
* :func:`tune`, :func:`compare`, :class:`TuneResult` — whole tuning runs (MODEL.md §9-§13);
* :func:`sweep` — algorithms × grids × scenarios × seeds, streamed to a JSON-lines file;
* :class:`RobotParams`, :class:`KinematicParams`, :class:`DisturbanceParams`, ``SCENARIOS``.
"""

from ieho_jax.controller import KinematicParams
from ieho_jax.disturbance import DisturbanceParams
from ieho_jax.optimizers import OPTIMIZERS, OptimizeResult, get_optimizer, make_run, minimize
from ieho_jax.robot import PRESETS, RobotParams
from ieho_jax.rollout import METRIC_NAMES, Metrics, Trajectory, evaluate, simulate
from ieho_jax.scenarios import SCENARIOS
from ieho_jax.tuning import TuneResult, compare, tune
from ieho_jax.sweep import sweep  # noqa: E402  (the function shadows the module name)

__version__ = "0.1.0"

__all__ = [
    "DisturbanceParams",
    "KinematicParams",
    "METRIC_NAMES",
    "Metrics",
    "OPTIMIZERS",
    "OptimizeResult",
    "PRESETS",
    "RobotParams",
    "SCENARIOS",
    "Trajectory",
    "TuneResult",
    "compare",
    "evaluate",
    "get_optimizer",
    "make_run",
    "minimize",
    "simulate",
    "sweep",
    "tune",
]
