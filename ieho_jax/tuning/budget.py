"""The run budget shared by :func:`~ieho_jax.tune`, :func:`~ieho_jax.compare` and
:func:`~ieho_jax.sweep`: population size, generations and seeds, as one checked value."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable

import numpy as np

from ieho_jax.optimizers.base import DEFAULT_NUM_GENERATIONS, DEFAULT_POPULATION_SIZE
from ieho_jax.util.checks import check_int, check_seed
from ieho_jax.util.errors import ParameterError, ParameterTypeError

MAX_SEED_COUNT = 2**20  # seeds of one call: each is a whole population run in the same batch


def check_seeds(seeds) -> tuple:
    """A count N (seeds 0..N-1) or a sequence of int seeds, non-empty, none repeated.

    At most :data:`MAX_SEED_COUNT` seeds: all of them run in one batched call, and a count
    beyond that (a typo such as ``--seeds 99999999999``) is refused before the list is built.
    """
    if isinstance(seeds, (int, np.integer)) and not isinstance(seeds, bool):
        if seeds < 1:
            raise ParameterError(f"{{seeds}} must be a count N >= 1 (seeds 0..N-1) or a list "
                                 f"of int seeds, got {seeds}", "seeds")
        seeds = range(int(seeds))
    if isinstance(seeds, range) and len(seeds) > MAX_SEED_COUNT:
        raise ParameterError(f"{{seeds}}: {len(seeds)} seeds are more than one batched call "
                             f"takes (at most {MAX_SEED_COUNT}); split them over several calls",
                             "seeds")
    if isinstance(seeds, (str, bytes, bool)) or not isinstance(seeds, Iterable) or (
            isinstance(seeds, np.ndarray) and seeds.ndim != 1):
        raise ParameterTypeError(f"{{seeds}} must be a count N (seeds 0..N-1) or a list of "
                                 f"int seeds, got {type(seeds).__name__} {seeds!r}", "seeds")
    out = tuple(check_seed(s) for s in seeds)
    if not out:
        raise ParameterError("{seeds} must hold at least one seed", "seeds")
    if len(set(out)) != len(out):
        raise ParameterError(f"{{seeds}} must not repeat, got {list(out)}", "seeds")
    return out


@dataclasses.dataclass(frozen=True)
class Budget:
    """What a tuning run may spend: P candidates per generation for G generations, for each
    seed (one run per seed; ``tune`` runs one, ``compare`` and ``sweep`` batch them).

    Args:
      population_size: P (Table 3: 400; the number of starts of a gradient run).
      num_generations: G (Table 3: 60; the number of steps of a gradient run).
      seeds: the seeds: an int seed count N (0..N-1) or a sequence of seeds.
    """

    population_size: int = DEFAULT_POPULATION_SIZE
    num_generations: int = DEFAULT_NUM_GENERATIONS
    seeds: tuple = (0,)

    def __post_init__(self):
        object.__setattr__(self, "population_size",
                           check_int("population_size", self.population_size, 1))
        object.__setattr__(self, "num_generations",
                           check_int("num_generations", self.num_generations, 1))
        object.__setattr__(self, "seeds", check_seeds(self.seeds))

    @property
    def seed(self) -> int:
        """The seed of a single run (the first)."""
        return self.seeds[0]

    @classmethod
    def of(cls, budget: "Budget | None" = None, **given) -> "Budget":
        """``budget`` (default: the defaults) with the given keywords (None: not given)."""
        if budget is not None and not isinstance(budget, Budget):
            raise ParameterTypeError(f"{{budget}} must be a Budget, got {budget!r}", "budget")
        base = budget if budget is not None else cls()
        changes = {k: v for k, v in given.items() if v is not None}
        return dataclasses.replace(base, **changes) if changes else base


__all__ = ["Budget", "check_seeds"]
