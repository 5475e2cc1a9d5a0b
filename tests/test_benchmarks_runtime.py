"""benchmarks/tuning_runtime.py on a tiny budget: the table, JSON and figure it writes, and
the runtime bookkeeping (evaluations to reach a target)."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))

import tuning_runtime  # noqa: E402


def test_runtimes_count_evaluations_until_the_target():
    records = [{"history": [5.0, 3.0, 1.0, 1.0]}, {"history": [5.0, 5.0, 4.0, 2.0]},
               {"history": [0.5, 0.5, 0.5, 0.5]}]
    rt = tuning_runtime.runtimes(records, 1.0, population_size=10)
    np.testing.assert_array_equal(rt, [30.0, np.inf, 10.0])
    metrics = {"scenario1": {"fitness": 1.0}}
    res = tuning_runtime.analyse({"a": [dict(r, best_fitness=min(r["history"]), metrics=metrics)
                                        for r in records]}, 10, 4)
    cell = res["targets"]["0.0001"]["algorithms"]["a"]
    assert res["best"] == 0.5 and cell["success"] == 1 / 3
    assert cell["ert"] == (10 + 40 + 40) / 1  # failed runs count their whole budget


def test_tuning_runtime_script_tiny(tmp_path):
    out = tmp_path / "rt"
    cmd = [sys.executable, str(ROOT / "benchmarks" / "tuning_runtime.py"), "--tiny",
           "--tasks", "paper", "--algorithms", "pso,random", "--out", str(out)]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    text = (out / "tuning_runtime.md").read_text()
    assert "| pso |" in text and "| random |" in text
    res = json.loads((out / "tuning_runtime.json").read_text())["results"]["paper"]
    for a in ("pso", "random"):
        success = [res["targets"][p]["algorithms"][a]["success"] for p in ("0.0001", "0.01")]
        assert success[0] <= success[1]  # a looser target is reached at least as often
    best = min(res["targets"]["0.0001"]["algorithms"][a]["median_final"]
               for a in ("pso", "random"))
    assert res["best"] <= best
    assert (out / "tuning_runtime.png").stat().st_size > 0
