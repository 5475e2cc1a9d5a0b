"""The sweep's JSON-lines record store: reading, repairing, validating and appending records.

A sweep file (e.g. ``sweep.jsonl``) holds one compact JSON object per line, each line ending
in a newline, one line per finished run: :func:`check_record` lists its keys and checks its
values, :func:`append_record` writes it, :func:`read_records` reads the file back, and
:func:`run_id` and :func:`record_ids` name the runs. The sweep runner
(``ieho_jax.tuning.sweep``) writes these files.

The file is append-only. Each record is one line written by a single ``os.write`` on a
file opened with ``O_APPEND``, then ``fsync``: an interrupted sweep leaves whole lines and at
worst one partial trailing line, which the next run cuts off (:func:`read_records`). A rerun
with the same file skips every run whose ``run_id`` is already there: the id is a hash of the
run's full configuration (``record["config"]``, which ``ieho_jax.tune(**config)`` reruns), so
a record is only reused by the run that produced it. A line that is not a valid record
(corrupt, a record with missing keys or wrong values) is reported and its run redone.

Several processes on one machine may write one file: each batch is checked against the file
and run under an exclusive ``fcntl.flock`` of the file (a kernel lock, released however the
process ends), so concurrent sweeps take turns batch by batch and write every run once.
Locks are not reliable on network file systems (NFS, SMB, ...): there, and to run shares of a
sweep in parallel, give each process its own file (``part=``, one ``--out`` per process).

Under ``jax.distributed`` only the writer (process 0, :mod:`ieho_jax.util.processes`)
creates, repairs and appends; the other processes of the run read the file (it must be on a
file system they see) and write nothing.
"""

from __future__ import annotations

import hashlib
import json
import os
from typing import Mapping

from ieho_jax.tuning.compat import upgrade_run_config
from ieho_jax.util import schema
from ieho_jax.util.files import (
    check_out_file,
    json_text,
    make_parent_dirs,
    try_lock,
    unlock,
    warn_file,
)
from ieho_jax.util.processes import is_writer
from ieho_jax.util.schema import shortest_float32


def check_record(record) -> str | None:
    """What is wrong with one sweep line's record (None: nothing): keys, types, finite
    numbers and shapes (one gain per tuned name, one history value per generation)."""
    finite = schema.number()
    why = schema.fields(record, {
        "run_id": schema.text(),
        "algorithm": schema.text(),
        "scenario": schema.text(),
        "seed": schema.integer(0),
        "grid": schema.mapping(),
        "best_gains": schema.sequence(finite, min_length=1),
        "best_fitness": finite,
        "history": schema.sequence(finite, min_length=1),
        "metrics": schema.mapping(schema.one_of(schema.number(finite=False, optional=True),
                                                schema.boolean)),
        "config": schema.mapping(),
    }, {
        "tuned": schema.sequence(schema.text()),
        "objective": schema.text(),
        "num_evaluations": schema.integer(0),
        "run_time_s": finite,
        "batch_run_time_s": finite,
        "batch_compile_time_s": finite,
        "batch_seeds": schema.sequence(schema.integer(0)),
        "num_devices": schema.integer(1),
        "finished_at": finite,
        # written since issue 24 (lines of earlier versions lack them)
        "on_bound": schema.mapping(schema.text(("lower", "upper"))),
        "reevaluation": _reevaluation_check,
    })
    if why:
        return why
    if len(record.get("tuned") or record["best_gains"]) != len(record["best_gains"]):
        return f"best_gains holds {len(record['best_gains'])} values for tuned {record['tuned']}"
    generations = record["config"].get("num_generations")
    if schema.is_int(generations) and len(record["history"]) != generations:
        return f"history holds {len(record['history'])} values, not {generations}"
    if record["config"].get("seed", record["seed"]) != record["seed"]:
        return "seed differs from its config's"
    return None


def _reevaluation_check(value) -> str | None:
    """None, or the winner's re-evaluation on fresh noise keys (``reliability.reevaluate``;
    a non-finite mean is written as null)."""
    if value is None:
        return None
    maybe = schema.number(finite=False, optional=True)
    return schema.fields(value, {"mean": maybe, "n": schema.integer(2)},
                         {"ci95": schema.sequence(maybe, length=2), "std": maybe,
                          "dt": schema.number(), "seed": schema.integer()})


def _is_record_line(line: bytes) -> bool:
    return line.lstrip().startswith(b"{")


def read_records(path: str, repair: bool = True, *, warn: bool = True,
                 _locked_fd: int | None = None) -> list[dict]:
    """The valid records of a sweep file, each run once ([] if the file does not exist).

    * A trailing partial line (an append cut short by a crash) is dropped and, with
      ``repair``, cut off the file so the next append starts on a fresh line (only while no
      other process is appending: the cut is made under the file's lock).
    * A line that is not a valid record (not JSON, not an object, missing keys, wrong types,
      non-finite numbers, wrong shapes) is left out with a
      :class:`~ieho_jax.util.files.FileWarning` naming the file and the line: its run is
      redone by the next sweep. A file none of whose lines is a record (random bytes, another
      kind of file) is a ValueError.
    * A run found twice (concurrent writers of an earlier version) counts once (the first),
      with one warning.
    """
    try:
        with open(path, "rb") as f:
            data = f.read()
    except FileNotFoundError:
        return []
    except IsADirectoryError:
        raise ValueError(f"sweep file {path!r} is a directory; give a file "
                         "(e.g. sweep.jsonl)") from None
    except OSError as exc:
        raise ValueError(f"cannot read sweep file {path!r}: {exc.strerror or exc}") from None
    keep = data.rfind(b"\n") + 1  # bytes up to and including the last newline
    tail = data[keep:]
    if tail and not _is_record_line(tail) and not data[:keep].strip():
        raise ValueError(f"{path!r} is not a sweep records file (it holds no JSON lines): "
                         "use another --out or delete it")
    if tail and repair and is_writer():
        _cut_partial_line(path, len(data), keep, _locked_fd)
    records, bad, seen, dupes = [], [], set(), 0
    for record in _parse_lines(data[:keep], bad):
        if record["run_id"] in seen:
            dupes += 1
            continue
        seen.add(record["run_id"])
        records.append(record)
    if bad and not records and not any(_is_record_line(line) for line in data.split(b"\n")):
        raise ValueError(f"{path!r} is not a sweep records file (line {bad[0][0]} "
                         f"{bad[0][1]}): use another --out or delete it")
    if warn and tail:
        warn_file(f"{path}: dropped a partial last line (an interrupted append); its run is "
                  "redone")
    if warn and bad:
        where = "; ".join(f"line {i} {why}" for i, why in bad[:3])
        warn_file(f"{path}: left out {len(bad)} bad line(s) ({where}"
                  f"{' ...' if len(bad) > 3 else ''}); their runs are redone")
    if warn and dupes:
        warn_file(f"{path}: {dupes} duplicate line(s) of runs already in the file (two "
                  "sweeps wrote it at once); each run is counted once")
    return records


def _parse_lines(data: bytes, bad: list) -> list[dict]:
    """The valid records of whole lines ``data``; (line number, reason) of the others are
    added to ``bad``."""
    records = []
    for i, line in enumerate(data.split(b"\n"), 1):
        if not line.strip():
            continue
        try:
            record = json.loads(line)
        except (json.JSONDecodeError, UnicodeDecodeError):
            why = "is not JSON"
        else:
            why = check_record(record)
        if why:
            bad.append((i, why))
        else:
            records.append(record)
    return records


def read_appended(path: str, fd: int, offset: int, size: int) -> tuple[list[dict], int]:
    """The records appended to ``path`` from ``offset`` to ``size``, and the new offset.

    The caller holds the file's lock on ``fd``. A partial last line there is a crashed
    writer's: cut off, with a warning.
    """
    try:
        with open(path, "rb") as f:
            f.seek(offset)
            data = f.read(size - offset)
    except OSError as exc:
        raise ValueError(f"cannot read sweep file {path!r}: {exc.strerror or exc}") from None
    keep = data.rfind(b"\n") + 1
    if keep < len(data) and is_writer():
        os.ftruncate(fd, offset + keep)
        warn_file(f"{path}: dropped a partial last line (an interrupted append); its run is "
                  "redone")
    return _parse_lines(data[:keep], []), offset + keep


def _cut_partial_line(path: str, size: int, keep: int, locked_fd: int | None) -> None:
    """Cut a crashed append's partial line, under the lock and only if it is still there
    (``locked_fd``: the caller's descriptor of ``path``, whose lock it holds)."""
    try:
        if locked_fd is not None:
            if os.fstat(locked_fd).st_size == size:
                os.ftruncate(locked_fd, keep)
            return
        fd = os.open(path, os.O_WRONLY)
    except OSError as exc:
        raise ValueError(f"cannot repair partial last line of {path!r}: "
                         f"{exc.strerror}") from None
    try:
        if not try_lock(fd):
            return  # another process is appending: it repairs under its lock first
        try:
            if os.fstat(fd).st_size == size:  # nothing appended since it was read
                os.ftruncate(fd, keep)
        finally:
            unlock(fd)
    except OSError as exc:
        raise ValueError(f"cannot repair partial last line of {path!r}: "
                         f"{exc.strerror}") from None
    finally:
        os.close(fd)


def open_append(path: str) -> int:
    """Open (create) ``path`` for atomic appends; a file descriptor. ValueError if unwritable.

    On a process other than the writer: ``path`` opened for reading (created by nobody; an
    empty ``os.devnull`` while it does not exist), as :func:`append_record` writes nothing
    there."""
    make_parent_dirs(check_out_file(path, "sweep output", "sweep.jsonl"))
    if not is_writer():
        try:
            return os.open(path, os.O_RDONLY)
        except FileNotFoundError:
            return os.open(os.devnull, os.O_RDONLY)
    try:
        return os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o666)
    except OSError as exc:
        raise ValueError(f"cannot write sweep output {path!r}: {exc.strerror or exc}") from None


def append_record(fd: int, record: Mapping) -> None:
    """Append ``record`` as one line: one os.write of the whole line, then fsync (nothing on
    a process other than the writer)."""
    if not is_writer():
        return
    data = (json_text(record, compact=True) + "\n").encode("utf-8")
    written = os.write(fd, data)
    while written < len(data):  # regular files write everything at once; be safe anyway
        written += os.write(fd, data[written:])
    os.fsync(fd)


def run_id(config: Mapping) -> str:
    """Stable id of a run: the first 16 hex digits of SHA-256 of its canonical config JSON."""
    text = json.dumps(config, sort_keys=True, separators=(",", ":"), allow_nan=True)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]


def record_ids(record: Mapping) -> list[str]:
    """The ids a stored record answers to: its own and, for an earlier format, the current one."""
    ids = [record.get("run_id")]
    config = record.get("config")
    if isinstance(config, Mapping) and "task" not in config:
        try:
            config = upgrade_run_config(config)
        except (KeyError, TypeError, ValueError, AttributeError):
            return ids  # a record this version cannot read back is simply not reused
    if isinstance(config, Mapping):
        # an earlier version stored hyper-parameters float32-rounded (0.8999999761581421):
        # the run of the value the user gave (0.9)
        ids.append(run_id(shortest_float32(dict(config))))
    return ids
