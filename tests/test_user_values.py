"""User-defined values (controllers, scenarios, objectives) are checked once, when built or
first used, with a one-line error naming the value and what it returned; the registration
rough edges of issue 27 (reserved gain names, NaN defaults, generators, dicts, tuples, ...).

Every check here runs before anything compiles (``jax.eval_shape`` or a trace); the few
rollouts use T = 0.1 .. 1 s.
"""

import math
import warnings
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import ieho_jax
from ieho_jax.physics import STSM, Controller, Gain, Scenario, STSMParams, STSMState, zeros_init
from ieho_jax.physics.controllers import CONTROLLERS, RESERVED_GAIN_NAMES, check_controller
from ieho_jax.physics.scenarios import check_scenario
from ieho_jax.sim.objectives import Objective, check_objective
from ieho_jax.sim.task import make_task
from ieho_jax.util.errors import ParameterError

STSM_GAINS = STSM.gains
K2 = (23.740, 16.843, 4.889e-4)


def _one_line(exc: BaseException) -> str:
    msg = str(exc)
    assert msg and "\n" not in msg, msg
    return msg


def skip_first_law(gains, inp, state, ctx):
    """STSM's law on gains 2..4: the first gain is never read."""
    return STSM.law(gains[1:], inp, state, ctx)


def controller(first: Gain, name="test_uv", **kw) -> Controller:
    return Controller(name, (first,) + STSM_GAINS, zeros_init(STSMState), skip_first_law,
                      STSMParams(), **kw)


# ---------------------------------------------------------------- 1. reserved gain names


@pytest.mark.parametrize("reserved", RESERVED_GAIN_NAMES)
def test_gain_named_like_a_kinematic_constant_is_refused(reserved):
    """The issue's example: a law that never reads its first gain, that gain named ``a``
    (tuned, it also set the kinematic law's a: fitness 0.619865 vs 0.652912)."""
    ctl = controller(Gain(reserved, 0.1, 3.0))
    with pytest.raises(ValueError, match=f"gain name '{reserved}' is reserved") as info:
        ieho_jax.evaluate([[0.15, *K2], [3.0, *K2]], controller=ctl, T=1.0)
    assert "a, k_x, k_y, l_x, l_y" in _one_line(info.value)
    with pytest.raises(ValueError, match="reserved"):
        ieho_jax.register_controller(ctl)
    assert ctl.name not in CONTROLLERS


def test_a_gain_not_read_by_the_law_leaves_the_fitness_unchanged():
    """With a free name the unread gain changes nothing (what a gain named ``a`` broke)."""
    f = ieho_jax.evaluate([[0.15, *K2], [3.0, *K2]], controller=controller(Gain("g0", 0.1, 3.0)),
                          T=1.0).fitness
    assert float(f[0]) == float(f[1])


# ---------------------------------------------------------------- 11. scenarios


def test_reference_returning_numbers_is_broadcast():
    """``return 2.0, 2.0, 0.0, 0.0`` is the built-in fixed point (2, 2) written naturally."""
    sc = Scenario("test_plain_floats", lambda t: (2.0, 2, np.float64(0.0), 0.0), (0.0, 0.0, 0.0))
    held = check_scenario(sc)
    assert held == check_scenario(sc) and hash(held) == hash(check_scenario(sc))
    assert check_scenario(held) == held  # idempotent
    got = ieho_jax.evaluate(list(K2), scenario=sc, T=1.0).fitness
    ref = ieho_jax.evaluate(list(K2), scenario="fixed_point", T=1.0).fitness
    np.testing.assert_allclose(np.asarray(got), np.asarray(ref), rtol=1e-6)
    parts = held.reference(jnp.arange(3.0))
    assert all(p.shape == (3,) and p.dtype == jnp.float32 for p in parts)


@pytest.mark.parametrize("reference, match", [
    (lambda t: (t * 1j, t, t, t), "real floating values, got x_d of shape \\(3,\\) complex64"),
    (lambda t: (t, t.astype(jnp.int32), t, t), "got y_d of shape \\(3,\\) int32"),
    (lambda t: (t, t, t, jnp.zeros(2)), "shaped like t \\(3,\\) \\(or numbers\\), got y_d_dot"),
    (lambda t: (t, t, t), "must return \\(x_d, y_d, x_d_dot, y_d_dot\\), got tuple of 3"),
    (lambda t: (t[:, None], t, t, t), "got x_d of shape \\(3, 1\\) float32"),
    (lambda t: (t, t, t, t[0] + 0 * t), "fails on a scalar time"),
    (lambda t: (t, t, t, "0"), "fails on a vector of times: TypeError"),
])
def test_reference_of_wrong_shape_or_dtype_is_refused(reference, match):
    with pytest.raises((TypeError, ValueError), match=match) as info:
        ieho_jax.evaluate(list(K2), scenario=Scenario("test_bad_ref", reference, (0, 0, 0)),
                          T=1.0)
    assert "scenario 'test_bad_ref': reference(t)" in _one_line(info.value)


# ---------------------------------------------------------------- 11. laws and inits


class S1(NamedTuple):
    z: jnp.ndarray


def _law(u1=None, u2=None, state=None):
    def law(gains, inp, s, ctx):
        base = gains[0] * inp.e_v
        return (base if u1 is None else u1(base), base if u2 is None else u2(base, ctx),
                s if state is None else state(s))
    return law


@pytest.mark.parametrize("init, law, match", [
    (zeros_init(S1), _law(u1=lambda b: b * (1 + 1j)), "U1 as floating arrays .* complex64"),
    (zeros_init(S1), _law(u2=lambda b, c: jnp.round(b).astype(jnp.int32)),
     "U2 as floating arrays .* int32"),
    (zeros_init(S1), _law(u1=lambda b: b.sum()), "U1 .* got shape \\(\\) float32"),
    (lambda shape, dtype: S1(jnp.zeros(shape, jnp.int32)), _law(),
     "init\\(shape, dtype\\) must build floating arrays .* int32"),
    (lambda shape, dtype: S1(jnp.zeros((3,), dtype)), _law(), "got shape \\(3,\\) float32"),
    (zeros_init(S1), _law(state=lambda s: S1(s.z * 1j)), "next_state .* floating dtypes"),
    (zeros_init(S1), _law(u2=lambda b, c: b * c.params.missing if c.smooth else b),
     "with ctx.smooth=True"),
    (lambda shape, dtype: 1 / 0, _law(), "init\\(shape, dtype\\) fails .* ZeroDivisionError"),
])
def test_law_or_init_of_wrong_shape_or_dtype_is_refused(init, law, match):
    ctl = Controller("test_bad_law", (Gain("g", 0.0, 1.0),), init, law)
    with pytest.raises((TypeError, ValueError), match=match) as info:
        ieho_jax.evaluate([0.5], controller=ctl, T=1.0)
    assert "controller 'test_bad_law'" in _one_line(info.value)


def test_a_law_without_smooth_form_declares_smooth_false():
    law = _law(u2=lambda b, c: b * c.params.missing if c.smooth else b)
    ctl = Controller("test_not_smooth", (Gain("g", 0.0, 1.0),), zeros_init(S1), law,
                     smooth=False)
    assert check_controller(ctl) is ctl


# ---------------------------------------------------------------- 11. fitness


def _fitness(transform):
    def fitness(key, values, params, model, num_steps):
        return transform(jnp.sum(values * values, axis=1))
    return fitness


@pytest.mark.parametrize("transform, exc, match", [
    (lambda f: f * (1 + 1j), TypeError, "real floating costs, .* got complex64 values"),
    (lambda f: f[:, None], ValueError, "costs shaped \\(4,\\), .* got shape \\(4, 1\\)"),
    (lambda f: f.sum(), ValueError, "got shape \\(\\)"),
    (lambda f: f > 1, TypeError, "got bool values"),
    (lambda f: float(0.0), TypeError, "got float"),
])
def test_fitness_of_wrong_shape_or_dtype_is_refused_when_bound(transform, exc, match):
    task = make_task(objective=Objective("test_bad_fit", "", {}, _fitness(transform)), T=1.0)
    fitness = task.objective.bind(task.model)
    values = jnp.ones((4, 3))
    with pytest.raises(exc, match=match) as info:
        jax.jit(fitness, static_argnums=3)(jax.random.key(0), values, task.params(),
                                           task.num_steps())
    assert "objective 'test_bad_fit': fitness" in _one_line(info.value)


def test_fitness_of_the_right_shape_passes_through_bind():
    task = make_task(objective=Objective("test_fit", "", {}, _fitness(lambda f: f)), T=1.0)
    got = task.objective.bind(task.model)(None, jnp.ones((4, 3)), task.params(), 1)
    np.testing.assert_allclose(np.asarray(got), 3.0)


# ---------------------------------------------------------------- registration rough edges


def _c(**changes) -> Controller:
    return controller(Gain("g0", 0.0, 1.0))._replace(**changes)


@pytest.mark.parametrize("value, exc, match", [
    (_c(gains=(Gain("g0", 0.0, 1.0, default=math.nan),) + STSM_GAINS), ValueError,
     "gain g0 needs a finite default .* got nan"),
    (_c(gains=(Gain("g0", 0.0, 1.0, default=math.inf),) + STSM_GAINS), ValueError,
     "finite default"),
    (_c(gains=(Gain("g0", 0.0, math.nan),) + STSM_GAINS), ValueError, "finite bounds"),
    (_c(gains=(Gain("g0", "0", "1"),) + STSM_GAINS), TypeError, "real numbers for its bounds"),
    (_c(gains=(Gain("g0", 0, 1, default="0.5"),) + STSM_GAINS), TypeError, "default '0.5'"),
    (_c(gains=(Gain("g0", True, 2),) + STSM_GAINS), TypeError, "real numbers"),
    (_c(gains=(g for g in (Gain("g0", 0.0, 1.0),) + STSM_GAINS)), TypeError,
     "gains must be a tuple of Gain values, got generator"),
    (_c(gains={"g0": (0.0, 1.0)}), TypeError, "gains must be a tuple .* got dict"),
    (_c(gains=(("g0", 0.0, 1.0),) + STSM_GAINS), TypeError,
     "gains must be Gain values .* got \\('g0', 0.0, 1.0\\)"),
    (_c(gains=(Gain("", 0.0, 1.0),) + STSM_GAINS), ValueError, "must be an identifier"),
    (_c(gains=(Gain(3, 0.0, 1.0),) + STSM_GAINS), ValueError, "must be an identifier .* got 3"),
    (_c(gains=(Gain("k,x", 0.0, 1.0),) + STSM_GAINS), ValueError, "identifier .* got 'k,x'"),
    (_c(gains=(Gain("k x", 0.0, 1.0),) + STSM_GAINS), ValueError, "identifier .* got 'k x'"),
    (_c(default_params={"k2_sign": 1.0}), TypeError,
     "default_params must be a NamedTuple .* got dict"),
    (_c(default_params=(1.0,)), TypeError, "default_params must be a NamedTuple"),
    (_c(default_params=STSMParams(k2_sign=math.nan)), ValueError, "constant k2_sign .* nan"),
    (_c(default_params=STSMParams(k2_sign=5.0)), ValueError, "k2_sign must be \\+1 .* got 5.0"),
    (_c(smooth="no"), TypeError, "smooth must be True or False, got 'no'"),
    (_c(description=None), TypeError, "description must be a string"),
])
def test_registration_rough_edges_are_one_line_errors(value, exc, match):
    with pytest.raises(exc, match=match) as info:
        ieho_jax.register_controller(value)
    assert "controller 'test_uv'" in _one_line(info.value)
    assert "test_uv" not in CONTROLLERS


def test_objective_defaults_none_means_none_and_settings_must_be_json():
    fit = _fitness(lambda f: f)
    assert check_objective(Objective("test_o", "", None, fit)).defaults == {}
    assert make_task(objective=Objective("test_o", "", None, fit)).tau_max is None
    for bad in ({"x": object()}, {"x": math.nan}, {1: 2}, ["x"]):
        with pytest.raises(TypeError, match="settings must be None or a dict of JSON") as info:
            check_objective(Objective("test_o", "", {}, fit, settings=bad))
        _one_line(info.value)
    with pytest.raises(TypeError, match="defaults must be a dict .* got 3"):
        check_objective(Objective("test_o", "", 3, fit))


@pytest.mark.parametrize("tuned", [{"k1", "lam"}, frozenset({"k1"}), {"k1": (0.1, 2.0)}])
def test_tuned_as_a_set_or_dict_is_refused(tuned):
    with pytest.raises(TypeError, match="sequence of names in tuning order") as info:
        make_task(tuned=tuned)
    assert info.value.parameter == "tuned"
    _one_line(info.value)


@pytest.mark.parametrize("sign", [5, 0.0, -2.0, math.nan])
def test_k2_sign_must_be_plus_or_minus_one(sign):
    with pytest.raises(ParameterError, match="k2_sign must be") as info:
        make_task(controller_params={"k2_sign": sign})
    assert info.value.parameter == "controller_params"
    assert make_task(controller_params={"k2_sign": -1}).controller_params.k2_sign == -1.0


def test_gains_for_a_tuned_gain_warn_but_recorded_gains_read_back_silently():
    """Ignored but recorded (a test of 0.2 configs relies on it): a warning, not an error."""
    with pytest.warns(UserWarning, match="tuned gain\\(s\\) k1 are ignored"):
        assert make_task(gains={"k1": 3.0}).gains[0] == 3.0
    base = make_task(tuned=("k1",), gains={"lam": 3.0})
    with pytest.warns(UserWarning, match="tuned gain\\(s\\) k1 are ignored"):
        base.replace(gains={"k1": 2.0})
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        wider = base.replace(tuned=("k1", "lam"))  # lam's fixed value is the base task's, kept
        assert wider.gains[1] == 3.0
        assert make_task(wider.to_config()) == wider  # configs hold every gain, tuned or not
        assert make_task(wider, literal_k2_sign=True).controller_params.k2_sign == -1.0


def test_cvar_alpha_with_risk_mean_or_worst_warns():
    with pytest.warns(UserWarning, match="cvar_alpha=0.05 has no effect with risk='worst'"):
        make_task(objective="robust", risk="worst", cvar_alpha=0.05)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        make_task(objective="robust", risk="cvar", cvar_alpha=0.05)
        task = make_task(objective="robust", risk="mean")
        make_task(task.to_config())


# ---------------------------------------------------------------- property: registration

names = st.one_of(st.text(max_size=6), st.sampled_from(["", " ", "a,b", "../x", "k_x", "a"]),
                  st.integers(), st.none())
bound = st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=32),
                  st.integers(-3, 3), st.sampled_from(["1", None, True]))
shapes = st.sampled_from(["population", "scalar", "column", "wrong"])


def _shaped(kind, x):
    return {"population": x, "scalar": x.sum(), "column": x[:, None], "wrong": x[:1]}[kind]


@settings(max_examples=60, derandomize=True, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(name=names, gain_names=st.lists(names, min_size=0, max_size=3),
       lower=bound, upper=bound, default=st.one_of(st.none(), bound),
       u_shape=shapes, state_shape=shapes, params=st.sampled_from([(), STSMParams(), {}, (1,)]),
       container=st.sampled_from([tuple, list, iter]), plain=st.booleans(),
       smooth=st.sampled_from([True, False, "no", 1]))
def test_random_registrations_register_and_evaluate_or_fail_cleanly(
        name, gain_names, lower, upper, default, u_shape, state_shape, params, container, plain,
        smooth):
    """Each random controller either registers and evaluates to finite metrics, or is refused
    with a one-line ParameterError / TypeError / ValueError (never an internal error)."""
    def init(shape, dtype):
        return S1(_shaped(state_shape, jnp.zeros(shape, dtype)))

    def law(gains, inp, state, ctx):
        u = sum(g * inp.e_v for g in gains) if gains else inp.e_v
        return _shaped(u_shape, u), u, state

    gains = container([(n, lower, upper) if plain else Gain(n, lower, upper, default=default)
                       for n in gain_names])
    ctl = Controller(name, gains, init, law, params, smooth=smooth)
    before = set(CONTROLLERS)
    try:
        held = ieho_jax.register_controller(ctl)
    except (ParameterError, TypeError, ValueError) as exc:
        _one_line(exc)
        return
    finally:
        for added in set(CONTROLLERS) - before:
            CONTROLLERS.pop(added)
    values = [g.value for g in held.gains]
    try:
        m = ieho_jax.evaluate(values, controller=held, T=0.1, dt=1e-2)
    except (ParameterError, TypeError, ValueError) as exc:  # e.g. a default outside its box
        _one_line(exc)
        return
    assert math.isfinite(float(m.fitness))
