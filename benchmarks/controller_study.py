"""Is STSM + IEHO worth it? stsm, smc and pid tuned the same way, under stated conditions.

    python benchmarks/controller_study.py                      # the full study (see below)
    python benchmarks/controller_study.py --tiny --out /tmp/s  # smoke run (about a minute)
    python benchmarks/controller_study.py --objectives realistic --boxes contract,wide \\
        --rho-algorithms ieho --rho-seeds 4                    # a ρ sweep that fits a budget

The study of issue 24: its answer depends on the objective, the search box and the effort
weight ρ, so each is a dimension of the study. Every (objective, box, ρ) is one part: one
``ieho-jax compare --controllers ...`` run (resumable: rerun the same command to continue
after an interruption) in its own directory ``<out>/<objective>/<box>/rho<ρ>/`` (ρ written
with ``%g``: ``rho0``, ``rho0.0001``, ``rho0.001``, ``rho0.01``):

* ``--objectives`` (default realistic, hardware: the realistic conditions, and the same on a
  sampled-data robot, docs/model.md#hardware_objective; paper and robust can be chosen too);
* ``--boxes`` (default contract, default): ``contract`` passes ``--bounds`` equal to each
  controller's own Gain bounds (the paper's Table 3 box: k1, λ in [0.01, 30], k2 in [0, 1];
  smc c, K in [0.01, 30], φ in [0.001, 1]; pid Kp in [0.01, 100], Ki in [0, 500], Kd in
  [0, 1]), ``default`` passes none (the objective's own default box), ``wide`` passes
  ``--wide-bounds`` (items for listed controllers only);
* ``--rhos`` (default 0, 1e-4, 1e-3, 1e-2): a part whose ρ is its objective's own (1e-3 for
  realistic and hardware) passes no ``--rho`` and runs every algorithm and seed; the other
  ρ (the sweep) run only for ``--rho-objectives`` × ``--rho-boxes`` with ``--rho-algorithms``
  and ``--rho-seeds`` (default: all of them), so that the sweep can be cut to a budget.

Every controller is tuned by every algorithm (default ieho, pso, cmaes) over ``--seeds``
seeds (default 10) on scenario 1 at the paper budget (P = 400, G = 60, T = 63 s); every
winner is evaluated at dt = 1e-3 s on the fixed point and both scenarios and on the fixed
held-out ensemble (noise, random disturbance pulses, model uncertainty). ``--cascade`` adds
``cascade/`` (each controller's gains plus k_x, k_y, realistic objective, default box).

Top-level outputs in ``--out``: ``main_table.md`` (per objective, box, ρ, algorithm and
controller: tuning fitness (the best of noisy evaluations: optimistic), re-evaluated fitness
(the same winner on fresh noise: unbiased), held-out fitness, ISE, ρ·effort, TV/s of the
torques (noisy and noise-free) and peak error, and the runs whose winner ends on a bound
per gain), ``paired_table.md`` (the best controller against each other one, paired over the
same held-out realisations: mean difference with 95 % interval, wins, Wilcoxon p),
``fig_pareto_<objective>_<box>.png`` (the ISE-effort Pareto fronts of every controller found
by NSGA-II on scenario 1 under the objective's conditions and the box, one figure per
(objective, box) except robust; ``--pareto-population-size``, ``--pareto-generations``,
``--pareto-seed``, the bound ``--pareto-max-ise`` (1 m² s); the fronts in
``pareto/<objective>/<box>/<controller>.json``; this replaced the earlier figure of the
winners over ρ) and ``controller_study.json`` with every number. Quantities a part's study
summary does not have (written by an earlier version) show as "–".
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

import numpy as np

from ieho_jax.cli import main as cli_main
from ieho_jax.physics.controllers import get_controller
from ieho_jax.report import figures
from ieho_jax.sim.task import make_task
from ieho_jax.tuning.stats import on_bound_counts
from ieho_jax.util.files import atomic_write_json, atomic_write_text, save_figure

CONTROLLERS = ("stsm", "smc", "pid")
ALGORITHMS = ("ieho", "pso", "cmaes")
OBJECTIVES = ("realistic", "hardware")
BOXES = ("contract", "default")
ALL_BOXES = ("contract", "default", "wide")
RHOS = "0,1e-4,1e-3,1e-2"
WIDE_BOUNDS = "stsm.k1=0.01,100 stsm.k2=0,30 smc.phi=0.001,10 pid.Ki=0,2000"
# (quantity in study_summary.json, column title, with IQR) of the main table
MAIN_COLUMNS = (
    ("tuning/fitness", "tuning fitness (best of noisy)", True),
    ("tuning/reevaluated", "re-evaluated fitness (unbiased)", True),
    ("heldout/fitness", "held-out fitness", True),
    ("heldout/ise", "held-out ISE (m² s)", False),
    ("heldout/effort_term", "held-out ρ·effort", False),
    ("heldout/chattering_per_s", "held-out TV/s noisy (N m/s)", False),
    ("heldout/chattering_noise_free_per_s", "TV/s noise-free (N m/s)", False),
    ("heldout/peak_error", "held-out peak error t≥15 s (m)", False),
)
PAIRED_QUANTITIES = ("heldout/fitness", "heldout/ise", "heldout/effort_term")


# ----------------------------------------------------------------------------------------
# The parts


def contract_bounds(controllers) -> list[str]:
    """``--bounds`` items of every controller's own Gain bounds, in its tuned order."""
    return [f"{c}.{g.name}={float(g.lower)!r},{float(g.upper)!r}" for c in controllers
            for g in get_controller(c).gains]


def wide_bounds(text: str, controllers) -> list[str]:
    """The ``--wide-bounds`` items that concern a listed controller (unqualified: all)."""
    items = text.split()
    return [i for i in items if "." not in i.partition("=")[0]
            or i.partition("=")[0].split(".")[0] in controllers]


def box_flags(box: str, args) -> list[str]:
    if box == "contract":
        items = contract_bounds(args.controllers)
    elif box == "wide":
        items = wide_bounds(args.wide_bounds, args.controllers)
    else:
        items = []
    return [a for item in items for a in ("--bounds", item)]


def default_rho(objective: str) -> float:
    return float(make_task(objective=objective).rho)


def rho_name(rho: float) -> str:
    return f"rho{rho:g}"


def plan_parts(args) -> list[dict]:
    """Every (objective, box, ρ) part: its directory, algorithms, seeds and extra flags."""
    parts = []
    for objective in args.objectives:
        own = default_rho(objective)
        for box in args.objective_boxes.get(objective, args.boxes):
            for rho in args.rhos:
                sweep = not math.isclose(rho, own, rel_tol=1e-12, abs_tol=0.0)
                if sweep and (objective not in args.rho_objectives
                              or box not in args.rho_boxes):
                    continue
                extra = box_flags(box, args)
                if sweep:
                    extra += ["--rho", repr(rho)]
                parts.append({
                    "key": f"{objective}/{box}/{rho_name(rho)}", "objective": objective,
                    "box": box, "rho": rho, "sweep": sweep,
                    "dir": os.path.join(args.out, objective, box, rho_name(rho)),
                    "algorithms": (args.rho_algorithms if sweep else
                                   args.objective_algorithms.get(objective, args.algorithms)),
                    "seeds": args.rho_seeds if sweep else args.seeds, "extra": extra,
                })
    return parts


def part_argv(out: str, objective: str, args, *, algorithms, seeds: int,
              extra: list[str]) -> list[str]:
    argv = ["compare", "--controllers", ",".join(args.controllers), "--algorithms",
            ",".join(algorithms), "--objective", objective, "--seeds", str(seeds),
            "--population-size", str(args.population_size), "--num-generations",
            str(args.num_generations), "--T", f"{args.T:g}", "--out", out, *extra]
    if objective == "robust":
        argv += ["--ensemble", str(args.ensemble)]
    return argv


def run_part(argv: list[str], out: str) -> dict:
    """One ``compare --controllers`` run into ``out``; returns its study_summary.json."""
    print("+ ieho-jax " + " ".join(argv), file=sys.stderr, flush=True)
    t0 = time.perf_counter()
    rc = cli_main(argv)
    if rc:
        raise SystemExit(f"ieho-jax compare failed ({rc}) for {out}")
    with open(os.path.join(out, "study_summary.json"), encoding="utf-8") as f:
        summary = json.load(f)
    summary["wall_time_s"] = time.perf_counter() - t0
    return summary


def _records(part_dir: str, controller: str, algorithm: str) -> list[dict]:
    path = os.path.join(part_dir, controller, "records", f"{algorithm}.json")
    if not os.path.exists(path):
        return []
    with open(path, encoding="utf-8") as f:
        return json.load(f)


def bound_counts(part_dir: str, summary: dict, controllers, algorithms) -> dict:
    """{algorithm: {controller: {name: {lower, upper, runs}}}}: the summary's
    ``on_bound_counts`` where it has them, else counted from the records (their
    ``on_bound``, or their best_gains against the part's box)."""
    given = summary.get("on_bound_counts") or {}
    with open(os.path.join(part_dir, "config.json"), encoding="utf-8") as f:
        config = json.load(f)
    out: dict = {}
    for a in algorithms:
        for c in controllers:
            records = _records(part_dir, c, a)
            cell = (given.get(a) or {}).get(c)
            if cell is not None:
                cell = {n: {**v, "runs": v.get("runs", len(records))} for n, v in cell.items()}
            elif records:
                task = config["compare"][c]["task"]
                box = {n: tuple(b) for n, b in task["bounds"].items()}
                cell = on_bound_counts(records, task["tuned"], box)
            if cell is not None:
                out.setdefault(a, {})[c] = cell
    return out


# ----------------------------------------------------------------------------------------
# Tables


def _number(v, digits: int = 4) -> str:
    if v is None or not math.isfinite(float(v)):
        return "–"
    return f"{v:.{digits}g}"


def _cell(summary, algorithm, controller, quantity, iqr: bool = False) -> str:
    try:
        c = summary["cells"][algorithm][controller][quantity]
    except (KeyError, TypeError):
        return "–"
    if _number(c.get("median")) == "–":
        return "–"
    if iqr:
        return f"{_number(c['median'])} [{_number(c['q25'])}, {_number(c['q75'])}]"
    return _number(c["median"])


def bound_text(cell) -> str:
    """ "k2 10/10 upper, Kd 6/10 lower" (the gains on a bound), "none" or "–"."""
    if not cell:
        return "–"
    parts = []
    for name, v in cell.items():
        for side in ("lower", "upper"):
            if v.get(side):
                parts.append(f"{name} {v[side]}/{v['runs']} {side}")
    return ", ".join(parts) if parts else "none"


def main_table(results: dict, args) -> str:
    lines = [
        "# Controller study: median [IQR] over seeds", "",
        f"Controllers {', '.join(args.controllers)} tuned on scenario 1; P = "
        f"{args.population_size}, G = {args.num_generations}, T = {args.T:g} s; metrics at dt "
        "= 1e-3 s. Tuning fitness: the best of the noisy evaluations the optimiser saw "
        "(optimistic on a noisy objective); re-evaluated: the same winner's tuning fitness on "
        "fresh noise keys (unbiased). Held-out: the fixed held-out realisations of noise, "
        "disturbance pulses and model uncertainty, mean over them; ρ·effort with the part's "
        "ρ; TV/s: total variation of both wheel torques per second, with the noise and on a "
        "noise-free rerun. On a bound: runs whose winner lies within 0.1 % of the box width "
        "of that bound (the box, not the objective, set that gain). Boxes: contract = each "
        "controller's own Gain bounds (the paper's Table 3 box), default = the objective's "
        "default box, wide = " + (args.wide_bounds if "wide" in args.boxes else "not run")
        + ". \"–\": not in that part's summary.", ""]
    header = ["objective", "box", "ρ", "algorithm", "controller", "seeds"]
    header += [t for _, t, _ in MAIN_COLUMNS] + ["on a bound"]
    lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for part in results.values():
        summary = part["summary"]
        for algorithm in summary.get("cells", {}):
            for controller in summary["cells"][algorithm]:
                n = summary["cells"][algorithm][controller].get("tuning/fitness", {}).get("n")
                row = [part["objective"], part["box"], f"{part['rho']:g}", algorithm,
                       controller, str(n) if n is not None else "–"]
                row += [_cell(summary, algorithm, controller, q, iqr)
                        for q, _, iqr in MAIN_COLUMNS]
                row.append(bound_text(part["on_bound_counts"].get(algorithm, {})
                                      .get(controller)))
                lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def best_controller(summary: dict, algorithm: str):
    cells = summary["cells"][algorithm]
    ranked = sorted(cells, key=lambda c: cells[c]["heldout/fitness"]["median"])
    return ranked[0] if ranked else None


def paired_rows(summary: dict, algorithm: str, best: str) -> list[dict]:
    """The summary's paired comparisons of ``best`` against each other controller at this
    algorithm, oriented best − other (negative: best lower, i.e. better)."""
    rows = []
    for t in summary.get("paired") or []:
        if t.get("algorithm") != algorithm or best not in (t.get("a"), t.get("b")):
            continue
        if t["a"] == best:
            rows.append(dict(t))
            continue
        lo, hi = t["ci95"]
        rows.append({**t, "a": best, "b": t["a"], "mean_difference": -t["mean_difference"],
                     "ci95": [-hi, -lo], "wins_a": t["wins_b"], "wins_b": t["wins_a"]})
    order = {q: i for i, q in enumerate(PAIRED_QUANTITIES)}
    return sorted(rows, key=lambda r: (r["b"], order.get(r["quantity"], 99)))


def paired_table(results: dict) -> str:
    lines = [
        "# Controller study: the best controller against each other one, paired", "",
        "Per part and algorithm, the controller with the lowest median held-out fitness "
        "against each other controller over the same held-out realisations (each "
        "controller's value per realisation: the mean over its seeds' winners): mean "
        "difference best − other with its 95 % interval (negative: the best is lower, i.e. "
        "better), wins (realisations where the best is lower) and the two-sided Wilcoxon "
        "signed-rank p (scipy.stats.wilcoxon). Unlike a rank-sum over optimiser seeds (a "
        "reproducibility check), this compares the controllers on the same conditions. "
        "\"–\": the part's summary has no paired comparisons (written by an earlier "
        "version).", "",
        "| objective | box | ρ | algorithm | best | other | quantity | mean difference "
        "[95 % CI] | wins | p (Wilcoxon) |",
        "|---|---|---|---|---|---|---|---|---|---|"]
    for part in results.values():
        summary = part["summary"]
        for algorithm in summary.get("cells", {}):
            best = best_controller(summary, algorithm)
            if best is None:
                continue
            head = f"| {part['objective']} | {part['box']} | {part['rho']:g} | {algorithm} | "
            rows = paired_rows(summary, algorithm, best)
            if not rows:
                others = [c for c in summary["cells"][algorithm] if c != best]
                lines += [head + f"{best} | {c} | – | – | – | – |" for c in others]
                continue
            for r in rows:
                lo, hi = r["ci95"]
                lines.append(
                    head + f"{best} | {r['b']} | {r['quantity']} | "
                    f"{_number(r['mean_difference'], 3)} [{_number(lo, 3)}, {_number(hi, 3)}]"
                    f" | {r['wins_a']}/{r['n']} | {_number(r['p_value'], 3)} |")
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


def box_bounds(box: str, controller: str, args) -> dict | None:
    """The ``bounds`` of ``tune`` for one controller in a box (None: the objective's default
    box), the same boxes as the parts' ``--bounds`` flags."""
    if box == "contract":
        return {g.name: (float(g.lower), float(g.upper)) for g in get_controller(controller).gains}
    if box == "wide":
        out = {}
        for item in wide_bounds(args.wide_bounds, [controller]):
            name, _, pair = item.partition("=")
            owner, _, gain = name.rpartition(".")
            if owner in ("", controller):
                lo, hi = (float(v) for v in pair.split(","))
                out[gain] = (lo, hi)
        return out or None
    return None


PARETO_OBJECTIVES = ("ise", "effort")
#: The tuning objectives whose fronts are drawn (single-rollout ones; not robust).
PARETO_TASK_OBJECTIVES = ("paper", "realistic", "hardware")


def pareto(out: str, objective: str, box: str, args) -> dict:
    """The ISE-effort Pareto fronts of every controller by NSGA-II on scenario 1
    (``tune("nsga2", objectives=("ise", "effort"))``, docs/model.md#nsga2), in one figure;
    each front's hypervolume with one reference point shared by the controllers (1.1 x the
    nadir of their union) and with its own (1.1 x its own nadir)."""
    from ieho_jax.tuning.tune import tune

    results = {}
    for controller in args.controllers:
        print(f"+ nsga2 {controller} {objective}/{box}: P = {args.pareto_population_size}, "
              f"G = {args.pareto_generations}", file=sys.stderr, flush=True)
        results[controller] = tune(
            "nsga2", objectives=PARETO_OBJECTIVES, controller=controller, objective=objective,
            scenario="scenario1", bounds=box_bounds(box, controller, args), T=args.T,
            population_size=args.pareto_population_size,
            num_generations=args.pareto_generations, seed=args.pareto_seed,
            constraints={"ise": args.pareto_max_ise} if args.pareto_max_ise else None)
    fronts = {c: r.front() for c, r in results.items() if r.size}
    union = np.concatenate(list(fronts.values())) if fronts else np.zeros((0, 2))
    ref = (np.max(union, axis=0) * 1.1).tolist() if len(union) else None
    shared = {c: (r.hypervolume_at(ref) if ref is not None and r.size else 0.0)
              for c, r in results.items()}
    fig = figures.front_figure(
        fronts, PARETO_OBJECTIVES,
        f"{objective}, {box} box: NSGA-II ISE-effort fronts on scenario 1\n(P = "
        f"{args.pareto_population_size}, G = {args.pareto_generations}, seed "
        f"{args.pareto_seed}; ISE <= {args.pareto_max_ise:g}; HV: one reference point, "
        "1.1 x the nadir of all fronts)",
        shared)
    save_figure(fig, os.path.join(out, f"fig_pareto_{objective}_{box}.png"))
    folder = os.path.join(out, "pareto", objective, box)
    os.makedirs(folder, exist_ok=True)
    for c, r in results.items():
        atomic_write_json(os.path.join(folder, f"{c}.json"), r.to_dict())
    return {"reference_point": ref, "objectives": list(PARETO_OBJECTIVES),
            **{c: {"ise": r.front()[:, 0].tolist(), "effort": r.front()[:, 1].tolist(),
                   "values": [list(v) for v in r.values], "tuned": list(r.tuned),
                   "hypervolume": shared[c], "own_hypervolume": r.hypervolume,
                   "own_reference_point": r.reference_point,
                   "wall_time_s": r.wall_time_s} for c, r in results.items()}}


# ----------------------------------------------------------------------------------------
# Command line


def _list(text: str | None, default):
    if text is None:
        return list(default)
    return [s for s in text.split(",") if s]


def _per_objective(p, args, name: str, spelling: str) -> dict:
    """{objective: [names]} of a repeatable ``--objective-...`` flag OBJ=NAME,NAME."""
    given = {}
    for item in getattr(args, name):
        objective, sep, names = item.partition("=")
        if not sep or objective not in args.objectives or not _list(names, ()):
            p.error(f"--{name.replace('_', '-')} takes OBJ={spelling} with OBJ among "
                    f"--objectives ({', '.join(args.objectives)}), got {item!r}")
        given[objective] = _list(names, ())
    return given


def parse(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", default="benchmarks/out/controller_study")
    p.add_argument("--controllers", default=",".join(CONTROLLERS))
    p.add_argument("--algorithms", default=",".join(ALGORITHMS))
    p.add_argument("--objectives", default=",".join(OBJECTIVES),
                   help="comma-separated objectives (default realistic,hardware; paper and "
                   "robust can be chosen)")
    p.add_argument("--boxes", default=",".join(BOXES),
                   help="comma-separated boxes: contract (each controller's Gain bounds, "
                   "passed as --bounds), default (the objective's), wide (--wide-bounds); "
                   "default contract,default")
    p.add_argument("--wide-bounds", default=WIDE_BOUNDS,
                   help=f"the wide box: --bounds items separated by spaces (default "
                   f"{WIDE_BOUNDS!r})")
    p.add_argument("--rhos", default=RHOS, help=f"effort weights (default {RHOS})")
    p.add_argument("--rho-objectives", default=None,
                   help="objectives of the ρ sweep (ρ other than the objective's own; "
                   "default: --objectives)")
    p.add_argument("--rho-boxes", default=None, help="boxes of the ρ sweep (default: --boxes)")
    p.add_argument("--rho-algorithms", default=None,
                   help="algorithms of the ρ sweep (default: --algorithms)")
    p.add_argument("--rho-seeds", type=int, default=None,
                   help="seeds of the ρ sweep (default: --seeds)")
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--population-size", type=int, default=400)
    p.add_argument("--num-generations", type=int, default=60)
    p.add_argument("--ensemble", type=int, default=8, help="robust: realisations per generation")
    p.add_argument("--T", type=float, default=63.0)
    p.add_argument("--pareto-algorithms", default=None, help=argparse.SUPPRESS)  # earlier
    p.add_argument("--pareto-population-size", type=int, default=100,
                   help="NSGA-II population of the ISE-effort fronts (default 100)")
    p.add_argument("--pareto-generations", type=int, default=100,
                   help="NSGA-II generations of the ISE-effort fronts (default 100)")
    p.add_argument("--pareto-seed", type=int, default=0, help="NSGA-II seed (default 0)")
    p.add_argument("--pareto-max-ise", type=float, default=1.0,
                   help="the fronts' hard bound ISE <= this (m² s; default 1, twice the "
                   "winners' ISE: it leaves out the trivial end where gains near zero track "
                   "nothing at no effort; 0: no bound)")
    p.add_argument("--cascade", action="store_true",
                   help="also tune each controller's gains plus k_x, k_y (realistic, default "
                   "box) into <out>/cascade")
    p.add_argument("--cascade-algorithms", default=None,
                   help="algorithms of the cascade (default: --algorithms)")
    p.add_argument("--no-cascade", action="store_true", help=argparse.SUPPRESS)  # the default
    p.add_argument("--no-pareto", action="store_true",
                   help="write no ISE-effort fronts (NSGA-II) or figures")
    p.add_argument("--objective-algorithms", action="append", default=[], metavar="OBJ=ALGS",
                   help="the algorithms of one objective's own-ρ parts (repeatable), e.g. "
                   "hardware=ieho,cmaes to fit a budget (default: --algorithms)")
    p.add_argument("--objective-boxes", action="append", default=[], metavar="OBJ=BOXES",
                   help="the boxes of one objective (repeatable), e.g. hardware=contract,default "
                   "(default: --boxes)")
    p.add_argument("--tiny", action="store_true",
                   help="smoke run: P = 8, G = 2, 2 seeds, T = 3 s, ieho and pso, ρ 1e-3 and "
                   "1e-2; NSGA-II fronts P = 8, G = 3")
    args = p.parse_args(argv)
    if args.tiny:
        args.population_size, args.num_generations, args.seeds, args.T = 8, 2, 2, 3.0
        args.ensemble = 2
        args.pareto_population_size, args.pareto_generations = 8, 3
        if args.algorithms == ",".join(ALGORITHMS):
            args.algorithms = "ieho,pso"
        if args.rhos == RHOS:
            args.rhos = "1e-3,1e-2"
    for name in ("controllers", "algorithms", "objectives", "boxes"):
        setattr(args, name, _list(getattr(args, name), ()))
    args.objective_algorithms = _per_objective(p, args, "objective_algorithms", "ALG,ALG")
    args.objective_boxes = _per_objective(p, args, "objective_boxes", "BOX,BOX")
    args.rho_objectives = _list(args.rho_objectives, args.objectives)
    args.rho_boxes = _list(args.rho_boxes, args.boxes)
    args.rho_algorithms = _list(args.rho_algorithms, args.algorithms)
    args.cascade_algorithms = _list(args.cascade_algorithms, args.algorithms)
    args.pareto_algorithms = _list(args.pareto_algorithms, args.algorithms[:1])
    if args.rho_seeds is None:
        args.rho_seeds = args.seeds
    args.rhos = [float(r) for r in args.rhos.split(",") if r]
    bad = sorted(set(args.boxes).union(*args.objective_boxes.values()) - set(ALL_BOXES))
    if bad:
        p.error(f"unknown box(es) {', '.join(bad)}; choose from {', '.join(ALL_BOXES)}")
    return args


def main(argv=None) -> int:
    args = parse(argv)
    t0 = time.perf_counter()
    os.makedirs(args.out, exist_ok=True)
    results = {}
    for part in plan_parts(args):
        argv_part = part_argv(part["dir"], part["objective"], args,
                              algorithms=part["algorithms"], seeds=part["seeds"],
                              extra=part["extra"])
        summary = run_part(argv_part, part["dir"])
        wall = summary.pop("wall_time_s")
        results[part["key"]] = {
            **{k: part[k] for k in ("objective", "box", "rho", "sweep", "dir", "algorithms",
                                    "seeds")},
            "argv": argv_part, "wall_time_s": wall, "summary": summary,
            "on_bound_counts": bound_counts(part["dir"], summary, args.controllers,
                                            part["algorithms"]),
        }
    result = {"args": vars(args), "parts": results}
    atomic_write_text(os.path.join(args.out, "main_table.md"), main_table(results, args))
    atomic_write_text(os.path.join(args.out, "paired_table.md"), paired_table(results))
    if args.cascade:
        directory = os.path.join(args.out, "cascade")
        cascade = run_part(part_argv(directory, "realistic", args,
                                     algorithms=args.cascade_algorithms, seeds=args.seeds,
                                     extra=["--tune", "k_x,k_y"]), directory)
        result["cascade"] = {"wall_time_s": cascade.pop("wall_time_s"), "summary": cascade}
        own = results.get(f"realistic/default/{rho_name(default_rho('realistic'))}")
        if own is not None:
            atomic_write_text(os.path.join(args.out, "cascade_table.md"),
                              cascade_table(own["summary"], cascade))
    if not args.no_pareto:
        result["pareto"] = {}
        for objective in args.objectives:
            if objective not in PARETO_TASK_OBJECTIVES:  # NSGA-II reads one rollout's metrics
                continue
            for box in args.objective_boxes.get(objective, args.boxes):
                result["pareto"][f"{objective}/{box}"] = pareto(args.out, objective, box, args)
    result["total_wall_time_s"] = time.perf_counter() - t0
    atomic_write_json(os.path.join(args.out, "controller_study.json"), result)
    for name in ("main_table.md", "paired_table.md"):
        with open(os.path.join(args.out, name), encoding="utf-8") as f:
            print(f.read())
    print(f"controller study finished in {result['total_wall_time_s']:.0f} s -> {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
