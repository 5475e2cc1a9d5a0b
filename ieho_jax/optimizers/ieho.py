"""Improved Elephant Herding Optimisation (paper section 3, Table 2, eqs. 5-7).

EHO (``eho.py``: sort, clans, eq. 1 for every member) with three changes, read literally:

* eq. 6: ``alpha = 2 it / MaxIt`` with ``it = t`` (the update index, ``1 <= t <= G - 1``, equal
  to ``state.generation`` when the update is made) and ``MaxIt = G = num_generations``;
  ``alpha_schedule="falling"`` uses ``2 (1 - it / MaxIt)`` instead.
* eq. 5 (matriarch): ``x_new = m_i + beta x_center + Gamma (m_g - m_i) + R0 r`` with ``m_g`` the
  best elephant of the last evaluated population (the best matriarch; not the best-so-far);
  ``center_mode="relative"`` uses ``beta (x_center - m_i)``.
* eq. 7 (worst of each clan): ``x = x_worst + Gamma (m_g - x_worst) + R0 r``.
* ``r0_mode="symmetric"`` replaces ``R0 r`` by ``R0 (2 r - 1)`` in eqs. 5 and 7.
* Positions are clipped into the box after the update. ``Gamma`` is just a value (the text says
  ``[0, 1]``, Table 3 uses 1.9).

``R0 r`` is an absolute offset (not scaled by the box width), as printed.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ieho_jax.util.checks import check_choice, check_int, float_dtype
from ieho_jax.util.errors import ParameterError

from .base import (
    DEFAULT_NUM_GENERATIONS,
    DEFAULT_POPULATION_SIZE,
    Range,
    Strategy,
    check_sizes,
    clip,
    scalar,
)
from .eho import (
    CLAN_LAYOUTS,
    check_clans,
    clan_center,
    clan_updating,
    make_elephant_strategy,
)

CENTER_MODES = ("literal", "relative")
R0_MODES = ("one_sided", "symmetric")
ALPHA_SCHEDULES = ("rising", "falling")


IEHO_RANGES = {
    # eqs. 5, 7 move x by Gamma (m_g - x): x - m_g becomes (1 - Gamma)(x - m_g), a
    # contraction only for 0 <= Gamma <= 2 (Table 3's 1.9 is inside)
    "gamma": Range(0.0, 2.0,
                   why="eqs. 5 and 7 scale x - m_g by 1 - Gamma: a contraction only here"),
    # eq. 5's beta x_center (or beta (x_center - m_i)): a fraction of the clan centre
    "beta": Range(0.0, 1.0, why="eq. 5 scales the clan centre by this fraction"),
    # R0 r: an absolute offset (Table 3: 2.0); negative flips its direction
    "r0": Range(0.0, why="the R0 r offset of eqs. 5 and 7 is a magnitude"),
}


class IEHOParams(NamedTuple):
    """IEHO's numeric hyper-parameters; their meaningful ranges are :data:`IEHO_RANGES`."""


    gamma: jax.Array  # () Gamma of eqs. 5 and 7 (Table 3: 1.9)
    beta: jax.Array  # () beta of eq. 5 (Table 3: 0.4)
    r0: jax.Array  # () R0 of eqs. 5 and 7 (Table 3: 2.0)


def ieho_alpha(generation, num_generations: int, schedule: str = "rising"):
    """eq. 6 with ``it = generation`` and ``MaxIt = num_generations``."""
    frac = jnp.asarray(generation).astype(float_dtype()) / num_generations
    return 2.0 * frac if schedule == "rising" else 2.0 * (1.0 - frac)


def make_ieho(
    population_size: int = DEFAULT_POPULATION_SIZE,
    num_dims: int = 3,
    *,
    num_clans: int | None = None,
    num_generations: int = DEFAULT_NUM_GENERATIONS,
    elitism: int = 0,
    clan_layout: str = "round_robin",
    center_mode: str = "literal",
    r0_mode: str = "one_sided",
    alpha_schedule: str = "rising",
) -> Strategy:
    """Build IEHO (paper Table 2) for static sizes.

    Args:
      population_size: P (Table 3: 400).
      num_dims: D.
      num_clans: number of clans; must divide P into clans of >= 2 (Table 3: 50). None:
        about Table 3's 8 elephants per clan, the divisor of P nearest P / 8, at most 50
        (:func:`~ieho_jax.optimizers.eho.auto_clans`: 50 for P = 400, 5 for P = 40; a
        warning says so once when it is not 50).
      num_generations: G, the ``MaxIt`` of eq. 6 (Table 3: 60).
      elitism: E best kept between generations as in EHO (default 0).
      clan_layout: ``"round_robin"`` (default) or ``"contiguous"``.
      center_mode: ``"literal"`` (``beta x_center``, default) or ``"relative"``
        (``beta (x_center - m_i)``) in eq. 5.
      r0_mode: ``"one_sided"`` (``R0 r``, default) or ``"symmetric"`` (``R0 (2r - 1)``).
      alpha_schedule: ``"rising"`` (``2 it / MaxIt``, default) or ``"falling"``.

    Returns:
      A ``Strategy`` whose params are ``IEHOParams(gamma, beta, r0)``.
    """
    population_size, num_dims, num_generations = check_sizes(population_size, num_dims,
                                                             num_generations)
    num_clans = check_clans(population_size, num_clans)
    elitism = check_int("elitism", elitism, 0)
    if elitism >= population_size:
        raise ParameterError(f"{{elitism}}={elitism} must be < {{population_size}}="
                             f"{population_size}", "elitism", "population_size")
    check_choice("clan_layout", clan_layout, CLAN_LAYOUTS)
    check_choice("center_mode", center_mode, CENTER_MODES)
    check_choice("r0_mode", r0_mode, R0_MODES)
    check_choice("alpha_schedule", alpha_schedule, ALPHA_SCHEDULES)
    default_params = IEHOParams(gamma=scalar(1.9), beta=scalar(0.4), r0=scalar(2.0))

    def offset(r, r0):
        return r0 * r if r0_mode == "one_sided" else r0 * (2.0 * r - 1.0)

    def update(clans, m_g, noise, lower, upper, params, generation):
        alpha = ieho_alpha(generation, num_generations, alpha_schedule)  # eq. 6
        new = clan_updating(clans, alpha, noise.clan)  # eq. 1
        matriarch = clans[:, 0]
        center = clan_center(clans)  # eq. 3
        pull = center if center_mode == "literal" else center - matriarch
        new_matriarch = (  # eq. 5
            matriarch
            + params.beta * pull
            + params.gamma * (m_g[None] - matriarch)
            + offset(noise.matriarch, params.r0)
        )
        worst = clans[:, -1]
        new_worst = (  # eq. 7
            worst + params.gamma * (m_g[None] - worst) + offset(noise.worst, params.r0)
        )
        new = new.at[:, 0].set(new_matriarch).at[:, -1].set(new_worst)
        return clip(new, lower, upper)

    options = dict(
        num_clans=num_clans,
        elitism=elitism,
        clan_layout=clan_layout,
        center_mode=center_mode,
        r0_mode=r0_mode,
        alpha_schedule=alpha_schedule,
    )
    return make_elephant_strategy(
        "ieho",
        population_size,
        num_dims,
        num_generations,
        num_clans,
        elitism,
        clan_layout,
        default_params,
        update,
        options,
        IEHO_RANGES,
    )
