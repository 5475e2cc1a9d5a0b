"""The command line as people meet it: one-line errors naming the right flag, readable output,
a status line while JAX compiles, clean --json, and sweep --num-clans."""

import json
import os
import re
import subprocess
import sys

import jax
import pytest
from cli_run import run_cli
from compile_events import compiles

import ieho_jax
from ieho_jax.tuning import prepare_compare
from ieho_jax.tuning.budget import MAX_SEED_COUNT, check_seeds
from ieho_jax.tuning.compare import check_algorithms

jax.devices()  # initialise JAX here: in-process cli.main must not change the device count

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TINY = ["--T", "3", "--dt", "0.01", "--eval-dt", "0.01", "--population-size", "10",
        "--num-generations", "2"]
CLANS = ["--num-clans", "5"]
# the registered population algorithms (and the restart variants, which need max_evaluations)
POPULATION = ("cmaes, de, eho, gwo, ieho, nsga2, pso, random (and with max_evaluations: "
              "ipop-cmaes, bipop-cmaes)")


def env():
    return {**os.environ, "PYTHONPATH": ROOT + os.pathsep + os.environ.get("PYTHONPATH", "")}


BAD = [
    # argparse's errors, blamed on the sub-command (not the top-level usage block)
    (["simulate", "--bogus"], "simulate", "unrecognized arguments: --bogus"),
    (["simulate", "--eval-dt", "0"], "simulate", "unrecognized arguments: --eval-dt 0"),
    (["simulate", "--gains", "a", "b", "c"], "simulate", "argument --gains: not a number: 'a'"),
    (["tune", "--population-size", "ten"], "tune", "invalid int value: 'ten'"),
    (["sweep", "--out", "{tmp}/s.jsonl", "--bogus", "1"], "sweep",
     "unrecognized arguments: --bogus 1"),
    (["compare", *TINY], "compare", "the following arguments are required: --out"),
    (["frobnicate"], None, "argument COMMAND: invalid choice: 'frobnicate'"),
    # the API's messages, with the command's flag names
    (["simulate", "--dt", "0"], "simulate", "--dt must be > 0"),
    (["simulate", "--dt", "0.5", "--T", "0.1"], "simulate",
     "--dt (0.5) must not exceed the horizon --T (0.1)"),
    (["tune", *TINY, "--eval-dt", "0"], "tune", "--eval-dt must be > 0"),
    (["tune", *TINY, "--eval-dt", "10"], "tune", "--eval-dt (10.0) must not exceed the horizon"),
    (["tune", *TINY, "--num-clans", "3"], "tune",
     "--population-size=10 is not divisible by --num-clans=3"),
    (["tune", *TINY, *CLANS, "--seed", "4294967296"], "tune",
     "--seed must be an int in [0, 2**32)"),
    (["tune", *TINY, *CLANS, "--clan-layout", "nope"], "tune", "--clan-layout must be one of"),
    (["tune", *TINY, *CLANS, "--learning-rate", "0.1"], "tune",
     "--learning-rate applies only to the gradient algorithms"),
    (["compare", "--out", "{tmp}/c", *TINY, "--eval-dt", "0"], "compare",
     "--eval-dt must be > 0"),
    (["sweep", "--out", "{tmp}/s.jsonl", *TINY, *CLANS, "--eval-dt", "-1"], "sweep",
     "--eval-dt must be > 0"),
    # compare and sweep list exactly the algorithms they can run
    (["compare", "--out", "{tmp}/c", *TINY, "--algorithms", "pso,adam"], "compare",
     f"'adam' is a gradient optimiser, which runs with tune only; the algorithms that can be "
     f"compared: {POPULATION}"),
    (["sweep", "--out", "{tmp}/s.jsonl", *TINY, "--algorithms", "nope"], "sweep",
     f"unknown algorithm 'nope'; the algorithms that can be compared: {POPULATION}"),
    (["compare", "--out", "{tmp}/c", *TINY, "--algorithms", "pso", *CLANS], "compare",
     "--num-clans applies only to ieho, eho"),
    (["compare", "--out", "{tmp}/c", *TINY, "--seeds", "99999999999"], "compare",
     f"at most {MAX_SEED_COUNT}"),
    (["sweep", "--out", "{tmp}/s.jsonl", *TINY, *CLANS, "--grid", "num_clans=2,5"], "sweep",
     "give --num-clans or --grid num_clans=..., not both"),
    (["sweep", "--out", "{tmp}/s.jsonl", *TINY, *CLANS, "--algorithms", "pso,ieho",
      "--grid", "w=0.5,oops"], "sweep", "--grid w: not a float: 'oops'"),
]


@pytest.mark.parametrize("argv, command, message", BAD,
                         ids=[f"{b[1] or 'ieho-jax'}: {b[2][:40]}" for b in BAD])
def test_bad_input_is_one_line_exit_2_before_compiling(argv, command, message, tmp_path,
                                                       capsys):
    before = compiles()
    rc = run_cli([a.replace("{tmp}", str(tmp_path)) for a in argv])
    captured = capsys.readouterr()
    err = captured.err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1, err
    prog = "ieho-jax" if command is None else f"ieho-jax {command}"
    assert err.startswith(f"{prog}: error: "), err
    assert message in err, err
    assert "Traceback" not in err and "usage:" not in err
    assert captured.out == ""
    assert compiles() == before
    assert not any(tmp_path.iterdir())  # nothing written


def test_api_messages_keep_the_python_names():
    with pytest.raises(ValueError, match=r"^eval_dt must be > 0"):
        ieho_jax.tune(eval_dt=0, T=3.0)
    with pytest.raises(ValueError, match="'adam' is a gradient optimiser") as info:
        check_algorithms(["pso", "adam"])
    listed = str(info.value).split("compared: ")[1]
    assert listed == POPULATION and "adam" not in listed
    assert check_algorithms("PSO") == ("PSO",)


def test_seeds_count_or_list_same_in_cli_and_api():
    assert check_seeds(3) == (0, 1, 2) == check_seeds(range(3)) == check_seeds([0, 1, 2])
    for bad, kind, match in ((2.0, TypeError, "count N"), ("ab", TypeError, "count N"),
                             (0, ValueError, "count N >= 1"), ([1, 1], ValueError, "repeat"),
                             ([0, 1.5], TypeError, "seed must be an int"),
                             (MAX_SEED_COUNT + 1, ValueError, "at most")):
        with pytest.raises(kind, match=match):
            check_seeds(bad)
    small = dict(population_size=10, num_generations=2, T=3.0, dt=0.01, eval_dt=0.01)
    a = prepare_compare(["pso"], seeds=2, **small)
    b = prepare_compare(["pso"], seeds=range(2), **small)
    assert a.seeds == (0, 1) and a.config == b.config  # --seeds 2 is the API's seeds=2


def test_errors_carry_their_parameters_and_the_cli_spells_them_as_flags():
    from ieho_jax.util.errors import ParameterError

    spell = {"dt": "--dt", "eval_dt": "--eval-dt", "T": "--T", "num_clans": "--num-clans",
             "tuned": "--tune"}.get
    with pytest.raises(ParameterError) as info:
        ieho_jax.make_task(eval_dt=0)
    assert info.value.parameter == "eval_dt" and str(info.value) == "eval_dt must be > 0, got 0"
    assert info.value.render(spell) == "--eval-dt must be > 0, got 0"
    with pytest.raises(ParameterError) as info:
        ieho_jax.make_task(dt=0.5, T=0.1)
    assert info.value.parameters == ("dt", "T")
    assert info.value.render(spell) == "--dt (0.5) must not exceed the horizon --T (0.1)"
    with pytest.raises(ParameterError) as info:
        ieho_jax.make_task(tuned=("k1", "k1"))
    assert info.value.render(spell) == "--tune repeats a name: ['k1', 'k1']"
    # only the named parameters are placeholders: prose and other braces stay as written
    err = ParameterError("{dt} at the tuning dt; valid names: dt, num_clans {name: x}", "dt")
    assert err.render(spell) == "--dt at the tuning dt; valid names: dt, num_clans {name: x}"
    assert err.render(lambda name: None) == str(err) == (
        "dt at the tuning dt; valid names: dt, num_clans {name: x}")


def test_tune_report_names_what_was_tuned_with_units(capsys):
    assert run_cli(["tune", *TINY, *CLANS, "--bounds", "k1=1,20"]) == 0
    out = capsys.readouterr().out
    assert "\x1b[" not in out  # not a terminal: no colour codes
    assert "Tuned k1, lam, k2 (stsm controller) on scenario1, paper objective: fitness = " \
           "ISE_x + ISE_y" in out
    assert "ieho, P = 10, G = 2, seed 0" in out and "dt = 0.01 s, T = 3 s" in out
    rows = {ln.split()[0]: ln for ln in out.splitlines() if ln.strip()}
    for name, unit, box in (("k1", "1/s", "[1, 20]"), ("lam", "(m/s)^1/2 / s", "[0.01, 30]"),
                            ("k2", "m/s^2", "[0, 1]")):
        assert unit in rows[name] and box in rows[name], rows[name]
    assert re.search(r"ISE_x\s+\d\.\d{3}\d*\s+m² s", out)  # four significant digits, unit
    assert re.search(r"max torque\s+[\d.]+\s+N m", out)
    assert re.search(r"peak error \(t ≥ 15 s\)\s+n/a\s+horizon T < 15 s", out)  # T = 3 s
    # the columns line up: every metric value ends in the same column
    value_ends = {re.match(r"^(?:ISE_x|IAE_y|max torque|final error)\s+\S+", ln).end()
                  for ln in out.splitlines()
                  if re.match(r"^(?:ISE_x|IAE_y|max torque|final error)\s", ln)}
    assert len(value_ends) == 1, out


def test_simulate_output_names_gains_and_units(capsys):
    assert run_cli(["simulate", "--T", "3", "--dt", "0.01", "--controller", "pid",
                    "--tune", "Kp,k_x", "--gains", "10", "0.5", "--tau-max", "20"]) == 0
    out = capsys.readouterr().out
    assert "Simulated scenario1 under the pid controller: dt = 0.01 s, T = 3 s, torque " \
           "limit 20 N m" in out
    assert re.search(r"^Kp\s+10\s+1/s\s+proportional gain", out, re.M)
    assert re.search(r"^k_x\s+0\.5\s+1/s\s+kinematic-law constant", out, re.M)
    assert re.search(r"control effort\s+[\d.e+-]+\s+N² m² s", out)


def test_json_stdout_is_one_object_and_compile_status_comes_first(capsys):
    assert run_cli(["tune", *TINY, *CLANS, "--json", "--progress"]) == 0
    captured = capsys.readouterr()
    data = json.loads(captured.out)  # the whole of stdout is one JSON object
    assert captured.out.count("\n") == 1 and data["tuned"] == ["k1", "lam", "k2"]
    err = captured.err
    status = err.find("ieho scenario1: compiling the generation step (first call)")
    bar = err.find("2/2")
    assert 0 <= status < bar, err


def test_sweep_num_clans_reaches_the_optimiser(tmp_path, capsys):
    out = tmp_path / "s.jsonl"
    argv = ["sweep", "--out", str(out), "--algorithms", "ieho,pso", "--num-clans", "4",
            "--population-size", "20", "--num-generations", "2", "--T", "3", "--dt", "0.02",
            "--eval-dt", "0.02", "--json"]
    assert run_cli(argv) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["runs"] == 2
    records = {json.loads(line)["algorithm"]: json.loads(line)
               for line in out.read_text().splitlines()}
    assert records["ieho"]["config"]["hyperparams"]["num_clans"] == 4
    assert "num_clans" not in records["pso"]["config"]["hyperparams"]


def test_real_entry_point_one_line_and_use_cpu_cores():
    proc = subprocess.run([sys.executable, "-m", "ieho_jax", "simulate", "--bogus"],
                          capture_output=True, text=True, timeout=120, env=env())
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr == ("ieho-jax simulate: error: unrecognized arguments: --bogus "
                           "(see ieho-jax simulate --help)\n")
    code = ("import ieho_jax, jax\n"
            "first = ieho_jax.use_cpu_cores(2)\n"
            "ieho_jax.evaluate([23.74, 16.843, 4.889e-4], T=1.0, dt=0.01)\n"
            "print(first, jax.device_count(), ieho_jax.use_cpu_cores(2))\n")
    clean = {k: v for k, v in env().items() if k != "XLA_FLAGS"}
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, env=clean)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["True", "2", "False"]  # too late once JAX has started


def test_abbreviated_flags_are_unknown_flags(capsys, tmp_path):
    # argparse would take --scenario for --scenarios (and --pop for --population-size)
    from ieho_jax.cli import main

    for argv in (["sweep", "--scenario", "scenario1", "--out", str(tmp_path / "s.jsonl")],
                 ["tune", "--pop", "8"]):
        try:
            rc = main(argv)
        except SystemExit as exc:  # argparse exits from inside parse_args
            rc = exc.code
        assert rc == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "unrecognized arguments" in err, err
    assert not (tmp_path / "s.jsonl").exists()
