"""evaluate()/simulate(): shapes, batching, compilation behaviour, bad input, the CLI."""

import json
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from compile_events import traces
from conftest import TABLE4

import ieho_jax
from ieho_jax.cli import main as cli_main
from ieho_jax.sim import api
from ieho_jax.sim.rollout import rollout

GAINS = np.array(list(TABLE4.values()))
T_SHORT = 8.0  # s; short horizons keep these tests fast, the physics tests run 63 s


def test_metric_shapes_and_mapping_access():
    single = ieho_jax.evaluate(GAINS[0], T=T_SHORT)
    batch = ieho_jax.evaluate(GAINS, T=T_SHORT)
    for name in ieho_jax.METRIC_NAMES + ("diverged",):
        assert np.shape(single[name]) == ()
        assert np.shape(getattr(batch, name)) == (4,)
    assert single["fitness"] == single.fitness
    assert set(dict(batch)) == set(ieho_jax.METRIC_NAMES) | {"diverged"}
    assert batch.diverged.dtype == jnp.bool_
    np.testing.assert_allclose(batch.fitness, batch.ise_x + batch.ise_y, rtol=1e-6)


def _assert_batch_equals_singles(rtol, effort_rtol):
    batch = ieho_jax.evaluate(GAINS, T=T_SHORT)
    for i, g in enumerate(GAINS):
        single = ieho_jax.evaluate(g, T=T_SHORT)
        for name in ieho_jax.METRIC_NAMES:
            tol = effort_rtol if name == "effort" else rtol
            np.testing.assert_allclose(single[name], batch[name][i], rtol=tol, atol=1e-7)


def test_vmap_equals_loop_of_single_evaluations():
    # P = 1 and P = 4 compile to different kernels (vector body vs scalar tail), so float32
    # rounding differs in the last bits; the effort integrates sign(S) chattering, which
    # amplifies such differences. A batching bug would be orders of magnitude larger.
    _assert_batch_equals_singles(rtol=2e-5, effort_rtol=5e-4)
    with jax.enable_x64(True):
        _assert_batch_equals_singles(rtol=1e-10, effort_rtol=1e-10)


def test_jit_equals_eager():
    task = ieho_jax.make_task(scenario="scenario1", dt=5e-3)
    p, model = task.params(), task.model
    g = jnp.asarray(GAINS, jnp.float32)
    n = 60  # eager mode runs the scan as a Python loop: keep it short
    jitted = api.evaluate_jit(g, p, jax.random.key(0), model=model, num_steps=n)
    with jax.disable_jit():
        eager = rollout(g, p, model, n)[0]
    for name in ieho_jax.METRIC_NAMES:
        np.testing.assert_allclose(jitted[name], eager[name], rtol=1e-4, atol=1e-7)


def test_float32_agrees_with_float64():
    m32 = ieho_jax.evaluate(GAINS, T=20.0)
    with jax.enable_x64(True):
        m64 = ieho_jax.evaluate(GAINS, T=20.0)
        assert m64.fitness.dtype == jnp.float64
    assert m32.fitness.dtype == jnp.float32
    for name in ("ise_x", "ise_y", "iae_x", "iae_y", "fitness", "max_torque"):
        np.testing.assert_allclose(m32[name], m64[name], rtol=1e-4)
    # The effort integrates the chattering of sign(S): where S crosses 0 within rounding,
    # float32 and float64 switch on different steps, so it agrees less tightly.
    np.testing.assert_allclose(m32.effort, m64.effort, rtol=5e-3)


def test_new_values_do_not_recompile():
    ieho_jax.evaluate(GAINS, T=T_SHORT)  # compile this shape once
    before = traces("evaluate_jit")
    ieho_jax.evaluate(GAINS * 1.1, T=T_SHORT)
    ieho_jax.evaluate(GAINS, T=T_SHORT, robot={"m_c": 20.0, "b": 0.1})
    ieho_jax.evaluate(GAINS, T=T_SHORT, disturbance={"u_amp": 1.0, "w_start": 3.0})
    ieho_jax.evaluate(GAINS, T=T_SHORT, disturbance=False, tau_max=10.0)
    ieho_jax.evaluate(GAINS, T=T_SHORT, literal_k2_sign=True, kinematic={"k_x": 1.0})
    ieho_jax.evaluate(GAINS, T=T_SHORT, start=(0.5, 0.5, 0.3))
    assert traces("evaluate_jit") == before
    ieho_jax.evaluate(GAINS[:2], T=T_SHORT)  # a new population size compiles once
    assert traces("evaluate_jit") == before + 1


def test_parameter_values_matter():
    base = ieho_jax.evaluate(GAINS[1], T=T_SHORT)
    heavier = ieho_jax.evaluate(GAINS[1], T=T_SHORT, robot={"m_c": 30.0})
    assert abs(float(heavier.fitness) - float(base.fitness)) > 1e-5


def test_torque_limit_holds():
    m = ieho_jax.evaluate(GAINS, T=T_SHORT, tau_max=2.0)
    assert np.all(np.asarray(m.max_torque) <= 2.0 + 1e-6)
    free = ieho_jax.evaluate(GAINS, T=T_SHORT)
    assert np.all(np.asarray(free.max_torque) > 2.0)


def test_simulate_series_and_decimation():
    tr = ieho_jax.simulate(GAINS[0], dt=5e-3, T=T_SHORT)
    n = int(round(T_SHORT / 5e-3))
    assert tr.x.shape == (n,) and tr.t.shape == (n,)
    np.testing.assert_allclose(tr.t[:3], [0.0, 5e-3, 1e-2], atol=1e-7)
    np.testing.assert_allclose(tr.x[0], 0.28, atol=1e-7)  # scenario1 start pose
    np.testing.assert_allclose(tr.x_d, np.cos(0.1 * np.asarray(tr.t)), atol=1e-6)
    np.testing.assert_allclose(
        tr.distance_error, np.hypot(tr.x_d - tr.x, tr.y_d - tr.y), rtol=1e-5, atol=1e-6
    )
    # ISE from the recorded series equals the metric (same rectangle rule).
    ise_x = float(np.sum((np.asarray(tr.x_d) - np.asarray(tr.x)) ** 2) * 5e-3)
    np.testing.assert_allclose(ise_x, tr.metrics.ise_x, rtol=1e-4)
    dec = ieho_jax.simulate(GAINS[0], dt=5e-3, T=T_SHORT, every=10)
    assert dec.x.shape == (n // 10,)
    np.testing.assert_allclose(dec.x, tr.x[::10])
    batch = ieho_jax.simulate(GAINS, dt=5e-3, T=T_SHORT, every=4)
    assert batch.x.shape == (n // 4, 4) and batch.x_d.shape == (n // 4, 4)
    np.testing.assert_allclose(batch.tau_r[:, 0], tr.tau_r[::4], rtol=1e-5, atol=1e-5)


def test_divergence_gives_finite_penalty():
    m = ieho_jax.evaluate(np.array([[1e6, 1e6, 1e6], list(TABLE4["EHO"])]), T=T_SHORT)
    assert bool(m.diverged[0]) and not bool(m.diverged[1])
    for name in ieho_jax.METRIC_NAMES:
        if name == "peak_error":  # T < 15 s: unavailable (NaN), diverged or not
            assert np.all(np.isnan(np.asarray(m[name])))
            continue
        assert np.all(np.isfinite(np.asarray(m[name])))
    assert float(m.fitness[0]) == 1e6
    assert float(m.fitness[1]) < 10


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(gains=[1.0, 2.0]), "shaped (3,) or (P, 3)"),
        (dict(gains=np.ones((2, 4))), "shaped (3,) or (P, 3)"),
        (dict(gains=np.ones((2, 2, 3))), "shaped (3,) or (P, 3)"),
        (dict(gains=[1.0, np.nan, 0.1]), "finite"),
        (dict(gains=[1.0, np.inf, 0.1]), "finite"),
        (dict(scenario="circle"), "unknown scenario 'circle'"),
        (dict(dt=0.0), "dt must be > 0"),
        (dict(dt=-1e-3), "dt must be > 0"),
        (dict(dt=100.0), "must not exceed the horizon"),
        (dict(dt=float("nan")), "dt must be finite"),
        (dict(T=-1.0), "T must be > 0"),
        (dict(robot={"m_c": 0.0}), "m_c must be > 0"),
        (dict(robot={"m_w": -1.0}), "m_w must be > 0"),
        (dict(robot={"b": 0.0}), "b must be > 0"),
        (dict(robot={"L": -0.2}), "L must be > 0"),
        (dict(robot={"mass": 3.0}), "unknown robot parameter"),
        (dict(robot="nope"), "unknown robot preset"),
        (dict(kinematic={"a": 0.0}), "a must be > 0"),
        (dict(disturbance={"u_start": 5.0, "u_end": 1.0}), "start <= end"),
        (dict(tau_max=-1.0), "tau_max must be > 0"),
        (dict(start=(1.0, 2.0)), "start must be"),
    ],
)
def test_bad_input_raises_before_compiling(kwargs, message):
    kwargs = dict(kwargs)
    gains = kwargs.pop("gains", GAINS[0])
    before = traces("evaluate_jit")
    with pytest.raises((ValueError, TypeError), match=__import__("re").escape(message)):
        ieho_jax.evaluate(gains, **kwargs)
    assert traces("evaluate_jit") == before


def test_simulate_bad_every():
    with pytest.raises(ValueError, match="every must be a positive integer"):
        ieho_jax.simulate(GAINS[0], every=0)


def test_cli_json_has_metric_keys(capsys):
    rc = cli_main(["simulate", "--gains", "4.759", "3.791", "0.416", "--dt", "5e-3",
                   "--T", str(T_SHORT), "--json"])
    out = capsys.readouterr().out.strip().splitlines()
    assert rc == 0 and len(out) == 1
    data = json.loads(out[0])
    assert set(data) == set(ieho_jax.METRIC_NAMES) | {"diverged"}
    ref = ieho_jax.evaluate(TABLE4["EHO"], T=T_SHORT)
    assert data["fitness"] == pytest.approx(float(ref.fitness), rel=1e-6)


@pytest.mark.parametrize(
    "args, message",
    [
        (["--gains", "1", "2", "nan"], "gains must be finite"),
        (["--dt", "-1"], "dt must be > 0"),
        (["--dt", "0.5", "--T", "0.1"], "must not exceed the horizon"),
    ],
)
def test_cli_bad_input_is_one_line_no_traceback(args, message):
    proc = subprocess.run(
        [sys.executable, "-m", "ieho_jax", "simulate", *args],
        capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == 2
    assert message in proc.stderr
    assert "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_cli_help_explains_flags():
    proc = subprocess.run([sys.executable, "-m", "ieho_jax", "simulate", "--help"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0
    for flag in ("--gains", "--scenario", "--dt", "--json", "--tau-max", "--literal-k2-sign"):
        assert flag in proc.stdout


def test_noise_off_is_exactly_deterministic_and_keys_reproduce():
    base = ieho_jax.evaluate(GAINS, T=T_SHORT)
    zero = ieho_jax.evaluate(GAINS, T=T_SHORT, noise=(0.0, 0.0), key=jax.random.key(3))
    for name in ieho_jax.METRIC_NAMES:
        np.testing.assert_array_equal(base[name], zero[name])
    a = ieho_jax.evaluate(GAINS, T=T_SHORT, noise=(0.01, 0.02), key=jax.random.key(1))
    b = ieho_jax.evaluate(GAINS, T=T_SHORT, noise=(0.01, 0.02), key=jax.random.key(1))
    c = ieho_jax.evaluate(GAINS, T=T_SHORT, noise=(0.01, 0.02), key=jax.random.key(2))
    np.testing.assert_array_equal(a.fitness, b.fitness)
    assert not np.allclose(a.effort, c.effort)
    assert not np.allclose(a.effort, base.effort)
    # Noise on the measured velocities makes the high-gain controller chatter: more effort.
    assert float(a.effort[0]) > float(base.effort[0])


def test_noise_needs_an_explicit_key():
    with pytest.raises(ValueError, match="explicit PRNG key"):
        ieho_jax.evaluate(GAINS[0], noise=(0.01, 0.02))
    with pytest.raises(ValueError, match="noise must be None or"):
        ieho_jax.evaluate(GAINS[0], noise=(0.01,), key=0)
    with pytest.raises(ValueError, match="rho"):
        ieho_jax.evaluate(GAINS[0], rho=-1.0)


def test_rho_adds_weighted_effort():
    m = ieho_jax.evaluate(GAINS, T=T_SHORT, rho=1e-3)
    np.testing.assert_allclose(m.fitness, m.ise_x + m.ise_y + 1e-3 * m.effort, rtol=1e-6)


def test_smooth_surrogate_is_close_and_differentiable():
    task = ieho_jax.make_task(scenario="scenario1", dt=5e-3, smooth_eps=1e-3)
    p, model = task.params(), task.model
    n = 400
    g = jnp.asarray(GAINS[1], jnp.float32)

    def fitness(gains, smooth):
        return rollout(gains[None], p, model, n, smooth=smooth)[0].fitness[0]

    exact = float(jax.jit(lambda g: fitness(g, False))(g))
    smooth = jax.jit(lambda g: fitness(g, True))
    assert abs(float(smooth(g)) - exact) < 1e-3 * exact
    grad = jax.jit(jax.grad(lambda g: fitness(g, True)))(g)
    assert np.all(np.isfinite(np.asarray(grad)))
    h = 1e-2
    for i in range(3):
        e = jnp.zeros(3).at[i].set(h)
        fd = (float(smooth(g + e)) - float(smooth(g - e))) / (2 * h)
        assert float(grad[i]) == pytest.approx(fd, rel=0.05, abs=1e-5)
    with pytest.raises(ValueError, match="smooth_eps"):
        ieho_jax.make_task(dt=5e-3, smooth_eps=0.0)


def test_noise_path_with_zero_sigma_equals_noiseless_path():
    task = ieho_jax.make_task(scenario="scenario1", dt=5e-3)
    g = jnp.asarray(GAINS, jnp.float32)
    kw = dict(model=task.model, num_steps=400)
    with_path = api.evaluate_jit(g, task.params(), jax.random.key(5), noisy=True, **kw)
    without = api.evaluate_jit(g, task.params(), jax.random.key(5), noisy=False, **kw)
    for name in ieho_jax.METRIC_NAMES:
        np.testing.assert_array_equal(with_path[name], without[name])
