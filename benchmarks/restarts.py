"""Restart CMA-ES (IPOP, BIPOP) against pycma on COCO's 24 noiseless BBOB functions.

    python benchmarks/restarts.py                         # both implementations, defaults below
    python benchmarks/restarts.py --impl pycma            # pycma only (needs no JAX)
    python benchmarks/restarts.py --tiny                  # smoke test: seconds
    python benchmarks/restarts.py --summary-only          # tables from the stored cells

Setup, identical for both implementations:

* variants: ``ipop`` (ours ``ipop-cmaes``; pycma ``cma.fmin2(..., restarts=9, incpopsize=2)``)
  and ``bipop`` (ours ``bipop-cmaes``; pycma ``cma.fmin2(..., restarts=9, bipop=True)``);
* first population λ0 = 4 + ⌊3 ln D⌋ (pycma's default popsize), search box [-5, 5]^D (pycma:
  ``bounds=[-5, 5]``, its default BoundTransform; ours: its clip + penalty), σ0 = 0.3 of the
  box width (3.0 in pycma's coordinates), every restart's x0 uniform in the box (pycma: x0 a
  callable, drawn anew at each restart), ``ftarget = f_opt + 1e-8`` so solved runs end early,
  budget ``--budget`` evaluations per D (total over all restarts; pycma ``maxfevals``);
* problems: pycma on cocoex's ``bbob`` suite (COCO's C code); ours on
  ``ieho_jax.problems.bbob`` in float64 (equal to COCO, tests/test_bbob.py), every function
  and instance through ``make_switch_fitness`` so a dimension compiles once per population
  size.

Measured: every evaluation's best-so-far, kept at its improvements as (evaluations, f - f_opt)
pairs (pycma: counted in the wrapped objective; ours: the run's per-generation history, so a
runtime is known to one generation). Reported: the fraction of COCO's 51 targets
``f_opt + 10^k`` (k = 2, 1.8, ..., -8) reached within 10^3 D, 10^4 D and 10^5 D evaluations
(capped at the budget that was run), per (variant, D, function group) and implementation side
by side: ``restarts_table.md`` and ``restarts_summary.json`` in ``--out``
(``benchmarks/out/restarts/``). Cells ``raw/<impl>_<variant>_d<D>_f<F>.json`` (all instances of
one function) are written atomically and skipped when present with the same configuration, so
an interrupted run resumes.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

import numpy as np

from ieho_jax.util.files import atomic_write_json, atomic_write_text, ensure_out_dir

TARGET_EXPONENTS = np.round(np.linspace(2.0, -8.0, 51), 1)
TABLE_BUDGETS = (1e3, 1e4, 1e5)
VARIANTS = ("ipop", "bipop")
IMPLS = ("pycma", "ours")
GROUPS = {
    "separable (f1-f5)": range(1, 6),
    "moderate (f6-f9)": range(6, 10),
    "ill-conditioned (f10-f14)": range(10, 15),
    "multimodal (f15-f19)": range(15, 20),
    "weak structure (f20-f24)": range(20, 25),
}
SIGMA0 = 0.3  # of the box width
LOWER, UPPER = -5.0, 5.0
TINY = dict(dims=[2], functions=[1], instances=[1], budget=1e3)


def log(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def default_population(d: int) -> int:
    return 4 + int(3 * math.log(d))


def cell_path(out, impl, variant, d, f):
    return os.path.join(out, "raw", f"{impl}_{variant}_d{d}_f{f}.json")


# --------------------------------------------------------------------------------------------
# pycma
# --------------------------------------------------------------------------------------------


def run_pycma(variant: str, d: int, f: int, instance: int, budget: int) -> dict:
    """One pycma restart run on cocoex's bbob f``f`` instance ``instance`` in dimension ``d``."""
    import cma
    import cocoex

    suite = cocoex.Suite("bbob", "", f"function_indices:{f} dimensions:{d} "
                         f"instance_indices:{instance}")
    problem = next(iter(suite))
    from ieho_jax.problems.bbob import bbob_problem

    f_opt = float(bbob_problem(f, d, instance).f_opt)  # ours equals COCO's (test_bbob.py)
    rng = np.random.default_rng(1000 * f + instance)
    np.random.seed(1000 * f + instance)  # pycma's BIPOP draws its regimes from np.random
    improvements = []  # (evaluations, f - f_opt) whenever the best-so-far improves
    count = [0, math.inf]

    def objective(x):
        value = float(problem(x))
        count[0] += 1
        if value - f_opt < count[1]:
            count[1] = value - f_opt
            improvements.append((count[0], count[1]))
        return value

    opts = {"bounds": [LOWER, UPPER], "maxfevals": budget, "ftarget": f_opt + 1e-8,
            "verbose": -9, "seed": 1000 * f + instance, "verb_log": 0, "verb_disp": 0}
    kwargs = dict(restarts=9, bipop=True) if variant == "bipop" else dict(restarts=9,
                                                                            incpopsize=2)
    start = time.perf_counter()
    _, es = cma.fmin2(objective, lambda: rng.uniform(LOWER, UPPER, d),
                      SIGMA0 * (UPPER - LOWER), opts, **kwargs)
    stops = [sorted(s) for s in getattr(es, "all_stoppings", [])[1:] if s]
    return dict(instance=instance, evaluations=count[0], improvements=improvements,
                f_opt=f_opt, restarts=len(stops), stops=stops,
                wall_s=time.perf_counter() - start)


# --------------------------------------------------------------------------------------------
# ours
# --------------------------------------------------------------------------------------------


def run_ours(variant: str, d: int, f: int, instance: int, budget: int) -> dict:
    """One of our restart runs (``ipop-cmaes`` / ``bipop-cmaes``) on our JAX BBOB."""
    import jax

    jax.config.update("jax_enable_x64", True)
    from ieho_jax.optimizers.restart import restart_minimize
    from ieho_jax.problems.bbob import bbob_data, bbob_problem, make_switch_fitness

    fitness = _switch_fitness()
    problem = bbob_problem(f, d, instance)
    del make_switch_fitness
    f_opt = float(problem.f_opt)
    data = bbob_data(f, d, instance)
    start = time.perf_counter()
    result = restart_minimize(
        fitness, ([LOWER] * d, [UPPER] * d), variant=variant, max_evaluations=budget,
        seed=1000 * f + instance, sigma0=SIGMA0, target_fitness=f_opt + 1e-8,
        fitness_args=(np.int32(f), data))
    improvements, best = [], math.inf
    for evals, value in result.evaluation_history:
        if value - f_opt < best:
            best = value - f_opt
            improvements.append((int(evals), best))
    return dict(instance=instance, evaluations=int(result.num_evaluations),
                improvements=improvements, f_opt=f_opt, restarts=len(result.restarts),
                stops=[r["stop"] for r in result.restarts],
                lambdas=[r["population_size"] for r in result.restarts],
                wall_s=time.perf_counter() - start)


_SWITCH = []


def _switch_fitness():
    """One fitness for every function (traced id + data), so compiles are per (D, size)."""
    if not _SWITCH:
        from ieho_jax.problems.bbob import make_switch_fitness

        switch = make_switch_fitness()

        def fitness(population, function_id, data):
            return switch(population, (function_id, data))

        _SWITCH.append(fitness)
    return _SWITCH[0]


# --------------------------------------------------------------------------------------------
# Cells, tables
# --------------------------------------------------------------------------------------------


def run_cell(out, impl, variant, d, f, instances, budget_multiplier) -> dict:
    path = cell_path(out, impl, variant, d, f)
    config = dict(impl=impl, variant=variant, dimension=d, function=f,
                  instances=list(instances), budget=int(budget_multiplier * d))
    if os.path.exists(path):
        with open(path) as fh:
            cell = json.load(fh)
        if cell.get("config") == config:
            return cell
    runner = run_pycma if impl == "pycma" else run_ours
    start = time.perf_counter()
    runs = [runner(variant, d, f, i, config["budget"]) for i in instances]
    cell = dict(config=config, runs=runs, wall_s=time.perf_counter() - start)
    atomic_write_json(path, cell)
    log(f"{impl} {variant} D={d} f{f}: {cell['wall_s']:.1f} s, "
        f"{sum(r['evaluations'] for r in runs)} evaluations")
    return cell


def reached_fraction(runs, evaluations: float) -> float:
    """Fraction of (run, target) pairs reached within ``evaluations``."""
    targets = 10.0 ** TARGET_EXPONENTS
    hits = 0
    for run in runs:
        best = math.inf
        for evals, delta in run["improvements"]:
            if evals > evaluations:
                break
            best = delta
        hits += int(np.sum(best <= targets))
    return hits / (len(runs) * len(targets)) if runs else float("nan")


def summarise(out, dims, functions, instances, budget_multiplier, impls) -> dict:
    rows = []
    for variant in VARIANTS:
        for d in dims:
            for group, fids in list(GROUPS.items()) + [("all", range(1, 25))]:
                fs = [f for f in fids if f in functions]
                # only functions every implementation has run: a side-by-side comparison
                paired = [f for f in fs if all(os.path.exists(cell_path(out, i, variant, d, f))
                                               for i in impls)]
                complete = paired == fs
                fs = paired
                if not fs:
                    continue
                row = dict(variant=variant, dimension=d, group=group, functions=fs,
                           all_functions=complete)
                for impl in impls:
                    runs, complete, budget = [], True, math.inf
                    for f in fs:
                        path = cell_path(out, impl, variant, d, f)
                        if not os.path.exists(path):
                            complete = False
                            continue
                        with open(path) as fh:
                            cell = json.load(fh)
                        budget = min(budget, cell["config"]["budget"])
                        runs += cell["runs"]
                    row[impl] = {f"{m:g}": (reached_fraction(runs, m * d)
                                            if m * d <= budget * (1 + 1e-9) else None)
                                 for m in TABLE_BUDGETS}
                    row[impl + "_complete"] = complete and bool(runs)
                    row[impl + "_runs"] = len(runs)
                rows.append(row)
    summary = dict(rows=rows, dims=list(dims), functions=list(functions),
                   instances=list(instances), budget_multiplier=budget_multiplier,
                   targets=[float(k) for k in TARGET_EXPONENTS])
    atomic_write_json(os.path.join(out, "restarts_summary.json"), summary)
    atomic_write_text(os.path.join(out, "restarts_table.md"), format_table(summary, impls))
    return summary


def format_table(summary, impls) -> str:
    head = ["variant", "D", "group"] + [f"{i} {m:g}·D" for m in TABLE_BUDGETS for i in impls]
    lines = ["Fraction of COCO's 51 targets reached (instances "
             f"{summary['instances']}; '-' beyond the budget the cells were run with; '*' "
             "incomplete cell set)", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in summary["rows"]:
        group = row["group"]
        if not row.get("all_functions", True):
            group += " (f" + ",".join(str(f) for f in row["functions"]) + " only)"
            if "all" in row["group"] and len(row["functions"]) > 12:
                missing = sorted(set(range(1, 25)) - set(row["functions"]))
                group = row["group"] + " (without f" + ",".join(map(str, missing)) + ")"
        cells = [row["variant"], str(row["dimension"]), group]
        for m in TABLE_BUDGETS:
            for impl in impls:
                v = row[impl][f"{m:g}"]
                mark = "" if row[impl + "_complete"] else "*"
                cells.append("-" if v is None else f"{v:.2f}{mark}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--impl", choices=IMPLS + ("both",), default="both")
    p.add_argument("--variants", nargs="+", choices=VARIANTS, default=list(VARIANTS))
    p.add_argument("--dims", nargs="+", type=int, default=[2, 5, 10, 20])
    p.add_argument("--functions", nargs="+", type=int, default=list(range(1, 25)))
    p.add_argument("--instances", nargs="+", type=int, default=list(range(1, 16)))
    p.add_argument("--budget", type=float, default=1e5, help="evaluations per dimension")
    p.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "out", "restarts"))
    p.add_argument("--tiny", action="store_true", help="smoke test (seconds)")
    p.add_argument("--summary-only", action="store_true")
    args = p.parse_args(argv)
    if args.tiny:
        args.dims, args.functions = TINY["dims"], TINY["functions"]
        args.instances, args.budget = TINY["instances"], TINY["budget"]
    return args


def main(argv=None) -> dict:
    args = parse_args(argv)
    out = ensure_out_dir(args.out)
    os.makedirs(os.path.join(out, "raw"), exist_ok=True)
    impls = IMPLS if args.impl == "both" else (args.impl,)
    if not args.summary_only:
        for d in args.dims:
            for f in args.functions:
                for variant in args.variants:
                    for impl in impls:
                        run_cell(out, impl, variant, d, f, args.instances, args.budget)
    summary = summarise(out, args.dims, args.functions, args.instances, args.budget, IMPLS)
    print(format_table(summary, IMPLS))
    return summary


if __name__ == "__main__":
    main()
