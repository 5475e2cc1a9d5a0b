"""compare(): the API on a tiny budget, and the CLI's tables, figures, resume and bad input."""

import importlib
import json
import os
import signal
import subprocess
import sys
import time

import jax
import numpy as np
import pytest
from cli_run import run_cli
from compile_events import compiles

import ieho_jax

tune_mod = importlib.import_module("ieho_jax.tuning")
jax.devices()  # initialise the backend: in-process CLI calls must not change the device count

ALGORITHMS = ("ieho", "pso")  # two keep the CLI runs short; the API test and test_tune add more
CLI_TINY = ["--algorithms", ",".join(ALGORITHMS), "--seeds", "2",
            "--population-size", "10", "--num-clans", "5",
            "--num-generations", "3", "--T", "3", "--dt", "0.01", "--eval-dt", "0.01"]


def test_compare_api_matches_single_runs():
    """Seeds batched with vmap give the runs tune() gives seed by seed."""
    # test_tune's sizes: its compiled single runs are reused when both files run together
    kwargs = dict(population_size=10, num_generations=3, T=3.0, dt=0.01, eval_dt=0.01)
    hp = {"num_clans": 5}
    records = ieho_jax.compare(algorithms=("ieho",), seeds=(0, 3), hyperparams={"ieho": hp},
                               **kwargs)
    assert [(r["algorithm"], r["seed"]) for r in records] == [("ieho", 0), ("ieho", 3)]
    for r in records:
        assert set(r["metrics"]) == {"fixed_point", "scenario1", "scenario2"}
        single = ieho_jax.tune("ieho", seed=r["seed"], hyperparams=hp, **kwargs)
        np.testing.assert_allclose(r["best_gains"], single.best_gains, rtol=1e-5)
        np.testing.assert_allclose(r["history"], single.history, rtol=1e-5)
        np.testing.assert_allclose(r["metrics"]["scenario1"]["ise_x"],
                                   single.metrics["ise_x"], rtol=1e-5)
    # finished records are skipped: nothing runs, nothing compiles
    before = compiles()
    again = ieho_jax.compare(algorithms=("ieho",), seeds=(0, 3), done=records,
                             hyperparams={"ieho": hp},
                             on_batch=lambda *a: pytest.fail("re-ran a finished batch"), **kwargs)
    assert again == records and compiles() == before


@pytest.fixture(scope="module")
def interrupted_then_resumed(tmp_path_factory):
    """Kill a CLI compare after its first record file appears, then rerun it to the end."""
    out = tmp_path_factory.mktemp("compare") / "out"
    cmd = [sys.executable, "-m", "ieho_jax", "compare", "--out", str(out), *CLI_TINY]
    # One XLA device (faster compiles; test_tune runs the CLI over one device per core) and a
    # persistent compilation cache shared by the two runs: only run-time work is repeated.
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=1",
               JAX_COMPILATION_CACHE_DIR=str(tmp_path_factory.mktemp("jax_cache")),
               JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0")
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env)
    records = out / "records"
    deadline = time.monotonic() + 240
    first = None
    while time.monotonic() < deadline and proc.poll() is None:
        done = sorted(p for p in records.glob("*.json")) if records.exists() else []
        if done:
            first = done[0]
            break
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=60)
    assert first is not None, "no record appeared"
    finished = {p.name: (p.stat().st_mtime_ns, p.read_bytes()) for p in records.glob("*.json")}
    assert len(finished) == 1, finished.keys()  # killed in the middle
    rerun = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env)
    return out, finished, rerun


def test_resume_skips_finished_records(interrupted_then_resumed):
    out, finished, rerun = interrupted_then_resumed
    assert rerun.returncode == 0, rerun.stderr
    for name, (mtime, data) in finished.items():
        path = out / "records" / name
        assert path.stat().st_mtime_ns == mtime and path.read_bytes() == data
    done_algs = {n[:-5] for n in finished}
    ran = {ln.split()[1].rstrip(":") for ln in rerun.stdout.splitlines() if ln.startswith("ran ")}
    resumed = {ln.split()[1].rstrip(":") for ln in rerun.stdout.splitlines()
               if ln.startswith("resumed ")}
    assert resumed == done_algs and ran == set(ALGORITHMS) - done_algs
    assert sorted(p.name for p in (out / "records").glob("*.json")) == sorted(
        f"{a}.json" for a in ALGORITHMS)
    assert not [p for p in (out / "records").iterdir() if p.name.endswith(".tmp")]


def test_writes_tables_figures_and_records(interrupted_then_resumed):
    out, _, rerun = interrupted_then_resumed
    assert rerun.returncode == 0, rerun.stderr
    for name in ("table4", "table5", "ranksum"):
        assert (out / f"{name}.md").read_text().count("|") > 20
        assert len((out / f"{name}.csv").read_text().splitlines()) > 3
    table4 = (out / "table4.md").read_text()
    assert "23.74" in table4 and "median seed" in table4  # paper beside ours, caption
    table5 = (out / "table5.md").read_text()
    assert "0.4738" in table5 and "## scenario2" in table5
    ranksum = (out / "ranksum.csv").read_text()
    assert ranksum.count(",ieho,") >= 3
    import matplotlib.image

    for name in ("fig4_fixed_point", "fig5_scenario1", "fig6_scenario2", "fig7_convergence"):
        img = matplotlib.image.imread(out / f"{name}.png")
        assert img.ndim == 3 and img.shape[0] > 300 and img.shape[1] > 500
        assert img[..., :3].std() > 0.05  # not blank
    records = json.loads((out / "records.json").read_text())
    assert len(records) == len(ALGORITHMS) * 2
    for r in records:
        assert {"algorithm", "seed", "best_gains", "best_fitness", "history", "metrics"} <= set(r)
        assert len(r["history"]) == 3 and np.all(np.diff(r["history"]) <= 0)
        assert set(r["metrics"]) == {"fixed_point", "scenario1", "scenario2"}


def test_rerun_with_another_config_is_an_error(interrupted_then_resumed, capsys):
    out, _, _ = interrupted_then_resumed
    argv = ["compare", "--out", str(out), *CLI_TINY]
    argv[argv.index("--num-generations") + 1] = "4"
    before = compiles()
    assert run_cli(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "another configuration" in err and "--num-generations" in err
    assert len(err.splitlines()) == 1 and compiles() == before


@pytest.mark.parametrize(
    "extra, match",
    [
        (["--algorithms", "ieho,nope"], "unknown algorithm"),
        (["--scenarios", "moon"], "scenario"),
        (["--objective", "minimax"], "invalid choice"),
        (["--num-clans", "3"], "divisible by --num-clans=3"),
        (["--seeds", "0"], "--seeds must be >= 1"),
    ],
)
def test_bad_input_one_line_before_compiling(extra, match, tmp_path, capsys):
    before = compiles()
    argv = ["compare", "--out", str(tmp_path / "o"), *CLI_TINY, *extra]
    assert run_cli(argv) == 2
    err = capsys.readouterr().err.strip()
    assert match in err and len(err.splitlines()) == 1, err
    assert compiles() == before
    assert not (tmp_path / "o").exists()  # nothing written either


def test_unwritable_out(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert run_cli(["compare", "--out", str(blocker / "o"), *CLI_TINY]) == 2
    assert "cannot write to output directory" in capsys.readouterr().err


# ----------------------------------------------------------------------------------------
# Rank-sum tests: what scipy computes, and the note that says so


@pytest.mark.parametrize("a, b, expected", [
    # close but completely separated values are ranked, not taken as all equal (the old
    # np.allclose test turned both into U = 2, p = 1)
    ([1.0, 1.000001], [1.000003, 1.000004], (0.0, 1 / 3)),
    ([1e-9, 2e-9], [3e-9, 4e-9], (0.0, 1 / 3)),
    ([0.0, 1.0], [2.0, 3.0], (0.0, 1 / 3)),          # exact: no ties, 2 values each
    ([0.0, 0.0], [2.0, 3.0], (0.0, 0.22067136)),     # ties: the normal approximation
    ([0.0, 0.0], [2.0, 2.0], (0.0, 0.19393085)),
    ([0.5, 0.5], [0.5, 0.5], (2.0, 1.0)),            # every value the same: no evidence
])
def test_ranksum_is_scipys_two_sided_test(a, b, expected):
    from scipy.stats import mannwhitneyu

    from ieho_jax.tuning.stats import ranksum

    u, p = ranksum(a, b)
    assert (u, p) == pytest.approx(expected, rel=1e-7)
    if len(set(a + b)) > 1:
        ref = mannwhitneyu(a, b, alternative="two-sided")
        assert (u, p) == (float(ref.statistic), float(ref.pvalue))


def test_ranksum_note_states_the_method_and_the_tied_case():
    """The note said the smallest p for 2 seeds is 0.33333 while tied rows showed 0.22067
    and 0.19393: it states scipy's exact / normal-approximation choice and the tied case."""
    from ieho_jax.report.tables import ranksum_table

    config = tune_mod.prepare_compare(["pso"], ["scenario2"], 2, population_size=8,
                                      num_generations=2, T=1.0, dt=0.01, eval_dt=0.01).config
    md, _ = ranksum_table({"ranksum": []}, config)
    text = " ".join(md.split())
    assert "p = 0.33333 (exact)" in text and "0.19393" in text
    assert "normal approximation with tie and continuity corrections" in text
    assert "U = n_a n_b / 2, p = 1" in text
