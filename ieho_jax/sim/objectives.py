"""Tuning objectives as values with declared capabilities (docs/model.md#metrics), and a registry.

An :class:`Objective` is the task settings it supplies when they are not given (``defaults``:
noise, tau_max, rho), one pure fitness function (:class:`FitnessFn`)::

    fitness(key, values (P, D), params: RolloutParams, model: Model, num_steps: int,
            **flags) -> (P,)

called once per generation with a fresh ``key`` (the same key for every candidate: common
random numbers) — ``params`` are traced, so new robot or option values never recompile;
``model`` and ``num_steps`` are static — and what its fitness supports, declared as
attributes (never inferred from a name):

* ``smooth``: it has a differentiable surrogate, asked for with ``smooth=True`` (gradient
  tuning);
* ``backends``: the rollout backends it runs on, asked for with ``backend=...``
  (``"xla"``, the scan; ``"pallas"``, the kernel of :mod:`ieho_jax.sim.kernel`);
* ``noise_switch``: it takes ``noisy=False`` to compile without the noise path when the task
  is noise-free;
* ``needs_noise_key``: it uses the key even without measurement noise (ensembles);
* ``ensemble``: an ensemble objective's settings (:class:`~ieho_jax.sim.ensemble.Ensemble`:
  realisations per generation, risk, ranges, the held-out report ensemble); the engine sizes
  its memory guard and ``tune`` its held-out report from it;
* ``configure``: ``(**settings) -> Objective``, how new settings make a new objective (its
  settings are then keywords of ``make_task``, ``tune``, ... and, for an ensemble, flags).

An objective may also declare default search boxes per controller, ``boxes={controller name:
{gain name: (lower, upper)}}`` (docs/model.md#default_boxes): a task's default bounds of those
gains, in place of the controller's own; the gains and controllers it does not name keep the
controller's boxes. ``realistic``, ``hardware`` and ``robust`` declare the widened boxes of
:data:`WIDE_BOXES`; ``paper`` none (the contract's boxes, the controllers' own).

The flags a fitness is called with are exactly those its declared capabilities allow
(:meth:`Objective.bind`). A capability left as None is read from the fitness's signature once,
when the objective is checked (:func:`check_objective`: registering it, or building a task
with it); a fitness whose signature cannot take the five arguments is refused then, in one
line.

* ``"paper"`` — eq. 28, f = ISE_x + ISE_y, no noise, no torque limit.
* ``"realistic"`` — docs/model.md#realistic_objective: Gaussian noise (0.01 m/s, 0.02 rad/s) on
  the u, ω fed to the controller, ``|τ| ≤ 20`` N·m, f = ISE_x + ISE_y + 1e-3·effort; new noise
  each generation.
* ``"robust"`` — the realistic options, with f aggregated (``risk``: mean, worst or CVaR) over
  an ensemble of K noise, disturbance AND plant-mismatch realisations
  (docs/model.md#robust_objective; ``uncertainty=False`` drops the mismatch)
  (:mod:`ieho_jax.sim.ensemble`): the generation key draws K realisations, the same for every
  candidate, and ``jax.vmap`` runs K x P rollouts in one compiled call.
  :func:`robust_objective` builds (and caches) one per settings.

``register_objective`` adds a user's objective, available by name everywhere.
"""

from __future__ import annotations

import inspect
import json
import math
from functools import lru_cache, partial
from typing import Any, Callable, Mapping, NamedTuple, Protocol

import jax.numpy as jnp

from ieho_jax.sim import ensemble as _ens
from ieho_jax.sim.ensemble import Ensemble
from ieho_jax.sim.kernel import rollout_metrics
from ieho_jax.sim.rollout import Model, rollout
from ieho_jax.util.errors import ParameterError, ParameterTypeError
from ieho_jax.util.registry import Registry
from ieho_jax.util.settings import names_of

#: The task settings an objective may supply when they are not given: the realistic options,
#: and the steps and sampled-data settings (docs/model.md#sampled_data).
DEFAULTABLE = ("noise", "tau_max", "rho", "dt", "eval_dt", "control_dt", "integrator",
               "delay")
#: The rollout backends a fitness may run on.
ALL_BACKENDS = ("xla", "pallas")


class FitnessFn(Protocol):
    """The fitness of an objective: ``(P,)`` costs of the population ``values`` (P, D).

    Keywords, passed only as its objective declares (:class:`Objective`): ``smooth=True``
    (the differentiable surrogate), ``noisy=False`` (no noise path), ``backend="pallas"``.
    """

    def __call__(self, key, values, params, model: Model, num_steps: int, **flags) -> Any: ...


class Objective(NamedTuple):
    """A tuning objective: the task settings it supplies, its fitness and what it supports
    (see the module docstring)."""

    name: str
    description: str
    defaults: Mapping[str, Any] | None  # task settings it supplies when not given (noise,
    # tau_max, rho); None: none
    fitness: Callable[..., Any]  # FitnessFn
    settings: Mapping[str, Any] | None = None  # JSON-able settings, written in configs
    smooth: bool | None = None  # fitness takes smooth=True (None: read from its signature)
    needs_noise_key: bool = False  # uses the key even without measurement noise (ensembles)
    backends: tuple | None = None  # backends its fitness runs on (None: from its signature)
    noise_switch: bool | None = None  # fitness takes noisy=False (None: from its signature)
    ensemble: Ensemble | None = None  # an ensemble objective's settings
    configure: Callable[..., "Objective"] | None = None  # (**settings) -> Objective
    boxes: Mapping[str, Mapping[str, tuple]] | None = None  # {controller: {gain: (lo, hi)}}
    # default search boxes (None: the controllers' own)

    def box(self, controller: str, gain: str) -> tuple[float, float] | None:
        """The default search box this objective declares for ``gain`` of the controller
        named ``controller`` (None: none; the controller's own applies)."""
        return (self.boxes or {}).get(controller, {}).get(gain)

    @property
    def options(self) -> Mapping[str, Any]:
        """The task settings the objective supplies (the earlier name of ``defaults``)."""
        return self.defaults

    @property
    def setting_names(self) -> tuple[str, ...]:
        """The settings :meth:`with_settings` takes (an ensemble's: its fields)."""
        if self.ensemble is not None:
            return names_of(type(self.ensemble))
        return tuple(self.settings or ()) if self.configure is not None else ()

    @property
    def realisations(self) -> int:
        """Rollouts per candidate per evaluation (K for an ensemble, else 1)."""
        return self.ensemble.ensemble if self.ensemble is not None else 1

    def to_config(self) -> dict:
        return {"name": self.name, **dict(self.settings or {})}

    def with_settings(self, **settings) -> "Objective":
        """This objective with some settings changed (None values ignored)."""
        given = {k: v for k, v in settings.items() if v is not None}
        if not given:
            return self
        unknown = [k for k in given if k not in self.setting_names]
        if unknown:
            owners = [o.name for o in OBJECTIVES.values() if set(unknown) <= set(o.setting_names)]
            verb = "applies" if len(unknown) == 1 else "apply"
            names = ", ".join("{" + k + "}" for k in unknown)
            if owners:
                raise ParameterError(f"{names} {verb} only to {{objective}}="
                                     f"{' or '.join(repr(o) for o in owners)}, not "
                                     f"{self.name!r}", *unknown, "objective")
            raise ParameterTypeError(f"unknown setting(s) {names} of objective {self.name!r} "
                                     f"(its settings: {', '.join(self.setting_names) or 'none'})",
                                     *unknown)
        return self.configure(**given)

    def from_config(self, settings: Mapping) -> "Objective":
        """This objective with the settings of a stored config (an ensemble's missing keys
        take their stored meaning, e.g. no ``uncertainty``: off)."""
        if not settings:
            return self
        if self.ensemble is not None:
            return self.with_settings(**type(self.ensemble).from_config(settings).__dict__)
        return self.with_settings(**settings)

    def bind(self, model: Model, *, smooth: bool = False, noisy: bool = True,
             backend: str = "xla") -> Callable:
        """``(key, values, params, num_steps) -> (P,)``: the fitness called with the flags
        its declared capabilities allow; one-line errors for what it does not support."""
        if backend not in (self.backends or ("xla",)):
            raise ParameterError(f"objective {self.name!r} does not support {{backend}}="
                                 f"{backend!r} (it runs on {', '.join(self.backends or ('xla',))})"
                                 ": use backend='xla'", "backend")
        if smooth and not self.smooth:
            raise ValueError(f"objective {self.name!r} has no smooth surrogate for gradient "
                             "tuning")
        flags: dict = {}
        if smooth:
            flags["smooth"] = True
        if not noisy and self.noise_switch:
            flags["noisy"] = False
        if backend != "xla":
            flags["backend"] = backend
        fitness = self.fitness

        def bound(key, values, params, num_steps):
            return _checked_costs(self.name, fitness(key, values, params, model, num_steps,
                                                     **flags), values)

        return bound


def single_rollout_fitness(key, values, params, model: Model, num_steps: int,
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
#: The realistic options on a sampled-data robot (docs/model.md#hardware_objective): the
#: controller at 200 Hz with one sample of delay, the plant by RK4 at a step chosen by
#: measurement (tuning and re-evaluation agree within 0.5 % for tuned stsm, smc and pid).
HARDWARE_OPTIONS = {**REALISTIC_OPTIONS, "control_dt": 5e-3, "delay": 1, "integrator": "rk4",
                    "dt": 5e-3, "eval_dt": 1e-3}
#: The default search boxes of the objectives that model the hardware (realistic, hardware,
#: robust), where the controllers' own boxes bind (docs/model.md#default_boxes): measured with
#: IEHO on ``realistic`` and checked on ``hardware``, the winners are interior in these. smc
#: keeps its own: its winner is a linear law (the boundary layer never left), flat along
#: K/phi = const, so no box makes K and phi interior; pid too: its Ki does not bind (the
#: winners' Ki is 260-325 of 500) and Kd = 0 is the law's own lower bound.
WIDE_BOXES = {
    "stsm": {"k1": (0.01, 100.0), "k2": (0.0, 30.0)},
}
_SINGLE = dict(smooth=True, backends=ALL_BACKENDS, noise_switch=True)

_BUILT_IN = [
    Objective(
        "paper",
        "ISE_x + ISE_y (eq. 28), no noise, unlimited torque",
        PAPER_OPTIONS,
        single_rollout_fitness,
        **_SINGLE,
    ),
    Objective(
        "realistic",
        "ISE_x + ISE_y + 1e-3 * effort with noise (0.01 m/s, 0.02 rad/s) on u, omega and "
        "a 20 N m torque limit (docs/model.md#realistic_objective)",
        REALISTIC_OPTIONS,
        single_rollout_fitness,
        boxes=WIDE_BOXES,
        **_SINGLE,
    ),
    Objective(
        "hardware",
        "the realistic objective on a sampled-data robot: the controller every 5 ms (200 Hz) "
        "on sampled, noisy measurements, its torques applied one sample late and held, the "
        "plant by RK4 (docs/model.md#hardware_objective)",
        HARDWARE_OPTIONS,
        single_rollout_fitness,
        boxes=WIDE_BOXES,
        **_SINGLE,
    ),
]


def _robust_fitness(key, values, params, model, num_steps, *, backend="xla", num, ranges,
                    risk, cvar_alpha):
    return _ens.ensemble_fitness(key, values, params, model, num_steps, num=num,
                                 ranges=ranges, risk=risk, cvar_alpha=cvar_alpha,
                                 backend=backend)


@lru_cache(maxsize=None)
def _robust(settings: Ensemble) -> Objective:
    fitness = partial(_robust_fitness, num=settings.ensemble, ranges=settings.ranges,
                      risk=settings.risk, cvar_alpha=settings.cvar_alpha)
    what = ("noise, disturbance and model" if settings.has_uncertainty
            else "noise and disturbance")
    risk = settings.risk
    desc = (f"{risk}{f'(alpha={settings.cvar_alpha:g})' if risk == 'cvar' else ''} of the "
            f"realistic fitness over K={settings.ensemble} {what} realisations "
            "(docs/model.md#robust_objective)")
    return Objective("robust", desc, REALISTIC_OPTIONS, fitness, settings.to_config(),
                     smooth=False, needs_noise_key=True, backends=ALL_BACKENDS,
                     noise_switch=False, ensemble=settings,
                     configure=partial(_configure_robust, settings), boxes=WIDE_BOXES)


def _configure_robust(settings: Ensemble, **given) -> Objective:
    return _robust(settings.replace(**given))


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
    return _robust(Ensemble(ensemble=ensemble, risk=risk, cvar_alpha=cvar_alpha,
                            ranges=ranges, heldout=heldout, uncertainty=uncertainty))


def _takes(parameters: Mapping, name: str) -> bool:
    return name in parameters or any(p.kind is inspect.Parameter.VAR_KEYWORD
                                     for p in parameters.values())


def _checked_costs(name: str, costs, values):
    """A fitness's result, checked where it is bound (shapes and dtypes are static: checked
    once, when the call is traced): (P,) real floating costs, else a one-line error."""
    size = getattr(values, "shape", (None,))[0]
    shape, dtype = getattr(costs, "shape", None), getattr(costs, "dtype", None)
    if dtype is None or not jnp.issubdtype(dtype, jnp.floating):
        got = f"{dtype} values" if dtype is not None else type(costs).__name__
        raise TypeError(f"objective {name!r}: fitness must return real floating costs, one per "
                        f"candidate, got {got}")
    if size is not None and tuple(shape) != (size,):
        raise ValueError(f"objective {name!r}: fitness must return costs shaped ({size},), one "
                         f"per candidate, got shape {tuple(shape)}")
    return costs


def _check_settings(name: str, settings) -> None:
    """An objective's settings are written in configs: None or a dict of JSON values."""
    if settings is None:
        return
    try:
        if not isinstance(settings, Mapping) or not all(isinstance(k, str) for k in settings):
            raise TypeError
        json.dumps(dict(settings), allow_nan=False)
    except (TypeError, ValueError):
        raise TypeError(f"objective {name!r}: settings must be None or a dict of JSON values "
                        f"(finite numbers, strings, lists, dicts: they are written in configs), "
                        f"got {settings!r}"[:300]) from None


def _check_boxes(name: str, boxes) -> dict | None:
    """An objective's default search boxes: None or {controller name: {gain name: (lower,
    upper)}}, finite lower < upper (each gain's domain is checked when a task uses it)."""
    if boxes is None:
        return None
    what = (f"objective {name!r}: boxes must be None or a dict {{controller name: {{gain name: "
            f"(lower, upper)}}}}, got")
    if not isinstance(boxes, Mapping):
        raise TypeError(f"{what} {boxes!r}"[:300])
    out = {}
    for controller, gains in boxes.items():
        if not isinstance(controller, str) or not isinstance(gains, Mapping):
            raise TypeError(f"{what} {{{controller!r}: {gains!r}}}"[:300])
        out[controller] = {}
        for gain, pair in gains.items():
            try:
                lo, hi = (float(v) for v in pair)
            except (TypeError, ValueError):
                raise TypeError(f"objective {name!r}: the box of {controller} {gain} must be a "
                                f"pair (lower, upper), got {pair!r}") from None
            if not isinstance(gain, str) or not (math.isfinite(lo) and math.isfinite(hi)
                                                 and lo < hi):
                raise ValueError(f"objective {name!r}: the box of {controller} {gain} needs "
                                 f"finite lower < upper, got {pair!r}")
            out[controller][gain] = (lo, hi)
    return out


def check_objective(objective: Objective) -> Objective:
    """Validate an Objective and return it with every capability declared (the registry
    checks its type and name): its defaults (None: none), its boxes, its settings (JSON), that its
    fitness takes the five arguments, and each capability left as None read from the
    fitness's signature (once). What the fitness returns is checked where it is bound
    (:meth:`Objective.bind`)."""
    name = objective.name
    if not callable(objective.fitness):
        raise TypeError(f"objective {name!r}: fitness must be callable")
    if objective.defaults is None:
        objective = objective._replace(defaults={})
    if not isinstance(objective.defaults, Mapping):
        raise TypeError(f"objective {name!r}: defaults must be a dict of task settings "
                        f"({', '.join(DEFAULTABLE)}) or None, got {objective.defaults!r}")
    _check_settings(name, objective.settings)
    if objective.boxes is not None:
        objective = objective._replace(boxes=_check_boxes(name, objective.boxes))
    unknown = sorted(set(objective.defaults) - set(DEFAULTABLE))
    if unknown:
        raise ValueError(f"objective {name!r}: unknown option(s) {unknown}; objectives may "
                         f"set {', '.join(DEFAULTABLE)}")
    if objective.configure is not None and not callable(objective.configure):
        raise TypeError(f"objective {name!r}: configure must be callable")
    if None not in (objective.smooth, objective.backends, objective.noise_switch):
        return objective
    try:
        parameters = inspect.signature(objective.fitness).parameters
    except (TypeError, ValueError):  # pragma: no cover - builtins without a signature
        parameters = {}
    positional = [p for p in parameters.values()
                  if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
    if parameters and len(positional) < 5 and not any(
            p.kind is p.VAR_POSITIONAL for p in parameters.values()):
        raise TypeError(f"objective {name!r}: fitness must take (key, values, params, model, "
                        f"num_steps), got ({', '.join(parameters)})")
    return objective._replace(
        smooth=_takes(parameters, "smooth") if objective.smooth is None else objective.smooth,
        backends=(ALL_BACKENDS if _takes(parameters, "backend") else ("xla",))
        if objective.backends is None else tuple(objective.backends),
        noise_switch=_takes(parameters, "noisy") if objective.noise_switch is None
        else objective.noise_switch,
    )


#: The objectives by name (``paper``, ``realistic``, ``robust`` and any registered with
#: :func:`register_objective`); see docs/model.md#metrics.
#: ``boxes`` is left out of an objective's fingerprint: a config records the task's bounds
#: anyway, and fingerprints recorded before objectives had boxes still match.
OBJECTIVES: Registry[Objective] = Registry(
    "objective", Objective, check_objective, _BUILT_IN + [robust_objective()],
    exclude=("description", "boxes"),
    like_builtin=lambda builtin, value: builtin.from_config(dict(value.settings or {})))
register_objective = OBJECTIVES.register


def get_objective(objective, **settings) -> Objective:
    """A registered objective by name (or an Objective value), with its settings applied.

    settings (None values ignored): the objective's own (the robust objective's ``ensemble,
    risk, cvar_alpha, ranges, heldout, uncertainty``); given for an objective without them
    they are a :class:`~ieho_jax.util.errors.ParameterError`.
    """
    return OBJECTIVES.resolve(objective).with_settings(**settings)


def setting_names(objective=None) -> tuple[str, ...]:
    """The settings of ``objective`` (a name or an Objective), or of every registered one."""
    if objective is not None:
        return OBJECTIVES.resolve(objective).setting_names
    names: dict = {}
    for obj in OBJECTIVES.values():
        names.update(dict.fromkeys(obj.setting_names))
    return tuple(names)


__all__ = ["FitnessFn", "Objective", "OBJECTIVES", "get_objective", "register_objective",
           "robust_objective"]
