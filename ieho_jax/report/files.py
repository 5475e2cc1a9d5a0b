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
from ieho_jax.util.checks import differences, jsonable
from ieho_jax.util.files import (
    atomic_write_json,
    clean_temporaries,
    ensure_out_dir,
    save_figure,
)
from ieho_jax.util.paper import display_name

#: Sub-directory of a compare output directory holding one JSON record per finished run.
RECORDS_DIR = "records"
#: File of a compare output directory holding its configuration (checked on resume).
CONFIG_FILE = "config.json"


# ----------------------------------------------------------------------------------------
# Compare directory: config and finished records


def _normalise(obj):
    """The value as it reads back from JSON (tuples -> lists, NumPy -> Python numbers)."""
    return json.loads(json.dumps(jsonable(obj)))


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


def read_config(path: str) -> dict:
    """A stored config.json as a dict; a one-line ValueError naming the file otherwise."""
    try:
        with open(path, encoding="utf-8") as f:
            old = json.load(f)
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"cannot read {path}: {_one_line(exc)}") from None
    if not isinstance(old, dict):
        raise ValueError(f"cannot read {path}: not a JSON object")
    return old


def check_same_config(out: str, old: Mapping, config: Mapping, what: str) -> None:
    """ValueError naming what differs when a directory's stored config is not ``config``."""
    if old != config:
        diff = differences(old, config)
        raise ValueError(
            f"{out!r} holds a {what} with another configuration (differs in "
            f"{'; '.join(diff[:4])}{' ...' if len(diff) > 4 else ''}): use another --out "
            "or delete it"
        )


def open_compare_dir(out: str, config: Mapping,
                     upgrade: Callable[[Mapping], Mapping] | None = None) -> list[dict]:
    """Prepare a compare output directory; return the finished records found there.

    Writes ``config.json`` on first use. If the directory already holds a comparison with
    another configuration, raises ValueError naming what differs. A stored config of the
    earlier format (no ``"format"`` key) is compared as ``upgrade(old)`` when ``upgrade`` is
    given (it returns the current-format config of that run, or raises ValueError); the file
    itself is not rewritten. Returns the records of ``config["algorithms"]`` and
    ``config["seeds"]`` found in ``records/*.json``.
    """
    ensure_out_dir(out)
    records_dir = os.path.join(out, RECORDS_DIR)
    config_path = os.path.join(out, CONFIG_FILE)
    config = _normalise(config)
    if os.path.exists(config_path):
        old = read_config(config_path)
        if "format" not in old and callable(upgrade):
            try:
                old = _normalise(upgrade(old))
            except ValueError as exc:
                raise ValueError(
                    f"cannot read the earlier-format {config_path}: {_one_line(exc)}"
                ) from None
        check_same_config(out, old, config, "comparison")
    else:
        if os.path.isdir(records_dir) and os.listdir(records_dir):
            raise ValueError(f"{records_dir!r} holds records but {config_path!r} is missing")
        atomic_write_json(config_path, config)
    os.makedirs(records_dir, exist_ok=True)
    clean_temporaries(records_dir)
    records = []
    wanted = set(config["algorithms"])
    for name in sorted(os.listdir(records_dir)):
        if not name.endswith(".json") or name.startswith("."):
            continue
        path = os.path.join(records_dir, name)
        try:
            with open(path, encoding="utf-8") as f:
                batch = json.load(f)
        except (OSError, json.JSONDecodeError) as exc:
            raise ValueError(f"cannot read finished records {path}: {_one_line(exc)}") from None
        records += [r for r in batch if r.get("algorithm") in wanted
                    and r.get("seed") in config["seeds"]]
    return records


def save_records(out: str, algorithm: str, records: Sequence[Mapping]) -> str:
    """Add an algorithm's finished records to ``records/<algorithm>.json`` (atomically)."""
    path = os.path.join(out, RECORDS_DIR, f"{algorithm}.json")
    existing = []
    if os.path.exists(path):
        with open(path, encoding="utf-8") as f:
            existing = json.load(f)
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
    numbered = {"fixed_point": "fig4", "scenario1": "fig5", "scenario2": "fig6"}
    for sc, traj in trajectories.items():
        if sc == "fixed_point":
            fig = figures.fixed_point_figure(traj, labels, disturbance)
        else:
            fig = figures.tracking_figure(traj, labels, sc, disturbance)
        path = os.path.join(out, f"{numbered.get(sc, 'fig')}_{sc}.png")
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
