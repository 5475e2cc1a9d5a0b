"""Tuning objectives (MODEL.md §9, §10), a small registry by name.

An objective is the rollout options it sets by default plus one pure fitness function

    fitness(key, gains (P, 3), params: RolloutParams, scenario: str, num_steps: int) -> (P,)

called once per generation with a fresh ``key`` (the same key for every candidate: common
random numbers). ``params`` are traced, so new robot or option values never recompile;
``scenario`` and ``num_steps`` are static.

* ``"paper"`` — eq. 28, f = ISE_x + ISE_y, no noise, no torque limit (the key is unused: the
  noise amplitude is zero).
* ``"realistic"`` — MODEL.md §10: Gaussian noise (0.01 m/s, 0.02 rad/s) on the u, ω fed to
  the controller, |τ| ≤ 20 N·m, f = ISE_x + ISE_y + 1e-3·effort; a new noise sequence each
  generation.

A robust objective (MODEL.md §10: mean f over K noise/disturbance realisations) fits as one
more entry: its ``fitness`` splits ``key`` into K keys, draws K perturbed copies of
``params.disturbance`` and ``jax.vmap``s :func:`ieho_jax.rollout.rollout` over them.
"""

from __future__ import annotations

from typing import Any, Callable, Mapping, NamedTuple

from ieho_jax.rollout import RolloutParams, rollout


class Objective(NamedTuple):
    """A tuning objective: default rollout options and its fitness function."""

    name: str
    description: str
    options: Mapping[str, Any]  # make_params defaults it sets: noise, tau_max, rho
    fitness: Callable[..., Any]  # (key, gains (P, 3), params, scenario, num_steps) -> (P,)


def single_rollout_fitness(key, gains, params: RolloutParams, scenario: str, num_steps: int):
    """One rollout per candidate with the noise drawn from ``key``; its fitness, (P,)."""
    return rollout(gains, params, scenario, num_steps, key)[0].fitness


OBJECTIVES: dict[str, Objective] = {
    "paper": Objective(
        "paper",
        "ISE_x + ISE_y (eq. 28), no noise, unlimited torque",
        {"noise": None, "tau_max": None, "rho": 0.0},
        single_rollout_fitness,
    ),
    "realistic": Objective(
        "realistic",
        "ISE_x + ISE_y + 1e-3 * effort with noise (0.01 m/s, 0.02 rad/s) on u, omega and "
        "|tau| <= 20 N m (MODEL.md §10)",
        {"noise": (0.01, 0.02), "tau_max": 20.0, "rho": 1e-3},
        single_rollout_fitness,
    ),
}


def get_objective(name: str) -> Objective:
    """Look an objective up by name; a clear error lists the valid names."""
    if not isinstance(name, str) or name not in OBJECTIVES:
        raise ValueError(f"unknown objective {name!r}; choose one of {', '.join(OBJECTIVES)}")
    return OBJECTIVES[name]
