"""ieho_jax against peer libraries (mealpy, pyswarms, evosax) at equal evaluation budgets.

Problems:

* ``stsm``: the paper's tuning problem, fitness ISE_x + ISE_y (eq. 28) of a ``scenario1`` rollout at
  dt = 5e-3 s over the box k1, λ ∈ [0.01, 30], k2 ∈ [0, 1] (docs/model.md#search_space), with a
  shorter horizon than the paper's 63 s by default (``--T``) to keep mealpy's per-candidate runs
  affordable;
* the shifted benchmark functions of ``ieho_jax.problems`` (sphere, rosenbrock,
  rastrigin, ackley; minimum 0 away from the origin and the centre) in 3 and 10 dimensions.

Solvers: ieho_jax's ieho, eho, pso, gwo (``minimize``); mealpy ``OriginalEHO``,
``OriginalPSO``, ``OriginalGWO``; pyswarms ``GlobalBestPSO``; evosax ``PSO``. Every solver gets
the same budget of P·G fitness evaluations per run (a counting wrapper enforces it for the
peers and reports the count; ieho_jax reports ``num_evaluations``), the same seeds and, where it
has the knob, Table 3's hyper-parameters (EHO α = 0.25, β = 0.4, clans of 8; PSO w = 0.9,
c1 = 0.9, c2 = 1.4, |v| <= 0.2 of the box width). Reported per solver and problem: best fitness
over the seeds (median, inter-quartile range) and the wall time of one run (median over seeds,
compile time apart). Each peer gets the fastest honest fitness it can use:

* mealpy calls its fitness one candidate at a time: the STSM fitness is the jitted
  ``ieho_jax.sim.rollout.rollout`` (the program ``ieho_jax.evaluate`` runs, without its per-call
  argument checks: 1.3 ms instead of 3.7 ms a call) on a (1, 3) batch; the benchmark
  functions are NumPy (float64) functions of one vector;
* pyswarms calls it once per swarm with a NumPy batch: the same jitted rollout on (P, 3),
  NumPy batch functions for the benchmark functions;
* evosax gets a JAX batch: its jitted ``ask``/``tell`` and the JAX fitness run inside one
  jitted ``lax.scan`` over generations, as ieho_jax does. evosax has no bounds, so the fitness
  clips the candidates into the box (the particles themselves keep their unclipped positions).

ieho_jax and evosax compute in float32 (JAX's default); the NumPy functions of mealpy and
pyswarms in float64, so on the benchmark functions their best values can go below float32's
resolution. The peers are the optional extra ``bench`` (``pip install -e .[bench]``; mealpy
3.0.3 pins numpy <= 1.26.0 and evosax pulls flax, so install them with ``--no-deps`` where they
would change numpy or jax); a peer that is not installed is reported as such and skipped.

Defaults (about 6 minutes on a loaded 2-core CPU, half of it mealpy): 10 seeds; STSM with P = 40,
G = 25 (1000 evaluations) and T = 10 s; benchmark functions with P = 50, G = 100 (5000
evaluations).

Usage::

    python benchmarks/peers.py
    python benchmarks/peers.py --seeds 2 --T 0.5 --stsm-population-size 10 \\
        --stsm-num-generations 3 --population-size 10 --num-generations 3 --dims 3 \\
        --functions sphere                                # smoke test
"""

from __future__ import annotations

import argparse
import importlib
import json
import logging
import math
import os
import platform
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from ieho_jax import make_task
from ieho_jax.optimizers import minimize
from ieho_jax.problems import PROBLEMS, box, shifted, shifted_optimum
from ieho_jax.sim.rollout import rollout
from ieho_jax.sim.task import num_steps_for

STSM_LOWER = np.array([0.01, 0.01, 0.0])
STSM_UPPER = np.array([30.0, 30.0, 1.0])
IEHO_JAX_ALGORITHMS = ("ieho", "eho", "pso", "gwo")
LIBRARIES = ("ieho_jax", "mealpy", "pyswarms", "evosax")
TABLE3_PSO = {"w": 0.9, "c1": 0.9, "c2": 1.4}
TABLE3_EHO = {"alpha": 0.25, "beta": 0.4}
VMAX_FRACTION = 0.2

# What each peer does differently from ieho_jax (docs/model.md#optimisers), read in the sources of
# mealpy 3.0.3, pyswarms 1.3.0 and evosax 0.3.2 (paths relative to site-packages).
DIFFERENCES = {
    "mealpy": [
        "all: the fitness is called one candidate at a time; Problem evaluates one extra random "
        "probe to count objectives (mealpy/utils/problem.py:38-41; run before the timed solve, "
        "not counted); the initial population is evaluated at init (as here: generation 0)",
        "EHO: greedy selection, an elephant moves only if its new position is better "
        "(mealpy/swarm_based/EHO.py:93-98)",
        "EHO: eq. 4 drops the '+1': the worst of each clan is re-drawn uniformly in the box, "
        "and evaluated at once, num_clans extra evaluations per generation "
        "(EHO.py:101-103 -> mealpy/optimizer.py:305-314), so at the same budget it completes "
        "fewer generations, (P G - P) / (P + num_clans)",
        "EHO: r of eq. 1 is one scalar per elephant, not per elephant and dimension (EHO.py:88)",
        "EHO: clans are fixed contiguous blocks of the population, sorted only within each clan "
        "(EHO.py:99-104, optimizer.py:725-739), never re-dealt by global rank; in the first "
        "generation the 'matriarch' (member 0, EHO.py:84) is an unsorted random member "
        "(EHO.py:67-70 does not sort)",
        "PSO: a particle moves only if its new position is better, so every position equals its "
        "personal best (mealpy/swarm_based/PSO.py:102-105); the velocity keeps accumulating "
        "while the particle stays",
        "PSO: no velocity clamp; v_max = 0.5 of the box width bounds only the initial velocity "
        "(PSO.py:66, 72, 98); coordinates leaving the box are re-drawn uniformly in it, not "
        "clipped (PSO.py:82-85)",
        "GWO: greedy selection, a wolf moves only if its new position is better "
        "(mealpy/swarm_based/GWO.py:82-87); a = 2 - 2 epoch / epochs with epoch = 1 .. G - 1, "
        "reaching 0 at the last update (GWO.py:65; ieho_jax: a = 2 - 2 (t - 1) / G); leaders "
        "are the 3 best of the current population (GWO.py:66), not of old leaders + new",
    ],
    "pyswarms": [
        "PSO: defaults are periodic (wrap-around) boundaries and no velocity clamp "
        "(pyswarms/single/global_best.py:82-83); here bh_strategy='nearest' (clip, "
        "pyswarms/backend/handlers.py:144-166) and velocity_clamp = +-0.2 of the box width per "
        "dimension, which makes its update the same as ieho_jax's (r1, r2 per particle and "
        "dimension, pyswarms/backend/operators.py:131-139; initial velocity uniform in the "
        "clamp, pyswarms/backend/generators.py:171-174)",
        "PSO: random numbers come from NumPy's global RNG (operators.py:134, 139; "
        "generators.py:81, 172), seeded here with np.random.seed(seed)",
        "PSO: one more velocity/position update after the last evaluation, never evaluated "
        "(global_best.py:242-248)",
    ],
    "evosax": [
        "PSO: no bounds (evosax/algorithms/population_based/pso.py:117: x = x + v, unclipped): "
        "the fitness clips the candidates into the box, the particles keep their positions",
        "PSO: no velocity clamp (pso.py:106-110); velocities start at 0 (pso.py:67; ieho_jax: "
        "uniform in +-v_max)",
        "PSO: r1, r2 are one scalar per particle, shared by all dimensions (pso.py:104-105)",
        "PSO: the caller draws and evaluates the initial population (pso.py:75-87; here "
        "uniform in the box: generation 0); personal bests are replaced on ties (<=, pso.py:128)",
        "PSO: default w = 0.75, c1 = 1.5, c2 = 2.0 (pso.py:56-58); Table 3's are passed here",
    ],
}


class BudgetExhausted(Exception):
    """Raised by :class:`Counted` when a solver asks for more than its budget."""


class Counted:
    """A fitness wrapper that counts evaluations, enforces the budget and keeps the best."""

    def __init__(self, fn, budget):
        self.fn, self.budget = fn, budget
        self.count, self.best, self.counting = 0, math.inf, True

    def _record(self, values):
        finite = values[np.isfinite(values)]
        if finite.size:
            self.best = min(self.best, float(np.min(finite)))

    def single(self, x):
        """mealpy: one candidate ``(D,) -> float``."""
        if not self.counting:
            return float(self.fn(np.asarray(x)[None])[0])
        if self.count >= self.budget:
            raise BudgetExhausted
        self.count += 1
        value = float(self.fn(np.asarray(x)[None])[0])
        self._record(np.array([value]))
        return value

    def batch(self, x):
        """pyswarms: a swarm ``(P, D) -> (P,)``."""
        x = np.asarray(x)
        if self.count + x.shape[0] > self.budget:
            raise BudgetExhausted
        self.count += x.shape[0]
        values = np.asarray(self.fn(x), dtype=float)
        self._record(values)
        return values


# ------------------------------------------------------------------------------------------
# Problems


def _np_function(name, shift):
    """NumPy float64 version of ``problems.PROBLEMS[name]`` shifted: ``(..., D) -> (...)``."""
    shift = np.asarray(shift, dtype=float)

    def f(x):
        z = np.asarray(x, dtype=float) - shift
        d = z.shape[-1]
        if name == "sphere":
            return np.sum(z**2, axis=-1)
        if name == "rosenbrock":
            y = z + 1.0
            return np.sum(100.0 * (y[..., 1:] - y[..., :-1] ** 2) ** 2 + (y[..., :-1] - 1.0) ** 2,
                          axis=-1)
        if name == "rastrigin":
            return 10.0 * d + np.sum(z**2 - 10.0 * np.cos(2.0 * np.pi * z), axis=-1)
        if name == "ackley":
            rms = np.sqrt(np.mean(z**2, axis=-1))
            return (-20.0 * np.exp(-0.2 * rms) - np.exp(np.mean(np.cos(2.0 * np.pi * z), axis=-1))
                    + 20.0 + np.e)
        raise ValueError(name)

    return f


def function_problem(name, num_dims, population_size, num_generations):
    lower, upper = box(num_dims)
    shift = shifted_optimum(num_dims)
    jax_fn = shifted(name, shift)
    np_fn = _np_function(name, shift)
    x = np.random.default_rng(0).uniform(lower, upper, (8, num_dims))
    np.testing.assert_allclose(np_fn(x), np.asarray(jax_fn(jnp.asarray(x, jnp.float32))),
                               rtol=1e-4, atol=1e-3)
    return {
        "name": f"{name} {num_dims}-D",
        "lower": np.asarray(lower, float),
        "upper": np.asarray(upper, float),
        "jax_fn": jax_fn,  # (P, D) -> (P,), jax-traceable
        "np_single": lambda x: np_fn(x),  # (1, D) -> (1,)
        "np_batch": np_fn,  # (P, D) -> (P,)
        "np_kind": "NumPy float64",
        "population_size": population_size,
        "num_generations": num_generations,
    }


def stsm_problem(T, dt, population_size, num_generations):
    task = make_task(dt=dt, scenario="scenario1")
    params, model = task.params(), task.model
    num_steps = num_steps_for(T, dt)

    def jax_fn(population):  # (P, 3) -> (P,): evaluate()'s fitness, ISE_x + ISE_y
        return rollout(population, params, model, num_steps)[0].fitness

    jitted = jax.jit(jax_fn)

    def np_fn(x):  # NumPy (P, 3) -> NumPy (P,), through the jitted rollout
        return np.asarray(jitted(jnp.asarray(x, jnp.float32)), dtype=float)

    np_fn(STSM_LOWER[None] + 0.5 * (STSM_UPPER - STSM_LOWER)[None])  # compile for (1, 3)
    np_fn(np.tile(STSM_LOWER, (population_size, 1)))  # and for (P, 3)
    return {
        "name": f"stsm T={T:g}s",
        "lower": STSM_LOWER,
        "upper": STSM_UPPER,
        "jax_fn": jax_fn,
        "np_single": np_fn,
        "np_batch": np_fn,
        "np_kind": "jitted rollout",
        "population_size": population_size,
        "num_generations": num_generations,
    }


def num_clans_for(population_size: int) -> int:
    """Clans of 8 as in Table 3 (400 / 50) where 8 divides P, else the divisor of P nearest
    P / 8 that mealpy also accepts (2 <= num_clans <= P / 5)."""
    ok = [c for c in range(2, population_size // 5 + 1) if population_size % c == 0]
    ok = ok or [c for c in range(1, population_size // 2 + 1) if population_size % c == 0]
    return min(ok, key=lambda c: (abs(c - population_size / 8), c))


# ------------------------------------------------------------------------------------------
# Solvers: each returns a list of (best fitness, evaluations, wall s) per seed, plus compile s


def _summary(best, evals, times, compile_s=None, batched_s=None):
    best = np.asarray(best, float)
    return {
        "best": best.tolist(),
        "median": float(np.median(best)),
        "q25": float(np.percentile(best, 25)),
        "q75": float(np.percentile(best, 75)),
        "evaluations": sorted(set(int(e) for e in evals)),
        "time_s": float(np.median(times)),
        "compile_s": compile_s,
        "batched_s_per_run": batched_s,
    }


def solve_ieho_jax(algorithm, problem, seeds):
    p, g = problem["population_size"], problem["num_generations"]
    bounds = (problem["lower"], problem["upper"])
    static = {"num_clans": num_clans_for(p)} if algorithm in ("ieho", "eho") else {}
    fn = problem["jax_fn"]
    go = lambda seed: minimize(fn, bounds, algorithm, p, g, seed=seed, **static)  # noqa: E731
    t0 = time.perf_counter()
    jax.block_until_ready(go(10**6))  # compiles (cached per fitness function and sizes)
    first = time.perf_counter() - t0
    best, evals, times = [], [], []
    for seed in seeds:
        t0 = time.perf_counter()
        res = jax.block_until_ready(go(seed))
        times.append(time.perf_counter() - t0)
        best.append(float(res.best_fitness))
        evals.append(int(res.num_evaluations))
    # all seeds in one compiled call (vmap over keys); warm-up with other seeds of the same count
    jax.block_until_ready(go([10**6 + s for s in seeds]))
    t0 = time.perf_counter()
    res = jax.block_until_ready(go(list(seeds)))
    batched = (time.perf_counter() - t0) / len(seeds)
    out = _summary(best, evals, times, max(first - np.median(times), 0.0), batched)
    out["batched_best"] = np.asarray(res.best_fitness, float).tolist()
    out["batched_matches"] = bool(np.allclose(out["batched_best"], best, rtol=1e-5, atol=1e-7))
    return out


def solve_mealpy(algorithm, problem, seeds):
    from mealpy import FloatVar, Problem
    from mealpy.swarm_based.EHO import OriginalEHO
    from mealpy.swarm_based.GWO import OriginalGWO
    from mealpy.swarm_based.PSO import OriginalPSO

    p, g = problem["population_size"], problem["num_generations"]
    budget = p * g
    # init evaluates P, each epoch P (+ num_clans for EHO): G - 1 epochs fill P G exactly for
    # PSO and GWO; EHO runs out of budget inside its last epoch (BudgetExhausted).
    e = g - 1
    make = {
        "eho": lambda: OriginalEHO(epoch=e, pop_size=p, n_clans=num_clans_for(p), **TABLE3_EHO),
        "pso": lambda: OriginalPSO(epoch=e, pop_size=p, **TABLE3_PSO),
        "gwo": lambda: OriginalGWO(epoch=e, pop_size=p),
    }[algorithm]
    best, evals, times = [], [], []
    for seed in seeds:
        counted = Counted(problem["np_single"], budget)
        mp_problem = Problem(bounds=FloatVar(lb=problem["lower"].tolist(),
                                             ub=problem["upper"].tolist()),
                             minmax="min", obj_func=counted.single, log_to=None)
        counted.counting = False
        _ = mp_problem.n_objs  # mealpy's probe evaluation, outside the budget and the timing
        counted.counting = True
        model = make()
        t0 = time.perf_counter()
        try:
            model.solve(mp_problem, seed=int(seed))
        except BudgetExhausted:
            pass
        times.append(time.perf_counter() - t0)
        best.append(counted.best)
        evals.append(counted.count)
    return _summary(best, evals, times)


def solve_pyswarms(problem, seeds):
    from pyswarms.single import GlobalBestPSO

    p, g = problem["population_size"], problem["num_generations"]
    lower, upper = problem["lower"], problem["upper"]
    vmax = VMAX_FRACTION * (upper - lower)
    best, evals, times = [], [], []
    for seed in seeds:
        counted = Counted(problem["np_batch"], p * g)
        np.random.seed(int(seed))
        t0 = time.perf_counter()
        opt = GlobalBestPSO(n_particles=p, dimensions=lower.shape[0],
                            options={"c1": TABLE3_PSO["c1"], "c2": TABLE3_PSO["c2"],
                                     "w": TABLE3_PSO["w"]},
                            bounds=(lower, upper), bh_strategy="nearest",
                            velocity_clamp=(-vmax, vmax))
        opt.optimize(counted.batch, iters=g, verbose=False)
        times.append(time.perf_counter() - t0)
        best.append(counted.best)
        evals.append(counted.count)
    return _summary(best, evals, times)


def solve_evosax(problem, seeds):
    from evosax.algorithms import PSO

    p, g = problem["population_size"], problem["num_generations"]
    lower = jnp.asarray(problem["lower"], jnp.float32)
    upper = jnp.asarray(problem["upper"], jnp.float32)
    d = lower.shape[0]
    fn = problem["jax_fn"]
    algo = PSO(population_size=p, solution=jnp.zeros(d))
    params = algo.default_params.replace(inertia_coeff=TABLE3_PSO["w"],
                                         cognitive_coeff=TABLE3_PSO["c1"],
                                         social_coeff=TABLE3_PSO["c2"])

    def fitness(x):  # evosax has no bounds: clip into the box here
        return fn(jnp.clip(x, lower, upper))

    @jax.jit
    def run(key):
        k_pop, k_init, k_gen = jax.random.split(key, 3)
        x0 = lower + (upper - lower) * jax.random.uniform(k_pop, (p, d))
        f0 = fitness(x0)  # generation 0
        state = algo.init(k_init, x0, f0, params)

        def generation(carry, key):
            state, best = carry
            k_ask, k_tell = jax.random.split(key)
            x, state = algo.ask(k_ask, state, params)
            f = fitness(x)
            state, _ = algo.tell(k_tell, x, f, state, params)
            return (state, jnp.minimum(best, jnp.min(f))), None

        (state, best), _ = jax.lax.scan(generation, (state, jnp.min(f0)),
                                        jax.random.split(k_gen, g - 1))
        return best

    t0 = time.perf_counter()
    jax.block_until_ready(run(jax.random.key(10**6)))
    first = time.perf_counter() - t0
    best, times = [], []
    for seed in seeds:
        t0 = time.perf_counter()
        best.append(float(jax.block_until_ready(run(jax.random.key(int(seed))))))
        times.append(time.perf_counter() - t0)
    return _summary(best, [p * g] * len(seeds), times, max(first - np.median(times), 0.0))


# ------------------------------------------------------------------------------------------


def library_versions(libraries):
    out = {}
    for lib in libraries:
        if lib == "ieho_jax":
            import ieho_jax

            out[lib] = ieho_jax.__version__
            continue
        try:
            mod = importlib.import_module(lib)
        except Exception as err:  # noqa: BLE001 - any import failure means "not usable"
            out[lib] = None
            logging.getLogger(__name__).debug("%s not importable: %s", lib, err)
            continue
        try:
            from importlib.metadata import version

            out[lib] = version(lib)
        except Exception:  # noqa: BLE001
            out[lib] = getattr(mod, "__version__", "installed")
    # pyswarms and mealpy configure INFO logging on import; keep the report readable
    for name in ("", "pyswarms", "mealpy", "jax"):
        logging.getLogger(name).setLevel(logging.WARNING)
    return out


def solvers(libraries, versions, algorithms):
    """``[(library, algorithm, fitness call, callable(problem, seeds))]`` of installed ones."""
    out = []
    if "ieho_jax" in libraries:
        for a in algorithms:
            out.append(("ieho_jax", a, "JAX batch, jitted scan",
                        lambda pr, s, a=a: solve_ieho_jax(a, pr, s)))
    if versions.get("mealpy"):
        for a in ("eho", "pso", "gwo"):
            out.append(("mealpy", a, "per candidate",
                        lambda pr, s, a=a: solve_mealpy(a, pr, s)))
    if versions.get("pyswarms"):
        out.append(("pyswarms", "pso", "NumPy batch", solve_pyswarms))
    if versions.get("evosax"):
        out.append(("evosax", "pso", "JAX batch, jitted scan", solve_evosax))
    return out


def run_benchmark(args):
    libraries = [lib for lib in LIBRARIES if lib in args.libraries]
    versions = library_versions(libraries)
    seeds = list(range(args.seeds))
    problems = []
    if not args.no_stsm:
        problems.append(stsm_problem(args.T, args.dt, args.stsm_population_size,
                                     args.stsm_num_generations))
    for d in args.dims:
        for name in args.functions:
            problems.append(function_problem(name, d, args.population_size, args.num_generations))
    rows = []
    for problem in problems:
        for lib, alg, call, solve in solvers(libraries, versions, args.algorithms):
            if call == "per candidate" or call == "NumPy batch":
                call = f"{call}: {problem['np_kind']}"
            t0 = time.perf_counter()
            res = solve(problem, seeds)
            rows.append({"problem": problem["name"], "library": lib, "algorithm": alg,
                         "fitness_call": call,
                         "budget": problem["population_size"] * problem["num_generations"],
                         "P": problem["population_size"], "G": problem["num_generations"],
                         "total_s": time.perf_counter() - t0, **res})
    return {
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
        "device": f"{jax.devices()[0].device_kind} x{len(jax.devices())} ({jax.default_backend()})",
        "jax": jax.__version__,
        "versions": versions,
        "seeds": args.seeds,
        "dt": args.dt,
        "rows": rows,
        "differences": {lib: DIFFERENCES[lib] for lib in DIFFERENCES if lib in libraries},
    }


def _g(x) -> str:
    return "-" if x is None else f"{x:.3g}"


def format_table(report) -> str:
    libs = ", ".join(f"{k} {v}" if v else f"{k}: not installed"
                     for k, v in report["versions"].items())
    lines = [
        f"machine: {report['machine']}; device: {report['device']}; jax {report['jax']}",
        f"libraries: {libs}",
        f"{report['seeds']} seeds per solver; equal budgets of P x G evaluations; best fitness "
        f"median and IQR over the seeds; time = median wall time of one run (compile apart); "
        f"STSM dt = {report['dt']} s",
        "",
        "| problem | library | algorithm | fitness call | P x G | evals | best median | IQR "
        "(q25 - q75) | time/run s | compile s | all seeds in one call, s/run |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in report["rows"]:
        evals = "/".join(str(e) for e in r["evaluations"])
        differs = ""
        if not r.get("batched_matches", True):
            k = int(np.sum(~np.isclose(r["best"], r["batched_best"], rtol=1e-5, atol=1e-7)))
            differs = f" ({k}/{len(r['best'])} seeds differ)"
        lines.append(
            f"| {r['problem']} | {r['library']} | {r['algorithm']} | {r['fitness_call']} | "
            f"{r['P']} x {r['G']} | {evals} | {r['median']:.4g} | "
            f"{r['q25']:.4g} - {r['q75']:.4g} | {_g(r['time_s'])} | {_g(r['compile_s'])} | "
            f"{_g(r['batched_s_per_run'])}{differs} |"
        )
    missing = [k for k, v in report["versions"].items() if not v]
    for lib in missing:
        lines.append(f"| (all) | {lib} | - | not installed | | | | | | | |")
    if any(not r.get("batched_matches", True) for r in report["rows"]):
        lines += ["", "'seeds differ': ieho_jax's one-call batch (vmap over seeds) rounds float32 "
                  "differently from the one-seed runs (relative 1e-6 at the first update), which "
                  "the optimiser then amplifies; the sequential runs are the ones tabulated."]
    lines += ["", "What the peers do differently (sources of mealpy 3.0.3, pyswarms 1.3.0, "
              "evosax 0.3.2 in site-packages):"]
    for lib, items in report["differences"].items():
        state = "" if report["versions"].get(lib) else " (not installed)"
        lines.append(f"* {lib}{state}:")
        lines += [f"  - {item}" for item in items]
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--T", type=float, default=10.0, help="STSM horizon, s (paper: 63)")
    ap.add_argument("--dt", type=float, default=5e-3, help="STSM Euler step, s")
    ap.add_argument("--stsm-population-size", type=int, default=40)
    ap.add_argument("--stsm-num-generations", type=int, default=25)
    ap.add_argument("--no-stsm", action="store_true", help="skip the STSM problem")
    ap.add_argument("--population-size", type=int, default=50, help="benchmark functions' P")
    ap.add_argument("--num-generations", type=int, default=100, help="benchmark functions' G")
    ap.add_argument("--functions", nargs="*", default=list(PROBLEMS), choices=list(PROBLEMS))
    ap.add_argument("--dims", type=int, nargs="*", default=[3, 10])
    ap.add_argument("--libraries", nargs="+", default=list(LIBRARIES), choices=LIBRARIES)
    ap.add_argument("--algorithms", nargs="+", default=list(IEHO_JAX_ALGORITHMS),
                    choices=IEHO_JAX_ALGORITHMS, help="ieho_jax's algorithms")
    ap.add_argument("--json", help="also write the report to this JSON file")
    args = ap.parse_args(argv)
    for name in ("seeds", "stsm_population_size", "population_size"):
        if getattr(args, name) < (10 if "population" in name else 1):  # mealpy EHO: P >= 10
            ap.error(f"--{name.replace('_', '-')} is too small")
    if args.stsm_num_generations < 2 or args.num_generations < 2:
        ap.error("--num-generations and --stsm-num-generations must be >= 2")
    report = run_benchmark(args)
    print(format_table(report))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(report, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
