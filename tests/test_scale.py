"""The search scale per parameter (``scale=``, ``Gain.scale``, ``--scale NAME=log``): the
task setting and its config, the search box and its maps, the winners in natural units, and
the log-scale problem of issue 24 solved faster by every optimiser."""

import json
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from cli_run import run_cli

import ieho_jax
from ieho_jax.optimizers import OPTIMIZERS
from ieho_jax.physics.controllers import get_controller
from ieho_jax.util.errors import ParameterError
from ieho_jax.util.fingerprint import definition_hash

jax.devices()  # initialise the backend: in-process CLI calls must not change the device count

TINY = dict(population_size=10, num_generations=3, T=2.0, dt=0.01, eval_dt=0.01, num_clans=5)
BOUNDS = {"k1": (0.1, 30.0), "lam": (0.1, 30.0), "k2": (0.0, 0.5)}
LOG = {"k1": "log", "lam": "log"}


# ----------------------------------------------------------------------------------------
# The setting


def test_default_config_unchanged_and_linear_default():
    task = ieho_jax.make_task()
    assert task.scales == ("linear", "linear", "linear")
    assert "scale" not in task.to_config()
    # every scale given at its default writes the same config (run ids unchanged)
    same = ieho_jax.make_task(scale={"k1": "linear", "lam": "linear", "k2": "linear"})
    assert json.dumps(same.to_config()) == json.dumps(task.to_config())
    for controller in ("smc", "pid"):
        assert "scale" not in ieho_jax.make_task(controller=controller).to_config()


def test_config_round_trip():
    task = ieho_jax.make_task(scale=LOG, tuned=("k1", "lam", "k2", "k_x"))
    config = task.to_config()
    assert config["scale"] == {"k1": "log", "lam": "log", "k2": "linear", "k_x": "linear"}
    back = ieho_jax.make_task(json.loads(json.dumps(config)))
    assert back == task and back.scales == ("log", "log", "linear", "linear")
    assert back.to_config() == config


def test_merge_and_reset_like_bounds():
    task = ieho_jax.make_task(scale=LOG)
    assert task.replace(tuned=("lam", "k1")).scales == ("log", "log")  # names still tuned
    assert task.replace(tuned=("k2", "k1")).scales == ("linear", "log")
    assert task.replace(scale={"lam": "linear"}).scales == ("log", "linear", "linear")
    assert task.replace(controller="pid").scales == ("linear",) * 3  # a new controller resets
    assert task.replace(T=3.0).scales == task.scales
    assert ieho_jax.make_task(scale=("log", "linear", "linear")).scales[0] == "log"


def test_log_needs_positive_lower_bound_and_a_tuned_name():
    with pytest.raises(ParameterError) as info:
        ieho_jax.make_task(scale={"k2": "log"})  # k2's default box is [0, 1]
    assert "k2" in str(info.value) and "(0, 1)" in str(info.value)
    assert "scale" in info.value.parameters
    with pytest.raises(ParameterError, match="lower > 0"):
        ieho_jax.make_task(scale={"k1": "log"}, bounds={"k1": (0.0, 5.0)})
    with pytest.raises(ParameterError, match="'k_x', which is not tuned"):
        ieho_jax.make_task(scale={"k_x": "log"})
    with pytest.raises(ParameterError, match="'linear' or 'log'"):
        ieho_jax.make_task(scale={"k1": "exp"})
    with pytest.raises(ParameterError, match="needs 3 entries"):
        ieho_jax.make_task(scale=("log",))
    with pytest.raises(ParameterError, match="lower bound > 0"):
        ieho_jax.minimize(lambda x: jnp.sum(x, -1), (np.zeros(1), np.ones(1)), "random", 4, 2,
                          scale="log")
    # refused before anything runs: tune fails in make_task
    with pytest.raises(ParameterError, match="k2"):
        ieho_jax.tune(scale={"k2": "log"}, **TINY)


def test_gain_scale_is_the_default_and_checked():
    stsm = get_controller("stsm")
    log_k1 = stsm._replace(name="test_scale_log_k1",
                           gains=(stsm.gains[0]._replace(scale="log"),) + stsm.gains[1:])
    task = ieho_jax.make_task(controller=log_k1)
    assert task.scales == ("log", "linear", "linear")
    assert "scale" not in task.to_config()  # at the controller's defaults
    assert task.replace(scale={"k1": "linear"}).to_config()["scale"]["k1"] == "linear"
    bad = stsm._replace(name="test_scale_bad",
                        gains=stsm.gains[:2] + (stsm.gains[2]._replace(scale="log"),))
    with pytest.raises(ValueError, match="default bounds > 0"):
        ieho_jax.make_task(controller=bad)
    odd = stsm._replace(name="test_scale_odd",
                        gains=(stsm.gains[0]._replace(scale="cubic"),) + stsm.gains[1:])
    with pytest.raises(ValueError, match="scale 'cubic'"):
        ieho_jax.make_task(controller=odd)


def test_gain_fingerprint_unchanged_at_the_default_scale():
    class Gain(NamedTuple):  # the Gain of earlier versions (no scale)
        name: str
        lower: float
        upper: float
        unit: str = ""
        default: float | None = None
        description: str = ""
        domain: str = "real"

    Gain.__qualname__ = "Gain"  # a fingerprint names a NamedTuple by its qualified name
    new = ieho_jax.Gain("g", 0.5, 2.0, "1/s", 1.0, "a gain", "positive")
    old = Gain("g", 0.5, 2.0, "1/s", 1.0, "a gain", "positive")
    assert definition_hash((new,)) == definition_hash((old,))
    assert definition_hash((new._replace(scale="log"),)) != definition_hash((old,))


def test_search_box_and_maps_are_inverse():
    task = ieho_jax.make_task(scale=LOG, bounds=BOUNDS)
    lower, upper = task.search_box
    assert lower.dtype == upper.dtype == np.float64
    np.testing.assert_allclose(lower, [-1.0, -1.0, 0.0])
    np.testing.assert_allclose(upper, [np.log10(30.0), np.log10(30.0), 0.5])
    x = np.array([[-0.5, 1.2, 0.25], [0.0, -1.0, 0.0]])
    nat = task.to_natural(x)
    np.testing.assert_allclose(nat, [[10 ** -0.5, 10 ** 1.2, 0.25], [1.0, 0.1, 0.0]])
    np.testing.assert_allclose(task.to_search(nat), x, atol=1e-12)
    # jax arrays, traced too, give the same values
    jitted = jax.jit(task.to_natural)(jnp.asarray(x, jnp.float32))
    np.testing.assert_allclose(np.asarray(jitted), nat, rtol=1e-6)
    np.testing.assert_allclose(np.asarray(task.to_search(jnp.asarray(nat))), x, atol=1e-6)
    # no NaN gradient through a linear dimension whose 10**x would overflow
    g = jax.grad(lambda v: jnp.sum(task.to_natural(v)))(jnp.asarray([0.0, 0.0, 500.0]))
    assert np.all(np.isfinite(np.asarray(g)))
    plain = ieho_jax.make_task(bounds=BOUNDS)
    assert plain.to_natural(x) is x and plain.to_search(x) is x
    np.testing.assert_array_equal(plain.search_box[0], plain.box[0])


# ----------------------------------------------------------------------------------------
# Runs


def test_tune_reports_the_winner_in_natural_units():
    result = ieho_jax.tune(scale=LOG, bounds=BOUNDS, **TINY)
    best = np.asarray(result.best_solution)
    lo, hi = ieho_jax.make_task(bounds=BOUNDS).box
    assert np.all(best >= lo) and np.all(best <= hi)
    # the reported point is the one that scored best_fitness: re-evaluated (same dt, paper
    # objective, no noise) it gives the same fitness; log10 of it would not
    assert result.metrics["fitness"] == pytest.approx(result.best_fitness, rel=1e-4)
    assert result.config["task"]["scale"] == {"k1": "log", "lam": "log", "k2": "linear"}
    again = ieho_jax.tune(**result.config)
    assert again.best_solution == result.best_solution


def test_compare_and_gradient_winners_in_natural_units():
    lo, hi = ieho_jax.make_task(bounds=BOUNDS).box
    records = ieho_jax.compare(["pso"], ["scenario1"], [0, 1], tuning_scenario="scenario1",
                               scale=LOG,
                               bounds=BOUNDS,
                               **{k: v for k, v in TINY.items() if k != "num_clans"})
    for r in records:
        best = np.asarray(r["best_gains"])
        assert np.all(best >= lo) and np.all(best <= hi)
        assert r["metrics"]["scenario1"]["fitness"] == pytest.approx(r["best_fitness"],
                                                                     rel=1e-4)
    grad = ieho_jax.tune("adam", scale=LOG, bounds=BOUNDS, population_size=2,
                         num_generations=2, T=2.0, dt=0.01, eval_dt=0.01)
    best = np.asarray(grad.best_solution)
    assert np.all(best >= lo) and np.all(best <= hi) and np.isfinite(grad.best_fitness)
    assert grad.metrics["fitness"] == pytest.approx(grad.best_fitness, rel=1e-3)


def test_linear_scale_given_is_bitwise_the_default_run():
    a = ieho_jax.tune(**TINY)
    b = ieho_jax.tune(scale={"k1": "linear", "lam": "linear", "k2": "linear"}, **TINY)
    assert a.best_solution == b.best_solution and a.history == b.history
    assert a.best_fitness == b.best_fitness and a.config == b.config


def test_cli_scale_reaches_the_task(capsys):
    argv = ["tune", "--T", "2", "--dt", "0.01", "--eval-dt", "0.01", "--population-size", "10",
            "--num-generations", "2", "--num-clans", "5", "--json"]
    assert run_cli(argv + ["--scale", "k1=log", "--scale", "lam=LOG"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["config"]["task"]["scale"] == {"k1": "log", "lam": "log", "k2": "linear"}
    assert run_cli(argv + ["--scale", "k1=cubic"]) == 2
    assert "NAME=SCALE" in capsys.readouterr().err
    assert run_cli(argv + ["--scale", "k2=log"]) != 0
    assert "--scale of k2" in capsys.readouterr().err


# ----------------------------------------------------------------------------------------
# Issue 24's test: an optimum at 1e-3 in a [1e-5, 10] box


def _log_distance(x):
    return jnp.sum((jnp.log10(x) + 3.0) ** 2, axis=-1)


P, G, SEEDS = 32, 60, (0, 1, 2)
TARGET = 0.05 ** 2  # solved: |log10 x - (-3)| < 0.05
MARGIN = 0.6  # log's evaluations to target, summed over seeds, at most 0.6 x linear's
# NSGA-II's SBX and polynomial mutation scale their steps to the box and the parents' spread,
# so the log scale helps it less: measured 576 -> 352 evaluations (0.61).
MARGINS = {"nsga2": 0.7}


def _evaluations_to_target(algorithm: str, scale: str) -> np.ndarray:
    """Per seed: evaluations (P per generation, generation 0 included) until the best-so-far
    reaches TARGET; a run that never does counts the budget plus one generation."""
    r = ieho_jax.minimize(_log_distance, ([1e-5], [10.0]), algorithm, P, G, seed=SEEDS,
                          scale=scale, **({"num_clans": 4} if "eho" in algorithm else {}))
    out = []
    for h in np.asarray(r.history):
        hit = np.flatnonzero(h <= TARGET)
        out.append((hit[0] + 1) * P if hit.size else (G + 1) * P)
    best = np.asarray(r.best_solution)
    assert np.all((best >= 1e-5) & (best <= 10.0))  # natural units, inside the box
    return np.asarray(out)


@pytest.mark.parametrize("algorithm", sorted(OPTIMIZERS))
def test_log_scale_solves_a_problem_spanning_six_decades_faster(algorithm):
    """D = 1, P = 32, G = 60, seeds 0-2. Measured (evaluations per seed, linear -> log):
    cmaes 384/384/704 -> 32/64/64, de 416/320/320 -> 64/160/32, eho never -> 608/1472/32,
    gwo 160/160/160 -> 96/96/32, ieho 1024/832/1056 -> 192/128/32, pso 736/1184/never ->
    96/96/32, random never -> 64/64/32. (In D = 2 GWO's pull towards the origin, near the
    optimum in natural units, makes linear the faster there: the margin is per problem.)"""
    log = _evaluations_to_target(algorithm, "log")
    linear = _evaluations_to_target(algorithm, "linear")
    assert np.all(log <= G * P), f"{algorithm} with scale='log' did not solve it: {log}"
    assert log.sum() <= MARGINS.get(algorithm, MARGIN) * linear.sum(), (algorithm, log, linear)
