"""``ieho-jax tune``: one optimiser run (default: the paper's IEHO run)."""

from __future__ import annotations

import argparse
import json

from ieho_jax.cli.common import (
    TUNING_FLAGS,
    add_budget_flags,
    add_hyperparameter_flags,
    add_task_flags,
    chosen_hyperparameters,
    one_line_errors,
    show_progress,
    task_kwargs,
)


def add(sub) -> None:
    from ieho_jax.optimizers import OPTIMIZERS
    from ieho_jax.optimizers.gradient import CLI_CHOICES
    from ieho_jax.sim.task import DEFAULT_DT

    p = one_line_errors(sub.add_parser(
        "tune",
        help="tune the controller's gains with one optimiser run (default: the paper's IEHO run)",
        description="Tune the tuned parameters (default: the STSM gains k1, λ, k2 in the box "
        "k1, λ ∈ [0.01, 30], k2 ∈ [0, 1]) with one optimiser run, then re-evaluate the best "
        "values at --eval-dt. Defaults are the paper's IEHO run: P = 400, G = 60, scenario1, "
        "ISE_x + ISE_y. Without --tau-max the objective's torque limit applies (realistic: "
        "20 N·m).",
    ))
    p.add_argument("--algorithm", default="ieho", choices=list(OPTIMIZERS) + list(CLI_CHOICES),
                   help="optimiser (default ieho); adam/sgd/adamw: gradient descent through the "
                   "smooth surrogate (P starts, G steps); ieho+adam: IEHO then Adam refinement")
    p.add_argument("--learning-rate", type=float, default=None,
                   help="gradient algorithms only: optax learning rate in log-gain units (0.05)")
    add_budget_flags(p)
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    add_task_flags(p, dt_default=DEFAULT_DT, include=TUNING_FLAGS)
    add_hyperparameter_flags(p)
    p.add_argument("--json", action="store_true",
                   help="print the result as one JSON object (no progress bar unless --progress)")
    p.add_argument("--out", metavar="DIR",
                   help="write result.json, convergence.png and trajectory.png to DIR")
    p.add_argument("--progress", action="store_true",
                   help="show the progress bar even with --json or when stderr is not a terminal")
    p.add_argument("--checkpoint", metavar="FILE.npz", default=None,
                   help="save the optimiser state there between chunks; rerun with the same "
                   "file to resume (bitwise equal to an uninterrupted run)")
    p.add_argument("--checkpoint-every", type=int, default=None, metavar="K",
                   help="save every K generations (default: every chunk)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    hyperparams = chosen_hyperparameters(args)
    if args.learning_rate is not None:  # gradient algorithms only
        hyperparams["learning_rate"] = args.learning_rate
    from ieho_jax.sim.task import make_task

    options = task_kwargs(args)
    make_task(**options)  # every task flag checked (one line) before the run
    from ieho_jax.report.files import TUNE_OUTPUTS, write_tune_outputs
    from ieho_jax.util.files import check_out_dir

    if args.out:  # checked now, created only once the run has a result to write
        check_out_dir(args.out, TUNE_OUTPUTS)
    from ieho_jax.tuning import simulate_config, tune
    from ieho_jax.util.progress import ProgressBar

    bar = ProgressBar(f"{args.algorithm} {args.scenario}") if show_progress(args) else None
    try:
        result = tune(
            args.algorithm, population_size=args.population_size,
            num_generations=args.num_generations, seed=args.seed, hyperparams=hyperparams,
            progress=bar, checkpoint=args.checkpoint, checkpoint_every=args.checkpoint_every,
            backend=args.backend, **options,
        )
    finally:
        if bar is not None:
            bar.close()
    out = result.to_dict()
    task_config = result.config["task"]
    if args.out:
        every = max(1, round(0.01 / task_config["eval_dt"]))
        traj = simulate_config(result.config, result.best_gains, result.scenario, every=every)
        out["files"] = write_tune_outputs(args.out, out, traj)
    if args.json:
        print(json.dumps(out))
        return 0
    controller = "" if result.controller == "stsm" else f", {result.controller} controller"
    print(f"{result.algorithm} on {result.scenario} ({result.objective} objective{controller}), "
          f"P = {result.config['population_size']}, G = {result.config['num_generations']}, "
          f"seed {result.seed}, {result.num_devices} device(s)")
    named = " ".join(f"{n}={v:.6g}" for n, v in zip(result.tuned, result.best_gains))
    print(f"  best gains   {named}")
    print(f"  best fitness {result.best_fitness:.6g} (dt = {task_config['dt']:g} s)")
    print(f"  metrics at dt = {task_config['eval_dt']:g} s:")
    for name, value in result.metrics.items():
        print(f"    {name:12s} {value}")
    rm = result.robust_metrics
    if rm:
        print(f"  held-out ensemble ({rm['heldout']} realisations): mean / worst / "
              f"CVaR({rm['cvar_alpha']:g})")
        for name in ("fitness", "effort", "max_torque", "peak_error", "chattering"):
            v = rm[name]
            print(f"    {name:12s} {v['mean']:.6g} / {v['worst']:.6g} / {v['cvar']:.6g}")
    print(f"  wall time {result.wall_time_s:.2f} s (compile {result.compile_time_s:.2f} s, "
          f"generations {result.run_time_s:.2f} s)")
    for path in out.get("files", []):
        print(f"  wrote {path}")
    return 0
