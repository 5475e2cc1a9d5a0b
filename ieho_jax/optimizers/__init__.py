"""Population optimisers (IEHO, EHO, PSO, GWO) with an evosax-style ``init / ask / tell``,
the run protocol shared with the optax gradient runner, the ieho+adam composition, and
``minimize``."""

from .base import Strategy, sanitize_fitness
from .eho import EHOParams, ElephantState, make_eho
from .gwo import GWOParams, GWOState, make_gwo
from .ieho import IEHOParams, make_ieho
from .minimize import minimize
from .pso import PSOParams, PSOState, make_pso
from .registry import OPTIMIZERS, build_strategy, get_factory, get_optimizer, register_optimizer
from .run import OptimizeResult, Run, RunCarry, make_run

__all__ = [
    "OPTIMIZERS",
    "EHOParams",
    "ElephantState",
    "GWOParams",
    "GWOState",
    "IEHOParams",
    "OptimizeResult",
    "PSOParams",
    "PSOState",
    "Run",
    "RunCarry",
    "Strategy",
    "build_strategy",
    "get_factory",
    "get_optimizer",
    "make_eho",
    "make_gwo",
    "make_ieho",
    "make_pso",
    "make_run",
    "minimize",
    "register_optimizer",
    "sanitize_fitness",
]
