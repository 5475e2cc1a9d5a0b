"""Physical and numerical sanity of the simulation (docs/model.md#discretisation).

Tests named ``test_oracle_*`` use only the NumPy oracle (tests/numpy_model.py); the others use
the JAX API (``ieho_jax.evaluate``), in float64 where the effect measured is small.
"""

from __future__ import annotations

import contextlib

import numpy as np
import pytest
from numpy_model import METRIC_NAMES, robot_params, simulate_numpy

IEHO = (23.740, 16.843, 4.889e-4)
EHO = (4.759, 3.791, 0.416)
GWO = (4.062, 2.845, 0.0037)
PSO = (4.719, 2.829, 0.0033)
TABLE4 = np.array([IEHO, EHO, GWO, PSO])

# Oracle fitness on scenario1 at dt = 1e-3 (regenerate with
# simulate_numpy(np.array([IEHO, EHO]), "scenario1", dt=1e-3)["fitness"]; ~8 s).
ORACLE_FITNESS_DT1E3 = np.array([0.51447918, 0.55331197])


@contextlib.contextmanager
def x64():
    import jax
    if hasattr(jax, "enable_x64"):
        ctx = jax.enable_x64(True)
    else:  # older JAX
        from jax.experimental import enable_x64 as ctx_factory
        ctx = ctx_factory()
    with ctx:
        yield


@pytest.fixture(scope="module")
def evaluate():
    import ieho_jax
    return ieho_jax.evaluate


def _np(m, k):
    return np.asarray(m[k], dtype=np.float64)


# ------------------------------------------------------------------------------------------------
# Oracle-only
# ------------------------------------------------------------------------------------------------

def test_oracle_derived_robot_constants():
    p = robot_params()
    assert p["d"] == pytest.approx(0.48)
    assert p["m"] == pytest.approx(16.5)
    assert p["I"] == pytest.approx(0.0537 + 16 * 0.05 ** 2 + 2 * 0.25 * 0.24 ** 2 + 2 * 0.0023)
    assert p["M11"] == pytest.approx(16.5 + 2 * 0.0011 / 0.095 ** 2)
    assert round(p["g1"], 3) == 0.629
    assert round(p["g2"], 1) == 17.9
    q = robot_params(dict(b=0.1))
    assert q["g1"] != pytest.approx(p["g1"], rel=1e-3)


def test_oracle_rest_at_fixed_point_stays_at_rest():
    m = simulate_numpy(TABLE4, "fixed_point", start=(2.0, 2.0, 0.0), disturbance=False,
                       T=10.0)
    for k in METRIC_NAMES:
        if k == "peak_error":  # T < 15 s: unavailable
            assert np.all(np.isnan(m[k]))
            continue
        assert np.all(m[k] == 0.0), k


def test_oracle_recorded_series_reproduce_metrics():
    """Self-consistency of the oracle's bookkeeping (record convention of the brief)."""
    dt = 5e-3
    m = simulate_numpy(TABLE4[:2], "scenario2", dt=dt, T=20.0, record=True)
    ex, ey = m["x_d"] - m["x"], m["y_d"] - m["y"]
    np.testing.assert_allclose(m["ise_x"], (ex ** 2).sum(0) * dt, rtol=1e-12)
    np.testing.assert_allclose(m["iae_y"], np.abs(ey).sum(0) * dt, rtol=1e-12)
    np.testing.assert_allclose(m["effort"], (m["tau_r"] ** 2 + m["tau_l"] ** 2).sum(0) * dt,
                               rtol=1e-12)
    late = m["t"][:, 0] >= 15.0 - dt / 2
    np.testing.assert_allclose(m["peak_error"], m["distance_error"][late].max(0), rtol=1e-15)
    assert m["x"].shape == (4000, 2)
    assert m["t"][1, 0] == pytest.approx(dt)


def test_oracle_first_steps_by_hand():
    """Step 0 and the Euler update to step 1 on scenario1, written out with math scalars."""
    import math
    k1, lam, k2 = EHO
    p = robot_params()
    dt = 5e-3
    m = simulate_numpy(EHO, "scenario1", dt=dt, T=3 * dt, record=True)
    ex, ey = 1.0 - 0.28, 0.0 + 0.23
    vx = 0.6 * math.tanh(ex)                 # k_x ex / l_x = ex
    vy = 0.1 + 0.6 * math.tanh(ey)
    u_ref, w_ref = vx, vy / 0.15             # psi = 0
    U1 = (k1 * u_ref + lam * math.sqrt(u_ref)) / p["g1"]   # S1 = e_v = u_ref > 0, no u_ref_dot
    U2 = (k1 * w_ref + lam * math.sqrt(w_ref)) / p["g2"]
    assert m["tau_r"][0, 0] == pytest.approx((U1 + U2) / 2, rel=1e-13)
    assert m["tau_l"][0, 0] == pytest.approx((U1 - U2) / 2, rel=1e-13)
    assert m["u"][1, 0] == pytest.approx(U1 / p["b"] / p["M11"] * dt, rel=1e-13)
    assert m["omega"][1, 0] == pytest.approx(p["d"] / (2 * p["b"]) * U2 / p["M22"] * dt,
                                             rel=1e-13)
    assert m["x"][1, 0] == 0.28 and m["psi"][1, 0] == 0.0   # u = omega = 0 at t = 0
    # step 1: backward difference of the references and the first integrals enter
    x1, y1 = 0.28, -0.23  # psi = 0 at step 1 (omega = 0 at t = 0)
    u1, w1 = m["u"][1, 0], m["omega"][1, 0]
    t1 = dt
    ex1, ey1 = math.cos(0.1 * t1) - x1, math.sin(0.1 * t1) - y1
    vx1 = -0.1 * math.sin(0.1 * t1) + 0.6 * math.tanh(ex1)
    vy1 = 0.1 * math.cos(0.1 * t1) + 0.6 * math.tanh(ey1)
    u_ref1, w_ref1 = vx1, vy1 / 0.15
    ev1, ew1 = u_ref1 - u1, w_ref1 - w1
    S1, S2 = ev1 + k1 * u_ref * dt, ew1 + k1 * w_ref * dt
    U1 = ((u_ref1 - u_ref) / dt + k1 * ev1 + lam * math.sqrt(abs(S1)) * math.copysign(1, S1)
          + k2 * dt) / p["g1"]
    U2 = ((w_ref1 - w_ref) / dt + k1 * ew1 + lam * math.sqrt(abs(S2)) * math.copysign(1, S2)
          + k2 * dt) / p["g2"]
    assert m["tau_r"][1, 0] == pytest.approx((U1 + U2) / 2, rel=1e-10)
    assert m["tau_l"][1, 0] == pytest.approx((U1 - U2) / 2, rel=1e-10)
    assert m["x"][2, 0] == pytest.approx(x1 + u1 * dt, rel=1e-13)
    assert m["y"][2, 0] == pytest.approx(y1 + 0.15 * w1 * dt, rel=1e-13)


def test_oracle_disturbance_window_is_half_open():
    """u pulse on for 20 <= t < 22: at rest at the fixed point the robot is pushed only then."""
    dt = 5e-3
    m = simulate_numpy(IEHO, "fixed_point", start=(2.0, 2.0, 0.0), dt=dt, T=23.0, record=True,
                       disturbance=dict(w_amp=0.0))
    tau = np.abs(m["tau_r"][:, 0])
    first = np.argmax(tau > 0)
    # the pulse acts on the plant at step n = 4000 (t = 20); the controller sees it at n + 1
    assert first == 4001
    assert m["u"][4001, 0] == pytest.approx(3.5 * dt, rel=1e-12)


def test_oracle_diverged_rollout_is_penalised():
    m = simulate_numpy([[1e6, 1e6, 1e6], list(EHO)], "scenario1", T=10.0, penalty=123.0)
    assert m["diverged"].tolist() == [True, False]
    for k in METRIC_NAMES:
        if k == "peak_error":  # T < 15 s: unavailable, diverged or not
            assert np.all(np.isnan(m[k]))
            continue
        assert m[k][0] == 123.0, k
        assert np.isfinite(m[k][1]) and m[k][1] != 123.0, k


# ------------------------------------------------------------------------------------------------
# JAX API
# ------------------------------------------------------------------------------------------------

def test_dt_convergence(evaluate):
    gains = np.array([IEHO, EHO])
    with x64():
        f = {dt: _np(evaluate(gains, "scenario1", dt), "fitness") for dt in (1e-3, 2e-3, 5e-3)}
    d5 = np.abs(f[5e-3] - f[1e-3])
    d2 = np.abs(f[2e-3] - f[1e-3])
    assert np.all(d5 > d2), (d5, d2)
    # explicit Euler is first order: (5-1)/(2-1) = 4 expected
    assert np.all((d5 / d2 > 2.5) & (d5 / d2 < 6.0)), d5 / d2
    # docs/model.md#euler_update: ISE differs by about 0.15 % between dt = 5e-3 and 1e-3
    assert np.all(d5 / f[1e-3] < 3e-3)
    # the reported-table resolution agrees with the oracle (value above)
    np.testing.assert_allclose(f[1e-3], ORACLE_FITNESS_DT1E3, rtol=1e-6)


def test_zero_initial_error_no_disturbance_is_exact_rest(evaluate):
    with x64():
        m = evaluate(TABLE4, "fixed_point", start=(2.0, 2.0, 0.0), disturbance=False)
    assert np.all(_np(m, "fitness") < 1e-10)
    assert np.all(_np(m, "max_torque") == 0.0)
    assert np.all(_np(m, "effort") == 0.0)
    assert not np.asarray(m["diverged"]).any()


def test_start_on_circle_without_disturbance_has_small_ise(evaluate):
    on_circle = (1.0, 0.0, np.pi / 2)  # x_d(0), y_d(0), heading along the tangent
    with x64():
        m = evaluate(TABLE4, "scenario1", start=on_circle, disturbance=False)
        base = evaluate(TABLE4, "scenario1", disturbance=False)
    f, f0 = _np(m, "fitness"), _np(base, "fitness")
    assert np.all(f < 1e-4), f
    assert np.all(f < 1e-3 * f0)
    assert np.all(_np(m, "peak_error") < 1e-3)


def test_disturbance_raises_peak_error(evaluate):
    with x64():
        on = _np(evaluate(TABLE4, "scenario1"), "peak_error")
        off = _np(evaluate(TABLE4, "scenario1", disturbance=False), "peak_error")
    assert np.all(on > 5 * off), (on, off)
    assert np.all(off > 0)


def test_literal_k2_sign_changes_eho_result(evaluate):
    plus = _np(evaluate(np.array(EHO), "scenario1"), "fitness")
    literal = _np(evaluate(np.array(EHO), "scenario1", literal_k2_sign=True), "fitness")
    assert np.isfinite(plus) and np.isfinite(literal)
    assert abs(literal / plus - 1) > 0.1, (plus, literal)  # float32 rounding is ~1e-5


def test_diverging_rollout_gets_finite_penalty(evaluate):
    gains = np.array([[1e6, 1e6, 1e6], EHO])
    for ctx in (contextlib.nullcontext(), x64()):
        with ctx:
            m = evaluate(gains, "scenario1")
            div = np.asarray(m["diverged"])
            assert div.tolist() == [True, False]
            for k in METRIC_NAMES:
                v = _np(m, k)
                assert np.all(np.isfinite(v)), k
                assert v[0] == 1e6, k
                assert v[1] != 1e6, k
            m = evaluate(np.array([1e6, 1e6, 1e6]), "scenario1", penalty=77.0)
            assert bool(m["diverged"]) and float(m["fitness"]) == 77.0
