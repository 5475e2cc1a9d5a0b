"""Kinematic law (eq. 9, MODEL.md §4) and the super-twisting SMC law (eqs. 12-22, §5)."""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp


class KinematicParams(NamedTuple):
    """Martins et al. (2008) kinematic controller constants (MODEL.md §4)."""

    a: float = 0.15  # m, point of interest ahead of the axle midpoint
    k_x: float = 0.6  # 1/s
    k_y: float = 0.6  # 1/s
    l_x: float = 0.6  # m/s, saturation
    l_y: float = 0.6  # m/s, saturation


class STSMState(NamedTuple):
    """Integral states of the STSM law; each has the shape of the population."""

    int_e_v: jnp.ndarray  # ∫ e_v dt, m
    int_e_w: jnp.ndarray  # ∫ e_ω dt, rad
    int_sign_s1: jnp.ndarray  # ∫ sign(S1) dt, s
    int_sign_s2: jnp.ndarray  # ∫ sign(S2) dt, s


def kinematic_law(x_err, y_err, x_d_dot, y_d_dot, cos_psi, sin_psi, kp: KinematicParams):
    """Eq. 9 (2x2 form): velocity references (u_ref m/s, ω_ref rad/s) from position errors."""
    v_x = x_d_dot + kp.l_x * jnp.tanh(kp.k_x * x_err / kp.l_x)
    v_y = y_d_dot + kp.l_y * jnp.tanh(kp.k_y * y_err / kp.l_y)
    u_ref = cos_psi * v_x + sin_psi * v_y
    w_ref = (cos_psi * v_y - sin_psi * v_x) / kp.a
    return u_ref, w_ref


def super_twist(surface):
    """The super-twisting term √|S| sign(S) of eq. 15."""
    return jnp.sqrt(jnp.abs(surface)) * jnp.sign(surface)


def stsm_law(e_v, e_w, u_ref_dot, w_ref_dot, ctrl: STSMState, k1, lam, k2, g1, g2):
    """Eqs. 12 and 22 (+k2 as derived; pass -k2 for the printed sign).

    Returns (U1, U2, S1, S2): U1 = τR + τL, U2 = τR − τL in N m, and the sliding surfaces.
    """
    s1 = e_v + k1 * ctrl.int_e_v  # eq. 12
    s2 = e_w + k1 * ctrl.int_e_w
    u1 = (u_ref_dot + k1 * e_v + lam * super_twist(s1) + k2 * ctrl.int_sign_s1) / g1  # eq. 22
    u2 = (w_ref_dot + k1 * e_w + lam * super_twist(s2) + k2 * ctrl.int_sign_s2) / g2
    return u1, u2, s1, s2


def wheel_torques(u1, u2):
    """Eq. 11 inverted: (τR, τL) from U1 = τR + τL and U2 = τR − τL."""
    return 0.5 * (u1 + u2), 0.5 * (u1 - u2)
