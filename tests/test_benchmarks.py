"""Smoke tests: each benchmark script runs on a tiny budget and reports sane numbers."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BENCH = os.path.join(ROOT, "benchmarks")
sys.path.insert(0, BENCH)


def test_baselines_agree_with_evaluate():
    from baselines import numpy_rollout, python_rollout

    import ieho_jax

    gains = np.array([[23.740, 16.843, 4.889e-4], [4.759, 3.791, 0.416]])
    ref = np.asarray(ieho_jax.evaluate(gains, T=3.0).fitness)
    np.testing.assert_allclose(numpy_rollout(gains, T=3.0), ref, rtol=1e-3)
    np.testing.assert_allclose(python_rollout(gains[1], T=3.0), ref[1], rtol=1e-3)


def test_rollout_throughput_smoke(tmp_path):
    out = tmp_path / "report.json"
    proc = subprocess.run(
        [sys.executable, os.path.join(BENCH, "rollout_throughput.py"), "--populations", "4", "8",
         "--T", "0.3", "--repeats", "1", "--per-candidate", "1", "--host-devices", "2",
         "--json", str(out)],
        capture_output=True, text=True, timeout=300, cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stderr
    assert "| P | devices |" in proc.stdout
    report = json.loads(out.read_text())
    assert {r["devices"] for r in report["rows"]} == {1, 2}
    for row in report["rows"]:
        assert row["jax_run_s"] > 0 and row["numpy_run_s"] > 0
        assert row["fitness0_jax"] == pytest.approx(row["fitness0_numpy"], rel=1e-3)


def test_sampled_data_benchmark_smoke(tmp_path):
    out = tmp_path / "report.json"
    proc = subprocess.run(
        [sys.executable, os.path.join(BENCH, "sampled_data.py"), "--layouts", "euler-5ms",
         "rk4-1ms/5ms", "--P", "4", "--T", "0.2", "--repeats", "1", "--devices", "1",
         "--json", str(out)],
        capture_output=True, text=True, timeout=300, cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stderr
    assert "| layout | devices |" in proc.stdout
    (run,) = json.loads(out.read_text())["runs"]
    assert set(run["results"]) == {"euler-5ms", "rk4-1ms/5ms"}
    assert all(r["run_s"] > 0 and r["ns_per_robot_step"] > 0 for r in run["results"].values())
