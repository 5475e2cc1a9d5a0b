"""A tuning task as one value: the model, the simulation settings and what is tuned.

A :class:`Task` holds

* the model's values: the **plant** (:data:`~ieho_jax.physics.robot.ROBOT`), the
  **controller** (e.g. ``stsm``), the **scenario** (reference and start) and the **objective**
  (paper, realistic, robust — with the robust settings);
* the simulation settings: dt (tuning step), T (horizon), eval_dt (step of reported metrics),
  robot and kinematic constants, disturbance, torque limit, measurement noise, effort weight,
  start pose, divergence penalty, smooth-surrogate width, the controller's constants;
* the tuple of **tuned** parameter names (docs/model.md#tuned_parameters: the controller's gains by
  default; kinematic constants k_x, k_y, l_x, l_y may be added) with their bounds, and the values of
  the parameters that are not tuned.

:func:`make_task` is the one validator: every public entry point (``evaluate``, ``simulate``,
``tune``, ``compare``, ``sweep``, the CLI) builds its task with it, so bad input fails in one
line before anything compiles. A task round-trips through JSON: ``Task.to_config()`` /
:func:`from_config` (which also reads the flat configs written before tasks existed).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Mapping

import numpy as np

from ieho_jax.physics import kinematic as _kin
from ieho_jax.physics.controllers import Controller, get_controller
from ieho_jax.physics.disturbance import DisturbanceParams, resolve_disturbance
from ieho_jax.physics.kinematic import KinematicParams, resolve_kinematic
from ieho_jax.physics.robot import ROBOT, Plant, RobotParams
from ieho_jax.physics.scenarios import Scenario, get_scenario
from ieho_jax.sim import limits
from ieho_jax.sim.objectives import ROBUST_SETTINGS, Objective, get_objective
from ieho_jax.sim.rollout import Model, RolloutParams
from ieho_jax.util.checks import check_real, float_dtype, jsonable

# Every default of the simulation, defined once.
DEFAULT_DT = 5e-3  # s, tuning step (docs/model.md#discretisation)
DEFAULT_T = 63.0  # s, horizon
EVAL_DT = 1e-3  # s, step of reported metrics, tables and figures
DEFAULT_PENALTY = 1e6  # fitness of a diverged rollout (docs/model.md#metrics)
DEFAULT_SMOOTH_EPS = 1e-2  # width of the smooth surrogate of the STSM law
FORMAT = "ieho_jax.task/1"

# Settings a task holds (beyond the model's values), in the order of to_config.
SETTINGS = ("dt", "T", "eval_dt", "robot", "kinematic", "disturbance", "tau_max", "noise", "rho",
            "start", "penalty", "smooth_eps", "mismatch")
# Every keyword make_task accepts besides ``task``.
OPTION_NAMES = ("plant", "controller", "scenario", "objective", "tuned", "bounds", "gains",
                "controller_params", "literal_k2_sign") + SETTINGS + ROBUST_SETTINGS
# The settings an objective supplies when they are not given.
OBJECTIVE_DEFAULTS = ("noise", "tau_max", "rho")


@dataclasses.dataclass(frozen=True)
class Task:
    """A validated tuning task (see the module docstring); build it with :func:`make_task`."""

    plant: Plant
    controller: Controller
    scenario: Scenario
    objective: Objective
    tuned: tuple  # names of the decision values, in order
    lower: tuple  # (D,) bounds of the tuned names
    upper: tuple
    gains: tuple  # values of every controller gain where it is not tuned, in gain order
    controller_params: Any  # the controller's constants (its default_params type)
    dt: float
    T: float
    eval_dt: float
    robot: RobotParams
    kinematic: KinematicParams
    disturbance: DisturbanceParams
    tau_max: float | None
    noise: tuple | None
    rho: float
    start: tuple | None  # None: the scenario's own start pose
    penalty: float
    smooth_eps: float
    mismatch: Any  # factors of the plant's true parameters (the robot's type; all 1: none)
    # The objective-default settings the user set (kept when the objective changes).
    explicit: frozenset = dataclasses.field(default=frozenset(), compare=False)

    # ------------------------------------------------------------------ derived values
    @property
    def model(self) -> Model:
        """The static structure of the rollout (selects the compiled program)."""
        return Model(self.plant, self.controller, self.scenario, self.tuned)

    @property
    def num_dims(self) -> int:
        return len(self.tuned)

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lower (D,), upper (D,)) float64 NumPy arrays."""
        return np.asarray(self.lower, float), np.asarray(self.upper, float)

    @property
    def noisy(self) -> bool:
        """Whether the measurement noise is on (selects the compiled noise path)."""
        return self.noise is not None and any(v > 0 for v in self.noise)

    def num_steps(self, dt: float | None = None) -> int:
        return num_steps_for(self.T, self.dt if dt is None else dt,
                             "dt" if dt is None or dt == self.dt else "eval_dt")

    def params(self, dt: float | None = None) -> RolloutParams:
        """Every number as arrays of JAX's default float dtype (traced by the rollout).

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
        as_arr = lambda tree: type(tree)(*(np.asarray(v, f) for v in tree))  # noqa: E731
        start = self.scenario.start if self.start is None else self.start
        with np.errstate(over="ignore"):  # overflow is reported below, in one line
            params = self._params(f, as_arr, start, step)
        _check_cast(params, f, unlimited_torque=self.tau_max is None)
        return params

    def _params(self, f, as_arr, start, step) -> RolloutParams:
        return RolloutParams(
            robot=as_arr(self.robot),
            kinematic=as_arr(self.kinematic),
            disturbance=as_arr(self.disturbance),
            controller=as_arr(self.controller_params) if self.controller_params else (),
            gains=np.asarray(self.gains, f),
            dt=np.asarray(step, f),
            tau_max=np.asarray(np.inf if self.tau_max is None else self.tau_max, f),
            start=np.asarray(start, f),
            penalty=np.asarray(self.penalty, f),
            noise_sigma=np.asarray((0.0, 0.0) if self.noise is None else self.noise, f),
            rho=np.asarray(self.rho, f),
            smooth_eps=np.asarray(self.smooth_eps, f),
            mismatch=as_arr(self.mismatch),
        )

    def replace(self, **changes) -> "Task":
        """A new task with some options changed (validated again by :func:`make_task`)."""
        return make_task(self, **changes)

    # ------------------------------------------------------------------ JSON
    def to_config(self) -> dict:
        """A JSON-serialisable dict; :func:`from_config` rebuilds an equal task."""
        ctrl_params = self.controller_params
        mismatch = {k: v for k, v in self.mismatch._asdict().items() if v != 1.0}
        return jsonable({
            "format": FORMAT,
            "plant": self.plant.name,
            "controller": self.controller.name,
            "controller_params": ctrl_params._asdict() if ctrl_params else {},
            "scenario": self.scenario.name,
            "objective": self.objective.to_config(),
            "tuned": list(self.tuned),
            "bounds": {n: [lo, hi] for n, lo, hi in zip(self.tuned, self.lower, self.upper)},
            "gains": dict(zip(self.controller.gain_names, self.gains)),
            "dt": self.dt,
            "T": self.T,
            "eval_dt": self.eval_dt,
            "robot": self.robot._asdict(),
            "kinematic": self.kinematic._asdict(),
            "disturbance": self.disturbance._asdict(),
            "tau_max": self.tau_max,
            "noise": None if self.noise is None else list(self.noise),
            "rho": self.rho,
            "start": None if self.start is None else list(self.start),
            "penalty": self.penalty,
            "smooth_eps": self.smooth_eps,
            # only when set: configs (and their hashes) of tasks without one are unchanged
            **({"mismatch": mismatch} if mismatch else {}),
        })


# ----------------------------------------------------------------------------------------
# Validation

HORIZON_RTOL = 1e-6  # T must be N dt to this relative tolerance


def _check_cast(params: RolloutParams, dtype, unlimited_torque: bool) -> None:
    """Every traced number finite after the cast to the compute dtype (one line naming it)."""
    for group, value in params._asdict().items():
        leaves = value._asdict().items() if hasattr(value, "_asdict") else [("", value)]
        for name, leaf in leaves:
            arr = np.asarray(leaf)
            if group == "tau_max" and unlimited_torque:
                continue  # +inf: no torque limit
            if arr.size and not np.all(np.isfinite(arr)):
                label = f"{group} {name}".strip() if name else group
                raise ValueError(f"{label} overflows {np.dtype(dtype).name} (largest "
                                 f"{np.finfo(dtype).max:.3g}); use a smaller value"
                                 + (" or enable float64" if np.dtype(dtype) == np.float32
                                    else ""))


def num_steps_for(T: float, dt: float, dt_name: str = "dt") -> int:
    """N = T / dt, after checking 0 < dt <= T and that dt divides T.

    A horizon that dt does not divide is refused rather than rounded: every integral metric
    (ISE, IAE, effort) grows with the simulated time, so a silently shorter or longer run
    (T = 1 s with dt = 0.4 s would simulate 0.8 s) changes the numbers the user asked for.
    """
    T = check_real("T", T, positive=True, unit="s")
    dt = check_real(dt_name, dt, positive=True, unit="s")
    if dt > T:
        raise ValueError(f"{dt_name} ({dt!r}) must not exceed the horizon T ({T!r})")
    ratio = T / dt
    if not math.isfinite(ratio) or ratio > limits.MAX_STEPS:
        limits.check_num_steps(math.inf if not math.isfinite(ratio) else int(ratio),
                               f"T / {dt_name}")
    n = int(round(ratio))
    if abs(n * dt - T) > HORIZON_RTOL * T:
        lo, hi = max(n, 1) * dt, (max(n, 1) + (1 if n * dt < T else -1)) * dt
        near = sorted({float(f"{lo:.12g}"), float(f"{hi:.12g}")})
        raise ValueError(f"T={T:g} s is not a multiple of {dt_name}={dt:g} s ({ratio:.6g} "
                         f"steps); use T = {' or '.join(f'{v:g}' for v in near if v > 0)} s "
                         f"or a {dt_name} that divides T")
    return n


def _check_tuned(tuned, controller: Controller) -> tuple:
    if tuned is None:
        return controller.gain_names
    if isinstance(tuned, str):
        tuned = tuple(t for t in tuned.replace(" ", ",").split(",") if t)
    try:
        tuned = tuple(tuned)
    except TypeError:
        raise TypeError(f"tuned must be a sequence of parameter names, got {tuned!r}") from None
    valid = controller.gain_names + tuple(_kin.TUNABLE)
    for name in tuned:
        if not isinstance(name, str) or name not in valid:
            raise ValueError(f"unknown tuned parameter {name!r} for controller "
                             f"{controller.name!r}; valid: {', '.join(valid)}")
    if not tuned:
        raise ValueError("tuned must name at least one parameter")
    if len(set(tuned)) != len(tuned):
        raise ValueError(f"tuned repeats a name: {list(tuned)}")
    return tuned


_DOMAIN_WORDS = {"positive": "> 0", "nonnegative": ">= 0", "real": "real"}


def _gain(name: str, controller: Controller):
    """The controller's Gain called ``name`` (None for a kinematic constant)."""
    return next((g for g in controller.gains if g.name == name), None)


def _default_bounds(name: str, controller: Controller) -> tuple[float, float]:
    for g in controller.gains:
        if g.name == name:
            return float(g.lower), float(g.upper)
    lo, hi, _ = _kin.TUNABLE[name]
    return lo, hi


def _check_bounds(bounds, tuned: tuple, controller: Controller) -> tuple[tuple, tuple]:
    """None | {name: (lo, hi)} overrides | (lower (D,), upper (D,)) -> (lower, upper)."""
    lower = [_default_bounds(n, controller)[0] for n in tuned]
    upper = [_default_bounds(n, controller)[1] for n in tuned]
    if bounds is None:
        pass
    elif isinstance(bounds, Mapping):
        for name, pair in bounds.items():
            if name not in tuned:
                raise ValueError(f"bounds given for {name!r}, which is not tuned "
                                 f"(tuned: {', '.join(tuned)})")
            try:
                lo, hi = (float(v) for v in pair)
            except (TypeError, ValueError):
                raise ValueError(f"bounds of {name} must be a pair (lower, upper), "
                                 f"got {pair!r}") from None
            i = tuned.index(name)
            lower[i], upper[i] = lo, hi
    else:
        try:
            lo_seq, hi_seq = bounds
            lo_arr, hi_arr = np.asarray(lo_seq, dtype=float), np.asarray(hi_seq, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"bounds must be a pair (lower, upper) of {len(tuned)} values "
                             f"({', '.join(tuned)}) or a dict {{name: (lower, upper)}}") from None
        if lo_arr.shape != (len(tuned),) or hi_arr.shape != (len(tuned),):
            raise ValueError(f"bounds must be two arrays of shape ({len(tuned)},) for "
                             f"({', '.join(tuned)}), got {lo_arr.shape} and {hi_arr.shape}")
        lower, upper = lo_arr.tolist(), hi_arr.tolist()
    for name, lo, hi in zip(tuned, lower, upper):
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise ValueError(f"bounds of {name} must be finite, got ({lo}, {hi})")
        if not lo < hi:
            raise ValueError(f"bounds of {name} need lower < upper, got ({lo}, {hi})")
        if name in _kin.TUNABLE and lo <= 0:
            raise ValueError(f"bounds of {name} must be > 0 (the kinematic law divides by "
                             f"it or needs a positive gain), got ({lo}, {hi})")
        gain = _gain(name, controller)
        if gain is not None and not gain.accepts(lo):
            raise ValueError(f"bounds of {name} must be {_DOMAIN_WORDS[gain.domain]} (the "
                             f"{controller.name} law needs it), got ({lo}, {hi})")
    return tuple(float(v) for v in lower), tuple(float(v) for v in upper)


def _check_gains(gains, controller: Controller, base: tuple | None) -> tuple:
    values = list(base) if base is not None else [g.value for g in controller.gains]
    if gains is None:
        return tuple(values)
    if not isinstance(gains, Mapping):
        raise TypeError(f"gains must be a dict {{gain name: value}} of the values used where a "
                        f"gain is not tuned, got {gains!r}")
    names = controller.gain_names
    for name, value in gains.items():
        if name not in names:
            raise ValueError(f"unknown gain {name!r} of controller {controller.name!r}; "
                             f"its gains: {', '.join(names)}")
        values[names.index(name)] = check_real(f"gain {name}", value)
        gain = controller.gains[names.index(name)]
        if not gain.accepts(values[names.index(name)]):
            raise ValueError(f"gain {name} of controller {controller.name!r} must be "
                             f"{_DOMAIN_WORDS[gain.domain]}, got {value!r}")
    return tuple(float(v) for v in values)


def _check_controller_params(controller: Controller, given, literal_k2_sign, base):
    defaults = controller.default_params
    params = base if base is not None and type(base) is type(defaults) else defaults
    if given:
        if not isinstance(given, Mapping):
            if type(given) is type(defaults):
                params = given
            else:
                raise TypeError(f"controller_params must be a dict, got {given!r}")
        else:
            fields = getattr(defaults, "_fields", ())
            unknown = sorted(set(given) - set(fields))
            if unknown:
                raise ValueError(f"controller {controller.name!r} has no constant(s) "
                                 f"{', '.join(unknown)}; its constants: "
                                 f"{', '.join(fields) or 'none'}")
            params = params._replace(**given)
    if literal_k2_sign is not None:
        if not isinstance(literal_k2_sign, (bool, np.bool_)):
            raise TypeError(f"literal_k2_sign must be a bool, got {literal_k2_sign!r}")
        if "k2_sign" not in getattr(defaults, "_fields", ()):
            if literal_k2_sign:
                raise ValueError(f"literal_k2_sign applies to the stsm controller, not "
                                 f"{controller.name!r}")
        else:
            params = params._replace(k2_sign=-1.0 if literal_k2_sign else 1.0)
    if params:
        for name, v in params._asdict().items():
            check_real(f"controller constant {name}", v)
        params = type(params)(*(float(v) for v in params))
    return params


def _finite_floats(value, size: int) -> tuple | None:
    """``value`` as a tuple of ``size`` finite floats, or None when it is not one."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return None
    if arr.shape != (size,) or not np.all(np.isfinite(arr)):
        return None
    return tuple(float(v) for v in arr)


def _check_noise(noise) -> tuple | None:
    if noise is None:
        return None
    sigma = _finite_floats(noise, 2)
    if sigma is None or min(sigma) < 0:
        raise ValueError(
            f"noise must be None or (sigma_u, sigma_omega), two finite values >= 0, got {noise!r}"
        )
    return sigma


def _check_start(start) -> tuple | None:
    if start is None:
        return None
    pose = _finite_floats(start, 3)
    if pose is None:
        raise ValueError(f"start must be a finite (x, y, psi) triple, got {start!r}")
    return pose


def _check_mismatch(mismatch, params_type, base):
    """None | {parameter: factor} -> the plant's factors (params_type of floats, 1 = nominal)."""
    if mismatch is None:
        return base if base is not None else params_type(*(1.0 for _ in params_type._fields))
    if isinstance(mismatch, params_type):
        mismatch = mismatch._asdict()
    if not isinstance(mismatch, Mapping):
        raise TypeError(f"mismatch must be a dict {{plant parameter: factor}}, got {mismatch!r}")
    fields = params_type._fields
    unknown = sorted(set(mismatch) - set(fields))
    if unknown:
        raise ValueError(f"mismatch names unknown plant parameter(s) {', '.join(unknown)}; "
                         f"valid: {', '.join(fields)}")
    factors = {name: 1.0 for name in fields}
    for name, value in mismatch.items():
        factors[name] = check_real(f"mismatch factor of {name}", value, positive=True)
    return params_type(**factors)


def make_task(task=None, **options) -> Task:
    """Build and validate a :class:`Task` (the one validator; nothing compiles).

    Args:
      task: None (defaults), a Task to modify, or a config dict (:func:`from_config`).
      plant: the plant value (default :data:`~ieho_jax.physics.robot.ROBOT`).
      controller: a registered name ("stsm", the default) or a Controller.
      scenario: a registered name ("scenario1", the default) or a Scenario.
      objective: a registered name ("paper", the default) or an Objective; the robust
        objective's settings ``ensemble, risk, cvar_alpha, ranges, heldout`` may be given here
        too (they configure the objective).
      tuned: names of the tuned parameters (default: the controller's gains);
        docs/model.md#tuned_parameters allows k_x, k_y, l_x, l_y besides.
      bounds: None (defaults), {name: (lower, upper)} overrides, or (lower (D,), upper (D,)).
      gains: {gain name: value} used where a controller gain is not tuned.
      controller_params: {name: value} of the controller's constants (stsm: k2_sign);
        ``literal_k2_sign=True`` is the printed −k2 of eq. 22 (stsm).
      dt, T, eval_dt: tuning step, horizon and reporting step, s (5e-3, 63, 1e-3).
      robot: None (preset "dhaouadi"), a preset name, a RobotParams or a dict of overrides.
      kinematic: None, a KinematicParams or a dict of overrides (a, k_x, k_y, l_x, l_y).
      disturbance: True (the pulses of docs/model.md#disturbance), False (none), a
        DisturbanceParams or a dict.
      tau_max, noise, rho: torque limit N·m, (σ_u m/s, σ_ω rad/s), effort weight; None takes
        the objective's value (paper: none, none, 0; realistic: 20, (0.01, 0.02), 1e-3).
      start: (x, y, ψ) replacing the scenario's start pose; None: the scenario's own.
      penalty: finite fitness of a diverged rollout (1e6).
      smooth_eps: width of the smooth surrogate used by gradient tuning (1e-2).
      mismatch: {plant parameter: factor}: the plant's true parameters are the nominal ones
        (``robot``) times these factors, while the controller keeps the nominal g1, g2
        (docs/model.md#model_uncertainty; e.g. ``{"m_c": 1.2}`` is a 20 % payload the controller
        does not know).

    Every option given as None is taken as not given (the base task's value, else the
    default); only ``start=None`` is a value (the scenario's own start pose).

    Returns:
      Task. Raises ValueError / TypeError with a one-line message for bad input.
    """
    unknown = sorted(set(options) - set(OPTION_NAMES))
    if unknown:
        raise TypeError(f"unknown task option(s) {', '.join(unknown)}; valid: "
                        f"{', '.join(OPTION_NAMES)}")
    if isinstance(task, Mapping):
        task = from_config(task)
    if task is not None and not isinstance(task, Task):
        raise TypeError(f"task must be a Task, a task config dict or None, got {task!r}")
    base = task

    def pick(name, default):
        if name in options and options[name] is not None:
            return options[name]
        return getattr(base, name) if base is not None else default

    plant = pick("plant", ROBOT)
    if not isinstance(plant, Plant):
        raise TypeError(f"plant must be a Plant value, got {plant!r}")
    controller = get_controller(pick("controller", "stsm"))
    same_controller = base is not None and controller is base.controller
    scenario = get_scenario(pick("scenario", "scenario1"))
    robust = {k: options.get(k) for k in ROBUST_SETTINGS}
    objective = get_objective(pick("objective", "paper"), **robust)

    # What is tuned, and its bounds (a new controller starts from its own gains).
    tuned_given = options.get("tuned")
    if tuned_given is None and same_controller:
        tuned = base.tuned
    else:
        tuned = _check_tuned(tuned_given, controller)
    bounds = options.get("bounds")
    if bounds is None and same_controller and tuned == base.tuned:
        lower, upper = base.lower, base.upper
    else:
        lower, upper = _check_bounds(bounds, tuned, controller)
    gains = _check_gains(options.get("gains"), controller, base.gains if same_controller else None)
    controller_params = _check_controller_params(
        controller, options.get("controller_params"), options.get("literal_k2_sign"),
        base.controller_params if same_controller else None)

    # Simulation settings.
    T = check_real("T", pick("T", DEFAULT_T), positive=True, unit="s")
    dt = check_real("dt", pick("dt", DEFAULT_DT), positive=True, unit="s")
    eval_dt = check_real("eval_dt", pick("eval_dt", EVAL_DT), positive=True, unit="s")
    num_steps_for(T, dt)
    num_steps_for(T, eval_dt, "eval_dt")
    limits.check_step_size(T, dt, float_dtype())
    limits.check_step_size(T, eval_dt, float_dtype(), "eval_dt")
    robot = plant.resolve(pick("robot", None))
    kinematic = resolve_kinematic(pick("kinematic", None))
    disturbance = resolve_disturbance(pick("disturbance", True))

    explicit = set(base.explicit) if base is not None else set()
    resolved = {}
    for name in OBJECTIVE_DEFAULTS:
        if options.get(name) is not None:
            explicit.add(name)
            resolved[name] = options[name]
        elif base is not None and name in base.explicit:
            resolved[name] = getattr(base, name)
        else:
            resolved[name] = objective.options.get(name)
    tau_max = resolved["tau_max"]
    if tau_max is not None:
        tau_max = check_real("tau_max", tau_max, positive=True, unit="N m")
    noise = _check_noise(resolved["noise"])
    rho = check_real("rho (effort weight)", 0.0 if resolved["rho"] is None else resolved["rho"],
                     minimum=0.0)
    if "start" in options:
        start = _check_start(options["start"])
    else:
        start = base.start if base is not None and base.scenario is scenario else None
    penalty = check_real("penalty", pick("penalty", DEFAULT_PENALTY), positive=True)
    smooth_eps = check_real("smooth_eps", pick("smooth_eps", DEFAULT_SMOOTH_EPS), positive=True)
    mismatch = _check_mismatch(options.get("mismatch"), type(robot),
                               base.mismatch if base is not None else None)
    return Task(
        plant=plant, controller=controller, scenario=scenario, objective=objective,
        tuned=tuned, lower=lower, upper=upper, gains=gains, controller_params=controller_params,
        dt=dt, T=T, eval_dt=eval_dt, robot=robot, kinematic=kinematic,
        disturbance=disturbance, tau_max=tau_max, noise=noise, rho=rho, start=start,
        penalty=penalty, smooth_eps=smooth_eps, mismatch=mismatch,
        explicit=frozenset(explicit),
    )


# ----------------------------------------------------------------------------------------
# JSON

# The flat rollout options of configs written before tasks existed (format 0).
LEGACY_KEYS = ("scenario", "objective", "dt", "eval_dt", "bounds", "T", "robot", "kinematic",
               "disturbance", "tau_max", "literal_k2_sign", "start", "penalty", "noise", "rho",
               "ensemble", "risk", "cvar_alpha", "ranges", "heldout")


def legacy_options(config: Mapping) -> dict:
    """make_task options from a flat config of the earlier format (no "format" key)."""
    out = {k: config[k] for k in LEGACY_KEYS if k in config}
    if "tuning_scenario" in config:  # compare configs
        out["scenario"] = config["tuning_scenario"]
    if out.get("objective") == "robust":  # written before model uncertainty existed
        out["uncertainty"] = False
    return out


def from_config(config: Mapping) -> Task:
    """Rebuild a task from :meth:`Task.to_config` output (or an earlier flat config).

    Controllers, scenarios and objectives are looked up by name: a user-defined one must be
    registered (``register_controller`` ...) before its config can be read back.
    """
    if not isinstance(config, Mapping):
        raise TypeError(f"a task config must be a dict, got {type(config).__name__}")
    if config.get("format") is None:
        return make_task(**legacy_options(config))
    if config["format"] != FORMAT:
        raise ValueError(f"unknown task config format {config['format']!r} (this version "
                         f"reads {FORMAT!r})")
    if config.get("plant", ROBOT.name) != ROBOT.name:
        raise ValueError(f"unknown plant {config['plant']!r}; this version has {ROBOT.name!r}")
    obj = dict(config.get("objective") or {"name": "paper"})
    name = obj.pop("name", "paper")
    if name == "robust":  # "uncertainty" is written only when on (absent in 0.2.0 configs)
        obj.setdefault("uncertainty", False)
    options = {k: config[k] for k in SETTINGS if k in config}
    return make_task(
        controller=config.get("controller", "stsm"),
        scenario=config.get("scenario", "scenario1"),
        objective=name, tuned=config.get("tuned"), bounds=config.get("bounds"),
        gains=config.get("gains"), controller_params=config.get("controller_params") or None,
        **{k: v for k, v in obj.items() if k in ROBUST_SETTINGS},
        **options,
    )


def check_values(values, task: Task) -> np.ndarray:
    """Decision values shaped (D,) or (P, D), finite; returned as a float NumPy array."""
    try:
        arr = np.asarray(values)
    except Exception as exc:  # noqa: BLE001 - any non-array-like input
        raise TypeError(f"gains must be array-like, got {type(values).__name__}: {exc}") from None
    if arr.dtype == object or not (np.issubdtype(arr.dtype, np.floating)
                                   or np.issubdtype(arr.dtype, np.integer)):
        raise TypeError(f"gains must be real numbers, got dtype {arr.dtype}")
    arr = arr.astype(float)
    d = task.num_dims
    if arr.ndim not in (1, 2) or arr.shape[-1] != d or (arr.ndim == 2 and arr.shape[0] < 1):
        raise ValueError(f"gains must be shaped ({d},) or (P, {d}) as "
                         f"({', '.join(task.tuned)}), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError("gains must be finite (found NaN or inf)")
    f = np.dtype(float_dtype())
    with np.errstate(over="ignore"):
        overflow = ~np.isfinite(arr.astype(f))
    if np.any(overflow):
        raise ValueError(f"gains must be finite in {f.name} (largest {np.finfo(f).max:.3g}), "
                         f"got {float(arr[overflow].flat[0]):g}")
    cols = arr.reshape(-1, d)
    for i, name in enumerate(task.tuned):
        gain = _gain(name, task.controller)
        bad = (cols[:, i] <= 0) if gain is None else ~np.vectorize(gain.accepts)(cols[:, i])
        if np.any(bad):
            need = "> 0" if gain is None else _DOMAIN_WORDS[gain.domain]
            raise ValueError(f"{name} must be {need} for the {task.controller.name} task, got "
                             f"{cols[np.argmax(bad), i]!r}")
    return arr


def task_options(kwargs: dict) -> tuple[dict, dict]:
    """Split keyword arguments into (make_task options, the rest)."""
    opts = {k: v for k, v in kwargs.items() if k in OPTION_NAMES}
    rest = {k: v for k, v in kwargs.items() if k not in OPTION_NAMES}
    return opts, rest

