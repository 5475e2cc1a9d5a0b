"""Checkpoints of long tuning runs: the scanned optimiser state saved between chunks.

A checkpoint is one ``.npz`` file (written atomically,
:func:`ieho_jax.util.files.atomic_write_bytes`) holding

* ``leaf_0 .. leaf_{n-1}``: the flattened leaves of the run's carry
  (:class:`ieho_jax.optimizers.run.RunCarry`: PRNG key and strategy state); typed PRNG
  keys are stored as their raw ``key_data`` and rebuilt with their implementation;
* ``history``: the best-so-far fitness after each generation run so far;
* ``meta``: JSON with the tree structure (``str(treedef)``), every leaf's shape and dtype, the
  generations done and the run's fingerprint (every input that shapes the generations).

Loading checks the fingerprint, the tree structure, shapes and dtypes against a fresh carry
of the same run and puts every leaf back with that fresh leaf's sharding, so the resumed
chunks run the same compiled program on the same values: the resumed run ends bitwise
identical to an uninterrupted one (same key, same devices).

Under ``jax.distributed`` every process reads the checkpoint (it must be on a file system
every process sees) and only process 0 writes it (:mod:`ieho_jax.util.processes`); the
processes check that they resume from the same generation before running on.
"""

from __future__ import annotations

import io as _io
import json
import os
import zipfile
from typing import Any, Mapping

import jax
import jax.numpy as jnp
import numpy as np

from ieho_jax.sharding import put
from ieho_jax.tuning import compat
from ieho_jax.util import schema
from ieho_jax.util.checks import differences_text
from ieho_jax.util.errors import ParameterError, ParameterTypeError
from ieho_jax.util.files import atomic_write_bytes, check_out_file, json_text, make_parent_dirs
from ieho_jax.util.processes import check_same
from ieho_jax.util.schema import shortest_float32

FORMAT = "ieho_jax.checkpoint/1"


def _is_key(x) -> bool:
    return hasattr(x, "dtype") and jnp.issubdtype(x.dtype, jax.dtypes.prng_key)


def check_path(path) -> str:
    """Validate a checkpoint path before anything compiles (ValueError if unusable)."""
    if not isinstance(path, (str, os.PathLike)):
        raise ParameterTypeError(f"{{checkpoint}} must be a file path, got {path!r}",
                                 "checkpoint")
    path = check_out_file(path, "checkpoint", "run.npz")
    directory = os.path.dirname(os.path.abspath(path))
    if os.path.isdir(directory) and not os.access(directory, os.W_OK | os.X_OK):
        # written atomically: a new file there (a missing directory is made at the first save)
        raise ValueError(f"cannot write checkpoint {path!r}: {directory!r} is not writable")
    return path


def save(path: str, carry: Any, history: np.ndarray, done: int, fingerprint: Mapping) -> None:
    """Write the carry (any pytree of arrays), history and generations done, atomically."""
    leaves, treedef = jax.tree.flatten(carry)
    arrays, specs = {}, []
    for i, leaf in enumerate(leaves):
        if _is_key(leaf):
            arrays[f"leaf_{i}"] = np.asarray(jax.random.key_data(leaf))
            specs.append({"key_impl": str(jax.random.key_impl(leaf)),
                          "shape": list(leaf.shape)})
        else:
            a = np.asarray(leaf)
            arrays[f"leaf_{i}"] = a
            specs.append({"dtype": str(a.dtype), "shape": list(a.shape)})
    meta = {
        "format": FORMAT,
        "treedef": str(treedef),
        "leaves": specs,
        "done": int(done),
        "fingerprint": json.loads(json.dumps(fingerprint)),
    }
    buf = _io.BytesIO()
    np.savez(buf, meta=np.asarray(json_text(meta, indent=None)), history=np.asarray(history),
             **arrays)
    atomic_write_bytes(make_parent_dirs(path), buf.getvalue())


def _leaf_spec(spec) -> str | None:
    shape = schema.sequence(schema.integer(0))
    if isinstance(spec, Mapping) and "key_impl" in spec:
        return schema.fields(spec, {"key_impl": schema.text(), "shape": shape})
    return schema.fields(spec, {"dtype": schema.text(), "shape": shape})


def check_meta(meta) -> str | None:
    """What is wrong with a checkpoint's meta record (None: nothing): keys, types, shapes."""
    if isinstance(meta, Mapping) and meta.get("format") != FORMAT:
        return f"it is not an ieho_jax checkpoint (format {meta.get('format')!r})"
    why = schema.fields(meta, {
        "format": schema.text([FORMAT]),
        "treedef": schema.text(),
        "leaves": schema.sequence(_leaf_spec),
        "done": schema.integer(1),
        "fingerprint": schema.mapping(),
    })
    return f"its meta record {why}" if why else None


def read(path: str) -> tuple[dict, np.ndarray, list[np.ndarray]]:
    """(meta, history, raw leaves) of a checkpoint file.

    A one-line ValueError naming the file and what is wrong when it is not a whole checkpoint
    this program wrote: empty, truncated, random bytes, another ``.npz`` or ``.npy``, a meta
    record of the wrong shape, a missing leaf, or a history that does not match ``done``.
    """
    def bad(reason):
        return ValueError(f"cannot read checkpoint {path!r}: {reason}; delete it to start the "
                          "run afresh (or give another checkpoint path)")

    try:
        size = os.path.getsize(path)
        if size == 0:
            raise bad("the file is empty")
        with open(path, "rb") as f:
            if f.read(4) != b"PK\x03\x04":
                raise bad("not a .npz file (random bytes or another kind of file)")
        with np.load(path, allow_pickle=False) as z:
            names = set(z.files)
            if "meta" not in names or "history" not in names:
                raise bad("not an ieho_jax checkpoint (no meta or history inside)")
            meta = json.loads(str(z["meta"]))
            why = check_meta(meta)
            if why:
                raise bad(why)
            missing = [f"leaf_{i}" for i in range(len(meta["leaves"]))
                       if f"leaf_{i}" not in names]
            if missing:
                raise bad(f"it lacks {', '.join(missing[:3])}")
            history = np.array(z["history"])
            leaves = [np.array(z[f"leaf_{i}"]) for i in range(len(meta["leaves"]))]
    except ValueError as exc:
        if str(exc).startswith("cannot read checkpoint"):
            raise
        raise bad(f"truncated or damaged ({' '.join(str(exc).split())[:100]})") from None
    except (OSError, EOFError, KeyError, zipfile.BadZipFile, UnicodeDecodeError,
            json.JSONDecodeError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else \
            " ".join(str(exc).split())[:100]
        raise bad(f"truncated or damaged ({type(exc).__name__}: {reason})") from None
    if not np.issubdtype(history.dtype, np.floating) or history.shape[-1:] != (meta["done"],):
        raise bad(f"its history is {history.dtype}{list(history.shape)}, not "
                  f"{meta['done']} generations of fitness values")
    for i, (leaf, spec) in enumerate(zip(leaves, meta["leaves"])):
        if list(leaf.shape) != spec["shape"] and "key_impl" not in spec:
            raise bad(f"leaf {i} is shaped {list(leaf.shape)}, its record says {spec['shape']}")
    return meta, history, leaves


def check_fingerprint(path: str, meta: Mapping, fingerprint: Mapping,
                      legacy: Mapping | None = None) -> None:
    """ValueError naming what differs when a checkpoint belongs to another run.

    ``legacy``: the same run's fingerprint in the layout of version 0.1.0 (no "task" key),
    used for a checkpoint that version wrote (None: such a checkpoint cannot match).
    """
    wanted = json.loads(json.dumps(fingerprint))
    if "task" not in meta["fingerprint"] and "task" in wanted:
        if legacy is None:
            raise ValueError(f"checkpoint {path!r} was written by an earlier version for another "
                             "kind of run: use another path or delete it")
        wanted = json.loads(json.dumps(legacy))
    # hyper-parameters an earlier version stored float32-rounded (0.8999999761581421) are
    # the values the user gave (0.9)
    stored = shortest_float32(meta["fingerprint"])
    if stored != shortest_float32(wanted):
        diff, params = differences_text(stored, wanted, 3)
        raise ParameterError(
            f"checkpoint {path!r} belongs to another run (differs in {diff}): use another path "
            "or delete it", *params)


def load(path: str, like: Any, fingerprint: Mapping,
         legacy: Mapping | None = None) -> tuple[Any, np.ndarray, int] | None:
    """Restore a checkpoint saved by :func:`save` for the run described by ``fingerprint``.

    ``like`` is a fresh carry of the same run (its structure, shapes, dtypes and shardings
    are the template). Returns ``(carry, history, done)``, or None when ``path`` does not
    exist. A checkpoint of another run, or of another structure, is a ValueError.
    """
    if not os.path.exists(path):
        return None
    meta, history, raw = read(path)
    check_fingerprint(path, meta, fingerprint, legacy)
    leaves, treedef = jax.tree.flatten(like)
    if meta["treedef"] != str(treedef) or len(raw) != len(leaves):
        raise ValueError(f"checkpoint {path!r} holds another state structure than this run")
    restored = []
    for i, (template, value, spec) in enumerate(zip(leaves, raw, meta["leaves"])):
        if _is_key(template):
            impl = str(jax.random.key_impl(template))
            if spec.get("key_impl") != impl or tuple(spec["shape"]) != template.shape:
                raise ValueError(f"checkpoint {path!r}: key leaf {i} does not match this run")
            leaf = jax.random.wrap_key_data(jnp.asarray(value), impl=impl)
        else:
            if value.shape != template.shape or value.dtype != template.dtype:
                raise ValueError(
                    f"checkpoint {path!r}: leaf {i} is {value.dtype}{list(value.shape)}, this "
                    f"run needs {template.dtype}{list(template.shape)}"
                )
            leaf = value
        sharding = getattr(template, "sharding", None)
        if sharding is not None and not sharding.is_fully_addressable:
            leaf = _global(leaf, sharding)  # several processes: each puts its own share
        elif sharding is not None and len(sharding.device_set) > 1:
            leaf = jax.device_put(leaf, sharding)  # as the run left it: split or replicated
        else:
            leaf = jnp.asarray(leaf)  # uncommitted, like a fresh init's output
        restored.append(leaf)
    return jax.tree.unflatten(treedef, restored), history, int(meta["done"])


def _global(leaf, sharding):
    """``leaf`` (the same value on every process: read from the same file) as an array of
    ``sharding``, which spans several processes (``jax.distributed``): each process puts the
    parts its own devices hold."""
    if _is_key(leaf):
        impl = jax.random.key_impl(leaf)
        data = np.asarray(jax.random.key_data(leaf))
        return jax.random.wrap_key_data(put(data, sharding), impl=impl)
    return put(leaf, sharding)


class RunCheckpoint:
    """Where and how often :func:`ieho_jax.tune` saves its carry (used by tuning.tune).

    ``every``: save at the first chunk boundary at least ``every`` generations after the
    last save (None: after every chunk); the finished run is always saved, so rerunning a
    finished run with the same checkpoint returns at once.
    """

    def __init__(self, path, every: int | None, fingerprint: Mapping,
                 legacy: Mapping | None = None):
        self.path = check_path(path)
        if every is not None:
            if isinstance(every, bool) or not isinstance(every, (int, np.integer)) or every < 1:
                raise ParameterError(f"{{checkpoint_every}} must be a positive int, got "
                                     f"{every!r}", "checkpoint_every")
        self.every = None if every is None else int(every)
        self.fingerprint = dict(fingerprint)
        self.legacy = legacy  # the 0.1.0 layout of the fingerprint (reads its checkpoints)
        self.last = 0
        self.resumed_from = 0
        if os.path.exists(self.path):  # a checkpoint of another run: fail before compiling
            check_fingerprint(self.path, read(self.path)[0], self.fingerprint, self.legacy)

    def restore(self, like):
        out = load(self.path, like, self.fingerprint, self.legacy)
        check_same(0 if out is None else out[2],
                   f"the generations done of checkpoint {self.path!r}")
        if out is not None:
            self.last = self.resumed_from = out[2]
        return out

    def maybe_save(self, carry, history: np.ndarray, done: int, total: int) -> bool:
        due = self.every is None or done - self.last >= self.every or done >= total
        if due:
            save(self.path, carry, history, done, self.fingerprint)
            self.last = done
        return due


def tune_fingerprint(plan, seed: int) -> dict:
    """Every input of a :func:`ieho_jax.tune` run that shapes its generations."""
    return json.loads(json.dumps({
        "algorithm": plan.algorithm,
        "population_size": plan.population_size,
        "num_generations": plan.num_generations,
        "seed": int(seed),
        "num_steps": int(plan.num_steps),
        "hyperparams": dict(plan.hyper_record),
        "chunks": list(plan.chunks),
        "task": plan.task.to_config(),
    }))


def for_tune(path, every, plan, seed: int) -> RunCheckpoint | None:
    """The RunCheckpoint of a tune call (None when path is None)."""
    if path is None:
        if every is not None:
            raise ParameterError("{checkpoint_every} given without {checkpoint}=PATH",
                                 "checkpoint_every", "checkpoint")
        return None
    return RunCheckpoint(path, every, tune_fingerprint(plan, seed),
                         compat.legacy_tune_fingerprint(plan, seed))
