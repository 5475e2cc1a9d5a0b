"""Smoke test of ``benchmarks/bbob.py``: a tiny BBOB run, its files, a resumed rerun, content."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from ieho_jax.optimizers import OPTIMIZERS
from ieho_jax.problems.bbob import bbob_problem

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BENCH = os.path.join(ROOT, "benchmarks")
sys.path.insert(0, BENCH)

# CMA-ES (when registered) solves the 2-D sphere to 1e-8 well within 1e3 D evaluations
ALGORITHMS = ["cmaes", "pso"] if "cmaes" in OPTIMIZERS else ["pso", "gwo"]


def run_script(out, *extra):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [ROOT] + [p for p in [os.environ.get("PYTHONPATH")] if p]))
    proc = subprocess.run(
        [sys.executable, os.path.join(BENCH, "bbob.py"), "--tiny", "--algorithms", *ALGORITHMS,
         "--out", str(out), *extra],
        capture_output=True, text=True, timeout=300, cwd=ROOT, env=env,
    )
    assert proc.returncode == 0, proc.stderr
    return proc


def test_bbob_benchmark_tiny(tmp_path):
    import bbob as bench

    out = tmp_path / "bbob"
    first = run_script(out)
    for name in ("bbob_table.md", "bbob_summary.json", "bbob_ecdf_d02.png"):
        assert (out / name).stat().st_size > 0, name
    table = (out / "bbob_table.md").read_text()
    rows = [line for line in table.splitlines() if line.startswith("| 2 |")]
    assert [r.split("|")[2].strip() for r in rows] == ALGORITHMS
    summary = json.loads((out / "bbob_summary.json").read_text())
    assert not summary["missing"]
    for label in ALGORITHMS:
        fractions = summary["table"][f"{label}|2"]
        assert set(fractions) == {"100", "1000"}  # 1e4 D is beyond the tiny budget
        assert 0.0 <= fractions["100"] <= fractions["1000"] <= 1.0
        ecdf = np.asarray(summary["ecdf"][f"{label}|2"]["all"])
        assert np.all(np.diff(ecdf) >= 0) and ecdf[-1] == pytest.approx(fractions["1000"])

    # raw cells: the full best-so-far history, never below f_opt, never worse over time
    for label in ALGORITHMS:
        for f in (1, 21):
            meta, hist, f_opt = bench.load_cell(bench.cell_path(str(out), label, 2, f))
            assert hist.shape == (2, 1, 1000 * 2 // 16) and meta["generations"] == 125
            np.testing.assert_array_equal(
                f_opt, [bbob_problem(f, 2, i).f_opt for i in (1, 2)])
            assert np.all(np.diff(hist, axis=-1) <= 0)
            assert np.all(hist >= f_opt[:, None, None] - 1e-12)
    solver = ALGORITHMS[0]
    delta = summary["cells"][f"{solver}|2|1"]
    if solver == "cmaes":  # every target down to 1e-8 on both instances
        assert delta["fraction"]["1000"] == 1.0, delta
    else:
        assert delta["best_delta_median"] < 1e-2, delta

    # a rerun finds every cell done and rebuilds the same table
    second = run_script(out)
    assert second.stderr.count("already done") == len(ALGORITHMS), second.stderr
    assert "compile" not in second.stderr and "compile" in first.stderr
    assert (out / "bbob_table.md").read_text() == table


def test_history_encoding_round_trip():
    import bbob as bench

    h = np.array([5.0, 5.0, 3.0, 3.0, 3.0, 1.0, 1.0, 0.5])
    gens, vals = bench.encode_history(h)
    assert gens.tolist() == [0, 2, 5, 7] and vals.tolist() == [5.0, 3.0, 1.0, 0.5]
    np.testing.assert_array_equal(bench.decode_history(gens, vals, h.size), h)
    rts = bench.runtimes(np.stack([h, h - 10.0]), population=4)
    # target 10^2 reached at generation 0 (4 evaluations); 10^-8 never by the first run
    assert rts[0, 0] == 4 and np.isinf(rts[0, -1]) and rts[1, -1] == 4


def test_evaluation_cells_round_trip(tmp_path):
    """Cells of runs without a fixed P (the restart CMA-ES): stored at the generations where the
    best-so-far changed, read back, runtimes = evaluations after the first generation within
    each target."""
    import bbob as bench

    f_opt = np.array([10.0, -3.0])
    runs = [(np.array([6, 12, 18, 30, 42]), 10.0 + np.array([50.0, 50.0, 0.5, 0.5, 1e-9])),
            (np.array([8, 16, 24]), -3.0 + np.array([200.0, 5.0, 5.0]))]
    path = str(tmp_path / "cell.npz")
    bench.save_evaluation_cell(path, {"seeds": [0], "label": "x"}, runs, f_opt)
    meta, stored, fo = bench.load_cell(path)
    assert meta["resolution"] == "evaluations" and meta["label"] == "x"
    np.testing.assert_array_equal(fo, f_opt)
    assert [e.tolist() for e, _ in stored] == [[6, 18, 42], [8, 16]]
    rts, final = bench.evaluation_runtimes(stored, f_opt)
    targets = 10.0 ** bench.TARGET_EXPONENTS
    expect0 = np.where(targets >= 50.0, 6, np.where(targets >= 0.5, 18, 42.0))
    expect1 = np.where(targets >= 200.0, 8, np.where(targets >= 5.0, 16, np.inf))
    np.testing.assert_array_equal(rts, np.stack([expect0, expect1]))
    np.testing.assert_allclose(final, [1e-9, 5.0], rtol=1e-6)
