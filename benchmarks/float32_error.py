"""Float32 error of every metric (docs/model.md#precision): the same ``ieho_jax.evaluate`` call
in the default float32 and in float64 (x64), relative difference per metric.

Candidates: the paper's Table 4 gains (IEHO, EHO, GWO, PSO), the default box's corner
(30, 30, 1) where every optimiser ends on the paper objective, and a mid-box point; on
``scenario1`` and ``scenario2`` under the paper objective, and on ``scenario1`` under the
realistic one without its measurement noise (float32 and float64 draw different noise from one
key), at dt = 5 ms (tuning) and 1 ms (reported tables).

Prints one JSON object: for each case the relative error ``|f32 - f64| / |f64|`` of each
metric per candidate and its largest over the candidates, and the largest over all cases.

Usage::

    python benchmarks/float32_error.py          # 63 s, both steps (a minute on 2 cores)
    python benchmarks/float32_error.py --T 1 --dts 5e-3    # smoke test
"""

from __future__ import annotations

import argparse
import contextlib
import json

import jax
import numpy as np

import ieho_jax
from ieho_jax.util.paper import TABLE4

CANDIDATES = {**{f"table4_{k}": v for k, v in TABLE4.items()},
              "corner": (30.0, 30.0, 1.0), "mid": (10.0, 5.0, 0.5)}
CASES = {
    "paper/scenario1": dict(scenario="scenario1", objective="paper"),
    "paper/scenario2": dict(scenario="scenario2", objective="paper"),
    # the realistic objective without its noise: float32 and float64 draw different noise
    # from one key, which would not be a rounding difference
    "realistic_noise_free/scenario1": dict(scenario="scenario1", objective="realistic",
                                           noise=(0.0, 0.0)),
}
METRICS = ("ise_x", "ise_y", "iae_x", "iae_y", "fitness", "peak_error", "effort", "max_torque",
           "final_error")


@contextlib.contextmanager
def x64():
    """float64 in JAX for the block only."""
    if hasattr(jax, "enable_x64"):
        ctx = jax.enable_x64(True)
    else:  # older JAX
        from jax.experimental import enable_x64 as ctx
        ctx = ctx()
    with ctx:
        yield


def metrics(gains, dt, T, case) -> dict:
    m = ieho_jax.evaluate(gains, dt=dt, T=T, key=0, **case)
    return {k: np.asarray(m[k], dtype=np.float64) for k in METRICS}


def measure(T: float, dts, cases=None) -> dict:
    """The errors for the named ``cases`` (default: all of :data:`CASES`)."""
    gains = np.array(list(CANDIDATES.values()))
    out = {"candidates": CANDIDATES, "T": T, "cases": {}}
    worst = dict.fromkeys(METRICS, 0.0)
    for name, case in CASES.items():
        if cases is not None and name not in cases:
            continue
        for dt in dts:
            f32 = metrics(gains, dt, T, case)
            with x64():
                f64 = metrics(gains, dt, T, case)
            rel = {k: float(np.nanmax(np.abs(f32[k] - f64[k])
                                      / np.maximum(np.abs(f64[k]), 1e-30)))
                   for k in METRICS if np.isfinite(f64[k]).any()}  # peak_error: NaN if T < 15
            each = {c: {k: float(abs(f32[k][i] - f64[k][i]) / max(abs(f64[k][i]), 1e-30))
                        for k in METRICS if np.isfinite(f64[k][i])}
                    for i, c in enumerate(CANDIDATES)}
            out["cases"][f"{name}/dt={dt:g}"] = {
                "rel_error": rel,
                "rel_error_per_candidate": each,
                "fitness_f64": [float(v) for v in f64["fitness"]],
            }
            worst = {k: max(worst[k], rel.get(k, 0.0)) for k in METRICS}
    out["worst_rel_error"] = worst
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--T", type=float, default=63.0, help="horizon, s (default 63)")
    ap.add_argument("--dts", default="5e-3,1e-3", help="comma-separated steps, s")
    args = ap.parse_args(argv)
    dts = [float(v) for v in args.dts.split(",")]
    print(json.dumps(measure(args.T, dts), indent=1))


if __name__ == "__main__":
    main()
