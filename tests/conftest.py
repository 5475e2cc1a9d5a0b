"""Shared test settings: loud broadcasting errors (STYLE.md, diffrax habit) and the slowest
tests scheduled first.

(A persistent JAX compilation cache shared by the test processes was tried and removed: a
worker aborted inside JAX's cache write, ``compilation_cache.put_executable_and_time``, in a CI
run of the whole suite.)
"""

import jax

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
