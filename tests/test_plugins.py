"""User values on the command line: ``--import MODULE`` and the ``ieho_jax.plugins`` entry
points (a tiny plugin package written to tmp_path, run in a subprocess), recorded in configs."""

import json
import os
import subprocess
import sys
import textwrap

import pytest

import ieho_jax
from ieho_jax import cli
from ieho_jax.util.errors import ParameterError

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TINY = ["--T", "1", "--dt", "0.01", "--eval-dt", "0.01", "--population-size", "8",
        "--num-generations", "2"]

# The README's PD controller, cut down to a proportional law (two gains, no state).
PLUGIN = textwrap.dedent('''
    from typing import NamedTuple

    import jax.numpy as jnp
    import ieho_jax


    class S(NamedTuple):
        z: jnp.ndarray


    def law(gains, inp, state, ctx):
        kp, kw = gains
        return ((inp.u_ref_dot + kp * inp.e_v) / ctx.g1,
                (inp.w_ref_dot + kw * inp.e_w) / ctx.g2, state)


    ieho_jax.register_controller(ieho_jax.Controller(
        name="{name}",
        gains=(ieho_jax.Gain("kp", 0.1, 50.0, "1/s", default=5.0),
               ieho_jax.Gain("kw", 0.1, 50.0, "1/s", default=5.0)),
        init=ieho_jax.zeros_init(S), law=law))
''')


def _write_plugin(directory, module: str, name: str) -> None:
    with open(os.path.join(directory, f"{module}.py"), "w") as fh:
        fh.write(PLUGIN.replace("{name}", name))


def _cli(args, pythonpath, cwd):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([ROOT, *pythonpath])}
    return subprocess.run([sys.executable, "-m", "ieho_jax", *args], capture_output=True,
                          text=True, timeout=300, env=env, cwd=cwd)


def test_import_flag_reaches_a_registered_controller(tmp_path, monkeypatch):
    _write_plugin(tmp_path, "mypd", "pd")
    # the README's spelling: --import before the command (also accepted after it)
    proc = _cli(["--import", "mypd", "tune", "--controller", "pd", "--algorithm", "pso",
                 "--json", *TINY], [str(tmp_path)], tmp_path)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["controller"] == "pd" and out["tuned"] == ["kp", "kw"]
    assert out["config"]["imports"] == ["mypd"]
    # tune(**config) imports the module again (here nothing has registered "pd" yet)
    assert "pd" not in ieho_jax.CONTROLLERS
    monkeypatch.syspath_prepend(str(tmp_path))
    try:
        again = ieho_jax.tune(**out["config"])
        assert again.controller == "pd" and list(again.best_gains) == out["best_gains"]
        assert again.config == out["config"]
    finally:
        ieho_jax.CONTROLLERS.pop("pd", None)
        sys.modules.pop("mypd", None)


def _dist_info(site, module: str, entry: str) -> None:
    dist = site / f"{module}-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {module}\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text(f"[ieho_jax.plugins]\n{entry}\n")


def test_entry_point_plugin_is_loaded_by_the_cli(tmp_path, capsys):
    site = tmp_path / "site"
    site.mkdir()
    _write_plugin(site, "epplugin", "pd_ep")
    _dist_info(site, "epplugin", "mine = epplugin")
    simulate = ["simulate", "--controller", "pd_ep", "--gains", "2", "3", "--T", "1", "--json"]
    proc = _cli(simulate, [str(site)], tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["fitness"] > 0
    # without the plugin on the path (this process) the name is an invalid choice
    with pytest.raises(SystemExit):
        cli.main(simulate)
    assert "invalid choice: 'pd_ep'" in capsys.readouterr().err


def test_broken_plugin_and_missing_module_are_one_line_errors(tmp_path, capsys):
    site = tmp_path / "site"
    site.mkdir()
    (site / "broken.py").write_text("raise RuntimeError('boom')\n")
    _dist_info(site, "broken", "bad = broken")
    proc = _cli(["simulate", "--help"], [str(site)], tmp_path)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        "ieho-jax: error: plugin 'bad' of broken (ieho_jax.plugins entry point 'broken') "
        "failed to load: RuntimeError: boom"]
    assert cli.main(["tune", "--import", "no_such_module_xyz", *TINY]) == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        "ieho-jax: error: --import: cannot import module 'no_such_module_xyz'; it must be "
        "importable (on PYTHONPATH or installed)"]


def test_imports_of_reads_every_spelling():
    assert cli.imports_of(["--import", "a", "tune", "--import=b.c", "--T", "1"]) == ["a", "b.c"]
    assert cli.imports_of(["tune", "--", "--import", "x"]) == []
    assert cli.imports_of(["tune", "--import"]) == []  # argparse reports the missing value
    # every command accepts the flag
    parser = cli.build_parser()
    for command in cli.COMMANDS:
        args = parser.parse_args(["--import", "a", command, "--import", "b"]
                                 + (["--out", "x"] if command in ("compare", "sweep") else []))
        assert args.imports == ["b"] or args.imports == ["a", "b"]


def test_configs_record_imports_only_when_given(tmp_path, monkeypatch):
    _write_plugin(tmp_path, "myconfplugin", "pd_conf")
    monkeypatch.syspath_prepend(str(tmp_path))
    from ieho_jax.tuning import prepare_compare, prepare_sweep
    from ieho_jax.tuning.study import prepare_study

    try:
        kw = dict(population_size=8, num_generations=2, T=1.0, dt=0.01, eval_dt=0.01)
        plain = prepare_compare(["pso"], ["scenario1"], 1, **kw).config
        assert "imports" not in plain
        setup = prepare_compare(["pso"], ["scenario1"], 1, controller="pd_conf",
                                imports=["myconfplugin"], **kw)
        assert setup.config["imports"] == ["myconfplugin"]
        study = prepare_study(["pd_conf", "stsm"], ["pso"], ["scenario1"], 1,
                              imports=("myconfplugin",), **kw)
        assert study.config["imports"] == ["myconfplugin"]
        assert study.config["compare"]["pd_conf"]["imports"] == ["myconfplugin"]
        sweep_plain = prepare_sweep(tmp_path / "a.jsonl", ["pso"], None, ["scenario1"], 1, **kw)
        assert "imports" not in sweep_plain.config
        assert all("imports" not in c for b in sweep_plain.batches for c in b.configs.values())
        sweep = prepare_sweep(tmp_path / "b.jsonl", ["pso"], None, ["scenario1"], 1,
                              imports="myconfplugin", **kw)
        assert sweep.config["imports"] == ["myconfplugin"]
        (batch,) = sweep.batches
        assert batch.configs[0]["imports"] == ["myconfplugin"]
        # a run id covers the imports (the same run without them is another run)
        assert batch.ids[0] != sweep_plain.batches[0].ids[0]
    finally:
        ieho_jax.CONTROLLERS.pop("pd_conf", None)


@pytest.mark.parametrize("imports, match", [
    (["no_such_module_xyz"], "{imports}: cannot import module 'no_such_module_xyz'"),
    (["not a module"], "{imports}: 'not a module' is not a module name"),
    ([3], "{imports} must hold module names"),
])
def test_bad_imports_are_refused_before_anything_runs(imports, match):
    with pytest.raises(ParameterError) as info:
        ieho_jax.tune("pso", imports=imports, population_size=8, num_generations=2, T=1.0)
    assert info.value.template.startswith(match)
