"""A controller study's search boxes (``--bounds stsm.k2=0,30``, unqualified names for every
controller that tunes them, refusals before compiling) and settings every controller gets
(``--rho``)."""

import json

import pytest
from cli_run import run_cli

from ieho_jax.tuning import study

TINY = ["--algorithms", "pso", "--seeds", "1", "--population-size", "8",
        "--num-generations", "2", "--T", "2", "--dt", "0.01", "--eval-dt", "0.01",
        "--scenarios", "scenario2"]


def _box(setup, controller, name):
    task = setup.compares[controller].task
    i = task.tuned.index(name)
    return task.lower[i], task.upper[i]


def test_qualified_and_unqualified_bounds_reach_their_controllers_configs():
    setup = study.prepare_study(["stsm", "smc", "pid"], ["pso"], tuned="k_x",
                                bounds={"stsm.k2": (0.0, 30.0), "k_x": (0.1, 5.0),
                                        "phi": (0.001, 10.0), "smc.k_x": (0.2, 4.0)})
    assert _box(setup, "stsm", "k2") == (0.0, 30.0)
    assert _box(setup, "stsm", "k_x") == (0.1, 5.0)
    assert _box(setup, "pid", "k_x") == (0.1, 5.0)
    assert _box(setup, "smc", "k_x") == (0.2, 4.0)  # the qualified name wins
    assert _box(setup, "smc", "phi") == (0.001, 10.0)
    default = study.prepare_study(["stsm", "smc", "pid"], ["pso"], tuned="k_x")
    assert _box(setup, "stsm", "k1") == _box(default, "stsm", "k1")  # the rest untouched
    assert setup.compares["pid"].config == default.compares["pid"].config | {
        "task": setup.compares["pid"].config["task"]}
    # each controller's compare config (and so the study's) records its own box
    cfg = setup.config["compare"]
    assert cfg["stsm"]["task"]["bounds"]["k2"] == [0.0, 30.0]
    assert cfg["smc"]["task"]["bounds"]["k_x"] == [0.2, 4.0]
    assert cfg["pid"]["task"]["bounds"]["k_x"] == [0.1, 5.0]
    assert cfg["smc"]["task"]["bounds"] != default.config["compare"]["smc"]["task"]["bounds"]


def test_explicit_default_boxes_give_the_default_config():
    """The benchmark's "contract" box: each controller's own Gain bounds given explicitly
    write the same configs as no bounds (a resumable run)."""
    from ieho_jax.physics.controllers import get_controller

    names = ["stsm", "smc", "pid"]
    bounds = {f"{c}.{g.name}": (g.lower, g.upper) for c in names
              for g in get_controller(c).gains}
    given = study.prepare_study(names, ["pso"], bounds=bounds, objective="paper")
    default = study.prepare_study(names, ["pso"], objective="paper")
    assert given.config == default.config
    # realistic widens stsm's default box (docs/model.md#default_boxes): only smc, pid agree
    given = study.prepare_study(names, ["pso"], bounds=bounds, objective="realistic")
    default = study.prepare_study(names, ["pso"], objective="realistic")
    assert given.config["compare"]["stsm"] != default.config["compare"]["stsm"]
    for c in ("smc", "pid"):
        assert given.config["compare"][c] == default.config["compare"][c]


@pytest.mark.parametrize("bounds, match", [
    ({"k_x": (0.1, 3.0)}, "'k_x', which no listed controller tunes"),
    ({"phi": (0.001, 1.0)}, "'phi', which no listed controller tunes"),  # smc not listed
    ({"pid.k2": (0.0, 3.0)}, "pid does not tune 'k2'"),
    ({"smc.phi": (0.001, 1.0)}, "'smc' is not a listed controller"),
    ({"lqr.k2": (0.0, 3.0)}, "'lqr' is not a listed controller"),
])
def test_bounds_no_listed_controller_tunes_are_refused(bounds, match):
    with pytest.raises(ValueError, match=match):
        study.prepare_study(["stsm", "pid"], ["pso"], bounds=bounds)


def test_cli_refuses_a_stray_bound_in_one_line_before_compiling(tmp_path, capsys):
    out = tmp_path / "x"
    rc = run_cli(["compare", "--controllers", "stsm,pid", *TINY, "--bounds", "smc.phi=0,1",
                  "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "'smc' is not a listed controller" in err and "\n" not in err
    assert not out.exists()


class _Stop(Exception):
    pass


def test_cli_bounds_and_rho_reach_every_controller(tmp_path, monkeypatch):
    seen = {}
    real = study.prepare_study

    def spy(*args, **kwargs):
        seen["setup"] = real(*args, **kwargs)
        raise _Stop

    monkeypatch.setattr(study, "prepare_study", spy)
    with pytest.raises(_Stop):
        run_cli(["compare", "--controllers", "stsm,smc,pid", *TINY, "--objective",
                 "realistic", "--rho", "0.01", "--bounds", "stsm.k2=0,30", "--bounds",
                 "Kd=0,2", "--out", str(tmp_path / "x")])
    setup = seen["setup"]
    for c in ("stsm", "smc", "pid"):
        assert setup.compares[c].task.rho == 0.01
        assert setup.compares[c].config["task"]["rho"] == 0.01
    assert _box(setup, "stsm", "k2") == (0.0, 30.0)
    assert _box(setup, "pid", "Kd") == (0.0, 2.0)
    json.dumps(setup.config)  # the study's config stays JSON


def _script():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parent.parent / "benchmarks" / "controller_study.py"
    spec = importlib.util.spec_from_file_location("controller_study_script", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_benchmark_plans_every_objective_box_and_rho_part(tmp_path):
    cs = _script()
    args = cs.parse(["--out", str(tmp_path)])
    parts = cs.plan_parts(args)
    assert len(parts) == 2 * 2 * 4  # realistic, hardware x contract, default x 4 rho
    own = [p for p in parts if not p["sweep"]]
    assert {p["key"] for p in own} == {f"{o}/{b}/rho0.001" for o in ("realistic", "hardware")
                                       for b in ("contract", "default")}
    assert all("--rho" not in p["extra"] for p in own)  # the objective's own rho: no flag
    default = next(p for p in own if p["box"] == "default")
    assert default["extra"] == [] and default["algorithms"] == ["ieho", "pso", "cmaes"]
    assert default["seeds"] == 10
    assert default["dir"] == str(tmp_path / default["objective"] / "default" / "rho0.001")
    cut = cs.plan_parts(cs.parse(["--out", str(tmp_path), "--boxes", "contract,wide",
                                  "--rho-objectives", "realistic", "--rho-boxes", "wide",
                                  "--rho-algorithms", "ieho", "--rho-seeds", "4"]))
    sweep = [p for p in cut if p["sweep"]]
    assert {p["key"] for p in sweep} == {"realistic/wide/rho0", "realistic/wide/rho0.0001",
                                         "realistic/wide/rho0.01"}
    assert all(p["algorithms"] == ["ieho"] and p["seeds"] == 4 for p in sweep)
    assert next(p for p in sweep if p["rho"] == 0.01)["extra"][-2:] == ["--rho", "0.01"]
    assert len(cut) == 4 + 3
    # one objective's own-rho parts cut to a budget; the others keep --algorithms
    per = cs.plan_parts(cs.parse(["--out", str(tmp_path), "--objective-algorithms",
                                  "hardware=ieho,cmaes", "--rhos", "1e-3"]))
    assert {p["objective"]: p["algorithms"] for p in per} == {
        "realistic": ["ieho", "pso", "cmaes"], "hardware": ["ieho", "cmaes"]}
    with pytest.raises(SystemExit):
        cs.parse(["--out", str(tmp_path), "--objective-algorithms", "paper=ieho"])
    boxes = cs.plan_parts(cs.parse(["--out", str(tmp_path), "--boxes", "contract,default,wide",
                                    "--objective-boxes", "hardware=contract", "--rhos", "1e-3"]))
    assert sorted(p["key"] for p in boxes) == [
        "hardware/contract/rho0.001", "realistic/contract/rho0.001",
        "realistic/default/rho0.001", "realistic/wide/rho0.001"]
    with pytest.raises(SystemExit):
        cs.parse(["--out", str(tmp_path), "--objective-boxes", "hardware=narrow"])


def test_benchmark_boxes_pass_the_gain_bounds_in_tuned_order(tmp_path):
    from ieho_jax.physics.controllers import get_controller

    cs = _script()
    args = cs.parse(["--out", str(tmp_path), "--controllers", "stsm,pid", "--boxes",
                     "contract,wide"])
    flags = cs.box_flags("contract", args)
    items = flags[1::2]
    assert flags[::2] == ["--bounds"] * len(items)
    expected = [(c, g) for c in ("stsm", "pid") for g in get_controller(c).gains]
    assert items == [f"{c}.{g.name}={float(g.lower)!r},{float(g.upper)!r}"
                     for c, g in expected]
    assert items[:3] == ["stsm.k1=0.01,30.0", "stsm.lam=0.01,30.0", "stsm.k2=0.0,1.0"]
    # the wide box, without the items of a controller not listed (smc.phi)
    assert cs.box_flags("wide", args)[1::2] == ["stsm.k1=0.01,100", "stsm.k2=0,30",
                                                "pid.Ki=0,2000"]


def test_python_compare_with_controllers_is_a_study(monkeypatch):
    from ieho_jax.tuning import compare

    with pytest.raises(ValueError, match="'smc' is not a listed controller"):
        compare(["pso"], controllers=["stsm", "pid"], bounds={"smc.phi": (0.001, 1.0)})
    seen = {}

    def fake_run(setup, **kwargs):
        seen["setup"] = setup
        return {}

    monkeypatch.setattr(study, "run_study", fake_run)
    assert compare(["pso"], controllers=["stsm", "pid"], seeds=1,
                   bounds={"stsm.k2": (0.0, 30.0), "Kd": (0.0, 2.0)}, rho=1e-4) == {}
    setup = seen["setup"]
    assert _box(setup, "stsm", "k2") == (0.0, 30.0) and _box(setup, "pid", "Kd") == (0.0, 2.0)
    assert {setup.compares[c].task.rho for c in ("stsm", "pid")} == {1e-4}
