"""``ieho-jax sweep``: algorithms x hyper-parameter grids x scenarios x seeds, JSON lines."""

from __future__ import annotations

import argparse
import sys

from ieho_jax.cli.common import (
    CLIError,
    add_budget_flags,
    add_task_flags,
    clan_hyperparams,
    hyperparameter_flags,
    names,
    option_kind,
    show_progress,
    task_flag_names,
    task_kwargs,
)


def _grid_arg(text: str) -> tuple[str, list[str]]:
    name, sep, values = text.partition("=")
    name = name.strip().replace("-", "_")
    if not sep or not name or not names(values):
        raise argparse.ArgumentTypeError(f"expected NAME=V1,V2,..., got {text!r}")
    return name, names(values)


def _grid_values(name: str, texts: list[str], numeric: dict, options: dict) -> list:
    """Convert one --grid's values with the type of the hyper-parameter or option."""
    if name in numeric:
        kind = float
    elif name in options:
        kind = option_kind(options[name])
    else:
        raise CLIError(
            f"unknown grid name {name!r}; hyper-parameters: {', '.join(numeric)}; options: "
            f"{', '.join(options)}"
        )
    out = []
    for text in texts:
        if kind is bool:
            if text.lower() not in ("true", "false", "1", "0", "yes", "no"):
                raise CLIError(f"--grid {name}: not a boolean: {text!r}")
            out.append(text.lower() in ("true", "1", "yes"))
            continue
        try:
            out.append(kind(text))
        except ValueError:
            raise CLIError(f"--grid {name}: not a{'n' if kind is int else ''} "
                           f"{kind.__name__}: {text!r}") from None
    return out


def _part_arg(text: str) -> tuple[int, int]:
    index, sep, count = text.partition("/")
    try:
        if not sep:
            raise ValueError
        return int(index), int(count)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected I/N (e.g. 0/4), got {text!r}") from None


def _executor(args: argparse.Namespace):
    """(executor or None, close) of --workers / --scheduler; a CLIError before any work."""
    if args.workers is None and args.scheduler is None:
        return None, lambda: None
    if args.workers is not None:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        # spawn, not fork: JAX's threads do not survive a fork
        pool = ProcessPoolExecutor(args.workers, mp_context=multiprocessing.get_context("spawn"))
        return pool, lambda: pool.shutdown(wait=True, cancel_futures=True)
    address = args.scheduler.strip()
    if not address:
        raise CLIError("--scheduler needs an address, e.g. tcp://HOST:8786")
    try:
        from distributed import Client
    except ImportError:
        raise CLIError("--scheduler needs dask.distributed: pip install 'dask[distributed]' "
                       "(the project's cluster extra: pip install -e '.[cluster]')") from None
    try:
        client = Client(address)
    except (OSError, TimeoutError, ValueError) as exc:
        raise CLIError(f"--scheduler {address}: cannot connect to the Dask scheduler "
                       f"({type(exc).__name__}: {exc})") from None

    def close():
        client.close()

    return client.get_executor(), close


def add(sub) -> None:
    p = sub.add_parser(
        "sweep",
        help="tune over algorithms x hyper-parameter grids x scenarios x seeds, one JSON "
        "line per run",
        description="Run every algorithm x grid point x scenario x seed (all seeds of a "
        "point in one compiled call; numeric hyper-parameters reuse the compiled program) and "
        "append one JSON-lines record per finished run to --out. Rerun with the same --out to "
        "resume: finished runs are skipped, a partial last line is repaired.",
    )
    p.add_argument("--out", metavar="FILE.jsonl", required=True,
                   help="records file (appended); sweeps of one file on one machine take turns "
                   "under a file lock, each run written once; on a network file system give "
                   "each process its own file (--part)")
    p.add_argument("--algorithms", type=names, default=["ieho"],
                   help="comma-separated algorithms (default ieho)")
    p.add_argument("--seeds", type=int, default=1, help="number of seeds 0..N-1 (default 1)")
    p.add_argument("--grid", type=_grid_arg, action="append", default=[],
                   metavar="NAME=V1,V2",
                   help="hyper-parameter or static option values to sweep (repeatable), e.g. "
                   "--grid gamma=0.3,0.5 --grid w=0.5,0.7; each algorithm sweeps the names it has")
    p.add_argument("--scenarios", type=names, action="extend", default=None,
                   help="comma-separated tuning scenarios (default scenario1; repeatable, a "
                   "scenario named twice runs once, as in compare)")
    p.add_argument("--part", type=_part_arg, default=None, metavar="I/N",
                   help="run only the I-th of N disjoint shares of the sweep (0 <= I < N), "
                   "e.g. one per host, each with its own --out")
    engine = p.add_mutually_exclusive_group()
    engine.add_argument("--workers", type=int, default=None, metavar="N",
                        help="run the batches in N local worker processes (spawned); this "
                        "process alone writes --out")
    engine.add_argument("--scheduler", default=None, metavar="ADDRESS",
                        help="run the batches on a Dask cluster, e.g. tcp://HOST:8786 (needs "
                        "dask[distributed], the cluster extra; the workers need ieho_jax and "
                        "every --import module); this process alone writes --out")
    add_budget_flags(p)
    p.add_argument("--num-clans", type=int, default=None,
                   help="clans of IEHO and EHO (default: the optimiser's choice; Table 3: 50); "
                   "must divide P into clans of >= 2 (or sweep it: --grid num_clans=5,10)")
    # sweep takes --scenarios (the tuning scenarios), not the single --scenario
    add_task_flags(p, include=tuple(n for n in task_flag_names() if n != "scenario"))
    p.add_argument("--json", action="store_true", help="print a one-object JSON summary")
    p.add_argument("--progress", action="store_true",
                   help="show progress bars even with --json or when stderr is not a terminal")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import time

    t0 = time.perf_counter()
    if args.seeds < 1:
        raise CLIError(f"--seeds must be >= 1, got {args.seeds}")
    if args.workers is not None and args.workers < 1:
        raise CLIError(f"--workers must be >= 1, got {args.workers}")
    numeric, options = hyperparameter_flags()
    grid: dict = {}
    for name, texts in args.grid:
        if name in grid:
            raise CLIError(f"--grid {name} given twice")
        grid[name] = _grid_values(name, texts, numeric, options)
    if args.num_clans is not None and "num_clans" in grid:
        raise CLIError("give --num-clans or --grid num_clans=..., not both")
    algorithms = [a.lower() for a in args.algorithms]
    hyperparams = clan_hyperparams(algorithms, args.num_clans)
    task_options = task_kwargs(args)
    from ieho_jax.tuning import prepare_sweep, run_sweep
    from ieho_jax.util.files import json_text

    setup = prepare_sweep(
        args.out, algorithms, grid, args.scenarios or ["scenario1"], args.seeds,
        population_size=args.population_size, num_generations=args.num_generations,
        max_evaluations=args.max_evaluations, hyperparams=hyperparams, part=args.part,
        backend=args.backend,
        imports=getattr(args, "imports", None), **task_options,
    )
    log = sys.stderr if args.json else sys.stdout
    ran = []
    executor, close = _executor(args)

    def on_batch(label, records):
        ran.extend(r["run_id"] for r in records)
        print(f"ran {label} in {records[0]['batch_run_time_s']:.2f} s (+ "
              f"{records[0]['batch_compile_time_s']:.2f} s compiling) -> {args.out}",
              file=log, flush=True)

    from ieho_jax.tuning.sweep import SweepError

    try:
        records = run_sweep(setup, progress=True if show_progress(args) else None,
                            on_batch=on_batch, executor=executor)
    except SweepError as exc:
        print(f"ieho-jax sweep: error: {exc}", file=sys.stderr, flush=True)
        return 1
    finally:
        close()
    wall = time.perf_counter() - t0
    if not records:
        raise CLIError("this part of the sweep holds no runs (more parts than batches)")
    best = min(records, key=lambda r: r["best_fitness"])
    if args.json:
        print(json_text({"out": args.out, "runs": len(records), "ran": len(ran),
                          "resumed": len(records) - len(ran), "best": {
                              k: best[k] for k in ("run_id", "algorithm", "scenario", "seed",
                                                   "grid", "best_gains", "best_fitness")},
                          "wall_time_s": wall}, indent=None))
        return 0
    from ieho_jax.report.terminal import console, gains_table, sig

    con = console()
    con.print(f"sweep of {len(records)} runs: {len(ran)} ran, {len(records) - len(ran)} "
              f"already in {args.out}; {wall:.1f} s")
    point = ", ".join(f"{k}={v}" for k, v in best["grid"].items()) or "defaults"
    controller = (best.get("config") or {}).get("task", {}).get("controller", "stsm")
    con.print()
    con.print(gains_table(best.get("tuned") or [f"x{i}" for i in range(len(best["best_gains"]))],
                          best["best_gains"], controller,
                          title=f"best run: {best['algorithm']} ({point}) on {best['scenario']}, "
                          f"seed {best['seed']}: fitness {sig(best['best_fitness'])}"))
    return 0
