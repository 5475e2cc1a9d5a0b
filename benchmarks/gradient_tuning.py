"""Gradient tuning against IEHO: best fitness against evaluations (forward-equivalents).

    python benchmarks/gradient_tuning.py            # small: T = 20 s, budget 6000 (a few min)
    python benchmarks/gradient_tuning.py --full     # T = 63 s, Table 3 budget 400 x 60
    python benchmarks/gradient_tuning.py --quick    # tiny smoke run

Methods, all through ``ieho_jax.tune`` at the same budget B (forward-equivalents):

* ``ieho``      — P elephants, B / P generations;
* ``adam``      — S starts, B / (c S) Adam steps in the log-gain space through the smooth
                  surrogate (``rollout(..., smooth=True)``);
* ``ieho+adam`` — IEHO for half the budget, then Adam refinement of its best k candidates.

``c`` — the cost of one forward+backward pass in forward-equivalents — is MEASURED here first:
time(value_and_grad of the smooth rollout) / time(exact forward), same batch, same T. The
gradient methods' curves use the surrogate fitness (within ~1e-5 of the exact one at
smooth_eps = 1e-2); every final number is the exact model's. With noise (``realistic``) each
gradient step sees one fresh noise realisation (common to all starts), i.e. a stochastic
gradient; the final pick is re-scored on one fixed noise sequence.

Prints a table (final exact fitness on one fixed noise sequence, evaluations to reach the targets
= best final fitness of any method x (1 + tol), wall time) and writes a PNG of the curves.
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

from ieho_jax import make_task, tune
from ieho_jax.optimizers import gradient
from ieho_jax.sim.rollout import rollout
from ieho_jax.sim.task import DEFAULT_SMOOTH_EPS

METHODS = ("ieho", "adam", "ieho+adam")


def measure_grad_cost(num_starts: int, T: float, dt: float = 5e-3, repeats: int = 3) -> dict:
    """``{"forward_s", "smooth_forward_s", "value_and_grad_s", "cost"}`` on ``num_starts`` gains."""
    task = make_task(dt=dt, T=T, scenario="scenario1", smooth_eps=DEFAULT_SMOOTH_EPS)
    p, model, n = task.params(), task.model, task.num_steps()
    rng = np.random.default_rng(0)
    g = jnp.asarray(rng.uniform([0.01, 0.01, 0.0], [30.0, 30.0, 1.0], (num_starts, 3)),
                    p.dt.dtype)
    fwd = jax.jit(lambda g: rollout(g, p, model, n)[0].fitness)
    sfwd = jax.jit(lambda g: rollout(g, p, model, n, smooth=True)[0].fitness)
    vg = jax.jit(lambda g: gradient.value_and_grad_rows(
        lambda x: rollout(x, p, model, n, smooth=True)[0].fitness, g))

    def best_time(f):
        jax.block_until_ready(f(g))  # compile
        ts = []
        for _ in range(repeats):
            t = time.perf_counter()
            jax.block_until_ready(f(g))
            ts.append(time.perf_counter() - t)
        return min(ts)

    out = {"forward_s": best_time(fwd), "smooth_forward_s": best_time(sfwd),
           "value_and_grad_s": best_time(vg)}
    out["cost"] = out["value_and_grad_s"] / out["forward_s"]
    return out


def _evaluation_axis(method: str, result, population_size: int, starts: int, k: int, c: float):
    """Cumulative forward-equivalents after each history entry."""
    h = len(result.history)
    if method == "ieho":
        return population_size * np.arange(1, h + 1)
    if method == "adam":
        return c * starts * np.arange(1, h + 1)
    g1 = h - result.config["gradient"]["steps"]
    return np.concatenate([population_size * np.arange(1, g1 + 1),
                           population_size * g1 + c * k * np.arange(1, h - g1 + 1)])


def run_benchmark(objectives=("paper", "realistic"), T=20.0, budget=6000, population_size=100,
                  starts=16, refine_top_k=16, learning_rate=0.05, seeds=(0,), grad_cost=None):
    """Run every method on every objective; returns (rows, curves, cost measurement)."""
    cost = measure_grad_cost(starts, T)
    c = float(grad_cost or cost["cost"])
    num_clans = max(1, min(50, population_size // 10))
    rows, curves = [], {}
    for objective in objectives:
        for method in METHODS:
            for seed in seeds:
                common = dict(objective=objective, T=T, seed=seed, eval_dt=5e-3)
                if method == "ieho":
                    r = tune("ieho", population_size=population_size,
                             num_generations=max(1, budget // population_size),
                             num_clans=num_clans, **common)
                    k = 0
                elif method == "adam":
                    steps = max(1, int(budget // (c * starts)))
                    r = tune("adam", population_size=starts, num_generations=steps,
                             learning_rate=learning_rate, grad_cost=c, **common)
                    k = 0
                else:
                    k = refine_top_k
                    r = tune("ieho+adam", population_size=population_size,
                             num_generations=max(2, budget // population_size),
                             num_clans=num_clans, refine_top_k=k, learning_rate=learning_rate,
                             grad_cost=c, **common)
                ev = _evaluation_axis(method, r, population_size, starts, k, c)
                curves[(objective, method, seed)] = (ev, np.asarray(r.history))
                # metrics["fitness"]: the exact model at eval_dt = dt on ONE fixed noise
                # sequence, the same for every method (IEHO's own best_fitness under noise is
                # the luckiest of many realisations, biased low).
                phase = (r.config.get("gradient") or {}).get("ieho_phase_fitness")
                rows.append({"objective": objective, "method": method, "seed": seed,
                             "fitness": r.metrics["fitness"], "gains": r.best_gains,
                             "own_best_fitness": r.best_fitness, "ieho_phase": phase,
                             "evaluations": r.num_evaluations, "run_s": r.run_time_s,
                             "compile_s": r.compile_time_s})
    return rows, curves, {**cost, "cost_used": c}


def evaluations_to_target(rows, curves, tols=(1e-3, 1e-5)):
    """Adds ``target`` (first tol) and ``to_target`` {tol: forward-equivalents or None (never)}.

    Target = best final fitness of any method on the objective x (1 + tol); the curves are
    the methods' own best-so-far (surrogate for gradient steps, per-generation noise for IEHO).
    """
    for row in rows:
        best = min(r["fitness"] for r in rows if r["objective"] == row["objective"])
        ev, h = curves[(row["objective"], row["method"], row["seed"])]
        row["target"] = best * (1 + tols[0])
        row["to_target"] = {}
        for tol in tols:
            hit = np.flatnonzero(h <= best * (1 + tol))
            row["to_target"][tol] = None if hit.size == 0 else float(ev[hit[0]])
    return rows


def format_table(rows, cost) -> str:
    lines = [
        f"forward+backward = {cost['cost_used']:.1f} forward-equivalents "
        f"(value_and_grad {cost['value_and_grad_s'] * 1e3:.0f} ms, exact forward "
        f"{cost['forward_s'] * 1e3:.0f} ms, smooth forward {cost['smooth_forward_s'] * 1e3:.0f} ms "
        f"on the same batch; {jax.devices()[0].platform})",
        "",
        "| objective | method | seed | exact fitness | IEHO phase | (k1, lam, k2) | evaluations |"
        + "".join(f" to target {t:g} |" for t in rows[0]["to_target"]) + " run s |",
        "|---|---|---|---|---|---|---|" + "---|" * len(rows[0]["to_target"]) + "---|",
    ]
    for r in rows:
        tt = "".join(" never |" if v is None else f" {v:.0f} |" for v in r["to_target"].values())
        g = ", ".join(f"{v:.4g}" for v in r["gains"])
        ph = "" if r["ieho_phase"] is None else f"{r['ieho_phase']:.6f}"
        lines.append(f"| {r['objective']} | {r['method']} | {r['seed']} | {r['fitness']:.6f} | "
                     f"{ph} | ({g}) | {r['evaluations']} |{tt} {r['run_s']:.2f} |")
    return "\n".join(lines)


def plot_benchmark(curves, path, rows=None):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    objectives = list(dict.fromkeys(k[0] for k in curves))
    fig, axes = plt.subplots(1, len(objectives), figsize=(5.5 * len(objectives), 4),
                             squeeze=False)
    colors = dict(zip(METHODS, ("C0", "C1", "C2")))
    for ax, objective in zip(axes[0], objectives):
        for (o, method, seed), (ev, h) in curves.items():
            if o != objective:
                continue
            ax.step(ev, h, where="post", color=colors[method],
                    label=method if seed == min(k[2] for k in curves) else None)
        if rows:
            target = next(r["target"] for r in rows if r["objective"] == objective)
            ax.axhline(target, color="grey", ls=":", lw=1, label="target")
        ax.set_xscale("log")
        ax.set_xlabel("evaluations (forward-equivalents)")
        ax.set_ylabel("best-so-far fitness")
        ax.set_title(objective)
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--full", action="store_true", help="T = 63 s, budget 400 x 60, P = 400")
    ap.add_argument("--quick", action="store_true", help="tiny smoke run (T = 2 s)")
    ap.add_argument("--objectives", nargs="+", default=["paper", "realistic"])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--grad-cost", type=float, default=None,
                    help="forward-equivalents per gradient (default: measured)")
    ap.add_argument("--tol", type=float, nargs="+", default=[1e-3, 1e-5],
                    help="targets = best final x (1 + tol)")
    ap.add_argument("--out", default="gradient_tuning.png")
    a = ap.parse_args(argv)
    if a.full:
        cfg = dict(T=63.0, budget=24000, population_size=400, starts=32, refine_top_k=16)
    elif a.quick:
        cfg = dict(T=2.0, budget=400, population_size=20, starts=4, refine_top_k=4)
    else:
        cfg = dict(T=20.0, budget=6000, population_size=100, starts=16, refine_top_k=16)
    t = time.perf_counter()
    rows, curves, cost = run_benchmark(tuple(a.objectives), seeds=tuple(a.seeds),
                                       grad_cost=a.grad_cost, **cfg)
    rows = evaluations_to_target(rows, curves, tuple(a.tol))
    print(f"config {cfg}, targets = best final exact fitness x (1 + tol), tol in {a.tol}")
    print(format_table(rows, cost))
    plot_benchmark(curves, a.out, rows)
    print(f"wrote {a.out}; total {time.perf_counter() - t:.0f} s")
    return rows


if __name__ == "__main__":
    main()
