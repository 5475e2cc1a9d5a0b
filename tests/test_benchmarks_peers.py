"""Smoke tests: benchmarks/full_run.py and benchmarks/peers.py on tiny budgets (seconds)."""

import importlib.util
import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BENCH = os.path.join(ROOT, "benchmarks")


def _run(script, *args, timeout=240):
    proc = subprocess.run([sys.executable, os.path.join(BENCH, script), *args],
                          capture_output=True, text=True, timeout=timeout, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-4000:]
    return proc.stdout


def test_full_run_smoke(tmp_path):
    out = tmp_path / "full_run.json"
    p, g, seeds = 16, 3, 3
    stdout = _run("full_run.py", "--population-size", str(p), "--num-generations", str(g),
                  "--T", "1.0", "--seeds", str(seeds), "--algorithms", "ieho",
                  "--host-devices", "2", "--json", str(out))
    assert "| algorithm | compile s | run s |" in stdout
    report = json.loads(out.read_text())
    assert [run["num_devices"] for run in report["runs"]] == [1, 2]
    assert report["runs"][1]["population_split"]
    for run in report["runs"]:
        (row,) = run["rows"]
        assert row["evaluations"] == p * g
        assert row["run_s"] > 0 and row["batched_s"] > 0 and row["sequential_s"] > 0
        assert 0 < row["ask_tell_ms_per_generation"] and 0 < row["overhead_pct"]
        assert len(row["best_batched"]) == len(row["best_sequential"]) == seeds
        assert all(math.isfinite(b) and b > 0 for b in row["best_sequential"])
        # the same seeds give the same best fitness batched (vmap) and one by one
        np.testing.assert_allclose(row["best_batched"], row["best_sequential"], rtol=1e-6)
    # the population split over 2 devices does not change the result
    np.testing.assert_allclose(report["runs"][0]["rows"][0]["best_sequential"],
                               report["runs"][1]["rows"][0]["best_sequential"], rtol=1e-5)


@pytest.mark.slow  # every peer library's solvers, each compiled
def test_peers_smoke(tmp_path):
    out = tmp_path / "peers.json"
    stdout = _run("peers.py", "--seeds", "2", "--T", "0.5", "--stsm-population-size", "10",
                  "--stsm-num-generations", "3", "--population-size", "10",
                  "--num-generations", "3", "--dims", "3", "--functions", "sphere",
                  "--algorithms", "ieho", "--json", str(out))
    assert "| problem | library | algorithm |" in stdout
    assert "What the peers do differently" in stdout
    report = json.loads(out.read_text())
    rows = report["rows"]
    assert {r["problem"] for r in rows} == {"stsm T=0.5s", "sphere 3-D"}
    for r in rows:
        # every solver used exactly the budget, and found a finite best fitness
        assert r["evaluations"] == [r["budget"]] == [10 * 3], r
        assert len(r["best"]) == 2 and all(math.isfinite(b) for b in r["best"]), r
        assert r["time_s"] > 0
    ieho = [r for r in rows if r["library"] == "ieho_jax"]
    assert len(ieho) == 2 and all(r["batched_matches"] for r in ieho)
    for lib in ("mealpy", "pyswarms", "evosax"):
        installed = importlib.util.find_spec(lib) is not None
        assert (report["versions"][lib] is not None) == installed
        if installed:
            assert any(r["library"] == lib for r in rows)
        else:
            assert f"{lib}: not installed" in stdout
