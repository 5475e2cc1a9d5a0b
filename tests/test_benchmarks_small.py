"""Smoke tests of benchmarks/float32_error.py and benchmarks/small_populations.py (tiny)."""

import math
import os
import sys
import warnings

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "benchmarks"))


def test_precision_smoke():
    from float32_error import CANDIDATES, CASES, METRICS, measure

    assert "paper/scenario1" in CASES
    out = measure(T=0.2, dts=[1e-2], cases=["paper/scenario1"])
    assert set(out["cases"]) == {"paper/scenario1/dt=0.01"}
    for case in out["cases"].values():
        assert set(case["rel_error_per_candidate"]) == set(CANDIDATES)
        assert all(v > 0 for v in case["fitness_f64"])
    worst = out["worst_rel_error"]
    assert set(worst) == set(METRICS)
    assert all(math.isfinite(v) and v >= 0 for v in worst.values())
    assert worst["fitness"] < 1e-3  # float32 rounding, not a different computation
    assert worst["fitness"] > 0  # the two precisions really ran


def test_small_populations_smoke():
    from small_populations import LAYOUTS, measure

    from ieho_jax.optimizers.eho import auto_clans

    assert [LAYOUTS[k](16) for k in ("pairs", "fours", "eights")] == [8, 4, 2]
    assert LAYOUTS["eights"](16) == auto_clans(16) == 2  # the default is the measured rule
    assert [LAYOUTS["eights"](p) for p in (40, 80, 400)] == [auto_clans(p) for p in (40, 80, 400)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        out = measure([16], generations=2, seeds=1, T=0.2, task="cascade_clean",
                      layouts=["eights"])
    assert [r["num_clans"] for r in out["runs"]] == [2]
    assert all(math.isfinite(r["best_fitness"]) for r in out["runs"])
    assert set(out["medians"]) == {"P=16/eights"}
    assert out["medians"]["P=16/eights"]["rel_to_best"] == 0  # one run: it is the best
