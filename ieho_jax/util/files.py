"""Files at the edge: atomic writes, output paths checked before a run, locks, warnings.

Every write goes to a temporary file in the same directory, is ``fsync``-ed, then
``os.replace``-d over the target: a reader (or an interrupted run) sees the old file or the
new one.

Every JSON file (and every JSON line of a sweep file) is encoded by :func:`json_text`: an
unavailable metric (a non-finite float, e.g. peak_error when T < 15 s) is written as null and
the text is standard JSON, never NaN or Infinity.

Every path built from a name (a controller's, a scenario's, an algorithm's) goes through
:func:`out_path`, which refuses a name that would put the file outside its directory.

Outputs are checked before a run (:func:`check_out_dir`, :func:`check_out_file`) without
creating anything, so a refused run leaves nothing behind and an accepted one cannot lose
its result to an unwritable path at the end.

:func:`locked` holds an exclusive ``fcntl.flock`` on an open file: processes on one machine
that write the same file take turns. ``flock`` is a kernel lock: it is released when the
process ends, however it ends (kill -9 included), and leaves no lock file behind. On network
file systems locks may not be honoured: give each process its own file there.

Under ``jax.distributed`` only the writer (process 0, :func:`ieho_jax.util.processes.is_writer`)
writes: on every other process the writes, directory creations, temporary-file clean-ups and
locks here do nothing (the checks of paths, and the reads, still run), so the processes of
one run compute alike and one of them writes.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import tempfile
import warnings
from collections.abc import Iterable, Iterator
from typing import Any

from ieho_jax.util.checks import unavailable_as_none
from ieho_jax.util.processes import is_writer

try:  # POSIX; elsewhere files are not locked (one file per process is then required)
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None


class FileWarning(UserWarning):
    """A file read back was (partly) corrupt and the affected part is recomputed."""


def warn_file(message: str) -> None:
    """Warn (once per distinct message) about a damaged file; ``message`` names the file."""
    warnings.warn(" ".join(message.split()), FileWarning, stacklevel=3)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_bytes(path: str, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temporary file in the same directory and os.replace
    (nothing on a process other than the writer)."""
    if not is_writer():
        return
    directory = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(dir=directory, prefix=f".{os.path.basename(path)}.", suffix=".tmp")
    try:
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the usual permissions
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def atomic_write_text(path: str, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def json_text(obj: Any, *, indent: int | None = 1, compact: bool = False) -> str:
    """The one JSON encoding of every file this package writes (and of ``--json`` output):
    non-finite floats (unavailable metrics) as null, anything else JSON cannot hold exactly
    refused (``allow_nan=False``: the text is standard JSON, never NaN or Infinity).
    ``compact``: one line without spaces (a sweep file's line)."""
    separators = (",", ":") if compact else None
    return json.dumps(unavailable_as_none(obj), indent=None if compact else indent,
                      separators=separators, allow_nan=False)


def atomic_write_json(path: str, obj: Any) -> None:
    """Write ``obj`` as :func:`json_text` to ``path`` atomically."""
    atomic_write_text(path, json_text(obj) + "\n")


def check_path_part(part: str, what: str = "name") -> str:
    """``part`` if it is one plain file or directory name (not empty, '.', '..', no path
    separator or NUL), so that a path joined from it stays in its directory; ValueError."""
    bad = (not isinstance(part, str) or part in ("", ".", "..") or "/" in part or "\0" in part
           or (os.sep != "/" and os.sep in part) or (os.altsep is not None and os.altsep in part))
    if bad:
        raise ValueError(f"{what} {part!r} cannot be part of a file name (it would put the "
                         "file outside its output directory); use a name of letters, digits, "
                         "'_', '-' and '.'")
    return part


def out_path(out, *parts: str, what: str = "name") -> str:
    """``os.path.join(out, *parts)`` where each part is a name built from a user's value
    (a controller, scenario or algorithm name): refused (ValueError) unless every part is a
    plain name (:func:`check_path_part`) and the path lies inside ``out``."""
    for part in parts:
        check_path_part(part, what)
    out = os.fspath(out)
    path = os.path.join(out, *parts)
    base = os.path.abspath(out)
    if os.path.commonpath([base, os.path.abspath(path)]) != base:  # pragma: no cover - guard
        raise ValueError(f"{what} {'/'.join(parts)!r} would put a file outside {out!r}")
    return path


def save_figure(fig, path: str, dpi: int = 120) -> None:
    """Render a matplotlib Figure to PNG and write it atomically."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    atomic_write_bytes(path, buf.getvalue())


def _reason(exc: OSError) -> str:
    return exc.strerror or str(exc)


def _nearest_existing(path: str) -> str:
    """``path`` if it exists, else its nearest existing ancestor."""
    current = os.path.abspath(path)
    while not os.path.exists(current):
        parent = os.path.dirname(current)
        if parent == current:
            break
        current = parent
    return current


def check_out_dir(path, names: Iterable[str] = (), what: str = "output directory") -> str:
    """Check, creating nothing, that ``path`` is (or can be made) a writable directory and
    that every relative path in ``names`` can be written there (none is a directory, no
    file stands where a directory must go; files are replaced atomically, so only their
    directory must be writable). ValueError naming the path."""
    if not isinstance(path, (str, os.PathLike)) or not os.fspath(path):
        raise TypeError(f"{what} must be a directory path, got {path!r}")
    path = os.fspath(path)

    def refuse(reason):
        raise ValueError(f"cannot write to {what} {path!r}: {reason}")

    if os.path.exists(path) and not os.path.isdir(path):
        refuse("it is a file, not a directory")
    base = _nearest_existing(path)
    if not os.path.isdir(base):
        refuse(f"{base!r} is a file")
    if not os.access(base, os.W_OK | os.X_OK):
        refuse(f"{base!r} is not writable")
    for name in names:
        target = os.path.join(path, name)
        if os.path.isdir(target):
            refuse(f"{name!r} there is a directory (remove it or use another {what})")
        parent = _nearest_existing(os.path.dirname(target))
        if not os.path.isdir(parent):
            refuse(f"{os.path.relpath(parent, path)!r} there is a file, not a directory")
        if not os.access(parent, os.W_OK | os.X_OK):
            refuse(f"{parent!r} is not writable")
    return path


def check_out_file(path, what: str = "output file", example: str = "out.json") -> str:
    """Check, creating nothing, that the file ``path`` can be written (or appended to); a
    missing directory is fine where it can be made (:func:`make_parent_dirs` makes it when
    the file is first written, as a missing output directory is)."""
    if not isinstance(path, (str, os.PathLike)) or not os.fspath(path):
        raise TypeError(f"{what} must be a file path, got {path!r}")
    path = os.fspath(path)
    if os.path.isdir(path):
        raise ValueError(f"{what} {path!r} is a directory; give a file (e.g. {example})")
    directory = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(directory):
        base = _nearest_existing(directory)
        if not os.path.isdir(base):
            raise ValueError(f"cannot write {what} {path!r}: {base!r} is a file, not a "
                             "directory")
        if not os.access(base, os.W_OK | os.X_OK):
            raise ValueError(f"cannot write {what} {path!r}: no directory {directory!r}, and "
                             f"{base!r} is not writable")
        return path
    if os.path.exists(path):
        if not os.access(path, os.W_OK):
            raise ValueError(f"cannot write {what} {path!r}: it is read-only")
    elif not os.access(directory, os.W_OK | os.X_OK):
        raise ValueError(f"cannot write {what} {path!r}: {directory!r} is not writable")
    return path


def make_parent_dirs(path: str) -> str:
    """Create the directories above the file ``path`` (checked by :func:`check_out_file`;
    nothing on a process other than the writer)."""
    if not is_writer():
        return path
    directory = os.path.dirname(os.path.abspath(path))
    try:
        os.makedirs(directory, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"cannot make directory {directory!r}: {_reason(exc)}") from None
    return path


@contextlib.contextmanager
def locked(fd: int) -> Iterator[None]:
    """Hold an exclusive flock on the open file ``fd`` for the block (waits for it; no lock
    on a process other than the writer, which holds it for them all)."""
    if fcntl is None or not is_writer():  # no locks on this platform, or not the writer
        yield
        return
    fcntl.flock(fd, fcntl.LOCK_EX)
    try:
        yield
    finally:
        fcntl.flock(fd, fcntl.LOCK_UN)


def try_lock(fd: int) -> bool:
    """Take an exclusive flock on ``fd`` if no other process holds one (True if taken;
    True without a lock on a process other than the writer)."""
    if fcntl is None or not is_writer():
        return True
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return False
    return True


def unlock(fd: int) -> None:
    if fcntl is not None and is_writer():
        fcntl.flock(fd, fcntl.LOCK_UN)


@contextlib.contextmanager
def locked_dir(path: str, on_wait=None) -> Iterator[None]:
    """Create the directory ``path`` if needed and hold an exclusive flock on it for the
    block: runs writing one output directory (a comparison, a study) on one machine take
    turns, so a second identical run waits and then resumes what the first finished instead
    of redoing it. ``on_wait()`` is called once if another process holds the lock. The lock
    is on the directory itself: no lock file is left behind. On a process other than the
    writer: no directory, no lock."""
    if not is_writer():
        yield
        return
    ensure_out_dir(path)
    fd = os.open(path, os.O_RDONLY)
    try:
        if not try_lock(fd):
            if on_wait is not None:
                on_wait()
            with locked(fd):
                yield
        else:
            try:
                yield
            finally:
                unlock(fd)
    finally:
        os.close(fd)


def ensure_out_dir(path: str) -> str:
    """Create ``path`` if needed and check that files can be written there (ValueError if
    not; nothing on a process other than the writer)."""
    if not is_writer():
        return path
    try:
        os.makedirs(path, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as exc:
        raise ValueError(f"cannot write to output directory {path!r}: {_reason(exc)}") from None
    return path


def clean_temporaries(directory: str) -> None:
    """Remove temporary files an interrupted atomic write left behind (the writer's only:
    elsewhere they may be the writer's writes in progress)."""
    if not is_writer() or not os.path.isdir(directory):
        return
    for name in os.listdir(directory):
        if name.startswith(".") and name.endswith(".tmp"):
            try:
                os.unlink(os.path.join(directory, name))
            except OSError:
                pass
