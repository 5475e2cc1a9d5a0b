"""Optimisers by name: ``OPTIMIZERS`` and ``get_optimizer``."""

from __future__ import annotations

import inspect
from typing import Callable

from .base import Strategy
from .eho import make_eho
from .gwo import make_gwo
from .ieho import make_ieho
from .pso import make_pso

# name -> factory(population_size, num_dims, **static_options) -> Strategy.
# EHO with Wang's own settings is ``get_optimizer("eho", ..., preset="wang")``.
OPTIMIZERS: dict[str, Callable[..., Strategy]] = {
    "ieho": make_ieho,
    "eho": make_eho,
    "pso": make_pso,
    "gwo": make_gwo,
}


def get_factory(name: str) -> Callable[..., Strategy]:
    """The factory registered under ``name`` (ValueError listing the names otherwise)."""
    if not isinstance(name, str):
        raise TypeError(f"algorithm must be a string, got {type(name).__name__}")
    try:
        return OPTIMIZERS[name.lower()]
    except KeyError:
        raise ValueError(
            f"unknown algorithm {name!r}; available: {sorted(OPTIMIZERS)}, or a gradient "
            f"optimiser: an optax name (adam, sgd, adamw, ...) or 'ieho+adam' (tune only)"
        ) from None


def static_option_names(name: str) -> list[str]:
    """Keyword options of an algorithm's factory (``num_generations`` included)."""
    sig = inspect.signature(get_factory(name))
    return [k for k, v in sig.parameters.items() if v.kind is inspect.Parameter.KEYWORD_ONLY]


def get_optimizer(name: str, population_size: int = 400, num_dims: int = 3, **static) -> Strategy:
    """Build the optimiser ``name`` ("ieho", "eho", "pso", "gwo") for static sizes.

    ``static`` are the factory's keyword options (e.g. ``num_clans``, ``num_generations``,
    ``elitism``, ``clan_layout``, ``center_mode``, ``preset``); unknown ones raise a ValueError.
    """
    factory = get_factory(name)
    valid = static_option_names(name)
    unknown = [k for k in static if k not in valid]
    if unknown:
        raise ValueError(f"unknown option(s) {unknown} for {name!r}; valid options are {valid}")
    return factory(population_size, num_dims, **static)
