"""Wall time of whole tuning runs: the paper's IEHO run and the four-algorithm comparison.

The run is the paper's (Table 3): P = 400 gain sets, G = 60 generations, fitness ISE_x + ISE_y
(eq. 28, ``evaluate``'s fitness) of a 63 s ``scenario1`` rollout at dt = 5e-3 s, computed by the
pure ``ieho_jax.sim.rollout.rollout`` inside ``make_run``: one jitted ``lax.scan`` over generations
(the rollout parameters are passed as traced ``data``, so nothing is baked into the program).
For each algorithm (ieho, eho, pso, gwo) it measures, on the current device:

* one run: compile time = first call - second call (different seeds, ``block_until_ready``),
  run time = median over the sequential calls after the first;
* S seeds (default 32) batched: ONE compiled call, ``vmap`` over keys (compile timed apart with
  ``jit(...).lower(...).compile()``, then the compiled executable run once);
* S sequential runs of the same compiled single-seed run (their best fitness must equal the
  batched one seed by seed);
* optimiser overhead: the same run with a trivial fitness (sum of squares), best of 5, as a
  share of a full run: the time of the generations' ask/tell alone.

With more than one device (``--host-devices N`` on a CPU: a subprocess with
``XLA_FLAGS=--xla_force_host_platform_device_count=N``, fixed when JAX starts) the population is
split over the devices with ``ieho_jax.sharding.constrain_population`` inside the fitness.

Usage::

    python benchmarks/full_run.py                   # P 400, G 60, 63 s, 32 seeds, 4 algorithms
    python benchmarks/full_run.py --host-devices 2  # ... and again on 2 host devices
    python benchmarks/full_run.py --population-size 16 --num-generations 3 --T 0.5 --seeds 2 \\
        --algorithms ieho pso                       # smoke test (seconds)

On a loaded 2-core CPU the full default run took 70 minutes (~12 s per run and algorithm).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time

ALGORITHMS = ("ieho", "eho", "pso", "gwo")
LOWER = (0.01, 0.01, 0.0)  # k1, lambda, k2 (docs/model.md#search_space)
UPPER = (30.0, 30.0, 1.0)
SCENARIO = "scenario1"


def num_clans_for(population_size: int) -> int:
    """Table 3's clan size of 8 (400 / 50) where it divides P, else the nearest divisor."""
    divisors = [c for c in range(1, population_size // 2 + 1) if population_size % c == 0]
    return min(divisors, key=lambda c: (abs(c - population_size / 8), c))


def _strategy(name, population_size, num_generations):
    from ieho_jax.optimizers import get_optimizer

    static = {"num_clans": num_clans_for(population_size)} if name in ("ieho", "eho") else {}
    return get_optimizer(name, population_size, 3, num_generations=num_generations, **static)


def _block(tree):
    import jax

    return jax.block_until_ready(tree)


def measure_algorithm(name, population_size, num_generations, num_steps, dt, seeds,
                      sequential_seeds, mesh):
    """Timings of one algorithm in this process (see the module docstring)."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    import ieho_jax
    from ieho_jax.optimizers import make_run
    from ieho_jax.sharding import constrain_population
    from ieho_jax.sim.rollout import rollout

    task = ieho_jax.make_task(dt=dt, scenario=SCENARIO)
    data, model = task.params(), task.model

    def fitness(population, params):  # (P, 3) -> (P,), evaluate()'s fitness
        population = constrain_population(population, mesh)
        return rollout(population, params, model, num_steps)[0].fitness

    def trivial(population, params):  # the optimiser alone: sum of squares
        return jnp.sum(constrain_population(population, mesh) ** 2, axis=-1)

    strategy = _strategy(name, population_size, num_generations)
    hp = strategy.default_params
    lower, upper = np.asarray(LOWER), np.asarray(UPPER)
    g = num_generations

    # --- sequential single-seed runs: call 0 compiles, calls 1.. are pure run time
    single = make_run(fitness, strategy, fitness_takes_data=True)
    times, best_seq = [], []
    for s in range(max(sequential_seeds, 2)):
        t0 = time.perf_counter()
        carry = single.init(jax.random.key(s), lower, upper, hp)
        carry, _ = single.run_chunk(carry, hp, g, data)
        _block(carry)
        times.append(time.perf_counter() - t0)
        if s < sequential_seeds:
            best_seq.append(float(carry.state.best_fitness))
        evaluations = int(carry.state.generation) * population_size
    run_times = times[1:]
    run_s = float(np.median(run_times))
    compile_s = max(times[0] - times[1], 0.0)
    # the first K sequential runs, compile excluded, scaled to S seeds when K < S
    sequential_s = (float(np.sum(times[:sequential_seeds])) - compile_s) * seeds / sequential_seeds

    # --- S seeds batched: one compiled call (compile timed apart, AOT)
    batched = make_run(fitness, strategy, batched=True, fitness_takes_data=True)
    keys = jnp.stack([jax.random.key(s) for s in range(seeds)])
    carry = _block(batched.init(keys, lower, upper, hp))
    t0 = time.perf_counter()
    compiled = jax.jit(lambda c, h, d: batched.run_chunk(c, h, g, d)).lower(
        carry, hp, data).compile()
    batched_compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    out, _ = _block(compiled(carry, hp, data))
    batched_s = time.perf_counter() - t0
    best_batched = np.asarray(out.state.best_fitness, dtype=float)
    diff = float(np.max(np.abs(best_batched[:sequential_seeds] - np.asarray(best_seq))))

    # --- optimiser overhead: the same run with a trivial fitness (best of 5)
    cheap = make_run(trivial, strategy, fitness_takes_data=True)
    cheap_times = []
    for s in range(6):
        t0 = time.perf_counter()
        c = cheap.init(jax.random.key(1000 + s), lower, upper, hp)
        c, _ = cheap.run_chunk(c, hp, g, data)
        _block(c)
        cheap_times.append(time.perf_counter() - t0)
    ask_tell_s = min(cheap_times[1:])

    return {
        "algorithm": name,
        "compile_s": compile_s,
        "run_s": run_s,
        "run_s_min": float(np.min(run_times)),
        "evaluations": evaluations,
        "seeds": seeds,
        "batched_compile_s": batched_compile_s,
        "batched_s": batched_s,
        "batched_s_per_seed": batched_s / seeds,
        "sequential_seeds_timed": sequential_seeds,
        "sequential_s": sequential_s,
        "sequential_extrapolated": sequential_seeds < seeds,
        "speedup_batched": sequential_s / batched_s,
        "ask_tell_ms_per_generation": 1e3 * ask_tell_s / g,
        "generation_ms": 1e3 * run_s / g,
        "overhead_pct": 100.0 * ask_tell_s / run_s,
        "best_fitness_median": float(np.median(best_batched)),
        "best_fitness_min": float(np.min(best_batched)),
        "best_batched": best_batched[:sequential_seeds].tolist(),
        "best_sequential": best_seq,
        "batched_vs_sequential_max_abs_diff": diff,
    }


def measure(algorithms, population_size, num_generations, T, dt, seeds, sequential_seeds):
    """The report of this process's devices (run in a subprocess per device count)."""
    import jax

    from ieho_jax.sharding import population_mesh
    from ieho_jax.sim.task import num_steps_for

    num_steps = num_steps_for(T, dt)
    devices = jax.devices()
    mesh = population_mesh()
    note = ""
    if mesh is not None and population_size % mesh.size:
        mesh, note = None, f"P = {population_size} not divisible by {len(devices)} devices: unsplit"
    rows = [
        measure_algorithm(a, population_size, num_generations, num_steps, dt, seeds,
                          sequential_seeds, mesh)
        for a in algorithms
    ]
    return {
        "device": f"{devices[0].device_kind} ({jax.default_backend()})",
        "num_devices": len(devices),
        "population_split": mesh is not None,
        "note": note,
        "rows": rows,
    }


def _subprocess(host_devices, args):
    env = dict(os.environ)
    if host_devices is not None:
        flags = env.get("XLA_FLAGS", "")
        env["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={host_devices}".strip()
    cmd = [sys.executable, os.path.abspath(__file__), "--worker",
           "--population-size", str(args.population_size),
           "--num-generations", str(args.num_generations), "--T", str(args.T), "--dt", str(args.dt),
           "--seeds", str(args.seeds), "--sequential-seeds", str(args.sequential_seeds),
           "--algorithms", *args.algorithms]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"worker failed ({host_devices} host devices):\n{proc.stderr}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def run_benchmark(args):
    runs = [_subprocess(None, args)]  # the current device(s), as JAX starts by default
    if args.host_devices > 1:
        runs.append(_subprocess(args.host_devices, args))
    import jax

    return {
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
        "jax": jax.__version__,
        "population_size": args.population_size,
        "num_generations": args.num_generations,
        "T": args.T,
        "dt": args.dt,
        "num_steps": int(round(args.T / args.dt)),
        "scenario": SCENARIO,
        "seeds": args.seeds,
        "runs": runs,
    }


def _g(x) -> str:
    """A time with three significant digits."""
    return f"{x:.3g}"


def format_table(report) -> str:
    s = report["seeds"]
    lines = [
        f"machine: {report['machine']}; jax {report['jax']}",
        f"P = {report['population_size']}, G = {report['num_generations']}, "
        f"{report['T']} s at dt = {report['dt']} s ({report['num_steps']} steps), "
        f"{report['scenario']}, fitness ISE_x + ISE_y; "
        f"{report['population_size'] * report['num_generations']} evaluations per run",
    ]
    for run in report["runs"]:
        split = "population split over devices" if run["population_split"] else "one device"
        note = f"; {run['note']}" if run["note"] else ""
        lines += [
            "",
            f"device: {run['device']} x{run['num_devices']} ({split}){note}",
            "",
            f"| algorithm | compile s | run s | evals | {s} seeds batched: compile s | run s | "
            f"s/seed | {s} sequential s | batched speed-up | ask/tell ms/gen | generation ms | "
            f"overhead % | best median (min) | batched = sequential |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for r in run["rows"]:
            seq = _g(r["sequential_s"])
            if r["sequential_extrapolated"]:
                seq += f" (from {r['sequential_seeds_timed']})"
            tol = 1e-6 * max(1.0, abs(r["best_fitness_median"]))
            diff = r["batched_vs_sequential_max_abs_diff"]
            same = "yes" if diff <= tol else f"max abs diff {diff:.2g}"
            lines.append(
                f"| {r['algorithm']} | {_g(r['compile_s'])} | {_g(r['run_s'])} | "
                f"{r['evaluations']} | {_g(r['batched_compile_s'])} | {_g(r['batched_s'])} | "
                f"{_g(r['batched_s_per_seed'])} | {seq} | {r['speedup_batched']:.2f} | "
                f"{_g(r['ask_tell_ms_per_generation'])} | {_g(r['generation_ms'])} | "
                f"{r['overhead_pct']:.2g} | "
                f"{r['best_fitness_median']:.5f} ({r['best_fitness_min']:.5f}) | {same} |"
            )
        total_seq = sum(r["sequential_s"] for r in run["rows"])
        total_bat = sum(r["batched_s"] + r["batched_compile_s"] for r in run["rows"])
        lines.append(
            f"\n{len(run['rows'])}-algorithm comparison, {s} seeds each: "
            f"batched {_g(total_bat)} s (compile included) vs sequential {_g(total_seq)} s "
            f"(compile excluded)"
        )
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--population-size", type=int, default=400)
    ap.add_argument("--num-generations", type=int, default=60)
    ap.add_argument("--T", type=float, default=63.0, help="horizon, s")
    ap.add_argument("--dt", type=float, default=5e-3)
    ap.add_argument("--seeds", type=int, default=32, help="seeds batched in one call")
    ap.add_argument("--sequential-seeds", type=int, default=None,
                    help="seeds run sequentially (default: all; fewer: time extrapolated)")
    ap.add_argument("--algorithms", nargs="+", default=list(ALGORITHMS), choices=ALGORITHMS)
    ap.add_argument("--host-devices", type=int, default=1,
                    help="also measure with this many XLA host devices (CPU; default: only the "
                         "current device)")
    ap.add_argument("--json", help="also write the report to this JSON file")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.sequential_seeds is None:
        args.sequential_seeds = args.seeds
    if not 1 <= args.sequential_seeds <= args.seeds:
        ap.error("--sequential-seeds must be between 1 and --seeds")
    if args.worker:
        print(json.dumps(measure(args.algorithms, args.population_size, args.num_generations,
                                 args.T, args.dt, args.seeds, args.sequential_seeds)))
        return 0
    report = run_benchmark(args)
    print(format_table(report))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(report, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
