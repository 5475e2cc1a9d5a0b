"""Independent float64 NumPy reference implementation (test oracle) of the model reference
docs/model.md, from its state to its metrics.

Written from the text of the model reference only (not from ieho_jax's rollout code), so that
agreement between the two is evidence that both implement the contract.

Vectorised over a population of gain vectors (arrays of shape (P,)), plain Python loop over time, in
the exact step order of docs/model.md#discretisation (explicit Euler, fixed step).

Conventions fixed by the lead (consistent with docs/model.md):
  * N = round(T/dt) steps, t_n = n*dt, n = 0..N-1.
  * A disturbance pulse is active when ``start - dt/2 <= t_n < end - dt/2`` (identical to
    ``start <= t < end`` on the exact grid, but immune to rounding of n*dt).
  * The peak distance error is tracked for ``t_n >= 15 - dt/2``; NaN (unavailable) if no
    step qualifies.
  * u_ref_dot, omega_ref_dot are backward differences, 0 at n = 0.
  * sign(0) = 0; sqrt(|S|)*sign(S).
  * +k2 by default; ``literal_k2_sign=True`` uses -k2 (eq. 22 as printed).
  * Torque saturation clips tau_r, tau_l after the eq. 11 inversion, before effort and plant.
  * effort = sum (tau_r^2 + tau_l^2) dt; max_torque = max_n max(|tau_r|, |tau_l|).
  * final_error: distance error between the state at N*dt and the reference at N*dt.
  * fitness = ise_x + ise_y.
  * diverged = any metric or the final state non-finite, or fitness >= penalty; then every
    float metric is replaced by ``penalty``.
"""

from __future__ import annotations

import numpy as np

# ----------------------------------------------------------------------------------------------
# Parameters (docs/model.md#robot_parameters, #kinematic_law, #disturbance)
# ----------------------------------------------------------------------------------------------

DHAOUADI = dict(
    m_c=16.0,     # kg, platform
    m_w=0.25,     # kg, each wheel
    I_c=0.0537,   # kg m^2
    I_w=0.0011,   # kg m^2, wheel about its axle
    I_m=0.0023,   # kg m^2, wheel about a diameter
    d_c=0.05,     # m, centre-of-mass offset
    L=0.24,       # m, half track
    b=0.095,      # m, wheel radius
)

KINEMATIC_DEFAULTS = dict(a=0.15, k_x=0.6, k_y=0.6, l_x=0.6, l_y=0.6)

DISTURBANCE_DEFAULTS = dict(u_amp=3.5, u_start=20.0, u_end=22.0,
                            w_amp=7.0, w_start=40.0, w_end=42.0)

PEAK_FROM = 15.0  # s, peak error tracked for t >= 15 s

SCENARIOS = ("fixed_point", "scenario1", "scenario2")

METRIC_NAMES = ("ise_x", "ise_y", "iae_x", "iae_y", "fitness", "peak_error",
                "effort", "max_torque", "final_error")


def _merge(defaults, overrides, what):
    out = dict(defaults)
    if overrides:
        unknown = set(overrides) - set(defaults)
        if unknown:
            raise KeyError(f"unknown {what} keys: {sorted(unknown)}")
        out.update({k: float(v) for k, v in overrides.items()})
    return out


def robot_params(robot=None):
    """The dhaouadi preset with optional overrides, plus the derived constants of section 2."""
    p = _merge(DHAOUADI, robot, "robot")
    m_c, m_w, I_c, I_w, I_m, d_c, L, b = (p[k] for k in
                                          ("m_c", "m_w", "I_c", "I_w", "I_m", "d_c", "L", "b"))
    d = 2.0 * L
    m = m_c + 2.0 * m_w
    inertia = I_c + m_c * d_c ** 2 + 2.0 * m_w * L ** 2 + 2.0 * I_m
    M11 = m + 2.0 * I_w / b ** 2
    M22 = inertia + I_w * d ** 2 / (2.0 * b ** 2)
    g1 = 1.0 / (b * M11)
    g2 = (d / 2.0) / (b * M22)
    p.update(d=d, m=m, I=inertia, M11=M11, M22=M22, g1=g1, g2=g2)
    return p


def kinematic_params(kinematic=None):
    return _merge(KINEMATIC_DEFAULTS, kinematic, "kinematic")


def disturbance_params(disturbance=True):
    if disturbance is False or disturbance is None:
        p = dict(DISTURBANCE_DEFAULTS)
        p["u_amp"] = 0.0
        p["w_amp"] = 0.0
        return p
    if disturbance is True:
        return dict(DISTURBANCE_DEFAULTS)
    return _merge(DISTURBANCE_DEFAULTS, disturbance, "disturbance")


# ----------------------------------------------------------------------------------------------
# Scenarios (section 7): reference and its time derivative, vectorised over t
# ----------------------------------------------------------------------------------------------

def reference(scenario, t):
    """(x_d, y_d, xd_dot, yd_dot) at times t (any shape)."""
    t = np.asarray(t, dtype=np.float64)
    if scenario == "fixed_point":
        two = np.full_like(t, 2.0)
        zero = np.zeros_like(t)
        return two, two.copy(), zero, zero.copy()
    if scenario == "scenario1":
        w = 0.1
        return np.cos(w * t), np.sin(w * t), -w * np.sin(w * t), w * np.cos(w * t)
    if scenario == "scenario2":
        return (1.5 * np.sin(0.1 * t), 0.75 * np.sin(0.2 * t),
                0.15 * np.cos(0.1 * t), 0.15 * np.cos(0.2 * t))
    raise ValueError(f"unknown scenario {scenario!r}")


def scenario_start(scenario):
    return {"fixed_point": (0.0, 0.0, 0.0),
            "scenario1": (0.28, -0.23, 0.0),
            "scenario2": (-0.25, -0.27, 0.0)}[scenario]


# ----------------------------------------------------------------------------------------------
# Rollout
# ----------------------------------------------------------------------------------------------

def simulate_numpy(gains, scenario="scenario1", dt=5e-3, T=63.0, robot=None, kinematic=None,
                   disturbance=True, tau_max=None, literal_k2_sign=False, start=None,
                   penalty=1e6, record=False, dtype=np.float64):
    """Roll out the closed loop for every gain vector in ``gains`` ((P, 3) or (3,)).

    Returns a dict of (P,) arrays (ise_x, ise_y, iae_x, iae_y, fitness, peak_error, effort,
    max_torque, final_error, diverged) and, with ``record=True``, (N, P) time series recorded
    at the start of step n (t, x, y, psi, u, omega, x_d, y_d, tau_r, tau_l, distance_error).

    ``dtype`` exists only to estimate float32 rounding effects in tests; the oracle is float64.
    """
    f = np.dtype(dtype).type
    gains = np.atleast_2d(np.asarray(gains, dtype=dtype))
    if gains.ndim != 2 or gains.shape[1] != 3:
        raise ValueError("gains must have shape (3,) or (P, 3)")
    P = gains.shape[0]
    k1, lam, k2 = gains[:, 0], gains[:, 1], gains[:, 2]
    if literal_k2_sign:
        k2 = -k2

    rp = robot_params(robot)
    kp = kinematic_params(kinematic)
    dp = disturbance_params(disturbance)
    b, d, m_c, d_c = (f(rp[k]) for k in ("b", "d", "m_c", "d_c"))
    M11, M22, g1, g2 = (f(rp[k]) for k in ("M11", "M22", "g1", "g2"))
    a, k_x, k_y, l_x, l_y = (f(kp[k]) for k in ("a", "k_x", "k_y", "l_x", "l_y"))

    dt64 = float(dt)
    N = int(round(T / dt64))
    dtf = f(dt64)
    n = np.arange(N + 1)
    t_grid = n * dt64  # float64 grid times, t_n = n*dt
    xd_all, yd_all, xdd_all, ydd_all = (v.astype(dtype) for v in reference(scenario, t_grid))
    half = 0.5 * dt64
    du_all = np.where((t_grid >= dp["u_start"] - half) & (t_grid < dp["u_end"] - half),
                      dp["u_amp"], 0.0).astype(dtype)
    dw_all = np.where((t_grid >= dp["w_start"] - half) & (t_grid < dp["w_end"] - half),
                      dp["w_amp"], 0.0).astype(dtype)
    peak_on = t_grid >= PEAK_FROM - half

    x0, y0, psi0 = scenario_start(scenario) if start is None else tuple(map(float, start))
    zeros = np.zeros(P, dtype=dtype)
    x = zeros + f(x0)
    y = zeros + f(y0)
    psi = zeros + f(psi0)
    u = zeros.copy()
    om = zeros.copy()
    int_ev = zeros.copy()
    int_ew = zeros.copy()
    int_s1 = zeros.copy()
    int_s2 = zeros.copy()
    u_ref_prev = zeros.copy()
    w_ref_prev = zeros.copy()

    ise_x = zeros.copy()
    ise_y = zeros.copy()
    iae_x = zeros.copy()
    iae_y = zeros.copy()
    effort = zeros.copy()
    peak = zeros.copy()
    max_tau = zeros.copy()

    names = ("t", "x", "y", "psi", "u", "omega", "x_d", "y_d", "tau_r", "tau_l",
             "distance_error")
    rec = {k: np.empty((N, P), dtype=dtype) for k in names} if record else None

    with np.errstate(all="ignore"):
        for i in range(N):
            # 1. reference at t
            x_d, y_d, xd_dot, yd_dot = xd_all[i], yd_all[i], xdd_all[i], ydd_all[i]
            # 2. errors and error integrals
            ex = x_d - x
            ey = y_d - y
            ise_x = ise_x + ex * ex * dtf
            ise_y = ise_y + ey * ey * dtf
            iae_x = iae_x + np.abs(ex) * dtf
            iae_y = iae_y + np.abs(ey) * dtf
            dist = np.sqrt(ex * ex + ey * ey)
            if peak_on[i]:
                peak = np.maximum(peak, dist)  # NaN propagates -> diverged
            # 3. kinematic controller (eq. 9) and backward differences
            v_x = xd_dot + l_x * np.tanh(k_x * ex / l_x)
            v_y = yd_dot + l_y * np.tanh(k_y * ey / l_y)
            c, s = np.cos(psi), np.sin(psi)
            u_ref = c * v_x + s * v_y
            w_ref = (-s * v_x + c * v_y) / a
            if i == 0:
                u_ref_dot = zeros
                w_ref_dot = zeros
            else:
                u_ref_dot = (u_ref - u_ref_prev) / dtf
                w_ref_dot = (w_ref - w_ref_prev) / dtf
            # 4. super-twisting controller (eqs. 12-22) and eq. 11 inverted
            e_v = u_ref - u
            e_w = w_ref - om
            S1 = e_v + k1 * int_ev
            S2 = e_w + k1 * int_ew
            sg1 = np.sign(S1)
            sg2 = np.sign(S2)
            U1 = (u_ref_dot + k1 * e_v + lam * np.sqrt(np.abs(S1)) * sg1 + k2 * int_s1) / g1
            U2 = (w_ref_dot + k1 * e_w + lam * np.sqrt(np.abs(S2)) * sg2 + k2 * int_s2) / g2
            tau_r = (U1 + U2) / f(2.0)
            tau_l = (U1 - U2) / f(2.0)
            if tau_max is not None:
                tm = f(tau_max)
                tau_r = np.clip(tau_r, -tm, tm)
                tau_l = np.clip(tau_l, -tm, tm)
            effort = effort + (tau_r * tau_r + tau_l * tau_l) * dtf
            max_tau = np.maximum(max_tau, np.maximum(np.abs(tau_r), np.abs(tau_l)))
            if record:
                rec["t"][i] = t_grid[i]
                rec["x"][i] = x
                rec["y"][i] = y
                rec["psi"][i] = psi
                rec["u"][i] = u
                rec["omega"][i] = om
                rec["x_d"][i] = x_d
                rec["y_d"][i] = y_d
                rec["tau_r"][i] = tau_r
                rec["tau_l"][i] = tau_l
                rec["distance_error"][i] = dist
            # 5. plant derivatives (section 3) with the disturbance at t
            x_dot = u * c - a * om * s
            y_dot = u * s + a * om * c
            psi_dot = om
            u_dot = ((tau_r + tau_l) / b + m_c * d_c * om * om) / M11 + du_all[i]
            w_dot = ((d / (f(2.0) * b)) * (tau_r - tau_l) - m_c * d_c * om * u) / M22 + dw_all[i]
            # 6. Euler update; controller integrals
            x = x + x_dot * dtf
            y = y + y_dot * dtf
            psi = psi + psi_dot * dtf
            u = u + u_dot * dtf
            om = om + w_dot * dtf
            int_ev = int_ev + e_v * dtf
            int_ew = int_ew + e_w * dtf
            int_s1 = int_s1 + sg1 * dtf
            int_s2 = int_s2 + sg2 * dtf
            u_ref_prev = u_ref
            w_ref_prev = w_ref

        final_error = np.sqrt((xd_all[N] - x) ** 2 + (yd_all[N] - y) ** 2)
        fitness = ise_x + ise_y

    out = dict(ise_x=ise_x, ise_y=ise_y, iae_x=iae_x, iae_y=iae_y, fitness=fitness,
               peak_error=peak, effort=effort, max_torque=max_tau, final_error=final_error)
    finite = np.ones(P, dtype=bool)
    for v in list(out.values()) + [x, y, psi, u, om]:
        finite &= np.isfinite(v)
    diverged = ~finite | ~(fitness < penalty)
    for k in METRIC_NAMES:
        out[k] = np.where(diverged, f(penalty), out[k]).astype(dtype)
    if not np.any(peak_on):  # T < 15 s: the peak error is unavailable (NaN), not 0
        out["peak_error"] = np.full(P, np.nan, dtype)
    out["diverged"] = diverged
    if record:
        out.update(rec)
    return out
