"""Issue 7: realistic and robust tuning (docs/model.md#realistic_objective): noise, saturation,
ensembles, risk."""

import json

import jax
import numpy as np
import pytest
from cli_run import run_cli

import ieho_jax
from ieho_jax.sim import ensemble as ens
from ieho_jax.sim.api import evaluate, evaluate_ensemble
from ieho_jax.sim.objectives import OBJECTIVES, get_objective, robust_objective
from ieho_jax.sim.task import make_task, num_steps_for

jax.devices()  # initialise the backend before any in-process CLI call

GAINS = np.array([[5.0, 5.0, 0.05], [10.0, 2.0, 0.3], [2.0, 8.0, 0.0]])
SHORT = dict(T=4.0, dt=5e-3)  # 800 steps: cheap, still sees the early transient
REALISTIC = dict(noise=(0.01, 0.02), tau_max=20.0, rho=1e-3)
# One tiny robust run shared by the tune and CLI tests (one compile).
TINY_ROBUST = dict(algorithm="pso", objective="robust", population_size=6, num_generations=2,
                   ensemble=2, heldout=3, T=4.0, dt=5e-3, eval_dt=5e-3)


def test_realistic_defaults():
    obj = get_objective("realistic")
    assert dict(obj.options) == {"noise": (0.01, 0.02), "tau_max": 20.0, "rho": 1e-3}
    robust = get_objective("robust")
    assert dict(robust.options) == dict(obj.options)
    assert robust.ensemble.ensemble == 8 and robust.ensemble.risk == "mean"
    assert robust.realisations == 8 and obj.realisations == 1 and obj.ensemble is None
    assert robust.settings["ranges"]["u_amp"] == [2.0, 5.0]  # as configs hold them
    # the same settings give the same objective (and fitness function: no recompiles)
    assert robust_objective(4, "cvar", 0.25) is get_objective("robust", ensemble=4, risk="cvar",
                                                               cvar_alpha=0.25)
    assert OBJECTIVES["robust"] is get_objective("robust")


def test_noise_off_is_deterministic():
    base = evaluate(GAINS, **SHORT, tau_max=20.0, rho=1e-3)
    off = evaluate(GAINS, **SHORT, tau_max=20.0, rho=1e-3, noise=(0.0, 0.0), key=7)
    for name in ieho_jax.METRIC_NAMES:
        np.testing.assert_array_equal(np.asarray(base[name]), np.asarray(off[name]))
    n = num_steps_for(SHORT["T"], SHORT["dt"])
    task = make_task(**SHORT, noise=(0.0, 0.0), tau_max=20.0, rho=1e-3)
    assert task.num_steps() == n
    p, model = task.params(), task.model
    # robust with no noise and the ranges pinned to the nominal pulses: the nominal fitness
    d = p.disturbance
    pinned = {"u_amp": (3.5, 3.5), "w_amp": (7.0, 7.0), "u_start": (1.0, 1.0),
              "w_start": (2.0, 2.0)}
    rob = robust_objective(3, "worst", ranges=pinned, uncertainty=False)
    fr = jax.jit(lambda k, g, p: rob.fitness(k, g, p, model, n))(jax.random.key(5), GAINS, p)
    # model uncertainty on (the default) perturbs the plant: the fitness moves off nominal
    unc = robust_objective(3, "worst", ranges=pinned)
    fu = jax.jit(lambda k, g, p: unc.fitness(k, g, p, model, n))(jax.random.key(5), GAINS, p)
    assert not np.allclose(np.asarray(fu), np.asarray(fr), rtol=1e-4)
    early = evaluate(GAINS, **SHORT, tau_max=20.0, rho=1e-3,
                     disturbance=dict(u_start=1.0, u_end=3.0, w_start=2.0, w_end=4.0))
    assert not np.allclose(np.asarray(early.fitness), np.asarray(base.fitness))
    np.testing.assert_allclose(np.asarray(fr), np.asarray(early.fitness), rtol=1e-6)
    assert float(d.u_end - d.u_start) == 2.0


def test_same_key_same_noise_and_saturation():
    kw = dict(SHORT, noise=(0.05, 0.1), tau_max=3.0, rho=1e-3)
    a = evaluate(GAINS, key=11, **kw)
    b = evaluate(GAINS, key=jax.random.key(11), **kw)
    c = evaluate(GAINS, key=12, **kw)
    np.testing.assert_array_equal(np.asarray(a.fitness), np.asarray(b.fitness))
    assert not np.array_equal(np.asarray(a.fitness), np.asarray(c.fitness))
    assert np.all(np.asarray(a.max_torque) <= 3.0 + 1e-6)
    assert np.any(np.asarray(a.max_torque) >= 3.0 - 1e-6)  # the limit is actually hit
    with pytest.raises(ValueError, match="explicit PRNG key"):
        evaluate(GAINS, noise=(0.01, 0.02), **SHORT)


def test_ensemble_mean_equals_single_evaluations():
    k = 3
    key = jax.random.key(42)
    n = num_steps_for(SHORT["T"], SHORT["dt"])
    task = make_task(scenario="scenario1", **SHORT, **REALISTIC)
    p, model = task.params(), task.model
    ranges = {"u_start": (0.5, 2.0), "w_start": (1.0, 3.0)}  # pulses inside the 4 s run
    obj = robust_objective(k, "mean", ranges=ranges)
    fit = jax.jit(lambda key, g, p: obj.fitness(key, g, p, model, n))
    mean = np.asarray(fit(key, GAINS, p))
    real = ens.draw_realisations(key, k, p.disturbance, ranges)
    singles = []
    for i in range(k):
        noise_key, dist, mismatch = ens.realisation(real, i)
        assert 0.5 <= dist["u_start"] <= 2.0 and dist["u_end"] == pytest.approx(dist["u_start"] + 2)
        # model uncertainty (docs/model.md#model_uncertainty, on by default): factors in the default
        # ranges
        assert 0.8 <= mismatch["m_c"] <= 1.2 and 0.8 <= mismatch["I_c"] <= 1.2
        assert 0.98 <= mismatch["b"] <= 1.02 and mismatch["m_c"] != 1.0
        singles.append(np.asarray(evaluate(GAINS, **SHORT, **REALISTIC, key=noise_key,
                                           disturbance=dist, mismatch=mismatch).fitness))
        if i == 0:  # the controller keeps the nominal g1, g2: not the same as another robot
            robot = {name: getattr(task.robot, name) * f for name, f in mismatch.items()}
            known = evaluate(GAINS, **SHORT, **REALISTIC, key=noise_key, disturbance=dist,
                             robot=robot).fitness
            assert not np.allclose(np.asarray(known), singles[0], rtol=1e-4)
    singles = np.stack(singles)
    assert np.ptp(singles, axis=0).max() > 0  # the realisations differ
    np.testing.assert_allclose(mean, singles.mean(axis=0), rtol=1e-5)
    # without model uncertainty the same key gives the same noise and pulses, nominal plant
    off = robust_objective(k, "mean", ranges=ranges, uncertainty=False)
    fit_off = jax.jit(lambda key, g, p: off.fitness(key, g, p, model, n))
    mean_off = np.asarray(fit_off(key, GAINS, p))
    nominal = [np.asarray(evaluate(GAINS, **SHORT, **REALISTIC, key=ens.realisation(real, i)[0],
                                   disturbance=ens.realisation(real, i)[1]).fitness)
               for i in range(k)]
    np.testing.assert_allclose(mean_off, np.mean(nominal, axis=0), rtol=1e-5)
    # same key, same ensemble; another key, another one
    np.testing.assert_array_equal(mean, np.asarray(fit(key, GAINS, p)))
    assert not np.array_equal(mean, np.asarray(fit(jax.random.key(43), GAINS, p)))
    # the held-out key is fixed and none of the tuning ones
    assert np.array_equal(jax.random.key_data(ens.heldout_key()),
                          jax.random.key_data(ens.heldout_key()))
    assert not np.array_equal(jax.random.key_data(ens.heldout_key()),
                              jax.random.key_data(jax.random.key(ens.HELDOUT_SEED)))


def test_risk_aggregates_hand_case():
    v = np.array([[1.0, 5.0], [2.0, 5.0], [3.0, 5.0], [4.0, 5.0], [10.0, 5.0]])  # (K=5, P=2)
    np.testing.assert_allclose(ens.aggregate(v, "mean"), [4.0, 5.0])
    np.testing.assert_allclose(ens.aggregate(v, "worst"), [10.0, 5.0])
    np.testing.assert_allclose(ens.aggregate(v, "cvar", 0.2), [10.0, 5.0], rtol=1e-6)
    np.testing.assert_allclose(ens.aggregate(v, "cvar", 0.4), [7.0, 5.0], rtol=1e-6)
    np.testing.assert_allclose(ens.aggregate(v, "cvar", 0.3), [8.0, 5.0], rtol=1e-6)
    np.testing.assert_allclose(ens.aggregate(v, "cvar", 1.0), [4.0, 5.0], rtol=1e-6)
    s = ens.summarize({"fitness": v[:, 0]}, cvar_alpha=0.4)
    assert s["fitness"] == pytest.approx({"mean": 4.0, "worst": 10.0, "cvar": 7.0})


@pytest.mark.parametrize("kwargs, match", [
    (dict(ensemble=0), "integer >= 1"),
    (dict(ensemble=2.5), "integer >= 1"),
    (dict(risk="median"), "unknown risk"),
    (dict(cvar_alpha=0.0), r"\(0, 1\]"),
    (dict(ranges={"u_amp": (5.0, 2.0)}), "lo <= hi"),
    (dict(ranges={"bogus": (0, 1)}), "unknown range"),
])
def test_robust_bad_options(kwargs, match):
    with pytest.raises(ValueError, match=match):
        get_objective("robust", **kwargs)


def test_robust_options_only_for_robust():
    with pytest.raises(ValueError, match="only to objective='robust'"):
        ieho_jax.tune(objective="realistic", ensemble=4)


def test_realistic_lambda_sweep_has_interior_minimum():
    """k1 = 5, k2 = 0.05: noise + effort penalty give an interior optimum in lambda."""
    lams = np.linspace(0.5, 30.0, 12)
    g = np.stack([np.full_like(lams, 5.0), lams, np.full_like(lams, 0.05)], axis=1)
    f = np.asarray(evaluate(g, dt=5e-3, **REALISTIC, key=1).fitness)
    i = int(np.argmin(f))
    assert 0 < i < len(lams) - 1, (i, f)
    assert f[0] > 1.5 * f[i] and f[-1] > 1.5 * f[i]


@pytest.fixture(scope="module")
def robust_result():
    return ieho_jax.tune(**TINY_ROBUST)


def test_tune_robust_reports_heldout(robust_result):
    r = robust_result
    assert r.objective == "robust"
    task = r.config["task"]
    assert task["objective"]["ensemble"] == 2 and task["objective"]["heldout"] == 3
    assert task["noise"] == [0.01, 0.02] and task["tau_max"] == 20.0
    rm = r.robust_metrics
    assert rm["heldout"] == 3 and rm["risk"] == "mean"
    for name in ("fitness", "effort", "max_torque", "chattering"):
        assert rm[name]["mean"] <= rm[name]["cvar"] + 1e-6 <= rm[name]["worst"] + 2e-6
    if task["T"] < 15:  # no step at t >= 15 s: the peak error is unavailable (null)
        assert rm["peak_error"] == {"mean": None, "worst": None, "cvar": None}
    assert rm["max_torque"]["worst"] <= 20.0 + 1e-5
    assert rm["objective"] == pytest.approx(rm["fitness"]["mean"])
    # the held-out ensemble is fixed: evaluate_ensemble reproduces it
    per = evaluate_ensemble(r.best_gains, dt=5e-3, T=4.0, num_realisations=3,
                            noise=(0.01, 0.02), tau_max=20.0, rho=1e-3)
    assert float(np.mean(per["fitness"])) == pytest.approx(rm["fitness"]["mean"], rel=1e-6)
    json.dumps(r.to_dict())


def test_tune_noise_off_matches_evaluate():
    r = ieho_jax.tune(algorithm="pso", objective="realistic", noise=(0.0, 0.0),
                      population_size=6, num_generations=2, T=4.0, dt=5e-3, eval_dt=5e-3)
    # tune re-evaluates in a batch of 8 (EVAL_BATCH): the same batch gives the same bits
    m = evaluate(np.tile(r.best_gains, (8, 1)), dt=5e-3, T=4.0, tau_max=20.0, rho=1e-3)
    for name in ieho_jax.METRIC_NAMES:
        if name == "peak_error":  # T < 15 s: unavailable, None in the result, NaN in Metrics
            assert r.metrics[name] is None and np.isnan(float(m[name][0]))
            continue
        assert r.metrics[name] == float(m[name][0]), name
    assert r.robust_metrics is None
    # through the objective: the tuning fitness (sigma = 0) is the deterministic one
    f = evaluate(r.best_gains, dt=5e-3, T=4.0, tau_max=20.0, rho=1e-3).fitness
    assert r.best_fitness == pytest.approx(float(f), rel=1e-6)


def test_cli_robust_run(robust_result, capsys):
    argv = ["tune", "--algorithm", "pso", "--objective", "robust", "--ensemble", "2",
            "--heldout", "3", "--population-size", "6", "--num-generations", "2",
            "--T", "4", "--dt", "0.005", "--eval-dt", "0.005", "--json"]
    assert run_cli(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["config"]["task"]["objective"]["ensemble"] == 2
    assert out["best_gains"] == list(robust_result.best_gains)
    assert out["robust_metrics"]["heldout"] == 3


def test_cli_flags_reach_tune():
    from ieho_jax.cli import build_parser
    from ieho_jax.cli.common import task_kwargs

    args = build_parser().parse_args(["tune", "--objective", "robust", "--ensemble", "3",
                                      "--risk", "cvar", "--cvar-alpha", "0.5", "--noise",
                                      "0", "0.03", "--rho", "0.01", "--tau-max", "15"])
    assert task_kwargs(args) == dict(objective="robust", noise=(0.0, 0.03), rho=0.01,
                                     ensemble=3, risk="cvar", cvar_alpha=0.5, tau_max=15.0)
    assert args.tau_max == 15.0


@pytest.mark.parametrize("argv, match", [
    (["--objective", "robust", "--ensemble", "0"], "integer >= 1"),
    (["--noise", "-0.1", "0.02"], "--noise"),
    (["--noise", "0.01"], "expected 2 arguments"),
    (["--rho", "-1"], "--rho"),
    (["--ensemble", "4"], "only to --objective='robust'"),
    (["--objective", "robust", "--cvar-alpha", "1.5"], "--cvar-alpha"),
    (["--objective", "robust", "--risk", "median"], "invalid choice"),
    (["--heldout", "4"], "--heldout"),
])
def test_cli_bad_robust_flags_one_line(argv, match, capsys):
    assert run_cli(["tune"] + argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert match in err
