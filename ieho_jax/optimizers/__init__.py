"""Population optimisers (IEHO, EHO, PSO, GWO and the reference optimisers random search, DE,
CMA-ES) with an evosax-style ``init / ask / tell`` (and any evosax strategy itself through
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
    "with_invariants",
]
