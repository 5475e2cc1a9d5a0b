"""Quality of the optimisers on shifted benchmark functions, and the cost of one run.

    python benchmarks/optimizer_quality.py            # Table 3 budget: P = 400, G = 60, 10 seeds
    python benchmarks/optimizer_quality.py --quick    # tiny budget (smoke test)

Prints, per algorithm (and a few printed-ambiguity variants) and shifted problem, the median and
inter-quartile range over seeds of the best fitness (optimum 0), random search at the same
budget, where the final population sits relative to the optimum, and the time of one 400 x 60
run on the 3-D sphere with compile time apart.
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

from ieho_jax.optimizers import get_optimizer, make_run, minimize
from ieho_jax.problems import PROBLEMS, box, shifted, shifted_optimum, switch_fitness

# label -> (registry name, static options)
VARIANTS = {
    "ieho": ("ieho", {}),
    "ieho relative+symmetric": ("ieho", {"center_mode": "relative", "r0_mode": "symmetric"}),
    "eho": ("eho", {}),
    "eho wang": ("eho", {"preset": "wang"}),
    "pso": ("pso", {}),
    "gwo": ("gwo", {}),
}


def _population(state):
    return state.position if hasattr(state, "position") else state.population


def run_benchmark(variants, dims, num_seeds, population_size, num_generations):
    """``{(label, problem, D): dict(best (S,), drift (S,))}`` plus random search rows."""
    results = {}
    keys = jnp.stack([jax.random.key(s) for s in range(num_seeds)])
    for d in dims:
        lower, upper = box(d)
        shift = jnp.asarray(shifted_optimum(d))
        for label, (name, static) in variants.items():
            if name in ("ieho", "eho"):
                static = {"num_clans": min(50, population_size // 8), **static}
            strategy = get_optimizer(
                name, population_size, d, num_generations=num_generations, **static
            )
            run = make_run(switch_fitness, strategy, batched=True, fitness_takes_data=True)
            params = strategy.default_params
            for index, problem in enumerate(PROBLEMS):
                carry = run.init(keys, lower, upper, params)
                carry, _ = run.run_chunk(
                    carry, params, num_generations, (jnp.asarray(index), shift)
                )
                centre = np.asarray(jnp.mean(_population(carry.state), axis=1))  # (S, D)
                offset = centre - np.asarray(shift)
                results[(label, problem, d)] = dict(
                    best=np.asarray(carry.state.best_fitness),
                    # final population centre above the optimum, in box widths
                    up=np.mean(offset / (upper - lower), axis=1),
                    # ... and the fraction of the way from the optimum to the origin
                    origin=np.mean(offset / (0.0 - np.asarray(shift)), axis=1),
                )
        for index, problem in enumerate(PROBLEMS):  # random search, same budget
            f = shifted(problem, shift)

            def random_search(key):
                u = jax.random.uniform(key, (num_generations * population_size, d))
                return jnp.min(f(lower[None] + (upper - lower)[None] * u))

            best = jax.jit(jax.vmap(random_search))(keys)
            results[("random search", problem, d)] = dict(best=np.asarray(best))
    return results


def format_table(results):
    """Rows ``label | problem D | median [q25, q75] | up | to-origin``."""
    head = f"{'algorithm':<24} {'problem':<10} {'D':>2} {'median':>9}  {'[q25, q75]':<21}"
    lines = [head + "    up  to-origin"]
    for (label, problem, d), r in results.items():
        q25, q50, q75 = np.percentile(r["best"], [25, 50, 75])
        drift = ""
        if "up" in r:
            drift = f"{np.median(r['up']):+6.3f}  {np.median(r['origin']):+6.3f}"
        lines.append(
            f"{label:<24} {problem:<10} {d:>2} {q50:9.3g}  [{q25:8.3g}, {q75:8.3g}]  {drift}"
        )
    return "\n".join(lines)


def time_run(algorithm, population_size=400, num_generations=60, repeats=5):
    """``(first call s, steady-state s)`` of ``minimize`` on the 3-D shifted sphere."""
    f = shifted("sphere", shifted_optimum(3))
    bounds = box(3)
    static = {"num_clans": min(50, population_size // 8)} if "eho" in algorithm else {}
    t0 = time.perf_counter()
    r = minimize(f, bounds, algorithm, population_size, num_generations, **static)
    r.best_fitness.block_until_ready()
    first = time.perf_counter() - t0
    times = []
    for seed in range(1, repeats + 1):
        t0 = time.perf_counter()
        r = minimize(f, bounds, algorithm, population_size, num_generations, seed=seed, **static)
        r.best_fitness.block_until_ready()
        times.append(time.perf_counter() - t0)
    return first, float(np.median(times))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="tiny budget, 3 seeds")
    args = parser.parse_args(argv)
    if args.quick:
        seeds, p, g, dims = 3, 40, 10, (3,)
    else:
        seeds, p, g, dims = 10, 400, 60, (3, 10)
    print(f"device: {jax.devices()[0].device_kind}; budget P={p} x G={g}, {seeds} seeds")
    print("best fitness on shifted problems (optimum 0), median and IQR over seeds; where the")
    print("final population's centre sits (medians): `up` = above the optimum in box widths,")
    print("`to-origin` = fraction of the way from the optimum to the origin (0 = on the optimum)")
    print(format_table(run_benchmark(VARIANTS, dims, seeds, p, g)))
    print(f"\nminimize, sphere D=3, P={p}, G={g} (first call includes compile):")
    for name in ("ieho", "eho", "pso", "gwo"):
        first, steady = time_run(name, p, g)
        print(f"  {name:<5} first {first:6.2f} s   steady {steady * 1e3:7.2f} ms")


if __name__ == "__main__":
    main()
