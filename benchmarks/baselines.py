"""Baselines for the throughput benchmark: the same model (docs/model.md#discretisation) without
JAX.

* :func:`numpy_rollout` — vectorised NumPy over the population, Python loop over time, written
  with the same care as the JAX version: reference, disturbance and peak mask tabulated once,
  scalar reciprocals instead of divisions, in-place updates. Float64 (NumPy's native dtype;
  float32 is no faster in NumPy at these sizes).
* :func:`python_rollout` — one candidate at a time in plain Python floats (``math``), the way
  mealpy- or NiaPy-style libraries call a fitness function once per candidate. Plain floats are
  the fastest way to run a single candidate in Python (a size-1 NumPy array is slower).

Both return the fitness ISE_x + ISE_y; the benchmark checks them against ``ieho_jax.evaluate``.
"""

from __future__ import annotations

import math

import numpy as np

from ieho_jax.physics import DisturbanceParams, KinematicParams, RobotParams, derive, get_scenario


def _constants():
    dr = derive(RobotParams())  # plain Python floats in, plain floats out
    kp = KinematicParams()
    return {k: float(v) for k, v in dr._asdict().items()}, kp


_REFERENCES = {  # docs/model.md#scenarios in NumPy float64, so the baselines never call JAX
    "fixed_point": lambda t: (np.full_like(t, 2.0), np.full_like(t, 2.0), 0 * t, 0 * t),
    "scenario1": lambda t: (
        np.cos(0.1 * t), np.sin(0.1 * t), -0.1 * np.sin(0.1 * t), 0.1 * np.cos(0.1 * t)
    ),
    "scenario2": lambda t: (
        1.5 * np.sin(0.1 * t), 0.75 * np.sin(0.2 * t),
        0.15 * np.cos(0.1 * t), 0.15 * np.cos(0.2 * t),
    ),
}


def _tables(scenario: str, dt: float, num_steps: int):
    t = np.arange(num_steps) * dt
    x_d, y_d, x_d_dot, y_d_dot = _REFERENCES[scenario](t)
    dist = DisturbanceParams()
    half = 0.5 * dt
    d_u = np.where((t >= dist.u_start - half) & (t < dist.u_end - half), dist.u_amp, 0.0)
    d_w = np.where((t >= dist.w_start - half) & (t < dist.w_end - half), dist.w_amp, 0.0)
    return x_d, y_d, x_d_dot, y_d_dot, d_u, d_w


def numpy_rollout(gains: np.ndarray, scenario: str = "scenario1", dt: float = 5e-3,
                  T: float = 63.0):
    """Fitness (P,) of gains (P, 3): vectorised over the population."""
    gains = np.atleast_2d(np.asarray(gains, dtype=float))
    num = gains.shape[0]
    k1, lam, k2 = gains[:, 0].copy(), gains[:, 1].copy(), gains[:, 2].copy()
    dr, kp = _constants()
    n_steps = int(round(T / dt))
    x_d, y_d, x_d_dot, y_d_dot, d_u, d_w = _tables(scenario, dt, n_steps)
    start = get_scenario(scenario).start
    x, y, psi = (np.full(num, v) for v in start)
    u, w = np.zeros(num), np.zeros(num)
    ie_v, ie_w, is1, is2 = (np.zeros(num) for _ in range(4))
    ise_x, ise_y = np.zeros(num), np.zeros(num)
    inv_dt, inv_a = 1.0 / dt, 1.0 / kp.a
    inv_g1, inv_g2 = 1.0 / dr["g1"], 1.0 / dr["g2"]
    inv_m11, inv_m22 = 1.0 / dr["M11"], 1.0 / dr["M22"]
    kxl, kyl = kp.k_x / kp.l_x, kp.k_y / kp.l_y
    mcdc, inv_b, hdb = dr["m_c_d_c"], dr["inv_b"], dr["half_d_over_b"]
    prev_u = prev_w = None
    for n in range(n_steps):
        ex = x_d[n] - x
        ey = y_d[n] - y
        ise_x += ex * ex * dt
        ise_y += ey * ey * dt
        c = np.cos(psi)
        s = np.sin(psi)
        vx = x_d_dot[n] + kp.l_x * np.tanh(kxl * ex)
        vy = y_d_dot[n] + kp.l_y * np.tanh(kyl * ey)
        u_ref = c * vx + s * vy
        w_ref = (c * vy - s * vx) * inv_a
        if prev_u is None:
            prev_u, prev_w = u_ref, w_ref
        e_v = u_ref - u
        e_w = w_ref - w
        s1 = e_v + k1 * ie_v
        s2 = e_w + k1 * ie_w
        sg1 = np.sign(s1)
        sg2 = np.sign(s2)
        twist1, twist2 = np.sqrt(np.abs(s1)) * sg1, np.sqrt(np.abs(s2)) * sg2
        u1 = ((u_ref - prev_u) * inv_dt + k1 * e_v + lam * twist1 + k2 * is1) * inv_g1
        u2 = ((w_ref - prev_w) * inv_dt + k1 * e_w + lam * twist2 + k2 * is2) * inv_g2
        # tau_r + tau_l = u1 and tau_r - tau_l = u2 (no torque limit in this benchmark)
        u_dot = (u1 * inv_b + mcdc * w * w) * inv_m11 + d_u[n]
        w_dot = (hdb * u2 - mcdc * w * u) * inv_m22 + d_w[n]
        x += (u * c - kp.a * w * s) * dt
        y += (u * s + kp.a * w * c) * dt
        psi += w * dt
        u += u_dot * dt
        w += w_dot * dt
        ie_v += e_v * dt
        ie_w += e_w * dt
        is1 += sg1 * dt
        is2 += sg2 * dt
        prev_u, prev_w = u_ref, w_ref
    return ise_x + ise_y


def python_rollout(gains, scenario: str = "scenario1", dt: float = 5e-3, T: float = 63.0) -> float:
    """Fitness of one gain set (k1, lam, k2) in plain Python floats."""
    k1, lam, k2 = (float(g) for g in gains)
    dr, kp = _constants()
    n_steps = int(round(T / dt))
    tables = [a.tolist() for a in _tables(scenario, dt, n_steps)]
    x_d, y_d, x_d_dot, y_d_dot, d_u, d_w = tables
    x, y, psi = get_scenario(scenario).start
    u = w = ie_v = ie_w = is1 = is2 = ise_x = ise_y = 0.0
    inv_dt, inv_a = 1.0 / dt, 1.0 / kp.a
    inv_g1, inv_g2 = 1.0 / dr["g1"], 1.0 / dr["g2"]
    inv_m11, inv_m22 = 1.0 / dr["M11"], 1.0 / dr["M22"]
    kxl, kyl = kp.k_x / kp.l_x, kp.k_y / kp.l_y
    mcdc, inv_b, hdb = dr["m_c_d_c"], dr["inv_b"], dr["half_d_over_b"]
    cos, sin, tanh, sqrt, copysign = math.cos, math.sin, math.tanh, math.sqrt, math.copysign
    prev_u = prev_w = None
    for n in range(n_steps):
        ex = x_d[n] - x
        ey = y_d[n] - y
        ise_x += ex * ex * dt
        ise_y += ey * ey * dt
        c = cos(psi)
        s = sin(psi)
        vx = x_d_dot[n] + kp.l_x * tanh(kxl * ex)
        vy = y_d_dot[n] + kp.l_y * tanh(kyl * ey)
        u_ref = c * vx + s * vy
        w_ref = (c * vy - s * vx) * inv_a
        if prev_u is None:
            prev_u, prev_w = u_ref, w_ref
        e_v = u_ref - u
        e_w = w_ref - w
        s1 = e_v + k1 * ie_v
        s2 = e_w + k1 * ie_w
        sg1 = copysign(1.0, s1) if s1 != 0.0 else 0.0
        sg2 = copysign(1.0, s2) if s2 != 0.0 else 0.0
        u1 = ((u_ref - prev_u) * inv_dt + k1 * e_v + lam * sqrt(abs(s1)) * sg1 + k2 * is1) * inv_g1
        u2 = ((w_ref - prev_w) * inv_dt + k1 * e_w + lam * sqrt(abs(s2)) * sg2 + k2 * is2) * inv_g2
        u_dot = (u1 * inv_b + mcdc * w * w) * inv_m11 + d_u[n]
        w_dot = (hdb * u2 - mcdc * w * u) * inv_m22 + d_w[n]
        x += (u * c - kp.a * w * s) * dt
        y += (u * s + kp.a * w * c) * dt
        psi += w * dt
        u += u_dot * dt
        w += w_dot * dt
        ie_v += e_v * dt
        ie_w += e_w * dt
        is1 += sg1 * dt
        is2 += sg2 * dt
        prev_u, prev_w = u_ref, w_ref
    return ise_x + ise_y
