"""Command-line interface: ``ieho-jax <command>`` (also ``python -m ieho_jax``).

The only module besides io.py that prints. Every command validates its input before any
JAX compilation and reports bad input as one line on stderr with exit status 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Callable, Sequence

from ieho_jax.scenarios import SCENARIOS

PAPER_IEHO_GAINS = (23.740, 16.843, 4.889e-4)  # Table 4


class CLIError(Exception):
    """Bad command-line input; printed as one line, exit status 2."""


def _float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    return value


def add_rollout_options(parser: argparse.ArgumentParser, dt_default: float) -> None:
    """Flags shared by every command that runs the simulation."""
    parser.add_argument(
        "--scenario",
        default="scenario1",
        choices=sorted(SCENARIOS),
        help="reference to track: fixed_point (reach (2, 2) m), scenario1 (circle), "
        "scenario2 (figure-eight); default scenario1",
    )
    parser.add_argument(
        "--dt",
        type=_float,
        default=dt_default,
        help=f"explicit-Euler step in seconds (default {dt_default:g})",
    )
    parser.add_argument(
        "--T", dest="T", type=_float, default=63.0, help="horizon in seconds (default 63)"
    )
    parser.add_argument(
        "--no-disturbance",
        action="store_true",
        help="switch off the disturbance pulses (3.5 m/s² at 20-22 s, 7 rad/s² at 40-42 s)",
    )
    parser.add_argument(
        "--tau-max",
        type=_float,
        default=None,
        help="wheel-torque limit in N·m (default: unlimited)",
    )
    parser.add_argument(
        "--literal-k2-sign",
        action="store_true",
        help="use the −k2 printed in the paper's eq. 22 instead of the derived +k2",
    )


def rollout_kwargs(args: argparse.Namespace) -> dict:
    """evaluate()/simulate() keyword arguments from the shared flags."""
    return dict(
        T=args.T,
        disturbance=not args.no_disturbance,
        tau_max=args.tau_max,
        literal_k2_sign=args.literal_k2_sign,
    )


def _add_simulate(sub) -> None:
    p = sub.add_parser(
        "simulate",
        help="run one closed-loop simulation and print its metrics",
        description="Simulate the STSM-controlled robot with the given gains and print the "
        "MODEL.md §9 metrics (ISE, IAE, fitness = ISE_x + ISE_y, peak error after 15 s, "
        "control effort, max torque, final error, divergence flag).",
    )
    p.add_argument(
        "--gains",
        nargs=3,
        type=float,
        metavar=("K1", "LAM", "K2"),
        default=list(PAPER_IEHO_GAINS),
        help="STSM gains k1, λ, k2 (default: the paper's IEHO gains 23.740 16.843 4.889e-4)",
    )
    add_rollout_options(p, dt_default=1e-3)
    p.add_argument("--json", action="store_true", help="print one JSON object of the metrics")
    p.set_defaults(func=_cmd_simulate)


def _cmd_simulate(args: argparse.Namespace) -> int:
    from ieho_jax.rollout import evaluate

    dt = args.dt
    metrics = evaluate(args.gains, args.scenario, dt, **rollout_kwargs(args)).to_dict()
    if args.json:
        print(json.dumps(metrics))
    else:
        k1, lam, k2 = args.gains
        print(f"scenario {args.scenario}, dt = {dt:g} s, gains k1={k1:g} lam={lam:g} k2={k2:g}")
        for name, value in metrics.items():
            print(f"  {name:12s} {value}")
    return 0


# ----------------------------------------------------------------------------------------
# tune and compare


def _one_line_errors(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Make argparse report bad flags of this sub-command as one line (exit status 2)."""

    def error(message: str):
        parser.exit(2, f"{parser.prog}: error: {message}\n")

    parser.error = error
    return parser


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def hyperparameter_flags() -> tuple[dict, dict]:
    """From the optimiser registry: ({numeric name: {algorithm: default}},
    {static option name: {algorithm: default}}) over every registered algorithm."""
    import inspect

    from ieho_jax.optimizers import OPTIMIZERS, get_optimizer

    numeric: dict = {}
    options: dict = {}
    for algorithm, factory in OPTIMIZERS.items():
        defaults = get_optimizer(algorithm).default_params
        for name, value in defaults._asdict().items():
            numeric.setdefault(name, {})[algorithm] = float(value)
        for name, param in inspect.signature(factory).parameters.items():
            if param.kind is inspect.Parameter.KEYWORD_ONLY and name != "num_generations":
                options.setdefault(name, {})[algorithm] = param.default
    return numeric, options


def _add_hyperparameter_flags(parser: argparse.ArgumentParser) -> None:
    numeric, options = hyperparameter_flags()
    group = parser.add_argument_group(
        "hyper-parameters (defaults: the paper's Table 3; each applies to the algorithms named)"
    )
    for name, by_alg in numeric.items():
        defaults = ", ".join(f"{a} {v:g}" for a, v in by_alg.items())
        group.add_argument(_flag(name), dest="hp_" + name, type=_float, default=argparse.SUPPRESS,
                           metavar="X", help=f"default: {defaults}")
    for name, by_alg in options.items():
        defaults = ", ".join(f"{a} {v!r}" for a, v in by_alg.items())
        known = [v for v in by_alg.values() if v is not None]
        kind = type(known[0]) if known else str
        help_text = f"static option; default: {defaults}"
        if kind is bool:
            group.add_argument(_flag(name), dest="hp_" + name,
                               action=argparse.BooleanOptionalAction,
                               default=argparse.SUPPRESS, help=help_text)
        else:
            group.add_argument(_flag(name), dest="hp_" + name, type=kind,
                               default=argparse.SUPPRESS, metavar=kind.__name__.upper(),
                               help=help_text)


def _chosen_hyperparameters(args: argparse.Namespace) -> dict:
    """The hyper-parameter flags given, checked against the chosen algorithm's names."""
    given = {k[3:]: v for k, v in vars(args).items() if k.startswith("hp_")}
    numeric, options = hyperparameter_flags()
    algorithm = args.algorithm
    if algorithm.startswith("ieho+"):  # the hybrid takes IEHO's flags
        algorithm = "ieho"
    valid_numeric = [n for n, by_alg in numeric.items() if algorithm in by_alg]
    valid_options = [n for n, by_alg in options.items() if algorithm in by_alg]
    bad = [n for n in given if n not in valid_numeric + valid_options]
    if bad:
        have = ", ".join(_flag(n) for n in valid_numeric) or "none"
        opts = ", ".join(_flag(n) for n in valid_options) or "none"
        raise CLIError(
            f"{', '.join(_flag(n) for n in bad)} is not a hyper-parameter of {algorithm} "
            f"(its hyper-parameters: {have}; its options: {opts})"
        )
    return given


def _show_progress(args: argparse.Namespace) -> bool:
    return bool(args.progress) or (not args.json and sys.stderr.isatty())


def _add_tune(sub) -> None:
    from ieho_jax.objectives import OBJECTIVES
    from ieho_jax.optimizers import OPTIMIZERS

    p = _one_line_errors(sub.add_parser(
        "tune",
        help="tune the STSM gains with one optimiser run (default: the paper's IEHO run)",
        description="Tune the STSM gains (k1, λ, k2) in the box k1, λ ∈ [0.01, 30], "
        "k2 ∈ [0, 1] with one optimiser run, then re-evaluate the best gains at --eval-dt. "
        "Defaults are the paper's IEHO run: P = 400, G = 60, scenario1, ISE_x + ISE_y. "
        "Without --tau-max the objective's torque limit applies (realistic: 20 N·m).",
    ))
    from ieho_jax.gradient import CLI_CHOICES

    p.add_argument("--algorithm", default="ieho", choices=list(OPTIMIZERS) + list(CLI_CHOICES),
                   help="optimiser (default ieho); adam/sgd/adamw: gradient descent through the "
                   "smooth surrogate (P starts, G steps); ieho+adam: IEHO then Adam refinement")
    p.add_argument("--learning-rate", type=float, default=None,
                   help="gradient algorithms only: optax learning rate in log-gain units (0.05)")
    p.add_argument("--objective", default="paper", choices=list(OBJECTIVES),
                   help="paper: ISE_x + ISE_y (eq. 28); realistic: with measurement noise, "
                   "|τ| <= 20 N·m and 1e-3·effort (MODEL.md §10); robust: the realistic "
                   "fitness aggregated over --ensemble noise/disturbance realisations; "
                   "default paper")
    p.add_argument("--ensemble", type=int, default=None, metavar="K",
                   help="robust: realisations per generation (default 8)")
    p.add_argument("--risk", default=None, choices=["mean", "worst", "cvar"],
                   help="robust: aggregate over the realisations (default mean)")
    p.add_argument("--cvar-alpha", type=_float, default=None,
                   help="robust: worst fraction averaged by --risk cvar (default 0.2)")
    p.add_argument("--heldout", type=int, default=None, metavar="N",
                   help="robust: size of the fixed held-out report ensemble (default 16)")
    p.add_argument("--noise", type=_float, nargs=2, default=None, metavar=("SU", "SW"),
                   help="measurement-noise std on u (m/s) and omega (rad/s) "
                   "(default: the objective's; realistic/robust 0.01 0.02)")
    p.add_argument("--rho", type=_float, default=None,
                   help="effort weight: fitness = ISE_x + ISE_y + rho*effort "
                   "(default: the objective's; realistic/robust 1e-3)")
    p.add_argument("--population-size", type=int, default=400, help="P (default 400)")
    p.add_argument("--num-generations", type=int, default=60, help="G (default 60)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    add_rollout_options(p, dt_default=5e-3)
    p.add_argument("--eval-dt", type=_float, default=1e-3,
                   help="step of the final re-evaluation in seconds (default 0.001)")
    _add_hyperparameter_flags(p)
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
    p.set_defaults(func=_cmd_tune)


def _robust_kwargs(args: argparse.Namespace) -> dict:
    """tune() noise/rho/robust keyword arguments from the tune flags, checked (one line)."""
    from ieho_jax.objectives import get_objective

    if args.noise is not None and (min(args.noise) < 0 or not all(v == v and abs(v) != float("inf")
                                                                   for v in args.noise)):
        raise CLIError(f"--noise needs two finite values >= 0, got {args.noise}")
    if args.rho is not None and not (args.rho >= 0 and args.rho != float("inf")):
        raise CLIError(f"--rho must be a finite number >= 0, got {args.rho}")
    if args.heldout is not None and args.objective != "robust":
        raise CLIError("--heldout applies only to --objective robust")
    # Checks --ensemble, --risk, --cvar-alpha (and that they go with --objective robust).
    get_objective(args.objective, ensemble=args.ensemble, risk=args.risk,
                  cvar_alpha=args.cvar_alpha)
    kw = dict(noise=args.noise, rho=args.rho, ensemble=args.ensemble, risk=args.risk,
              cvar_alpha=args.cvar_alpha, heldout=args.heldout)
    return {k: v for k, v in kw.items() if v is not None}


def _cmd_tune(args: argparse.Namespace) -> int:
    hyperparams = _chosen_hyperparameters(args)
    if getattr(args, "learning_rate", None) is not None:  # gradient algorithms (issue 8)
        hyperparams["learning_rate"] = args.learning_rate
    from ieho_jax import io

    if args.out:
        io.ensure_out_dir(args.out)
    from ieho_jax.tuning import simulate_config, tune

    bar = io.ProgressBar(f"{args.algorithm} {args.scenario}") if _show_progress(args) else None
    try:
        result = tune(
            args.algorithm, args.scenario, args.objective, args.population_size,
            args.num_generations, args.seed, args.dt, eval_dt=args.eval_dt,
            hyperparams=hyperparams, progress=bar, **rollout_kwargs(args),
            **_robust_kwargs(args),
            checkpoint=args.checkpoint, checkpoint_every=args.checkpoint_every,
        )
    finally:
        if bar is not None:
            bar.close()
    out = result.to_dict()
    if args.out:
        every = max(1, int(round(0.01 / result.config["eval_dt"])))
        traj = simulate_config(result.config, result.best_gains, result.scenario, every=every)
        out["files"] = io.write_tune_outputs(args.out, out, traj)
    if args.json:
        print(json.dumps(out))
        return 0
    k1, lam, k2 = result.best_gains
    print(f"{result.algorithm} on {result.scenario} ({result.objective} objective), "
          f"P = {result.config['population_size']}, G = {result.config['num_generations']}, "
          f"seed {result.seed}, {result.num_devices} device(s)")
    print(f"  best gains   k1={k1:.6g} lam={lam:.6g} k2={k2:.6g}")
    print(f"  best fitness {result.best_fitness:.6g} (dt = {result.config['dt']:g} s)")
    print(f"  metrics at dt = {result.config['eval_dt']:g} s:")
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


def _names(text: str) -> list[str]:
    return [t for t in text.replace(" ", ",").split(",") if t]


def _add_compare(sub) -> None:
    from ieho_jax.objectives import OBJECTIVES

    p = _one_line_errors(sub.add_parser(
        "compare",
        help="tune with every algorithm over several seeds; write Tables 4-5 and Figs. 4-7",
        description="Run every algorithm over --seeds seeds (one compiled, seed-batched call "
        "per algorithm), evaluate every winner on the fixed point and the scenarios at "
        "--eval-dt, and write to --out: table4/table5/ranksum (.md, .csv) beside the paper's "
        "numbers, fig4-fig7 PNGs, records. Rerun with the same --out to resume.",
    ))
    p.add_argument("--out", metavar="DIR", required=True, help="output directory")
    p.add_argument("--seeds", type=int, default=5, help="number of seeds 0..N-1 (default 5)")
    p.add_argument("--algorithms", type=_names, default=["ieho", "eho", "pso", "gwo"],
                   help="comma-separated algorithms (default ieho,eho,pso,gwo)")
    p.add_argument("--scenarios", type=_names, default=["scenario1", "scenario2"],
                   help="comma-separated evaluation scenarios besides the fixed point "
                   "(default scenario1,scenario2)")
    p.add_argument("--tuning-scenario", default="scenario1",
                   help="scenario of the tuning objective (default scenario1)")
    p.add_argument("--objective", default="paper", choices=list(OBJECTIVES),
                   help="tuning objective (default paper)")
    p.add_argument("--population-size", type=int, default=400, help="P (default 400)")
    p.add_argument("--num-generations", type=int, default=60, help="G (default 60)")
    p.add_argument("--num-clans", type=int, default=None,
                   help="clans of IEHO and EHO (default 50); must divide P into clans of >= 2")
    p.add_argument("--dt", type=_float, default=5e-3, help="tuning step in seconds (default 0.005)")
    p.add_argument("--eval-dt", type=_float, default=1e-3,
                   help="step of the reported metrics and figures in seconds (default 0.001)")
    p.add_argument("--T", dest="T", type=_float, default=63.0,
                   help="horizon in seconds (default 63)")
    p.add_argument("--no-disturbance", action="store_true",
                   help="switch off the disturbance pulses")
    p.add_argument("--tau-max", type=_float, default=None,
                   help="wheel-torque limit in N·m (default: the objective's)")
    p.add_argument("--literal-k2-sign", action="store_true",
                   help="use the −k2 printed in eq. 22 instead of the derived +k2")
    p.add_argument("--json", action="store_true", help="print a one-object JSON summary")
    p.add_argument("--progress", action="store_true",
                   help="show progress bars even with --json or when stderr is not a terminal")
    p.set_defaults(func=_cmd_compare)


def _cmd_compare(args: argparse.Namespace) -> int:
    import time

    from ieho_jax import io
    from ieho_jax.tuning import prepare_compare, run_compare, simulate_config, summarize

    t0 = time.perf_counter()
    if args.seeds < 1:
        raise CLIError(f"--seeds must be >= 1, got {args.seeds}")
    algorithms = [a.lower() for a in args.algorithms]
    hyperparams = {}
    if args.num_clans is not None:
        hyperparams = {a: {"num_clans": args.num_clans} for a in algorithms if a in ("ieho", "eho")}
    setup = prepare_compare(
        algorithms, args.scenarios, range(args.seeds),
        tuning_scenario=args.tuning_scenario, objective=args.objective,
        population_size=args.population_size, num_generations=args.num_generations,
        dt=args.dt, eval_dt=args.eval_dt, hyperparams=hyperparams,
        T=args.T, disturbance=not args.no_disturbance, tau_max=args.tau_max,
        literal_k2_sign=args.literal_k2_sign,
    )
    config = setup.config
    done = io.open_compare_dir(args.out, config)
    log = sys.stderr if args.json else sys.stdout
    resumed = sorted({r["algorithm"] for r in done}, key=algorithms.index)
    for a in resumed:
        seeds = sorted(r["seed"] for r in done if r["algorithm"] == a)
        print(f"resumed {a}: seeds {seeds} from {io.RECORDS_DIR}/{a}.json", file=log)
    ran = []

    def on_batch(algorithm, records):
        path = io.save_records(args.out, algorithm, records)
        ran.append(algorithm)
        run_s = records[0]["batch_run_time_s"]
        compile_s = records[0]["batch_compile_time_s"]
        print(f"ran {algorithm}: seeds {[r['seed'] for r in records]} in {run_s:.2f} s "
              f"(+ {compile_s:.2f} s compiling) -> {path}", file=log, flush=True)

    records = run_compare(setup, done=done, progress=True if _show_progress(args) else None,
                          on_batch=on_batch)
    summary = summarize(records, algorithms, setup.eval_scenarios)
    files = io.write_compare_tables(args.out, summary, config)
    gains = []
    for a in algorithms:
        seed = summary["representative"][a]
        gains.append(next(r["best_gains"] for r in records
                          if r["algorithm"] == a and r["seed"] == seed))
    every = max(1, int(round(0.01 / config["eval_dt"])))
    trajectories = {sc: simulate_config(config, gains, sc, every=every)
                    for sc in setup.eval_scenarios}
    files += io.write_compare_figures(args.out, records, summary, config, trajectories)
    all_path = f"{args.out.rstrip('/')}/records.json"
    io.atomic_write_json(all_path, records)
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


# ----------------------------------------------------------------------------------------
# sweep


def _grid_arg(text: str) -> tuple[str, list[str]]:
    name, sep, values = text.partition("=")
    name = name.strip().replace("-", "_")
    if not sep or not name or not _names(values):
        raise argparse.ArgumentTypeError(f"expected NAME=V1,V2,..., got {text!r}")
    return name, _names(values)


def _grid_values(name: str, texts: list[str], numeric: dict, options: dict) -> list:
    """Convert one --grid's values with the type of the hyper-parameter or option."""
    if name in numeric:
        kind = float
    elif name in options:
        known = [v for v in options[name].values() if v is not None]
        kind = type(known[0]) if known else str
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


def _add_sweep(sub) -> None:
    from ieho_jax.objectives import OBJECTIVES

    p = _one_line_errors(sub.add_parser(
        "sweep",
        help="tune over algorithms x hyper-parameter grids x scenarios x seeds, one JSON "
        "line per run",
        description="Run every algorithm x grid point x scenario x seed (all seeds of a "
        "point in one compiled call; numeric hyper-parameters reuse the compiled program) and "
        "append one JSON-lines record per finished run to --out. Rerun with the same --out to "
        "resume: finished runs are skipped, a partial last line is repaired.",
    ))
    p.add_argument("--out", metavar="FILE.jsonl", required=True, help="records file (appended)")
    p.add_argument("--algorithms", type=_names, default=["ieho"],
                   help="comma-separated algorithms (default ieho)")
    p.add_argument("--seeds", type=int, default=1, help="number of seeds 0..N-1 (default 1)")
    p.add_argument("--grid", type=_grid_arg, action="append", default=[],
                   metavar="NAME=V1,V2",
                   help="hyper-parameter or static option values to sweep (repeatable), e.g. "
                   "--grid gamma=0.3,0.5 --grid w=0.5,0.7; each algorithm sweeps the names it has")
    p.add_argument("--scenarios", type=_names, default=["scenario1"],
                   help="comma-separated tuning scenarios (default scenario1)")
    p.add_argument("--part", type=_part_arg, default=None, metavar="I/N",
                   help="run only the I-th of N disjoint shares of the sweep (0 <= I < N), "
                   "e.g. one per host, each with its own --out")
    p.add_argument("--objective", default="paper", choices=list(OBJECTIVES),
                   help="tuning objective (default paper)")
    p.add_argument("--population-size", type=int, default=400, help="P (default 400)")
    p.add_argument("--num-generations", type=int, default=60, help="G (default 60)")
    p.add_argument("--dt", type=_float, default=5e-3, help="tuning step in seconds (default 0.005)")
    p.add_argument("--eval-dt", type=_float, default=1e-3,
                   help="step of the reported metrics in seconds (default 0.001)")
    p.add_argument("--T", dest="T", type=_float, default=63.0,
                   help="horizon in seconds (default 63)")
    p.add_argument("--no-disturbance", action="store_true",
                   help="switch off the disturbance pulses")
    p.add_argument("--tau-max", type=_float, default=None,
                   help="wheel-torque limit in N·m (default: the objective's)")
    p.add_argument("--literal-k2-sign", action="store_true",
                   help="use the −k2 printed in eq. 22 instead of the derived +k2")
    p.add_argument("--json", action="store_true", help="print a one-object JSON summary")
    p.add_argument("--progress", action="store_true",
                   help="show progress bars even with --json or when stderr is not a terminal")
    p.set_defaults(func=_cmd_sweep)


def _cmd_sweep(args: argparse.Namespace) -> int:
    import time

    t0 = time.perf_counter()
    if args.seeds < 1:
        raise CLIError(f"--seeds must be >= 1, got {args.seeds}")
    numeric, options = hyperparameter_flags()
    grid: dict = {}
    for name, texts in args.grid:
        if name in grid:
            raise CLIError(f"--grid {name} given twice")
        grid[name] = _grid_values(name, texts, numeric, options)
    from ieho_jax.sweep import prepare_sweep, run_sweep

    setup = prepare_sweep(
        args.out, [a.lower() for a in args.algorithms], grid, args.scenarios, args.seeds,
        objective=args.objective, population_size=args.population_size,
        num_generations=args.num_generations, dt=args.dt, eval_dt=args.eval_dt,
        T=args.T, disturbance=not args.no_disturbance, tau_max=args.tau_max,
        literal_k2_sign=args.literal_k2_sign, part=args.part,
    )
    log = sys.stderr if args.json else sys.stdout
    ran = []

    def on_batch(label, records):
        ran.extend(r["run_id"] for r in records)
        print(f"ran {label} in {records[0]['batch_run_time_s']:.2f} s (+ "
              f"{records[0]['batch_compile_time_s']:.2f} s compiling) -> {args.out}",
              file=log, flush=True)

    records = run_sweep(setup, progress=True if _show_progress(args) else None,
                        on_batch=on_batch)
    wall = time.perf_counter() - t0
    if not records:
        raise CLIError("this part of the sweep holds no runs (more parts than batches)")
    best = min(records, key=lambda r: r["best_fitness"])
    if args.json:
        print(json.dumps({"out": args.out, "runs": len(records), "ran": len(ran),
                          "resumed": len(records) - len(ran), "best": {
                              k: best[k] for k in ("run_id", "algorithm", "scenario", "seed",
                                                   "grid", "best_gains", "best_fitness")},
                          "wall_time_s": wall}))
        return 0
    print(f"sweep of {len(records)} runs: {len(ran)} ran, {len(records) - len(ran)} already "
          f"in {args.out}; best fitness {best['best_fitness']:.6g} ({best['algorithm']} "
          f"{best['grid']} {best['scenario']} seed {best['seed']}); {wall:.1f} s")
    return 0


# Commands register themselves here: name -> function adding its sub-parser.
COMMANDS: dict[str, Callable] = {"simulate": _add_simulate, "tune": _add_tune,
                                 "compare": _add_compare}
COMMANDS["sweep"] = _add_sweep


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ieho-jax",
        description="JAX-vectorised tuning of super-twisting sliding-mode controllers for a "
        "unicycle robot (IEHO, EHO, PSO, GWO), after Oultiligh et al.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for add in COMMANDS.values():
        add(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    # One XLA host device per CPU core, before JAX starts: populations are split over them.
    from ieho_jax.sharding import use_cpu_cores

    use_cpu_cores()
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (CLIError, ValueError, TypeError) as exc:
        print(f"ieho-jax {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"ieho-jax {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
