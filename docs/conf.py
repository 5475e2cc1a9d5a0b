"""Sphinx configuration of the ieho_jax documentation site.

Build: ``sphinx-build -W --keep-going -b html docs docs/_build/html`` (after
``pip install -e '.[docs]'``). At every build this file

* writes the API reference (``docs/api/``) from each package's ``__all__``
  (``docs/_ext/apigen.py``),
* writes the CLI reference (``docs/cli.md``'s directive reads the argparse parser of
  :func:`ieho_jax.cli.build_parser` itself, so new flags appear without editing the docs),
* copies ``notebooks/*.ipynb`` into ``docs/tutorials/`` (rendered, never executed: the test
  suite executes them).
"""

from __future__ import annotations

import importlib
import json
import os
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
os.environ.setdefault("JAX_PLATFORMS", "cpu")
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(DOCS / "_ext"))

import apigen  # noqa: E402
from sphinx.util import logging  # noqa: E402

import ieho_jax  # noqa: E402

project = "ieho_jax"
author = "the ieho_jax developers"
copyright = "2026, the ieho_jax developers"
release = ieho_jax.__version__
version = release

extensions = [
    "myst_nb",  # Markdown (MyST) pages and notebooks
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    "sphinxarg.ext",
]

source_suffix = {".rst": "restructuredtext", ".md": "myst-nb", ".ipynb": "myst-nb"}
exclude_patterns = ["_build", "examples", "Thumbs.db", ".DS_Store", "**.ipynb_checkpoints"]

myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence", "deflist"]
myst_heading_anchors = 3
nb_execution_mode = "off"  # the notebooks are executed by tests/test_notebooks.py, not here

# Every cross-reference must resolve (a broken one fails the -W build).
nitpicky = True
nitpick_ignore_regex = [
    # external types in signatures and docstrings (no network: no intersphinx inventories)
    (r"py:.*", r"(jax|jnp|np|numpy|optax|chex|matplotlib|argparse|typing|collections|os)(\..*)?"),
    (r"py:.*", r"(Array|ArrayLike|PRNGKey|Figure|Axes|Path|PathLike|Mapping|Sequence|Callable)"),
    (r"py:.*", r"(Any|Iterable|Iterator|TypeVar|Generic|NamedTuple|T|optional|default.*)"),
    (r"py:class", r"(int|float|str|bool|dict|list|tuple|None|object|type|bytes|callable)"),
    (r"py:class", r"(function|array|array-like|Self|ndarray|Tracer|GradientTransformation)"),
]

autodoc_member_order = "bysource"
autodoc_inherit_docstrings = False  # dict/Mapping methods would bring builtin signatures
autodoc_typehints = "signature"
autodoc_default_options = {"show-inheritance": False}
napoleon_google_docstring = True
napoleon_numpy_docstring = False
napoleon_use_rtype = False

html_theme = "furo"
html_title = f"ieho_jax {release}"
html_static_path: list[str] = []

suppress_warnings = ["myst.header"]


def _notebook_for_docs(path: Path) -> str:
    """A notebook's JSON with each ``docs/model.md#<anchor>`` of its Markdown cells made a link
    to that section (so a citation of a missing section fails the -W build)."""
    nb = json.loads(path.read_text(encoding="utf-8"))
    for cell in nb.get("cells", []):
        if cell.get("cell_type") == "markdown":
            text = "".join(cell["source"]) if isinstance(cell["source"], list) else cell["source"]
            cell["source"] = apigen.MODEL_CITATION.sub(
                lambda m: f"{{ref}}`{m.group(0)} <{m.group(1)}>`", text)
    return json.dumps(nb, indent=1, ensure_ascii=False) + "\n"


def _copy_notebooks() -> None:
    """notebooks/*.ipynb -> docs/tutorials/ (only when changed, so rebuilds stay incremental)."""
    out = DOCS / "tutorials"
    out.mkdir(exist_ok=True)
    wanted = set()
    for nb in sorted((ROOT / "notebooks").glob("*.ipynb")):
        target = out / nb.name
        wanted.add(target)
        text = _notebook_for_docs(nb)
        if not target.exists() or target.read_text(encoding="utf-8") != text:
            target.write_text(text, encoding="utf-8")
    for stale in set(out.glob("*.ipynb")) - wanted:
        stale.unlink()


def _canonical_targets() -> dict[int, str]:
    """id(object) -> the qualified name it is documented under (for alias references)."""
    targets = {}
    for modname, entries in apigen.collect().items():
        mod = importlib.import_module(modname)
        for e in entries:
            if e.module == modname:
                targets.setdefault(id(getattr(mod, e.name)), f"{modname}.{e.name}")
    return targets


_TARGETS: dict[int, str] = {}
logger = logging.getLogger("ieho_jax.docs")


def _lookup(path: str):
    """The object at a dotted path (module attribute or module), or raise LookupError."""
    modpath, _, attr = path.rpartition(".")
    if modpath:
        try:
            return getattr(importlib.import_module(modpath), attr)
        except (ImportError, AttributeError):
            pass
        try:
            parent = _lookup(modpath)  # a class attribute: ieho_jax.Task.to_config
            return getattr(parent, attr)
        except (LookupError, AttributeError):
            pass
    try:
        return importlib.import_module(path)
    except (ImportError, ValueError):
        raise LookupError(path) from None


def _resolve_alias(app, env, node, contnode):
    """Python references that Sphinx cannot resolve by itself.

    * An object referred to by another public path (``ieho_jax.sim.rollout.Metrics``) links to
      where it is documented (``ieho_jax.Metrics``).
    * An existing object that is not public (a module's helper) is shown as plain text.
    * A name that exists nowhere is left unresolved: the build fails (-W, nitpicky).
    """
    if node.get("refdomain") != "py":
        return None
    target = node.get("reftarget", "")
    module = node.get("py:module") or ""
    klass = node.get("py:class") or ""
    prefixes = [""]
    parts = module.split(".") if module else []
    for i in range(len(parts), 0, -1):
        base = ".".join(parts[:i])
        if klass:
            prefixes.append(f"{base}.{klass}.")
        prefixes.append(base + ".")
    for prefix in prefixes:
        try:
            obj = _lookup(prefix + target)
        except LookupError:
            continue
        canonical = _TARGETS.get(id(obj))
        if canonical and canonical != target:
            domain = env.get_domain("py")
            found = domain.resolve_xref(env, node["refdoc"], app.builder, "obj", canonical,
                                        node, contnode)
            if found is not None:
                return found
        return contnode
    # A bare name from a docstring re-exported elsewhere (``run_compare`` in the docstring of
    # ``ieho_jax.compare``): look for it in every module of the package.
    if "." not in target:
        for modname in apigen.all_modules():
            obj = getattr(importlib.import_module(modname), target, None)
            if obj is not None and not isinstance(obj, (int, float, str)):
                canonical = _TARGETS.get(id(obj))
                if canonical:
                    found = env.get_domain("py").resolve_xref(
                        env, node["refdoc"], app.builder, "obj", canonical, node, contnode)
                    if found is not None:
                        return found
                return contnode
    return None


def _link_model_citations(app, what, name, obj, options, lines):
    """docs/model.md#<anchor> in a docstring -> a link to that section of the model reference."""
    lines[:] = [apigen.link_model_citations(line) for line in lines]


def _generate(app) -> None:
    for name in apigen.undocumented():  # -W turns each into a failed build
        logger.warning("public name %s has no docstring (or #: doc comment)", name)
    apigen.write(DOCS)
    _copy_notebooks()
    _TARGETS.update(_canonical_targets())


def setup(app):
    app.connect("builder-inited", _generate)
    app.connect("missing-reference", _resolve_alias)
    app.connect("autodoc-process-docstring", _link_model_citations)
    return {"parallel_read_safe": True}

