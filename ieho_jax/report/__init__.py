"""Reporting: the tables, figures and output files of the tune and compare commands.

One job per module:

* :mod:`ieho_jax.report.tables` — Markdown/CSV tables of a comparison (Tables 4 and 5 beside
  the paper's, rank-sum tests), the readers of a comparison config and the fitness axis
  label;
* :mod:`ieho_jax.report.terminal` — the rich tables and text the commands print on the
  terminal (tuned values, metrics, held-out ensemble, rank-sum tests) and their Console;
* :mod:`ieho_jax.report.text` — text formatting shared by the file tables (a number,
  median [IQR], CSV text, a Markdown table);
* :mod:`ieho_jax.report.figures` — matplotlib Figure builders (convergence, tracking, fixed
  point); the only module that imports matplotlib;
* :mod:`ieho_jax.report.files` — the compare output directory (``config.json``, finished
  records, resuming) and the writers of a tune or compare run's files;
* :mod:`ieho_jax.report.study` — the output directory, tables and figures of a controller
  study (``compare --controllers``).

Layering: this package imports :mod:`ieho_jax.util` (and may import ``physics``, ``sim``,
``tuning``), never :mod:`ieho_jax.cli`; nothing below it imports it. Its modules use only
each other's public names. Importing it does not import matplotlib: the figure builders
re-exported here load :mod:`~ieho_jax.report.figures` on first access.
"""

from ieho_jax.report.files import (
    CONFIG_FILE,
    RECORDS_DIR,
    open_compare_dir,
    save_records,
    write_compare_figures,
    write_tune_outputs,
)
from ieho_jax.report.tables import (
    fitness_label,
    ranksum_table,
    table4,
    table5,
    write_compare_tables,
)

_FIGURES = ("convergence_figure", "tracking_figure", "fixed_point_figure")

__all__ = [
    "CONFIG_FILE",
    "RECORDS_DIR",
    "convergence_figure",
    "fitness_label",
    "fixed_point_figure",
    "open_compare_dir",
    "ranksum_table",
    "save_records",
    "table4",
    "table5",
    "tracking_figure",
    "write_compare_figures",
    "write_compare_tables",
    "write_tune_outputs",
]


def __getattr__(name: str):
    """The figure builders, imported (with matplotlib) on first use."""
    if name in _FIGURES:
        from ieho_jax.report import figures

        return getattr(figures, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
