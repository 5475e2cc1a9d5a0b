"""The controller study: several controllers tuned by every algorithm on one objective.

"Is STSM + IEHO worth it?" needs the baselines tuned the same way. A study runs one
:func:`~ieho_jax.tuning.compare.compare` per controller (same algorithms, seeds, objective,
scenario and budget; each controller with its own gains and bounds, plus optionally the same
kinematic constants: the *cascade*), then evaluates every winner the same way:

* on the fixed point and every evaluation scenario at the task's eval_dt, under the tuning
  conditions (the objective's noise and torque limit): ISE = ISE_x + ISE_y, IAE = IAE_x +
  IAE_y, peak distance error after 15 s, effort, ρ·effort (the evaluation's ρ), chattering
  (total variation of both wheel torques, N·m), the same per second of the run (N·m/s) and on
  a noise-free rerun of the same gains (noise off, everything else the same), peak torque;
* on the fixed held-out robust ensemble (:func:`~ieho_jax.sim.ensemble.heldout_key`) on the tuning
  scenario, under the realistic conditions (noise, 20 N·m limit, ρ = 1e-3) with random disturbance
  pulses AND model uncertainty (docs/model.md#model_uncertainty), keeping the task's
  sampled-data settings (control_dt, integrator, delay: a ``hardware`` task is evaluated on
  its sampled-data robot): every metric's mean over the realisations, and the per-realisation
  fitness, ISE and ρ·effort (for box plots and the paired tests).

:func:`summarize_study` gives median [IQR] over seeds per (algorithm, controller), paired
Wilcoxon signed-rank tests between every pair of controllers at the same algorithm over the
held-out realisations (:func:`~ieho_jax.tuning.stats.paired_test`: which controller is
better), two-sided Mann-Whitney U tests over the optimiser seeds (a reproducibility check:
whether the tuning finds the same answer every seed, not which controller is better) and the
count of runs whose winner is on a bound. Nothing here writes files (the CLI and
:mod:`ieho_jax.report.study` do).
"""

from __future__ import annotations

import itertools
from typing import Callable, Iterable, Mapping, NamedTuple, Sequence

import numpy as np

from ieho_jax.physics import kinematic as _kin
from ieho_jax.physics.controllers import get_controller
from ieho_jax.sim import ensemble as _ens
from ieho_jax.sim.api import evaluate_ensemble, simulate
from ieho_jax.sim.objectives import get_objective, setting_names
from ieho_jax.sim.task import Task
from ieho_jax.tuning import engine
from ieho_jax.tuning.compare import CompareSetup, prepare_compare, run_compare
from ieho_jax.tuning.compat import GAIN_NAMES  # records written before "tuned" existed
from ieho_jax.tuning.reliability import bound_report, reevaluate
from ieho_jax.tuning.stats import on_bound as stats_on_bound
from ieho_jax.tuning.stats import (
    paired_test,
    quartiles,
    ranksum,
    representative_seed,
)
from ieho_jax.util.errors import ParameterError
from ieho_jax.util.plugins import import_modules, with_imports

FORMAT = "ieho_jax.study/1"
#: The version of :func:`evaluate_winners` a record's ``study`` was computed by (its
#: ``study_version``; absent: 1). A study resuming records evaluated by an earlier version
#: evaluates them again (the tuning is kept).
STUDY_VERSION = 2
DEFAULT_CONTROLLERS = ("stsm", "smc", "pid")
HELDOUT = "heldout"  # the key of the held-out ensemble's metrics in a study evaluation
# Every metric a study reports, per evaluation (a scenario, or the held-out ensemble).
METRICS = ("ise", "iae", "peak_error", "effort", "chattering", "max_torque")
HELDOUT_METRICS = ("fitness",) + METRICS
# Added by STUDY_VERSION 2 (absent from records evaluated before: NaN in the summary).
NEW_METRICS = ("effort_term", "chattering_per_s", "chattering_noise_free_per_s")
#: Per-realisation lists of the held-out evaluation (fitness since version 1).
PER_REALISATION = ("fitness", "ise", "effort_term")
#: The quantities of the paired tests between controllers (held-out, per realisation).
PAIRED_QUANTITIES = tuple(f"heldout/{m}" for m in PER_REALISATION)
METRIC_LABELS = {
    "fitness": "fitness", "ise": "ISE (m² s)", "iae": "IAE (m s)",
    "peak_error": "peak error t≥15 s (m)", "effort": "effort (N² m² s)",
    "effort_term": "ρ·effort", "chattering": "chattering TV(τ) (N m)",
    "chattering_per_s": "TV(τ)/T (N m/s)",
    "chattering_noise_free_per_s": "noise-free TV(τ)/T (N m/s)",
    "max_torque": "peak torque (N m)", "reevaluated": "re-evaluated fitness",
}


def check_controllers(controllers) -> tuple:
    """One controller or a sequence of registered names / Controller values, none repeated."""
    if isinstance(controllers, str) or not isinstance(controllers, Iterable):
        controllers = (controllers,)
    out = tuple(get_controller(c).name for c in controllers)
    if not out:
        raise ParameterError("{controllers} must name at least one controller", "controllers")
    if len(set(out)) != len(out):
        raise ParameterError(f"{{controllers}} must not repeat, got {list(out)}", "controllers")
    return out


def check_extra_tuned(extra, controllers: Sequence[str]) -> tuple:
    """Kinematic constants tuned with every controller's gains (the cascade), none repeated."""
    if extra is None:
        return ()
    if isinstance(extra, str):
        extra = tuple(t for t in extra.replace(" ", ",").split(",") if t)
    extra = tuple(extra)
    gains = {g for c in controllers for g in get_controller(c).gain_names}
    for name in extra:
        if name in gains:
            raise ValueError(f"{name!r} is a controller gain: a study always tunes each "
                             f"controller's own gains; name only the kinematic constants to "
                             f"add ({', '.join(_kin.TUNABLE)})")
        if name not in _kin.TUNABLE:
            raise ValueError(f"unknown kinematic constant {name!r}; a study may add "
                             f"{', '.join(_kin.TUNABLE)} to the controllers' gains")
    if len(set(extra)) != len(extra):
        raise ParameterError(f"{{tuned}} repeats a name: {list(extra)}", "tuned")
    return extra


def study_bounds(bounds, controllers: Sequence[str], extra: Sequence[str] = ()) -> dict:
    """A study's ``bounds`` as {controller: {tuned name: (lower, upper)} or None}.

    Keys are ``"controller.name"`` (that controller only) or ``"name"`` (every listed
    controller whose tuned names, its gains plus ``extra``, include it); a qualified key
    wins over an unqualified one for its controller. Refused (ParameterError, nothing
    compiled): a qualifier that is not a listed controller, a name that no listed controller
    tunes (or, qualified, that this controller does not tune).
    """
    out: dict = {c: {} for c in controllers}
    if bounds is None:
        return {c: None for c in controllers}
    if not isinstance(bounds, Mapping):
        raise TypeError("a study's bounds must be a dict {name or controller.name: (lo, hi)}")
    tuned = {c: get_controller(c).gain_names + tuple(extra) for c in controllers}
    qualified = {}
    for key, pair in bounds.items():
        qualifier, dot, name = str(key).rpartition(".")
        if not dot:
            owners = [c for c in controllers if name in tuned[c]]
            if not owners:
                raise ParameterError(
                    f"{{bounds}} given for {name!r}, which no listed controller tunes ("
                    + "; ".join(f"{c}: {', '.join(tuned[c])}" for c in controllers) + ")",
                    "bounds")
            for c in owners:
                out[c][name] = pair
            continue
        if qualifier not in controllers:
            raise ParameterError(f"{{bounds}} given for {key!r}: {qualifier!r} is not a listed "
                                 f"controller ({', '.join(controllers)})", "bounds")
        if name not in tuned[qualifier]:
            raise ParameterError(f"{{bounds}} given for {key!r}: {qualifier} does not tune "
                                 f"{name!r} (it tunes {', '.join(tuned[qualifier])})", "bounds")
        qualified[(qualifier, name)] = pair
    for (c, name), pair in qualified.items():
        out[c][name] = pair
    return {c: b or None for c, b in out.items()}


class StudySetup(NamedTuple):
    """A validated study: one compare setup per controller, and the study's config."""

    compares: dict  # controller name -> CompareSetup
    controllers: tuple
    extra_tuned: tuple
    heldout: int  # realisations of the held-out robust ensemble
    config: dict  # JSON-serialisable


def prepare_study(controllers: Sequence = DEFAULT_CONTROLLERS, *args, tuned=None, bounds=None,
                  heldout: int | None = None, imports: Sequence[str] | None = None,
                  **compare_kwargs) -> StudySetup:
    """Check every input of a study (nothing compiles).

    Args:
      controllers: registered names or Controller values (default stsm, smc, pid).
      *args, **compare_kwargs: :func:`~ieho_jax.tuning.compare.prepare_compare`'s arguments
        (algorithms, scenarios, seeds, objective, population_size, ...), the same for every
        controller (``controller`` and ``tuned`` excepted).
      tuned: kinematic constants (k_x, k_y, l_x, l_y) tuned with each controller's gains.
      bounds: {name: (lower, upper)} search boxes: ``"stsm.k2"`` (a controller-qualified
        name) sets that controller's box; an unqualified name (a gain such as ``"k2"`` or an
        added constant such as ``"k_x"``) applies to every listed controller that tunes it;
        the qualified one wins where both are given (:func:`study_bounds`). Each
        controller's compare config records its own bounds.
      heldout: size of the held-out robust ensemble every winner is evaluated on, for any
        objective (default: the objective's own ``heldout`` setting if it has one, else
        ``ensemble.DEFAULT_HELDOUT``). For an objective with a ``heldout`` setting (robust)
        it is that setting too: a study has one held-out ensemble.
      imports: modules imported first (they register user values); recorded in the config.
    """
    imports = import_modules(imports)  # before any name is looked up in a registry
    for name in ("controller", "task"):
        if compare_kwargs.get(name) is not None:
            raise TypeError(f"a study sets the {name} itself (one compare per controller); "
                            f"pass controllers=")
    controllers = check_controllers(controllers)
    extra = check_extra_tuned(tuned, controllers)
    per_controller = study_bounds(bounds, controllers, extra)
    objective = compare_kwargs.get("objective")
    if objective is not None and "heldout" in setting_names(objective):
        if heldout is None:
            own = getattr(get_objective(objective), "ensemble", None)
            heldout = own.heldout if own is not None else None
        compare_kwargs["heldout"] = heldout
    heldout = _ens.check_ensemble(_ens.DEFAULT_HELDOUT if heldout is None else heldout,
                                  "heldout")
    if "heldout" in compare_kwargs:
        compare_kwargs["heldout"] = heldout
    compares = {}
    for name in controllers:
        gains = get_controller(name).gain_names
        compares[name] = prepare_compare(*args, controller=name, tuned=gains + extra,
                                         bounds=per_controller[name],
                                         imports=imports, **compare_kwargs)
        # the study's evaluation of the winners, in batches of EVAL_BATCH (evaluate_winners)
        engine.guard_reports(compares[name].task, engine.EVAL_BATCH, heldout=heldout,
                             record=True)
    config = {
        "format": FORMAT,
        "controllers": list(controllers),
        "extra_tuned": list(extra),
        "heldout": heldout,
        "compare": {c: s.config for c, s in compares.items()},
    }
    config = with_imports(config, imports)
    return StudySetup(compares, controllers, extra, heldout, config)


# ----------------------------------------------------------------------------------------
# Evaluating the winners


def total_variation(tau_r, tau_l) -> np.ndarray:
    """Chattering: Σ_n |τR[n+1] − τR[n]| + |τL[n+1] − τL[n]| per column, N·m."""
    tau_r, tau_l = np.asarray(tau_r, float), np.asarray(tau_l, float)
    return (np.abs(np.diff(tau_r, axis=0)).sum(axis=0)
            + np.abs(np.diff(tau_l, axis=0)).sum(axis=0))


def _scenario_metrics(metrics, tv, tv_free, i: int, rho: float, T: float) -> dict:
    m = {k: float(np.asarray(metrics[k])[i]) for k in
         ("ise_x", "ise_y", "iae_x", "iae_y", "peak_error", "effort", "max_torque")}
    return {"ise": m["ise_x"] + m["ise_y"], "iae": m["iae_x"] + m["iae_y"],
            "peak_error": m["peak_error"], "effort": m["effort"],
            "effort_term": rho * m["effort"],
            "chattering": float(tv[i]), "chattering_per_s": float(tv[i]) / T,
            "chattering_noise_free_per_s": float(tv_free[i]) / T,
            "max_torque": m["max_torque"],
            "diverged": bool(np.asarray(metrics["diverged"])[i])}


def noise_free(task: Task) -> Task:
    """The same task with the measurement noise off (everything else the same)."""
    return task.replace(noise=(0.0, 0.0))


def heldout_task(task: Task) -> Task:
    """The task of the held-out evaluation: the robust objective's realistic conditions on
    the task's scenario, keeping its sampled-data settings (control_dt, integrator, delay)
    and steps, which would otherwise follow the new objective back to their defaults (a
    ``hardware`` task is evaluated on its sampled-data robot)."""
    return task.replace(objective="robust", control_dt=task.control_dt,
                        integrator=task.integrator, delay=task.delay, dt=task.dt,
                        eval_dt=task.eval_dt)


def _tv(traj, penalty) -> np.ndarray:
    tv = total_variation(traj.tau_r, traj.tau_l)
    return np.where(np.asarray(traj.metrics.diverged), penalty, tv)


def evaluate_winners(values, setup: CompareSetup, heldout: int) -> list[dict]:
    """The study's evaluation of winners (P, D) tuned by ``setup``: one dict per row.

    ``{scenario: {ise, iae, peak_error, effort, effort_term, chattering, chattering_per_s,
    chattering_noise_free_per_s, max_torque, diverged}, ..., "heldout": {metric: mean over
    the realisations, ..., "fitness_per_realisation": [K], "ise_per_realisation": [K],
    "effort_term_per_realisation": [K], "diverged_fraction"}}``. ``effort_term`` is ρ·effort
    with the ρ of that evaluation's task; ``chattering_per_s`` the total variation divided
    by T; ``chattering_noise_free_per_s`` the same on a rerun of the same gains with the
    noise off (on the same scenario, or the same held-out realisations: pulses and model
    uncertainty kept); for a noise-free task it is ``chattering_per_s``.
    """
    values = np.atleast_2d(np.asarray(values, float))
    n, size = values.shape[0], engine.EVAL_BATCH
    # One batch layout for any number of rows: batches of EVAL_BATCH rows, the last padded
    # by repeating its last row. A record evaluated again alone when a study resumes gets
    # the same numbers, to the last bit, as in the batch that first evaluated it.
    if n > size:
        return [row for i in range(0, n, size)
                for row in evaluate_winners(values[i:i + size], setup, heldout)]
    values = np.concatenate([values, np.repeat(values[-1:], size - n, 0)])
    task: Task = setup.task
    out = [dict() for _ in range(n)]
    for sc in setup.eval_scenarios:
        t = task.replace(scenario=sc)
        traj = simulate(values, task=t, dt=t.eval_dt,
                        key=engine.eval_key() if t.noisy else None)
        tv = _tv(traj, task.penalty)
        if t.noisy:
            tv_free = _tv(simulate(values, task=noise_free(t), dt=t.eval_dt), task.penalty)
        else:
            tv_free = tv
        for i in range(n):
            out[i][sc] = _scenario_metrics(traj.metrics, tv, tv_free, i, t.rho, t.T)
    robust = heldout_task(task)
    per = evaluate_ensemble(values, task=robust, dt=task.eval_dt, num_realisations=heldout,
                            uncertainty=True)
    free = robust if not robust.noisy else noise_free(robust)
    tv_free = (per["chattering"] if free is robust else evaluate_ensemble(
        values, task=free, dt=task.eval_dt, num_realisations=heldout,
        uncertainty=True)["chattering"])
    for i in range(n):
        col = {k: np.asarray(v)[:, i] for k, v in per.items()}
        ise = col["ise_x"] + col["ise_y"]
        effort_term = robust.rho * col["effort"]
        row = {
            "fitness": float(np.mean(col["fitness"])),
            "ise": float(np.mean(ise)),
            "iae": float(np.mean(col["iae_x"] + col["iae_y"])),
        }
        for k in ("peak_error", "effort", "chattering", "max_torque"):
            row[k] = float(np.mean(col[k]))
        row["effort_term"] = float(np.mean(effort_term))
        row["chattering_per_s"] = row["chattering"] / robust.T
        row["chattering_noise_free_per_s"] = float(np.mean(
            np.asarray(tv_free)[:, i])) / robust.T
        row["fitness_per_realisation"] = col["fitness"].astype(float).tolist()
        row["ise_per_realisation"] = ise.astype(float).tolist()
        row["effort_term_per_realisation"] = effort_term.astype(float).tolist()
        row["diverged_fraction"] = float(np.mean(col["diverged"]))
        out[i][HELDOUT] = row
    return out


def is_evaluated(record: Mapping, heldout: int) -> bool:
    """Whether a record holds this version's study evaluation for ``heldout`` realisations."""
    return (record.get("study_heldout") == heldout
            and record.get("study_version", 1) == STUDY_VERSION)


def run_study(setup: StudySetup, *, done: Mapping[str, Iterable[Mapping]] | None = None,
              progress: bool | Callable | None = None,
              on_batch: Callable[[str, str, list], None] | None = None) -> dict:
    """Run (or resume) every controller's comparison and its study evaluation.

    done: {controller: finished records}; a record without a ``study`` evaluation (or with
    one for another held-out size, or by an earlier :data:`STUDY_VERSION`) is evaluated
    again, not re-tuned.
    on_batch(controller, algorithm, records) is called after each batch (to save it).
    Returns {controller: records}, each record with its ``study`` evaluation.
    """
    done = dict(done or {})
    out = {}
    for controller, cmp in setup.compares.items():
        finished = [dict(r) for r in done.get(controller, ())]

        def evaluated(algorithm, records, controller=controller, cmp=cmp):
            for r in records:  # records written without it (by an earlier version)
                if not isinstance(r.get("on_bound"), Mapping):
                    r["on_bound"] = bound_report(r["best_gains"], cmp.task)
            stale = [r for r in records if "reevaluation" not in r]
            if stale:  # tuned by an earlier version: the winners on fresh noise keys now
                again = reevaluate([r["best_gains"] for r in stale], cmp.task)
                for r, row in zip(stale, again):
                    r["reevaluation"] = row
            need = [r for r in records if not is_evaluated(r, setup.heldout)]
            if need:
                rows = evaluate_winners([r["best_gains"] for r in need], cmp, setup.heldout)
                for r, row in zip(need, rows):
                    r["study"] = row
                    r["study_heldout"] = setup.heldout
                    r["study_version"] = STUDY_VERSION
                    r["controller"] = controller
            if on_batch is not None and (need or stale):
                on_batch(controller, algorithm, records)
            return records

        # finished records first (they may lack the study evaluation), then the missing runs
        by_alg: dict = {}
        for r in finished:
            by_alg.setdefault(r["algorithm"], []).append(r)
        for algorithm, records in by_alg.items():
            evaluated(algorithm, records)
        records = run_compare(cmp, done=finished, progress=progress,
                              on_batch=lambda a, rs: evaluated(a, rs))
        out[controller] = records
    return out


# ----------------------------------------------------------------------------------------
# Statistics


def _quartiles(values) -> dict:
    return {**quartiles(values), "n": len(values)}


def study_value(record: Mapping, evaluation: str, metric: str) -> float:
    """One number of a record: its tuning fitness, its re-evaluated tuning fitness
    (``record["reevaluation"]["mean"]``), or a study metric of one evaluation. NaN for an
    unavailable one: stored as null (e.g. the peak error after 15 s when T < 15 s), or absent
    (a record evaluated by an earlier version, or with no re-evaluation)."""
    if evaluation == "tuning":
        if metric == "reevaluated":
            again = record.get("reevaluation")
            value = again.get("mean") if isinstance(again, Mapping) else None
        else:
            value = record["best_fitness"]
    else:
        value = record["study"][evaluation].get(metric)
    return float("nan") if value is None else float(value)


def quantities(eval_scenarios: Sequence[str]) -> list[tuple[str, str]]:
    """(evaluation, metric) pairs of the study, in table order."""
    out = [("tuning", "fitness"), ("tuning", "reevaluated")]
    out += [(sc, m) for sc in eval_scenarios for m in METRICS + NEW_METRICS]
    out += [(HELDOUT, m) for m in HELDOUT_METRICS + NEW_METRICS]
    return out


def _record_on_bound(record: Mapping, bounds) -> dict | None:
    """:func:`ieho_jax.tuning.stats.on_bound` of a record, its box given as (lower, upper)
    in tuned order (None: nothing to tell from for a record without ``on_bound``)."""
    box = record.get("bounds") or bounds
    names = record.get("tuned") or GAIN_NAMES
    return stats_on_bound(record, None if box is None else dict(zip(names, zip(*box))))


def _heldout_lists(rs: Sequence[Mapping], metric: str):
    """(K,) mean over the records (seeds) of their per-realisation lists; None if one lacks
    it (a record evaluated by an earlier version) or their lengths differ."""
    key = f"{metric}_per_realisation"
    lists = [r["study"][HELDOUT].get(key) for r in rs]
    if any(v is None for v in lists) or len({len(v) for v in lists}) != 1:
        return None
    return np.mean(np.asarray(lists, float), axis=0)


def summarize_study(results: Mapping[str, Sequence[Mapping]], algorithms: Sequence[str],
                    eval_scenarios: Sequence[str],
                    bounds: Mapping[str, tuple] | None = None) -> dict:
    """Median [IQR] over seeds, paired tests over the held-out realisations, rank-sum tests
    over seeds and on-bound counts.

    bounds: {controller: (lower (D,), upper (D,))}, for records written without
    ``on_bound`` (and without ``bounds``); their runs are left out of the counts otherwise.

    Returns ``{"cells": {algorithm: {controller: {"evaluation/metric": quartiles}}},
    "representative": {algorithm: {controller: seed}}, "gains": {algorithm: {controller:
    {name: quartiles}}}, "paired": [{algorithm, quantity, a, b, n, mean_difference, ci95,
    wins_a, wins_b, W, p_value, method}, ...], "on_bound_counts": {algorithm: {controller:
    {name: {"lower": n, "upper": n}}}}, "ranksum": [{algorithm, quantity, a, b, median_a,
    median_b, n_a, n_b, U, p_value}, ...], "quantities": [...]}``.

    "paired" answers which controller is better: for each algorithm, pair of controllers
    and quantity of :data:`PAIRED_QUANTITIES`, a controller's value on held-out realisation
    k is the mean over its seeds' winners of their value on k; the Wilcoxon signed-rank test
    (:func:`~ieho_jax.tuning.stats.paired_test`) compares a and b over the realisations,
    with the mean of a - b, its 95 % t interval and the win counts (lower wins).
    "ranksum" (Mann-Whitney U over the optimiser seeds, U of a) is a reproducibility check:
    whether the tuning lands on the same answer seed after seed, not which controller is
    better.
    """
    qs = quantities(eval_scenarios)
    cells: dict = {}
    reps: dict = {}
    gains: dict = {}
    counts: dict = {}
    tests = []
    paired = []
    controllers = list(results)
    for algorithm in algorithms:
        cells[algorithm], reps[algorithm], gains[algorithm] = {}, {}, {}
        counts[algorithm] = {}
        values, per_real = {}, {}
        for c in controllers:
            rs = [r for r in results[c] if r["algorithm"] == algorithm]
            if not rs:
                continue
            reps[algorithm][c] = representative_seed(rs)
            tuned = rs[0].get("tuned") or []
            g = np.asarray([r["best_gains"] for r in rs], float)
            gains[algorithm][c] = {n: _quartiles(g[:, i]) for i, n in enumerate(tuned)}
            values[c] = {q: [study_value(r, *q) for r in rs] for q in qs}
            cells[algorithm][c] = {f"{e}/{m}": _quartiles(v) for (e, m), v in values[c].items()}
            per_real[c] = {m: _heldout_lists(rs, m) for m in PER_REALISATION}
            box = (bounds or {}).get(c)
            cnt = {n: {"lower": 0, "upper": 0} for n in tuned}
            for r in rs:
                for name, side in (_record_on_bound(r, box) or {}).items():
                    cnt.setdefault(name, {"lower": 0, "upper": 0})[side] += 1
            counts[algorithm][c] = cnt
        for a, b in itertools.combinations([c for c in controllers if c in values], 2):
            for m in PER_REALISATION:
                va, vb = per_real[a][m], per_real[b][m]
                if va is None or vb is None or va.shape != vb.shape:
                    continue
                paired.append({"algorithm": algorithm, "quantity": f"{HELDOUT}/{m}", "a": a,
                               "b": b, **paired_test(va, vb)})
            for q in qs:
                va, vb = values[a][q], values[b][q]
                u, p = ranksum(va, vb)
                tests.append({"algorithm": algorithm, "quantity": f"{q[0]}/{q[1]}", "a": a,
                              "b": b, "median_a": float(np.median(va)),
                              "median_b": float(np.median(vb)), "n_a": len(va),
                              "n_b": len(vb), "U": u, "p_value": p})
    return {"cells": cells, "representative": reps, "gains": gains, "paired": paired,
            "on_bound_counts": counts, "ranksum": tests,
            "quantities": [f"{e}/{m}" for e, m in qs]}
