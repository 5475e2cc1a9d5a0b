"""What a rollout can compute correctly and what fits: step-size limits and a memory guard.

Both are plain Python, run before anything compiles, and raise a one-line ValueError.

Step size (float32 round-off)
-----------------------------
With eps the dtype's machine epsilon (float32: 2^-23 ≈ 1.2e-7; float64: 2^-52 ≈ 2.2e-16), u =
eps / 2 and N = T / dt steps, three things in an explicit-Euler rollout depend on dt:

1. Sums of N increments: the plant state (x += ẋ dt, ...) and the integral metrics (ISE, IAE,
   effort). Plain accumulation errs by up to N u abs(sum) and drops increments below u abs(sum)
   altogether (dt = 1e-7 s, T = 10 s gave fitness 0.75 instead of 0.5145). Above 2^17 steps
   the rollout keeps them as compensated (Kahan) sums, whose error 2 u abs(sum) + N u^2
   sum(abs(increments)) does not grow with N while N u << 1
   (:func:`ieho_jax.sim.rollout.needs_compensation`). The controllers' own integrals (STSM's
   ∫e, ∫sign S) stay plain: their effect measured below is < 3e-7.
2. The time grid t_n = n dt. It is formed from the integer step index (never accumulated),
   but t_n itself is held to one ulp, about eps t_n, so the grid resolves a step only while
   eps T <= dt, i.e. N <= 1 / eps (float32: 2^23 ≈ 8.4e6 steps; at T = 10 s, dt >= 1.2e-6 s;
   at T = 63 s, dt >= 7.5e-6 s). Beyond it the reference times repeat or skip, and the
   backward differences (u_ref[n] − u_ref[n−1]) / dt of the velocity references (the
   feed-forward; PID's ė) turn the rounding of t_n into torque noise of relative size about
   eps N: positions stay right (the differences telescope) but the torque metrics do not.
3. The rounding of u_ref itself, ε ≈ 2 u abs(u_ref) / dt in u̇_ref, whatever T: torque noise
   growing as 1/dt (max_torque) and 1/dt^2 (effort). It dominates at short horizons: T = 1 s,
   dt = 1.25e-7 s (N = 8e6, inside 2.) still errs by 1e-2 in max_torque and effort.

Measured against x64 (default STSM gains, circle), worst relative error of any metric except
the tiny final_error (m-scale distances near 1e-6 m carry float32's absolute resolution):

===== ======= ===== ============================= ===================
T (s) dt (s)  N     ISE, IAE, fitness             effort / max_torque
===== ======= ===== ============================= ===================
10    1e-5    1e6   < 1e-7 (1.8e-3 uncompensated) 5.0e-5 / 2e-8
63    1e-5    6.3e6 1.2e-5                        5.7e-4 / 2e-8
10    1e-6    1e7   3e-7 (1.2e-2 uncompensated)   1.5e-3 / 6.4e-4
10    5e-7    2e7   5e-6                          6.0e-3 / 2.0e-3
63    2e-6    3.2e7 1.2e-5                        6.8e-3 / 3.1e-4
10    2e-7    5e7   2.5e-5                        2.8e-2 / 6.5e-3
10    1e-7    1e8   1.5e-4                        6.8e-2 / 1.3e-2
1     1.25e-7 8e6   5.5e-6                        9.5e-3 / 1.0e-2
===== ======= ===== ============================= ===================

The effort error follows N (not dt alone): about 1e-3 at N = 1 / eps, 1e-2 at 3 / eps.

The rule, in the compute dtype's eps: a rollout is refused when T / dt > 1 / eps (item 2) or
dt < 8 eps seconds (item 3; the 1 s is the time scale of the references, whose abs(u_ref) is
about 1 m/s). float32 refuses N > 2^23 and dt < 9.5e-7 s, outside which the torque metrics
would err by more than about 0.1 % (effort by 7 % at the issue's dt = 1e-7 s, T = 10 s;
both rules refuse it); float64 (``jax.config.update("jax_enable_x64", True)``) has the same
rule with its own eps, N <= 4.5e15 and dt >= 1.8e-15 s, i.e. no practical limit. Rollouts are also
refused above :data:`MAX_STEPS` = 2^31 − 1 steps (the scan's int32 step count).

Memory
------
:func:`rollout_bytes` estimates what a compiled rollout holds at once: the per-step input
table shared by the population (N × 7 values, 9 with noise, plus the time grid and noise
draws while it is built), the carry, and what is stored per step (``simulate`` keeps every
step's 8 recorded values per candidate before thinning; a gradient keeps every step's carry
for the backward pass), times realisations (ensembles), seeds (batched runs) and devices
(each device holds its own table). :func:`check_memory` refuses a call whose estimate
exceeds :func:`memory_limit` — the available RAM (``MemAvailable`` of /proc/meminfo, else
``os.sysconf``) for CPU devices, ``bytes_limit - bytes_in_use`` of ``memory_stats()`` for an
accelerator — naming both numbers.
"""

from __future__ import annotations

import math
import os

import jax
import numpy as np

from ieho_jax.util.errors import ParameterError

MAX_STEPS = 2**31 - 1  # the scan's step count is an int32
DT_FLOOR_EPS = 8.0  # dt >= 8 eps seconds (float32: 9.5e-7 s), the u_ref rounding of item 3


def max_resolved_steps(dtype) -> int:
    """1 / eps: the most steps whose time grid t = n dt a ``dtype`` resolves (float32: 2^23)."""
    return int(round(1.0 / float(np.finfo(np.dtype(dtype)).eps)))


def dt_floor(dtype) -> float:
    """The smallest step size at any T: DT_FLOOR_EPS eps seconds (float32: 9.5e-7 s)."""
    return DT_FLOOR_EPS * float(np.finfo(np.dtype(dtype)).eps)


def check_step_size(T: float, dt: float, dtype, name: str = "dt") -> None:
    """Refuse T / dt > 1 / eps or dt < :func:`dt_floor` of ``dtype`` (the module docstring's
    rule), in one line."""
    limit = max_resolved_steps(dtype)
    steps = T / dt
    kind = np.dtype(dtype).name
    hint = (" or enable float64 (jax.config.update('jax_enable_x64', True))"
            if kind == "float32" else "")
    floor = dt_floor(dtype)
    if dt < floor:
        raise ParameterError(
            f"{{{name}}}={dt:g} s is below the {kind} limit {floor:.2g} s: the rounding of the "
            f"velocity references, ~2u|u_ref|/{name}, would corrupt the torque metrics; use "
            f"{{{name}}} >= {floor:.2g} s{hint}", name)
    if steps > limit:
        ulp = float(np.spacing(np.asarray(T, dtype)))
        raise ParameterError(
            f"{{{name}}}={dt:g} s is too small for {{T}}={T:g} s in {kind}: {steps:.3g} steps "
            f"exceed 1/eps = {limit:.3g}, where each time t_n keeps only {ulp:.2g} s (one ulp "
            f"at T) and the torque metrics go wrong; use {{{name}}} >= {T / limit:.2g} s{hint}",
            name, "T")


def check_num_steps(num_steps: int, name: str = "T / dt") -> None:
    if num_steps > MAX_STEPS:
        raise ValueError(f"{name} = {num_steps:.3g} steps exceeds the limit {MAX_STEPS:.3g} "
                         "(the scan counts steps in int32); use a larger step or a shorter T")


# ----------------------------------------------------------------------------------------
# Memory


def _gb(n: float) -> str:
    return f"{n / 1e9:.3g} GB"


def rollout_bytes(num_steps: int, population: int, dtype, *, noisy: bool = False,
                  record: bool = False, carry_rows: int = 40, realisations: int = 1,
                  seeds: int = 1, devices: int = 1, grad: bool = False) -> float:
    """Bytes a compiled rollout holds at once (an estimate; see the module docstring)."""
    b = np.dtype(dtype).itemsize
    n, p = float(num_steps), float(population)
    table = n * ((9 if noisy else 7) + 1 + (2 if noisy else 0)) * b
    carry = p * carry_rows * b * 3  # carry, next carry and the step's intermediates
    stored = 0.0
    if record:
        stored += n * 8 * p * b
    if grad:
        stored += n * carry_rows * p * b * 2  # residuals of the backward pass
    per_run = table + carry + stored
    return per_run * realisations * seeds * max(devices, 1)


def memory_limit(device=None) -> tuple[float, str]:
    """(bytes available, where the number comes from) for ``device`` (default: the first
    local device)."""
    device = device or jax.local_devices()[0]
    if device.platform != "cpu":
        try:
            stats = device.memory_stats() or {}
        except Exception:  # noqa: BLE001 - not every backend reports
            stats = {}
        if "bytes_limit" in stats:
            free = stats["bytes_limit"] - stats.get("bytes_in_use", 0)
            return float(free), f"free memory of {device.device_kind}"
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024, "available RAM"
    except OSError:
        pass
    try:
        return float(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")), "free RAM"
    except (ValueError, OSError, AttributeError):
        return math.inf, "unknown"


def check_memory(nbytes: float, what: str, fewer: str = "fewer candidates",
                 *parameters: str) -> None:
    """Refuse a call whose estimated memory ``nbytes`` exceeds :func:`memory_limit`; the
    message suggests a larger dt, a shorter T or ``fewer`` (the knob that applies, naming
    ``parameters`` in braces)."""
    limit, source = memory_limit()
    if nbytes > limit:
        raise ParameterError(f"{what} needs about {_gb(nbytes)} but {_gb(limit)} is the "
                             f"{source}; use a larger dt, a shorter T or {fewer}", *parameters)


def guard_rollout(what: str, num_steps: int, population: int, dtype, *,
                  fewer: tuple | None = None, **kwargs) -> None:
    """:func:`check_memory` of :func:`rollout_bytes` (kwargs: noisy, record, carry_rows,
    realisations, seeds, devices, grad), before anything compiles. fewer: (text, parameter
    names) of the knob the message suggests (default: fewer candidates, or realisations)."""
    check_num_steps(num_steps)
    extra = [f"{kwargs[k]:,} {k}" for k in ("realisations", "seeds", "devices")
             if kwargs.get(k, 1) > 1]
    detail = ", ".join([f"{num_steps:,} steps", f"{population:,} candidates", *extra])
    if fewer is None:
        fewer = ("fewer candidates" + (" or realisations" if kwargs.get("realisations", 1) > 1
                                       else ""),)
    check_memory(rollout_bytes(num_steps, population, dtype, **kwargs), f"{what} ({detail})",
                 *fewer)
