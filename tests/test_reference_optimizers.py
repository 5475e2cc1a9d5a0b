"""The reference optimisers (docs/model.md#reference_optimisers): random search, DE/rand/1/bin,
CMA-ES.

Each update is recomputed in NumPy (float64) from the same draws; the CMA-ES checks run under
x64 so they can be tight. The conformance suite (bounds, monotone best, determinism, chunking,
vmap, NaN, no recompilation, convergence) runs over these names in ``test_optimizers.py``.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from ieho_jax.optimizers import cmaes as cmaes_mod
from ieho_jax.optimizers import de as de_mod
from ieho_jax.optimizers import get_optimizer, make_run, minimize
from ieho_jax.optimizers.base import with_invariants
from ieho_jax.problems import box, shifted, shifted_optimum

# ------------------------------------------------------------------------------------------
# CMA-ES: strategy parameters and update equations against NumPy
# ------------------------------------------------------------------------------------------


def tutorial_constants(lam, n):
    """Hansen's tutorial (arXiv:1604.00772) Table 1 defaults, positive weights only."""
    mu = lam // 2
    w = np.log((lam + 1) / 2) - np.log(np.arange(1, mu + 1))
    w = w / w.sum()
    mueff = w.sum() ** 2 / np.sum(w**2)
    cs = (mueff + 2) / (n + mueff + 5)
    ds = 1 + 2 * max(0.0, np.sqrt((mueff - 1) / (n + 1)) - 1) + cs
    cc = (4 + mueff / n) / (n + 4 + 2 * mueff / n)
    c1 = 2 / ((n + 1.3) ** 2 + mueff)
    cmu = min(1 - c1, 2 * (mueff - 2 + 1 / mueff) / ((n + 2) ** 2 + mueff))
    chi = np.sqrt(n) * (1 - 1 / (4 * n) + 1 / (21 * n**2))
    return dict(mu=mu, w=w, mueff=mueff, cs=cs, ds=ds, cc=cc, c1=c1, cmu=cmu, chi=chi)


@pytest.mark.parametrize("lam, n", [(6, 3), (10, 10), (15, 40), (400, 3), (2, 1)])
def test_cmaes_constants_are_the_tutorial_defaults(lam, n):
    k = cmaes_mod.cmaes_constants(lam, n)
    t = tutorial_constants(lam, n)
    assert k.mu == t["mu"]
    np.testing.assert_allclose(k.weights, t["w"], rtol=1e-14)
    assert np.all(k.weights > 0) and k.weights.sum() == pytest.approx(1.0)
    for ours, ref in [("mu_eff", "mueff"), ("c_sigma", "cs"), ("d_sigma", "ds"), ("c_c", "cc"),
                      ("c_1", "c1"), ("c_mu", "cmu"), ("chi_n", "chi")]:
        assert getattr(k, ours) == pytest.approx(t[ref], rel=1e-14), ours


def test_cmaes_constants_agree_with_pycma_where_the_definitions_agree():
    """pycma 4.x (CMA_active=False) shares the weights, mu_eff, c_1 and c_c; it differs in c_mu
    (an extra 0.25 in the numerator), c_sigma (+3 instead of +5) and d_sigma."""
    cma = pytest.importorskip("cma")
    for lam, n in [(10, 10), (20, 5)]:
        es = cma.CMAEvolutionStrategy(n * [0.5], 0.3, {"popsize": lam, "CMA_active": False,
                                                       "verbose": -9, "seed": 1})
        k = cmaes_mod.cmaes_constants(lam, n)
        pw = np.asarray(list(es.sp.weights))
        np.testing.assert_allclose(pw[: k.mu], k.weights, rtol=1e-12)
        assert np.all(pw[k.mu:] == 0)
        assert es.sp.weights.mueff == pytest.approx(k.mu_eff, rel=1e-12)
        assert es.sp.c1 == pytest.approx(k.c_1, rel=1e-12)
        assert es.sp.cc == pytest.approx(k.c_c, rel=1e-12)


def np_sqrt(c):
    vals, vecs = np.linalg.eigh(c)
    return (vecs * np.sqrt(vals)) @ vecs.T


def np_rank_fitness(fit, m, sigma, c, steps, coef):
    """The tutorial's ranking fitness plus the documented bound penalty, in NumPy."""
    x = m + sigma * steps
    d2 = np.sum((x - np.clip(x, 0, 1)) ** 2, axis=1)
    finite = fit[np.isfinite(fit)]
    q25, q50, q75 = np.percentile(finite, [25, 50, 75])
    spread = q75 - q25 if q75 > q25 else 1e-6 * max(1.0, abs(q50))
    out = fit + np.where(d2 > 0, coef * spread * d2 / (sigma**2 * np.mean(np.diag(c))), 0.0)
    return np.where(np.isfinite(out), out, np.inf), d2


def np_cmaes_update(s, fit, t, coef, k):
    """One (mu/mu_w, lambda)-CMA-ES update, written from the tutorial (C^-1/2 from eigh)."""
    ranked, _ = np_rank_fitness(fit, s["m"], s["sigma"], s["C"], s["steps"], coef)
    order = np.argsort(ranked, kind="stable")[: k["mu"]]
    y = s["steps"][order]
    yw = k["w"] @ y
    m = s["m"] + s["sigma"] * yw
    vals, vecs = np.linalg.eigh(s["C"])
    c_inv_sqrt = (vecs / np.sqrt(vals)) @ vecs.T
    ps = (1 - k["cs"]) * s["ps"] + np.sqrt(k["cs"] * (2 - k["cs"]) * k["mueff"]) * c_inv_sqrt @ yw
    hs = np.linalg.norm(ps) / np.sqrt(1 - (1 - k["cs"]) ** (2 * t)) < (1.4 + 2 / (len(m) + 1)) * k[
        "chi"]
    pc = (1 - k["cc"]) * s["pc"] + hs * np.sqrt(k["cc"] * (2 - k["cc"]) * k["mueff"]) * yw
    dh = (1 - hs) * k["cc"] * (2 - k["cc"])
    c = ((1 - k["c1"] - k["cmu"] + k["c1"] * dh) * s["C"] + k["c1"] * np.outer(pc, pc)
         + k["cmu"] * sum(wi * np.outer(yi, yi) for wi, yi in zip(k["w"], y)))
    log_step = k["cs"] / k["ds"] * (np.linalg.norm(ps) / k["chi"] - 1)
    sigma = s["sigma"] * np.exp(min(log_step, 1.0))  # |delta ln sigma| <= 1, as pycma
    return dict(m=m, sigma=sigma, C=c, ps=ps, pc=pc, hs=hs, capped=log_step > 1)


@functools.cache
def cmaes_x64(p, d):
    """The strategy and its jitted ask / tell (compiled once, in float64 when called under x64)."""
    s = with_invariants(cmaes_mod.make_cmaes(p, d))
    return s, jax.jit(s.ask), jax.jit(s.tell)


CM_LOWER = np.array([-1.0, 0.0, 2.0])
CM_UPPER = np.array([3.0, 5.0, 2.5])


@pytest.mark.parametrize("stall", [False, True])
def test_cmaes_updates_match_numpy(stall):
    """Two updates (D = 3, P = 6) recomputed in float64: mean, p_sigma, p_c, C, sigma and the
    asked population; the bound penalty decides the ranking. ``stall`` inflates p_sigma before
    the first update so that h_sigma = 0 (the stalled rank-one path) and the step-size change
    is capped at a factor e."""
    p, d, coef, sigma0 = 6, 3, 2.0, 0.45
    k = tutorial_constants(p, d)
    keys = jax.random.split(jax.random.key(3), 3)
    lo, up = CM_LOWER, CM_UPPER
    with jax.enable_x64(True):
        s, ask, tell = cmaes_x64(p, d)
        params = cmaes_mod.CMAESParams(sigma0=jnp.float64(sigma0), bound_penalty=jnp.float64(coef))
        state = s.init(jax.random.key(0), lo, up, params)
        ref = dict(m=np.full(d, 0.5), sigma=sigma0, C=np.eye(d), ps=np.zeros(d), pc=np.zeros(d))
        penalty_mattered, best, fit = False, np.inf, None  # fit: what the last tell got
        for gen in range(3):
            if gen == 1 and stall:
                state = state._replace(p_sigma=jnp.full((d,), 10.0))
                ref["ps"] = np.full(d, 10.0)
            pop, state = ask(keys[gen], state, params)
            if gen >= 1:
                new = np_cmaes_update(ref, fit, gen, coef, k)
                if gen == 1:
                    assert new["hs"] == (not stall) and new["capped"] == stall
                for ours, theirs in [("mean", "m"), ("sigma", "sigma"), ("cov", "C"),
                                     ("p_sigma", "ps"), ("p_c", "pc")]:
                    np.testing.assert_allclose(getattr(state, ours), new[theirs], rtol=1e-10,
                                               atol=1e-13, err_msg=f"{ours} at update {gen}")
                ref.update(new)
            z = np.asarray(cmaes_mod.sample_noise(keys[gen], p, d))
            ref["steps"] = z @ np_sqrt(ref["C"]).T
            x_norm = ref["m"] + ref["sigma"] * ref["steps"]
            expected = lo + np.clip(x_norm, 0, 1) * (up - lo)
            np.testing.assert_allclose(pop, expected, rtol=1e-10, atol=1e-12)
            np.testing.assert_allclose(state.steps, ref["steps"], rtol=1e-10, atol=1e-12)
            # hand-made fitness: the sphere of the repaired points, one NaN, and the sample
            # farthest out of the box made the best, so that only the penalty demotes it
            fit = np.sum((expected - lo) ** 2, axis=1)
            fit[2] = np.nan
            _, d2 = np_rank_fitness(np.nan_to_num(fit, nan=1.0), ref["m"], ref["sigma"],
                                    ref["C"], ref["steps"], coef)
            assert np.sum(d2 > 0) >= 1, "the test needs out-of-box samples"
            worst = int(np.argmax(d2))
            fit[worst] = np.nanmin(fit) - 0.01
            ranked, _ = np_rank_fitness(fit, ref["m"], ref["sigma"], ref["C"], ref["steps"], coef)
            penalty_mattered |= (np.argsort(ranked, kind="stable")[: k["mu"]].tolist()
                                 != np.argsort(np.where(np.isnan(fit), np.inf, fit),
                                               kind="stable")[: k["mu"]].tolist())
            state = tell(pop, jnp.asarray(fit), state, params)
            best = min(best, np.nanmin(fit))
            assert float(state.best_fitness) == best
        assert penalty_mattered


def test_cmaes_penalty_unit():
    fit = jnp.array([1.0, 2.0, jnp.inf, 4.0, 5.0, 3.0])
    samples = jnp.array([[0.5, 0.5], [1.2, 0.5], [0.5, 0.5], [-0.1, 1.1], [0.2, 0.3],
                         [0.5, 0.5]])
    sigma, cov = jnp.float32(0.1), jnp.diag(jnp.array([1.0, 3.0]))
    out = np.asarray(cmaes_mod.penalized_fitness(fit, samples, sigma, cov, 1.5))
    iqr = np.subtract(*np.percentile([1, 2, 4, 5, 3], [75, 25]))
    var = 0.01 * 2.0
    expected = [1.0, 2.0 + 1.5 * iqr * 0.04 / var, np.inf, 4.0 + 1.5 * iqr * 0.02 / var, 5.0, 3.0]
    np.testing.assert_allclose(out, expected, rtol=1e-5)
    # a plateau (IQR 0) still ranks the out-of-box samples last; nothing finite: all +inf
    flat = np.asarray(cmaes_mod.penalized_fitness(jnp.full(6, 7.0), samples, sigma, cov, 1.0))
    assert np.all(flat[[0, 2, 4, 5]] == 7.0) and np.all(flat[[1, 3]] > 7.0)
    nan = np.asarray(cmaes_mod.penalized_fitness(jnp.full(6, jnp.inf), samples, sigma, cov, 1.0))
    assert np.all(np.isposinf(nan))
    zero = np.asarray(cmaes_mod.penalized_fitness(fit, samples, sigma, cov, 0.0))
    np.testing.assert_array_equal(zero, np.asarray(fit))


def _vmap_cmaes_x64():
    f = shifted("rosenbrock", np.array([0.3, -0.2, 0.1]))
    lo, up = np.full(3, -2.0), np.full(3, 2.0)
    batch = minimize(f, (lo, up), "cmaes", 8, 30, seed=[0, 1, 2])
    singles = [minimize(f, (lo, up), "cmaes", 8, 30, seed=s) for s in (0, 1, 2)]
    return batch, singles


def test_cmaes_vmap_equals_single_runs_in_float64():
    """In float32 the batched kernels round differently and the eigendecomposition amplifies it
    (test_optimizers allows 1e-4); in float64 batched and single runs agree tightly."""
    with jax.enable_x64(True):
        batch, singles = _vmap_cmaes_x64()
        assert batch.best_fitness.dtype == jnp.float64
        for i, single in enumerate(singles):
            np.testing.assert_allclose(batch.history[i], single.history, rtol=1e-9, atol=1e-14)
            np.testing.assert_allclose(batch.state.cov[i], single.state.cov, rtol=1e-9,
                                       atol=1e-14)


# ------------------------------------------------------------------------------------------
# CMA-ES: convergence, boundaries, larger D
# ------------------------------------------------------------------------------------------


def ellipsoid_fn(shift):
    """Shifted ellipsoid, condition 1e6: ``sum 10^(6 i/(D-1)) (x_i - s_i)^2``."""
    d = len(shift)
    w = jnp.asarray(10.0 ** (6 * np.arange(d) / (d - 1)), jnp.float32)
    s = jnp.asarray(shift)
    return lambda x: jnp.sum(w[None] * (x - s[None]) ** 2, axis=-1)


def test_cmaes_solves_the_shifted_ellipsoid_10d():
    """Hansen's default lambda = 10 for D = 10, 7000 evaluations: f < 1e-8 on every seed (the
    float32 floor here is ~1e-10; the median seed passes 1e-6 after ~5900 evaluations)."""
    lo, up = box(10)
    r = minimize(ellipsoid_fn(shifted_optimum(10)), (lo, up), "cmaes", 10, 700, seed=[0, 1, 2])
    assert np.all(np.asarray(r.best_fitness) < 1e-8), r.best_fitness
    assert np.all(np.asarray(r.history)[:, 300] > 1e-3)  # it is the adaptation that gets there


def boundary_problem():
    """Optimum outside the box in two coordinates, on the bound in one, inside in one: the
    constrained minimiser is the projection b = clip(c); ``f = sum (x - b)(x + b - 2c) >= 0`` in
    the box with f(b) = 0 (written as a product so float32 resolves it near b)."""
    lo, up = np.full(4, -5.0, np.float32), np.full(4, 10.0, np.float32)
    c = np.array([12.0, -7.0, 3.0, 10.0], np.float32)
    b = np.clip(c, lo, up)
    cj, bj = jnp.asarray(c), jnp.asarray(b)
    f = jax.jit(lambda x: jnp.sum((x - bj[None]) * (x + bj[None] - 2 * cj[None]), axis=-1))
    return f, lo, up, b


BOUNDARY = boundary_problem()


def test_cmaes_best_in_box_with_true_fitness_and_boundary_optimum():
    f, lo, up, b = BOUNDARY
    s = get_optimizer("cmaes", 8, 4, num_generations=200)
    run = make_run(f, s, batched=True)
    keys = jnp.stack([jax.random.key(i) for i in range(4)])
    means = {}
    for coef in (1.0, 0.0):
        params = s.default_params._replace(bound_penalty=jnp.float32(coef))
        carry = run.init(keys, lo, up, params)
        out_of_box = 0.0
        for _ in range(4):  # 4 chunks of 50 generations
            carry, _ = run.run_chunk(carry, params, 50)
            st = carry.state
            x = np.asarray(st.population)
            assert np.all(x >= lo) and np.all(x <= up)
            best = np.asarray(st.best_solution)
            assert np.all(best >= lo) and np.all(best <= up)
            np.testing.assert_allclose(st.best_fitness, f(st.best_solution), rtol=1e-6,
                                       atol=1e-12)  # the true fitness, no penalty
            m = np.asarray(st.mean)
            out_of_box = max(out_of_box, float(np.max(np.maximum(m - 1, -m))))
        means[coef] = out_of_box
        if coef == 1.0:
            assert np.all(np.asarray(st.best_fitness) < 1e-8), st.best_fitness
            np.testing.assert_allclose(st.best_solution, np.broadcast_to(b, (4, 4)), atol=1e-4)
    # the penalty keeps the mean at the boundary; without it the mean walks out of the box
    assert means[1.0] < 0.05 and means[0.0] > 0.3, means


def test_cmaes_runs_in_40_dimensions():
    d = 40
    lo, up = box(d)
    f = shifted("sphere", shifted_optimum(d))
    r = minimize(f, (lo, up), "cmaes", 4 + int(3 * math.log(d)), 150, seed=0)
    h = np.asarray(r.history)
    assert np.all(np.isfinite(np.asarray(r.state.cov)))
    assert h[-1] < 1e-3 * h[0], (h[0], h[-1])
    assert float(r.state.sigma) < 0.3  # the step size adapts down as it converges


# ------------------------------------------------------------------------------------------
# DE: indices, mutation, crossover, selection
# ------------------------------------------------------------------------------------------


def test_de_indices_distinct_and_uniform():
    p, n = 6, 20000
    keys = jax.random.split(jax.random.key(11), n)
    noise = jax.jit(jax.vmap(lambda k: de_mod.sample_noise(k, p, 4)))(keys)
    r = np.stack([np.asarray(noise.r1), np.asarray(noise.r2), np.asarray(noise.r3)])  # (3, n, p)
    i = np.arange(p)[None]
    assert np.all(r >= 0) and np.all(r < p)
    assert np.all(r[0] != i) and np.all(r[1] != i) and np.all(r[2] != i)
    assert np.all(r[0] != r[1]) and np.all(r[0] != r[2]) and np.all(r[1] != r[2])
    # every ordered triple of distinct others equally likely, for every target (chi-square)
    triples = [(a, b, c) for a in range(p) for b in range(p) for c in range(p)
               if len({a, b, c}) == 3]
    for target in range(p):
        cells = {t: 0 for t in triples if target not in t}
        for t in zip(r[0, :, target], r[1, :, target], r[2, :, target]):
            cells[tuple(int(v) for v in t)] += 1
        assert len(cells) == (p - 1) * (p - 2) * (p - 3)
        assert stats.chisquare(list(cells.values())).pvalue > 1e-4
    j = np.asarray(noise.j_rand)
    assert stats.chisquare(np.bincount(j.ravel(), minlength=4)).pvalue > 1e-4
    u = np.asarray(noise.crossover)
    assert u.shape == (n, p, 4) and np.all((u >= 0) & (u < 1))


DE_LOWER = np.array([-1.0, 0.0, 0.0], np.float32)
DE_UPPER = np.array([4.0, 2.0, 1.0], np.float32)


def test_de_generation_matches_numpy():
    p, d = 7, 3
    s = with_invariants(de_mod.make_de(p, d))
    ask, tell = jax.jit(s.ask), jax.jit(s.tell)
    params = de_mod.DEParams(F=jnp.float32(0.8), CR=jnp.float32(0.4))
    state = s.init(jax.random.key(0), DE_LOWER, DE_UPPER, params)
    pop0, state = ask(jax.random.key(1), state, params)
    np.testing.assert_array_equal(pop0, state.population)  # generation 0: the initial population
    fit0 = np.array([3.0, 0.5, np.nan, 1.0, 2.5, 2.0, 4.0], np.float32)
    state = tell(pop0, jnp.asarray(fit0), state, params)
    np.testing.assert_array_equal(state.fitness, np.where(np.isnan(fit0), np.inf, fit0))
    key = jax.random.key(42)
    trial, _ = ask(key, state, params)
    n = jax.tree.map(np.asarray, de_mod.sample_noise(key, p, d))
    x = np.asarray(pop0, np.float64)
    mutant = x[n.r1] + 0.8 * (x[n.r2] - x[n.r3])
    mask = (n.crossover < np.float32(0.4)) | (np.arange(d)[None] == n.j_rand[:, None])
    assert np.all(mask.sum(axis=1) >= 1) and not np.all(mask)
    expected = np.clip(np.where(mask, mutant, x), DE_LOWER, DE_UPPER)
    np.testing.assert_allclose(trial, expected, rtol=1e-6, atol=1e-6)
    assert np.any(expected != np.where(mask, mutant, x))  # clipping happened somewhere
    # greedy selection: a trial replaces its target when f(trial) <= f(target); ties go to the
    # trial, NaN never replaces a finite target but does replace the NaN one
    fit1 = np.array([2.0, 0.5, np.nan, 7.0, 2.5, np.nan, 1.0], np.float32)
    state = tell(trial, jnp.asarray(fit1), state, params)
    take = np.array([True, True, True, False, True, False, True])
    np.testing.assert_array_equal(state.population, np.where(take[:, None], trial, pop0))
    np.testing.assert_array_equal(state.fitness, [2.0, 0.5, np.inf, 1.0, 2.5, 2.0, 1.0])
    assert float(state.best_fitness) == 0.5
    np.testing.assert_array_equal(state.best_solution, pop0[1])  # strict improvement only


def test_de_solves_the_shifted_sphere_10d():
    """P = 30, 300 generations (9000 evaluations): f < 1e-8 on every seed (measured ~1e-12)."""
    lo, up = box(10)
    r = minimize(shifted("sphere", shifted_optimum(10)), (lo, up), "de", 30, 300, seed=[0, 1, 2])
    assert np.all(np.asarray(r.best_fitness) < 1e-8), r.best_fitness


# ------------------------------------------------------------------------------------------
# Random search
# ------------------------------------------------------------------------------------------


def test_random_search_uniform_and_best_is_min_of_everything():
    p, d, g = 200, 3, 6
    lo, up = np.array([-2.0, 0.0, 10.0], np.float32), np.array([1.0, 0.5, 30.0], np.float32)
    s = get_optimizer("random", p, d, num_generations=g)
    ask, tell = jax.jit(s.ask), jax.jit(s.tell)
    state = s.init(jax.random.key(0), lo, up, s.default_params)
    f = shifted("sphere", np.array([0.0, 0.25, 20.0], np.float32))
    seen, fits, key = [], [], jax.random.key(1)
    for gen in range(g):
        key, k = jax.random.split(key)
        pop, state = ask(k, state, s.default_params)
        fit = np.array(f(pop))
        fit[gen] = np.nan  # NaN never wins
        state = tell(pop, jnp.asarray(fit), state, s.default_params)
        seen.append(np.asarray(pop))
        fits.append(fit)
        all_fit = np.concatenate(fits)
        assert float(state.best_fitness) == np.nanmin(all_fit)
        np.testing.assert_array_equal(state.best_solution,
                                      np.concatenate(seen)[np.nanargmin(all_fit)])
    x = np.concatenate(seen)
    assert len(np.unique(x, axis=0)) == p * g  # every generation is new
    for j in range(d):
        u = (x[:, j] - lo[j]) / (up[j] - lo[j])
        assert np.all((u >= 0) & (u <= 1))
        assert stats.kstest(u, "uniform").pvalue > 1e-3
