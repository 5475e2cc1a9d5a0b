"""The plant: the differential-drive robot of docs/model.md#plant (pure functions and values).

A :class:`Plant` is a value: its state names, its parameters (a NamedTuple of numbers, traced
in the rollout), ``derive`` (the constants the dynamics and a controller use, computed once
per rollout) and ``derivatives`` (the right-hand side). :data:`ROBOT` is the paper's robot.

The rollout's outer loop (the kinematic law, docs/model.md#kinematic_law) reads the state as ``(x,
y, psi, u, omega)``; a plant for it keeps that layout.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax.numpy as jnp

from ieho_jax.util.checks import check_finite_fields, merge_params


class RobotParams(NamedTuple):
    """Physical constants of the differential-drive robot, SI units.

    See docs/model.md#robot_parameters.
    """

    m_c: float = 16.0  # kg, platform mass
    m_w: float = 0.25  # kg, mass of each wheel
    I_c: float = 0.0537  # kg m^2, platform inertia
    I_w: float = 0.0011  # kg m^2, wheel about its axle
    I_m: float = 0.0023  # kg m^2, wheel about a diameter
    d_c: float = 0.05  # m, centre-of-mass offset from the axle midpoint
    L: float = 0.24  # m, half track (d = 2 L)
    b: float = 0.095  # m, wheel radius


#: Robot parameter presets by name; ``"dhaouadi"`` is the default (docs/model.md#robot_parameters).
PRESETS: dict[str, RobotParams] = {"dhaouadi": RobotParams()}


class DerivedRobot(NamedTuple):
    """Constants derived from RobotParams that the plant and the controllers use."""

    M11: jnp.ndarray  # kg, translational inertia
    M22: jnp.ndarray  # kg m^2, rotational inertia
    g1: jnp.ndarray  # 1 / (b M11), input gain of the u channel
    g2: jnp.ndarray  # (d/2) / (b M22), input gain of the ω channel
    m_c_d_c: jnp.ndarray  # kg m, Coriolis coefficient m_c d_c
    inv_b: jnp.ndarray  # 1/m
    half_d_over_b: jnp.ndarray  # d / (2 b)
    inv_M11: jnp.ndarray  # 1 / M11 (scalar reciprocals: a vector division is slow on CPU)
    inv_M22: jnp.ndarray  # 1 / M22


def derive(p: RobotParams) -> DerivedRobot:
    """docs/model.md#robot_parameters: m, I, M11, M22, g1, g2 from the physical constants."""
    d = 2.0 * p.L
    m = p.m_c + 2.0 * p.m_w
    inertia = p.I_c + p.m_c * p.d_c**2 + 2.0 * p.m_w * p.L**2 + 2.0 * p.I_m
    M11 = m + 2.0 * p.I_w / p.b**2
    M22 = inertia + p.I_w * d**2 / (2.0 * p.b**2)
    g1 = 1.0 / (p.b * M11)
    g2 = (d / 2.0) / (p.b * M22)
    return DerivedRobot(
        M11=M11,
        M22=M22,
        g1=g1,
        g2=g2,
        m_c_d_c=p.m_c * p.d_c,
        inv_b=1.0 / p.b,
        half_d_over_b=d / (2.0 * p.b),
        inv_M11=1.0 / M11,
        inv_M22=1.0 / M22,
    )


def plant_derivatives(state, tau_r, tau_l, d_u, d_w, a, cos_psi, sin_psi, dr: DerivedRobot):
    """Eqs. 8, 10, 11 (corrected, docs/model.md#plant): time derivatives of (x, y, psi, u, omega).

    state: (x, y, psi, u, omega), arrays of one shape (the population); tau_r, tau_l: wheel
    torques, N m; d_u, d_w: matched acceleration disturbances, m/s^2 and rad/s^2; a:
    look-ahead distance, m; cos_psi, sin_psi: cos ψ and sin ψ (computed once per step by the
    caller, which shares them with the kinematic law).
    """
    _, _, _, u, w = state
    x_dot = u * cos_psi - a * w * sin_psi
    y_dot = u * sin_psi + a * w * cos_psi
    psi_dot = w
    u_dot = ((tau_r + tau_l) * dr.inv_b + dr.m_c_d_c * w * w) * dr.inv_M11 + d_u
    w_dot = (dr.half_d_over_b * (tau_r - tau_l) - dr.m_c_d_c * w * u) * dr.inv_M22 + d_w
    return x_dot, y_dot, psi_dot, u_dot, w_dot


def resolve_robot(robot) -> RobotParams:
    """None | preset name | RobotParams | dict of overrides -> validated RobotParams."""
    if isinstance(robot, str):
        if robot not in PRESETS:
            raise ValueError(f"unknown robot preset {robot!r}; choose one of {', '.join(PRESETS)}")
        robot = PRESETS[robot]
    params = merge_params("robot", RobotParams, robot, PRESETS["dhaouadi"])
    check_finite_fields("robot", params)
    for name in ("m_c", "m_w", "b", "L"):
        if float(getattr(params, name)) <= 0:
            raise ValueError(f"robot parameter {name} must be > 0, got {getattr(params, name)!r}")
    for name in ("I_c", "I_w", "I_m"):
        if float(getattr(params, name)) < 0:
            raise ValueError(f"robot parameter {name} must be >= 0, got {getattr(params, name)!r}")
    return RobotParams(*(float(v) for v in params))


class Plant(NamedTuple):
    """A plant as a value: state layout, parameters, derived constants and dynamics."""

    name: str
    state_names: tuple  # (x, y, psi, u, omega) for the kinematic outer loop
    default_params: RobotParams
    resolve: Callable  # user input (None | preset | params | dict) -> validated params
    derive: Callable  # params -> constants with at least g1, g2 (the controllers' nominal gains)
    derivatives: Callable  # (state, tau_r, tau_l, d_u, d_w, a, cos_psi, sin_psi, derived) -> d/dt
    description: str = ""


#: The paper's differential-drive robot as a :class:`Plant` (docs/model.md#plant).
ROBOT = Plant(
    name="differential_drive",
    state_names=("x", "y", "psi", "u", "omega"),
    default_params=PRESETS["dhaouadi"],
    resolve=resolve_robot,
    derive=derive,
    derivatives=plant_derivatives,
    description="differential-drive robot of Dhaouadi & Hatab (2013), point h a ahead of the axle",
)
