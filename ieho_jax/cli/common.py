"""What the commands share: errors, number and name parsing, progress, and the generated flags.

* The **task flags** (``--scenario``, ``--controller``, ``--tune``, ``--bounds``, ``--dt`` ...)
  are described once, in :data:`TASK_FLAGS`; :func:`add_task_flags` adds the ones a command
  uses and :func:`task_kwargs` turns the parsed flags back into
  :func:`~ieho_jax.sim.task.make_task` keyword arguments. Choices are read from the registries
  (scenarios, controllers, objectives) and defaults from :mod:`ieho_jax.sim.task` when the
  parser is built.
* The **hyper-parameter flags** (``--gamma``, ``--w``, ``--num-clans`` ...) are generated from
  the optimiser registry: :func:`hyperparameter_flags`.

Nothing here imports the tuning or report modules: ``--help`` stays fast.
"""

from __future__ import annotations

import argparse
import functools
import math
import re
import sys
from collections.abc import Callable
from typing import Any, NamedTuple


class CLIError(Exception):
    """Bad command-line input; printed as one line, exit status 2."""


# ----------------------------------------------------------------------------------------
# Parsing helpers


def number(text: str) -> float:
    """argparse type: a float, with a one-line message for anything else."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    return value


def names(text: str) -> list[str]:
    """argparse type: a comma- (or space-) separated list of names."""
    return [t for t in text.replace(" ", ",").split(",") if t]


class Parser(argparse.ArgumentParser):
    """argparse, with every error as one line ``<prog>: error: <message>`` (exit status 2).

    Sub-parsers made by ``add_subparsers().add_parser`` are of this class too, so every
    command reports its own bad flags as ``ieho-jax <command>: error: ...``. Flags must be
    spelled out: an abbreviation (``--scenario`` for ``--scenarios``) is an unknown flag,
    not silently another one.
    """

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)

    def error(self, message: str):
        message = one_line(message)
        if message.startswith("unrecognized arguments"):
            message += f" (see {self.prog} --help)"
        self.exit(2, f"{self.prog}: error: {message}\n")


def one_line(text: str) -> str:
    """A message on one line: line breaks and runs of spaces become single spaces."""
    return " ".join(str(text).split())


def flag_spellings(parser: argparse.ArgumentParser) -> dict[str, str]:
    """{Python name: flag} for the long flags of ``parser`` (``eval_dt`` -> ``--eval-dt``).

    The name is the flag's dest (``hp_`` removed for hyper-parameters); a flag whose dest
    differs from its spelling (``--tune`` for ``tuned``, ``--tuning-scenario``) is mapped too.
    """
    out: dict[str, str] = {}
    for action in parser._actions:
        longs = [o for o in action.option_strings if o.startswith("--")]
        if not longs or action.dest in ("help", argparse.SUPPRESS):
            continue
        name = action.dest[3:] if action.dest.startswith("hp_") else action.dest
        out[name] = longs[0]
    return out


# What may follow a parameter's name in a message for the name to be that parameter's.
_NAME_FOLLOWERS = (r"(?=\s+must\b|=(?!=)|\s+\(|\s+given\b|\s+needs?\b|\s+is\b|\s+has\b"
                   r"|\s+applies\b|\s+repeats\b)")


def with_flag_names(message: str, spellings: dict[str, str]) -> str:
    """Rewrite the Python parameter names of an API message as the command's flags.

    ``eval_dt must be > 0`` -> ``--eval-dt must be > 0``; ``population_size=400 is not
    divisible by num_clans=7`` -> ``--population-size=400 is not divisible by --num-clans=7``.
    A name is rewritten only where the message speaks of the parameter (``dt must ...``,
    ``dt (0.5) must ...``, ``seed=3``, ``tuned repeats ...``), so prose ("the tuning dt") and
    lists of names (``valid names: gamma, num_clans``, which --grid spells that way) are left
    alone, as are quoted names and names already written as flags.
    """
    for name in sorted(spellings, key=len, reverse=True):
        flag_text = spellings[name]
        message = re.sub(rf"(?<![\w'\"\-.]){re.escape(name)}(?![\w'\"]){_NAME_FOLLOWERS}",
                         flag_text, message)
    return message


def clan_hyperparams(algorithms, num_clans: int | None) -> dict:
    """``--num-clans``: {algorithm: {"num_clans": n}} for every given algorithm that has clans.

    None (the flag not given) gives {} (each optimiser then picks its own number of clans).
    """
    if num_clans is None:
        return {}
    from ieho_jax.optimizers import OPTIMIZERS

    _, options = hyperparameter_flags()
    with_clans = list(options.get("num_clans", {}))
    chosen = {a: {"num_clans": num_clans} for a in algorithms if a in with_clans}
    if not chosen and all(a in OPTIMIZERS for a in algorithms):  # else: unknown names first
        raise CLIError(f"--num-clans applies only to {', '.join(with_clans)}; none of "
                       f"--algorithms {','.join(algorithms)} has clans")
    return chosen


def show_progress(args: argparse.Namespace) -> bool:
    """Progress bars on stderr: with --progress, or when not --json and stderr is a terminal."""
    return bool(args.progress) or (not args.json and sys.stderr.isatty())


def flag(name: str) -> str:
    """The command-line spelling of a Python name: num_clans -> --num-clans."""
    return "--" + name.replace("_", "-")


def add_budget_flags(parser: argparse.ArgumentParser) -> None:
    """--population-size and --num-generations, defaulting to the paper's budget (Table 3)."""
    from ieho_jax.optimizers.base import DEFAULT_NUM_GENERATIONS, DEFAULT_POPULATION_SIZE

    parser.add_argument("--population-size", type=int, default=DEFAULT_POPULATION_SIZE,
                        help=f"P (default {DEFAULT_POPULATION_SIZE})")
    parser.add_argument("--num-generations", type=int, default=DEFAULT_NUM_GENERATIONS,
                        help=f"G (default {DEFAULT_NUM_GENERATIONS})")
    add_backend_flag(parser)


def add_backend_flag(parser: argparse.ArgumentParser) -> None:
    """--backend: how rollouts run (the lax.scan or the Pallas kernel)."""
    from ieho_jax.sim.kernel import BACKENDS, DEFAULT_BACKEND

    parser.add_argument("--backend", type=str.lower, choices=BACKENDS, default=DEFAULT_BACKEND,
                        help="rollouts by xla (one lax.scan over time steps), pallas (the whole "
                             "time loop in one Pallas kernel; off a GPU in interpret mode, "
                             f"slow) or auto: pallas on a GPU, xla elsewhere (default "
                             f"{DEFAULT_BACKEND})")


def _finite(value: float) -> bool:
    return math.isfinite(value)


# ----------------------------------------------------------------------------------------
# Task flags: one table, two functions


class TaskFlag(NamedTuple):
    """One task option on the command line.

    name: the make_task keyword, also the argparse dest.
    flag: its spelling (a command may rename it, e.g. compare's --tuning-scenario).
    type: the argparse type, or None for a switch (``action`` in ``extra``).
    default: make_task's default (None: make_task decides, e.g. the objective's), or a
      callable returning it, read when the parser is built.
    help: the help text, or a callable returning it (read when the parser is built).
    group: "task" (model and simulation) or "objective" (how candidates are scored).
    extra: further add_argument keywords (nargs, metavar, action, choices; a callable
      choices is read when the parser is built).
    """

    name: str
    flag: str
    type: Callable | None
    default: Any
    help: str | Callable[[], str]
    group: str = "task"
    extra: dict | None = None


@functools.lru_cache(maxsize=1)
def _defaults():
    """make_task()'s own choices (scenario, controller, objective): the default task."""
    from ieho_jax.sim.task import make_task

    return make_task()


def _scenario_help() -> str:
    from ieho_jax.physics.scenarios import SCENARIOS

    listing = ", ".join(f"{n} ({s.description})" if s.description else n
                        for n, s in SCENARIOS.items())
    return f"reference to track: {listing}; default {_defaults().scenario.name}"


def _controller_help() -> str:
    from ieho_jax.physics.controllers import CONTROLLERS

    listing = ", ".join(f"{n} ({c.description}; gains {','.join(c.gain_names)})"
                        if c.description else n for n, c in CONTROLLERS.items())
    return f"the dynamic controller: {listing}; default {_defaults().controller.name}"


def _tune_help() -> str:
    from ieho_jax.physics.kinematic import TUNABLE

    d = _defaults()
    return (f"comma-separated names of the tuned parameters, in order (default: the "
            f"controller's gains, {d.controller.name}: {','.join(d.controller.gain_names)}); "
            f"the kinematic constants {','.join(TUNABLE)} may be added, e.g. "
            f"--tune {','.join(d.controller.gain_names + tuple(TUNABLE)[:1])}")


def _bounds_help() -> str:
    from ieho_jax.physics.controllers import CONTROLLERS
    from ieho_jax.physics.kinematic import TUNABLE

    boxes = []
    for c in CONTROLLERS.values():
        boxes += [f"{g.name} [{g.lower:g}, {g.upper:g}]" for g in c.gains]
    boxes += [f"{n} [{lo:g}, {hi:g}]" for n, (lo, hi, _unit) in TUNABLE.items()]
    return ("search box of one tuned parameter (repeatable), e.g. --bounds k1=0.1,40; "
            f"defaults: {', '.join(boxes)}")


def _objective_help() -> str:
    from ieho_jax.sim.objectives import OBJECTIVES

    listing = "; ".join(f"{n}: {o.description}" for n, o in OBJECTIVES.items())
    return f"tuning objective. {listing}. Default {_defaults().objective.name}"


def _realistic(name: str):
    from ieho_jax.sim.objectives import OBJECTIVES

    return OBJECTIVES["realistic"].options[name] if "realistic" in OBJECTIVES else None


def _disturbance_help() -> str:
    from ieho_jax.physics.disturbance import DisturbanceParams

    d = DisturbanceParams()
    return (f"switch off the disturbance pulses ({d.u_amp:g} m/s² at {d.u_start:g}-{d.u_end:g} s, "
            f"{d.w_amp:g} rad/s² at {d.w_start:g}-{d.w_end:g} s)")


def _tau_max_help() -> str:
    return (f"wheel-torque limit in N·m (default: the objective's; paper: unlimited, "
            f"realistic/robust: {_realistic('tau_max'):g})")


def _noise_help() -> str:
    su, sw = _realistic("noise")
    return (f"measurement-noise std on u (m/s) and omega (rad/s) (default: the objective's; "
            f"paper: none, realistic/robust: {su:g} {sw:g})")


def _rho_help() -> str:
    return (f"effort weight: fitness = ISE_x + ISE_y + rho*effort (default: the objective's; "
            f"paper: 0, realistic/robust: {_realistic('rho'):g})")


def _robust_help(what: str) -> Callable[[], str]:
    def text() -> str:
        from ieho_jax.sim import ensemble as ens

        return {
            "ensemble": f"robust: realisations per generation (default {ens.DEFAULT_ENSEMBLE})",
            "risk": "robust: aggregate over the realisations (default mean)",
            "cvar_alpha": f"robust: worst fraction averaged by --risk cvar "
                          f"(default {ens.DEFAULT_CVAR_ALPHA:g})",
            "heldout": f"robust: size of the fixed held-out report ensemble "
                       f"(default {ens.DEFAULT_HELDOUT})",
            "uncertainty": "robust: realisations perturb noise and disturbance only, not the "
                           "plant (by default m_c, I_c x U[0.8, 1.2] and b x U[0.98, 1.02], "
                           "the controller keeping its nominal g1, g2)",
        }[what]

    return text


def _scenario_names() -> list[str]:
    from ieho_jax.physics.scenarios import SCENARIOS

    return sorted(SCENARIOS)


def _controller_names() -> list[str]:
    from ieho_jax.physics.controllers import CONTROLLERS

    return sorted(CONTROLLERS)


def _objective_names() -> list[str]:
    from ieho_jax.sim.objectives import OBJECTIVES

    return list(OBJECTIVES)


def _risks():
    from ieho_jax.sim.ensemble import RISKS

    return list(RISKS)


def _named_numbers(metavar: str, count: int) -> Callable[[str], tuple]:
    """An argparse type for ``NAME=V`` (count 1: a float) or ``NAME=V1,V2`` (a pair)."""

    def parse(text: str) -> tuple:
        name, sep, values = text.partition("=")
        name = name.strip()
        parts = values.split(",")
        try:
            if not sep or not name or len(parts) != count:
                raise ValueError
            numbers = tuple(float(v) for v in parts)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {metavar}, got {text!r}") from None
        return name, numbers[0] if count == 1 else numbers

    return parse


def _sim_const(name: str) -> Callable[[], float]:
    def value() -> float:
        from ieho_jax.sim import task

        return getattr(task, name)

    return value


# Every task option flag, once. ``{dt}`` in a help text is the command's --dt default.
TASK_FLAGS: tuple[TaskFlag, ...] = (
    TaskFlag("scenario", "--scenario", str, lambda: _defaults().scenario.name, _scenario_help,
             extra={"choices": _scenario_names}),
    TaskFlag("controller", "--controller", str, lambda: _defaults().controller.name,
             _controller_help, extra={"choices": _controller_names}),
    TaskFlag("tuned", "--tune", names, None, _tune_help, extra={"metavar": "NAMES"}),
    TaskFlag("bounds", "--bounds", _named_numbers("NAME=LO,HI", 2), None, _bounds_help,
             extra={"action": "append", "metavar": "NAME=LO,HI"}),
    TaskFlag("dt", "--dt", number, _sim_const("DEFAULT_DT"),
             "explicit-Euler step in seconds (default {dt:g})"),
    TaskFlag("T", "--T", number, _sim_const("DEFAULT_T"),
             lambda: f"horizon in seconds (default {_sim_const('DEFAULT_T')():g})"),
    TaskFlag("eval_dt", "--eval-dt", number, _sim_const("EVAL_DT"),
             lambda: "step of the re-evaluation of the best gains, whose metrics (and figures) "
             f"are reported, in seconds (default {_sim_const('EVAL_DT')():g})"),
    TaskFlag("disturbance", "--no-disturbance", None, True, _disturbance_help,
             extra={"action": "store_false"}),
    TaskFlag("tau_max", "--tau-max", number, None, _tau_max_help),
    TaskFlag("mismatch", "--mismatch", _named_numbers("NAME=FACTOR", 1), None,
             "plant parameter times a factor the controller does not know, e.g. m_c=1.2 "
             "(repeatable; the controller keeps the nominal g1, g2)",
             extra={"action": "append", "metavar": "NAME=FACTOR"}),
    TaskFlag("literal_k2_sign", "--literal-k2-sign", None, False,
             "stsm: use the −k2 printed in the paper's eq. 22 instead of the derived +k2",
             extra={"action": "store_true"}),
    TaskFlag("objective", "--objective", str, lambda: _defaults().objective.name,
             _objective_help, "objective", extra={"choices": _objective_names}),
    TaskFlag("noise", "--noise", number, None, _noise_help, "objective",
             extra={"nargs": 2, "metavar": ("SU", "SW")}),
    TaskFlag("rho", "--rho", number, None, _rho_help, "objective"),
    TaskFlag("ensemble", "--ensemble", int, None, _robust_help("ensemble"), "objective",
             extra={"metavar": "K"}),
    TaskFlag("risk", "--risk", str, None, _robust_help("risk"), "objective",
             extra={"choices": _risks}),
    TaskFlag("cvar_alpha", "--cvar-alpha", number, None, _robust_help("cvar_alpha"),
             "objective"),
    TaskFlag("heldout", "--heldout", int, None, _robust_help("heldout"), "objective",
             extra={"metavar": "N"}),
    TaskFlag("uncertainty", "--no-uncertainty", None, True, _robust_help("uncertainty"),
             "objective", extra={"action": "store_false"}),
)
TASK_FLAG_NAMES = tuple(f.name for f in TASK_FLAGS)
# simulate: one rollout with given values (no objective, so no noise; --dt is the step).
SIMULATE_FLAGS = ("scenario", "controller", "tuned", "dt", "T", "disturbance", "tau_max",
                  "mismatch", "literal_k2_sign")
# tune, compare and sweep (sweep without --scenario: it takes --scenarios).
TUNING_FLAGS = TASK_FLAG_NAMES

_GROUP_TITLES = {
    "task": "task (model, simulation and what is tuned)",
    "objective": "objective (how candidate gains are scored)",
}


def _value(x):
    return x() if callable(x) else x


def add_task_flags(parser: argparse.ArgumentParser, *, dt_default: float,
                   include: tuple[str, ...] = TUNING_FLAGS,
                   rename: dict[str, str] | None = None,
                   notes: dict[str, str] | None = None) -> None:
    """Add the task flags named in ``include`` (in :data:`TASK_FLAGS` order) to ``parser``.

    dt_default: this command's --dt default. rename: {name: flag} respellings (compare's
    ``{"scenario": "--tuning-scenario"}``). notes: {name: text} put before a flag's help.
    """
    unknown = sorted(set(include) - set(TASK_FLAG_NAMES))
    if unknown:
        raise ValueError(f"unknown task flag(s) {unknown}")
    rename = dict(rename or {})
    groups: dict[str, Any] = {}
    for f in TASK_FLAGS:
        if f.name not in include:
            continue
        if f.group not in groups:
            groups[f.group] = parser.add_argument_group(_GROUP_TITLES[f.group])
        extra = {k: _value(v) for k, v in (f.extra or {}).items()}
        default = dt_default if f.name == "dt" else _value(f.default)
        if extra.get("action") == "append":
            default = None
        help_text = _value(f.help).replace("{dt:g}", f"{dt_default:g}")
        if notes and f.name in notes:
            help_text = f"{notes[f.name]}; {help_text}"
        help_text = help_text.replace("%", "%%")
        kw = dict(dest=f.name, default=default, help=help_text, **extra)
        if f.type is not None:
            kw["type"] = f.type
        groups[f.group].add_argument(rename.get(f.name, f.flag), **kw)


def task_kwargs(args: argparse.Namespace) -> dict:
    """make_task keyword arguments from the parsed task flags.

    Only the options the user gave or whose command default differs from make_task's (e.g.
    simulate's --dt) are returned; checks that need the flag names are done here (one line).
    """
    out: dict = {}
    for f in TASK_FLAGS:
        if not hasattr(args, f.name):
            continue
        value = getattr(args, f.name)
        if (f.extra or {}).get("action") == "append":  # NAME=... pairs: a dict
            if not value:
                continue
            named: dict = {}
            for name, v in value:
                if name in named:
                    raise CLIError(f"{f.flag} {name} given twice")
                named[name] = v
            value = named
        elif isinstance(value, list):
            value = tuple(value)
        if value is None or value == _value(f.default):
            continue
        out[f.name] = value
    noise = out.get("noise")
    if noise is not None and not all(_finite(v) and v >= 0 for v in noise):
        raise CLIError(f"--noise needs two finite values >= 0, got {list(noise)}")
    rho = out.get("rho")
    if rho is not None and not (_finite(rho) and rho >= 0):
        raise CLIError(f"--rho must be a finite number >= 0, got {rho}")
    for name, flag in (("heldout", "--heldout"), ("uncertainty", "--no-uncertainty")):
        if out.get(name) is not None and getattr(args, "objective", None) != "robust":
            raise CLIError(f"{flag} applies only to --objective robust")
    return out


# ----------------------------------------------------------------------------------------
# Hyper-parameter flags, generated from the optimiser registry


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


def int_or_str(text: str):
    """An integer literal as an int (e.g. --num-clans 8, whose default None means
    automatic), any other text unchanged (e.g. --preset wang)."""
    try:
        return int(text)
    except ValueError:
        return text


def option_kind(by_alg: dict):
    """The type of a static option from its defaults (:func:`int_or_str` when every default
    is None)."""
    known = [v for v in by_alg.values() if v is not None]
    return type(known[0]) if known else int_or_str


def add_hyperparameter_flags(parser: argparse.ArgumentParser) -> None:
    """One flag per hyper-parameter and static option of any registered optimiser."""
    numeric, options = hyperparameter_flags()
    group = parser.add_argument_group(
        "hyper-parameters (defaults: the paper's Table 3; each applies to the algorithms named)"
    )
    for name, by_alg in numeric.items():
        defaults = ", ".join(f"{a} {v:g}" for a, v in by_alg.items())
        group.add_argument(flag(name), dest="hp_" + name, type=number,
                           default=argparse.SUPPRESS, metavar="X", help=f"default: {defaults}")
    for name, by_alg in options.items():
        defaults = ", ".join(f"{a} {v!r}" for a, v in by_alg.items())
        kind = option_kind(by_alg)
        help_text = f"static option; default: {defaults}".replace("%", "%%")
        if kind is bool:
            group.add_argument(flag(name), dest="hp_" + name,
                               action=argparse.BooleanOptionalAction,
                               default=argparse.SUPPRESS, help=help_text)
        else:
            group.add_argument(flag(name), dest="hp_" + name, type=kind,
                               default=argparse.SUPPRESS, metavar=kind.__name__.upper(),
                               help=help_text)


def chosen_hyperparameters(args: argparse.Namespace) -> dict:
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
        have = ", ".join(flag(n) for n in valid_numeric) or "none"
        opts = ", ".join(flag(n) for n in valid_options) or "none"
        raise CLIError(
            f"{', '.join(flag(n) for n in bad)} is not a hyper-parameter of {algorithm} "
            f"(its hyper-parameters: {have}; its options: {opts})"
        )
    return given
