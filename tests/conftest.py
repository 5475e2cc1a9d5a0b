"""Shared test settings: loud broadcasting errors (STYLE.md, diffrax habit), one persistent
compilation cache per test run, and the slowest tests scheduled first.

The compilation cache: every test process of one run (both xdist workers, and the
subprocesses they start: CLI runs, benchmark scripts, notebook kernels, which inherit the
environment) shares a fresh JAX persistent compilation cache in a temporary folder, so a
program compiled by one of them (same computation, same devices, same XLA flags: JAX's cache
key) is loaded, not compiled again, by the others. Nothing else changes: the programs, their
numbers and JAX's compile events (``tests/compile_events.py`` counts the same compilations:
the event wraps the cache lookup) are those of an uncached run. The folder is removed at the
end of the run; a ``JAX_COMPILATION_CACHE_DIR`` already set is used as it is (and kept).
"""

import os
import shutil
import tempfile

import jax

jax.config.update("jax_numpy_rank_promotion", "raise")

TABLE4 = {
    "IEHO": (23.740, 16.843, 4.889e-4),
    "EHO": (4.759, 3.791, 0.416),
    "GWO": (4.062, 2.845, 0.0037),
    "PSO": (4.719, 2.829, 0.0033),
}

_CACHE_ENV = "JAX_COMPILATION_CACHE_DIR"
_OWNER = "IEHO_TEST_COMPILATION_CACHE_OWNER"  # the pid of the process that made the folder


def _use_run_cache() -> None:
    """The first test process of the run (the xdist controller, or the only process with
    -n 0) makes the folder; the workers and every subprocess inherit it by environment."""
    if os.environ.get(_CACHE_ENV) and not os.environ.get(_OWNER):
        return  # the user's own cache
    if not os.environ.get(_CACHE_ENV):
        os.environ[_CACHE_ENV] = tempfile.mkdtemp(prefix="ieho-jax-test-cache-")
        os.environ[_OWNER] = str(os.getpid())
    jax.config.update("jax_compilation_cache_dir", os.environ[_CACHE_ENV])


_use_run_cache()


def pytest_unconfigure(config):
    """The process that made the run's folder removes it."""
    if os.environ.get(_OWNER) == str(os.getpid()):
        shutil.rmtree(os.environ[_CACHE_ENV], ignore_errors=True)


def pytest_collection_modifyitems(config, items):
    """The tests marked slow run first (in their collected order; the others follow in
    theirs): with ``-n 2`` xdist hands out the pending tests in this order, so the run ends
    on short tests on both workers instead of one worker finishing a long one alone. The
    order is the same in every worker (xdist requires it)."""
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)
