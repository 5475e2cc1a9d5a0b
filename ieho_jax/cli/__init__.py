"""Command-line interface: ``ieho-jax <command>`` (also ``python -m ieho_jax``).

One module per command (:mod:`~ieho_jax.cli.simulate`, :mod:`~ieho_jax.cli.tune`,
:mod:`~ieho_jax.cli.compare`, :mod:`~ieho_jax.cli.sweep`), each with ``add(sub)`` registering
its sub-parser and ``run(args) -> int``; the flags they share (the task's and the optimisers'
hyper-parameters) are generated in :mod:`~ieho_jax.cli.common`. The CLI is the top layer: it
may import anything in the package, and nothing but ``ieho_jax/__main__.py`` imports it.

Every command validates its input before any JAX compilation and reports bad input as one line
on stderr, ``ieho-jax <command>: error: <message>``, with exit status 2: argparse's own errors
(:class:`~ieho_jax.cli.common.Parser`), :class:`CLIError`, and the ``ValueError``/``TypeError``
the API raises for bad input — a :class:`~ieho_jax.util.errors.ParameterError` names its
parameters as data, and they are spelled as the command's flags (``eval_dt must be > 0`` ->
``--eval-dt must be > 0``); an ``OSError`` (a file that cannot be
read or written) is one line too.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from collections.abc import Callable, Sequence

from ieho_jax.cli import compare, simulate, sweep, tune
from ieho_jax.cli.common import (
    CLIError,
    Parser,
    flag_spellings,
    hyperparameter_flags,
    one_line,
)
from ieho_jax.util.errors import ParameterError
from ieho_jax.util.plugins import ENTRY_POINT_GROUP, import_modules, load_entry_points

#: The commands by name (they register themselves here): name -> function adding its sub-parser.
COMMANDS: dict[str, Callable] = {
    "simulate": simulate.add,
    "tune": tune.add,
    "compare": compare.add,
    "sweep": sweep.add,
}


def build_parser() -> argparse.ArgumentParser:
    """The ``ieho-jax`` argument parser with every command's sub-parser (the CLI reference)."""
    parser = Parser(
        prog="ieho-jax",
        description="JAX-vectorised tuning of trajectory-tracking controllers (default: "
        "super-twisting sliding mode) for a unicycle robot (IEHO, EHO, PSO, GWO), after "
        "Oultiligh et al.",
    )
    add_import_flag(parser)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for add in COMMANDS.values():
        add(sub)
    for command in sub.choices.values():
        add_import_flag(command)
    return parser


def add_import_flag(parser: argparse.ArgumentParser) -> None:
    """--import MODULE (repeatable), on the top-level parser and every command. The modules
    are imported by :func:`main` before the parser is built (:func:`imports_of`), so the
    values they register are among the flags' choices."""
    parser.add_argument("--import", dest="imports", action="append", metavar="MODULE",
                        default=argparse.SUPPRESS,
                        help="import MODULE first (repeatable): it registers user "
                        "controllers, scenarios, objectives or optimisers, which the other "
                        "flags then accept; recorded in the run's config (a rerun from it and "
                        "a resumed run import it again). Installed plugins (entry-point group "
                        f"{ENTRY_POINT_GROUP}) are always loaded")


def imports_of(argv: Sequence[str]) -> list[str]:
    """The modules of every ``--import MODULE`` / ``--import=MODULE`` in ``argv`` (read
    before the parser is built; after ``--`` nothing is a flag)."""
    out = []
    it = iter(argv)
    for arg in it:
        if arg == "--":
            break
        if arg == "--import":
            value = next(it, None)
            if value is None or value.startswith("-"):
                return out  # the parser reports the missing value
            out.append(value)
        elif arg.startswith("--import="):
            out.append(arg.partition("=")[2])
    return out


def load_plugins(argv: Sequence[str]) -> list[str]:
    """Load the installed plugins and import the ``--import`` modules of ``argv``; returns
    the imported modules (one-line CLIError if one cannot be loaded)."""
    imports = imports_of(argv)
    try:
        load_entry_points()
        return list(import_modules(imports))
    except ParameterError as exc:
        raise CLIError(exc.render({"imports": "--import"}.get)) from None
    except ValueError as exc:
        raise CLIError(str(exc)) from None


def _one_line_warning(command: str) -> Callable:
    """warnings.showwarning printing ``ieho-jax COMMAND: warning: message`` (one line)."""
    def show(message, category, filename, lineno, file=None, line=None):
        print(f"ieho-jax {command}: warning: {message}", file=sys.stderr, flush=True)
    return show


def _subparser(parser: argparse.ArgumentParser, command: str) -> argparse.ArgumentParser:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return action.choices[command]
    raise KeyError(command)  # pragma: no cover - build_parser always adds the commands


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``ieho-jax`` with ``argv`` (default: ``sys.argv[1:]``); returns the exit status."""
    # One XLA host device per CPU core, before JAX starts: populations are split over them.
    from ieho_jax.sharding import use_cpu_cores

    use_cpu_cores()
    argv = list(sys.argv[1:] if argv is None else argv)
    try:  # user values registered before the parser reads the registries' names
        imports = load_plugins(argv)
    except CLIError as exc:
        print(f"ieho-jax: error: {one_line(exc)}", file=sys.stderr)
        return 2
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    args.imports = imports
    command = _subparser(parser, args.command)
    if extra:  # argparse would blame the top-level parser and print its usage
        command.error(f"unrecognized arguments: {' '.join(extra)}")
    try:
        with warnings.catch_warnings():
            warnings.showwarning = _one_line_warning(args.command)
            return int(args.func(args) or 0)
    except CLIError as exc:  # written for the command line already
        print(f"{command.prog}: error: {one_line(exc)}", file=sys.stderr)
        return 2
    except ParameterError as exc:  # the API's, naming its parameters: spelled as the flags
        message = one_line(exc.render(flag_spellings(command).get))
        print(f"{command.prog}: error: {message}", file=sys.stderr)
        return 2
    except (ValueError, TypeError) as exc:  # the API's other bad-input errors
        print(f"{command.prog}: error: {one_line(exc)}", file=sys.stderr)
        return 2
    except OSError as exc:  # a file named on the command line that cannot be read or written
        print(f"{command.prog}: error: {one_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{command.prog}: interrupted", file=sys.stderr)
        return 130


__all__ = ["COMMANDS", "CLIError", "Parser", "build_parser", "hyperparameter_flags", "main"]

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
