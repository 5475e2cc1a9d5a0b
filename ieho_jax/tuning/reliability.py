"""How far a tuning result can be trusted: winners on the search box's bounds, and the
winner's fitness on noise the tuner never saw (docs/model.md#reading_a_result).

Two things make a tuned result look better or surer than it is:

* **A bound decides it.** A tuned value that ends on (within :data:`BOUND_RTOL` of the box
  width of) a bound of the search box was chosen by the box, not by the objective: with a
  wider box the optimiser would have gone further. :func:`bound_report` names such values,
  :func:`widen_hint` says how to widen the box (``--bounds NAME=LO,HI``), unless the bound
  is one the control law needs (a nonnegative gain's 0, ``Gain.domain``).
* **The best of many noisy evaluations is optimistic.** With measurement noise or an
  ensemble objective, each generation draws fresh noise and the best-so-far fitness is the
  minimum over many noisy evaluations: it is biased low. :func:`reevaluate` re-evaluates the
  winner's tuning fitness (the same objective at the same tuning dt) on ``num_keys`` fresh
  noise keys the tuner never saw and reports their mean with a Student-t 95 % interval.

Pure functions, plus the batched re-evaluation (one compiled call for all rows and keys).
Nothing here prints, reads or writes files.
"""

from __future__ import annotations

from collections.abc import Mapping

import jax
import numpy as np

from ieho_jax.optimizers.base import sanitize_fitness
from ieho_jax.sim.limits import guard_rollout
from ieho_jax.sim.task import NUM_REEVALUATIONS, Task
from ieho_jax.tuning import engine
from ieho_jax.util.box import BOUND_RTOL, on_bound_of

__all__ = ["BOUND_RTOL", "NUM_REEVALUATIONS", "REEVAL_SEED", "bound_report", "bound_warning",
           "guard_reevaluation", "is_noisy", "on_bound", "reevaluate", "reevaluation_keys",
           "widen_hint"]

#: Seed of the fresh noise keys of :func:`reevaluate`: ``split(fold_in(key(REEVAL_SEED), 0),
#: num_keys)``. Distinct from ``engine.EVAL_NOISE_SEED`` (2024, the fixed key of reported
#: metrics) and, folded in and split, from the keys a tuning seed derives
#: (``key(seed)`` split per generation), so the tuner never saw these realisations.
REEVAL_SEED = 907_513


# ----------------------------------------------------------------------------------------
# Values on the bounds of the search box


on_bound = on_bound_of  # the rule (ieho_jax.tuning.stats.on_bound_of)


def bound_report(values, task: Task) -> dict:
    """:func:`on_bound` of ``values`` (D,) in the task's search box, by tuned name."""
    # in search coordinates: 0.1 % of a log-scaled box is 0.1 % of its decades
    lower, upper = task.search_box
    coords = np.asarray(task.to_search(np.asarray(values, float)), float)
    return on_bound(coords, lower, upper, task.tuned)


def _domain(task: Task, name: str) -> str:
    """The values the law accepts for a tuned name: its gain's domain; kinematic constants
    must be > 0."""
    gain = next((g for g in task.controller.gains if g.name == name), None)
    return "positive" if gain is None else gain.domain


def _widened(lo: float, hi: float, side: str, domain: str) -> tuple[float, float] | None:
    """The box widened on ``side``: x 10 (or / 10) for a box of positive values spanning a
    decade or more (or starting at 0), else one more box width; None when the lower bound is
    the law's own (0 of a nonnegative gain)."""
    width = hi - lo
    decades = lo >= 0 and (lo == 0 or hi / lo >= 10)
    if side == "upper":
        return lo, (hi * 10 if decades and hi > 0 else hi + width)
    if domain == "nonnegative" and lo <= 0:
        return None
    if lo > 0 and (decades or (domain == "positive" and lo - width <= 0)):
        return lo / 10, hi
    new = lo - width
    if domain == "nonnegative":
        new = max(new, 0.0)
    return new, hi


def widen_hint(task: Task, on_bound: Mapping[str, str]) -> str:
    """How to widen the box of each pinned name: ``--bounds NAME=LO,HI`` (repeated for
    several names), or "NAME: bound required by the law" for a lower bound the law needs
    (0 of a nonnegative gain, which is never crossed). "" when nothing is pinned."""
    lower, upper = task.box
    parts = []
    for name, side in on_bound.items():
        i = task.tuned.index(name)
        box = _widened(float(lower[i]), float(upper[i]), side, _domain(task, name))
        if box is None:
            parts.append(f"{name}: bound required by the law")
        else:
            parts.append(f"--bounds {name}={box[0]:g},{box[1]:g}")
    return " ".join(parts) if all(p.startswith("--") for p in parts) else "; ".join(parts)


def bound_warning(task: Task, values, on_bound: Mapping[str, str]) -> str | None:
    """One line naming every pinned value, its bound and box, and how to widen it (None when
    none is pinned), e.g. "k2 is on its upper bound 1 of [0, 1]: the box decides it; widen
    it, e.g. --bounds k2=0,10"."""
    if not on_bound:
        return None
    lower, upper = task.box
    values = np.asarray(values, float)
    what, hints, fixed = [], [], []
    for name, side in on_bound.items():
        i = task.tuned.index(name)
        lo, hi = float(lower[i]), float(upper[i])
        bound = lo if side == "lower" else hi
        what.append(f"{name} is on its {side} bound {bound:g} of [{lo:g}, {hi:g}]")
        box = _widened(lo, hi, side, _domain(task, name))
        if box is None:
            fixed.append(name)
        else:
            hints.append(f"--bounds {name}={box[0]:g},{box[1]:g}")
    one = len(on_bound) == 1
    text = ", ".join(what) + f": the box decides {'it' if one else 'them'}"
    if hints:
        text += f"; widen {'it' if one else 'them'}, e.g. {' '.join(hints)}"
    if fixed:
        text += f" ({', '.join(fixed)}: bound required by the law, not widened)"
    return text


# ----------------------------------------------------------------------------------------
# The winner's fitness on fresh noise


is_noisy = engine.needs_noise  # whether the tuning fitness is random (biased low when so)


def reevaluation_keys(num_keys: int):
    """The ``num_keys`` fresh noise keys of :func:`reevaluate` (typed keys, (num_keys,))."""
    return jax.random.split(jax.random.fold_in(jax.random.key(REEVAL_SEED), 0), num_keys)


def guard_reevaluation(task: Task, rows: int) -> None:
    """Refuse, before a run compiles, a re-evaluation of ``rows`` winners that would not fit
    (the keys run one after another, each over all rows, padded to ``engine.EVAL_BATCH``)."""
    if not is_noisy(task):
        return
    params_dtype = task.params().dt.dtype
    guard_rollout("re-evaluation on fresh noise keys", task.num_steps(),
                  rows + (-rows) % engine.EVAL_BATCH, params_dtype, noisy=True,
                  realisations=task.objective.realisations)


def reevaluate(values, task: Task, num_keys: int | None = None, *,
               with_compile_time: bool = False):
    """The tuning fitness of each row of ``values`` (N, D) re-evaluated at the tuning dt on
    ``num_keys`` (default the task's ``reevaluations``) fresh noise keys
    (:func:`reevaluation_keys`), the same keys for every row.

    Returns one entry per row: ``{"mean", "ci95": [lo, hi]`` (Student-t 95 % interval of the
    mean), ``"std"`` (sample std), ``"n", "dt", "seed"}``, or None for every row of a
    noise-free task (its fitness is exact). A non-finite fitness counts as +inf, as in the
    tuner. ``with_compile_time``: return (entries, compile seconds).
    """
    from scipy import stats

    values = np.asarray(values, float)
    if values.ndim != 2 or values.shape[1] != task.num_dims:
        raise ValueError(f"reevaluate needs values of shape (N, {task.num_dims}), got "
                         f"{values.shape}")
    num_keys = task.reevaluations if num_keys is None else int(num_keys)
    if num_keys < 2:
        raise ValueError(f"reevaluate needs num_keys >= 2, got {num_keys}")
    if not is_noisy(task):
        out = [None] * values.shape[0]
        return (out, 0.0) if with_compile_time else out
    guard_reevaluation(task, values.shape[0])
    params = task.params()
    num_steps = task.num_steps()
    g = engine._padded(values, params.dt.dtype)
    keys = reevaluation_keys(num_keys)
    objective = engine.objective_fitness(task)

    def per_key(g, p, keys):  # the keys one after another: memory of one batch
        return jax.lax.map(lambda k: objective(k, g, p, num_steps), keys)

    fn, compile_s = engine.compiled(
        ("reevaluate", task.model, task.objective.name, task.objective.fitness, num_steps),
        per_key, g, params, keys)
    f = np.asarray(sanitize_fitness(fn(g, params, keys)), float)[:, : values.shape[0]]
    t = float(stats.t.ppf(0.975, num_keys - 1))
    out = []
    for column in f.T:
        if np.all(np.isfinite(column)):
            mean, std = float(np.mean(column)), float(np.std(column, ddof=1))
            half = float(t * std / np.sqrt(num_keys))
            ci = [mean - half, mean + half]
        else:  # a rollout beyond the penalty's reach: +inf, null in JSON
            mean = std = float("inf")
            ci = [mean, mean]
        out.append({"mean": mean, "ci95": ci, "std": std, "n": num_keys, "dt": task.dt,
                    "seed": REEVAL_SEED})
    return (out, compile_s) if with_compile_time else out
