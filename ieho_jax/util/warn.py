"""Warnings that point at the user's call: the first frame outside the package.

``warnings.warn(..., stacklevel=n)`` with a fixed ``n`` points at the right line for one call
path only (``tune`` reaches an optimiser's constructor through more frames than
``get_optimizer``); :func:`warn_user` counts the package's own frames instead.
"""

from __future__ import annotations

import os
import sys
import warnings

_PACKAGE = os.path.dirname(os.path.dirname(os.path.abspath(__file__))) + os.sep
# frames of wrappers that may sit between two of the package's frames
_WRAPPERS = tuple(os.sep + name for name in ("contextlib.py", "functools.py"))


def _inside(filename: str) -> bool:
    return filename.startswith(_PACKAGE) or filename.endswith(_WRAPPERS)


def user_stacklevel() -> int:
    """The ``stacklevel`` that makes a ``warnings.warn`` in the calling function point at the
    first frame outside ``ieho_jax`` (1: the calling function itself when none is)."""
    frame = sys._getframe(1)  # the function that will call warnings.warn: stacklevel 1
    level = 1
    while frame.f_back is not None and _inside(frame.f_code.co_filename):
        frame = frame.f_back
        level += 1
    return level


def warn_user(message: str, category: type[Warning] = UserWarning) -> None:
    """``warnings.warn(message, category)`` attributed to the user's call."""
    warnings.warn(message, category, stacklevel=user_stacklevel())
