"""Outputs that cannot be written are refused before the run (nothing compiled, nothing left
behind); stored configs keep the values the user gave, so a compare directory made in float32
resumes under x64."""

import json
import os

import jax
import pytest
from compile_events import compiles
from precision import x64

from ieho_jax.cli import main as cli_main
from ieho_jax.report import files as report_files
from ieho_jax.tuning import prepare_compare, run_compare
from ieho_jax.tuning.sweep import prepare_sweep
from ieho_jax.util.files import check_out_dir

jax.devices()  # initialise the backend here: in-process CLI calls must not change devices

SMALL = dict(population_size=8, num_generations=2, T=1.0, dt=0.02, eval_dt=0.02)
CLI_SMALL = ["--population-size", "8", "--num-generations", "2", "--T", "1", "--dt", "0.02",
             "--eval-dt", "0.02"]


def refused(argv, capsys, *words):
    """The CLI exits 2 with one line naming ``words``, having compiled nothing."""
    before = compiles()
    try:
        rc = cli_main(argv)
    except SystemExit as exc:
        rc = exc.code
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1, err
    assert all(w in err for w in words), err
    assert compiles() == before
    return err


def _tree(path):
    return sorted(os.path.relpath(os.path.join(d, n), path)
                  for d, dirs, files in os.walk(path) for n in dirs + files)


@pytest.mark.parametrize("blocked", ["result.json", "convergence.png", "trajectory.png"])
def test_tune_out_with_a_directory_in_the_way(blocked, tmp_path, capsys):
    out = tmp_path / "out"
    (out / blocked).mkdir(parents=True)
    refused(["tune", "--algorithm", "pso", "--out", str(out), *CLI_SMALL], capsys,
            "cannot write to output directory", blocked, "is a directory")
    assert _tree(out) == [blocked]


def test_refused_tune_leaves_no_new_directory(tmp_path, capsys):
    new = tmp_path / "new" / "deeper"
    refused(["tune", "--algorithm", "ieho", "--num-clans", "3", "--out", str(new), *CLI_SMALL],
            capsys, "--num-clans")
    assert not (tmp_path / "new").exists()
    blocker = tmp_path / "file"
    blocker.write_text("x")
    refused(["tune", "--out", str(blocker / "o"), *CLI_SMALL], capsys, "is a file")
    refused(["tune", "--out", str(blocker), *CLI_SMALL], capsys, "is a file")
    assert blocker.read_text() == "x"


@pytest.mark.parametrize("blocked", ["table4.md", "fig7_convergence.png", "records.json",
                                     "records/pso.json"])
def test_compare_out_checked_before_the_run(blocked, tmp_path, capsys):
    out = tmp_path / "out"
    (out / blocked).mkdir(parents=True)
    before = _tree(out)
    refused(["compare", "--out", str(out), "--algorithms", "pso", "--seeds", "1",
             "--scenarios", "scenario1", *CLI_SMALL], capsys, blocked, "is a directory")
    assert _tree(out) == before  # no config.json, no records


def test_study_out_checked_before_the_run(tmp_path, capsys):
    out = tmp_path / "out"
    (out / "pid" / "records" / "pso.json").mkdir(parents=True)
    before = _tree(out)
    refused(["compare", "--controllers", "stsm,pid", "--out", str(out), "--algorithms", "pso",
             "--seeds", "1", "--scenarios", "scenario1", *CLI_SMALL], capsys,
            "pid/records/pso.json", "is a directory")
    assert _tree(out) == before


def test_sweep_part_with_nothing_to_run_leaves_no_file(tmp_path, capsys):
    out = tmp_path / "s.jsonl"
    refused(["sweep", "--out", str(out), "--algorithms", "pso", "--part", "3/4", *CLI_SMALL],
            capsys, "part 3/4", "holds no runs")
    assert not out.exists()
    # a missing directory is accepted (made by the first append), and nothing is made yet
    prepare_sweep(str(tmp_path / "missing" / "s.jsonl"), ["pso"], **SMALL)
    assert list(tmp_path.iterdir()) == []


def test_check_out_dir_creates_nothing(tmp_path):
    target = tmp_path / "a" / "b"
    assert check_out_dir(str(target), ["x.json", "sub/y.json"]) == str(target)
    assert list(tmp_path.iterdir()) == []
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "b").write_text("")
    with pytest.raises(ValueError, match="it is a file"):
        check_out_dir(str(target))
    (tmp_path / "sub").write_text("")
    with pytest.raises(ValueError, match="'sub' there is a file"):
        check_out_dir(str(tmp_path), ["sub/y.json"])


# ----------------------------------------------------------------------------------------
# Stored configs keep the values given: float32 and x64 runs share their directories


COMPARE = dict(hyperparams={"pso": {"w": 0.9}}, penalty=1e5, rho=1e-3, **SMALL)


def test_config_holds_the_values_given():
    kwargs = {**COMPARE, "hyperparams": {"pso": {"w": 0.9}, "ieho": {"num_clans": 2}}}
    config = prepare_compare(["pso", "ieho"], ["scenario1"], range(1), **kwargs).config
    assert config["hyperparams"]["pso"] == {"w": 0.9, "c1": 0.9, "c2": 1.4,
                                            "vmax_fraction": 0.2}  # not 0.8999999761581421
    assert config["hyperparams"]["ieho"]["beta"] == 0.4  # a default, as its literal
    with x64():
        wide = prepare_compare(["pso", "ieho"], ["scenario1"], range(1), **kwargs).config
    assert wide == {**config, "x64": True}  # the same values; the precision recorded


def test_compare_dir_made_in_float32_is_not_mixed_with_x64(tmp_path):
    out = str(tmp_path / "c")
    setup = prepare_compare(["pso"], ["scenario1"], range(2), **COMPARE)
    done = report_files.open_compare_dir(out, setup.config)
    run_compare(setup, done=done, on_batch=lambda a, rs: report_files.save_records(out, a, rs))
    with x64():  # its float32 records would be mixed with float64 ones: refused
        wide = prepare_compare(["pso"], ["scenario1"], range(2), **COMPARE)
        with pytest.raises(ValueError, match="holds a run in float32 and this run is in "
                           "float64"):
            report_files.open_compare_dir(out, wide.config)
    # A directory an earlier version wrote in float32 (rounded values) resumes too.
    path = os.path.join(out, "config.json")
    with open(path) as f:
        config = json.load(f)
    config["hyperparams"]["pso"] = {"w": 0.8999999761581421, "c1": 0.8999999761581421,
                                    "c2": 1.399999976158142, "vmax_fraction": 0.20000000298023224}
    with open(path, "w") as f:
        json.dump(config, f)
    assert len(report_files.open_compare_dir(out, setup.config)) == 2
    slower = {**COMPARE, "hyperparams": {"pso": {"w": 0.8}}}
    other = prepare_compare(["pso"], ["scenario1"], range(2), **slower)
    with pytest.raises(ValueError, match=r"hyperparams.pso.w \(0.9 there, 0.8 now\)"):
        report_files.open_compare_dir(out, other.config)


def test_sweep_run_ids_agree_between_float32_and_x64(tmp_path):
    def ids():
        setup = prepare_sweep(str(tmp_path / "s.jsonl"), ["pso"], {"w": [0.5, 0.7]},
                              ["scenario1"], 2, **SMALL)
        return [i for batch in setup.batches for i in batch.ids.values()]

    narrow = ids()
    with x64():
        assert ids() == narrow


# ----------------------------------------------------------------------------------------
# Paths built from names stay inside the output directory


def _strict_json(text):
    """json.loads that refuses NaN / Infinity (what standard JSON readers do)."""
    def refuse(token):
        raise ValueError(f"non-standard JSON token {token}")

    return json.loads(text, parse_constant=refuse)


def test_an_algorithm_name_cannot_put_records_outside_out(tmp_path):
    """An unregistered factory carries any name (its __name__): '../../evil' made
    records/<name>.json land outside --out; refused before anything is created."""
    from ieho_jax.optimizers.pso import make_pso

    def factory(population_size, num_dims, **kw):
        return make_pso(population_size, num_dims, **kw)

    factory.__name__ = "../../evil"
    setup = prepare_compare([factory], ["scenario2"], 1, **SMALL)
    assert setup.config["algorithms"] == ["../../evil"]
    with pytest.raises(ValueError, match="algorithm name '../../evil' cannot be part of a file"):
        report_files.open_compare_dir(str(tmp_path / "out"), setup.config)
    with pytest.raises(ValueError, match="cannot be part of a file"):
        report_files.save_records(str(tmp_path / "out"), "../../evil", [], setup.config)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("scenario", ["x/../../escaped", "..", "."])
def test_a_scenario_name_cannot_put_a_figure_outside_out(scenario, tmp_path):
    config = prepare_compare(["pso"], ["scenario2"], 1, **SMALL).config
    config = {**config, "scenarios": [scenario]}
    with pytest.raises(ValueError, match="scenario name .* cannot be part of a file"):
        report_files.open_compare_dir(str(tmp_path / "out"), config)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("controller, match", [
    ("../evil", "cannot be part of a file"),
    (".", "cannot be part of a file"),
    ("config.json", "the name of one of the study's own files"),
    ("records.json", "the name of one of the study's own files"),
])
def test_a_controller_name_cannot_leave_or_collide_with_the_study_dir(controller, match,
                                                                        tmp_path):
    """A study's <controller>/ directory: '../evil' wrote outside --out, '.' collided with
    the study's config.json (a value passed unregistered may still carry such a name)."""
    from ieho_jax.report import study as report_study
    from ieho_jax.tuning.study import prepare_study

    setup = prepare_study(["stsm"], ["pso"], ["scenario2"], 1, **SMALL)
    setup = setup._replace(compares={controller: setup.compares["stsm"]},
                           controllers=(controller,))
    with pytest.raises(ValueError, match=match):
        report_study.open_study_dir(str(tmp_path / "out"), setup)
    assert list(tmp_path.iterdir()) == []
    if controller in ("../evil", "."):
        with pytest.raises(ValueError, match=match):
            report_study.save_study_records(str(tmp_path / "out"), controller, "pso", [])


def test_out_path_joins_plain_names_only(tmp_path):
    from ieho_jax.util.files import out_path

    assert out_path(str(tmp_path), "pid", "records", "pso.json") == str(
        tmp_path / "pid" / "records" / "pso.json")
    for bad in ("", ".", "..", "a/b", "../x", "/abs", "a\0b"):
        with pytest.raises(ValueError, match="cannot be part of a file name"):
            out_path(str(tmp_path), bad)


# ----------------------------------------------------------------------------------------
# One JSON writer: unavailable metrics as null, never NaN or Infinity


def test_every_json_writer_writes_null_for_unavailable_numbers(tmp_path):
    from ieho_jax.tuning.records import append_record, open_append
    from ieho_jax.util.files import atomic_write_json, json_text

    nan, inf = float("nan"), float("inf")
    value = {"peak_error": nan, "rows": [1.0, inf, -inf], "pair": (nan, 2.0),
             "nested": {"x": [{"y": nan}]}}
    expected = {"peak_error": None, "rows": [1.0, None, None], "pair": [None, 2.0],
                "nested": {"x": [{"y": None}]}}
    path = tmp_path / "a.json"
    atomic_write_json(str(path), value)
    assert _strict_json(path.read_text()) == expected
    fd = open_append(str(tmp_path / "s.jsonl"))
    try:
        append_record(fd, value)
    finally:
        os.close(fd)
    (line,) = (tmp_path / "s.jsonl").read_text().splitlines()
    assert _strict_json(line) == expected
    assert _strict_json(json_text(value, indent=None)) == expected
