"""IEHO's number of clans at small populations (docs/model.md#ieho): which default works.

Table 3 gives 50 clans for P = 400 (8 elephants per clan). For a smaller P there are three
candidate defaults, each a divisor of P (clans of >= 2):

* ``pairs``: the largest divisor of P <= 50 that leaves >= 2 per clan (the default of 0.2.0:
  50 clans of 2 at P = 100, 20 of 2 at P = 40);
* ``fours``: the divisor nearest P / 4 (about 4 per clan), at most 50;
* ``eights``: the divisor nearest P / 8 (about 8 per clan, Table 3's ratio; what the README and
  the notebooks pass), at most 50; the default since this measurement.

The tasks (``--task``): stsm on scenario 1 under the realistic objective without its
measurement noise (deterministic, so the best fitness measures the search; the tasks of
``benchmarks/tuning_runtime.py``): ``realistic_clean`` (k1, λ, k2) and ``cascade_clean``
(default; k_x, k_y tuned too), T = 63 s, dt = 5 ms. For each P, layout
and seed: the best fitness after G generations. Prints one JSON object with every run and the
median per (P, layout).

Usage::

    python benchmarks/small_populations.py     # cascade_clean; P = 16, 40, 80; G = 20; seeds 0-4
    python benchmarks/small_populations.py --P 16 --G 2 --seeds 1 --T 1   # smoke test
"""

from __future__ import annotations

import argparse
import json
import statistics

import ieho_jax


def divisor_near(p: int, target: float) -> int:
    """The divisor of p nearest ``target`` (the larger one on a tie) that leaves >= 2 per
    clan, at most 50 (for ``target = p / 8``: ``ieho_jax.optimizers.eho.auto_clans``, the
    default since this measurement)."""
    ok = [c for c in range(1, min(50, p // 2) + 1) if p % c == 0] or [1]
    return min(ok, key=lambda c: (abs(c - target), -c))


LAYOUTS = {
    "pairs": lambda p: max(c for c in range(1, min(50, p // 2) + 1) if p % c == 0),
    "fours": lambda p: divisor_near(p, p / 4),
    "eights": lambda p: divisor_near(p, p / 8),
}


TASKS = {
    "realistic_clean": dict(objective="realistic", noise=(0.0, 0.0)),
    # the same with the kinematic gains tuned too (5-D; where IEHO lags, RESULTS.md)
    "cascade_clean": dict(objective="realistic", noise=(0.0, 0.0),
                          tuned=("k1", "lam", "k2", "k_x", "k_y")),
}


def measure(populations, generations: int, seeds: int, T: float, task: str,
            layouts=None) -> dict:
    """Every run, and the median per (P, layout), of the named ``layouts`` (default: all)."""
    layouts = list(LAYOUTS) if layouts is None else list(layouts)
    runs = []
    for p in populations:
        for layout in layouts:
            clans_of = LAYOUTS[layout]
            clans = clans_of(p)
            for seed in range(seeds):
                r = ieho_jax.tune("ieho", population_size=p, num_generations=generations,
                                  num_clans=clans, seed=seed, T=T, eval_dt=None,
                                  **TASKS[task])
                runs.append(dict(P=p, layout=layout, num_clans=clans, seed=seed,
                                 best_fitness=float(r.best_fitness)))
    best = min(r["best_fitness"] for r in runs)
    medians = {}
    for p in populations:
        for layout in layouts:
            mine = [r for r in runs if r["P"] == p and r["layout"] == layout]
            med = statistics.median(r["best_fitness"] for r in mine)
            medians[f"P={p}/{layout}"] = dict(num_clans=mine[0]["num_clans"], median=med,
                                              rel_to_best=med / best - 1.0)
    return dict(task=task, G=generations, seeds=seeds, T=T, best=best, medians=medians,
                runs=runs)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--P", default="16,40,80", help="comma-separated population sizes")
    ap.add_argument("--G", type=int, default=20, help="generations (default 20)")
    ap.add_argument("--seeds", type=int, default=5, help="seeds 0..N-1 (default 5)")
    ap.add_argument("--T", type=float, default=63.0, help="horizon, s (default 63)")
    ap.add_argument("--task", choices=sorted(TASKS), default="cascade_clean",
                    help="the tuning task (default cascade_clean)")
    args = ap.parse_args(argv)
    populations = [int(v) for v in args.P.split(",")]
    print(json.dumps(measure(populations, args.G, args.seeds, args.T, args.task), indent=1))


if __name__ == "__main__":
    main()
