"""Concurrent sweeps of one file on one machine write every run exactly once (fcntl.flock),
and a file holding duplicates already is read with each run counted once and a warning."""

import fcntl
import json
import os
import subprocess
import sys
import threading
import time

import jax
import pytest
from compile_events import compiles

from ieho_jax.tuning.sweep import read_records, sweep
from ieho_jax.util.files import FileWarning

jax.devices()

SMALL = dict(population_size=8, num_generations=2, T=1.0, dt=0.02, eval_dt=0.02)
CLI_SMALL = ["--population-size", "8", "--num-generations", "2", "--T", "1", "--dt", "0.02",
             "--eval-dt", "0.02"]


def _ids(path):
    with open(path, "rb") as f:
        return [json.loads(line)["run_id"] for line in f.read().split(b"\n") if line]


def test_two_identical_sweeps_started_together_write_each_run_once(tmp_path):
    out = str(tmp_path / "s.jsonl")
    argv = [sys.executable, "-m", "ieho_jax", "sweep", "--out", out, "--algorithms", "pso",
            "--grid", "w=0.5,0.7", "--seeds", "2", "--json", *CLI_SMALL]
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=1"}
    procs = [subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
             for _ in range(2)]
    results = [p.communicate(timeout=300) for p in procs]
    for p, (_, err) in zip(procs, results):
        assert p.returncode == 0, err.decode()[-2000:]
    ids = _ids(out)
    assert len(ids) == 4 and len(set(ids)) == 4  # 2 batches x 2 seeds, each written once
    summaries = [json.loads(out.decode().strip().splitlines()[-1]) for out, _ in results]
    assert [s["runs"] for s in summaries] == [4, 4]
    assert sum(s["ran"] for s in summaries) == 4  # the two processes shared the work


def test_a_sweep_waits_for_the_lock_and_skips_what_the_holder_wrote(tmp_path):
    done_path, out = str(tmp_path / "done.jsonl"), str(tmp_path / "s.jsonl")
    finished = sweep(done_path, ["pso"], None, ["scenario1"], 2, **SMALL)
    lines = open(done_path, "rb").read()
    fd = os.open(out, os.O_WRONLY | os.O_CREAT | os.O_APPEND)
    fcntl.flock(fd, fcntl.LOCK_EX)  # another writer holds the file
    result = {}
    thread = threading.Thread(target=lambda: result.update(
        records=sweep(out, ["pso"], None, ["scenario1"], 2, **SMALL)), daemon=True)
    try:
        before = compiles()
        thread.start()
        time.sleep(1.0)
        assert thread.is_alive() and os.path.getsize(out) == 0  # waiting for the lock
        os.write(fd, lines)  # the holder finishes the same runs ...
    finally:
        fcntl.flock(fd, fcntl.LOCK_UN)  # ... and lets go
        os.close(fd)
        thread.join(timeout=120)
    assert result["records"] == finished  # found them: nothing ran twice
    assert open(out, "rb").read() == lines and compiles() == before


def test_duplicates_already_on_disk_count_once_with_one_warning(tmp_path):
    src, out = str(tmp_path / "a.jsonl"), str(tmp_path / "s.jsonl")
    finished = sweep(src, ["pso"], None, ["scenario1"], 2, **SMALL)
    lines = open(src, "rb").read().split(b"\n")[:2]
    with open(out, "wb") as f:  # what two unlocked writers left: every run twice
        f.write(b"\n".join([lines[0], lines[1], lines[0], lines[1]]) + b"\n")
    with pytest.warns(FileWarning, match="2 duplicate line") as caught:
        assert read_records(out) == finished
    assert len(caught) == 1
    before = compiles()
    with pytest.warns(FileWarning, match="counted once"):
        assert sweep(out, ["pso"], None, ["scenario1"], 2, **SMALL) == finished
    assert compiles() == before and len(_ids(out)) == 4  # nothing ran, nothing added
