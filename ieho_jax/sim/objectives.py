"""Tuning objectives as values (docs/model.md#metrics), and a registry by name.

An :class:`Objective` is the simulation settings it implies by default (``options``: noise, tau_max,
rho), its own settings (``settings``; the robust objective's ensemble size, risk, CVaR fraction,
ranges and held-out count live here, not in ``tune``'s signature) and one pure fitness function::

    fitness(key, values (P, D), params: RolloutParams, model: Model, num_steps: int,
            *, smooth=False, noisy=True) -> (P,)

called once per generation with a fresh ``key`` (the same key for every candidate: common
random numbers). ``params`` are traced, so new robot or option values never recompile;
``model`` and ``num_steps`` are static. ``smooth`` asks for the differentiable surrogate
(gradient tuning; objectives with ``smooth=False`` refuse it); ``noisy=False`` lets a
noise-free objective compile without the noise path.

* ``"paper"`` — eq. 28, f = ISE_x + ISE_y, no noise, no torque limit.
* ``"realistic"`` — docs/model.md#realistic_objective: Gaussian noise (0.01 m/s, 0.02 rad/s) on the
  u, ω fed to
  the controller, ``|τ| ≤ 20`` N·m, f = ISE_x + ISE_y + 1e-3·effort; new noise each generation.
* ``"robust"`` — the realistic options, with f aggregated (``risk``: mean, worst or CVaR) over an
  ensemble of K noise, disturbance AND plant-mismatch realisations (docs/model.md#robust_objective;
  ``uncertainty=False`` drops the mismatch) (:mod:`ieho_jax.sim.ensemble`): the generation key draws
  K realisations, the same for every candidate, and ``jax.vmap`` runs K x P rollouts in one compiled
  call. :func:`robust_objective` builds (and caches) one per (K, risk, cvar_alpha, ranges, heldout,
  uncertainty).

``register_objective`` adds a user's objective, available by name everywhere.
"""

from __future__ import annotations

from functools import lru_cache, partial
from typing import Any, Callable, Mapping, NamedTuple

from ieho_jax.sim import ensemble as _ens
from ieho_jax.sim.kernel import rollout_metrics
from ieho_jax.sim.rollout import Model, RolloutParams, rollout
from ieho_jax.util.registry import Registry


class Objective(NamedTuple):
    """A tuning objective: its default simulation options, settings and fitness function."""

    name: str
    description: str
    options: Mapping[str, Any]  # task defaults it sets: noise, tau_max, rho
    fitness: Callable[..., Any]  # (key, values, params, model, num_steps, *, smooth, noisy)
    settings: Mapping[str, Any] | None = None  # JSON-able settings (robust: ensemble, ...)
    smooth: bool = True  # has a differentiable surrogate (gradient tuning)
    needs_noise_key: bool = False  # uses the key even without measurement noise (ensembles)

    @property
    def robust(self) -> Mapping[str, Any] | None:
        """The robust settings (ensemble, risk, cvar_alpha, ranges, heldout), or None."""
        return self.settings if self.name == "robust" else None

    def to_config(self) -> dict:
        return {"name": self.name, **dict(self.settings or {})}


def single_rollout_fitness(key, values, params: RolloutParams, model: Model, num_steps: int,
                           *, smooth: bool = False, noisy: bool = True, backend: str = "xla"):
    """One rollout per candidate with the noise drawn from ``key``; its fitness, (P,).

    backend: "xla" (the scan) or "pallas" (the kernel of :mod:`ieho_jax.sim.kernel`, which
    has no smooth surrogate)."""
    if backend != "xla":
        if smooth:
            raise ValueError(f"backend={backend!r} has no smooth surrogate: use backend='xla'")
        return rollout_metrics(values, params, model, num_steps, key, noisy=noisy,
                               backend=backend).fitness
    return rollout(values, params, model, num_steps, key, smooth=smooth, noisy=noisy)[0].fitness


PAPER_OPTIONS = {"noise": None, "tau_max": None, "rho": 0.0}
REALISTIC_OPTIONS = {"noise": (0.01, 0.02), "tau_max": 20.0, "rho": 1e-3}

_BUILT_IN = [
    Objective(
        "paper",
        "ISE_x + ISE_y (eq. 28), no noise, unlimited torque",
        PAPER_OPTIONS,
        single_rollout_fitness,
    ),
    Objective(
        "realistic",
        "ISE_x + ISE_y + 1e-3 * effort with noise (0.01 m/s, 0.02 rad/s) on u, omega and "
        "a 20 N m torque limit (docs/model.md#realistic_objective)",
        REALISTIC_OPTIONS,
        single_rollout_fitness,
    ),
]

ROBUST_SETTINGS = ("ensemble", "risk", "cvar_alpha", "ranges", "heldout", "uncertainty")


def _robust_fitness(key, values, params, model, num_steps, *, smooth=False, noisy=True,
                    backend="xla", num, ranges, risk, cvar_alpha):
    del noisy
    if smooth:
        raise ValueError("the robust objective has no smooth surrogate")
    return _ens.ensemble_fitness(key, values, params, model, num_steps, num=num,
                                 ranges=ranges, risk=risk, cvar_alpha=cvar_alpha,
                                 backend=backend)


@lru_cache(maxsize=None)
def _robust(ensemble: int, risk: str, cvar_alpha: float, ranges: tuple,
            heldout: int) -> Objective:
    fitness = partial(_robust_fitness, num=ensemble, ranges=ranges, risk=risk,
                      cvar_alpha=cvar_alpha)
    uncertain = _ens.has_uncertainty(ranges)
    what = "noise, disturbance and model" if uncertain else "noise and disturbance"
    desc = (f"{risk}{f'(alpha={cvar_alpha:g})' if risk == 'cvar' else ''} of the realistic "
            f"fitness over K={ensemble} {what} realisations (docs/model.md#robust_objective)")
    settings = {"ensemble": ensemble, "risk": risk, "cvar_alpha": cvar_alpha,
                "ranges": _ens.ranges_dict(ranges), "heldout": heldout}
    if uncertain:  # written only when on: a config without it (0.2.0 and older) has it off
        settings["uncertainty"] = True
    return Objective("robust", desc, REALISTIC_OPTIONS, fitness, settings, smooth=False,
                     needs_noise_key=True)


def robust_objective(ensemble: int = _ens.DEFAULT_ENSEMBLE, risk: str = "mean",
                     cvar_alpha: float = _ens.DEFAULT_CVAR_ALPHA, ranges=None,
                     heldout: int = _ens.DEFAULT_HELDOUT, uncertainty: bool = True) -> Objective:
    """The robust objective for K = ``ensemble`` realisations; checked before compiling.

    The same settings return the same Objective (and fitness function): compiled runs are reused.
    ranges: {u_amp, w_amp, u_start, w_start: (lo, hi)} and, with model uncertainty, the factor
    ranges {m_c, I_c, b: (lo, hi)}; defaults ``ensemble.DEFAULT_RANGES`` and
    ``ensemble.DEFAULT_MODEL_RANGES``; heldout: size of the fixed held-out report ensemble;
    uncertainty: perturb the plant too (docs/model.md#model_uncertainty, on by default; the
    controller keeps its nominal g1, g2).
    """
    k = _ens.check_ensemble(ensemble)
    risk, alpha = _ens.check_risk(risk, cvar_alpha)
    return _robust(k, risk, alpha, _ens.check_ranges(ranges, uncertainty),
                   _ens.check_ensemble(heldout, "heldout"))




def check_objective(objective: Objective) -> Objective:
    """Validate an Objective's fitness and options (the registry checks its type and name)."""
    if not callable(objective.fitness):
        raise TypeError(f"objective {objective.name!r}: fitness must be callable")
    unknown = sorted(set(objective.options) - set(PAPER_OPTIONS))
    if unknown:
        raise ValueError(f"objective {objective.name!r}: unknown option(s) {unknown}; "
                         f"objectives may set {', '.join(PAPER_OPTIONS)}")
    return objective


#: The objectives by name (``paper``, ``realistic``, ``robust`` and any registered with
#: :func:`register_objective`); see docs/model.md#metrics.
OBJECTIVES: Registry[Objective] = Registry("objective", Objective, check_objective,
                                           _BUILT_IN + [robust_objective()])
register_objective = OBJECTIVES.register


def get_objective(objective, **settings) -> Objective:
    """A registered objective by name (or an Objective value), with its settings applied.

    settings (None values ignored): ``ensemble, risk, cvar_alpha, ranges, heldout,
    uncertainty`` configure ``"robust"``; given for another objective they are a ValueError.
    """
    given = {k: v for k, v in settings.items() if v is not None}
    unknown = sorted(set(given) - set(ROBUST_SETTINGS))
    if unknown:
        raise TypeError(f"unknown objective setting(s) {', '.join(unknown)}")
    obj = OBJECTIVES.resolve(objective)
    if obj.name == "robust" and obj.fitness.__class__ is partial:
        if not given:
            return obj
        current = dict(obj.settings)
        current["uncertainty"] = current.get("uncertainty", False)
        if given.get("uncertainty") is False and "ranges" not in given:
            current["ranges"] = {k: v for k, v in current["ranges"].items()
                                 if k not in _ens.MODEL_RANGE_NAMES}
        return robust_objective(**{**current, **given})
    if given:
        raise ValueError(f"{', '.join(given)} appl{'ies' if len(given) == 1 else 'y'} only to "
                         f"objective='robust', not {obj.name!r}")
    return obj
