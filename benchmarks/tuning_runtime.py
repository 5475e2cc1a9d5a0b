"""Evaluations to reach a target on the controller-tuning tasks, for every registered optimiser.

    python benchmarks/tuning_runtime.py                       # paper budget, 10 seeds
    python benchmarks/tuning_runtime.py --tiny --out /tmp/rt  # smoke run

The reference optimisers (CMA-ES, DE, random search) beside IEHO, EHO, PSO and GWO on the
tasks the project exists for, in COCO's terms: for each task, the target is the best fitness
any (algorithm, seed) found, within a relative precision (1e-4 by default, plus looser ones
for context); a run's *runtime* is the number of evaluations (P per generation, generation 0
included) until its best-so-far first reaches the target. Reported per task and algorithm:
success rate, median runtime of the successful runs, ERT (expected running time: the total
evaluations of all runs, successful or not, divided by the successes; COCO's aRT), and the
empirical cumulative distribution of runtimes (fraction of seeds that reached the target by
e evaluations), drawn per task.

Tasks (scenario 1, P = 400, G = 60 by default; every algorithm with its default
hyper-parameters, IEHO and EHO with Table 3's 50 clans):

* ``paper``: stsm gains, eq. 28;
* ``realistic``: stsm gains, noise + 20 N·m limit + 1e-3·effort (a fresh noise sequence per
  generation, so the best-so-far is the best noisy evaluation: the target is noisy too);
* ``cascade``: stsm gains plus the kinematic k_x, k_y on the realistic objective;
* ``realistic_clean``, ``cascade_clean``: the same without the measurement noise (torque limit
  and effort weight kept): deterministic fitness.

On the noisy tasks every algorithm run with seed s sees the same noise sequence (generation g's
noise key comes from the seed, not from the algorithm), so a best-so-far history dips where a
generation's noise draw was lucky, at the same generation for every algorithm: their runtimes
measure that luck more than the search. The table therefore also gives each winner's fitness
re-evaluated at eval_dt on the one fixed evaluation noise sequence ("re-evaluated"), and the
``_clean`` tasks give runtimes that measure the search.

``--scale NAME=log`` (repeatable) runs every task a second time with those parameters
searched on a log scale (``scale={NAME: "log"}``, docs/model.md#search_scale), written to
``--out/<task>+log/``; both variants share the task's target (the best of any run of either)
and appear as ``<algorithm>`` and ``<algorithm> log`` rows, so the table says whether the log
scale reaches the target in fewer evaluations.

Each (task, algorithm) is one resumable compare batch (all seeds in one compiled call)
written to ``--out/<task>/``. ``--reuse DIR`` reads finished records of the same task from a
controller-study directory (``benchmarks/controller_study.py``'s ``--out``: ``paper/``,
``realistic/``, ``cascade/`` with ``stsm/records/<algorithm>.json``) when that study's
configuration is the same, instead of rerunning them. Writes ``tuning_runtime.md``,
``tuning_runtime.json`` and ``tuning_runtime.png`` to ``--out``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

from ieho_jax.optimizers import OPTIMIZERS
from ieho_jax.report.files import open_compare_dir, save_records
from ieho_jax.tuning import prepare_compare, run_compare
from ieho_jax.util.files import atomic_write_json, atomic_write_text, save_figure

CASCADE = ("k1", "lam", "k2", "k_x", "k_y")
TASKS = {
    "paper": dict(objective="paper"),
    "realistic": dict(objective="realistic"),
    "cascade": dict(objective="realistic", tuned=CASCADE),
    # the realistic objective without its measurement noise: deterministic, so a best-so-far
    # history measures the search, not the luck of one generation's noise draw
    "realistic_clean": dict(objective="realistic", noise=(0.0, 0.0)),
    "cascade_clean": dict(objective="realistic", noise=(0.0, 0.0), tuned=CASCADE),
}
DEFAULT_TASKS = ("paper", "realistic", "cascade", "realistic_clean", "cascade_clean")
PRECISIONS = (1e-4, 1e-3, 1e-2)  # relative distance to the best fitness found by any run


def setup_for(task: str, algorithms, args, scale=None):
    return prepare_compare(algorithms, ("scenario1", "scenario2"), range(args.seeds),
                           population_size=args.population_size,
                           num_generations=args.num_generations, T=args.T,
                           controller="stsm", scale=scale, **TASKS[task])


LOG_SUFFIX = " log"  # the label of an algorithm's runs with the --scale parameters on log


def _same_task(a: dict, b: dict) -> bool:
    keys = ("task", "seeds", "population_size", "num_generations")
    return all(a.get(k) == b.get(k) for k in keys)


def reused_records(task: str, algorithm: str, args, config: dict) -> list | None:
    """Finished records of ``algorithm`` on this task from a controller study, if the same."""
    if not args.reuse:
        return None
    directory = os.path.join(args.reuse, task, "stsm")
    path = os.path.join(directory, "records", f"{algorithm}.json")
    try:
        with open(os.path.join(directory, "config.json"), encoding="utf-8") as f:
            other = json.load(f)
        with open(path, encoding="utf-8") as f:
            records = json.load(f)
    except (OSError, json.JSONDecodeError):
        return None
    if not _same_task(other, config):
        print(f"not reusing {path}: another configuration", file=sys.stderr)
        return None
    hp = other.get("hyperparams", {}).get(algorithm)
    if hp != config["hyperparams"].get(algorithm):
        return None
    seeds = set(config["seeds"])
    records = [r for r in records if r["seed"] in seeds]
    return records if {r["seed"] for r in records} == seeds else None


def runtimes(records: list, target: float, population_size: int) -> np.ndarray:
    """Evaluations until each run's best-so-far first reaches ``target`` (inf: never)."""
    out = []
    for r in records:
        h = np.asarray(r["history"], float)
        hit = np.flatnonzero(h <= target)
        out.append((hit[0] + 1) * population_size if hit.size else np.inf)
    return np.asarray(out, float)


def analyse(records_by_alg: dict, population_size: int, num_generations: int) -> dict:
    best = min(min(r["best_fitness"] for r in rs) for rs in records_by_alg.values())
    out = {"best": best, "targets": {}}
    for precision in PRECISIONS:
        target = best + precision * abs(best)
        per = {}
        for a, rs in records_by_alg.items():
            rt = runtimes(rs, target, population_size)
            ok = np.isfinite(rt)
            total = np.where(ok, rt, population_size * num_generations).sum()
            per[a] = {
                "runtimes": [None if not np.isfinite(v) else int(v) for v in rt],
                "success": float(ok.mean()),
                "median_success_runtime": float(np.median(rt[ok])) if ok.any() else None,
                "ert": float(total / ok.sum()) if ok.any() else None,
                "median_final": float(np.median([r["best_fitness"] for r in rs])),
                "reevaluated": [float(r["metrics"]["scenario1"]["fitness"]) for r in rs],
            }
        out["targets"][f"{precision:g}"] = {"target": target, "algorithms": per}
    return out


def table(results: dict, args) -> str:
    lines = ["# Evaluations to reach the target on the controller-tuning tasks", "",
             f"scenario 1, P = {args.population_size}, G = {args.num_generations} (budget "
             f"{args.population_size * args.num_generations} evaluations), {args.seeds} seeds, "
             f"T = {args.T:g} s. "
             + (f"Rows '<algorithm>{LOG_SUFFIX}': scale {args.scale} (log10 of the box). "
                if args.scale else "")
             + "Target: the best fitness of any run × (1 + precision). "
             "success: fraction of seeds reaching it; median: evaluations of the successful "
             "runs; ERT: all evaluations spent / successes (COCO's aRT).", ""]
    for task, res in results.items():
        lines += [f"## {task} (best fitness found {res['best']:.7g})", "",
                  "| algorithm | median final | re-evaluated median [IQR] | " + " | ".join(
                      f"success / median / ERT @ {p}" for p in res["targets"]) + " |",
                  "|---|---|---|" + "---|" * len(res["targets"])]
        algs = next(iter(res["targets"].values()))["algorithms"]
        for a in algs:
            cells = []
            for p, t in res["targets"].items():
                c = t["algorithms"][a]
                med = "–" if c["median_success_runtime"] is None else \
                    f"{c['median_success_runtime']:.0f}"
                ert = "–" if c["ert"] is None else f"{c['ert']:.0f}"
                cells.append(f"{c['success']:.0%} / {med} / {ert}")
            q = np.percentile(algs[a]["reevaluated"], [50, 25, 75])
            lines.append(f"| {a} | {algs[a]['median_final']:.7g} | {q[0]:.6g} [{q[1]:.6g}, "
                         f"{q[2]:.6g}] | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def figure(results: dict, args):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(5.0 * len(results), 4.0), layout="constrained")
    FigureCanvasAgg(fig)
    budget = args.population_size * args.num_generations
    grid = np.unique(np.geomspace(args.population_size, budget, 200).round())
    for i, (task, res) in enumerate(results.items()):
        ax = fig.add_subplot(1, len(results), i + 1)
        t = res["targets"][f"{PRECISIONS[0]:g}"]
        for j, (a, c) in enumerate(t["algorithms"].items()):
            rt = np.asarray([np.inf if v is None else v for v in c["runtimes"]], float)
            ecdf = [(rt <= e).mean() for e in grid]
            ax.step(grid, ecdf, where="post", color=f"C{j}", label=a)
        ax.set_xscale("log")
        ax.set_ylim(-0.02, 1.02)
        ax.set_xlabel("evaluations")
        ax.set_ylabel(f"fraction of seeds within {PRECISIONS[0]:g} of the best")
        ax.set_title(task)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    return fig


def parse(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", default="benchmarks/out/tuning_runtime")
    p.add_argument("--tasks", default=",".join(DEFAULT_TASKS))
    p.add_argument("--algorithms", default=",".join(sorted(OPTIMIZERS)))
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--population-size", type=int, default=400)
    p.add_argument("--num-generations", type=int, default=60)
    p.add_argument("--T", type=float, default=63.0)
    p.add_argument("--reuse", default=None, help="controller-study directory to reuse")
    p.add_argument("--tiny", action="store_true", help="P = 8, G = 3, 2 seeds, T = 2 s")
    p.add_argument("--scale", action="append", default=[], metavar="NAME=log",
                   help="also run every task with NAME searched on a log scale (repeatable; "
                   "rows '<algorithm> log' beside the linear ones, the same target)")
    args = p.parse_args(argv)
    scale = {}
    for text in args.scale:
        name, sep, word = text.partition("=")
        if not sep or not name.strip() or word.strip().lower() not in ("log", "linear"):
            p.error(f"--scale: expected NAME=log, got {text!r}")
        scale[name.strip()] = word.strip().lower()
    args.scale = scale
    if args.tiny:
        args.population_size, args.num_generations, args.seeds, args.T = 8, 3, 2, 2.0
    args.tasks = [t for t in args.tasks.split(",") if t]
    args.algorithms = [a for a in args.algorithms.split(",") if a]
    unknown = sorted(set(args.tasks) - set(TASKS))
    if unknown:
        p.error(f"unknown task(s) {unknown}; choose from {sorted(TASKS)}")
    return args


def main(argv=None) -> int:
    args = parse(argv)
    t0 = time.perf_counter()
    results, reused = {}, {}
    variants = [("", None)] + ([(LOG_SUFFIX, args.scale)] if args.scale else [])
    for task in args.tasks:
        by_alg = {}
        for suffix, scale in variants:
            setup = setup_for(task, args.algorithms, args, scale)
            out = os.path.join(args.out, task + suffix.replace(" ", "+"))
            done = open_compare_dir(out, setup.config)
            mine_by_alg = {}
            for a in args.algorithms:
                mine = [r for r in done if r["algorithm"] == a]
                if len(mine) < args.seeds and scale is None:
                    other = reused_records(task, a, args, setup.config)
                    if other is not None:
                        save_records(out, a, other)
                        reused.setdefault(task, []).append(a)
                        mine = other
                mine_by_alg[a] = mine
            finished = [r for rs in mine_by_alg.values() for r in rs]

            def on_batch(algorithm, records, out=out):
                save_records(out, algorithm, records)
                print(f"ran {algorithm} on {out}", file=sys.stderr, flush=True)

            records = run_compare(setup, done=finished, on_batch=on_batch)
            for a in args.algorithms:
                by_alg[a + suffix] = [r for r in records if r["algorithm"] == a]
        results[task] = analyse(by_alg, args.population_size, args.num_generations)
    os.makedirs(args.out, exist_ok=True)
    text = table(results, args)
    atomic_write_text(os.path.join(args.out, "tuning_runtime.md"), text)
    atomic_write_json(os.path.join(args.out, "tuning_runtime.json"),
                      {"args": vars(args), "reused": reused, "results": results,
                       "wall_time_s": time.perf_counter() - t0})
    save_figure(figure(results, args), os.path.join(args.out, "tuning_runtime.png"))
    print(text)
    print(f"finished in {time.perf_counter() - t0:.0f} s -> {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
