"""Everyday CLI and compare rough edges (issue 27): the tuning scenario of a comparison, one
meaning of repeated --scenarios, plain numbers in messages, hints, locks and precision."""

import warnings

import jax
import pytest

from ieho_jax import cli
from ieho_jax.tuning import prepare_compare, prepare_sweep
from ieho_jax.tuning.compare import TuningScenarioWarning

jax.devices()  # initialise JAX here: in-process cli.main must not change the device count

KW = dict(population_size=8, num_generations=2, T=1.0, dt=0.01, eval_dt=0.01)


def run_cli(argv):
    try:
        return cli.main(argv)
    except SystemExit as exc:
        return exc.code


# ---------------------------------------------------------------- the tuning scenario


def test_compare_given_scenarios_says_which_scenario_it_tunes_on():
    with pytest.warns(TuningScenarioWarning, match="compare tunes on scenario1 .*"
                      r"scenarios=\['scenario2'\] sets only the evaluation scenarios") as rec:
        setup = prepare_compare(["pso"], ["scenario2"], 1, **KW)
    assert setup.task.scenario.name == "scenario1"
    assert rec[0].filename == __file__  # pointed at the user's call
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # the tuning scenario given (either spelling), or no scenarios: nothing to say
        for kw in (dict(tuning_scenario="scenario2"), dict(scenario="scenario2")):
            assert prepare_compare(["pso"], ["scenario2"], 1, **kw, **KW).task.scenario.name \
                == "scenario2"
        assert prepare_compare(["pso"], seeds=1, **KW).config["scenarios"] == [
            "scenario1", "scenario2"]


def test_cli_compare_says_which_scenario_it_tunes_on(tmp_path, capsys):
    code = run_cli(["compare", "--out", str(tmp_path / "c"), "--scenarios", "scenario2",
                    "--algorithms", "nosuch"])
    out, err = capsys.readouterr()
    assert code == 2 and "unknown algorithm 'nosuch'" in err
    assert out.splitlines()[0] == ("tuning on scenario1 (the default --tuning-scenario); "
                                   "--scenarios scenario2 are only evaluated")
    help_text = cli.build_parser()._subparsers._group_actions[0].choices["compare"].format_help()
    assert "Tune on --tuning-scenario" in help_text
    assert "not the scenario tuned on: that is --tuning-scenario" in " ".join(help_text.split())


# ---------------------------------------------------------------- repeated --scenarios


def test_repeated_scenarios_mean_the_same_in_compare_and_sweep(tmp_path):
    parser = cli.build_parser()
    for command in ("compare", "sweep"):
        args = parser.parse_args([command, "--out", "x", "--scenarios", "scenario1",
                                  "--scenarios", "scenario2,scenario1"])
        assert args.scenarios == ["scenario1", "scenario2", "scenario1"]
    # a scenario named twice: compare evaluates it once, sweep tunes on it once
    setup = prepare_compare(["pso"], ["scenario2", "scenario2"], 1, scenario="scenario1", **KW)
    assert setup.eval_scenarios == ("fixed_point", "scenario2")
    sweep = prepare_sweep(tmp_path / "s.jsonl", ["pso"], None, ["scenario2", "scenario2"], 1,
                          **KW)
    assert sweep.config["scenarios"] == ["scenario2"] and len(sweep.batches) == 1
