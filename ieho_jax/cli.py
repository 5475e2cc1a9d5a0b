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


# Commands register themselves here: name -> function adding its sub-parser.
COMMANDS: dict[str, Callable] = {"simulate": _add_simulate}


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
