"""benchmarks/gpu.py: its smoke run on this machine, and the table's GPU / CPU ratios."""

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))

import gpu  # noqa: E402


def test_gpu_benchmark_quick_run(tmp_path):
    out = tmp_path / "gpu"
    cmd = [sys.executable, str(ROOT / "benchmarks" / "gpu.py"), "--quick", "--interpret",
           "--no-runs", "--reps", "1", "--out", str(out)]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    res = json.loads((out / "gpu.json").read_text())["device"]
    rows = {(g["population"], g["backend"]): g for g in res["generation"]}
    assert set(rows) == {(64, "xla"), (64, "pallas"), (256, "xla"), (256, "pallas")}
    for g in rows.values():
        assert g["steps"] == 400 and g["run_s"] > 0 and g["compile_s"] > 0
        assert abs(g["robot_steps_per_s"] - g["population"] * 400 / g["run_s"]) < 1e-6 * \
            g["robot_steps_per_s"]
    robust = {(g["population"], g["K"], g["backend"]): g for g in res["robust"]}
    assert set(robust) == {(64, 2, "xla"), (64, 2, "pallas")}
    for g in robust.values():
        assert abs(g["robot_steps_per_s"] - 64 * 2 * 400 / g["run_s"]) < 1e-6 * \
            g["robot_steps_per_s"]
    assert robust[(64, 2, "xla")]["block"] == 2  # a small population: one block of both
    assert [g["steps"] for g in res["latency"]] == [gpu.LATENCY_STEPS] * 2
    assert all(g["population"] == 1 for g in res["latency"])
    text = (out / "gpu.md").read_text()
    assert "| 256 | pallas |" in text and res["device"] in text and res["device"]
    assert "5.8e+10 trajectory-steps/s" in text and "published, not measured here" in text
    assert "| 64 | 2 | xla | 2 |" in text


def test_gpu_budget_estimate_and_skip():
    last = {"population": 100, "steps": 10, "run_s": 1.0, "compile_s": 2.0}
    # compile + (3 calls + warm-up) x 1 ms per 1,000 robot-steps x 1,000 x 10 robot-steps
    assert gpu.estimate_s(last, 1000, 3) == 2.0 + 4 * 1e-3 * 1000 * 10
    assert gpu.estimate_s(last, 100, 3, realisations=8) == 2.0 + 4 * 8.0
    assert gpu.estimate_s(None, 10**6, 3) == 0.0
    text = gpu.markdown({"device": "cpu", "platform": "cpu", "jax": "x", "T": 2.0,
                         "skipped": ["generation P=409600 xla (estimated 900 s, over the "
                                     "budget)"]}, None)
    assert "Skipped (time budget): generation P=409600 xla (estimated 900 s" in text


def test_gpu_table_ratios_against_the_cpu():
    device = {"device": "H100", "platform": "gpu", "jax": "x", "T": 63.0, "skipped": [],
              "generation": [{"population": 400, "backend": "pallas", "compile_s": 1.0,
                              "run_s": 0.002, "robot_steps_per_s": 2.52e9}],
              "paper_run": [{"backend": "pallas", "wall_s": 2.0, "compile_s": 1.5,
                             "run_s": 0.25, "best_fitness": 0.46}]}
    cpu = {"device": "cpu", "cpu_count": 16, "skipped": ["compare"],
           "generation": [{"population": 400, "backend": "xla", "compile_s": 1.0,
                           "run_s": 0.05, "robot_steps_per_s": 1e8}],
           "paper_run": [{"backend": "xla", "wall_s": 5.0, "compile_s": 2.0, "run_s": 3.0,
                          "best_fitness": 0.46}]}
    text = gpu.markdown(device, cpu)
    assert "| 400 | pallas | 1.00 | 0.002 | 2.52e+09 | 0.05 | 25 |" in text
    assert "| pallas | 2.00 | 1.50 | 0.250 | 0.46 | 3.000 | 12 |" in text
    assert "16 cores" in text and "Skipped (time budget): compare" in text
