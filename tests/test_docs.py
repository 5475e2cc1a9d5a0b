"""The documentation: the project cites only its own model reference, every cited section
exists, and every public name is documented in the generated API reference.

The Sphinx build itself (warnings as errors) runs in ``.ci/run``; these checks read the same
sources without running Sphinx: the model reference ``docs/model.md`` and the generator of the
API pages, ``docs/_ext/apigen.py`` (the module ``docs/conf.py`` runs at every build).
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
MODEL = DOCS / "model.md"

# Assembled here so that this file does not contain what it looks for.
FORBIDDEN = ("MODEL" + ".md", "../" + "shared", "..\\" + "shared")
CITATION = re.compile(r"docs/model\.md#([A-Za-z0-9_.-]+)")
LABEL = re.compile(r"^\(([A-Za-z0-9_.-]+)\)=\s*$", re.M)
TEXT_SUFFIXES = {".py", ".md", ".ipynb", ".toml", ".txt", ".cfg", ".ini", ".json", ".yml",
                 ".yaml", ".rst", ".sh", ""}
SKIP_DIRS = {".git", "__pycache__", ".pytest_cache", "_build", "build", "dist", "results",
             ".ipynb_checkpoints", "out", "api", "tutorials", "jupyter_execute", ".whl", ".gl"}


def _apigen():
    """docs/_ext/apigen.py, the generator of the API pages that the build uses."""
    if "apigen" not in sys.modules:
        spec = importlib.util.spec_from_file_location("apigen", DOCS / "_ext" / "apigen.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules["apigen"] = module  # dataclasses resolve annotations through sys.modules
        spec.loader.exec_module(module)
    return sys.modules["apigen"]


def project_files(root: Path = ROOT):
    """Every text file of the project (code, help texts, notebooks, docs, benchmarks, CI)."""
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames[:] = [d for d in dirnames if d not in SKIP_DIRS and not d.endswith(".egg-info")]
        for name in filenames:
            path = Path(dirpath) / name
            if path.suffix in TEXT_SUFFIXES and path.stat().st_size < 5_000_000:
                yield path


def outside_references(root: Path = ROOT) -> list[str]:
    """'file:line: text' for every line naming a file outside the repository."""
    found = []
    for path in project_files(root):
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            continue
        for n, line in enumerate(text.splitlines(), 1):
            if any(f in line for f in FORBIDDEN):
                found.append(f"{path.relative_to(root)}:{n}: {line.strip()[:120]}")
    return found


def model_anchors() -> set[str]:
    """The section labels of docs/model.md, each with its HTML anchor of the same name (so a
    pointer works on the site and in a repository browser)."""
    text = MODEL.read_text(encoding="utf-8")
    labels = set(LABEL.findall(text))
    html = set(re.findall(r'^<a id="([A-Za-z0-9_.-]+)"></a>$', text, re.M))
    assert labels == html, f"labels without an HTML anchor: {sorted(labels ^ html)}"
    return labels


def citations(root: Path = ROOT) -> dict[str, list[str]]:
    """anchor -> the files citing it as ``docs/model.md#<anchor>``."""
    cited: dict[str, list[str]] = {}
    for path in project_files(root):
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            continue
        for anchor in CITATION.findall(text):
            cited.setdefault(anchor.rstrip("."), []).append(str(path.relative_to(root)))
    return cited


def test_nothing_refers_outside_the_repository(tmp_path):
    # The scanner finds a planted reference (so an empty result below means something) ...
    (tmp_path / "note.py").write_text(f'"""see {FORBIDDEN[0]} §3"""\n', encoding="utf-8")
    (tmp_path / "README.md").write_text(f"beside this repository in `{FORBIDDEN[1]}/`\n",
                                        encoding="utf-8")
    assert len(outside_references(tmp_path)) == 2
    # ... and the project has none: code, help texts, notebooks, README, benchmarks, pyproject.
    assert outside_references() == []


def test_every_cited_section_exists():
    anchors = model_anchors()
    assert {"plant", "stsm_controller", "discretisation", "metrics", "realistic_objective",
            "optimisers", "ieho", "reference_optimisers", "bbob_suite"} <= anchors
    cited = citations()
    assert len(cited) >= 15, f"suspiciously few sections cited: {sorted(cited)}"
    missing = {a: files for a, files in cited.items() if a not in anchors}
    assert not missing, f"cited sections missing from docs/model.md: {missing}"


def test_help_texts_and_messages_cite_existing_sections():
    """The help of every command, and the descriptions behind the choices, at run time."""
    import ieho_jax
    from ieho_jax.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    texts = [parser.format_help()] + [p.format_help() for p in sub.choices.values()]
    texts += [o.description for o in ieho_jax.OBJECTIVES.values()]
    texts += [c.description for c in ieho_jax.CONTROLLERS.values()]
    cited = {a.rstrip(".") for t in texts for a in CITATION.findall(t)}
    assert cited, "no help text or description cites the model reference"
    assert cited <= model_anchors(), sorted(cited - model_anchors())
    assert not [t for t in texts if any(f in t for f in FORBIDDEN)]


def test_every_public_name_has_a_docstring():
    apigen = _apigen()
    assert apigen.undocumented() == []


def test_every_public_name_is_in_the_api_reference(tmp_path):
    """The pages the build generates list every name of every package's ``__all__``."""
    apigen = _apigen()
    written = apigen.write(tmp_path)
    pages = {p.stem: p.read_text(encoding="utf-8") for p in written}
    modules = apigen.public_modules()
    assert {"ieho_jax", "ieho_jax.physics", "ieho_jax.sim", "ieho_jax.optimizers",
            "ieho_jax.problems", "ieho_jax.problems.bbob", "ieho_jax.tuning", "ieho_jax.report",
            "ieho_jax.cli"} <= set(modules)
    # The deprecated aliases (no __all__) get no page: their names are documented once.
    assert not {"ieho_jax.optimizers.bbob", "ieho_jax.optimizers.problems"} & set(modules)
    documented = set()
    for text in pages.values():
        documented |= set(re.findall(r"^\.\. auto(?:function|class):: (\S+)$", text, re.M))
        documented |= {f"{m}.{n}" for n, m in re.findall(
            r"^\.\. py:data:: (\S+)\n   :module: (\S+)$", text, re.M)}
    toctree = pages["index"]
    for modname in modules:
        assert f"   {modname}\n" in toctree, f"{modname} missing from the API index"
        text = pages[modname]
        for name in getattr(importlib.import_module(modname), "__all__", []):
            own = f"{modname}.{name}"
            link = re.search(rf":py:obj:`{re.escape(own)} <(\S+)>`", text)
            assert own in documented or (link and link.group(1) in documented), (
                f"{own} is neither documented nor linked to its documentation")


@pytest.mark.parametrize("name", ["evaluate", "simulate", "tune", "compare", "sweep", "minimize",
                                  "make_task", "get_optimizer", "register_controller",
                                  "register_scenario", "register_objective",
                                  "register_optimizer"])
def test_main_entry_points_have_an_example(name):
    import ieho_jax

    path = DOCS / "examples" / f"ieho_jax.{name}.md"
    assert hasattr(ieho_jax, name) and path.exists(), path
    assert f"ieho_jax.{name}(" in path.read_text(encoding="utf-8")


def test_readme_docs_command_is_the_ci_build():
    """The README's one command builds the site as CI does (-W: warnings are errors)."""
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    install, build = "pip install -e '.[docs]'", "-W --keep-going -b html docs docs/_build/html"
    assert f"{install} && sphinx-build {build}" in readme
    assert re.search(r"^python3 -m pip install .*-e '\.\[docs\]'$", ci, re.M)
    assert re.search(rf"^sphinx-build (-q )?{re.escape(build)}$", ci, re.M)
    extras = (ROOT / "pyproject.toml").read_text(encoding="utf-8")
    docs_extra = re.search(r"^docs = \[(.*?)\]", extras, re.M | re.S).group(1)
    assert all(p in docs_extra for p in ("sphinx", "myst-nb", "sphinx-argparse"))
    assert "docs/_build/" in (ROOT / ".gitignore").read_text(encoding="utf-8")
