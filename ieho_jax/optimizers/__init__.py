"""Population optimisers (IEHO, EHO, PSO, GWO and the reference optimisers random search, DE,
CMA-ES) with an evosax-style ``init / ask / tell``, the run protocol shared with the optax
gradient runner, the ieho+adam composition, and ``minimize``."""

from .base import Strategy, sanitize_fitness
from .cmaes import CMAESParams, CMAESState, make_cmaes
from .de import DEParams, DEState, make_de
from .eho import EHOParams, ElephantState, make_eho
from .gwo import GWOParams, GWOState, make_gwo
from .ieho import IEHOParams, make_ieho
from .minimize import minimize
from .pso import PSOParams, PSOState, make_pso
from .random_search import RandomSearchParams, RandomSearchState, make_random_search
from .registry import OPTIMIZERS, build_strategy, get_factory, get_optimizer, register_optimizer
from .run import OptimizeResult, Run, RunCarry, make_run

__all__ = [
    "OPTIMIZERS",
    "CMAESParams",
    "CMAESState",
    "DEParams",
    "DEState",
    "EHOParams",
    "ElephantState",
    "GWOParams",
    "GWOState",
    "IEHOParams",
    "OptimizeResult",
    "PSOParams",
    "PSOState",
    "RandomSearchParams",
    "RandomSearchState",
    "Run",
    "RunCarry",
    "Strategy",
    "build_strategy",
    "get_factory",
    "get_optimizer",
    "make_cmaes",
    "make_de",
    "make_eho",
    "make_gwo",
    "make_ieho",
    "make_pso",
    "make_random_search",
    "make_run",
    "minimize",
    "register_optimizer",
    "sanitize_fitness",
]
