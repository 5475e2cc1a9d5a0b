"""The dynamic controllers of docs/model.md#controllers (smc, pid, tuned kinematic constants, model
mismatch) against the independent float64 NumPy oracle in tests/numpy_controllers.py.

What is checked:

* the controller registry: gain names, order and default bounds of section 14;
* ``smc`` and ``pid`` against the oracle on all three scenarios, without and with a torque limit
  that saturates (tau_max = 3 N m; max_torque == 3 is asserted), T = 25 s (so the u pulse at
  20-22 s and the peak window from 15 s are in), four gain vectors per call, every metric:
  float32 at rtol 1e-3, x64 at rtol 1e-8;
* pid anti-windup: with the limit, the oracle without anti-windup differs from ieho_jax by far
  more than the tolerance (while the oracle with it matches, above), and a strongly wound-up case
  (fixed point, tau_max = 2, Ki >= 300) settles with anti-windup and does not without it; the JAX
  time series follow the anti-windup oracle;
* phi -> 0: ``smc`` with phi = 1e-8 equals an oracle using sign(S) (phi = 1e-4 and 0.5 do not);
* Ki = Kd = 0: ``pid`` equals an oracle written directly as U = (ref_dot + Kp e)/g;
* ``tuned`` with kinematic constants (section 15): same result as passing them as
  ``kinematic=``, and as the oracle; columns follow the ``tuned`` order; gains that are not tuned
  come from ``gains``;
* bad names and bounds raise one-line ValueErrors before anything compiles;
* model mismatch (section 16): the plant uses the perturbed m_c, I_c, b, the controller the
  nominal g1, g2 -- matched against the oracle, and shown to differ from a fully perturbed
  robot.

Tolerances.  In x64 JAX and the oracle agree to ~1e-14 relative on every metric here (measured),
hence rtol 1e-8.  The gain sets are chosen so that the loop is not chaotic: for ``smc`` the
boundary layer is stable in discrete time (K*dt/phi <= 1; with K*dt/phi >> 1, e.g. K = 20,
phi = 0.01, the chatter inside the layer is chaotic and x64 agreement drops to ~1e-3).  In
float32 the oracle run in float32 (dtype=np.float32) moves the metrics by the same amounts as
ieho_jax does: < 2e-4 relative, except the small distances (final_error ~1e-4 m, peak_error
~1e-3 m), which move by up to 2e-6 m; hence rtol 1e-3 with an absolute floor of 1e-5 m on those
two.  Every effect tested (anti-windup, limit, kinematic constants, mismatch, phi) changes the
metrics by > 1e-2 relative.
"""

from __future__ import annotations

import numpy as np
import pytest
from compile_events import traces
from numpy_controllers import simulate_controller_numpy
from numpy_model import DHAOUADI, METRIC_NAMES, SCENARIOS, simulate_numpy
from precision import x64

jax = pytest.importorskip("jax")

DT = 5e-3
T_MAIN = 25.0    # includes the u pulse (20-22 s) and 10 s of the peak window (t >= 15 s)
TAU = 3.0        # N m: saturates rows 0, 2, 3 of SMC_GAINS and rows 0, 1, 2 of PID_GAINS

GAINS = {
    # c, K, phi: K*dt/phi <= 1 (non-chaotic boundary layer)
    "smc": np.array([[5.0, 5.0, 0.05], [2.0, 1.0, 0.2], [10.0, 8.0, 0.1], [20.0, 10.0, 0.05]]),
    # Kp, Ki, Kd
    "pid": np.array([[20.0, 50.0, 0.0], [5.0, 5.0, 0.05], [50.0, 200.0, 0.2], [2.0, 0.0, 0.0]]),
}
SATURATING = {"smc": np.array([0, 2, 3]), "pid": np.array([0, 1, 2])}

RTOL32 = 1e-3
ATOL32 = dict.fromkeys(METRIC_NAMES, 1e-7) | dict(peak_error=1e-5, final_error=1e-5)
RTOL64 = 1e-8
ATOL64 = 1e-12

MISMATCH = {"m_c": 1.2, "I_c": 0.8, "b": 1.02}


_ORACLE_CACHE = {}


def oracle(controller, values, scenario, T=T_MAIN, **kw):
    """simulate_controller_numpy(...), memoised within this module (the slow part)."""
    values = np.asarray(values, dtype=np.float64)
    key = (controller, values.tobytes(), values.shape, scenario, T, repr(sorted(kw.items())))
    if key not in _ORACLE_CACHE:
        _ORACLE_CACHE[key] = simulate_controller_numpy(controller, values, scenario, dt=DT,
                                                       T=T, **kw)
    return _ORACLE_CACHE[key]


@pytest.fixture(scope="module")
def api():
    import ieho_jax
    return ieho_jax


def as_numpy(metrics):
    out = {k: np.asarray(metrics[k]) for k in METRIC_NAMES}
    out["diverged"] = np.asarray(metrics["diverged"])
    return out


def evaluate(api, values, scenario, *, use_x64=False, T=T_MAIN, **kw):
    if use_x64:
        with x64():
            got = as_numpy(api.evaluate(values, scenario, DT, T=T, **kw))
        assert got["fitness"].dtype == np.float64
        return got
    got = as_numpy(api.evaluate(values, scenario, DT, T=T, **kw))
    assert got["fitness"].dtype == np.float32
    return got


def assert_metrics_close(got, ref, rtol, atol, label=""):
    assert np.array_equal(got["diverged"].astype(bool), ref["diverged"]), (label, "diverged")
    assert not np.any(ref["diverged"]), label
    for k in METRIC_NAMES:
        a = atol[k] if isinstance(atol, dict) else atol
        g = np.asarray(got[k], dtype=np.float64)
        assert g.shape == ref[k].shape, (label, k, g.shape, ref[k].shape)
        np.testing.assert_allclose(g, ref[k], rtol=rtol, atol=a, err_msg=f"{label} {k}")


def assert_f32_close(got, ref, label=""):
    assert_metrics_close(got, ref, RTOL32, ATOL32, label)


def assert_x64_close(got, ref, label=""):
    assert_metrics_close(got, ref, RTOL64, ATOL64, label)


def rel_diff(a, b):
    return np.abs(np.asarray(a, dtype=np.float64) / np.asarray(b, dtype=np.float64) - 1.0)


def settle_time(distance_error, threshold):
    """(P,) time after which distance_error ((N, P) series) stays <= threshold; N*dt if never."""
    above = np.asarray(distance_error) > threshold
    n = above.shape[0]
    last = np.where(above.any(0), n - 1 - np.argmax(above[::-1], axis=0), -1)
    return (last + 1) * DT


# ------------------------------------------------------------------------------------------------
# The registry and the oracle itself
# ------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("name, bounds", [
    ("stsm", (("k1", 0.01, 30.0), ("lam", 0.01, 30.0), ("k2", 0.0, 1.0))),
    ("smc", (("c", 0.01, 30.0), ("K", 0.01, 30.0), ("phi", 0.001, 1.0))),
    ("pid", (("Kp", 0.01, 100.0), ("Ki", 0.0, 500.0), ("Kd", 0.0, 1.0))),
])
def test_controller_gains_and_default_bounds(name, bounds):
    from ieho_jax.physics.controllers import get_controller
    gains = get_controller(name).gains
    assert tuple((g.name, g.lower, g.upper) for g in gains) == bounds
    for g in gains:
        assert g.lower <= g.default <= g.upper, g


def test_oracle_stsm_equals_numpy_model():
    """The generalised oracle reduces to tests/numpy_model.py for stsm (same step order)."""
    g = np.array([[23.740, 16.843, 4.889e-4], [4.759, 3.791, 0.416]])
    for kw in ({}, dict(tau_max=5.0)):
        a = simulate_numpy(g, "scenario2", dt=DT, T=8.0, **kw)
        b = simulate_controller_numpy("stsm", g, "scenario2", dt=DT, T=8.0, **kw)
        for k in METRIC_NAMES + ("diverged",):
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)


# ------------------------------------------------------------------------------------------------
# 1. smc and pid against the oracle, all scenarios, with and without a torque limit
# ------------------------------------------------------------------------------------------------

@pytest.fixture(scope="module", params=[(c, s) for c in ("smc", "pid") for s in SCENARIOS],
                ids=lambda p: f"{p[0]}-{p[1]}")
def main_case(request):
    controller, scenario = request.param
    g = GAINS[controller]
    return (controller, scenario, oracle(controller, g, scenario),
            oracle(controller, g, scenario, tau_max=TAU))


def test_oracle_cases_exercise_the_options(main_case):
    """The limit saturates (max_torque == limit) and changes the result; the u pulse acts."""
    controller, scenario, free, limited = main_case
    sat = SATURATING[controller]
    assert np.all(free["max_torque"][sat] > TAU)
    np.testing.assert_array_equal(limited["max_torque"][sat], TAU)
    assert np.all(limited["max_torque"] <= TAU)
    assert np.all(rel_diff(limited["fitness"][sat], free["fitness"][sat]) > 5 * RTOL32)
    assert np.all(free["peak_error"] > 0)
    if scenario == "scenario1":
        calm = oracle(controller, GAINS[controller], scenario, disturbance=False)
        assert np.all(rel_diff(free["effort"], calm["effort"]) > 1e-2)


@pytest.mark.parametrize("limit", [None, TAU], ids=["free", "limited"])
def test_float32_matches_oracle(api, main_case, limit):
    controller, scenario, free, limited = main_case
    ref = free if limit is None else limited
    got = evaluate(api, GAINS[controller], scenario, controller=controller, tau_max=limit)
    assert_f32_close(got, ref, f"{controller} {scenario} tau_max={limit}")


@pytest.mark.parametrize("limit", [None, TAU], ids=["free", "limited"])
def test_x64_matches_oracle(api, main_case, limit):
    controller, scenario, free, limited = main_case
    ref = free if limit is None else limited
    got = evaluate(api, GAINS[controller], scenario, use_x64=True, controller=controller,
                   tau_max=limit)
    assert_x64_close(got, ref, f"{controller} {scenario} tau_max={limit}")


# ------------------------------------------------------------------------------------------------
# 2. + 5. pid anti-windup
# ------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("scenario", SCENARIOS)
def test_pid_limit_acts_through_anti_windup(api, scenario):
    """With the limit, JAX matches the anti-windup oracle (test above) and is far from the
    oracle without anti-windup on the rows that saturate; rows that never saturate agree with
    both (anti-windup is a no-op there)."""
    g = GAINS["pid"]
    sat = SATURATING["pid"]
    windup = oracle("pid", g, scenario, tau_max=TAU, anti_windup=False)
    with_aw = oracle("pid", g, scenario, tau_max=TAU)
    got = evaluate(api, g, scenario, controller="pid", tau_max=TAU)
    # measured: fitness differs by 0.6-9 %, the worst metric of each row by 9-70 %
    assert np.all(rel_diff(got["fitness"][sat], windup["fitness"][sat]) > 3 * RTOL32)
    worst = np.max([rel_diff(got[k][sat], windup[k][sat]) for k in METRIC_NAMES], axis=0)
    assert np.all(worst > 30 * RTOL32), worst
    assert np.all(rel_diff(got["fitness"][sat], with_aw["fitness"][sat]) < RTOL32)
    free = np.setdiff1d(np.arange(len(g)), sat)
    for k in METRIC_NAMES:
        np.testing.assert_array_equal(windup[k][free], with_aw[k][free], err_msg=k)


def test_pid_anti_windup_recovers_from_saturation(api):
    """Fixed point from rest, tau_max = 2 N m, large Ki: without anti-windup the wound-up
    integrals keep the wheels saturated and the robot never settles; with it, the error stays
    below 5 cm after ~8 s.  ieho_jax's time series follow the anti-windup oracle."""
    g = np.array([[20.0, 300.0, 0.0], [10.0, 500.0, 0.0], [40.0, 500.0, 0.1]])
    kw = dict(T=15.0, tau_max=2.0, record=True)
    aw = oracle("pid", g, "fixed_point", **kw)
    windup = oracle("pid", g, "fixed_point", anti_windup=False, **kw)
    t_aw = settle_time(aw["distance_error"], 0.05)
    t_windup = settle_time(windup["distance_error"], 0.05)
    assert np.all(t_aw < 9.0), t_aw
    assert np.all(t_windup > 15.0 - DT / 2), t_windup  # never settles within the run
    assert np.all(windup["final_error"] > 100 * aw["final_error"])
    assert np.all(aw["saturated"].sum(0) < 100)           # a short saturation episode ...
    assert np.all(windup["saturated"].sum(0) > 1000)      # ... against a persistent one

    traj = api.simulate(g, "fixed_point", DT, controller="pid", T=15.0, tau_max=2.0)
    tol = dict(x=1e-4, y=1e-4, u=1e-4, omega=1e-3, tau_r=1e-3, tau_l=1e-3, distance_error=1e-4)
    for k, atol in tol.items():
        s = np.asarray(getattr(traj, k), dtype=np.float64)
        assert s.shape == aw[k].shape, (k, s.shape)
        np.testing.assert_allclose(s, aw[k], rtol=1e-3, atol=atol, err_msg=k)
        assert np.max(np.abs(s - windup[k])) > 100 * atol, k
    np.testing.assert_allclose(settle_time(np.asarray(traj.distance_error), 0.05), t_aw,
                               atol=2 * DT)


# ------------------------------------------------------------------------------------------------
# 3. smc: phi -> 0 gives sign(S)
# ------------------------------------------------------------------------------------------------

def test_smc_small_phi_approaches_sign(api):
    """For phi below every |S_n| of the sign(S) run the two rollouts coincide; phi = 1e-10 is
    such a phi here (asserted: oracle smc(1e-10) == oracle sign, bit for bit), phi = 1e-4 is not
    quite (the band |S| < phi is visited: fitness 4 % away), phi = 0.5 is a different law (no
    chatter: 45-98 % less effort).  Scenario 2, T = 25 s, includes the u pulse."""
    base = np.array([[5.0, 5.0], [2.0, 1.0], [10.0, 8.0], [1.0, 3.0]])
    phis = (1e-10, 1e-4, 0.5)
    with_phi = {p: np.column_stack([base, np.full(len(base), p)]) for p in phis}
    sign = oracle("smc_sign", with_phi[0.5], "scenario2")  # phi column unused
    sat = {p: oracle("smc", v, "scenario2") for p, v in with_phi.items()}

    for k in METRIC_NAMES:  # the oracle's own limit
        np.testing.assert_array_equal(sat[1e-10][k], sign[k], err_msg=k)
    assert np.max(rel_diff(sat[1e-4]["fitness"], sign["fitness"])) > 10 * RTOL32
    assert np.all(sat[0.5]["effort"] < 0.6 * sign["effort"])

    got64 = evaluate(api, with_phi[1e-10], "scenario2", use_x64=True, controller="smc")
    assert_x64_close(got64, sign, "x64 phi=1e-10 vs sign")
    got32 = evaluate(api, with_phi[1e-10], "scenario2", controller="smc")
    assert_f32_close(got32, sign, "f32 phi=1e-10 vs sign")
    big = evaluate(api, with_phi[0.5], "scenario2", controller="smc")
    assert_f32_close(big, sat[0.5], "f32 phi=0.5")
    assert np.all(big["effort"] < 0.6 * sign["effort"])


# ------------------------------------------------------------------------------------------------
# 4. pid with Ki = Kd = 0 is P + feed-forward
# ------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("scenario, limit", [("scenario2", None), ("fixed_point", TAU)])
def test_pid_without_i_and_d_is_p_plus_feedforward(api, scenario, limit):
    kp = np.array([1.0, 5.0, 20.0, 60.0])
    values = np.column_stack([kp, np.zeros(4), np.zeros(4)])
    ref = oracle("p_ff", kp[:, None], scenario, tau_max=limit)
    full = oracle("pid", values, scenario, tau_max=limit)
    for k in METRIC_NAMES:  # the oracle's pid law reduces to it exactly
        np.testing.assert_array_equal(full[k], ref[k], err_msg=k)
    if limit is not None:
        assert np.any(ref["max_torque"] == limit)
    assert_x64_close(evaluate(api, values, scenario, use_x64=True, controller="pid",
                              tau_max=limit), ref, "x64")
    assert_f32_close(evaluate(api, values, scenario, controller="pid", tau_max=limit), ref,
                     "f32")


# ------------------------------------------------------------------------------------------------
# 6. tuning kinematic constants (section 15)
# ------------------------------------------------------------------------------------------------

KIN_VALUES = np.array([  # Kp, Ki, Kd, k_x, k_y
    [20.0, 50.0, 0.05, 0.3, 1.2],
    [5.0, 5.0, 0.0, 2.0, 0.1],
    [50.0, 200.0, 0.2, 4.0, 4.5],
    [2.0, 0.0, 0.0, 0.6, 0.6],  # the default constants
])


def test_tuned_kinematic_equals_kinematic_option(api):
    """Tuned k_x, k_y (one pair per row) == the same constants through kinematic= (one call per
    row, the row repeated to P = 4), == the oracle; rows 0-2 differ from the default constants,
    row 3 has them."""
    tuned = ("Kp", "Ki", "Kd", "k_x", "k_y")
    got = evaluate(api, KIN_VALUES, "scenario1", controller="pid", tuned=tuned)
    for i, row in enumerate(KIN_VALUES):
        one = evaluate(api, np.tile(row[:3], (4, 1)), "scenario1", controller="pid",
                       kinematic={"k_x": float(row[3]), "k_y": float(row[4])})
        for k in METRIC_NAMES:
            np.testing.assert_allclose(got[k][i], one[k][0], rtol=2e-6, atol=1e-9,
                                       err_msg=f"row {i} {k}")
    ref = oracle("pid", KIN_VALUES, "scenario1", tuned=tuned)
    assert_f32_close(got, ref, "tuned k_x, k_y")
    assert_x64_close(evaluate(api, KIN_VALUES, "scenario1", use_x64=True, controller="pid",
                              tuned=tuned), ref, "tuned k_x, k_y (x64)")
    default = oracle("pid", KIN_VALUES[:, :3], "scenario1")
    assert np.all(rel_diff(ref["fitness"][:3], default["fitness"][:3]) > 1e-2)  # they matter
    for k in METRIC_NAMES:
        np.testing.assert_array_equal(ref[k][3], default[k][3], err_msg=k)


def test_tuned_columns_follow_tuned_order(api):
    """smc with tuned = (l_x, c, l_y): columns mixed, K and phi at their kinematic= values."""
    T = 8.0
    values = np.array([[0.3, 5.0, 1.5], [1.8, 2.0, 0.1], [0.05, 10.0, 0.6]])
    tuned = ("l_x", "c", "l_y")
    gains = {"K": 8.0, "phi": 0.1}
    from ieho_jax.sim.task import make_task
    task = make_task(controller="smc", tuned=tuned, gains=gains)
    ref = oracle("smc", values, "scenario2", T=T, tuned=tuned, gains=gains)
    assert_x64_close(evaluate(api, values, "scenario2", use_x64=True, T=T, task=task), ref,
                     "tuned (l_x, c, l_y)")


PID_FIXED = {"Kp": 20.0, "Ki": 50.0, "Kd": 0.05}
KX_ONLY = np.array([[0.3], [2.0], [4.5]])


def test_tuned_kinematic_only_with_fixed_gains_task(api):
    """tuned = (k_x,) with the controller gains fixed through make_task(gains=...)."""
    from ieho_jax.sim.task import make_task
    T = 10.0
    task = make_task(controller="pid", tuned=("k_x",), gains=PID_FIXED)
    ref = oracle("pid", KX_ONLY, "scenario1", T=T, tuned=("k_x",), gains=PID_FIXED)
    assert_f32_close(evaluate(api, KX_ONLY, "scenario1", T=T, task=task), ref, "k_x only")
    assert np.all(np.abs(np.diff(ref["fitness"])) > 1e-2 * ref["fitness"][0])


def test_tuned_kinematic_only_with_gains_keyword(api):
    """Same through evaluate(values, ..., tuned=("k_x",), gains={...}) (the documented call)."""
    T = 10.0
    ref = oracle("pid", KX_ONLY, "scenario1", T=T, tuned=("k_x",), gains=PID_FIXED)
    got = evaluate(api, KX_ONLY, "scenario1", T=T, controller="pid", tuned=("k_x",),
                   gains=PID_FIXED)
    assert_f32_close(got, ref, "k_x only, gains=")


# ------------------------------------------------------------------------------------------------
# 7. bad names and bounds
# ------------------------------------------------------------------------------------------------

BAD = [
    (dict(controller="pid", tuned=("Kp", "Kq")), r"unknown tuned parameter 'Kq'"),
    (dict(controller="smc", tuned=("c", "k1")), r"unknown tuned parameter 'k1'"),
    (dict(controller="pid", tuned=("a",)), r"unknown tuned parameter 'a'"),
    (dict(controller="pid", tuned=("Kp", "Kp")), r"repeats"),
    (dict(controller="pid", tuned=("k_x", "Ki", "k_x")), r"repeats"),
    (dict(controller="smc", bounds={"phi": (0.0, 1.0)}), r"phi.*> 0"),
    (dict(controller="smc", bounds={"phi": (-0.1, 1.0)}), r"phi.*> 0"),
    (dict(controller="smc", bounds={"c": (-1.0, 1.0)}), r"c.*>= 0"),
    (dict(controller="pid", bounds={"Ki": (-1.0, 1.0)}), r"Ki.*>= 0"),
    (dict(controller="pid", bounds={"Kd": (-0.5, 1.0)}), r"Kd.*>= 0"),
    (dict(controller="pid", tuned=("Kp", "k_x"), bounds={"k_x": (0.0, 1.0)}), r"k_x.*> 0"),
    (dict(controller="smc", tuned=("l_y",), bounds={"l_y": (-1.0, 1.0)}), r"l_y.*> 0"),
    (dict(controller="pid", bounds={"Kp": (2.0, 1.0)}), r"lower < upper"),
    (dict(controller="pid", bounds={"Kp": (1.0, 1.0)}), r"lower < upper"),
    (dict(controller="pid", tuned=("Kp",), bounds={"Ki": (1.0, 2.0)}), r"not tuned"),
    (dict(controller="pidx"), r"unknown controller 'pidx'"),
]


@pytest.mark.parametrize("where", ["make_task", "evaluate"])
@pytest.mark.parametrize("options, match", BAD, ids=[m for _, m in BAD])
def test_bad_names_and_bounds_fail_clearly(api, where, options, match):
    from ieho_jax.sim.task import make_task

    before = traces("evaluate_jit")
    with pytest.raises(ValueError, match=match) as info:
        if where == "make_task":
            make_task(**options)
        else:
            d = len(options.get("tuned", (0, 0, 0)))
            api.evaluate(np.ones((2, d)), "scenario1", DT, T=0.1, **options)
    assert "\n" not in str(info.value)
    assert traces("evaluate_jit") == before  # nothing compiled


@pytest.mark.parametrize("controller, gains, match", [
    ("smc", {"phi": 0.0}, r"phi.*> 0"),
    ("smc", {"phi": -1.0}, r"phi.*> 0"),
    ("pid", {"Ki": -1.0}, r"Ki.*>= 0"),
    ("pid", {"Kx": 1.0}, r"unknown gain 'Kx'"),
])
def test_bad_fixed_gains_fail_clearly(controller, gains, match):
    """Values of the gains that are not tuned (tuned = a kinematic constant) are checked too."""
    from ieho_jax.sim.task import make_task
    with pytest.raises(ValueError, match=match) as info:
        make_task(controller=controller, tuned=("k_x",), gains=gains)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("row, match", [([5.0, 5.0, 0.0], r"phi.*> 0"),
                                        ([5.0, 5.0, -0.1], r"phi.*> 0"),
                                        ([-1.0, 5.0, 0.1], r"c.*>= 0")])
def test_bad_values_fail_clearly(api, row, match):
    """evaluate accepts any phi > 0 (bounds only constrain tuning), not phi <= 0."""
    with pytest.raises(ValueError, match=match) as info:
        api.evaluate(np.array([row, [5.0, 5.0, 0.1]]), "scenario1", DT, T=0.1, controller="smc")
    assert "\n" not in str(info.value)


# ------------------------------------------------------------------------------------------------
# 8. model mismatch (section 16)
# ------------------------------------------------------------------------------------------------

def _has_mismatch():
    from ieho_jax.sim.task import make_task
    try:
        make_task(controller="pid", mismatch={"m_c": 1.1})
    except TypeError as e:
        if "unknown task option" in str(e):
            return False
        raise
    return True


needs_mismatch = pytest.mark.skipif(not _has_mismatch(),
                                    reason="ieho_jax has no mismatch= task option yet")


@needs_mismatch
@pytest.mark.parametrize("controller", ["pid", "smc"])
@pytest.mark.parametrize("limit", [None, TAU], ids=["free", "limited"])
def test_mismatch_plant_perturbed_controller_nominal(api, controller, limit):
    g = GAINS[controller]
    ref = oracle(controller, g, "scenario1", mismatch=MISMATCH, tau_max=limit)
    robot = {k: DHAOUADI[k] * f for k, f in MISMATCH.items()}
    informed = oracle(controller, g, "scenario1", robot=robot, tau_max=limit)  # g1, g2 perturbed
    nominal = oracle(controller, g, "scenario1", tau_max=limit)
    got = evaluate(api, g, "scenario1", controller=controller, tau_max=limit, mismatch=MISMATCH)
    assert_f32_close(got, ref, "mismatch f32")
    assert_x64_close(evaluate(api, g, "scenario1", use_x64=True, controller=controller,
                              tau_max=limit, mismatch=MISMATCH), ref, "mismatch x64")
    for other in (informed, nominal):
        # measured: worst metric of each row 0.9-110 % away (least for heavily saturated rows)
        worst = np.max([rel_diff(got[k], other[k]) for k in METRIC_NAMES], axis=0)
        assert np.all(worst > 5 * RTOL32), worst
    # sanity: the fully perturbed robot (controller informed) is what robot= gives
    assert_f32_close(evaluate(api, g, "scenario1", controller=controller, tau_max=limit,
                              robot=robot), informed, "robot=")


@needs_mismatch
def test_mismatch_single_factor_and_identity(api):
    g = GAINS["pid"]
    ref = oracle("pid", g, "scenario2", mismatch={"b": 0.9})
    assert_x64_close(evaluate(api, g, "scenario2", use_x64=True, controller="pid",
                              mismatch={"b": 0.9}), ref, "b only")
    same = evaluate(api, g, "scenario2", use_x64=True, controller="pid",
                    mismatch={"m_c": 1.0, "I_c": 1.0, "b": 1.0})
    assert_x64_close(same, oracle("pid", g, "scenario2"), "identity mismatch")
    nominal = oracle("pid", g, "scenario2")
    worst = np.max([rel_diff(ref[k], nominal[k]) for k in METRIC_NAMES], axis=0)
    assert np.all(worst > 10 * RTOL32), worst  # b alone matters
