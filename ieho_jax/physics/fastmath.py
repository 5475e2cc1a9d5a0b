"""Cheap elementwise maths for the rollout's hot loop.

XLA:CPU evaluates `sin` and `cos` in float32 at several nanoseconds per element, more than the rest
of a robot step together. :func:`sincos` computes both from one range reduction with short minimax
polynomials (Cephes coefficients), accurate to about 1 ulp for ``|x| < 8000`` rad. In float64
(``jax_enable_x64``) it defers to ``jnp.sin``/``jnp.cos``: x64 is for accuracy.

:func:`materialise` computes several shared intermediates once, in one fused kernel, before
their many consumers use them: XLA:CPU would otherwise re-compute shared transcendentals
(cos ψ, tanh, sqrt) inside every consumer fusion of a scan body.

:func:`compensated_add` is Kahan's compensated summation: a running sum of N small increments
(an Euler state, an integral metric) keeps a second array holding the low-order bits lost by
each addition, so the sum's rounding error stays about one ulp of the sum instead of growing
like N ulps (or losing increments below half an ulp of the sum altogether).
"""

from __future__ import annotations

import contextlib

import jax
import jax.numpy as jnp
import numpy as np

# π/2 split into three parts with few mantissa bits, so k * part is exact for |k| < 2^13.
_PIO2_1 = 1.5703125
_PIO2_2 = 4.837512969970703125e-4
_PIO2_3 = 7.54978995489188216e-8
_TWO_OVER_PI = 2.0 / np.pi


def sincos(x):
    """(sin x, cos x) elementwise; one shared range reduction in float32."""
    if x.dtype != jnp.float32:
        return jnp.sin(x), jnp.cos(x)
    # floor(· + 1/2) rounds to the nearest quadrant (ties go up, which is as valid a reduction
    # as ties away from zero) with primitives every backend lowers, the Pallas kernel included.
    k = jnp.floor(x * _TWO_OVER_PI + 0.5)
    r = ((x - k * _PIO2_1) - k * _PIO2_2) - k * _PIO2_3  # r in [-π/4, π/4]
    r2 = r * r
    sin_r = r + r * r2 * (-1.6666654611e-1 + r2 * (8.3321608736e-3 + r2 * -1.9515295891e-4))
    cos_r = 1.0 - 0.5 * r2 + r2 * r2 * (
        4.166664568298827e-2 + r2 * (-1.388731625493765e-3 + r2 * 2.443315711809948e-5)
    )
    quadrant = k.astype(jnp.int32) & 3
    swap = (quadrant & 1) == 1
    s = jnp.where(swap, cos_r, sin_r)
    c = jnp.where(swap, sin_r, cos_r)
    s = jnp.where(quadrant >= 2, -s, s)
    c = jnp.where((quadrant == 1) | (quadrant == 2), -c, c)
    return s, c


_PLAIN = [False]


@contextlib.contextmanager
def plain():
    """While active (at trace time), :func:`materialise` returns its inputs unchanged."""
    _PLAIN.append(True)
    try:
        yield
    finally:
        _PLAIN.pop()


def materialise(*arrays):
    """Compute ``arrays`` (same shape) once, in one fused kernel, before their consumers."""
    if _PLAIN[-1]:
        return arrays
    stacked = jax.lax.optimization_barrier(jnp.stack(arrays))
    return tuple(stacked[i] for i in range(len(arrays)))


def compensated_add(total, comp, increment):
    """Kahan summation step: (total + increment, new compensation) with ``comp`` the low-order
    part of ``total`` carried from earlier steps (start it at 0).

    The represented sum is ``total - comp``; its rounding error is bounded by about
    2 u |sum| + O(N u^2) sum |increments| (u the unit round-off), independent of the step count
    N as long as N u << 1, instead of N u |sum| for plain accumulation. XLA does not reassociate
    floating-point additions, so ``(t - total) - y`` is not simplified away.
    """
    y = increment - comp
    t = total + y
    return t, (t - total) - y
