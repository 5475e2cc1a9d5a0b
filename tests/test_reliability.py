"""Reading a result (issue 24): values on a bound of the search box, and the winner of a noisy
objective re-evaluated on fresh noise keys (ieho_jax.tuning.reliability)."""

import dataclasses
import json

import jax
import numpy as np
import pytest
from cli_run import run_cli

import ieho_jax
from ieho_jax.sim.task import make_task
from ieho_jax.tuning import engine, reliability
from ieho_jax.tuning.compare import prepare_compare, run_compare
from ieho_jax.tuning.records import check_record, read_records
from ieho_jax.tuning.sweep import sweep
from ieho_jax.tuning.tune import TuneResult

jax.devices()  # initialise the backend: in-process CLI calls must not change the device count

SMALL = dict(population_size=10, num_generations=3, T=2.0, dt=0.01, eval_dt=0.01)
TINY_BOX = {"k1": (0.01, 0.02), "lam": (0.01, 0.02)}  # the optimum (k1, lam ~ 20) is outside
CLI_SMALL = ["--population-size", "10", "--num-generations", "3", "--T", "2", "--dt", "0.01",
             "--eval-dt", "0.01", "--num-clans", "5"]


# ----------------------------------------------------------------------------------------
# Pure functions


def test_on_bound_marks_values_within_the_tolerance_of_a_bound_only():
    names = ("a", "b", "c", "d")
    lower, upper = np.zeros(4), np.array([1.0, 10.0, 2.0, 1.0])
    tol = reliability.BOUND_RTOL
    values = [0.5 * tol, 10.0 - 0.5 * tol * 10, 1.0, 2 * tol]
    assert reliability.on_bound(values, lower, upper, names) == {"a": "lower", "b": "upper"}
    assert reliability.on_bound([0.5, 5.0, 1.0, 0.5], lower, upper, names) == {}
    with pytest.raises(ValueError):
        reliability.on_bound([0.5, 5.0], lower, upper, names)


def test_widen_hint_and_warning_follow_the_box_and_the_law():
    stsm = make_task(bounds={"k2": (0.0, 1.0)})
    assert reliability.widen_hint(stsm, {"k2": "upper"}) == "--bounds k2=0,10"  # 0 to decades
    assert reliability.widen_hint(stsm, {"k1": "upper"}) == "--bounds k1=0.01,300"
    assert reliability.widen_hint(stsm, {"k1": "lower"}) == "--bounds k1=0.001,30"
    assert reliability.widen_hint(stsm, {}) == ""
    narrow = make_task(bounds={"k1": (1.0, 2.0)})
    assert reliability.widen_hint(narrow, {"k1": "upper"}) == "--bounds k1=1,3"  # one width
    assert reliability.widen_hint(narrow, {"k1": "lower"}) == "--bounds k1=0,2"  # k1 >= 0
    smc = make_task(controller="smc", bounds={"phi": (0.5, 1.0)})
    assert reliability.widen_hint(smc, {"phi": "lower"}) == "--bounds phi=0.05,1"  # phi > 0
    # PID's Kd >= 0 is the law's own bound: never crossed
    pid = make_task(controller="pid")
    assert reliability.widen_hint(pid, {"Kd": "lower"}) == "Kd: bound required by the law"
    line = reliability.bound_warning(stsm, [5.0, 5.0, 1.0], {"k2": "upper"})
    assert line == ("k2 is on its upper bound 1 of [0, 1]: the box decides it; widen it, "
                    "e.g. --bounds k2=0,10")
    both = reliability.bound_warning(pid, [100.0, 5.0, 0.0], {"Kp": "upper", "Kd": "lower"})
    assert both.startswith("Kp is on its upper bound 100 of [0.01, 100], Kd is on its lower "
                           "bound 0 of [0, 1]: the box decides them; widen them, e.g. "
                           "--bounds Kp=0.01,1000")
    assert "Kd: bound required by the law" in both
    assert reliability.bound_warning(stsm, [5.0, 5.0, 0.5], {}) is None


def test_reevaluations_is_a_task_setting_written_only_when_set():
    assert make_task().reevaluations == reliability.NUM_REEVALUATIONS == 32
    assert "reevaluations" not in make_task().to_config()  # default configs unchanged
    assert make_task(reevaluations=8).to_config()["reevaluations"] == 8
    with pytest.raises(ValueError, match="reevaluations"):
        make_task(reevaluations=1)


# ----------------------------------------------------------------------------------------
# Results on the bounds (noise-free: exact fitness, no re-evaluation)


@pytest.fixture(scope="module")
def pinned():
    return ieho_jax.tune(bounds=TINY_BOX, num_clans=5, **SMALL)


def test_a_result_pinned_to_the_box_says_so_and_its_fitness_is_exact(pinned):
    assert pinned.on_bound["k1"] == pinned.on_bound["lam"] == "upper"
    assert pinned.reevaluation is None  # noise-free: nothing to re-evaluate
    assert pinned.unbiased_fitness == pinned.best_fitness
    out = pinned.to_dict()
    assert out["on_bound"] == pinned.on_bound and out["reevaluation"] is None
    assert "k1 is on its upper bound 0.02 of [0.01, 0.02]" in pinned.bound_warning


def test_an_interior_result_is_on_no_bound():
    # uniform random samples: the best of 30 is interior (no update clips it to the box)
    result = ieho_jax.tune("random", **SMALL)
    lower, upper = make_task().box
    assert np.all((np.array(result.best_solution) > lower) & (np.array(result.best_solution)
                                                              < upper))
    assert result.on_bound == {} and result.bound_warning is None


def test_cli_marks_pinned_values_and_warns_once(pinned, capsys):
    assert run_cli(["tune", *CLI_SMALL, "--bounds", "k1=0.01,0.02", "--bounds",
                    "lam=0.01,0.02"]) == 0
    out = capsys.readouterr().out
    rows = {ln.split()[0]: ln for ln in out.splitlines() if ln.strip()}
    assert "at upper bound" in rows["k1"] and "at upper bound" in rows["lam"]
    warnings = [ln for ln in out.splitlines() if "the box decides" in ln]
    assert len(warnings) == 1 and warnings[0].startswith("warning: k1 is on its upper bound")
    assert "--bounds k1=0.01,0.03" in warnings[0]
    assert "fresh noise keys" not in out  # noise-free objective
    assert run_cli(["tune", *CLI_SMALL, "--bounds", "k1=0.01,0.02", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["on_bound"]["k1"] == "upper" and data["reevaluation"] is None


def test_old_results_without_the_keys_still_read(pinned):
    new = pinned.to_dict()
    assert TuneResult.from_dict(new) == pinned
    old = {k: v for k, v in new.items() if k not in ("on_bound", "reevaluation")}
    back = TuneResult.from_dict({**old, "files": ["result.json"]})
    assert back.on_bound == {} and back.reevaluation is None
    assert back.unbiased_fitness == back.best_fitness and back.bound_warning is None
    assert dataclasses.replace(back, on_bound=pinned.on_bound) == pinned


# ----------------------------------------------------------------------------------------
# Noisy objectives: the best of noisy evaluations against fresh noise


NOISY = dict(objective="realistic", **SMALL)


@pytest.fixture(scope="module")
def noisy_records():
    # 30 generations, each on fresh noise: the best-so-far is a minimum over 30 noise draws
    setup = prepare_compare(["ieho"], ["scenario1"], range(4), tuning_scenario="scenario1",
                            hyperparams={"ieho": {"num_clans": 5}},
                            **{**NOISY, "num_generations": 30})
    return setup, run_compare(setup)


def test_compare_records_carry_both_keys_and_the_reevaluation_is_less_optimistic(
        noisy_records):
    setup, records = noisy_records
    for r in records:
        assert r["on_bound"] == reliability.bound_report(r["best_gains"], setup.task)
        re = r["reevaluation"]
        assert re["n"] == 32 and re["dt"] == setup.task.dt
        assert re["seed"] == reliability.REEVAL_SEED != engine.EVAL_NOISE_SEED
        assert re["ci95"][0] < re["mean"] < re["ci95"][1] and re["std"] > 0
    # the tuning fitness is a minimum over noisy evaluations: biased low on average
    tuning = np.mean([r["best_fitness"] for r in records])
    fresh = np.mean([r["reevaluation"]["mean"] for r in records])
    assert fresh >= tuning, (fresh, tuning)
    assert sum(r["reevaluation"]["mean"] > r["best_fitness"] for r in records) >= 3


def test_reevaluate_is_the_objective_on_the_documented_keys(noisy_records):
    setup, records = noisy_records
    task = setup.task
    values = np.array([r["best_gains"] for r in records[:2]])
    got = reliability.reevaluate(values, task, 4)
    keys = jax.random.split(jax.random.fold_in(jax.random.key(reliability.REEVAL_SEED), 0), 4)
    objective = engine.objective_fitness(task)
    by_hand = np.array([np.asarray(objective(k, values, task.params(), task.num_steps()))
                        for k in keys])  # (keys, rows)
    for row, entry in zip(by_hand.T, got):
        np.testing.assert_allclose(entry["mean"], row.mean(), rtol=1e-5)
        np.testing.assert_allclose(entry["std"], row.std(ddof=1), rtol=1e-3)
        assert entry["n"] == 4
    # noise-free task: its fitness is exact
    assert reliability.reevaluate(values, task.replace(objective="paper"), 4) == [None, None]


def test_tune_reevaluates_a_noisy_winner(noisy_records):
    setup, _ = noisy_records
    result = ieho_jax.tune(num_clans=5, reevaluations=4, **NOISY)
    (expected,) = reliability.reevaluate(np.array(result.best_solution)[None],
                                         make_task(result.config["task"]), 4)
    assert result.reevaluation == expected
    assert result.unbiased_fitness == expected["mean"]
    assert result.config["task"]["reevaluations"] == 4


# ----------------------------------------------------------------------------------------
# Sweep records and their validation


def test_sweep_records_carry_both_keys_and_old_lines_still_read(tmp_path):
    out = str(tmp_path / "sweep.jsonl")
    (record,) = sweep(out, ["ieho"], None, ["scenario1"], 1, bounds=TINY_BOX,
                      hyperparams={"ieho": {"num_clans": 5}}, **SMALL)
    assert record["on_bound"]["k1"] == "upper" and record["reevaluation"] is None
    assert check_record(record) is None
    old = {k: v for k, v in record.items() if k not in ("on_bound", "reevaluation")}
    assert check_record(old) is None
    noisy = {**record, "reevaluation": {"mean": 0.5, "ci95": [0.4, 0.6], "std": 0.1, "n": 32,
                                        "dt": 0.01, "seed": reliability.REEVAL_SEED}}
    assert check_record(noisy) is None
    assert "on_bound" in check_record({**record, "on_bound": {"k1": "top"}})
    assert "reevaluation" in check_record({**record, "reevaluation": {"n": 32}})
    with open(out, "a") as f:
        f.write(json.dumps({**old, "run_id": "0" * 16}) + "\n")
    assert len(read_records(out)) == 2


def test_bound_report_measures_a_log_scaled_box_in_decades():
    """0.0101 in k1's [0.01, 30]: within 0.1 % of the linear width (0.03) of the lower bound,
    but 0.0043 decades above it on a log scale, more than 0.1 % of its 3.48 decades."""
    from ieho_jax.sim.task import make_task
    from ieho_jax.tuning.reliability import bound_report

    values = [0.0101, 2.0, 0.5]
    assert bound_report(values, make_task()) == {"k1": "lower"}
    assert bound_report(values, make_task(scale={"k1": "log"})) == {}
    assert bound_report([0.01, 2.0, 1.0], make_task(scale={"k1": "log"})) == {
        "k1": "lower", "k2": "upper"}
