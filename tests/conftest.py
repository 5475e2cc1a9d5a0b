"""Shared test settings: loud broadcasting errors (STYLE.md, diffrax habit), the slowest
tests scheduled first, and compiled code released before a test process runs out of memory
mappings.

Why the last one: XLA's CPU backend maps each compiled program's code into memory with a few
``mmap`` regions (about three per program, measured), and keeps every program it compiled
until ``jax.clear_caches()``. One pytest-xdist worker compiles tens of thousands of programs in
a full run (20,000 mappings after the first 264 tests, measured), and Linux refuses a process
more than ``vm.max_map_count`` mappings (65,530 by default): the allocation fails inside LLVM
or XLA and the process aborts ("Fatal Python error: Aborted", ``worker 'gw0' crashed``), in
whatever test is compiling at that moment. That was the cause of the two crashed CI runs (the
first one aborted inside JAX's persistent-cache write, which is why that cache, tried here
once, looked guilty). After each test, when the process holds more than half its allowed
mappings, the compiled programs are dropped; later tests compile again what they need.
"""

import os
from pathlib import Path

import jax
import pytest

jax.config.update("jax_numpy_rank_promotion", "raise")

TABLE4 = {
    "IEHO": (23.740, 16.843, 4.889e-4),
    "EHO": (4.759, 3.791, 0.416),
    "GWO": (4.062, 2.845, 0.0037),
    "PSO": (4.719, 2.829, 0.0033),
}


def pytest_collection_modifyitems(config, items):
    """The tests marked slow run first (in their collected order; the others follow in
    theirs): with ``-n 2`` xdist hands out the pending tests in this order, so the run ends
    on short tests on both workers instead of one worker finishing a long one alone. The
    order is the same in every worker (xdist requires it)."""
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)


def _mapping_limit() -> int | None:
    """Half of ``vm.max_map_count``, or None where /proc does not tell (not Linux)."""
    try:
        return int(Path("/proc/sys/vm/max_map_count").read_text()) // 2
    except (OSError, ValueError):
        return None


def _mappings() -> int:
    with open(f"/proc/{os.getpid()}/maps", "rb") as maps:
        return maps.read().count(b"\n")


_LIMIT = _mapping_limit()


@pytest.fixture(autouse=True)
def _release_compiled_code():
    """Drop JAX's compiled programs when this process nears its memory-mapping limit."""
    yield
    if _LIMIT is not None and _mappings() > _LIMIT:
        jax.clear_caches()
