"""One process of a multi-process run (tests/test_distributed.py starts several).

    python tests/distributed_worker.py SPEC_JSON

SPEC_JSON: {"process_id", "num_processes", "port", "out" (this run's directory),
"call": "tune" | "sweep" | "compare", "kwargs", "die": [process, generations] (that process
exits at once, os._exit(7), after that many generations of its tune; 0: right after
jax.distributed.initialize), "stop_after": generations (tune: interrupt the run after them,
exit code 3), "evaluate": {evaluate's keywords, "values"} (also run after the call,
its fitness recorded)}. ``{process}`` in a string argument is this process's index. With
num_processes 1 the run is single-process (no jax.distributed). Writes its result to
``<out>/process<i>.json``: the only file a non-writer process writes (the run's own files
come from process 0).
"""

import json
import os
import sys

import jax

SPEC = json.loads(sys.argv[1])
PID, COUNT = SPEC["process_id"], SPEC["num_processes"]
if COUNT > 1:
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(coordinator_address=f"127.0.0.1:{SPEC['port']}",
                               num_processes=COUNT, process_id=PID,
                               initialization_timeout=120, heartbeat_timeout_seconds=10,
                               shutdown_timeout_seconds=10)
DIES = SPEC.get("die") and SPEC["die"][0] == PID
if DIES and SPEC["die"][1] == 0:
    os._exit(7)  # a process that dies: the others must fail, not hang

import numpy as np  # noqa: E402

import ieho_jax  # noqa: E402


class Stop(Exception):
    pass


def _stop_at(generation, die=False):
    def progress(done, total, best):
        if done >= generation:
            if die:
                os._exit(7)
            raise Stop

    return progress


def _bits(values):
    return [float(v).hex() for v in np.ravel(np.asarray(values, float))]


def main():
    kwargs = {k: v.format(process=PID) if isinstance(v, str) else v
              for k, v in SPEC["kwargs"].items()}
    call = SPEC["call"]
    if call == "tune":
        if SPEC.get("stop_after"):
            kwargs["progress"] = _stop_at(SPEC["stop_after"])
        if DIES:
            kwargs["progress"] = _stop_at(SPEC["die"][1], die=True)
        try:
            r = ieho_jax.tune(**kwargs)
        except Stop:
            sys.exit(3)
        result = {"best": _bits(r.best_solution), "fitness": _bits([r.best_fitness]),
                  "history": _bits(r.history), "metrics": r.metrics,
                  "num_devices": r.num_devices}
    elif call == "compare":
        records = ieho_jax.compare(**kwargs)
        result = {"runs": [[r["algorithm"], r["seed"], _bits(r["best_gains"]),
                            _bits(r["history"]), r["metrics"]] for r in records],
                  "num_devices": records[0]["num_devices"]}
    elif call == "sweep":
        records = ieho_jax.sweep(**kwargs)
        result = {"runs": [[r["run_id"], _bits(r["best_gains"]), _bits(r["history"])]
                           for r in records], "num_devices": records[0]["num_devices"]}
    if SPEC.get("evaluate"):
        options = dict(SPEC["evaluate"])
        m = ieho_jax.evaluate(np.asarray(options.pop("values")), **options)
        result["evaluate"] = _bits(m.fitness)
    result["process"] = jax.process_index()
    with open(os.path.join(SPEC["result_dir"], f"process{PID}.json"), "w") as f:
        json.dump(result, f)


if __name__ == "__main__":
    main()
