"""The Pallas backend (ieho_jax.sim.kernel) against the XLA scan, and its CUDA lowering.

Off a GPU the kernel runs in Pallas interpret mode: the same kernel body (the same step
function) executed by XLA:CPU, so every case below checks the kernel's bookkeeping (block
padding, parameter loading, the time loop, the per-step inputs, the final state) and that the
step called inside it is the scan's. The two paths compute the same operations but XLA fuses
the scan body differently, so the results agree to float32 rounding, not bitwise:

* the error integrals and the fitness (ISE, IAE): relative 2e-5 (about 170 float32 ulps;
  measured worst 9e-6, every other case below 1.3e-6);
* the effort ∫(τR² + τL²): relative 5e-3. Where the STSM chatters (EHO's Table 4 gains on
  the fixed point: sign(S) switches every step), one rounding difference flips a sign(S) and
  the switching pattern, so the effort differs by up to 2.3e-3 relative (measured) while the
  trajectory agrees to 1e-5; elsewhere the effort agrees to 5e-6;
* max |τ|: relative 1e-5 (a clipped 20 N·m is equal exactly);
* the small end-point errors (peak error after 15 s, final error, ~1e-4 m): absolute 1e-6 m
  (measured worst 2.6e-7 m).
"""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ieho_jax import evaluate, tune
from ieho_jax.sim.api import evaluate_jit
from ieho_jax.sim.kernel import (
    BACKENDS,
    block_size,
    check_backend,
    pallas_rollout,
    pallas_rollout_jit,
    resolve_backend,
)
from ieho_jax.sim.task import make_task
from ieho_jax.util.paper import TABLE4

INTEGRALS = ("ise_x", "ise_y", "iae_x", "iae_y", "fitness")
SMALL = ("peak_error", "final_error")
T, DT = 16.0, 1e-2  # past 15 s, so the peak error is measured; 1,600 steps

GAINS = np.array(list(TABLE4.values()) + [[10.0, 5.0, 0.1], [30.0, 30.0, 1.0], [1.0, 1.0, 0.0],
                                          [5.0, 20.0, 0.5]])


def _both(values, task, key=None, block=None):
    p = task.params()
    key = jax.random.key(7) if key is None else key
    values = jnp.asarray(values, p.dt.dtype)
    common = dict(model=task.model, num_steps=task.num_steps(), noisy=task.noisy)
    xla = evaluate_jit(values, p, key, **common)
    kernel = pallas_rollout_jit(values, p, key, block=block, **common)
    return xla, kernel


def assert_agree(xla, kernel):
    for name in INTEGRALS:
        np.testing.assert_allclose(kernel[name], xla[name], rtol=2e-5, err_msg=name)
    np.testing.assert_allclose(kernel["effort"], xla["effort"], rtol=5e-3)
    np.testing.assert_allclose(kernel["max_torque"], xla["max_torque"], rtol=1e-5)
    for name in SMALL:
        np.testing.assert_allclose(kernel[name], xla[name], rtol=0, atol=1e-6, err_msg=name)
    np.testing.assert_array_equal(kernel["diverged"], xla["diverged"])


OPTIONS = {
    "paper": {},
    "no disturbance": {"disturbance": False},
    "realistic (noise, 20 N m limit, effort weight)": {"objective": "realistic"},
    "torque limit only": {"tau_max": 5.0},
}


@pytest.mark.parametrize("scenario", ["fixed_point", "scenario1", "scenario2"])
@pytest.mark.parametrize("options", list(OPTIONS), ids=list(OPTIONS))
def test_kernel_equals_scan(scenario, options):
    task = make_task(scenario=scenario, T=T, dt=DT, **OPTIONS[options])
    xla, kernel = _both(GAINS, task)
    assert_agree(xla, kernel)


@pytest.mark.parametrize("controller,values", [
    ("smc", [[2.0, 1.0, 0.1], [5.0, 3.0, 0.05], [1.0, 0.5, 0.5]]),
    ("pid", [[14.0, 1.0, 0.1], [5.0, 0.0, 0.0], [20.0, 5.0, 0.2]]),
])
def test_kernel_equals_scan_other_controllers(controller, values):
    # pid carries a 'started' state and anti-windup under the realistic torque limit.
    task = make_task(controller=controller, scenario="scenario2", T=T, dt=DT,
                     objective="realistic", mismatch={"m_c": 1.2, "b": 0.99})
    assert_agree(*_both(np.array(values), task))


def test_kernel_tuned_kinematic_gains_and_padding():
    # D = 5 (k_x, k_y tuned), P = 5 padded to two blocks of 4: every real row must agree,
    # and its metrics must not depend on the block it lands in.
    task = make_task(scenario="scenario1", T=T, dt=DT, tuned=("k1", "lam", "k2", "k_x", "k_y"))
    rng = np.random.default_rng(0)
    values = np.column_stack([GAINS[:5], rng.uniform(0.5, 3.0, (5, 2))])
    xla, kernel = _both(values, task, block=4)
    assert np.shape(kernel["fitness"]) == (5,)
    assert_agree(xla, kernel)
    one_block = pallas_rollout_jit(jnp.asarray(values, jnp.float32), task.params(),
                                   jax.random.key(7), model=task.model,
                                   num_steps=task.num_steps(), noisy=task.noisy, block=8)
    np.testing.assert_array_equal(one_block["fitness"], kernel["fitness"])


def test_kernel_noise_uses_the_key():
    task = make_task(scenario="scenario1", T=T, dt=DT, objective="realistic")
    a = _both(GAINS[:3], task, key=jax.random.key(1))
    b = _both(GAINS[:3], task, key=jax.random.key(2))
    assert_agree(*a)
    assert_agree(*b)
    assert not np.allclose(a[1]["fitness"], b[1]["fitness"])  # the noise really enters


def test_kernel_diverged_rows_get_the_penalty():
    task = make_task(scenario="scenario1", T=T, dt=0.2)  # far too coarse: Euler blows up
    values = np.array([[30.0, 30.0, 1.0], [1.0, 1.0, 0.0]])
    xla, kernel = _both(values, task)
    np.testing.assert_array_equal(kernel["diverged"], xla["diverged"])
    np.testing.assert_array_equal(kernel["fitness"][xla["diverged"]],
                                  xla["fitness"][xla["diverged"]])


def test_kernel_under_vmap_robust_ensemble():
    # The robust objective vmaps the kernel over realisations (a grid axis is added): noise,
    # disturbance and model-uncertainty draws per realisation, as in the scan.
    from ieho_jax.sim.ensemble import check_ranges, ensemble_fitness

    task = make_task(scenario="scenario1", T=T, dt=DT, objective="realistic")
    ranges = check_ranges(None, uncertainty=True)

    def robust(backend):
        f = jax.jit(lambda v, p, k: ensemble_fitness(
            k, v, p, task.model, task.num_steps(), num=3, ranges=ranges, risk="mean",
            cvar_alpha=0.2, backend=backend))
        return f(jnp.asarray(GAINS[:4], jnp.float32), task.params(), jax.random.key(5))

    np.testing.assert_allclose(robust("pallas"), robust("xla"), rtol=2e-5)


def test_tune_and_evaluate_backends_agree():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        kw = dict(population_size=10, num_generations=2, T=4.0, dt=DT, eval_dt=DT, seed=1)
        a, b = tune("pso", backend="xla", **kw), tune("pso", backend="pallas", **kw)
        e1 = evaluate(GAINS[:2], T=4.0, dt=DT, backend="xla")
        e2 = evaluate(GAINS[:2], T=4.0, dt=DT, backend="pallas")
    assert b.backend == "pallas" and a.backend == "xla"
    np.testing.assert_allclose(b.history, a.history, rtol=2e-5)
    np.testing.assert_allclose(b.best_gains, a.best_gains, rtol=1e-5)
    np.testing.assert_allclose(b.metrics["fitness"], a.metrics["fitness"], rtol=2e-5)
    assert_agree(e1, e2)
    assert "backend" not in a.config  # an execution choice, not part of the run


def test_backend_choice():
    assert resolve_backend("auto") == ("pallas" if jax.default_backend() == "gpu" else "xla")
    assert resolve_backend("AUTO", needs_gradients=True) == "xla"
    assert resolve_backend("xla") == "xla"
    assert check_backend("Pallas") == "pallas"
    assert BACKENDS == ("auto", "xla", "pallas")
    for bad in ("cuda", "", None, 1, "triton"):
        with pytest.raises(ValueError, match="backend must be one of auto, xla, pallas"):
            check_backend(bad)
    with pytest.raises(ValueError, match="backend must be one of"):
        evaluate(GAINS[0], backend="gpu")
    with pytest.raises(ValueError, match="no gradients"):
        tune("adam", population_size=2, num_generations=1, T=1.0, backend="pallas")
    with pytest.raises(ValueError, match="no gradients"):
        tune("ieho+adam", population_size=4, num_generations=2, T=1.0, backend="pallas")
    with pytest.raises(ValueError, match="power of two"):
        pallas_rollout(jnp.ones((3, 3)), make_task(T=1.0).params(), make_task(T=1.0).model,
                       10, block=3)


def test_auto_falls_back_to_the_scan_for_a_user_objective(monkeypatch):
    """Issue 27 item 9: on a GPU (forced here) "auto" runs a user objective written to the
    documented signature (no ``backend=``) on the scan, saying so once; "pallas" asked for
    explicitly is still refused."""
    import ieho_jax
    from ieho_jax.sim import kernel
    from ieho_jax.sim.rollout import rollout

    def mine(key, values, params, model, num_steps):
        return rollout(values, params, model, num_steps, key)[0].fitness

    obj = ieho_jax.Objective("mine_item9", "the paper's fitness", {}, mine)
    monkeypatch.setattr(kernel, "on_gpu", lambda: True)
    small = dict(objective=obj, population_size=4, num_generations=1, T=1.0, seed=0)
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        r = tune("pso", **small)
        again = ieho_jax.compare(["pso"], ["scenario1"], [0], objective=obj, T=1.0,
                                 population_size=4, num_generations=1)
    assert r.backend == "xla" and again[0]["backend"] == "xla"
    said = [w for w in record if "mine_item9" in str(w.message)]
    assert len(said) == 1 and "using the scan" in str(said[0].message)
    assert said[0].filename == __file__  # points at the user's call
    with pytest.raises(ValueError, match="does not support backend='pallas'"):
        tune("pso", backend="pallas", **small)


def test_interpret_mode_says_so_once():
    if jax.default_backend() == "gpu":
        pytest.skip("compiled, not interpreted, on a GPU")
    code = ("import warnings\n"
            "from ieho_jax.sim.kernel import resolve_backend\n"
            "with warnings.catch_warnings(record=True) as record:\n"
            "    warnings.simplefilter('always')\n"
            "    resolve_backend('pallas'); resolve_backend('pallas')\n"
            "print(sum('interpret mode' in str(w.message) for w in record))\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)  # a fresh process: the warning has not been given yet
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split()[-1] == "1"


def test_block_sizes():
    for num in (1, 5, 400, 4096, 65536):
        for interpret in (True, False):
            b = block_size(num, interpret)
            assert b >= 1 and b & (b - 1) == 0
    assert block_size(400, False) == 32  # 13 programs: more SMs busy than 4 blocks of 128
    assert block_size(65536, False) == 128
    assert block_size(5, True) == 8


SHARDED = r"""
import warnings, numpy as np, jax
warnings.simplefilter("ignore")
from ieho_jax import evaluate
assert len(jax.devices()) == 2
g = np.array([[23.74, 16.843, 4.889e-4], [10, 5, .1], [3, 3, 0.], [5, 20, .5], [1, 1, 0.]])
one = evaluate(g, T=16.0, dt=1e-2, devices=1, backend="pallas")
two = evaluate(g, T=16.0, dt=1e-2, devices=2, backend="pallas")
np.testing.assert_allclose(two.fitness, one.fitness, rtol=1e-6)
from ieho_jax import tune
kw = dict(population_size=6, num_generations=2, T=2.0, dt=1e-2, eval_dt=1e-2, seed=2)
a = tune("pso", devices=1, backend="pallas", **kw)
b = tune("pso", devices=2, backend="pallas", **kw)  # engine.per_shard: P = 6 over 2 devices
assert b.num_devices == 2
np.testing.assert_allclose(b.history, a.history, rtol=1e-6)
print("ok")
"""


def test_kernel_split_over_devices():
    # Two host devices: the kernel runs on each device's slice (shard_map) in evaluate and in
    # tune's fitness; P = 5 is padded.
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2")
    proc = subprocess.run([sys.executable, "-c", SHARDED], capture_output=True, text=True,
                          env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.strip().endswith("ok")


LOWER = r"""
import warnings
warnings.simplefilter("ignore")
import jax, jax.numpy as jnp
from ieho_jax.sim.kernel import pallas_rollout
from ieho_jax.sim.task import make_task
for controller in ("stsm", "smc", "pid"):
    for objective in ("paper", "realistic", "hardware"):  # hardware: RK4, one sample's delay
        t = make_task(controller=controller, objective=objective, scenario="scenario2")
        f = lambda v, p, k: pallas_rollout(v, p, t.model, t.num_steps(), k, noisy=t.noisy,
                                           interpret=False, unroll=2).fitness
        v = jnp.zeros((400, t.num_dims), jnp.float32)
        text = jax.jit(f).trace(v, t.params(), jax.random.key(0)).lower(
            lowering_platforms=("cuda",)).as_text()
        assert "__gpu$xla.gpu.triton" in text, (controller, objective)
t = make_task(objective="hardware", dt=1e-3)  # sampled-data: 5 plant steps per control sample
f = lambda v, p, k: pallas_rollout(v, p, t.model, t.num_steps(), k, interpret=False).fitness
text = jax.jit(f).trace(jnp.zeros((64, 3)), t.params(), jax.random.key(0)).lower(
    lowering_platforms=("cuda",)).as_text()
assert "__gpu$xla.gpu.triton" in text and t.model.substeps == 5
t = make_task(T=2.0, dt=1e-5)  # 200,000 steps: the compensated (Kahan) carry
f = lambda v, p, k: pallas_rollout(v, p, t.model, t.num_steps(), k, interpret=False).fitness
jax.jit(f).trace(jnp.zeros((64, 3)), t.params(), jax.random.key(0)).lower(
    lowering_platforms=("cuda",))
t = make_task(objective="robust", ensemble=4)
g = lambda v, p, k: jax.vmap(lambda kk: pallas_rollout(v, p, t.model, t.num_steps(), kk,
                                                       interpret=False).fitness)(
    jax.random.split(k, 4))
jax.jit(g).trace(jnp.zeros((400, 3)), t.params(), jax.random.key(0)).lower(
    lowering_platforms=("cuda",))
print("lowered")
"""


def _has_cuda_plugin() -> bool:
    try:
        return importlib.util.find_spec("jax_plugins.xla_cuda12") is not None
    except ModuleNotFoundError:
        return False


@pytest.mark.skipif(not _has_cuda_plugin(),
                    reason="the CUDA plugin (pip install jax-cuda12-plugin jax-cuda12-pjrt, "
                           "matching jax's version) is needed to lower the kernel for CUDA; "
                           "no GPU is needed")
def test_kernel_lowers_for_cuda():
    # Triton lowering happens at lower(): an unsupported primitive in the step fails here.
    proc = subprocess.run([sys.executable, "-c", LOWER], capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "lowered" in proc.stdout


def test_kernel_equals_scan_in_float64():
    # In float64 the rounding differences vanish: the same maths to ~1e-14, even where the
    # float32 effort of a chattering STSM differs by 2e-3 (EHO's gains on the fixed point).
    from precision import x64

    with x64(), warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        for scenario in ("fixed_point", "scenario2"):
            task = make_task(scenario=scenario, T=T, dt=DT, objective="realistic")
            xla, kernel = _both(GAINS, task)
            assert np.asarray(kernel["fitness"]).dtype == np.float64
            for name in INTEGRALS + ("effort", "max_torque") + SMALL:
                np.testing.assert_allclose(kernel[name], xla[name], rtol=1e-10, atol=1e-13,
                                           err_msg=name)


def test_kernel_compensated_sums_for_long_rollouts():
    # Above 2^17 float32 steps the plant state and the integrals are Kahan sums (the carry
    # gains their compensation rows): the kernel steps them exactly as the scan does.
    from ieho_jax.sim.rollout import needs_compensation

    task = make_task(scenario="scenario1", T=1.5, dt=1e-5)
    assert needs_compensation(task.num_steps(), jnp.float32)
    xla, kernel = _both(GAINS[:2], task)
    for name in INTEGRALS + ("effort", "max_torque", "final_error"):
        np.testing.assert_allclose(kernel[name], xla[name], rtol=2e-5, atol=1e-9, err_msg=name)
    assert np.all(np.isnan(kernel["peak_error"]))  # T < 15 s: unavailable, as in the scan
