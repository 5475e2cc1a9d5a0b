"""The compare tables on hand-made records: on-bound counts per tuned parameter (from
``record["on_bound"]``, or from best_gains and the box for older records), the re-evaluated
(unbiased) fitness, ranking by it, and the rank-sum table's label."""

import pytest

from ieho_jax.report.tables import on_bound_text, ranksum_table, table4, table5
from ieho_jax.tuning import prepare_compare
from ieho_jax.tuning.stats import on_bound, summarize

BOX = {"k1": (0.01, 30.0), "lam": (0.01, 30.0), "k2": (0.0, 1.0)}


@pytest.fixture(scope="module")
def config():
    return prepare_compare(["ieho", "pso"], ["scenario2"], 3, tuning_scenario="scenario1",
                           population_size=400,
                           num_generations=2, T=1.0, dt=0.01, eval_dt=0.01).config


def _record(algorithm, seed, gains, fitness, reevaluated=None, marks=None):
    metric = {"ise_x": 1.0, "ise_y": 1.0, "iae_x": 1.0, "iae_y": 1.0}
    r = {"algorithm": algorithm, "seed": seed, "tuned": ["k1", "lam", "k2"],
         "best_gains": gains, "best_fitness": fitness, "run_time_s": 1.0,
         "metrics": {"fixed_point": metric, "scenario2": metric}}
    if marks is not None:
        r["on_bound"] = marks
    if reevaluated is not None:
        r["reevaluation"] = {"mean": reevaluated, "ci95": [reevaluated, reevaluated],
                             "std": 0.0, "n": 32, "dt": 0.01, "seed": 0}
    return r


def test_on_bound_from_the_key_or_from_the_box():
    old = _record("pso", 0, [0.01, 12.0, 1.0], 0.5)  # written before "on_bound" existed
    assert on_bound(old, BOX) == {"k1": "lower", "k2": "upper"}
    assert on_bound(old) is None  # no box, no key: unknown
    near = _record("pso", 0, [15.0, 29.99, 0.5], 0.5)  # 0.01 of a 30 box: within 0.1 %
    assert on_bound(near, BOX) == {"lam": "upper"}
    inside = _record("pso", 0, [15.0, 29.9, 0.5], 0.5)
    assert on_bound(inside, BOX) == {}
    stated = _record("pso", 0, [15.0, 12.0, 0.5], 0.5, marks={"k2": "upper"})
    assert on_bound(stated, BOX) == {"k2": "upper"}  # the record's own key wins


def test_table4_counts_runs_on_a_bound(config):
    records = [
        _record("ieho", 0, [10.0, 1.0, 1.0], 0.30, marks={"k2": "upper"}),
        _record("ieho", 1, [10.0, 1.0, 1.0], 0.31, marks={"k2": "upper"}),
        _record("ieho", 2, [0.01, 1.0, 0.5], 0.32, marks={"k1": "lower"}),
        _record("pso", 0, [10.0, 1.0, 0.2], 0.40),  # old records: from the box
        _record("pso", 1, [10.0, 1.0, 1.0], 0.41),
        _record("pso", 2, [10.0, 1.0, 0.3], 0.42),
    ]
    summary = summarize(records, ["ieho", "pso"], ["fixed_point", "scenario2"], bounds=BOX)
    counts = summary["on_bound_counts"]
    assert counts["ieho"]["k2"] == {"lower": 0, "upper": 2, "runs": 3}
    assert counts["ieho"]["k1"] == {"lower": 1, "upper": 0, "runs": 3}
    assert counts["pso"]["k2"] == {"lower": 0, "upper": 1, "runs": 3}
    assert counts["pso"]["lam"] == {"lower": 0, "upper": 0, "runs": 3}
    md, csv_text = table4(summary, config)
    assert "k2 on bound" in md
    ieho_row = next(line for line in md.splitlines() if line.startswith("| IEHO"))
    assert "2/3 upper" in ieho_row and "1/3 lower" in ieho_row
    k2_row = next(line for line in csv_text.splitlines() if line.startswith("ieho,k2,"))
    assert k2_row.endswith(",0,2,3")
    # without the box, the old records' counts are unknown
    unknown = summarize(records, ["ieho", "pso"], ["fixed_point", "scenario2"])
    assert unknown["on_bound_counts"]["pso"] is None
    pso_row = next(line for line in table4(unknown, config)[0].splitlines()
                   if line.startswith("| PSO"))
    assert "–" in pso_row


def test_reevaluated_fitness_ranks_and_is_shown(config):
    # pso is best on the noisy tuning fitness, ieho on the re-evaluated one
    records = [
        _record("ieho", 0, [10.0, 1.0, 0.5], 0.30, reevaluated=0.33, marks={}),
        _record("ieho", 1, [10.0, 1.0, 0.5], 0.31, reevaluated=0.32, marks={}),
        _record("ieho", 2, [10.0, 1.0, 0.5], 0.32, reevaluated=0.36, marks={}),
        _record("pso", 0, [10.0, 1.0, 0.5], 0.20, reevaluated=0.40, marks={}),
        _record("pso", 1, [10.0, 1.0, 0.5], 0.21, reevaluated=0.41, marks={}),
        _record("pso", 2, [10.0, 1.0, 0.5], 0.22, reevaluated=0.42, marks={}),
    ]
    summary = summarize(records, ["ieho", "pso"], ["fixed_point", "scenario2"])
    assert summary["reevaluated"]["ieho"]["median"] == pytest.approx(0.33)
    # the median seed by the re-evaluated fitness: 0.32 (seed 1), 0.33 (seed 0), 0.36
    assert summary["representative"]["ieho"] == 0
    assert summary["reevaluated"]["ieho"]["ours"] == pytest.approx(0.33)
    md, csv_text = table4(summary, config)
    assert "re-evaluated median [IQR]" in md and "unbiased" in md
    ieho_row = next(line for line in md.splitlines() if line.startswith("| IEHO"))
    pso_row = next(line for line in md.splitlines() if line.startswith("| PSO"))
    assert "**0.33" in ieho_row and "**" not in pso_row  # ranked by the unbiased value
    assert "ieho,reevaluated,0" in csv_text
    assert "re-evaluated (unbiased) fitness ranks" in table5(summary, config)[0]
    quantities = {t["quantity"] for t in summary["ranksum"]}
    assert {"tuning fitness", "re-evaluated fitness"} <= quantities
    # without re-evaluations: ranked by the tuning fitness, pso bold
    for r in records:
        del r["reevaluation"]
    plain = summarize(records, ["ieho", "pso"], ["fixed_point", "scenario2"])
    assert plain["reevaluated"] == {} and plain["representative"]["ieho"] == 1
    md = table4(plain, config)[0]
    assert "re-evaluated median" not in md and "fresh noise" not in md
    assert "**" in next(line for line in md.splitlines() if line.startswith("| PSO"))


def test_ranksum_table_is_labelled_a_reproducibility_check(config):
    md, _ = ranksum_table({"ranksum": []}, config)
    assert md.startswith("# Reproducibility check over optimiser seeds")


def test_on_bound_text():
    assert on_bound_text({"lower": 0, "upper": 10, "runs": 10}) == "10/10 upper"
    assert on_bound_text({"lower": 2, "upper": 1, "runs": 10}) == "2/10 lower, 1/10 upper"
    assert on_bound_text({"lower": 0, "upper": 0, "runs": 4}) == "0/4"
    assert on_bound_text(None) == "–"
