"""Everyday CLI and compare rough edges (issue 27): the tuning scenario of a comparison, one
meaning of repeated --scenarios, plain numbers in messages, hints, locks and precision."""

import os
import warnings

import jax
import numpy as np
import pytest
from cli_run import run_cli

from ieho_jax import cli
from ieho_jax.tuning import prepare_compare, prepare_sweep

jax.devices()  # initialise JAX here: in-process cli.main must not change the device count

KW = dict(population_size=8, num_generations=2, T=1.0, dt=0.01, eval_dt=0.01)


# ---------------------------------------------------------------- the tuning scenario


def test_compare_given_scenarios_says_which_scenario_it_tunes_on():
    from ieho_jax.tuning.compare import TuningScenarioWarning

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


# ---------------------------------------------------------------- one-line messages


def test_hand_edited_flat_config_with_an_unknown_key_is_refused():
    from ieho_jax.sim.task import make_task

    # a flat (0.1) config: every key it may hold is read, anything else named, not ignored
    with pytest.raises(ValueError, match=r"holds unknown key\(s\) 'controller'; its keys"):
        make_task({"T": 1.0, "controller": "pid"})
    with pytest.raises(ValueError, match=r"unknown key\(s\) 'literal_k2_sing'"):
        make_task({"T": 1.0, "literal_k2_sing": True})
    assert make_task({"T": 1.0, "literal_k2_sign": True}).controller_params.k2_sign == -1.0


@pytest.mark.parametrize("kw, message", [
    (dict(eval_dt=np.float64(-1.0)), "eval_dt must be > 0, got -1.0"),
    (dict(T=np.float32(np.inf)), "T must be finite, got inf"),
    (dict(robot={"m_c": np.float64("nan")}), "robot parameter m_c must be finite, got nan"),
    (dict(eval_dt=10.0), "T=63 s is not a multiple of eval_dt=10 s (6.3 steps); use T = 60 or "
                         "70 s or a step eval_dt that divides T"),
    (dict(objective={"name": "paper"}), "objective must be a name (hardware, paper, realistic, "
                                        "robust) or an Objective, got dict"),
    (dict(objective="nosuch"), "unknown objective 'nosuch'; choose one of hardware, paper, "
                               "realistic, robust or pass an Objective"),
])
def test_messages_show_plain_numbers_and_read_well(kw, message):
    from ieho_jax.sim.task import make_task

    with pytest.raises((ValueError, TypeError)) as info:
        make_task(**kw)
    assert str(info.value) == message


# ---------------------------------------------------------------- compare/study directories

TINY = ["--T", "1", "--dt", "0.01", "--eval-dt", "0.01", "--population-size", "8",
        "--num-generations", "2", "--seeds", "1", "--algorithms", "pso", "--scenarios",
        "scenario1", "--tuning-scenario", "scenario1"]


def test_locked_dir_makes_a_second_holder_wait(tmp_path):
    import threading

    from ieho_jax.util.files import locked_dir

    out, order, waited = tmp_path / "new" / "dir", [], []
    with locked_dir(str(out)):  # created (parents too) and held
        thread = threading.Thread(target=lambda: _hold(out, order, waited))
        thread.start()
        thread.join(1.0)
        assert thread.is_alive() and waited == [True] and order == []
        order.append("first")
    thread.join(30)
    assert order == ["first", "second"] and os.listdir(out) == []  # no lock file left


def _hold(out, order, waited):
    from ieho_jax.util.files import locked_dir

    with locked_dir(str(out), on_wait=lambda: waited.append(True)):
        order.append("second")


def test_compare_waits_for_the_run_holding_its_directory(tmp_path, capsys):
    import fcntl
    import threading
    import time

    out = tmp_path / "c"
    (out / "records").mkdir(parents=True)
    # after the wait this directory fails fast (records without a config): nothing compiles
    (out / "records" / "pso.json").write_text("[]")
    fd = os.open(out, os.O_RDONLY)
    fcntl.flock(fd, fcntl.LOCK_EX)  # another run holds the directory
    result = {}
    thread = threading.Thread(target=lambda: result.setdefault(
        "code", run_cli(["compare", "--out", str(out), *TINY])))
    thread.start()
    seen, t0 = "", time.monotonic()
    while "waiting for another run" not in seen and time.monotonic() - t0 < 120:
        time.sleep(0.1)
        seen += capsys.readouterr().out
    assert f"waiting for another run writing {out} (it holds the directory's lock)" in seen
    thread.join(0.5)
    assert thread.is_alive() and not (out / "config.json").exists()  # it waits, reads nothing
    fcntl.flock(fd, fcntl.LOCK_UN)
    os.close(fd)
    thread.join(60)
    assert result["code"] == 2
    assert "holds records but" in capsys.readouterr().err


def test_a_resumed_study_says_it_only_re_evaluated(tmp_path, capsys, monkeypatch):
    from ieho_jax.report import study as report_study
    from ieho_jax.tuning import study as tuning_study

    finished = [{"algorithm": "pso", "seed": 0}]

    def run_study(setup, *, done, progress, on_batch):
        on_batch("stsm", "pso", finished)  # a finished run whose evaluation was redone
        on_batch("stsm", "gwo", [{"algorithm": "gwo", "seed": 0}])  # a run tuned now
        raise KeyboardInterrupt  # stop before the outputs

    monkeypatch.setattr(report_study, "open_study_dir", lambda out, setup: {"stsm": finished})
    monkeypatch.setattr(report_study, "save_study_records", lambda out, c, a, rs: f"{c}/{a}")
    monkeypatch.setattr(tuning_study, "run_study", run_study)
    args = ["compare", "--controllers", "stsm", "--out", str(tmp_path / "s"), *TINY,
            "--algorithms", "pso,gwo"]
    assert run_cli(args) == 130
    lines = capsys.readouterr().out.splitlines()
    assert "re-evaluated stsm x pso: seeds [0] (resumed; tuned earlier) -> stsm/pso" in lines
    assert "ran stsm x gwo: seeds [0] -> stsm/gwo" in lines
    assert not any(line.startswith("ran stsm x pso") for line in lines)


def test_a_directory_resumed_in_another_precision_is_refused(tmp_path):
    from ieho_jax.report.files import open_compare_dir

    out = str(tmp_path / "c")
    config = prepare_compare(["pso"], ["scenario1"], 1, scenario="scenario1", **KW).config
    assert "x64" not in config  # float32 configs are unchanged
    open_compare_dir(out, config)
    with pytest.raises(ValueError, match="holds a run in float32 and this run is in float64 "
                       r"\(jax_enable_x64\): its records would mix precisions; resume it "
                       "without jax_enable_x64"):
        open_compare_dir(out, {**config, "x64": True})
    from precision import x64

    with x64():
        assert prepare_compare(["pso"], ["scenario1"], 1, scenario="scenario1",
                               **KW).config["x64"] is True


def test_records_without_their_config_say_what_to_do(tmp_path):
    from ieho_jax.report.files import open_compare_dir

    out = tmp_path / "c"
    (out / "records").mkdir(parents=True)
    (out / "records" / "pso.json").write_text("[]")
    config = prepare_compare(["pso"], ["scenario1"], 1, scenario="scenario1", **KW).config
    with pytest.raises(ValueError, match="is missing .it names the run they belong to: restore "
                       "it, remove .* to redo those runs, or use another --out"):
        open_compare_dir(str(out), config)


def test_bbob_instances_have_a_documented_limit():
    from ieho_jax.problems.bbob import MAX_INSTANCE, bbob_data

    assert bbob_data(1, 2, MAX_INSTANCE).xopt.shape == (2,)
    with pytest.raises(ValueError, match=r"instance must be in 1..1000 .*got 1001"):
        bbob_data(1, 2, MAX_INSTANCE + 1)


def test_checkpoint_and_sweep_files_get_their_missing_directories(tmp_path):
    from ieho_jax.tuning import checkpoint as ckpt
    from ieho_jax.tuning.records import open_append

    checkpoint = tmp_path / "a" / "b" / "run.npz"
    assert ckpt.check_path(str(checkpoint)) == str(checkpoint)  # accepted, nothing made
    assert not (tmp_path / "a").exists()
    ckpt.save(str(checkpoint), {"x": np.zeros(2)}, np.zeros(1), 0, {})  # made when saved
    assert checkpoint.exists()
    out = tmp_path / "c" / "d" / "sweep.jsonl"
    setup = prepare_sweep(str(out), ["pso"], None, ["scenario1"], 1, **KW)
    assert setup.out == str(out) and not (tmp_path / "c").exists()
    os.close(open_append(str(out)))  # the sweep's first append makes it
    assert out.exists()
    (tmp_path / "file").write_text("")
    for bad in (lambda p: prepare_sweep(p, ["pso"], None, ["scenario1"], 1, **KW),
                ckpt.check_path):
        with pytest.raises(ValueError, match="is a file, not a directory"):
            bad(str(tmp_path / "file" / "x" / "s.jsonl"))
