"""The PID's derivative filter (docs/model.md#pid_controller): the constant ``Tf`` (s) of
:class:`ieho_jax.physics.PIDParams` filters the backward difference of the error,
d[n] = d[n-1] + Ts / (Tf + Ts) (ė_raw[n] − d[n-1]), d = 0 at the first step.

* ``Tf = 0`` (the default, the contract's law) is bit for bit the unfiltered law: the same
  metrics as a controller written here with the earlier law verbatim, and as ``Tf`` not given;
  the task's config (and run id) do not mention it.
* ``Tf > 0`` against the independent float64 NumPy oracles (tests/numpy_controllers.py single
  rate with a saturating torque limit, tests/numpy_sampled.py at control_dt = 2 dt with a delay
  and noise) to 1e-9 relative in x64; the filter changes the metrics by far more than that.
* ``Tf < 0`` (and a non-number) is refused in one line naming Tf, before anything compiles.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pytest
from numpy_controllers import simulate_controller_numpy
from numpy_model import METRIC_NAMES
from numpy_sampled import samples_per_control, simulate_sampled_numpy
from precision import x64

jax = pytest.importorskip("jax")
jnp = jax.numpy

DT = 5e-3
T = 4.0
# Kp, Ki, Kd: derivative action large enough that the filter matters
GAINS = np.array([[20.0, 50.0, 0.3], [10.0, 20.0, 0.1], [50.0, 200.0, 0.8]])
RTOL64 = 1e-9


@pytest.fixture(scope="module")
def api():
    import ieho_jax
    return ieho_jax


def as_numpy(metrics):
    out = {k: np.asarray(metrics[k], dtype=np.float64) for k in METRIC_NAMES}
    out["diverged"] = np.asarray(metrics["diverged"]).astype(bool)
    return out


def assert_close(got, ref, rtol, label=""):
    assert not np.any(ref["diverged"]), label
    assert np.array_equal(got["diverged"], ref["diverged"]), label
    for k in METRIC_NAMES:
        if k == "peak_error" and np.all(np.isnan(ref[k])):
            assert np.all(np.isnan(got[k])), (label, k)
            continue
        np.testing.assert_allclose(got[k], ref[k], rtol=rtol, atol=1e-12, err_msg=f"{label} {k}")


# ---------------------------------------------------------------------------- Tf = 0: bitwise


class _EarlierState(NamedTuple):
    int_e_v: jnp.ndarray
    int_e_w: jnp.ndarray
    prev_e_v: jnp.ndarray
    prev_e_w: jnp.ndarray
    started: jnp.ndarray


def _earlier_pid_law(gains, inp, state, ctx):
    """The PID law before the filter existed, verbatim."""
    from ieho_jax.physics.controllers import wheel_torques
    kp, ki, kd = gains
    inv_dt = 1.0 / ctx.dt
    de_v = state.started * (inp.e_v - state.prev_e_v) * inv_dt
    de_w = state.started * (inp.e_w - state.prev_e_w) * inv_dt
    u1 = (inp.u_ref_dot + kp * inp.e_v + ki * state.int_e_v + kd * de_v) * ctx.inv_g1
    u2 = (inp.w_ref_dot + kp * inp.e_w + ki * state.int_e_w + kd * de_w) * ctx.inv_g2
    tau_r, tau_l = wheel_torques(u1, u2)
    saturated = jnp.maximum(jnp.abs(tau_r), jnp.abs(tau_l)) > ctx.tau_max
    integrate = jnp.where(saturated, 0.0, ctx.dt)
    next_state = _EarlierState(state.int_e_v + inp.e_v * integrate,
                               state.int_e_w + inp.e_w * integrate, inp.e_v, inp.e_w,
                               jnp.ones_like(state.started))
    return u1, u2, next_state


@pytest.mark.parametrize("objective", ["paper", "realistic", "hardware"])
def test_tf_zero_is_the_unfiltered_law_bit_for_bit(api, objective):
    from ieho_jax.physics.controllers import PID, Controller, zeros_init
    earlier = Controller("pid_earlier", PID.gains, zeros_init(_EarlierState), _earlier_pid_law)
    kw = dict(T=T, objective=objective, key=3, backend="xla")
    default = api.evaluate(GAINS, controller="pid", **kw)
    zero = api.evaluate(GAINS, controller="pid", controller_params={"Tf": 0.0}, **kw)
    ref = api.evaluate(GAINS, controller=earlier, **kw)
    filtered = api.evaluate(GAINS, controller="pid", controller_params={"Tf": 0.02}, **kw)
    for k in METRIC_NAMES:
        a, b, r = (np.asarray(m[k]) for m in (default, zero, ref))
        assert a.tobytes() == r.tobytes(), (objective, k, a, r)
        assert b.tobytes() == r.tobytes(), (objective, k, b, r)
    assert not np.allclose(np.asarray(filtered["fitness"]), np.asarray(ref["fitness"]),
                           rtol=1e-4)


def test_tf_is_written_only_when_set(api):
    task = api.make_task(controller="pid", objective="realistic")
    assert task.controller_params.Tf == 0.0
    config = task.to_config()
    assert config["controller_params"] == {}  # as earlier versions wrote it
    assert api.make_task(controller="pid", controller_params={"Tf": 0.0}).to_config() == \
        api.make_task(controller="pid").to_config()
    filtered = task.replace(controller_params={"Tf": 0.02})
    assert filtered.to_config()["controller_params"] == {"Tf": 0.02}
    assert api.make_task(filtered.to_config()).controller_params.Tf == 0.02
    assert api.make_task(config).controller_params.Tf == 0.0
    stsm = api.make_task().to_config()["controller_params"]
    assert stsm == {"k2_sign": 1.0}  # other controllers' constants are written as before


@pytest.mark.parametrize("bad", [-0.01, -1e-12, float("nan"), float("inf"), "0.1", True])
def test_negative_or_non_finite_tf_is_refused(api, bad):
    from ieho_jax.physics import PID, PIDParams
    from ieho_jax.physics.controllers import check_controller
    with pytest.raises((ValueError, TypeError), match="Tf") as info:
        api.make_task(controller="pid", controller_params={"Tf": bad})
    assert info.value.parameter == "controller_params"
    with pytest.raises(ValueError, match="Tf"):  # a controller value declaring it
        check_controller(PID._replace(name="pid_bad", default_params=PIDParams(Tf=-0.01)))


# ---------------------------------------------------------------------------- Tf > 0: oracles


@pytest.mark.parametrize("tf", [0.01, 0.05])
def test_filtered_pid_matches_the_single_rate_oracle(api, tf):
    kw = dict(T=T, tau_max=3.0)  # the limit saturates (anti-windup exercised)
    with x64():
        got = as_numpy(api.evaluate(GAINS, "scenario1", DT, controller="pid",
                                    controller_params={"Tf": tf}, **kw))
    assert got["fitness"].dtype == np.float64
    ref = simulate_controller_numpy("pid", GAINS, "scenario1", dt=DT, Tf=tf, **kw)
    raw = simulate_controller_numpy("pid", GAINS, "scenario1", dt=DT, **kw)
    assert ref["max_torque"].max() == pytest.approx(3.0, rel=1e-12)
    assert np.all(np.abs(ref["effort"] / raw["effort"] - 1) > 1e-6)  # the filter acts
    assert_close(got, ref, RTOL64, f"Tf={tf}")


def test_filtered_pid_matches_the_sampled_oracle(api):
    """At control_dt = 2 dt (the filter's Ts is the control period), one sample of delay,
    RK4 and noise drawn per control sample."""
    tf, m = 0.02, 2
    kw = dict(T=2.0, control_dt=m * DT, integrator="rk4", delay=1, tau_max=3.0,
              noise=(0.01, 0.02), rho=1e-3)
    seed = 11
    with x64():
        _, _, K = samples_per_control(DT, m * DT, kw["T"])
        z = np.asarray(jax.random.normal(jax.random.key(seed), (2, K)), dtype=np.float64)
        got = as_numpy(api.evaluate(GAINS, "scenario2", DT, controller="pid", key=seed,
                                    controller_params={"Tf": tf}, **kw))
    ref = simulate_sampled_numpy("pid", GAINS, "scenario2", dt=DT, noise_z=z, Tf=tf, **kw)
    raw = simulate_sampled_numpy("pid", GAINS, "scenario2", dt=DT, noise_z=z, **kw)
    assert np.all(np.abs(ref["effort"] / raw["effort"] - 1) > 1e-4)  # the filter acts
    assert_close(got, ref, RTOL64, "sampled")
