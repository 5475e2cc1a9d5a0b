"""Markdown and CSV tables of a comparison: Table 4 (tuned values), Table 5 (errors), rank sums.

The tables written to files. Every builder takes the summary of
:func:`ieho_jax.tuning.summarize` and the comparison's config and returns
``(markdown, csv)`` text; :func:`write_compare_tables` writes them (atomically). The
readers of a config (:func:`task_section`, :func:`tuning_scenario`, :func:`objective_name`,
:func:`tuned_names`, :func:`run_description`) and the fitness axis label live here too.
A config is the ``ieho_jax.compare/2`` dict, whose ``"task"`` holds the tuning task
(scenario, objective, tuned names, dt, ...), or a flat config of the earlier format
(``"tuning_scenario"``, ``"objective"``, ``"dt"``, ... at the top level): both are read.

The cells are formatted by :mod:`ieho_jax.report.text`; the tables the commands print on
the terminal are :mod:`ieho_jax.report.terminal`.
"""

from __future__ import annotations

import os
from collections.abc import Mapping

from ieho_jax.report.text import csv_table, markdown_table, median_iqr_text, number_text
from ieho_jax.util.files import atomic_write_text
from ieho_jax.util.paper import TABLE4, TABLE5, TABLE5_METRICS, display_name

# The paper's Table 4 lists these tuned values of this controller, in this order.
_PAPER_TUNED = ["k1", "lam", "k2"]
_PAPER_CONTROLLER = "stsm"

GAIN_LABELS = {"k1": "k1", "lam": "λ", "k2": "k2", "fitness": "fitness"}
METRIC_LABELS = {"c_t": "C_T (s)", "ise_x": "ISE_x", "ise_y": "ISE_y", "iae_x": "IAE_x",
                 "iae_y": "IAE_y"}


# ----------------------------------------------------------------------------------------
# Reading a config of either shape


def task_section(config: Mapping) -> Mapping:
    """The task dict of a config: ``config["task"]``, or the config itself when it is flat."""
    task = config.get("task")
    return task if isinstance(task, Mapping) else config


def tuning_scenario(config: Mapping) -> str:
    """The name of the scenario a config tunes on."""
    task = task_section(config)
    return task["tuning_scenario"] if "tuning_scenario" in task else task["scenario"]


def objective_name(config: Mapping) -> str:
    """The name of a config's tuning objective (a name, or a dict with a ``"name"``)."""
    objective = task_section(config)["objective"]
    return objective["name"] if isinstance(objective, Mapping) else objective


def tuned_names(config: Mapping) -> list[str]:
    """The names a config tunes, in order (the paper's k1, λ, k2 when it names none)."""
    return list(task_section(config).get("tuned", _PAPER_TUNED))


def _label(name: str) -> str:
    return GAIN_LABELS.get(name, name)


def run_description(config: Mapping) -> str:
    """How a run was tuned and evaluated, in words (scenario, objective, P, G, dt, T, eval_dt)."""
    task = task_section(config)
    return (
        f"tuned on {tuning_scenario(config)} with the {objective_name(config)!r} objective, "
        f"P = {config['population_size']}, G = {config['num_generations']}, tuning dt = "
        f"{task['dt']:g} s, T = {task['T']:g} s; metrics re-evaluated at dt = "
        f"{task['eval_dt']:g} s"
    )


def _representative_note(config: Mapping, unbiased: bool = False) -> str:
    s = len(config["seeds"])
    which = "re-evaluated (unbiased) fitness" if unbiased else "tuning fitness"
    return (
        f"\"ours\" is the winner of each algorithm's median seed (the seed whose {which} "
        f"ranks {(s + 1) // 2} of {s}, best first: the lower median; seed shown); "
        f"\"median [IQR]\" is the median [25th, 75th percentile] over all {s} seeds"
    )


def on_bound_text(counts: Mapping | None) -> str:
    """How many runs' winners lie on a bound of one parameter: "10/10 upper", "2/10 lower,
    1/10 upper", "0/10"; "–" when unknown (records without ``on_bound`` and no bounds)."""
    if not counts:
        return "–"
    runs = counts["runs"]
    parts = [f"{counts[side]}/{runs} {side}" for side in ("lower", "upper") if counts[side]]
    return ", ".join(parts) if parts else f"0/{runs}"


def _bold(text: str, on: bool) -> str:
    return f"**{text}**" if on else text


# ----------------------------------------------------------------------------------------
# Tables


def table4(summary: Mapping, config: Mapping) -> tuple[str, str]:
    """(Markdown, CSV) of the tuned values found, ours beside the paper's Table 4.

    One column group per tuned name (the task's ``"tuned"`` order); the paper's column only
    when the task tunes exactly (k1, λ, k2) of the STSM controller, the values it published.
    The CSV always has a ``paper`` column (empty where there is no paper value).
    """
    tuned = tuned_names(config)
    controller = task_section(config).get("controller", _PAPER_CONTROLLER)
    with_paper = tuned == _PAPER_TUNED and controller == _PAPER_CONTROLLER
    algorithms = [a for a in config["algorithms"] if a in summary["gains"]]
    reevaluated = summary.get("reevaluated") or {}
    counts = summary.get("on_bound_counts") or {}
    unbiased = bool(algorithms) and all(a in reevaluated for a in algorithms)
    # the best algorithm (bold): lowest median re-evaluated fitness, else tuning fitness
    ranking = {a: (reevaluated[a] if unbiased else summary["gains"][a]["fitness"])["median"]
               for a in algorithms}
    best = min(ranking, key=ranking.get) if len(ranking) > 1 else None
    header = ["Algorithm", "seed"]
    for q in tuned:
        header += [f"{_label(q)} ours", f"{_label(q)} median [IQR]"]
        if with_paper:
            header.append(f"{_label(q)} paper")
        header.append(f"{_label(q)} on bound")
    header += ["fitness ours", "fitness median [IQR]"]
    if reevaluated:
        header += ["re-evaluated ours", "re-evaluated median [IQR]"]
    rows, csv_rows = [], []
    for a in algorithms:
        g = summary["gains"][a]
        paper = TABLE4.get(a) if with_paper else None
        seed = summary["representative"][a]
        bound = counts.get(a) or {}
        row = [display_name(a), str(seed)]
        for i, q in enumerate(tuned):
            row += [number_text(g[q]["ours"]), median_iqr_text(g[q])]
            if with_paper:
                row.append(number_text(paper[i]) if paper else "–")
            c = bound.get(q)
            row.append(on_bound_text(c))
            csv_rows.append([a, q, seed, g[q]["ours"], g[q]["median"], g[q]["q25"],
                             g[q]["q75"], paper[i] if paper else None,
                             *((c["lower"], c["upper"], c["runs"]) if c else (None,) * 3)])
        f = g["fitness"]
        row += [number_text(f["ours"]), _bold(median_iqr_text(f), a == best and not unbiased)]
        csv_rows.append([a, "fitness", seed, f["ours"], f["median"], f["q25"], f["q75"], None,
                         None, None, None])
        if reevaluated:
            r = reevaluated.get(a)
            row += ([number_text(r["ours"]), _bold(median_iqr_text(r), a == best and unbiased)]
                    if r else ["–", "–"])
            if r:
                csv_rows.append([a, "reevaluated", seed, r["ours"], r["median"], r["q25"],
                                 r["q75"], None, None, None, None])
        rows.append(row)
    if with_paper:
        title = "STSM gains (k1, λ, k2) found by each algorithm"
        paper_note = (
            " Paper: Oultiligh et al., Table 4 (their simulation settings are not fully "
            "published, so the numbers cannot match exactly; on this model the paper "
            "objective keeps improving towards the upper bounds of k1 and λ, "
            "docs/model.md#paper_objective)."
        )
    else:
        title = f"tuned parameters ({', '.join(_label(q) for q in tuned)}) found by each algorithm"
        paper_note = ""
    notes = (
        " \"on bound\": the runs whose winner lies within 0.1 % of the box width of that "
        "bound (the box, not the objective, may have set the value; widen it with --bounds "
        "NAME=LO,HI); \"–\" where records do not say."
    )
    if reevaluated:
        notes += (
            " The tuning fitness of a noisy objective is the best of many noisy evaluations "
            "(optimistic); \"re-evaluated\" is the same winner's fitness on fresh noise keys "
            "(mean over them: unbiased)."
        )
    if best is not None:
        notes += (" Bold: the lowest median " + ("re-evaluated" if unbiased else "tuning")
                  + " fitness.")
    md = (
        f"# Table 4 — {title}\n\n"
        f"Ours: {run_description(config)}. {_representative_note(config, unbiased)}. Fitness "
        f"is the tuning objective at the tuning dt.{notes}{paper_note}\n\n"
        + markdown_table(header, rows)
    )
    csv_text = csv_table(csv_rows, ["algorithm", "quantity", "representative_seed", "ours",
                                    "median", "q25", "q75", "paper", "on_lower", "on_upper",
                                    "runs"])
    return md, csv_text


def table5(summary: Mapping, config: Mapping) -> tuple[str, str]:
    """(Markdown, CSV) of C_T, ISE and IAE per scenario, ours beside the paper's Table 5."""
    algorithms = [a for a in config["algorithms"] if a in summary["gains"]]
    intro = (
        "# Table 5 — tracking errors and computation time of the tuned controllers\n\n"
        f"Ours: {run_description(config)}. "
        f"{_representative_note(config, _unbiased(summary, algorithms))}. C_T is our "
        "tuning time per seed (the batched run of all seeds divided by their number, "
        "compilation excluded, on this machine) — the paper's C_T is a MATLAB/Simulink time "
        "and not comparable. ISE in m² s, IAE in m s, over the whole run with the "
        "disturbance pulses on. Paper: Oultiligh et al., Table 5 (no fixed-point values "
        "published).\n"
    )
    parts = [intro]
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
                row += [number_text(cell["ours"]), median_iqr_text(cell), number_text(paper)]
                csv_rows.append([sc, a, metric, summary["representative"][a], cell["ours"],
                                 cell["median"], cell["q25"], cell["q75"], paper])
            rows.append(row)
        parts.append(f"\n## {sc}\n\n" + markdown_table(header, rows))
    csv_text = csv_table(csv_rows, ["scenario", "algorithm", "metric", "representative_seed",
                                    "ours", "median", "q25", "q75", "paper"])
    return "".join(parts), csv_text


def _unbiased(summary: Mapping, algorithms) -> bool:
    """Whether the representative seeds were ranked by the re-evaluated fitness."""
    reevaluated = summary.get("reevaluated") or {}
    return bool(algorithms) and all(a in reevaluated for a in algorithms)


def smallest_p(s: int) -> float:
    """The p-value of two completely separated samples of size s without ties (scipy's
    default method: exact when s <= 8, the normal approximation for larger samples)."""
    from scipy.stats import mannwhitneyu

    return float(mannwhitneyu(range(s), range(s, 2 * s), alternative="two-sided").pvalue)


def smallest_tied_p(s: int) -> float:
    """The p-value of two completely separated samples of size s whose values are each all
    equal (ties: scipy's normal approximation with tie correction, lower than without)."""
    from scipy.stats import mannwhitneyu

    return float(mannwhitneyu([0.0] * s, [1.0] * s, alternative="two-sided").pvalue)


def ranksum_note(s: int) -> str:
    """What the p of a rank-sum table is, for s values per sample (one sentence each)."""
    method = "exact" if s <= 8 else "normal approximation"
    note = (f"p is scipy.stats.mannwhitneyu's two-sided p-value (method 'auto': the exact "
            f"distribution of U unless both samples have more than 8 values or a value is "
            f"tied, otherwise the normal approximation with tie and continuity corrections). "
            f"U is the first sample's statistic (pairs where its value is the larger, ties "
            f"counting one half: 0 to n_a n_b, n_a n_b / 2 meaning no separation). With "
            f"{s} seeds each and no ties, complete separation gives p = "
            f"{number_text(smallest_p(s))} ({method})")
    tied = smallest_tied_p(s)
    if s > 1 and tied < smallest_p(s):
        how = ("switch to the normal approximation, where" if s <= 8
               else "enter the tie correction, and")
        note += (f"; tied values (e.g. runs that reach the same optimum) {how} complete "
                 f"separation gives a smaller p, down to {number_text(tied)} when each "
                 "sample's values are all equal")
    return note + (f". Every value of both samples the same: U = n_a n_b / 2, p = 1 (U = "
                   f"{number_text(s * s / 2)} with {s} seeds each: no separation, not an "
                   "error).")

def ranksum_table(summary: Mapping, config: Mapping) -> tuple[str, str]:
    """(Markdown, CSV) of the two-sided Mann-Whitney U (rank-sum) tests."""
    tests = summary["ranksum"]
    s = len(config["seeds"])
    header = ["quantity", "reference", "other", "reference median", "other median", "U", "p"]
    rows = [[t["quantity"], display_name(t["reference"]), display_name(t["other"]),
             number_text(t["reference_median"]), number_text(t["other_median"]),
             number_text(t["U"]), number_text(t["p_value"])]
            for t in tests]
    md = (
        "# Reproducibility check over optimiser seeds: rank-sum tests of IEHO against each "
        "other algorithm\n\n"
        f"Two-sided Mann-Whitney U tests (scipy.stats.mannwhitneyu) over {s} seeds per "
        "algorithm: lower is better for every quantity; p is the probability of a rank "
        "separation at least this large if both algorithms' results came from the same "
        "distribution. The samples are the seeds' winners: the test says how reproducibly "
        "each algorithm tunes, not that one tuned result beats another on the same "
        "conditions (a paired comparison over the same realisations does that). "
        f"{ranksum_note(s)} {run_description(config)}.\n\n"
        + markdown_table(header, rows)
    )
    csv_text = csv_table(
        [[t["quantity"], t["reference"], t["other"], t["reference_median"], t["other_median"],
          t["n_reference"], t["n_other"], t["U"], t["p_value"]] for t in tests],
        ["quantity", "reference", "other", "reference_median", "other_median", "n_reference",
         "n_other", "U", "p_value"],
    )
    return md, csv_text


def fitness_label(config: Mapping) -> str:
    """Axis label of the tuning fitness for a run config (compare or tune, either shape)."""
    rho = task_section(config).get("rho")
    if rho:
        return f"best-so-far fitness ISE_x + ISE_y + {rho:g}·effort (m² s)"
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
