"""The kinematic outer loop (eq. 9, docs/model.md#kinematic_law, Martins et al. 2008, 2×2 form)."""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from ieho_jax.util.checks import check_finite_fields, merge_params


class KinematicParams(NamedTuple):
    """Kinematic controller constants (docs/model.md#kinematic_law)."""

    a: float = 0.15  # m, point of interest ahead of the axle midpoint
    k_x: float = 0.6  # 1/s
    k_y: float = 0.6  # 1/s
    l_x: float = 0.6  # m/s, saturation
    l_y: float = 0.6  # m/s, saturation


# docs/model.md#tuned_parameters: the kinematic constants a user may tune, with their default bounds
# and units (``a`` is geometry, not a gain).
TUNABLE = {
    "k_x": (0.05, 5.0, "1/s"),
    "k_y": (0.05, 5.0, "1/s"),
    "l_x": (0.05, 2.0, "m/s"),
    "l_y": (0.05, 2.0, "m/s"),
}


def velocity_references(x_err, y_err, x_d_dot, y_d_dot, kp: KinematicParams):
    """Eq. 9, first half: the saturated world-frame velocity commands (v_x, v_y), m/s."""
    v_x = x_d_dot + kp.l_x * jnp.tanh((kp.k_x / kp.l_x) * x_err)
    v_y = y_d_dot + kp.l_y * jnp.tanh((kp.k_y / kp.l_y) * y_err)
    return v_x, v_y


def body_references(v_x, v_y, cos_psi, sin_psi, a):
    """Eq. 9, second half: (u_ref m/s, ω_ref rad/s) of the point h from (v_x, v_y)."""
    u_ref = cos_psi * v_x + sin_psi * v_y
    w_ref = (cos_psi * v_y - sin_psi * v_x) * (1.0 / a)
    return u_ref, w_ref


def resolve_kinematic(kinematic) -> KinematicParams:
    """None | KinematicParams | dict of overrides -> validated KinematicParams (all > 0)."""
    params = merge_params("kinematic", KinematicParams, kinematic, KinematicParams())
    check_finite_fields("kinematic", params)
    for name in params._fields:
        if float(getattr(params, name)) <= 0:
            raise ValueError(
                f"kinematic parameter {name} must be > 0, got {getattr(params, name)!r}"
            )
    return KinematicParams(*(float(v) for v in params))
