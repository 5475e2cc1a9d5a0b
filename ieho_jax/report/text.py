"""Text formatting shared by the file tables: numbers, median [IQR] cells, CSV, Markdown.

The building blocks of :mod:`ieho_jax.report.tables` (a comparison's tables) and
:mod:`ieho_jax.report.study` (a controller study's tables). Pure functions of their
arguments, no knowledge of configs: what a run was is written by
:func:`ieho_jax.report.tables.run_description`. The numbers of the terminal tables are
formatted by :func:`ieho_jax.report.terminal.sig` instead.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable, Mapping, Sequence


def number_text(v) -> str:
    """A number of a file table: 5 significant digits; None or NaN as an en dash."""
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "–"
    return f"{v:.5g}"


def median_iqr_text(cell: Mapping) -> str:
    """A cell's ``median``, ``q25`` and ``q75`` as ``median [q25, q75]``."""
    return (f"{number_text(cell['median'])} [{number_text(cell['q25'])}, "
            f"{number_text(cell['q75'])}]")


def csv_table(rows: Iterable[Sequence], header: Sequence[str]) -> str:
    """CSV text of a header and rows (None as an empty field, ``\\n`` line ends)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for row in rows:
        w.writerow(["" if v is None else v for v in row])
    return buf.getvalue()


def markdown_table(header: Sequence[str], rows: Iterable[Sequence[str]]) -> str:
    """A Markdown (pipe) table of a header and rows of cells, ending in a newline."""
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"
