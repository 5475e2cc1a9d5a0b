"""Output files of a controller study (``ieho-jax compare --controllers ...``).

A study directory holds ``config.json`` (the study's config: controllers, added kinematic
constants, held-out size and every controller's compare config) and one compare directory
per controller (``<controller>/config.json`` and ``<controller>/records/*.json``, written as
each batch finishes, with the study evaluation inside each record): rerun with the same
directory and configuration, a study skips every finished run. The tables and figures are
written (atomically) at the top:

* ``study_table.md/.csv`` — median [IQR] over seeds of every quantity per (algorithm,
  controller), ranked by the re-evaluated tuning fitness where there is one: the tuning
  fitness (the best of the noisy evaluations) beside the winner re-evaluated on fresh noise;
  ISE, IAE, peak error after 15 s, effort, ρ·effort, chattering per second (total variation
  of the torques / T) beside its noise-free value, and peak torque on the fixed point and
  each scenario; the same (plus the fitness, split into ISE and ρ·effort) averaged over the
  held-out robust ensemble; the count of runs whose winner is on a bound, per parameter;
* ``study_gains.md/.csv`` — the tuned values;
* ``study_paired.md/.csv`` — paired Wilcoxon signed-rank tests between controllers at the
  same algorithm over the held-out realisations (which controller is better), with the mean
  difference, its 95 % interval and the win counts;
* ``study_ranksum.md/.csv`` — Mann-Whitney U tests over the optimiser seeds between
  controllers at the same algorithm: a reproducibility check;
* ``fig_controllers_<scenario>.png`` — trajectories and torques of the representative winners
  (one figure per algorithm on the last evaluation scenario, scenario 2 by default); the
  torque panels are scaled by the steady part (t >= 1 s), the start transient clipped and
  named above the panel;
* ``fig_heldout_boxplot.png`` — the held-out fitness distribution per controller (m² s, one
  y range for every algorithm's panel);
* ``fig_ise_effort.png`` — ISE against effort of every winner on the tuning scenario (linear
  axes unless a quantity spans more than a factor 20).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence

from ieho_jax.report.files import (
    CONFIG_FILE,
    RECORDS_DIR,
    check_same_config,
    check_same_precision,
    json_round_trip,
    open_compare_dir,
    read_config,
    records_file,
    save_records,
)
from ieho_jax.report.tables import ranksum_note, run_description
from ieho_jax.report.text import csv_table, markdown_table, median_iqr_text, number_text
from ieho_jax.tuning import study as _study
from ieho_jax.util import schema
from ieho_jax.util.files import (
    atomic_write_json,
    atomic_write_text,
    check_out_dir,
    check_path_part,
    ensure_out_dir,
    out_path,
    save_figure,
    warn_file,
)
from ieho_jax.util.paper import display_name

# The quantities of the Markdown rank-sum table (the CSV has every one).
KEY_QUANTITIES = ("tuning/fitness", "heldout/fitness", "heldout/chattering")
TABLES = ("study_table", "study_gains", "study_paired", "study_ranksum")  # .md and .csv each
# The columns of the Markdown study table per evaluation (the CSV has every quantity).
TABLE_METRICS = ("ise", "iae", "peak_error", "effort", "effort_term", "chattering_per_s",
                 "chattering_noise_free_per_s", "max_torque")
HELDOUT_TABLE_METRICS = ("fitness",) + TABLE_METRICS


def study_outputs(setup) -> list[str]:
    """Every path (relative to the study directory) a study writes. ValueError for a
    controller, scenario or algorithm name that would put a file outside the directory, or
    a controller whose directory would be one of the study's own files."""
    names = [CONFIG_FILE, "records.json", "study_summary.json", "fig_heldout_boxplot.png",
             "fig_ise_effort.png"]
    names += [f"{t}.{ext}" for t in TABLES for ext in ("md", "csv")]
    first = next(iter(setup.compares.values()))
    names += [controllers_figure_file(first.eval_scenarios[-1], a)
              for a in first.config["algorithms"]]
    for c in setup.compares:
        check_path_part(c, "controller name")
        if c in names:
            raise ValueError(f"controller name {c!r} is the name of one of the study's own "
                             "files; rename the controller")
    for c, cmp in setup.compares.items():
        names += [f"{c}/{name}" for name in _compare_dir_outputs(cmp.config)]
    return names


def controllers_figure_file(scenario: str, algorithm: str) -> str:
    """``fig_controllers_<scenario>_<algorithm>.png`` (both checked to be plain names)."""
    return (f"fig_controllers_{check_path_part(scenario, 'scenario name')}_"
            f"{check_path_part(algorithm, 'algorithm name')}.png")


def _compare_dir_outputs(config) -> list[str]:
    return [CONFIG_FILE] + [f"{RECORDS_DIR}/{records_file(a)}" for a in config["algorithms"]]


def open_study_dir(out: str, setup) -> dict:
    """Prepare a study directory; return {controller: finished records} found there.

    Every output path is checked first (nothing is created when one cannot be written);
    corrupt records are reported and left out (their runs are redone), as in a comparison.
    """
    check_out_dir(out, study_outputs(setup))
    path = os.path.join(out, CONFIG_FILE)
    config = json_round_trip(setup.config)
    if os.path.exists(path):
        old = read_config(path)
        if old.get("format") != _study.FORMAT:
            raise ValueError(f"{out!r} holds something other than a controller study "
                             f"({path}): use another --out")
        first = next(iter(config["compare"].values()))
        stored = old.get("compare") if isinstance(old.get("compare"), dict) else {}
        if isinstance(stored.get(next(iter(config["compare"]))), dict):
            check_same_precision(out, stored[next(iter(config["compare"]))], first)
        check_same_config(out, old, config, "study")
    else:
        ensure_out_dir(out)
        atomic_write_json(path, config)
    done = {}
    for c, cmp in setup.compares.items():
        sub = out_path(out, c, what="controller name")
        records = open_compare_dir(sub, cmp.config, outputs=_compare_dir_outputs(cmp.config))
        bad = []
        for r in records:
            why = check_study_evaluation(r, cmp.eval_scenarios, setup.heldout)
            if why:  # tuned and recorded, but its study evaluation is damaged: redo that only
                bad.append(f"{r['algorithm']} seed {r['seed']}: {why}")
                r.pop("study", None)
                r.pop("study_heldout", None)
                r.pop("study_version", None)
        if bad:
            warn_file(f"{sub}/{RECORDS_DIR}: the study evaluation of {len(bad)} record(s) is "
                      f"damaged ({'; '.join(bad[:2])}{' ...' if len(bad) > 2 else ''}); it "
                      "is evaluated again (the tuning is kept)")
        done[c] = records
    return done


def check_study_evaluation(record, eval_scenarios, heldout: int) -> str | None:
    """What is wrong with a record's study evaluation (None: fine, or not evaluated yet by
    this version: run_study evaluates it)."""
    if not _study.is_evaluated(record, heldout):
        return None  # not evaluated for this study (or by an earlier version) yet
    study = record.get("study")
    if not isinstance(study, Mapping):
        return "study is missing"
    number = schema.number(finite=False, optional=True)
    for sc in eval_scenarios:
        why = schema.fields(study.get(sc), {m: number for m in
                                            _study.METRICS + _study.NEW_METRICS})
        if why:
            return f"study.{sc} {why}"
    why = schema.fields(study.get(_study.HELDOUT), {
        **{m: number for m in _study.HELDOUT_METRICS + _study.NEW_METRICS},
        **{f"{m}_per_realisation": schema.sequence(number, length=heldout)
           for m in _study.PER_REALISATION},
    })
    return f"study.{_study.HELDOUT} {why}" if why else None


def save_study_records(out: str, controller: str, algorithm: str, records) -> str:
    """Add finished (evaluated) records to ``<controller>/records/<algorithm>.json``."""
    return save_records(out_path(out, controller, what="controller name"), algorithm, records)


# ----------------------------------------------------------------------------------------
# Tables


def _quantity_label(q: str) -> str:
    evaluation, metric = q.split("/")
    label = _study.METRIC_LABELS.get(metric, metric)
    if evaluation == "tuning":
        return {"fitness": "tuning fitness (best of noisy evaluations)",
                "reevaluated": "re-evaluated on fresh noise"}.get(metric, f"tuning {label}")
    if evaluation == _study.HELDOUT:
        return f"held-out {label}"
    return f"{evaluation} {label}"


def rank_key(cell: Mapping, reevaluated: bool = True) -> float:
    """What the study table ranks a cell by: the median re-evaluated tuning fitness where
    there is one (and ``reevaluated``), else the median tuning fitness."""
    again = (cell.get("tuning/reevaluated") or {}).get("median")
    if reevaluated and again is not None and math.isfinite(again):
        return again
    return cell["tuning/fitness"]["median"]


def _has_reevaluation(cell: Mapping) -> bool:
    again = (cell.get("tuning/reevaluated") or {}).get("median")
    return again is not None and math.isfinite(again)


def _ranked(cells: Mapping) -> list[tuple[str, str, Mapping]]:
    """(algorithm, controller, cell) with each algorithm's controllers best first: by the
    re-evaluated tuning fitness when every controller has one, else by the tuning fitness
    (one scale per algorithm, never a mix of the two)."""
    out = []
    for a, per_c in cells.items():
        again = all(_has_reevaluation(cell) for cell in per_c.values())
        out += [(a, c, per_c[c]) for c in sorted(per_c, key=lambda c: rank_key(per_c[c],
                                                                              again))]
    return out


def on_bound_text(counts: Mapping, runs: int) -> str:
    """"k2: 10/10 upper, phi: 3/10 lower" (the parameters on a bound in some run), or "none"."""
    parts = [f"{name}: {n}/{runs} {side}" for name, sides in counts.items()
             for side in ("lower", "upper") if (n := sides.get(side, 0))]
    return ", ".join(parts) or "none"


def study_table(summary: Mapping, setup) -> tuple[str, str]:
    """(Markdown, CSV): median [IQR] per (algorithm, controller) of every quantity (the
    Markdown a selection: the CSV has every one), ranked by :func:`rank_key`."""
    first = next(iter(setup.compares.values()))
    config = first.config
    cells = summary["cells"]
    ranked = _ranked(cells)
    quantities = summary["quantities"]
    groups: dict = {}
    for q in quantities:
        groups.setdefault(q.split("/")[0], set()).add(q)
    sections = []
    for evaluation, present in groups.items():
        shown = {"tuning": ("fitness", "reevaluated"),
                 _study.HELDOUT: HELDOUT_TABLE_METRICS}.get(evaluation, TABLE_METRICS)
        qs = [f"{evaluation}/{m}" for m in shown if f"{evaluation}/{m}" in present]
        prefix = "held-out " if evaluation == _study.HELDOUT else f"{evaluation} "
        header = ["algorithm", "controller"] + [_quantity_label(q).removeprefix(prefix)
                                                if evaluation != "tuning"
                                                else _quantity_label(q) for q in qs]
        if evaluation == "tuning":
            header.insert(2, "rank")
        rows = []
        for algorithm, c, cell in ranked:
            row = [display_name(algorithm), c] + [median_iqr_text(cell[q]) for q in qs]
            if evaluation == "tuning":
                order = [k for a, k, _ in ranked if a == algorithm]
                row.insert(2, str(order.index(c) + 1))
            rows.append(row)
        title = {"tuning": "Tuning fitness (the objective, on the tuning scenario): the best "
                 "of the noisy evaluations the optimiser saw, and the winner re-evaluated "
                 "on fresh noise (–: a noise-free objective, or a record without it); "
                 "ranked by the re-evaluated value where every controller has one",
                 _study.HELDOUT: f"Held-out robust ensemble ({setup.heldout} realisations of "
                 "noise, disturbance pulses and model uncertainty; realistic conditions; "
                 "mean over the realisations; fitness = ISE + ρ·effort)"}.get(
                     evaluation, f"{evaluation} at eval_dt, tuning conditions")
        sections.append(f"## {title}\n\n" + markdown_table(header, rows))
    counts = summary.get("on_bound_counts") or {}
    if counts:
        rows = [[display_name(a), c, on_bound_text(counts.get(a, {}).get(c, {}),
                                                   cell["tuning/fitness"]["n"])]
                for a, c, cell in ranked]
        sections.append("## Winners on a bound of the search box (runs out of the seeds; "
                        "within 0.1 % of the box width)\n\n"
                        + markdown_table(["algorithm", "controller", "on a bound"], rows))
    s = len(config["seeds"])
    extra = setup.extra_tuned
    md = (
        "# Controller study: median [IQR] over seeds\n\n"
        f"Controllers {', '.join(setup.controllers)}, each tuned "
        f"({'its gains' + (' + ' + ', '.join(extra) if extra else '')}) by every algorithm "
        f"over {s} seeds; {run_description(config)}. Lower is better everywhere. ρ·effort "
        "is the effort term of the fitness (the ρ of that evaluation). Chattering is the "
        "total variation of both wheel torques over the run divided by T (N m/s); with "
        "per-step measurement noise it grows as 1/dt, so the noise-free column (the same "
        "gains, the same scenario or realisations, the noise off) is beside it. "
        "study_table.csv has every quantity.\n\n" + "\n".join(sections))
    csv_rows = []
    for algorithm, c, cell in ranked:
        for q in quantities:
            v = cell[q]
            csv_rows.append([algorithm, c, q, v["median"], v["q25"], v["q75"], v["n"]])
    for algorithm, c, cell in ranked:
        for name, sides in counts.get(algorithm, {}).get(c, {}).items():
            for side in ("lower", "upper"):
                csv_rows.append([algorithm, c, f"on_bound/{name}/{side}", sides.get(side, 0),
                                 "", "", cell["tuning/fitness"]["n"]])
    csv_text = csv_table(csv_rows, ["algorithm", "controller", "quantity", "median", "q25",
                                    "q75", "n"])
    return md, csv_text


def gains_table(summary: Mapping, setup) -> tuple[str, str]:
    """(Markdown, CSV) of the tuned values, median [IQR] over seeds."""
    rows, csv_rows = [], []
    for algorithm, per_c in summary["gains"].items():
        for c, cell in per_c.items():
            rows.append([display_name(algorithm), c,
                         ", ".join(f"{n} = {median_iqr_text(v)}" for n, v in cell.items())])
            for n, v in cell.items():
                csv_rows.append([algorithm, c, n, v["median"], v["q25"], v["q75"]])
    md = ("# Tuned values, median [IQR] over seeds\n\n"
          + markdown_table(["algorithm", "controller", "values"], rows))
    return md, csv_table(csv_rows, ["algorithm", "controller", "name", "median", "q25", "q75"])


def study_paired_table(summary: Mapping, setup) -> tuple[str, str]:
    """(Markdown, CSV) of the paired tests between controllers over the held-out
    realisations (:func:`~ieho_jax.tuning.study.summarize_study`'s "paired")."""
    tests = summary.get("paired") or []
    s = len(next(iter(setup.compares.values())).config["seeds"])
    header = ["algorithm", "quantity", "A", "B", "n", "mean A − B [95 % CI]", "A better",
              "B better", "W", "p", "method"]
    rows = [[display_name(t["algorithm"]), _quantity_label(t["quantity"]), t["a"], t["b"],
             str(t["n"]), f"{number_text(t['mean_difference'])} [{number_text(t['ci95'][0])}, "
             f"{number_text(t['ci95'][1])}]", f"{t['wins_a']}/{t['n']}",
             f"{t['wins_b']}/{t['n']}", number_text(t["W"]), number_text(t["p_value"]),
             t["method"]] for t in tests]
    md = ("# Paired tests between controllers over the held-out realisations\n\n"
          f"Every controller's winners evaluated on the same {setup.heldout} held-out "
          "realisations; a controller's value on a realisation is the mean over its "
          f"{s} seeds' winners. Lower is better: \"A better\" counts the realisations where "
          "A's value is below B's. The mean difference A − B has a 95 % t interval over the "
          "realisations. W and p: two-sided Wilcoxon signed-rank test (scipy.stats.wilcoxon; "
          "zero differences dropped; W the smaller of the positive and negative rank sums), "
          "method as scipy's 'auto' picks it: exact (at most 50 realisations, no zero or "
          "tied difference), permutation (at most 13 with zeros or ties: every sign flip, "
          "exact too) or asymptotic (normal approximation); identical: every difference 0, "
          "p = 1. These tests say which controller is better on these realisations; the "
          "rank-sum tests over seeds (study_ranksum.md) only check reproducibility.\n\n"
          + markdown_table(header, rows))
    csv_text = csv_table([[t["algorithm"], t["quantity"], t["a"], t["b"], t["n"],
                           t["mean_difference"], t["ci95"][0], t["ci95"][1], t["wins_a"],
                           t["wins_b"], t["W"], t["p_value"], t["method"]] for t in tests],
                         ["algorithm", "quantity", "a", "b", "n", "mean_difference",
                          "ci95_lo", "ci95_hi", "wins_a", "wins_b", "W", "p_value",
                          "method"])
    return md, csv_text


def study_ranksum_table(summary: Mapping, setup) -> tuple[str, str]:
    """(Markdown of the key quantities, CSV of every one) of the controller rank-sum tests
    over the optimiser seeds: a reproducibility check."""
    tests = summary["ranksum"]
    s = len(next(iter(setup.compares.values())).config["seeds"])
    keys = set(KEY_QUANTITIES) | {q for q in summary["quantities"] if q.endswith("/ise")}
    header = ["algorithm", "quantity", "A", "B", "median A", "median B", "U (of A)", "p"]
    rows = [[display_name(t["algorithm"]), _quantity_label(t["quantity"]), t["a"], t["b"],
             number_text(t["median_a"]), number_text(t["median_b"]), number_text(t["U"]),
             number_text(t["p_value"])]
            for t in tests if t["quantity"] in keys]
    md = ("# Reproducibility check: rank-sum tests over optimiser seeds\n\n"
          f"Two-sided Mann-Whitney U tests (scipy.stats.mannwhitneyu) between controllers at "
          f"the same algorithm over {s} seeds per controller (lower is better). They show "
          "whether the tuning lands on the same answer seed after seed, not which controller "
          "is better: that is the paired test over the held-out realisations "
          f"(study_paired.md). {ranksum_note(s)} ISE per scenario, the tuning and held-out "
          "fitness and the held-out chattering here; study_ranksum.csv has every quantity."
          "\n\n" + markdown_table(header, rows))
    csv_text = csv_table([[t["algorithm"], t["quantity"], t["a"], t["b"], t["median_a"],
                           t["median_b"], t["n_a"], t["n_b"], t["U"], t["p_value"]]
                          for t in tests],
                         ["algorithm", "quantity", "a", "b", "median_a", "median_b", "n_a",
                          "n_b", "U", "p_value"])
    return md, csv_text


def write_study_tables(out: str, summary: Mapping, setup) -> list[str]:
    paths = []
    fns = {"study_table": study_table, "study_gains": gains_table,
           "study_paired": study_paired_table, "study_ranksum": study_ranksum_table}
    for name in TABLES:
        md, csv_text = fns[name](summary, setup)
        for ext, text in (("md", md), ("csv", csv_text)):
            path = os.path.join(out, f"{name}.{ext}")
            atomic_write_text(path, text)
            paths.append(path)
    atomic_write_json(os.path.join(out, "study_summary.json"), summary)
    paths.append(os.path.join(out, "study_summary.json"))
    return paths


# ----------------------------------------------------------------------------------------
# Figures


def heldout_fitness_label(rho: float) -> str:
    """y label of the held-out box plot: the fitness of each realisation (docs/model.md,
    Metrics), ISE_x + ISE_y + ρ·effort, in m² s like ISE (ρ·effort is added to it)."""
    return f"held-out fitness ISE_x + ISE_y + {rho:g}·effort (m² s)"


def write_study_figures(out: str, results: Mapping[str, Sequence[Mapping]], summary: Mapping,
                        setup, trajectories: Mapping[str, object]) -> list[str]:
    """The study's figures; trajectories: {algorithm: Trajectory of the representative
    winners of every controller (columns in setup.controllers order)} on the last
    evaluation scenario."""
    from ieho_jax.report import figures

    first = next(iter(setup.compares.values()))
    scenario = first.eval_scenarios[-1]
    disturbance = first.task.to_config()["disturbance"]
    paths = []
    for algorithm, traj in trajectories.items():
        reps = summary["representative"][algorithm]
        labels = [f"{c} (seed {reps[c]})" for c in setup.controllers if c in reps]
        fig = figures.controllers_figure(traj, labels, scenario, disturbance)
        fig.suptitle(f"{display_name(algorithm)}-tuned controllers on {scenario} "
                     f"({first.task.objective.name} objective)")
        path = out_path(out, controllers_figure_file(scenario, algorithm))
        save_figure(fig, path)
        paths.append(path)
    groups = {}
    for algorithm, reps in summary["representative"].items():
        groups[display_name(algorithm)] = {
            c: next(r for r in results[c] if r["algorithm"] == algorithm
                    and r["seed"] == seed)["study"][_study.HELDOUT]["fitness_per_realisation"]
            for c, seed in reps.items()}
    fig = figures.boxplot_figure(
        groups, f"Held-out robust ensemble ({setup.heldout} realisations: noise, pulses, "
        "model uncertainty), representative winners",
        heldout_fitness_label(first.task.replace(objective="robust").rho))
    path = os.path.join(out, "fig_heldout_boxplot.png")
    save_figure(fig, path)
    paths.append(path)
    tuning = first.task.scenario.name
    if tuning not in first.eval_scenarios:
        tuning = first.eval_scenarios[-1]
    points = {}
    for c in setup.controllers:
        rs = results[c]
        points[c] = ([r["study"][tuning]["effort"] for r in rs],
                     [r["study"][tuning]["ise"] for r in rs], None)
    fig = figures.pareto_figure(points, f"ISE against effort of every winner on {tuning}")
    path = os.path.join(out, "fig_ise_effort.png")
    save_figure(fig, path)
    paths.append(path)
    return paths
