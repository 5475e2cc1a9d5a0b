"""Large batches: ns per robot-step by population, device count, realisations and seeds.

Each device count runs in its own subprocess with
``XLA_FLAGS=--xla_force_host_platform_device_count=N`` (XLA fixes the device count when JAX
starts). The population is split over the devices (``ieho_jax.sharding``); on a CPU each
forced host device is one more thread, so the speed-up is bounded by the physical cores: on
a 2-core machine 4 devices oversubscribe the cores and cannot beat 2.

Measured in each child, compile time apart (ahead-of-time ``lower().compile()``, one warm-up
call), every timed call ended by ``block_until_ready``, the median of ``--repeats`` calls
taken in interleaved order (A B C, C B A, ...) so that a change of machine load hits every
variant alike; wall time and process CPU time (all threads) are both reported, CPU time
being the steadier on a shared machine:

1. **populations**: the compiled rollout of ``evaluate()`` (scenario 1, paper objective, no
   noise) of P = 400 ... 409,600 (x4) candidates over ``--steps`` steps, split over the
   devices: ns per robot-step (time / (P x N));
2. **robust batches P x K**: the robust objective's fitness (K noise, disturbance and model
   realisations) for K = 1, 8, 32 against one rollout of the same P candidates (the
   realistic fitness) in the same process: ns per robot-step (time / (P x K x N)) and the
   K-cost ratio time(K) / (K x time(one rollout)), for the default realisation blocks
   (:func:`ieho_jax.sim.ensemble.realisations_per_block`) and for all K realisations
   ``vmap``-ed at once (``block = K``, how every robust fitness ran before);
3. **seed-batched runs**: S seeds of one IEHO tune in one compiled, seed-vmapped call (the
   engine's batched runs, as ``compare`` uses them): ns per robot-step (run time /
   (S x P x G x N)).

Usage::

    python benchmarks/scaling.py                           # everything, 1 and 2 devices
    python benchmarks/scaling.py --sizes 400,1600 --steps 100 --repeats 2 --ks 1,4 \\
        --seeds 1,2 --counts 1                             # quick
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

SIZES = (400, 1600, 6400, 25_600, 102_400, 409_600)
KS = (1, 8, 32)
ROBUST_SIZES = (400, 4096)
SEEDS = (1, 4, 16)


def _ints(text: str) -> list[int]:
    return [int(v) for v in text.split(",") if v]


def _timed(programs: dict, args: dict, repeats: int) -> dict:
    """{name: (median wall s, median CPU s)} of compiled programs called with ``args``,
    interleaved: every repeat calls each program once, in alternating order."""
    import jax

    names = list(programs)
    for name in names:
        jax.block_until_ready(programs[name](*args[name]))  # warm-up
    wall = {n: [] for n in names}
    cpu = {n: [] for n in names}
    for r in range(repeats):
        for name in names if r % 2 == 0 else names[::-1]:
            w0, c0 = time.perf_counter(), time.process_time()
            jax.block_until_ready(programs[name](*args[name]))
            cpu[name].append(time.process_time() - c0)
            wall[name].append(time.perf_counter() - w0)
    return {n: (statistics.median(wall[n]), statistics.median(cpu[n])) for n in names}


def _compile(fn, *args):
    import jax

    start = time.perf_counter()
    program = jax.jit(fn).lower(*args).compile()
    return program, time.perf_counter() - start


def _values(task, size: int):
    """``size`` candidates uniform in the task's box (float32, key 0)."""
    import jax
    import jax.numpy as jnp

    from ieho_jax.optimizers.base import uniform_population

    lower, upper = (jnp.asarray(b, jnp.float32) for b in task.box)
    return uniform_population(jax.random.key(0), lower, upper, size)


def measure_populations(cfg: dict) -> list[dict]:
    """The compiled rollout of ``evaluate()`` (scenario 1, paper objective, no noise) for each
    population size, the population split over the devices: compile s, wall and CPU ns per
    robot-step (the program alone: evaluate()'s Python checks would dominate small calls)."""
    import jax

    from ieho_jax.sharding import population_mesh, population_sharding
    from ieho_jax.sim.rollout import rollout
    from ieho_jax.sim.task import make_task

    steps, rows = cfg["steps"], []
    task = make_task(scenario="scenario1", T=steps * 5e-3)
    model, n, params = task.model, task.num_steps(), task.params()
    mesh = population_mesh(None)
    key = jax.random.key(1)

    def fitness(v, p, k):
        return rollout(v, p, model, n, k, noisy=False)[0].fitness

    for size in cfg["sizes"]:
        values = _values(task, size)
        if mesh is not None:
            values = jax.device_put(values, population_sharding(mesh, 2))
        program, compile_s = _compile(fitness, values, params, key)
        wall, cpu = _timed({"eval": program}, {"eval": (values, params, key)},
                           cfg["repeats"])["eval"]
        work = size * n
        rows.append({"population": size, "steps": n, "compile_s": compile_s,
                     "wall_s": wall, "cpu_s": cpu, "wall_ns": wall / work * 1e9,
                     "cpu_ns": cpu / work * 1e9})
        print(f"  P={size}: {wall / work * 1e9:.1f} ns wall, {cpu / work * 1e9:.1f} ns CPU",
              file=sys.stderr, flush=True)
    return rows


def measure_robust(cfg: dict) -> list[dict]:
    """The robust fitness of P x K rollouts (default blocks and one vmap of all K) against one
    rollout of P (the realistic fitness), all in one interleaved timing per P."""
    import jax

    from ieho_jax.sharding import constrain_population, population_mesh
    from ieho_jax.sim import ensemble as ens
    from ieho_jax.sim.objectives import single_rollout_fitness
    from ieho_jax.sim.task import make_task

    steps, rows = cfg["steps"], []
    task = make_task(objective="robust", T=steps * 5e-3)
    model, n, params = task.model, task.num_steps(), task.params()
    ranges = task.objective.ensemble.ranges
    mesh = population_mesh(None)
    key = jax.random.key(1)

    def one(k, v, p):
        return single_rollout_fitness(k, constrain_population(v, mesh), p, model, n)

    def robust(num, block):
        def fn(k, v, p):
            return ens.ensemble_fitness(k, constrain_population(v, mesh), p, model, n,
                                        num=num, ranges=ranges, risk="mean", cvar_alpha=0.2,
                                        block=block)
        return fn

    for size in cfg["robust_sizes"]:
        values = _values(task, size)
        programs, compile_s = {}, {}
        programs["one"], compile_s["one"] = _compile(one, key, values, params)
        for num in cfg["ks"]:
            default = ens.realisations_per_block(num, size)
            programs[(num, "blocks")], compile_s[(num, "blocks")] = _compile(
                robust(num, None), key, values, params)
            if default < num:  # the vmap of all K, as before: for the before/after ratio
                programs[(num, "vmap")], compile_s[(num, "vmap")] = _compile(
                    robust(num, num), key, values, params)
        res = _timed(programs, {name: (key, values, params) for name in programs},
                     cfg["repeats"])
        base_wall, base_cpu = res["one"]
        rows.append({"population": size, "K": 0, "layout": "one rollout", "block": None,
                     "steps": n, "compile_s": compile_s["one"], "wall_s": base_wall,
                     "cpu_s": base_cpu, "wall_ns": base_wall / (size * n) * 1e9,
                     "cpu_ns": base_cpu / (size * n) * 1e9, "ratio_wall": 1.0,
                     "ratio_cpu": 1.0})
        for name, (wall, cpu) in res.items():
            if name == "one":
                continue
            num, layout = name
            work = size * num * n
            block = ens.realisations_per_block(num, size) if layout == "blocks" else num
            rows.append({"population": size, "K": num, "layout": layout, "block": block,
                         "steps": n, "compile_s": compile_s[name], "wall_s": wall,
                         "cpu_s": cpu, "wall_ns": wall / work * 1e9, "cpu_ns": cpu / work * 1e9,
                         "ratio_wall": wall / (num * base_wall),
                         "ratio_cpu": cpu / (num * base_cpu)})
            print(f"  P={size} K={num} {layout}: ratio {rows[-1]['ratio_cpu']:.2f} (CPU)",
                  file=sys.stderr, flush=True)
    return rows


def measure_seeds(cfg: dict) -> list[dict]:
    """S seeds of one IEHO tune in one seed-vmapped call (engine.run_generations)."""
    import warnings

    import jax
    import jax.numpy as jnp

    from ieho_jax.sim.task import make_task
    from ieho_jax.tuning import engine

    steps, rows = cfg["steps"], []
    task = make_task(T=steps * 5e-3)
    size, generations = cfg["seed_population"], cfg["seed_generations"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        plan = engine.plan_strategy("ieho", task, size, generations)
    for seeds in cfg["seeds"]:
        keys = jnp.stack([jax.random.key(s) for s in range(seeds)])
        runs, compile_s = [], 0.0
        for _ in range(cfg["repeats"] + 1):  # the first run compiles (and is dropped)
            c0 = time.process_time()
            _, _, comp, run_s = engine.run_generations(plan, keys)
            runs.append((run_s, time.process_time() - c0))
            compile_s += comp
        wall = statistics.median(r[0] for r in runs[1:])
        cpu = statistics.median(r[1] for r in runs[1:])
        work = seeds * plan.population_size * plan.num_generations * plan.num_steps
        rows.append({"seeds": seeds, "population": plan.population_size,
                     "generations": plan.num_generations, "steps": plan.num_steps,
                     "compile_s": compile_s, "wall_s": wall, "cpu_s": cpu,
                     "wall_ns": wall / work * 1e9, "cpu_ns": cpu / work * 1e9})
        print(f"  S={seeds}: {wall / work * 1e9:.1f} ns wall", file=sys.stderr, flush=True)
    return rows


def child(cfg: dict) -> dict:
    import jax

    out = {"devices": len(jax.devices()), "device": jax.devices()[0].device_kind}
    if cfg["sizes"]:
        out["populations"] = measure_populations(cfg)
    if cfg["ks"] and cfg["robust_sizes"]:
        out["robust"] = measure_robust(cfg)
    if cfg["seeds"]:
        out["seeds"] = measure_seeds(cfg)
    return out


def run_child(count: int, cfg: dict) -> dict:
    env = dict(os.environ, XLA_FLAGS=f"--xla_force_host_platform_device_count={count}")
    proc = subprocess.run([sys.executable, os.path.abspath(__file__), "--child",
                           json.dumps(cfg)], env=env, stdout=subprocess.PIPE, text=True,
                          timeout=3600)
    if proc.returncode != 0:
        raise RuntimeError(f"{count} device(s) failed (exit {proc.returncode})")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _load() -> str:
    try:
        return "load average %.1f %.1f %.1f" % os.getloadavg()
    except OSError:
        return "load average unknown"


def _table(rows: list[dict], section: str, header: list[str], cells) -> list[str]:
    """The Markdown table of every row's ``section`` entries (none: no table);
    ``cells(row, entry)`` gives one line's cells."""
    if not any(section in r for r in rows):
        return []
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for r in rows:
        for p in r.get(section, []):
            lines.append("| " + " | ".join(cells(r, p)) + " |")
    return lines + [""]


def _robust_cells(r: dict, p: dict) -> list[str]:
    layout = p["layout"] if p["block"] is None else f"{p['layout']} ({p['block']})"
    return [f"{p['population']:,}", f"{p['K'] or '-'}", layout, f"{r['devices']}",
            f"{p['wall_s']:.4g}", f"{p['wall_ns']:.1f}", f"{p['cpu_ns']:.1f}",
            f"{p['ratio_wall']:.2f}", f"{p['ratio_cpu']:.2f}"]


def markdown(rows: list[dict], cfg: dict, load_before: str, load_after: str) -> str:
    lines = [f"{os.cpu_count()} CPU core(s); {load_before} before, {load_after} after; "
             f"N = {cfg['steps']} steps at dt = 5 ms; median of {cfg['repeats']} interleaved "
             "calls, compile apart; ns per robot-step (wall / process CPU time)", ""]
    ns = ["ns / robot-step (wall)", "ns / robot-step (CPU)"]
    lines += _table(rows, "populations", ["P", "devices", "compile s", "run s", *ns],
                    lambda r, p: [f"{p['population']:,}", f"{r['devices']}",
                                  f"{p['compile_s']:.2f}", f"{p['wall_s']:.4g}",
                                  f"{p['wall_ns']:.1f}", f"{p['cpu_ns']:.1f}"])
    lines += _table(rows, "robust", ["P", "K", "layout (realisations per block)", "devices",
                                     "run s", *ns, "time / (K x one) wall", "CPU"],
                    _robust_cells)
    lines += _table(rows, "seeds", ["seeds S", "P", "G", "devices", "compile s", "run s", *ns],
                    lambda r, p: [f"{p['seeds']}", f"{p['population']}", f"{p['generations']}",
                                  f"{r['devices']}", f"{p['compile_s']:.2f}",
                                  f"{p['wall_s']:.4g}", f"{p['wall_ns']:.1f}",
                                  f"{p['cpu_ns']:.1f}"])
    return "\n".join(lines)


def parse(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--counts", type=_ints, default=[1, 2], help="device counts (1,2)")
    p.add_argument("--sizes", type=_ints, default=list(SIZES),
                   help="rollout populations (400 ... 409600, x4); empty: skip")
    p.add_argument("--steps", type=int, default=200, help="rollout steps N (200)")
    p.add_argument("--repeats", type=int, default=5, help="timed calls, median of (5)")
    p.add_argument("--ks", type=_ints, default=list(KS), help="realisations K (1,8,32)")
    p.add_argument("--robust-sizes", type=_ints, default=list(ROBUST_SIZES),
                   help="populations of the robust batches (400,4096)")
    p.add_argument("--seeds", type=_ints, default=list(SEEDS),
                   help="seed counts of the batched runs (1,4,16); empty: skip")
    p.add_argument("--seed-population", type=int, default=400)
    p.add_argument("--seed-generations", type=int, default=4)
    p.add_argument("--json", metavar="PATH", help="also write the rows as JSON")
    p.add_argument("--child", help=argparse.SUPPRESS)
    return p.parse_args(argv)


def main(argv=None) -> int:
    args = parse(argv)
    if args.child:  # a measuring child: one JSON line on stdout
        print(json.dumps(child(json.loads(args.child))))
        return 0
    cfg = {"sizes": args.sizes, "steps": args.steps, "repeats": args.repeats, "ks": args.ks,
           "robust_sizes": args.robust_sizes, "seeds": args.seeds,
           "seed_population": args.seed_population, "seed_generations": args.seed_generations}
    load_before = _load()
    rows = []
    for c in args.counts:
        t0 = time.perf_counter()
        rows.append(run_child(c, cfg))
        print(f"{c} device(s) done in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    print(markdown(rows, cfg, load_before, _load()))
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"config": cfg, "rows": rows}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
