"""Command-line interface: ``ieho-jax <command>`` (also ``python -m ieho_jax``).

One module per command (:mod:`~ieho_jax.cli.simulate`, :mod:`~ieho_jax.cli.tune`,
:mod:`~ieho_jax.cli.compare`, :mod:`~ieho_jax.cli.sweep`), each with ``add(sub)`` registering
its sub-parser and ``run(args) -> int``; the flags they share (the task's and the optimisers'
hyper-parameters) are generated in :mod:`~ieho_jax.cli.common`. The CLI is the top layer: it
may import anything in the package, and nothing but ``ieho_jax/__main__.py`` imports it.

Every command validates its input before any JAX compilation and reports bad input as one line
on stderr with exit status 2.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from collections.abc import Callable, Sequence

from ieho_jax.cli import compare, simulate, sweep, tune
from ieho_jax.cli.common import CLIError, hyperparameter_flags

#: The commands by name (they register themselves here): name -> function adding its sub-parser.
COMMANDS: dict[str, Callable] = {
    "simulate": simulate.add,
    "tune": tune.add,
    "compare": compare.add,
    "sweep": sweep.add,
}


def build_parser() -> argparse.ArgumentParser:
    """The ``ieho-jax`` argument parser with every command's sub-parser (the CLI reference)."""
    parser = argparse.ArgumentParser(
        prog="ieho-jax",
        description="JAX-vectorised tuning of trajectory-tracking controllers (default: "
        "super-twisting sliding mode) for a unicycle robot (IEHO, EHO, PSO, GWO), after "
        "Oultiligh et al.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for add in COMMANDS.values():
        add(sub)
    return parser


def _one_line_warning(command: str) -> Callable:
    """warnings.showwarning printing ``ieho-jax COMMAND: warning: message`` (one line)."""
    def show(message, category, filename, lineno, file=None, line=None):
        print(f"ieho-jax {command}: warning: {message}", file=sys.stderr, flush=True)
    return show


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``ieho-jax`` with ``argv`` (default: ``sys.argv[1:]``); returns the exit status."""
    # One XLA host device per CPU core, before JAX starts: populations are split over them.
    from ieho_jax.sharding import use_cpu_cores

    use_cpu_cores()
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        with warnings.catch_warnings():
            warnings.showwarning = _one_line_warning(args.command)
            return int(args.func(args) or 0)
    except (CLIError, ValueError, TypeError) as exc:
        print(f"ieho-jax {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"ieho-jax {args.command}: interrupted", file=sys.stderr)
        return 130


__all__ = ["COMMANDS", "CLIError", "build_parser", "hyperparameter_flags", "main"]

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
