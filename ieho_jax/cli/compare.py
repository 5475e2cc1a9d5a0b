"""``ieho-jax compare``: every algorithm over several seeds; Tables 4-5 and Figs. 4-7."""

from __future__ import annotations

import argparse
import sys

from ieho_jax.cli.common import (
    CLIError,
    add_budget_flags,
    add_task_flags,
    clan_hyperparams,
    names,
    show_progress,
    task_flags,
    task_kwargs,
)


def add(sub) -> None:
    p = sub.add_parser(
        "compare",
        help="tune with every algorithm over several seeds; write Tables 4-5 and Figs. 4-7",
        description="Tune on --tuning-scenario (default scenario1) with every algorithm over "
        "--seeds seeds (one compiled, seed-batched call "
        "per algorithm), evaluate every winner on the fixed point and the scenarios at "
        "--eval-dt, and write to --out: table4/table5/ranksum (.md, .csv) beside the paper's "
        "numbers, fig4-fig7 PNGs, records. Rerun with the same --out to resume.",
    )
    p.add_argument("--out", metavar="DIR", required=True, help="output directory")
    p.add_argument("--seeds", type=int, default=5, help="number of seeds 0..N-1 (default 5)")
    p.add_argument("--algorithms", type=names, default=["ieho", "eho", "pso", "gwo"],
                   help="comma-separated algorithms (default ieho,eho,pso,gwo)")
    p.add_argument("--scenarios", type=names, action="extend", default=None,
                   help="comma-separated evaluation scenarios besides the fixed point "
                   "(default scenario1,scenario2; repeatable); not the scenario tuned on: "
                   "that is --tuning-scenario")
    add_budget_flags(p)
    p.add_argument("--num-clans", type=int, default=None,
                   help="clans of IEHO and EHO (default: the optimiser's choice; Table 3: 50); "
                   "must divide P into clans of >= 2")
    # --tuning-scenario: the scenario of the tuning objective (--scenarios are evaluated).
    add_task_flags(p, rename={"scenario": "--tuning-scenario"},
                   notes={"scenario": "the scenario tuned on (--scenarios are only "
                          "evaluated)"})
    p.add_argument("--controllers", type=names, default=None, metavar="NAMES",
                   help="controller study: tune every listed controller (e.g. stsm,smc,pid) "
                   "with every algorithm, evaluate every winner (scenarios, chattering, the "
                   "held-out robust ensemble with model uncertainty) and write the study's "
                   "tables and figures; --tune then names only kinematic constants added to "
                   "each controller's gains (the cascade, e.g. --tune k_x,k_y), --bounds "
                   "takes controller-qualified names (--bounds stsm.k2=0,30; an unqualified "
                   "name applies to every listed controller that tunes it), and --heldout "
                   "sets the size of that held-out ensemble for any objective")
    p.add_argument("--json", action="store_true", help="print a one-object JSON summary")
    p.add_argument("--progress", action="store_true",
                   help="show progress bars even with --json or when stderr is not a terminal")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import time

    from ieho_jax.report.files import (
        RECORDS_DIR,
        compare_outputs,
        open_compare_dir,
        save_records,
        write_compare_figures,
    )
    from ieho_jax.report.tables import write_compare_tables
    from ieho_jax.tuning import prepare_compare, run_compare, simulate_config, summarize
    from ieho_jax.tuning.compat import upgrade_compare_config
    from ieho_jax.util.files import atomic_write_json, check_out_dir, json_text, locked_dir

    t0 = time.perf_counter()
    if args.seeds < 1:
        raise CLIError(f"--seeds must be >= 1, got {args.seeds}")
    algorithms = [a.lower() for a in args.algorithms]
    hyperparams = clan_hyperparams(algorithms, args.num_clans)
    options = task_kwargs(args)
    tuning_scenario = options.pop("scenario", None)
    options["backend"] = args.backend
    log = sys.stderr if args.json else sys.stdout
    if args.scenarios is not None and tuning_scenario is None:
        default = next(f.default for f in task_flags() if f.name == "scenario")
        print(f"tuning on {default} (the default --tuning-scenario); --scenarios "
              f"{','.join(args.scenarios)} are only evaluated", file=log)
        tuning_scenario = default
    if args.controllers is not None:
        if "controller" in options:
            raise CLIError("give either --controller or --controllers, not both")
        if args.max_evaluations is not None:
            raise CLIError("--max-evaluations is not supported with --controllers")
        return run_study_cli(args, algorithms, hyperparams, tuning_scenario, options, t0)
    setup = prepare_compare(
        algorithms, args.scenarios, args.seeds, tuning_scenario=tuning_scenario,
        population_size=args.population_size, num_generations=args.num_generations,
        max_evaluations=args.max_evaluations, hyperparams=hyperparams,
        imports=getattr(args, "imports", None), **options,
    )
    config = setup.config
    check_out_dir(args.out, compare_outputs(config))  # before the directory is made
    with locked_dir(args.out, on_wait=lambda: print(
            f"waiting for another run writing {args.out} (it holds the directory's lock)",
            file=log, flush=True)):
        done = open_compare_dir(args.out, config, upgrade=upgrade_compare_config)
        resumed = sorted({r["algorithm"] for r in done}, key=algorithms.index)
        for a in resumed:
            seeds = sorted(r["seed"] for r in done if r["algorithm"] == a)
            print(f"resumed {a}: seeds {seeds} from {RECORDS_DIR}/{a}.json", file=log)
        ran = []

        def on_batch(algorithm, records):
            path = save_records(args.out, algorithm, records)
            ran.append(algorithm)
            run_s = records[0]["batch_run_time_s"]
            compile_s = records[0]["batch_compile_time_s"]
            print(f"ran {algorithm}: seeds {[r['seed'] for r in records]} in {run_s:.2f} s "
                  f"(+ {compile_s:.2f} s compiling) -> {path}", file=log, flush=True)

        records = run_compare(setup, done=done, progress=True if show_progress(args) else None,
                              on_batch=on_batch)
        task = setup.task  # its box: on-bound counts of records written without "on_bound"
        summary = summarize(records, algorithms, setup.eval_scenarios,
                            bounds=dict(zip(task.tuned, zip(*task.bounds))))
        files = write_compare_tables(args.out, summary, config)
        gains = []
        for a in algorithms:
            seed = summary["representative"][a]
            gains.append(next(r["best_gains"] for r in records
                              if r["algorithm"] == a and r["seed"] == seed))
        every = max(1, round(0.01 / setup.task.eval_dt))
        trajectories = {sc: simulate_config(config, gains, sc, every=every)
                        for sc in setup.eval_scenarios}
        files += write_compare_figures(args.out, records, summary, config, trajectories)
        all_path = f"{args.out.rstrip('/')}/records.json"
        atomic_write_json(all_path, records)
        files.append(all_path)
        wall = time.perf_counter() - t0
        if args.json:
            print(json_text({"out": args.out, "ran": ran, "resumed": resumed, "files": files,
                              "representative": summary["representative"],
                              "ranksum": summary["ranksum"], "wall_time_s": wall}, indent=None))
            return 0
        from ieho_jax.report.terminal import console, gains_table, ranksum_terminal, sig

        con = console()
        tuned, controller = setup.task.tuned, setup.task.controller.name
        for a, values in zip(algorithms, gains):
            seed = summary["representative"][a]
            fitness = next(r["best_fitness"] for r in records
                           if r["algorithm"] == a and r["seed"] == seed)
            con.print()
            con.print(gains_table(tuned, values, controller,
                                  title=f"{a}: winner of the median seed {seed} of {args.seeds}, "
                                  f"fitness {sig(fitness)}"))
        if summary["ranksum"]:
            con.print()
            con.print(ranksum_terminal(summary["ranksum"], title="rank-sum tests (two-sided "
                                       f"Mann-Whitney U over {args.seeds} seeds)"))
        con.print()
        for path in files:
            con.print(f"wrote {path}")
        con.print(f"compare finished in {wall:.1f} s")
        return 0


def run_study_cli(args, algorithms, hyperparams, tuning_scenario, options, t0) -> int:
    """``compare --controllers``: one comparison per controller, then the study's outputs."""
    import time

    import numpy as np

    from ieho_jax.report.study import (
        open_study_dir,
        save_study_records,
        study_outputs,
        write_study_figures,
        write_study_tables,
    )
    from ieho_jax.sim.api import simulate
    from ieho_jax.tuning import engine
    from ieho_jax.tuning.study import prepare_study, run_study, summarize_study
    from ieho_jax.util.files import atomic_write_json, check_out_dir, json_text, locked_dir

    # --heldout: the study's held-out ensemble, for any objective (for the robust one also
    # its own held-out setting: prepare_study passes it on)
    setup = prepare_study(
        [c.lower() for c in args.controllers], algorithms, args.scenarios, args.seeds,
        tuning_scenario=tuning_scenario, population_size=args.population_size,
        num_generations=args.num_generations, hyperparams=hyperparams,
        tuned=options.pop("tuned", None), bounds=options.pop("bounds", None),
        heldout=options.pop("heldout", None), imports=getattr(args, "imports", None),
        **options,
    )
    check_out_dir(args.out, study_outputs(setup))  # before the directory is made
    log = sys.stderr if args.json else sys.stdout
    with locked_dir(args.out, on_wait=lambda: print(
            f"waiting for another run writing {args.out} (it holds the directory's lock)",
            file=log, flush=True)):
        done = open_study_dir(args.out, setup)
        log = sys.stderr if args.json else sys.stdout
        for c, records in done.items():
            if records:
                print(f"resumed {c}: {len(records)} finished runs from {args.out}/{c}", file=log)
        ran, reevaluated = [], []
        tuned_before = {(c, r["algorithm"], r["seed"]) for c, rs in done.items() for r in rs}

        def on_batch(controller, algorithm, records):
            path = save_study_records(args.out, controller, algorithm, records)
            seeds = [r["seed"] for r in records]
            if all((controller, algorithm, s) in tuned_before for s in seeds):
                reevaluated.append(f"{controller}/{algorithm}")  # resumed: evaluation only
                print(f"re-evaluated {controller} x {algorithm}: seeds {seeds} (resumed; "
                      f"tuned earlier) -> {path}", file=log, flush=True)
                return
            ran.append(f"{controller}/{algorithm}")
            print(f"ran {controller} x {algorithm}: seeds {seeds} -> {path}", file=log,
                  flush=True)

        results = run_study(setup, done=done, progress=True if show_progress(args) else None,
                            on_batch=on_batch)
        first = next(iter(setup.compares.values()))
        summary = summarize_study(results, algorithms, first.eval_scenarios)
        files = write_study_tables(args.out, summary, setup)
        scenario = first.eval_scenarios[-1]
        trajectories = {}
        for a in algorithms:
            columns = []
            for c in setup.controllers:
                seed = summary["representative"][a][c]
                gains = next(r["best_gains"] for r in results[c]
                             if r["algorithm"] == a and r["seed"] == seed)
                task = setup.compares[c].task.replace(scenario=scenario)
                traj = simulate(np.asarray(gains), task=task, dt=task.eval_dt,
                                every=max(1, round(0.01 / task.eval_dt)),
                                key=engine.eval_key() if task.noisy else None)
                columns.append(traj)
            trajectories[a] = _stack_trajectories(columns)
        files += write_study_figures(args.out, results, summary, setup, trajectories)
        all_path = f"{args.out.rstrip('/')}/records.json"
        atomic_write_json(all_path, {c: rs for c, rs in results.items()})
        files.append(all_path)
        wall = time.perf_counter() - t0
        if args.json:
            print(json_text({"out": args.out, "ran": ran, "re_evaluated": reevaluated,
                              "files": files,
                              "representative": summary["representative"],
                              "wall_time_s": wall}, indent=None))
            return 0
        for a in algorithms:
            for c, cell in summary["cells"][a].items():
                q = cell["tuning/fitness"]
                h = cell["heldout/fitness"]
                print(f"{a:6s} {c:5s} tuning fitness {q['median']:.5g} [{q['q25']:.5g}, "
                      f"{q['q75']:.5g}]  held-out fitness {h['median']:.5g}")
        for path in files:
            print(f"wrote {path}")
        print(f"study finished in {wall:.1f} s")
        return 0


def _stack_trajectories(columns):
    """One Trajectory whose columns are single-candidate trajectories (the same samples)."""
    import numpy as np

    first = columns[0]
    fields = {}
    for name in ("x", "y", "psi", "u", "omega", "x_d", "y_d", "tau_r", "tau_l",
                 "distance_error"):
        fields[name] = np.stack([np.asarray(getattr(t, name)) for t in columns], axis=1)
    return type(first)(t=np.asarray(first.t), metrics=None, **fields)
