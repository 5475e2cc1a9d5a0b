"""Robot parameters and the plant of MODEL.md §2-§3 (pure functions)."""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp


class RobotParams(NamedTuple):
    """Physical constants of the differential-drive robot (MODEL.md §2), SI units."""

    m_c: float = 16.0  # kg, platform mass
    m_w: float = 0.25  # kg, mass of each wheel
    I_c: float = 0.0537  # kg m^2, platform inertia
    I_w: float = 0.0011  # kg m^2, wheel about its axle
    I_m: float = 0.0023  # kg m^2, wheel about a diameter
    d_c: float = 0.05  # m, centre-of-mass offset from the axle midpoint
    L: float = 0.24  # m, half track (d = 2 L)
    b: float = 0.095  # m, wheel radius


PRESETS: dict[str, RobotParams] = {"dhaouadi": RobotParams()}


class DerivedRobot(NamedTuple):
    """Constants derived from RobotParams that the plant and the STSM law use."""

    M11: jnp.ndarray  # kg, translational inertia
    M22: jnp.ndarray  # kg m^2, rotational inertia
    g1: jnp.ndarray  # 1 / (b M11)
    g2: jnp.ndarray  # (d/2) / (b M22)
    m_c_d_c: jnp.ndarray  # kg m, Coriolis coefficient m_c d_c
    inv_b: jnp.ndarray  # 1/m
    half_d_over_b: jnp.ndarray  # d / (2 b)


def derive(p: RobotParams) -> DerivedRobot:
    """MODEL.md §2: m, I, M11, M22, g1, g2 from the physical constants."""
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
    )


def plant_derivatives(state, tau_r, tau_l, d_u, d_w, a, dr: DerivedRobot):
    """Eqs. 8, 10, 11 (corrected, MODEL.md §3): time derivatives of (x, y, psi, u, omega).

    state: (x, y, psi, u, omega) arrays of one shape; tau_r, tau_l: wheel torques, N m;
    d_u, d_w: matched acceleration disturbances, m/s^2 and rad/s^2; a: look-ahead distance, m.
    """
    x, y, psi, u, w = state
    del x, y
    c, s = jnp.cos(psi), jnp.sin(psi)
    x_dot = u * c - a * w * s
    y_dot = u * s + a * w * c
    psi_dot = w
    u_dot = ((tau_r + tau_l) * dr.inv_b + dr.m_c_d_c * w * w) / dr.M11 + d_u
    w_dot = (dr.half_d_over_b * (tau_r - tau_l) - dr.m_c_d_c * w * u) / dr.M22 + d_w
    return x_dot, y_dot, psi_dot, u_dot, w_dot
