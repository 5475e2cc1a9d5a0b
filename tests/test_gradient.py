"""Gradient tuning (issue 8): surrogate gradients, projected optax runs, the IEHO + adam hybrid."""

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from ieho_jax import make_task, tune
from ieho_jax.optimizers import gradient, minimize
from ieho_jax.problems import box, shifted, shifted_optimum
from ieho_jax.sim.rollout import rollout

LOWER, UPPER = np.array([0.01, 0.01, 0.0]), np.array([30.0, 30.0, 1.0])
T_SHORT = 2.0  # s: 400 steps at dt = 5e-3 keep compilation and runs small


def test_surrogate_gradient_matches_finite_differences_and_is_finite_in_the_box():
    with jax.enable_x64(True):
        task = make_task(scenario="scenario1", dt=5e-3, T=T_SHORT, smooth_eps=1e-2)
        p, model, n = task.params(), task.model, task.num_steps()
        assert n == 400

        def f(g):
            return rollout(g, p, model, n, smooth=True)[0].fitness

        points = np.array([
            [5.0, 3.0, 0.4],  # interior
            [23.74, 16.843, 4.889e-4],  # IEHO Table 4, k2 near its lower bound
            [29.9, 29.9, 0.99],  # near the upper corner
            [0.02, 0.02, 0.002],  # near the lower corner
        ])
        rng = np.random.default_rng(0)
        corners = np.array([[a, b, c] for a in (0.01, 30.0) for b in (0.01, 30.0)
                            for c in (0.0, 1.0)])
        everywhere = np.concatenate([corners, rng.uniform(LOWER, UPPER, (4, 3))])
        batch = jnp.asarray(np.concatenate([points, everywhere]))
        values, grads = jax.jit(lambda x: gradient.value_and_grad_rows(f, x))(batch)
        grads = np.asarray(grads)
        assert np.all(np.isfinite(grads)) and np.all(np.isfinite(np.asarray(values)))
        h = np.array([1e-3, 1e-3, 1e-4])
        shifts = np.concatenate([np.diag(h), -np.diag(h)])  # (6, 3): +e_i then -e_i
        probes = (points[:, None, :] + shifts[None]).reshape(-1, 3)
        fp = np.asarray(jax.jit(f)(jnp.asarray(probes))).reshape(len(points), 6)
        fd = (fp[:, :3] - fp[:, 3:]) / (2 * h)
        np.testing.assert_allclose(grads[: len(points)], fd, rtol=2e-3, atol=1e-7)


def test_latent_map_round_trips_and_projection_stays_in_bounds():
    lo, up = jnp.asarray(LOWER), jnp.asarray(UPPER)
    x = jnp.asarray(np.random.default_rng(1).uniform(LOWER, UPPER, (16, 3)))
    for space in gradient.SPACES:
        z = gradient.to_latent(x, lo, up, space)
        np.testing.assert_allclose(gradient.from_latent(z, lo, up, space), x, rtol=1e-5,
                                   atol=1e-6)
    # A huge step towards -inf / +inf in every coordinate: always clipped to the box.
    for sign, space in ((1.0, "log"), (-1.0, "linear")):
        r = minimize(lambda x: sign * jnp.sum(x, axis=-1), (LOWER, UPPER), "sgd",
                     population_size=3, num_generations=4, learning_rate=1e3, space=space)
        z_lo, z_hi = gradient.latent_bounds(lo, up, space)
        z = np.asarray(r.state.z)
        assert np.all(z >= np.asarray(z_lo) - 1e-6) and np.all(z <= np.asarray(z_hi) + 1e-6)
        best = np.asarray(r.best_solution)
        lo32, up32 = LOWER.astype(best.dtype), UPPER.astype(best.dtype)
        assert np.all(best >= lo32) and np.all(best <= up32)
        np.testing.assert_allclose(best, UPPER if sign < 0 else LOWER, atol=1e-5)


def test_adam_converges_on_a_shifted_function_and_matches_the_optimize_result():
    d = 3
    f = shifted("sphere", shifted_optimum(d))
    r = minimize(f, box(d), "adam", population_size=4, num_generations=200, learning_rate=0.05)
    assert float(r.best_fitness) < 1e-6
    np.testing.assert_allclose(r.best_solution, shifted_optimum(d), atol=1e-2)
    assert r.history.shape == (200,) and np.all(np.diff(np.asarray(r.history)) <= 0)
    assert int(r.num_evaluations) == 4 * 200
    # An optax instance and several seeds in one call (vmap over keys).
    rs = minimize(f, box(d), optax.adam(0.05), population_size=4, num_generations=200,
                  seed=[0, 1])
    assert rs.best_fitness.shape == (2,) and np.all(np.asarray(rs.best_fitness) < 1e-6)
    np.testing.assert_allclose(rs.best_fitness[0], r.best_fitness, rtol=1e-5, atol=1e-12)


def test_bad_optimizer_names_raise_clear_errors():
    f = shifted("sphere", shifted_optimum(2))
    with pytest.raises(ValueError, match="unknown gradient optimiser 'adamx'"):
        gradient.resolve_optimizer("adamx")
    with pytest.raises(ValueError, match="unknown algorithm"):
        minimize(f, box(2), "adamx")
    with pytest.raises(ValueError, match="unknown gradient optimiser 'nope'"):
        tune("ieho+nope", population_size=4, num_generations=2, T=T_SHORT)
    with pytest.raises(ValueError, match="no hyper-parameter gamma"):
        tune("adam", population_size=4, num_generations=2, T=T_SHORT, gamma=1.0)
    with pytest.raises(ValueError, match="hybrid_fraction"):
        tune("ieho+adam", population_size=4, num_generations=2, T=T_SHORT, hybrid_fraction=1.5)
    assert gradient.is_gradient_algorithm("Adam") and gradient.is_gradient_algorithm("ieho+sgd")
    assert not gradient.is_gradient_algorithm("ieho")


def test_adam_tune_result_and_hybrid_never_worse_than_its_ieho_phase():
    common = dict(T=T_SHORT, eval_dt=5e-3)
    # adam: 4 starts x 3 steps; the hybrid below refines 4 starts for 3 steps too (one program)
    r = tune("adam", population_size=4, num_generations=3, seed=0, grad_cost=1.0, **common)
    assert r.algorithm == "adam" and len(r.best_gains) == 3 and len(r.history) == 3
    assert np.all(np.diff(r.history) <= 0)
    g = np.asarray(r.best_gains, np.float32)
    assert np.all(g >= LOWER.astype(np.float32)) and np.all(g <= UPPER.astype(np.float32))
    assert r.num_evaluations == 4 * 3 + 4  # grad_cost * S * G + the exact re-score of S
    # eval_dt = dt here, so the final metrics are the exact model at the tuning step
    assert r.best_fitness == pytest.approx(r.metrics["fitness"], rel=1e-5)
    assert set(r.metrics) >= {"ise_x", "ise_y", "fitness", "diverged"}
    assert r.to_dict()["history"] == list(r.history)
    assert tune(**r.config).best_gains == r.best_gains  # the config reruns it (cached program)

    ieho = tune("ieho", population_size=8, num_generations=2, seed=3, num_clans=2, **common)
    hyb = tune("ieho+adam", population_size=8, num_generations=4, seed=3, num_clans=2,
               refine_top_k=4, grad_cost=1.0, **common)
    assert hyb.config["gradient"]["steps"] == 3
    assert hyb.config["gradient"]["ieho_phase_fitness"] == pytest.approx(ieho.best_fitness,
                                                                         rel=1e-5)
    assert hyb.best_fitness <= ieho.best_fitness * (1 + 1e-6)
    assert len(hyb.history) == 2 + 3 and np.all(np.diff(hyb.history) <= 0)
    assert hyb.history[:2] == ieho.history
