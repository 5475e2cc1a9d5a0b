"""Robot-steps per second of ``ieho_jax.evaluate`` against NumPy and per-candidate baselines.

Measured in one run on one machine:

* ``evaluate()`` of P candidates (compile time apart, ``block_until_ready``, best of R runs),
  on one XLA device and on one host device per core (``--host-devices``, a subprocess each,
  because XLA's device count is fixed when JAX starts);
* (a) the same model vectorised over the population in NumPy, a Python loop over time;
* (b) a per-candidate loop, as mealpy- or NiaPy-style libraries call a fitness once per
  candidate, in two forms: (b1) the NumPy model called with one candidate (what a user who
  wrote the model in NumPy passes to such a library) and (b2) the fastest per-candidate form,
  plain Python floats with ``math`` (both timed on a few candidates, extrapolated to P).

Usage::

    python benchmarks/rollout_throughput.py                  # P = 50, 400, 3200; 63 s at 5 ms
    python benchmarks/rollout_throughput.py --populations 8 --T 0.5 --repeats 1   # smoke test
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))


def measure_jax(populations, dt, T, repeats):
    """{P: (compile_s, best_run_s, fitness of candidate 0)} for evaluate() in this process."""
    import jax
    import numpy as np

    import ieho_jax

    traces = {"evaluate_jit": 0}

    def count(event, duration, **info):  # JAX reports every trace of a jitted function
        if event == "/jax/core/compile/jaxpr_trace_duration" and info.get("fun_name") in traces:
            traces[info["fun_name"]] += 1

    jax.monitoring.register_event_duration_secs_listener(count)

    def trace_count() -> int:
        return traces["evaluate_jit"]

    out = {}
    rng = np.random.default_rng(0)
    for num in populations:
        gains = np.column_stack(
            [rng.uniform(1, 30, num), rng.uniform(1, 30, num), rng.uniform(0, 1, num)]
        )
        gains[0] = (23.740, 16.843, 4.889e-4)
        before = trace_count()
        t0 = time.perf_counter()
        m = ieho_jax.evaluate(gains, dt=dt, T=T)
        jax.block_until_ready(m)
        first = time.perf_counter() - t0
        assert trace_count() == before + 1
        runs = []
        for i in range(repeats):
            g = gains * (1.0 + 1e-3 * (i + 1))  # new values: must not recompile
            t0 = time.perf_counter()
            jax.block_until_ready(ieho_jax.evaluate(g, dt=dt, T=T))
            runs.append(time.perf_counter() - t0)
        assert trace_count() == before + 1, "evaluate recompiled for new gain values"
        best = min(runs)
        out[num] = {
            "compile_s": max(first - best, 0.0),
            "run_s": best,
            "fitness0": float(m.fitness[0]),
        }
    return {
        "device": f"{jax.devices()[0].device_kind} x{len(jax.devices())} ({jax.default_backend()})",
        "num_devices": len(jax.devices()),
        "results": out,
    }


def _jax_subprocess(host_devices, populations, dt, T, repeats):
    env = dict(os.environ)
    flags = env.get("XLA_FLAGS", "")
    env["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={host_devices}".strip()
    cmd = [
        sys.executable,
        os.path.abspath(__file__),
        "--jax-only",
        "--populations",
        *map(str, populations),
        "--dt",
        str(dt),
        "--T",
        str(T),
        "--repeats",
        str(repeats),
    ]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
    return json.loads(proc.stdout.strip().splitlines()[-1])


def measure_numpy(populations, dt, T):
    sys.path.insert(0, HERE)
    import numpy as np
    from baselines import numpy_rollout

    out = {}
    for num in populations:
        gains = np.tile([[23.740, 16.843, 4.889e-4]], (num, 1))
        t0 = time.perf_counter()
        fit = numpy_rollout(gains, dt=dt, T=T)
        out[num] = {"run_s": time.perf_counter() - t0, "fitness0": float(fit[0])}
    return out


def measure_per_candidate(dt, T, num_candidates):
    sys.path.insert(0, HERE)
    from baselines import numpy_rollout, python_rollout

    gains = (23.740, 16.843, 4.889e-4)
    t0 = time.perf_counter()
    fit = [python_rollout(gains, dt=dt, T=T) for _ in range(num_candidates)]
    per_python = (time.perf_counter() - t0) / num_candidates
    t0 = time.perf_counter()
    for _ in range(num_candidates):
        numpy_rollout([gains], dt=dt, T=T)
    per_numpy = (time.perf_counter() - t0) / num_candidates
    return {
        "per_candidate_s": per_python,
        "per_candidate_numpy_s": per_numpy,
        "fitness0": fit[0],
        "timed_candidates": num_candidates,
    }


def run_benchmark(populations, dt, T, repeats, host_devices, per_candidate_n):
    num_steps = int(round(T / dt))
    jax_runs = {1: _jax_subprocess(1, populations, dt, T, repeats)}
    if host_devices > 1:
        jax_runs[host_devices] = _jax_subprocess(host_devices, populations, dt, T, repeats)
    numpy_res = measure_numpy(populations, dt, T)
    per_cand = measure_per_candidate(dt, T, per_candidate_n)
    rows = []
    for num in populations:
        np_s = numpy_res[num]["run_s"]
        loop_s = per_cand["per_candidate_s"] * num
        loop_np_s = per_cand["per_candidate_numpy_s"] * num
        for ndev, res in jax_runs.items():
            r = res["results"][str(num)] if str(num) in res["results"] else res["results"][num]
            rows.append(
                {
                    "P": num,
                    "devices": ndev,
                    "jax_compile_s": r["compile_s"],
                    "jax_run_s": r["run_s"],
                    "jax_steps_per_s": num * num_steps / r["run_s"],
                    "numpy_run_s": np_s,
                    "numpy_steps_per_s": num * num_steps / np_s,
                    "loop_run_s_extrapolated": loop_s,
                    "loop_numpy_run_s_extrapolated": loop_np_s,
                    "speedup_vs_numpy": np_s / r["run_s"],
                    "speedup_vs_loop": loop_s / r["run_s"],
                    "speedup_vs_loop_numpy": loop_np_s / r["run_s"],
                    "fitness0_jax": r["fitness0"],
                    "fitness0_numpy": numpy_res[num]["fitness0"],
                }
            )
    return {
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
        "device": {n: res["device"] for n, res in jax_runs.items()},
        "dt": dt,
        "T": T,
        "num_steps": num_steps,
        "per_candidate": per_cand,
        "rows": rows,
    }


def format_table(report) -> str:
    lines = [
        f"machine: {report['machine']}; devices: {report['device']}",
        f"horizon {report['T']} s at dt = {report['dt']} s ({report['num_steps']} steps); "
        f"per-candidate loops: {report['per_candidate']['per_candidate_numpy_s']:.3f} s (NumPy, "
        f"b1) and {report['per_candidate']['per_candidate_s']:.3f} s (Python floats, b2) per "
        f"candidate (timed on {report['per_candidate']['timed_candidates']})",
        "",
        "| P | devices | compile s | evaluate s | robot-steps/s | (a) NumPy s | x NumPy | "
        "(b1) loop s | x (b1) | (b2) loop s | x (b2) | fitness[0] JAX / NumPy |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in report["rows"]:
        lines.append(
            f"| {r['P']} | {r['devices']} | {r['jax_compile_s']:.2f} | {r['jax_run_s']:.4f} | "
            f"{r['jax_steps_per_s']:.3g} | {r['numpy_run_s']:.3f} | {r['speedup_vs_numpy']:.1f} | "
            f"{r['loop_numpy_run_s_extrapolated']:.1f} | {r['speedup_vs_loop_numpy']:.0f} | "
            f"{r['loop_run_s_extrapolated']:.1f} | {r['speedup_vs_loop']:.0f} | "
            f"{r['fitness0_jax']:.5f} / {r['fitness0_numpy']:.5f} |"
        )
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--populations", type=int, nargs="+", default=[50, 400, 3200])
    ap.add_argument("--dt", type=float, default=5e-3)
    ap.add_argument("--T", type=float, default=63.0)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--host-devices", type=int, default=os.cpu_count() or 1,
                    help="also measure with this many XLA host devices (default: one per core)")
    ap.add_argument("--per-candidate", type=int, default=5,
                    help="candidates timed in the per-candidate loop (time extrapolated to P)")
    ap.add_argument("--json", help="also write the report to this JSON file")
    ap.add_argument("--jax-only", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.jax_only:
        print(json.dumps(measure_jax(args.populations, args.dt, args.T, args.repeats)))
        return 0
    report = run_benchmark(args.populations, args.dt, args.T, args.repeats, args.host_devices,
                           args.per_candidate)
    print(format_table(report))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(report, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
