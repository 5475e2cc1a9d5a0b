"""Optimisers by name: ``OPTIMIZERS``, ``register_optimizer``, ``get_optimizer``.

A *factory* is ``factory(population_size, num_dims, *, num_generations, **static) -> Strategy``
(keyword-only arguments are its static options). Everywhere an algorithm name is accepted a
factory itself may be passed instead; ``register_optimizer`` makes a user's factory available
by name (``tune``, ``compare``, ``sweep``, ``minimize`` and the CLI's choices).
"""

from __future__ import annotations

import inspect
from typing import Any, Callable, Mapping

import jax
import numpy as np

from ieho_jax.util.checks import check_int, jsonable
from ieho_jax.util.errors import ParameterError, ParameterTypeError
from ieho_jax.util.fingerprint import definition_hash
from ieho_jax.util.registry import check_name
from ieho_jax.util.schema import stored_float

from .base import (
    DEFAULT_POPULATION_SIZE,
    Strategy,
    check_strategy,
    replace_params,
    with_invariants,
)
from .cmaes import make_cmaes
from .de import make_de
from .eho import make_eho
from .gwo import make_gwo
from .ieho import make_ieho
from .nsga2 import make_nsga2
from .pso import make_pso
from .random_search import make_random_search

# name -> factory(population_size, num_dims, **static_options) -> Strategy. EHO with Wang's own
# settings is ``get_optimizer("eho", ..., preset="wang")``. The last three are reference optimisers
# from outside the paper (docs/model.md#reference_optimisers), baselines for the four.
#: The optimisers by name: name -> factory (ieho, eho, pso, gwo, random, de, cmaes, nsga2 and any
#: registered with :func:`register_optimizer`); see docs/model.md#optimisers.
OPTIMIZERS: dict[str, Callable[..., Strategy]] = {
    "ieho": make_ieho,
    "eho": make_eho,
    "pso": make_pso,
    "gwo": make_gwo,
    "random": make_random_search,
    "de": make_de,
    "cmaes": make_cmaes,
    "nsga2": make_nsga2,
}


#: The optimisers this package defines (identified by name alone in configs).
BUILT_IN_OPTIMIZERS: dict[str, Callable[..., Strategy]] = dict(OPTIMIZERS)


def algorithm_identity(algorithm) -> str | None:
    """None for a built-in optimiser under its own name, else the fingerprint of the factory's
    definition (:mod:`ieho_jax.util.fingerprint`), which configs record besides the name."""
    factory = get_factory(algorithm)
    if BUILT_IN_OPTIMIZERS.get(algorithm_name(algorithm)) is factory:
        return None
    return definition_hash(factory)


def check_algorithm_identity(algorithm, recorded: str | None) -> None:
    """A one-line ParameterError when the optimiser a config names (``algorithm``) is not
    the one it recorded (``recorded``: its ``algorithm_fingerprint``, None for a built-in)."""
    if recorded is not None and not isinstance(recorded, str):
        raise ParameterTypeError(f"{{algorithm_fingerprint}} must be a string, got "
                                 f"{recorded!r}", "algorithm_fingerprint")
    if isinstance(algorithm, str) and algorithm.lower() not in OPTIMIZERS:
        was = " (the run used an unregistered optimiser)" if recorded is not None else ""
        raise ParameterError(f"the config's {{algorithm}} {algorithm!r} is not registered{was}: "
                             f"register the same optimiser first, register_optimizer("
                             f"{algorithm!r}, factory)", "algorithm")
    actual = algorithm_identity(algorithm)
    if actual == recorded:
        return
    name = algorithm_name(algorithm)
    if recorded is None:
        raise ParameterError(f"the config's {{algorithm}} {name!r} is the built-in one, but "
                             f"{name!r} is now registered with another factory (fingerprint "
                             f"{actual}): register the built-in back under {name!r}, or "
                             "register yours under a new name", "algorithm")
    now = "the built-in" if actual is None else f"fingerprint {actual}"
    raise ParameterError(f"the config's {{algorithm}} {name!r} (fingerprint {recorded}) is not "
                         f"the optimiser registered under that name now ({now}): register the "
                         f"same factory under {name!r}, or give it a new name", "algorithm")


def register_optimizer(name: str, factory: Callable[..., Strategy], *,
                       replace: bool = False) -> Callable[..., Strategy]:
    """Make ``factory`` available under ``name`` wherever an algorithm name is accepted
    (a lower-case safe name, :func:`~ieho_jax.util.registry.check_name`: it names files)."""
    check_name(name, "optimiser")
    if name != name.lower():
        raise ParameterError(f"an optimiser's {{name}} must be lower-case, got {name!r}", "name")
    if not callable(factory):
        raise TypeError(f"factory must be callable, got {factory!r}")
    if name in OPTIMIZERS and not replace and OPTIMIZERS[name] is not factory:
        raise ValueError(f"an optimiser named {name!r} is already registered "
                         "(pass replace=True to replace it)")
    OPTIMIZERS[name] = factory
    return factory


def get_factory(algorithm) -> Callable[..., Strategy]:
    """The factory registered under ``algorithm``, or ``algorithm`` itself if it is one."""
    if callable(algorithm) and not isinstance(algorithm, str):
        return algorithm
    if not isinstance(algorithm, str):
        raise TypeError(f"algorithm must be a name or a strategy factory, got "
                        f"{type(algorithm).__name__}")
    try:
        return OPTIMIZERS[algorithm.lower()]
    except KeyError:
        raise ValueError(
            f"unknown algorithm {algorithm!r}; available: {sorted(OPTIMIZERS)}, or a gradient "
            f"optimiser: an optax name (adam, sgd, adamw, ...) or 'ieho+adam' (tune only); a "
            f"user's optimiser must be registered (register_optimizer({algorithm!r}, factory))"
            " before a config naming it can be rerun"
        ) from None


def algorithm_name(algorithm) -> str:
    """The name an algorithm is known by before its strategy is built (a factory's registered
    name, else the factory's own); a run records its strategy's (:func:`build_strategy`)."""
    if isinstance(algorithm, str):
        get_factory(algorithm)
        return algorithm.lower()
    for name, factory in OPTIMIZERS.items():
        if factory is algorithm:
            return name
    return getattr(algorithm, "__name__", type(algorithm).__name__)


def recorded_name(algorithm, strategy: Strategy) -> str:
    """The name a run of ``algorithm`` records: a registered name as given, else (a factory
    passed itself) the name under which that factory is registered, else its strategy's
    own ``Strategy.name`` — which a config reruns once the factory is registered under it
    (``register_optimizer(strategy.name, factory)``)."""
    if isinstance(algorithm, str):
        return algorithm.lower()
    for name, factory in OPTIMIZERS.items():
        if factory is algorithm:
            return name
    return str(strategy.name)


def static_option_names(algorithm) -> list[str]:
    """Keyword options of an algorithm's factory (``num_generations`` included)."""
    try:
        sig = inspect.signature(get_factory(algorithm))
    except (TypeError, ValueError):  # pragma: no cover - builtins without a signature
        return ["num_generations"]
    return [k for k, v in sig.parameters.items() if v.kind is inspect.Parameter.KEYWORD_ONLY]


def get_optimizer(name, population_size: int = DEFAULT_POPULATION_SIZE, num_dims: int = 3,
                  **static) -> Strategy:
    """Build the optimiser ``name`` (or factory) for static sizes, checked and with the rules
    every strategy obeys applied (:func:`~ieho_jax.optimizers.base.with_invariants`): its
    ``init`` / ``ask`` / ``tell`` run as they are, in a ``lax.scan`` or a Python loop.

    ``static`` are the factory's keyword options (e.g. ``num_clans``, ``num_generations``,
    ``elitism``, ``clan_layout``, ``center_mode``, ``preset``); unknown ones raise a ValueError.
    """
    factory = get_factory(name)
    valid = static_option_names(name)
    unknown = [k for k in static if k not in valid]
    if unknown:
        raise ValueError(f"unknown option(s) {unknown} for {algorithm_name(name)!r}; valid "
                         f"options are {valid}")
    return with_invariants(check_strategy(factory(population_size, num_dims, **static)))


def build_strategy(algorithm, population_size, num_dims: int, num_generations,
                   hyperparams: Mapping[str, Any] | None = None) -> tuple:
    """(name, Strategy, params, JSON record of every hyper-parameter and option).

    ``hyperparams`` mixes numeric hyper-parameters (traced ``params``: new values never
    recompile) and static options of the factory; an unknown name is a ValueError listing
    both kinds.
    """
    factory = get_factory(algorithm)
    name = algorithm_name(algorithm)  # for messages until the strategy names itself
    population_size = check_int("population_size", population_size, 2)
    num_generations = check_int("num_generations", num_generations, 1)
    hyperparams = dict(hyperparams or {})
    options = [k for k in static_option_names(algorithm) if k != "num_generations"]
    static = {k: v for k, v in hyperparams.items() if k in options}
    numeric = {k: v for k, v in hyperparams.items() if k not in options}
    strategy: Strategy = factory(population_size, num_dims, num_generations=num_generations,
                                 **static)
    if not isinstance(strategy, Strategy):
        raise TypeError(f"the factory of {name!r} must return a Strategy, got "
                        f"{type(strategy).__name__}")
    strategy = with_invariants(check_strategy(strategy))
    name = recorded_name(algorithm, strategy)
    valid = list(strategy.default_params._fields)
    unknown = [k for k in numeric if k not in valid]
    if unknown:
        raise ValueError(
            f"{name} has no hyper-parameter {', '.join(unknown)}; its hyper-parameters are "
            f"{valid or 'none'} and its options {options or 'none'}"
        )
    for k, v in numeric.items():
        if np.ndim(v) != 0:
            raise ParameterError(f"hyper-parameter {{{k}}} must be a scalar, got shape "
                                 f"{np.shape(v)}", k)
    params = replace_params(strategy.default_params, numeric, strategy.param_ranges)
    # The values as given (0.9, not the float32 0.8999999761581421): a config written in
    # float32 equals the same run's config under x64.
    record = {k: stored_float(numeric[k] if k in numeric and not isinstance(
        numeric[k], jax.core.Tracer) else v) for k, v in params._asdict().items()}
    record.update(jsonable(dict(strategy.options)))
    return name, strategy, params, record
