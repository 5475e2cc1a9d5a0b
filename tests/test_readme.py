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
