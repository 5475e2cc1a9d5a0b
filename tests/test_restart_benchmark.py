"""Smoke test of ``benchmarks/restarts.py`` (ours vs pycma): a tiny run, its table, a resume."""

import json
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPT = os.path.join(ROOT, "benchmarks", "restarts.py")


def run_script(out):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [ROOT] + [p for p in [os.environ.get("PYTHONPATH")] if p]))
    proc = subprocess.run([sys.executable, SCRIPT, "--tiny", "--out", str(out)],
                          capture_output=True, text=True, timeout=600, cwd=ROOT, env=env)
    assert proc.returncode == 0, proc.stderr
    return proc


def test_tiny_run_table_and_resume(tmp_path):
    run_script(tmp_path)
    raw = sorted(os.listdir(tmp_path / "raw"))
    assert raw == [f"{i}_{v}_d2_f1.json" for i in ("ours", "pycma") for v in ("bipop", "ipop")]
    for name in raw:
        cell = json.loads((tmp_path / "raw" / name).read_text())
        (run,) = cell["runs"]
        evals = [e for e, _ in run["improvements"]]
        assert evals == sorted(evals) and 0 < run["evaluations"] <= 2000 + 100
        # the 2-D sphere is solved to f_opt + 1e-8 (ftarget), so the run ends early
        assert run["improvements"][-1][1] <= 1e-8 and run["evaluations"] < 2000
    summary = json.loads((tmp_path / "restarts_summary.json").read_text())
    rows = [r for r in summary["rows"] if r["group"] == "all"]
    assert {r["variant"] for r in rows} == {"ipop", "bipop"}
    for r in rows:
        assert r["ours"]["1000"] == r["pycma"]["1000"] == 1.0
        assert r["ours"]["10000"] is None  # beyond the budget that was run
    assert "| ipop | 2 |" in (tmp_path / "restarts_table.md").read_text()
    stamps = {n: os.path.getmtime(tmp_path / "raw" / n) for n in raw}
    run_script(tmp_path)  # every cell stored: nothing reruns
    assert stamps == {n: os.path.getmtime(tmp_path / "raw" / n) for n in raw}
