"""Every notebook in notebooks/ runs top to bottom in a fresh kernel, and is saved clean.

Each notebook is executed with nbclient in a new ``python3`` kernel (the interpreter running
the tests: jupyter_client maps the kernelspec's ``python`` to ``sys.executable``), with the
notebooks folder as working directory; any cell error fails the test. The notebooks keep
their default (small) budgets, so each runs in well under two minutes on a laptop CPU; the
kernel gets ``IEHO_NOTEBOOK_TINY=1``, which a notebook may read to run the same cells on a
shorter horizon (02 and 03: T = 5 s instead of 20 s for tuning, and 03's landscape; 05: T = 10 s
instead of 63 s), nothing else: the same cells, calls and figures.
"""

from __future__ import annotations

import time
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

NOTEBOOK_DIR = Path(__file__).resolve().parent.parent / "notebooks"
NOTEBOOKS = sorted(NOTEBOOK_DIR.glob("*.ipynb"))
CELL_TIMEOUT_S = 300
KERNEL = "python3"


def _ids(paths):
    return [p.name for p in paths]


def _kernel_name() -> str:
    """The python3 kernelspec; ipykernel provides it natively (no install step needed)."""
    from jupyter_client.kernelspec import KernelSpecManager, NoSuchKernel

    try:
        KernelSpecManager().get_kernel_spec(KERNEL)
    except NoSuchKernel:  # pragma: no cover - only without ipykernel
        pytest.fail(f"no '{KERNEL}' Jupyter kernel: pip install ipykernel")
    return KERNEL


def test_notebooks_exist():
    assert NOTEBOOKS, f"no notebooks in {NOTEBOOK_DIR}"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=_ids(NOTEBOOKS))
def test_notebook_saved_without_outputs(path):
    nb = nbformat.read(path, as_version=4)
    nbformat.validate(nb)
    dirty = [
        i for i, cell in enumerate(nb.cells)
        if cell.cell_type == "code"
        and (cell.get("outputs") or cell.get("execution_count") is not None)
    ]
    assert not dirty, f"{path.name}: code cells {dirty} have outputs or an execution count"


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=_ids(NOTEBOOKS))
def test_notebook_runs(path, record_property, monkeypatch):
    monkeypatch.setenv("IEHO_NOTEBOOK_TINY", "1")  # the kernel inherits the environment
    nb = nbformat.read(path, as_version=4)
    client = nbclient.NotebookClient(
        nb,
        timeout=CELL_TIMEOUT_S,
        kernel_name=_kernel_name(),
        resources={"metadata": {"path": str(NOTEBOOK_DIR)}},
    )
    start = time.perf_counter()
    try:
        client.execute()
    except nbclient.exceptions.CellExecutionError as err:  # names the cell and its traceback
        pytest.fail(f"{path.name} failed:\n{err}")
    seconds = time.perf_counter() - start
    record_property("execution_time_s", round(seconds, 1))
    print(f"{path.name}: executed in {seconds:.1f} s")
    errors = [
        out for cell in nb.cells if cell.cell_type == "code"
        for out in cell.get("outputs", []) if out.get("output_type") == "error"
    ]
    assert not errors, f"{path.name}: error outputs {errors}"
