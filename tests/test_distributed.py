"""One population over several processes (jax.distributed on CPU, gloo collectives).

Each test starts 2 or 4 local processes of tests/distributed_worker.py, each with one CPU
device, on a localhost coordinator port chosen free here. They run the same call SPMD (the
population split over the devices of every process) and each writes its result to its own
JSON. Compared with the same call run here in one process on one device:

* bitwise equal. The fitness of a candidate is computed from that candidate alone
  (elementwise over the population; no reduction over it inside the rollout), so splitting
  the population over devices changes no rounding; the optimiser's state is replicated and
  updated by the same program everywhere. If a platform ever rounds differently per shard
  size this is where it shows: then compare against one process holding as many devices
  (XLA_FLAGS=--xla_force_host_platform_device_count).
* only process 0 writes files: paths holding ``{process}`` are per process, and the
  others' paths are never created.
"""

import json
import os
import socket
import subprocess
import sys

import numpy as np
import pytest

import ieho_jax
from ieho_jax.tuning import checkpoint as ckpt
from ieho_jax.tuning import records
from ieho_jax.util import files, processes

WORKER = os.path.join(os.path.dirname(__file__), "distributed_worker.py")
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SMALL = dict(population_size=8, num_generations=4, T=1.0, dt=0.02, eval_dt=0.02, num_clans=2,
             objective="realistic")
TIMEOUT = 600  # seconds a launch may take (JAX imports and compiles in every process; a
# loaded machine is slow): a hang fails the test after it
AFTER_DEATH = 120  # seconds the other processes may take to end after one died (JAX's
# heartbeat timeout, 10 s in the worker, then its termination)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def launch(n, call, kwargs, result_dir, **spec):
    """Run ``call(**kwargs)`` in ``n`` processes; [(returncode, output)], one per process."""
    os.makedirs(result_dir, exist_ok=True)
    port = _free_port()
    env = dict(os.environ, JAX_PLATFORMS="cpu", PYTHONPATH=ROOT, PYTHONUNBUFFERED="1")
    env.pop("XLA_FLAGS", None)  # one CPU device per process
    procs = []
    for i in range(n):
        arg = json.dumps(dict(process_id=i, num_processes=n, port=port, call=call,
                              kwargs=kwargs, result_dir=str(result_dir), **spec))
        procs.append(subprocess.Popen([sys.executable, WORKER, arg], env=env,
                                      stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                      text=True))
    out = {}
    dies = spec.get("die", [None])[0]
    order = ([dies] if dies is not None else []) + [i for i in range(n) if i != dies]
    try:
        for i in order:
            # a hang fails the test here; after a process died, the others have
            # AFTER_DEATH seconds to end
            wait = AFTER_DEATH if dies is not None and i != dies else TIMEOUT
            text, _ = procs[i].communicate(timeout=wait)
            out[i] = (procs[i].returncode, text)
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    return [out[i] for i in range(n)]


def results(result_dir, n):
    out = []
    for i in range(n):
        with open(os.path.join(result_dir, f"process{i}.json")) as f:
            out.append(json.load(f))
    return out


def _bits(values):
    return [float(v).hex() for v in np.ravel(np.asarray(values, float))]


def _ok(runs):
    for i, (rc, text) in enumerate(runs):
        assert rc == 0, f"process {i} exited {rc}:\n{text[-3000:]}"


@pytest.mark.slow
def test_two_processes_checkpoint_resume_equal_one_process(tmp_path):
    alone = ieho_jax.tune("ieho", seed=3, **SMALL)
    # Interrupted after 2 of 4 generations; the checkpoint path is per process: only
    # process 0's is written.
    cut = dict(algorithm="ieho", seed=3, **SMALL,
               checkpoint=str(tmp_path / "p{process}" / "run.npz"))
    runs = launch(2, "tune", cut, tmp_path / "a", stop_after=2)
    assert [rc for rc, _ in runs] == [3, 3], runs[0][1][-2000:] + runs[1][1][-2000:]
    assert os.path.exists(tmp_path / "p0" / "run.npz")
    assert not os.path.exists(tmp_path / "p1")  # process 1 wrote (created) nothing
    meta, history, _ = ckpt.read(str(tmp_path / "p0" / "run.npz"))
    assert meta["done"] == 2 and history.shape == (2,)

    # Both processes resume from process 0's checkpoint and end as one uninterrupted process.
    resume = dict(cut, checkpoint=str(tmp_path / "p0" / "run.npz"))
    runs = launch(2, "tune", resume, tmp_path / "b")
    _ok(runs)
    first, second = results(tmp_path / "b", 2)
    assert first["num_devices"] == second["num_devices"] == 2
    assert [first["process"], second["process"]] == [0, 1]
    for r in (first, second):
        assert r["best"] == _bits(alone.best_solution)
        assert r["fitness"] == _bits([alone.best_fitness])
        assert r["history"] == _bits(alone.history)
        assert r["metrics"] == json.loads(json.dumps(alone.metrics))
    assert ckpt.read(str(tmp_path / "p0" / "run.npz"))[0]["done"] == 4

    # Processes that see different checkpoints (process 1 has none) refuse, all of them,
    # with a message, instead of running different programs and waiting on each other.
    runs = launch(2, "tune", cut, tmp_path / "c")
    for rc, text in runs:
        assert rc != 0
        assert "the processes disagree on the generations done of checkpoint" in text


@pytest.mark.slow
def test_a_dead_process_fails_the_others(tmp_path):
    # Process 1 exits after its first generation: process 0 waits on it in a collective
    # until JAX's heartbeat (10 s in the worker) declares it dead and ends process 0 with a
    # message; launch fails the test if that takes longer than AFTER_DEATH.
    runs = launch(2, "tune", dict(algorithm="ieho", seed=1, **SMALL), tmp_path, die=[1, 1])
    (rc0, text0), (rc1, _) = runs
    assert rc1 == 7
    assert rc0 != 0
    assert "another task died" in text0 and "stopped sending heartbeats" in text0


@pytest.mark.slow
def test_four_processes_sweep_equals_one_process(tmp_path):
    sizes = {k: v for k, v in SMALL.items() if k != "num_clans"}
    kwargs = dict(algorithms=["ieho"], seeds=2, hyperparams={"ieho": {"num_clans": 2}}, **sizes)
    alone = ieho_jax.sweep(str(tmp_path / "alone.jsonl"), **kwargs)
    # evaluate too: 5 candidates (padded to 8) over the 4 processes' devices
    values = [r["best_gains"] for r in alone] + [[5.0, 2.0, 0.1], [1.0, 1.0, 0.5], [20.0, 9.0, 0.3]]
    task = dict(T=1.0, dt=0.02, scenario="scenario2", noise=[0.01, 0.02])
    expected_fitness = _bits(ieho_jax.evaluate(np.asarray(values), key=5, **task).fitness)
    runs = launch(4, "sweep", dict(kwargs, out=str(tmp_path / "sweep.{process}.jsonl")),
                  tmp_path / "r", evaluate=dict(values=values, key=5, **task))
    _ok(runs)
    expected = [[r["run_id"], _bits(r["best_gains"]), _bits(r["history"])] for r in alone]
    for r in results(tmp_path / "r", 4):
        assert r["runs"] == expected and r["num_devices"] == 4
        assert r["evaluate"] == expected_fitness
    assert os.path.exists(tmp_path / "sweep.0.jsonl")
    assert not any(os.path.exists(tmp_path / f"sweep.{i}.jsonl") for i in (1, 2, 3))
    written = [json.loads(line) for line in open(tmp_path / "sweep.0.jsonl")]
    assert [r["run_id"] for r in written] == [r["run_id"] for r in alone]


@pytest.mark.slow
def test_two_processes_compare_equals_one_process(tmp_path):
    kwargs = dict(algorithms=["ieho", "pso"], scenarios=["scenario1"], seeds=2,
                  tuning_scenario="scenario1",
                  hyperparams={"ieho": {"num_clans": 2}},
                  **{k: v for k, v in SMALL.items() if k != "num_clans"})
    alone = ieho_jax.compare(**kwargs)
    runs = launch(2, "compare", kwargs, tmp_path)
    _ok(runs)
    expected = json.loads(json.dumps([[r["algorithm"], r["seed"], _bits(r["best_gains"]),
                                       _bits(r["history"]), r["metrics"]] for r in alone]))
    for r in results(tmp_path, 2):
        assert r["runs"] == expected and r["num_devices"] == 2


def test_only_the_writer_writes(tmp_path, monkeypatch):
    """The gate of every write, without launching processes: this process posing as
    process 1 writes, creates and locks nothing; inside ``alone`` it writes its own files."""
    assert processes.is_writer() and not processes.is_multiprocess()
    assert processes.writer_choice([4, 5, 6], [True, False, True]) == [4, 6]
    processes.check_same(3, "a value")  # one process: nothing to disagree with
    monkeypatch.setattr(processes, "process_index", lambda: 1)
    assert not processes.is_writer()
    out = tmp_path / "out"
    files.ensure_out_dir(str(out))
    files.atomic_write_json(str(tmp_path / "a.json"), {"x": 1})
    files.make_parent_dirs(str(out / "deeper" / "b.json"))
    with files.locked_dir(str(out)):
        pass
    fd = records.open_append(str(tmp_path / "sweep.jsonl"))
    try:
        records.append_record(fd, {"run_id": "x"})
    finally:
        os.close(fd)
    assert sorted(os.listdir(tmp_path)) == []
    with processes.alone():
        assert processes.is_writer()
        files.atomic_write_json(str(tmp_path / "a.json"), {"x": 1})
    assert not processes.is_writer()
    assert json.loads((tmp_path / "a.json").read_text()) == {"x": 1}
