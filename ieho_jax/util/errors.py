"""Errors that carry the parameter they are about, as data.

A :class:`ParameterError` is a ``ValueError`` whose message is a template naming its
parameters in braces (``"{eval_dt} must be > 0, got 0"``). ``str(error)`` spells each parameter
as its Python name (``eval_dt must be > 0, got 0``); a front end that spells parameters
differently renders the same template with its own spellings —
``error.render({"eval_dt": "--eval-dt"}.get)`` gives ``--eval-dt must be > 0, got 0`` — so no
front end ever rewrites message text. Only the names listed in ``parameters`` are
placeholders; any other brace in the text (``{name: (lo, hi)}``) is left as it is.
:class:`ParameterTypeError` is the same for wrong types (a ``TypeError`` too).
"""

from __future__ import annotations

import os
import re
import sys
from collections.abc import Callable


class ParameterError(ValueError):
    """Bad value of one or more named parameters (see the module docstring).

    Args:
      template: the message, each parameter written ``{name}``.
      *parameters: the parameter names that are placeholders in ``template``; the first is
        the parameter the error is mainly about.
    """

    def __init__(self, template: str, *parameters: str):
        super().__init__(template, *parameters)
        self.template = template
        self.parameters = tuple(parameters)

    @property
    def parameter(self) -> str | None:
        """The parameter the error is mainly about (None when it names none)."""
        return self.parameters[0] if self.parameters else None

    def render(self, spell: Callable[[str], str | None] | None = None) -> str:
        """The message with each parameter spelled by ``spell(name)`` (None: its name)."""
        if not self.parameters:
            return self.template
        names = "|".join(re.escape(p) for p in sorted(self.parameters, key=len, reverse=True))

        def one(match: re.Match) -> str:
            name = match.group(1)
            spelled = spell(name) if spell is not None else None
            return spelled or name

        return re.sub(r"\{(" + names + r")\}", one, self.template)

    def __str__(self) -> str:
        return self.render()

    def __reduce__(self):
        return type(self), (self.template, *self.parameters)


class ParameterTypeError(ParameterError, TypeError):
    """A parameter of the wrong type (a ``TypeError`` as well as a :class:`ParameterError`)."""


def caller_stacklevel() -> int:
    """The ``stacklevel`` for ``warnings.warn`` called by the caller of this function that
    points at the first frame outside the package (the user's call)."""
    package = os.path.dirname(os.path.dirname(os.path.abspath(__file__))) + os.sep
    frame, level = sys._getframe(1), 1
    while frame is not None and os.path.abspath(frame.f_code.co_filename).startswith(package):
        frame, level = frame.f_back, level + 1
    return level


__all__ = ["ParameterError", "ParameterTypeError", "caller_stacklevel"]
