"""Smoke test: the optimiser quality benchmark runs end to end on a tiny budget."""

import importlib.util
import pathlib

import numpy as np

SCRIPT = pathlib.Path(__file__).parents[1] / "benchmarks" / "optimizer_quality.py"


def test_optimizer_quality_benchmark_runs():
    spec = importlib.util.spec_from_file_location("optimizer_quality", SCRIPT)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    results = bench.run_benchmark({"pso": ("pso", {})}, (3,), 2, 8, 3)
    assert set(results) == {(label, p, 3) for label in ("pso", "random search")
                            for p in ("sphere", "rosenbrock", "rastrigin", "ackley")}
    assert all(r["best"].shape == (2,) and np.all(np.isfinite(r["best"])) for r in results.values())
    table = bench.format_table(results)
    assert "random search" in table and "rastrigin" in table
