"""tune(): tiny budgets; result contents, caching, chunking, objectives, bad input, the CLI."""

import importlib
import json
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from cli_run import run_cli
from compile_events import compiles

import ieho_jax
from ieho_jax.sim.objectives import OBJECTIVES, Objective
from ieho_jax.tuning import engine

# The tune() function is re-exported as ieho_jax.tune; its package is ieho_jax.tuning (the
# run engine is ieho_jax.tuning.engine).
tune_mod = importlib.import_module("ieho_jax.tuning")
jax.devices()  # initialise the backend: in-process CLI calls must not change the device count

TINY = dict(population_size=10, num_generations=3, T=3.0, dt=0.01, eval_dt=0.01, num_clans=5)
TINY_OPT = {k: v for k, v in TINY.items() if k != "num_generations"}
BOUNDS = ((1.0, 1.0, 0.0), (5.0, 4.0, 0.5))  # an interior box: the optimum is not a corner


@pytest.fixture(scope="module")
def result():
    return ieho_jax.tune(bounds=BOUNDS, **TINY)


def test_result_contents(result):
    lo, up = np.asarray(BOUNDS)
    gains = np.asarray(result.best_gains)
    assert gains.shape == (3,) and np.all(gains >= lo) and np.all(gains <= up)
    h = np.asarray(result.history)
    assert h.shape == (3,) and np.all(np.diff(h) <= 0)
    assert result.best_fitness == h[-1]
    assert result.num_evaluations == 30
    assert result.num_devices == len(jax.local_devices())
    assert result.wall_time_s >= result.compile_time_s + result.run_time_s > 0
    assert set(result.metrics) == set(ieho_jax.METRIC_NAMES) | {"diverged"}
    json.dumps(result.to_dict())  # JSON-serialisable, config included
    # best fitness is the rollout's fitness of the best gains at the tuning dt, same options
    m = ieho_jax.evaluate(result.best_gains, "scenario1", TINY["dt"], T=TINY["T"])
    np.testing.assert_allclose(result.best_fitness, float(m.fitness), rtol=1e-5)
    # the reported metrics are the same gains at eval_dt
    m = ieho_jax.evaluate(result.best_gains, "scenario1", TINY["eval_dt"], T=TINY["T"])
    np.testing.assert_allclose(result.metrics["ise_x"], float(m.ise_x), rtol=1e-5)


def test_rerun_from_config_reuses_compiled_programs(result):
    before = compiles()
    again = ieho_jax.tune(**result.config)
    assert again.history == result.history and again.best_gains == result.best_gains
    heavier = ieho_jax.tune(**{**result.config, "robot": {"m_c": 20.0}})
    assert heavier.best_fitness != result.best_fitness
    assert compiles() == before  # new option values never recompile
    assert again.compile_time_s == 0.0 and heavier.config["task"]["robot"]["m_c"] == 20.0


def _quadratic(key, gains, params, model, num_steps):
    """A cheap stand-in objective (fast to compile): distance to (2, 3, 0.25)."""
    del key, params, model, num_steps
    return jnp.sum((gains - jnp.asarray([[2.0, 3.0, 0.25]], gains.dtype)) ** 2, axis=1)


def test_chunked_run_equals_one_scan(monkeypatch):
    cheap = Objective("quadratic", "test stand-in", {}, _quadratic)
    monkeypatch.setitem(OBJECTIVES, "quadratic", cheap)
    task = ieho_jax.make_task(scenario="scenario1", objective=cheap, dt=TINY["dt"],
                              bounds=BOUNDS, T=TINY["T"])
    plan = engine.plan_strategy("ieho", task, 10, 12, {"num_clans": 5}, None)
    assert plan.chunks == (1,) * 12
    key = jax.random.key(0)
    runs = [engine.run_generations(plan._replace(chunks=c), key, None)
            for c in ((1,) * 12, (4, 4, 4), (12,))]
    for state, history, _, _ in runs[1:]:
        np.testing.assert_array_equal(history, runs[0][1])
        np.testing.assert_array_equal(state.best_solution, runs[0][0].best_solution)
    r = ieho_jax.tune(objective="quadratic", bounds=BOUNDS, num_generations=12, **TINY_OPT)
    np.testing.assert_array_equal(np.asarray(r.history, runs[0][1].dtype), runs[0][1])


def test_chunk_sizes():
    from ieho_jax.tuning.engine import chunk_sizes

    assert chunk_sizes(12) == (1,) * 12
    assert chunk_sizes(60) == (6,) * 10
    assert sum(chunk_sizes(61)) == 61 and len(set(chunk_sizes(61))) <= 2
    assert chunk_sizes(3) == (1, 1, 1)


def test_progress_callback_and_realistic_objective():
    calls = []
    r = ieho_jax.tune(objective="realistic", seed=1, bounds=BOUNDS,
                      progress=lambda d, t, b: calls.append((d, t, b)), **TINY)
    assert [c[0] for c in calls] == [1, 2, 3] and all(c[1] == 3 for c in calls)
    assert [c[2] for c in calls] == list(r.history)
    assert r.config["task"]["noise"] == [0.01, 0.02] and r.config["task"]["tau_max"] == 20.0
    assert r.config["task"]["rho"] == 1e-3
    assert r.metrics["max_torque"] <= 20.0 + 1e-4
    # the metrics use a fixed evaluation noise sequence: reproducible
    m = ieho_jax.evaluate(r.best_gains, "scenario1", TINY["eval_dt"], T=TINY["T"],
                          noise=(0.01, 0.02), tau_max=20.0, rho=1e-3,
                          key=jax.random.key(engine.EVAL_NOISE_SEED))
    np.testing.assert_allclose(r.metrics["fitness"], float(m.fitness), rtol=1e-5)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(algorithm="nope"), "unknown algorithm"),
        (dict(scenario="moon"), "scenario"),
        (dict(objective="minimax"), "unknown objective"),
        (dict(population_size=12), "divisible by num_clans"),
        (dict(w=0.5), "no hyper-parameter w"),
        (dict(bounds=((0, 0, 0), (1, 1))), "shape"),
        (dict(dt=5.0), "must not exceed"),
        (dict(tau_max=-1.0), "tau_max"),
    ],
)
def test_bad_input_fails_before_compiling(kwargs, match):
    before = compiles()
    with pytest.raises((ValueError, TypeError), match=match):
        ieho_jax.tune(**{**TINY, **kwargs})
    assert compiles() == before


@pytest.mark.parametrize(
    "argv, match",
    [
        (["--algorithm", "nope"], "invalid choice"),
        (["--objective", "minimax"], "invalid choice"),
        (["--scenario", "moon"], "invalid choice"),
        (["--w", "0.5"], "--w is not a hyper-parameter of ieho"),
        (["--population-size", "12", "--num-clans", "5"], "divisible by --num-clans"),
        (["--population-size", "ten"], "invalid int"),
    ],
)
def test_cli_bad_input_one_line(argv, match, capsys):
    before = compiles()
    assert run_cli(["tune", "--T", "3", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert match in err and len(err.splitlines()) == 1 and err.startswith("ieho-jax tune: error")
    assert compiles() == before


def test_cli_unwritable_out(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    rc = run_cli(["tune", "--T", "3", "--out", str(blocker / "sub")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "cannot write to output directory" in err and len(err.splitlines()) == 1


def test_cli_tune_json_and_out(tmp_path):
    """Subprocess: one XLA device per core; P = 15 is padded when the core count is even."""
    out = tmp_path / "run"
    argv = ["tune", "--json", "--population-size", "15", "--num-clans", "5",
            "--num-generations", "3", "--T", "3", "--dt", "0.01", "--eval-dt", "0.01",
            "--gamma", "1.5", "--out", str(out)]
    proc = subprocess.run([sys.executable, "-m", "ieho_jax", *argv], capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    lines = [ln for ln in proc.stdout.splitlines() if ln.strip()]
    assert len(lines) == 1
    data = json.loads(lines[0])
    for key in ("algorithm", "scenario", "seed", "best_gains", "best_fitness", "history",
                "metrics", "wall_time_s", "compile_time_s"):
        assert key in data
    assert data["algorithm"] == "ieho" and data["config"]["hyperparams"]["gamma"] == 1.5
    assert data["num_devices"] == (os.cpu_count() or 1)
    assert len(data["history"]) == 3
    m = ieho_jax.evaluate(data["best_gains"], "scenario1", 0.01, T=3.0)
    np.testing.assert_allclose(data["best_fitness"], float(m.fitness), rtol=1e-4)
    assert json.loads((out / "result.json").read_text())["best_gains"] == data["best_gains"]
    import matplotlib.image

    for name in ("convergence.png", "trajectory.png"):
        img = matplotlib.image.imread(out / name)
        assert img.shape[0] > 300 and img.shape[1] > 500
