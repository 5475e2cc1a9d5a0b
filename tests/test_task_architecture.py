"""The model as composed values: user controllers and scenarios, registries, tasks as JSON,
files of the earlier format, and the one-way import layers.

The user-defined controller and scenario below are written here, outside the package, the
way a user would; a NumPy float64 implementation of the same law checks the composed rollout.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from compile_events import compiles, traces
from numpy_model import robot_params

import ieho_jax
from ieho_jax.cli import build_parser
from ieho_jax.optimizers import OPTIMIZERS
from ieho_jax.report import files as report_files
from ieho_jax.sim.task import from_config, make_task
from ieho_jax.tuning import prepare_compare, run_compare, sweep, tune
from ieho_jax.tuning.compat import upgrade_compare_config
from ieho_jax.tuning.sweep import read_records

ROOT = Path(__file__).resolve().parent.parent
LEGACY = ROOT / "tests" / "data" / "legacy"

# ----------------------------------------------------------------------------------------
# A user's controller and scenario (the README's example, plus a scenario)


class PDState(NamedTuple):
    prev_e_v: jnp.ndarray
    prev_e_w: jnp.ndarray
    started: jnp.ndarray


def pd_law(gains, inp, state, ctx):
    kp, kd = gains
    de_v = state.started * (inp.e_v - state.prev_e_v) / ctx.dt
    de_w = state.started * (inp.e_w - state.prev_e_w) / ctx.dt
    u1 = (inp.u_ref_dot + kp * inp.e_v + kd * de_v) / ctx.g1
    u2 = (inp.w_ref_dot + kp * inp.e_w + kd * de_w) / ctx.g2
    return u1, u2, PDState(inp.e_v, inp.e_w, jnp.ones_like(inp.e_v))


PD = ieho_jax.Controller(
    name="test_pd",
    gains=(ieho_jax.Gain("kp", 0.1, 50.0, "1/s", 5.0), ieho_jax.Gain("kd", 0.0, 0.5, "", 0.0)),
    init=ieho_jax.zeros_init(PDState),
    law=pd_law,
)


def _ellipse(t):
    w = 0.2
    return 0.8 * jnp.cos(w * t), 0.4 * jnp.sin(w * t), -0.16 * jnp.sin(w * t), 0.08 * jnp.cos(w * t)


ELLIPSE = ieho_jax.Scenario("test_ellipse", _ellipse, (0.6, 0.1, 0.5), "an ellipse")


def numpy_pd(values, dt, T, tau_max=None, disturbance=True, k_x=0.6):
    """NumPy float64 closed loop (docs/model.md#discretisation), PD law above, on the ellipse."""
    values = np.atleast_2d(values)
    kp, kd = values[:, 0], values[:, 1]
    rp = robot_params()
    a, l_x, l_y, k_y = 0.15, 0.6, 0.6, 0.6
    n_steps = int(round(T / dt))
    p = values.shape[0]
    x, y, psi = (np.full(p, v) for v in ELLIPSE.start)
    u, om = np.zeros(p), np.zeros(p)
    prev_ev, prev_ew, started = np.zeros(p), np.zeros(p), np.zeros(p)
    prev_u_ref = prev_w_ref = None
    ise_x = ise_y = effort = np.zeros(p)

    def ref(t):
        w = 0.2
        return 0.8 * np.cos(w * t), 0.4 * np.sin(w * t), -0.16 * np.sin(w * t), 0.08 * np.cos(w * t)

    for n in range(n_steps):
        t = n * dt
        x_d, y_d, xd_dot, yd_dot = ref(t)
        ex, ey = x_d - x, y_d - y
        ise_x = ise_x + ex * ex * dt
        ise_y = ise_y + ey * ey * dt
        v_x = xd_dot + l_x * np.tanh(k_x * ex / l_x)
        v_y = yd_dot + l_y * np.tanh(k_y * ey / l_y)
        c, s = np.cos(psi), np.sin(psi)
        u_ref, w_ref = c * v_x + s * v_y, (c * v_y - s * v_x) / a
        u_ref_dot = np.zeros(p) if n == 0 else (u_ref - prev_u_ref) / dt
        w_ref_dot = np.zeros(p) if n == 0 else (w_ref - prev_w_ref) / dt
        e_v, e_w = u_ref - u, w_ref - om
        de_v = started * (e_v - prev_ev) / dt
        de_w = started * (e_w - prev_ew) / dt
        u1 = (u_ref_dot + kp * e_v + kd * de_v) / rp["g1"]
        u2 = (w_ref_dot + kp * e_w + kd * de_w) / rp["g2"]
        tau_r, tau_l = (u1 + u2) / 2, (u1 - u2) / 2
        if tau_max is not None:
            tau_r, tau_l = np.clip(tau_r, -tau_max, tau_max), np.clip(tau_l, -tau_max, tau_max)
        effort = effort + (tau_r ** 2 + tau_l ** 2) * dt
        d_u = 3.5 if disturbance and 20 - dt / 2 <= t < 22 - dt / 2 else 0.0
        d_w = 7.0 if disturbance and 40 - dt / 2 <= t < 42 - dt / 2 else 0.0
        mcdc = rp["m_c"] * rp["d_c"]
        u_dot = ((tau_r + tau_l) / rp["b"] + mcdc * om * om) / rp["M11"] + d_u
        w_dot = (rp["d"] / (2 * rp["b"]) * (tau_r - tau_l) - mcdc * om * u) / rp["M22"] + d_w
        x, y = x + (u * c - a * om * s) * dt, y + (u * s + a * om * c) * dt
        psi, u, om = psi + om * dt, u + u_dot * dt, om + w_dot * dt
        prev_ev, prev_ew, started = e_v, e_w, np.ones(p)
        prev_u_ref, prev_w_ref = u_ref, w_ref
    return {"ise_x": ise_x, "ise_y": ise_y, "effort": effort, "fitness": ise_x + ise_y}


PD_VALUES = np.array([[5.0, 0.0], [20.0, 0.05], [1.0, 0.4]])


@pytest.mark.parametrize("tau_max", [None, 5.0])
def test_user_controller_and_scenario_match_numpy_in_x64(tau_max):
    expected = numpy_pd(PD_VALUES, 5e-3, 25.0, tau_max=tau_max)
    with jax.enable_x64(True):
        m = ieho_jax.evaluate(PD_VALUES, scenario=ELLIPSE, controller=PD, dt=5e-3, T=25.0,
                              tau_max=tau_max)
        for name, want in expected.items():
            np.testing.assert_allclose(np.asarray(m[name]), want, rtol=1e-9, err_msg=name)
    m32 = ieho_jax.evaluate(PD_VALUES, scenario=ELLIPSE, controller=PD, dt=5e-3, T=25.0,
                            tau_max=tau_max)
    for name, want in expected.items():
        np.testing.assert_allclose(np.asarray(m32[name]), want, rtol=2e-4, err_msg=name)


def test_kinematic_parameter_tuned_with_a_user_controller_matches_numpy():
    values = np.column_stack([PD_VALUES, [0.3, 1.2, 2.5]])  # kp, kd, k_x
    with jax.enable_x64(True):
        m = ieho_jax.evaluate(values, scenario=ELLIPSE, controller=PD, tuned=("kp", "kd", "k_x"),
                              dt=5e-3, T=10.0)
        for i in range(3):
            want = numpy_pd(values[i, :2], 5e-3, 10.0, k_x=values[i, 2])
            np.testing.assert_allclose(float(m.fitness[i]), want["fitness"][0], rtol=1e-9)


def test_composed_rollout_reproduces_the_earlier_version():
    """Table 4's gains on all three scenarios, paper and realistic options, as 0.1.0 computed."""
    legacy = json.loads((LEGACY / "metrics.json").read_text())
    gains = np.asarray(legacy["gains"])
    for key, want in legacy["metrics"].items():
        scenario, _, variant = key.partition("/")
        opts = dict(noise=(0.01, 0.02), key=7, tau_max=20.0, rho=1e-3) if variant else {}
        got = ieho_jax.evaluate(gains, scenario=scenario, dt=5e-3, **opts).to_dict()
        for name, values in want.items():
            if name == "diverged":
                assert got[name] == values
                continue
            # Float32 rounding only: scenarios 1 and 2 are bit-identical; at the fixed point the
            # first reference differs in the last bit (one formula for eq. 9 now), which the
            # chaotic chatter of the PSO/GWO gains amplifies to ~5e-5 in peak_error and ~2e-6 m
            # in the ~2e-5 m final error (tests/test_oracle.py measured float32's own floor
            # there at 4e-5 m). A modelling error moves these by orders more.
            rtol = 1e-3 if name == "effort" else 1e-4
            atol = 1e-5 if name == "final_error" else 1e-7
            np.testing.assert_allclose(got[name], values, rtol=rtol, atol=atol,
                                       err_msg=f"{key} {name}")


def test_user_controller_tunes_with_every_optimizer():
    algorithms = sorted(OPTIMIZERS) + ["adam"]
    for algorithm in algorithms:
        hp = {"num_clans": 4} if algorithm in ("ieho", "eho") else {}
        r = tune(algorithm, scenario=ELLIPSE, controller=PD, population_size=8,
                 num_generations=3, T=2.0, seed=1, **hp)
        assert r.tuned == ("kp", "kd") and r.controller == "test_pd"
        lower, upper = np.array([0.1, 0.0]), np.array([50.0, 0.5])
        best = np.asarray(r.best_gains)
        assert np.all(best >= lower) and np.all(best <= upper), algorithm
        m = ieho_jax.evaluate(best, scenario=ELLIPSE, controller=PD, T=2.0)
        assert float(m.fitness) == pytest.approx(r.best_fitness, rel=1e-5), algorithm
        assert list(r.history) == sorted(r.history, reverse=True)


def test_user_values_on_four_devices_and_resumed_from_a_checkpoint(tmp_path):
    """In a subprocess with 4 forced host devices: sharded == one device; resumed == whole."""
    script = textwrap.dedent(f"""
        import json, sys
        import numpy as np
        sys.path.insert(0, {str(ROOT / "tests")!r})
        import ieho_jax
        import test_task_architecture as t
        assert len(ieho_jax.sim.api.jax.devices()) == 4
        kw = dict(scenario=t.ELLIPSE, controller=t.PD, population_size=10, num_generations=6,
                  T=2.0, seed=3)
        one = ieho_jax.tune("pso", devices=1, **kw)
        four = ieho_jax.tune("pso", devices=4, **kw)
        assert four.num_devices == 4 and one.num_devices == 1
        np.testing.assert_allclose(four.history, one.history, rtol=1e-5)
        ckpt = {str(tmp_path / "run.npz")!r}

        class Stop(Exception):
            pass

        def stop_after_first(done, total, best):
            if done >= 2:
                raise Stop
        try:
            ieho_jax.tune("pso", devices=4, checkpoint=ckpt, progress=stop_after_first, **kw)
        except Stop:
            pass
        resumed = ieho_jax.tune("pso", devices=4, checkpoint=ckpt, **kw)
        assert resumed.history == four.history and resumed.best_gains == four.best_gains
        print("OK")
    """)
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4")
    proc = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True,
                          text=True, timeout=600, cwd=str(ROOT))
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "OK" in proc.stdout


# ----------------------------------------------------------------------------------------
# Registries


def test_registered_values_are_available_by_name_everywhere(tmp_path):
    ieho_jax.register_controller(PD, replace=True)
    ieho_jax.register_scenario(ELLIPSE, replace=True)
    try:
        small = dict(population_size=8, num_generations=2, T=1.0, dt=0.02, eval_dt=0.02)
        r = tune("pso", scenario="test_ellipse", controller="test_pd", **small)
        assert r.scenario == "test_ellipse" and len(r.best_gains) == 2
        again = tune(**r.config)  # the config names the registered values
        assert again.best_gains == r.best_gains
        records = ieho_jax.compare(["pso"], ["test_ellipse"], [0], tuning_scenario="test_ellipse",
                                   controller="test_pd", **small)
        assert set(records[0]["metrics"]) == {"fixed_point", "test_ellipse"}
        rows = sweep(str(tmp_path / "s.jsonl"), ["gwo"], None, ["test_ellipse"], 1,
                     controller="test_pd", **small)
        assert rows[0]["tuned"] == ["kp", "kd"]
        sub = build_parser()._subparsers._group_actions[0].choices
        for command in ("simulate", "tune", "compare", "sweep"):
            flags = {a.dest: a for a in sub[command]._actions}
            assert "test_pd" in flags["controller"].choices, command
        assert "test_ellipse" in {a.dest: a for a in sub["tune"]._actions}["scenario"].choices
    finally:
        ieho_jax.CONTROLLERS.pop("test_pd", None)
        ieho_jax.SCENARIOS.pop("test_ellipse", None)


def test_registered_optimizer_runs_by_name_and_as_a_factory():
    def make_random(population_size, num_dims, *, num_generations=60):
        s = ieho_jax.get_optimizer("pso", population_size, num_dims,
                                   num_generations=num_generations)
        return s._replace(name="my_pso")

    ieho_jax.register_optimizer("my_pso", make_random)
    try:
        bounds = (np.full(2, -1.0), np.full(2, 2.0))
        by_name = ieho_jax.minimize(lambda x: (x ** 2).sum(-1), bounds, "my_pso",
                                    population_size=8, num_generations=4)
        by_value = ieho_jax.minimize(lambda x: (x ** 2).sum(-1), bounds, make_random,
                                     population_size=8, num_generations=4)
        assert float(by_name.best_fitness) == float(by_value.best_fitness)
        r = tune(make_random, population_size=8, num_generations=2, T=1.0)
        assert r.algorithm == "my_pso"
        assert "my_pso" in {a.dest: a for a in build_parser()._subparsers._group_actions[0]
                            .choices["tune"]._actions}["algorithm"].choices
    finally:
        OPTIMIZERS.pop("my_pso", None)


UNSAFE_NAMES = ["../evil", ".", "..", "x/../../escaped", "a b", "a,b", "-x", "x..y", "x" * 65,
                "\u00e9t\u00e9", 3]


def _unsafe_registrations(name):
    stsm = ieho_jax.CONTROLLERS["stsm"]
    return [
        ("controller", lambda: ieho_jax.register_controller(stsm._replace(name=name))),
        ("scenario", lambda: ieho_jax.register_scenario(ELLIPSE._replace(name=name))),
        ("objective", lambda: ieho_jax.register_objective(
            ieho_jax.Objective(name, "test", {}, lambda key, v, p, m, n: v[:, 0]))),
        ("optimiser", lambda: ieho_jax.register_optimizer(name, OPTIMIZERS["pso"])),
    ]


@pytest.mark.parametrize("name", UNSAFE_NAMES, ids=repr)
def test_registration_refuses_names_that_are_not_safe_file_name_parts(name):
    """A registered name becomes part of file names ('../evil' wrote outside --out, '.'
    collided with a study's config.json): refused at registration, in one line."""
    registries = (ieho_jax.CONTROLLERS, ieho_jax.SCENARIOS, ieho_jax.OBJECTIVES, OPTIMIZERS)
    before = [dict(r) for r in registries]
    for kind, register in _unsafe_registrations(name):
        with pytest.raises((ValueError, TypeError)) as info:
            register()
        message = str(info.value)
        assert "\n" not in message and "name" in message, (kind, message)
    assert [dict(r) for r in registries] == before


def test_every_built_in_and_documented_name_is_a_safe_name():
    from ieho_jax.util.registry import check_name

    documented = ["pd", "test_pd", "line", "test_ellipse", "quadratic", "test_ise_x", "hill",
                  "my_pso", "slow_pso", "mine", "a.b-c_2", "_x"]
    registries = (ieho_jax.CONTROLLERS, ieho_jax.SCENARIOS, ieho_jax.OBJECTIVES, OPTIMIZERS)
    for name in [n for r in registries for n in r] + documented:
        assert check_name(name, "controller") == name


def test_user_optimizer_records_its_strategy_name():
    """Issue 27 item 10: tune(factory) records the strategy's name (not the factory's), and
    its config reruns once that name is registered; before, it says so in one line."""
    def make_mine(population_size, num_dims, *, num_generations=60):
        s = ieho_jax.get_optimizer("pso", population_size, num_dims,
                                   num_generations=num_generations)
        return s._replace(name="item10_pso")

    r = tune(make_mine, population_size=8, num_generations=1, T=1.0)
    assert r.algorithm == r.config["algorithm"] == "item10_pso"
    with pytest.raises(ValueError, match=r"register_optimizer\('item10_pso', factory\)") as info:
        tune(**r.config)
    assert "\n" not in str(info.value)
    ieho_jax.register_optimizer("item10_pso", make_mine)
    try:
        again = tune(**r.config)
        assert again.history == r.history and again.best_gains == r.best_gains
    finally:
        OPTIMIZERS.pop("item10_pso", None)


@pytest.mark.parametrize("call", [
    lambda: ieho_jax.evaluate([1.0, 2.0, 0.1], controller="nope"),
    lambda: ieho_jax.evaluate([1.0, 2.0, 0.1], scenario="nope"),
    lambda: tune("ieho", controller="nope", population_size=8, num_clans=4),
    lambda: tune("nope", population_size=8),
    lambda: tune("pso", objective="nope", population_size=8),
    lambda: ieho_jax.compare(["pso"], ["scenario1"], [0], controller="nope"),
    lambda: ieho_jax.evaluate([1.0, 2.0, 0.1], tuned=("k1", "k1", "k2")),
    lambda: ieho_jax.evaluate([1.0, 2.0, 0.1], tuned=("k1", "lam", "zeta")),
    lambda: ieho_jax.evaluate([1.0, 2.0], tuned=("k1", "k_x"), bounds={"k_x": (0.0, 3.0)}),
    lambda: ieho_jax.evaluate([1.0, 2.0, 0.1, 0.3]),
])
def test_unknown_names_fail_in_one_line_before_compiling(call):
    before = (compiles(), traces("evaluate_jit"))
    with pytest.raises((ValueError, TypeError)) as info:
        call()
    assert "\n" not in str(info.value)
    assert (compiles(), traces("evaluate_jit")) == before


# ----------------------------------------------------------------------------------------
# Tasks as JSON, and files written by the earlier version


@pytest.mark.parametrize("options", [
    {},
    {"objective": "robust", "ensemble": 3, "risk": "cvar", "cvar_alpha": 0.3, "heldout": 5},
    {"tuned": ("k1", "lam", "k2", "k_x"), "bounds": {"k_x": (0.1, 3.0)}, "gains": {"k2": 0.2}},
    {"literal_k2_sign": True, "robot": {"m_c": 20.0}, "noise": (0.02, 0.0), "T": 20.0,
     "scenario": "scenario2", "start": (0.1, 0.2, 0.3), "disturbance": False, "rho": 1e-3},
    {"objective": "realistic", "tau_max": 12.0, "dt": 2e-3, "eval_dt": 5e-4, "penalty": 1e5},
])
def test_task_round_trips_through_json(options):
    task = make_task(**options)
    config = json.loads(json.dumps(task.to_config()))
    again = from_config(config)
    assert again == task
    assert again.to_config() == config
    assert make_task(config) == task  # a config dict is accepted wherever a task is


def test_task_replace_and_objective_defaults():
    realistic = make_task(objective="realistic")
    assert realistic.noise == (0.01, 0.02) and realistic.tau_max == 20.0
    paper = realistic.replace(objective="paper")
    assert paper.noise is None and paper.tau_max is None and paper.rho == 0.0
    mine = make_task(objective="realistic", tau_max=8.0).replace(objective="paper")
    assert mine.tau_max == 8.0  # given by the user: kept


def test_new_tuned_or_bounds_keep_the_base_tasks_custom_bounds():
    """Issue 27 item 8: overrides merge with the base task (as gains= does); a new controller
    still starts from its own bounds."""
    base = make_task(bounds={"k1": (1.0, 2.0)})
    wider = make_task(base, tuned=("k1", "lam", "k2", "k_x"))  # what tune(task=...) does
    assert wider.bounds == ((1.0, 0.01, 0.0, 0.05), (2.0, 30.0, 1.0, 5.0))
    more = base.replace(bounds={"lam": (1.0, 3.0)})
    assert more.bounds == ((1.0, 1.0, 0.0), (2.0, 3.0, 1.0))
    both = base.replace(tuned=("lam", "k1"), bounds={"lam": (1.0, 3.0)})
    assert both.bounds == ((1.0, 1.0), (3.0, 2.0))
    assert base.replace(tuned=("lam", "k2")).bounds == make_task(tuned=("lam", "k2")).bounds
    assert base.replace(controller="pid").bounds == make_task(controller="pid").bounds
    arrays = base.replace(bounds=((0.5, 0.5, 0.0), (1.0, 1.0, 0.5)))  # a whole box replaces
    assert arrays.bounds == ((0.5, 0.5, 0.0), (1.0, 1.0, 0.5))
    assert from_config(wider.to_config()) == wider


@pytest.mark.parametrize("name", ["tune_robust.json", "tune_hybrid.json"])
def test_tune_config_of_the_earlier_version_reruns(name):
    old = json.loads((LEGACY / name).read_text())
    assert "task" not in old["config"]  # really the flat format of 0.1.0
    config = dict(old["config"])
    if config.get("objective") == "robust":
        # 0.1.0 had no model uncertainty (docs/model.md#model_uncertainty): as keywords, the flat
        # config now means today's default (uncertainty on), so the old run needs it switched off.
        # (Read as a config, by make_task / from_config, it is switched off automatically.)
        config["uncertainty"] = False
        assert not make_task(old["config"]).objective.settings.get("uncertainty", False)
    r = tune(**config)
    np.testing.assert_allclose(r.best_gains, old["best_gains"], rtol=1e-6)
    assert r.best_fitness == pytest.approx(old["best_fitness"], rel=1e-6)
    np.testing.assert_allclose(r.history, old["history"], rtol=1e-6)


def test_compare_directory_of_the_earlier_version_resumes(tmp_path):
    out = tmp_path / "compare"
    shutil.copytree(LEGACY / "compare", out)
    before = {p.name: p.read_bytes() for p in (out / "records").iterdir()}
    # the earlier version searched the paper's box on every objective; the realistic objective's
    # default box is wider now (docs/model.md#default_boxes), so the call that resumes it
    # names that box (without it the configs differ in the bounds and nothing is resumed)
    paper_box = {"k1": (0.01, 30.0), "k2": (0.0, 1.0)}
    setup = prepare_compare(["pso", "gwo"], ["scenario1"], range(2), population_size=8,
                            num_generations=2, T=1.0, dt=0.02, eval_dt=0.02,
                            objective="realistic", bounds=paper_box)
    assert upgrade_compare_config(json.loads((out / "config.json").read_text())) == setup.config
    done = report_files.open_compare_dir(str(out), setup.config, upgrade=upgrade_compare_config)
    assert sorted((r["algorithm"], r["seed"]) for r in done) == [
        ("gwo", 0), ("gwo", 1), ("pso", 0), ("pso", 1)]
    ran = []
    records = run_compare(setup, done=done, on_batch=lambda a, r: ran.append(a))
    assert ran == [] and len(records) == 4  # nothing rerun
    assert {p.name: p.read_bytes() for p in (out / "records").iterdir()} == before
    other = prepare_compare(["pso", "gwo"], ["scenario1"], range(2), population_size=8,
                            num_generations=3, T=1.0, dt=0.02, eval_dt=0.02,
                            objective="realistic", bounds=paper_box)
    with pytest.raises(ValueError, match="num_generations"):
        report_files.open_compare_dir(str(out), other.config, upgrade=upgrade_compare_config)
    wider = prepare_compare(["pso", "gwo"], ["scenario1"], range(2), population_size=8,
                            num_generations=2, T=1.0, dt=0.02, eval_dt=0.02,
                            objective="realistic")
    with pytest.raises(ValueError, match="bounds"):
        report_files.open_compare_dir(str(out), wider.config, upgrade=upgrade_compare_config)


def test_sweep_file_of_the_earlier_version_resumes(tmp_path):
    path = tmp_path / "sweep.jsonl"
    shutil.copy(LEGACY / "sweep.jsonl", path)
    old = path.read_bytes()
    before = compiles()
    records = sweep(str(path), ["pso"], {"w": [0.5, 0.7]}, ["scenario1"], 2, population_size=8,
                    num_generations=2, T=1.0, dt=0.02, eval_dt=0.02)
    assert len(records) == 4 and compiles() == before  # every run found, none rerun
    assert path.read_bytes() == old
    assert len(read_records(str(path))) == 4


# ----------------------------------------------------------------------------------------
# One-way layers (import-linter)


def _lint(root: Path) -> subprocess.CompletedProcess:
    exe = shutil.which("lint-imports")
    if exe is None:
        pytest.skip("import-linter is not installed (pip install -e '.[dev]')")
    env = dict(os.environ, PYTHONPATH=str(root))
    return subprocess.run([exe, "--config", str(root / "pyproject.toml")], cwd=str(root),
                          env=env, capture_output=True, text=True, timeout=300)


def test_import_layers_hold_and_the_contract_catches_an_upward_import(tmp_path):
    kept = _lint(ROOT)
    assert kept.returncode == 0, kept.stdout[-2000:]
    scratch = tmp_path / "scratch"
    shutil.copytree(ROOT / "ieho_jax", scratch / "ieho_jax",
                    ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", scratch / "pyproject.toml")
    robot = scratch / "ieho_jax" / "physics" / "robot.py"
    robot.write_text(robot.read_text() + "\nimport ieho_jax.tuning.engine  # points up\n")
    broken = _lint(scratch)
    assert broken.returncode != 0
    assert "ieho_jax.physics.robot -> ieho_jax.tuning.engine" in broken.stdout


def test_checkpoint_of_the_earlier_version_resumes(tmp_path):
    from ieho_jax.tuning import checkpoint as ckpt

    run = json.loads((LEGACY / "checkpoint_run.json").read_text())
    path = tmp_path / "run.npz"
    shutil.copy(LEGACY / "checkpoint.npz", path)
    meta, history, _ = ckpt.read(str(path))
    assert "task" not in meta["fingerprint"] and meta["done"] == 2  # stopped half-way
    seen = []
    # the run searched the paper's box, then every objective's default; the realistic
    # objective's default box is wider now (docs/model.md#default_boxes): the call names it
    call = {**run["call"], "bounds": {"k1": (0.01, 30.0), "k2": (0.0, 1.0)}}
    resumed = tune("ieho", checkpoint=str(path), progress=lambda d, t, b: seen.append(d),
                   **call)
    assert seen[0] == 2  # started from the saved generation 2, not from 0
    assert list(resumed.best_gains) == run["best_gains"]
    assert list(resumed.history) == run["history"]
    assert "task" in ckpt.read(str(path))[0]["fingerprint"]  # saved again in today's layout
    shutil.copy(LEGACY / "checkpoint.npz", path)
    with pytest.raises(ValueError, match="another run"):
        tune("ieho", checkpoint=str(path), **{**call, "seed": 6})
    with pytest.raises(ValueError, match="another run"):  # today's default box: another run
        tune("ieho", checkpoint=str(path), **run["call"])


def test_user_objective_by_value_and_by_name():
    from ieho_jax.sim.rollout import rollout

    def ise_x_only(key, values, params, model, num_steps, *, smooth=False, noisy=True):
        return rollout(values, params, model, num_steps, key, smooth=smooth,
                       noisy=noisy)[0].ise_x

    obj = ieho_jax.Objective("test_ise_x", "ISE_x alone", {"tau_max": 15.0}, ise_x_only)
    small = dict(population_size=8, num_generations=3, T=2.0, seed=2)
    r = tune("pso", objective=obj, **small)
    assert r.objective == "test_ise_x"
    m = ieho_jax.evaluate(r.best_gains, T=2.0, tau_max=15.0)  # the objective's own option
    assert float(m.ise_x) == pytest.approx(r.best_fitness, rel=1e-5)
    assert float(m.fitness) > r.best_fitness  # ISE_x + ISE_y would be larger
    ieho_jax.register_objective(obj)
    try:
        again = tune("pso", objective="test_ise_x", **small)
        assert again.best_gains == r.best_gains and tune(**again.config).history == again.history
    finally:
        ieho_jax.OBJECTIVES.pop("test_ise_x", None)
