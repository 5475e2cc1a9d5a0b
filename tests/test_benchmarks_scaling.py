"""benchmarks/scaling.py: a tiny run of every part on this machine, and its table."""

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))

import scaling  # noqa: E402


def test_scaling_quick_run(tmp_path):
    out = tmp_path / "scaling.json"
    cmd = [sys.executable, str(ROOT / "benchmarks" / "scaling.py"), "--counts", "1",
           "--sizes", "64", "--steps", "20", "--repeats", "1", "--ks", "1,2",
           "--robust-sizes", "600", "--seeds", "2", "--seed-population", "8",
           "--seed-generations", "1", "--json", str(out)]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    (row,) = json.loads(out.read_text())["rows"]
    assert row["devices"] == 1
    (pop,) = row["populations"]
    assert pop["population"] == 64 and pop["steps"] == 20
    assert abs(pop["wall_ns"] - pop["wall_s"] / (64 * 20) * 1e9) < 1e-6 * pop["wall_ns"]
    robust = {(r["K"], r["layout"]): r for r in row["robust"]}
    # P = 600 on a CPU: one realisation a block; K = 2 is measured both ways, K = 1 once
    assert set(robust) == {(0, "one rollout"), (1, "blocks"), (2, "blocks"), (2, "vmap")}
    assert robust[(2, "blocks")]["block"] == 1 and robust[(2, "vmap")]["block"] == 2
    one = robust[(0, "one rollout")]
    for r in row["robust"]:
        k = max(r["K"], 1)
        assert abs(r["ratio_wall"] - r["wall_s"] / (k * one["wall_s"])) < 1e-9
        assert abs(r["cpu_ns"] - r["cpu_s"] / (600 * k * 20) * 1e9) < 1e-6 * r["cpu_ns"]
    (seeds,) = row["seeds"]
    assert seeds["seeds"] == 2 and seeds["population"] == 8 and seeds["wall_s"] > 0
    work = 2 * 8 * 1 * 20  # S x P x G x N
    assert abs(seeds["wall_ns"] - seeds["wall_s"] / work * 1e9) < 1e-6 * seeds["wall_ns"]
    text = proc.stdout
    assert "| 64 | 1 |" in text and "| 600 | 2 | vmap (2) | 1 |" in text
    assert "| 2 | 8 | 1 | 1 |" in text and "load average" in text


def test_scaling_table_without_parts():
    rows = [{"devices": 2, "populations": [
        {"population": 400, "steps": 10, "compile_s": 1.0, "wall_s": 0.002, "cpu_s": 0.004,
         "wall_ns": 500.0, "cpu_ns": 1000.0}]}]
    cfg = {"steps": 10, "repeats": 3}
    text = scaling.markdown(rows, cfg, "load average 1.0 1.0 1.0", "load average 2.0 2.0 2.0")
    assert "| 400 | 2 | 1.00 | 0.002 | 500.0 | 1000.0 |" in text
    assert "seeds S" not in text and "| K |" not in text
