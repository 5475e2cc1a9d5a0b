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

* ``"robust"`` — the realistic options, with f aggregated (``risk``: mean, worst or CVaR)
  over an ensemble of K noise AND disturbance realisations (pulse amplitudes and onsets drawn
  from ``ranges``, :mod:`ieho_jax.ensemble`): the generation key draws K realisations, the
  same for every candidate, and ``jax.vmap`` runs K x P rollouts in one compiled call.
  :func:`robust_objective` builds (and caches) one per (K, risk, cvar_alpha, ranges).
"""

from __future__ import annotations

from functools import lru_cache, partial
from typing import Any, Callable, Mapping, NamedTuple

from ieho_jax import ensemble as _ens
from ieho_jax.rollout import RolloutParams, rollout


class Objective(NamedTuple):
    """A tuning objective: default rollout options and its fitness function."""

    name: str
    description: str
    options: Mapping[str, Any]  # make_params defaults it sets: noise, tau_max, rho
    fitness: Callable[..., Any]  # (key, gains (P, 3), params, scenario, num_steps) -> (P,)
    robust: Mapping[str, Any] | None = None  # ensemble, risk, cvar_alpha, ranges (robust only)


def single_rollout_fitness(key, gains, params: RolloutParams, scenario: str, num_steps: int):
    """One rollout per candidate with the noise drawn from ``key``; its fitness, (P,)."""
    return rollout(gains, params, scenario, num_steps, key)[0].fitness


REALISTIC_OPTIONS = {"noise": (0.01, 0.02), "tau_max": 20.0, "rho": 1e-3}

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
        REALISTIC_OPTIONS,
        single_rollout_fitness,
    ),
}


@lru_cache(maxsize=None)
def _robust(ensemble: int, risk: str, cvar_alpha: float, ranges: tuple) -> Objective:
    fitness = partial(_ens.ensemble_fitness, num=ensemble, ranges=ranges, risk=risk,
                      cvar_alpha=cvar_alpha)
    desc = (f"{risk}{f'(alpha={cvar_alpha:g})' if risk == 'cvar' else ''} of the realistic "
            f"fitness over K={ensemble} noise and disturbance realisations (MODEL.md §10)")
    settings = {"ensemble": ensemble, "risk": risk, "cvar_alpha": cvar_alpha,
                "ranges": _ens.ranges_dict(ranges)}
    return Objective("robust", desc, REALISTIC_OPTIONS, fitness, settings)


def robust_objective(ensemble: int = _ens.DEFAULT_ENSEMBLE, risk: str = "mean",
                     cvar_alpha: float = _ens.DEFAULT_CVAR_ALPHA, ranges=None) -> Objective:
    """The robust objective for K = ``ensemble`` realisations; checked before compiling.

    The same settings return the same Objective (and fitness function): compiled runs are
    reused. ranges: {u_amp, w_amp, u_start, w_start: (lo, hi)}, defaults ensemble.DEFAULT_RANGES.
    """
    k = _ens.check_ensemble(ensemble)
    risk, alpha = _ens.check_risk(risk, cvar_alpha)
    return _robust(k, risk, alpha, _ens.check_ranges(ranges))


OBJECTIVES["robust"] = robust_objective()


def get_objective(name: str, *, ensemble=None, risk=None, cvar_alpha=None,
                  ranges=None) -> Objective:
    """Look an objective up by name; a clear error lists the valid names.

    ensemble, risk, cvar_alpha, ranges (None: defaults) configure ``"robust"`` only; given for
    another objective they are a ValueError.
    """
    if not isinstance(name, str) or name not in OBJECTIVES:
        raise ValueError(f"unknown objective {name!r}; choose one of {', '.join(OBJECTIVES)}")
    given = {k: v for k, v in (("ensemble", ensemble), ("risk", risk),
                               ("cvar_alpha", cvar_alpha), ("ranges", ranges)) if v is not None}
    if name == "robust":
        defaults = {"ensemble": _ens.DEFAULT_ENSEMBLE, "risk": "mean",
                    "cvar_alpha": _ens.DEFAULT_CVAR_ALPHA, "ranges": None}
        return robust_objective(**{**defaults, **given})
    if given:
        raise ValueError(f"{', '.join(given)} appl{'ies' if len(given) == 1 else 'y'} only to "
                         f"objective='robust', not {name!r}")
    return OBJECTIVES[name]
