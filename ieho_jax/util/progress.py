"""Progress reports between chunks of generations: a tqdm bar on stderr, or a callable.

The first report comes only after the first chunk of generations has run, which includes
JAX's compilation of the generation step (seconds to a minute): :meth:`ProgressBar.start`
says so on stderr meanwhile — a spinner on a terminal, one plain line otherwise.
"""

from __future__ import annotations

import sys
from typing import Callable

COMPILING = "compiling the generation step (first call) ..."


class ProgressBar:
    """A tqdm bar over generations (or another ``unit``) on stderr; call it as
    ``bar(done, total, best_fitness)`` (``best_fitness`` None: no postfix).

    ``start()`` shows ``"<desc>: compiling ..."`` until the first report replaces it with the
    bar; ``close()`` ends both.
    """

    def __init__(self, desc: str = "tuning", unit: str = "gen"):
        self.desc, self.unit = desc, unit
        self.bar = None
        self._status = None

    def start(self) -> None:
        """Say on stderr that the generation step is compiling (before the first report)."""
        message = f"{self.desc}: {COMPILING}"
        stream = sys.stderr
        if hasattr(stream, "isatty") and stream.isatty():
            from rich.console import Console

            self._status = Console(file=stream, highlight=False, markup=False).status(message)
            self._status.start()
        else:
            print(message, file=stream, flush=True)

    def _stop_status(self) -> None:
        if self._status is not None:
            self._status.stop()
            self._status = None

    def __call__(self, done: int, total: int, best: float | None = None) -> None:
        from tqdm.auto import tqdm

        if self.bar is None:
            self._stop_status()
            self.bar = tqdm(total=total, desc=self.desc, unit=self.unit, file=sys.stderr,
                            dynamic_ncols=True)
        self.bar.update(done - self.bar.n)
        if best is not None:
            self.bar.set_postfix_str(f"best fitness {best:.6g}")

    def close(self) -> None:
        self._stop_status()
        if self.bar is not None:
            self.bar.close()


def progress_callback(progress, desc: str) -> tuple[Callable | None, Callable[[], None]]:
    """(callback or None, closer) from progress=None/False/True/callable.

    progress=True: a :class:`ProgressBar`, started (the compile status shows at once).
    """
    if progress is None or progress is False:
        return None, lambda: None
    if progress is True:
        bar = ProgressBar(desc)
        bar.start()
        return bar, bar.close
    if callable(progress):
        return progress, lambda: None
    raise TypeError(f"progress must be None, a bool or a callable, got {progress!r}")
