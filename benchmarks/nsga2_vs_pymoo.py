"""Our NSGA-II (:mod:`ieho_jax.optimizers.nsga2`) against pymoo's ``NSGA2`` at equal budgets.

Problems (pymoo's definitions, ``pymoo.problems.get_problem``; ours are the same formulas in
JAX, checked against pymoo's on random points before the runs; DTLZ2's cosines are written as
sines of the complementary angle so that they are not negative at the box's edge in float32,
see :func:`dtlz2`): ZDT1, ZDT2, ZDT3 (D = 30,
M = 2) and DTLZ2 (D = 12, M = 3). Both run P = 100 for G generations (pymoo: the initial
population then G - 1 generations of 100 offspring, ``("n_gen", G)``; ours: G generations of
the convention of ``ieho_jax.optimizers.base``): P * G evaluations each, G = 250 by default.
pymoo runs its defaults (``NSGA2(pop_size=100)``: SBX eta 15 p 0.9, PM eta 20, duplicate
elimination on); ours runs the same operators and rates (docs/model.md#nsga2).

The score is the hypervolume of the final non-dominated feasible set (pymoo's
``HV(ref_point)``, the same number as ours) with the reference point (1.1, 1.1) for ZDT and
(1.1, 1.1, 1.1) for DTLZ2, median over the seeds; the margin: our median is within
``--margin`` (default 1 %) of pymoo's, relative. Our seeds run as one vmapped batch; its
compile time is measured apart (ahead-of-time lower/compile).

Usage::

    python benchmarks/nsga2_vs_pymoo.py --out /tmp/nsga2      # 10 seeds, G = 250
    python benchmarks/nsga2_vs_pymoo.py --seeds 2 --G 10 --problems zdt1   # smoke test
"""

from __future__ import annotations

import argparse
import json
import pathlib
import platform
import statistics
import time

import jax
import jax.numpy as jnp
import numpy as np

from ieho_jax.optimizers.nsga2 import default_params, hypervolume, make_mo_run


def zdt(which: int):
    def f(x):
        f1 = x[:, 0]
        g = 1.0 + 9.0 * jnp.mean(x[:, 1:], axis=1)
        h = f1 / g
        if which == 1:
            f2 = g * (1.0 - jnp.sqrt(h))
        elif which == 2:
            f2 = g * (1.0 - h ** 2)
        else:
            f2 = g * (1.0 - jnp.sqrt(h) - h * jnp.sin(10.0 * jnp.pi * f1))
        return jnp.stack([f1, f2], axis=1)

    return f


def dtlz2(x, m: int = 3):
    """DTLZ2 (M = 3) with ``cos(x pi / 2)`` written ``sin((1 - x) pi / 2)``: the same function,
    but exactly 0 at ``x = 1`` in float32, where ``cos(float32(pi / 2)) = -4.4e-8``. With the
    cosine, a point on the edge ``x_0 = 1`` or ``x_1 = 1`` gets ``f = -4.4e-8 (1 + g)`` < 0,
    more negative the farther it is from the front (the larger ``g``): no point inside the box
    dominates it, so such points pile up on the first front and never converge (DTLZ2's
    hypervolume 2 % below pymoo's, which computes in float64, where ``cos(pi / 2) = +6e-17``
    and the order of ``g`` is kept)."""
    g = jnp.sum((x[:, m - 1:] - 0.5) ** 2, axis=1)
    a = x[:, : m - 1] * (jnp.pi / 2)
    c = (1.0 - x[:, : m - 1]) * (jnp.pi / 2)  # cos(a) = sin(c), >= 0 on the box
    f1 = (1 + g) * jnp.sin(c[:, 0]) * jnp.sin(c[:, 1])
    f2 = (1 + g) * jnp.sin(c[:, 0]) * jnp.sin(a[:, 1])
    f3 = (1 + g) * jnp.sin(a[:, 0])
    return jnp.stack([f1, f2, f3], axis=1)


PROBLEMS = {
    "zdt1": (zdt(1), 30, 2), "zdt2": (zdt(2), 30, 2), "zdt3": (zdt(3), 30, 2),
    "dtlz2": (dtlz2, 12, 3),
}


def check_definition(name: str) -> float:
    """Largest |ours - pymoo's| objective on 64 random points (float64 NumPy inputs)."""
    from pymoo.problems import get_problem

    fn, d, m = PROBLEMS[name]
    problem = get_problem(name, n_var=d) if name.startswith("zdt") else get_problem(
        name, n_var=d, n_obj=m)
    x = np.random.default_rng(0).random((64, d))
    return float(np.max(np.abs(np.asarray(fn(jnp.asarray(x)), float) - problem.evaluate(x))))


def front(objectives, violation=None) -> np.ndarray:
    """The non-dominated (feasible) rows of (n, M) objectives."""
    f = np.asarray(objectives, float)
    ok = np.ones(len(f), bool) if violation is None else np.asarray(violation) <= 0
    f = f[ok & np.all(np.isfinite(f), axis=1)]
    keep = [i for i in range(len(f))
            if not np.any(np.all(f <= f[i], axis=1) & np.any(f < f[i], axis=1))]
    return f[keep]


def run_ours(name: str, seeds, generations: int, population: int = 100) -> dict:
    fn, d, m = PROBLEMS[name]
    ref = np.full(m, 1.1)
    run = jax.jit(jax.vmap(make_mo_run(fn, population, d, m, generations),
                           in_axes=(0, None, None, None)))
    keys = jnp.stack([jax.random.key(s) for s in seeds])
    lower, upper = jnp.zeros(d), jnp.ones(d)
    params = default_params(d)
    t0 = time.perf_counter()
    compiled = run.lower(keys, lower, upper, params).compile()
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    out = jax.block_until_ready(compiled(keys, lower, upper, params))
    run_s = time.perf_counter() - t0
    hvs = [hypervolume(front(out.objectives[i], out.violation[i]), ref)
           for i in range(len(seeds))]
    return {"hv": hvs, "compile_s": compile_s, "run_s": run_s,
            "evaluations": int(out.num_evaluations[0])}


def run_pymoo(name: str, seeds, generations: int, population: int = 100) -> dict:
    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.indicators.hv import HV
    from pymoo.optimize import minimize
    from pymoo.problems import get_problem

    _, d, m = PROBLEMS[name]
    problem = get_problem(name, n_var=d) if name.startswith("zdt") else get_problem(
        name, n_var=d, n_obj=m)
    hv = HV(ref_point=np.full(m, 1.1))
    hvs, evals = [], []
    t0 = time.perf_counter()
    for s in seeds:
        res = minimize(problem, NSGA2(pop_size=population), ("n_gen", generations), seed=s)
        hvs.append(float(hv(res.F)))
        evals.append(int(res.algorithm.evaluator.n_eval))
    return {"hv": hvs, "run_s": time.perf_counter() - t0, "evaluations": evals}


def measure(problems, seeds, generations: int, margin: float) -> dict:
    rows = {}
    for name in problems:
        ours = run_ours(name, seeds, generations)
        theirs = run_pymoo(name, seeds, generations)
        mo, mp = statistics.median(ours["hv"]), statistics.median(theirs["hv"])
        rows[name] = {"definition_max_abs_diff": check_definition(name),
                      "ours": ours, "pymoo": theirs, "median_hv_ours": mo,
                      "median_hv_pymoo": mp, "relative_difference": (mo - mp) / mp if mp else None,
                      "within_margin": bool(mo >= mp * (1 - margin))}
        print(json.dumps({name: {k: v for k, v in rows[name].items()
                                 if k not in ("ours", "pymoo")}}), flush=True)
    return {"generations": generations, "population_size": 100, "seeds": list(seeds),
            "margin": margin, "reference_point": "1.1 in every objective",
            "machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
            "jax": jax.__version__, "backend": jax.default_backend(), "problems": rows}


def _pct(x) -> str:
    return "n/a" if x is None else f"{100 * x:+.2f} %"


def markdown(result: dict) -> str:
    lines = ["| problem | median HV ours | median HV pymoo | ours - pymoo (rel.) | within "
             f"{100 * result['margin']:g} % | ours compile / run s | pymoo run s |",
             "|---|---|---|---|---|---|---|"]
    for name, r in result["problems"].items():
        lines.append(f"| {name} | {r['median_hv_ours']:.4f} | {r['median_hv_pymoo']:.4f} | "
                     f"{_pct(r['relative_difference'])} | {r['within_margin']} | "
                     f"{r['ours']['compile_s']:.1f} / {r['ours']['run_s']:.1f} | "
                     f"{r['pymoo']['run_s']:.1f} |")
    return "\n".join(lines) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problems", default="zdt1,zdt2,zdt3,dtlz2")
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--G", type=int, default=250, help="generations (P = 100)")
    ap.add_argument("--margin", type=float, default=0.01,
                    help="the relative margin of the median hypervolume")
    ap.add_argument("--out", default=None, help="folder for nsga2_vs_pymoo.json and .md")
    args = ap.parse_args(argv)
    problems = [p.strip().lower() for p in args.problems.split(",") if p.strip()]
    unknown = [p for p in problems if p not in PROBLEMS]
    if unknown:
        ap.error(f"unknown problem(s) {unknown}; choose from {sorted(PROBLEMS)}")
    result = measure(problems, list(range(args.seeds)), args.G, args.margin)
    md = markdown(result)
    print(md)
    if args.out:
        out = pathlib.Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "nsga2_vs_pymoo.json").write_text(json.dumps(result, indent=1))
        (out / "nsga2_vs_pymoo.md").write_text(md)
    return result


if __name__ == "__main__":
    main()
