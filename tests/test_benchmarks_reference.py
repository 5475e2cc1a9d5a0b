"""Smoke test: benchmarks/reference_check.py (cmaes vs pycma, de vs scipy) on a tiny budget."""

import json
import os
import sys

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "benchmarks"))

pytest.importorskip("cma")


def test_reference_check_tiny(tmp_path):
    import reference_check as rc

    records = rc.main(["--tiny", "--no-float32", "--out", str(tmp_path)])
    text = (tmp_path / "reference_check.md").read_text()
    assert text.startswith("| algorithm vs reference | problem | D | P × G |")
    rows = [line for line in text.splitlines() if line.startswith("| cmaes vs pycma")
            or line.startswith("| de vs scipy")]
    assert len(rows) == 2 * len(rc.PROBLEM_NAMES)  # D = 2 only
    assert "median final fitness within a factor" in text
    saved = json.loads((tmp_path / "reference_check.json").read_text())
    assert len(saved["records"]) == len(records) == len(rows)
    for r in saved["records"]:
        assert r["evaluations"] == r["P"] * r["G"] <= 50 * r["D"]
        assert len(r["ours"]) == len(r["ref"]) == 2
        # both sides return finite best values for every seed
        assert np.all(np.isfinite(r["ours"])) and np.all(np.isfinite(r["ref"]))
    # the float32 path of our runs (skipped above to keep this fast)
    out, _ = rc.run_ours("cmaes", 2, 6, 3, [0, 1], x64=False)
    best, history = out["sphere"]
    assert best.shape == (2,) and history.shape == (2, 3)
    assert np.all(np.diff(history, axis=1) <= 0)


def test_mixed_rows_are_rerun_with_more_seeds():
    import reference_check as rc

    row = dict(algorithm="de", reference="scipy", problem="sphere", D=2, P=8, G=40, seeds=2,
               ours_hits=(1, 200), ref_hits=(2, 240), ours=[0.0, 1.0], ref=[0.0, 0.0])
    assert rc.category(row) == "mixed"
    assert rc.summary([row])["mixed"] == ["de sphere 2-D"]
    (rerun,) = rc.rerun_mixed([row], 3, log=lambda *a: None)
    assert rerun["seeds"] == 3 and 0 <= rerun["ours"] <= 3 and 0 <= rerun["ref"] <= 3
    assert 0 < rerun["p"] <= 1
    assert "| de vs scipy | sphere | 2 | 3 |" in rc.format_mixed([rerun])


def test_numpy_and_jax_problems_agree():
    import reference_check as rc

    rc.check_problems_agree(d=7)
    assert rc.budget_of("cmaes", 10, 1000) == (10, 1000)
    assert rc.budget_of("de", 20, 1000) == (200, 100)
