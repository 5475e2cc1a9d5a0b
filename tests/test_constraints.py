"""Hard metric constraints (ieho_jax.sim.constraints) for every optimiser, and the
multi-objective tune (ieho_jax.tuning.pareto): checks before compiling, the feasibility rule,
and short compiled runs (slow)."""

from __future__ import annotations

import json

import jax.numpy as jnp
import numpy as np
import pytest
from cli_run import run_cli

from ieho_jax.optimizers.nsga2 import hypervolume
from ieho_jax.sim import constraints as C
from ieho_jax.sim.task import make_task
from ieho_jax.tuning import engine
from ieho_jax.tuning.pareto import ParetoResult, default_reference
from ieho_jax.tuning.tune import tune
from ieho_jax.util.errors import ParameterError, ParameterTypeError

SMALL = dict(population_size=12, num_generations=5, T=2.0, seed=0)


@pytest.mark.parametrize("kwargs, match", [
    (dict(algorithm="pso", constraints={"torque": 1.0}), "unknown metric 'torque'"),
    (dict(algorithm="pso", constraints={"max_torque": 0.0}), "finite and > 0"),
    (dict(algorithm="pso", constraints={"max_torque": float("nan")}), "finite and > 0"),
    (dict(algorithm="pso", constraints={"peak_error": 0.05}), "T >= 15"),
    (dict(algorithm="adam", constraints={"max_torque": 20.0}), "constraints"),
    (dict(algorithm="pso", objective="robust", constraints={"max_torque": 20.0}),
     "single-rollout"),
    (dict(algorithm="pso", objectives=("ise", "effort")), "apply to nsga2"),
    (dict(algorithm="nsga2", objectives=("ise", "efort")), "unknown metric 'efort'"),
    (dict(algorithm="nsga2", objectives=("ise",)), "2 to 3"),
    (dict(algorithm="nsga2", objectives=("ise", "ise")), "twice"),
    (dict(algorithm="nsga2", objectives="ise,effort", reference_point=(1.0,)),
     "reference_point"),
    (dict(algorithm="nsga2", objectives="ise,effort", objective="robust"), "single-rollout"),
    (dict(algorithm="nsga2", objectives="ise,effort", devices=2), "one device"),
])
def test_bad_objectives_and_constraints_fail_before_compiling(kwargs, match, monkeypatch):
    def refuse(*a, **k):  # nothing may compile
        raise AssertionError("compiled")

    monkeypatch.setattr(engine, "compiled", refuse)
    with pytest.raises(ParameterError, match=match):
        tune(**kwargs, **SMALL)


def test_constraint_bounds_must_be_numbers():
    with pytest.raises(ParameterTypeError, match="constraints"):
        C.check_constraints({"max_torque": "20"})
    with pytest.raises(ParameterTypeError, match="constraints"):
        C.check_constraints([("max_torque", 20.0)])
    assert C.check_constraints({"peak_error": 0.05, "Max_Torque": 20}) == (
        ("max_torque", 20.0), ("peak_error", 0.05))


def test_violation_and_the_feasibility_rule():
    metrics = {"fitness": jnp.asarray([1.0, 0.5, 2.0, 3.0, 0.1]),
               "ise_x": jnp.asarray([0.1, 0.2, 0.3, 0.4, 0.0]),
               "ise_y": jnp.asarray([0.1, 0.2, 0.3, 0.4, 0.0]),
               "max_torque": jnp.asarray([10.0, 30.0, 25.0, 10.0, jnp.nan])}
    cons = C.check_constraints({"max_torque": 20.0, "ise": 0.5})
    cv = np.asarray(C.violation(metrics, cons))
    # relative excesses: torque 30/20 - 1 = 0.5; 25/20 - 1 = 0.25 and ise 0.6/0.5 - 1 = 0.2;
    # ise 0.8/0.5 - 1 = 0.6; NaN -> inf
    np.testing.assert_allclose(cv, [0.0, 0.5, 0.45, 0.6, np.inf], rtol=1e-6)
    f = np.asarray(C.feasibility_fitness(metrics["fitness"], jnp.asarray(cv), 1e6))
    order = np.argsort(f, kind="stable").tolist()
    # the only feasible point first, then the infeasible by violation (not by fitness)
    assert order == [0, 2, 1, 3, 4]
    assert f[0] == 1.0 and f[2] == pytest.approx(1e6 + 0.45)
    assert C.violation_of({"ise_x": 0.3, "ise_y": 0.3, "max_torque": 10.0}, cons) == \
        pytest.approx(0.2)
    assert C.violation_of({"ise_x": 0.1, "ise_y": 0.1, "max_torque": None}, cons) == np.inf


def test_default_reference_point_is_beyond_the_nadir():
    front = np.asarray([[1.0, 4.0], [2.0, 0.0]])
    ref = default_reference(front)
    assert ref[0] == pytest.approx(2.2) and 0 < ref[1] < 1e-9 + 4.4
    np.testing.assert_allclose(default_reference(np.asarray([[1.0, 4.0]])), [1.1, 4.4])


@pytest.mark.slow  # two compiled tuning runs
def test_a_constrained_tune_satisfies_the_bound():
    free = tune("pso", **SMALL)
    torque = free.metrics["max_torque"]
    bound = 0.5 * torque  # the unconstrained winner violates it
    res = tune("pso", constraints={"max_torque": bound}, **SMALL)
    task = make_task(res.config["task"])
    (at_dt,), _ = engine.evaluate_values(np.asarray(res.best_solution)[None], task, dt=task.dt)
    assert at_dt["max_torque"] <= bound  # feasible at the tuning step (noise-free: exact)
    assert res.best_fitness == pytest.approx(at_dt["fitness"], rel=1e-5)  # no penalty added
    assert res.best_fitness >= free.best_fitness  # the bound costs tracking
    assert res.config["constraints"] == {"max_torque": bound}
    assert res.constraints["rule"] == "feasibility"


@pytest.mark.slow  # one compiled NSGA-II tuning run and its CLI twin
def test_nsga2_tune_returns_a_feasible_non_dominated_set(tmp_path):
    res = tune("nsga2", objectives=("ise", "effort"), constraints={"max_torque": 20.0},
               **SMALL)
    assert isinstance(res, ParetoResult) and res.size >= 1
    front = res.front()
    assert front.shape == (res.size, 2)
    for i in range(res.size):  # no point of the set dominates another
        assert not np.any(np.all(front <= front[i], 1) & np.any(front < front[i], 1))
    assert res.hypervolume == pytest.approx(hypervolume(front, res.reference_point))
    task = make_task(res.config["task"])
    at_dt, _ = engine.evaluate_values(np.asarray(res.values), task, dt=task.dt)
    assert all(m["max_torque"] <= 20.0 for m in at_dt)
    np.testing.assert_allclose([[m["ise_x"] + m["ise_y"], m["effort"]] for m in at_dt], front,
                               rtol=1e-4)
    again = ParetoResult.from_dict(json.loads(json.dumps(res.to_dict())))
    assert again.values == res.values and again.hypervolume == res.hypervolume
    out = tmp_path / "cli"
    assert run_cli(["tune", "--algorithm", "nsga2", "--objectives", "ise,effort",
                    "--constraint", "max_torque=20", "--population-size", "12",
                    "--num-generations", "5", "--T", "2",
                    "--out", str(out)]) == 0
    written = json.loads((out / "pareto.json").read_text())
    assert written["values"] == [list(v) for v in res.values]  # the same run
    assert (out / "pareto.png").stat().st_size > 0
