"""Population optimisers (IEHO, EHO, PSO, GWO and the reference optimisers random search, DE,
CMA-ES, NSGA-II) with an evosax-style ``init / ask / tell`` (and any evosax strategy itself through
:func:`~ieho_jax.optimizers.evosax_adapter.from_evosax`), the one wrapper that applies the rules
every strategy obeys (:func:`~ieho_jax.optimizers.base.with_invariants`), the run protocol
shared with the optax gradient runner, the ieho+adam composition, and ``minimize``."""

from .base import (
    AskFn,
    InitFn,
    InitialFn,
    Strategy,
    TellFn,
    first_population,
    with_invariants,
)
from .cmaes import CMAESParams, make_cmaes
from .de import DEParams, make_de
from .eho import EHOParams, make_eho
from .evosax_adapter import from_evosax
from .gwo import GWOParams, make_gwo
from .ieho import IEHOParams, make_ieho
from .minimize import minimize
from .nsga2 import MultiResult, NSGA2Params, hypervolume, make_nsga2, minimize_multi
from .pso import PSOParams, make_pso
from .random_search import RandomSearchParams, make_random_search
from .registry import OPTIMIZERS, get_optimizer, register_optimizer
from .run import OptimizeResult, make_run

__all__ = [
    "OPTIMIZERS",
    "AskFn",
    "CMAESParams",
    "DEParams",
    "EHOParams",
    "GWOParams",
    "IEHOParams",
    "MultiResult",
    "NSGA2Params",
    "InitFn",
    "InitialFn",
    "OptimizeResult",
    "PSOParams",
    "RandomSearchParams",
    "Strategy",
    "TellFn",
    "first_population",
    "from_evosax",
    "get_optimizer",
    "hypervolume",
    "make_cmaes",
    "make_de",
    "make_eho",
    "make_gwo",
    "make_ieho",
    "make_nsga2",
    "make_pso",
    "make_random_search",
    "make_run",
    "minimize",
    "minimize_multi",
    "register_optimizer",
    "with_invariants",
]
