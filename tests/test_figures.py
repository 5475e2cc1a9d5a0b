"""Figures that do not mislead (issue 24): torque panels scaled by their steady part with the
start transient named, box plots on one shared y range with a unit, ISE-effort on linear axes
with legible ticks. Built on synthetic data (Agg canvas, no simulation)."""

from types import SimpleNamespace

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402

from ieho_jax.report import figures  # noqa: E402
from ieho_jax.report.study import heldout_fitness_label  # noqa: E402


def _trajectory(spike: float = 80.0, t_end: float = 6.0, dt: float = 0.01):
    """Two controllers: small steady torques (|tau| <= 1.6 N m) and, for the first, a start
    spike of ``spike`` N m at t = 0.01 s."""
    t = np.arange(0.0, t_end + dt / 2, dt)
    steady = np.stack([np.sin(t), 1.5 * np.cos(2 * t)], axis=1)
    tau_r, tau_l = steady.copy(), -steady.copy()
    tau_r[1, 0] = spike
    tau_l[1, 0] = -spike
    x = np.stack([np.cos(0.1 * t), np.cos(0.1 * t) + 0.01], axis=1)
    y = np.stack([np.sin(0.1 * t), np.sin(0.1 * t)], axis=1)
    return SimpleNamespace(t=t, x=x, y=y, x_d=np.cos(0.1 * t), y_d=np.sin(0.1 * t),
                           distance_error=np.abs(x - np.cos(0.1 * t)[:, None]) + 1e-3,
                           tau_r=tau_r, tau_l=tau_l)


def _torque_axes(fig):
    return [ax for ax in fig.axes if ax.get_ylabel().startswith("τ")]


def test_torque_panels_are_scaled_by_the_steady_part_and_name_the_clipped_spike():
    traj = _trajectory(spike=80.0)
    fig = figures.controllers_figure(traj, ["stsm", "pid"], "scenario1")
    axes = _torque_axes(fig)
    assert len(axes) == 2
    for ax, tau in zip(axes, (traj.tau_r, traj.tau_l)):
        steady = tau[traj.t >= figures.TORQUE_TRANSIENT_S]
        lo, hi = ax.get_ylim()
        assert lo <= steady.min() and hi >= steady.max()  # every steady sample is visible
        assert hi - lo < 2 * (steady.max() - steady.min())  # and fills the panel
        assert not lo <= tau[1, 0] <= hi  # the spike is clipped ...
        note = ax.get_title(loc="right")  # ... and named, with its peak, controller and time
        assert "start transient clipped" in note
        assert f"{tau[1, 0]:.3g} N m" in note and "(stsm)" in note and "t = 0.01 s" in note
    fig.savefig(__import__("io").BytesIO(), format="png")  # renders


def test_torque_panels_without_a_transient_show_everything_and_no_note():
    traj = _trajectory(spike=0.5)
    fig = figures.controllers_figure(traj, ["stsm", "pid"], "scenario1")
    for ax, tau in zip(_torque_axes(fig), (traj.tau_r, traj.tau_l)):
        lo, hi = ax.get_ylim()
        assert lo <= tau.min() and hi >= tau.max()
        assert ax.get_title(loc="right") == ""


def test_steady_limits_of_a_run_shorter_than_the_transient_use_its_second_half():
    t = np.linspace(0.0, 1.0, 101)
    tau = np.where(t < 0.05, 50.0, np.sin(10 * t))
    (lo, hi), clipped = figures.steady_torque_limits(t, tau)
    assert hi < 2 and lo > -2
    assert clipped == (50.0, 0.0, 0)


def test_boxplot_panels_share_one_y_range_and_label_a_unit():
    groups = {"IEHO": {"stsm": [0.51, 0.52, 0.53], "pid": [0.50, 0.505, 0.51]},
              "PSO": {"stsm": [0.60, 0.62, 0.64], "pid": [0.49, 0.50, 0.51]}}
    label = heldout_fitness_label(1e-3)
    assert label.endswith("(m² s)") and "0.001·effort" in label
    fig = figures.boxplot_figure(groups, "held-out", label)
    a, b = fig.axes
    assert a.get_ylim() == b.get_ylim()
    lo, hi = a.get_ylim()
    assert lo <= 0.49 and hi >= 0.64  # both panels' data inside the one range
    assert a.get_ylabel() == label and a.get_yscale() == "linear"
    # A narrow range is linear and labelled in plain numbers (no offset, no ×10ⁿ)
    fig.canvas.draw()
    ticks = [t.get_text() for t in a.get_yticklabels() if t.get_text()]
    assert ticks and all("×" not in t and "e" not in t for t in ticks), ticks
    assert a.yaxis.get_offset_text().get_text() == ""


def test_ise_effort_axes_are_linear_with_plain_ticks_and_hollow_distinct_markers():
    rng = np.random.default_rng(0)
    points = {c: (300 + rng.uniform(0, 5, 6), 0.514 * (1 + rng.uniform(0, 0.015, 6)), None)
              for c in ("stsm", "smc", "pid")}
    fig = figures.pareto_figure(points, "ISE against effort")
    (ax,) = fig.axes
    assert ax.get_xscale() == "linear" and ax.get_yscale() == "linear"
    assert "(N² m² s)" in ax.get_xlabel() and "(m² s)" in ax.get_ylabel()
    fig.canvas.draw()
    for axis in (ax.xaxis, ax.yaxis):
        assert axis.get_offset_text().get_text() == ""
        ticks = [t.get_text() for t in axis.get_ticklabels() if t.get_text()]
        assert len(ticks) >= 3 and all("×" not in t and "^" not in t for t in ticks), ticks
    scatters = ax.collections
    assert len(scatters) == 3
    paths = {tuple(map(tuple, np.round(s.get_paths()[0].vertices, 3))) for s in scatters}
    assert len(paths) == 3  # a different marker shape per controller
    for s in scatters:
        assert s.get_facecolors().size == 0 or np.all(s.get_facecolors()[:, 3] == 0)  # hollow
    legend = ax.get_legend()
    renderer = fig.canvas.get_renderer()
    # The legend is outside the axes: it cannot hide a point
    assert legend.get_window_extent(renderer).x0 >= ax.get_window_extent(renderer).x1


def test_ise_effort_over_decades_of_effort_gets_a_log_axis():
    points = {"stsm": (np.array([10.0, 100.0, 1000.0]), np.array([0.6, 0.55, 0.52]), None)}
    (ax,) = figures.pareto_figure(points, "sweep over rho").axes
    assert ax.get_xscale() == "log" and ax.get_yscale() == "linear"


def test_pareto_front_keeps_only_non_dominated_points():
    effort = np.array([1.0, 2.0, 3.0, 4.0, 2.5])
    ise = np.array([5.0, 4.0, 4.5, 1.0, 3.0])
    assert figures.pareto_front(effort, ise).tolist() == [0, 1, 4, 3]


def test_ise_effort_with_annotations_shapes_by_annotation_and_counts_identical_winners():
    points = {"stsm": ([1.0, 1.0, 2.0], [0.52, 0.52, 0.51], ["ρ=0.01", "ρ=0.01", "ρ=0.001"]),
              "pid": ([1.5, 2.5], [0.515, 0.505], ["ρ=0.01", "ρ=0.001"])}
    (ax,) = figures.pareto_figure(points, "over rho").axes
    shape = {}
    for s in ax.collections:  # one scatter per (controller, annotation)
        key = tuple(map(tuple, np.round(s.get_paths()[0].vertices, 3)))
        xs = tuple(np.round(s.get_offsets()[:, 0], 3))
        shape[xs] = key
    assert shape[(1.0, 1.0)] == shape[(1.5,)] != shape[(2.0,)] == shape[(2.5,)]
    texts = [t.get_text() for t in ax.texts]
    assert texts.count("×2") == 1  # the two identical stsm winners at effort 1
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels == ["stsm: 3 winners", "pid: 2 winners", "ρ=0.01", "ρ=0.001"]
