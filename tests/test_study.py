"""The controller study: ``compare --controllers`` (tables, figures, resume), its evaluation
of the winners (chattering, held-out ensemble with model uncertainty), statistics, bad input,
and the benchmark script on a tiny budget."""

import json
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest
from cli_run import run_cli

import ieho_jax
from ieho_jax.report import study as report_study
from ieho_jax.sim.api import evaluate_ensemble
from ieho_jax.sim.ensemble import DEFAULT_HELDOUT
from ieho_jax.tuning import study

jax.devices()

ROOT = Path(__file__).resolve().parent.parent
TINY = ["--algorithms", "pso", "--seeds", "2", "--population-size", "8",
        "--num-generations", "2", "--T", "2", "--dt", "0.01", "--eval-dt", "0.01",
        "--scenarios", "scenario2"]


# The figures the tiny study saved, by file name (kept to look at their axes).
DRAWN = {}


@pytest.fixture(scope="module")
def tiny_study(tmp_path_factory):
    out = tmp_path_factory.mktemp("study") / "out"
    argv = ["compare", "--controllers", "stsm,pid", "--objective", "realistic", *TINY,
            "--out", str(out)]
    save = report_study.save_figure

    def keep(fig, path):
        DRAWN[Path(path).name] = fig
        save(fig, path)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(report_study, "save_figure", keep)
        assert run_cli(argv) == 0
    return out, argv


def _records(out, controller):
    return json.loads((out / controller / "records" / "pso.json").read_text())


@pytest.mark.slow  # the tiny_study fixture (a whole CLI study) runs first, on one worker
def test_study_writes_tables_figures_and_records(tiny_study):
    out, _ = tiny_study
    for name in ("study_table.md", "study_table.csv", "study_gains.md", "study_ranksum.md",
                 "study_ranksum.csv", "study_summary.json", "fig_heldout_boxplot.png",
                 "fig_ise_effort.png", "fig_controllers_scenario2_pso.png", "config.json"):
        assert (out / name).stat().st_size > 0, name
    summary = json.loads((out / "study_summary.json").read_text())
    assert set(summary["cells"]["pso"]) == {"stsm", "pid"}
    table = (out / "study_table.md").read_text()
    assert "| PSO | pid |" in table and "Held-out robust ensemble" in table
    for c, names in (("stsm", ["k1", "lam", "k2"]), ("pid", ["Kp", "Ki", "Kd"])):
        records = _records(out, c)
        assert [r["seed"] for r in records] == [0, 1]
        for r in records:
            assert r["tuned"] == names and r["controller"] == c
            assert set(r["study"]) == {"fixed_point", "scenario2", "heldout"}
            held = r["study"]["heldout"]
            assert len(held["fitness_per_realisation"]) == DEFAULT_HELDOUT
            assert held["fitness"] == pytest.approx(np.mean(held["fitness_per_realisation"]))
    # the summary's medians are the records' medians
    fit = [r["best_fitness"] for r in _records(out, "pid")]
    assert summary["cells"]["pso"]["pid"]["tuning/fitness"]["median"] == pytest.approx(
        float(np.median(fit)))
    ranks = [t for t in summary["ranksum"] if t["quantity"] == "heldout/fitness"]
    assert len(ranks) == 1 and {ranks[0]["a"], ranks[0]["b"]} == {"stsm", "pid"}


def _strict_json(path):
    """A file's JSON, refusing NaN / Infinity (not standard JSON)."""
    def refuse(token):
        raise ValueError(f"{path} holds {token}")

    return json.loads(Path(path).read_text(), parse_constant=refuse)


@pytest.mark.slow  # the tiny_study fixture (a whole CLI study) runs first, on one worker
def test_study_figures_have_units_shared_ranges_and_steady_torque_limits(tiny_study):
    from ieho_jax.report import figures

    box = DRAWN["fig_heldout_boxplot.png"].axes
    assert box[0].get_ylabel() == report_study.heldout_fitness_label(1e-3)
    assert box[0].get_ylabel().endswith("(m² s)")
    assert all(ax.get_ylim() == box[0].get_ylim() for ax in box)
    (ax,) = DRAWN["fig_ise_effort.png"].axes
    xy = np.concatenate([c.get_offsets() for c in ax.collections])
    for values, scale in ((xy[:, 0], ax.get_xscale()), (xy[:, 1], ax.get_yscale())):
        wide = values.min() > 0 and values.max() / values.min() > figures.LOG_RATIO
        assert scale == ("log" if wide else "linear")
    torque = [a for a in DRAWN["fig_controllers_scenario2_pso.png"].axes
              if a.get_ylabel().startswith("τ")]
    assert len(torque) == 2
    for a in torque:
        lo, hi = a.get_ylim()
        for line in a.get_lines():
            t, tau = line.get_data()
            steady = tau[t >= min(figures.TORQUE_TRANSIENT_S, t[-1] / 2)]
            assert lo <= steady.min() and steady.max() <= hi
        clipped = any(not lo <= v <= hi for line in a.get_lines() for v in line.get_ydata())
        assert ("start transient clipped" in a.get_title(loc="right")) == clipped


@pytest.mark.slow  # the tiny_study fixture (a whole CLI study) runs first, on one worker
def test_study_files_are_standard_json_with_null_for_unavailable_metrics(tiny_study):
    """T = 2 s < 15 s: the peak error after 15 s is unavailable, written as null (it was
    NaN in records.json, study_summary.json and every controller's records)."""
    out, _ = tiny_study
    paths = sorted(out.rglob("*.json"))
    assert {p.name for p in paths} >= {"records.json", "study_summary.json", "pso.json"}
    for path in paths:
        _strict_json(path)
    for c in ("stsm", "pid"):
        for r in _strict_json(out / c / "records" / "pso.json"):
            assert r["study"]["heldout"]["peak_error"] is None
            assert r["study"]["scenario2"]["peak_error"] is None
            assert r["study"]["heldout"]["fitness"] > 0
    summary = _strict_json(out / "study_summary.json")
    assert summary["cells"]["pso"]["pid"]["heldout/peak_error"]["median"] is None


class _Stop(Exception):
    pass


@pytest.mark.parametrize("objective", ["realistic", "robust"])
def test_study_heldout_flag_for_every_objective(objective, tmp_path, monkeypatch):
    """--heldout sets the study's held-out ensemble for any objective (refused before for a
    non-robust one; a crash, 'multiple values for keyword argument', for the robust one);
    for the robust objective it is the objective's own held-out setting too."""
    seen = {}

    def stop(setup, **kwargs):
        seen["setup"] = setup
        raise _Stop

    monkeypatch.setattr(study, "run_study", stop)
    with pytest.raises(_Stop):
        run_cli(["compare", "--controllers", "stsm,pid", "--objective", objective,
                 "--heldout", "3", *TINY, "--out", str(tmp_path / "out")])
    setup = seen["setup"]
    assert setup.heldout == 3 and setup.config["heldout"] == 3
    for cmp in setup.compares.values():
        ensemble = cmp.task.objective.ensemble
        assert (ensemble.heldout if ensemble is not None else None) == (
            3 if objective == "robust" else None)
    assert study.prepare_study(["stsm"], ["pso"], objective=objective).heldout == DEFAULT_HELDOUT


@pytest.mark.slow  # a whole study (two controllers, robust ensembles): about a minute
def test_the_issues_robust_study_command_runs(tmp_path):
    """``compare --controllers stsm,pid --objective robust --heldout 3 --out D`` (always
    failed before), on a tiny budget: every winner evaluated on 3 held-out realisations."""
    out = tmp_path / "D"
    tiny = ["--algorithms", "pso", "--seeds", "2", "--population-size", "8",
            "--num-generations", "2", "--T", "1", "--dt", "0.02", "--eval-dt", "0.02",
            "--scenarios", "scenario2", "--ensemble", "2"]
    assert run_cli(["compare", "--controllers", "stsm,pid", "--objective", "robust",
                    "--heldout", "3", *tiny, "--out", str(out)]) == 0
    config = _strict_json(out / "config.json")
    assert config["heldout"] == 3
    assert {c["task"]["objective"]["heldout"] for c in config["compare"].values()} == {3}
    for c in ("stsm", "pid"):
        for r in _strict_json(out / c / "records" / "pso.json"):
            assert len(r["study"]["heldout"]["fitness_per_realisation"]) == 3
    for path in out.rglob("*.json"):
        _strict_json(path)


@pytest.mark.slow  # the tiny_study fixture (a whole CLI study) runs first, on one worker
def test_study_evaluation_recomputed_independently(tiny_study):
    """Chattering is the torques' total variation; the held-out ensemble uses the realistic
    conditions with model uncertainty (different from the same ensemble without it)."""
    out, _ = tiny_study
    r = _records(out, "pid")[0]
    kw = dict(controller="pid", T=2.0, noise=(0.01, 0.02), tau_max=20.0, rho=1e-3)
    from ieho_jax.tuning.engine import eval_key

    traj = ieho_jax.simulate(np.asarray(r["best_gains"]), scenario="scenario2", dt=0.01,
                             key=eval_key(), **kw)
    tv = (np.abs(np.diff(np.asarray(traj.tau_r))).sum()
          + np.abs(np.diff(np.asarray(traj.tau_l))).sum())
    sc2 = r["study"]["scenario2"]
    assert sc2["chattering"] == pytest.approx(float(tv), rel=1e-5)
    m = traj.metrics
    assert sc2["ise"] == pytest.approx(float(m.ise_x + m.ise_y), rel=1e-5)
    assert sc2["max_torque"] == pytest.approx(float(m.max_torque), rel=1e-5)
    held = evaluate_ensemble(np.asarray(r["best_gains"]), scenario="scenario1",
                                      dt=0.01, objective="robust", **kw)
    np.testing.assert_allclose(r["study"]["heldout"]["fitness_per_realisation"],
                               held["fitness"], rtol=1e-5)
    nominal = evaluate_ensemble(np.asarray(r["best_gains"]), scenario="scenario1",
                                         dt=0.01, objective="robust", uncertainty=False, **kw)
    assert not np.allclose(nominal["fitness"], held["fitness"], rtol=1e-6)


@pytest.mark.slow  # the tiny_study fixture (a whole CLI study) runs first, on one worker
def test_study_rerun_resumes_without_running(tiny_study, capsys):
    out, argv = tiny_study
    before = {c: _records(out, c) for c in ("stsm", "pid")}
    capsys.readouterr()
    assert run_cli(argv) == 0
    text = capsys.readouterr().out
    assert "resumed stsm" in text and "ran " not in text
    assert {c: _records(out, c) for c in ("stsm", "pid")} == before


@pytest.mark.slow  # the tiny_study fixture (a whole CLI study) runs first, on one worker
def test_study_with_another_config_is_refused(tiny_study, capsys):
    out, argv = tiny_study
    argv = [a if a != "realistic" else "paper" for a in argv]
    assert run_cli(argv) == 2
    assert "another configuration" in capsys.readouterr().err


def test_cascade_tunes_the_kinematic_constants_of_every_controller():
    setup = study.prepare_study(["smc", "pid"], ["pso"], tuned="k_x,k_y",
                                bounds={"k_x": (0.1, 3.0)})
    assert setup.compares["smc"].task.tuned == ("c", "K", "phi", "k_x", "k_y")
    assert setup.compares["pid"].task.tuned == ("Kp", "Ki", "Kd", "k_x", "k_y")
    assert setup.compares["pid"].task.lower[3:] == (0.1, 0.05)


@pytest.mark.parametrize("kwargs, match", [
    (dict(controllers=["stsm", "stsm"]), "must not repeat"),
    (dict(controllers=["lqr"]), "unknown controller"),
    (dict(tuned=("k1",)), "is a controller gain"),
    (dict(tuned=("a",)), "unknown kinematic constant"),
    (dict(tuned=("k_x", "k_x")), "repeats"),
    (dict(tuned=("k_x",), bounds={"k_y": (0.1, 1.0)}), "no listed controller tunes"),
    (dict(tuned=("k_x",), bounds={"k_x": (-1.0, 1.0)}), "must be > 0"),
    (dict(controller="pid"), "pass controllers="),
])
def test_bad_study_input(kwargs, match):
    args = {"controllers": ["stsm", "pid"], **kwargs}
    with pytest.raises((ValueError, TypeError), match=match):
        study.prepare_study(args.pop("controllers"), ["pso"], **args)


def test_cli_controller_and_controllers_conflict(tmp_path, capsys):
    rc = run_cli(["compare", "--controllers", "stsm,pid", "--controller", "smc", *TINY,
                  "--out", str(tmp_path / "x")])
    assert rc == 2 and "not both" in capsys.readouterr().err


def test_total_variation_hand_case():
    tau_r = np.array([[0.0, 1.0], [2.0, 1.0], [1.0, 1.0]])
    tau_l = np.array([[0.0, 0.0], [-1.0, 0.0], [1.0, 3.0]])
    np.testing.assert_allclose(study.total_variation(tau_r, tau_l), [2 + 1 + 1 + 2, 3.0])


@pytest.mark.slow  # two parts of the benchmark script
def test_controller_study_script_tiny(tmp_path):
    """The benchmark's smoke run: two parts (the contract box at the objective's own ρ,
    and ρ = 1e-2) in <out>/<objective>/<box>/rho<ρ>/, the main and paired tables, the
    NSGA-II ISE-effort fronts and the JSON of every number."""
    out = tmp_path / "cs"
    cmd = [sys.executable, str(ROOT / "benchmarks" / "controller_study.py"), "--tiny",
           "--objectives", "realistic", "--boxes", "contract", "--controllers", "stsm,pid",
           "--algorithms", "pso", "--rhos", "1e-3,1e-2", "--out", str(out)]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=900)
    assert proc.returncode == 0, proc.stderr[-2000:]
    # the objective's own ρ passes no --rho; the contract box passes each Gain's bounds
    assert "--rho" not in next(ln for ln in proc.stderr.splitlines()
                               if ln.startswith("+ ") and "rho0.001" in ln)
    assert "--bounds stsm.k2=0.0,1.0" in proc.stderr and "--rho 0.01" in proc.stderr
    part = out / "realistic" / "contract"
    config = json.loads((part / "rho0.01" / "config.json").read_text())
    assert config["compare"]["pid"]["task"]["rho"] == 0.01
    table = (out / "main_table.md").read_text()
    assert "| realistic | contract | 0.001 | pso | stsm | 2 |" in table
    assert "| realistic | contract | 0.01 | pso | pid | 2 |" in table
    assert "re-evaluated fitness (unbiased)" in table and "on a bound" in table
    assert "| pso | stsm | pid |" in (out / "paired_table.md").read_text().replace(
        "| pso | pid | stsm |", "| pso | stsm | pid |")
    result = json.loads((out / "controller_study.json").read_text())
    assert set(result["parts"]) == {"realistic/contract/rho0.001", "realistic/contract/rho0.01"}
    counts = result["parts"]["realistic/contract/rho0.001"]["on_bound_counts"]["pso"]
    assert set(counts["stsm"]) == {"k1", "lam", "k2"} and counts["pid"]["Kd"]["runs"] == 2
    # the ISE-effort fronts: NSGA-II per controller, one figure, one shared reference point
    pareto = result["pareto"]["realistic/contract"]
    for c in ("stsm", "pid"):
        assert len(pareto[c]["ise"]) == len(pareto[c]["effort"]) == len(pareto[c]["values"]) >= 1
        saved = json.loads((out / "pareto" / "realistic" / "contract" / f"{c}.json").read_text())
        assert saved["kind"] == "pareto" and saved["config"]["population_size"] == 8
        assert all(e <= r for e, r in zip(pareto[c]["effort"],
                                          [pareto["reference_point"][1]] * 99))
    assert (out / "fig_pareto_realistic_contract.png").stat().st_size > 0


def test_resumed_study_evaluation_is_bitwise_the_uninterrupted_one():
    """Issue 27 item 12: a record whose study evaluation was lost is evaluated again alone,
    with the batch layout of the run that first evaluated it: the same numbers to the bit."""
    setup = study.prepare_study(["stsm"], ["pso"], seeds=3, population_size=8,
                                num_generations=2, T=2.0, dt=0.01, eval_dt=0.01,
                                scenarios=["scenario2"], heldout=4, objective="realistic")
    full = study.run_study(setup)["stsm"]
    damaged = json.loads(json.dumps(full))
    del damaged[1]["study"], damaged[1]["study_heldout"]
    redone = []
    again = study.run_study(setup, done={"stsm": damaged},
                            on_batch=lambda c, a, records: redone.extend(records))
    assert [r["seed"] for r in redone] == [0, 1, 2]  # the batch, its seed 1 evaluated again
    same = [json.dumps(r, sort_keys=True) for r in (again["stsm"], full)]
    assert same[0] == same[1]  # every number, NaN (no peak_error at T < 15 s) included


# ----------------------------------------------------------------------------------------
# Issue 24 item 5: paired tests, on-bound counts, rho*effort, chattering per second


def _hand_record(algorithm, seed, gains, fitness, per, on_bound=None):
    """A finished study record built by hand: per = {metric: per-realisation list}."""
    zero = {m: 0.0 for m in study.METRICS + study.NEW_METRICS}
    held = {**zero, "fitness": float(np.mean(per["fitness"])),
            **{f"{m}_per_realisation": list(v) for m, v in per.items()}}
    r = {"algorithm": algorithm, "seed": seed, "tuned": ["k1", "k2"], "best_gains": gains,
         "best_fitness": fitness, "study": {"scenario2": dict(zero), "heldout": held},
         "study_heldout": len(per["fitness"]), "study_version": study.STUDY_VERSION}
    if on_bound is not None:
        r["on_bound"] = on_bound
    return r


def _per(fitness, ise):
    fitness, ise = np.asarray(fitness, float), np.asarray(ise, float)
    return {"fitness": fitness, "ise": ise, "effort_term": fitness - ise}


def test_paired_test_is_the_hand_computation_with_scipy():
    """Per realisation, each controller's value is the mean over its seeds' winners; the
    Wilcoxon signed-rank test, mean difference, t interval and wins are those of scipy by
    hand on those means."""
    from scipy.stats import t, wilcoxon

    fa = [[0.50, 0.61, 0.50, 0.70], [0.52, 0.60, 0.52, 0.69]]  # stsm, two seeds
    fb = [[0.49, 0.57, 0.56, 0.64], [0.47, 0.59, 0.54, 0.66]]  # pid
    ia = [[0.4, 0.5, 0.45, 0.6], [0.41, 0.49, 0.47, 0.58]]
    ib = [[0.39, 0.47, 0.46, 0.50], [0.37, 0.50, 0.44, 0.55]]
    results = {
        "stsm": [_hand_record("pso", s, [1.0, 2.0], 0.5, _per(fa[s], ia[s])) for s in (0, 1)],
        "pid": [_hand_record("pso", s, [1.0, 2.0], 0.4, _per(fb[s], ib[s])) for s in (0, 1)],
    }
    summary = study.summarize_study(results, ["pso"], ["scenario2"])
    tests = {q["quantity"]: q for q in summary["paired"]}
    assert set(tests) == set(study.PAIRED_QUANTITIES)
    for q, (xa, xb) in {"heldout/fitness": (fa, fb), "heldout/ise": (ia, ib),
                        "heldout/effort_term": (np.subtract(fa, ia),
                                                np.subtract(fb, ib))}.items():
        a, b = np.mean(xa, axis=0), np.mean(xb, axis=0)
        d = a - b
        ref = wilcoxon(a, b)
        half = t.ppf(0.975, 3) * np.std(d, ddof=1) / 2.0
        got = tests[q]
        assert (got["a"], got["b"], got["n"]) == ("stsm", "pid", 4)
        assert got["W"] == pytest.approx(float(ref.statistic))
        assert got["p_value"] == pytest.approx(float(ref.pvalue))
        assert got["mean_difference"] == pytest.approx(float(np.mean(d)))
        assert got["ci95"] == pytest.approx([np.mean(d) - half, np.mean(d) + half])
        assert (got["wins_a"], got["wins_b"]) == (int(np.sum(d < 0)), int(np.sum(d > 0)))
    fit = tests["heldout/fitness"]
    assert (fit["wins_a"], fit["wins_b"], fit["method"]) == (1, 3, "exact")
    # U of the rank-sum check is stsm's: every stsm tuning fitness above pid's
    rank = next(r for r in summary["ranksum"] if r["quantity"] == "tuning/fitness")
    assert rank["U"] == 4.0


def test_paired_test_identical_values_and_old_records():
    """All differences 0: p = 1 and no crash; records evaluated by the first version (no
    ise / effort_term lists, no new metrics) are read: NaN cells, no paired test for them."""
    from ieho_jax.tuning.stats import paired_test

    same = paired_test([0.5, 0.6, 0.7], [0.5, 0.6, 0.7])
    assert (same["p_value"], same["W"], same["wins_a"], same["wins_b"]) == (1.0, 0.0, 0, 0)
    assert same["ci95"] == [0.0, 0.0] and same["method"] == "identical"
    tied = paired_test([1.0, 2.0, 3.0, 4.0], [2.0, 3.0, 4.0, 5.0])  # tied |d|: permutation
    assert tied["method"] == "permutation" and tied["p_value"] == pytest.approx(0.125)
    per = _per([0.5, 0.6, 0.7], [0.4, 0.5, 0.6])
    results = {c: [_hand_record("pso", s, [1.0, 2.0], 0.5, per) for s in (0, 1)]
               for c in ("stsm", "pid")}
    summary = study.summarize_study(results, ["pso"], ["scenario2"])
    assert {t["p_value"] for t in summary["paired"]} == {1.0}
    for rs in results.values():
        for r in rs:
            held = r["study"]["heldout"]
            for key in ("ise_per_realisation", "effort_term_per_realisation",
                        *study.NEW_METRICS):
                del held[key]
            del r["study_version"]
    summary = study.summarize_study(results, ["pso"], ["scenario2"])
    assert [t["quantity"] for t in summary["paired"]] == ["heldout/fitness"]
    cell = summary["cells"]["pso"]["pid"]
    assert np.isnan(cell["heldout/effort_term"]["median"])
    assert np.isnan(cell["tuning/reevaluated"]["median"])  # no record["reevaluation"]


def test_on_bound_counts_from_records_and_from_bounds():
    per = _per([0.5, 0.6], [0.4, 0.5])
    stsm = [_hand_record("pso", 0, [1.0, 2.0], 0.5, per, on_bound={"k2": "upper"}),
            _hand_record("pso", 1, [1.0, 2.0], 0.5, per, on_bound={"k2": "upper",
                                                                   "k1": "lower"}),
            _hand_record("pso", 2, [1.0, 2.0], 0.5, per, on_bound={})]
    # no on_bound key: computed from best_gains and the given box (0.1 % of the width)
    pid = [_hand_record("pso", 0, [0.0, 5.0], 0.4, per),
           _hand_record("pso", 1, [0.0005, 9.995], 0.4, per),
           _hand_record("pso", 2, [0.5, 9.0], 0.4, per)]
    summary = study.summarize_study({"stsm": stsm, "pid": pid}, ["pso"], ["scenario2"],
                                    bounds={"pid": ([0.0, 0.0], [1.0, 10.0])})
    counts = summary["on_bound_counts"]["pso"]
    assert counts["stsm"] == {"k1": {"lower": 1, "upper": 0}, "k2": {"lower": 0, "upper": 2}}
    assert counts["pid"] == {"k1": {"lower": 2, "upper": 0}, "k2": {"lower": 0, "upper": 1}}
    from ieho_jax.report.study import on_bound_text

    assert on_bound_text(counts["stsm"], 3) == "k1: 1/3 lower, k2: 2/3 upper"


@pytest.fixture(scope="module")
def tiny_setups():
    kw = dict(seeds=2, population_size=8, num_generations=2, T=3.0, dt=0.01, eval_dt=0.01,
              scenarios=["scenario2"], heldout=4)
    with pytest.warns(Warning):  # tuning on scenario1, evaluating on scenario2
        return {objective: study.prepare_study(["pid"], ["pso"], objective=objective, **kw,
                                               **({"control_dt": 0.02}
                                                  if objective == "hardware" else {}))
                for objective in ("paper", "realistic", "hardware")}


GAINS = np.array([[20.0, 1.0, 0.5], [40.0, 2.0, 0.0]])  # Kp, Ki, Kd of two winners


def test_noise_free_chattering_below_noisy_and_equal_without_noise(tiny_setups):
    noisy = study.evaluate_winners(GAINS, tiny_setups["realistic"].compares["pid"], 4)
    quiet = study.evaluate_winners(GAINS, tiny_setups["paper"].compares["pid"], 4)
    for row in noisy:
        for ev in ("scenario2", "heldout"):
            m = row[ev]
            assert m["chattering_noise_free_per_s"] < 0.9 * m["chattering_per_s"]
            assert m["chattering_per_s"] == pytest.approx(m["chattering"] / 3.0)
    for row in quiet:  # the paper objective has no noise: the rerun is the same run
        m = row["scenario2"]
        assert m["chattering_noise_free_per_s"] == m["chattering_per_s"]
        assert m["effort_term"] == 0.0  # rho = 0 on the paper objective
        held = row["heldout"]  # held-out: realistic conditions, noisy
        assert held["chattering_noise_free_per_s"] < held["chattering_per_s"]
    held = noisy[0]["heldout"]
    np.testing.assert_allclose(np.add(held["ise_per_realisation"],
                                      held["effort_term_per_realisation"]),
                               held["fitness_per_realisation"], rtol=1e-5)
    assert held["effort_term"] == pytest.approx(1e-3 * held["effort"], rel=1e-6)


def test_hardware_heldout_keeps_the_sampled_data_settings(tiny_setups):
    """The held-out evaluation of a hardware task runs its sampled-data robot (it fell back
    to the continuous-time robot: task.replace(objective="robust") dropped control_dt)."""
    cmp = tiny_setups["hardware"].compares["pid"]
    held = study.heldout_task(cmp.task)
    assert (held.control_dt, held.integrator, held.delay) == (0.02, "rk4", 1)
    assert held.objective.name == "robust"
    hw = study.evaluate_winners(GAINS, cmp, 4)
    rl = study.evaluate_winners(GAINS, tiny_setups["realistic"].compares["pid"], 4)
    ref = evaluate_ensemble(GAINS[0], scenario="scenario1", dt=0.01, T=3.0,
                            controller="pid", objective="robust", control_dt=0.02,
                            integrator="rk4", delay=1, num_realisations=4)
    np.testing.assert_allclose(hw[0]["heldout"]["fitness_per_realisation"], ref["fitness"],
                               rtol=1e-5)
    assert not np.allclose(hw[0]["heldout"]["fitness_per_realisation"],
                           rl[0]["heldout"]["fitness_per_realisation"], rtol=1e-3)


def test_old_study_records_are_evaluated_again_not_tuned_again(tiny_setups):
    """A record without study_version (the first evaluation) is evaluated again when the
    study resumes; its tuning is kept; one of this version is left alone."""
    from ieho_jax.report.study import check_study_evaluation

    setup = tiny_setups["realistic"]
    full = study.run_study(setup)["pid"]
    assert {r["study_version"] for r in full} == {study.STUDY_VERSION}
    old = json.loads(json.dumps(full))
    for r in old:
        del r["study_version"]
        for key in ("ise_per_realisation", "effort_term_per_realisation",
                    *study.NEW_METRICS):
            del r["study"]["heldout"][key]
        r["history"] = [h + 1.0 for h in r["history"]]  # marks the tuning as kept
    assert check_study_evaluation(old[0], ["scenario2"], 4) is None
    redone = []
    again = study.run_study(setup, done={"pid": old},
                            on_batch=lambda c, a, records: redone.extend(records))["pid"]
    assert [r["seed"] for r in redone] == [0, 1]
    for r, f in zip(again, full):
        assert r["history"] == [h + 1.0 for h in f["history"]]  # not tuned again
        assert r["study_version"] == study.STUDY_VERSION
        assert json.dumps(r["study"], sort_keys=True) == json.dumps(f["study"],
                                                                    sort_keys=True)
    redone.clear()
    study.run_study(setup, done={"pid": again},
                    on_batch=lambda c, a, records: redone.extend(records))
    assert redone == []


@pytest.mark.slow  # the tiny_study fixture (a whole CLI study) runs first, on one worker
def test_study_writes_the_paired_table_and_the_new_columns(tiny_study):
    out, _ = tiny_study
    summary = json.loads((out / "study_summary.json").read_text())
    paired = [t for t in summary["paired"] if t["quantity"] == "heldout/fitness"]
    assert len(paired) == 1 and paired[0]["n"] == DEFAULT_HELDOUT
    assert paired[0]["wins_a"] + paired[0]["wins_b"] <= DEFAULT_HELDOUT
    assert set(summary["on_bound_counts"]["pso"]) == {"stsm", "pid"}
    md = (out / "study_paired.md").read_text()
    assert "Wilcoxon" in md and "| PSO | held-out fitness | stsm | pid |" in md
    assert (out / "study_paired.csv").read_text().startswith("algorithm,quantity,a,b,n,")
    table = (out / "study_table.md").read_text()
    for text in ("best of noisy evaluations", "re-evaluated on fresh noise", "ρ·effort",
                 "noise-free TV(τ)/T (N m/s)", "on a bound"):
        assert text in table, text
    assert "Reproducibility check" in (out / "study_ranksum.md").read_text()


def test_study_table_ranks_by_the_reevaluated_fitness():
    """pid's tuning fitness is the lower, but re-evaluated on fresh noise stsm's is: the
    table ranks stsm first, and by the tuning fitness when a controller lacks it."""
    from ieho_jax.report.study import study_table

    with pytest.warns(Warning):
        setup = study.prepare_study(["stsm", "pid"], ["pso"], seeds=2, T=3.0, dt=0.01,
                                    eval_dt=0.01, scenarios=["scenario2"], heldout=2)
    per = _per([0.5, 0.6], [0.4, 0.5])
    res = {c: [_hand_record("pso", s, [1.0, 2.0], f, per) for s in (0, 1)]
           for c, f in (("stsm", 0.5), ("pid", 0.4))}
    for c, again in (("stsm", 0.55), ("pid", 0.6)):
        for r in res[c]:
            r["reevaluation"] = {"mean": again}
    md, csv_text = study_table(study.summarize_study(res, ["pso"], ["scenario2"]), setup)
    assert "| PSO | stsm | 1 | 0.5 [0.5, 0.5] | 0.55 [0.55, 0.55] |" in md
    assert "| PSO | pid | 2 | 0.4 [0.4, 0.4] | 0.6 [0.6, 0.6] |" in md
    assert "pso,pid,tuning/reevaluated,0.6,0.6,0.6,2" in csv_text
    for r in res["stsm"]:
        del r["reevaluation"]
    md, _ = study_table(study.summarize_study(res, ["pso"], ["scenario2"]), setup)
    assert "| PSO | pid | 1 | 0.4 [0.4, 0.4] |" in md
