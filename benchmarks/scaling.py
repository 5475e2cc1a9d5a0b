"""Scaling over devices: evaluate() throughput and one small tune on 1, 2, 4 host devices.

Each device count runs in its own subprocess with
``XLA_FLAGS=--xla_force_host_platform_device_count=N`` (XLA fixes the device count when JAX
starts). The population is split over the devices (``ieho_jax.sharding``); on a CPU each
forced host device is one more thread, so the speed-up is bounded by the physical cores: on
a 2-core machine 4 devices oversubscribe the cores and cannot beat 2.

Reported per device count: evaluate() compile time, best-of-R run time and robot-steps per
second (P candidates x N steps / run time); and a small ``tune`` (compile and generation
time, best fitness, which should agree across device counts up to float rounding).

Usage::

    python benchmarks/scaling.py                          # P = 256, 10 s at 5 ms, 1/2/4 devices
    python benchmarks/scaling.py --population 64 --T 2    # quicker
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

CHILD = r"""
import json, sys, time
import jax, numpy as np
import ieho_jax
cfg = json.loads(sys.argv[1])
P, T, dt, R = cfg["population"], cfg["T"], cfg["dt"], cfg["repeats"]
rng = np.random.default_rng(0)
gains = np.column_stack([rng.uniform(1, 30, P), rng.uniform(1, 30, P), rng.uniform(0, 1, P)])
t0 = time.perf_counter()
m = ieho_jax.evaluate(gains, "scenario1", dt, T=T)
jax.block_until_ready(m.fitness)
first = time.perf_counter() - t0
runs = []
for _ in range(R):
    t0 = time.perf_counter()
    jax.block_until_ready(ieho_jax.evaluate(gains, "scenario1", dt, T=T).fitness)
    runs.append(time.perf_counter() - t0)
best = min(runs)
steps = int(round(T / dt))
r = ieho_jax.tune("ieho", population_size=cfg["tune_population"],
                  num_generations=cfg["tune_generations"], num_clans=cfg["tune_clans"],
                  T=T, dt=cfg["tune_dt"], eval_dt=cfg["tune_dt"], seed=0)
print(json.dumps({
    "devices": len(jax.devices()), "eval_compile_s": first - best, "eval_run_s": best,
    "steps_per_s": P * steps / best, "fitness0": float(np.asarray(m.fitness)[0]),
    "tune_devices": r.num_devices, "tune_compile_s": r.compile_time_s,
    "tune_run_s": r.run_time_s, "tune_best": r.best_fitness,
}))
"""


def run_child(count: int, cfg: dict) -> dict:
    env = dict(os.environ, XLA_FLAGS=f"--xla_force_host_platform_device_count={count}")
    proc = subprocess.run([sys.executable, "-c", CHILD, json.dumps(cfg)], env=env,
                          capture_output=True, text=True, timeout=1800)
    if proc.returncode != 0:
        raise RuntimeError(f"{count} device(s) failed:\n{proc.stderr[-3000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--counts", default="1,2,4", help="device counts (default 1,2,4)")
    p.add_argument("--population", type=int, default=256, help="evaluate() candidates (256)")
    p.add_argument("--T", type=float, default=10.0, help="horizon, s (10)")
    p.add_argument("--dt", type=float, default=5e-3, help="evaluate() step, s (0.005)")
    p.add_argument("--repeats", type=int, default=3, help="timed evaluate() runs, best of (3)")
    p.add_argument("--tune-population", type=int, default=32)
    p.add_argument("--tune-generations", type=int, default=4)
    p.add_argument("--tune-clans", type=int, default=8)
    p.add_argument("--tune-dt", type=float, default=1e-2)
    p.add_argument("--json", action="store_true", help="print the rows as JSON too")
    args = p.parse_args(argv)
    counts = [int(c) for c in args.counts.split(",") if c]
    cfg = {"population": args.population, "T": args.T, "dt": args.dt, "repeats": args.repeats,
           "tune_population": args.tune_population, "tune_generations": args.tune_generations,
           "tune_clans": args.tune_clans, "tune_dt": args.tune_dt}
    rows = []
    for c in counts:
        t0 = time.perf_counter()
        rows.append(run_child(c, cfg))
        print(f"{c} device(s) done in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    base = rows[0]["steps_per_s"]
    steps = int(round(args.T / args.dt))
    over = max(counts) > (os.cpu_count() or 1)
    print(f"evaluate(): P = {args.population}, N = {steps} steps (T = {args.T:g} s, dt = "
          f"{args.dt:g} s), best of {args.repeats}; tune: IEHO P = {args.tune_population}, "
          f"G = {args.tune_generations}, dt = {args.tune_dt:g} s; {os.cpu_count()} CPU core(s)"
          f"{' (more devices than cores oversubscribe them)' if over else ''}\n")
    print("| devices | eval compile s | eval run s | robot-steps/s | speed-up | "
          "tune compile s | tune generations s | tune best fitness |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['devices']} | {r['eval_compile_s']:.2f} | {r['eval_run_s']:.4f} | "
              f"{r['steps_per_s']:.3g} | {r['steps_per_s'] / base:.2f}x | "
              f"{r['tune_compile_s']:.2f} | {r['tune_run_s']:.3f} | {r['tune_best']:.6g} |")
    if args.json:
        print(json.dumps(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
