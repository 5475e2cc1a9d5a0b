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

import ieho_jax
from ieho_jax.cli import main as cli_main
from ieho_jax.report import study as report_study
from ieho_jax.sim.api import evaluate_ensemble
from ieho_jax.sim.ensemble import DEFAULT_HELDOUT
from ieho_jax.tuning import study

jax.devices()

ROOT = Path(__file__).resolve().parent.parent
TINY = ["--algorithms", "pso", "--seeds", "2", "--population-size", "8",
        "--num-generations", "2", "--T", "2", "--dt", "0.01", "--eval-dt", "0.01",
        "--scenarios", "scenario2"]


def run_cli(argv) -> int:
    try:
        return cli_main(argv)
    except SystemExit as exc:
        return exc.code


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


def test_study_rerun_resumes_without_running(tiny_study, capsys):
    out, argv = tiny_study
    before = {c: _records(out, c) for c in ("stsm", "pid")}
    capsys.readouterr()
    assert run_cli(argv) == 0
    text = capsys.readouterr().out
    assert "resumed stsm" in text and "ran " not in text
    assert {c: _records(out, c) for c in ("stsm", "pid")} == before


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


def test_controller_study_script_tiny(tmp_path):
    """The benchmark's smoke run: two parts (the contract box at the objective's own ρ,
    and ρ = 1e-2) in <out>/<objective>/<box>/rho<ρ>/, the main and paired tables, the
    Pareto figure over ρ and the JSON of every number."""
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
    # the Pareto view pools both ρ: two winners per seed
    pareto = result["pareto"]["realistic/contract"]
    assert {len(pareto[c]["ise"]) for c in ("stsm", "pid")} == {4}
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
