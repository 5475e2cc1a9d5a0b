"""The robust ensemble's realisation blocks (docs/model.md#ensemble_blocks): realisations run
one block after another on a CPU, all at once on a GPU, with the same result up to float32
rounding."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ieho_jax.sim import ensemble as ens
from ieho_jax.sim.rollout import METRIC_NAMES, rollout
from ieho_jax.sim.task import make_task

GAINS = jnp.asarray([[5.0, 5.0, 0.05], [10.0, 2.0, 0.3], [2.0, 8.0, 0.0], [30.0, 30.0, 1.0]],
                    jnp.float32)


def test_realisations_per_block_rule():
    cpu = dict(gpu=False)
    assert ens.realisations_per_block(8, 400, **cpu) == 1  # P >= 512 / 1: one at a time
    assert ens.realisations_per_block(32, 4096, **cpu) == 1
    assert ens.realisations_per_block(8, 32, **cpu) == 8  # a small population: all 8 at once
    assert ens.realisations_per_block(32, 100, **cpu) == 5  # about 512 candidates a block
    assert ens.realisations_per_block(32, 100, gpu=True) == 32  # a GPU: one vmap
    assert ens.realisations_per_block(32, 4096, backend="pallas", gpu=False) == 32
    assert ens.realisations_per_block(1, 1, **cpu) == 1


@pytest.fixture(scope="module")
def setup():
    task = make_task(scenario="scenario1", T=2.0, dt=1e-2, objective="robust")
    real = ens.draw_realisations(jax.random.key(3), 5, task.params().disturbance,
                                 task.objective.ensemble.ranges)
    return task, real


def test_blocks_agree_with_one_vmap_and_single_rollouts(setup):
    task, real = setup
    p, model, n = task.params(), task.model, task.num_steps()
    run = jax.jit(lambda v, prm, block: ens.ensemble_rollout(v, prm, model, n, real,
                                                             record=True, block=block)[0:2],
                  static_argnums=2)
    # block 5: one vmap (as on a GPU); 2: blocks of 2 and a remainder; 1: one at a time
    out = {b: run(GAINS, p, b) for b in (5, 2, 1)}
    for b in (2, 1):
        for name in METRIC_NAMES:
            np.testing.assert_allclose(np.asarray(out[b][0][name]), np.asarray(out[5][0][name]),
                                       rtol=2e-6, atol=1e-7, err_msg=f"{name}, block {b}")
        np.testing.assert_array_equal(np.asarray(out[b][0].diverged),
                                      np.asarray(out[5][0].diverged))
        np.testing.assert_allclose(np.asarray(out[b][1]), np.asarray(out[5][1]), rtol=2e-6)
    fit = np.asarray(out[1][0].fitness)
    assert fit.shape == (5, 4) and np.ptp(fit, axis=0).min() > 0  # realisations differ
    # realisation i of the blocks is the single rollout with that realisation's draws
    single = jax.jit(lambda v, q, k: rollout(v, q, model, n, k)[0].fitness)
    for i in (0, 4):
        prm = p._replace(disturbance=jax.tree.map(lambda a: a[i], real.disturbance),
                         mismatch=ens.perturb(p.mismatch, real.factors[i]))
        np.testing.assert_allclose(fit[i], np.asarray(single(GAINS, prm, real.noise_keys[i])),
                                   rtol=2e-6)


def test_robust_fitness_blocks_and_default(setup):
    task, _ = setup
    p, model, n = task.params(), task.model, task.num_steps()
    settings = task.objective.ensemble

    def fitness(block, risk):
        return np.asarray(jax.jit(lambda k, v, q: ens.ensemble_fitness(
            k, v, q, model, n, num=6, ranges=settings.ranges, risk=risk, cvar_alpha=0.5,
            block=block))(jax.random.key(9), GAINS, p))

    whole = fitness(6, "cvar")
    np.testing.assert_allclose(fitness(4, "cvar"), whole, rtol=2e-6)  # a block and the rest
    # the default (a CPU here, P = 4: one block of all 6) against one at a time
    np.testing.assert_allclose(fitness(None, "mean"), fitness(1, "mean"), rtol=2e-6)
