"""The 24 BBOB functions against COCO itself (``cocoex``): values, optima, instances, errors.

Every function 1-24 in D = 2, 5, 10, 20, instances 1, 2, 7, 15, on 40 points uniform in
[-5, 5]^D, 10 in [-8, 8]^D (outside the box: the boundary penalties and f5's flat region),
4 within 1e-3 of x_opt (small f - f_opt) and x_opt itself. Tolerances are on ``f - f_opt`` (the
scale COCO's targets use) plus a few ulps of ``|f| + |f_opt|`` (``f`` includes ``f_opt``, up to
1000, so its last bits are those of ``f_opt``):

* float64, every dimension: ``rtol 1e-10``; 1e-8 for f16 (frequencies up to 3^11), f19
  (``cos`` of Rosenbrock terms up to ~1e5) and f23 (``2^j z`` up to j = 32), whose definitions
  amplify a one-ulp difference in the rotated ``z`` (COCO and XLA sum the matrix products in
  different orders): measured worst cases 1.5e-9 for those three and 8e-12 for the others.
* float32 (the inputs rounded to float32 first, so both sides see the same points), D = 20
  (each dimension costs a compilation; the tolerances were measured over D = 2-40, instances
  1-15), away from x_opt: ``rtol 2e-4``, looser for the same three and f24 (measured worst
  cases: f16 2.8e-3, f19 2.3e-3, f23 6.5e-4, f24 1.3e-4, the others <= 8e-5). Near x_opt
  float32 has no relative accuracy to offer: x_opt itself is rounded (by ~2e-7), so at a
  distance r the relative error of ``f - f_opt`` grows like 2e-7 / r (and f23 is nowhere
  smooth); those points are compared in float64 only.

One compilation per dimension and dtype: ``bbob_switch_fitness`` under ``vmap`` over the
instances (function id unbatched), instance data as traced arguments.

The last tests check the import paths: ``ieho_jax.problems`` re-exports the entry points, and
the old ``ieho_jax.optimizers.bbob`` / ``ieho_jax.optimizers.problems`` are deprecated aliases
(the same objects, a ``DeprecationWarning``) that nothing in ``ieho_jax`` imports.
"""

from __future__ import annotations

import importlib
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from precision import x64

from ieho_jax.problems.bbob import (
    FUNCTION_GROUPS,
    GROUP_TITLES,
    GROUPS,
    NAMES,
    NUM_FUNCTIONS,
    BBOBData,
    bbob,
    bbob_data,
    bbob_problem,
    bbob_switch_fitness,
)

cocoex = pytest.importorskip("cocoex")

DIMS = (2, 5, 10, 20)
INSTANCES = (1, 2, 7, 15)
FUNCTIONS = tuple(range(1, NUM_FUNCTIONS + 1))
AMPLIFYING = (16, 19, 23)  # definitions that amplify input rounding (see the docstring)
RTOL64 = {f: 1e-8 if f in AMPLIFYING else 1e-10 for f in FUNCTIONS}
RTOL32 = {f: {16: 1e-2, 19: 1e-2, 23: 3e-3, 24: 1e-3}.get(f, 2e-4) for f in FUNCTIONS}
ULPS = 4.0
NEAR_OPTIMUM = 5  # x_opt and 4 points within 1e-3 of it come first in every population

# (I, N, D) populations, (function_id, BBOBData with leading I) -> (I, N)
evaluate_instances = jax.jit(jax.vmap(bbob_switch_fitness, in_axes=(0, (None, 0))))


def stacked(function_id: int, dimension: int, dtype) -> BBOBData:
    datas = [bbob_data(function_id, dimension, i) for i in INSTANCES]
    return BBOBData(*(jnp.asarray(np.stack(a), dtype) for a in zip(*datas)))


def sample_points(function_id: int, dimension: int) -> np.ndarray:
    """``(I, N, D)``: x_opt first, then near x_opt, inside and outside the box."""
    rng = np.random.default_rng(1000 * function_id + dimension)
    out = []
    for instance in INSTANCES:
        x_opt = bbob_problem(function_id, dimension, instance).x_opt
        out.append(np.concatenate([
            x_opt[None],
            x_opt[None] + 1e-3 * rng.standard_normal((4, dimension)),
            rng.uniform(-5.0, 5.0, (40, dimension)),
            rng.uniform(-8.0, 8.0, (10, dimension)),
        ]))
    return np.stack(out)


def excess_error(got, ref, f_opt, rtol, eps):
    """Largest ``|got - ref| / (rtol |ref - f_opt| + ULPS eps (|ref| + |f_opt|))``; <= 1 passes."""
    scale = rtol * np.abs(ref - f_opt) + ULPS * eps * (np.abs(ref) + abs(f_opt))
    return float(np.max(np.abs(got - ref) / scale))


def compare(dimension: int, dtype, rtols, skip: int = 0) -> dict:
    """``{function_id: (worst excess, worst |got - ref| / |ref - f_opt| off the optimum)}``
    over the points after the first ``skip``."""
    eps = float(np.finfo(dtype).eps)
    report = {}
    for f in FUNCTIONS:
        x = sample_points(f, dimension)[:, skip:].astype(dtype)
        got = np.asarray(evaluate_instances(jnp.asarray(x), (f, stacked(f, dimension, dtype))),
                         np.float64)
        worst, worst_rel = 0.0, 0.0
        for k, instance in enumerate(INSTANCES):
            problem = cocoex.BareProblem("bbob", f, dimension, instance)
            ref = problem(x[k].astype(np.float64))
            f_opt = bbob_problem(f, dimension, instance).f_opt
            worst = max(worst, excess_error(got[k], ref, f_opt, rtols[f], eps))
            off = np.abs(ref - f_opt) > 0
            worst_rel = max(worst_rel, float(np.max(
                np.abs(got[k] - ref)[off] / np.abs(ref - f_opt)[off], initial=0.0)))
        report[f] = (worst, worst_rel)
    return report


@pytest.mark.parametrize("dimension", DIMS)
def test_values_match_cocoex_float64(dimension):
    with x64():
        report = compare(dimension, np.float64, RTOL64)
    bad = {f: r for f, r in report.items() if not r[0] <= 1.0}
    assert not bad, f"D={dimension}: float64 values off COCO's (excess, rel) {bad}"
    print(f"\nD={dimension} float64 max |f - f_coco| / |f_coco - f_opt|: "
          f"{max(r[1] for r in report.values()):.2e}")


@pytest.mark.parametrize("dimension", (20,))
def test_values_match_cocoex_float32(dimension):
    report = compare(dimension, np.float32, RTOL32, skip=NEAR_OPTIMUM)
    bad = {f: r for f, r in report.items() if not r[0] <= 1.0}
    assert not bad, f"D={dimension}: float32 values off COCO's (excess, rel) {bad}"
    print(f"\nD={dimension} float32 max |f - f_coco| / |f_coco - f_opt|: "
          f"{max(r[1] for r in report.values()):.2e}")


@pytest.mark.parametrize("dimension", (2, 10))
def test_optimum_and_f_opt_are_coco_s(dimension):
    """x_opt is COCO's best_parameter, f_opt its best_value and fitness(x_opt) = f_opt (f5: the
    corner); instances differ."""
    with x64():
        for f in FUNCTIONS:
            x = sample_points(f, dimension)
            values = np.asarray(evaluate_instances(jnp.asarray(x),
                                                   (f, stacked(f, dimension, jnp.float64))))
            for k, instance in enumerate(INSTANCES):
                problem = bbob_problem(f, dimension, instance)
                coco = cocoex.BareProblem("bbob", f, dimension, instance)
                np.testing.assert_allclose(problem.x_opt, coco.best_parameter(), rtol=0,
                                           atol=1e-12, err_msg=f"f{f} i{instance}")
                assert problem.f_opt == coco.best_value(), (f, instance)
                assert -1000.0 <= problem.f_opt <= 1000.0
                assert values[k, 0] == pytest.approx(problem.f_opt, rel=0, abs=1e-12), (f, k)
                assert np.all(values[k, 1:] >= problem.f_opt - 1e-12), (f, instance)
            if f == 5:
                assert np.all(np.abs(x[:, 0]) == 5.0)
            assert not np.all(values[1:, 5:] == values[:1, 5:]), f"f{f}: instances alike"


def test_shared_seeds_of_f4_and_f18():
    """COCO's seed exceptions: f4 uses f3's seed (|x_opt| alike), f18 f17's (same x_opt)."""
    for instance in (1, 3):
        x3, x4 = (bbob_problem(f, 5, instance).x_opt for f in (3, 4))
        np.testing.assert_array_equal(np.abs(x3), np.abs(x4))
        np.testing.assert_array_equal(bbob_problem(17, 5, instance).x_opt,
                                      bbob_problem(18, 5, instance).x_opt)
        assert bbob_problem(3, 5, instance).f_opt == bbob_problem(4, 5, instance).f_opt


def test_bbob_api_shapes_dtypes_and_jit():
    fitness, f_opt = bbob(1, 5, 3)
    assert isinstance(f_opt, float)
    x = np.random.default_rng(0).uniform(-5, 5, (7, 5))
    batch = fitness(x)
    assert batch.shape == (7,) and batch.dtype == jnp.float32
    assert fitness(x[0]).shape == ()
    np.testing.assert_allclose(jax.jit(fitness)(x), batch, rtol=1e-6)
    np.testing.assert_allclose(batch, cocoex.BareProblem("bbob", 1, 5, 3)(x), rtol=1e-6)
    with x64():
        fitness64, _ = bbob(24, 5, 3)
        y = jax.jit(fitness64)(jnp.asarray(x))
        assert y.dtype == jnp.float64
        np.testing.assert_allclose(y, cocoex.BareProblem("bbob", 24, 5, 3)(x), rtol=1e-12)
    problem = bbob_problem(21, 5, 3)
    assert problem.name == NAMES[21] and problem.group == "weakly-structured"
    assert problem.x_opt.shape == (5,) and problem.data.peaks.shape == (101, 5)
    with pytest.raises(ValueError, match="shape"):
        fitness(np.zeros((7, 4)))
    with pytest.raises(ValueError, match="shape"):
        fitness(np.zeros((2, 7, 5)))


@pytest.mark.parametrize("args, error, match", [
    ((0, 5, 1), ValueError, "function_id"),
    ((25, 5, 1), ValueError, "function_id"),
    ((1, 1, 1), ValueError, "dimension"),
    ((1, 0, 1), ValueError, "dimension"),
    ((1, 5, 0), ValueError, "instance"),
    ((1.0, 5, 1), TypeError, "function_id"),
    ((1, True, 1), TypeError, "dimension"),
])
def test_bad_arguments(args, error, match):
    with pytest.raises(error, match=match):
        bbob(*args)
    with pytest.raises(error, match=match):
        bbob_data(*args)


def test_groups_and_data_shapes():
    assert sorted(f for fs in GROUPS.values() for f in fs) == list(FUNCTIONS)
    assert set(FUNCTION_GROUPS) == set(FUNCTIONS) == set(NAMES)
    assert set(GROUP_TITLES) == set(GROUPS)
    assert [FUNCTION_GROUPS[f] for f in (1, 6, 10, 15, 20)] == list(GROUPS)
    shapes = {tuple(a.shape for a in bbob_data(f, 3)) for f in FUNCTIONS}
    assert len(shapes) == 1, "every function's data must stack for lax.switch"


# ------------------------------------------------------------------------------------------
# Import paths: ieho_jax.problems, and the deprecated aliases in ieho_jax.optimizers

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ALIASES = ("ieho_jax.optimizers.bbob", "ieho_jax.optimizers.problems")
OLD_BBOB_NAMES = ("BBOBData", "BBOBProblem", "FUNCTION_GROUPS", "GROUPS", "GROUP_TITLES",
                  "LOWER", "MAX_PEAKS", "NAMES", "NUM_FUNCTIONS", "UPPER", "bbob", "bbob_data",
                  "bbob_problem", "bbob_switch_fitness", "make_switch_fitness")
OLD_PROBLEMS_NAMES = ("DEFAULT_BOUNDS", "PROBLEMS", "ackley", "bbob", "box", "rastrigin",
                      "rosenbrock", "shifted", "shifted_optimum", "sphere", "switch_fitness")


@pytest.fixture
def unimported_aliases(monkeypatch):
    """Forget the alias modules for this test, so that importing them runs their body."""
    import ieho_jax.optimizers

    for name in ALIASES:
        monkeypatch.delitem(sys.modules, name, raising=False)
        monkeypatch.delattr(ieho_jax.optimizers, name.rpartition(".")[2], raising=False)


def test_problems_package_reexports_the_bbob_entry_points():
    import ieho_jax.problems as problems

    module = importlib.import_module("ieho_jax.problems.bbob")  # (the attribute is the function)
    assert problems.bbob is module.bbob and callable(problems.bbob)
    for name in set(problems.__all__) & set(module.__all__):
        assert getattr(problems, name) is getattr(module, name), name
    assert {"bbob", "bbob_problem", "bbob_data", "bbob_switch_fitness",
            "make_switch_fitness"} <= set(problems.__all__)
    assert {"PROBLEMS", "box", "shifted", "shifted_optimum", "switch_fitness"} <= set(
        problems.__all__)
    fitness, f_opt = problems.bbob(1, 2, 1)
    assert float(fitness(problems.bbob_problem(1, 2, 1).x_opt)) == pytest.approx(f_opt)


def test_old_import_paths_are_deprecated_aliases_of_the_same_objects(unimported_aliases):
    import ieho_jax.problems as problems

    module = importlib.import_module("ieho_jax.problems.bbob")
    with pytest.warns(DeprecationWarning, match=r"ieho_jax\.optimizers\.problems .*deprecated"
                      r".*ieho_jax\.problems") as caught:
        from ieho_jax.optimizers.problems import (
            PROBLEMS,
            bbob,
            box,
            shifted,
            shifted_optimum,
            switch_fitness,
        )
    (ours,) = [w for w in caught if "optimizers.problems" in str(w.message)]
    assert ours.filename == __file__  # the warning points at the importing line
    assert (PROBLEMS, bbob, box, shifted, shifted_optimum, switch_fitness) == tuple(
        getattr(problems, n) for n in ("PROBLEMS", "bbob", "box", "shifted", "shifted_optimum",
                                       "switch_fitness"))
    assert bbob is module.bbob
    with pytest.warns(DeprecationWarning, match=r"ieho_jax\.optimizers\.bbob .*deprecated"
                      r".*ieho_jax\.problems\.bbob"):
        from ieho_jax.optimizers import bbob as old_bbob
    old_problems = sys.modules["ieho_jax.optimizers.problems"]
    for name in OLD_PROBLEMS_NAMES:
        assert getattr(old_problems, name) is getattr(problems, name), name
    for name in OLD_BBOB_NAMES + ("FUNCTIONS", "f1_sphere", "t_osz", "f_pen"):
        assert getattr(old_bbob, name) is getattr(module, name), name
    with pytest.raises(AttributeError):
        old_bbob.no_such_name
    for alias in (old_bbob, old_problems):  # not documented twice: no __all__ of their own
        assert "__all__" not in vars(alias) and not hasattr(alias, "__all__")
        assert "deprecated alias" in alias.__doc__.lower() and "one release" in alias.__doc__


def test_nothing_in_the_package_imports_the_aliases():
    """Every other module of ieho_jax imported in a fresh interpreter: no alias among them."""
    code = ("import importlib, pkgutil, sys, ieho_jax\n"
            f"aliases = {ALIASES!r}\n"
            "for info in pkgutil.walk_packages(ieho_jax.__path__, 'ieho_jax.'):\n"
            "    if info.name not in aliases and not info.name.endswith('__main__'):\n"
            "        importlib.import_module(info.name)\n"
            "assert 'ieho_jax.problems.bbob' in sys.modules\n"
            "print(sorted(set(aliases) & set(sys.modules)))\n")
    env = dict(os.environ, JAX_PLATFORMS="cpu",
               PYTHONPATH=os.pathsep.join(filter(None, [ROOT, os.environ.get("PYTHONPATH")])))
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                          cwd=ROOT, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.strip().splitlines()[-1] == "[]"
