"""Progress reports between chunks of generations: a tqdm bar on stderr, or a callable."""

from __future__ import annotations

import sys
from typing import Callable


class ProgressBar:
    """A tqdm bar over generations on stderr; call it as ``bar(done, total, best_fitness)``."""

    def __init__(self, desc: str = "tuning"):
        self.desc = desc
        self.bar = None

    def __call__(self, done: int, total: int, best: float) -> None:
        from tqdm.auto import tqdm

        if self.bar is None:
            self.bar = tqdm(total=total, desc=self.desc, unit="gen", file=sys.stderr,
                            dynamic_ncols=True)
        self.bar.update(done - self.bar.n)
        self.bar.set_postfix_str(f"best fitness {best:.6g}")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def progress_callback(progress, desc: str) -> tuple[Callable | None, Callable[[], None]]:
    """(callback or None, closer) from progress=None/False/True/callable."""
    if progress is None or progress is False:
        return None, lambda: None
    if progress is True:
        bar = ProgressBar(desc)
        return bar, bar.close
    if callable(progress):
        return progress, lambda: None
    raise TypeError(f"progress must be None, a bool or a callable, got {progress!r}")
