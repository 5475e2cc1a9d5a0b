"""The evosax adapter (ieho_jax.optimizers.evosax_adapter.from_evosax): evosax strategies run
through the run protocol on the shifted sphere and on the tuning task."""

import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

pytest.importorskip("evosax")

import ieho_jax  # noqa: E402
from ieho_jax.optimizers.evosax_adapter import (  # noqa: E402
    EvosaxState,
    available_strategies,
    from_evosax,
    repair,
)
from ieho_jax.optimizers.registry import algorithm_identity, build_strategy  # noqa: E402
from ieho_jax.sim.task import make_task  # noqa: E402
from ieho_jax.util.errors import ParameterError  # noqa: E402

SHIFT = np.array([1.5, -2.0, 0.5, 3.0, -1.0])
BOX = (np.full(5, -5.0), np.full(5, 5.0))
TUNE = dict(population_size=8, num_generations=4, T=1.0, dt=0.02, eval_dt=0.02)


def sphere(x):
    return ((x - SHIFT[None]) ** 2).sum(-1)


@pytest.fixture(scope="module")
def sphere_runs():
    """CMA_ES and DifferentialEvolution on the shifted sphere, 3 seeds each (one call)."""
    return {name: ieho_jax.minimize(sphere, BOX, algorithm=from_evosax(name),
                                    population_size=16, num_generations=60, seed=[0, 1, 2])
            for name in ("CMA_ES", "DifferentialEvolution")}


@pytest.mark.parametrize("name", ["CMA_ES", "DifferentialEvolution"])
def test_shifted_sphere_reaches_zero(sphere_runs, name):
    r = sphere_runs[name]
    best = np.asarray(r.best_fitness)
    assert best.shape == (3,)
    # the initial population's best is about 5-15 on this box: far from the optimum
    assert np.all(np.asarray(r.history)[:, 0] > 1.0)
    assert np.all(best < 1e-3), best
    np.testing.assert_allclose(np.asarray(r.best_solution), np.broadcast_to(SHIFT, (3, 5)),
                               atol=0.05)
    assert np.all(np.asarray(r.num_evaluations) == 16 * 60)
    h = np.asarray(r.history)
    assert np.all(np.diff(h, axis=1) <= 0)
    assert not np.array_equal(h[0], h[1]) and not np.array_equal(h[1], h[2])  # other seeds


@pytest.fixture(scope="module")
def factories():
    """One factory per strategy, reused: tune's compiled programs are cached per factory."""
    return {name: from_evosax(name) for name in ("CMA_ES", "PSO")}


@pytest.mark.parametrize("name", [pytest.param("CMA_ES", marks=pytest.mark.slow), "PSO"])
def test_tune(factories, name):
    r = ieho_jax.tune(factories[name], seed=0, **TUNE)
    lower, upper = make_task(r.config["task"]).box
    best = np.asarray(r.best_solution)
    assert np.all(best >= lower) and np.all(best <= upper)
    assert r.best_fitness < r.history[0]  # better than generation 0's best
    assert r.num_evaluations == TUNE["population_size"] * TUNE["num_generations"]
    assert r.config["algorithm"] == f"evosax-{name.lower()}"
    assert r.config["algorithm_fingerprint"] == algorithm_identity(from_evosax(name))


def test_tune_seeds_explicit(factories):
    runs = [ieho_jax.tune(factories["PSO"], seed=s, **TUNE) for s in (0, 0, 1)]
    assert runs[0].history == runs[1].history
    assert runs[0].best_solution == runs[1].best_solution
    assert runs[2].history != runs[0].history


class Stop(Exception):
    pass


def test_checkpoint_resumes(factories, tmp_path):
    """The adapter's state (evosax's flax struct inside a NamedTuple) is saved between chunks
    and a resumed run ends equal to an uninterrupted one (PSO: generation 0's evosax init)."""
    path = str(tmp_path / "cut.npz")

    def stop_at_3(done, total, best):
        if done >= 3:
            raise Stop

    whole = ieho_jax.tune(factories["PSO"], seed=0, **TUNE)
    with pytest.raises(Stop):
        ieho_jax.tune(factories["PSO"], seed=0, checkpoint=path, checkpoint_every=2,
                      progress=stop_at_3, **TUNE)
    resumed = ieho_jax.tune(factories["PSO"], seed=0, checkpoint=path, checkpoint_every=2,
                            **TUNE)
    assert resumed.history == whole.history
    assert resumed.best_solution == whole.best_solution


def test_identity_and_record():
    a, b = from_evosax("CMA_ES"), from_evosax("cma_es")
    assert a.__name__ == "evosax-cma_es"
    assert algorithm_identity(a) == algorithm_identity(b)
    assert algorithm_identity(a) != algorithm_identity(from_evosax("CMA_ES", bounds="reflect"))
    assert algorithm_identity(a) != algorithm_identity(from_evosax("Sep_CMA_ES"))
    name, strategy, params, record = build_strategy(a, 8, 3, 5, {"std_init": 0.2})
    assert name == "evosax-cma_es"
    assert float(params.std_init) == pytest.approx(0.2)
    assert record["std_init"] == 0.2 and record["bounds"] == "clip"
    assert "weights" not in record  # an array field: evosax's default, not a hyper-parameter
    _, _, pso_params, _ = build_strategy(from_evosax("PSO"), 8, 3, 5)
    assert set(pso_params._fields) == {"inertia_coeff", "cognitive_coeff", "social_coeff"}
    with pytest.raises(ValueError, match="no hyper-parameter"):
        build_strategy(a, 8, 3, 5, {"sigma0": 0.2})
    with pytest.raises(ParameterError, match="std_init"):
        build_strategy(a, 8, 3, 5, {"std_init": -1.0})


def test_state_is_a_pytree_of_arrays():
    strategy = build_strategy(from_evosax("PSO"), 8, 3, 5)[1]
    state = jax.eval_shape(strategy.init, jax.random.key(0), jnp.zeros(3), jnp.ones(3),
                           strategy.default_params)
    assert isinstance(state, EvosaxState)
    leaves = jax.tree.leaves(state)  # evosax's struct flattens to arrays, no Python objects
    assert len(leaves) > 8 and all(isinstance(x, jax.ShapeDtypeStruct) for x in leaves)
    assert state.es_state.population.shape == (8, 3)


def test_bad_arguments():
    with pytest.raises(ParameterError, match="available: .*CMA_ES.*SimpleGA"):
        from_evosax("NoSuchES")
    with pytest.raises(ParameterError, match="bounds"):
        from_evosax("CMA_ES", bounds="wrap")
    with pytest.raises(ParameterError, match="not arguments of evosax's CMA_ES"):
        from_evosax("CMA_ES", sigma=0.3)
    with pytest.raises(ParameterError, match="DifferentialEvolution cannot be built"):
        build_strategy(from_evosax("DifferentialEvolution"), 2, 3, 5)  # evosax: P >= 4
    assert "CMA_ES" in available_strategies()


def test_repair():
    y = jnp.array([-0.25, 0.3, 1.25, 2.5, -1.5, jnp.nan, jnp.inf, -jnp.inf])
    np.testing.assert_allclose(repair(y, "clip"), [0, 0.3, 1, 1, 0, 0.5, 1, 0])
    np.testing.assert_allclose(repair(y, "reflect"), [0.25, 0.3, 0.75, 0.5, 0.5, 0.5, 1, 0])


def test_missing_evosax_is_a_clear_import_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "evosax.algorithms", None)  # as if not installed
    with pytest.raises(ImportError, match=r"pip install 'ieho_jax\[evosax\]'"):
        from_evosax("CMA_ES")
