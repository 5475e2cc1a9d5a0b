"""ieho_jax (JAX) against the independent float64 NumPy oracle in tests/numpy_model.py.

Every metric of docs/model.md#metrics is compared, on all three scenarios, for Table 4's gain sets
and two others, in float32 (the JAX default) and in float64 (x64 enabled only inside a context
manager, so it does not leak into other test modules).

Why the tolerances are what they are.  The discrete super-twisting law has the term
lam*sqrt(|S|)*sign(S), whose slope is infinite at S = 0, so near the sliding surface the Euler
map amplifies any perturbation.  When S first crosses 0, sqrt maps a 1e-16 rounding difference to
~1e-8 in the torque (measured, EHO and (10, 5, 0.5), t ~ 0.5 s; it then decays), and for the GWO
and PSO gains a 1e-16 difference doubles every step from t ~ 0.85 s until it saturates in the
chattering band |S| ~ (lam*dt)^2.  So two correct implementations that merely round in a
different order agree to ~1e-13 until then and, for some gain sets, only to ~1e-5 afterwards.
Hence:

* x64, short horizon (T = 0.6 s, before any chaotic chatter): every gain set, rtol 1e-8 -- a
  check of the formulas themselves.
* x64, full 63 s: the gain sets whose chattering orbit is contracting (IEHO, EHO, (1, 1, 0.1),
  (10, 5, 0.5): measured agreement <= 2e-9) at rtol 1e-8; GWO and PSO, whose chatter is
  chaotic (measured JAX/oracle differences up to 2e-5 relative, 5e-4 on the ~1e-7 m final error
  at the fixed point), at rtol 2e-4 with atol 1e-8.
* float32, rtol 1e-3 with absolute floors: float32 rounding (spacing 2.4e-7 m at |x| = 2 m)
  decides which chattering regime the loop lands in.  Measured with the oracle itself run in
  float32 (simulate_numpy(..., dtype=np.float32)): distance metrics move by up to ~2e-4 m,
  final_error by ~4e-5 m (it is ~1e-7 m at the fixed point in float64), and the steady chatter
  energy (~0.2 N^2 m^2 s over 63 s) by up to ~25 %, i.e. effort by up to ~0.06 absolute
  (a 1e-5 m change of the start moves a float32 run's effort from 4.101 to 4.155).
  (1, 1, 0.1) is left out of the float32 comparison: its 2 m excursion in the u pulse makes
  even the float32 oracle drift by 1e-3 in ISE; it is covered in x64.
  The floors stay far below modelling errors: the +/-k2 sign changes EHO's fitness tenfold,
  tau_max = 5 changes IEHO's by 1.2 %, a one-step shift of the peak window changes
  peak_error by 3e-3 relative (tested in x64 below, as are the disturbance window edges).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy_model import METRIC_NAMES, SCENARIOS, simulate_numpy
from precision import x64

jax = pytest.importorskip("jax")

# Table 4 of the paper, then two others (low gains: slow and large errors; mid gains).
GAINS = np.array([
    [23.740, 16.843, 4.889e-4],  # 0 IEHO
    [4.759, 3.791, 0.416],       # 1 EHO
    [4.062, 2.845, 0.0037],      # 2 GWO  (chaotic chatter)
    [4.719, 2.829, 0.0033],      # 3 PSO  (chaotic chatter)
    [1.0, 1.0, 0.1],             # 4
    [10.0, 5.0, 0.5],            # 5
])
CONTRACTING = np.array([0, 1, 4, 5])
CHAOTIC = np.array([2, 3])
FLOAT32_SET = np.array([0, 1, 2, 3, 5])
DT = 5e-3

RTOL32 = 1e-3
ATOL32 = dict(ise_x=1e-5, ise_y=1e-5, iae_x=1e-4, iae_y=1e-4, fitness=2e-5,
              peak_error=5e-4, final_error=2e-4, effort=0.1, max_torque=1e-3)
RTOL64 = 1e-8
ATOL64 = 1e-11
RTOL64_CHAOTIC = 2e-4
ATOL64_CHAOTIC = 1e-8


_ORACLE_CACHE = {}


def oracle(scenario, dt=DT, **kw):
    """simulate_numpy(GAINS, ...), memoised within this module (the oracle is the slow part)."""
    key = (scenario, dt, repr(sorted(kw.items())))
    if key not in _ORACLE_CACHE:
        _ORACLE_CACHE[key] = simulate_numpy(GAINS, scenario, dt=dt, **kw)
    return _ORACLE_CACHE[key]


@pytest.fixture(scope="module")
def api():
    import ieho_jax
    return ieho_jax


def as_numpy(metrics):
    """Metrics object -> dict of numpy arrays (key access, as the contract promises)."""
    out = {k: np.asarray(metrics[k]) for k in METRIC_NAMES}
    out["diverged"] = np.asarray(metrics["diverged"])
    return out


def subset(metrics, idx):
    return {k: np.asarray(v)[idx] for k, v in metrics.items()}


def assert_metrics_close(got, ref, rtol, atol, label=""):
    assert np.array_equal(got["diverged"].astype(bool), ref["diverged"]), (label, "diverged")
    for k in METRIC_NAMES:
        a = atol[k] if isinstance(atol, dict) else atol
        g = np.asarray(got[k], dtype=np.float64)
        assert g.shape == ref[k].shape, (label, k, g.shape, ref[k].shape)
        assert np.all(np.isfinite(g) | (np.isnan(ref[k]) & (k == "peak_error"))), (label, k, g)
        np.testing.assert_allclose(g, ref[k], rtol=rtol, atol=a, err_msg=f"{label} {k}")


def assert_x64_close(got, ref, label):
    assert_metrics_close(subset(got, CONTRACTING), subset(ref, CONTRACTING), RTOL64, ATOL64,
                         label + " (contracting)")
    assert_metrics_close(subset(got, CHAOTIC), subset(ref, CHAOTIC), RTOL64_CHAOTIC,
                         ATOL64_CHAOTIC, label + " (chaotic chatter)")


def assert_f32_close(got, ref, label):
    assert_metrics_close(subset(got, FLOAT32_SET), subset(ref, FLOAT32_SET), RTOL32, ATOL32,
                         label)


# ------------------------------------------------------------------------------------------------
# Default configuration, all scenarios, batched (P, 3) calls
# ------------------------------------------------------------------------------------------------

@pytest.fixture(scope="module", params=SCENARIOS)
def default_case(request):
    scenario = request.param
    return scenario, oracle(scenario)


def test_oracle_default_is_sane(default_case):
    scenario, ref = default_case
    assert not ref["diverged"].any()
    for k in METRIC_NAMES:
        assert np.all(np.isfinite(ref[k])) and np.all(ref[k] >= 0), k
    np.testing.assert_allclose(ref["fitness"], ref["ise_x"] + ref["ise_y"], rtol=1e-15)


def test_evaluate_float32_matches_oracle(api, default_case):
    scenario, ref = default_case
    m = api.evaluate(GAINS, scenario, DT)
    got = as_numpy(m)
    assert got["fitness"].dtype == np.float32
    assert_f32_close(got, ref, scenario)


def test_evaluate_x64_matches_oracle(api, default_case):
    scenario, ref = default_case
    with x64():
        got = as_numpy(api.evaluate(GAINS, scenario, DT))
    assert got["fitness"].dtype == np.float64
    assert_x64_close(got, ref, scenario)


@pytest.mark.parametrize("scenario", ["scenario1", "scenario2"])
def test_evaluate_x64_short_horizon_matches_oracle_tightly(api, scenario):
    """T = 0.6 s: before the chaotic chatter, every gain set (GWO, PSO too) agrees to 1e-8."""
    ref = simulate_numpy(GAINS, scenario, dt=DT, T=0.6)
    with x64():
        got = as_numpy(api.evaluate(GAINS, scenario, DT, T=0.6))
    assert_metrics_close(got, ref, RTOL64, ATOL64, scenario)
    assert np.all(np.isnan(ref["peak_error"]))  # no step with t >= 15 s: unavailable


def test_single_gain_vector_gives_scalars(api):
    scenario, ref = "scenario1", oracle("scenario1")
    with x64():
        m = api.evaluate(GAINS[1], scenario, DT)
        for k in METRIC_NAMES:
            v = np.asarray(m[k])
            assert v.shape == (), k
            np.testing.assert_allclose(v, ref[k][1], rtol=RTOL64, atol=ATOL64, err_msg=k)
            np.testing.assert_array_equal(np.asarray(getattr(m, k)), v)  # attribute == key
        assert not bool(m.diverged)


# ------------------------------------------------------------------------------------------------
# Non-default configurations
# ------------------------------------------------------------------------------------------------

CONFIGS = {
    # torque limit active for IEHO (its unsaturated max torque is ~16.8 N m), literal -k2
    "saturated_literal_k2": dict(scenario="scenario1", tau_max=5.0, literal_k2_sign=True),
    # disturbance off, custom robot and kinematic controller
    "custom_robot_kinematic": dict(
        scenario="scenario2", disturbance=False,
        robot=dict(m_c=20.0, b=0.1, d_c=0.08, L=0.2, I_w=0.002),
        kinematic=dict(a=0.2, k_x=0.8, k_y=0.5, l_x=0.5, l_y=0.7)),
    # custom disturbance pulses (windows on the grid), custom start, T, dt and penalty
    "custom_disturbance_start": dict(
        scenario="fixed_point", T=30.0, dt=4e-3, penalty=1e4, start=(0.5, -0.4, 0.3),
        disturbance=dict(u_amp=-2.0, u_start=8.0, u_end=9.5, w_amp=4.0, w_start=16.0,
                         w_end=17.25)),
}


@pytest.fixture(scope="module", params=list(CONFIGS))
def config_case(request):
    cfg = dict(CONFIGS[request.param])
    scenario = cfg.pop("scenario")
    dt = cfg.pop("dt", DT)
    return request.param, scenario, dt, cfg, oracle(scenario, dt, **cfg)


def test_nondefault_config_changes_oracle(config_case):
    """The options really are exercised (else agreement would prove nothing)."""
    name, scenario, dt, cfg, ref = config_case
    if "tau_max" in cfg:
        assert ref["max_torque"][0] == pytest.approx(cfg["tau_max"])
        assert np.all(ref["max_torque"] <= cfg["tau_max"] * (1 + 1e-15))
    base = oracle(scenario, dt, **({"T": cfg["T"]} if "T" in cfg else {}))
    assert np.all(np.abs(ref["fitness"][:2] / base["fitness"][:2] - 1) > 1e-3), name


def test_nondefault_config_x64_matches_oracle(api, config_case):
    name, scenario, dt, cfg, ref = config_case
    with x64():
        got = as_numpy(api.evaluate(GAINS, scenario, dt, **cfg))
    assert_x64_close(got, ref, name)


def test_nondefault_config_float32_matches_oracle(api, config_case):
    name, scenario, dt, cfg, ref = config_case
    got = as_numpy(api.evaluate(GAINS, scenario, dt, **cfg))
    assert_f32_close(got, ref, name)


# ------------------------------------------------------------------------------------------------
# Window edges (disturbance pulses, peak-error window), in x64 on contracting gain sets
# ------------------------------------------------------------------------------------------------

def test_disturbance_window_edges_match_oracle(api):
    """At rest on the fixed point, short pulses: torque is exactly 0 until the u pulse (on for
    1 <= t < 1.5) has acted once; the whole series, through both pulses' ends, matches."""
    dist = dict(u_amp=3.5, u_start=1.0, u_end=1.5, w_amp=7.0, w_start=2.0, w_end=2.25)
    kw = dict(T=3.0, start=(2.0, 2.0, 0.0), disturbance=dist)
    ref = simulate_numpy(GAINS[0], "fixed_point", dt=DT, record=True, **kw)
    with x64():
        traj = api.simulate(GAINS[0], "fixed_point", DT, **kw)
        series = {k: np.asarray(getattr(traj, k)) for k in SERIES}
    assert np.all(series["tau_r"][:201] == 0.0) and series["tau_r"][201] != 0.0
    assert series["u"][201] == pytest.approx(3.5 * DT, rel=1e-12)
    for k in SERIES:
        np.testing.assert_allclose(series[k], ref[k][:, 0], rtol=1e-9, atol=1e-12, err_msg=k)


def test_peak_window_starts_at_15s(api):
    """Fixed point, no disturbance, low gains: the error decreases monotonically, so the peak is
    the error at the first step with t >= 15 s (n = 3000); one step later it is 3e-3 smaller."""
    kw = dict(T=16.0, disturbance=False)
    ref = simulate_numpy(GAINS[4], "fixed_point", dt=DT, record=True, **kw)
    d = ref["distance_error"][:, 0]
    assert ref["peak_error"][0] == d[3000] and d[3000] > d[3001] * (1 + 1e-3) > d[3001]
    with x64():
        got = as_numpy(api.evaluate(GAINS[4:5], "fixed_point", DT, **kw))
    assert_metrics_close(got, {k: ref[k] for k in METRIC_NAMES + ("diverged",)},
                         RTOL64, ATOL64, "peak window")


# ------------------------------------------------------------------------------------------------
# simulate(): time series
# ------------------------------------------------------------------------------------------------

SERIES = ("t", "x", "y", "psi", "u", "omega", "x_d", "y_d", "tau_r", "tau_l", "distance_error")
EVERY = 250  # does not divide N = 12600: 51 samples, n = 0, 250, ..., 12500


@pytest.fixture(scope="module")
def recorded():
    return simulate_numpy(GAINS[0], "scenario1", dt=DT, record=True)


def test_simulate_x64_time_series_match_oracle(api, recorded):
    N = round(63.0 / DT)
    with x64():
        traj = api.simulate(GAINS[0], "scenario1", DT, every=EVERY)
        series = {k: np.asarray(getattr(traj, k)) for k in SERIES}
        met = as_numpy(traj.metrics)
    n_samples = math.ceil(N / EVERY)
    for k in SERIES:
        assert series[k].shape == (n_samples,), (k, series[k].shape)
        want = recorded[k][::EVERY, 0]
        np.testing.assert_allclose(series[k], want, rtol=1e-8, atol=1e-10, err_msg=k)
    np.testing.assert_allclose(series["t"][:3], [0.0, EVERY * DT, 2 * EVERY * DT], rtol=1e-12)
    ref0 = {k: recorded[k][:1] for k in METRIC_NAMES}
    ref0["diverged"] = recorded["diverged"][:1]
    assert_metrics_close({k: np.atleast_1d(v) for k, v in met.items()}, ref0, RTOL64, ATOL64,
                         "simulate.metrics")


def test_simulate_float32_time_series_match_oracle(api, recorded):
    traj = api.simulate(GAINS[0], "scenario1", DT, every=1)
    N = round(63.0 / DT)
    idx = np.array([0, 1, 2, 100, 2000, 4100, 8050, N - 1])  # start, transient, pulses, end
    # float32: states to ~1e-4 (m, rad, m/s, rad/s); torques to 0.25 N m (sign chatter, see
    # module docstring), the first steps' torques are deterministic and must agree tightly.
    tol = dict(t=1e-6, x=1e-4, y=1e-4, psi=1e-4, u=1e-4, omega=1e-3, x_d=1e-6, y_d=1e-6,
               distance_error=1e-4, tau_r=0.25, tau_l=0.25)
    for k in SERIES:
        s = np.asarray(getattr(traj, k), dtype=np.float64)
        assert s.shape == (N,), (k, s.shape)
        np.testing.assert_allclose(s[idx], recorded[k][idx, 0], rtol=1e-3, atol=tol[k],
                                   err_msg=k)
        if k in ("tau_r", "tau_l"):
            np.testing.assert_allclose(s[:3], recorded[k][:3, 0], rtol=1e-4, err_msg=k)
