"""IPOP-/BIPOP-CMA-ES (ieho_jax.optimizers.restart): restarts, budgets, masking, stop rules.

Every run shares one fitness (its mode a traced argument) in D = 2, so the whole file compiles
one program per padded population size (8, 16, 32).
"""

import math

import jax.numpy as jnp
import numpy as np
import pytest

from ieho_jax import minimize
from ieho_jax.optimizers import restart as R

D = 2
BOX = (np.full(D, -5.0), np.full(D, 5.0))
LAM0 = R.default_population_size(D)  # 6


def fitness(population, mode):
    """mode 0: Rastrigin; mode 1: minus the row index (the padded rows would be best)."""
    x = population
    rastrigin = 10 * D + jnp.sum(x**2 - 10 * jnp.cos(2 * jnp.pi * x), -1)
    by_row = -jnp.arange(x.shape[0], dtype=x.dtype) + 0 * x[:, 0]
    return jnp.where(mode == 0, rastrigin, by_row)


def run(variant, budget, mode=0, **kw):
    return R.restart_minimize(fitness, BOX, variant, budget, fitness_args=(jnp.int32(mode),),
                              **kw)


@pytest.fixture(scope="module")
def ipop():
    return run("ipop", 2500, seed=3)


@pytest.fixture(scope="module")
def bipop():
    return run("bipop", 2500, seed=5)


def hand_count(result, budget):
    """Evaluations from the log: λ per generation; only a run the budget stopped may have its
    last generation cut (to what was left of the budget)."""
    total = 0
    for r in result.restarts:
        lam, g = r["population_size"], r["generations"]
        if r["stop"] == "maxfevals":
            left = budget - total
            assert (g - 1) * lam < left <= g * lam
            total += left
        else:
            total += g * lam
    return total


def test_ipop_restarts_double_the_population_and_counts_match(ipop):
    lams = [r["population_size"] for r in ipop.restarts]
    assert len(lams) >= 3  # Rastrigin in 2-D: local optima stop the first runs
    assert lams == [LAM0 * 2**i for i in range(len(lams))]
    assert [r["compiled_size"] for r in ipop.restarts] == [R.padded_size(x) for x in lams]
    assert all(r["stop"] in R.STOP_RULES for r in ipop.restarts)
    assert ipop.restarts[-1]["stop"] in ("maxfevals", "ftarget")
    total = hand_count(ipop, 2500)
    assert int(ipop.num_evaluations) == total == sum(r["evaluations"] for r in ipop.restarts)
    assert total == 2500  # the budget ended the run, exactly
    evals = ipop.evaluation_history[:, 0]
    assert evals[-1] == total and np.all(np.diff(evals) > 0)
    assert len(evals) == sum(r["generations"] for r in ipop.restarts)
    best = ipop.evaluation_history[:, 1]
    assert np.all(np.diff(best) <= 0) and best[-1] == float(ipop.best_fitness)
    assert float(ipop.best_fitness) == min(r["best_fitness"] for r in ipop.restarts)


def test_bipop_alternates_regimes_with_pycma_budget_rule(bipop):
    log = bipop.restarts
    assert log[0]["regime"] == "first" and log[0]["population_size"] == LAM0
    regimes = [r["regime"] for r in log]
    assert "small" in regimes and "large" in regimes
    small, large = [log[0]["evaluations"]], []
    max_iter0 = R.default_max_iterations(4 + 3 * math.log(D), D)  # pycma: its float popsize
    assert max_iter0 == 1620 and log[0]["max_iterations"] == max_iter0
    for r in log[1:]:
        expected = "small" if sum(small) < max(1, sum(large)) else "large"
        assert r["regime"] == expected
        if expected == "large":
            assert r["population_size"] == LAM0 * 2 ** (len(large) + 1)
            assert r["sigma0"] == 0.3 and r["max_iterations"] == max_iter0
            large.append(r["evaluations"])
        else:
            assert LAM0 <= r["population_size"] <= LAM0 * 2 ** len(large)
            assert 0.3 / 100 <= r["sigma0"] <= 0.3
            assert r["max_iterations"] == int(min(max_iter0, 0.5 * sum(large)
                                                  / r["population_size"]))
            small.append(r["evaluations"])
    assert int(bipop.num_evaluations) == hand_count(bipop, 2500) == 2500


def test_padded_candidates_are_masked():
    # λ = 5 compiles as 8; the fitness prefers the padded rows 5..7, which must not count
    r = run("ipop", 43, mode=1, population_size=5, max_restarts=0)
    assert r.restarts[0]["compiled_size"] == 8
    assert float(r.best_fitness) == -4.0  # the best active row, not -7
    assert int(r.num_evaluations) == 43 and r.restarts[0]["generations"] == 9  # 8 x 5 + 3


def test_target_stops_everything():
    r = run("ipop", 100000, seed=1, target_fitness=1.0)
    assert r.restarts[-1]["stop"] == "ftarget" and float(r.best_fitness) <= 1.0
    assert int(r.num_evaluations) < 100000


def test_minimize_routes_and_checks_the_budget():
    r = minimize(lambda x: fitness(x, 0), BOX, "ipop-cmaes", max_evaluations=300, seed=2)
    assert int(r.num_evaluations) == 300 and r.restarts
    with pytest.raises(ValueError, match="num_generations"):
        minimize(lambda x: fitness(x, 0), BOX, "bipop-cmaes", num_generations=10)
    with pytest.raises(ValueError, match="max_evaluations"):
        minimize(lambda x: fitness(x, 0), BOX, "ipop-cmaes")
    with pytest.raises(ValueError, match="not both"):
        minimize(lambda x: fitness(x, 0), BOX, "pso", num_generations=3, max_evaluations=90)


def test_fixed_population_max_evaluations_means_generations():
    r = minimize(lambda x: jnp.sum(x**2, -1), BOX, "random", population_size=8,
                 max_evaluations=50)
    assert int(r.num_evaluations) == 48 and r.history.shape == (6,)


# --------------------------------------------------------------------------------------------
# Stopping rules, each on a constructed state (and not on a slightly different one)
# --------------------------------------------------------------------------------------------


def consts(lam=LAM0, **kw):
    args = dict(sigma0=0.3, bound_penalty=1.0, max_evaluations=10**6, max_iterations=10**6,
                target=-math.inf, tolerances=R.DEFAULT_TOLERANCES, lower=np.full(D, -5.0),
                upper=np.full(D, 5.0), dtype=jnp.float32)
    args.update(kw)
    return R.make_consts(lam, R.padded_size(lam), D, **args)


def state(c, **kw):
    import jax

    s = R.init_carry(jax.random.key(0), jnp.full((D,), 0.5), c, D)
    s = s._replace(generation=jnp.int32(50), evaluations=jnp.int32(300),
                   best_fitness=jnp.float32(1.0),
                   hist=s.hist.at[:].set(jnp.arange(s.hist.shape[0], dtype=jnp.float32)))
    return s._replace(**{k: (jnp.asarray(v, getattr(s, k).dtype)) for k, v in kw.items()})


SPREAD = jnp.arange(8, dtype=jnp.float32)  # a generation's sorted fitness, range 5 over λ = 6


def fired(s, c, sorted_f=SPREAD):
    flags = np.asarray(R.stop_flags(s, c, sorted_f, D))
    return {name for name, f in zip(R.STOP_RULES, flags) if f}


def test_the_default_state_fires_nothing():
    assert fired(state(consts()), consts()) == set()


@pytest.mark.parametrize("rule, change, control", [
    ("ftarget", dict(best_fitness=-1.0), dict(best_fitness=0.5)),
    ("maxfevals", dict(evaluations=10**6), dict(evaluations=10**6 - 1)),
    ("maxiter", dict(generation=10**6), dict(generation=10**6 - 1)),
    ("tolx", dict(sigma=1e-12), dict(sigma=1e-10)),
    ("tolconditioncov", dict(eigvals=[1e-15, 1.0]), dict(eigvals=[1e-13, 1.0])),
    ("tolupsigma", dict(sigma=1e4, eigvals=[1e-34, 1e-34]), dict(sigma=1e4)),
    ("tolfacupx", dict(sigma=301.0), dict(sigma=299.0)),
    ("tolflatfitness", dict(flat=2), dict(flat=1)),
])
def test_state_rule(rule, change, control):
    c = consts(target=0.0)
    assert rule in fired(state(c, **change), c)
    assert rule not in fired(state(c, **control), c)


def test_tolfun_and_tolfunhist():
    c = consts()
    flat_hist = jnp.full((R.hist_size(D),), 3.0, jnp.float32)
    flat_now = jnp.full((8,), 3.0, jnp.float32)
    s = state(c, hist=flat_hist)
    assert {"tolfun", "tolfunhist"} <= fired(s, c, flat_now)
    assert fired(s, c, SPREAD) >= {"tolfunhist"} and "tolfun" not in fired(s, c, SPREAD)
    assert not {"tolfun", "tolfunhist"} & fired(state(c), c, flat_now)  # history spread 1


def test_noeffect_rules():
    c = consts()
    # an axis step below float32 resolution of the mean: σ √λ_i b_i ≈ 1e-9 << eps · 0.5
    s = state(c, sigma=1e-9)
    assert {"noeffectaxis", "noeffectcoord"} <= fired(s, c)
    assert not {"noeffectaxis", "noeffectcoord"} & fired(state(c, sigma=1e-5), c)
    # one coordinate only: C_00 tiny, axis 0 (generation 50 % 2 == 0) has the large eigenvalue
    cov = jnp.diag(jnp.array([1e-16, 1.0], jnp.float32))
    s = state(c, sigma=1e-3, cov=cov, eigvals=[1.0, 1.0],
              eigvecs=jnp.array([[0.0, 1.0], [1.0, 0.0]], jnp.float32))
    got = fired(s, c)
    assert "noeffectcoord" in got and "noeffectaxis" not in got


def test_tolstagnation():
    c = consts()
    n = 300
    flat = jnp.full((R.LONG_HISTORY,), 2.0, jnp.float32)
    base = dict(generation=2000, evaluations=12000, best_evaluations=10, long_len=n,
                long_best=flat, long_median=flat)
    assert "tolstagnation" in fired(state(c, **base), c)
    improving = flat.at[:40].set(1.0)  # the newest entries better than the older ones
    assert "tolstagnation" not in fired(state(c, **dict(base, long_median=improving)), c)
    assert "tolstagnation" not in fired(state(c, **dict(base, best_evaluations=11800)), c)
