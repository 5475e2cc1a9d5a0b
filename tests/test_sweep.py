"""Sweeps streamed to JSON lines: compile reuse, kill and resume, partial-line repair, errors."""

import json
import os
import signal
import subprocess
import sys
import time

import jax
import pytest
from compile_events import compiles

from ieho_jax import cli
from ieho_jax.tuning.records import append_record, open_append
from ieho_jax.tuning.sweep import read_records, sweep
from ieho_jax.util.files import FileWarning

SMALL = dict(population_size=8, num_generations=2, T=1.0, dt=0.02, eval_dt=0.02)
CLI_SMALL = ["--population-size", "8", "--num-generations", "2", "--T", "1", "--dt", "0.02",
             "--eval-dt", "0.02"]


def _lines(path):
    with open(path, "rb") as f:
        return f.read().split(b"\n")


def test_grid_points_share_one_compile_and_rerun_skips(tmp_path):
    out = str(tmp_path / "s.jsonl")
    counts = []
    records = sweep(out, ["pso"], {"w": [0.5, 0.7]}, ["scenario1"], 2,
                    on_batch=lambda label, batch: counts.append(compiles()), **SMALL)
    assert len(records) == 4 and len({r["run_id"] for r in records}) == 4
    assert counts[1] == counts[0]  # the second grid point reused the compiled programs
    assert [r["grid"] for r in records] == [{"w": 0.5}] * 2 + [{"w": 0.7}] * 2
    assert [r["seed"] for r in records] == [0, 1, 0, 1]
    assert records[2]["config"]["hyperparams"]["w"] == pytest.approx(0.7)  # float32 params
    assert all(len(r["history"]) == 2 and r["num_evaluations"] == 16 for r in records)
    assert read_records(out) == records
    before = compiles()
    again = sweep(out, ["pso"], {"w": [0.5, 0.7]}, ["scenario1"], 2, **SMALL)
    assert again == records and compiles() == before
    assert len(read_records(out)) == 4  # nothing appended twice


def _record(run_id, fitness):
    """The smallest valid sweep record (check_record's schema)."""
    return {"run_id": run_id, "algorithm": "pso", "scenario": "scenario1", "seed": 0,
            "grid": {}, "best_gains": [1.0, 1.0, 0.5], "best_fitness": fitness,
            "history": [fitness], "metrics": {"fitness": fitness}, "config": {}}


def test_partial_trailing_line_is_repaired(tmp_path):
    path = str(tmp_path / "p.jsonl")
    lines = [json.dumps(_record(rid, x)).encode() for rid, x in (("a", 1.0), ("b", 2.0))]
    with open(path, "wb") as f:
        f.write(b"\n".join(lines) + b'\n{"run_id": "c", "x"')
    with pytest.warns(FileWarning, match="partial last line"):
        records = read_records(path)
    assert [r["run_id"] for r in records] == ["a", "b"]
    assert open(path, "rb").read().endswith(lines[1] + b"\n")  # the partial line was cut off
    fd = open_append(path)
    try:
        append_record(fd, _record("c", 3.0))
    finally:
        os.close(fd)
    assert [r["best_fitness"] for r in read_records(path)] == [1, 2, 3]
    with open(path, "ab") as f:
        f.write(b"garbage\n{}\n")
    bad = r"left out 2 bad line.*line 4 is not JSON; line 5 lacks run_id"
    with pytest.warns(FileWarning, match=bad):
        assert [r["run_id"] for r in read_records(path)] == ["a", "b", "c"]


def test_killed_sweep_resumes_without_repeats(tmp_path):
    out = str(tmp_path / "k.jsonl")
    argv = ["--algorithms", "pso,gwo", "--seeds", "2", "--out", out] + CLI_SMALL
    proc = subprocess.Popen([sys.executable, "-m", "ieho_jax", "sweep"] + argv,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.time() + 240
        while time.time() < deadline and proc.poll() is None:
            if os.path.exists(out) and b"\n" in open(out, "rb").read():
                break
            time.sleep(0.02)
        assert proc.poll() is None, proc.stderr.read().decode()[-2000:]
        proc.send_signal(signal.SIGKILL)  # while gwo compiles (or pso's lines are written)
    finally:
        proc.kill()
        proc.wait()
    before = open(out, "rb").read()
    done = read_records(out)
    assert 1 <= len(done) < 4
    whole = before[: before.rfind(b"\n") + 1]
    records = sweep(out, ["pso", "gwo"], None, ["scenario1"], 2, **SMALL)
    after = open(out, "rb").read()
    assert after.startswith(whole)  # finished records kept as they were
    lines = [json.loads(line) for line in after.split(b"\n") if line]  # no corrupt line
    ids = [r["run_id"] for r in lines]
    assert len(ids) == 4 and len(set(ids)) == 4  # nothing repeated, nothing missing
    assert [r["run_id"] for r in records] == sorted(ids, key=[r["run_id"] for r in records].index)
    assert {(r["algorithm"], r["seed"]) for r in records} == {
        (a, s) for a in ("pso", "gwo") for s in (0, 1)}
    assert records[: len(done)] == done  # pso ran first, in the killed process


def test_bad_input_errors_before_compiling(tmp_path, capsys):
    jax.devices()  # initialise JAX here so cli.main cannot change this process's devices
    before = compiles()
    out = str(tmp_path / "e.jsonl")
    with pytest.raises(ValueError, match="unknown grid name 'foo'"):
        sweep(out, ["ieho", "pso"], {"foo": [1, 2]}, **SMALL)
    with pytest.raises(ValueError, match="unknown grid name 'gamma' for pso"):
        sweep(out, ["pso"], {"gamma": [0.5]}, **SMALL)
    (tmp_path / "file").write_text("")  # a missing directory is made; a file is refused
    with pytest.raises(ValueError, match="cannot write sweep output .* is a file"):
        sweep(str(tmp_path / "file" / "x.jsonl"), ["pso"], None, **SMALL)
    with pytest.raises(ValueError, match="is a directory"):
        sweep(str(tmp_path), ["pso"], None, **SMALL)
    assert not os.path.exists(out)
    for argv, message in (
        (["--grid", "foo=1,2", "--out", out], "unknown grid name 'foo'"),
        (["--grid", "gamma=0.5,x", "--out", out], "not a float"),
        (["--grid", "gamma", "--out", out], "expected NAME=V1,V2"),
        (["--algorithms", "pso", "--out", str(tmp_path / "file" / "x.jsonl")],
         "cannot write sweep output"),
        (["--algorithms", "nope", "--out", out], "nope"),
    ):
        try:
            rc = cli.main(["sweep"] + argv + CLI_SMALL)
        except SystemExit as exc:  # argparse's own (one-line) errors
            rc = exc.code
        assert rc == 2
        err = capsys.readouterr().err.strip()
        assert message in err and len(err.splitlines()) == 1, err
    assert compiles() == before and not os.path.exists(out)


def test_parts_split_a_sweep_and_ids_are_stable(tmp_path):
    from ieho_jax.tuning.sweep import prepare_sweep

    def ids(**kw):
        setup = prepare_sweep(str(tmp_path / "p.jsonl"), ["pso", "gwo"], {"w": [0.5, 0.7]},
                              ["scenario1", "scenario2"], 2, **SMALL, **kw)
        return [i for batch in setup.batches for i in batch.ids.values()]

    whole = ids()
    assert len(whole) == len(set(whole)) == 12 and ids() == whole
    parts = [ids(part=(i, 3)) for i in range(3)]
    assert sorted(sum(parts, [])) == sorted(whole) and all(len(p) == 4 for p in parts)
    with pytest.raises(ValueError, match="part"):
        ids(part=(3, 3))


def test_runner_reexports_the_store_and_setup_keeps_tasks(tmp_path):
    """read_records lives in tuning.records and is re-exported by tuning.sweep and tuning;
    SweepSetup.tasks, the former name of .batches, still reads the same tuple."""
    import importlib

    from ieho_jax import tuning
    from ieho_jax.tuning import records

    runner = importlib.import_module("ieho_jax.tuning.sweep")  # tuning.sweep is the function
    assert runner.read_records is tuning.read_records is records.read_records is read_records
    setup = runner.prepare_sweep(str(tmp_path / "s.jsonl"), ["pso"], None, ["scenario1"], 2,
                                 **SMALL)
    assert setup.tasks is setup.batches and len(setup.batches) == 1 and setup.num_runs == 2
