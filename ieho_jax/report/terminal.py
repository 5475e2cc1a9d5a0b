"""The rich tables and text the commands print for people (``--json`` output is separate).

Builders of ``rich.table.Table`` objects (the tuned values with units and meanings,
metrics, the held-out ensemble, rank-sum tests), the number format they share
(:func:`sig`), the fitness in words, and :func:`console`, the Console they are printed on.
rich is imported inside the functions, so importing this module does not import it. The
Markdown and CSV tables written to files are :mod:`ieho_jax.report.tables`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from ieho_jax.util.paper import display_name

METRIC_UNITS = {"ise_x": "m² s", "ise_y": "m² s", "iae_x": "m s", "iae_y": "m s",
                "fitness": "m² s", "peak_error": "m", "effort": "N² m² s", "max_torque": "N m",
                "final_error": "m", "chattering": "N m", "diverged": ""}
METRIC_TITLES = {"ise_x": "ISE_x", "ise_y": "ISE_y", "iae_x": "IAE_x", "iae_y": "IAE_y",
                 "fitness": "fitness", "peak_error": "peak error (t ≥ 15 s)",
                 "effort": "control effort", "max_torque": "max torque",
                 "final_error": "final error", "chattering": "chattering", "diverged": "diverged"}
SIGNIFICANT = 4  # significant digits of the numbers printed for people


def sig(value, digits: int = SIGNIFICANT, *, zeros: bool = False) -> str:
    """A number for people: ``digits`` significant digits (``zeros``: trailing zeros kept,
    0.4700, so a column's numbers show the same precision); None or NaN: "n/a"; bools
    yes/no."""
    if value is None:
        return "n/a"
    if isinstance(value, (bool, np.bool_)):
        return "yes" if value else "no"
    value = float(value)
    if math.isnan(value):
        return "n/a"
    return f"{value:{'#' if zeros else ''}.{digits}g}"


def parameter_info(name: str, controller: str) -> tuple[str, str]:
    """(unit, description) of a tuned name: the controller's gain, else a kinematic constant."""
    from ieho_jax.physics.controllers import CONTROLLERS
    from ieho_jax.physics.kinematic import TUNABLE

    c = CONTROLLERS.get(controller)
    for gain in (c.gains if c is not None else ()):
        if gain.name == name:
            return gain.unit, gain.description
    if name in TUNABLE:
        return TUNABLE[name][2], "kinematic-law constant"
    return "", ""


def _table(*columns: str, title: str | None = None, right: Sequence[int] = ()):
    from rich import box
    from rich.table import Table

    table = Table(title=title, title_justify="left", box=box.SIMPLE_HEAD, pad_edge=False,
                  show_edge=False)
    for i, name in enumerate(columns):
        table.add_column(name, justify="right" if i in right else "left")
    return table


def gains_table(names: Sequence[str], values: Sequence[float], controller: str,
                bounds: Mapping | None = None, title: str | None = None,
                on_bound: Mapping[str, str] | None = None):
    """The tuned values with their names, units (and search boxes, when given).

    on_bound: {name: "lower" | "upper"} of the values on a bound of the search box
    (:func:`ieho_jax.tuning.reliability.bound_report`): marked "at upper bound" etc. in a
    column of their own (shown only when some value is on a bound)."""
    marks = dict(on_bound or {})
    columns = (["parameter", "value", "unit"] + (["search box"] if bounds else [])
               + (["bound"] if marks else []) + ["meaning"])
    table = _table(*columns, title=title, right=(1,))
    for name, value in zip(names, values):
        unit, description = parameter_info(name, controller)
        row = [name, sig(value, 6), unit]
        if bounds:
            lo, hi = bounds[name]
            row.append(f"[{lo:g}, {hi:g}]")
        if marks:
            row.append(f"at {marks[name]} bound" if name in marks else "")
        table.add_row(*row, description)
    return table


def reevaluation_line(reevaluation: Mapping) -> str:
    """The winner's re-evaluation on fresh noise keys in words: "re-evaluated on 32 fresh
    noise keys: mean X [lo, hi] (95 %)"."""
    lo, hi = reevaluation["ci95"]
    return (f"re-evaluated on {reevaluation['n']} fresh noise keys: mean "
            f"{sig(reevaluation['mean'])} [{sig(lo)}, {sig(hi)}] (95 %), std "
            f"{sig(reevaluation['std'], 3)}")


def fitness_formula(rho: float | None, objective: Mapping | str | None = None) -> str:
    """The fitness in words: ISE_x + ISE_y, plus the effort term when rho > 0; for an
    ensemble objective (a config's objective dict with ``ensemble``), its aggregate too."""
    text = f"ISE_x + ISE_y + {rho:g}·effort" if rho else "ISE_x + ISE_y"
    if isinstance(objective, Mapping) and objective.get("ensemble"):
        risk = objective.get("risk", "mean")
        text = f"{risk} over {objective['ensemble']} realisations of {text}"
    return text


def metrics_table(metrics: Mapping, title: str | None = None, *, rho: float | None = None,
                  horizon: float | None = None):
    """One row per metric: its name, value (significant digits) and unit.

    rho: the effort weight of the fitness (its unit is then mixed, shown as the formula).
    horizon: T in seconds; below 15 s the peak error after 15 s is shown as n/a.
    """
    from ieho_jax.sim.rollout import PEAK_FROM_S

    table = _table("metric", "value", "unit", title=title, right=(1,))
    for name, value in metrics.items():
        unit = METRIC_UNITS.get(name, "")
        shown = sig(value, zeros=True)
        if name == "fitness" and rho:
            unit = fitness_formula(rho)
        if name == "peak_error" and horizon is not None and horizon < PEAK_FROM_S:
            shown, unit = "n/a", f"horizon T < {PEAK_FROM_S:g} s"
        table.add_row(METRIC_TITLES.get(name, name), shown, unit)
    return table


def robust_table(robust: Mapping, title: str | None = None, *, rho: float | None = None,
                 horizon: float | None = None):
    """The held-out ensemble: mean, worst and CVaR of each metric (rho, horizon: as in
    :func:`metrics_table`)."""
    from ieho_jax.sim.rollout import PEAK_FROM_S

    table = _table("metric", "mean", "worst", f"CVaR({robust['cvar_alpha']:g})", "unit",
                   title=title, right=(1, 2, 3))
    for name in ("fitness", "effort", "max_torque", "peak_error", "chattering"):
        v = robust.get(name)
        if v is None:
            continue
        cells = [sig(v[k], zeros=True) for k in ("mean", "worst", "cvar")]
        unit = fitness_formula(rho) if name == "fitness" and rho else METRIC_UNITS.get(name, "")
        if name == "peak_error" and horizon is not None and horizon < PEAK_FROM_S:
            cells, unit = ["n/a"] * 3, f"horizon T < {PEAK_FROM_S:g} s"
        table.add_row(METRIC_TITLES.get(name, name), *cells, unit)
    return table


def ranksum_terminal(tests: Sequence[Mapping], title: str | None = None):
    """The rank-sum tests of a comparison, one row per (other algorithm, quantity)."""
    table = _table("reference", "other", "quantity", "reference median", "other median", "p",
                   title=title, right=(3, 4, 5))
    for t in tests:
        table.add_row(display_name(t["reference"]), display_name(t["other"]), t["quantity"],
                      sig(t["reference_median"]), sig(t["other_median"]), sig(t["p_value"], 3))
    return table


def console(stderr: bool = False):
    """A rich Console on stdout (or stderr) for tables and text, no markup or highlighting.

    On a terminal it uses the terminal's width and rich's styles; piped or redirected it
    writes plain text (no colour codes) and does not wrap lines at 80 columns.
    """
    import sys

    from rich.console import Console

    stream = sys.stderr if stderr else sys.stdout
    terminal = hasattr(stream, "isatty") and stream.isatty()
    return Console(stderr=stderr, highlight=False, markup=False, emoji=False,
                   width=None if terminal else 160)
