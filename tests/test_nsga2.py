"""NSGA-II (ieho_jax.optimizers.nsga2): the sort and crowding distance against a NumPy reference
(ties, duplicates, NaN), constraint-domination on hand cases, the hypervolume against pymoo's,
and short runs."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ieho_jax.optimizers import nsga2
from ieho_jax.util.errors import ParameterError

RANK = jax.jit(nsga2.non_dominated_rank)
CROWDING = jax.jit(nsga2.crowding_distance)

# ---------------------------------------------------------------------------------------------
# NumPy references, written from Deb et al. 2002 independently of the JAX code


def ref_sanitize(f, cv):
    f = np.array(f, float)
    cv = np.array(cv, float)
    bad = np.any(~np.isfinite(f), axis=1) | np.isnan(cv)
    return np.where(np.isfinite(f), f, np.inf), np.where(bad, np.inf, np.maximum(cv, 0.0))


def ref_dominates(fi, ci, fj, cj) -> bool:
    if ci <= 0 and cj > 0:
        return True
    if ci > 0 and cj <= 0:
        return False
    if ci > 0 and cj > 0:
        return bool(ci < cj)
    return bool(np.all(fi <= fj) and np.any(fi < fj))


def ref_rank(f, cv):
    """Deb's fast non-dominated sort (S_p, n_p bookkeeping)."""
    f, cv = ref_sanitize(f, cv)
    n = len(f)
    dominated_by = [[] for _ in range(n)]
    count = np.zeros(n, int)
    for i in range(n):
        for j in range(n):
            if i != j and ref_dominates(f[i], cv[i], f[j], cv[j]):
                dominated_by[i].append(j)
            elif i != j and ref_dominates(f[j], cv[j], f[i], cv[i]):
                count[i] += 1
    rank = np.full(n, -1)
    front = [i for i in range(n) if count[i] == 0]
    k = 0
    while front:
        nxt = []
        for i in front:
            rank[i] = k
            for j in dominated_by[i]:
                count[j] -= 1
                if count[j] == 0:
                    nxt.append(j)
        front, k = nxt, k + 1
    return rank


def ref_crowding(f, rank):
    f, _ = ref_sanitize(f, np.zeros(len(f)))
    n, m = f.shape
    dist = np.zeros(n)
    for r in np.unique(rank):
        members = [i for i in range(n) if rank[i] == r]
        unique, seen = [], []
        for i in members:  # the first of equal points is kept; its repeats get 0
            if any(np.array_equal(f[i], f[k]) for k in seen):
                continue
            seen.append(i)
            unique.append(i)
        if len(members) <= 2:
            dist[unique] = np.inf
            continue
        for j in range(m):
            order = sorted(unique, key=lambda i: (f[i, j], i))
            v = [f[i, j] for i in order]
            with np.errstate(invalid="ignore"):
                span = v[-1] - v[0]
            for pos, i in enumerate(order):
                if pos == 0 or pos == len(order) - 1:
                    dist[i] += np.inf
                    continue
                with np.errstate(invalid="ignore"):
                    c = (v[pos + 1] - v[pos - 1]) / span if span > 0 else 0.0
                dist[i] += 0.0 if np.isnan(c) else c
    return dist


def random_front(rng, n, m, nan=True, infeasible=True):
    f = rng.integers(0, 4, (n, m)).astype(float)  # few levels: ties and duplicates
    f[: n // 5] = f[n // 5: 2 * (n // 5)]  # exact duplicates
    if nan:
        f[rng.integers(0, n, 3), rng.integers(0, m, 3)] = np.nan
        f[rng.integers(0, n), 0] = np.inf
    cv = np.zeros(n)
    if infeasible:
        cv = np.where(rng.random(n) < 0.3, rng.integers(1, 4, n).astype(float), 0.0)
        cv[rng.integers(0, n)] = np.nan
    return f, cv


@pytest.mark.parametrize("m", [1, 2, 3])
@pytest.mark.parametrize("case", range(4))
def test_rank_and_crowding_match_the_numpy_reference(m, case):
    rng = np.random.default_rng(100 * m + case)
    f, cv = random_front(rng, 40, m, nan=case % 2 == 0, infeasible=case >= 2)
    rank = np.asarray(RANK(jnp.asarray(f), jnp.asarray(cv)))
    want = ref_rank(f, cv)
    np.testing.assert_array_equal(rank, want)
    crowd = np.asarray(CROWDING(jnp.asarray(f), jnp.asarray(want)))
    np.testing.assert_allclose(crowd, ref_crowding(f, want), rtol=1e-6)


def test_rank_is_jittable_and_duplicates_share_a_front():
    f = jnp.asarray([[1.0, 2.0], [1.0, 2.0], [2.0, 1.0], [2.0, 2.0], [3.0, 3.0]])
    rank = RANK(f, jnp.zeros(5))
    np.testing.assert_array_equal(np.asarray(rank), [0, 0, 0, 1, 2])
    crowd = np.asarray(CROWDING(f, rank))
    assert np.all(np.isinf(crowd[3:]))  # fronts of one point
    assert crowd[1] == 0.0 and np.all(np.isinf(crowd[[0, 2]]))  # a repeat gets 0


def test_constraint_domination_hand_cases():
    # objectives                     violation
    cases = [
        # feasible beats infeasible, whatever the objectives
        ([[9.0, 9.0], [0.0, 0.0]], [0.0, 0.5], [0, 1]),
        # both infeasible: the smaller violation wins, whatever the objectives
        ([[0.0, 0.0], [9.0, 9.0]], [2.0, 1.0], [1, 0]),
        # both infeasible, equal violation: neither dominates
        ([[0.0, 0.0], [9.0, 9.0]], [1.0, 1.0], [0, 0]),
        # both feasible: Pareto dominance; a trade-off is no domination
        ([[1.0, 1.0], [1.0, 2.0], [2.0, 0.5]], [0.0, 0.0, 0.0], [0, 1, 0]),
        # a NaN objective is an infinite violation: behind every finite violation
        ([[np.nan, 0.0], [5.0, 5.0], [6.0, 6.0]], [0.0, 3.0, 0.0], [2, 1, 0]),
        # a NaN violation likewise; a negative violation counts as feasible
        ([[0.0, 0.0], [5.0, 5.0]], [np.nan, -1.0], [1, 0]),
    ]
    for f, cv, want in cases:
        f, cv = jnp.asarray(f), jnp.asarray(cv)
        np.testing.assert_array_equal(np.asarray(RANK(f, cv)), want,
                                      err_msg=f"{f}, {cv}")
    f, cv = nsga2.sanitize(jnp.asarray([[9.0], [0.0]]), jnp.asarray([0.0, 0.5]))
    dom = np.asarray(nsga2.dominance(f, cv))
    assert dom[0, 1] and not dom[1, 0] and not dom[0, 0]


def test_selection_keeps_the_best_by_rank_then_crowding():
    # front 0: rows 0, 1, 5, 3 ((2.9, 1) dominates row 2's (3, 1)); rows 2 and 4 rank
    # later. Keep 3: the two ends (infinite crowding) and the interior point of the larger
    # crowding, row 5 (0.75 + 0.75) over row 1 (0.725 + 0.75).
    f = jnp.asarray([[0.0, 4.0], [1.0, 3.0], [3.0, 1.0], [4.0, 0.0], [5.0, 5.0], [2.9, 1.0]])
    x = jnp.arange(6.0)[:, None]
    kept, fk, _, rank, _ = jax.jit(nsga2.select, static_argnums=3)(x, f, jnp.zeros(6), 3)
    assert sorted(np.asarray(kept[:, 0]).tolist()) == [0.0, 3.0, 5.0]
    assert np.all(np.asarray(rank) == 0)


@pytest.mark.parametrize("m", [2, 3])
def test_hypervolume_matches_pymoo(m):
    from pymoo.indicators.hv import HV

    rng = np.random.default_rng(m)
    for _ in range(3):
        pts = rng.random((30, m))
        pts[:4] = pts[4:8]  # duplicates
        pts[8] = 2.0  # outside the reference: adds nothing
        ref = np.full(m, 1.1)
        assert nsga2.hypervolume(pts, ref) == pytest.approx(HV(ref_point=ref)(pts), rel=1e-12)
    assert nsga2.hypervolume(np.asarray([[0.5, 0.5]]), [1.0, 1.0]) == pytest.approx(0.25)
    with pytest.raises(ParameterError, match="reference"):
        nsga2.hypervolume(np.zeros((2, 2)), [1.0])


def zdt1(x):
    f1 = x[:, 0]
    g = 1.0 + 9.0 * jnp.mean(x[:, 1:], axis=1)
    return jnp.stack([f1, g * (1.0 - jnp.sqrt(f1 / g))], axis=1)


@pytest.mark.slow  # a compiled run: about 20 s to compile on a 2-core machine
def test_minimize_multi_beats_random_sampling_on_zdt1():
    d, p, g = 6, 24, 30
    res = nsga2.minimize_multi(zdt1, (np.zeros(d), np.ones(d)), 2, population_size=p,
                               num_generations=g, seed=0)
    assert int(res.num_evaluations) == p * g
    front = np.asarray(res.objectives)[np.asarray(res.pareto_mask())]
    ours = nsga2.hypervolume(front, [1.1, 1.1])
    x = jax.random.uniform(jax.random.key(0), (p * g, d))
    random_hv = nsga2.hypervolume(np.asarray(zdt1(x)), [1.1, 1.1])
    assert ours > random_hv + 0.05, (ours, random_hv)


@pytest.mark.slow  # a compiled run: about 20 s to compile on a 2-core machine
def test_minimize_multi_respects_a_constraint():
    def fitness(x):
        f = jnp.stack([x[:, 0], 1.0 - x[:, 0] + x[:, 1]], axis=1)
        return f, jnp.maximum(0.0, 0.6 - x[:, 0])  # feasible: x0 >= 0.6

    res = nsga2.minimize_multi(fitness, (np.zeros(2), np.ones(2)), 2, population_size=16,
                               num_generations=15, seed=[0, 1])
    mask = np.asarray(res.pareto_mask())
    assert mask.shape == (2, 16) and mask.any(axis=1).all()
    assert np.all(np.asarray(res.population)[..., 0][mask] >= 0.6)


def test_minimize_multi_checks_before_compiling():
    with pytest.raises(ParameterError, match="crossover_eta"):
        nsga2.minimize_multi(zdt1, (np.zeros(2), np.ones(2)), 2, crossover_eta=-1.0)
    with pytest.raises(ParameterError, match="nope"):
        nsga2.minimize_multi(zdt1, (np.zeros(2), np.ones(2)), 2, nope=1.0)
    with pytest.raises(ValueError, match="shaped"):
        nsga2.minimize_multi(zdt1, (np.zeros(2), np.ones(2)), 3, population_size=4,
                             num_generations=1)


def test_benchmark_dtlz2_is_not_negative_at_the_box_edge_in_float32():
    """benchmarks/nsga2_vs_pymoo.py's DTLZ2 in float32: with ``cos(pi / 2) = -4.4e-8`` a point
    on the edge x_0 = 1 or x_1 = 1 had f < 0, the more negative the worse its g, so no point
    dominated the unconverged ones (the hypervolume 2 % below pymoo's)."""
    import os
    import sys

    from pymoo.problems import get_problem

    sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(__file__)), "benchmarks"))
    from nsga2_vs_pymoo import dtlz2

    x = np.random.default_rng(0).random((64, 12))
    x[:8, 1] = 1.0  # f1 = 0
    x[8:16, 0] = 1.0  # f1 = f2 = 0
    x[16:24, 0] = 0.0  # f3 = 0
    f = np.asarray(dtlz2(jnp.asarray(x, jnp.float32)))
    assert f.dtype == np.float32
    np.testing.assert_allclose(f, get_problem("dtlz2", n_var=12, n_obj=3).evaluate(x),
                               atol=1e-5)
    assert np.all(f >= 0)
    assert np.all(f[:8, 0] == 0) and np.all(f[8:16, :2] == 0) and np.all(f[16:24, 2] == 0)
    # on the edge x_1 = 1, the point farther from the front (larger g) is dominated
    near, far = x[0].copy(), x[0].copy()
    near[2:], far[2:] = 0.5, 0.9
    fn, ff = np.asarray(dtlz2(jnp.asarray(np.stack([near, far]), jnp.float32)))
    assert np.all(fn <= ff) and np.any(fn < ff)


def test_operators_stay_in_the_box_and_move():
    key = jax.random.key(0)
    lower, upper = jnp.zeros(5), jnp.ones(5)
    x = jax.random.uniform(key, (64, 5))
    params = nsga2.default_params(5)
    c1, c2 = jax.jit(nsga2.sbx)(jax.random.key(1), x[:32], x[32:], lower, upper, params)
    y = jax.jit(nsga2.polynomial_mutation)(jax.random.key(2), x, lower, upper, params)
    for a in (c1, c2, y):
        assert bool(jnp.all((a >= 0) & (a <= 1)))
    assert float(jnp.mean(c1 != x[:32])) > 0.2  # p_c 0.9 x p_var 0.5
    changed = float(jnp.mean(y != x))
    assert 0.05 < changed < 0.35  # p 0.9 x p_var 1/5


@pytest.mark.slow  # a compiled run: about 20 s to compile on a 2-core machine
def test_registered_single_objective_nsga2_minimises_a_sphere():
    from ieho_jax.optimizers import minimize

    res = minimize(lambda x: jnp.sum((x - 0.3) ** 2, axis=1), (np.zeros(3), np.ones(3)),
                   "nsga2", population_size=20, num_generations=30, seed=0)
    assert float(res.best_fitness) < 1e-3
    assert np.all(np.diff(np.asarray(res.history)) <= 0)


def test_front_figure_draws_every_front():
    from ieho_jax.report import figures

    fronts = {"stsm": np.asarray([[0.5, 3.0], [0.6, 1.0]]), "pid": np.asarray([[0.55, 2.0]])}
    fig = figures.front_figure(fronts, ["ise", "effort"], "t", {"stsm": 1.0, "pid": 0.5})
    (ax,) = fig.axes[:1]
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels == ["stsm: 2 points, HV 1", "pid: 1 points, HV 0.5"]
    assert ax.get_xlabel().startswith("ISE_x + ISE_y")
    assert len(figures.front_figure({"a": np.random.rand(4, 3)}, ["ise", "effort", "max_torque"],
                                    "t").axes) == 3
    with pytest.raises(ValueError, match="2 or 3"):
        figures.front_figure(fronts, ["ise"], "t")
