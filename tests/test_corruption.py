"""Every file read back may be corrupt: compare records and config.json, study directories,
sweep lines and checkpoints. Each corruption gives a one-line error naming the file, or a
warning naming it and a redo of just the damaged part; a good record is never lost and a bad
one never merged."""

import copy
import json
import os
import shutil
import warnings

import jax
import numpy as np
import pytest
from cli_run import run_cli
from compile_events import compiles

import ieho_jax
from ieho_jax.report import files as report_files
from ieho_jax.report import study as report_study
from ieho_jax.tuning import checkpoint as ckpt
from ieho_jax.tuning import prepare_compare, run_compare
from ieho_jax.tuning.compat import upgrade_compare_config
from ieho_jax.tuning.study import STUDY_VERSION, prepare_study
from ieho_jax.tuning.sweep import read_records, sweep
from ieho_jax.util.files import FileWarning

jax.devices()  # initialise the backend here: in-process CLI calls must not change devices

SMALL = dict(population_size=8, num_generations=2, T=1.0, dt=0.02, eval_dt=0.02)
CLI_SMALL = ["--population-size", "8", "--num-generations", "2", "--T", "1", "--dt", "0.02",
             "--eval-dt", "0.02"]
RANDOM = bytes(np.random.default_rng(0).integers(0, 256, 400, dtype=np.uint8))


def one_line_error(exc_info, path):
    """The error names the file (its path or its name) and fits on one line."""
    text = str(exc_info.value)
    assert "\n" not in text and len(text) < 400, text
    assert os.fspath(path) in text or os.path.basename(path) in text, text
    return text


# ----------------------------------------------------------------------------------------
# Compare directories: config.json and records/<algorithm>.json


@pytest.fixture(scope="module")
def compare_dir(tmp_path_factory):
    """A finished two-seed PSO comparison (the template every corruption starts from)."""
    out = str(tmp_path_factory.mktemp("compare") / "out")
    setup = prepare_compare(["pso"], ["scenario1"], range(2), **SMALL)
    done = report_files.open_compare_dir(out, setup.config)
    records = run_compare(setup, done=done,
                          on_batch=lambda a, rs: report_files.save_records(out, a, rs))
    return out, setup, records


def _copy(compare_dir, tmp_path):
    out, setup, records = compare_dir
    new = str(tmp_path / "c")
    shutil.copytree(out, new)
    return new, setup, records


def _redo(out, setup, done):
    """Resume the comparison; the seeds that ran again."""
    ran = []

    def on_batch(algorithm, records):
        ran.extend(r["seed"] for r in records)
        report_files.save_records(out, algorithm, records)

    run_compare(setup, done=done, on_batch=on_batch)
    return ran


def _reopen_clean(out, setup):
    with warnings.catch_warnings():
        warnings.simplefilter("error", FileWarning)  # nothing left to report
        return report_files.open_compare_dir(out, setup.config)


def _same_run(a, b):
    keys = ("algorithm", "seed", "best_gains", "best_fitness", "history", "metrics")
    return all(a[k] == b[k] for k in keys)


WHOLE_FILE = {
    "truncated": lambda data: data[: len(data) // 2],
    "empty": lambda data: b"",
    "random bytes": lambda data: RANDOM,
    "a JSON object": lambda data: b'{"algorithm": "pso", "seed": 0}',
    "a JSON number": lambda data: b"5",
    "not UTF-8": lambda data: b"\xff\xfe[" + data,
}


@pytest.mark.parametrize("kind", list(WHOLE_FILE))
def test_corrupt_records_file_is_reported_and_redone(kind, compare_dir, tmp_path):
    out, setup, good = _copy(compare_dir, tmp_path)
    path = os.path.join(out, "records", "pso.json")
    with open(path, "rb") as f:
        data = f.read()
    with open(path, "wb") as f:
        f.write(WHOLE_FILE[kind](data))
    with pytest.warns(FileWarning, match="pso.json") as caught:
        done = report_files.open_compare_dir(out, setup.config)
    assert done == []  # nothing of the damaged file is merged
    assert "redone" in str(caught[0].message)
    assert _redo(out, setup, done) == [0, 1]
    again = _reopen_clean(out, setup)
    assert [r["seed"] for r in again] == [0, 1]
    assert all(_same_run(a, b) for a, b in zip(again, good))  # the same runs, recomputed


BAD_RECORDS = {
    "missing keys (the issue's example)": lambda r: {"algorithm": "pso", "seed": 0},
    "not an object": lambda r: 7,
    "seed of the wrong type": lambda r: {**r, "seed": "0"},
    "gains of the wrong type": lambda r: {**r, "best_gains": ["a", "b", "c"]},
    "gains of the wrong shape": lambda r: {**r, "best_gains": r["best_gains"][:2]},
    "a non-finite fitness": lambda r: {**r, "best_fitness": float("nan")},
    "an infinite gain": lambda r: {**r, "best_gains": [float("inf")] + r["best_gains"][1:]},
    "a short history": lambda r: {**r, "history": r["history"][:1]},
    "another algorithm": lambda r: {**r, "algorithm": "gwo"},
    "a seed not compared": lambda r: {**r, "seed": 7},
    "metrics without a scenario": lambda r: {**r, "metrics": {"fixed_point": r["metrics"][
        "fixed_point"]}},
    "metrics of the wrong type": lambda r: {**r, "metrics": {sc: {**m, "ise_x": "big"}
                                                              for sc, m in r["metrics"].items()}},
}


@pytest.mark.parametrize("kind", list(BAD_RECORDS))
def test_bad_record_is_left_out_and_its_run_redone(kind, compare_dir, tmp_path):
    out, setup, good = _copy(compare_dir, tmp_path)
    path = os.path.join(out, "records", "pso.json")
    bad = BAD_RECORDS[kind](copy.deepcopy(good[0]))
    with open(path, "w") as f:
        json.dump([bad, good[1]], f)
    with pytest.warns(FileWarning, match=r"pso.json: left out 1 bad record\(s\) \(entry 0 "):
        done = report_files.open_compare_dir(out, setup.config)
    assert done == [good[1]]  # the good record kept as it was, the bad one not merged
    assert _redo(out, setup, done) == [0]  # just the damaged run
    again = _reopen_clean(out, setup)
    assert again[1] == good[1] and _same_run(again[0], good[0])


def test_seed_stored_twice_counts_once(compare_dir, tmp_path):
    out, setup, good = _copy(compare_dir, tmp_path)
    path = os.path.join(out, "records", "pso.json")
    with open(path, "w") as f:
        json.dump([good[0], {**good[0], "best_fitness": 9.0}, good[1]], f)
    with pytest.warns(FileWarning, match="entry 1 seed 0 again"):
        done = report_files.open_compare_dir(out, setup.config)
    assert done == good


def test_issue_example_through_the_cli(compare_dir, tmp_path, capsys):
    out, setup, good = _copy(compare_dir, tmp_path)
    with open(os.path.join(out, "records", "pso.json"), "w") as f:
        json.dump([{"algorithm": "pso", "seed": 0}, good[1]], f)
    argv = ["compare", "--out", out, "--algorithms", "pso", "--seeds", "2", "--scenarios",
            "scenario1", *CLI_SMALL]
    assert run_cli(argv) == 0
    err = capsys.readouterr().err
    warning = [line for line in err.splitlines() if "warning" in line]
    assert len(warning) == 1 and "pso.json" in warning[0] and "lacks" in warning[0], err
    assert "Traceback" not in err
    with open(os.path.join(out, "records", "pso.json")) as f:
        stored = json.load(f)
    assert [r["seed"] for r in stored] == [0, 1] and stored[1] == good[1]
    assert run_cli(argv) == 0  # every rerun is clean now
    assert "warning" not in capsys.readouterr().err


CONFIGS = {
    "truncated": lambda data: data[: len(data) // 3],
    "empty": lambda data: b"",
    "random bytes": lambda data: RANDOM,
    "a JSON list": lambda data: b"[1, 2]",
    "an object of the wrong shape": lambda data: b'{"format": "ieho_jax.compare/2"}',
    "an earlier-format object of the wrong shape": lambda data: b'{"algorithms": 5}',
    "a record of another kind": lambda data: b'{"algorithms": ["pso"], "seeds": "abc"}',
}


@pytest.mark.parametrize("kind", list(CONFIGS))
def test_corrupt_config_is_a_one_line_error(kind, compare_dir, tmp_path):
    out, setup, _ = _copy(compare_dir, tmp_path)
    path = os.path.join(out, "config.json")
    with open(path, "rb") as f:
        data = f.read()
    with open(path, "wb") as f:
        f.write(CONFIGS[kind](data))
    records = open(os.path.join(out, "records", "pso.json"), "rb").read()
    before = compiles()
    with pytest.raises(ValueError) as exc_info:
        report_files.open_compare_dir(out, setup.config, upgrade=upgrade_compare_config)
    one_line_error(exc_info, path)
    assert compiles() == before
    assert open(os.path.join(out, "records", "pso.json"), "rb").read() == records  # untouched


def test_config_or_records_that_are_directories(compare_dir, tmp_path):
    out, setup, _ = _copy(compare_dir, tmp_path)
    path = os.path.join(out, "records", "pso.json")
    os.remove(path)
    os.mkdir(path)
    with pytest.raises(ValueError) as exc_info:
        report_files.open_compare_dir(out, setup.config)
    assert "directory" in one_line_error(exc_info, path)
    os.rmdir(path)
    config = os.path.join(out, "config.json")
    os.remove(config)
    os.mkdir(config)
    with pytest.raises(ValueError) as exc_info:
        report_files.open_compare_dir(out, setup.config)
    one_line_error(exc_info, config)


# ----------------------------------------------------------------------------------------
# Controller study directories (OUT/<controller>/ compare directories)


def _study_setup():
    return prepare_study(["stsm", "pid"], ["pso"], ["scenario1"], range(2), **SMALL)


def _evaluated_record(setup, controller, seed):
    """A record with a well-formed study evaluation (synthetic: no run needed)."""
    cmp = setup.compares[controller]
    tuned = cmp.config["task"]["tuned"]
    metrics = {"ise_x": 0.1, "ise_y": 0.2, "iae_x": 0.3, "iae_y": 0.4, "diverged": False}
    scen = {m: 1.0 for m in ("ise", "iae", "peak_error", "effort", "chattering",
                             "max_torque", "effort_term", "chattering_per_s",
                             "chattering_noise_free_per_s")}
    study = {sc: dict(scen) for sc in cmp.eval_scenarios}
    study["heldout"] = {"fitness": 1.0, **scen, "diverged_fraction": 0.0,
                        **{f"{m}_per_realisation": [1.0] * setup.heldout
                           for m in ("fitness", "ise", "effort_term")}}
    return {"algorithm": "pso", "seed": seed, "tuned": list(tuned),
            "best_gains": [1.0] * len(tuned), "best_fitness": 1.0, "history": [1.0, 1.0],
            "metrics": {sc: dict(metrics) for sc in cmp.eval_scenarios},
            "run_time_s": 0.1, "study": study, "study_heldout": setup.heldout,
            "study_version": STUDY_VERSION, "controller": controller}


def test_study_directory_damaged_parts(tmp_path):
    setup = _study_setup()
    out = str(tmp_path / "study")
    done = report_study.open_study_dir(out, setup)
    assert done == {"stsm": [], "pid": []}
    good = {c: [_evaluated_record(setup, c, s) for s in (0, 1)] for c in setup.controllers}
    for c in setup.controllers:
        report_study.save_study_records(out, c, "pso", good[c])
    with warnings.catch_warnings():
        warnings.simplefilter("error", FileWarning)
        assert report_study.open_study_dir(out, setup) == good
    # A damaged study evaluation: only the evaluation is redone (the tuning is kept).
    damaged = copy.deepcopy(good["pid"])
    del damaged[0]["study"]["heldout"]["fitness_per_realisation"]
    damaged[1]["study"]["scenario1"]["ise"] = "x"
    with open(os.path.join(out, "pid", "records", "pso.json"), "w") as f:
        json.dump(damaged, f)
    with pytest.warns(FileWarning, match="study evaluation of 2 record"):
        done = report_study.open_study_dir(out, setup)
    assert done["stsm"] == good["stsm"]
    assert all("study" not in r and r["best_gains"] == g["best_gains"]
               for r, g in zip(done["pid"], good["pid"]))
    # A damaged record in a controller's directory: left out, its run redone.
    with open(os.path.join(out, "stsm", "records", "pso.json"), "w") as f:
        json.dump([{"algorithm": "pso", "seed": 0}, good["stsm"][1]], f)
    with pytest.warns(FileWarning, match="stsm.records.pso.json: left out 1 bad"):
        done = report_study.open_study_dir(out, setup)
    assert done["stsm"] == [good["stsm"][1]]
    # A corrupt study or controller config: one line naming it.
    for path in (os.path.join(out, "config.json"), os.path.join(out, "pid", "config.json")):
        saved = open(path, "rb").read()
        for data in (b"", saved[:20], RANDOM, b"[]"):
            with open(path, "wb") as f:
                f.write(data)
            with pytest.raises(ValueError) as exc_info:
                report_study.open_study_dir(out, setup)
            one_line_error(exc_info, path)
        with open(path, "wb") as f:
            f.write(saved)


# ----------------------------------------------------------------------------------------
# Sweep JSON lines


@pytest.fixture(scope="module")
def sweep_file(tmp_path_factory):
    path = str(tmp_path_factory.mktemp("sweep") / "s.jsonl")
    records = sweep(path, ["pso"], None, ["scenario1"], 2, **SMALL)
    return path, records


def _lines(path):
    with open(path, "rb") as f:
        return [line for line in f.read().split(b"\n") if line]


BAD_LINES = {
    "only a run_id (the issue's example)": lambda r: {"run_id": r["run_id"]},
    "a JSON list": lambda r: [1, 2],
    "a fitness of the wrong type": lambda r: {**r, "best_fitness": "small"},
    "a non-finite fitness": lambda r: {**r, "best_fitness": float("nan")},
    "gains of the wrong shape": lambda r: {**r, "best_gains": r["best_gains"][:1]},
    "a short history": lambda r: {**r, "history": r["history"][:1]},
    "a seed that is not an int": lambda r: {**r, "seed": 0.5},
    "no config": lambda r: {k: v for k, v in r.items() if k != "config"},
}


@pytest.mark.parametrize("kind", list(BAD_LINES) + ["not JSON"])
def test_bad_sweep_line_is_left_out_and_redone(kind, sweep_file, tmp_path):
    src, good = sweep_file
    path = str(tmp_path / "s.jsonl")
    lines = _lines(src)
    bad = b"{not json" if kind == "not JSON" else json.dumps(BAD_LINES[kind](good[0])).encode()
    with open(path, "wb") as f:
        f.write(bad + b"\n" + lines[1] + b"\n")
    with pytest.warns(FileWarning, match=r"s.jsonl: left out 1 bad line\(s\) \(line 1 "):
        assert read_records(path) == [good[1]]
    with pytest.warns(FileWarning, match="line 1"):
        records = sweep(path, ["pso"], None, ["scenario1"], 2, **SMALL)
    assert records[1] == good[1]  # the good line kept, byte for byte below
    assert _same_run(records[0], good[0])  # seed 0 redone
    after = _lines(path)
    assert after[:2] == [bad, lines[1]] and len(after) == 3  # append-only: just the redo


def test_truncated_sweep_file_redoes_the_cut_run(sweep_file, tmp_path):
    src, good = sweep_file
    path = str(tmp_path / "s.jsonl")
    data = open(src, "rb").read()
    cut = data.index(b"\n") + 1 + 40  # the second line cut short
    with open(path, "wb") as f:
        f.write(data[:cut])
    with pytest.warns(FileWarning, match="partial last line"):
        records = sweep(path, ["pso"], None, ["scenario1"], 2, **SMALL)
    assert records[0] == good[0] and _same_run(records[1], good[1])
    assert len(_lines(path)) == 2


@pytest.mark.parametrize("data", [RANDOM, b"\x00" * 100, b"hello\nworld\n", b"PK\x03\x04..."])
def test_a_file_that_is_not_a_sweep_is_refused_before_compiling(data, tmp_path):
    path = str(tmp_path / "s.jsonl")
    with open(path, "wb") as f:
        f.write(data)
    before = compiles()
    with pytest.raises(ValueError, match="not a sweep records file") as exc_info:
        sweep(path, ["pso"], None, ["scenario1"], 2, **SMALL)
    one_line_error(exc_info, path)
    assert compiles() == before and open(path, "rb").read() == data  # untouched


def test_issue_sweep_example_through_the_cli(sweep_file, tmp_path, capsys):
    src, good = sweep_file
    path = str(tmp_path / "s.jsonl")
    with open(path, "wb") as f:
        f.write(json.dumps({"run_id": good[0]["run_id"]}).encode() + b"\n")
    argv = ["sweep", "--out", path, "--algorithms", "pso", "--seeds", "2", *CLI_SMALL]
    assert run_cli(argv) == 0
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert [line for line in err.splitlines() if "warning" in line][0].startswith(
        f"ieho-jax sweep: warning: {path}: left out 1 bad line(s) (line 1 lacks")
    assert [r["seed"] for r in read_records(path, warn=False)] == [0, 1]


def test_empty_sweep_file_runs_everything(sweep_file, tmp_path):
    _, good = sweep_file
    path = str(tmp_path / "s.jsonl")
    open(path, "wb").close()
    with warnings.catch_warnings():
        warnings.simplefilter("error", FileWarning)
        records = sweep(path, ["pso"], None, ["scenario1"], 2, **SMALL)
    assert all(_same_run(a, b) for a, b in zip(records, good)) and len(_lines(path)) == 2


# ----------------------------------------------------------------------------------------
# Checkpoints


TUNE = dict(population_size=8, num_generations=2, T=1.0, dt=0.02, eval_dt=0.02)


@pytest.fixture(scope="module")
def checkpoint_file(tmp_path_factory):
    path = str(tmp_path_factory.mktemp("ckpt") / "run.npz")
    result = ieho_jax.tune("pso", seed=1, checkpoint=path, **TUNE)
    return path, result


def _rewrite_npz(src, path, drop=(), **replace):
    with np.load(src) as z:
        arrays = {k: z[k] for k in z.files if k not in drop}
    arrays.update(replace)
    with open(path, "wb") as f:
        np.savez(f, **arrays)


def _meta(src):
    with np.load(src) as z:
        return json.loads(str(z["meta"]))


CHECKPOINTS = {
    "truncated": lambda src, path: open(path, "wb").write(open(src, "rb").read()[:300]),
    "cut at the end": lambda src, path: open(path, "wb").write(open(src, "rb").read()[:-30]),
    "empty": lambda src, path: open(path, "wb").close(),
    "random bytes": lambda src, path: open(path, "wb").write(RANDOM),
    "a .npy array": lambda src, path: np.save(open(path, "wb"), np.zeros(3)),
    "another .npz": lambda src, path: np.savez(open(path, "wb"), x=np.zeros(3)),
    "meta not JSON": lambda src, path: _rewrite_npz(src, path, meta=np.asarray("{")),
    "meta of the wrong shape": lambda src, path: _rewrite_npz(
        src, path, meta=np.asarray(json.dumps({"format": ckpt.FORMAT, "done": "2"}))),
    "meta a JSON list": lambda src, path: _rewrite_npz(src, path, meta=np.asarray("[1]")),
    "a missing leaf": lambda src, path: _rewrite_npz(src, path, drop=("leaf_1",)),
    "a history of the wrong length": lambda src, path: _rewrite_npz(
        src, path, history=np.zeros(5, np.float32)),
    "a leaf of another shape": lambda src, path: _rewrite_npz(
        src, path, leaf_2=np.zeros((3, 3, 3), np.float32)),
    "a fingerprint that is not an object": lambda src, path: _rewrite_npz(
        src, path, meta=np.asarray(json.dumps({**_meta(src), "fingerprint": [1]}))),
}


@pytest.mark.parametrize("kind", list(CHECKPOINTS))
def test_corrupt_checkpoint_is_a_one_line_error_before_compiling(kind, checkpoint_file,
                                                                  tmp_path):
    src, result = checkpoint_file
    path = str(tmp_path / "run.npz")
    CHECKPOINTS[kind](src, path)
    data = open(path, "rb").read()
    before = compiles()
    with pytest.raises(ValueError) as exc_info:
        ieho_jax.tune("pso", seed=1, checkpoint=path, **TUNE)
    text = one_line_error(exc_info, path)
    assert "checkpoint" in text and compiles() == before
    assert open(path, "rb").read() == data  # left as it was
    os.remove(path)  # the advice of the message: delete it, and the run starts afresh
    again = ieho_jax.tune("pso", seed=1, checkpoint=path, **TUNE)
    assert again.best_gains == result.best_gains
