"""Files and terminal output of the tune/compare commands (with cli.py, the only I/O).

Every file is written atomically: to a temporary file in the same directory, then
``os.replace`` — a reader (or an interrupted run) sees the old file or the new one, never
half of one.

A ``compare`` output directory holds ``config.json`` (the run's full configuration) and
``records/<algorithm>.json`` (one file per algorithm, written once its seed batch has
finished and been evaluated). Rerun with the same directory and the same configuration, a
comparison skips every finished record; a different configuration is an error.
"""

from __future__ import annotations

import csv
import io as _io
import json
import math
import os
import sys
import tempfile
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from ieho_jax.paper import TABLE4, TABLE5, TABLE5_METRICS, display_name

RECORDS_DIR = "records"
CONFIG_FILE = "config.json"


# ----------------------------------------------------------------------------------------
# Atomic writes


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_bytes(path: str, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temporary file in the same directory and os.replace."""
    directory = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(dir=directory, prefix=f".{os.path.basename(path)}.", suffix=".tmp")
    try:
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the usual permissions
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def atomic_write_text(path: str, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str, obj: Any) -> None:
    atomic_write_text(path, json.dumps(obj, indent=1, allow_nan=True) + "\n")


def save_figure(fig, path: str, dpi: int = 120) -> None:
    """Render a matplotlib Figure to PNG and write it atomically."""
    buf = _io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    atomic_write_bytes(path, buf.getvalue())


def ensure_out_dir(path: str) -> str:
    """Create ``path`` if needed and check that files can be written there (ValueError if not)."""
    try:
        os.makedirs(path, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as exc:
        reason = exc.strerror or str(exc)
        raise ValueError(f"cannot write to output directory {path!r}: {reason}") from None
    return path


def _clean_temporaries(directory: str) -> None:
    """Remove temporary files an interrupted atomic write left behind."""
    if not os.path.isdir(directory):
        return
    for name in os.listdir(directory):
        if name.startswith(".") and name.endswith(".tmp"):
            try:
                os.unlink(os.path.join(directory, name))
            except OSError:
                pass


# ----------------------------------------------------------------------------------------
# Progress


class ProgressBar:
    """A tqdm bar over generations on stderr; call it as ``bar(done, total, best_fitness)``."""

    def __init__(self, desc: str = "tuning"):
        self.desc = desc
        self.bar = None

    def __call__(self, done: int, total: int, best: float) -> None:
        from tqdm.auto import tqdm

        if self.bar is None:
            self.bar = tqdm(total=total, desc=self.desc, unit="gen", file=sys.stderr,
                            dynamic_ncols=True)
        self.bar.update(done - self.bar.n)
        self.bar.set_postfix_str(f"best fitness {best:.6g}")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


# ----------------------------------------------------------------------------------------
# Compare directory: config and finished records


def _normalise(obj):
    return json.loads(json.dumps(obj))


def _differences(old: Mapping, new: Mapping, prefix: str = "") -> list[str]:
    out = []
    for k in sorted(set(old) | set(new)):
        a, b = old.get(k, "<missing>"), new.get(k, "<missing>")
        if isinstance(a, Mapping) and isinstance(b, Mapping):
            out += _differences(a, b, f"{prefix}{k}.")
        elif a != b:
            out.append(f"{prefix}{k} ({a!r} there, {b!r} now)")
    return out


def open_compare_dir(out: str, config: Mapping) -> list[dict]:
    """Prepare a compare output directory; return the finished records found there.

    Writes ``config.json`` on first use. If the directory already holds a comparison with
    another configuration, raises ValueError naming what differs.
    """
    ensure_out_dir(out)
    records_dir = os.path.join(out, RECORDS_DIR)
    config_path = os.path.join(out, CONFIG_FILE)
    config = _normalise(config)
    if os.path.exists(config_path):
        try:
            with open(config_path, encoding="utf-8") as f:
                old = json.load(f)
        except (OSError, json.JSONDecodeError) as exc:
            raise ValueError(f"cannot read {config_path}: {exc}") from None
        if old != config:
            diff = _differences(old, config)
            raise ValueError(
                f"{out!r} holds a comparison with another configuration (differs in "
                f"{'; '.join(diff[:4])}{' ...' if len(diff) > 4 else ''}): use another --out "
                "or delete it"
            )
    else:
        if os.path.isdir(records_dir) and os.listdir(records_dir):
            raise ValueError(f"{records_dir!r} holds records but {config_path!r} is missing")
        atomic_write_json(config_path, config)
    os.makedirs(records_dir, exist_ok=True)
    _clean_temporaries(records_dir)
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
            raise ValueError(f"cannot read finished records {path}: {exc}") from None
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
# Tables


def _g(v) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "–"
    return f"{v:.5g}"


def _iqr(cell: Mapping) -> str:
    return f"{_g(cell['median'])} [{_g(cell['q25'])}, {_g(cell['q75'])}]"


def _csv(rows: Iterable[Sequence], header: Sequence[str]) -> str:
    buf = _io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for row in rows:
        w.writerow(["" if v is None else v for v in row])
    return buf.getvalue()


def _md(header: Sequence[str], rows: Iterable[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def _run_description(config: Mapping) -> str:
    return (
        f"tuned on {config['tuning_scenario']} with the {config['objective']!r} objective, "
        f"P = {config['population_size']}, G = {config['num_generations']}, tuning dt = "
        f"{config['dt']:g} s, T = {config['T']:g} s; metrics re-evaluated at dt = "
        f"{config['eval_dt']:g} s"
    )


def _representative_note(config: Mapping) -> str:
    s = len(config["seeds"])
    return (
        f"\"ours\" is the winner of each algorithm's median seed (the seed whose tuning "
        f"fitness ranks {(s + 1) // 2} of {s}, best first: the lower median; seed shown); "
        f"\"median [IQR]\" is the median [25th, 75th percentile] over all {s} seeds"
    )


GAIN_LABELS = {"k1": "k1", "lam": "λ", "k2": "k2", "fitness": "fitness"}
METRIC_LABELS = {"c_t": "C_T (s)", "ise_x": "ISE_x", "ise_y": "ISE_y", "iae_x": "IAE_x",
                 "iae_y": "IAE_y"}


def table4(summary: Mapping, config: Mapping) -> tuple[str, str]:
    """(Markdown, CSV) of the gains found, ours beside the paper's Table 4."""
    header = ["Algorithm", "seed"]
    for q in ("k1", "lam", "k2"):
        header += [f"{GAIN_LABELS[q]} ours", f"{GAIN_LABELS[q]} median [IQR]",
                   f"{GAIN_LABELS[q]} paper"]
    header += ["fitness ours", "fitness median [IQR]"]
    rows, csv_rows = [], []
    for a in config["algorithms"]:
        if a not in summary["gains"]:
            continue
        g = summary["gains"][a]
        paper = TABLE4.get(a)
        row = [display_name(a), str(summary["representative"][a])]
        for i, q in enumerate(("k1", "lam", "k2")):
            row += [_g(g[q]["ours"]), _iqr(g[q]), _g(paper[i]) if paper else "–"]
            csv_rows.append([a, q, summary["representative"][a], g[q]["ours"], g[q]["median"],
                             g[q]["q25"], g[q]["q75"], paper[i] if paper else None])
        row += [_g(g["fitness"]["ours"]), _iqr(g["fitness"])]
        f = g["fitness"]
        csv_rows.append([a, "fitness", summary["representative"][a], f["ours"], f["median"],
                         f["q25"], f["q75"], None])
        rows.append(row)
    md = (
        "# Table 4 — STSM gains (k1, λ, k2) found by each algorithm\n\n"
        f"Ours: {_run_description(config)}. {_representative_note(config)}. Fitness is the "
        f"tuning objective at the tuning dt. Paper: Oultiligh et al., Table 4 (their "
        "simulation settings are not fully published, so the numbers cannot match exactly; "
        "on this model the paper objective keeps improving towards the upper bounds of k1 "
        "and λ, MODEL.md §9).\n\n" + _md(header, rows)
    )
    csv_text = _csv(csv_rows, ["algorithm", "quantity", "representative_seed", "ours",
                               "median", "q25", "q75", "paper"])
    return md, csv_text


def table5(summary: Mapping, config: Mapping) -> tuple[str, str]:
    """(Markdown, CSV) of C_T, ISE and IAE per scenario, ours beside the paper's Table 5."""
    algorithms = [a for a in config["algorithms"] if a in summary["gains"]]
    parts = [
        "# Table 5 — tracking errors and computation time of the tuned controllers\n\n"
        f"Ours: {_run_description(config)}. {_representative_note(config)}. C_T is our "
        "tuning time per seed (the batched run of all seeds divided by their number, "
        "compilation excluded, on this machine) — the paper's C_T is a MATLAB/Simulink time "
        "and not comparable. ISE in m² s, IAE in m s, over the whole run with the "
        "disturbance pulses on. Paper: Oultiligh et al., Table 5 (no fixed-point values "
        "published).\n"
    ]
    csv_rows = []
    for sc, per_alg in summary["scenarios"].items():
        header = ["Performance"]
        for a in algorithms:
            name = display_name(a)
            header += [f"{name} ours", f"{name} median [IQR]", f"{name} paper"]
        rows = []
        for metric in TABLE5_METRICS:
            row = [METRIC_LABELS[metric]]
            for a in algorithms:
                cell = per_alg[a][metric]
                paper = TABLE5.get(sc, {}).get(a, {}).get(metric)
                row += [_g(cell["ours"]), _iqr(cell), _g(paper)]
                csv_rows.append([sc, a, metric, summary["representative"][a], cell["ours"],
                                 cell["median"], cell["q25"], cell["q75"], paper])
            rows.append(row)
        parts.append(f"\n## {sc}\n\n" + _md(header, rows))
    csv_text = _csv(csv_rows, ["scenario", "algorithm", "metric", "representative_seed",
                               "ours", "median", "q25", "q75", "paper"])
    return "".join(parts), csv_text


def ranksum_table(summary: Mapping, config: Mapping) -> tuple[str, str]:
    """(Markdown, CSV) of the two-sided Mann-Whitney U (rank-sum) tests."""
    tests = summary["ranksum"]
    s = len(config["seeds"])
    header = ["quantity", "reference", "other", "reference median", "other median", "U", "p"]
    rows = [[t["quantity"], display_name(t["reference"]), display_name(t["other"]),
             _g(t["reference_median"]), _g(t["other_median"]), _g(t["U"]), _g(t["p_value"])]
            for t in tests]
    md = (
        "# Rank-sum tests of IEHO against each other algorithm\n\n"
        f"Two-sided Mann-Whitney U tests (scipy.stats.mannwhitneyu) over {s} seeds per "
        "algorithm: lower is better for every quantity; p is the probability of a rank "
        "separation at least this large if both algorithms' results came from the same "
        f"distribution. With {s} seeds each, the smallest attainable p is "
        f"{_g(2 / math.comb(2 * s, s))}. {_run_description(config)}.\n\n" + _md(header, rows)
    )
    csv_text = _csv(
        [[t["quantity"], t["reference"], t["other"], t["reference_median"], t["other_median"],
          t["n_reference"], t["n_other"], t["U"], t["p_value"]] for t in tests],
        ["quantity", "reference", "other", "reference_median", "other_median", "n_reference",
         "n_other", "U", "p_value"],
    )
    return md, csv_text


def fitness_label(config: Mapping) -> str:
    """Axis label of the tuning fitness for a run config."""
    if config.get("rho"):
        return f"best-so-far fitness ISE_x + ISE_y + {config['rho']:g}·effort"
    return "best-so-far fitness ISE_x + ISE_y (m² s)"


def write_compare_tables(out: str, summary: Mapping, config: Mapping) -> list[str]:
    """table4/table5/ranksum as .md and .csv; returns the paths written."""
    paths = []
    for name, fn in (("table4", table4), ("table5", table5), ("ranksum", ranksum_table)):
        md, csv_text = fn(summary, config)
        for ext, text in (("md", md), ("csv", csv_text)):
            path = os.path.join(out, f"{name}.{ext}")
            atomic_write_text(path, text)
            paths.append(path)
    return paths


# ----------------------------------------------------------------------------------------
# Figures


def write_compare_figures(out: str, records: Sequence[Mapping], summary: Mapping,
                          config: Mapping, trajectories: Mapping[str, Any]) -> list[str]:
    """Figs. 4-7 equivalents. trajectories: scenario -> Trajectory of the representative
    winners, columns in config["algorithms"] order."""
    from ieho_jax import plotting

    algorithms = [a for a in config["algorithms"] if a in summary["representative"]]
    labels = [f"{display_name(a)} (seed {summary['representative'][a]})" for a in algorithms]
    disturbance = config.get("disturbance")
    paths = []
    numbered = {"fixed_point": "fig4", "scenario1": "fig5", "scenario2": "fig6"}
    for sc, traj in trajectories.items():
        if sc == "fixed_point":
            fig = plotting.fixed_point_figure(traj, labels, disturbance)
        else:
            fig = plotting.tracking_figure(traj, labels, sc, disturbance)
        path = os.path.join(out, f"{numbered.get(sc, 'fig')}_{sc}.png")
        save_figure(fig, path)
        paths.append(path)
    histories = {
        display_name(a): np.asarray([r["history"] for r in records if r["algorithm"] == a])
        for a in algorithms
    }
    fig = plotting.convergence_figure(
        histories,
        f"Fitness evolution on {config['tuning_scenario']} ({config['objective']} objective, "
        f"P = {config['population_size']}, {len(config['seeds'])} seeds)",
        fitness_label(config),
    )
    path = os.path.join(out, "fig7_convergence.png")
    save_figure(fig, path)
    paths.append(path)
    return paths


def write_tune_outputs(out: str, result: Mapping, trajectory) -> list[str]:
    """result.json, convergence.png and trajectory.png of a tune run."""
    from ieho_jax import plotting

    paths = []
    path = os.path.join(out, "result.json")
    atomic_write_json(path, result)
    paths.append(path)
    name = display_name(result["algorithm"])
    cfg = result["config"]
    fig = plotting.convergence_figure(
        {name: result["history"]},
        f"{name} tuning on {result['scenario']} ({result['objective']} objective, "
        f"P = {cfg['population_size']}, seed {result['seed']})",
        fitness_label(cfg),
    )
    path = os.path.join(out, "convergence.png")
    save_figure(fig, path)
    paths.append(path)
    k1, lam, k2 = result["best_gains"]
    label = f"{name}: k1={k1:.4g}, λ={lam:.4g}, k2={k2:.3g}"
    if result["scenario"] == "fixed_point":
        fig = plotting.fixed_point_figure(trajectory, [label], cfg.get("disturbance"))
    else:
        fig = plotting.tracking_figure(trajectory, [label], result["scenario"],
                                       cfg.get("disturbance"))
    path = os.path.join(out, "trajectory.png")
    save_figure(fig, path)
    paths.append(path)
    return paths
