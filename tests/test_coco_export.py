"""COCO data export (``ieho_jax.optimizers.coco``): a tiny run written in COCO's format and read
back with cocopp's own reader agrees with our run (evaluation counts, best f - f_opt, the
evaluation at which each target was first hit, within the generation our history says)."""

import warnings

import jax
import numpy as np
import pytest

from ieho_jax.optimizers import get_optimizer, make_run
from ieho_jax.problems.bbob import LOWER, UPPER, bbob_data, make_switch_fitness
from ieho_jax.util.errors import ParameterError

cocoex = pytest.importorskip("cocoex")

P, BUDGET, FUNCTIONS, INSTANCES, D = 16, 200, (1, 21), (1, 2), 2
G = BUDGET * D // P  # 25 generations, 400 evaluations


@pytest.fixture(scope="module")
def export(tmp_path_factory):
    from ieho_jax.optimizers.coco import write_coco_data

    folder = tmp_path_factory.mktemp("coco") / "pso-test"
    seen = []
    result = write_coco_data(folder, "pso", [D], FUNCTIONS, INSTANCES, budget_multiplier=BUDGET,
                             population_size=P, label="pso-test", algorithm_info="tiny test",
                             progress=seen.append)
    assert len(seen) == len(result.runs) == len(FUNCTIONS) * len(INSTANCES)
    return result


def test_runs_equal_make_run(export):
    """The replayed run is make_run's run for the same key (bitwise history)."""
    from ieho_jax.optimizers.coco import coco_run_key

    with jax.enable_x64(True):
        strategy = get_optimizer("pso", P, D, num_generations=G)
        run = make_run(make_switch_fitness(FUNCTIONS), strategy, fitness_takes_data=True)
        for r in export.runs:
            carry = run.init(coco_run_key(r.function, r.instance, r.seed), np.full(D, LOWER),
                             np.full(D, UPPER), strategy.default_params)
            data = (np.int32(r.function), bbob_data(r.function, D, r.instance))
            _, history = run.run_chunk(carry, strategy.default_params, G, data)
            np.testing.assert_array_equal(np.asarray(history), r.history)
            assert r.evaluations == P * G and r.population_sizes.tolist() == [P] * G
            assert r.best_f == pytest.approx(r.history[-1], rel=1e-13, abs=1e-13)
            assert r.max_relative_difference < 1e-12  # our f and COCO's, every candidate


def test_cocopp_reads_what_we_ran(export):
    cocopp = pytest.importorskip("cocopp")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        datasets = cocopp.pproc.DataSetList(export.folder)
    by_function = {ds.funcId: ds for ds in datasets}
    assert sorted(by_function) == list(FUNCTIONS)
    runs = {(r.function, r.instance): r for r in export.runs}
    for f, ds in by_function.items():
        assert ds.dim == D and list(ds.instancenumbers) == list(INSTANCES)
        ours = [runs[f, i] for i in ds.instancenumbers]
        np.testing.assert_array_equal(ds.maxevals, [r.evaluations for r in ours])
        np.testing.assert_allclose(ds.finalfunvals, [r.history[-1] - r.f_opt for r in ours],
                                   rtol=1e-8)
        # every target COCO recorded: the evaluation that first hit it lies in the generation
        # at which our best-so-far first got within it; targets never hit agree too
        for row in ds.evals:
            target, evals = row[0], row[1:]
            for r, e in zip(ours, evals):
                hit = np.flatnonzero(r.history - r.f_opt <= target)
                if np.isnan(e):
                    assert hit.size == 0, (f, r.instance, target)
                else:
                    g = hit[0]
                    assert g * P < e <= (g + 1) * P, (f, r.instance, target, e, g)


def test_bad_input_is_refused_before_running(tmp_path):
    from ieho_jax.optimizers.coco import write_coco_data

    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("")
    with pytest.raises(ParameterError, match="folder"):
        write_coco_data(tmp_path / "full", "pso", [2], [1])
    with pytest.raises(ParameterError, match="dimensions"):
        write_coco_data(tmp_path / "new", "pso", [4], [1])
    with pytest.raises(ParameterError, match="functions"):
        write_coco_data(tmp_path / "new", "pso", [2], [25])
    with pytest.raises(ParameterError, match="label"):
        write_coco_data(tmp_path / "new", "pso", [2], [1], label="two words")
    with pytest.raises(ParameterError, match="options"):
        write_coco_data(tmp_path / "new", "pso", [2], [1], options={"num_clans": 2})
    assert not (tmp_path / "new").exists()


@pytest.mark.slow
def test_restart_cmaes_replay_signals_restarts(tmp_path):
    """IPOP-CMA-ES: COCO counts exactly the evaluations the run made (never the padding), a
    restart is signalled at each restart boundary and the run stops at the final target."""
    restart = pytest.importorskip("ieho_jax.optimizers.restart")
    cocopp = pytest.importorskip("cocopp")
    from ieho_jax.optimizers.coco import FINAL_TARGET, write_coco_data

    budget = 600  # 1200 evaluations in 2-D: λ = 6, 12, 24, ... until spent
    export = write_coco_data(tmp_path / "ipop", "ipop-cmaes", [2], [1, 21], [1],
                             budget_multiplier=budget)
    sphere, gallagher = export.runs
    for r in export.runs:
        assert r.evaluations == int(r.population_sizes.sum()) <= budget * 2
        assert r.max_relative_difference < 1e-12
        assert np.all(np.diff(r.history) <= 0)
    # the sphere is solved: the run stops at f_opt + 1e-8, within its first restarts
    assert sphere.best_f - sphere.f_opt <= FINAL_TARGET and sphere.evaluations < budget * 2
    # Gallagher's 101 peaks (instance 1) is not solved in 1200 evaluations: restarts happen,
    # each on a larger population, and the budget is spent exactly
    assert gallagher.evaluations == budget * 2 and gallagher.restarts.size >= 1
    sizes = [gallagher.population_sizes[a] for a in [0, *gallagher.restarts.tolist()]]
    assert sizes == sorted(sizes) and sizes[1] == 2 * sizes[0]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = {d.funcId: d for d in cocopp.pproc.DataSetList(export.folder)}
    assert ds[21].maxevals[0] == gallagher.evaluations
    assert ds[21].finalfunvals[0] == pytest.approx(gallagher.best_f - gallagher.f_opt, rel=1e-8)
    del restart
