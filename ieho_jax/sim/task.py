"""A tuning task as one declarative value: the model, the simulation settings and what is tuned.

:class:`Task` declares every setting once, as a field with its default, unit and check
(:func:`ieho_jax.util.settings.setting`): the model's values (plant, controller, scenario,
objective), what is tuned (names, bounds, the values of the gains that are not) and the
simulation settings (steps, horizon, robot and kinematic constants, disturbance, torque limit,
noise, effort weight, start pose, divergence penalty, smooth-surrogate width, plant mismatch).
Everything that needs the list of settings is derived from these fields:

* the keyword options of :func:`make_task` (and of ``evaluate``, ``simulate``, ``tune``,
  ``compare``, ``sweep``): :func:`option_names`;
* the traced numbers of a rollout, :class:`RolloutParams` (the fields declaring ``traced``);
* the JSON of :meth:`Task.to_config` and :func:`from_config`;
* the command-line flags (``ieho_jax.cli``) and the settings table of the documentation.

So adding a setting is adding one field here, plus its use in the rollout.

:func:`make_task` is the one validator: every public entry point builds its task with it, so
bad input fails in one line (a :class:`~ieho_jax.util.errors.ParameterError` naming the
parameter) before anything compiles. Settings an objective supplies (noise, tau_max, rho; e.g.
the realistic objective's 20 N·m limit) take the objective's value when not given, and a
setting left at its objective's value follows the objective when it changes
(``task.replace(objective="paper")``); a value the user gave is kept.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections.abc import Callable, Mapping
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ieho_jax.physics import kinematic as _kin
from ieho_jax.physics.controllers import (
    CONTROLLERS,
    Controller,
    check_constants,
    get_controller,
)
from ieho_jax.physics.disturbance import DisturbanceParams, resolve_disturbance
from ieho_jax.physics.kinematic import KinematicParams, resolve_kinematic
from ieho_jax.physics.robot import ROBOT, Plant, RobotParams
from ieho_jax.physics.scenarios import SCENARIOS, Scenario, get_scenario
from ieho_jax.sim import limits
from ieho_jax.sim.objectives import OBJECTIVES, Objective, get_objective, setting_names
from ieho_jax.sim.rollout import INTEGRATORS, Model
from ieho_jax.util.checks import check_int, check_real, float_dtype, jsonable
from ieho_jax.util.errors import ParameterError, ParameterTypeError
from ieho_jax.util.settings import (
    Field,
    Flag,
    build,
    check_fields,
    config_options,
    fields_of,
    names_of,
    resolve,
    same,
    setting,
    table,
    to_config,
)

# Every default of the simulation, defined once (the fields below hold them).
DEFAULT_DT = 5e-3  # s, tuning step (docs/model.md#discretisation)
DEFAULT_T = 63.0  # s, horizon
EVAL_DT = 1e-3  # s, step of reported metrics, tables and figures
DEFAULT_PENALTY = 1e6  # fitness of a diverged rollout (docs/model.md#metrics)
DEFAULT_SMOOTH_EPS = 1e-2  # width of the smooth surrogate of the STSM law
#: Fresh noise keys on which the winner of a noisy objective is re-evaluated by default (the
#: task setting ``reevaluations``; ieho_jax.tuning.reliability.reevaluate).
NUM_REEVALUATIONS = 32
FORMAT = "ieho_jax.task/1"
HORIZON_RTOL = 1e-6  # T must be N dt to this relative tolerance

_DOMAIN_WORDS = {"positive": "> 0", "nonnegative": ">= 0", "real": "real"}


# ----------------------------------------------------------------------------------------
# The checks of the fields: check(value, resolved) -> the value held


def _check_plant(plant, resolved) -> Plant:
    if not isinstance(plant, Plant):
        raise ParameterTypeError(f"{{plant}} must be a Plant value, got {plant!r}", "plant")
    return plant


def _check_controller(value, resolved) -> Controller:
    return get_controller(value)


def _check_scenario(value, resolved) -> Scenario:
    return get_scenario(value)


def _check_objective(value, resolved) -> Objective:
    return get_objective(value)


def _check_tuned(tuned, resolved) -> tuple:
    controller = resolved["controller"]
    if tuned is None:
        return controller.gain_names
    if isinstance(tuned, str):
        tuned = tuple(t for t in tuned.replace(" ", ",").split(",") if t)
    if isinstance(tuned, (set, frozenset, Mapping)):  # no order (a dict: values meaningless)
        raise ParameterTypeError(f"{{tuned}} must be a sequence of names in tuning order (a "
                                 f"tuple or list), not a {type(tuned).__name__}"
                                 + (" (search boxes go in {bounds}, fixed values in {gains})"
                                    if isinstance(tuned, Mapping) else ""),
                                 "tuned", "bounds", "gains")
    try:
        tuned = tuple(tuned)
    except TypeError:
        raise ParameterTypeError(f"{{tuned}} must be a sequence of parameter names, got "
                                 f"{tuned!r}", "tuned") from None
    valid = controller.gain_names + tuple(_kin.TUNABLE)
    for name in tuned:
        if not isinstance(name, str) or name not in valid:
            raise ParameterError(f"unknown {{tuned}} parameter {name!r} for controller "
                                 f"{controller.name!r}; valid: {', '.join(valid)}", "tuned")
    if not tuned:
        raise ParameterError("{tuned} must name at least one parameter", "tuned")
    if len(set(tuned)) != len(tuned):
        raise ParameterError(f"{{tuned}} repeats a name: {list(tuned)}", "tuned")
    return tuned


def _gain(name: str, controller: Controller):
    """The controller's Gain called ``name`` (None for a kinematic constant)."""
    return next((g for g in controller.gains if g.name == name), None)


def _default_bounds(name: str, controller: Controller,
                    objective: Objective | None = None) -> tuple[float, float]:
    """The default search box of ``name``: the objective's box for this controller's gain
    when it declares one (docs/model.md#default_boxes), else the gain's own bounds (a
    kinematic constant: its range in ``kinematic.TUNABLE``)."""
    gain = _gain(name, controller)
    if gain is not None:
        box = objective.box(controller.name, name) if objective is not None else None
        if box is not None:
            return float(box[0]), float(box[1])
        return float(gain.lower), float(gain.upper)
    lo, hi, _ = _kin.TUNABLE[name]
    return lo, hi


def _check_tuned_name(name, tuned: tuple, setting_name: str) -> None:
    """Refuse a value of a per-name setting (bounds, scale) given for a name not tuned."""
    if name not in tuned:
        raise ParameterError(f"{{{setting_name}}} given for {name!r}, which is not tuned "
                             f"(tuned: {', '.join(tuned)})", setting_name)


def _check_bounds(bounds, resolved) -> tuple[tuple, tuple]:
    """None | {name: (lo, hi)} overrides | (lower (D,), upper (D,)) -> (lower, upper); the
    names not given take their default boxes (the objective's, else the controller's)."""
    tuned, controller = resolved["tuned"], resolved["controller"]
    defaults = [_default_bounds(n, controller, resolved["objective"]) for n in tuned]
    lower = [lo for lo, _ in defaults]
    upper = [hi for _, hi in defaults]
    if bounds is None:
        pass
    elif isinstance(bounds, Mapping):
        for name, pair in bounds.items():
            _check_tuned_name(name, tuned, "bounds")
            try:
                lo, hi = (float(v) for v in pair)
            except (TypeError, ValueError):
                raise ParameterError(f"{{bounds}} of {name} must be a pair (lower, upper), "
                                     f"got {pair!r}", "bounds") from None
            i = tuned.index(name)
            lower[i], upper[i] = lo, hi
    else:
        try:
            lo_seq, hi_seq = bounds
            lo_arr, hi_arr = np.asarray(lo_seq, dtype=float), np.asarray(hi_seq, dtype=float)
        except (TypeError, ValueError):
            raise ParameterError(f"{{bounds}} must be a pair (lower, upper) of {len(tuned)} "
                                 f"values ({', '.join(tuned)}) or a dict {{name: (lower, "
                                 "upper)}", "bounds") from None
        if lo_arr.shape != (len(tuned),) or hi_arr.shape != (len(tuned),):
            raise ParameterError(f"{{bounds}} must be two arrays of shape ({len(tuned)},) for "
                                 f"({', '.join(tuned)}), got {lo_arr.shape} and {hi_arr.shape}",
                                 "bounds")
        lower, upper = lo_arr.tolist(), hi_arr.tolist()
    for name, lo, hi in zip(tuned, lower, upper):
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise ParameterError(f"{{bounds}} of {name} must be finite, got ({lo}, {hi})",
                                 "bounds")
        if not lo < hi:
            raise ParameterError(f"{{bounds}} of {name} need lower < upper, got ({lo}, {hi})",
                                 "bounds")
        if name in _kin.TUNABLE and lo <= 0:
            raise ParameterError(f"{{bounds}} of {name} must be > 0 (the kinematic law divides "
                                 f"by it or needs a positive gain), got ({lo}, {hi})", "bounds")
        gain = _gain(name, controller)
        if gain is not None and not gain.accepts(lo):
            raise ParameterError(f"{{bounds}} of {name} must be {_DOMAIN_WORDS[gain.domain]} "
                                 f"(the {controller.name} law needs it), got ({lo}, {hi})",
                                 "bounds")
    return tuple(float(v) for v in lower), tuple(float(v) for v in upper)


class _PriorBounds(dict):
    """The base task's bounds as {tuned name: (lower, upper)}, with ``defaults``: the names
    whose bounds were their default boxes then (under the base task's objective)."""

    defaults: frozenset = frozenset()


def _bounds_by_name(base) -> dict:
    """The base task's bounds as {tuned name: (lower, upper)} (what ``_merge_by_name`` keeps)."""
    prior = _PriorBounds((n, (lo, hi)) for n, lo, hi in zip(base.tuned, *base.bounds))
    prior.defaults = frozenset(
        n for n, b in prior.items()
        if b == _default_bounds(n, base.controller, base.objective))
    return prior


def _merge_by_name(given, prior, resolved):
    """A setting held per tuned name (bounds, scale): the base task's values of the names
    still tuned, updated by values given as a dict (values given per tuned name, as a
    sequence or two arrays, replace them; a new controller resets them instead). A name the
    prior marks as left at its default (``prior.defaults``: bounds, whose default box follows
    the objective, so ``task.replace(objective="paper")`` gets the paper's box back) is not
    kept; one the user gave is."""
    kept = {n: b for n, b in prior.items()
            if n in resolved["tuned"] and n not in getattr(prior, "defaults", ())}
    if given is None:
        return kept or None
    if isinstance(given, Mapping):
        return {**kept, **given}
    return given


SCALES = ("linear", "log")  # the search scales of a tuned parameter (docs/model.md#search_scale)


def _default_scale(name: str, controller: Controller) -> str:
    """A tuned name's default search scale: its Gain's ``scale`` (kinematic constants:
    linear)."""
    gain = _gain(name, controller)
    return "linear" if gain is None else gain.scale


def _default_scales(values: Mapping) -> tuple:
    return tuple(_default_scale(n, values["controller"]) for n in values["tuned"])


def _check_scale(scale, resolved) -> tuple:
    """None | {name: "linear" | "log"} overrides | a sequence per tuned name -> the scales."""
    tuned = resolved["tuned"]
    scales = list(_default_scales(resolved))
    if scale is None:
        pass
    elif isinstance(scale, Mapping):
        for name, word in scale.items():
            _check_tuned_name(name, tuned, "scale")
            scales[tuned.index(name)] = word
    elif isinstance(scale, str):
        raise ParameterTypeError(f"{{scale}} must be a dict {{name: 'linear' or 'log'}} or one "
                                 f"word per tuned name ({', '.join(tuned)}), got {scale!r}",
                                 "scale")
    else:
        try:
            scales = list(scale)
        except TypeError:
            raise ParameterTypeError(f"{{scale}} must be a dict {{name: 'linear' or 'log'}} or "
                                     f"a sequence per tuned name, got {scale!r}",
                                     "scale") from None
        if len(scales) != len(tuned):
            raise ParameterError(f"{{scale}} needs {len(tuned)} entries ({', '.join(tuned)}), "
                                 f"got {len(scales)}", "scale")
    out = []
    for name, word, lo, hi in zip(tuned, scales, *resolved["bounds"]):
        if not isinstance(word, str) or word.lower() not in SCALES:
            raise ParameterError(f"{{scale}} of {name} must be 'linear' or 'log', got "
                                 f"{word!r}", "scale")
        word = word.lower()
        if word == "log" and not lo > 0:
            raise ParameterError(f"{{scale}} of {name} is 'log', which needs {{bounds}} with "
                                 f"lower > 0, got ({lo:g}, {hi:g})", "scale", "bounds")
        out.append(word)
    return tuple(out)


def _scale_by_name(base) -> dict:
    return dict(zip(base.tuned, base.scale))


def _scale_written(scale, values) -> bool:
    """Written only when some scale differs from its default (default tasks' configs are
    those earlier versions wrote)."""
    return tuple(scale) != _default_scales(values)


def _scale_json(scale, values) -> dict:
    return dict(zip(values["tuned"], scale))


class _Recorded(dict):
    """Gains whose tuned entries are recorded values (a stored config's, or the base task's
    merged with the given ones), not values the user gave for a tuned gain."""


def _merge_gains(given, prior, resolved):
    """Gains given as a dict update the base task's gains (the same controller)."""
    if isinstance(given, Mapping) and prior is not None:
        _warn_tuned_gains(given, resolved)
        return _Recorded({**dict(zip(resolved["controller"].gain_names, prior)), **given})
    return given


def _warn_tuned_gains(gains: Mapping, resolved) -> None:
    """A value given for a tuned gain is ignored (the tuned column replaces it) but recorded
    in the task and its config, as earlier versions did: say so."""
    tuned = [name for name in gains if name in resolved["tuned"]]
    if tuned:
        warnings.warn(f"gains given for tuned gain(s) {', '.join(tuned)} are ignored (the "
                      "search sets them; they are only recorded): leave them out of gains or "
                      "out of tuned", UserWarning, stacklevel=6)


def _check_gains(gains, resolved) -> tuple:
    controller = resolved["controller"]
    values = [g.value for g in controller.gains]
    if gains is None:
        return tuple(values)
    if isinstance(gains, tuple) and len(gains) == len(values):  # the held form
        gains = _Recorded(zip(controller.gain_names, gains))
    if not isinstance(gains, Mapping):
        raise ParameterTypeError(f"{{gains}} must be a dict {{gain name: value}} of the values "
                                 f"used where a gain is not tuned, got {gains!r}", "gains")
    if not isinstance(gains, _Recorded):
        _warn_tuned_gains(gains, resolved)
    names = controller.gain_names
    for name, value in gains.items():
        if name not in names:
            raise ParameterError(f"unknown gain {name!r} of controller {controller.name!r}; "
                                 f"its gains: {', '.join(names)}", "gains")
        gain = controller.gains[names.index(name)]
        values[names.index(name)] = check_real(f"gain {name}", value)
        if not gain.accepts(values[names.index(name)]):
            raise ParameterError(f"gain {name} of controller {controller.name!r} must be "
                                 f"{_DOMAIN_WORDS[gain.domain]}, got {value!r}", "gains")
    return tuple(float(v) for v in values)


def _merge_controller_params(given, prior, resolved):
    """Constants given as a dict update the base task's (the same controller)."""
    if isinstance(given, Mapping) and prior:
        return {**prior._asdict(), **given}
    return given


def _check_controller_params(given, resolved):
    controller = resolved["controller"]
    defaults = controller.default_params
    params = defaults
    if given is not None and not (isinstance(given, Mapping) and not given):
        if type(given) is type(defaults):
            params = given
        elif not isinstance(given, Mapping):
            raise ParameterTypeError(f"{{controller_params}} must be a dict, got {given!r}",
                                     "controller_params")
        else:
            fields = getattr(defaults, "_fields", ())
            unknown = sorted(set(given) - set(fields))
            if unknown:
                raise ParameterError(f"controller {controller.name!r} has no constant(s) "
                                     f"{', '.join(unknown)}; its constants: "
                                     f"{', '.join(fields) or 'none'}", "controller_params")
            params = params._replace(**given)
    if params:
        for name, v in params._asdict().items():
            check_real(f"controller_params {name}", v, param="controller_params")
        params = type(params)(*(float(v) for v in params))
        try:
            check_constants(f"controller {controller.name!r}", params)
        except ValueError as exc:
            raise ParameterError(f"{{controller_params}} of {exc}", "controller_params") from None
    return params


def _positive(name: str, unit: str = "") -> Callable:
    def check(value, resolved):
        return check_real(name, value, positive=True, unit=unit)

    return check


def _finite_floats(value, size: int) -> tuple | None:
    """``value`` as a tuple of ``size`` finite floats, or None when it is not one."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return None
    if arr.shape != (size,) or not np.all(np.isfinite(arr)):
        return None
    return tuple(float(v) for v in arr)


def _check_tau_max(tau_max, resolved):
    if tau_max is None:
        return None
    return check_real("tau_max", tau_max, positive=True, unit="N m")


def _check_noise(noise, resolved) -> tuple | None:
    if noise is None:
        return None
    sigma = _finite_floats(noise, 2)
    if sigma is None or min(sigma) < 0:
        raise ParameterError(f"{{noise}} must be None or (sigma_u, sigma_omega), two finite "
                             f"values >= 0, got {noise!r}", "noise")
    return sigma


def _check_rho(rho, resolved) -> float:
    return check_real("rho (effort weight)", 0.0 if rho is None else rho, minimum=0.0,
                      param="rho")


def _check_start(start, resolved) -> tuple | None:
    if start is None:
        return None
    pose = _finite_floats(start, 3)
    if pose is None:
        raise ParameterError(f"{{start}} must be a finite (x, y, psi) triple, got {start!r}",
                             "start")
    return pose


def _check_mismatch(mismatch, resolved):
    """None | {parameter: factor} -> the plant's factors (robot's type of floats, 1 = nominal)."""
    params_type = type(resolved["robot"])
    fields = params_type._fields
    if mismatch is None:
        return params_type(*(1.0 for _ in fields))
    if isinstance(mismatch, params_type):
        mismatch = mismatch._asdict()
    if not isinstance(mismatch, Mapping):
        raise ParameterTypeError(f"{{mismatch}} must be a dict {{plant parameter: factor}}, got "
                                 f"{mismatch!r}", "mismatch")
    unknown = sorted(set(mismatch) - set(fields))
    if unknown:
        raise ParameterError(f"{{mismatch}} names unknown plant parameter(s) "
                             f"{', '.join(unknown)}; valid: {', '.join(fields)}", "mismatch")
    factors = {name: 1.0 for name in fields}
    for name, value in mismatch.items():
        factors[name] = check_real(f"mismatch factor of {name}", value, positive=True,
                                   param="mismatch")
    return params_type(**factors)


def _whole_multiple(value: float, step: float) -> int | None:
    """value / step when it is a whole number m >= 1 (to the horizon's tolerance), else None."""
    m = int(round(value / step))
    return m if m >= 1 and abs(m * step - value) <= HORIZON_RTOL * value else None


def _check_control_dt(value, resolved):
    """The controller's sample period: a whole multiple of dt and of eval_dt (the plant steps
    of tuning and of the re-evaluation), dividing T (docs/model.md#sampled_data)."""
    if value is None:
        return None  # the controller runs at the plant step
    ts = check_real("control_dt", value, positive=True, unit="s")
    for step in ("dt", "eval_dt"):
        h = resolved[step]
        if _whole_multiple(ts, h) is None:
            raise ParameterError(
                f"{{control_dt}}={ts:g} s must be a whole multiple of {{{step}}}={h:g} s (the "
                f"controller runs every m plant steps); use a {{{step}}} that divides it",
                "control_dt", step)
    T = resolved["T"]
    if _whole_multiple(T, ts) is None:
        raise ParameterError(f"{{T}}={T:g} s is not a whole number of control samples of "
                             f"{{control_dt}}={ts:g} s", "T", "control_dt")
    return ts


def _check_integrator(value, resolved) -> str:
    if isinstance(value, str) and value.lower() in INTEGRATORS:
        return value.lower()
    raise ParameterError(f"{{integrator}} must be one of {', '.join(INTEGRATORS)}, got "
                         f"{value!r}", "integrator")


def _check_reevaluations(value, resolved) -> int:
    return check_int("reevaluations", value, 2)


def _check_delay(value, resolved) -> int:
    delay = check_int("delay", value, 0)
    if delay == 0:
        return 0
    ts = resolved["control_dt"] or resolved["dt"]
    samples = int(round(resolved["T"] / ts))
    if delay >= samples:
        raise ParameterError(f"{{delay}}={delay} control samples is the whole horizon "
                             f"({samples} samples of {ts:g} s): no torque would ever be applied",
                             "delay")
    return delay


# ----------------------------------------------------------------------------------------
# JSON and traced forms of the fields that need one


def _names(value, values) -> str:
    return value.name


def _as_dict(value, values) -> dict:
    return value._asdict() if value else {}


def _params_json(value, values) -> dict:
    """A controller's constants, less those its type writes only when set that are at their
    defaults (pid's ``Tf = 0``: configs and run ids are those earlier versions wrote)."""
    out = _as_dict(value, values)
    when_set = getattr(type(value), "written_when_set", ()) if out else ()
    for name in when_set:
        if name in out and same(out[name], type(value)._field_defaults.get(name)):
            del out[name]
    return out


def _as_list(value, values):
    return None if value is None else list(value)


def _objective_json(objective, values) -> dict:
    return objective.to_config()


def _bounds_json(bounds, values) -> dict:
    return {n: [lo, hi] for n, lo, hi in zip(values["tuned"], *bounds)}


def _gains_json(gains, values) -> dict:
    return dict(zip(values["controller"].gain_names, gains))


def _mismatch_json(mismatch, values) -> dict:
    return {k: f for k, f in mismatch._asdict().items() if f != 1.0}


def _plant_from_json(name):
    if name != ROBOT.name:
        raise ParameterError(f"unknown {{plant}} {name!r}; this version has {ROBOT.name!r}",
                             "plant")
    return ROBOT


def _unlimited(value, resolved):
    return np.inf if value is None else value


def _no_noise(value, resolved):
    return (0.0, 0.0) if value is None else value


def _plant_step(value, resolved):
    return resolved["dt"] if value is None else value


def _scenario_start(value, resolved):
    return resolved["scenario"].start if value is None else value


def _unmismatched(value, values=None) -> bool:
    return any(v != 1.0 for v in value)


# The command-line help of the settings whose text lists registered values (read when a
# parser is built, so a value registered by then is listed).


def _scenario_names():
    return sorted(SCENARIOS)


def _controller_names():
    return sorted(CONTROLLERS)


def _objective_names():
    return list(OBJECTIVES)


def _scenario_help() -> str:
    listing = ", ".join(f"{n} ({s.description})" if s.description else n
                        for n, s in SCENARIOS.items())
    return f"reference to track: {listing}; default {_field('scenario').default}"


def _controller_help() -> str:
    listing = ", ".join(f"{n} ({c.description}; gains {','.join(c.gain_names)})"
                        if c.description else n for n, c in CONTROLLERS.items())
    return f"the dynamic controller: {listing}; default {_field('controller').default}"


def _tuned_help() -> str:
    c = get_controller(_field("controller").default)
    return (f"comma-separated names of the tuned parameters, in order (default: the "
            f"controller's gains, {c.name}: {','.join(c.gain_names)}); the kinematic constants "
            f"{','.join(_kin.TUNABLE)} may be added, e.g. --tune "
            f"{','.join(c.gain_names + tuple(_kin.TUNABLE)[:1])}")


def _bounds_help() -> str:
    boxes = [f"{g.name} [{g.lower:g}, {g.upper:g}]" for c in CONTROLLERS.values() for g in c.gains]
    boxes += [f"{n} [{lo:g}, {hi:g}]" for n, (lo, hi, _unit) in _kin.TUNABLE.items()]
    by_boxes: dict = {}  # the objectives declaring the same boxes, listed together
    for name, objective in OBJECTIVES.items():
        listed = [f"{c} {g} [{lo:g}, {hi:g}]" for c, gains in (objective.boxes or {}).items()
                  for g, (lo, hi) in gains.items() if c in CONTROLLERS]
        if listed:
            by_boxes.setdefault("; ".join(listed), []).append(name)
    per_objective = "".join(f"; objective {', '.join(names)}: {listed}"
                            for listed, names in by_boxes.items())
    return ("search box of one tuned parameter (repeatable), e.g. --bounds k1=0.1,40; "
            f"defaults: {', '.join(boxes)}{per_objective}")


def _scale_help() -> str:
    return ("search scale of one tuned parameter (repeatable): NAME=log searches log10 of its "
            "box (lower bound > 0), NAME=linear the box itself, e.g. --scale k1=log; default: "
            "each gain's own scale (every built-in gain linear), kinematic constants linear")


def _objective_help() -> str:
    listing = "; ".join(f"{n}: {o.description}" for n, o in OBJECTIVES.items())
    return f"tuning objective. {listing}. Default {_field('objective').default}"


def _disturbance_help() -> str:
    d = DisturbanceParams()
    return (f"switch off the disturbance pulses ({d.u_amp:g} m/s² at {d.u_start:g}-{d.u_end:g} "
            f"s, {d.w_amp:g} rad/s² at {d.w_start:g}-{d.w_end:g} s)")


# ----------------------------------------------------------------------------------------
# The task


@dataclasses.dataclass(frozen=True, eq=False)
class Task:
    """A validated tuning task: the model's values, what is tuned and the simulation settings.

    Build it with :func:`make_task` (or ``Task(**settings)``, the same checks); every setting
    below is a keyword of ``make_task``, ``evaluate``, ``simulate``, ``tune``, ``compare`` and
    ``sweep``, round-trips through :meth:`to_config`, and (where it has one) has a flag on the
    command line. Noise, torque limit and effort weight left unset take the objective's values.

    The settings (generated from the fields):

    {settings}
    """

    plant: Plant = setting(
        ROBOT, "the plant (the paper's differential-drive robot)", check=_check_plant,
        written="always", to_json=_names, from_json=_plant_from_json, flag=None)
    controller: Controller = setting(
        "stsm", "the dynamic controller: a registered name or a Controller",
        check=_check_controller, written="always", to_json=_names,
        flag=Flag(kind="str", choices=_controller_names, help=_controller_help))
    controller_params: Any = setting(
        None, "the controller's constants (stsm: k2_sign; None: the controller's defaults)",
        check=_check_controller_params, reset_with=("controller",),
        merge=_merge_controller_params, traced="controller", written="always",
        to_json=_params_json,
        from_json=lambda v: v or None, flag=None)
    scenario: Scenario = setting(
        "scenario1", "the reference to track: a registered name or a Scenario",
        check=_check_scenario, written="always", to_json=_names,
        flag=Flag(kind="str", choices=_scenario_names, help=_scenario_help))
    objective: Objective = setting(
        "paper", "the tuning objective: a registered name or an Objective",
        check=_check_objective, written="always",
        to_json=_objective_json,
        flag=Flag(kind="str", group="objective", choices=_objective_names,
                  help=_objective_help))
    tuned: tuple = setting(
        None, "names of the tuned parameters in order (None: the controller's gains; the "
        "kinematic constants k_x, k_y, l_x, l_y may be added)", check=_check_tuned,
        reset_with=("controller",), written="always", to_json=_as_list,
        flag=Flag("--tune", kind="names", metavar="NAMES", help=_tuned_help))
    bounds: tuple = setting(
        None, "search box of the tuned parameters: None (the defaults: the objective's boxes "
        "for the controller where it declares them, else the controller's), {name: (lower, "
        "upper)} overrides or (lower (D,), upper (D,)); names left at their defaults follow "
        "the objective", check=_check_bounds,
        reset_with=("controller",), merge=_merge_by_name,
        merge_with=("tuned", "objective"),
        prior=_bounds_by_name, written="always", to_json=_bounds_json,
        flag=Flag(kind="pairs", metavar="NAME=LO,HI", help=_bounds_help))
    gains: tuple = setting(
        None, "{gain name: value} of the controller gains used where a gain is not tuned "
        "(one given for a tuned gain is ignored, with a warning)",
        check=_check_gains, reset_with=("controller",), merge=_merge_gains, traced="gains",
        written="always", to_json=_gains_json, from_json=_Recorded, flag=None)
    dt: float = setting(DEFAULT_DT, "the plant's integration step (and the controller's "
                        "unless control_dt is set)", unit="s", check=_positive("dt", "s"),
                        follows="objective", traced="dt", written="always")
    T: float = setting(DEFAULT_T, "horizon", unit="s", check=_positive("T", "s"),
                       written="always")
    eval_dt: float = setting(EVAL_DT, "plant step of the re-evaluation of the best values, "
                             "whose metrics (and figures) are reported",
                             unit="s", check=_positive("eval_dt", "s"), follows="objective",
                             written="always")
    robot: RobotParams = setting(
        None, "robot parameters: None (preset dhaouadi), a preset name, a RobotParams or a "
        "dict of overrides", check=lambda v, r: r["plant"].resolve(v), reset_with=("plant",),
        traced="robot", written="always", to_json=_as_dict, flag=None)
    kinematic: KinematicParams = setting(
        None, "kinematic-law constants (a, k_x, k_y, l_x, l_y): None, a KinematicParams or a "
        "dict of overrides", check=lambda v, r: resolve_kinematic(v), traced="kinematic",
        written="always", to_json=_as_dict, flag=None)
    disturbance: DisturbanceParams = setting(
        True, "True (the pulses of docs/model.md#disturbance), False (none), a "
        "DisturbanceParams or a dict", check=lambda v, r: resolve_disturbance(v),
        traced="disturbance", written="always", to_json=_as_dict,
        flag=Flag("--no-disturbance", kind="off", help=_disturbance_help))
    tau_max: float | None = setting(
        None, "wheel-torque limit (None: unlimited)", unit="N m",
        check=_check_tau_max, follows="objective", traced="tau_max", to_param=_unlimited,
        written="always", flag=Flag(kind="number"))
    noise: tuple | None = setting(
        None, "measurement-noise std (sigma_u m/s, sigma_omega rad/s) on the measured u, "
        "omega (None: none)", check=_check_noise, follows="objective", traced="noise_sigma",
        to_param=_no_noise, written="always", to_json=_as_list,
        flag=Flag(kind="numbers", nargs=2, metavar=("SU", "SW"), group="objective"))
    rho: float = setting(
        None, "effort weight: fitness = ISE_x + ISE_y + rho effort",
        check=_check_rho, follows="objective", traced="rho", written="always",
        flag=Flag(kind="number", group="objective"))
    start: tuple | None = setting(
        None, "start pose (x, y, psi) replacing the scenario's (None: the scenario's own)",
        unit="m, m, rad", check=_check_start, reset_with=("scenario",), none_is_value=True,
        traced="start", to_param=_scenario_start, written="always",
        to_json=_as_list, flag=None)
    penalty: float = setting(DEFAULT_PENALTY, "finite fitness of a diverged rollout",
                             check=_positive("penalty"), traced="penalty", written="always")
    smooth_eps: float = setting(DEFAULT_SMOOTH_EPS, "width of the smooth surrogate used by "
                                "gradient tuning", check=_positive("smooth_eps"),
                                traced="smooth_eps", written="always")
    mismatch: Any = setting(
        None, "{plant parameter: factor}: the plant's true parameters are the nominal ones "
        "times these, the controller keeping the nominal g1, g2", check=_check_mismatch,
        reset_with=("plant",), traced="mismatch", written=_unmismatched,
        to_json=_mismatch_json,
        flag=Flag(kind="factors", metavar="NAME=FACTOR",
                  help="plant parameter times a factor the controller does not know, e.g. "
                  "m_c=1.2 (repeatable; the controller keeps the nominal g1, g2)"))
    # Sampled-data control (docs/model.md#sampled_data); written only when set, so the configs
    # and run ids of tasks that leave them at their defaults are those earlier versions wrote.
    control_dt: float | None = setting(
        None, "the controller's sample period Ts, a whole multiple of dt and eval_dt (None: "
        "the plant step dt); eval_dt then refines only the plant", unit="s",
        check=_check_control_dt, follows="objective", traced="control_dt",
        to_param=_plant_step, flag=Flag(kind="number"))
    integrator: str = setting(
        "euler", "the plant's integration method over dt: euler or rk4",
        check=_check_integrator, follows="objective",
        flag=Flag(kind="str", choices=lambda: INTEGRATORS))
    delay: int = setting(
        0, "whole control samples between computing a torque and applying it (0 is applied "
        "until the first arrives)", check=_check_delay, follows="objective",
        flag=Flag(kind="int"))
    # Written only when set too (configs and run ids of earlier tasks unchanged).
    reevaluations: int = setting(
        NUM_REEVALUATIONS, "fresh noise keys on which the winner of a noisy objective is "
        "re-evaluated at the tuning dt (its unbiased fitness, docs/model.md#reading_a_result)",
        check=_check_reevaluations, flag=Flag(kind="int", metavar="M"))
    # The search scale (docs/model.md#search_scale); written only when some scale differs
    # from its default.
    scale: tuple = setting(
        None, "search scale of each tuned parameter, 'linear' or 'log' (log10 of its box, "
        "lower > 0): None (each gain's own, kinematic constants linear), {name: scale} "
        "overrides or one per tuned name", check=_check_scale, reset_with=("controller",),
        merge=_merge_by_name, merge_with=("tuned",), prior=_scale_by_name,
        written=_scale_written, to_json=_scale_json, from_json=dict,
        flag=Flag(kind="words", metavar="NAME=SCALE", choices=lambda: SCALES,
                  help=_scale_help))

    def __post_init__(self):
        check_fields(self, _default_of)
        _check_steps({f: getattr(self, f) for f in ("T", "dt", "eval_dt")})

    # ------------------------------------------------------------------ derived values
    @property
    def model(self) -> Model:
        """The static structure of the rollout at the tuning step (selects the compiled
        program)."""
        return self.model_at()

    def model_at(self, dt: float | None = None) -> Model:
        """The static structure of the rollout with the plant step ``dt`` (default: the
        tuning step): the controller runs every control_dt / dt plant steps."""
        step = self.dt if dt is None else dt
        m = 1 if self.control_dt is None else _whole_multiple(self.control_dt, step)
        if m is None:
            raise ParameterError(f"{{control_dt}}={self.control_dt:g} s is not a whole "
                                 f"multiple of the plant step {step:g} s", "control_dt")
        return Model(self.plant, self.controller, self.scenario, self.tuned, m,
                     self.integrator, self.delay)

    @property
    def num_dims(self) -> int:
        return len(self.tuned)

    @property
    def lower(self) -> tuple:
        """(D,) lower bounds of the tuned names."""
        return self.bounds[0]

    @property
    def upper(self) -> tuple:
        """(D,) upper bounds of the tuned names."""
        return self.bounds[1]

    @property
    def box(self) -> tuple[np.ndarray, np.ndarray]:
        """(lower (D,), upper (D,)) float64 NumPy arrays."""
        return np.asarray(self.lower, float), np.asarray(self.upper, float)

    @property
    def scales(self) -> tuple[str, ...]:
        """The search scale of each tuned name, "linear" or "log" (docs/model.md#search_scale)."""
        return self.scale

    @property
    def _log_mask(self) -> np.ndarray:
        return np.asarray([s == "log" for s in self.scale], bool)

    @property
    def search_box(self) -> tuple[np.ndarray, np.ndarray]:
        """The box the optimisers search, as float64 NumPy arrays (lower (D,), upper (D,)).

        In search coordinates, that is log10 of the bounds of the log dimensions and the
        bounds themselves otherwise."""
        lower, upper = self.box
        mask = self._log_mask
        if not mask.any():
            return lower, upper
        return (np.where(mask, np.log10(np.where(mask, lower, 1.0)), lower),
                np.where(mask, np.log10(np.where(mask, upper, 1.0)), upper))

    def to_natural(self, x):
        """Values (..., D) in search coordinates -> natural units (10**x in the log
        dimensions). A NumPy array stays NumPy; a jax array (traced or not) uses jnp."""
        mask = self._log_mask
        if not mask.any():
            return x
        if not isinstance(x, jax.Array):  # NumPy (or a sequence)
            x = np.asarray(x, float)
            return np.where(mask, 10.0 ** np.where(mask, x, 0.0), x)
        # the inner where keeps the linear dimensions out of the power (no inf, no NaN
        # gradient through the branch not taken)
        mask = np.broadcast_to(mask, jnp.shape(x))
        return jnp.where(mask, jnp.power(10.0, jnp.where(mask, x, 0.0)), x)

    def to_search(self, x):
        """Values (..., D) in natural units -> search coordinates (log10 in the log
        dimensions, which must be > 0); the inverse of :meth:`to_natural`."""
        mask = self._log_mask
        if not mask.any():
            return x
        if not isinstance(x, jax.Array):
            x = np.asarray(x, float)
            return np.where(mask, np.log10(np.where(mask, x, 1.0)), x)
        mask = np.broadcast_to(mask, jnp.shape(x))
        return jnp.where(mask, jnp.log10(jnp.where(mask, x, 1.0)), x)

    @property
    def noisy(self) -> bool:
        """Whether the measurement noise is on (selects the compiled noise path)."""
        return self.noise is not None and any(v > 0 for v in self.noise)

    def num_steps(self, dt: float | None = None) -> int:
        return num_steps_for(self.T, self.dt if dt is None else dt,
                             "dt" if dt is None or dt == self.dt else "eval_dt")

    def params(self, dt: float | None = None) -> "RolloutParams":
        """Every traced number (the fields declaring ``traced``) as arrays of JAX's default
        float dtype, with the step ``dt`` (default: the tuning step).

        Checked after the cast (every call, so a task built under x64 and run in float32 is
        checked again): each number finite in that dtype (``penalty=1e39`` overflows
        float32) and T / dt within :func:`ieho_jax.sim.limits.max_resolved_steps`.
        """
        # NumPy arrays: jit takes them without per-leaf dispatch (building ~30 device scalars
        # one by one costs ~10 ms, as much as a small rollout).
        f = np.dtype(float_dtype())
        step = self.dt if dt is None else dt
        limits.check_step_size(self.T, step, f,
                               "dt" if dt is None or dt == self.dt else "eval_dt")
        values = {field.name: getattr(self, field.name) for field in fields_of(Task)}
        values["dt"] = step
        with np.errstate(over="ignore"):  # overflow is reported below, in one line
            leaves = {}
            for field in _TRACED:
                s = field.setting
                value = values[field.name]
                if s.to_param is not None:
                    value = s.to_param(value, values)
                leaves[s.traced] = _as_arrays(value, f)
        params = RolloutParams(**leaves)
        _check_cast(params, f, unlimited_torque=self.tau_max is None)
        _check_box_cast(self, f)
        if self.objective.ensemble is not None:
            self.objective.ensemble.check_cast(f)
        return params

    def replace(self, **changes) -> "Task":
        """A new task with some settings changed (validated again by :func:`make_task`)."""
        return make_task(self, **changes)

    def __eq__(self, other):
        if not isinstance(other, Task):
            return NotImplemented
        return all(same(getattr(self, n), getattr(other, n)) for n in FIELD_NAMES)

    __hash__ = None

    # ------------------------------------------------------------------ JSON
    def to_config(self) -> dict:
        """A JSON-serialisable dict; :func:`from_config` rebuilds an equal task.

        Every field declared ``written="always"`` is written; a newer setting only when it
        differs from its default, so configs (and the run ids hashed from them) of tasks that
        leave it at its default stay as earlier versions wrote them. A controller, scenario or
        objective that is not the built-in of its name is also identified by its fingerprint
        (``controller_fingerprint`` ..., :func:`identities`).
        """
        return jsonable({"format": FORMAT, **to_config(self), **identities(self)})


def _as_arrays(value, dtype):
    """A field's traced form: NamedTuples of numbers field by field, the rest as one array."""
    if hasattr(value, "_fields"):
        return type(value)(*(np.asarray(v, dtype) for v in value)) if value else ()
    return np.asarray(value, dtype)


FIELD_NAMES = names_of(Task)
_TRACED = tuple(f for f in fields_of(Task) if f.setting.traced)

#: Every number of a rollout, as traced arrays (new values never recompile): one leaf per
#: setting of :class:`Task` that declares ``traced`` (``noise`` is ``noise_sigma`` here, the
#: controller's constants ``controller``), in the order of the task's fields.
RolloutParams = NamedTuple("RolloutParams", [(f.setting.traced, Any) for f in _TRACED])
RolloutParams.__doc__ = ("Every number of a rollout, as traced arrays: new values never "
                         "recompile. One leaf per traced setting of :class:`Task`: "
                         + ", ".join(f.setting.traced for f in _TRACED) + ".")
RolloutParams.__module__ = __name__


def _default_text(field: Field) -> str:
    if field.setting.follows == "objective" and field.default is None:
        return "the objective's"
    if field.setting.follows == "objective":
        own = field._replace(setting=field.setting._replace(follows=None))
        return f"{_default_text(own)} or the objective's"
    value = field.default
    if isinstance(value, str):
        return f'``"{value}"``'
    if hasattr(value, "name"):
        return f"``{value.name}``"
    return f"``{value!r}``"


Task.__doc__ = Task.__doc__.replace("{settings}", table(Task, _default_text).replace(
    "\n", "\n    "))


# ----------------------------------------------------------------------------------------
# Building a task


def _default_of(field: Field, resolved: Mapping):
    if field.setting.follows == "objective":
        return resolved["objective"].defaults.get(field.name, field.default)
    return field.default


def _resolve_task(base: Task | None, given: Mapping) -> dict:
    values = resolve(Task, base, given, _default_of)
    _check_steps(values)
    return values


def _check_steps(values: Mapping) -> None:
    """The horizon and both steps together: N = T / dt whole, within the dtype's limits."""
    T, dt, eval_dt = values["T"], values["dt"], values["eval_dt"]
    num_steps_for(T, dt)
    num_steps_for(T, eval_dt, "eval_dt")
    limits.check_step_size(T, dt, float_dtype())
    limits.check_step_size(T, eval_dt, float_dtype(), "eval_dt")


def _literal_k2_sign(task: Task, value) -> Task:
    """``literal_k2_sign=True``: the printed −k2 of eq. 22 (stsm's ``k2_sign = -1``)."""
    if not isinstance(value, (bool, np.bool_)):
        raise ParameterTypeError(f"{{literal_k2_sign}} must be a bool, got {value!r}",
                                 "literal_k2_sign")
    params = task.controller_params
    if "k2_sign" not in getattr(params, "_fields", ()):
        if value:
            raise ParameterError(f"{{literal_k2_sign}} applies to the stsm controller, not "
                                 f"{task.controller.name!r}", "literal_k2_sign")
        return task
    return build(Task, {**task.__dict__,
                        "controller_params": params._replace(k2_sign=-1.0 if value else 1.0)})


#: Options of :func:`make_task` that are not fields: name -> (task, value) -> task, with the
#: flag each has on the command line.
ALIASES: dict[str, Callable] = {"literal_k2_sign": _literal_k2_sign}
ALIAS_FLAGS: dict[str, Flag] = {
    "literal_k2_sign": Flag(kind="on", help="stsm: use the −k2 printed in the paper's eq. 22 "
                            "instead of the derived +k2"),
}


def option_names(objective=None) -> tuple[str, ...]:
    """Every keyword :func:`make_task` accepts: the fields of :class:`Task`, the aliases, and
    the settings of ``objective`` (default: of every registered objective)."""
    return FIELD_NAMES + tuple(ALIASES) + setting_names(objective)


def make_task(task=None, **options) -> Task:
    """Build and validate a :class:`Task` (the one validator; nothing compiles).

    Args:
      task: None (defaults), a Task to modify, or a config dict (:func:`from_config`).
      **options: any setting of :class:`Task` (see its table): ``controller``, ``scenario``,
        ``objective``, ``tuned``, ``bounds``, ``gains``, ``controller_params``, ``dt``, ``T``,
        ``eval_dt``, ``robot``, ``kinematic``, ``disturbance``, ``tau_max``, ``noise``,
        ``rho``, ``start``, ``penalty``, ``smooth_eps``, ``mismatch``, ``scale`` (the search
        scale per tuned name, ``{"k1": "log"}``; docs/model.md#search_scale), ...;
        ``literal_k2_sign=True`` (the printed −k2 of eq. 22, stsm); and the settings of the
        objective (the robust objective's ``ensemble``, ``risk``, ``cvar_alpha``, ``ranges``,
        ``heldout``, ``uncertainty``).

    Every option given as None is taken as not given (the base task's value, else the
    default); only ``start=None`` is a value (the scenario's own start pose). A new
    controller starts from its own tuned names, bounds and gains, a new scenario from its own
    start pose, and a setting left at its objective's value follows a new objective.

    Returns:
      Task. Raises :class:`~ieho_jax.util.errors.ParameterError` (a ValueError) or
      :class:`~ieho_jax.util.errors.ParameterTypeError` (a TypeError) with a one-line message
      for bad input.
    """
    if isinstance(task, Mapping):
        task = from_config(task)
    if task is not None and not isinstance(task, Task):
        raise TypeError(f"task must be a Task, a task config dict or None, got {task!r}")
    fields = {k: v for k, v in options.items() if k in FIELD_NAMES}
    aliases = {k: v for k, v in options.items() if k in ALIASES and v is not None}
    rest = {k: v for k, v in options.items() if k not in FIELD_NAMES and k not in ALIASES}
    objective = fields.get("objective")
    if objective is None:
        objective = task.objective if task is not None else _field("objective").default
    objective = get_objective(objective)
    unknown = sorted(set(rest) - set(option_names()) - set(setting_names(objective)))
    if unknown:
        raise TypeError(f"unknown task option(s) {', '.join(unknown)}; valid: "
                        f"{', '.join(option_names())}")
    settings = {k: v for k, v in rest.items() if v is not None}
    if settings:
        fields["objective"] = get_objective(objective, **settings)
    new = build(Task, _resolve_task(task, fields))
    for name, value in aliases.items():
        new = ALIASES[name](new, value)
    return new


def _field(name: str) -> Field:
    return next(f for f in fields_of(Task) if f.name == name)


# ----------------------------------------------------------------------------------------
# Validation helpers


def _check_cast(params, dtype, unlimited_torque: bool) -> None:
    """Every traced number finite after the cast to the compute dtype (one line naming it)."""
    for group, value in params._asdict().items():
        leaves = value._asdict().items() if hasattr(value, "_asdict") else [("", value)]
        for name, leaf in leaves:
            arr = np.asarray(leaf)
            if group == "tau_max" and unlimited_torque:
                continue  # +inf: no torque limit
            if arr.size and not np.all(np.isfinite(arr)):
                param = _PARAM_OF.get(group, group)
                label = f"{{{param}}} {name}".strip() if name else f"{{{param}}}"
                raise ParameterError(
                    f"{label} overflows {np.dtype(dtype).name} (largest "
                    f"{np.finfo(dtype).max:.3g}); use a smaller value"
                    + (" or enable float64" if np.dtype(dtype) == np.float32 else ""), param)


def _check_box_cast(task: Task, dtype) -> None:
    """The search box in the compute dtype: finite, not collapsed, inside each name's domain
    (``k1=(1e-50, 1e-46)`` is (0, 0) in float32, ``k1=(0, 1e39)`` overflows)."""
    f = np.dtype(dtype)
    hint = " or enable float64" if f == np.float32 else ""
    with np.errstate(over="ignore", under="ignore"):
        lower, upper = (np.asarray(b, float).astype(f) for b in task.bounds)
    for name, lo, hi, lo_cast, hi_cast in zip(task.tuned, *task.bounds, lower, upper):
        if not (np.isfinite(lo_cast) and np.isfinite(hi_cast)):
            raise ParameterError(f"{{bounds}} of {name} ({lo:g}, {hi:g}) overflow {f.name} "
                                 f"(largest {np.finfo(f).max:.3g}); use smaller bounds{hint}",
                                 "bounds")
        gain = _gain(name, task.controller)
        inside = (lo_cast > 0 if gain is None else gain.accepts(float(lo_cast)))
        if not lo_cast < hi_cast or not inside:
            raise ParameterError(f"{{bounds}} of {name} ({lo:g}, {hi:g}) are ({float(lo_cast):g}, "
                                 f"{float(hi_cast):g}) in {f.name}, "
                                 + ("an empty box" if not lo_cast < hi_cast else
                                    "outside the values it may take")
                                 + f"; use bounds that {f.name} resolves{hint}", "bounds")


_PARAM_OF = {f.setting.traced: f.name for f in _TRACED}


def num_steps_for(T: float, dt: float, dt_name: str = "dt") -> int:
    """N = T / dt, after checking 0 < dt <= T and that dt divides T.

    A horizon that dt does not divide is refused rather than rounded: every integral metric
    (ISE, IAE, effort) grows with the simulated time, so a silently shorter or longer run
    (T = 1 s with dt = 0.4 s would simulate 0.8 s) changes the numbers the user asked for.
    """
    T = check_real("T", T, positive=True, unit="s")
    dt = check_real(dt_name, dt, positive=True, unit="s")
    if dt > T:
        raise ParameterError(f"{{{dt_name}}} ({dt!r}) must not exceed the horizon {{T}} ({T!r})",
                             dt_name, "T")
    ratio = T / dt
    if not math.isfinite(ratio) or ratio > limits.MAX_STEPS:
        limits.check_num_steps(math.inf if not math.isfinite(ratio) else int(ratio),
                               f"T / {dt_name}")
    n = int(round(ratio))
    if abs(n * dt - T) > HORIZON_RTOL * T:
        lo, hi = max(n, 1) * dt, (max(n, 1) + (1 if n * dt < T else -1)) * dt
        near = sorted({float(f"{lo:.12g}"), float(f"{hi:.12g}")})
        raise ParameterError(
            f"{{T}}={T:g} s is not a multiple of {{{dt_name}}}={dt:g} s ({ratio:.6g} steps); "
            f"use {{T}} = {' or '.join(f'{v:g}' for v in near if v > 0)} s or a "
            f"step {{{dt_name}}} that divides {{T}}", "T", dt_name)
    return n


# ----------------------------------------------------------------------------------------
# JSON


#: Readers of task configs written by earlier versions (configs without a "format" key):
#: each maps such a config to make_task options, or returns None when it cannot read it.
#: :mod:`ieho_jax.tuning.compat` (where all compatibility code lives) registers its reader.
EARLIER_FORMATS: list[Callable[[Mapping], dict | None]] = []


#: The values a config names that are identified by more than their name: field -> registry.
IDENTIFIED = {"controller": CONTROLLERS, "scenario": SCENARIOS, "objective": OBJECTIVES}
#: The config key of a field's fingerprint (written only for a value that is not the built-in
#: of its name, so configs of built-in values are those earlier versions wrote).
FINGERPRINT_KEYS = {field: f"{field}_fingerprint" for field in IDENTIFIED}


def identities(task: Task) -> dict:
    """{``<field>_fingerprint``: fingerprint} of the task's controller, scenario and objective
    that are not the built-in value of their name (:meth:`Registry.identity`)."""
    out = {}
    for field, registry in IDENTIFIED.items():
        identity = registry.identity(getattr(task, field))
        if identity is not None:
            out[FINGERPRINT_KEYS[field]] = identity
    return out


def _check_identities(config: Mapping, built: Task | None) -> None:
    """Before (``built`` None) or after a task config is read: each named value registered
    and the one the config recorded (see :meth:`Registry.check_registered` and
    :meth:`Registry.check_recorded`)."""
    for field, registry in IDENTIFIED.items():
        recorded = config.get(FINGERPRINT_KEYS[field])
        if recorded is not None and not isinstance(recorded, str):
            raise ParameterTypeError(f"the config's {FINGERPRINT_KEYS[field]} must be a string, "
                                     f"got {recorded!r}", field)
        if built is None:
            name = config.get(field, _field(field).default)
            if field == "objective":
                name = (name or {"name": "paper"}).get("name", "paper") if isinstance(
                    name, Mapping) else name
            registry.check_registered(name, recorded, field)
        else:
            registry.check_recorded(getattr(built, field), recorded, field)


def from_config(config: Mapping) -> Task:
    """Rebuild a task from :meth:`Task.to_config` output (or a config an earlier version
    wrote, through :data:`EARLIER_FORMATS`).

    Controllers, scenarios and objectives are looked up by name: a user-defined one must be
    registered (``register_controller`` ...) before its config can be read back, with the
    definition the config recorded (its fingerprint; a one-line ParameterError otherwise, so
    a config never silently reruns another value of the same name).
    """
    if not isinstance(config, Mapping):
        raise TypeError(f"a task config must be a dict, got {type(config).__name__}")
    if config.get("format") is None:
        for reader in EARLIER_FORMATS:
            options = reader(config)
            if options is not None:
                return make_task(**options)
        raise ValueError("a task config without a 'format' was written by an earlier version "
                         "that this one does not read")
    if config["format"] != FORMAT:
        raise ValueError(f"unknown task config format {config['format']!r} (this version "
                         f"reads {FORMAT!r})")
    stored = {k: v for k, v in config.items()
              if k != "format" and k not in FINGERPRINT_KEYS.values()}
    options = config_options(Task, stored, "task")
    _check_identities(config, None)
    objective = dict(config.get("objective") or {"name": "paper"})
    name = objective.pop("name", "paper")
    options["objective"] = get_objective(name).from_config(objective)
    task = make_task(**options)
    _check_identities(config, task)
    return task


def check_values(values, task: Task) -> np.ndarray:
    """Decision values shaped (D,) or (P, D), finite; returned as a float NumPy array."""
    try:
        arr = np.asarray(values)
    except Exception as exc:  # noqa: BLE001 - any non-array-like input
        raise ParameterTypeError(f"{{gains}} must be array-like, got {type(values).__name__}: "
                                 f"{exc}", "gains") from None
    if arr.dtype == object or not (np.issubdtype(arr.dtype, np.floating)
                                   or np.issubdtype(arr.dtype, np.integer)):
        raise ParameterTypeError(f"{{gains}} must be real numbers, got dtype {arr.dtype}",
                                 "gains")
    arr = arr.astype(float)
    d = task.num_dims
    if arr.ndim not in (1, 2) or arr.shape[-1] != d or (arr.ndim == 2 and arr.shape[0] < 1):
        raise ParameterError(f"{{gains}} must be shaped ({d},) or (P, {d}) as "
                             f"({', '.join(task.tuned)}), got {arr.shape}", "gains")
    if not np.all(np.isfinite(arr)):
        raise ParameterError("{gains} must be finite (found NaN or inf)", "gains")
    f = np.dtype(float_dtype())
    with np.errstate(over="ignore"):
        overflow = ~np.isfinite(arr.astype(f))
    if np.any(overflow):
        raise ParameterError(f"{{gains}} must be finite in {f.name} (largest "
                             f"{np.finfo(f).max:.3g}), got {float(arr[overflow].flat[0]):g}",
                             "gains")
    cols = arr.reshape(-1, d)
    for i, name in enumerate(task.tuned):
        gain = _gain(name, task.controller)
        bad = (cols[:, i] <= 0) if gain is None else ~np.vectorize(gain.accepts)(cols[:, i])
        if np.any(bad):
            need = "> 0" if gain is None else _DOMAIN_WORDS[gain.domain]
            raise ValueError(f"{name} must be {need} for the {task.controller.name} task, got "
                             f"{cols[np.argmax(bad), i]!r}")
    return arr


def task_options(kwargs: Mapping) -> tuple[dict, dict]:
    """Split keyword arguments into (make_task options, the rest)."""
    names = set(option_names())
    opts = {k: v for k, v in kwargs.items() if k in names}
    rest = {k: v for k, v in kwargs.items() if k not in names}
    return opts, rest


__all__ = ["Task", "RolloutParams", "make_task", "from_config", "option_names"]
