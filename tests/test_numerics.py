"""Float32 limits, the memory guard, seeds and keys, devices, automatic num_clans and the
nonsense inputs of issue 16: each refused in one line before anything compiles, or right."""

import json
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from compile_events import compiles, traces
from precision import x64

import ieho_jax
from ieho_jax.optimizers.eho import auto_clans
from ieho_jax.sim import limits
from ieho_jax.sim.api import evaluate_ensemble
from ieho_jax.sim.rollout import needs_compensation, rollout
from ieho_jax.sim.task import make_task

GAINS = np.array([23.74, 16.843, 4.889e-4])  # Table 4, IEHO
TINY = dict(T=0.5, dt=1e-2)
TUNE = dict(population_size=8, num_generations=2, T=0.5, dt=1e-2, eval_dt=1e-2)


def rel(a, b):
    return abs(float(a) / float(b) - 1.0)


# ----------------------------------------------------------------------------------------
# Item 1: float32 round-off


def test_issue_case_is_refused_in_float32_with_the_rule():
    before = traces("evaluate_jit")
    with pytest.raises(ValueError, match=r"dt=1e-07 s is below the float32 limit 9.5e-07 s"):
        ieho_jax.evaluate(GAINS, dt=1e-7, T=10)
    # the limits: T / dt <= 1 / eps (2^23 steps in float32) and dt >= 8 eps s (9.5e-7 s)
    with pytest.raises(ValueError, match=r"too small for T=63 s in float32.*1/eps"):
        ieho_jax.evaluate(GAINS, dt=2e-6, T=63)
    with pytest.raises(ValueError, match="below the float32 limit"):
        ieho_jax.evaluate(GAINS, dt=5e-7, T=1)  # 2e6 steps, but below the floor
    assert traces("evaluate_jit") == before  # refused before compiling
    assert limits.max_resolved_steps(np.float32) == 2**23
    assert limits.dt_floor(np.float32) == 8 * 2.0**-23
    make_task(T=10, dt=1.25e-6)  # 8e6 steps: accepted
    make_task(T=63, dt=1e-5)
    with pytest.raises(ValueError, match="eval_dt"):
        make_task(T=10, eval_dt=1e-7)
    with x64():
        task = make_task(T=10, dt=1e-7)  # x64 stays available: no refusal
        assert task.params().dt.dtype == np.float64


def test_long_float32_rollout_matches_x64_with_compensated_sums():
    """5e5 steps (dt = 1e-6 s, T = 0.5 s): the Kahan sums keep every integral metric within
    1e-5 of x64, where plain float32 sums are at least 10x further off."""
    task = make_task(T=0.5, dt=1e-6)
    n = task.num_steps()
    assert needs_compensation(n, np.float32) and not needs_compensation(12_600, np.float32)
    assert not needs_compensation(n, np.float64)
    got = ieho_jax.evaluate(GAINS, task=task)
    plain = jax.jit(lambda v, p: rollout(v, p, task.model, n, compensated=False,
                                         noisy=False)[0])(
        jnp.asarray(GAINS[None], jnp.float32), task.params())
    with x64():
        ref = ieho_jax.evaluate(GAINS, task=task)
    worst_comp = max(rel(got[k], ref[k]) for k in ("ise_x", "ise_y", "iae_x", "iae_y"))
    worst_plain = max(rel(plain[k][0], ref[k]) for k in ("ise_x", "ise_y", "iae_x", "iae_y"))
    assert worst_comp < 1e-5, worst_comp
    assert worst_plain > 10 * worst_comp, (worst_plain, worst_comp)
    assert rel(got.fitness, ref.fitness) < 1e-5


# ----------------------------------------------------------------------------------------
# Item 2: memory guard and absurd step counts


def test_report_sizes_are_checked_before_the_run(monkeypatch):
    """Issue 27 item 5: an oversized held-out ensemble is refused before the tuning run (it
    was refused after it), naming the knob that applies."""
    from ieho_jax.tuning import engine, study

    monkeypatch.setattr(limits, "memory_limit", lambda device=None: (1e9, "test limit"))

    small = dict(T=1.0, dt=1e-2, eval_dt=1e-2, objective="robust", ensemble=2)
    with pytest.raises(ValueError, match=r"pso run .*or realisations$"):  # a huge ensemble
        ieho_jax.tune("pso", population_size=4, num_generations=1,
                      **{**small, "ensemble": 10**6})
    with pytest.raises(ValueError, match=r"or fewer num_realisations$"):
        evaluate_ensemble(GAINS, **TINY, num_realisations=10**6)

    def no_run(*args, **kwargs):
        raise AssertionError("the run started")

    monkeypatch.setattr(engine, "run_generations", no_run)
    with pytest.raises(ieho_jax.ParameterError, match=r"held-out evaluation .*1,000,000 "
                       r"realisations.*test limit; .*or a smaller heldout$") as info:
        ieho_jax.tune("pso", population_size=4, num_generations=1, heldout=10**6, **small)
    assert info.value.parameter == "heldout"
    for adam in ("adam", "ieho+adam"):  # gradient tuning reports the same way
        with pytest.raises(ValueError, match="a smaller heldout"):
            ieho_jax.tune(adam, population_size=4, num_generations=2, heldout=10**6,
                          T=1.0, dt=1e-2, eval_dt=1e-2, objective="robust")
    with pytest.raises(ValueError, match=r"held-out evaluation .*a smaller heldout"):
        study.prepare_study(["stsm"], ["pso"], heldout=10**6, T=1.0, dt=1e-2, eval_dt=1e-2)
    monkeypatch.setattr(limits, "memory_limit", lambda device=None: (1e8, "test limit"))
    with pytest.raises(ValueError, match=r"re-evaluation .*1,000,000 candidates"):
        ieho_jax.compare(["pso"], ["scenario1"], 10**6, population_size=4,
                         num_generations=1, T=1.0, dt=1e-2)


def test_absurd_step_counts_are_refused_in_one_line():
    for T in (1e9, 1e300):
        with pytest.raises(ValueError, match="exceeds the limit"):
            ieho_jax.evaluate(GAINS, T=T, dt=1e-2)


def test_memory_guard_refuses_before_compiling(monkeypatch):
    monkeypatch.setattr(limits, "memory_limit", lambda device=None: (1e5, "test limit"))
    before, compiled = traces("_simulate_jit"), compiles()
    with pytest.raises(ValueError, match=r"simulate \(6,300 steps.*needs about .* test limit"):
        ieho_jax.simulate(GAINS, T=63, dt=1e-2)
    with pytest.raises(ValueError, match=r"ieho run .*needs about"):
        ieho_jax.tune(population_size=400, num_generations=2, T=63, dt=1e-2)
    assert traces("_simulate_jit") == before and compiles() == compiled
    # the estimate grows with what is stored: simulate keeps N x 8 x P values
    small = limits.rollout_bytes(1000, 10, np.float32)
    assert limits.rollout_bytes(1000, 10, np.float32, record=True) > small + 1000 * 8 * 10 * 3
    assert limits.rollout_bytes(1000, 10, np.float32, devices=2, seeds=3) == 6 * small


# ----------------------------------------------------------------------------------------
# Item 5: non-finite after the cast to float32


@pytest.mark.parametrize("options, match", [
    (dict(penalty=1e39), "penalty overflows float32"),
    (dict(tau_max=1e39), "tau_max overflows float32"),
    (dict(robot={"m_c": 1e39}), "robot m_c overflows float32"),
    (dict(gains=np.array([1e39, 1.0, 0.1])), "gains must be finite in float32"),
])
def test_values_that_overflow_float32_are_refused(options, match):
    values = options.pop("gains", GAINS)
    with pytest.raises(ValueError, match=match):
        ieho_jax.evaluate(values, **TINY, **options)


def test_x64_accepts_what_only_float32_cannot_hold():
    with x64():
        m = ieho_jax.evaluate(GAINS, **TINY, penalty=1e39)
    assert np.isfinite(float(m.fitness))


def test_hyperparameter_overflow_is_refused():
    with pytest.raises(ValueError, match="r0 must be finite in float32"):
        ieho_jax.tune(**TUNE, r0=1e39)


@pytest.mark.parametrize("options, match", [
    (dict(bounds={"k1": (0.0, 1e39)}), r"bounds of k1 \(0, 1e\+39\) overflow float32"),
    (dict(bounds={"k1": (1e-50, 1e-46)}), r"bounds of k1 .* are \(0, 0\) in float32, an empty"),
    (dict(bounds={"k_x": (1e-50, 1.0)}, tuned=("k1", "lam", "k2", "k_x")),
     r"bounds of k_x .* outside the values"),
    (dict(objective="robust", ranges={"u_amp": (1e38, 1e39)}), r"ranges u_amp .* overflows"),
    (dict(objective="robust", ranges={"u_amp": (-3e38, 3e38)}), r"ranges u_amp .* overflows"),
    (dict(objective="robust", risk="cvar", cvar_alpha=1e-300), r"cvar_alpha=1e-300 is below"),
    (dict(objective="robust", cvar_alpha=1e-300), r"cvar_alpha=1e-300 is below"),
])
def test_bounds_ranges_and_alpha_checked_after_the_cast(options, match):
    """Issue 27 item 4: each refused in one line before anything compiles (it ran with
    best_gains [inf, ...], penalised every candidate, or gave NaN fitness)."""
    for attempt in range(2):  # the second: nothing compiles (the first may build eager ops)
        before = compiles()
        with pytest.raises(ieho_jax.ParameterError, match=match) as info:
            ieho_jax.tune("pso", **TUNE, seed=0, **options)
    assert "\n" not in str(info.value) and compiles() == before
    with x64():  # float64 holds them (the collapsed box and 1e-300 included)
        make_task(**options).params()


def test_evaluate_ensemble_ranges_checked_after_the_cast():
    with pytest.raises(ieho_jax.ParameterError, match="ranges u_amp"):
        evaluate_ensemble(GAINS, **TINY, num_realisations=2,
                          ranges={"u_amp": (1e38, 1e39)})


# ----------------------------------------------------------------------------------------
# Item 6: one rule for seeds and keys


def _sphere(x):
    return jnp.sum(x * x, axis=1)


BOX = (-np.ones(2), np.ones(2))


@pytest.mark.parametrize("kwargs, error", [
    (dict(seed=2**40), ValueError), (dict(seed=-1), ValueError), (dict(seed=2**32), ValueError),
    (dict(key=2**70), ValueError), (dict(seed=True), TypeError), (dict(seed=1.5), TypeError),
    (dict(seed=[0, -1]), ValueError), (dict(key="a"), TypeError), (dict(seed=[]), ValueError),
])
def test_minimize_refuses_seeds_outside_the_rule(kwargs, error):
    with pytest.raises(error, match=r"\[0, 2\*\*32\)|seed|key"):
        ieho_jax.minimize(_sphere, BOX, population_size=8, num_generations=2, **kwargs)


def test_seed_forms_agree():
    run = lambda **kw: np.asarray(ieho_jax.minimize(  # noqa: E731
        _sphere, BOX, population_size=8, num_generations=3, **kw).best_solution)
    a = run(seed=7)
    np.testing.assert_array_equal(a, run(seed=np.int64(7)))
    np.testing.assert_array_equal(a, run(seed=np.array(7)))
    np.testing.assert_array_equal(a, run(key=7))
    np.testing.assert_array_equal(a, run(key=jax.random.key(7)))
    with pytest.raises(ValueError, match=r"\[0, 2\*\*32\)"):
        ieho_jax.tune(**TUNE, seed=-1)
    with pytest.raises(ValueError, match=r"key must be an int in \[0, 2\*\*32\)"):
        ieho_jax.evaluate(GAINS, **TINY, key=2**70)


# ----------------------------------------------------------------------------------------
# Item 7: devices


def test_devices_accepts_what_a_user_writes():
    ref = float(ieho_jax.evaluate(GAINS, **TINY).fitness)
    for devices in ("cpu", "CPU", 1, jax.devices()[0], jax.devices(), [jax.devices()[0]]):
        assert float(ieho_jax.evaluate(GAINS, **TINY, devices=devices).fitness) == ref
    assert ieho_jax.tune(**TUNE, devices="cpu").num_devices == len(jax.devices("cpu"))


@pytest.mark.parametrize("devices, error, match", [
    ("x", ValueError, "not a platform name"), (True, TypeError, "devices must be"),
    (0, ValueError, "local device"), (10_000, ValueError, "local device"),
    ([], ValueError, "empty"), (["cpu"], TypeError, "not a jax Device"),
    (1.5, TypeError, "devices must be"),
])
def test_devices_refuses_the_rest(devices, error, match):
    with pytest.raises(error, match=match):
        ieho_jax.evaluate(GAINS, **TINY, devices=devices)


def test_devices_names_a_missing_platform():
    if any(d.platform == "gpu" for d in jax.devices()):
        pytest.skip("this process has a GPU")
    with pytest.raises(ValueError, match="no local gpu device"):
        ieho_jax.evaluate(GAINS, **TINY, devices="gpu")


# ----------------------------------------------------------------------------------------
# num_clans automatic


def test_auto_clans_is_about_eight_per_clan_up_to_50_clans():
    """The default num_clans: the divisor of P nearest P / 8 (Table 3's 8 per clan; measured
    best at P = 16, 40, 80: benchmarks/small_populations.py), at most 50, >= 2 per clan."""
    cases = {400: 50, 16: 2, 40: 5, 80: 10, 100: 10, 8: 1, 12: 2, 14: 2, 60: 6, 102: 17,
             97: 1, 2: 1, 3: 1, 800: 50, 1000: 50}
    for p, c in cases.items():
        assert auto_clans(p) == c, p
        assert p % c == 0 and (p // c >= 2 or p < 4)
        assert c <= 50
        divisors = [k for k in range(1, min(50, p // 2) + 1) if p % k == 0]
        assert all(abs(c - p / 8) <= abs(k - p / 8) for k in divisors), p


def test_default_num_clans_keeps_the_paper_run_at_p400():
    """P = 400 still gets Table 3's 50 clans, silently, and the same run as num_clans=50."""
    assert ieho_jax.get_optimizer("ieho", 400).options["num_clans"] == 50
    assert ieho_jax.get_optimizer("eho", 400).options["num_clans"] == 50
    opts = dict(population_size=400, num_generations=3, T=0.2, dt=1e-2, eval_dt=1e-2, seed=3)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        auto = ieho_jax.tune("ieho", **opts)
    given = ieho_jax.tune("ieho", num_clans=50, **opts)
    assert auto.config == given.config and auto.config["hyperparams"]["num_clans"] == 50
    assert auto.best_fitness == given.best_fitness and auto.history == given.history
    np.testing.assert_array_equal(auto.best_solution, given.best_solution)


def test_unset_num_clans_is_chosen_and_said_once():
    run = lambda p, **kw: ieho_jax.minimize(  # noqa: E731
        _sphere, BOX, "eho", population_size=p, num_generations=2, **kw)
    with pytest.warns(UserWarning, match=r"using num_clans=2 \(7 elephants per clan"):
        run(14)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # said once: silent the second time, and for P = 400
        run(14)
        ieho_jax.get_optimizer("ieho", 400)
    assert ieho_jax.get_optimizer("ieho", 400).options["num_clans"] == 50
    assert ieho_jax.get_optimizer("ieho", 14, num_clans=7).options["num_clans"] == 7
    with pytest.raises(ValueError, match="not divisible by num_clans=3"):
        run(14, num_clans=3)  # the user's own value must divide
    # tune --population-size 8 (Table 3's 50 does not divide 8) runs, with 1 clan of 8
    assert ieho_jax.tune(**TUNE).config["hyperparams"]["num_clans"] == 1


def test_num_clans_warning_points_at_the_users_call():
    """The automatic num_clans warning names the user's line, whatever the call path."""
    from ieho_jax.optimizers import eho, make_eho, make_ieho

    calls = {
        "get_optimizer": lambda p: ieho_jax.get_optimizer("ieho", p),
        "make_ieho": lambda p: make_ieho(p),
        "make_eho": lambda p: make_eho(p),
        "minimize": lambda p: ieho_jax.minimize(_sphere, BOX, "ieho", population_size=p,
                                                num_generations=2),
        "tune": lambda p: ieho_jax.tune("ieho", **{**TUNE, "population_size": p}),
    }
    for i, (name, call) in enumerate(calls.items()):
        p = 2 * (23 + i)  # a population size not announced yet (said once per size)
        eho._TOLD_CLANS.discard(p)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            call(p)
        told = [w for w in caught if "num_clans" in str(w.message)]
        assert len(told) == 1, name
        assert told[0].filename == __file__, (name, told[0].filename)


def test_sweep_hyperparams_num_clans(tmp_path):
    records = ieho_jax.sweep(str(tmp_path / "s.jsonl"), algorithms=["ieho"],
                             hyperparams={"ieho": {"num_clans": 2}}, **TUNE)
    assert [r["config"]["hyperparams"]["num_clans"] for r in records] == [2]


# ----------------------------------------------------------------------------------------
# Nonsense that must be refused (one line, before compiling)


@pytest.mark.parametrize("options, error, match", [
    (dict(dt=True), TypeError, "dt must be a number"),
    (dict(T=True), TypeError, "T must be a number"),
    (dict(dt=np.array(0.01 + 1j)), TypeError, "dt must be a real number"),
    (dict(T=1.0, dt=0.4), ValueError, r"T=1 s is not a multiple of dt=0.4 s.*0.8 or 1.2"),
    (dict(T=1.0, eval_dt=0.3), ValueError, "not a multiple of eval_dt"),
])
def test_nonsense_options(options, error, match):
    before = traces("evaluate_jit")
    with pytest.raises(error, match=match):
        ieho_jax.evaluate(GAINS, **{**TINY, **options})
    assert traces("evaluate_jit") == before


@pytest.mark.parametrize("values", [
    np.array([1 + 2j, 2.0, 0.1]), np.array([True, True, False]), ["a", 1, 2],
])
def test_complex_boolean_or_text_gains_are_refused(values):
    with pytest.raises(TypeError, match="gains must be"):
        ieho_jax.evaluate(values, **TINY)


def test_zero_dimensional_arrays_are_numbers():
    ref = ieho_jax.evaluate(GAINS, **TINY).to_dict()
    for wrap in (np.array, jnp.array, np.float32):
        got = ieho_jax.evaluate(GAINS, T=wrap(0.5), dt=wrap(1e-2), penalty=wrap(1e6)).to_dict()
        assert got == ref, wrap
    result = ieho_jax.tune(**{**TUNE, "T": np.array(0.5)}, gamma=np.array(1.5))
    assert result.config["hyperparams"]["gamma"] == 1.5


@pytest.mark.parametrize("algorithm, hp, match", [
    ("ieho", dict(gamma=-5), r"gamma must be in \[0, 2\]"),
    ("ieho", dict(beta=1.5), r"beta must be in \[0, 1\]"),
    ("ieho", dict(r0=-1), r"r0 must be in \[0, inf\)"),
    ("eho", dict(alpha=3), r"alpha must be in \[0, 2\]"),
    ("pso", dict(w=1e30), r"w must be in \[0, 1\)"),
    ("pso", dict(c2=-0.1), r"c2 must be in \[0, 4\]"),
    ("pso", dict(vmax_fraction=0), r"vmax_fraction must be in \(0, 1\]"),
    ("de", dict(F=0), r"F must be in \(0, 2\]"), ("de", dict(CR=1.1), r"CR must be in"),
    ("cmaes", dict(sigma0=2), r"sigma0 must be in \(0, 1\]"),
    ("cmaes", dict(bound_penalty=-1), "bound_penalty must be in"),
    ("adam", dict(learning_rate=-1), "learning_rate must be > 0"),
    ("adam", dict(learning_rate=True), "learning_rate must be a number"),
    ("ieho+adam", dict(hybrid_fraction=1.5), r"hybrid_fraction must be in \(0, 1\)"),
    ("ieho+adam", dict(refine_top_k=2.5), "refine_top_k must be an int"),
])
def test_hyperparameters_out_of_range(algorithm, hp, match):
    with pytest.raises((ValueError, TypeError), match=match):
        ieho_jax.tune(algorithm, **TUNE, **hp)


def test_bool_hyperparameter_is_refused():
    with pytest.raises(TypeError, match="hyper-parameter w must be a number, got True"):
        ieho_jax.tune("pso", **TUNE, w=True)
    with pytest.raises(ValueError, match=r"gamma must be in \[0, 2\]"):
        ieho_jax.minimize(_sphere, BOX, population_size=8, num_generations=2, gamma=-5)


def test_short_horizon_peak_error_is_unavailable_not_zero():
    m = ieho_jax.evaluate(np.stack([GAINS, GAINS * 2]), **TINY)
    assert np.all(np.isnan(np.asarray(m.peak_error)))
    d = m.to_dict()
    assert d["peak_error"] == [None, None]
    json.dumps(d, allow_nan=False)
    single = ieho_jax.evaluate(GAINS, **TINY).to_dict()
    assert single["peak_error"] is None and np.isfinite(single["fitness"])
    long = ieho_jax.evaluate(GAINS, T=16.0, dt=1e-2)  # a step at t >= 15 s: available
    assert float(long.peak_error) > 0
    result = ieho_jax.tune(**TUNE)
    assert result.metrics["peak_error"] is None
    json.dumps(result.to_dict(), allow_nan=False)
