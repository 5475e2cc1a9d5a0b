"""The reference optimisers against their reference implementations at equal budgets.

    python benchmarks/reference_check.py            # D = 2, 10, 20; 10 seeds; 1000 D evaluations
    python benchmarks/reference_check.py --tiny     # smoke test: D = 2, 2 seeds, 50 D evaluations

``cmaes`` (ieho_jax) against pycma's ``cma.CMAEvolutionStrategy`` and ``de`` against
``scipy.optimize.differential_evolution`` on the shifted sphere, ellipsoid (condition 1e6),
Rosenbrock and Rastrigin in the box [-5, 10]^D (optimum ``problems.shifted_optimum``), the
same P and G for both sides of a pair, one budget ``P * G <= budget_per_dim * D``:

* cmaes: ``P = 4 + ⌊3 ln D⌋`` (Hansen's default λ), ``G = ⌊budget / P⌋``. pycma runs the normalised
  problem ``y -> f(lower + y (upper - lower))`` on ``[0, 1]^D`` from the box centre with ``sigma0 =
  0.3``, ``popsize = P``, ``BoundaryHandler = BoundPenalty`` (it evaluates the repaired, in-box
  point and adds a penalty in the squared repair distance for the ranking only:
  the scheme of docs/model.md#cma_es; BoundTransform would instead map smoothly into the
  box), ``CMA_active = False`` (pycma's default active CMA adds negative weights;
  docs/model.md#cma_es is the positive-weight (μ/μ_w, λ) algorithm), every termination criterion off
  and exactly G ask/tell iterations, and ``typical_x = 0.5`` (a translation of pycma's internal
  coordinates, ``geno = y - 0.5``, nothing else): pycma 4.6's ``BoundPenalty.__call__`` takes the
  unrepaired point from its archive only when the genotype map is not the identity; with the
  identity it measures the repair distance of the already repaired points it was told, i.e. zero,
  and the search runs without any penalty (``cma.fmin2`` itself then stalls on the 10-D shifted
  sphere at f = 7.9 with one coordinate of the mean at y = -0.63).
* de: ``P = 10 D`` (Storn & Price's rule of thumb), ``G = ⌊budget / P⌋``. scipy runs
  ``strategy="rand1bin"``, ``mutation=0.5`` (one float: no dithering), ``recombination=0.9``,
  ``popsize=10`` (scipy's popsize is a multiplier of D: total population 10 D = P),
  ``init="random"`` (uniform, as ours), ``maxiter=G - 1`` (scipy evaluates the initial
  population plus maxiter generations: P G evaluations), ``updating="deferred"`` (all trials
  built from the same generation, as ours; "immediate" would update in place),
  ``polish=False`` (no L-BFGS-B at the end), ``tol=0, atol=0`` (no early stop).

Ours runs every seed of one (algorithm, D) in ONE compiled, seed-vmapped scan serving all four
problems (``make_run(..., batched=True, fitness_takes_data=True)``), in float64 (x64, like the
references) and, for the record, in float32 (the project default). Reported: median [IQR] of
the final best fitness over seeds, the ratio of the medians (ours / reference), how many seeds
reach 1e-8 and the median evaluations they needed. Markdown and JSON go to ``--out``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
import warnings

import jax
import jax.numpy as jnp
import numpy as np

from ieho_jax.optimizers import get_optimizer, make_run
from ieho_jax.problems import PROBLEMS, box, shifted_optimum

PROBLEM_NAMES = ("sphere", "ellipsoid", "rosenbrock", "rastrigin")
TARGET = 1e-8
OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "out", "reference_check")


# --------------------------------------------------------------------------------------------
# Problems: JAX (ours) and NumPy (the references), the same functions of z = x - shift
# --------------------------------------------------------------------------------------------


def ellipsoid(z):
    """``sum 10^(6 i / (D - 1)) z_i^2`` (condition 1e6), JAX."""
    d = z.shape[-1]
    w = 10.0 ** (6.0 * jnp.arange(d, dtype=z.dtype) / max(d - 1, 1))
    return jnp.sum(w[None] * z**2, axis=-1)


JAX_PROBLEMS = {"sphere": PROBLEMS["sphere"], "ellipsoid": ellipsoid,
                "rosenbrock": PROBLEMS["rosenbrock"], "rastrigin": PROBLEMS["rastrigin"]}


def np_problem(name, z):
    """The same problems in NumPy float64, ``(N, D) -> (N,)``."""
    d = z.shape[-1]
    if name == "sphere":
        return np.sum(z**2, axis=-1)
    if name == "ellipsoid":
        return np.sum(10.0 ** (6.0 * np.arange(d) / max(d - 1, 1)) * z**2, axis=-1)
    if name == "rosenbrock":
        y = z + 1.0
        return np.sum(100.0 * (y[..., 1:] - y[..., :-1] ** 2) ** 2 + (y[..., :-1] - 1) ** 2, -1)
    if name == "rastrigin":
        return 10.0 * d + np.sum(z**2 - 10.0 * np.cos(2 * np.pi * z), axis=-1)
    raise ValueError(name)


def switch_problem(population, data):
    """``fitness_fn(population, (index, shift))`` over ``JAX_PROBLEMS`` (one compile for all)."""
    index, shift = data
    z = population - shift[None]
    return jax.lax.switch(index, [lambda z, f=f: f(z) for f in JAX_PROBLEMS.values()], z)


def check_problems_agree(d=5):
    """The JAX and NumPy definitions agree in float64 (run before anything is measured)."""
    rng = np.random.default_rng(0)
    z = rng.uniform(-3, 3, (7, d))
    with jax.enable_x64(True):
        for i, name in enumerate(PROBLEM_NAMES):
            ours = np.asarray(switch_problem(jnp.asarray(z), (i, jnp.zeros(d))))
            np.testing.assert_allclose(ours, np_problem(name, z), rtol=1e-12)


def budget_of(algorithm, d, budget_per_dim):
    """``(P, G)`` for an algorithm in D dimensions."""
    p = 4 + int(3 * math.log(d)) if algorithm == "cmaes" else 10 * d
    return p, max(2, (budget_per_dim * d) // p)


def hits(history, p):
    """Seeds reaching TARGET and the median evaluations they needed (history: (S, G))."""
    h = np.asarray(history)
    reached = h <= TARGET
    ok = reached.any(axis=1)
    evals = [(int(np.argmax(r)) + 1) * p for r in reached[ok]]
    return int(ok.sum()), (float(np.median(evals)) if evals else None)


# --------------------------------------------------------------------------------------------
# Runs
# --------------------------------------------------------------------------------------------


def run_ours(algorithm, d, p, g, seeds, x64, problems=PROBLEM_NAMES):
    """``{problem: (final best (S,), history (S, G))}`` and the wall time (compile included)."""
    with jax.enable_x64(x64):
        strategy = get_optimizer(algorithm, p, d, num_generations=g)
        run = make_run(switch_problem, strategy, batched=True, fitness_takes_data=True)
        keys = jnp.stack([jax.random.key(s) for s in seeds])
        lower, upper = box(d)
        shift = jnp.asarray(shifted_optimum(d), jnp.float64 if x64 else jnp.float32)
        out, t0 = {}, time.perf_counter()
        for name in problems:
            i = PROBLEM_NAMES.index(name)
            carry = run.init(keys, lower, upper, strategy.default_params)
            carry, h = run.run_chunk(carry, strategy.default_params, g, (jnp.asarray(i), shift))
            out[name] = (np.asarray(carry.state.best_fitness, np.float64),
                         np.asarray(h, np.float64))
        return out, (time.perf_counter() - t0) * len(PROBLEM_NAMES) / len(problems)


def run_pycma(name, d, p, g, seed):
    """pycma on the normalised problem; ``(final best, history (G,))``."""
    import cma

    lower, upper = (b.astype(np.float64) for b in box(d))
    shift = shifted_optimum(d).astype(np.float64)
    opts = {
        "popsize": p, "bounds": [0.0, 1.0], "BoundaryHandler": cma.BoundPenalty,
        "CMA_active": False, "seed": 1000 + seed, "verbose": -9, "maxfevals": p * g,
        "maxiter": g, "tolfun": 0, "tolfunhist": 0, "tolfunrel": 0, "tolx": 0,
        "tolstagnation": 10 * g, "tolflatfitness": 10 * g, "tolconditioncov": np.inf,
        "tolupsigma": np.inf, "tolfacupx": np.inf,
        # a pure translation of pycma's internal coordinates (geno = y - 0.5): see the module
        # docstring, without it BoundPenalty computes no penalty at all
        "typical_x": np.full(d, 0.5),
    }
    with warnings.catch_warnings():  # typical_x's genotype map is deprecated in pycma 4
        warnings.simplefilter("ignore", DeprecationWarning)
        es = cma.CMAEvolutionStrategy(np.full(d, 0.5), 0.3, opts)
    assert not es.gp.isidentity
    best, history = np.inf, []
    for _ in range(g):
        solutions = es.ask()  # repaired into [0, 1] by BoundPenalty
        y = np.asarray(solutions)
        assert np.all((y >= 0) & (y <= 1))
        f = np_problem(name, lower + y * (upper - lower) - shift)
        es.tell(solutions, f.tolist())  # the penalty is added inside, for the ranking
        best = min(best, float(np.min(f)))
        history.append(best)
    assert es.countevals == p * g
    return best, np.asarray(history)


def run_scipy_de(name, d, p, g, seed):
    """scipy's DE/rand/1/bin; ``(final best, history (G,))``."""
    from scipy.optimize import differential_evolution

    lower, upper = (b.astype(np.float64) for b in box(d))
    shift = shifted_optimum(d).astype(np.float64)
    history = []  # best-so-far after each call: vectorized + deferred = one generation a call

    def f(x):  # vectorized: x is (D, S)
        assert x.shape[1] == p
        values = np_problem(name, x.T - shift)
        history.append(min(history[-1] if history else np.inf, float(np.min(values))))
        return values

    res = differential_evolution(
        f, list(zip(lower, upper)), strategy="rand1bin", maxiter=g - 1, popsize=p // d,
        tol=0, atol=0, mutation=0.5, recombination=0.9, rng=np.random.default_rng(1000 + seed),
        polish=False, init="random", updating="deferred", vectorized=True,
    )
    # P G evaluations (res.nfev counts calls), unless scipy stopped because every member has
    # the same energy (its convergence test at tol = atol = 0): then nothing can move any more
    assert len(history) == g or (len(history) < g and res.success), (len(history), g)
    assert float(res.fun) == history[-1]
    history += [history[-1]] * (g - len(history))
    return float(res.fun), np.asarray(history)


def run_benchmark(dims, num_seeds, budget_per_dim, with_float32=True, log=print):
    """One record per (algorithm, problem, D)."""
    seeds = list(range(num_seeds))
    records = []
    for d in dims:
        for algorithm, reference, ref_fn in (("cmaes", "pycma", run_pycma),
                                             ("de", "scipy", run_scipy_de)):
            p, g = budget_of(algorithm, d, budget_per_dim)
            ours, t_ours = run_ours(algorithm, d, p, g, seeds, x64=True)
            ours32, t32 = run_ours(algorithm, d, p, g, seeds, x64=False) if with_float32 else (
                {}, 0.0)
            for name in PROBLEM_NAMES:
                t0 = time.perf_counter()
                ref = [ref_fn(name, d, p, g, s) for s in seeds]
                t_ref = time.perf_counter() - t0
                ref_best = np.array([r[0] for r in ref])
                ref_hist = np.stack([r[1] for r in ref])
                best, hist = ours[name]
                rec = dict(algorithm=algorithm, reference=reference, problem=name, D=d,
                           P=p, G=g, evaluations=p * g, seeds=len(seeds),
                           ours=best.tolist(), ref=ref_best.tolist(),
                           ours_hits=hits(hist, p), ref_hits=hits(ref_hist, p),
                           ours_s=t_ours / len(PROBLEM_NAMES), ref_s=t_ref)
                if with_float32:
                    rec["ours_f32"] = ours32[name][0].tolist()
                records.append(rec)
                log(f"  {algorithm:5} {name:10} D={d:2}  ours {np.median(best):.3g}  "
                    f"{reference} {np.median(ref_best):.3g}")
    return records


# --------------------------------------------------------------------------------------------
# Table
# --------------------------------------------------------------------------------------------


def _median_iqr(values):
    q25, q50, q75 = np.percentile(values, [25, 50, 75])
    return f"{q50:.3g} [{q25:.2g}, {q75:.2g}]"


def ratio(rec):
    """Median final fitness, ours / reference (1 when both are 0)."""
    a, b = float(np.median(rec["ours"])), float(np.median(rec["ref"]))
    if a == b:
        return 1.0
    return a / b if b > 0 else math.inf


def factor(rec):
    """``max(ratio, 1 / ratio)``: how far apart the medians are, either way."""
    r = ratio(rec)
    return math.inf if r in (0.0, math.inf) else max(r, 1 / r)


def category(rec):
    """"solved" (both sides reach TARGET on every seed), "unsolved" (neither on any) or
    "mixed" (some seeds do: the outcome is bimodal and its median says little)."""
    a, b, n = rec["ours_hits"][0], rec["ref_hits"][0], rec["seeds"]
    if a == b == n:
        return "solved"
    return "unsolved" if a == b == 0 else "mixed"


def summary(records):
    """Per category: solved rows compare evaluations to TARGET (ours / reference), unsolved
    rows the median final fitness (the worst factor either way, and how often ours is lower),
    mixed rows the success counts."""
    solved = [r["ours_hits"][1] / r["ref_hits"][1] for r in records if category(r) == "solved"]
    unsolved = [r for r in records if category(r) == "unsolved"]
    mixed = [r for r in records if category(r) == "mixed"]
    return dict(
        evals_ratio_range=(min(solved), max(solved)) if solved else None,
        num_solved=len(solved),
        final_factor=max(factor(r) for r in unsolved) if unsolved else None,
        num_unsolved=len(unsolved),
        ours_lower=sum(ratio(r) < 1 for r in unsolved),
        mixed=[f"{r['algorithm']} {r['problem']} {r['D']}-D" for r in mixed],
    )


def rerun_mixed(records, num_seeds, log=print):
    """Success counts (final best <= TARGET) over ``num_seeds`` seeds for every mixed row,
    ours against the reference, with Fisher's exact test of equal success rates."""
    from scipy.stats import fisher_exact

    rows = []
    for r in records:
        if category(r) != "mixed":
            continue
        seeds = list(range(num_seeds))
        out, _ = run_ours(r["algorithm"], r["D"], r["P"], r["G"], seeds, x64=True,
                          problems=(r["problem"],))
        ref_fn = run_pycma if r["algorithm"] == "cmaes" else run_scipy_de
        ref = np.array([ref_fn(r["problem"], r["D"], r["P"], r["G"], s)[0] for s in seeds])
        a, b = int(np.sum(out[r["problem"]][0] <= TARGET)), int(np.sum(ref <= TARGET))
        p = float(fisher_exact([[a, num_seeds - a], [b, num_seeds - b]]).pvalue)
        rows.append(dict(algorithm=r["algorithm"], reference=r["reference"],
                         problem=r["problem"], D=r["D"], seeds=num_seeds, ours=a, ref=b, p=p))
        log(f"  rerun {r['algorithm']} {r['problem']} D={r['D']}: {a} vs {b} of {num_seeds}")
    return rows


def format_mixed(rows):
    """Markdown: success counts of the mixed rows over more seeds."""
    lines = [f"| algorithm vs reference | problem | D | seeds | ours reach {TARGET:g} | "
             f"reference reach {TARGET:g} | Fisher p |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['algorithm']} vs {r['reference']} | {r['problem']} | {r['D']} | "
                     f"{r['seeds']} | {r['ours']} | {r['ref']} | {r['p']:.2g} |")
    return "\n".join(lines)


def format_table(records):
    """A Markdown table (one row per algorithm, problem, D)."""
    f32 = "ours_f32" in records[0]
    head = ["algorithm vs reference", "problem", "D", "P × G", "ours median [IQR]",
            "reference median [IQR]", "ratio", f"ours hits {TARGET:g} (median evals)",
            f"reference hits {TARGET:g} (median evals)"]
    if f32:
        head.append("ours float32 median")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in records:
        def fmt_hits(h):
            return f"{h[0]}/{r['seeds']}" + (f" ({h[1]:.0f})" if h[1] is not None else "")
        row = [f"{r['algorithm']} vs {r['reference']}", r["problem"], str(r["D"]),
               f"{r['P']} × {r['G']}", _median_iqr(r["ours"]), _median_iqr(r["ref"]),
               f"{ratio(r):.3g}", fmt_hits(r["ours_hits"]), fmt_hits(r["ref_hits"])]
        if f32:
            row.append(f"{np.median(r['ours_f32']):.3g}")
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tiny", action="store_true", help="D = 2, 2 seeds, 50 D evaluations")
    parser.add_argument("--dims", type=int, nargs="+", default=[2, 10, 20])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--budget-per-dim", type=int, default=1000,
                        help="evaluations per dimension (default 1000)")
    parser.add_argument("--no-float32", action="store_true", help="skip the float32 runs")
    parser.add_argument("--mixed-seeds", type=int, default=50,
                        help="seeds for rerunning the rows where only some seeds reach the "
                             "target (default 50; 0 skips)")
    parser.add_argument("--out", default=OUT, help=f"output folder (default {OUT})")
    args = parser.parse_args(argv)
    if args.tiny:
        args.dims, args.seeds, args.budget_per_dim, args.mixed_seeds = [2], 2, 50, 0
    import cma
    import scipy

    check_problems_agree()
    print(f"device: {jax.devices()[0].device_kind}; jax {jax.__version__}, pycma "
          f"{cma.__version__}, scipy {scipy.__version__}; {args.seeds} seeds, budget "
          f"{args.budget_per_dim} D evaluations")
    t0 = time.perf_counter()
    records = run_benchmark(args.dims, args.seeds, args.budget_per_dim, not args.no_float32)
    table = format_table(records)
    s = summary(records)
    lines = [table, ""]
    if s["evals_ratio_range"] is not None:
        lo, hi = s["evals_ratio_range"]
        lines.append(f"- solved (both reach {TARGET:g} on every seed, {s['num_solved']} rows): "
                     f"evaluations to {TARGET:g}, ours / reference, {lo:.3g} to {hi:.3g}")
    if s["final_factor"] is not None:
        lines.append(f"- unsolved (neither reaches {TARGET:g} on any seed, {s['num_unsolved']} "
                     f"rows): median final fitness within a factor {s['final_factor']:.3g} of "
                     f"the reference; ours lower on {s['ours_lower']} of them")
    if s["mixed"]:
        lines.append(f"- mixed (only some seeds reach {TARGET:g}): {', '.join(s['mixed'])}")
        mixed_rows = rerun_mixed(records, args.mixed_seeds) if args.mixed_seeds else []
        if mixed_rows:
            lines += ["", f"Mixed rows rerun with {args.mixed_seeds} seeds:", "",
                      format_mixed(mixed_rows)]
        s["mixed_rerun"] = mixed_rows
    lines.append(f"total wall time {time.perf_counter() - t0:.0f} s")
    text = "\n".join(lines)
    print(text)
    os.makedirs(args.out, exist_ok=True)
    with open(os.path.join(args.out, "reference_check.md"), "w") as fh:
        fh.write(text + "\n")
    with open(os.path.join(args.out, "reference_check.json"), "w") as fh:
        json.dump({"records": records, "summary": s, "target": TARGET,
                   "versions": {"jax": jax.__version__, "cma": cma.__version__,
                                "scipy": scipy.__version__}}, fh, indent=1)
    return records


if __name__ == "__main__":
    main()
