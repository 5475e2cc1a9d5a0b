"""Matched acceleration-level disturbance pulses (docs/model.md#disturbance)."""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from ieho_jax.util.checks import check_finite_fields, merge_params


class DisturbanceParams(NamedTuple):
    """Two rectangular pulses, d_u on the linear and d_ω on the angular acceleration."""

    u_amp: float = 3.5  # m/s^2
    u_start: float = 20.0  # s
    u_end: float = 22.0  # s
    w_amp: float = 7.0  # rad/s^2
    w_start: float = 40.0  # s
    w_end: float = 42.0  # s


#: Both pulse amplitudes zero: no disturbance (``disturbance=False``).
NO_DISTURBANCE = DisturbanceParams(u_amp=0.0, w_amp=0.0)


def _window(t, start, end, dt):
    # `start <= t < end` on the time grid, made immune to the rounding of n * dt by testing
    # against the half-step points (identical in exact arithmetic for grid times).
    half = 0.5 * dt
    return (t >= start - half) & (t < end - half)


def pulses(t, dist: DisturbanceParams, dt):
    """d_u(t), d_ω(t) for time(s) t on the grid n * dt."""
    d_u = jnp.where(_window(t, dist.u_start, dist.u_end, dt), dist.u_amp, 0.0)
    d_w = jnp.where(_window(t, dist.w_start, dist.w_end, dt), dist.w_amp, 0.0)
    return d_u, d_w


def resolve_disturbance(disturbance) -> DisturbanceParams:
    """True (docs/model.md#disturbance) | False (none) | DisturbanceParams | dict -> params."""
    if disturbance is True:
        return DisturbanceParams()
    if disturbance is False:
        return NO_DISTURBANCE
    params = merge_params("disturbance", DisturbanceParams, disturbance, DisturbanceParams())
    check_finite_fields("disturbance", params)
    if params.u_end < params.u_start or params.w_end < params.w_start:
        raise ValueError(f"disturbance windows must have start <= end, got {params}")
    return DisturbanceParams(*(float(v) for v in params))
