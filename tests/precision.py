"""float64 in JAX for one block of a test: ``with x64(): ...`` (shared by the oracle tests)."""

import contextlib

import jax


@contextlib.contextmanager
def x64():
    """float64 in JAX, for the duration of the block only."""
    if hasattr(jax, "enable_x64"):
        ctx = jax.enable_x64(True)
    else:  # older JAX
        from jax.experimental import enable_x64 as ctx_factory
        ctx = ctx_factory()
    with ctx:
        yield
