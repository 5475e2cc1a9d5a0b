"""Figures (matplotlib, Agg canvas): convergence, tracking, fixed point, and the controller
study's controllers side by side, box plots and ISE against effort.

The only module of the package that imports matplotlib; :mod:`ieho_jax.report.files`
imports it lazily, inside the functions that draw. Every function returns a
``matplotlib.figure.Figure`` built without pyplot, so importing this module never changes
the user's matplotlib backend; ``Figure.savefig`` renders with Agg. Trajectories are
:class:`ieho_jax.sim.rollout.Trajectory` objects (fields (S,) or (S, P)).

Figures that compare numbers a few percent apart must not mislead: torque panels take the
y range of their steady part (a start transient is clipped and named), box-plot panels share
one y range, and a quantity gets a log axis only when it spans more than ``LOG_RATIO``
(otherwise a linear axis with plain tick labels).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter, LogLocator, MaxNLocator, ScalarFormatter

# The start transient of a torque trace: the first second (at most half the run) is left out of
# the y range of a torque panel, so the steady behaviour (chattering, the disturbance pulses)
# is legible next to a start-up spike of ten times its size.
TORQUE_TRANSIENT_S = 1.0
# A quantity spread over more than this ratio gets a log axis; a narrower one a linear axis
# with plain ticks (a log axis over a few percent shows one unreadable "5.14×10⁻¹" tick).
LOG_RATIO = 20.0
# Marker of each controller/series in scatter plots: distinct shapes, drawn hollow.
MARKERS = ("o", "s", "^", "D", "v", "P", "X", "<", ">", "*")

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


def _wide(values) -> bool:
    """True when the positive finite values span more than LOG_RATIO (worth a log axis)."""
    v = np.asarray(values, dtype=float).ravel()
    v = v[np.isfinite(v)]
    return bool(v.size and v.min() > 0 and v.max() / v.min() > LOG_RATIO)


def _plain_ticks(axis) -> None:
    """Linear tick labels written out in full (no offset, no ×10ⁿ for ordinary magnitudes)."""
    fmt = ScalarFormatter(useOffset=False)
    fmt.set_powerlimits((-4, 5))
    axis.set_major_formatter(fmt)


def steady_torque_limits(t, tau, transient_s: float = TORQUE_TRANSIENT_S) -> tuple:
    """y limits of a torque panel set by its steady part, and the transient they clip.

    t: (S,) times; tau: (S,) or (S, P) torques. The steady part is t >= min(transient_s,
    t_end / 2); its range, padded by 8 %, gives the limits. Returns ((lo, hi), clipped) with
    clipped None when the whole trace fits, else (peak, t_peak, column): the sample before the
    steady part farthest outside the limits.
    """
    t = np.asarray(t, dtype=float)
    tau = _columns(tau)
    finite = np.isfinite(tau)
    if not t.size or not finite.any():
        return (-1.0, 1.0), None
    start = min(transient_s, 0.5 * float(t[-1] - t[0])) + float(t[0])
    steady = tau[t >= start]
    steady = steady[np.isfinite(steady)]
    if not steady.size:
        steady = tau[finite]
    lo, hi = float(steady.min()), float(steady.max())
    pad = 0.08 * (hi - lo) if hi > lo else max(abs(hi), 1.0) * 0.1
    lo, hi = lo - pad, hi + pad
    outside = np.where(finite, np.maximum(tau - hi, lo - tau), -np.inf)
    if outside.max() <= 0:
        return (lo, hi), None
    row, col = np.unravel_index(int(np.argmax(outside)), outside.shape)
    return (lo, hi), (float(tau[row, col]), float(t[row]), int(col))


def _torque_panel(ax, t, tau, labels: Sequence[str], title: str) -> None:
    """Torque traces with the y range of their steady part. A clipped start transient is
    named in the panel's right-hand title (above the data, never over it): its peak, time
    and controller."""
    tau = _columns(tau)
    for i, label in enumerate(labels):
        ax.plot(t, tau[:, i], color=f"C{i}", linewidth=0.8, label=label)
    limits, clipped = steady_torque_limits(t, tau)
    ax.set_ylim(*limits)
    ax.set_title(title, loc="left")
    if clipped is not None:
        peak, t_peak, col = clipped
        who = f" ({labels[col]})" if len(labels) > 1 else ""
        ax.set_title(f"start transient clipped: peak {peak:.3g} N m{who} at t = {t_peak:.3g} s",
                     loc="right", fontsize=8, color="0.3")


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
    """Tuned controllers side by side: path in the plane, distance error, τR and τL over time.

    The torque panels' y range is that of the steady part (:func:`steady_torque_limits`): a
    start transient outside it is clipped, and its peak is named above the panel.
    """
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
    ax_xy.set_aspect("equal", adjustable="datalim")
    ax_xy.set_xlabel("x (m)")
    ax_xy.set_ylabel("y (m)")
    ax_xy.set_title(f"Trajectory, {SCENARIO_TITLES.get(scenario, scenario)}")
    if np.all(err[1:] > 0) and err.size > 1:
        ax_err.set_yscale("log")
    ax_err.set_ylabel("distance error (m)")
    ax_err.set_title("Distance error")
    _torque_panel(ax_r, t, tau_r, labels, "Right wheel torque")
    _torque_panel(ax_l, t, tau_l, labels, "Left wheel torque")
    ax_r.set_ylabel("τR (N m)")
    ax_l.set_ylabel("τL (N m)")
    for ax in (ax_err, ax_r, ax_l):
        _shade_disturbance(ax, disturbance, t_end)
        ax.set_xlabel("time t (s)")
    for ax in (ax_xy, ax_err, ax_r, ax_l):
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    return fig


def boxplot_figure(groups: Mapping[str, Mapping[str, Sequence[float]]], title: str,
                   ylabel: str, log: bool | None = None) -> Figure:
    """One panel per outer key (e.g. algorithm), one box per inner key (e.g. controller).

    Every panel shares one y range (so boxes compare by eye across panels) and one y label,
    which should carry the quantity's unit, e.g. ``"fitness (m² s)"``. log: None (default)
    gives a log axis only when the positive data spans more than a factor ``LOG_RATIO``;
    True/False force it (True needs positive data).
    """
    ncols = max(1, len(groups))
    fig = Figure(figsize=(4.5 * ncols, 4.0), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, ncols, sharey=True, squeeze=False)[0]
    data = {panel: [np.asarray(boxes[n], dtype=float) for n in boxes]
            for panel, boxes in groups.items()}
    every = [d for ds in data.values() for d in ds if d.size]
    positive = bool(every) and all(np.all(d > 0) for d in every)
    if log is None:
        log = positive and _wide(np.concatenate(every))
    for k, (ax, (panel, boxes)) in enumerate(zip(axes, groups.items())):
        names = list(boxes)
        ax.boxplot(data[panel], showfliers=True)
        ax.set_xticks(range(1, len(names) + 1), names)
        ax.set_title(panel)
        ax.grid(True, axis="y", alpha=0.3)
        if k == 0:
            ax.set_ylabel(ylabel)
    if log and positive:
        axes[0].set_yscale("log")
    else:
        _plain_ticks(axes[0].yaxis)
    fig.suptitle(title, fontsize=10)
    return fig


def pareto_front(effort, ise) -> np.ndarray:
    """Indices of the non-dominated points (no other point has both lower effort and lower
    ISE), in order of increasing effort."""
    effort, ise = np.asarray(effort, float), np.asarray(ise, float)
    front, best = [], np.inf
    for j in np.argsort(effort, kind="stable"):
        if ise[j] < best:
            front.append(int(j))
            best = ise[j]
    return np.asarray(front, dtype=int)


def _mark_repeats(ax, x, y, color) -> None:
    """Write "×n" beside a marker drawn n > 1 times at the same place (identical winners)."""
    xy, counts = np.unique(np.c_[x, y].astype(np.float32), axis=0, return_counts=True)
    for (xi, yi), n in zip(xy, counts):
        if n > 1:
            ax.annotate(f"×{n}", (float(xi), float(yi)), fontsize=7, color=color,
                        xytext=(6, -9), textcoords="offset points")


def pareto_figure(points: Mapping[str, tuple], title: str, log: bool | None = None) -> Figure:
    """ISE against effort per controller: each controller's points and its Pareto front.

    points: {controller: (effort (n,), ise (n,), annotations (n,) or None)}. Each controller
    has its own colour; markers are hollow (coincident winners stay visible, and identical
    ones are counted "×n"); the marker shape tells the controllers apart or, when points carry
    annotations (e.g. "ρ=0.001"), the annotation. Each controller's front is a line through
    its non-dominated points; the legend sits outside the axes. Axes are linear with plain
    ticks unless (log None, the default) a quantity spans more than a factor ``LOG_RATIO``
    (e.g. effort over several ρ), which gets a log axis; log True/False forces both axes.
    """
    from matplotlib.lines import Line2D

    fig, (ax,) = _figure(1, width=8.0, height=5.0)
    kinds = []  # the distinct annotations, in order of appearance
    for _, _, notes in points.values():
        for note in notes if notes is not None else ():
            if str(note) not in kinds:
                kinds.append(str(note))
    handles, every_effort, every_ise = [], [], []
    for i, (name, (effort, ise, notes)) in enumerate(points.items()):
        effort, ise = np.asarray(effort, float), np.asarray(ise, float)
        every_effort.append(effort)
        every_ise.append(ise)
        color = f"C{i}"
        style = dict(s=36, facecolors="none", edgecolors=color, linewidths=1.2, zorder=3)
        if kinds and notes is not None:
            notes = np.asarray([str(n) for n in notes])
            for k, kind in enumerate(kinds):
                sel = notes == kind
                if sel.any():
                    ax.scatter(effort[sel], ise[sel], marker=MARKERS[k % len(MARKERS)], **style)
            marker = None
        else:
            marker = MARKERS[i % len(MARKERS)]
            ax.scatter(effort, ise, marker=marker, **style)
        _mark_repeats(ax, effort, ise, color)
        front = pareto_front(effort, ise)
        if front.size > 1:
            ax.plot(effort[front], ise[front], color=color, linewidth=1.0, alpha=0.8, zorder=2)
        handles.append(Line2D([], [], color=color, linewidth=1.0, marker=marker,
                              markerfacecolor="none", markeredgewidth=1.2,
                              label=f"{name}: {effort.size} winners"))
    handles += [Line2D([], [], linestyle="none", marker=MARKERS[k % len(MARKERS)],
                       markerfacecolor="none", markeredgecolor="0.3", markeredgewidth=1.2,
                       label=kind) for k, kind in enumerate(kinds)]
    for values, axis, set_scale in ((every_effort, ax.xaxis, ax.set_xscale),
                                    (every_ise, ax.yaxis, ax.set_yscale)):
        values = np.concatenate(values) if values else np.zeros(0)
        wide = _wide(values) if log is None else log and bool(values.size) and values.min() > 0
        if wide:
            set_scale("log")
            axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
            axis.set_minor_locator(LogLocator(subs=(2.0, 5.0)))
            axis.set_minor_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        else:
            _plain_ticks(axis)
    ax.set_xlabel("effort ∫(τR² + τL²) dt (N² m² s)")
    ax.set_ylabel("ISE_x + ISE_y (m² s)")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.margins(0.08)
    ax.legend(handles=handles, fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0),
              borderaxespad=0.0, title="line: Pareto front", title_fontsize=8)
    return fig


#: Axis labels of the metric objectives (docs/model.md#metrics).
METRIC_LABELS = {
    "ise": "ISE_x + ISE_y (m² s)",
    "ise_x": "ISE_x (m² s)",
    "ise_y": "ISE_y (m² s)",
    "iae_x": "IAE_x (m s)",
    "iae_y": "IAE_y (m s)",
    "fitness": "fitness",
    "peak_error": "peak error for t ≥ 15 s (m)",
    "effort": "effort ∫(τR² + τL²) dt (N² m² s)",
    "max_torque": "max |τ| (N m)",
    "final_error": "final error (m)",
}


def front_figure(fronts: Mapping[str, np.ndarray], names: Sequence[str], title: str,
                 hypervolumes: Mapping[str, float] | None = None) -> Figure:
    """Pareto fronts of a multi-objective run side by side (docs/model.md#nsga2).

    fronts: {label: objective metrics (n, M)} with M = len(names), 2 or 3 (e.g. one front per
    controller); hypervolumes: {label: value} written in the legend. Two objectives: one
    panel, each front its markers joined in order of the first objective; three: the
    three pairwise projections, markers alone. Axes follow the rule of
    :func:`pareto_figure` (a log axis only for a quantity spanning more than ``LOG_RATIO``).
    """
    names = list(names)
    m = len(names)
    if m not in (2, 3):
        raise ValueError(f"front_figure draws 2 or 3 objectives, got {m}")
    pairs = [(0, 1)] if m == 2 else [(0, 1), (0, 2), (1, 2)]
    fig, axes = _figure(len(pairs), width=7.5 if m == 2 else 4.8, height=5.0)
    data = {k: np.asarray(v, float).reshape(-1, m) for k, v in fronts.items()}
    every = np.concatenate(list(data.values())) if data else np.zeros((0, m))
    for ax, (i, j) in zip(axes, pairs):
        for c, (label, f) in enumerate(data.items()):
            f = f[np.argsort(f[:, i], kind="stable")]
            hv = (hypervolumes or {}).get(label)
            text = f"{label}: {len(f)} points" + ("" if hv is None else f", HV {hv:.4g}")
            # a projection of a 3-objective front is no curve: markers alone
            ax.plot(f[:, i], f[:, j], color=f"C{c}", linewidth=1.0 if m == 2 else 0.0,
                    alpha=0.8,
                    marker=MARKERS[c % len(MARKERS)], markerfacecolor="none",
                    markersize=5, label=text)
        for k, axis, set_scale in ((i, ax.xaxis, ax.set_xscale), (j, ax.yaxis, ax.set_yscale)):
            if _wide(every[:, k]):
                set_scale("log")
                axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
            else:
                _plain_ticks(axis)
        ax.set_xlabel(METRIC_LABELS.get(names[i], names[i]))
        ax.set_ylabel(METRIC_LABELS.get(names[j], names[j]))
        ax.grid(True, which="both", alpha=0.3)
        ax.margins(0.06)
    axes[0].legend(fontsize=8)
    fig.suptitle(title, fontsize=10)
    return fig
