"""Independent float64 NumPy oracle for the dynamic controllers of docs/model.md#controllers.

Written from the model text only (not from ieho_jax's controller or rollout code), so that
agreement between the two is evidence that both implement the contract.  It generalises
``simulate_numpy`` of tests/numpy_model.py (whose parameters, scenarios and disturbance helpers it
reuses) to any controller of section 14, decision vectors that include kinematic constants
(section 15) and plant/controller model mismatch (section 16).

Same conventions as ``simulate_numpy`` (see its module docstring): N = round(T/dt), t_n = n*dt,
pulse active for ``start - dt/2 <= t_n < end - dt/2``, peak error for ``t_n >= 15 - dt/2``,
backward differences of u_ref, omega_ref (0 at n = 0), sign(0) = 0, torque saturation after the
eq. 11 inversion (before effort and plant), final_error at N*dt, diverged -> every float metric
replaced by ``penalty``.

Controllers (step 4 of section 6, all states start at 0, integrals updated after the plant
update with this step's error, explicit Euler):

* ``stsm``  (k1, lam, k2): section 5, as in numpy_model.py (used as a self-check).
* ``smc``   (c, K, phi):   S = e + c*int(e); U = (ref_dot + c*e + K*sat(S/phi))/g,
  sat(z) = min(1, max(-1, z)).
* ``smc_sign`` (c, K, phi): test variant, sign(S) instead of sat(S/phi) (phi is ignored); the
  phi -> 0 limit of ``smc``.
* ``pid``   (Kp, Ki, Kd):  U = (ref_dot + Kp*e + Ki*int(e) + Kd*e_dot)/g, e_dot the backward
  difference of e (0 at n = 0).  Anti-windup: with a torque limit, if |tau_r| or |tau_l|
  computed from the unclipped U1, U2 exceeds it, neither integral is updated at that step
  (``anti_windup=False`` switches this off, to show that it matters).  ``Tf > 0`` filters
  e_dot: d[n] = d[n-1] + dt/(Tf + dt) * (e_dot_raw[n] - d[n-1]), d[-1] = 0, and Kd*d is used.
* ``p_ff``  (Kp,):         test variant written directly as U = (ref_dot + Kp*e)/g, the
  Ki = Kd = 0 case of ``pid``.

Mismatch (section 16): ``mismatch={"m_c": f, "I_c": f, "b": f}`` scales those robot parameters
in the plant only (M11, M22, b, m_c*d_c of section 3 derived from the scaled values); the
controller keeps g1, g2 of the nominal robot.
"""

from __future__ import annotations

import numpy as np
from numpy_model import (
    KINEMATIC_DEFAULTS,
    METRIC_NAMES,
    PEAK_FROM,
    disturbance_params,
    reference,
    robot_params,
    scenario_start,
)

CONTROLLER_GAINS = {
    "stsm": ("k1", "lam", "k2"),
    "smc": ("c", "K", "phi"),
    "smc_sign": ("c", "K", "phi"),
    "pid": ("Kp", "Ki", "Kd"),
    "p_ff": ("Kp",),
}
KINEMATIC_TUNABLE = ("k_x", "k_y", "l_x", "l_y")
MISMATCH_KEYS = ("m_c", "I_c", "b")


def split_values(controller, values, tuned=None, gains=None):
    """Decision values (P, D) in ``tuned`` order -> ({gain: (P,)}, {kinematic: (P,)}).

    Gains that are not tuned come from ``gains`` (every one must be given: the oracle has no
    defaults of its own for them).
    """
    names = CONTROLLER_GAINS[controller]
    tuned = names if tuned is None else tuple(tuned)
    values = np.atleast_2d(np.asarray(values, dtype=np.float64))
    if values.shape[1] != len(tuned):
        raise ValueError(f"values must have {len(tuned)} columns for {tuned}")
    P = values.shape[0]
    g = {k: np.full(P, float(v)) for k, v in (gains or {}).items()}
    kin = {}
    for j, name in enumerate(tuned):
        if name in names:
            g[name] = values[:, j]
        elif name in KINEMATIC_TUNABLE:
            kin[name] = values[:, j]
        else:
            raise ValueError(f"unknown tuned name {name!r}")
    missing = [k for k in names if k not in g]
    if missing:
        raise ValueError(f"gains not given: {missing}")
    return {k: g[k] for k in names}, kin


def simulate_controller_numpy(controller, values, scenario="scenario1", dt=5e-3, T=63.0, *,
                              tuned=None, gains=None, robot=None, kinematic=None,
                              disturbance=True, tau_max=None, mismatch=None, anti_windup=True,
                              start=None, penalty=1e6, record=False, dtype=np.float64,
                              Tf=0.0):
    """Roll out the closed loop with ``controller`` for every row of ``values`` ((P, D) or (D,)).

    ``kinematic`` values may be scalars or (P,) arrays (one per row); tuned kinematic columns
    override them.  Returns the dict of ``simulate_numpy``: (P,) metrics and ``diverged``, and
    with ``record=True`` the (N, P) series (t, x, y, psi, u, omega, x_d, y_d, tau_r, tau_l,
    distance_error) plus ``saturated`` (bool, the step's unclipped torque exceeded the limit).
    """
    if controller not in CONTROLLER_GAINS:
        raise ValueError(f"unknown controller {controller!r}")
    f = np.dtype(dtype).type
    gv, kin_tuned = split_values(controller, values, tuned, gains)
    P = next(iter(gv.values())).shape[0]
    gv = {k: v.astype(dtype) for k, v in gv.items()}

    # Controller's (nominal) model and the plant's (possibly perturbed) one.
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

    dp = disturbance_params(disturbance)
    dt64 = float(dt)
    N = int(round(T / dt64))
    dtf = f(dt64)
    t_grid = np.arange(N + 1) * dt64
    xd_all, yd_all, xdd_all, ydd_all = (v.astype(dtype) for v in reference(scenario, t_grid))
    half = 0.5 * dt64
    du_all = np.where((t_grid >= dp["u_start"] - half) & (t_grid < dp["u_end"] - half),
                      dp["u_amp"], 0.0).astype(dtype)
    dw_all = np.where((t_grid >= dp["w_start"] - half) & (t_grid < dp["w_end"] - half),
                      dp["w_amp"], 0.0).astype(dtype)
    peak_on = t_grid >= PEAK_FROM - half

    x0, y0, psi0 = scenario_start(scenario) if start is None else tuple(map(float, start))
    zeros = np.zeros(P, dtype=dtype)
    x, y, psi = zeros + f(x0), zeros + f(y0), zeros + f(psi0)
    u, om = zeros.copy(), zeros.copy()
    int_ev, int_ew = zeros.copy(), zeros.copy()      # integrals of e_v, e_omega
    int_s1, int_s2 = zeros.copy(), zeros.copy()      # STSM: integrals of sign(S)
    ev_prev, ew_prev = zeros.copy(), zeros.copy()    # PID: previous errors
    fd_v, fd_w = zeros.copy(), zeros.copy()          # PID: filtered derivatives (Tf > 0)
    u_ref_prev, w_ref_prev = zeros.copy(), zeros.copy()
    ise_x, ise_y, iae_x, iae_y = (zeros.copy() for _ in range(4))
    effort, peak, max_tau = zeros.copy(), zeros.copy(), zeros.copy()

    names = ("t", "x", "y", "psi", "u", "omega", "x_d", "y_d", "tau_r", "tau_l",
             "distance_error")
    rec = {k: np.empty((N, P), dtype=dtype) for k in names} if record else None
    if record:
        rec["saturated"] = np.zeros((N, P), dtype=bool)
    two = f(2.0)

    with np.errstate(all="ignore"):
        for i in range(N):
            # 1. reference; 2. errors and their integrals (metrics)
            x_d, y_d, xd_dot, yd_dot = xd_all[i], yd_all[i], xdd_all[i], ydd_all[i]
            ex = x_d - x
            ey = y_d - y
            ise_x = ise_x + ex * ex * dtf
            ise_y = ise_y + ey * ey * dtf
            iae_x = iae_x + np.abs(ex) * dtf
            iae_y = iae_y + np.abs(ey) * dtf
            dist = np.sqrt(ex * ex + ey * ey)
            if peak_on[i]:
                peak = np.maximum(peak, dist)
            # 3. kinematic law (eq. 9), backward differences of its outputs
            v_x = xd_dot + l_x * np.tanh(k_x * ex / l_x)
            v_y = yd_dot + l_y * np.tanh(k_y * ey / l_y)
            c, s = np.cos(psi), np.sin(psi)
            u_ref = c * v_x + s * v_y
            w_ref = (-s * v_x + c * v_y) / a
            if i == 0:
                u_ref_dot, w_ref_dot = zeros, zeros
            else:
                u_ref_dot = (u_ref - u_ref_prev) / dtf
                w_ref_dot = (w_ref - w_ref_prev) / dtf
            # 4. dynamic controller -> U1, U2 (nominal g1, g2)
            e_v = u_ref - u
            e_w = w_ref - om
            if controller == "stsm":
                k1, lam, k2 = gv["k1"], gv["lam"], gv["k2"]
                S1 = e_v + k1 * int_ev
                S2 = e_w + k1 * int_ew
                sg1, sg2 = np.sign(S1), np.sign(S2)
                U1 = (u_ref_dot + k1 * e_v + lam * np.sqrt(np.abs(S1)) * sg1 + k2 * int_s1) / g1
                U2 = (w_ref_dot + k1 * e_w + lam * np.sqrt(np.abs(S2)) * sg2 + k2 * int_s2) / g2
            elif controller in ("smc", "smc_sign"):
                cc, K = gv["c"], gv["K"]
                S1 = e_v + cc * int_ev
                S2 = e_w + cc * int_ew
                if controller == "smc":
                    sw1 = np.clip(S1 / gv["phi"], -1.0, 1.0)
                    sw2 = np.clip(S2 / gv["phi"], -1.0, 1.0)
                else:
                    sw1, sw2 = np.sign(S1), np.sign(S2)
                U1 = (u_ref_dot + cc * e_v + K * sw1) / g1
                U2 = (w_ref_dot + cc * e_w + K * sw2) / g2
            elif controller == "pid":
                Kp, Ki, Kd = gv["Kp"], gv["Ki"], gv["Kd"]
                if i == 0:
                    dev, dew = zeros, zeros
                else:
                    dev = (e_v - ev_prev) / dtf
                    dew = (e_w - ew_prev) / dtf
                if Tf > 0:
                    alpha = dtf / (f(Tf) + dtf)
                    fd_v = fd_v + alpha * (dev - fd_v)
                    fd_w = fd_w + alpha * (dew - fd_w)
                    dev, dew = fd_v, fd_w
                U1 = (u_ref_dot + Kp * e_v + Ki * int_ev + Kd * dev) / g1
                U2 = (w_ref_dot + Kp * e_w + Ki * int_ew + Kd * dew) / g2
            else:  # p_ff
                U1 = (u_ref_dot + gv["Kp"] * e_v) / g1
                U2 = (w_ref_dot + gv["Kp"] * e_w) / g2
            tau_r = (U1 + U2) / two
            tau_l = (U1 - U2) / two
            if tau_max is not None:
                tm = f(tau_max)
                saturated = (np.abs(tau_r) > tm) | (np.abs(tau_l) > tm)
                tau_r = np.clip(tau_r, -tm, tm)
                tau_l = np.clip(tau_l, -tm, tm)
            else:
                saturated = np.zeros(P, dtype=bool)
            effort = effort + (tau_r * tau_r + tau_l * tau_l) * dtf
            max_tau = np.maximum(max_tau, np.maximum(np.abs(tau_r), np.abs(tau_l)))
            if record:
                for k, v in (("t", t_grid[i]), ("x", x), ("y", y), ("psi", psi), ("u", u),
                             ("omega", om), ("x_d", x_d), ("y_d", y_d), ("tau_r", tau_r),
                             ("tau_l", tau_l), ("distance_error", dist),
                             ("saturated", saturated)):
                    rec[k][i] = v
            # 5. plant (section 3, possibly perturbed parameters), disturbance at t
            x_dot = u * c - a * om * s
            y_dot = u * s + a * om * c
            u_dot = ((tau_r + tau_l) / b + m_c * d_c * om * om) / M11 + du_all[i]
            w_dot = ((d / (two * b)) * (tau_r - tau_l) - m_c * d_c * om * u) / M22 + dw_all[i]
            # 6. Euler update, then the controller's integrals with this step's errors
            x = x + x_dot * dtf
            y = y + y_dot * dtf
            psi = psi + om * dtf
            u = u + u_dot * dtf
            om = om + w_dot * dtf
            if controller == "pid" and anti_windup:
                int_ev = np.where(saturated, int_ev, int_ev + e_v * dtf)
                int_ew = np.where(saturated, int_ew, int_ew + e_w * dtf)
            else:
                int_ev = int_ev + e_v * dtf
                int_ew = int_ew + e_w * dtf
            if controller == "stsm":
                int_s1 = int_s1 + sg1 * dtf
                int_s2 = int_s2 + sg2 * dtf
            ev_prev, ew_prev = e_v, e_w
            u_ref_prev, w_ref_prev = u_ref, w_ref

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
