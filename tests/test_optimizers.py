"""Conformance suite for every registered optimiser, operator checks against NumPy, convergence.

Budgets are tiny so the whole file runs in well under a minute and a half on 2 CPU cores; every
compiled run is cached per algorithm and reused across tests.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from compile_events import compiles

from ieho_jax.optimizers import OPTIMIZERS, get_optimizer, make_run, minimize
from ieho_jax.optimizers import eho as eho_mod
from ieho_jax.optimizers import gwo as gwo_mod
from ieho_jax.optimizers import ieho as ieho_mod
from ieho_jax.optimizers import pso as pso_mod
from ieho_jax.optimizers.base import with_invariants
from ieho_jax.problems import PROBLEMS, box, shifted, shifted_optimum, switch_fitness

NAMES = sorted(OPTIMIZERS)
P, D, G = 20, 3, 12
STATIC = {"ieho": {"num_clans": 5}, "eho": {"num_clans": 5}, "pso": {}, "gwo": {},
          "random": {}, "de": {}, "cmaes": {}, "nsga2": {}}
NO_PARAMS = ("gwo", "random")  # no numeric hyper-parameters
LOWER = np.array([-5.0, -2.0, 0.0], np.float32)
UPPER = np.array([5.0, 8.0, 3.0], np.float32)
SHIFT = np.array([1.5, 4.0, 2.2], np.float32)
TRACES = {"count": 0}


def conformance_fitness(x):
    """Shifted sphere, NaN for x0 > 1.5 (half the optimum's neighbourhood), +inf for x1 < 1."""
    TRACES["count"] += 1
    f = jnp.sum((x - SHIFT[None]) ** 2, axis=-1)
    f = jnp.where(x[:, 0] > SHIFT[0], jnp.nan, f)
    return jnp.where(x[:, 1] < 1.0, jnp.inf, f)


def population_of(state):
    return state.position if hasattr(state, "position") else state.population


def tree_equal(a, b):
    return all(
        bool(jnp.array_equal(x, y)) if not jnp.issubdtype(x.dtype, jax.dtypes.prng_key)
        else bool(jnp.array_equal(jax.random.key_data(x), jax.random.key_data(y)))
        for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b))
    )


@functools.cache
def reference(name):
    """One minimize run per algorithm (seed 0), reused by many tests."""
    return minimize(conformance_fitness, (LOWER, UPPER), name, P, G, seed=0, **STATIC[name])


@functools.cache
def strategy_of(name):
    return get_optimizer(name, P, D, num_generations=G, **STATIC[name])


@functools.cache
def jitted_ask_tell(name):
    s = strategy_of(name)
    return jax.jit(s.ask), jax.jit(s.tell)


@functools.cache
def chunked(name):
    """The same run in chunks of one generation, with the state after every chunk."""
    strategy = strategy_of(name)
    run = make_run(conformance_fitness, strategy)
    carry = run.init(jax.random.key(0), LOWER, UPPER, strategy.default_params)
    states, history = [], []
    for _ in range(G):
        carry, h = run.run_chunk(carry, strategy.default_params, 1)
        states.append(carry.state)
        history.append(h)
    return run, carry, states, jnp.concatenate(history)


# ------------------------------------------------------------------------------------------
# Conformance, parametrised over the registry
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", NAMES)
def test_shapes_and_counts(name):
    r = reference(name)
    assert r.best_solution.shape == (D,)
    assert r.best_fitness.shape == ()
    assert r.history.shape == (G,)
    assert int(r.num_evaluations) == P * G
    assert int(r.state.generation) == G
    assert population_of(r.state).shape == (P, D)
    assert float(r.history[-1]) == float(r.best_fitness)


@pytest.mark.parametrize("name", NAMES)
def test_bounds_respected_every_generation(name):
    _, _, states, _ = chunked(name)
    for state in states:
        x = np.asarray(population_of(state))
        assert np.all(x >= LOWER) and np.all(x <= UPPER)
        b = np.asarray(state.best_solution)
        assert np.all(b >= LOWER) and np.all(b <= UPPER)


@pytest.mark.parametrize("name", NAMES)
def test_best_so_far_monotone_and_finite(name):
    h = np.asarray(reference(name).history)
    assert np.all(np.isfinite(h))
    assert np.all(np.diff(h) <= 0.0)
    assert h[-1] < h[0]  # it does improve on the initial population


@pytest.mark.parametrize("name", NAMES)
def test_nan_and_inf_never_win(name):
    r = reference(name)
    b = np.asarray(r.best_solution)
    assert b[0] <= SHIFT[0] and b[1] >= 1.0  # outside the NaN and inf regions
    expected = float(np.sum((b - SHIFT) ** 2))
    np.testing.assert_allclose(float(r.best_fitness), expected, rtol=1e-5)


@pytest.mark.parametrize("name", NAMES)
def test_all_nan_keeps_best_at_inf(name):
    s = strategy_of(name)
    ask, tell = jitted_ask_tell(name)
    state = s.init(jax.random.key(1), LOWER, UPPER, s.default_params)
    for k in jax.random.split(jax.random.key(2), 3):
        pop, state = ask(k, state, s.default_params)
        state = tell(pop, jnp.full((P,), jnp.nan), state, s.default_params)
    assert np.isposinf(float(state.best_fitness))
    pop, state = ask(jax.random.key(3), state, s.default_params)
    fit = jnp.full((P,), jnp.nan).at[4].set(-jnp.inf).at[7].set(3.0)
    state = tell(pop, fit, state, s.default_params)
    assert float(state.best_fitness) == 3.0
    np.testing.assert_array_equal(state.best_solution, pop[7])


@pytest.mark.parametrize("name", NAMES)
def test_deterministic_per_key_and_different_across_keys(name):
    r0 = reference(name)
    again = minimize(conformance_fitness, (LOWER, UPPER), name, P, G, seed=0, **STATIC[name])
    assert tree_equal(r0.state, again.state)
    other = minimize(conformance_fitness, (LOWER, UPPER), name, P, G, seed=1, **STATIC[name])
    assert not np.array_equal(population_of(r0.state), population_of(other.state))
    assert not np.array_equal(r0.best_solution, other.best_solution)


@pytest.mark.parametrize("name", NAMES)
def test_chunked_run_equals_one_scan(name):
    _, carry, _, history = chunked(name)
    r = reference(name)
    assert tree_equal(carry.state, r.state)
    np.testing.assert_array_equal(history, r.history)


@pytest.mark.parametrize("name", NAMES)
def test_python_ask_tell_loop_equals_scan(name):
    s = strategy_of(name)
    params = s.default_params
    ask, tell = jitted_ask_tell(name)
    k_init, key = jax.random.split(jax.random.key(0))  # what make_run.init does
    state = s.init(k_init, LOWER, UPPER, params)
    history = []
    for _ in range(G):
        key, k_ask, _ = jax.random.split(key, 3)
        pop, state = ask(k_ask, state, params)
        assert np.all(np.asarray(pop) >= LOWER) and np.all(np.asarray(pop) <= UPPER)
        state = tell(pop, conformance_fitness(pop), state, params)
        history.append(float(state.best_fitness))
    r = reference(name)
    for a, b in zip(jax.tree.leaves(state), jax.tree.leaves(r.state)):
        np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(history, r.history, rtol=1e-5)  # eager vs fused fitness


@pytest.mark.parametrize("name", NAMES)
def test_no_recompilation_for_new_values(name):
    run, _, _, _ = chunked(name)
    s = run.strategy
    before = TRACES["count"]
    programs = (compiles("jit(run_chunk)"), compiles("jit(init)"))
    outs = []
    for scale in (1.0, 0.7, 0.4):
        params = jax.tree.map(lambda v: v * scale, s.default_params)
        lower, upper = LOWER - scale, UPPER + scale  # new bounds too
        carry = run.init(jax.random.key(5), lower, upper, params)
        carry, h = run.run_chunk(carry, params, 1)
        outs.append(population_of(carry.state))
    assert TRACES["count"] == before  # chunk of 1 already compiled by chunked()
    assert (compiles("jit(run_chunk)"), compiles("jit(init)")) == programs  # none compiled
    if name == "cmaes":  # sigma0 sets the initial distribution: the values matter there
        half = jax.tree.map(lambda v: v * 0.5, s.default_params)
        a, _ = run.run_chunk(run.init(jax.random.key(5), LOWER, UPPER, s.default_params),
                             s.default_params, 1)
        b, _ = run.run_chunk(run.init(jax.random.key(5), LOWER, UPPER, half), half, 1)
        assert not np.array_equal(population_of(a.state), population_of(b.state))
    elif name not in NO_PARAMS:  # the update reads the values
        carry = run.init(jax.random.key(5), LOWER, UPPER, s.default_params)
        carry, _ = run.run_chunk(carry, s.default_params, 1)
        carry2, _ = run.run_chunk(carry, s.default_params, 1)
        half = jax.tree.map(lambda v: v * 0.5, s.default_params)
        carry3, _ = run.run_chunk(carry, half, 1)
        assert not np.array_equal(population_of(carry2.state), population_of(carry3.state))


def test_minimize_hyperparams_do_not_recompile():
    f = shifted("sphere", SHIFT)
    calls = {"n": 0}

    def fitness(x):
        calls["n"] += 1
        return f(x)

    a = minimize(fitness, (LOWER, UPPER), "ieho", P, G, num_clans=5)
    b = minimize(fitness, (LOWER, UPPER), "ieho", P, G, num_clans=5, gamma=0.5, beta=0.1, r0=0.3)
    assert calls["n"] == 1
    assert not np.array_equal(a.history, b.history)


@pytest.mark.parametrize("name", NAMES)
def test_vmap_over_seeds_equals_separate_runs(name):
    seeds = [0, 1, 2]
    batch = minimize(conformance_fitness, (LOWER, UPPER), name, P, G, seed=seeds, **STATIC[name])
    assert batch.best_solution.shape == (3, D) and batch.history.shape == (3, G)
    np.testing.assert_array_equal(batch.num_evaluations, [P * G] * 3)
    # CMA-ES: the batched kernels round differently in float32 (a few ulp in C), which its
    # eigendecomposition amplifies to ~1e-5 relative after 12 generations; in float64 the
    # batched and single runs agree to 1e-9 (tests/test_reference_optimizers.py).
    rtol = 1e-4 if name == "cmaes" else 1e-6
    for i, s in enumerate(seeds):
        single = minimize(conformance_fitness, (LOWER, UPPER), name, P, G, seed=s, **STATIC[name])
        np.testing.assert_allclose(batch.history[i], single.history, rtol=rtol, atol=1e-7)
        np.testing.assert_allclose(batch.best_solution[i], single.best_solution, rtol=rtol)
    # the same runs from explicit keys, typed and raw
    keys = jnp.stack([jax.random.key(s) for s in seeds])
    by_key = minimize(conformance_fitness, (LOWER, UPPER), name, P, G, key=keys, **STATIC[name])
    np.testing.assert_array_equal(by_key.history, batch.history)
    raw = minimize(
        conformance_fitness, (LOWER, UPPER), name, P, G, key=jax.random.PRNGKey(0), **STATIC[name]
    )
    np.testing.assert_array_equal(raw.history, reference(name).history)


# ------------------------------------------------------------------------------------------
# Operators against their equations, recomputed in NumPy from the same draws
# ------------------------------------------------------------------------------------------

OP_LOWER = np.array([-1.0, 0.0], np.float32)
OP_UPPER = np.array([4.0, 2.0], np.float32)
OP_POP = np.array(
    [[0.5, 1.0], [3.9, 0.1], [-0.8, 1.9], [2.0, 0.5], [1.0, 1.2], [3.0, 1.8]], np.float32
)
OP_FIT = np.array([3.0, 0.5, 6.0, 1.0, np.nan, 2.0], np.float32)  # ranks: 1, 3, 5, 0, 2, 4
OP_KEY = jax.random.key(42)


def _told(strategy, population=OP_POP, fitness=OP_FIT):
    """State after generation 0 has been told a hand-made population."""
    state = strategy.init(jax.random.key(0), OP_LOWER, OP_UPPER, strategy.default_params)
    params = strategy.default_params
    return strategy.tell(jnp.asarray(population), jnp.asarray(fitness), state, params)


def _np_clans(layout, num_clans=2):
    ranked = OP_POP[np.argsort(np.where(np.isfinite(OP_FIT), OP_FIT, np.inf), kind="stable")]
    n = len(ranked) // num_clans
    if layout == "round_robin":
        clans = np.stack([ranked[c::num_clans] for c in range(num_clans)])
    else:
        clans = ranked.reshape(num_clans, n, -1)
    return ranked, clans


def _np_unclans(clans, layout):
    c, n, d = clans.shape
    out = np.empty((c * n, d), np.float32)
    for ci in range(c):
        for j in range(n):
            out[j * c + ci if layout == "round_robin" else ci * n + j] = clans[ci, j]
    return out


@pytest.mark.parametrize("layout", ["round_robin", "contiguous"])
@pytest.mark.parametrize("plus_one", [True, False])
def test_eho_operators_eqs_1_2_3_4(layout, plus_one):
    s = with_invariants(eho_mod.make_eho(6, 2, num_clans=2, clan_layout=layout,
                                         plus_one=plus_one))
    params = s.default_params._replace(alpha=jnp.float32(0.3), beta=jnp.float32(0.6))
    pop, _ = s.ask(OP_KEY, _told(s), params)
    noise = jax.tree.map(np.asarray, eho_mod.sample_noise(OP_KEY, 2, 3, 2))
    ranked, clans = _np_clans(layout)
    if layout == "round_robin":  # clan 0 = ranks 0, 2, 4; clan 1 = ranks 1, 3, 5
        np.testing.assert_array_equal(clans[1], ranked[[1, 3, 5]])
    m = clans[:, :1]
    new = clans + 0.3 * (m - clans) * noise.clan  # eq. 1
    new[:, 0] = 0.6 * clans.mean(axis=1)  # eqs. 2, 3
    width = OP_UPPER - OP_LOWER + (1.0 if plus_one else 0.0)
    new[:, -1] = OP_LOWER + width * noise.worst  # eq. 4
    expected = np.clip(_np_unclans(new, layout), OP_LOWER, OP_UPPER)
    np.testing.assert_allclose(pop, expected, rtol=1e-6, atol=1e-6)


def test_eho_elitism_replaces_worst_with_previous_best():
    s = with_invariants(eho_mod.make_eho(6, 2, num_clans=2, preset="wang"))
    assert s.options["elitism"] == 2
    np.testing.assert_allclose(s.default_params, (0.5, 0.1))
    state = _told(s)
    np.testing.assert_array_equal(state.elite_solutions, OP_POP[[1, 3]])
    new_pop = OP_POP + 0.01
    new_fit = np.array([9.0, 8.0, 0.1, 7.0, 6.0, 5.0], np.float32)
    state = s.tell(jnp.asarray(new_pop), jnp.asarray(new_fit), state, s.default_params)
    expected_pop = new_pop.copy()
    expected_pop[[1, 0]] = OP_POP[[1, 3]]  # the two worst (fitness 8 and 9) take the elites
    np.testing.assert_allclose(state.population, expected_pop)
    np.testing.assert_allclose(state.fitness, [1.0, 0.5, 0.1, 7.0, 6.0, 5.0])
    assert float(state.best_fitness) == pytest.approx(0.1)


@pytest.mark.parametrize("center_mode", ["literal", "relative"])
@pytest.mark.parametrize("r0_mode", ["one_sided", "symmetric"])
@pytest.mark.parametrize("alpha_schedule", ["rising", "falling"])
def test_ieho_operators_eqs_5_6_7(center_mode, r0_mode, alpha_schedule):
    g_total = 10
    s = with_invariants(ieho_mod.make_ieho(
        6, 2, num_clans=2, num_generations=g_total, center_mode=center_mode,
        r0_mode=r0_mode, alpha_schedule=alpha_schedule,
    ))
    params = ieho_mod.IEHOParams(gamma=jnp.float32(0.7), beta=jnp.float32(0.4), r0=jnp.float32(0.3))
    state = _told(s)._replace(generation=jnp.int32(4))  # the 4th update
    pop, _ = s.ask(OP_KEY, state, params)
    noise = jax.tree.map(np.asarray, eho_mod.sample_noise(OP_KEY, 2, 3, 2))
    ranked, clans = _np_clans("round_robin")
    alpha = 2 * 4 / g_total if alpha_schedule == "rising" else 2 * (1 - 4 / g_total)  # eq. 6
    m, m_g = clans[:, 0], ranked[0]
    new = clans + alpha * (clans[:, :1] - clans) * noise.clan  # eq. 1
    center = clans.mean(axis=1)
    pull = center if center_mode == "literal" else center - m
    off = (lambda r: 0.3 * r) if r0_mode == "one_sided" else (lambda r: 0.3 * (2 * r - 1))
    new[:, 0] = m + 0.4 * pull + 0.7 * (m_g - m) + off(noise.matriarch)  # eq. 5
    w = clans[:, -1]
    new[:, -1] = w + 0.7 * (m_g - w) + off(noise.worst)  # eq. 7
    expected = np.clip(_np_unclans(new, "round_robin"), OP_LOWER, OP_UPPER)
    np.testing.assert_allclose(pop, expected, rtol=1e-6, atol=1e-6)


def test_ieho_alpha_schedule_eq_6():
    t = np.arange(1, 60)
    np.testing.assert_allclose(ieho_mod.ieho_alpha(t, 60), 2 * t / 60, rtol=1e-6)
    falling = ieho_mod.ieho_alpha(t, 60, "falling")
    np.testing.assert_allclose(falling, 2 * (1 - t / 60), rtol=1e-6, atol=1e-6)


def test_pso_update():
    s = with_invariants(pso_mod.make_pso(6, 2))
    params = pso_mod.PSOParams(*(jnp.float32(v) for v in (0.8, 1.1, 1.7, 0.2)))
    state0 = s.init(jax.random.key(0), OP_LOWER, OP_UPPER, params)
    pop0, state = s.ask(jax.random.key(9), state0, params)
    np.testing.assert_array_equal(pop0, state0.position)  # generation 0: the initial swarm
    vmax = 0.2 * (OP_UPPER - OP_LOWER)
    v0 = np.asarray(state0.velocity)
    assert np.all(np.abs(v0) <= vmax)
    state = s.tell(pop0, jnp.asarray(OP_FIT), state, params)
    pop1, state = s.ask(OP_KEY, state, params)
    n = jax.tree.map(np.asarray, pso_mod.sample_noise(OP_KEY, 6, 2))
    x = np.asarray(pop0)
    pbest = x  # after one tell every finite particle's best is its position (NaN one: initial)
    gbest = x[1]  # fitness 0.5
    v = 0.8 * v0 + 1.1 * n.r1 * (pbest - x) + 1.7 * n.r2 * (gbest - x)
    v = np.clip(v, -vmax, vmax)
    np.testing.assert_allclose(state.velocity, v, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(pop1, np.clip(x + v, OP_LOWER, OP_UPPER), rtol=1e-6, atol=1e-6)
    # p_best moves only where the particle improved
    fit1 = np.array([1.0, 0.7, 9.0, 0.2, 4.0, 2.0], np.float32)
    state = s.tell(pop1, jnp.asarray(fit1), state, params)
    improved = fit1 < np.where(np.isfinite(OP_FIT), OP_FIT, np.inf)
    expected = np.where(improved[:, None], np.asarray(pop1), x)
    np.testing.assert_array_equal(state.pbest_solution, expected)
    assert float(state.best_fitness) == pytest.approx(0.2)


def test_gwo_update_and_leaders():
    g_total = 10
    s = with_invariants(gwo_mod.make_gwo(6, 2, num_generations=g_total))
    state = _told(s)._replace(generation=jnp.int32(3))
    np.testing.assert_array_equal(state.leader_solutions, OP_POP[[1, 3, 5]])
    pop, _ = s.ask(OP_KEY, state, s.default_params)
    n = jax.tree.map(np.asarray, gwo_mod.sample_noise(OP_KEY, 6, 2))
    a = 2 - 2 * (3 - 1) / g_total  # Mirjalili's 0-based l = t - 1
    leaders = OP_POP[[1, 3, 5]][:, None]
    big_a, big_c = a * (2 * n.r1 - 1), 2 * n.r2
    x_k = leaders - big_a * np.abs(big_c * leaders - OP_POP[None])
    expected = np.clip(x_k.mean(axis=0), OP_LOWER, OP_UPPER)
    np.testing.assert_allclose(pop, expected, rtol=1e-6, atol=1e-6)
    # leaders are the best three ever seen: a new 0.7 enters as beta, old ones stay
    fit = np.array([9.0, 0.7, 9.0, 9.0, np.nan, 9.0], np.float32)
    state = s.tell(pop, jnp.asarray(fit), state, s.default_params)
    np.testing.assert_allclose(state.leader_fitness, [0.5, 0.7, 1.0])
    np.testing.assert_array_equal(state.leader_solutions[1], pop[1])
    np.testing.assert_allclose(gwo_mod.gwo_a(1, 60), 2.0)


# ------------------------------------------------------------------------------------------
# Convergence on shifted problems (optimum neither at the origin nor at the centre)
# ------------------------------------------------------------------------------------------

CONV_P, CONV_G, CONV_SEEDS = 80, 40, 5
# The median best fitness over 5 seeds must be below these: about 3-10x what the implementation
# reaches at this budget (P = 80, G = 40; EHO: 1.5x, as it barely improves). For reference,
# random search at the same budget reaches medians of 0.22 / 8.2 / 6.3 / 2.6 (D = 3) and
# 43 / 1.7e4 / 123 / 8.5 (D = 10) for sphere / rosenbrock / rastrigin / ackley.
TOLERANCE = {
    "gwo": {3: dict(sphere=5e-3, rosenbrock=1.0, rastrigin=5.0, ackley=0.3),
            10: dict(sphere=0.3, rosenbrock=400.0, rastrigin=80.0, ackley=2.0)},
    "ieho": {3: dict(sphere=1e-3, rosenbrock=2.0, rastrigin=5.0, ackley=0.1),
             10: dict(sphere=1.0, rosenbrock=400.0, rastrigin=70.0, ackley=3.0)},
    "pso": {3: dict(sphere=0.02, rosenbrock=2.0, rastrigin=5.0, ackley=0.8),
            10: dict(sphere=8.0, rosenbrock=3000.0, rastrigin=100.0, ackley=6.0)},
    # Table 3's EHO loses to random search on every shifted problem (eq. 2 pulls the best
    # elephant of each clan to beta * centre, i.e. towards the origin): assert what it does.
    "eho": {3: dict(sphere=1.5, rosenbrock=60.0, rastrigin=20.0, ackley=5.0),
            10: dict(sphere=100.0, rosenbrock=1.5e5, rastrigin=200.0, ackley=11.0)},
    # Reference optimisers (docs/model.md#reference_optimisers). Measured medians (seeds 100-104):
    # random search 0.45 / 6.6 / 8.9 / 2.9 (D = 3) and 48 / 2.4e4 / 126 / 8.7 (D = 10), asserted at
    # 2x; DE 6.3e-6 / 0.041 / 1.9 / 3.6e-3 and 1.5 / 330 / 60 / 2.9; CMA-ES 2.3e-13 (float32
    # resolution) / 2.8e-7 / 4e-5 (but 0.995 on a seed stuck one ring out) / 0 and 4e-3 / 12.5 / 41
    # / 0.13 (P = 80 is 6x Hansen's default for D = 10, hence few generations).
    "random": {3: dict(sphere=1.0, rosenbrock=15.0, rastrigin=18.0, ackley=6.0),
               10: dict(sphere=100.0, rosenbrock=5e4, rastrigin=250.0, ackley=17.0)},
    "de": {3: dict(sphere=1e-4, rosenbrock=0.4, rastrigin=6.0, ackley=0.05),
           10: dict(sphere=6.0, rosenbrock=2000.0, rastrigin=120.0, ackley=6.0)},
    "cmaes": {3: dict(sphere=1e-10, rosenbrock=1e-5, rastrigin=2.0, ackley=1e-3),
              10: dict(sphere=0.04, rosenbrock=60.0, rastrigin=80.0, ackley=1.0)},
    # NSGA-II on one objective (an elitist GA, SBX + polynomial mutation): measured medians
    # 3.7e-5 / 0.28 / 6.8e-3 / 8.5e-3 (D = 3) and 0.047 / 29.5 / 5.2 / 0.39 (D = 10),
    # asserted at about 3x.
    "nsga2": {3: dict(sphere=1e-4, rosenbrock=1.0, rastrigin=2.0, ackley=0.03),
              10: dict(sphere=0.15, rosenbrock=100.0, rastrigin=16.0, ackley=1.2)},
}


@functools.cache
def convergence(name, dims):
    """``{problem: (best (S,), first-generation best (S,), random-search best (S,))}``.

    Also ``"sphere@origin"``: the sphere with its optimum at the origin (inside the box).
    """
    static = {"num_clans": 10} if name in ("ieho", "eho") else {}
    s = get_optimizer(name, CONV_P, dims, num_generations=CONV_G, **static)
    run = make_run(switch_fitness, s, batched=True, fitness_takes_data=True)
    keys = jnp.stack([jax.random.key(100 + i) for i in range(CONV_SEEDS)])
    lower, upper = box(dims)
    shift = jnp.asarray(shifted_optimum(dims))
    cases = [(p, i, shift) for i, p in enumerate(PROBLEMS)] + [("sphere@origin", 0, 0 * shift)]
    out = {}
    for problem, index, where in cases:
        carry = run.init(keys, lower, upper, s.default_params)
        carry, h = run.run_chunk(carry, s.default_params, CONV_G, (jnp.asarray(index), where))
        f = list(PROBLEMS.values())[index]
        u = jax.random.uniform(jax.random.key(7), (CONV_SEEDS, CONV_P * CONV_G, dims))
        x = (lower + (upper - lower) * np.asarray(u))  # NumPy: (S, N, D)
        rand = jnp.min(f(jnp.asarray(x - np.asarray(where))), axis=-1)
        out[problem] = (np.asarray(carry.state.best_fitness), np.asarray(h[:, 0]), np.asarray(rand))
    return out


@pytest.mark.parametrize("dims", [3, 10])
@pytest.mark.parametrize("name", NAMES)
def test_convergence_on_shifted_problems(name, dims):
    results = convergence(name, dims)
    for problem in PROBLEMS:
        best, first, rand = results[problem]
        tol = TOLERANCE[name][dims][problem]
        assert np.median(best) <= tol, (name, problem, dims, best, tol)
        assert np.median(best) < np.median(first), (name, problem, dims)  # real progress
        if name not in ("eho", "random"):  # the others beat random search at equal budget
            assert np.median(best) < np.median(rand), (name, problem, dims, best, rand)


@pytest.mark.parametrize("dims", [3, 10])
def test_eho_is_biased_towards_the_origin(dims):
    """The literal eq. 2 (beta * x_center) solves the sphere at the origin, not the shifted one."""
    results = convergence("eho", dims)
    at_origin = np.median(results["sphere@origin"][0])
    shifted_best = np.median(results["sphere"][0])
    assert at_origin < 0.05 * shifted_best
    assert np.median(results["sphere"][0]) > np.median(results["sphere"][2])  # random wins


# ------------------------------------------------------------------------------------------
# Bad input raises a clear error before anything is compiled
# ------------------------------------------------------------------------------------------


def _never_called(x):
    raise AssertionError("fitness must not be traced for bad input")


BOUNDS = (np.zeros(3), np.ones(3))


@pytest.mark.parametrize(
    "kwargs, error, match",
    [
        (dict(algorithm="ieho", population_size=30, num_clans=7), ValueError, "divisible"),
        (dict(algorithm="eho", population_size=30, num_clans=30), ValueError, "at least 2"),
        (dict(bounds=(np.zeros(3), np.array([1.0, 0.0, 1.0]))), ValueError, "lower < upper"),
        (dict(bounds=(np.zeros(3), np.array([1.0, np.inf, 1.0]))), ValueError, "finite"),
        (dict(bounds=(np.array([0.0, np.nan, 0.0]), np.ones(3))), ValueError, "finite"),
        (dict(bounds=(np.zeros((3, 1)), np.ones((3, 1)))), ValueError, "1-D"),
        (dict(bounds=(np.zeros(3), np.ones(2))), ValueError, "same shape"),
        (dict(bounds=np.zeros(3)), ValueError, "pair"),
        (dict(bounds=(np.zeros(3), ["a", "b", "c"])), TypeError, "numeric"),
        (dict(algorithm="nelder-mead"), ValueError, "available"),
        (dict(algorithm="pso", gamma=1.0), ValueError, r"\['w', 'c1', 'c2', 'vmax_fraction'\]"),
        (dict(algorithm="ieho", alpha=0.5), ValueError, r"\['gamma', 'beta', 'r0'\]"),
        (dict(algorithm="eho", alpha="big"), TypeError, "alpha"),
        (dict(algorithm="eho", beta=np.nan), ValueError, "finite"),
        (dict(algorithm="eho", beta=np.ones(2)), ValueError, "scalar"),
        (dict(algorithm="pso", population_size=1), ValueError, "population_size"),
        (dict(algorithm="gwo", population_size=3), ValueError, "population_size must be >= 4"),
        (dict(algorithm="de", population_size=3), ValueError, "population_size must be >= 4"),
        (dict(algorithm="de", gamma=1.0), ValueError, r"\['F', 'CR'\]"),
        (dict(algorithm="cmaes", sigma0="big"), TypeError, "sigma0"),
        (dict(algorithm="random", w=0.5), ValueError, "none"),
        (dict(algorithm="pso", population_size=10.0), TypeError, "population_size"),
        (dict(num_generations=0), ValueError, "num_generations"),
        (dict(algorithm="ieho", center_mode="centre"), ValueError, "center_mode"),
        (dict(algorithm="ieho", r0_mode="both"), ValueError, "r0_mode"),
        (dict(algorithm="ieho", alpha_schedule="up"), ValueError, "alpha_schedule"),
        (dict(algorithm="eho", clan_layout="random"), ValueError, "clan_layout"),
        (dict(algorithm="eho", preset="mine"), ValueError, "preset"),
        (dict(algorithm="eho", elitism=-1), ValueError, "elitism"),
        (dict(algorithm="eho", plus_one=1), TypeError, "plus_one"),
        (dict(seed="zero"), TypeError, "seed"),
        (dict(seed=[]), ValueError, "seed"),
        (dict(key=np.zeros(3, np.float32)), TypeError, "key"),
    ],
)
def test_bad_input_raises(kwargs, error, match):
    kwargs = {"bounds": BOUNDS, "algorithm": "pso", "population_size": 40, **kwargs}
    if kwargs["algorithm"] in ("ieho", "eho") and "num_clans" not in kwargs:
        kwargs["num_clans"] = 5
    with pytest.raises(error, match=match):
        minimize(_never_called, **kwargs)


def test_bad_input_lower_level():
    with pytest.raises(ValueError, match="unknown algorithm"):
        get_optimizer("cma-es", 10, 2)
    with pytest.raises(ValueError, match="valid options"):
        get_optimizer("pso", 10, 2, num_clans=2)
    with pytest.raises(ValueError, match="divisible"):
        get_optimizer("ieho", 10, 2, num_clans=3)
    s = get_optimizer("gwo", 10, 2)
    with pytest.raises(ValueError, match="num_dims=2"):
        s.init(jax.random.key(0), np.zeros(3), np.ones(3), s.default_params)
    with pytest.raises(ValueError, match="lower < upper"):
        s.init(jax.random.key(0), np.ones(2), np.ones(2), s.default_params)
    with pytest.raises(TypeError, match="callable"):
        make_run(None, s)
    run = make_run(lambda x: jnp.sum(x), s)  # wrong output shape, caught while tracing
    carry = run.init(jax.random.key(0), np.zeros(2), np.ones(2), s.default_params)
    with pytest.raises(ValueError, match=r"shape \(10,\)"):
        run.run_chunk(carry, s.default_params, 2)
    with pytest.raises(ValueError, match="num_steps"):
        run.run_chunk(carry, s.default_params, 0)
    with pytest.raises(ValueError, match="batch of keys"):
        make_run(lambda x: x[:, 0], s, batched=True).init(
            jax.random.key(0), np.zeros(2), np.ones(2), s.default_params
        )


def test_defaults_are_the_papers_table_3():
    from ieho_jax.optimizers.base import DEFAULT_NUM_GENERATIONS, DEFAULT_POPULATION_SIZE
    from ieho_jax.util.paper import TABLE3

    for name, table in TABLE3.items():
        strategy = get_optimizer(name)  # the defaults of every entry point
        assert (strategy.population_size, strategy.num_generations) == (
            table["population_size"], table["num_generations"]) == (
            DEFAULT_POPULATION_SIZE, DEFAULT_NUM_GENERATIONS)
        params = strategy.default_params._asdict()
        for key, value in table.items():
            if key in params:
                assert float(params[key]) == pytest.approx(value), (name, key)
            elif key == "num_clans":
                assert strategy.static_options["num_clans"] == value
