"""What the commands share: errors, number and name parsing, progress, and the generated flags.

* The **task flags** (``--scenario``, ``--controller``, ``--tune``, ``--bounds``, ``--dt`` ...)
  are generated from the declared settings of :class:`~ieho_jax.Task` (and of ensemble
  objectives): :func:`task_flags`; :func:`add_task_flags` adds the ones a command uses and
  :func:`task_kwargs` turns the parsed flags back into :func:`~ieho_jax.sim.task.make_task`
  keyword arguments. A new setting gets its flag without editing this module. Choices are
  read from the registries when the parser is built.
* **Errors** of the API name their parameters as data
  (:class:`~ieho_jax.util.errors.ParameterError`); :func:`flag_spellings` maps each parameter
  to the command's flag, and the message is rendered with those spellings (no message text
  is rewritten).
* The **hyper-parameter flags** (``--gamma``, ``--w``, ``--num-clans`` ...) are generated from
  the optimiser registry: :func:`hyperparameter_flags`.

Nothing here imports the tuning or report modules: ``--help`` stays fast.
"""

from __future__ import annotations

import argparse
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

    # None: the default (P = 400, G = 60; a restart algorithm's λ0 = 4 + ⌊3 ln D⌋)
    parser.add_argument("--population-size", type=int, default=None,
                        help=f"P (default {DEFAULT_POPULATION_SIZE}; ipop-cmaes / bipop-cmaes: "
                        "the first run's population, default 4 + 3 ln D)")
    parser.add_argument("--num-generations", type=int, default=None,
                        help=f"G (default {DEFAULT_NUM_GENERATIONS})")
    parser.add_argument("--max-evaluations", type=int, default=None, metavar="N",
                        help="evaluation budget: required by ipop-cmaes / bipop-cmaes (the "
                        "total over all restarts); for the other algorithms G = N // P")
    add_backend_flag(parser)


def add_backend_flag(parser: argparse.ArgumentParser) -> None:
    """--backend: how rollouts run (the lax.scan or the Pallas kernel)."""
    from ieho_jax.sim.kernel import BACKENDS, DEFAULT_BACKEND

    parser.add_argument("--backend", type=str.lower, choices=BACKENDS, default=DEFAULT_BACKEND,
                        help="rollouts by xla (one lax.scan over time steps), pallas (the whole "
                             "time loop in one Pallas kernel; off a GPU in interpret mode, "
                             f"slow) or auto: pallas on a GPU, xla elsewhere (default "
                             f"{DEFAULT_BACKEND})")


# ----------------------------------------------------------------------------------------
# Task flags, generated from the declared settings


class TaskFlag(NamedTuple):
    """One task option on the command line, generated from its declaration.

    name: the make_task keyword, also the argparse dest; flag: its spelling; spec: the
    setting's :class:`~ieho_jax.util.settings.Flag` (kind, nargs, choices, help, group);
    setting: its :class:`~ieho_jax.util.settings.Setting` (None for an alias such as
    --literal-k2-sign); default: make_task's default (for the help).
    """

    name: str
    flag: str
    spec: Any
    setting: Any
    default: Any


_AUTO_KINDS = {float: "number", int: "int", str: "str"}


def _auto_flag(default):
    """The Flag of a setting declared ``flag="auto"``: typed by its default (None: no flag)."""
    from ieho_jax.util.settings import Flag

    if isinstance(default, bool):
        return Flag(kind="off" if default else "on")
    kind = _AUTO_KINDS.get(type(default))
    return Flag(kind=kind) if kind else None


def task_flags() -> tuple[TaskFlag, ...]:
    """Every task option that has a flag: the settings of :class:`~ieho_jax.Task`, its aliases
    and the settings of ensemble objectives (:class:`~ieho_jax.sim.ensemble.Ensemble`), in
    declaration order; read from the declarations, so a new setting gets its flag."""
    from ieho_jax.sim.ensemble import Ensemble
    from ieho_jax.sim.task import ALIAS_FLAGS, Task
    from ieho_jax.util.settings import fields_of

    out = []
    for fields, group in ((fields_of(Task), None), (fields_of(Ensemble), "objective")):
        for f in fields:
            spec = _auto_flag(f.default) if f.setting.flag == "auto" else f.setting.flag
            if spec is None:
                continue
            if group is not None:  # an objective's settings are flags of the objective group
                spec = spec._replace(group=group)
            out.append(TaskFlag(f.name, spec.spelling or flag(f.name), spec, f.setting,
                                f.default))
    for name, spec in ALIAS_FLAGS.items():
        out.append(TaskFlag(name, spec.spelling or flag(name), spec, None, None))
    return tuple(out)


def task_flag_names() -> tuple[str, ...]:
    """The names of every task option with a flag."""
    return tuple(f.name for f in task_flags())


def simulate_flag_names() -> tuple[str, ...]:
    """simulate: one rollout with given values, so the task's model and simulation flags
    without the objective's (and --dt is the step: no --eval-dt)."""
    return tuple(f.name for f in task_flags()
                 if f.spec.group == "task" and f.name != "eval_dt")


_GROUP_TITLES = {
    "task": "task (model, simulation and what is tuned)",
    "objective": "objective (how candidate gains are scored)",
}


def _value(x):
    return x() if callable(x) else x


def _shown(v) -> str:
    if v is None:
        return "none"
    if isinstance(v, tuple):
        return " ".join(_shown(x) for x in v)
    return f"{v:g}" if isinstance(v, float) else str(v)


def _default_text(f: TaskFlag, default) -> str:
    if f.setting is not None and f.setting.follows == "objective":
        from ieho_jax.sim.objectives import OBJECTIVES

        per = ", ".join(f"{n}: {_shown(o.defaults[f.name])}" for n, o in OBJECTIVES.items()
                        if f.name in o.defaults)
        if f.default is None:
            return f"default: the objective's; {per}"
        own = _shown(default if default is not None else f.default)
        return f"default {own}" + (f"; objectives that set it: {per}" if per else "")
    if default is None or f.spec.kind in ("on", "off"):
        return ""
    return f"default {default:g}" if isinstance(default, float) else f"default {default}"


def _help(f: TaskFlag, default) -> str:
    if f.spec.help is not None:
        text = _value(f.spec.help)
        if f.setting is not None and f.setting.follows == "objective":
            text = f"{text} ({_default_text(f, default)})"
        return text
    unit = f", {f.setting.unit}" if f.setting is not None and f.setting.unit else ""
    default_text = _default_text(f, default)
    return f"{f.setting.doc}{unit}" + (f" ({default_text})" if default_text else "")


def _argparse_kwargs(f: TaskFlag) -> dict:
    kind, spec = f.spec.kind, f.spec
    if kind == "on":
        return {"action": "store_const", "const": True, "default": None}
    if kind == "off":
        return {"action": "store_const", "const": False, "default": None}
    kw: dict = {"default": None}
    if kind == "pairs":
        kw.update(type=_named_numbers(spec.metavar or "NAME=LO,HI", 2), action="append")
    elif kind == "factors":
        kw.update(type=_named_numbers(spec.metavar or "NAME=FACTOR", 1), action="append")
    elif kind == "words":
        kw.update(type=_named_word(spec.metavar or "NAME=WORD", _value(spec.choices)),
                  action="append")
    else:
        kw["type"] = {"number": number, "numbers": number, "int": int, "str": str,
                      "names": names}[kind]
    if spec.nargs is not None:
        kw["nargs"] = spec.nargs
    if spec.metavar is not None:
        kw["metavar"] = spec.metavar
    if spec.choices is not None and kind != "words":  # words: checked by their type
        kw["choices"] = _value(spec.choices)
    return kw


def add_task_flags(parser: argparse.ArgumentParser, *, include: tuple[str, ...] | None = None,
                   defaults: dict[str, Any] | None = None,
                   rename: dict[str, str] | None = None,
                   notes: dict[str, str] | None = None) -> None:
    """Add the task flags named in ``include`` (default: all; in declaration order).

    defaults: {name: value} this command uses instead of make_task's (simulate's --dt).
    rename: {name: flag} respellings (compare's ``{"scenario": "--tuning-scenario"}``).
    notes: {name: text} put before a flag's help.
    """
    flags = task_flags()
    known = {f.name for f in flags}
    include = tuple(known) if include is None else include
    unknown = sorted(set(include) - known)
    if unknown:
        raise ValueError(f"unknown task flag(s) {unknown}")
    defaults, rename, notes = dict(defaults or {}), dict(rename or {}), dict(notes or {})
    groups: dict[str, Any] = {}
    for f in flags:
        if f.name not in include:
            continue
        if f.spec.group not in groups:
            groups[f.spec.group] = parser.add_argument_group(_GROUP_TITLES[f.spec.group])
        kw = _argparse_kwargs(f)
        default = defaults.get(f.name, f.default)
        if f.name in defaults:
            kw["default"] = defaults[f.name]
        help_text = _help(f, default)
        if f.name in notes:
            help_text = f"{notes[f.name]}; {help_text}"
        groups[f.spec.group].add_argument(rename.get(f.name, f.flag), dest=f.name,
                                          help=help_text.replace("%", "%%"), **kw)


def task_kwargs(args: argparse.Namespace) -> dict:
    """make_task keyword arguments from the parsed task flags: the ones given (or set by the
    command's own default); repeated NAME=... flags as a dict, lists as tuples."""
    out: dict = {}
    for f in task_flags():
        value = getattr(args, f.name, None)
        if value is None:
            continue
        if f.spec.kind in ("pairs", "factors", "words"):  # NAME=... flags: a dict
            named: dict = {}
            for name, v in value:
                if name in named:
                    raise CLIError(f"{f.flag} {name} given twice")
                named[name] = v
            value = named
        elif isinstance(value, list):
            value = tuple(value)
        out[f.name] = value
    return out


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


def _named_word(metavar: str, words) -> Callable[[str], tuple]:
    """An argparse type for ``NAME=WORD`` with WORD one of ``words`` (any case)."""

    def parse(text: str) -> tuple:
        name, sep, word = text.partition("=")
        name, word = name.strip(), word.strip().lower()
        if not sep or not name or word not in words:
            raise argparse.ArgumentTypeError(f"expected {metavar} with {' or '.join(words)}, "
                                             f"got {text!r}")
        return name, word

    return parse


# ----------------------------------------------------------------------------------------
# Hyper-parameter flags, generated from the optimiser registry


def hyperparameter_flags() -> tuple[dict, dict]:
    """From the optimiser registry: ({numeric name: {algorithm: default}},
    {static option name: {algorithm: default}}) over every registered algorithm."""
    import inspect

    from ieho_jax.optimizers import OPTIMIZERS

    numeric: dict = {}
    options: dict = {}
    for algorithm, factory in OPTIMIZERS.items():
        defaults = factory(400, 3).default_params  # the names and defaults only: not run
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
