"""Several processes, one run: who writes, and how processes agree (``jax.distributed``).

Under JAX's multi-controller runtime (``jax.distributed.initialize`` called in every
process before anything else touches JAX) every process runs the same program: the
population is split over the devices of all processes (:mod:`ieho_jax.sharding`), and the
results, replicated, are the same on every process. Files are written by one process only,
the *writer* (process 0): :func:`is_writer` gates every write of :mod:`ieho_jax.util.files`
and of the sweep's record store, so the other processes compute and return the same
results but create, lock and write nothing.

A decision taken from files (which runs of a comparison or a sweep are already finished,
where a checkpoint resumes) must be the same on every process, or their programs diverge
and their collectives wait for each other forever: :func:`from_writer` hands every process
the writer's value, :func:`check_same` refuses to go on when the processes disagree.

A process may also work alone under ``jax.distributed`` (:func:`alone`: e.g. a sweep's
``part=``, one share of the sweep per process on its own devices, each to its own file):
inside it, the process writes its own files and takes its decisions by itself.

Without ``jax.distributed`` (one process) every function here is the identity or a no-op
and touches no JAX backend (so :func:`ieho_jax.sharding.use_cpu_cores` still works after
them).
"""

from __future__ import annotations

import contextlib
import contextvars
from collections.abc import Iterator

import jax
import numpy as np

__all__ = ["alone", "check_same", "from_writer", "is_multiprocess", "is_writer",
           "process_count", "process_index", "writer_choice"]

_ALONE = contextvars.ContextVar("ieho_jax_alone", default=False)


def _initialised() -> bool:
    return bool(jax.distributed.is_initialized())


def process_count() -> int:
    """The number of processes of this run (1 without ``jax.distributed``)."""
    return int(jax.process_count()) if _initialised() else 1


def process_index() -> int:
    """This process's index, 0 .. :func:`process_count` - 1 (0 without ``jax.distributed``)."""
    return int(jax.process_index()) if _initialised() else 0


def is_multiprocess() -> bool:
    """Whether this run spans several processes (``jax.distributed`` with more than one,
    outside :func:`alone`)."""
    return not _ALONE.get() and process_count() > 1


def is_writer() -> bool:
    """Whether this process writes files (process 0; always True in a single process and
    inside :func:`alone`)."""
    return _ALONE.get() or process_index() == 0


@contextlib.contextmanager
def alone(on: bool = True) -> Iterator[None]:
    """For the block (when ``on``): this process works by itself, whatever the other
    processes do: it writes its own files and :func:`from_writer`, :func:`check_same` and
    :func:`writer_choice` take its own values (no collectives). Its runs must then be on its
    own devices (``devices=jax.local_devices()``)."""
    token = _ALONE.set(_ALONE.get() or bool(on))
    try:
        yield
    finally:
        _ALONE.reset(token)


def from_writer(value) -> np.ndarray:
    """The writer's (process 0's) ``value`` on every process: a NumPy array of the shape
    and dtype of ``value``, which must be the same on every process (only the contents may
    differ). A collective: every process must call it, in the same order. One process: the
    value itself, as an array."""
    value = np.asarray(value)
    if not is_multiprocess():
        return value
    from jax.experimental import multihost_utils

    return np.asarray(multihost_utils.broadcast_one_to_all(value))


def writer_choice(items, keep) -> list:
    """The ``items`` whose ``keep`` flag is set on the writer (process 0), on every process
    (e.g. the seeds still to run, found from files): the processes then run the same
    programs. One process: its own choice. A collective, like :func:`from_writer`."""
    items = list(items)
    flags = from_writer(np.asarray(list(keep), dtype=bool).reshape(len(items)))
    return [item for item, flag in zip(items, flags) if flag]


def check_same(value, what: str) -> None:
    """Refuse (ValueError naming ``what``, raised on every process alike) to go on when
    ``value`` (an array of one shape on every process) differs between processes. A
    collective, like :func:`from_writer`."""
    if not is_multiprocess():
        return
    from jax.experimental import multihost_utils

    value = np.asarray(value)
    every = np.asarray(multihost_utils.process_allgather(value, tiled=False))
    differ = [i for i in range(every.shape[0]) if not np.array_equal(every[i], every[0])]
    if differ:
        raise ValueError(f"the processes disagree on {what}: process 0 has "
                         f"{every[0].tolist()}, process {differ[0]} {every[differ[0]].tolist()}"
                         " (every process must see the same files: put them on a file "
                         "system every host reads)")
