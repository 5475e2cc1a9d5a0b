"""A sweep run here, on a spawned ProcessPoolExecutor and on a Dask LocalCluster
(docs/model.md#sweep_executor): wall time, and the compile and run time the batches report.

The same sweep (``--algorithms`` x ``--grid`` points x 1 scenario x ``--seeds``) runs three
times, each to its own file in a temporary directory: serially in this process
(``executor=None``), on ``ProcessPoolExecutor(--workers, spawn)`` and, when dask.distributed
is installed, on ``LocalCluster(n_workers=--workers, threads_per_worker=1)``. Each worker
process imports JAX and compiles every algorithm it runs, so the executors only pay off when
the batches' run time, not their compilation, dominates (large P, G, T). The records of the
three runs are checked to be the same runs with the same results (all but timings). Prints
one JSON object: per mode the wall time (the cluster's start-up apart), the summed
``batch_compile_time_s`` and ``batch_run_time_s`` of the batches, and wall / serial wall.

Usage::

    python benchmarks/sweep_executor.py                      # pso, de x 2 points, P=40 G=20 T=20
    python benchmarks/sweep_executor.py --P 8 --G 2 --T 1    # smoke test
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor

import ieho_jax
from ieho_jax.tuning.sweep import grid_names

TIMINGS = ("run_time_s", "batch_run_time_s", "batch_compile_time_s", "finished_at")


def _summary(records, wall):
    batches = {r["run_id"]: r for r in records}.values()
    seen, compile_s, run_s = set(), 0.0, 0.0
    for r in batches:
        key = (r["algorithm"], json.dumps(r["grid"]), r["scenario"])
        if key not in seen:
            seen.add(key)
            compile_s += r["batch_compile_time_s"]
            run_s += r["batch_run_time_s"]
    return {"wall_s": wall, "batch_compile_s": compile_s, "batch_run_s": run_s}


def _deterministic(records):
    return [{k: v for k, v in r.items() if k not in TIMINGS} for r in records]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--algorithms", default="pso,de")
    ap.add_argument("--P", type=int, default=40)
    ap.add_argument("--G", type=int, default=20)
    ap.add_argument("--T", type=float, default=20.0)
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    algorithms = args.algorithms.split(",")
    grid = {"w": [0.5, 0.7], "F": [0.5, 0.8], "gamma": [0.3, 0.5]}
    grid = {k: v for k, v in grid.items()
            if any(k in sum(grid_names(a), []) for a in algorithms)}
    kw = dict(population_size=args.P, num_generations=args.G, T=args.T)
    hyper = {"ieho": {"num_clans": max(1, args.P // 8)}} if "ieho" in algorithms else None
    out = {"config": {**vars(args), "grid": grid, "cpu_count": os.cpu_count()}}
    with tempfile.TemporaryDirectory() as tmp:
        def run(name, executor=None):
            t0 = time.perf_counter()
            records = ieho_jax.sweep(os.path.join(tmp, f"{name}.jsonl"), algorithms, grid,
                                     ["scenario1"], args.seeds, executor=executor,
                                     hyperparams=hyper, **kw)
            out[name] = _summary(records, time.perf_counter() - t0)
            return records

        serial = run("serial")
        context = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(args.workers, mp_context=context) as pool:
            assert _deterministic(run("process_pool", pool)) == _deterministic(serial)
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            out["dask"] = "not installed"
        else:
            t0 = time.perf_counter()
            with LocalCluster(n_workers=args.workers, threads_per_worker=1,
                              dashboard_address=None) as cluster, Client(cluster) as client:
                out["dask_start_s"] = time.perf_counter() - t0
                assert _deterministic(run("dask", client.get_executor())) == \
                    _deterministic(serial)
    for name in ("process_pool", "dask"):
        if isinstance(out.get(name), dict):
            out[name]["wall_over_serial"] = out[name]["wall_s"] / out["serial"]["wall_s"]
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
