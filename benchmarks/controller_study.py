"""Is STSM + IEHO worth it? stsm, smc and pid tuned the same way, on three objectives.

    python benchmarks/controller_study.py                      # the full study (see below)
    python benchmarks/controller_study.py --tiny --out /tmp/s  # smoke run (seconds)
    python benchmarks/controller_study.py --objectives realistic --algorithms ieho,pso

Every part is one ``ieho-jax compare --controllers ...`` run (resumable: rerun the same
command to continue after an interruption), written to its own directory under ``--out``:

* ``<objective>/`` for each of ``--objectives`` (paper, realistic, robust): every controller tuned
  by every algorithm over ``--seeds`` seeds on scenario 1 (the paper budget P = 400, G = 60 by
  default); every winner evaluated at dt = 1e-3 s on the fixed point and both scenarios (ISE, IAE,
  peak error after 15 s, effort, chattering, peak torque) and on the fixed held-out robust ensemble
  (noise, random disturbance pulses and model uncertainty, docs/model.md#model_uncertainty); median
  [IQR] over seeds and rank-sum tests between controllers;
* ``cascade/``: each controller's gains plus k_x, k_y tuned on the realistic objective;
* ``pareto_rho<ρ>/``: the realistic objective with other effort weights ρ (``--rhos``; the
  realistic run is ρ = 1e-3), for ``--pareto-algorithms``.

Then, at the top of ``--out``: ``main_table.md`` (median [IQR] per controller × objective per
algorithm: tuning fitness, held-out fitness, ISE on both scenarios, held-out chattering and
effort), ``cascade_table.md`` (gains only vs gains + k_x, k_y on the realistic objective),
``fig_pareto.png`` (each controller's ISE-against-effort front over ρ on scenario 1) and
``controller_study.json`` with every number.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

from ieho_jax.cli import main as cli_main
from ieho_jax.report import figures
from ieho_jax.util.files import atomic_write_json, atomic_write_text, save_figure

CONTROLLERS = ("stsm", "smc", "pid")
ALGORITHMS = ("ieho", "pso", "gwo", "de", "cmaes", "random")
OBJECTIVES = ("paper", "realistic", "robust")
# (quantity in study_summary.json, column title) of the main table
MAIN_COLUMNS = (
    ("tuning/fitness", "tuning fitness"),
    ("heldout/fitness", "held-out fitness"),
    ("scenario1/ise", "ISE scenario 1"),
    ("scenario2/ise", "ISE scenario 2"),
    ("heldout/chattering", "held-out chattering (N m)"),
    ("heldout/effort", "held-out effort"),
)


def run_part(out: str, objective: str, args, *, algorithms, extra: list[str]) -> dict:
    """One ``compare --controllers`` run into ``out``; returns its study_summary.json."""
    argv = ["compare", "--controllers", ",".join(args.controllers), "--algorithms",
            ",".join(algorithms), "--objective", objective, "--seeds", str(args.seeds),
            "--population-size", str(args.population_size), "--num-generations",
            str(args.num_generations), "--T", str(args.T), "--out", out, *extra]
    if objective == "robust":
        argv += ["--ensemble", str(args.ensemble)]
    print("+ ieho-jax " + " ".join(argv), file=sys.stderr, flush=True)
    t0 = time.perf_counter()
    rc = cli_main(argv)
    if rc:
        raise SystemExit(f"ieho-jax compare failed ({rc}) for {out}")
    with open(os.path.join(out, "study_summary.json"), encoding="utf-8") as f:
        summary = json.load(f)
    summary["wall_time_s"] = time.perf_counter() - t0
    return summary


def _cell(summary, algorithm, controller, quantity) -> str:
    try:
        c = summary["cells"][algorithm][controller][quantity]
    except KeyError:
        return "–"
    return f"{c['median']:.4g} [{c['q25']:.4g}, {c['q75']:.4g}]"


def _p(summary, algorithm, a, b, quantity):
    for t in summary["ranksum"]:
        if t["algorithm"] == algorithm and t["quantity"] == quantity and {t["a"], t["b"]} == {a, b}:
            return t["p_value"]
    return float("nan")


def main_table(parts: dict, args) -> str:
    lines = ["# Controller study: median [IQR] over seeds", "",
             f"Controllers {', '.join(args.controllers)} tuned on scenario 1; P = "
             f"{args.population_size}, G = {args.num_generations}, {args.seeds} seeds, "
             f"T = {args.T:g} s; metrics at dt = 1e-3 s. Held-out: 16 realisations of noise, "
             "disturbance pulses and model uncertainty (m_c, I_c × U[0.8, 1.2], b × U[0.98, "
             "1.02]) under realistic conditions. p: two-sided rank-sum test of the best "
             "controller against each other one on that column, same algorithm and objective.",
             ""]
    header = "| objective | algorithm | controller | " + " | ".join(
        t for _, t in MAIN_COLUMNS) + " |"
    lines += [header, "|" + "---|" * (3 + len(MAIN_COLUMNS))]
    for objective, summary in parts.items():
        for algorithm in summary["cells"]:
            for controller in summary["cells"][algorithm]:
                row = [objective, algorithm, controller]
                row += [_cell(summary, algorithm, controller, q) for q, _ in MAIN_COLUMNS]
                lines.append("| " + " | ".join(row) + " |")
    lines += ["", "## Best controller per (objective, algorithm) on the held-out fitness", "",
              "| objective | algorithm | best | median | runner-up | median | p |",
              "|---|---|---|---|---|---|---|"]
    for objective, summary in parts.items():
        for algorithm, cells in summary["cells"].items():
            ranked = sorted(cells, key=lambda c: cells[c]["heldout/fitness"]["median"])
            if len(ranked) < 2:
                continue
            a, b = ranked[0], ranked[1]
            lines.append(
                f"| {objective} | {algorithm} | {a} | {cells[a]['heldout/fitness']['median']:.4g}"
                f" | {b} | {cells[b]['heldout/fitness']['median']:.4g} | "
                f"{_p(summary, algorithm, a, b, 'heldout/fitness'):.3g} |")
    return "\n".join(lines) + "\n"


def cascade_table(gains_only: dict, cascade: dict) -> str:
    lines = ["# Cascade: each controller's gains alone vs gains + k_x, k_y (realistic)", "",
             "| algorithm | controller | tuning fitness (gains) | tuning fitness (+ k_x, k_y) "
             "| held-out fitness (gains) | held-out fitness (+ k_x, k_y) | k_x, k_y (median) |",
             "|---|---|---|---|---|---|---|"]
    for algorithm, cells in cascade["cells"].items():
        for controller in cells:
            g = cascade["gains"][algorithm][controller]
            kk = ", ".join(f"{g[n]['median']:.3g}" for n in ("k_x", "k_y") if n in g)
            lines.append(
                f"| {algorithm} | {controller} | "
                f"{_cell(gains_only, algorithm, controller, 'tuning/fitness')} | "
                f"{_cell(cascade, algorithm, controller, 'tuning/fitness')} | "
                f"{_cell(gains_only, algorithm, controller, 'heldout/fitness')} | "
                f"{_cell(cascade, algorithm, controller, 'heldout/fitness')} | {kk} |")
    return "\n".join(lines) + "\n"


def pareto(out: str, fronts: dict, args) -> dict:
    """ISE against effort on scenario 1 of every ρ's winners, per controller."""
    points = {}
    for controller in args.controllers:
        effort, ise, notes = [], [], []
        for rho, directory in fronts.items():
            for algorithm in args.pareto_algorithms:
                path = os.path.join(directory, controller, "records", f"{algorithm}.json")
                if not os.path.exists(path):
                    continue
                with open(path, encoding="utf-8") as f:
                    for r in json.load(f):
                        effort.append(r["study"]["scenario1"]["effort"])
                        ise.append(r["study"]["scenario1"]["ise"])
                        notes.append(f"ρ={rho:g}")
        points[controller] = (np.asarray(effort), np.asarray(ise), notes)
    fig = figures.pareto_figure(points, "ISE against effort on scenario 1 (realistic, ρ = "
                                + ", ".join(f"{r:g}" for r in fronts) + ")")
    save_figure(fig, os.path.join(out, "fig_pareto.png"))
    return {c: {"effort": p[0].tolist(), "ise": p[1].tolist(), "rho": p[2]}
            for c, p in points.items()}


def parse(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", default="benchmarks/out/controller_study")
    p.add_argument("--controllers", default=",".join(CONTROLLERS))
    p.add_argument("--algorithms", default=",".join(ALGORITHMS))
    p.add_argument("--robust-algorithms", default=None,
                   help="algorithms of the robust objective (default: --algorithms)")
    p.add_argument("--objectives", default=",".join(OBJECTIVES))
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--population-size", type=int, default=400)
    p.add_argument("--num-generations", type=int, default=60)
    p.add_argument("--ensemble", type=int, default=8, help="robust: realisations per generation")
    p.add_argument("--T", type=float, default=63.0)
    p.add_argument("--rhos", default="1e-4,1e-2", help="extra effort weights of the Pareto view")
    p.add_argument("--pareto-algorithms", default="ieho")
    p.add_argument("--cascade-algorithms", default=None,
                   help="algorithms of the cascade (default: --algorithms)")
    p.add_argument("--no-cascade", action="store_true")
    p.add_argument("--no-pareto", action="store_true")
    p.add_argument("--tiny", action="store_true",
                   help="smoke run: P = 8, G = 2, 2 seeds, T = 3 s, ieho and pso")
    args = p.parse_args(argv)
    if args.tiny:
        args.population_size, args.num_generations, args.seeds, args.T = 8, 2, 2, 3.0
        args.algorithms, args.ensemble, args.rhos = "ieho,pso", 2, "1e-2"
    for name in ("controllers", "algorithms", "objectives", "pareto_algorithms"):
        setattr(args, name, [s for s in getattr(args, name).split(",") if s])
    for name in ("robust_algorithms", "cascade_algorithms"):
        given = getattr(args, name)
        setattr(args, name, [s for s in given.split(",") if s] if given else args.algorithms)
    args.rhos = [float(r) for r in args.rhos.split(",") if r]
    return args


def main(argv=None) -> int:
    args = parse(argv)
    t0 = time.perf_counter()
    os.makedirs(args.out, exist_ok=True)
    parts, walls = {}, {}
    for objective in args.objectives:
        algorithms = args.robust_algorithms if objective == "robust" else args.algorithms
        parts[objective] = run_part(os.path.join(args.out, objective), objective, args,
                                    algorithms=algorithms, extra=[])
        walls[objective] = parts[objective].pop("wall_time_s")
    result = {"args": vars(args), "parts": parts, "wall_time_s": walls}
    atomic_write_text(os.path.join(args.out, "main_table.md"), main_table(parts, args))
    if not args.no_cascade:
        cascade = run_part(os.path.join(args.out, "cascade"), "realistic", args,
                           algorithms=args.cascade_algorithms, extra=["--tune", "k_x,k_y"])
        walls["cascade"] = cascade.pop("wall_time_s")
        result["cascade"] = cascade
        if "realistic" in parts:
            atomic_write_text(os.path.join(args.out, "cascade_table.md"),
                              cascade_table(parts["realistic"], cascade))
    if not args.no_pareto:
        fronts = {}
        for rho in args.rhos:
            directory = os.path.join(args.out, f"pareto_rho{rho:g}")
            s = run_part(directory, "realistic", args, algorithms=args.pareto_algorithms,
                         extra=["--rho", repr(rho)])
            walls[f"pareto_rho{rho:g}"] = s.pop("wall_time_s")
            fronts[rho] = directory
        if "realistic" in parts:
            fronts[1e-3] = os.path.join(args.out, "realistic")
        result["pareto"] = pareto(args.out, dict(sorted(fronts.items())), args)
    result["total_wall_time_s"] = time.perf_counter() - t0
    atomic_write_json(os.path.join(args.out, "controller_study.json"), result)
    with open(os.path.join(args.out, "main_table.md"), encoding="utf-8") as f:
        print(f.read())
    print(f"controller study finished in {result['total_wall_time_s']:.0f} s -> {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
