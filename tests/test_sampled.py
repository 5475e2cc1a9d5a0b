"""Sampled-data control (docs/model.md#sampled_data): the settings, the default loop unchanged,
the controller's own step, the delay line, per-sample noise, both backends, the hardware
objective and the discretisation check of every tune.

The float64 oracle of the sampled-data loop, written from the specification, is
tests/numpy_sampled.py (tests/test_sampled_oracle.py).
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
import warnings
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from compile_events import compiles

import ieho_jax
from ieho_jax import make_task
from ieho_jax.physics.controllers import Controller, Gain, zeros_init
from ieho_jax.sim.rollout import reference_table
from ieho_jax.tuning import engine
from ieho_jax.util.errors import ParameterError

DATA = Path(__file__).resolve().parent / "data" / "default_loop"


# ----------------------------------------------------------------------------------------
# The default loop is the one before sampled-data control existed


@pytest.mark.parametrize("case", sorted(json.loads((DATA / "metrics.json").read_text())))
def test_default_loop_metrics_are_those_written_before(case):
    """Metrics written by the commit before these settings existed (make_metrics.py). Run
    alone, on the machine that wrote them, the new code reproduces them bitwise; after other
    tests in the same process the interpret-mode kernel's effort of the chattering second gain
    set moved by 2.6e-6 relative once (float32), hence the tolerance."""
    stored = json.loads((DATA / "metrics.json").read_text())[case]
    opts = dict(stored["options"])
    if "noise" in opts:
        opts["noise"] = tuple(opts["noise"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # pallas in interpret mode
        m = ieho_jax.evaluate(np.asarray(stored["values"]), T=stored["T"],
                              backend=stored["backend"], **opts)
    for name, want in stored["metrics"].items():
        np.testing.assert_allclose(np.asarray(m[name]), want, rtol=1e-5, err_msg=name)


def test_explicit_defaults_run_the_default_program_bitwise():
    gains = np.array([[23.74, 16.843, 0.0004889], [5.0, 1.0, 0.3]])
    base = make_task(T=3.0, objective="realistic")
    explicit = base.replace(control_dt=base.dt, integrator="euler", delay=0)
    assert explicit.model == base.model and not base.model.sampled
    a = ieho_jax.evaluate(gains, task=base, key=1)
    b = ieho_jax.evaluate(gains, task=explicit, key=1)
    for name in ("fitness", "effort", "max_torque", "final_error"):
        np.testing.assert_array_equal(np.asarray(a[name]), np.asarray(b[name]))


def test_settings_are_written_only_when_set():
    config = make_task().to_config()
    assert not {"control_dt", "integrator", "delay"} & set(config)
    task = make_task(control_dt=0.01, integrator="RK4", delay=2, T=10.0)
    config = task.to_config()
    assert (config["control_dt"], config["integrator"], config["delay"]) == (0.01, "rk4", 2)
    assert make_task(config) == task
    assert task.model[4:] == (2, "rk4", 2)
    assert task.model_at(task.eval_dt)[4:] == (10, "rk4", 2)  # eval_dt refines the plant only


@pytest.mark.parametrize("options, params", [
    (dict(control_dt=0.0075), ("control_dt", "dt")),  # 1.5 plant steps
    (dict(control_dt=0.002), ("control_dt", "dt")),  # faster than the plant step
    (dict(control_dt=0.005, eval_dt=0.002), ("control_dt", "eval_dt")),
    (dict(control_dt=0.03, T=1.0, eval_dt=0.001), ("T", "control_dt")),
    (dict(integrator="rk45"), ("integrator",)),
    (dict(delay=-1), ("delay",)),
    (dict(delay=1.5), ("delay",)),
    (dict(delay=200, T=1.0), ("delay",)),
])
def test_bad_settings_are_refused_before_compiling(options, params):
    before = compiles()
    with pytest.raises((ParameterError, TypeError)) as info:
        ieho_jax.evaluate([1.0, 1.0, 0.1], **options)
    assert getattr(info.value, "params", params[:1])[0] in params
    assert "\n" not in str(info.value)
    assert compiles() == before


def test_cli_flags_reach_the_task():
    proc = subprocess.run(
        [sys.executable, "-m", "ieho_jax", "simulate", "--T", "1", "--dt", "0.002", "--json",
         "--control-dt", "0.01", "--integrator", "rk4", "--delay", "1"],
        capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    proc = subprocess.run(
        [sys.executable, "-m", "ieho_jax", "simulate", "--T", "1", "--control-dt", "0.0015"],
        capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2 and "--control-dt" in proc.stderr and "--dt" in proc.stderr


# ----------------------------------------------------------------------------------------
# The controller's step, the delay line and the held torque


class _Nothing(NamedTuple):
    pass


def _step_reporter(name="reports_dt"):
    """A controller whose torques report its step: τR = τL = 500 ctx.dt."""

    def law(gains, inp, state, ctx):
        u1 = jnp.full_like(inp.e_v, 1000.0 * ctx.dt)
        return u1, jnp.zeros_like(u1), state

    return Controller(name, (Gain("g", 0.1, 10.0, "", 1.0),), zeros_init(_Nothing), law)


def test_every_controller_sees_its_sample_period_and_the_delay_line():
    ctrl = _step_reporter()
    tr = ieho_jax.simulate([1.0], controller=ctrl, T=0.2, dt=0.002, control_dt=0.01, delay=2)
    tau = np.asarray(tr.tau_r)
    assert tau.shape == (100,)  # every plant step
    np.testing.assert_array_equal(tau[:10], 0.0)  # two samples of 5 steps before the first
    np.testing.assert_allclose(tau[10:], 500 * 0.01, rtol=1e-6)  # ctx.dt = control_dt
    tr = ieho_jax.simulate([1.0], controller=ctrl, T=0.2, dt=0.002)
    np.testing.assert_allclose(np.asarray(tr.tau_r), 500 * 0.002, rtol=1e-6)


def test_torques_are_held_between_samples():
    tr = ieho_jax.simulate([23.74, 16.843, 0.5], T=1.0, dt=0.001, control_dt=0.005,
                           integrator="rk4", noise=(0.01, 0.02), key=4)
    tau = np.asarray(tr.tau_l).reshape(-1, 5)
    np.testing.assert_array_equal(tau, tau[:, :1].repeat(5, axis=1))
    assert len(np.unique(tau[:, 0])) > 100  # and it changes from sample to sample


def test_noise_is_drawn_once_per_control_sample():
    key = jax.random.key(5)
    coarse = make_task(T=1.0, dt=0.005, control_dt=0.005, noise=(0.01, 0.02))
    fine = coarse.replace(dt=0.001)
    tables = [reference_table(t.model, t.num_steps(), t.params(), key)
              for t in (coarse, fine)]
    assert tables[0].sample[-1].shape == tables[1].sample[-1].shape == (200,)
    for a, b in zip(tables[0].sample[-2:], tables[1].sample[-2:]):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))  # the same sequence


@pytest.mark.parametrize("options", [
    dict(controller="stsm", control_dt=0.01, integrator="rk4", delay=1, noise=(0.01, 0.02),
         tau_max=8.0),
    dict(controller="pid", control_dt=0.025, delay=2, tau_max=3.0),
])
def test_kernel_agrees_with_the_scan_on_sampled_data(options):
    from ieho_jax.physics.controllers import get_controller

    c = get_controller(options["controller"])
    gains = np.array([[g.default for g in c.gains], [0.5 * g.default + 0.1 for g in c.gains]])
    a = ieho_jax.evaluate(gains, T=1.0, key=2, backend="xla", **options)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # interpret mode
        b = ieho_jax.evaluate(gains, T=1.0, key=2, backend="pallas", **options)
    for name in ("fitness", "effort", "max_torque", "final_error"):
        np.testing.assert_allclose(np.asarray(b[name]), np.asarray(a[name]), rtol=2e-6,
                                   err_msg=name)


# ----------------------------------------------------------------------------------------
# The hardware objective and the discretisation check


def test_hardware_objective_is_realistic_on_a_sampled_data_robot():
    hw, realistic = make_task(objective="hardware"), make_task(objective="realistic")
    assert (hw.noise, hw.tau_max, hw.rho) == (realistic.noise, realistic.tau_max, realistic.rho)
    assert (hw.control_dt, hw.delay, hw.integrator) == (0.005, 1, "rk4")
    back = hw.replace(objective="paper")  # settings left at the objective's follow it
    assert (back.control_dt, back.delay, back.integrator, back.dt) == (None, 0, "euler", 0.005)
    assert make_task(objective="hardware", delay=0).delay == 0  # a given value is kept


def test_cli_tunes_on_the_hardware_objective(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "ieho_jax", "tune", "--objective", "hardware", "--controller",
         "pid", "--population-size", "8", "--num-generations", "2", "--T", "2",
         "--out", str(tmp_path)],
        capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    result = json.loads(next(tmp_path.glob("*.json")).read_text())
    task = result["config"]["task"]
    assert (task["control_dt"], task["delay"], task["integrator"]) == (0.005, 1, "rk4")
    assert result["discretisation"]["eval_dt"] == 0.001


def test_discretisation_check_flags_a_winner_that_exploits_the_step_not_the_paper_defaults():
    task = make_task()  # the paper's task and gains: 0.15 % between 5 ms and 1 ms
    best = np.array([23.74, 16.843, 0.0004889])
    (at_eval,), _ = engine.evaluate_values(best[None], task)
    ok = engine.discretisation_check(best, task, at_eval)
    assert not ok["flagged"] and ok["relative_difference"] < 0.005
    # SMC tuned on the paper objective (IEHO, P = 100, G = 40, seed 0): its boundary layer
    # phi shrank to 0.013, a switching law the 5 ms Euler step rewards (0.4883 at 5 ms,
    # 0.5159 at 1 ms).
    smc = make_task(controller="smc")
    best = np.array([0.3847118616104126, 30.0, 0.013077139854431152])
    (at_eval,), _ = engine.evaluate_values(best[None], smc)
    bad = engine.discretisation_check(best, smc, at_eval)
    assert bad["flagged"] and bad["relative_difference"] > engine.DISCRETISATION_RTOL
    assert bad["fitness_at_dt"] < bad["fitness_at_eval_dt"]


def test_the_tune_report_prints_one_warning_line_for_a_flagged_result(capsys):
    from ieho_jax.cli.tune import print_report

    r = ieho_jax.tune("random", population_size=4, num_generations=1, T=2.0, seed=0,
                      progress=False)
    assert r.discretisation is not None and not r.discretisation["flagged"]
    assert r.to_dict()["discretisation"] == r.discretisation
    print_report(r, [])
    assert "warning:" not in capsys.readouterr().out
    flagged = dataclasses.replace(r, discretisation={**r.discretisation, "flagged": True,
                                                     "relative_difference": 0.05})
    print_report(flagged, [])
    lines = [x for x in capsys.readouterr().out.splitlines() if x.startswith("warning:")]
    assert len(lines) == 1
    d = flagged.discretisation
    assert f"{d['fitness_at_dt']:.6g}" in lines[0] and f"{d['fitness_at_eval_dt']:.6g}" in lines[0]
    assert "--control-dt 0.005" in lines[0] and "smaller --dt" in lines[0]
