"""JAX's tracing and compilation, counted from outside the package (``jax.monitoring``).

JAX reports every trace of a jitted function (``/jax/core/compile/jaxpr_trace_duration``)
and every backend compilation (``/jax/core/compile/backend_compile_duration``) with the
function's name; this listener counts them, so tests assert "nothing compiled" or "traced
once" without counters inside the package.
"""

from __future__ import annotations

import collections

import jax
import jax.extend.core as jax_core
import jax.extend.core.primitives as jax_primitives

TRACE = "/jax/core/compile/jaxpr_trace_duration"
COMPILE = "/jax/core/compile/backend_compile_duration"
_COUNTS: collections.Counter = collections.Counter()
# JAX compiles a one-primitive program the first time an eager operation (a dtype conversion,
# a broadcast) meets new shapes; those are not the package's programs.
_PRIMITIVES = {v.name for v in vars(jax_primitives).values() if isinstance(v, jax_core.Primitive)}


def _listen(event: str, duration: float, **info) -> None:
    del duration
    if event not in (TRACE, COMPILE):
        return
    kind = "trace" if event == TRACE else "compile"
    name = info.get("fun_name", "")
    _COUNTS[kind, name] += 1
    bare = name[4:-1] if name.startswith("jit(") else name
    if bare not in _PRIMITIVES:
        _COUNTS[kind] += 1


jax.monitoring.register_event_duration_secs_listener(_listen)


def traces(fun: str | None = None) -> int:
    """Traces so far (of the jitted function named ``fun``, e.g. "evaluate_jit"; every
    function's but JAX's one-primitive dispatch when None)."""
    return _COUNTS["trace" if fun is None else ("trace", fun)]


def compiles(fun: str | None = None) -> int:
    """Backend compilations so far (of the program of ``fun``, e.g. "jit(evaluate_jit)";
    every program but JAX's one-primitive dispatch when None)."""
    return _COUNTS["compile" if fun is None else ("compile", fun)]
