"""Generate the API reference from ``__all__`` (run by ``docs/conf.py`` at every build).

Every package of ``ieho_jax`` (the root and each subpackage) and every module that declares
its own ``__all__`` gets one page listing its public names. Each object is documented once,
at its first public location in walk order (the root package first, then the subpackages,
then the modules); later locations list it as a cross-reference, so re-exports never make
duplicate descriptions. Names another engineer adds to an ``__all__`` appear without editing
the docs, and a name without a docstring fails the build (``sphinx-build -W``) and the test
``tests/test_docs.py``, which imports this file.

Functions, classes and modules are documented by autodoc (their docstrings, napoleon
format); a data value (a registry, a preset, a tuple of names) by the ``#:`` comment or the
string literal that follows its assignment in the module that defines it.
"""

from __future__ import annotations

import ast
import functools
import importlib
import inspect
import pkgutil
import re
import types
from dataclasses import dataclass, field
from pathlib import Path

ROOT_PACKAGE = "ieho_jax"
API_DIR = "api"  # relative to docs/
EXAMPLES_DIR = "examples"  # docs/examples/<qualified name>.md: an example shown after a name


@dataclass
class Entry:
    """One public name: where it is documented and where else it is exported."""

    name: str
    module: str  # the public location documenting it
    kind: str  # function | class | data | module
    doc: str  # its docstring (or the data's doc comment), stripped
    also: list[str] = field(default_factory=list)  # other public locations


def public_modules(root: str = ROOT_PACKAGE) -> list[str]:
    """The root package, its subpackages, then modules declaring their own ``__all__``."""
    pkg = importlib.import_module(root)
    packages, modules = [root], []
    for info in pkgutil.walk_packages(pkg.__path__, prefix=root + "."):
        if info.name.endswith("__main__"):
            continue
        mod = importlib.import_module(info.name)
        if info.ispkg:
            packages.append(info.name)
        elif "__all__" in vars(mod):
            modules.append(info.name)
    return packages + sorted(modules)


def all_modules(root: str = ROOT_PACKAGE) -> list[str]:
    """Every module and package of the project (their docstrings form the module guide)."""
    pkg = importlib.import_module(root)
    names = [root]
    for info in pkgutil.walk_packages(pkg.__path__, prefix=root + "."):
        if not info.name.endswith("__main__"):
            names.append(info.name)
    return names


def _exported(modname: str) -> list[str]:
    mod = importlib.import_module(modname)
    return list(getattr(mod, "__all__", []))


def _kind(obj) -> str:
    if isinstance(obj, types.ModuleType):
        return "module"
    if inspect.isclass(obj):
        return "class"
    if callable(obj) and (inspect.isfunction(obj) or inspect.ismethod(obj)
                          or inspect.isbuiltin(obj) or hasattr(obj, "__wrapped__")):
        return "function"
    return "data"


@functools.lru_cache(maxsize=None)
def attribute_docs(modname: str) -> dict[str, str]:
    """Module-level ``name -> doc`` from ``#:`` comments (above or after an assignment) or a
    string literal right after it (what autodoc reads; parsed here without Sphinx)."""
    mod = importlib.import_module(modname)
    try:
        source = inspect.getsource(mod)
    except (OSError, TypeError):
        return {}
    lines = source.splitlines()
    body = ast.parse(source).body
    docs: dict[str, str] = {}
    for i, node in enumerate(body):
        if isinstance(node, ast.Assign):
            targets = [t for tgt in node.targets for t in
                       (tgt.elts if isinstance(tgt, ast.Tuple) else [tgt])]
        elif isinstance(node, ast.AnnAssign):
            targets = [node.target]
        else:
            continue
        names = [t.id for t in targets if isinstance(t, ast.Name)]
        comment, n = [], node.lineno - 2
        while n >= 0 and lines[n].strip().startswith("#:"):
            comment.insert(0, lines[n].strip()[2:].strip())
            n -= 1
        trailing = lines[node.lineno - 1].split("#:", 1)
        if not comment and len(trailing) == 2:
            comment = [trailing[1].strip()]
        nxt = body[i + 1] if i + 1 < len(body) else None
        if (not comment and isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant)
                and isinstance(nxt.value.value, str)):
            comment = [inspect.cleandoc(nxt.value.value)]
        text = "\n".join(comment).strip()
        if text:
            for name in names:
                docs[name] = text
    return docs


def data_doc(obj, name: str, modules: list[str]) -> str:
    """The doc comment of the assignment that defines data ``obj`` in any module.

    The assignment of the same name is preferred (small ints and strings are shared objects).
    """
    found = []
    for modname in modules:
        mod = importlib.import_module(modname)
        for attr, text in attribute_docs(modname).items():
            if getattr(mod, attr, None) is obj:
                found.append((attr != name, text))
    return min(found)[1] if found else ""


def object_doc(obj, name: str, kind: str, modules: list[str]) -> str:
    if kind == "data":
        return data_doc(obj, name, modules)
    doc = inspect.getdoc(obj) if kind != "module" else obj.__doc__
    return (doc or "").strip()


def collect(root: str = ROOT_PACKAGE) -> dict[str, list[Entry]]:
    """page (public module) -> its entries, each object documented at its first location."""
    modules = all_modules(root)
    seen: dict[int, Entry] = {}
    pages: dict[str, list[Entry]] = {}
    for modname in public_modules(root):
        mod = importlib.import_module(modname)
        entries = []
        for name in _exported(modname):
            obj = getattr(mod, name)
            kind = _kind(obj)
            # Immutable scalars and strings are shared by identity: key them by location.
            key = id(obj) if kind != "data" or not isinstance(obj, (int, float, str)) else (
                hash((modname, name)))
            if key in seen and seen[key].name == name:
                seen[key].also.append(modname)
                entries.append(Entry(name, seen[key].module, kind, seen[key].doc))
                continue
            entry = Entry(name, modname, kind, object_doc(obj, name, kind, modules))
            seen[key] = entry
            entries.append(entry)
        pages[modname] = entries
    return pages


def undocumented(root: str = ROOT_PACKAGE) -> list[str]:
    """Qualified public names without a docstring (or doc comment, for data)."""
    return [f"{e.module}.{e.name}" for page, entries in collect(root).items() for e in entries
            if e.module == page and not e.doc]


_DIRECTIVE = {"function": "autofunction", "class": "autoclass", "module": "automodule"}


def _example(docs_dir: Path, qualname: str) -> str:
    path = docs_dir / EXAMPLES_DIR / f"{qualname}.md"
    if not path.exists():
        return ""
    rel = f"/{EXAMPLES_DIR}/{qualname}.md"
    return f"\n   .. rubric:: Example\n\n   .. include:: {rel}\n      :parser: myst_parser.sphinx_\n"


def _type_name(obj) -> str:
    cls = type(obj)
    return cls.__qualname__ if cls.__module__ == "builtins" else f"{cls.__module__}.{cls.__qualname__}"


MODEL_CITATION = re.compile(r"docs/model\.md#([a-z0-9_-]+)")


def link_model_citations(text: str) -> str:
    """``docs/model.md#<anchor>`` -> a reference to that section (a missing one fails -W)."""
    return MODEL_CITATION.sub(lambda m: f":ref:`{m.group(0)} <{m.group(1)}>`", text)


def _data_block(modname: str, entry: Entry, obj) -> str:
    doc = link_model_citations(entry.doc)
    body = "\n".join("   " + line if line else "" for line in doc.splitlines())
    return (f".. py:data:: {entry.name}\n   :module: {modname}\n   :type: "
            f"{_type_name(obj)}\n\n{body}\n")


def _summary(doc: str) -> str:
    """The first sentence of a docstring, on one line."""
    para = doc.split("\n\n")[0].replace("\n", " ").strip()
    return para if len(para) <= 160 else para[:157].rsplit(" ", 1)[0] + " ..."


def page_rst(modname: str, entries: list[Entry], docs_dir: Path) -> str:
    mod = importlib.import_module(modname)
    title = f"``{modname}``"
    lines = [f".. _api-{modname}:", "", title, "=" * len(title), "",
             f".. automodule:: {modname}", "   :no-members:", "   :no-index:", ""]
    own = [e for e in entries if e.module == modname]
    other = [e for e in entries if e.module != modname]
    if own:
        lines += [".. currentmodule:: " + modname, "", ".. list-table::", "   :widths: 30 70",
                  ""]
        for e in own:
            lines += [f"   * - :py:obj:`{e.name} <{modname}.{e.name}>`",
                      f"     - {link_model_citations(_summary(e.doc))}"]
        lines += [""]
    if other:
        lines += ["Also exported here (documented at their first public location):", ""]
        lines += [f"* :py:obj:`{modname}.{e.name} <{e.module}.{e.name}>`" for e in other]
        lines += [""]
    for e in own:
        obj = getattr(mod, e.name)
        lines.append("")
        if e.kind == "data":
            lines.append(_data_block(modname, e, obj))
        elif e.kind == "module":
            lines += [f".. py:data:: {e.name}", f"   :module: {modname}", "",
                      f"   The module :py:mod:`{obj.__name__}` (see the module guide).", ""]
        else:
            lines.append(f".. {_DIRECTIVE[e.kind]}:: {modname}.{e.name}")
            if e.kind == "class":
                lines.append("   :members:")
            lines.append(_example(docs_dir, f"{modname}.{e.name}"))
    return "\n".join(lines) + "\n"


def modules_rst(root: str = ROOT_PACKAGE) -> str:
    """The module guide: every module's docstring, as the module's target for references."""
    title = "Module guide"
    lines = [".. _api-modules:", "", title, "=" * len(title), "",
             "Every module of the package with its docstring (what it holds and how it is",
             "layered); the public names are documented on the package pages.", ""]
    documented = {f"{e.module}.{e.name}" for entries in collect(root).values() for e in entries}
    for modname in all_modules(root):
        head = f"``{modname}``"
        lines += [head, "-" * len(head), "", f".. automodule:: {modname}", "   :no-members:"]
        if modname in documented:  # shadowed by a public object of the same path
            lines.append("   :no-index:")
        lines.append("")
    return "\n".join(lines) + "\n"


def write(docs_dir: Path, root: str = ROOT_PACKAGE) -> list[Path]:
    """Write docs/api/<module>.rst for every public module, the module guide and an index."""
    out = docs_dir / API_DIR
    out.mkdir(exist_ok=True)
    pages = collect(root)
    written = []
    for modname, entries in pages.items():
        path = out / f"{modname}.rst"
        _write_if_changed(path, page_rst(modname, entries, docs_dir))
        written.append(path)
    path = out / "modules.rst"
    _write_if_changed(path, modules_rst(root))
    written.append(path)
    index = ["API reference", "=============", "",
             "Generated at every build from each package's ``__all__``: every public name with",
             "its signature and docstring (arguments with their shapes and units, return",
             "values, raised errors). Each object is documented once, at its first public",
             "location; the pages of the packages that re-export it link there.", "",
             ".. toctree::", "   :maxdepth: 1", ""]
    index += [f"   {m}" for m in pages] + ["   modules", ""]
    path = out / "index.rst"
    _write_if_changed(path, "\n".join(index))
    written.append(path)
    for stale in set(out.glob("*.rst")) - set(written):
        stale.unlink()
    return written


def _write_if_changed(path: Path, text: str) -> None:
    if not path.exists() or path.read_text(encoding="utf-8") != text:
        path.write_text(text, encoding="utf-8")
