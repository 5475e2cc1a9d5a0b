"""``ieho-jax compare``: every algorithm over several seeds; Tables 4-5 and Figs. 4-7."""

from __future__ import annotations

import argparse
import json
import sys

from ieho_jax.cli.common import (
    TUNING_FLAGS,
    CLIError,
    add_budget_flags,
    add_task_flags,
    names,
    one_line_errors,
    show_progress,
    task_kwargs,
)

ELEPHANTS = ("ieho", "eho")  # the algorithms --num-clans applies to


def add(sub) -> None:
    from ieho_jax.sim.task import DEFAULT_DT

    p = one_line_errors(sub.add_parser(
        "compare",
        help="tune with every algorithm over several seeds; write Tables 4-5 and Figs. 4-7",
        description="Run every algorithm over --seeds seeds (one compiled, seed-batched call "
        "per algorithm), evaluate every winner on the fixed point and the scenarios at "
        "--eval-dt, and write to --out: table4/table5/ranksum (.md, .csv) beside the paper's "
        "numbers, fig4-fig7 PNGs, records. Rerun with the same --out to resume.",
    ))
    p.add_argument("--out", metavar="DIR", required=True, help="output directory")
    p.add_argument("--seeds", type=int, default=5, help="number of seeds 0..N-1 (default 5)")
    p.add_argument("--algorithms", type=names, default=["ieho", "eho", "pso", "gwo"],
                   help="comma-separated algorithms (default ieho,eho,pso,gwo)")
    p.add_argument("--scenarios", type=names, default=["scenario1", "scenario2"],
                   help="comma-separated evaluation scenarios besides the fixed point "
                   "(default scenario1,scenario2)")
    add_budget_flags(p)
    p.add_argument("--num-clans", type=int, default=None,
                   help="clans of IEHO and EHO (default 50); must divide P into clans of >= 2")
    # --tuning-scenario: the scenario of the tuning objective (--scenarios are evaluated).
    add_task_flags(p, dt_default=DEFAULT_DT, include=TUNING_FLAGS,
                   rename={"scenario": "--tuning-scenario"},
                   notes={"scenario": "scenario of the tuning objective"})
    p.add_argument("--json", action="store_true", help="print a one-object JSON summary")
    p.add_argument("--progress", action="store_true",
                   help="show progress bars even with --json or when stderr is not a terminal")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import time

    from ieho_jax.report.files import (
        RECORDS_DIR,
        open_compare_dir,
        save_records,
        write_compare_figures,
    )
    from ieho_jax.report.tables import write_compare_tables
    from ieho_jax.tuning import (
        prepare_compare,
        run_compare,
        simulate_config,
        summarize,
        upgrade_compare_config,
    )
    from ieho_jax.util.files import atomic_write_json

    t0 = time.perf_counter()
    if args.seeds < 1:
        raise CLIError(f"--seeds must be >= 1, got {args.seeds}")
    algorithms = [a.lower() for a in args.algorithms]
    hyperparams = {}
    if args.num_clans is not None:
        hyperparams = {a: {"num_clans": args.num_clans} for a in algorithms if a in ELEPHANTS}
    options = task_kwargs(args)
    tuning_scenario = options.pop("scenario", None)
    setup = prepare_compare(
        algorithms, args.scenarios, range(args.seeds), tuning_scenario=tuning_scenario,
        population_size=args.population_size, num_generations=args.num_generations,
        hyperparams=hyperparams, **options,
    )
    config = setup.config
    done = open_compare_dir(args.out, config, upgrade=upgrade_compare_config)
    log = sys.stderr if args.json else sys.stdout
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
    summary = summarize(records, algorithms, setup.eval_scenarios)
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
        print(json.dumps({"out": args.out, "ran": ran, "resumed": resumed, "files": files,
                          "representative": summary["representative"],
                          "ranksum": summary["ranksum"], "wall_time_s": wall}))
        return 0
    for t in summary["ranksum"]:
        print(f"rank-sum {t['reference']} vs {t['other']:5s} {t['quantity']:28s} "
              f"p = {t['p_value']:.4g}")
    for path in files:
        print(f"wrote {path}")
    print(f"compare finished in {wall:.1f} s")
    return 0
