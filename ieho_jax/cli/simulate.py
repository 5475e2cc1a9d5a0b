"""``ieho-jax simulate``: one closed-loop simulation, its metrics printed."""

from __future__ import annotations

import argparse

from ieho_jax.cli.common import (
    CLIError,
    add_task_flags,
    number,
    simulate_flag_names,
    task_kwargs,
)
from ieho_jax.util.paper import TABLE4

PAPER_IEHO_GAINS = TABLE4["ieho"]  # Table 4: (k1, lam, k2)


def add(sub) -> None:
    from ieho_jax.sim.task import EVAL_DT

    gains = " ".join(f"{v:g}" for v in PAPER_IEHO_GAINS)
    p = sub.add_parser(
        "simulate",
        help="run one closed-loop simulation and print its metrics",
        description="Simulate the robot under the chosen controller (default: STSM) with the "
        "given values of the tuned parameters and print the metrics of docs/model.md#metrics (ISE, "
        "IAE, fitness = ISE_x + ISE_y, peak error after 15 s, control effort, max torque, final "
        "error, divergence flag).",
    )
    p.add_argument(
        "--gains", nargs="+", type=number, metavar="VALUE", default=None,
        help="one value per tuned parameter, in --tune order (default: for stsm's k1 lam k2 the "
        f"paper's IEHO gains {gains}; otherwise the values the task uses when not tuned)",
    )
    add_task_flags(p, include=simulate_flag_names(), defaults={"dt": EVAL_DT})
    p.add_argument("--json", action="store_true", help="print one JSON object of the metrics")
    p.set_defaults(func=run)


def default_values(task) -> tuple:
    """The values simulated without --gains: the paper's for the default STSM task, otherwise
    each tuned name's untuned value (the controller's gain default, the kinematic constant)."""
    if task.controller.name == "stsm" and task.tuned == task.controller.gain_names:
        return tuple(PAPER_IEHO_GAINS)
    gains = dict(zip(task.controller.gain_names, task.gains))
    kinematic = task.kinematic._asdict()
    return tuple(float(gains[n]) if n in gains else float(kinematic[n]) for n in task.tuned)


def run(args: argparse.Namespace) -> int:
    from ieho_jax.sim.api import evaluate
    from ieho_jax.sim.task import make_task
    from ieho_jax.util.files import json_text

    task = make_task(**task_kwargs(args))
    values = default_values(task) if args.gains is None else tuple(args.gains)
    if len(values) != task.num_dims:
        raise CLIError(f"--gains needs {task.num_dims} value(s), one per tuned parameter "
                       f"({' '.join(task.tuned)}), got {len(values)}")
    metrics = evaluate(values, task=task).to_dict()
    if args.json:
        print(json_text(metrics, indent=None))
        return 0
    from ieho_jax.report.terminal import console, gains_table, metrics_table

    con = console()
    con.print(f"Simulated {task.scenario.name} under the {task.controller.name} controller: "
              f"dt = {task.dt:g} s, T = {task.T:g} s"
              f"{', disturbance off' if args.disturbance is False else ''}"
              f"{'' if task.tau_max is None else f', torque limit {task.tau_max:g} N m'}")
    con.print()
    con.print(gains_table(task.tuned, values, task.controller.name, title="values simulated"))
    con.print()
    con.print(metrics_table(metrics, title="metrics", horizon=task.T))
    return 0
