"""Summary statistics of compare records (pure NumPy/SciPy; the report layer formats them)."""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

from ieho_jax.tuning.compat import GAIN_NAMES  # records written before "tuned" existed
from ieho_jax.util.box import BOUND_RTOL, on_bound_of
from ieho_jax.util.paper import TABLE5_METRICS


def representative_seed(records: Sequence[Mapping], *, unbiased: bool = False) -> int:
    """The median seed: the seed whose best fitness ranks ceil(S / 2)-th (lower median).

    ``unbiased``: rank by the re-evaluated fitness (:func:`reevaluated_fitness`) where every
    record has one, else by the best (of noisy) tuning fitness.
    """
    key = (reevaluated_fitness if unbiased and all_reevaluated(records)
           else lambda r: float(r["best_fitness"]))
    ordered = sorted(records, key=lambda r: (key(r), r["seed"]))
    return int(ordered[(len(ordered) - 1) // 2]["seed"])


def reevaluated_fitness(record: Mapping) -> float:
    """The winner's tuning fitness re-evaluated on fresh noise (``record["reevaluation"]
    ["mean"]``: unbiased, unlike the best of noisy evaluations); NaN when the record has
    none (a noise-free objective, or a record written before re-evaluation existed)."""
    again = record.get("reevaluation")
    if isinstance(again, Mapping) and again.get("mean") is not None:
        return float(again["mean"])
    return float("nan")


def all_reevaluated(records: Sequence[Mapping]) -> bool:
    """Whether every record (at least one) has a re-evaluated fitness."""
    return bool(records) and all(np.isfinite(reevaluated_fitness(r)) for r in records)


#: A winner within this fraction of its box width of a bound is on it (as
#: ``ieho_jax.tuning.reliability.bound_report`` marks ``record["on_bound"]``).
ON_BOUND_FRACTION = BOUND_RTOL  # its earlier name


def on_bound(record: Mapping, bounds: Mapping | None = None) -> dict | None:
    """{tuned name: "lower" | "upper"} of a record's winner: ``record["on_bound"]``, or for a
    record written before that key existed, computed from its ``best_gains`` and ``bounds``
    ({name: (lower, upper)}, the task's) by :func:`on_bound_of`; None when neither is
    known."""
    if isinstance(record.get("on_bound"), Mapping):
        return dict(record["on_bound"])
    if bounds is None:
        return None
    names = record.get("tuned") or GAIN_NAMES
    if any(name not in bounds for name in names):
        return None
    lower, upper = zip(*(bounds[name] for name in names))
    return on_bound_of(record["best_gains"], lower, upper, names)


def on_bound_counts(records: Sequence[Mapping], names: Sequence[str],
                    bounds: Mapping | None = None) -> dict | None:
    """{name: {"lower": n, "upper": n, "runs": N}}: how many of the records' winners lie on
    each bound of each tuned name (:func:`on_bound`); None when a record's is unknown."""
    marks = [on_bound(r, bounds) for r in records]
    if not marks or any(m is None for m in marks):
        return None
    return {name: {"lower": sum(m.get(name) == "lower" for m in marks),
                   "upper": sum(m.get(name) == "upper" for m in marks), "runs": len(marks)}
            for name in names}


def quartiles(values) -> dict:
    """{median, q25, q75} of a sample."""
    v = np.asarray(values, dtype=float)
    q25, med, q75 = np.percentile(v, [25, 50, 75])
    return {"median": float(med), "q25": float(q25), "q75": float(q75)}


def ranksum(a, b) -> tuple[float, float]:
    """(U, p) of the two-sided Mann-Whitney U test of samples a and b.

    U is the statistic of ``a``: the number of pairs (a_i, b_j) with a_i > b_j, ties counting
    one half; it runs from 0 (every a below every b) to n_a n_b (every a above), and n_a n_b / 2
    is no separation at all. p is ``scipy.stats.mannwhitneyu(a, b,
    alternative="two-sided").pvalue`` with scipy's default ``method="auto"``: the exact
    distribution of U unless both samples have more than 8 values or a value is tied (then
    the asymptotic normal approximation with tie and continuity corrections). So the smallest
    p of two completely separated samples of 2 values is 1/3 (exact) without ties, but
    0.19393 when each sample's values are tied ([0, 0] against [1, 1]: normal
    approximation, lower than the exact bound). When every value of both samples is exactly
    the same, (n_a n_b / 2, 1): no evidence either way (older scipy returns NaN there).
    Values that differ, however little, are ranked as they are."""
    from scipy.stats import mannwhitneyu

    a, b = np.asarray(a, float), np.asarray(b, float)
    if a.size and np.all(a == a[0]) and np.all(b == a[0]):
        return a.size * b.size / 2.0, 1.0
    res = mannwhitneyu(a, b, alternative="two-sided")
    return float(res.statistic), float(res.pvalue)


def wilcoxon_method(d) -> str:
    """The method of ``scipy.stats.wilcoxon(d, method="auto")`` (scipy >= 1.13) for the
    differences d: "exact" (the exact signed-rank distribution) for at most 50 differences
    with no zero and no tied |d|; "permutation" (every one of the 2^n sign flips: exact too)
    for at most 13 with zeros or ties; "asymptotic" (normal approximation) otherwise."""
    d = np.asarray(d, float)
    nonzero = np.abs(d[d != 0])
    ties = np.unique(nonzero).size < nonzero.size
    if d.size > 50:
        return "asymptotic"
    if not ties and nonzero.size == d.size:
        return "exact"
    return "permutation" if d.size <= 13 else "asymptotic"


def paired_test(a, b, confidence: float = 0.95) -> dict:
    """Paired comparison of a and b over the same realisations (lower is better).

    Returns ``{"n", "mean_difference" (mean of a - b), "ci95": [lo, hi] (the t interval
    mean ± t_{n-1} s / √n, ``confidence`` two-sided), "wins_a" (count of a < b), "wins_b",
    "W", "p_value", "method"}``: W and p of the two-sided Wilcoxon signed-rank test
    ``scipy.stats.wilcoxon(a, b)`` (zero differences dropped, zero_method "wilcox"), run
    with the method its "auto" picks (:func:`wilcoxon_method`, passed explicitly so the
    reported method is the one used). W is the smaller of the sums of the ranks of the
    positive and of the negative differences. Every difference 0: W = 0, p = 1, method
    "identical" (no evidence either way). Fewer than 2 realisations: no interval (NaN).
    """
    from scipy.stats import PermutationMethod, t, wilcoxon

    a, b = np.asarray(a, float), np.asarray(b, float)
    if a.shape != b.shape or a.ndim != 1 or a.size == 0:
        raise ValueError(f"a paired test needs two samples of the same length, got "
                         f"{a.shape} and {b.shape}")
    d = a - b
    n = int(d.size)
    mean = float(np.mean(d))
    if n > 1:
        half = float(t.ppf(0.5 + confidence / 2, n - 1) * np.std(d, ddof=1) / np.sqrt(n))
        ci = [mean - half, mean + half]
    else:
        ci = [float("nan"), float("nan")]
    out = {"n": n, "mean_difference": mean, "ci95": ci, "wins_a": int(np.sum(d < 0)),
           "wins_b": int(np.sum(d > 0))}
    if not np.any(d != 0):
        return {**out, "W": 0.0, "p_value": 1.0, "method": "identical"}
    method = wilcoxon_method(d)
    res = wilcoxon(a, b, alternative="two-sided",
                   method=PermutationMethod() if method == "permutation" else method)
    return {**out, "W": float(res.statistic), "p_value": float(res.pvalue), "method": method}


def _metric(record: Mapping, scenario: str, name: str) -> float:
    if name == "c_t":
        return float(record["run_time_s"])
    m = record["metrics"][scenario]
    if name == "ise":
        return float(m["ise_x"] + m["ise_y"])
    if name == "iae":
        return float(m["iae_x"] + m["iae_y"])
    return float(m[name])


def summarize(records: Sequence[Mapping], algorithms: Sequence[str],
              scenarios: Sequence[str], reference: str = "ieho",
              names: Sequence[str] | None = None, bounds: Mapping | None = None) -> dict:
    """Numbers of the compare tables: representative winners, quartiles, rank-sum tests.

    Returns a dict with ``representative`` {algorithm: seed} (the median seed, ranked by the
    re-evaluated fitness where every record of the algorithm has one, else by the tuning
    fitness), ``gains`` {algorithm: {name: {ours, median, q25, q75}}} (one entry per tuned
    name: ``names``, else the records' ``tuned``, else (k1, lam, k2)), ``reevaluated``
    {algorithm: {ours, median, q25, q75}} of the re-evaluated (unbiased) fitness (only the
    algorithms whose every record has one), ``on_bound_counts`` {algorithm: {name: {lower,
    upper, runs}} or None} (:func:`on_bound_counts`; ``bounds`` {name: (lower, upper)}, the
    task's, serve records written without ``on_bound``), ``scenarios`` {scenario:
    {algorithm: {metric: {...}}}} for C_T, ISE and IAE, and ``ranksum``: two-sided
    Mann-Whitney U tests of ``reference`` against every other algorithm over the optimiser
    seeds (a reproducibility check) on the tuning fitness, the re-evaluated fitness (where
    both have one) and ISE_x+ISE_y, IAE_x+IAE_y per scenario.
    """
    if names is None:
        names = next((r["tuned"] for r in records if r.get("tuned")), GAIN_NAMES)
    by_alg = {a: [r for r in records if r["algorithm"] == a] for a in algorithms}
    rep = {a: representative_seed(rs, unbiased=True) for a, rs in by_alg.items() if rs}
    rep_rec = {a: next(r for r in by_alg[a] if r["seed"] == s) for a, s in rep.items()}
    gains = {}
    for a, rs in by_alg.items():
        if not rs:
            continue
        g = np.asarray([r["best_gains"] for r in rs], dtype=float)
        gains[a] = {
            name: {"ours": float(rep_rec[a]["best_gains"][i]), **quartiles(g[:, i])}
            for i, name in enumerate(names)
        }
        f = [r["best_fitness"] for r in rs]
        gains[a]["fitness"] = {"ours": float(rep_rec[a]["best_fitness"]), **quartiles(f)}
    reevaluated = {a: {"ours": reevaluated_fitness(rep_rec[a]),
                       **quartiles([reevaluated_fitness(r) for r in rs])}
                   for a, rs in by_alg.items() if all_reevaluated(rs)}
    bound_counts = {a: on_bound_counts(rs, names, bounds) for a, rs in by_alg.items() if rs}
    per_scenario = {}
    for sc in scenarios:
        per_scenario[sc] = {}
        for a, rs in by_alg.items():
            if not rs:
                continue
            per_scenario[sc][a] = {
                name: {"ours": _metric(rep_rec[a], sc, name),
                       **quartiles([_metric(r, sc, name) for r in rs])}
                for name in TABLE5_METRICS
            }
    tests = []
    if reference in by_alg and by_alg[reference]:
        quantities = [("tuning fitness", None, "fitness")]
        if reference in reevaluated:
            quantities.append(("re-evaluated fitness", None, "reevaluated"))
        for sc in scenarios:
            quantities += [(f"ISE_x+ISE_y {sc}", sc, "ise"), (f"IAE_x+IAE_y {sc}", sc, "iae")]
        for label, sc, name in quantities:
            def values(rs):
                if name == "fitness":
                    return [float(r["best_fitness"]) for r in rs]
                if name == "reevaluated":
                    return [reevaluated_fitness(r) for r in rs]
                return [_metric(r, sc, name) for r in rs]

            ref = values(by_alg[reference])
            for a, rs in by_alg.items():
                if a == reference or not rs or (name == "reevaluated"
                                                 and a not in reevaluated):
                    continue
                other = values(rs)
                u, p = ranksum(ref, other)
                tests.append({
                    "quantity": label,
                    "reference": reference,
                    "other": a,
                    "reference_median": float(np.median(ref)),
                    "other_median": float(np.median(other)),
                    "n_reference": len(ref),
                    "n_other": len(other),
                    "U": u,
                    "p_value": p,
                })
    return {"representative": rep, "gains": gains, "reevaluated": reevaluated,
            "on_bound_counts": bound_counts, "scenarios": per_scenario, "ranksum": tests}
