"""Property tests (hypothesis) over the public API's inputs: every input either gives finite
metrics (``None`` only where a metric is unavailable) or raises ValueError/TypeError with a
one-line message — never another exception, never NaN/Infinity in ``to_dict()`` / JSON.

Kept fast and reproducible: derandomized (the same examples on every run and in CI), bounded
``max_examples``, tiny horizons (T <= 0.5 s at dt 5e-3 .. 1e-2, so few programs compile).
Inputs tried per run: evaluate 60, task options 120, bounds 80, minimize 60, hand-edited
task configs 60, unknown keys in task configs 30, hand-edited tune configs 60 (470 in all).
"""

import functools
import json
import math
import warnings
from unittest import mock

import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import ieho_jax
from ieho_jax.sim.task import make_task
from ieho_jax.tuning import engine as tuning_engine
from ieho_jax.tuning.tune import tune_config


def fast(max_examples: int):
    return settings(max_examples=max_examples, derandomize=True, deadline=None, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

# numbers as users write them: ordinary, huge, tiny, negative, non-finite, wrong types
weird_floats = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=64),
    st.sampled_from([0.0, -0.0, 1e-300, 1e39, -1e39, 3.5e38, 1e300]),
)
numbers = st.one_of(
    weird_floats,
    st.integers(min_value=-2**70, max_value=2**70),
    st.booleans(),
    st.complex_numbers(allow_nan=False, allow_infinity=False, max_magnitude=10),
    st.sampled_from([None, "1", np.float32(0.5), np.array(0.25), jnp.array(2.0),
                     np.array([1.0, 2.0])]),
)
good_gain = st.floats(min_value=0.0, max_value=40.0, allow_nan=False)
gain_vectors = st.one_of(
    st.lists(good_gain, min_size=3, max_size=3),
    st.lists(numbers, min_size=0, max_size=4),
    st.lists(st.lists(good_gain, min_size=3, max_size=3), min_size=1, max_size=2),
)
# valid (T, dt) pairs that compile a handful of programs, and arbitrary ones (refused or not)
horizons = st.one_of(
    st.sampled_from([(0.1, 1e-2), (0.2, 1e-2), (0.5, 1e-2), (0.2, 5e-3)]),
    st.tuples(numbers, numbers),
)


def _is_clean_error(exc: BaseException) -> bool:
    msg = str(exc)
    return isinstance(exc, (ValueError, TypeError)) and msg != "" and "\n" not in msg


def _assert_clean_result(d: dict) -> None:
    text = json.dumps(d, allow_nan=False)  # raises on NaN / Infinity
    assert "NaN" not in text and "Infinity" not in text
    for name, value in d.items():
        for v in value if isinstance(value, list) else [value]:
            if name == "peak_error" and v is None:
                continue  # unavailable (T < 15 s)
            assert isinstance(v, (bool, float, int)) and math.isfinite(float(v)), (name, v)


@fast(60)
@given(values=gain_vectors, horizon=horizons,
       penalty=st.one_of(st.none(), numbers), tau_max=st.one_of(st.none(), numbers),
       key=st.one_of(st.none(), st.integers(min_value=-2**40, max_value=2**40)),
       noise=st.one_of(st.none(), st.tuples(weird_floats, weird_floats)))
def test_evaluate_gives_finite_metrics_or_a_clean_error(values, horizon, penalty, tau_max,
                                                        key, noise):
    T, dt = horizon
    options = {k: v for k, v in dict(penalty=penalty, tau_max=tau_max, noise=noise).items()
               if v is not None}
    try:
        m = ieho_jax.evaluate(values, T=T, dt=dt, key=key, **options)
    except Exception as exc:  # noqa: BLE001 - the property is about which exceptions
        assert _is_clean_error(exc), repr(exc)
        return
    _assert_clean_result(m.to_dict())


option_values = st.one_of(numbers, st.dictionaries(st.sampled_from(["m_c", "b", "x", "a"]),
                                                   numbers, max_size=2),
                          st.sampled_from(["paper", "robust", "nope", "stsm", "pid", ""]))
OPTION_NAMES = ("T", "dt", "eval_dt", "penalty", "tau_max", "rho", "smooth_eps", "noise",
                "start", "robot", "kinematic", "disturbance", "mismatch", "objective",
                "controller", "scenario", "ensemble", "risk", "cvar_alpha", "heldout")


@fast(120)
@given(options=st.dictionaries(st.sampled_from(OPTION_NAMES), option_values, max_size=3))
def test_task_options_build_a_valid_task_or_a_clean_error(options):
    """make_task is the one validator (nothing compiles): any options, any values."""
    try:
        task = make_task(**options)
        params = task.params()  # the cast to float32 is checked here
    except Exception as exc:  # noqa: BLE001
        assert _is_clean_error(exc), repr(exc)
        return
    for leaf in (params.dt, params.penalty, params.rho, params.smooth_eps):
        assert np.isfinite(np.asarray(leaf))
    json.dumps(task.to_config(), allow_nan=False)


@fast(80)
@given(bounds=st.one_of(
    st.tuples(st.lists(numbers, max_size=4), st.lists(numbers, max_size=4)),
    st.dictionaries(st.sampled_from(["k1", "lam", "k2", "Kp", "x"]),
                    st.tuples(weird_floats, weird_floats), max_size=3),
    numbers,
))
def test_bounds_are_valid_or_a_clean_error(bounds):
    try:
        task = make_task(bounds=bounds)
    except Exception as exc:  # noqa: BLE001
        assert _is_clean_error(exc), repr(exc)
        return
    lower, upper = task.bounds
    assert np.all(np.isfinite(lower)) and np.all(np.isfinite(upper)) and np.all(lower < upper)


def _sphere(x):
    return jnp.sum(x * x, axis=1)


HYPER = {"ieho": ("gamma", "beta", "r0"), "eho": ("alpha", "beta"),
         "pso": ("w", "c1", "c2", "vmax_fraction"), "de": ("F", "CR"),
         "cmaes": ("sigma0", "bound_penalty"), "gwo": ("w",), "random": ("gamma",)}


@fast(60)
@given(data=st.data())
def test_minimize_seeds_and_hyperparameters(data):
    algorithm = data.draw(st.sampled_from(sorted(HYPER)))
    names = HYPER[algorithm]
    hp = data.draw(st.dictionaries(st.sampled_from(names),
                                   st.one_of(numbers, st.floats(0.0, 1.0)), max_size=2))
    seed = data.draw(st.one_of(st.integers(min_value=-2**70, max_value=2**70), numbers,
                               st.lists(st.integers(min_value=-3, max_value=2**33),
                                        max_size=2)))
    try:
        result = ieho_jax.minimize(_sphere, (-np.ones(2), np.ones(2)), algorithm,
                                   population_size=8, num_generations=2, seed=seed, **hp)
    except Exception as exc:  # noqa: BLE001
        assert _is_clean_error(exc), repr(exc)
        return
    assert np.all(np.isfinite(np.asarray(result.best_fitness)))


# ---------------------------------------------------------------------------------------------
# Configs edited by hand (issue 27): random key deletions, type changes and unknown keys in a
# task config or a tune config either read back to an equal task / run, or fail with a
# one-line ValueError / TypeError (ParameterError, ParameterTypeError) — never an internal
# error (KeyError, AttributeError, ...), never an unknown key silently ignored.

TASK_CONFIG = make_task(T=0.1, dt=1e-2, eval_dt=1e-2).to_config()
# JSON values as a hand edit leaves them
json_values = st.sampled_from([None, "1", "", 1, -1, 0, 2.5, 1e39, True, False, [], {},
                               [1, 2], [0.01, 0.02, 0.3], {"bogus": 1.0}, "stsm", "paper"])
SECTIONS = [k for k, v in TASK_CONFIG.items() if isinstance(v, dict)]


def _edit(config: dict, edits) -> tuple[dict, set, set]:
    """(edited deep copy, keys deleted or set to null, keys whose value was replaced)."""
    config = json.loads(json.dumps(config))
    deleted, changed = set(), set()
    for op, key, value in edits:
        if op == "delete" and key in config:
            del config[key]
            deleted.add(key)
            changed.discard(key)
        elif op == "retype" and key in config:
            config[key] = value
            changed.add(key)
            deleted.discard(key)
            if value is None:  # null: "not given", as None everywhere in the API
                deleted.add(key)
    return config, deleted, changed


def _same(given, read) -> bool:
    """Whether a value read back is the one given (numbers by value: 1 == 1.0; a dict given
    may omit entries that the read-back fills in, never differ on one it holds)."""
    if isinstance(given, dict) and isinstance(read, dict):
        return all(k in read and _same(v, read[k]) for k, v in given.items())
    if isinstance(given, (list, tuple)) and isinstance(read, (list, tuple)):
        return len(given) == len(read) and all(_same(a, b) for a, b in zip(given, read))
    if isinstance(given, bool) or isinstance(read, bool):
        return given is read
    return given == read


def _check_read_back(config: dict, deleted: set, read: dict) -> None:
    """An accepted config reads back to itself: every key it holds, as given (a deleted key
    takes its default), and the read-back is a fixed point."""
    for key, value in config.items():
        if key not in deleted:
            assert key in read and _same(value, read[key]), (key, value, read.get(key))
    json.dumps(read, allow_nan=False)


task_edits = st.lists(st.tuples(st.sampled_from(["delete", "retype"]),
                                st.sampled_from(sorted(TASK_CONFIG)), json_values),
                      min_size=1, max_size=2)


@fast(60)
@given(edits=task_edits)
def test_hand_edited_task_config_reads_back_or_fails_cleanly(edits):
    config, deleted, _ = _edit(TASK_CONFIG, edits)
    try:
        task = ieho_jax.from_config(config)
    except Exception as exc:  # noqa: BLE001 - the property is about which exceptions
        assert _is_clean_error(exc), repr(exc)
        return
    read = task.to_config()
    if "format" in config:
        _check_read_back(config, deleted, read)
    assert ieho_jax.from_config(read).to_config() == read  # a fixed point


@fast(30)
@given(where=st.sampled_from([None, *SECTIONS]),
       name=st.sampled_from(["bogus", "literal_k2_sign", "K", "m_C", ""]),
       value=json_values)
def test_unknown_key_in_a_task_config_is_refused(where, name, value):
    config = json.loads(json.dumps(TASK_CONFIG))
    (config if where is None else config[where])[name] = value
    if where == "objective" and name == "":
        return  # "" is not a name a hand edit leaves
    try:
        ieho_jax.from_config(config)
    except Exception as exc:  # noqa: BLE001
        assert _is_clean_error(exc), repr(exc)
        return
    raise AssertionError(f"unknown key {name!r} in {where or 'the task config'} was ignored")


TUNE_BASE = dict(algorithm="pso", population_size=4, num_generations=2, seed=0, T=0.1,
                 dt=1e-2, eval_dt=1e-2)
TUNE_KEYS = ("algorithm", "population_size", "num_generations", "seed", "hyperparams", "task")


class _Planned(Exception):
    """Raised in place of the run: ``tune`` read its config and planned the run."""


@functools.cache
def _tune_config() -> dict:
    config = ieho_jax.tune(**TUNE_BASE).config
    assert ieho_jax.tune(**config).config == config  # the unedited config reruns itself
    return config


def _planned_config(config: dict) -> dict:
    """The config of the run ``tune(**config)`` would make: everything tune checks and reads,
    up to the run itself (which is not made: nothing compiles)."""
    def planned(plan, *args, **kwargs):
        raise _Planned(plan)

    with mock.patch.object(tuning_engine, "run_generations", planned):
        try:
            ieho_jax.tune(**config)
        except _Planned as done:
            return tune_config(done.args[0], config.get("seed") or 0)
    raise AssertionError("tune returned without running")


@fast(60)
@given(edits=st.lists(st.tuples(st.sampled_from(["delete", "retype", "unknown"]),
                                st.sampled_from(TUNE_KEYS), json_values),
                      min_size=1, max_size=2))
def test_hand_edited_tune_config_reruns_or_fails_cleanly(edits):
    """``tune(**config)`` of an edited config: the run the config says, or a clean error; an
    unknown key (at the top or among the hyper-parameters) is refused."""
    unknown = [(key, value) for op, key, value in edits if op == "unknown"]
    config, deleted, _ = _edit(_tune_config(), [e for e in edits if e[0] != "unknown"])
    for key, value in unknown:
        if key == "hyperparams" and isinstance(config.get("hyperparams"), dict):
            config["hyperparams"]["bogus"] = value
        else:
            config["bogus"] = value
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # e.g. the automatic num_clans of a deleted algorithm
        try:
            read = _planned_config(config)
        except Exception as exc:  # noqa: BLE001
            assert _is_clean_error(exc), repr(exc)
            return
    assert not unknown, f"unknown key ignored: {config}"
    if "algorithm" in deleted:
        config.pop("hyperparams", None)  # PSO's, read by the default algorithm (IEHO): refused
    _check_read_back(config, deleted, read)


def test_hyperparams_that_is_not_a_dict_is_refused():
    """Found by the property above: ``hyperparams=""`` (or [], 0, False) ran as no
    hyper-parameters; now a one-line ParameterTypeError before anything compiles."""
    opts = {k: v for k, v in TUNE_BASE.items() if k != "algorithm"}
    for bad in ("", [], 0, False, "w=0.5", [("w", 0.5)]):
        with pytest.raises(TypeError, match=r"^hyperparams must be a dict") as told:
            ieho_jax.tune("pso", hyperparams=bad, **opts)
        assert "\n" not in str(told.value)
