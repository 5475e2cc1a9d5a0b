"""Sweeps on a concurrent.futures executor (sweep(executor=...), CLI --workers / --scheduler):
the records equal a serial sweep's, only the calling process writes the file, a failed or
killed task leaves a valid file that a rerun completes, and bad input fails before any work.

The thread-pool tests run the batches in this process (its compiled programs are reused):
they check the caller's side cheaply. The slow ones start worker processes: a
dask.distributed LocalCluster of 2 processes, and spawned ProcessPoolExecutors."""

import concurrent.futures
import json
import multiprocessing
import os
import sys
import warnings

import jax
import pytest
from cli_run import run_cli
from compile_events import compiles
from executor_helpers import failing, killing, writing_first

from ieho_jax.tuning.records import read_records
from ieho_jax.tuning.sweep import SweepError, sweep

jax.devices()

SMALL = dict(population_size=8, num_generations=2, T=1.0, dt=0.02, eval_dt=0.02)
CLI_SMALL = ["--population-size", "8", "--num-generations", "2", "--T", "1", "--dt", "0.02",
             "--eval-dt", "0.02"]
# 2 algorithms x 2 grid points x 2 seeds: 4 batches of 2 runs
SWEEP = (["pso", "de"], {"w": [0.5, 0.7], "F": [0.5, 0.8]}, ["scenario1"], 2)
TIMINGS = ("run_time_s", "batch_run_time_s", "batch_compile_time_s", "finished_at")


def _same(records):
    """The deterministic part of records (everything but timings)."""
    return [{k: v for k, v in r.items() if k not in TIMINGS} for r in records]


def _by_id(records):
    """``_same(records)`` in run-id order (a file holds them in the order tasks finished)."""
    return sorted(_same(records), key=lambda r: r["run_id"])


def _strict(path):
    """The file's records, read with every warning an error (no bad line, no duplicate)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        return read_records(path, repair=False)


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("serial") / "serial.jsonl")
    return sweep(out, *SWEEP, **SMALL)


@pytest.fixture
def threads():
    with concurrent.futures.ThreadPoolExecutor(1) as pool:
        yield pool


def test_thread_executor_sweep_equals_serial_and_resumes(tmp_path, serial, threads):
    out = str(tmp_path / "t.jsonl")
    labels = []
    records = sweep(out, *SWEEP, executor=threads, **SMALL,
                    on_batch=lambda label, rs: labels.append((label, len(rs))))
    assert _same(records) == _same(serial)
    assert sorted(labels) == sorted([("de F=0.5 scenario1 x2 seeds", 2),
                                     ("de F=0.8 scenario1 x2 seeds", 2),
                                     ("pso w=0.5 scenario1 x2 seeds", 2),
                                     ("pso w=0.7 scenario1 x2 seeds", 2)])
    assert _by_id(_strict(out)) == _by_id(serial)
    again = failing(threads, 0, AssertionError("a finished sweep submits nothing"))
    assert sweep(out, *SWEEP, executor=again, **SMALL) == records and again.submitted == []


def test_a_failed_task_keeps_the_others_and_a_rerun_runs_only_it(tmp_path, serial, threads):
    out = str(tmp_path / "f.jsonl")
    broken = failing(threads, 1, RuntimeError("boom"))
    with pytest.raises(SweepError, match=r"1 of 4 sweep batches failed .*RuntimeError: boom"
                       r".*run the same sweep again") as caught:
        sweep(out, *SWEEP, executor=broken, **SMALL)
    (label, exc), = caught.value.failures
    assert isinstance(exc, RuntimeError) and label.endswith("x2 seeds")
    failed_ids = set(broken.submitted[1][0]["ids"].values())
    kept = _strict(out)
    assert len(kept) == 6 and not failed_ids & {r["run_id"] for r in kept}
    rerun = failing(threads, 99, None)
    records = sweep(out, *SWEEP, executor=rerun, **SMALL)
    assert [set(args[0]["ids"].values()) for args in rerun.submitted] == [failed_ids]
    assert _same(records) == _same(serial) and len(_strict(out)) == 8


def test_runs_another_writer_appended_meanwhile_are_not_written_twice(tmp_path, serial,
                                                                       threads):
    out = str(tmp_path / "w.jsonl")
    by_id = {r["run_id"]: r for r in serial}
    records = sweep(out, *SWEEP, executor=writing_first(threads, out, by_id), **SMALL)
    assert records == serial  # the other writer's records are the ones kept
    assert _strict(out) == serial  # each run once, in the other writer's order


def test_bad_executor_input_fails_before_any_work(tmp_path, threads, monkeypatch, capsys):
    before = compiles()
    out = str(tmp_path / "e.jsonl")
    with pytest.raises(TypeError, match=r"executor.*concurrent.futures.Executor"):
        sweep(out, ["pso"], None, executor="pool", **SMALL)
    with pytest.raises(ValueError, match="devices must be None or a count"):
        sweep(out, ["pso"], None, devices=jax.devices()[:1],
              executor=threads, **SMALL)

    from ieho_jax.optimizers.pso import make_pso

    def local_pso(population_size=8, num_dims=3, *, num_generations=2):  # not picklable
        return make_pso(population_size, num_dims, num_generations=num_generations)

    with pytest.raises(ValueError, match="cannot be sent to an executor's workers.*imports="):
        sweep(out, [local_pso], None, executor=threads, **SMALL)
    assert not os.path.exists(out)
    for argv, message in (
        (["--workers", "0"], "--workers must be >= 1"),
        (["--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "not allowed with argument"),
    ):
        assert run_cli(["sweep", "--out", out, "--algorithms", "pso"] + argv + CLI_SMALL) == 2
        err = capsys.readouterr().err.strip()
        assert message in err and len(err.splitlines()) == 1, err
    monkeypatch.setitem(sys.modules, "distributed", None)  # dask not installed
    assert run_cli(["sweep", "--out", out, "--algorithms", "pso", "--scheduler",
                    "tcp://127.0.0.1:1"] + CLI_SMALL) == 2
    err = capsys.readouterr().err.strip()
    assert "needs dask.distributed: pip install 'dask[distributed]'" in err, err
    assert len(err.splitlines()) == 1, err
    assert compiles() == before and not os.path.exists(out)


# ----------------------------------------------------------------------------------------
# Worker processes


@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("distributed")
    import dask

    # a task whose worker dies fails at once (Dask's default retries it 3 times)
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
        with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                      dashboard_address=None) as local:
            with distributed.Client(local) as client:
                yield local, client


@pytest.mark.slow
def test_dask_cluster_sweep_equals_serial_and_survives_a_killed_worker(tmp_path, serial,
                                                                       cluster, capsys):
    local, client = cluster
    out = str(tmp_path / "d.jsonl")
    records = sweep(out, *SWEEP, executor=client.get_executor(), **SMALL)
    assert _same(records) == _same(serial) and _by_id(_strict(out)) == _by_id(serial)

    # the command line on the same cluster; a rerun runs nothing
    cli_out = str(tmp_path / "cli.jsonl")
    argv = ["sweep", "--out", cli_out, "--algorithms", "pso,de", "--grid", "w=0.5,0.7",
            "--grid", "F=0.5,0.8", "--seeds", "2", "--json",
            "--scheduler", local.scheduler_address] + CLI_SMALL
    for ran in (8, 0):
        assert run_cli(argv) == 0
        summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
        assert (summary["runs"], summary["ran"]) == (8, ran)
    assert _by_id(_strict(cli_out)) == _by_id(serial)

    # a user's optimiser: the workers import its module (imports=) before they rebuild it
    import ieho_jax

    try:
        twins = sweep(str(tmp_path / "u.jsonl"), ["pso_twin"], {"w": [0.5]}, ["scenario1"], 2,
                      imports=["executor_plugin"], executor=client.get_executor(), **SMALL)
    finally:
        ieho_jax.OPTIMIZERS.pop("pso_twin", None)
        sys.modules.pop("executor_plugin", None)
    pso = [r for r in serial if r["algorithm"] == "pso" and r["grid"] == {"w": 0.5}]
    assert [r["algorithm"] for r in twins] == ["pso_twin"] * 2
    assert all(r["config"]["imports"] == ["executor_plugin"] for r in twins)
    for key in ("best_gains", "history", "metrics"):  # PSO's runs under another name
        assert [r[key] for r in twins] == [r[key] for r in pso]

    # the worker of the first task dies while the others run
    killed = str(tmp_path / "k.jsonl")
    executor = killing(client.get_executor(), str(tmp_path / "marker"))
    with pytest.raises(SweepError, match="KilledWorker") as caught:
        sweep(killed, *SWEEP, executor=executor, **SMALL)
    assert 1 <= len(caught.value.failures) < 4
    kept = _strict(killed)  # whole lines only
    assert len(kept) == 8 - 2 * len(caught.value.failures)
    whole = open(killed, "rb").read()
    records = sweep(killed, *SWEEP, **SMALL)  # the rerun (here) runs the missing batches
    assert open(killed, "rb").read().startswith(whole)
    assert _same(records) == _same(serial) and len(_strict(killed)) == 8


@pytest.mark.slow
def test_process_pool_workers_cli_and_a_killed_pool(tmp_path, serial, capsys):
    out = str(tmp_path / "p.jsonl")
    argv = ["sweep", "--out", out, "--algorithms", "pso", "--grid", "w=0.5,0.7", "--seeds",
            "2", "--workers", "2", "--json"] + CLI_SMALL
    assert run_cli(argv) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert (summary["runs"], summary["ran"]) == (4, 4)
    pso = [r for r in serial if r["algorithm"] == "pso"]
    assert _by_id(_strict(out)) == _by_id(pso)

    # a worker process that dies breaks the whole pool: every task fails, the file stays
    # valid (here: empty) and a rerun completes it
    killed = str(tmp_path / "k.jsonl")
    with concurrent.futures.ProcessPoolExecutor(
            1, mp_context=multiprocessing.get_context("spawn")) as pool:
        with pytest.raises(SweepError, match="BrokenProcessPool"):
            sweep(killed, *SWEEP, executor=killing(pool, str(tmp_path / "marker")), **SMALL)
    assert _strict(killed) == []
    assert _same(sweep(killed, *SWEEP, **SMALL)) == _same(serial)
