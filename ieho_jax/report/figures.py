"""Figures (matplotlib, Agg canvas): convergence, tracking, fixed point.

The only module of the package that imports matplotlib; :mod:`ieho_jax.report.files`
imports it lazily, inside the functions that draw. Every function returns a
``matplotlib.figure.Figure`` built without pyplot, so importing this module never changes
the user's matplotlib backend; ``Figure.savefig`` renders with Agg. Trajectories are
:class:`ieho_jax.sim.rollout.Trajectory` objects (fields (S,) or (S, P)).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

SCENARIO_TITLES = {
    "fixed_point": "fixed point (2, 2) m",
    "scenario1": "scenario 1: circle",
    "scenario2": "scenario 2: figure-eight",
}


def _figure(ncols: int, width: float = 6.0, height: float = 4.5) -> tuple[Figure, list]:
    fig = Figure(figsize=(width * ncols, height), layout="constrained")
    FigureCanvasAgg(fig)
    axes = [fig.add_subplot(1, ncols, i + 1) for i in range(ncols)]
    return fig, axes


def _columns(a) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    return a[:, None] if a.ndim == 1 else a


def _shade_disturbance(ax, disturbance: Mapping | None, t_end: float) -> None:
    if not disturbance:
        return
    spans = [("u", "d_u pulse"), ("w", "d_ω pulse")]
    for i, (axis, label) in enumerate(spans):
        amp = disturbance.get(f"{axis}_amp", 0.0)
        start, end = disturbance.get(f"{axis}_start"), disturbance.get(f"{axis}_end")
        if amp and start is not None and start < t_end:
            ax.axvspan(start, min(end, t_end), color=f"C{7 + i}", alpha=0.15, label=label)


def convergence_figure(histories: Mapping[str, np.ndarray], title: str,
                       ylabel: str = "best-so-far fitness ISE_x + ISE_y (m² s)") -> Figure:
    """Best-so-far fitness per generation; (S, G) histories show the median and the spread.

    histories: label -> (G,) one run, or (S, G) one row per seed (median line, interquartile
    band, min-max dotted).
    """
    fig, (ax,) = _figure(1, 7.0, 4.5)
    for i, (label, h) in enumerate(histories.items()):
        h = np.atleast_2d(np.asarray(h, dtype=float))
        gens = np.arange(1, h.shape[1] + 1)
        color = f"C{i}"
        if h.shape[0] == 1:
            ax.plot(gens, h[0], color=color, marker=".", label=label)
            continue
        q25, med, q75 = np.percentile(h, [25, 50, 75], axis=0)
        ax.plot(gens, med, color=color, label=f"{label} (median of {h.shape[0]} seeds)")
        ax.fill_between(gens, q25, q75, color=color, alpha=0.25, linewidth=0)
        ax.plot(gens, h.min(axis=0), color=color, linestyle=":", linewidth=0.8)
        ax.plot(gens, h.max(axis=0), color=color, linestyle=":", linewidth=0.8)
    finite = np.concatenate([np.ravel(h) for h in histories.values()]).astype(float)
    finite = finite[np.isfinite(finite)]
    if finite.size and finite.min() > 0 and finite.max() / finite.min() > 20:
        ax.set_yscale("log")
    ax.set_xlabel("generation")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(title="shaded: interquartile range; dotted: min-max" if any(
        np.atleast_2d(h).shape[0] > 1 for h in histories.values()) else None)
    return fig


def tracking_figure(traj, labels: Sequence[str], scenario: str,
                    disturbance: Mapping | None = None) -> Figure:
    """Left: path in the plane against the reference; right: distance error over time."""
    fig, (ax_xy, ax_err) = _figure(2)
    x, y = _columns(traj.x), _columns(traj.y)
    x_d, y_d = _columns(traj.x_d)[:, 0], _columns(traj.y_d)[:, 0]
    err = _columns(traj.distance_error)
    t = np.asarray(traj.t, dtype=float)
    ax_xy.plot(x_d, y_d, color="k", linestyle="--", linewidth=1.5, label="reference")
    for i, label in enumerate(labels):
        ax_xy.plot(x[:, i], y[:, i], color=f"C{i}", linewidth=1.2, label=label)
        ax_err.plot(t, err[:, i], color=f"C{i}", linewidth=1.2, label=label)
    ax_xy.plot(x[0, 0], y[0, 0], "ko", markersize=5, label="start")
    ax_xy.set_aspect("equal", adjustable="datalim")
    ax_xy.set_xlabel("x (m)")
    ax_xy.set_ylabel("y (m)")
    ax_xy.set_title(f"Trajectory, {SCENARIO_TITLES.get(scenario, scenario)}")
    ax_xy.grid(True, alpha=0.3)
    ax_xy.legend()
    _shade_disturbance(ax_err, disturbance, float(t[-1]) if t.size else 0.0)
    if np.all(err[1:] > 0) and err.size > 1:
        ax_err.set_yscale("log")
    ax_err.set_xlabel("time t (s)")
    ax_err.set_ylabel("distance error √(x̃² + ỹ²) (m)")
    ax_err.set_title(f"Distance error, {SCENARIO_TITLES.get(scenario, scenario)}")
    ax_err.grid(True, alpha=0.3)
    ax_err.legend()
    return fig


def fixed_point_figure(traj, labels: Sequence[str], disturbance: Mapping | None = None) -> Figure:
    """x(t) and y(t) of each controller reaching the fixed point (paper Fig. 4)."""
    fig, axes = _figure(2)
    t = np.asarray(traj.t, dtype=float)
    panels = ((axes[0], "x", traj.x, traj.x_d), (axes[1], "y", traj.y, traj.y_d))
    for ax, name, values, ref in panels:
        values, ref = _columns(values), _columns(ref)[:, 0]
        ax.plot(t, ref, color="k", linestyle="--", linewidth=1.5, label=f"desired {name}_d")
        for i, label in enumerate(labels):
            ax.plot(t, values[:, i], color=f"C{i}", linewidth=1.2, label=label)
        _shade_disturbance(ax, disturbance, float(t[-1]) if t.size else 0.0)
        ax.set_xlabel("time t (s)")
        ax.set_ylabel(f"{name} (m)")
        ax.set_title(f"Reaching the fixed point: {name}(t)")
        ax.grid(True, alpha=0.3)
        ax.legend()
    return fig


def controllers_figure(traj, labels: Sequence[str], scenario: str,
                       disturbance: Mapping | None = None) -> Figure:
    """Tuned controllers side by side: path in the plane, distance error, τR and τL over time."""
    fig = Figure(figsize=(13.0, 8.0), layout="constrained")
    FigureCanvasAgg(fig)
    ax_xy, ax_err = fig.add_subplot(2, 2, 1), fig.add_subplot(2, 2, 2)
    ax_r, ax_l = fig.add_subplot(2, 2, 3), fig.add_subplot(2, 2, 4)
    x, y = _columns(traj.x), _columns(traj.y)
    x_d, y_d = _columns(traj.x_d)[:, 0], _columns(traj.y_d)[:, 0]
    err, tau_r, tau_l = _columns(traj.distance_error), _columns(traj.tau_r), _columns(traj.tau_l)
    t = np.asarray(traj.t, dtype=float)
    t_end = float(t[-1]) if t.size else 0.0
    ax_xy.plot(x_d, y_d, color="k", linestyle="--", linewidth=1.5, label="reference")
    for i, label in enumerate(labels):
        ax_xy.plot(x[:, i], y[:, i], color=f"C{i}", linewidth=1.2, label=label)
        ax_err.plot(t, err[:, i], color=f"C{i}", linewidth=1.2, label=label)
        ax_r.plot(t, tau_r[:, i], color=f"C{i}", linewidth=0.8, label=label)
        ax_l.plot(t, tau_l[:, i], color=f"C{i}", linewidth=0.8, label=label)
    ax_xy.set_aspect("equal", adjustable="datalim")
    ax_xy.set_xlabel("x (m)")
    ax_xy.set_ylabel("y (m)")
    ax_xy.set_title(f"Trajectory, {SCENARIO_TITLES.get(scenario, scenario)}")
    if np.all(err[1:] > 0) and err.size > 1:
        ax_err.set_yscale("log")
    ax_err.set_ylabel("distance error (m)")
    ax_err.set_title("Distance error")
    ax_r.set_ylabel("τR (N m)")
    ax_r.set_title("Right wheel torque")
    ax_l.set_ylabel("τL (N m)")
    ax_l.set_title("Left wheel torque")
    for ax in (ax_err, ax_r, ax_l):
        _shade_disturbance(ax, disturbance, t_end)
        ax.set_xlabel("time t (s)")
    for ax in (ax_xy, ax_err, ax_r, ax_l):
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    return fig


def boxplot_figure(groups: Mapping[str, Mapping[str, Sequence[float]]], title: str,
                   ylabel: str, log: bool = True) -> Figure:
    """One panel per outer key (e.g. algorithm), one box per inner key (e.g. controller)."""
    fig, axes = _figure(max(1, len(groups)), width=4.5, height=4.0)
    for ax, (panel, boxes) in zip(axes, groups.items()):
        names = list(boxes)
        data = [np.asarray(boxes[n], dtype=float) for n in names]
        ax.boxplot(data, showfliers=True)
        ax.set_xticks(range(1, len(names) + 1), names)
        if log and all(np.all(d > 0) for d in data if d.size):
            ax.set_yscale("log")
        ax.set_title(panel)
        ax.set_ylabel(ylabel)
        ax.grid(True, axis="y", alpha=0.3)
    fig.suptitle(title)
    return fig


def pareto_figure(points: Mapping[str, tuple], title: str) -> Figure:
    """ISE against effort per controller: each controller's points and its Pareto front.

    points: {controller: (effort (n,), ise (n,), annotations (n,) or None)}.
    """
    fig, (ax,) = _figure(1, width=7.0, height=5.0)
    for i, (name, (effort, ise, notes)) in enumerate(points.items()):
        effort, ise = np.asarray(effort, float), np.asarray(ise, float)
        ax.scatter(effort, ise, color=f"C{i}", s=14, alpha=0.5, label=f"{name} winners")
        order = np.argsort(effort)
        front, best = [], np.inf
        for j in order:  # lower ISE at higher effort only: the non-dominated points
            if ise[j] < best:
                front.append(j)
                best = ise[j]
        ax.plot(effort[front], ise[front], color=f"C{i}", linewidth=1.5, marker="o",
                label=f"{name} front")
        if notes is not None:  # label each group of points (e.g. one ρ) once, where it starts
            shown = set()
            for j in front:
                if notes[j] in shown:
                    continue
                shown.add(notes[j])
                ax.annotate(str(notes[j]), (effort[j], ise[j]), fontsize=8, color=f"C{i}",
                            xytext=(4, 4), textcoords="offset points")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("effort ∫(τR² + τL²) dt (N² m² s)")
    ax.set_ylabel("ISE_x + ISE_y (m² s)")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    return fig
