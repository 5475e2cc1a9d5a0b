"""Files written by ieho_jax 0.2.0 read back and resume unchanged (tests/data/v0.2).

0.2.0 held the task's settings in hand-written code; they are now declared fields from which
the configs, run ids and checkpoint fingerprints are derived. These files, written by 0.2.0,
must still rerun, resume and be found run by run, and a setting added since (written only
when set) must not change them.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from compile_events import compiles

import ieho_jax
from ieho_jax.report import files as report_files
from ieho_jax.tuning import prepare_compare, run_compare, sweep, tune
from ieho_jax.tuning.records import read_records

DATA = Path(__file__).resolve().parent / "data" / "v0.2"


def test_checkpoint_resumes_to_the_uninterrupted_run(tmp_path):
    run = json.loads((DATA / "checkpoint_run.json").read_text())
    path = tmp_path / "run.npz"
    shutil.copy(DATA / "checkpoint.npz", path)
    seen = []
    r = tune("cmaes", checkpoint=str(path), progress=lambda d, t, b: seen.append(d),
             **run["call"])
    assert seen[0] == 2  # resumed after the two generations 0.2.0 ran
    np.testing.assert_allclose(r.best_gains, run["best_gains"], rtol=1e-6)
    np.testing.assert_allclose(r.history, run["history"], rtol=1e-6)


def test_tune_config_reruns_and_equals_the_current_config():
    old = json.loads((DATA / "tune_robust.json").read_text())
    r = tune(**old["config"])
    assert r.config == old["config"]  # the same task, hyper-parameters and budget
    np.testing.assert_allclose(r.best_gains, old["best_gains"], rtol=1e-6)
    assert r.best_fitness == pytest.approx(old["best_fitness"], rel=1e-6)
    assert r.robust_metrics["heldout"] == old["robust_metrics"]["heldout"] == 2
    assert r.robust_metrics["uncertainty"] is True
    task = ieho_jax.make_task(old["config"]["task"])
    assert task.controller_params.k2_sign == -1.0 and task.objective.ensemble.risk == "cvar"


def test_sweep_file_resumes_without_running_anything(tmp_path):
    path = tmp_path / "sweep.jsonl"
    shutil.copy(DATA / "sweep.jsonl", path)
    data = path.read_bytes()
    before = compiles()
    # 0.2.0 searched the paper's box on every objective; the robust objective's default box is
    # wider now (docs/model.md#default_boxes), so the call that finds its runs names that box
    records = sweep(str(path), ["pso", "ieho"], {"w": [0.5, 0.7]}, seeds=2, population_size=8,
                    num_generations=2, T=1.0, dt=0.02, eval_dt=0.02, objective="robust",
                    ensemble=2, uncertainty=False, hyperparams={"ieho": {"num_clans": 4}},
                    bounds={"k1": (0.01, 30.0), "k2": (0.0, 1.0)})
    assert len(records) == 6 and compiles() == before  # every run id found: none rerun
    assert path.read_bytes() == data
    assert len(read_records(str(path))) == 6


def test_compare_directory_resumes_without_running_anything(tmp_path):
    out = tmp_path / "compare"
    shutil.copytree(DATA / "compare", out)
    setup = prepare_compare(["gwo", "de"], ["scenario1"], 2, population_size=8,
                            num_generations=2, T=1.0, dt=0.02, eval_dt=0.02, controller="smc",
                            noise=(0.0, 0.01))
    assert json.loads((out / "config.json").read_text()) == setup.config
    done = report_files.open_compare_dir(str(out), setup.config)
    ran = []
    records = run_compare(setup, done=done, on_batch=lambda a, r: ran.append(a))
    assert ran == [] and len(records) == 4
