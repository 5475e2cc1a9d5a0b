"""The batched closed-loop rollout (MODEL.md §6): one `lax.scan` per run, vmapped populations.

Two public entry points:

* :func:`evaluate` — metrics only (MODEL.md §9) for gains shaped (3,) or (P, 3);
* :func:`simulate` — the time series for plotting.

Performance notes (see benchmarks/RESULTS.md). XLA:CPU turns every loop-carried array and
every fusion of a scan body into a separate kernel launch per time step, and it re-computes
shared transcendentals (cos ψ, sin ψ, tanh) inside every consumer fusion. The step below
therefore (1) carries the state as three stacked arrays (plant, controller, accumulators)
instead of eighteen separate ones and (2) materialises the expensive shared intermediates
once per step with ``lax.optimization_barrier``. The maths is unchanged.
"""

from __future__ import annotations

import math
from functools import partial
from typing import Any, Mapping, NamedTuple

import chex
import jax
import jax.numpy as jnp
import numpy as np

from ieho_jax.controller import KinematicParams, super_twist
from ieho_jax.disturbance import NO_DISTURBANCE, DisturbanceParams, pulses
from ieho_jax.fastmath import sincos
from ieho_jax.robot import PRESETS, DerivedRobot, RobotParams, derive
from ieho_jax.scenarios import get_scenario
from ieho_jax.sharding import pad_population, population_mesh, population_sharding

METRIC_NAMES = (
    "ise_x",
    "ise_y",
    "iae_x",
    "iae_y",
    "fitness",
    "peak_error",
    "effort",
    "max_torque",
    "final_error",
)
PEAK_FROM_S = 15.0  # s; peak distance error is tracked from here on (MODEL.md §9)
DEFAULT_T = 63.0  # s
DEFAULT_DT = 5e-3  # s
DEFAULT_PENALTY = 1e6


@chex.dataclass(frozen=True)
class Metrics:
    """MODEL.md §9 metrics, each shaped () for one gain set or (P,) for a population.

    Behaves as a mapping too: ``m["fitness"]``, ``dict(m)``. Diverged rollouts carry the
    finite ``penalty`` in every float metric and ``diverged=True``.
    """

    ise_x: jax.Array  # m^2 s, ∫ x̃² dt
    ise_y: jax.Array  # m^2 s
    iae_x: jax.Array  # m s, ∫ |x̃| dt
    iae_y: jax.Array  # m s
    fitness: jax.Array  # ISE_x + ISE_y (eq. 28)
    peak_error: jax.Array  # m, max distance error for t >= 15 s
    effort: jax.Array  # N^2 m^2 s, ∫ (τR² + τL²) dt
    max_torque: jax.Array  # N m, max |τ|
    final_error: jax.Array  # m, distance error at T
    diverged: jax.Array  # bool, the state became non-finite

    def to_dict(self) -> dict[str, Any]:
        """Plain Python floats/bools (or lists for populations), for JSON."""
        out = {}
        for name in METRIC_NAMES + ("diverged",):
            value = np.asarray(self[name])
            out[name] = value.tolist()
        return out


@chex.dataclass(frozen=True)
class Trajectory:
    """Time series of one or more rollouts; each field (T_s,) or (T_s, P), T_s samples."""

    t: jax.Array  # s
    x: jax.Array  # m
    y: jax.Array  # m
    psi: jax.Array  # rad
    u: jax.Array  # m/s
    omega: jax.Array  # rad/s
    x_d: jax.Array  # m
    y_d: jax.Array  # m
    tau_r: jax.Array  # N m
    tau_l: jax.Array  # N m
    distance_error: jax.Array  # m
    metrics: Metrics


class RolloutParams(NamedTuple):
    """Every number of a rollout, as traced arrays: new values never recompile."""

    robot: RobotParams
    kinematic: KinematicParams
    disturbance: DisturbanceParams
    dt: jax.Array  # s
    tau_max: jax.Array  # N m; +inf for no limit
    k2_sign: jax.Array  # +1 (derived eq. 22) or -1 (as printed)
    start: jax.Array  # (3,) x, y, psi at rest
    penalty: jax.Array  # fitness of a diverged rollout
    noise_sigma: jax.Array  # (2,) std of the u (m/s) and ω (rad/s) measurement noise; 0: off
    rho: jax.Array  # effort weight: fitness = ISE_x + ISE_y + rho * effort (MODEL.md §10)
    smooth_eps: jax.Array  # width of the smooth surrogate (used only by smooth rollouts)


class _Plant(NamedTuple):
    x: jax.Array
    y: jax.Array
    psi: jax.Array
    u: jax.Array
    w: jax.Array


class _Ctrl(NamedTuple):
    int_e_v: jax.Array
    int_e_w: jax.Array
    int_sign_s1: jax.Array
    int_sign_s2: jax.Array
    prev_u_ref: jax.Array
    prev_w_ref: jax.Array


class _Acc(NamedTuple):
    ise_x: jax.Array
    ise_y: jax.Array
    iae_x: jax.Array
    iae_y: jax.Array
    peak_sq: jax.Array  # squared distance error: one sqrt at the end instead of every step
    effort: jax.Array
    max_tau: jax.Array


def _materialise(*arrays):
    """Compute `arrays` once, in one fused kernel, before their many consumers use them."""
    stacked = jax.lax.optimization_barrier(jnp.stack(arrays))
    return tuple(stacked[i] for i in range(len(arrays)))


def _reference_table(scenario: str, num_steps: int, p: RolloutParams, noise_key, noisy=True):
    """Per-step inputs shared by every candidate: reference, disturbance, peak mask, noise.

    The measurement noise is one sequence per rollout, the same for every candidate of the
    population (common random numbers, MODEL.md §10); sigma = 0 gives exact zeros.
    """
    t = jnp.arange(num_steps, dtype=p.dt.dtype) * p.dt
    x_d, y_d, x_d_dot, y_d_dot = get_scenario(scenario).reference(t)
    d_u, d_w = pulses(t, p.disturbance, p.dt)
    peak_mask = (t >= PEAK_FROM_S - 0.5 * p.dt).astype(t.dtype)
    if not noisy:
        return x_d, y_d, x_d_dot, y_d_dot, d_u, d_w, peak_mask
    # Drawing 2N normals costs as much as a fifth of a P = 400 rollout on a CPU: skip it when
    # the noise is off (a traced test, so switching noise on does not recompile).
    z = jax.lax.cond(
        jnp.any(p.noise_sigma > 0),
        lambda k: jax.random.normal(k, (2, num_steps), t.dtype),
        lambda k: jnp.zeros((2, num_steps), t.dtype),
        noise_key,
    )
    n_u, n_w = z[0] * p.noise_sigma[0], z[1] * p.noise_sigma[1]
    return x_d, y_d, x_d_dot, y_d_dot, d_u, d_w, peak_mask, n_u, n_w


def _initial_carry(gains, scenario, p: RolloutParams, ref0):
    num = gains.shape[0]
    dtype = p.dt.dtype
    full = lambda v: jnp.full((num,), v, dtype)  # noqa: E731
    plant = _Plant(full(p.start[0]), full(p.start[1]), full(p.start[2]), full(0.0), full(0.0))
    # The backward differences of u_ref, ω_ref are 0 at the first step (MODEL.md §5): start
    # the "previous" references at the first step's own references.
    x_d, y_d, x_d_dot, y_d_dot = ref0
    kp = p.kinematic
    c, s = jnp.cos(plant.psi), jnp.sin(plant.psi)
    v_x = x_d_dot + kp.l_x * jnp.tanh(kp.k_x * (x_d - plant.x) / kp.l_x)
    v_y = y_d_dot + kp.l_y * jnp.tanh(kp.k_y * (y_d - plant.y) / kp.l_y)
    u_ref0 = c * v_x + s * v_y
    w_ref0 = (c * v_y - s * v_x) / kp.a
    ctrl = _Ctrl(full(0.0), full(0.0), full(0.0), full(0.0), u_ref0, w_ref0)
    acc = _Acc(*(full(0.0) for _ in _Acc._fields))
    return jnp.stack(plant), jnp.stack(ctrl), jnp.stack(acc)


def _make_step(
    gains, p: RolloutParams, dr: DerivedRobot, record: bool, smooth: bool = False, noisy=True
):
    """One explicit-Euler step in the exact order of MODEL.md §6.

    smooth=True replaces the non-smooth STSM terms by a differentiable surrogate (for
    gradients): sign(S) -> tanh(S / eps) and sqrt(|S|) -> (S^2 + eps^2)^(1/4).
    """
    k1, lam, k2 = gains[:, 0], gains[:, 1], gains[:, 2] * p.k2_sign
    kp = p.kinematic
    dt = p.dt
    # Scalar reciprocals once per rollout: XLA keeps x / c as a (slow) vector division.
    inv_dt = 1.0 / dt
    inv_a = 1.0 / kp.a
    inv_g1, inv_g2 = 1.0 / dr.g1, 1.0 / dr.g2
    inv_m11, inv_m22 = 1.0 / dr.M11, 1.0 / dr.M22
    kx_over_lx, ky_over_ly = kp.k_x / kp.l_x, kp.k_y / kp.l_y

    def step(carry, xs):
        plant, ctrl, acc = _Plant(*carry[0]), _Ctrl(*carry[1]), _Acc(*carry[2])
        if noisy:
            x_d, y_d, x_d_dot, y_d_dot, d_u, d_w, peak_mask, n_u, n_w = xs  # 1. reference at t
            u_meas, w_meas = plant.u + n_u, plant.w + n_w
        else:
            x_d, y_d, x_d_dot, y_d_dot, d_u, d_w, peak_mask = xs
            u_meas, w_meas = plant.u, plant.w
        # 2. errors and their integrals
        x_err = x_d - plant.x
        y_err = y_d - plant.y
        dist_sq = x_err * x_err + y_err * y_err
        # 3. kinematic law (eq. 9); cos ψ, sin ψ and tanh computed once for all consumers
        sin_psi, cos_psi = sincos(plant.psi)
        c, s, v_x, v_y = _materialise(
            cos_psi,
            sin_psi,
            x_d_dot + kp.l_x * jnp.tanh(kx_over_lx * x_err),
            y_d_dot + kp.l_y * jnp.tanh(ky_over_ly * y_err),
        )
        u_ref = c * v_x + s * v_y
        w_ref = (c * v_y - s * v_x) * inv_a
        u_ref_dot = (u_ref - ctrl.prev_u_ref) * inv_dt
        w_ref_dot = (w_ref - ctrl.prev_w_ref) * inv_dt
        # 4. STSM law (eqs. 12, 22) on the measured (optionally noisy) velocities, eq. 11
        # inverted, optional saturation
        e_v = u_ref - u_meas
        e_w = w_ref - w_meas
        s1 = e_v + k1 * ctrl.int_e_v
        s2 = e_w + k1 * ctrl.int_e_w
        if smooth:
            sign = lambda s: jnp.tanh(s / p.smooth_eps)  # noqa: E731
            eps2 = p.smooth_eps * p.smooth_eps
            twist = lambda s: jnp.sqrt(jnp.sqrt(s * s + eps2)) * sign(s)  # noqa: E731
        else:
            sign, twist = jnp.sign, super_twist
        u1 = (u_ref_dot + k1 * e_v + lam * twist(s1) + k2 * ctrl.int_sign_s1) * inv_g1
        u2 = (w_ref_dot + k1 * e_w + lam * twist(s2) + k2 * ctrl.int_sign_s2) * inv_g2
        u1, u2, s1, s2, u_ref, w_ref, e_v, e_w = _materialise(
            u1, u2, s1, s2, u_ref, w_ref, e_v, e_w
        )
        tau_r = jnp.clip(0.5 * (u1 + u2), -p.tau_max, p.tau_max)
        tau_l = jnp.clip(0.5 * (u1 - u2), -p.tau_max, p.tau_max)
        u_ref, w_ref, e_v, e_w, sign_s1, sign_s2, tau_r, tau_l = _materialise(
            u_ref, w_ref, e_v, e_w, sign(s1), sign(s2), tau_r, tau_l
        )
        # 5. plant derivatives (eqs. 8, 10 corrected) with the disturbance at t
        u, w = plant.u, plant.w
        x_dot = u * c - kp.a * w * s
        y_dot = u * s + kp.a * w * c
        u_dot = ((tau_r + tau_l) * dr.inv_b + dr.m_c_d_c * w * w) * inv_m11 + d_u
        w_dot = (dr.half_d_over_b * (tau_r - tau_l) - dr.m_c_d_c * w * u) * inv_m22 + d_w
        # 6. Euler update of the plant and of the controller integrals
        new_plant = _Plant(
            plant.x + x_dot * dt,
            plant.y + y_dot * dt,
            plant.psi + w * dt,
            u + u_dot * dt,
            w + w_dot * dt,
        )
        new_ctrl = _Ctrl(
            ctrl.int_e_v + e_v * dt,
            ctrl.int_e_w + e_w * dt,
            ctrl.int_sign_s1 + sign_s1 * dt,
            ctrl.int_sign_s2 + sign_s2 * dt,
            u_ref,
            w_ref,
        )
        new_acc = _Acc(
            acc.ise_x + x_err * x_err * dt,
            acc.ise_y + y_err * y_err * dt,
            acc.iae_x + jnp.abs(x_err) * dt,
            acc.iae_y + jnp.abs(y_err) * dt,
            jnp.maximum(acc.peak_sq, peak_mask * dist_sq),
            acc.effort + (tau_r * tau_r + tau_l * tau_l) * dt,
            jnp.maximum(acc.max_tau, jnp.maximum(jnp.abs(tau_r), jnp.abs(tau_l))),
        )
        out = (jnp.stack(new_plant), jnp.stack(new_ctrl), jnp.stack(new_acc))
        ys = None
        if record:
            ys = jnp.stack([plant.x, plant.y, plant.psi, u, w, tau_r, tau_l, jnp.sqrt(dist_sq)])
        return out, ys

    return step


def _finalise(carry, gains, scenario, num_steps, p: RolloutParams) -> Metrics:
    plant, acc = _Plant(*carry[0]), _Acc(*carry[2])
    t_end = num_steps * p.dt
    x_d, y_d, _, _ = get_scenario(scenario).reference(t_end)
    final_error = jnp.sqrt((x_d - plant.x) ** 2 + (y_d - plant.y) ** 2)
    values = {
        "ise_x": acc.ise_x,
        "ise_y": acc.ise_y,
        "iae_x": acc.iae_x,
        "iae_y": acc.iae_y,
        "fitness": acc.ise_x + acc.ise_y + p.rho * acc.effort,
        "peak_error": jnp.sqrt(acc.peak_sq),
        "effort": acc.effort,
        "max_torque": acc.max_tau,
        "final_error": final_error,
    }
    finite = jnp.all(jnp.isfinite(carry[0]), axis=0) & jnp.all(jnp.isfinite(carry[1]), axis=0)
    for v in values.values():
        finite &= jnp.isfinite(v)
    diverged = ~finite | (values["fitness"] >= p.penalty)
    clean = {k: jnp.where(diverged, p.penalty, v) for k, v in values.items()}
    return Metrics(**clean, diverged=diverged)


_TRACES = {"evaluate": 0, "simulate": 0}


def trace_count(name: str = "evaluate") -> int:
    """How often the jitted rollout was traced (compiled); for recompilation tests."""
    return _TRACES[name]


def rollout(
    gains,
    p: RolloutParams,
    scenario: str,
    num_steps: int,
    noise_key=None,
    record: bool = False,
    smooth: bool = False,
    noisy: bool = True,
):
    """Pure rollout of a population. gains: (P, 3) (k1, λ, k2). Returns (Metrics, ys | None).

    noise_key: PRNG key of the measurement noise (used only where p.noise_sigma > 0).
    smooth: use the differentiable surrogate of the STSM law (width p.smooth_eps), for
      jax.grad through the whole scan; the exact law otherwise.
    noisy: False compiles the rollout without the measurement-noise path (faster; the
      result equals a noisy rollout with p.noise_sigma = 0 exactly).
    ys (record=True): (N, 8, P) x, y, ψ, u, ω, τR, τL, distance error at the start of each step.
    """
    dr = derive(p.robot)
    if noise_key is None:
        noise_key = jax.random.key(0)
    xs = _reference_table(scenario, num_steps, p, noise_key, noisy)
    ref0 = tuple(a[0] for a in xs[:4])
    carry = _initial_carry(gains, scenario, p, ref0)
    step = _make_step(gains, p, dr, record, smooth, noisy)
    carry, ys = jax.lax.scan(step, carry, xs)
    return _finalise(carry, gains, scenario, num_steps, p), ys


@partial(jax.jit, static_argnames=("scenario", "num_steps", "noisy"))
def _evaluate_jit(gains, p, noise_key, *, scenario, num_steps, noisy=True):
    _TRACES["evaluate"] += 1
    return rollout(gains, p, scenario, num_steps, noise_key, noisy=noisy)[0]


@partial(jax.jit, static_argnames=("scenario", "num_steps", "every", "noisy"))
def _simulate_jit(gains, p, noise_key, *, scenario, num_steps, every, noisy=True):
    _TRACES["simulate"] += 1
    metrics, ys = rollout(gains, p, scenario, num_steps, noise_key, record=True, noisy=noisy)
    ys = ys[::every]
    t = jnp.arange(num_steps, dtype=p.dt.dtype)[::every] * p.dt
    x_d, y_d, _, _ = get_scenario(scenario).reference(t)
    return metrics, ys, t, x_d, y_d


# ----------------------------------------------------------------------------------------
# Input handling: everything is checked here, in Python, before anything compiles.


def _float_dtype():
    return jnp.result_type(float)


def _merge(kind: str, cls, value, defaults):
    if value is None:
        return defaults
    if isinstance(value, cls):
        return value
    if isinstance(value, Mapping):
        unknown = sorted(set(value) - set(cls._fields))
        if unknown:
            raise ValueError(
                f"unknown {kind} parameter(s) {', '.join(unknown)}; valid: {', '.join(cls._fields)}"
            )
        return defaults._replace(**value)
    raise TypeError(f"{kind} must be a {cls.__name__}, a dict of overrides or None, got {value!r}")


def _check_finite(kind: str, params) -> None:
    for name, v in params._asdict().items():
        if not (isinstance(v, (int, float, np.floating, np.integer)) or np.ndim(v) == 0):
            raise TypeError(f"{kind} parameter {name} must be a number, got {v!r}")
        if not math.isfinite(float(v)):
            raise ValueError(f"{kind} parameter {name} must be finite, got {v!r}")


def resolve_robot(robot) -> RobotParams:
    """None | preset name | RobotParams | dict of overrides -> validated RobotParams."""
    if isinstance(robot, str):
        if robot not in PRESETS:
            raise ValueError(f"unknown robot preset {robot!r}; choose one of {', '.join(PRESETS)}")
        robot = PRESETS[robot]
    params = _merge("robot", RobotParams, robot, PRESETS["dhaouadi"])
    _check_finite("robot", params)
    for name in ("m_c", "m_w", "b", "L"):
        if float(getattr(params, name)) <= 0:
            raise ValueError(f"robot parameter {name} must be > 0, got {getattr(params, name)!r}")
    for name in ("I_c", "I_w", "I_m"):
        if float(getattr(params, name)) < 0:
            raise ValueError(f"robot parameter {name} must be >= 0, got {getattr(params, name)!r}")
    return params


def resolve_kinematic(kinematic) -> KinematicParams:
    params = _merge("kinematic", KinematicParams, kinematic, KinematicParams())
    _check_finite("kinematic", params)
    for name in params._fields:
        if float(getattr(params, name)) <= 0:
            raise ValueError(
                f"kinematic parameter {name} must be > 0, got {getattr(params, name)!r}"
            )
    return params


def resolve_disturbance(disturbance) -> DisturbanceParams:
    if disturbance is True:
        return DisturbanceParams()
    if disturbance is False:
        return NO_DISTURBANCE
    params = _merge("disturbance", DisturbanceParams, disturbance, DisturbanceParams())
    _check_finite("disturbance", params)
    if params.u_end < params.u_start or params.w_end < params.w_start:
        raise ValueError(f"disturbance windows must have start <= end, got {params}")
    return params


def check_gains(gains) -> np.ndarray:
    """Check gains are shaped (3,) or (P, 3) and finite; returns them as a NumPy array."""
    arr = np.asarray(gains, dtype=float) if not isinstance(gains, jax.Array) else np.asarray(gains)
    if arr.ndim not in (1, 2) or arr.shape[-1] != 3 or (arr.ndim == 2 and arr.shape[0] < 1):
        raise ValueError(f"gains must be shaped (3,) or (P, 3) as (k1, lam, k2), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError("gains must be finite (found NaN or inf)")
    return arr


def num_steps_for(T: float, dt: float) -> int:
    """N = round(T / dt), after checking 0 < dt <= T."""
    for name, v in (("T", T), ("dt", dt)):
        if not isinstance(v, (int, float, np.floating, np.integer)) or not math.isfinite(v):
            raise ValueError(f"{name} must be a finite number, got {v!r}")
    if dt <= 0:
        raise ValueError(f"dt must be > 0, got {dt!r}")
    if T <= 0:
        raise ValueError(f"T must be > 0, got {T!r}")
    if dt > T:
        raise ValueError(f"dt ({dt!r}) must not exceed the horizon T ({T!r})")
    return int(round(T / dt))


def make_params(
    dt: float = DEFAULT_DT,
    *,
    robot=None,
    kinematic=None,
    disturbance=True,
    tau_max=None,
    literal_k2_sign: bool = False,
    start=None,
    scenario: str = "scenario1",
    penalty: float = DEFAULT_PENALTY,
    noise=None,
    rho: float = 0.0,
    smooth_eps: float = 1e-2,
) -> RolloutParams:
    """Validate the options and pack them as traced arrays (RolloutParams)."""
    sc = get_scenario(scenario)
    robot_p = resolve_robot(robot)
    kin_p = resolve_kinematic(kinematic)
    dist_p = resolve_disturbance(disturbance)
    if tau_max is not None:
        if not math.isfinite(float(tau_max)) or float(tau_max) <= 0:
            raise ValueError(f"tau_max must be a positive finite torque (N m) or None, got {tau_max!r}")
    start_arr = np.asarray(sc.start if start is None else start, dtype=float)
    if start_arr.shape != (3,) or not np.all(np.isfinite(start_arr)):
        raise ValueError(f"start must be a finite (x, y, psi) triple, got {start!r}")
    if not isinstance(literal_k2_sign, (bool, np.bool_)):
        raise TypeError(f"literal_k2_sign must be a bool, got {literal_k2_sign!r}")
    if not math.isfinite(float(penalty)) or float(penalty) <= 0:
        raise ValueError(f"penalty must be a positive finite number, got {penalty!r}")
    sigma = np.zeros(2) if noise is None else np.asarray(noise, dtype=float)
    if sigma.shape != (2,) or not np.all(np.isfinite(sigma)) or np.any(sigma < 0):
        raise ValueError(
            f"noise must be None or (sigma_u, sigma_omega), two finite values >= 0, got {noise!r}"
        )
    if not isinstance(rho, (int, float, np.floating, np.integer)) or not math.isfinite(rho) or rho < 0:
        raise ValueError(f"rho (effort weight) must be a finite number >= 0, got {rho!r}")
    # NumPy arrays of JAX's default float dtype: jit takes them without per-leaf dispatch
    # (building ~30 device scalars one by one costs ~10 ms, as much as a small rollout).
    if not math.isfinite(float(smooth_eps)) or float(smooth_eps) <= 0:
        raise ValueError(f"smooth_eps must be a positive finite number, got {smooth_eps!r}")
    f = np.dtype(_float_dtype())
    as_arr = lambda tree: type(tree)(*(np.asarray(v, f) for v in tree))  # noqa: E731
    return RolloutParams(
        robot=as_arr(robot_p),
        kinematic=as_arr(kin_p),
        disturbance=as_arr(dist_p),
        dt=np.asarray(dt, f),
        tau_max=np.asarray(np.inf if tau_max is None else tau_max, f),
        k2_sign=np.asarray(-1.0 if literal_k2_sign else 1.0, f),
        start=np.asarray(start_arr, f),
        penalty=np.asarray(penalty, f),
        noise_sigma=np.asarray(sigma, f),
        rho=np.asarray(rho, f),
        smooth_eps=np.asarray(smooth_eps, f),
    )


def _is_noisy(p: RolloutParams) -> bool:
    """Static choice of the compiled path: noise on (sigma > 0) or off (no noise code)."""
    return bool(np.any(np.asarray(p.noise_sigma) > 0))


def resolve_key(key, noise):
    """The noise key: required (explicit) when noise is on; a fixed dummy key otherwise."""
    if key is None:
        if noise is not None and np.any(np.asarray(noise, dtype=float) > 0):
            raise ValueError("noise needs an explicit PRNG key: pass key=jax.random.key(seed)")
        return jax.random.key(0)
    if isinstance(key, (int, np.integer)) and not isinstance(key, bool):
        return jax.random.key(int(key))
    if isinstance(key, jax.Array) and jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        if key.shape != ():
            raise ValueError(f"key must be a single PRNG key, got shape {key.shape}")
        return key
    if isinstance(key, jax.Array) and key.shape == (2,) and key.dtype == jnp.uint32:
        return jax.random.wrap_key_data(key)
    raise TypeError(f"key must be a jax.random.key, a raw uint32[2] key or an int seed, got {key!r}")


def _prepare(gains, scenario, dt, T, key, **options):
    """Everything evaluate() and simulate() check before compiling: (gains, N, params, key)."""
    arr = check_gains(gains)
    num_steps = num_steps_for(T, dt)
    p = make_params(dt, scenario=scenario, **options)
    return arr, num_steps, p, resolve_key(key, options.get("noise"))


def evaluate(
    gains,
    scenario: str = "scenario1",
    dt: float = DEFAULT_DT,
    *,
    T: float = DEFAULT_T,
    robot=None,
    kinematic=None,
    disturbance=True,
    tau_max=None,
    literal_k2_sign: bool = False,
    start=None,
    penalty: float = DEFAULT_PENALTY,
    noise=None,
    key=None,
    rho: float = 0.0,
    devices=None,
) -> Metrics:
    """Closed-loop metrics of STSM gain sets on a scenario (MODEL.md §6, §9).

    Args:
      gains: (3,) or (P, 3) array of (k1, λ, k2).
      scenario: "fixed_point", "scenario1" (circle) or "scenario2" (figure-eight).
      dt: Euler step, s (5e-3 for tuning, 1e-3 for reported tables).
      T: horizon, s (63 s); the run has N = round(T / dt) steps.
      robot: None (preset "dhaouadi"), a preset name, a RobotParams or a dict of overrides.
      kinematic: None, a KinematicParams or a dict of overrides (a, k_x, k_y, l_x, l_y).
      disturbance: True (MODEL.md §8 pulses), False (none), a DisturbanceParams or a dict.
      tau_max: wheel-torque limit, N m (None: unlimited).
      literal_k2_sign: use the printed −k2 of eq. 22 instead of the derived +k2.
      start: optional (x, y, ψ) replacing the scenario's start pose (at rest).
      penalty: finite fitness given to a diverged rollout.
      noise: None or (σ_u m/s, σ_ω rad/s): Gaussian noise on the u, ω fed to the controller,
        a new sample every step, one sequence shared by the whole population (MODEL.md §10).
      key: PRNG key (or int seed) of the noise; required when noise is on. Same key, same noise.
      rho: effort weight; fitness = ISE_x + ISE_y + rho * effort (0: the paper's eq. 28).
      devices: where the population runs: None (all local devices, the population split
        over them), an int n (the first n) or a list of devices.

    Returns:
      Metrics, fields shaped () for gains (3,) or (P,) for gains (P, 3); fitness includes
      rho * effort. Compiled once per
      (P, N, scenario); new gains or parameter values reuse the compiled rollout. Only the
      metrics leave the device.
    """
    arr, num_steps, p, noise_key = _prepare(
        gains, scenario, dt, T, key, robot=robot, kinematic=kinematic, disturbance=disturbance,
        tau_max=tau_max, literal_k2_sign=literal_k2_sign, start=start, penalty=penalty,
        noise=noise, rho=rho,
    )
    mesh = population_mesh(devices)
    batch = np.atleast_2d(arr)
    size = batch.shape[0]
    if mesh is None:
        batch = jnp.asarray(batch, _float_dtype())
    else:
        batch = pad_population(batch, mesh.size)
        batch = jax.device_put(batch.astype(_float_dtype()), population_sharding(mesh, 2))
    m = _evaluate_jit(
        batch, p, noise_key, scenario=scenario, num_steps=num_steps, noisy=_is_noisy(p)
    )
    if arr.ndim == 1:
        return jax.tree.map(lambda a: a[0], m)
    if batch.shape[0] != size:
        m = jax.tree.map(lambda a: a[:size], m)
    return m


def simulate(
    gains,
    scenario: str = "scenario1",
    dt: float = DEFAULT_DT,
    *,
    every: int = 1,
    T: float = DEFAULT_T,
    robot=None,
    kinematic=None,
    disturbance=True,
    tau_max=None,
    literal_k2_sign: bool = False,
    start=None,
    penalty: float = DEFAULT_PENALTY,
    noise=None,
    key=None,
    rho: float = 0.0,
) -> Trajectory:
    """Time series of a closed-loop run, for plots; same options as :func:`evaluate`.

    Samples are taken at the start of steps n = 0, every, 2·every, … (state at t_n and the
    torque applied over [t_n, t_n + dt)). Fields are (S,) for gains (3,) and (S, P) for (P, 3).
    """
    if not isinstance(every, (int, np.integer)) or isinstance(every, bool) or every < 1:
        raise ValueError(f"every must be a positive integer, got {every!r}")
    arr, num_steps, p, noise_key = _prepare(
        gains, scenario, dt, T, key, robot=robot, kinematic=kinematic, disturbance=disturbance,
        tau_max=tau_max, literal_k2_sign=literal_k2_sign, start=start, penalty=penalty,
        noise=noise, rho=rho,
    )
    batch = jnp.asarray(np.atleast_2d(arr), _float_dtype())
    metrics, ys, t, x_d, y_d = _simulate_jit(
        batch, p, noise_key, scenario=scenario, num_steps=num_steps, every=int(every),
        noisy=_is_noisy(p),
    )
    if arr.ndim == 1:
        metrics = jax.tree.map(lambda a: a[0], metrics)
        ys = ys[:, :, 0]
    else:
        x_d, y_d = x_d[:, None], y_d[:, None]
        x_d = jnp.broadcast_to(x_d, ys[:, 0].shape)
        y_d = jnp.broadcast_to(y_d, ys[:, 0].shape)
    return Trajectory(
        t=t,
        x=ys[:, 0],
        y=ys[:, 1],
        psi=ys[:, 2],
        u=ys[:, 3],
        omega=ys[:, 4],
        x_d=x_d,
        y_d=y_d,
        tau_r=ys[:, 5],
        tau_l=ys[:, 6],
        distance_error=ys[:, 7],
        metrics=metrics,
    )
