"""Values identified by more than their name (issue 27, item 2).

A controller, scenario, objective or optimiser that is not the built-in of its name is
recorded with the fingerprint of its definition (``ieho_jax.util.fingerprint``) in configs,
hence in run ids, compare/study directory configs and checkpoint fingerprints; reading a
config whose value is not the one registered under its name now is refused in one line.
Built-in values are recorded by name alone, as every earlier version wrote them
(tests/data/v0.2).

Most checks need no compilation (configs, run ids, directory and checkpoint checks come
before anything compiles); the two tuning runs use T = 1 s, dt = 0.02 s, P = 4, G = 1.
"""

from __future__ import annotations

import functools
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import ieho_jax
from ieho_jax.optimizers.pso import make_pso
from ieho_jax.optimizers.registry import OPTIMIZERS, algorithm_identity
from ieho_jax.physics import STSM, Scenario
from ieho_jax.physics.controllers import CONTROLLERS, check_controller
from ieho_jax.physics.scenarios import SCENARIOS
from ieho_jax.report.files import open_compare_dir
from ieho_jax.report.study import open_study_dir
from ieho_jax.sim.objectives import OBJECTIVES, get_objective
from ieho_jax.sim.task import from_config, make_task
from ieho_jax.tuning import checkpoint as ckpt
from ieho_jax.tuning import engine, prepare_compare, prepare_sweep, tune
from ieho_jax.tuning.study import prepare_study
from ieho_jax.tuning.tune import tune_config
from ieho_jax.util.errors import ParameterError
from ieho_jax.util.fingerprint import definition_hash

DATA = Path(__file__).resolve().parent / "data" / "v0.2"
TINY = dict(T=1.0, dt=0.02, eval_dt=0.02)
RUN = dict(population_size=4, num_generations=1, **TINY)


def doubled_k1_law(gains, inp, state, ctx):
    """STSM's law with k1 doubled: another law than the built-in's."""
    k1, lam, k2 = gains
    return STSM.law((2.0 * k1, lam, k2), inp, state, ctx)


def halved_k1_law(gains, inp, state, ctx):
    k1, lam, k2 = gains
    return STSM.law((0.5 * k1, lam, k2), inp, state, ctx)


def doubled_fitness(key, values, params, model, num_steps, **flags):
    return 2.0 * OBJECTIVES["paper"].fitness(key, values, params, model, num_steps, **flags)


def _one_line(exc: BaseException) -> str:
    msg = str(exc)
    assert msg and "\n" not in msg, msg
    return msg


@pytest.fixture(autouse=True)
def _registries():
    """Every registration a test makes is undone (the built-ins restored)."""
    saved = [(r, dict(r)) for r in (CONTROLLERS, SCENARIOS, OBJECTIVES, OPTIMIZERS)]
    yield
    for registry, items in saved:
        registry.clear()
        registry.update(items)


# ---------------------------------------------------------------- the examples


def test_unregistered_value_with_a_builtin_name_does_not_rerun_the_builtin():
    """``STSM._replace(law=...)`` tuned; ``tune(**r.config)`` reran the built-in STSM (0.519311
    vs 0.515309). Now the config records the law's fingerprint and is refused."""
    mine = STSM._replace(law=doubled_k1_law)
    # the config tune(..., controller=mine) returns (r.config), without running it
    config = tune_config(engine.plan_strategy("pso", make_task(controller=mine, **TINY), 4, 1),
                         0)
    assert config["task"]["controller"] == "stsm"
    assert config["task"]["controller_fingerprint"] == CONTROLLERS.fingerprint(mine)
    with pytest.raises(ParameterError, match="not the controller registered") as info:
        tune(**config)  # refused before anything compiles
    assert "register the same definition" in _one_line(info.value)
    # registered under its name (replace=True), the same config reads back as that value
    ieho_jax.register_controller(mine, replace=True)
    assert make_task(config["task"]).controller.law is doubled_k1_law


def test_sweep_file_with_a_builtin_run_does_not_answer_for_a_user_value(tmp_path):
    """The built-in's record in a sweep file answered for a same-named user value (the same
    run id): the user's runs now have their own ids, so the file has none of them."""
    out = str(tmp_path / "sweep.jsonl")
    builtin = prepare_sweep(out, ["pso"], seeds=2, **RUN).batches[0]
    user = prepare_sweep(out, ["pso"], seeds=2, controller=STSM._replace(law=doubled_k1_law),
                         **RUN).batches[0]
    assert not set(user.ids.values()) & set(builtin.ids.values())
    assert all(c["task"]["controller_fingerprint"] for c in user.configs.values())
    assert all("controller_fingerprint" not in c["task"] for c in builtin.configs.values())


def test_replaced_registration_refuses_stale_compare_and_study_directories(tmp_path):
    ieho_jax.register_controller(STSM._replace(name="id_ctl", law=doubled_k1_law))
    kw = dict(algorithms=("pso",), scenarios=("scenario1",), seeds=1, controller="id_ctl",
              **RUN)
    first = prepare_compare(**kw)
    open_compare_dir(str(tmp_path / "cmp"), first.config)
    study = prepare_study(["id_ctl"], ("pso",), ("scenario1",), 1, **RUN)
    open_study_dir(str(tmp_path / "study"), study)
    sweep_ids = prepare_sweep(str(tmp_path / "s.jsonl"), ["pso"], controller="id_ctl",
                              **RUN).batches[0].ids
    ieho_jax.register_controller(STSM._replace(name="id_ctl", law=halved_k1_law), replace=True)
    second = prepare_compare(**kw)
    with pytest.raises(ParameterError, match="controller_fingerprint"):
        open_compare_dir(str(tmp_path / "cmp"), second.config)
    with pytest.raises(ParameterError, match="controller_fingerprint"):
        open_study_dir(str(tmp_path / "study"), prepare_study(["id_ctl"], ("pso",),
                                                              ("scenario1",), 1, **RUN))
    assert prepare_sweep(str(tmp_path / "s.jsonl"), ["pso"], controller="id_ctl",
                         **RUN).batches[0].ids != sweep_ids  # the stale records not reused
    with pytest.raises(ParameterError, match="'id_ctl' .* is not the controller registered"):
        from_config(first.config["task"])


def test_replaced_registration_refuses_a_checkpoint(tmp_path):
    ieho_jax.register_controller(STSM._replace(name="id_ctl", law=doubled_k1_law))
    plan = engine.plan_strategy("pso", make_task(controller="id_ctl", **TINY), 4, 1)
    path = str(tmp_path / "run.npz")
    ckpt.save(path, {"x": np.zeros(2)}, np.zeros(1), 1, ckpt.tune_fingerprint(plan, 0))
    ckpt.for_tune(path, None, plan, 0)  # the same run: accepted
    ieho_jax.register_controller(STSM._replace(name="id_ctl", law=halved_k1_law), replace=True)
    replaced = engine.plan_strategy("pso", make_task(controller="id_ctl", **TINY), 4, 1)
    with pytest.raises(ParameterError, match="belongs to another run.*controller_fingerprint"):
        ckpt.for_tune(path, None, replaced, 0)


def test_config_of_an_unregistered_name_says_to_register_it():
    mine = STSM._replace(name="id_unregistered", law=doubled_k1_law)
    config = make_task(controller=mine, **TINY).to_config()
    with pytest.raises(ParameterError, match="'id_unregistered' is not registered .*unregistered "
                       "value.*register_controller") as info:
        from_config(config)
    _one_line(info.value)


def test_builtin_config_refused_when_its_name_is_registered_with_another_definition():
    config = make_task(**TINY).to_config()
    ieho_jax.register_controller(STSM._replace(law=doubled_k1_law), replace=True)
    with pytest.raises(ParameterError, match="is the built-in one, but 'stsm' is now registered"):
        from_config(config)


def test_user_scenario_and_objective_are_identified():
    def reference(t):
        return 1.0, 1.0, 0.0, 0.0

    def other(t):
        return 2.0, 1.0, 0.0, 0.0

    ieho_jax.register_scenario(Scenario("id_sc", reference, (0.0, 0.0, 0.0)))
    config = make_task(scenario="id_sc", **TINY).to_config()
    assert config["scenario_fingerprint"]
    assert from_config(config).scenario.name == "id_sc"
    ieho_jax.register_scenario(Scenario("id_sc", other, (0.0, 0.0, 0.0)), replace=True)
    with pytest.raises(ParameterError, match="scenario.*'id_sc'.*not the scenario registered"):
        from_config(config)

    paper = OBJECTIVES["paper"]
    ieho_jax.register_objective(paper._replace(name="id_obj"))
    config = make_task(objective="id_obj", **TINY).to_config()
    assert config["objective_fingerprint"] and from_config(config).objective.name == "id_obj"
    ieho_jax.register_objective(paper._replace(name="id_obj", fitness=doubled_fitness),
                                replace=True)
    with pytest.raises(ParameterError, match="not the objective registered"):
        from_config(config)


def _strategy_a(population_size, num_dims, *, num_generations=None):
    return make_pso(population_size, num_dims, num_generations=num_generations)


def _strategy_b(population_size, num_dims, *, num_generations=None):
    return make_pso(population_size, num_dims, num_generations=num_generations)._replace(
        name="b")


def test_user_optimiser_is_identified_in_tune_and_compare_configs():
    ieho_jax.register_optimizer("id_opt", _strategy_a)
    task = make_task(**TINY)
    config = tune_config(engine.plan_strategy("id_opt", task, 4, 1), 0)
    assert config["algorithm_fingerprint"] == algorithm_identity(_strategy_a)
    compare_config = prepare_compare(("id_opt", "pso"), ("scenario1",), 1, **RUN).config
    assert set(compare_config["algorithm_fingerprints"]) == {"id_opt"}
    ieho_jax.register_optimizer("id_opt", _strategy_b, replace=True)
    with pytest.raises(ParameterError, match="'id_opt' .* is not the optimiser registered"):
        tune(**config)  # refused before anything compiles
    assert prepare_compare(("id_opt", "pso"), ("scenario1",), 1, **RUN).config != compare_config
    del OPTIMIZERS["id_opt"]
    with pytest.raises(ParameterError, match="'id_opt' is not registered .*register_optimizer"):
        tune(**config)


# ---------------------------------------------------------------- built-ins unchanged


def test_builtin_values_are_recorded_by_name_alone():
    for name in CONTROLLERS:
        assert CONTROLLERS.identity(CONTROLLERS[name]) is None
        assert CONTROLLERS.identity(check_controller(CONTROLLERS[name])) is None
    for name in SCENARIOS:
        assert SCENARIOS.identity(SCENARIOS.resolve(SCENARIOS[name])) is None
    for name in OBJECTIVES:
        assert OBJECTIVES.identity(OBJECTIVES.resolve(OBJECTIVES[name])) is None
    robust = get_objective("robust", ensemble=3, heldout=2, risk="cvar", uncertainty=False)
    assert OBJECTIVES.identity(robust) is None
    for name in ("ieho", "eho", "pso", "gwo", "random", "de", "cmaes"):
        assert algorithm_identity(name) is None
    config = make_task(controller=STSM, objective=robust, **TINY).to_config()
    assert not [k for k in config if k.endswith("_fingerprint")]


def test_configs_written_by_0_2_read_back_as_they_were():
    configs = [json.loads((DATA / "tune_robust.json").read_text())["config"]]
    configs += [json.loads(line)["config"] for line in (DATA / "sweep.jsonl").read_text()
                .splitlines()]
    configs.append(json.loads((DATA / "compare" / "config.json").read_text()))
    for config in configs:
        assert make_task(config["task"]).to_config() == config["task"]
        assert "algorithm_fingerprint" not in config


# ---------------------------------------------------------------- the fingerprint itself


def _closure(r):
    def reference(t):
        return r * t, t, r, 1.0

    return reference


def _helper_one(t):
    return t


def _helper_two(t):
    return 2 * t


def _calls_one(t):
    return _helper_one(t)


def test_fingerprint_follows_code_constants_closures_and_partial_args():
    assert definition_hash(_closure(1.0)) == definition_hash(_closure(1.0))
    assert definition_hash(_closure(1.0)) != definition_hash(_closure(2.0))
    assert definition_hash(doubled_k1_law) != definition_hash(halved_k1_law)
    assert (definition_hash(functools.partial(_helper_one, 1))
            != definition_hash(functools.partial(_helper_one, 2)))
    before = definition_hash(_calls_one)
    globals()["_helper_one"], saved = _helper_two, _helper_one
    try:  # a module-level function the code calls is part of the definition
        assert definition_hash(_calls_one) != before
    finally:
        globals()["_helper_one"] = saved
    s = Scenario("id_b", lambda t: (1.0, 1.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    held = SCENARIOS.resolve(s)  # wrapped in a BroadcastReference: the same definition
    assert held.reference is not s.reference
    assert SCENARIOS.fingerprint(held) == SCENARIOS.fingerprint(s)


_LAW = """
from ieho_jax.physics import STSM
def law(gains, inp, state, ctx):
    k1, lam, k2 = gains
    return STSM.law((2.0 * k1, lam, k2), inp, state, ctx)
"""


def test_fingerprint_is_the_same_in_every_process():
    here: dict = {}
    exec(_LAW, here)
    mine = CONTROLLERS.fingerprint(STSM._replace(name="x", law=here["law"]))
    code = (_LAW + "from ieho_jax.physics.controllers import CONTROLLERS\n"
            "print(CONTROLLERS.fingerprint(STSM._replace(name='x', law=law)))")
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1]),
           "PYTHONHASHSEED": "12345"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                         check=True).stdout.strip()
    assert out == mine and len(mine) == 16
