"""``ieho-jax tune``: one optimiser run (default: the paper's IEHO run)."""

from __future__ import annotations

import argparse

from ieho_jax.cli.common import (
    CLIError,
    add_budget_flags,
    add_hyperparameter_flags,
    add_task_flags,
    chosen_hyperparameters,
    show_progress,
    task_kwargs,
)


def add(sub) -> None:
    from ieho_jax.optimizers import OPTIMIZERS
    from ieho_jax.optimizers.gradient import CLI_CHOICES
    from ieho_jax.optimizers.restart import RESTART_ALGORITHMS

    p = sub.add_parser(
        "tune",
        help="tune the controller's gains with one optimiser run (default: the paper's IEHO run)",
        description="Tune the tuned parameters (default: the STSM gains k1, λ, k2 in the box "
        "k1, λ ∈ [0.01, 30], k2 ∈ [0, 1]) with one optimiser run, then re-evaluate the best "
        "values at --eval-dt. Defaults are the paper's IEHO run: P = 400, G = 60, scenario1, "
        "ISE_x + ISE_y. Without --tau-max the objective's torque limit applies (realistic: "
        "20 N·m).",
    )
    p.add_argument("--algorithm", default="ieho",
                   choices=list(OPTIMIZERS) + list(RESTART_ALGORITHMS) + list(CLI_CHOICES),
                   help="optimiser (default ieho); ipop-cmaes/bipop-cmaes: restart CMA-ES "
                   "(needs --max-evaluations); adam/sgd/adamw: gradient descent through the "
                   "smooth surrogate (P starts, G steps); ieho+adam: IEHO then Adam refinement")
    p.add_argument("--learning-rate", type=float, default=None,
                   help="gradient algorithms only: optax learning rate in log-gain units (0.05)")
    add_budget_flags(p)
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    add_task_flags(p)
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
    p.add_argument("--objectives", default=None, metavar="NAMES",
                   help="with --algorithm nsga2: two or three metric names, comma-separated "
                   "(e.g. ise,effort; ise = ISE_x + ISE_y); writes pareto.json and pareto.png")
    p.add_argument("--constraint", action="append", default=None, metavar="METRIC=BOUND",
                   help="a hard bound metric <= BOUND (repeatable), e.g. max_torque=20: "
                   "constraint-domination in nsga2, the feasibility rule in the others")
    p.add_argument("--reference-point", default=None, metavar="V,V[,V]",
                   help="the hypervolume's reference point of --objectives (default 1.1 x "
                   "the front's nadir)")
    p.set_defaults(func=run)


def _constraints(items) -> dict | None:
    if not items:
        return None
    out = {}
    for item in items:
        name, sep, bound = item.partition("=")
        try:
            out[name.strip()] = float(bound)
        except ValueError:
            raise CLIError(f"--constraint takes METRIC=BOUND, got {item!r}") from None
        if not sep:
            raise CLIError(f"--constraint takes METRIC=BOUND, got {item!r}")
    return out


def _numbers(text, flag: str):
    if text is None:
        return None
    try:
        return [float(v) for v in text.split(",")]
    except ValueError:
        raise CLIError(f"{flag} takes comma-separated numbers, got {text!r}") from None


def run(args: argparse.Namespace) -> int:
    hyperparams = chosen_hyperparameters(args)
    if args.learning_rate is not None:  # gradient algorithms only
        from ieho_jax.optimizers.gradient import CLI_CHOICES, is_gradient_algorithm

        if not is_gradient_algorithm(args.algorithm):
            raise CLIError(f"--learning-rate applies only to the gradient algorithms "
                           f"({', '.join(CLI_CHOICES)}), not to {args.algorithm}")
        hyperparams["learning_rate"] = args.learning_rate
    from ieho_jax.sim.task import make_task

    options = task_kwargs(args)
    make_task(**options)  # every task flag checked (one line) before the run
    from ieho_jax.report.files import PARETO_OUTPUTS, TUNE_OUTPUTS, write_tune_outputs
    from ieho_jax.util.files import check_out_dir, json_text

    multi = {}
    if args.objectives is not None:
        multi["objectives"] = args.objectives
    if args.reference_point is not None:
        multi["reference_point"] = _numbers(args.reference_point, "--reference-point")
    constraints = _constraints(args.constraint)
    if args.out:  # checked now, created only once the run has a result to write
        check_out_dir(args.out, PARETO_OUTPUTS if multi else TUNE_OUTPUTS)
    from ieho_jax.tuning import simulate_config, tune

    # progress=True: tune() starts the bar after checking its input, so the "compiling ..."
    # status line on stderr appears only once the generation step really compiles.
    result = tune(
        args.algorithm, population_size=args.population_size,
        num_generations=args.num_generations, max_evaluations=args.max_evaluations,
        seed=args.seed, hyperparams=hyperparams,
        progress=True if show_progress(args) else None, checkpoint=args.checkpoint,
        checkpoint_every=args.checkpoint_every, backend=args.backend,
        imports=getattr(args, "imports", None), constraints=constraints, **multi, **options,
    )
    if multi:
        return _pareto_report(args, result)
    out = result.to_dict()
    task_config = result.config["task"]
    if args.out:
        every = max(1, round(0.01 / task_config["eval_dt"]))
        traj = simulate_config(result.config, result.best_gains, result.scenario, every=every)
        out["files"] = write_tune_outputs(args.out, out, traj)
    if args.json:
        print(json_text(out, indent=None))
        return 0
    print_report(result, out.get("files", []))
    return 0


def _pareto_report(args, result) -> int:
    from ieho_jax.report.files import write_pareto_outputs
    from ieho_jax.report.terminal import console, sig
    from ieho_jax.util.files import json_text

    out = result.to_dict()
    if args.out:
        out["files"] = write_pareto_outputs(args.out, out)
    if args.json:
        print(json_text(out, indent=None))
        return 0
    con = console()
    cons = ", ".join(f"{k} <= {v:g}" for k, v in result.constraints.items()) or "none"
    con.print(f"Pareto set of {', '.join(result.objectives)} ({result.controller} controller "
              f"on {result.scenario}, {result.objective} objective options; constraints: "
              f"{cons}): {result.size} points, {result.num_feasible} of "
              f"{result.config['population_size']} final candidates feasible")
    ref = ("none" if result.reference_point is None else
           ", ".join(sig(v) for v in result.reference_point))
    con.print(f"  hypervolume {sig(result.hypervolume)} (reference point {ref}: "
              f"{result.reference_rule})")
    for values, metrics in zip(result.values, result.metrics):
        con.print("  " + ", ".join(f"{n}={sig(v)}" for n, v in zip(result.tuned, values))
                  + "  ->  " + ", ".join(f"{n}={sig(v)}" for n, v in
                                          zip(result.objectives, metrics)))
    con.print(f"wall time {result.wall_time_s:.2f} s (compiling {result.compile_time_s:.2f} s, "
              f"generations {result.run_time_s:.2f} s)")
    for path in out.get("files", []):
        con.print(f"wrote {path}")
    return 0


def print_report(result, files) -> None:
    """What was tuned, how, and what came out: rich tables on stdout."""
    from ieho_jax.report.terminal import (
        console,
        fitness_formula,
        gains_table,
        metrics_table,
        reevaluation_line,
        robust_table,
        sig,
    )

    task = result.config["task"]
    config = result.config
    con = console()
    con.print(f"Tuned {', '.join(result.tuned)} ({result.controller} controller) on "
              f"{result.scenario}, {result.objective} objective: fitness = "
              f"{fitness_formula(task.get('rho'), task.get('objective'))}")
    con.print(f"  {result.algorithm}, P = {config['population_size']}, G = "
              f"{config['num_generations']}, seed {result.seed}, {result.num_devices} device(s), "
              f"{result.backend} backend; "
              f"dt = {task['dt']:g} s, T = {task['T']:g} s")
    con.print()
    re = result.reevaluation
    label = ("tuning fitness (best of noisy evaluations)" if re is not None else "fitness")
    con.print(gains_table(result.tuned, result.best_gains, result.controller,
                          bounds=task.get("bounds"), on_bound=result.on_bound,
                          title=f"best values: {label} {sig(result.best_fitness)} at "
                          f"dt = {task['dt']:g} s"))
    if re is not None:
        con.print(f"  {reevaluation_line(re)} (at dt = {re['dt']:g} s, the unbiased "
                  "fitness)", soft_wrap=True)
    bound_warning = result.bound_warning
    if bound_warning:
        con.print(f"warning: {bound_warning}", soft_wrap=True)
    con.print()
    con.print(metrics_table(result.metrics, title=f"metrics at dt = {task['eval_dt']:g} s",
                            rho=task.get("rho"), horizon=task["T"]))
    if result.constraints:
        c = result.constraints
        bounds = ", ".join(f"{k} <= {v:g}" for k, v in c["bounds"].items())
        state = ("feasible" if c["feasible"] else
                 f"violated, total {sig(c['violation'] or float('inf'))}")
        con.print(f"constraints {bounds} ({c['rule']} rule): {state} at eval_dt",
                  soft_wrap=True)
    warning = result.discretisation_warning
    if warning:
        con.print(f"warning: {warning}", soft_wrap=True)
    rm = result.robust_metrics
    if rm:
        con.print()
        con.print(robust_table(rm, title=f"held-out ensemble of {rm['heldout']} realisations",
                               rho=task.get("rho"), horizon=task["T"]))
    con.print()
    con.print(f"wall time {result.wall_time_s:.2f} s (compiling {result.compile_time_s:.2f} s, "
              f"generations {result.run_time_s:.2f} s)")
    for path in files:
        con.print(f"wrote {path}")
