"""Output files of the tune and compare commands: the compare directory, records, figures.

Every file is written atomically (:mod:`ieho_jax.util.files`): a reader (or an interrupted
run) sees the old file or the new one, never half of one.

A ``compare`` output directory holds ``config.json`` (the run's full configuration) and
``records/<algorithm>.json`` (one file per algorithm, written once its seed batch has
finished and been evaluated). Rerun with the same directory and the same configuration, a
comparison skips every finished record; a different configuration is an error. A
``config.json`` of the earlier flat format (no ``"format"`` key) is compared through the
caller's ``upgrade`` function and left as it is on disk.

matplotlib is imported only inside the functions that draw (from
:mod:`ieho_jax.report.figures`), so importing this module does not import it.
"""

from __future__ import annotations

import json
import os
import warnings
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from ieho_jax.report.tables import (
    GAIN_LABELS,
    fitness_label,
    objective_name,
    task_section,
    tuning_scenario,
)
from ieho_jax.util import schema
from ieho_jax.util.checks import differences_text, jsonable
from ieho_jax.util.errors import ParameterError
from ieho_jax.util.files import (
    FileWarning,
    atomic_write_json,
    check_out_dir,
    check_path_part,
    clean_temporaries,
    ensure_out_dir,
    out_path,
    save_figure,
    warn_file,
)
from ieho_jax.util.paper import display_name
from ieho_jax.util.schema import shortest_float32

#: Sub-directory of a compare output directory holding one JSON record per finished run.
RECORDS_DIR = "records"
#: File of a compare output directory holding its configuration (checked on resume).
CONFIG_FILE = "config.json"


# ----------------------------------------------------------------------------------------
# Compare directory: config and finished records


def json_round_trip(obj):
    """The value as it reads back from JSON (tuples -> lists, NumPy -> Python numbers)."""
    return json.loads(json.dumps(jsonable(obj)))


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


def read_config(path: str) -> dict:
    """A stored config.json as a dict; a one-line ValueError naming the file otherwise."""
    try:
        with open(path, encoding="utf-8") as f:
            old = json.load(f)
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else _one_line(exc)
        raise ValueError(f"cannot read {path}: {reason} (not a config this program wrote: "
                         "delete the directory or use another --out)") from None
    if not isinstance(old, dict):
        raise ValueError(f"cannot read {path}: it holds a JSON {type(old).__name__}, not the "
                         "config object this program writes (use another --out)")
    return old


def check_same_config(out: str, old: Mapping, config: Mapping, what: str) -> None:
    """ValueError naming what differs when a directory's stored config is not ``config``.

    Numbers an earlier version stored after a float32 round trip (0.8999999761581421) count
    as the value the user gave (0.9).
    """
    old = shortest_float32(json_round_trip(old))
    lacks = [k for k in config if k not in old]
    if lacks:
        raise ValueError(
            f"{os.path.join(out, CONFIG_FILE)} is not a whole {what} config (it lacks "
            f"{', '.join(lacks[:5])}{' ...' if len(lacks) > 5 else ''}): use another --out "
            "or delete it")
    if old != shortest_float32(config):
        diff, params = differences_text(old, config, 4)
        raise ParameterError(
            f"{out!r} holds a {what} with another configuration ({CONFIG_FILE} differs in "
            f"{diff}): use another --out or delete it", *params)


def check_same_precision(out: str, old: Mapping, config: Mapping) -> None:
    """ValueError when a directory written in one precision is resumed in the other (a config
    records ``"x64": true`` only when it was written with jax_enable_x64)."""
    was, now = bool(old.get("x64", False)), bool(config.get("x64", False))
    if was != now:
        name = {False: "float32", True: "float64 (jax_enable_x64)"}
        raise ValueError(f"{out!r} holds a run in {name[was]} and this run is in {name[now]}: "
                         "its records would mix precisions; resume it "
                         f"{'with' if was else 'without'} jax_enable_x64, or use another --out")


def compare_outputs(config: Mapping) -> list[str]:
    """Every path (relative to the compare directory) a comparison of ``config`` writes
    (ValueError for an algorithm or scenario name that would put a file elsewhere)."""
    names = [CONFIG_FILE, "records.json"]
    names += [f"{RECORDS_DIR}/{records_file(a)}" for a in config["algorithms"]]
    names += [f"{t}.{ext}" for t in ("table4", "table5", "ranksum") for ext in ("md", "csv")]
    scenarios = ["fixed_point"] + [s for s in config["scenarios"] if s != "fixed_point"]
    names += [scenario_figure_file(sc) for sc in scenarios]
    return names + ["fig7_convergence.png"]


_NUMBERED = {"fixed_point": "fig4", "scenario1": "fig5", "scenario2": "fig6"}


def records_file(algorithm: str) -> str:
    """``<algorithm>.json``, the file of an algorithm's records (checked to be a plain name)."""
    return check_path_part(algorithm, "algorithm name") + ".json"


def scenario_figure_file(scenario: str) -> str:
    """``fig<N>_<scenario>.png``, a scenario's trajectory figure (a plain name, checked)."""
    return f"{_NUMBERED.get(scenario, 'fig')}_{check_path_part(scenario, 'scenario name')}.png"


TUNE_OUTPUTS = ("result.json", "convergence.png", "trajectory.png")
#: The files of a multi-objective tune run (``tune --objectives``).
PARETO_OUTPUTS = ("pareto.json", "pareto.png")


# One schema per file kind: the finished record of one (algorithm, seed) of a comparison.
_SCENARIO_METRICS = schema.mapping(schema.one_of(schema.number(finite=False, optional=True),
                                                 schema.boolean))
_TABLE_METRICS = ("ise_x", "ise_y", "iae_x", "iae_y")


def check_compare_record(record, config: Mapping, algorithm: str) -> str | None:
    """What is wrong with one stored record of ``records/<algorithm>.json`` (None: nothing).

    Keys, types, finite numbers and shapes: the algorithm of the file, a seed of the
    comparison, one finite gain per tuned name, a finite fitness, a finite history of
    num_generations values and metrics of every evaluated scenario.
    """
    task = config.get("task") if isinstance(config.get("task"), Mapping) else {}
    tuned = task.get("tuned") or ["k1", "lam", "k2"]
    finite = schema.number()
    why = schema.fields(record, {
        "algorithm": schema.text([algorithm]),
        "seed": schema.integer(0),
        "best_gains": schema.sequence(finite, length=len(tuned)),
        "best_fitness": finite,
        "history": schema.sequence(finite, length=config.get("num_generations")),
        "metrics": schema.mapping(_SCENARIO_METRICS),
        "run_time_s": finite,
    }, {
        "tuned": lambda v: None if v == list(tuned) else f"is {v!r}, not {list(tuned)!r}",
        "batch_seeds": schema.sequence(schema.integer(0)),
        "batch_run_time_s": finite,
        "batch_compile_time_s": finite,
        "num_devices": schema.integer(1),
        "study_heldout": schema.integer(1),
        "study": schema.mapping(schema.mapping()),
        "controller": schema.text(),
    })
    if why:
        return why
    if record["seed"] not in config["seeds"]:
        return f"seed {record['seed']} is not a seed of this comparison"
    scenarios = ["fixed_point"] + [s for s in config["scenarios"] if s != "fixed_point"]
    for sc in scenarios:
        metrics = record["metrics"].get(sc)
        if not isinstance(metrics, Mapping):
            return f"metrics lacks {sc}"
        missing = [m for m in _TABLE_METRICS if not schema.is_number(metrics.get(m), False)]
        if missing:
            return f"metrics.{sc} lacks {', '.join(missing)}"
    return None


def _load_records(path: str) -> tuple[list, str | None]:
    """(entries, problem) of a records file: the JSON list, or [] and what is wrong."""
    try:
        with open(path, "rb") as f:
            data = f.read()
    except IsADirectoryError:
        raise ValueError(f"cannot read finished records {path}: it is a directory") from None
    except OSError as exc:
        raise ValueError(f"cannot read finished records {path}: "
                         f"{exc.strerror or exc}") from None
    if not data.strip():
        return [], "it is empty"
    try:
        batch = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        return [], f"not JSON ({_one_line(exc)[:80]}; truncated or overwritten?)"
    if not isinstance(batch, list):
        return [], f"it holds a JSON {type(batch).__name__}, not a list of records"
    return batch, None


def read_records_file(path: str, config: Mapping, algorithm: str) -> list[dict]:
    """The valid records of ``records/<algorithm>.json``; a FileWarning names the file and
    every entry left out (corrupt, or a seed stored twice), whose runs are then redone."""
    if not os.path.exists(path):
        return []
    batch, problem = _load_records(path)
    if problem:
        warn_file(f"{path}: {problem}; every run it held is redone")
        return []
    good, bad, seen = [], [], set()
    for i, record in enumerate(batch):
        why = check_compare_record(record, config, algorithm)
        if why is None and record["seed"] in seen:
            why = f"seed {record['seed']} again"
        if why:
            bad.append(f"entry {i} {why}")
            continue
        seen.add(record["seed"])
        good.append(dict(record))
    if bad:
        warn_file(f"{path}: left out {len(bad)} bad record(s) ({'; '.join(bad[:3])}"
                  f"{' ...' if len(bad) > 3 else ''}); their runs are redone")
    return good


def open_compare_dir(out: str, config: Mapping,
                     upgrade: Callable[[Mapping], Mapping] | None = None,
                     outputs: Sequence[str] | None = None) -> list[dict]:
    """Prepare a compare output directory; return the finished records found there.

    Checks first, creating nothing, that every file the comparison writes (``outputs``,
    default :func:`compare_outputs`) can be written. Writes ``config.json`` on first use.
    If the directory already holds a comparison with another configuration, raises
    ValueError naming what differs. A stored config of the earlier format (no ``"format"``
    key) is compared as ``upgrade(old)`` when ``upgrade`` is given (it returns the
    current-format config of that run, or raises ValueError); the file itself is not
    rewritten. Returns the valid records of ``config["algorithms"]`` and ``config["seeds"]``
    found in ``records/<algorithm>.json``; a corrupt file or record is reported
    (:class:`~ieho_jax.util.files.FileWarning`) and left out, so its runs are redone.
    """
    config = json_round_trip(config)
    check_out_dir(out, compare_outputs(config) if outputs is None else outputs)
    records_dir = os.path.join(out, RECORDS_DIR)
    config_path = os.path.join(out, CONFIG_FILE)
    if os.path.exists(config_path):
        old = read_config(config_path)
        if "format" not in old and callable(upgrade):
            try:
                old = json_round_trip(upgrade(shortest_float32(old)))
            except (ValueError, TypeError) as exc:
                raise ValueError(
                    f"cannot read the earlier-format {config_path}: {_one_line(exc)}"
                ) from None
        check_same_precision(out, old, config)
        check_same_config(out, old, config, "comparison")
    else:
        if os.path.isdir(records_dir) and os.listdir(records_dir):
            raise ValueError(f"{records_dir!r} holds records but {config_path!r} is missing "
                             "(it names the run they belong to: restore it, remove "
                             f"{records_dir!r} to redo those runs, or use another --out)")
        ensure_out_dir(out)
        atomic_write_json(config_path, config)
    os.makedirs(records_dir, exist_ok=True)
    clean_temporaries(records_dir)
    records = []
    for algorithm in config["algorithms"]:
        path = out_path(records_dir, records_file(algorithm), what="algorithm name")
        records += read_records_file(path, config, algorithm)
    return records


def save_records(out: str, algorithm: str, records: Sequence[Mapping],
                 config: Mapping | None = None) -> str:
    """Add an algorithm's finished records to ``records/<algorithm>.json`` (atomically).

    The file's other records are kept; with ``config`` only its valid records (a corrupt
    file or record is replaced by the new ones, never merged with them).
    """
    path = out_path(out, RECORDS_DIR, records_file(algorithm), what="algorithm name")
    if config is None:
        config = read_config(os.path.join(out, CONFIG_FILE))
    with warnings.catch_warnings():  # open_compare_dir reported the file's problems already
        warnings.simplefilter("ignore", FileWarning)
        existing = read_records_file(path, json_round_trip(config), algorithm)
    seeds = {r["seed"] for r in records}
    merged = [r for r in existing if r["seed"] not in seeds] + list(records)
    merged.sort(key=lambda r: r["seed"])
    atomic_write_json(path, merged)
    return path


# ----------------------------------------------------------------------------------------
# Figures


def write_compare_figures(out: str, records: Sequence[Mapping], summary: Mapping,
                          config: Mapping, trajectories: Mapping[str, Any]) -> list[str]:
    """Figs. 4-7 equivalents. trajectories: scenario -> Trajectory of the representative
    winners, columns in config["algorithms"] order."""
    from ieho_jax.report import figures

    algorithms = [a for a in config["algorithms"] if a in summary["representative"]]
    labels = [f"{display_name(a)} (seed {summary['representative'][a]})" for a in algorithms]
    disturbance = task_section(config).get("disturbance")
    paths = []
    for sc, traj in trajectories.items():
        if sc == "fixed_point":
            fig = figures.fixed_point_figure(traj, labels, disturbance)
        else:
            fig = figures.tracking_figure(traj, labels, sc, disturbance)
        path = out_path(out, scenario_figure_file(sc))
        save_figure(fig, path)
        paths.append(path)
    histories = {
        display_name(a): np.asarray([r["history"] for r in records if r["algorithm"] == a])
        for a in algorithms
    }
    fig = figures.convergence_figure(
        histories,
        f"Fitness evolution on {tuning_scenario(config)} ({objective_name(config)} "
        f"objective, P = {config['population_size']}, {len(config['seeds'])} seeds)",
        fitness_label(config),
    )
    path = os.path.join(out, "fig7_convergence.png")
    save_figure(fig, path)
    paths.append(path)
    return paths


def write_tune_outputs(out: str, result: Mapping, trajectory) -> list[str]:
    """result.json, convergence.png and trajectory.png of a tune run."""
    from ieho_jax.report import figures

    ensure_out_dir(out)
    paths = []
    path = os.path.join(out, "result.json")
    atomic_write_json(path, result)
    paths.append(path)
    name = display_name(result["algorithm"])
    cfg = result["config"]
    disturbance = task_section(cfg).get("disturbance")
    objective = result["objective"]
    if isinstance(objective, Mapping):
        objective = objective["name"]
    fig = figures.convergence_figure(
        {name: result["history"]},
        f"{name} tuning on {result['scenario']} ({objective} objective, "
        f"P = {cfg['population_size']}, seed {result['seed']})",
        fitness_label(cfg),
    )
    path = os.path.join(out, "convergence.png")
    save_figure(fig, path)
    paths.append(path)
    tuned = result.get("tuned", ["k1", "lam", "k2"])
    values = ", ".join(f"{GAIN_LABELS.get(n, n)}={float(v):.4g}"
                       for n, v in zip(tuned, result["best_gains"]))
    label = f"{name}: {values}"
    if result["scenario"] == "fixed_point":
        fig = figures.fixed_point_figure(trajectory, [label], disturbance)
    else:
        fig = figures.tracking_figure(trajectory, [label], result["scenario"], disturbance)
    path = os.path.join(out, "trajectory.png")
    save_figure(fig, path)
    paths.append(path)
    return paths


def write_pareto_outputs(out: str, result: Mapping) -> list[str]:
    """pareto.json (the :class:`~ieho_jax.tuning.pareto.ParetoResult` as a dict) and
    pareto.png (its front, :func:`~ieho_jax.report.figures.front_figure`) of a
    multi-objective tune run."""
    from ieho_jax.report import figures

    ensure_out_dir(out)
    path = os.path.join(out, "pareto.json")
    atomic_write_json(path, result)
    paths = [path]
    names = result["objectives"]
    label = f"{display_name(result['algorithm'])} {result['controller']}"
    cons = ", ".join(f"{k} <= {v:g}" for k, v in (result.get("constraints") or {}).items())
    fig = figures.front_figure(
        {label: result["metrics"]}, names,
        f"Pareto set on {result['scenario']}\n({result['objective']} objective options"
        f"{', ' + cons if cons else ''}; P = {result['config']['population_size']}, "
        f"G = {result['config']['num_generations']}, seed {result['seed']})",
        {label: result["hypervolume"]})
    path = os.path.join(out, "pareto.png")
    save_figure(fig, path)
    paths.append(path)
    return paths
