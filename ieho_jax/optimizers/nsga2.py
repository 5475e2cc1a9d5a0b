"""NSGA-II (Deb, Pratap, Agarwal & Meyarivan 2002; docs/model.md#nsga2), batched under ``jit``.

One generation of ``P`` candidates, ``M`` objectives (all minimised) and a total constraint
violation per candidate (``cv >= 0``; 0 is feasible)::

    parents (P)  --binary tournament by (rank, crowding)-->  P mates
    mates        --SBX (eta_c = 15, p_c = 0.9, p_var = 0.5)-->  P children
    children     --polynomial mutation (eta_m = 20, p = 0.9, p_var = min(0.5, 1/D))-->  P offspring
    parents + offspring (2P)  --non-dominated sort + crowding distance-->  the best P survive

The operators' rates are pymoo's defaults (pymoo 0.6 ``NSGA2``: ``SBX(eta=15, prob=0.9)``
with ``prob_var=0.5`` and a 0.5 exchange probability, ``PM(eta=20)`` with ``prob=0.9`` per
candidate and ``prob_var=min(0.5, 1/D)``), which are Deb's (eta_c = 15 ... 20, eta_m = 20,
p_c = 0.9, p_m = 1/D).

*Constraint-domination* (Deb 2002, section VI): ``i`` dominates ``j`` when ``i`` is feasible and
``j`` is not; or both are infeasible and ``cv_i < cv_j``; or both are feasible and ``i``
Pareto-dominates ``j`` (no objective worse, one better). NaN or +-inf objectives and a NaN
violation make a candidate infeasible with ``cv = +inf`` (worse than every finite violation),
its objectives read as +inf, so such a point never ranks before a finite one.

*Ranks* peel the fronts: rank 0 is every candidate no other dominates, rank k those dominated
only by candidates of rank < k; one ``(N, N)`` dominance matrix and a ``lax.while_loop`` of at
most N peels (each costs O(N^2)). Equal points never dominate each other: duplicates share a
rank.

*Crowding distance* (Deb 2002, section III-B), per front, summed over objectives: sort the
front by objective m (ties by index, stable), the first and last get +inf, every other gets
``(f_m[next] - f_m[prev]) / (max_m - min_m)`` over its front (0 where the front's range is 0 or
the difference is not a number, e.g. inf - inf); fronts of one or two points are all +inf.
A point that repeats the objectives of a lower-index point of its front gets 0 and is left out
of the others' distances (pymoo's rule), so copies are the first to go when a front is cut.
Survival and the tournament order by (rank ascending, crowding descending, index ascending).

Budget: generation 0 evaluates the initial uniform population, every later one evaluates P
offspring: ``G`` generations cost ``P * G`` evaluations (the convention of
:mod:`ieho_jax.optimizers.base`). Registered as ``"nsga2"``, the Strategy handles a single
objective (``tell`` gets fitness (P,): M = 1, no constraints), where NSGA-II is an elitist
(P + P) GA; :func:`minimize_multi` runs it on a ``(P, D) -> (P, M)`` fitness with
constraints. Unlike pymoo, duplicates are not removed from the offspring.
"""

from __future__ import annotations

import functools
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ieho_jax.util.checks import check_int, float_dtype
from ieho_jax.util.errors import ParameterError, ParameterTypeError

from .base import (
    Range,
    Strategy,
    check_bounds,
    check_sizes,
    clip,
    first_population,
    replace_params,
    scalar,
    uniform_population,
)

#: pymoo 0.6's NSGA2 population size and the generations of the benchmarks (Deb 2002 ran 250).
DEFAULT_POPULATION_SIZE = 100
DEFAULT_NUM_GENERATIONS = 250

NSGA2_RANGES = {
    "crossover_prob": Range(0.0, 1.0, why="the probability that a pair of mates is crossed"),
    "crossover_eta": Range(0.0, float("inf"), lo_open=True,
                           why="SBX's distribution index, > 0"),
    "crossover_var_prob": Range(0.0, 1.0, why="the per-variable SBX probability"),
    "mutation_prob": Range(0.0, 1.0, why="the probability that a child is mutated"),
    "mutation_eta": Range(0.0, float("inf"), lo_open=True,
                          why="polynomial mutation's distribution index, > 0"),
    "mutation_var_prob": Range(0.0, 1.0, why="the per-variable mutation probability"),
}


class NSGA2Params(NamedTuple):
    """NSGA-II's numeric hyper-parameters (pymoo's defaults); ranges :data:`NSGA2_RANGES`."""

    crossover_prob: jax.Array  # () per pair of mates (0.9)
    crossover_eta: jax.Array  # () SBX distribution index eta_c (15)
    crossover_var_prob: jax.Array  # () per variable of a crossed pair (0.5)
    mutation_prob: jax.Array  # () per child (0.9)
    mutation_eta: jax.Array  # () polynomial mutation's distribution index eta_m (20)
    mutation_var_prob: jax.Array  # () per variable of a mutated child (min(0.5, 1/D))


def default_params(num_dims: int) -> NSGA2Params:
    """pymoo 0.6's defaults (``SBX(eta=15, prob=0.9)``, ``PM(eta=20)``) for D variables."""
    return NSGA2Params(crossover_prob=scalar(0.9), crossover_eta=scalar(15.0),
                       crossover_var_prob=scalar(0.5), mutation_prob=scalar(0.9),
                       mutation_eta=scalar(20.0),
                       mutation_var_prob=scalar(min(0.5, 1.0 / num_dims)))


class NSGA2State(NamedTuple):
    """The parents of the next generation and their sort."""

    population: jax.Array  # (P, D) parents
    objectives: jax.Array  # (P, M) their objectives (+inf before the first evaluation)
    violation: jax.Array  # (P,) their total constraint violation (+inf before)
    rank: jax.Array  # (P,) int32 their front (0: non-dominated)
    crowding: jax.Array  # (P,) their crowding distance within the front
    lower: jax.Array  # (D,)
    upper: jax.Array  # (D,)
    best_solution: Any = None  # (D,) single-objective runs: written by the run
    best_fitness: Any = None
    generation: Any = None


# --------------------------------------------------------------------------------------------
# Sorting (pure, static shapes)
# --------------------------------------------------------------------------------------------


def sanitize(objectives, violation=None):
    """(objectives (N, M), violation (N,)) with the rules of the module docstring: a
    candidate with a non-finite objective or a NaN violation is infeasible with violation
    +inf, its non-finite objectives +inf; negative violations are 0 (feasible)."""
    f = jnp.asarray(objectives)
    cv = jnp.zeros(f.shape[:1], f.dtype) if violation is None else jnp.asarray(violation, f.dtype)
    bad = jnp.any(~jnp.isfinite(f), axis=-1) | jnp.isnan(cv)
    return (jnp.where(jnp.isfinite(f), f, jnp.inf),
            jnp.where(bad, jnp.inf, jnp.maximum(cv, 0.0)))


def dominance(objectives, violation):
    """``(N, N)`` bool, ``[i, j]``: ``i`` constraint-dominates ``j`` (inputs sanitised)."""
    f, cv = objectives, violation
    feasible = cv <= 0
    no_worse = jnp.all(f[:, None, :] <= f[None, :, :], axis=-1)
    better = jnp.any(f[:, None, :] < f[None, :, :], axis=-1)
    both = feasible[:, None] & feasible[None, :]
    neither = ~feasible[:, None] & ~feasible[None, :]
    return jnp.where(both, no_worse & better,
                     jnp.where(neither, cv[:, None] < cv[None, :],
                               feasible[:, None] & ~feasible[None, :]))


def non_dominated_rank(objectives, violation=None):
    """Front index per candidate, ``(N, M), (N,) -> (N,)`` int32 (0: non-dominated), by
    constraint-domination; inputs are sanitised first (:func:`sanitize`)."""
    f, cv = sanitize(objectives, violation)
    dom = dominance(f, cv)
    n = f.shape[0]

    def cond(carry):
        return jnp.any(carry[1])

    def body(carry):
        rank, remaining, k = carry
        dominated = jnp.any(dom & remaining[:, None], axis=0)
        front = remaining & ~dominated
        return jnp.where(front, k, rank), remaining & ~front, k + 1

    rank, _, _ = jax.lax.while_loop(cond, body, (jnp.zeros(n, jnp.int32), jnp.ones(n, bool),
                                                 jnp.zeros((), jnp.int32)))
    return rank


def duplicates(objectives, rank):
    """(N,) bool: the candidate repeats the objectives of a lower-index one of its front."""
    f = jnp.asarray(objectives)
    n = f.shape[0]
    same = jnp.all(f[:, None, :] == f[None, :, :], axis=-1) & (rank[:, None] == rank[None, :])
    earlier = jnp.arange(n)[None, :] < jnp.arange(n)[:, None]  # [i, j]: j < i
    return jnp.any(same & earlier, axis=1)


def crowding_distance(objectives, rank):
    """Crowding distance per candidate within its front (module docstring), ``(N, M), (N,)
    -> (N,)``; objectives are sanitised first (non-finite: +inf). A repeat of a point of its
    front (:func:`duplicates`) gets 0 and is left out of its neighbours' distances (pymoo's
    rule: copies go first when a front is cut)."""
    f, _ = sanitize(objectives)
    n, m = f.shape
    idx = jnp.arange(n)
    dup = duplicates(f, rank)
    size = jax.ops.segment_sum(jnp.ones(n, jnp.int32), rank, num_segments=n)[rank]
    seg = jnp.where(dup, n, rank)  # the repeats sort after every front, in a segment of theirs
    dist = jnp.zeros(n, f.dtype)
    for j in range(m):
        order = jnp.lexsort((idx, f[:, j], seg))
        r, v = seg[order], f[order, j]
        prev_same = jnp.concatenate([jnp.zeros(1, bool), r[1:] == r[:-1]])
        next_same = jnp.concatenate([r[:-1] == r[1:], jnp.zeros(1, bool)])
        lo = jax.ops.segment_min(v, r, num_segments=n + 1)[r]
        hi = jax.ops.segment_max(v, r, num_segments=n + 1)[r]
        zero = jnp.zeros(1, f.dtype)
        gap = jnp.concatenate([zero, v[2:] - v[:-2], zero])  # v[i + 1] - v[i - 1]
        span = hi - lo
        c = jnp.where(span > 0, gap / jnp.where(span > 0, span, 1.0), 0.0)
        c = jnp.where(jnp.isnan(c), 0.0, c)
        c = jnp.where(prev_same & next_same, c, jnp.inf)
        dist = dist.at[order].add(c)
    # fronts of one or two points (repeats counted) are all boundary points
    return jnp.where(dup, 0.0, jnp.where(size <= 2, jnp.inf, dist))


def survivor_order(rank, crowding):
    """Indices ordered by (rank ascending, crowding descending, index ascending)."""
    n = rank.shape[0]
    return jnp.lexsort((jnp.arange(n), -crowding, rank))


def select(population, objectives, violation, size: int):
    """Environmental selection: the ``size`` best of (N, D) candidates by (rank, crowding);
    returns (population, objectives, violation, rank, crowding) of the survivors. Their ranks
    are their fronts among the survivors too (what was cut ranks last); their crowding is the
    one computed on the whole fronts before the cut, which the next tournament reads (Deb
    2002; pymoo's ``RankAndCrowding``)."""
    f, cv = sanitize(objectives, violation)
    rank = non_dominated_rank(f, cv)
    crowd = crowding_distance(f, rank)
    keep = survivor_order(rank, crowd)[:size]
    return population[keep], f[keep], cv[keep], rank[keep], crowd[keep]


# --------------------------------------------------------------------------------------------
# Variation (pure, static shapes)
# --------------------------------------------------------------------------------------------


def tournament(key, rank, crowding, size: int):
    """``size`` binary tournaments: two uniform draws each, the better by (rank, crowding)
    wins (the first drawn on a tie). Returns (size,) int32 indices."""
    n = rank.shape[0]
    a, b = jax.random.randint(key, (2, size), 0, n, dtype=jnp.int32)
    a_wins = (rank[a] < rank[b]) | ((rank[a] == rank[b]) & (crowding[a] >= crowding[b]))
    return jnp.where(a_wins, a, b)


def _betaq(beta, u, eta):
    alpha = 2.0 - jnp.power(beta, -(eta + 1.0))
    low = jnp.power(u * alpha, 1.0 / (eta + 1.0))
    high = jnp.power(1.0 / jnp.maximum(2.0 - u * alpha, 1e-30), 1.0 / (eta + 1.0))
    return jnp.where(u <= 1.0 / alpha, low, high)


def sbx(key, x1, x2, lower, upper, params: NSGA2Params):
    """Bounded simulated binary crossover (Deb & Agrawal 1995; pymoo's ``cross_sbx``) of the
    mates ``x1, x2`` (K, D) -> two children (K, D) each."""
    k_pair, k_var, k_u, k_swap = jax.random.split(key, 4)
    shape = x1.shape
    pair = jax.random.uniform(k_pair, shape[:1], x1.dtype) < params.crossover_prob
    y1, y2 = jnp.minimum(x1, x2), jnp.maximum(x1, x2)
    delta = y2 - y1
    cross = (pair[:, None] & (jax.random.uniform(k_var, shape, x1.dtype)
                              < params.crossover_var_prob) & (delta > 1e-14))
    safe = jnp.where(cross, delta, 1.0)
    u = jax.random.uniform(k_u, shape, x1.dtype)
    eta = params.crossover_eta
    lo, hi = lower[None], upper[None]
    c1 = 0.5 * ((y1 + y2) - _betaq(1.0 + 2.0 * (y1 - lo) / safe, u, eta) * safe)
    c2 = 0.5 * ((y1 + y2) + _betaq(1.0 + 2.0 * (hi - y2) / safe, u, eta) * safe)
    swap = jax.random.uniform(k_swap, shape, x1.dtype) < 0.5
    child1 = jnp.where(cross, jnp.where(swap, c2, c1), x1)
    child2 = jnp.where(cross, jnp.where(swap, c1, c2), x2)
    return clip(child1, lower, upper), clip(child2, lower, upper)


def polynomial_mutation(key, x, lower, upper, params: NSGA2Params):
    """Polynomial mutation (Deb & Goyal 1996; pymoo's ``mut_pm``) of (K, D) points."""
    k_ind, k_var, k_u = jax.random.split(key, 3)
    who = jax.random.uniform(k_ind, x.shape[:1], x.dtype) < params.mutation_prob
    mut = who[:, None] & (jax.random.uniform(k_var, x.shape, x.dtype) < params.mutation_var_prob)
    width = (upper - lower)[None]
    d1, d2 = (x - lower[None]) / width, (upper[None] - x) / width
    u = jax.random.uniform(k_u, x.shape, x.dtype)
    eta = params.mutation_eta
    power = 1.0 / (eta + 1.0)
    low = jnp.power(jnp.maximum(2.0 * u + (1.0 - 2.0 * u) * jnp.power(1.0 - d1, eta + 1.0),
                                0.0), power) - 1.0
    high = 1.0 - jnp.power(jnp.maximum(2.0 * (1.0 - u) + 2.0 * (u - 0.5)
                                       * jnp.power(1.0 - d2, eta + 1.0), 0.0), power)
    dq = jnp.where(u <= 0.5, low, high)
    return clip(jnp.where(mut, x + dq * width, x), lower, upper)


def offspring(key, state: NSGA2State, params: NSGA2Params):
    """P offspring of the parents in ``state``: tournament, SBX of pairs, mutation."""
    p = state.population.shape[0]
    pairs = -(-p // 2)
    k_t, k_x, k_m = jax.random.split(key, 3)
    mates = tournament(k_t, state.rank, state.crowding, 2 * pairs)
    x = state.population[mates]
    c1, c2 = sbx(k_x, x[:pairs], x[pairs:], state.lower, state.upper, params)
    children = jnp.concatenate([c1, c2])[:p]
    return polynomial_mutation(k_m, children, state.lower, state.upper, params)


def init_state(key, lower, upper, population_size: int, num_objectives: int) -> NSGA2State:
    """Uniform parents with objectives and violation +inf (so generation 0's survivors are
    exactly the evaluated initial population)."""
    x = uniform_population(key, lower, upper, population_size)
    inf = jnp.inf
    return NSGA2State(population=x,
                      objectives=jnp.full((population_size, num_objectives), inf, x.dtype),
                      violation=jnp.full((population_size,), inf, x.dtype),
                      rank=jnp.zeros(population_size, jnp.int32),
                      crowding=jnp.zeros(population_size, x.dtype), lower=lower, upper=upper)


def merge(state: NSGA2State, population, objectives, violation) -> NSGA2State:
    """The state after evaluating ``population``: the best P of parents + offspring."""
    p = state.population.shape[0]
    x, f, cv, rank, crowd = select(jnp.concatenate([state.population, population]),
                                   jnp.concatenate([state.objectives, objectives]),
                                   jnp.concatenate([state.violation, violation]), p)
    return state._replace(population=x, objectives=f, violation=cv, rank=rank, crowding=crowd)


# --------------------------------------------------------------------------------------------
# The single-objective Strategy (the registry's "nsga2")
# --------------------------------------------------------------------------------------------


def make_nsga2(population_size: int = DEFAULT_POPULATION_SIZE, num_dims: int = 3, *,
               num_generations: int = DEFAULT_NUM_GENERATIONS) -> Strategy:
    """NSGA-II on one objective (M = 1, no constraints): an elitist (P + P) GA with binary
    tournaments, SBX and polynomial mutation; :func:`minimize_multi` runs several objectives.

    Args:
      population_size: P (>= 2).
      num_dims: D.
      num_generations: G (unused by the updates; accepted for a uniform interface).

    Returns:
      A ``Strategy`` whose params are :class:`NSGA2Params` (pymoo's defaults).
    """
    p, d, num_generations = check_sizes(population_size, num_dims, num_generations)

    def init(key, lower, upper, params) -> NSGA2State:
        del params
        lower, upper = check_bounds(lower, upper, d)
        return init_state(key, lower, upper, p, 1)

    def ask(key, state: NSGA2State, params):
        return offspring(key, state, params), state

    def tell(population, fitness, state: NSGA2State, params) -> NSGA2State:
        del params
        return merge(state, population, fitness[:, None], jnp.zeros_like(fitness))

    return Strategy("nsga2", p, d, num_generations, default_params(d), init, ask, tell,
                    param_ranges=NSGA2_RANGES, initial=first_population())


# --------------------------------------------------------------------------------------------
# Multi-objective runs
# --------------------------------------------------------------------------------------------


class MultiResult(NamedTuple):
    """Outcome of :func:`minimize_multi` (leading ``(S,)`` on every field for S seeds)."""

    population: jax.Array  # (P, D) the final parents
    objectives: jax.Array  # (P, M) their objectives (sanitised: non-finite -> +inf)
    violation: jax.Array  # (P,) their total constraint violation (0: feasible)
    rank: jax.Array  # (P,) their front; rank 0 and violation 0 is the Pareto set found
    num_evaluations: jax.Array  # () int32, P * G

    def pareto_mask(self):
        """(P,) bool: the feasible non-dominated parents (the Pareto set found)."""
        return (self.rank == 0) & (self.violation <= 0)


def _split_fitness(out, p: int, m: int):
    if isinstance(out, tuple):
        if len(out) != 2:
            raise TypeError("a multi-objective fitness returns objectives (P, M) or "
                            "(objectives (P, M), violation (P,))")
        f, cv = out
    else:
        f, cv = out, None
    if getattr(f, "shape", None) != (p, m):
        raise ValueError(f"the multi-objective fitness must return objectives shaped ({p}, {m}), "
                         f"got {getattr(f, 'shape', type(f).__name__)}")
    if cv is not None and getattr(cv, "shape", None) != (p,):
        raise ValueError(f"the constraint violation must be shaped ({p},), got "
                         f"{getattr(cv, 'shape', type(cv).__name__)}")
    return sanitize(jnp.asarray(f, float_dtype()), cv)  # no violation: all feasible


def make_mo_run(fitness_fn: Callable, population_size: int, num_dims: int,
                num_objectives: int, num_generations: int, *,
                fitness_takes_key: bool = False, fitness_takes_data: bool = False) -> Callable:
    """``run(key, lower (D,), upper (D,), params[, data]) -> MultiResult``: a whole NSGA-II
    run as one ``lax.scan`` (traceable: jit or vmap it). ``fitness_fn(population (P, D))``
    (``fitness_fn(key, population, data)`` with the flags) returns objectives (P, M) or
    (objectives, violation (P,)); a fresh key each generation."""
    p, d, m, g = population_size, num_dims, num_objectives, num_generations

    def evaluate(key, x, data):
        args = ((key,) if fitness_takes_key else ()) + (x,)
        args += (data,) if fitness_takes_data else ()
        return _split_fitness(fitness_fn(*args), p, m)

    def run(key, lower, upper, params, data=None):
        lower, upper = check_bounds(lower, upper, d)
        k_init, key = jax.random.split(key)
        state = init_state(k_init, lower, upper, p, m)

        def generation(carry, t):
            state, key = carry
            key, k_ask, k_fit = jax.random.split(key, 3)
            x = jax.lax.cond(t == 0, lambda: state.population,
                             lambda: offspring(k_ask, state, params))
            f, cv = evaluate(k_fit, x, data)
            return (merge(state, x, f, cv), key), None

        (state, _), _ = jax.lax.scan(generation, (state, key), jnp.arange(g))
        return MultiResult(state.population, state.objectives, state.violation, state.rank,
                           jnp.asarray(p * g, jnp.int32))

    return run


@functools.lru_cache(maxsize=32)
def _cached_multi(fitness_fn, p, d, m, g, batched):
    run = make_mo_run(fitness_fn, p, d, m, g)
    if batched:
        run = jax.vmap(run, in_axes=(0, None, None, None))
    return jax.jit(run)


def check_params(num_dims: int, hyperparams) -> NSGA2Params:
    """pymoo's defaults with ``hyperparams`` (names of :class:`NSGA2Params`) applied, checked."""
    params = default_params(num_dims)
    unknown = sorted(set(hyperparams) - set(params._fields))
    if unknown:
        names = ", ".join("{" + k + "}" for k in unknown)
        raise ParameterError(f"nsga2 has no hyper-parameter {names}; its hyper-parameters "
                             f"are {list(params._fields)}", *unknown)
    return replace_params(params, dict(hyperparams), NSGA2_RANGES)


def minimize_multi(fitness_fn: Callable, bounds, num_objectives: int, *,
                   population_size: int = DEFAULT_POPULATION_SIZE,
                   num_generations: int = DEFAULT_NUM_GENERATIONS, seed=0,
                   **hyperparams) -> MultiResult:
    """Minimise a batched multi-objective function with NSGA-II (one jitted scan).

    Args:
      fitness_fn: ``(P, D) -> (P, M)`` objectives, or ``-> ((P, M), (P,))`` objectives and a
        total constraint violation (<= 0: feasible), jax-traceable; pass the same function
        object again to reuse the compiled run.
      bounds: ``(lower (D,), upper (D,))``.
      num_objectives: M (>= 1).
      population_size: P (100), num_generations: G (250): P * G evaluations.
      seed: an int, or a sequence of ints (one run per seed, vmapped: every field gains a
        leading (S,) axis).
      **hyperparams: :class:`NSGA2Params` overrides (crossover_eta, mutation_var_prob, ...).
    """
    try:
        lower, upper = bounds
    except (TypeError, ValueError):
        raise ParameterTypeError("{bounds} must be a pair (lower, upper) of arrays of shape (D,)",
                                 "bounds") from None
    lower, upper = check_bounds(lower, upper)
    d = lower.shape[0]
    p = check_int("population_size", population_size, 2)
    g = check_int("num_generations", num_generations, 1)
    m = check_int("num_objectives", num_objectives, 1)
    params = check_params(d, hyperparams)
    batched = not np.isscalar(seed) and np.ndim(seed) == 1
    seeds = [int(s) for s in (seed if batched else [seed])]
    keys = jnp.stack([jax.random.key(s) for s in seeds])
    run = _cached_multi(fitness_fn, p, d, m, g, batched)
    return run(keys if batched else keys[0], lower, upper, params)


# --------------------------------------------------------------------------------------------
# Hypervolume (host-side NumPy, exact)
# --------------------------------------------------------------------------------------------


def _hv2(points: np.ndarray, ref: np.ndarray) -> float:
    best, total = ref[1], 0.0
    for x, y in points[np.lexsort((points[:, 1], points[:, 0]))]:
        if y < best:
            total += (ref[0] - x) * (best - y)
            best = y
    return total


def _hv(points: np.ndarray, ref: np.ndarray) -> float:
    m = points.shape[1]
    if points.shape[0] == 0:
        return 0.0
    if m == 1:
        return float(ref[0] - points[:, 0].min())
    if m == 2:
        return _hv2(points, ref)
    # slicing along the last objective (HSO): the slab between consecutive values of it is
    # the (M-1)-volume of the points at or below it times its thickness
    order = np.argsort(points[:, -1], kind="stable")
    p = points[order]
    z = np.append(p[:, -1], ref[-1])
    total = 0.0
    for i in range(p.shape[0]):
        thick = z[i + 1] - z[i]
        if thick > 0:
            total += _hv(p[: i + 1, :-1], ref[:-1]) * thick
    return total


def hypervolume(points, reference) -> float:
    """The exact hypervolume (Lebesgue measure) dominated by ``points`` (n, M) and bounded by
    ``reference`` (M,), all objectives minimised: O(n log n) for M = 2 (a sweep), slicing
    along the last objective above (HSO; O(n^2 log n) for M = 3). Points not strictly
    better than the reference in every objective, or not finite, add nothing. NumPy, on the
    host."""
    pts = np.asarray(points, float)
    ref = np.asarray(reference, float)
    if pts.ndim != 2 or ref.shape != (pts.shape[1],):
        raise ParameterError(f"{{points}} must be (n, M) and {{reference}} (M,), got "
                             f"{pts.shape} and {ref.shape}", "points", "reference")
    if not np.all(np.isfinite(ref)):
        raise ParameterError(f"{{reference}} must be finite, got {ref.tolist()}", "reference")
    pts = pts[np.all(np.isfinite(pts), axis=1) & np.all(pts < ref, axis=1)]
    return float(_hv(pts, ref))


__all__ = ["MultiResult", "NSGA2Params", "crowding_distance", "default_params", "dominance",
           "duplicates", "hypervolume", "make_mo_run", "make_nsga2", "minimize_multi",
           "non_dominated_rank", "polynomial_mutation", "sanitize", "sbx", "select",
           "survivor_order", "tournament"]
