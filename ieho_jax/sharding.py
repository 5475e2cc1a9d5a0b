"""Population sharding over local devices (jax.sharding), and CPU-core devices.

A population axis is split over a 1-D device mesh named ``"pop"``; everything else (the
reference table, parameters) is replicated, so each device rolls out its own slice of the
candidates and no communication happens inside the time loop.

On a CPU, XLA exposes one device however many cores there are, and a rollout of a few
hundred candidates runs on one core. :func:`use_cpu_cores` asks XLA for one host device per
core (``--xla_force_host_platform_device_count``); it must run before JAX initialises its
backend, which is why the CLI calls it first thing and a notebook calls it in its first cell.
"""

from __future__ import annotations

import os
import re
from typing import Sequence

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

AXIS = "pop"
_FLAG = "--xla_force_host_platform_device_count"


def use_cpu_cores(count: int | None = None) -> bool:
    """Request `count` (default: all cores) XLA host devices. True if the request took effect.

    A no-op returning False when JAX's backend is already initialised, when the user already
    set the flag in XLA_FLAGS, or when `count` <= 1.
    """
    count = (os.cpu_count() or 1) if count is None else int(count)
    flags = os.environ.get("XLA_FLAGS", "")
    if count <= 1 or _FLAG in flags:
        return False
    from jax._src import xla_bridge  # the only way to ask whether backends exist yet

    if xla_bridge.backends_are_initialized():
        return False
    os.environ["XLA_FLAGS"] = f"{flags} {_FLAG}={count}".strip()
    return True


def requested_cpu_devices() -> int:
    """The host device count set in XLA_FLAGS (1 when unset)."""
    m = re.search(_FLAG + r"=(\d+)", os.environ.get("XLA_FLAGS", ""))
    return int(m.group(1)) if m else 1


def population_mesh(devices=None) -> Mesh | None:
    """A 1-D mesh over `devices` (None: all local devices; an int n: the first n; or a list).

    Returns None when it would hold a single device (no sharding needed).
    """
    available = jax.local_devices()
    if devices is None:
        chosen = available
    elif isinstance(devices, (int, np.integer)) and not isinstance(devices, bool):
        if not 1 <= int(devices) <= len(available):
            raise ValueError(
                f"devices={devices} but {len(available)} local device(s) are available"
            )
        chosen = available[: int(devices)]
    elif isinstance(devices, Sequence) and len(devices) > 0:
        chosen = list(devices)
    else:
        raise ValueError(
            f"devices must be None, a positive int or a list of devices, got {devices!r}")
    if len(chosen) == 1:
        return None
    return Mesh(np.array(chosen), (AXIS,))


def num_devices(mesh: Mesh | None) -> int:
    return 1 if mesh is None else mesh.size


def population_sharding(mesh: Mesh, ndim: int) -> NamedSharding:
    """Sharding of an array whose leading axis is the population."""
    return NamedSharding(mesh, PartitionSpec(AXIS, *([None] * (ndim - 1))))


def pad_population(x: np.ndarray, multiple: int) -> np.ndarray:
    """Pad the leading axis to a multiple of `multiple` by repeating the last row."""
    extra = (-x.shape[0]) % multiple
    if extra == 0:
        return x
    return np.concatenate([x, np.repeat(x[-1:], extra, axis=0)], axis=0)


def constrain_population(x, mesh: Mesh | None):
    """Inside jit: ask XLA to keep the population axis of `x` split over the mesh."""
    if mesh is None:
        return x
    return jax.lax.with_sharding_constraint(x, population_sharding(mesh, x.ndim))
