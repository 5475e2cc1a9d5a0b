"""Hard constraints on a rollout's metrics, and metric objectives (docs/model.md#constraints).

A constraint is a metric bound, ``{metric name: bound}`` (e.g. ``{"max_torque": 20.0,
"peak_error": 0.05}``): the rollout is feasible when ``metric <= bound`` for every one. The
metric names are :data:`~ieho_jax.sim.rollout.METRIC_NAMES` and ``ise`` = ISE_x + ISE_y
(:data:`OBJECTIVE_METRICS`). The total violation of a candidate is the sum of the relative
excesses::

    cv = sum_k max(0, metric_k / bound_k - 1)        (bounds > 0; NaN metric: cv = +inf)

Single-objective optimisers see the constraints through *Deb's feasibility rule* (Deb 2000),
realised as one fitness value so every optimiser (and the best-so-far) applies it unchanged::

    constrained fitness = fitness                  if cv == 0
                        = penalty + cv             otherwise

where ``penalty`` is the task's divergence penalty (1e6), which every fitness of a rollout
that did not diverge is below (a diverged rollout's fitness equals it, and every one of its
metrics is the penalty: with a bound below it, a diverged rollout is infeasible). So a feasible
candidate beats every infeasible one, two feasible ones compare by fitness and two infeasible
ones by total violation — the rule, with no weight to choose. NSGA-II applies the same rule
as constraint-domination (:mod:`ieho_jax.optimizers.nsga2`).

Constraints need a fitness computed from one rollout's metrics: the single-rollout objectives
(``paper``, ``realistic``, ``hardware``), whose fitness is the ``fitness`` metric.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import jax.numpy as jnp

from ieho_jax.sim.kernel import rollout_metrics
from ieho_jax.sim.rollout import METRIC_NAMES, PEAK_FROM_S
from ieho_jax.util.errors import ParameterError, ParameterTypeError

#: The names a metric objective or a constraint may use: ``ise`` (ISE_x + ISE_y) and every
#: metric of a rollout.
OBJECTIVE_METRICS = ("ise",) + METRIC_NAMES

#: The rule single-objective optimisers apply to constraints (docs/model.md#constraints).
CONSTRAINT_RULE = "feasibility"


def _check_name(name, what: str, T: float | None) -> str:
    if not isinstance(name, str):
        raise ParameterTypeError(f"{{{what}}} names metrics (strings), got {name!r}", what)
    key = name.strip().lower()
    if key not in OBJECTIVE_METRICS:
        raise ParameterError(f"unknown metric {name!r} in {{{what}}}; the metrics are "
                             f"{', '.join(OBJECTIVE_METRICS)}", what)
    if key == "peak_error" and T is not None and T < PEAK_FROM_S:
        raise ParameterError(f"{{{what}}} uses peak_error, which is taken from t >= "
                             f"{PEAK_FROM_S:g} s: it needs T >= {PEAK_FROM_S:g} s, got T = "
                             f"{T:g} s", what, "T")
    return key


def check_objective_names(names, T: float | None = None, *, lowest: int = 2,
                          highest: int = 3) -> tuple[str, ...]:
    """Metric objectives (a sequence, or one comma-separated string) as a tuple of distinct
    names of :data:`OBJECTIVE_METRICS`, ``lowest`` to ``highest`` of them."""
    if isinstance(names, str):
        names = [n for n in names.split(",") if n.strip()]
    try:
        names = list(names)
    except TypeError:
        raise ParameterTypeError(f"{{objectives}} must be a sequence of metric names, got "
                                 f"{names!r}", "objectives") from None
    out = tuple(_check_name(n, "objectives", T) for n in names)
    if len(set(out)) != len(out):
        raise ParameterError(f"{{objectives}} names a metric twice: {list(out)}", "objectives")
    if not lowest <= len(out) <= highest:
        raise ParameterError(f"{{objectives}} takes {lowest} to {highest} metric names, got "
                             f"{len(out)}", "objectives")
    return out


def check_constraints(constraints, T: float | None = None) -> tuple[tuple[str, float], ...]:
    """``{metric: bound}`` (None or {}: none) as sorted ``((name, bound), ...)``, each bound a
    finite number > 0; unknown names and peak_error with T < 15 s are ParameterErrors."""
    if constraints is None:
        return ()
    if not isinstance(constraints, Mapping):
        raise ParameterTypeError(f"{{constraints}} must be a dict {{metric: bound}}, got "
                                 f"{type(constraints).__name__} {constraints!r:.60}",
                                 "constraints")
    out = {}
    for name, bound in constraints.items():
        key = _check_name(name, "constraints", T)
        if isinstance(bound, bool) or not isinstance(bound, (int, float)) and not hasattr(
                bound, "__float__"):
            raise ParameterTypeError(f"{{constraints}}: the bound of {key} must be a number, "
                                     f"got {bound!r}", "constraints")
        value = float(bound)
        if not (math.isfinite(value) and value > 0):
            raise ParameterError(f"{{constraints}}: the bound of {key} must be finite and > 0 "
                                 f"(metrics are >= 0), got {bound!r}", "constraints")
        if key in out:
            raise ParameterError(f"{{constraints}} bounds {key} twice", "constraints")
        out[key] = value
    return tuple(sorted(out.items()))


def metric_column(metrics, name: str):
    """One metric of a rollout's metrics (``ise`` = ise_x + ise_y), shaped like its fields."""
    if name == "ise":
        return metrics["ise_x"] + metrics["ise_y"]
    return metrics[name]


def violation(metrics, constraints) -> jnp.ndarray:
    """Total relative violation (the module docstring) of checked ``constraints``; (P,)."""
    cv = jnp.zeros_like(metrics["fitness"])
    for name, bound in constraints:
        excess = jnp.maximum(metric_column(metrics, name) / bound - 1.0, 0.0)
        cv = cv + jnp.where(jnp.isnan(excess), jnp.inf, excess)
    return cv


def feasibility_fitness(fitness, cv, penalty):
    """Deb's feasibility rule as one fitness (module docstring): ``fitness`` where feasible,
    ``penalty + cv`` elsewhere."""
    return jnp.where(cv > 0, penalty + cv, fitness)


def constrained_fitness(model, constraints, *, noisy: bool = True,
                        backend: str = "xla"):
    """``(key, values (P, D), params, num_steps) -> (P,)``: one rollout per candidate, its
    ``fitness`` metric under the feasibility rule of checked ``constraints``."""

    def fitness(key, values, params, num_steps):
        m = rollout_metrics(values, params, model, num_steps, key, noisy=noisy, backend=backend)
        return feasibility_fitness(m["fitness"], violation(m, constraints), params.penalty)

    return fitness


def metric_objectives(model, names, constraints=(), *, noisy: bool = True,
                      backend: str = "xla"):
    """``(key, values (P, D), params, num_steps) -> (objectives (P, M), violation (P,))``:
    one rollout per candidate, the named metrics (checked names) and the total violation of
    checked ``constraints``."""

    def objectives(key, values, params, num_steps):
        m = rollout_metrics(values, params, model, num_steps, key, noisy=noisy, backend=backend)
        cols = jnp.stack([metric_column(m, n) for n in names], axis=1)
        return cols, violation(m, constraints)

    return objectives


def violation_of(metrics: Mapping, constraints) -> float:
    """The total violation of one evaluated metrics dict (floats; None: unavailable, +inf)."""
    total = 0.0
    for name, bound in constraints:
        value = (metrics["ise_x"] + metrics["ise_y"]) if name == "ise" else metrics.get(name)
        if value is None or not math.isfinite(value):
            return math.inf
        total += max(value / bound - 1.0, 0.0)
    return total


__all__ = ["CONSTRAINT_RULE", "OBJECTIVE_METRICS", "check_constraints", "check_objective_names",
           "constrained_fitness", "feasibility_fitness", "metric_column", "metric_objectives",
           "violation", "violation_of"]
