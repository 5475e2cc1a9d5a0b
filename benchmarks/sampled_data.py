"""Cost of sampled-data control (docs/model.md#sampled_data): time per simulated second of
``ieho_jax.evaluate`` for P candidates under four plant/controller layouts.

* ``euler-5ms``: the controller and the Euler plant at dt = 5 ms (the default loop);
* ``rk4-5ms``: the controller every 5 ms, the plant by RK4 at 5 ms (the hardware objective's
  tuning layout, with one sample of delay);
* ``euler-1ms/5ms``: the controller every 5 ms, the Euler plant at 1 ms (m = 5 plant steps per
  sample);
* ``rk4-1ms/5ms``: the controller every 5 ms, the plant by RK4 at 1 ms.

Each on one XLA device and on ``--devices`` host devices (a subprocess each, since XLA's
device count is fixed when JAX starts); compile time apart, ``block_until_ready``, best of R
runs with new gain values each (no recompilation). ``--layouts euler-5ms`` runs only the
default loop, with no sampled-data option, so the same script times an earlier version of the
package (``PYTHONPATH=<checkout> python benchmarks/sampled_data.py --layouts euler-5ms``).

Usage::

    python benchmarks/sampled_data.py          # P = 400, 63 s, on 1 and 2 devices
    python benchmarks/sampled_data.py --P 8 --T 0.5 --repeats 1 --devices 1   # smoke test
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

LAYOUTS = {
    "euler-5ms": {"dt": 5e-3},
    "rk4-5ms": {"dt": 5e-3, "control_dt": 5e-3, "integrator": "rk4", "delay": 1},
    "euler-1ms/5ms": {"dt": 1e-3, "control_dt": 5e-3},
    "rk4-1ms/5ms": {"dt": 1e-3, "control_dt": 5e-3, "integrator": "rk4", "delay": 1},
}


def measure(layouts, num, T, repeats) -> dict:
    """{layout: {compile_s, run_s, ms_per_sim_s, ns_per_robot_step, fitness0}} in this process."""
    import jax
    import numpy as np

    import ieho_jax

    rng = np.random.default_rng(0)
    gains = np.column_stack([rng.uniform(1, 30, num), rng.uniform(1, 30, num),
                             rng.uniform(0, 1, num)])
    gains[0] = (23.740, 16.843, 4.889e-4)
    out = {}
    for name in layouts:
        opts = LAYOUTS[name]
        t0 = time.perf_counter()
        m = jax.block_until_ready(ieho_jax.evaluate(gains, T=T, **opts))
        first = time.perf_counter() - t0
        runs = []
        for i in range(repeats):
            g = gains * (1.0 + 1e-3 * (i + 1))
            t0 = time.perf_counter()
            jax.block_until_ready(ieho_jax.evaluate(g, T=T, **opts))
            runs.append(time.perf_counter() - t0)
        best = min(runs)
        steps = round(T / opts["dt"])
        out[name] = {"compile_s": max(first - best, 0.0), "run_s": best,
                     "ms_per_sim_s": 1e3 * best / T,
                     "ns_per_robot_step": 1e9 * best / (steps * num),
                     "fitness0": float(m.fitness[0])}
    return {"device": f"{jax.devices()[0].device_kind} x{len(jax.devices())}",
            "num_devices": len(jax.devices()), "results": out}


def _subprocess(devices, layouts, num, T, repeats) -> dict:
    env = dict(os.environ)
    flags = env.get("XLA_FLAGS", "")
    env["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={devices}".strip()
    cmd = [sys.executable, os.path.abspath(__file__), "--inner", "--layouts", *layouts,
           "--P", str(num), "--T", str(T), "--repeats", str(repeats)]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
    return json.loads(proc.stdout.strip().splitlines()[-1])


def format_table(report) -> str:
    lines = [f"P = {report['P']}, T = {report['T']:g} s, best of {report['repeats']}",
             "| layout | devices | compile s | run s | ms per simulated s | ns per robot-step | "
             "vs euler-5ms |", "|---|---|---|---|---|---|---|"]
    for run in report["runs"]:
        base = run["results"].get("euler-5ms", {}).get("run_s")
        for name, r in run["results"].items():
            ratio = f"{r['run_s'] / base:.2f}" if base else "-"
            lines.append(f"| {name} | {run['num_devices']} | {r['compile_s']:.2f} | "
                         f"{r['run_s']:.4f} | {r['ms_per_sim_s']:.3f} | "
                         f"{r['ns_per_robot_step']:.1f} | {ratio} |")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--layouts", nargs="+", default=list(LAYOUTS), choices=list(LAYOUTS))
    ap.add_argument("--P", type=int, default=400)
    ap.add_argument("--T", type=float, default=63.0)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--devices", type=int, nargs="+", default=[1, 2],
                    help="host device counts to measure (one subprocess each)")
    ap.add_argument("--json", help="also write the report to this JSON file")
    ap.add_argument("--inner", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.inner:
        print(json.dumps(measure(args.layouts, args.P, args.T, args.repeats)))
        return 0
    report = {"P": args.P, "T": args.T, "repeats": args.repeats,
              "runs": [_subprocess(d, args.layouts, args.P, args.T, args.repeats)
                       for d in args.devices]}
    print(format_table(report))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(report, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
