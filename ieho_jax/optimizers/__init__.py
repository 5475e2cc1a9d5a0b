"""Population optimisers (IEHO, EHO, PSO, GWO) with an evosax-style ``init / ask / tell``."""

from .base import Strategy, sanitize_fitness
from .eho import EHOParams, ElephantState, make_eho
from .gwo import GWOParams, GWOState, make_gwo
from .ieho import IEHOParams, make_ieho
from .minimize import OptimizeResult, Run, RunCarry, make_run, minimize
from .pso import PSOParams, PSOState, make_pso
from .registry import OPTIMIZERS, get_optimizer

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
    "get_optimizer",
    "make_eho",
    "make_gwo",
    "make_ieho",
    "make_pso",
    "make_run",
    "minimize",
    "sanitize_fitness",
]
