"""Independent float64 NumPy oracle for sampled-data control (docs/model.md, section 18): the
controller runs every Ts = control_dt on measured samples and holds its torques, optionally after
a delay of d whole samples, while the plant is integrated with explicit Euler or classic RK4 at
the finer step dt.

Written from the text of the specification only (not from ieho_jax's rollout or kernel code), so
that agreement between the two is evidence that both implement the contract. Parameters,
scenarios, disturbance settings and the decision-vector split are reused from the earlier
oracles (tests/numpy_model.py, tests/numpy_controllers.py); the time loop and the controller laws
are written here, once, as functions of the controller step Ts.

Conventions (fixed by the lead; with control_dt = dt, integrator "euler" and delay 0 this is
exactly the single-rate loop of ``simulate_numpy`` / ``simulate_controller_numpy``):

  * N = round(T/dt) plant steps, t_n = n*dt; m = round(control_dt/dt) plant steps per control
    sample, K = N/m samples; sample k is taken at plant step n = k*m (t_k = k*m*dt).
  * At sample k the controller measures the true state at t_k; only the velocities are noisy:
    u + sigma_u*z[0, k], omega + sigma_omega*z[1, k] (z of shape (2, K), drawn once per sample;
    the caller passes it, e.g. ``jax.random.normal(key, (2, K))``). Without noise the
    measurement is exact.
  * Kinematic law (section 4) from the reference at t_k; u_ref_dot, omega_ref_dot are backward
    differences over samples divided by Ts, 0 at k = 0.
  * Controller laws (sections 5 and 14) with step Ts: STSM/SMC/PID integrals advance by
    (value)*Ts after the sample; PID's derivative (e - e_prev)/Ts, 0 at k = 0; PID anti-windup:
    with a torque limit, if |tau_r| or |tau_l| computed from the unclipped U1, U2 exceeds it,
    neither integral advances at that sample.
  * tau_r, tau_l are clipped to +-tau_max (when set) before the delay line. The torque applied
    over plant step n is the one computed at sample floor(n/m) - d; 0 while floor(n/m) < d.
  * Metrics at every plant step, from the true state at t_n and the applied torques:
    ISE, IAE += (...)*dt; peak distance error for t_n >= 15 - dt/2 (NaN if no step qualifies);
    effort += (tau_r^2 + tau_l^2)*dt; max_torque = max |applied torque|.
  * The plant advances from t_n to t_n + dt with the applied torques held. Euler uses the
    derivatives and the disturbance at t_n. RK4's four stages use the disturbance at t_n,
    t_n + dt/2, t_n + dt/2, t_n + dt. A pulse [start, end) is active at a grid time t when
    ``start - dt/2 <= t < end - dt/2`` and at a midpoint t_n + dt/2 when
    ``start - dt/4 <= t < end - dt/4`` (the half-step grid, h = dt/2).
  * final_error: distance error at N*dt; fitness = ise_x + ise_y + rho*effort.
  * diverged = any metric or the final state non-finite, or fitness >= penalty; then every float
    metric is replaced by ``penalty``.
"""

from __future__ import annotations

import numpy as np
from numpy_controllers import KINEMATIC_TUNABLE, MISMATCH_KEYS, split_values
from numpy_model import (
    KINEMATIC_DEFAULTS,
    METRIC_NAMES,
    PEAK_FROM,
    disturbance_params,
    reference,
    robot_params,
    scenario_start,
)

CONTROLLERS = ("stsm", "smc", "pid")
INTEGRATORS = ("euler", "rk4")
SERIES = ("t", "x", "y", "psi", "u", "omega", "x_d", "y_d", "tau_r", "tau_l", "distance_error")

__all__ = ["CONTROLLERS", "INTEGRATORS", "SERIES", "KINEMATIC_TUNABLE", "samples_per_control",
           "pulse", "controller_law", "simulate_sampled_numpy"]


def samples_per_control(dt, control_dt, T):
    """(m, N, K): plant steps per control sample, plant steps, control samples; refuses a
    control_dt that is not a whole multiple of dt or a T that is not a multiple of control_dt."""
    dt = float(dt)
    control_dt = dt if control_dt is None else float(control_dt)
    m = int(round(control_dt / dt))
    if m < 1 or abs(m * dt - control_dt) > 1e-9 * control_dt:
        raise ValueError(f"control_dt must be a whole multiple of dt, got {control_dt} / {dt}")
    N = int(round(T / dt))
    if N % m:
        raise ValueError(f"T must be a multiple of control_dt, got N = {N} steps, m = {m}")
    return m, N, N // m


def pulse(t, amp, start, end, h):
    """Rectangular pulse ``amp`` on [start, end) at times t of a grid of spacing h (the
    rounding-immune test start - h/2 <= t < end - h/2)."""
    t = np.asarray(t, dtype=np.float64)
    return np.where((t >= start - 0.5 * h) & (t < end - 0.5 * h), amp, 0.0)


def controller_law(controller, gv, st, e_v, e_w, u_ref_dot, w_ref_dot, Ts, g1, g2, *,
                   first, k2_sign=1.0, Tf=0.0):
    """One sample of a dynamic controller (docs/model.md#controllers).

    ``st`` holds the controller's states (int_ev, int_ew, int_s1, int_s2, ev_prev, ew_prev,
    and PID's filtered derivatives dv, dw: with ``Tf > 0`` the difference is filtered,
    d = d_prev + Ts/(Tf + Ts) (raw - d_prev), d_prev = 0 at k = 0);
    returns (U1, U2, advance) where ``advance(saturated)`` returns the states after the sample
    (integrals advanced by Ts; PID's frozen where ``saturated`` when anti-windup is on).
    """
    if controller == "stsm":
        k1, lam, k2 = gv["k1"], gv["lam"], k2_sign * gv["k2"]
        S1 = e_v + k1 * st["int_ev"]
        S2 = e_w + k1 * st["int_ew"]
        sg1, sg2 = np.sign(S1), np.sign(S2)
        U1 = (u_ref_dot + k1 * e_v + lam * np.sqrt(np.abs(S1)) * sg1 + k2 * st["int_s1"]) / g1
        U2 = (w_ref_dot + k1 * e_w + lam * np.sqrt(np.abs(S2)) * sg2 + k2 * st["int_s2"]) / g2

        def advance(saturated):
            return dict(st, int_ev=st["int_ev"] + e_v * Ts, int_ew=st["int_ew"] + e_w * Ts,
                        int_s1=st["int_s1"] + sg1 * Ts, int_s2=st["int_s2"] + sg2 * Ts)
    elif controller == "smc":
        c, K, phi = gv["c"], gv["K"], gv["phi"]
        S1 = e_v + c * st["int_ev"]
        S2 = e_w + c * st["int_ew"]
        U1 = (u_ref_dot + c * e_v + K * np.clip(S1 / phi, -1.0, 1.0)) / g1
        U2 = (w_ref_dot + c * e_w + K * np.clip(S2 / phi, -1.0, 1.0)) / g2

        def advance(saturated):
            return dict(st, int_ev=st["int_ev"] + e_v * Ts, int_ew=st["int_ew"] + e_w * Ts)
    elif controller == "pid":
        Kp, Ki, Kd = gv["Kp"], gv["Ki"], gv["Kd"]
        if first:
            dev = np.zeros_like(e_v)
            dew = np.zeros_like(e_w)
        else:
            dev = (e_v - st["ev_prev"]) / Ts
            dew = (e_w - st["ew_prev"]) / Ts
        dv, dw = st["dv"], st["dw"]
        if Tf > 0:
            alpha = Ts / (type(Ts)(Tf) + Ts)
            dv = dv + alpha * (dev - dv)
            dw = dw + alpha * (dew - dw)
            dev, dew = dv, dw
        U1 = (u_ref_dot + Kp * e_v + Ki * st["int_ev"] + Kd * dev) / g1
        U2 = (w_ref_dot + Kp * e_w + Ki * st["int_ew"] + Kd * dew) / g2

        def advance(saturated):
            return dict(st, int_ev=np.where(saturated, st["int_ev"], st["int_ev"] + e_v * Ts),
                        int_ew=np.where(saturated, st["int_ew"], st["int_ew"] + e_w * Ts),
                        ev_prev=e_v, ew_prev=e_w, dv=dv, dw=dw)
    else:
        raise ValueError(f"unknown controller {controller!r}")
    return U1, U2, advance


def simulate_sampled_numpy(controller, values, scenario="scenario1", dt=5e-3, T=63.0, *,
                           control_dt=None, integrator="euler", delay=0, tuned=None, gains=None,
                           robot=None, kinematic=None, disturbance=True, tau_max=None,
                           mismatch=None, anti_windup=True, literal_k2_sign=False, start=None,
                           noise=None, noise_z=None, rho=0.0, penalty=1e6, record=False,
                           dtype=np.float64, Tf=0.0):
    """Sampled-data closed loop for every row of ``values`` ((P, D) or (D,); columns in
    ``tuned`` order, by default the controller's gains).

    ``noise`` = (sigma_u, sigma_omega) with ``noise_z`` an array (2, K) of standard normal
    draws, one column per control sample. Returns a dict of (P,) metrics (ise_x, ise_y, iae_x,
    iae_y, fitness, peak_error, effort, max_torque, final_error) and ``diverged``; with
    ``record=True`` also the (N, P) series of SERIES at the start of every plant step (the true
    state at t_n and the torque applied over [t_n, t_n + dt)).

    ``dtype`` exists only to estimate float32 rounding effects in tests; the oracle is float64.
    """
    if controller not in CONTROLLERS:
        raise ValueError(f"unknown controller {controller!r}")
    if integrator not in INTEGRATORS:
        raise ValueError(f"unknown integrator {integrator!r}")
    if not isinstance(delay, (int, np.integer)) or delay < 0:
        raise ValueError(f"delay must be a whole number of samples >= 0, got {delay!r}")
    f = np.dtype(dtype).type
    dt64 = float(dt)
    m, N, K = samples_per_control(dt64, control_dt, T)
    Ts64 = dt64 if control_dt is None else float(control_dt)
    dtf, Ts, two, half = f(dt64), f(Ts64), f(2.0), f(0.5)

    gv, kin_tuned = split_values(controller, values, tuned, gains)
    P = next(iter(gv.values())).shape[0]
    gv = {k: v.astype(dtype) for k, v in gv.items()}

    # The controller's nominal model; the plant's (possibly perturbed) one (section 16).
    nominal = robot_params(robot)
    g1, g2 = f(nominal["g1"]), f(nominal["g2"])
    plant_robot = {k: nominal[k] for k in ("m_c", "m_w", "I_c", "I_w", "I_m", "d_c", "L", "b")}
    for k, fac in (mismatch or {}).items():
        if k not in MISMATCH_KEYS:
            raise KeyError(f"unknown mismatch key {k!r}")
        plant_robot[k] = plant_robot[k] * float(fac)
    rp = robot_params(plant_robot)
    b, d, m_c, d_c = (f(rp[k]) for k in ("b", "d", "m_c", "d_c"))
    M11, M22 = f(rp["M11"]), f(rp["M22"])

    kp = dict(KINEMATIC_DEFAULTS)
    for k, v in (kinematic or {}).items():
        if k not in kp:
            raise KeyError(f"unknown kinematic key {k!r}")
        kp[k] = v
    kp.update(kin_tuned)
    a, k_x, k_y, l_x, l_y = (np.broadcast_to(np.asarray(kp[k], dtype=dtype), (P,)).copy()
                             for k in ("a", "k_x", "k_y", "l_x", "l_y"))

    # Reference and disturbance on the plant grid (and, for RK4, on the midpoints).
    dp = disturbance_params(disturbance)
    t_grid = np.arange(N + 1) * dt64
    t_mid = t_grid[:N] + 0.5 * dt64
    xd_all, yd_all, xdd_all, ydd_all = (v.astype(dtype) for v in reference(scenario, t_grid))
    du_grid = pulse(t_grid, dp["u_amp"], dp["u_start"], dp["u_end"], dt64).astype(dtype)
    dw_grid = pulse(t_grid, dp["w_amp"], dp["w_start"], dp["w_end"], dt64).astype(dtype)
    du_mid = pulse(t_mid, dp["u_amp"], dp["u_start"], dp["u_end"], 0.5 * dt64).astype(dtype)
    dw_mid = pulse(t_mid, dp["w_amp"], dp["w_start"], dp["w_end"], 0.5 * dt64).astype(dtype)
    peak_on = t_grid[:N] >= PEAK_FROM - 0.5 * dt64

    if noise is not None and any(float(s) != 0.0 for s in noise):
        if noise_z is None:
            raise ValueError("noise needs noise_z, an array (2, K) of standard normal draws")
        z = np.asarray(noise_z, dtype=np.float64)
        if z.shape != (2, K):
            raise ValueError(f"noise_z must have shape (2, {K}), got {z.shape}")
        nz_u = (float(noise[0]) * z[0]).astype(dtype)
        nz_w = (float(noise[1]) * z[1]).astype(dtype)
    else:
        nz_u = nz_w = None

    def derivatives(xs, tau_r, tau_l, du, dw):
        """Section 3: (x, y, psi, u, omega) -> their time derivatives."""
        _, _, ps, uu, ww = xs
        c, s = np.cos(ps), np.sin(ps)
        return (uu * c - a * ww * s,
                uu * s + a * ww * c,
                ww,
                ((tau_r + tau_l) / b + m_c * d_c * ww * ww) / M11 + du,
                ((d / (two * b)) * (tau_r - tau_l) - m_c * d_c * ww * uu) / M22 + dw)

    def plant_step(xs, tau_r, tau_l, n):
        if integrator == "euler":
            k1 = derivatives(xs, tau_r, tau_l, du_grid[n], dw_grid[n])
            return tuple(v + dv * dtf for v, dv in zip(xs, k1))
        hdt = half * dtf
        k1 = derivatives(xs, tau_r, tau_l, du_grid[n], dw_grid[n])
        k2 = derivatives(tuple(v + hdt * dv for v, dv in zip(xs, k1)), tau_r, tau_l,
                         du_mid[n], dw_mid[n])
        k3 = derivatives(tuple(v + hdt * dv for v, dv in zip(xs, k2)), tau_r, tau_l,
                         du_mid[n], dw_mid[n])
        k4 = derivatives(tuple(v + dtf * dv for v, dv in zip(xs, k3)), tau_r, tau_l,
                         du_grid[n + 1], dw_grid[n + 1])
        return tuple(v + (dtf / f(6.0)) * (d1 + two * d2 + two * d3 + d4)
                     for v, d1, d2, d3, d4 in zip(xs, k1, k2, k3, k4))

    x0, y0, psi0 = scenario_start(scenario) if start is None else tuple(map(float, start))
    zeros = np.zeros(P, dtype=dtype)
    state = (zeros + f(x0), zeros + f(y0), zeros + f(psi0), zeros.copy(), zeros.copy())
    cst = {k: zeros.copy() for k in ("int_ev", "int_ew", "int_s1", "int_s2", "ev_prev",
                                     "ew_prev", "dv", "dw")}
    u_ref_prev, w_ref_prev = zeros.copy(), zeros.copy()
    computed = []  # torques computed at samples 0..k (the delay line)
    tau_r = tau_l = zeros
    ise_x, ise_y, iae_x, iae_y = (zeros.copy() for _ in range(4))
    effort, peak, max_tau = zeros.copy(), zeros.copy(), zeros.copy()
    rec = {k: np.empty((N, P), dtype=dtype) for k in SERIES} if record else None
    k2_sign = -1.0 if literal_k2_sign else 1.0

    with np.errstate(all="ignore"):
        for n in range(N):
            x, y, psi, u, om = state
            x_d, y_d = xd_all[n], yd_all[n]
            ex = x_d - x
            ey = y_d - y
            # 1. a control sample: measure, kinematic law, controller law, saturate, delay
            if n % m == 0:
                k = n // m
                u_meas, om_meas = u, om
                if nz_u is not None:
                    u_meas = u + nz_u[k]
                    om_meas = om + nz_w[k]
                v_x = xdd_all[n] + l_x * np.tanh(k_x * ex / l_x)
                v_y = ydd_all[n] + l_y * np.tanh(k_y * ey / l_y)
                c, s = np.cos(psi), np.sin(psi)
                u_ref = c * v_x + s * v_y
                w_ref = (-s * v_x + c * v_y) / a
                if k == 0:
                    u_ref_dot, w_ref_dot = zeros, zeros
                else:
                    u_ref_dot = (u_ref - u_ref_prev) / Ts
                    w_ref_dot = (w_ref - w_ref_prev) / Ts
                e_v = u_ref - u_meas
                e_w = w_ref - om_meas
                U1, U2, advance = controller_law(controller, gv, cst, e_v, e_w, u_ref_dot,
                                                 w_ref_dot, Ts, g1, g2, first=(k == 0),
                                                 k2_sign=k2_sign, Tf=Tf)
                tr = (U1 + U2) / two
                tl = (U1 - U2) / two
                if tau_max is not None:
                    tm = f(tau_max)
                    saturated = (np.abs(tr) > tm) | (np.abs(tl) > tm)
                    tr = np.clip(tr, -tm, tm)
                    tl = np.clip(tl, -tm, tm)
                else:
                    saturated = np.zeros(P, dtype=bool)
                cst = advance(saturated if anti_windup else np.zeros(P, dtype=bool))
                u_ref_prev, w_ref_prev = u_ref, w_ref
                computed.append((tr, tl))
                tau_r, tau_l = computed[k - delay] if k >= delay else (zeros, zeros)
            # 2. metrics from the true state at t_n and the applied torques
            ise_x = ise_x + ex * ex * dtf
            ise_y = ise_y + ey * ey * dtf
            iae_x = iae_x + np.abs(ex) * dtf
            iae_y = iae_y + np.abs(ey) * dtf
            dist = np.sqrt(ex * ex + ey * ey)
            if peak_on[n]:
                peak = np.maximum(peak, dist)
            effort = effort + (tau_r * tau_r + tau_l * tau_l) * dtf
            max_tau = np.maximum(max_tau, np.maximum(np.abs(tau_r), np.abs(tau_l)))
            if record:
                for name, v in (("t", t_grid[n]), ("x", x), ("y", y), ("psi", psi), ("u", u),
                                ("omega", om), ("x_d", x_d), ("y_d", y_d), ("tau_r", tau_r),
                                ("tau_l", tau_l), ("distance_error", dist)):
                    rec[name][n] = v
            # 3. the plant from t_n to t_n + dt with the applied torques held
            state = plant_step(state, tau_r, tau_l, n)

        x, y = state[0], state[1]
        final_error = np.sqrt((xd_all[N] - x) ** 2 + (yd_all[N] - y) ** 2)
        fitness = ise_x + ise_y + f(rho) * effort

    out = dict(ise_x=ise_x, ise_y=ise_y, iae_x=iae_x, iae_y=iae_y, fitness=fitness,
               peak_error=peak, effort=effort, max_torque=max_tau, final_error=final_error)
    finite = np.ones(P, dtype=bool)
    for v in list(out.values()) + list(state):
        finite &= np.isfinite(v)
    diverged = ~finite | ~(fitness < penalty)
    for k in METRIC_NAMES:
        out[k] = np.where(diverged, f(penalty), out[k]).astype(dtype)
    if not np.any(peak_on):  # T < 15 s: the peak error is unavailable (NaN), not 0
        out["peak_error"] = np.full(P, np.nan, dtype)
    out["diverged"] = diverged
    if record:
        out.update(rec)
        out["final_state"] = np.stack(state)
    return out
