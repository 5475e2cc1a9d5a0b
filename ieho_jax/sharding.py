"""Population sharding over local devices (jax.sharding), and CPU-core devices.

A population axis is split over a 1-D device mesh named ``"pop"``; everything else (the
reference table, parameters) is replicated, so each device rolls out its own slice of the
candidates and no communication happens inside the time loop.

On a CPU, XLA exposes one device however many cores there are, and a rollout of a few
hundred candidates runs on one core. :func:`use_cpu_cores` asks XLA for one host device per
core (``--xla_force_host_platform_device_count``); it must run before JAX initialises its
backend, which is why the CLI calls it first thing and a notebook calls it in its first cell.

Several processes (``jax.distributed.initialize`` called first in each, e.g. one per host):
the mesh then holds the devices of every process (``jax.devices()``), so one population is
split over all of them and every process runs the same SPMD program on its own slice. The
optimiser's state, the fitness history and every result are kept replicated
(:func:`replicated`), so each process holds them whole and they are the same on every
process; the files are written by process 0 alone (:mod:`ieho_jax.util.processes`).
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

    It sets JAX's ``jax_num_cpu_devices``. A no-op returning False when JAX's backend is
    already initialised (JAX refuses the setting then), when this count was asked for
    already, when the user already set the device count in XLA_FLAGS, or when `count` <= 1.
    """
    count = (os.cpu_count() or 1) if count is None else int(count)
    if count <= 1 or _FLAG in os.environ.get("XLA_FLAGS", ""):
        return False
    if int(jax.config.jax_num_cpu_devices) == count:  # asked for already: nothing changes
        return False
    try:
        jax.config.update("jax_num_cpu_devices", count)
    except RuntimeError:  # "should be updated before backends are initialized"
        return False
    return True


def requested_cpu_devices() -> int:
    """The host device count asked for: XLA_FLAGS' ``--xla_force_host_platform_device_count``,
    else :func:`use_cpu_cores`' ``jax_num_cpu_devices`` (1 when neither is set)."""
    m = re.search(_FLAG + r"=(\d+)", os.environ.get("XLA_FLAGS", ""))
    if m:
        return int(m.group(1))
    configured = int(jax.config.jax_num_cpu_devices)
    return configured if configured > 0 else 1


PLATFORMS = ("cpu", "gpu", "tpu")
DEVICES_RULE = ("None (all local devices), a positive int n (the first n), a platform name "
                "('cpu', 'gpu', 'tpu': all its local devices), a jax Device or a list of them")
MULTIPROCESS_RULE = ("None (the devices of every process), a platform name (its devices in "
                     "every process), a list of devices holding some of every process, or "
                     "a list of this process's own devices (a run of this process alone)")


def _multiprocess() -> bool:
    """Several processes under ``jax.distributed`` (then meshes span all of them)."""
    return bool(jax.distributed.is_initialized()) and jax.process_count() > 1


def resolve_devices(devices=None) -> list:
    """The devices a population runs on (see :data:`DEVICES_RULE`); a one-line
    ValueError/TypeError for anything else. Under ``jax.distributed`` with several processes
    (:data:`MULTIPROCESS_RULE`): the devices of every process, each process running its
    share."""
    if _multiprocess():
        return _global_devices(devices)
    available = jax.local_devices()
    if devices is None:
        return list(available)
    if isinstance(devices, (bool, np.bool_)):
        raise TypeError(f"devices must be {DEVICES_RULE}, got {devices!r}")
    if isinstance(devices, (int, np.integer)):
        if not 1 <= int(devices) <= len(available):
            raise ValueError(
                f"devices={int(devices)} but {len(available)} local device(s) are available")
        return list(available[: int(devices)])
    if isinstance(devices, str):
        platform = devices.lower()
        if platform not in PLATFORMS:
            raise ValueError(f"devices={devices!r} is not a platform name "
                             f"({', '.join(PLATFORMS)})")
        try:
            chosen = jax.local_devices(backend=platform)
        except RuntimeError:
            chosen = []
        if not chosen:
            have = sorted({d.platform for d in available})
            raise ValueError(f"devices={devices!r}: no local {platform} device "
                             f"(this process has {', '.join(have)})")
        return list(chosen)
    if isinstance(devices, jax.Device):
        return [devices]
    if isinstance(devices, Sequence) or isinstance(devices, np.ndarray):
        chosen = list(np.asarray(devices, dtype=object).ravel()) if isinstance(
            devices, np.ndarray) else list(devices)
        if not chosen:
            raise ValueError(f"devices must be {DEVICES_RULE}, got an empty list")
        bad = [d for d in chosen if not isinstance(d, jax.Device)]
        if bad:
            raise TypeError(f"devices must be {DEVICES_RULE}; the list holds {bad[0]!r}, "
                            "which is not a jax Device")
        if len({d.id for d in chosen}) != len(chosen):
            raise ValueError(f"devices lists a device twice: {chosen}")
        if len({d.platform for d in chosen}) != 1:
            raise ValueError(f"devices must all be of one platform, got {chosen}")
        return chosen
    raise TypeError(f"devices must be {DEVICES_RULE}, got {type(devices).__name__} "
                    f"{devices!r}"[:200])


def _global_devices(devices) -> list:
    """:func:`resolve_devices` under ``jax.distributed``: every process must hold a share."""
    if devices is None:
        return list(jax.devices())
    if isinstance(devices, str) and devices.lower() in PLATFORMS:
        try:
            chosen = list(jax.devices(devices.lower()))
        except RuntimeError:
            chosen = []
    elif isinstance(devices, (Sequence, np.ndarray)) and not isinstance(devices, str):
        chosen = list(np.asarray(devices, dtype=object).ravel())
        if not all(isinstance(d, jax.Device) for d in chosen) or len(
                {d.id for d in chosen}) != len(chosen):
            chosen = []
    else:
        chosen = []
    if chosen and all(d.process_index == jax.process_index() for d in chosen):
        return chosen  # this process's own devices: a run of its own
    missing = sorted(set(range(jax.process_count())) - {d.process_index for d in chosen})
    if not chosen or missing:
        why = f"process(es) {missing} hold none of them" if chosen and missing else (
            f"got {devices!r}"[:120])
        raise ValueError(f"under jax.distributed ({jax.process_count()} processes) devices "
                         f"must be {MULTIPROCESS_RULE}; {why}")
    return chosen


def population_mesh(devices=None) -> Mesh | None:
    """A 1-D mesh over `devices` (:func:`resolve_devices`: None, an int n, a platform name,
    a Device or a list of them). Returns None when it would hold only the default device (no
    sharding needed)."""
    chosen = resolve_devices(devices)
    if len(chosen) == 1 and chosen[0] == jax.local_devices()[0]:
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


def per_device(fn, mesh: Mesh, population_arg: int, num_args: int):
    """``fn`` run on each device's slice of its ``population_arg``-th argument (leading axis;
    ``jax.shard_map``), the other arguments replicated; the output's leading axis is the
    population again. For code XLA cannot split over devices by itself, such as a Pallas
    kernel (one custom call)."""
    spec, whole = PartitionSpec(AXIS), PartitionSpec()
    in_specs = tuple(spec if i == population_arg else whole for i in range(num_args))
    return jax.shard_map(fn, mesh=mesh, in_specs=in_specs, out_specs=spec, check_vma=False)


def spans_processes(mesh: Mesh | None) -> bool:
    """Whether ``mesh`` holds devices of other processes (``jax.distributed``)."""
    return mesh is not None and any(
        d.process_index != jax.process_index() for d in mesh.devices.flat)


def replicated(mesh: Mesh) -> NamedSharding:
    """The sharding of an array held whole on every device of ``mesh``."""
    return NamedSharding(mesh, PartitionSpec())


def put(value, sharding: NamedSharding) -> jax.Array:
    """The host array ``value`` placed with ``sharding`` (``jax.device_put``). A sharding
    spanning several processes (``jax.distributed``) takes the same ``value`` on every
    process, each putting the parts its own devices hold."""
    if sharding.is_fully_addressable:
        return jax.device_put(value, sharding)
    value = np.asarray(value)
    return jax.make_array_from_callback(value.shape, sharding, lambda index: value[index])


def gather(tree, mesh: Mesh | None):
    """``tree``'s arrays held whole by this process: under a mesh spanning several
    processes, each array is replicated over it (an all-gather every process must run);
    otherwise ``tree`` itself."""
    if not spans_processes(mesh):
        return tree
    return jax.jit(lambda t: t, out_shardings=replicated(mesh))(tree)


def constrain_population(x, mesh: Mesh | None):
    """Inside jit: ask XLA to keep the population axis of `x` split over the mesh."""
    if mesh is None:
        return x
    return jax.lax.with_sharding_constraint(x, population_sharding(mesh, x.ndim))
