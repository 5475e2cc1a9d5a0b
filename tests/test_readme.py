"""The README's Python example runs as written, and its commands name real CLI commands."""

import os
import re

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _readme():
    with open(os.path.join(ROOT, "README.md"), encoding="utf-8") as fh:
        return fh.read()


def test_readme_python_example_runs(capsys):
    blocks = re.findall(r"```python\n(.*?)```", _readme(), re.S)
    assert blocks, "README has no Python example"
    namespace: dict = {}
    exec(compile(blocks[0], "README.md", "exec"), namespace)
    assert len(namespace["result"].history) == 10
    assert namespace["res"].best_fitness.shape == (8,)


def test_readme_test_command_matches_ci():
    readme = _readme()
    with open(os.path.join(ROOT, ".ci", "run"), encoding="utf-8") as fh:
        ci = fh.read()
    command = "python -m pytest -q -n 2"
    assert command in readme and command.replace("python ", "python3 ") in ci


def test_readme_user_controller_tunes_as_written():
    blocks = re.findall(r"```python\n(.*?)```", _readme(), re.S)
    (block,) = [b for b in blocks if "ieho_jax.Controller(" in b]
    import ieho_jax

    namespace: dict = {}
    try:
        exec(compile(block, "README.md", "exec"), namespace)
        result = namespace["result"]
        assert result.controller == "pd" and result.tuned == ("kp", "kd")
        assert set(result.best_values) == {"kp", "kd"}
        assert len(result.history) == 10 and result.best_fitness < 1.0
        assert ieho_jax.CONTROLLERS["pd"] is namespace["pd"]  # registered by name
        again = ieho_jax.tune(**result.config)  # its config names the registered controller
        assert again.best_gains == result.best_gains
    finally:
        ieho_jax.CONTROLLERS.pop("pd", None)


def test_readme_controllers_block_runs():
    blocks = re.findall(r"```python\n(.*?)```", _readme(), re.S)
    (block,) = [b for b in blocks if 'controller="pid"' in b]
    import ieho_jax

    namespace = {"ieho_jax": ieho_jax}
    exec(compile(block, "README.md", "exec"), namespace)
    assert namespace["r"].tuned == ("c", "K", "phi", "k_x", "k_y")
    assert 0.1 <= namespace["r"].best_gains[3] <= 3.0  # the k_x bounds as written
    assert not bool(namespace["m"].diverged)


def test_readme_user_optimizer_runs_as_written():
    blocks = re.findall(r"```python\n(.*?)```", _readme(), re.S)
    (block,) = [b for b in blocks if "ieho_jax.Strategy(" in b]
    import ieho_jax

    namespace: dict = {}
    try:
        exec(compile(block, "README.md", "exec"), namespace)
        hill = namespace["hill"]
        assert hill.algorithm == "hill" and len(hill.history) == 10  # the strategy's name
        assert all(a >= b for a, b in zip(hill.history, hill.history[1:]))  # best-so-far
        assert hill.best_fitness < 1.0 and hill.num_evaluations == 400
        assert ieho_jax.OPTIMIZERS["hill"] is namespace["make_hill"]
        again = ieho_jax.tune("hill", population_size=40, num_generations=10, T=20.0, seed=0)
        assert again.best_solution == hill.best_solution  # by name: the same run
        assert ieho_jax.tune(**hill.config).best_solution == hill.best_solution  # README
    finally:
        ieho_jax.OPTIMIZERS.pop("hill", None)
