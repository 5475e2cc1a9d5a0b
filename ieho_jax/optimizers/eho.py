"""Elephant Herding Optimisation (Wang, Deb & Coelho 2015; paper Table 1, eqs. 1-4).

The clan machinery here (sorting, dealing into clans, elitism) is shared with IEHO (``ieho.py``).

One update (the ``t``-th, ``t >= 1``; see ``base`` for the generation convention):

1. sort the last evaluated population by fitness (stable; NaN/inf count as +inf);
2. deal the ranks into ``num_clans`` clans of ``n = P / num_clans``: ``"round_robin"`` (default,
   Wang's code) gives clan ``c`` the ranks ``c, c + num_clans, ...``; ``"contiguous"`` gives it
   ranks ``c n ... c n + n - 1``. Member 0 of a clan is its matriarch ``m_i``, member ``n - 1``
   its worst;
3. eq. 1 for every member: ``x_new = x + alpha (m_i - x) * r``;
4. eq. 2 for the matriarch: ``x_new = beta * x_center`` (the clan mean of eq. 3, old positions);
5. eq. 4 for the worst: ``x = x_min + (x_max - x_min + 1) * r`` (``plus_one=False`` drops the 1);
6. clip into the box. New positions replace the old ones (no greedy selection).

Row ``k`` of the asked population is the new position of the elephant ranked ``k`` (0 = best).
``r`` is drawn per elephant and per dimension, from ``sample_noise``.

Elitism (``elitism=E``, Wang's code keeps 2): ``tell`` replaces the ``E`` worst of the newly
evaluated population by the ``E`` best of the previous one (positions and known fitness, so no
extra evaluations), before the next update sorts them.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp

from ieho_jax.util.checks import check_choice, check_int
from ieho_jax.util.errors import ParameterError, ParameterTypeError
from ieho_jax.util.warn import warn_user

from .base import (
    DEFAULT_NUM_GENERATIONS,
    DEFAULT_POPULATION_SIZE,
    Range,
    Strategy,
    check_bounds,
    check_sizes,
    clip,
    first_population,
    scalar,
    uniform_draws,
    uniform_population,
)

CLAN_LAYOUTS = ("round_robin", "contiguous")
EHO_PRESETS = (None, "wang")


class EHOParams(NamedTuple):
    """EHO's numeric hyper-parameters; their meaningful ranges are :data:`EHO_RANGES`."""


    alpha: jax.Array  # () eq. 1 scale factor (Table 3: 0.25; Wang: 0.5)
    beta: jax.Array  # () eq. 2 scale factor (Table 3: 0.4; Wang: 0.1)


EHO_RANGES = {
    # eq. 1 moves x by alpha r (m_i - x), r in [0, 1): alpha in [0, 2] keeps |1 - alpha r| <= 1
    "alpha": Range(0.0, 2.0,
                   why="eq. 1 scales x - m_i by 1 - alpha r, r in [0, 1): a contraction only here"),
    # eq. 2 puts the matriarch at beta x_center: a fraction of the clan centre
    "beta": Range(0.0, 1.0, why="eq. 2 scales the clan centre by this fraction"),
}


class ElephantState(NamedTuple):
    population: jax.Array  # (P, D) last evaluated population (elites merged in)
    fitness: jax.Array  # (P,) its sanitised fitness; +inf before generation 0 is told
    elite_solutions: jax.Array  # (E, D) best E of `population` (E = elitism, may be 0)
    elite_fitness: jax.Array  # (E,)
    best_solution: jax.Array  # (D,) best-so-far position (written by the run)
    best_fitness: jax.Array  # () best-so-far fitness, +inf until something finite (by the run)
    generation: jax.Array  # () int32, generations told so far (written by the run)
    lower: jax.Array  # (D,)
    upper: jax.Array  # (D,)


class ElephantNoise(NamedTuple):
    """Uniform ``[0, 1)`` draws of one update."""

    clan: jax.Array  # (C, n, D) r of eq. 1, per elephant and dimension
    matriarch: jax.Array  # (C, D) r of eq. 5 (IEHO; drawn but unused by EHO)
    worst: jax.Array  # (C, D) r of eq. 4 (EHO) / eq. 7 (IEHO)


def sample_noise(key, num_clans: int, clan_size: int, num_dims: int, dtype=None) -> ElephantNoise:
    """All random draws of one elephant update (one flat draw: clan, matriarch, worst)."""
    c, n, d = num_clans, clan_size, num_dims
    return ElephantNoise(*uniform_draws(key, [(c, n, d), (c, d), (c, d)], dtype))


def to_clans(sorted_population, num_clans: int, layout: str):
    """``(P, D)`` in rank order → ``(C, n, D)``: clan, member (0 = matriarch), dimension."""
    p, d = sorted_population.shape
    n = p // num_clans
    if layout == "round_robin":  # clan c holds ranks c, c + C, c + 2C, ...
        return sorted_population.reshape(n, num_clans, d).swapaxes(0, 1)
    return sorted_population.reshape(num_clans, n, d)  # clan c holds ranks c n ... c n + n - 1


def from_clans(clans, layout: str):
    """Inverse of ``to_clans``: ``(C, n, D)`` → ``(P, D)`` in rank order."""
    c, n, d = clans.shape
    if layout == "round_robin":
        return clans.swapaxes(0, 1).reshape(n * c, d)
    return clans.reshape(c * n, d)


def clan_center(clans):
    """eq. 3: mean position of each clan, ``(C, n, D) -> (C, D)``."""
    return jnp.mean(clans, axis=1)


def clan_updating(clans, alpha, noise_clan):
    """eq. 1 for every member: ``x + alpha (m_i - x) * r``. ``(C, n, D) -> (C, n, D)``."""
    matriarch = clans[:, :1, :]
    return clans + alpha * (matriarch - clans) * noise_clan


def eho_update(clans, m_g, noise, lower, upper, params, generation, *, plus_one: bool = True):
    """One EHO update on clans ``(C, n, D)`` (``m_g`` and ``generation`` unused)."""
    del m_g, generation
    new = clan_updating(clans, params.alpha, noise.clan)  # eq. 1
    new = new.at[:, 0].set(params.beta * clan_center(clans))  # eq. 2 (matriarch)
    width = upper - lower + (1.0 if plus_one else 0.0)
    new = new.at[:, -1].set(lower[None] + width[None] * noise.worst)  # eq. 4 (worst of each clan)
    return clip(new, lower, upper)


TABLE3_CLANS = 50  # Table 3's num_clans (for P = 400: clans of 8)
TABLE3_CLAN_SIZE = 8  # Table 3's elephants per clan (400 / 50)
_TOLD_CLANS: set = set()  # population sizes whose automatic num_clans was announced


def auto_clans(population_size: int) -> int:
    """The default ``num_clans``: about Table 3's 8 elephants per clan — the divisor of P
    nearest P / 8 (on a tie the larger), at most 50 (Table 3) and leaving >= 2 elephants per
    clan. 50 for P = 400 and above when 50 divides P; 2 for P = 16, 5 for 40, 10 for 80 and
    100; 1 (a single clan) when nothing larger qualifies (P < 4 or a prime).

    Chosen by measurement (``benchmarks/small_populations.py``, benchmarks/RESULTS.md): at
    P = 16, 40 and 80 clans of about 8 found the better optimum of the 5-D tuning task more
    often than clans of 2 (the default of 0.2.0: the largest divisor <= 50) or of 4."""
    if population_size < 2:
        return 1
    target = population_size / TABLE3_CLAN_SIZE
    ok = [c for c in range(1, min(TABLE3_CLANS, population_size // 2) + 1)
          if population_size % c == 0]
    return min(ok, key=lambda c: (abs(c - target), -c))


def check_clans(population_size: int, num_clans: int | None) -> int:
    """``num_clans`` must split ``population_size`` into clans of >= 2 (matriarch ≠ worst).

    None (not set by the user): :func:`auto_clans`; a warning, pointing at the user's call,
    says so once per population size when that is not Table 3's 50.
    """
    if num_clans is None:
        num_clans = auto_clans(population_size)
        if num_clans != TABLE3_CLANS and population_size not in _TOLD_CLANS:
            _TOLD_CLANS.add(population_size)
            warn_user(
                f"num_clans: Table 3's {TABLE3_CLANS} clans of {TABLE3_CLAN_SIZE} do not fit "
                f"population_size={population_size}; using num_clans={num_clans} "
                f"({population_size // num_clans} elephants per clan, the nearest to "
                f"{TABLE3_CLAN_SIZE} that divides it). Pass num_clans to choose another.")
        return num_clans
    num_clans = check_int("num_clans", num_clans, 1)
    if population_size % num_clans:
        raise ParameterError(
            f"{{population_size}}={population_size} is not divisible by "
            f"{{num_clans}}={num_clans}", "num_clans", "population_size")
    if population_size // num_clans < 2:
        raise ParameterError(
            f"clans need at least 2 elephants (matriarch and worst); {{population_size}}="
            f"{population_size} with {{num_clans}}={num_clans} gives "
            f"{population_size // num_clans}", "num_clans", "population_size")
    return num_clans


def make_elephant_strategy(
    name: str,
    population_size: int,
    num_dims: int,
    num_generations: int,
    num_clans: int,
    elitism: int,
    clan_layout: str,
    default_params,
    update_clans: Callable,
    options: dict,
    param_ranges=None,
) -> Strategy:
    """The shared EHO/IEHO ask/tell around a clan update ``update_clans``."""
    p, d, c, e = population_size, num_dims, num_clans, elitism
    n = p // c

    def init(key, lower, upper, params) -> ElephantState:
        del params
        lower, upper = check_bounds(lower, upper, d)
        population = uniform_population(key, lower, upper, p)
        inf = jnp.full((), jnp.inf, lower.dtype)
        return ElephantState(
            population=population,
            fitness=jnp.full((p,), jnp.inf, lower.dtype),
            elite_solutions=population[:e],
            elite_fitness=jnp.full((e,), jnp.inf, lower.dtype),
            best_solution=population[0],
            best_fitness=inf,
            generation=jnp.zeros((), jnp.int32),
            lower=lower,
            upper=upper,
        )

    def ask(key, state: ElephantState, params):
        order = jnp.argsort(state.fitness, stable=True)
        ranked = state.population[order]
        clans = to_clans(ranked, c, clan_layout)
        noise = sample_noise(key, c, n, d, ranked.dtype)
        new = update_clans(
            clans, ranked[0], noise, state.lower, state.upper, params, state.generation
        )
        return from_clans(new, clan_layout), state

    def tell(population, fitness, state: ElephantState, params) -> ElephantState:
        del params
        elite_solutions, elite_fitness = state.elite_solutions, state.elite_fitness
        if e > 0:
            worst = jnp.argsort(fitness, stable=True)[p - e :]  # the E worst, best first
            use = state.generation > 0  # no elites before the first evaluation
            population = jnp.where(use, population.at[worst].set(elite_solutions), population)
            fitness = jnp.where(use, fitness.at[worst].set(elite_fitness), fitness)
            best = jnp.argsort(fitness, stable=True)[:e]
            elite_solutions, elite_fitness = population[best], fitness[best]
        return state._replace(
            population=population,
            fitness=fitness,
            elite_solutions=elite_solutions,
            elite_fitness=elite_fitness,
        )

    return Strategy(name, p, d, num_generations, default_params, init, ask, tell,
                    static_options=options, param_ranges=param_ranges, initial=first_population())


def make_eho(
    population_size: int = DEFAULT_POPULATION_SIZE,
    num_dims: int = 3,
    *,
    num_clans: int | None = None,
    num_generations: int = DEFAULT_NUM_GENERATIONS,
    elitism: int | None = None,
    clan_layout: str = "round_robin",
    plus_one: bool = True,
    preset: str | None = None,
) -> Strategy:
    """Build EHO (paper Table 1) for static sizes.

    Args:
      population_size: P, number of elephants (Table 3: 400).
      num_dims: D, search-space dimension.
      num_clans: number of clans; must divide P into clans of >= 2 (Table 3: 50). None:
        about Table 3's 8 elephants per clan, the divisor of P nearest P / 8, at most 50
        (:func:`~ieho_jax.optimizers.eho.auto_clans`: 50 for P = 400, 5 for P = 40; a
        warning says so once when it is not 50).
      num_generations: schedule length G (unused by EHO; accepted for a uniform interface).
      elitism: E best kept from one generation to the next (default 0; 2 with ``preset="wang"``).
      clan_layout: ``"round_robin"`` (default) or ``"contiguous"`` dealing of ranks into clans.
      plus_one: keep the ``+ 1`` of eq. 4 (default, as printed and in Wang's code).
      preset: ``None`` (Table 3: alpha 0.25, beta 0.4, no elitism) or ``"wang"`` (Wang's own
        defaults: alpha 0.5, beta 0.1, elitism 2).

    Returns:
      A ``Strategy`` whose params are ``EHOParams(alpha, beta)``.
    """
    population_size, num_dims, num_generations = check_sizes(population_size, num_dims,
                                                             num_generations)
    num_clans = check_clans(population_size, num_clans)
    check_choice("clan_layout", clan_layout, CLAN_LAYOUTS)
    check_choice("preset", preset, EHO_PRESETS)
    if not isinstance(plus_one, bool):
        raise ParameterTypeError(f"{{plus_one}} must be a bool, got {plus_one!r}", "plus_one")
    if elitism is None:
        elitism = 2 if preset == "wang" else 0
    elitism = check_int("elitism", elitism, 0)
    if elitism >= population_size:
        raise ParameterError(f"{{elitism}}={elitism} must be < {{population_size}}="
                             f"{population_size}", "elitism", "population_size")
    if preset == "wang":
        default_params = EHOParams(alpha=scalar(0.5), beta=scalar(0.1))
    else:
        default_params = EHOParams(alpha=scalar(0.25), beta=scalar(0.4))

    def update(clans, m_g, noise, lower, upper, params, generation):
        return eho_update(clans, m_g, noise, lower, upper, params, generation, plus_one=plus_one)

    options = dict(
        num_clans=num_clans,
        elitism=elitism,
        clan_layout=clan_layout,
        plus_one=plus_one,
        preset=preset,
    )
    return make_elephant_strategy(
        "eho",
        population_size,
        num_dims,
        num_generations,
        num_clans,
        elitism,
        clan_layout,
        default_params,
        update,
        options,
        EHO_RANGES,
    )
