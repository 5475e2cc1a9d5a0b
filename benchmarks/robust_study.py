"""Paper-tuned vs realistic- and robust-tuned STSM gains on the SAME held-out realisations.

    python benchmarks/robust_study.py                 # small CPU budget (< 5 min)
    python benchmarks/robust_study.py --full          # P = 400, G = 60, K = 16, 64 held-out
    python benchmarks/robust_study.py --population-size 80 --num-generations 20 --ensemble 8

Tunes the gains three times with one optimiser (same seed): on the paper objective (eq. 28, no
noise, unlimited torque), the realistic one (docs/model.md#realistic_objective: noise, |τ| <= 20
N·m, 1e-3·effort) and the robust one (the realistic fitness averaged over K noise + disturbance
realisations per generation). Every gain set (plus the paper's Table 4 IEHO gains) is then evaluated
at ``--eval-dt`` on one fixed held-out ensemble (``ieho_jax.sim.ensemble.heldout_key``, never used
for tuning) under realistic conditions: measurement noise, the 20 N·m limit and disturbance pulses
with random amplitudes and onsets. Reports tracking error (ISE_x + ISE_y), effort, chattering (total
variation of both wheel torques), peak torque and the realistic fitness (mean, worst, CVaR) as a
Markdown table, and a PNG figure. Writes ``robust_study.md``, ``robust_study.json`` and
``robust_study.png`` to ``--out``.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

import ieho_jax
from ieho_jax.sim import ensemble as ens
from ieho_jax.sim.api import evaluate_ensemble

PAPER_IEHO = (23.740, 16.843, 4.889e-4)  # Table 4
REALISTIC = dict(noise=(0.01, 0.02), tau_max=20.0, rho=1e-3)
OBJECTIVES = ("paper", "realistic", "robust")


def run_study(algorithm="ieho", population_size=40, num_generations=15, ensemble=4,
              heldout=16, seed=0, T=63.0, eval_dt=1e-3, risk="mean", progress=False) -> dict:
    """Tune on each objective, evaluate every gain set on the held-out ensemble."""
    t0 = time.perf_counter()
    tuned = {}
    for obj in OBJECTIVES:
        extra = dict(ensemble=ensemble, risk=risk, heldout=heldout) if obj == "robust" else {}
        r = ieho_jax.tune(algorithm, objective=obj, population_size=population_size,
                          num_generations=num_generations, seed=seed, T=T, eval_dt=eval_dt,
                          progress=progress, **extra)
        tuned[obj] = r
    gains = {f"{o}-tuned": list(r.best_gains) for o, r in tuned.items()}
    gains["paper Table 4 IEHO"] = list(PAPER_IEHO)
    labels = list(gains)
    per = evaluate_ensemble(np.asarray([gains[k] for k in labels]), "scenario1", eval_dt,
                            num_realisations=heldout, T=T, **REALISTIC)
    per["ise"] = per["ise_x"] + per["ise_y"]
    rows = {}
    for j, label in enumerate(labels):
        col = {k: v[:, j] for k, v in per.items()}
        rows[label] = {
            "gains": gains[label],
            "ise_mean": float(np.mean(col["ise"])),
            "ise_worst": float(np.max(col["ise"])),
            "effort_mean": float(np.mean(col["effort"])),
            "chattering_mean": float(np.mean(col["chattering"])),
            "peak_torque_worst": float(np.max(col["max_torque"])),
            "peak_error_worst": float(np.max(col["peak_error"])),
            "fitness_mean": float(np.mean(col["fitness"])),
            "fitness_worst": float(np.max(col["fitness"])),
            "fitness_cvar": float(np.asarray(ens.cvar(col["fitness"], ens.DEFAULT_CVAR_ALPHA))),
            "diverged": int(np.sum(col["diverged"])),
            "per_realisation": {k: col[k].tolist() for k in ("ise", "chattering", "fitness",
                                                             "max_torque")},
        }
    return {
        "config": dict(algorithm=algorithm, population_size=population_size,
                       num_generations=num_generations, ensemble=ensemble, heldout=heldout,
                       seed=seed, T=T, eval_dt=eval_dt, risk=risk, **REALISTIC,
                       ranges=ens.ranges_dict(ens.check_ranges(None)),
                       heldout_key=f"fold_in(key({ens.HELDOUT_SEED}), {ens.HELDOUT_TAG})"),
        "tuning": {o: {"best_gains": list(r.best_gains), "best_fitness": r.best_fitness,
                       "wall_time_s": r.wall_time_s} for o, r in tuned.items()},
        "rows": rows,
        "wall_time_s": time.perf_counter() - t0,
    }


def format_table(study: dict) -> str:
    c = study["config"]
    lines = [
        f"Held-out ensemble: {c['heldout']} realisations (noise {c['noise'][0]:g} m/s, "
        f"{c['noise'][1]:g} rad/s; |tau| <= {c['tau_max']:g} N m; pulse amplitudes and onsets "
        f"from {c['ranges']}), dt = {c['eval_dt']:g} s, T = {c['T']:g} s. Tuned with "
        f"{c['algorithm']}, P = {c['population_size']}, G = {c['num_generations']}, seed "
        f"{c['seed']}; robust: K = {c['ensemble']}, {c['risk']}.",
        "",
        "| gains | k1 | lam | k2 | ISE mean | ISE worst | effort mean | chattering mean (N m) "
        "| peak torque max (N m) | fitness mean | fitness CVaR0.2 | fitness worst | diverged |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for label, r in study["rows"].items():
        k1, lam, k2 = r["gains"]
        lines.append(
            f"| {label} | {k1:.3f} | {lam:.3f} | {k2:.4f} | {r['ise_mean']:.4f} | "
            f"{r['ise_worst']:.4f} | {r['effort_mean']:.1f} | {r['chattering_mean']:.0f} | "
            f"{r['peak_torque_worst']:.2f} | {r['fitness_mean']:.4f} | {r['fitness_cvar']:.4f} | "
            f"{r['fitness_worst']:.4f} | {r['diverged']} |"
        )
    return "\n".join(lines)


def plot_study(study: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = study["rows"]
    labels = list(rows)
    short = [lab.replace("-tuned", "").replace("paper Table 4 IEHO", "Table 4") for lab in labels]
    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    panels = (("ise", "ISE_x + ISE_y (m² s)"), ("chattering", "chattering: TV of τ (N m)"),
              ("fitness", "realistic fitness"))
    for ax, (key, title) in zip(axes, panels):
        data = [rows[lab]["per_realisation"][key] for lab in labels]
        ax.boxplot(data)
        ax.set_xticks(range(1, len(labels) + 1), short)
        ax.set_title(title)
        if key == "chattering":
            ax.set_yscale("log")
    c = study["config"]
    fig.suptitle(f"Held-out ensemble of {c['heldout']} noise + disturbance realisations "
                 f"(same for every gain set)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algorithm", default="ieho")
    parser.add_argument("--population-size", type=int, default=40)
    parser.add_argument("--num-generations", type=int, default=15)
    parser.add_argument("--ensemble", type=int, default=4, help="K of the robust objective")
    parser.add_argument("--heldout", type=int, default=16, help="held-out realisations")
    parser.add_argument("--risk", default="mean", choices=ens.RISKS)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--T", type=float, default=63.0)
    parser.add_argument("--eval-dt", type=float, default=1e-3)
    parser.add_argument("--full", action="store_true",
                        help="scale up: P = 400, G = 60, K = 16, 64 held-out realisations")
    parser.add_argument("--out", default="results/robust_study")
    args = parser.parse_args(argv)
    if args.full:
        args.population_size, args.num_generations = 400, 60
        args.ensemble, args.heldout = 16, 64
    ens.check_ensemble(args.ensemble)
    ens.check_ensemble(args.heldout, "heldout")
    study = run_study(args.algorithm, args.population_size, args.num_generations, args.ensemble,
                      args.heldout, args.seed, args.T, args.eval_dt, args.risk)
    os.makedirs(args.out, exist_ok=True)
    table = format_table(study)
    with open(os.path.join(args.out, "robust_study.md"), "w") as f:
        f.write(table + "\n")
    with open(os.path.join(args.out, "robust_study.json"), "w") as f:
        json.dump(study, f)
    plot_study(study, os.path.join(args.out, "robust_study.png"))
    print(table)
    print(f"\nwall time {study['wall_time_s']:.0f} s; "
          f"wrote {args.out}/robust_study.{{md,json,png}}")


if __name__ == "__main__":
    main()
