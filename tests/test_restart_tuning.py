"""ipop-cmaes / bipop-cmaes in tune, compare, sweep and the CLI (tiny budgets)."""

import json

import numpy as np
import pytest
from cli_run import run_cli

import ieho_jax
from ieho_jax.tuning.compare import prepare_compare, run_compare
from ieho_jax.tuning.sweep import prepare_sweep, run_sweep

TASK = dict(T=1.0, dt=0.02, eval_dt=0.02, bounds=((1.0, 1.0, 0.0), (5.0, 4.0, 0.5)))


@pytest.fixture(scope="module")
def result():
    return ieho_jax.tune("ipop-cmaes", max_evaluations=60, **TASK)


def test_tune_counts_records_and_reruns(result):
    assert result.num_evaluations == 60
    config = result.config
    assert config["max_evaluations"] == 60 and config["num_generations"] is None
    assert config["population_size"] == 7  # 4 + ⌊3 ln 3⌋
    log = config["restarts"]
    assert sum(r["evaluations"] for r in log) == 60 and log[-1]["stop"] == "maxfevals"
    assert len(result.history) == sum(r["generations"] for r in log)
    assert np.all(np.diff(result.history) <= 0)
    again = ieho_jax.tune(**json.loads(json.dumps(config)))
    assert again.best_fitness == result.best_fitness and again.history == result.history


def test_tune_refuses_generations_and_checkpoints(tmp_path):
    with pytest.raises(ValueError, match="num_generations"):
        ieho_jax.tune("bipop-cmaes", num_generations=3, **TASK)
    with pytest.raises(ValueError, match="max_evaluations"):
        ieho_jax.tune("bipop-cmaes", **TASK)
    with pytest.raises(ValueError, match="checkpoint"):
        ieho_jax.tune("ipop-cmaes", max_evaluations=60, checkpoint=str(tmp_path / "c.npz"),
                      **TASK)


@pytest.mark.slow
def test_compare_and_sweep_accept_the_names(result, tmp_path):
    setup = prepare_compare(["ipop-cmaes", "random"], ["scenario1"], [0],
                            tuning_scenario="scenario1", population_size=10,
                            max_evaluations=60, **TASK)
    assert setup.config["max_evaluations"] == 60 and setup.config["num_generations"] == 6
    records = {r["algorithm"]: r for r in run_compare(setup)}
    ipop = records["ipop-cmaes"]
    assert ipop["num_evaluations"] == 60 and ipop["restarts"] == result.config["restarts"]
    assert ipop["best_fitness"] == result.best_fitness  # seed 0: the tune run
    assert len(records["random"]["history"]) == 6
    out = tmp_path / "sweep.jsonl"
    sweep = prepare_sweep(str(out), ["ipop-cmaes"], {"sigma0": [0.3, 0.2]}, ["scenario1"],
                          [0], max_evaluations=60, **TASK)
    rows = run_sweep(sweep)
    assert [r["grid"]["sigma0"] for r in rows] == [0.3, 0.2]
    assert all(r["num_evaluations"] == 60 and r["restarts"] for r in rows)
    assert rows[0]["best_fitness"] == result.best_fitness
    assert rows[1]["config"]["hyperparams"]["sigma0"] == 0.2


def test_cli_tune_max_evaluations(capsys):
    rc = run_cli(["tune", "--algorithm", "bipop-cmaes", "--max-evaluations", "40", "--T", "1",
                  "--dt", "0.02", "--eval-dt", "0.02", "--json"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["num_evaluations"] == 40 and out["config"]["max_evaluations"] == 40
