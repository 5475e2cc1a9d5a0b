"""Executors for the executor-sweep tests: ones that kill a worker, fail a task, or write a
batch's records to the file (another writer) before the task runs. Importable by worker
processes (the tests directory is on their sys.path), so the functions pickle by name."""

import concurrent.futures
import os

from ieho_jax.tuning.records import append_record, open_append


def die_once(marker, fn, *args):
    """Kill this (worker) process the first time (``marker`` does not exist yet); then run."""
    if not os.path.exists(marker):
        open(marker, "w").close()
        os._exit(17)
    return fn(*args)


class Wrapping(concurrent.futures.Executor):
    """Submits to ``inner``; ``change(index, fn, args)`` may replace the ``index``-th task
    (counted from 0) with another (fn, args), or with an exception its future raises."""

    def __init__(self, inner, change):
        self.inner, self.change, self.submitted = inner, change, []

    def submit(self, fn, /, *args, **kwargs):
        index = len(self.submitted)
        self.submitted.append(args)
        new = self.change(index, fn, args)
        if isinstance(new, BaseException):
            future = concurrent.futures.Future()
            future.set_exception(new)
            return future
        fn, args = new
        return self.inner.submit(fn, *args, **kwargs)

    def shutdown(self, wait=True, **kwargs):
        pass  # the inner executor is the test's


def killing(inner, marker, index=0):
    """An executor whose ``index``-th task kills its worker (once)."""
    def change(i, fn, args):
        return (die_once, (marker, fn, *args)) if i == index else (fn, args)
    return Wrapping(inner, change)


def failing(inner, index, exc):
    """An executor whose ``index``-th task raises ``exc``."""
    return Wrapping(inner, lambda i, fn, args: exc if i == index else (fn, args))


def writing_first(inner, path, records_by_id):
    """An executor that appends the records of each task's runs to ``path`` (as another
    writer would have) before it submits the task."""
    def change(i, fn, args):
        fd = open_append(path)
        try:
            for rid in args[0]["ids"].values():
                append_record(fd, records_by_id[rid])
        finally:
            os.close(fd)
        return fn, args
    return Wrapping(inner, change)
