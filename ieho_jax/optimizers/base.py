"""Shared pieces of every optimiser: the ``Strategy`` interface and the one wrapper that owns
the rules every strategy obeys, the NaN guard, best-so-far, checks.

A strategy supplies only its own algorithm — ``init``, ``ask`` and ``tell`` on its own state,
and optionally ``initial`` — and :func:`with_invariants` applies the five rules once, for every
built-in and user strategy alike:

1. fitness is sanitised before ``tell`` sees it (:func:`sanitize_fitness`: NaN and ±inf are
   +inf),
2. so NaN never wins,
3. the best-so-far (``best_solution``, ``best_fitness``) is updated on strict improvement,
4. generations are counted (``generation``),
5. generation 0 evaluates the initial population (``initial``; ``ask`` runs the updates).

The state of a strategy is its own NamedTuple; besides its own fields it declares the three
the wrapper writes, ``best_solution``, ``best_fitness`` and ``generation`` (give them the
default None: ``init`` need not set them). The strategy reads them (a schedule reads
``generation``, PSO's social term ``best_solution``) and never writes them.

Generation convention (the same for every algorithm, so equal ``population_size`` and
``num_generations`` mean equal budgets):

* ``init`` draws the initial population uniformly in the bounds (nothing is evaluated yet).
* A *generation* is one ``ask`` → evaluate → ``tell``. Generation 0 asks for the initial
  uniform population unchanged; generation ``t >= 1`` asks for the population produced by the
  ``t``-th update, computed from what generation ``t - 1`` evaluated. Every generation evaluates
  exactly ``population_size`` candidates, so ``G`` generations cost ``P * G`` evaluations and
  perform ``G - 1`` updates (an update whose result would never be evaluated is not computed).
* ``state.generation`` counts the generations told so far. At the ``t``-th update it equals
  ``t`` (``1 <= t <= G - 1``). The schedules read it as their reference codes do in a loop of
  ``G`` iterations that each evaluate and then update (the last update being dropped):
  IEHO eq. 6 uses ``it = t`` (1-based) and ``MaxIt = G``, so ``alpha = 2 t / G``;
  GWO uses Mirjalili's 0-based iteration ``l = t - 1`` and ``a = 2 - 2 l / G``.
"""

from __future__ import annotations

import inspect
from typing import Any, Callable, Mapping, NamedTuple, Protocol, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from ieho_jax.util.checks import check_int, float_dtype
from ieho_jax.util.errors import ParameterError, ParameterTypeError

#: P of the paper's Table 3, the default of every optimiser and entry point.
DEFAULT_POPULATION_SIZE = 400
#: G of the paper's Table 3, the default of every optimiser and entry point.
DEFAULT_NUM_GENERATIONS = 60

__all__ = [
    "AskFn",
    "InitFn",
    "InitialFn",
    "Range",
    "Strategy",
    "TellFn",
    "clip",
    "first_population",
    "sanitize_fitness",
    "uniform_population",
    "with_invariants",
]


class Range(NamedTuple):
    """The meaningful values of one numeric hyper-parameter: ``lo <= v <= hi`` (``lo < v``
    with ``lo_open``, ``v < hi`` with ``hi_open``); ``why`` says what breaks outside."""

    lo: float
    hi: float = float("inf")
    lo_open: bool = False
    hi_open: bool = False
    why: str = ""

    def contains(self, v: float) -> bool:
        above = v > self.lo if self.lo_open else v >= self.lo
        below = v < self.hi if self.hi_open else v <= self.hi
        return bool(above and below)

    def describe(self) -> str:
        hi = "inf)" if self.hi == float("inf") else f"{self.hi:g}{')' if self.hi_open else ']'}"
        return f"{'(' if self.lo_open else '['}{self.lo:g}, {hi}"


class InitFn(Protocol):
    """``init(key, lower (D,), upper (D,), params) -> state``: the strategy's first state."""

    def __call__(self, key: jax.Array, lower: jax.Array, upper: jax.Array, params: Any) -> Any: ...


class AskFn(Protocol):
    """``ask(key, state, params) -> (population (P, D), state)``: one update (generation t >= 1
    when the strategy gives ``initial``; every generation otherwise)."""

    def __call__(self, key: jax.Array, state: Any, params: Any) -> tuple[jax.Array, Any]: ...


class TellFn(Protocol):
    """``tell(population (P, D), fitness (P,), state, params) -> state``; ``fitness`` is
    sanitised (NaN and ±inf are +inf); ``state.best_*`` still hold the best before this
    generation (so ``fitness.min() < state.best_fitness`` says whether it improved)."""

    def __call__(self, population: jax.Array, fitness: jax.Array, state: Any,
                 params: Any) -> Any: ...


class InitialFn(Protocol):
    """``initial(key, state, params) -> (population (P, D), state)``: what generation 0
    evaluates (e.g. the population ``init`` drew: :func:`first_population`)."""

    def __call__(self, key: jax.Array, state: Any, params: Any) -> tuple[jax.Array, Any]: ...


class Strategy(NamedTuple):
    """An optimiser built for static sizes (evosax-style, all functions pure).

    ``init`` / ``ask`` / ``tell`` (and ``initial``) are the algorithm alone (:class:`InitFn`,
    :class:`AskFn`, :class:`TellFn`, :class:`InitialFn`); :func:`with_invariants` applies the
    rules every strategy shares (see the module docstring). Params are a NamedTuple of scalar
    arrays: changing their values never recompiles, and they can be batched with ``vmap``.
    """

    name: str
    population_size: int
    num_dims: int
    num_generations: int  # schedule length used by IEHO eq. 6 and GWO's ``a``
    default_params: Any
    init: Callable[..., Any]  # InitFn
    ask: Callable[..., Any]  # AskFn
    tell: Callable[..., Any]  # TellFn
    static_options: Mapping[str, Any] = {}  # the static options the strategy was built with
    # {hyper-parameter: Range} of its meaningful values (checked before anything compiles);
    # None or a missing name: any finite value
    param_ranges: Mapping[str, Range] | None = None
    initial: Callable[..., Any] | None = None  # InitialFn; None: generation 0 asks too
    invariants: bool = False  # init/ask/tell already apply the rules (with_invariants)

    @property
    def options(self) -> Mapping[str, Any]:
        """The static options (the earlier name of ``static_options``)."""
        return self.static_options


def check_sizes(population_size, num_dims, num_generations,
                min_population: int = 2) -> tuple[int, int, int]:
    """(P, D, G) of a factory, each an int (P >= ``min_population``, D >= 1, G >= 1)."""
    return (check_int("population_size", population_size, min_population),
            check_int("num_dims", num_dims, 1),
            check_int("num_generations", num_generations, 1))


#: The fields of a strategy's state that :func:`with_invariants` writes.
TRACKED = ("best_solution", "best_fitness", "generation")


def first_population(field: str = "population") -> Callable:
    """An ``initial`` that evaluates the population ``init`` drew, held in ``state.<field>``."""

    def initial(key, state, params):
        del key, params
        return getattr(state, field), state

    return initial


def with_invariants(strategy: Strategy) -> Strategy:
    """``strategy`` with the five rules of the module docstring applied around its functions:
    its ``init`` / ``ask`` / ``tell`` are then ready to call in any loop (``get_optimizer``
    returns such a strategy; the run protocol applies this to any other). A strategy that
    already applies them (``invariants``) is returned as it is."""
    if strategy.invariants:
        return strategy
    inner = strategy

    def init(key, lower, upper, params):
        state = inner.init(key, lower, upper, params)
        best = getattr(state, "best_solution", None)
        if best is None:
            best = lower + 0.5 * (upper - lower)
        return state._replace(best_solution=best,
                              best_fitness=jnp.full((), jnp.inf, lower.dtype),
                              generation=jnp.zeros((), jnp.int32))

    def ask(key, state, params):
        if inner.initial is None:
            return inner.ask(key, state, params)
        return jax.lax.cond(state.generation == 0,
                            lambda: inner.initial(key, state, params),
                            lambda: inner.ask(key, state, params))

    def tell(population, fitness, state, params):
        fitness = sanitize_fitness(fitness)
        best_solution, best_fitness = update_best(state.best_solution, state.best_fitness,
                                                  population, fitness)
        new = inner.tell(population, fitness, state, params)  # sees the best before this one
        return new._replace(best_solution=best_solution, best_fitness=best_fitness,
                            generation=state.generation + 1)

    return strategy._replace(init=init, ask=ask, tell=tell, initial=None, invariants=True)


def _bind(fn, what: str, name: str, *args) -> None:
    try:
        inspect.signature(fn).bind(*args)
    except TypeError:
        signature = inspect.signature(fn)
        raise TypeError(f"strategy {name!r}: {what} must take {_SIGNATURES[what]}, got "
                        f"{what}{signature}") from None
    except ValueError:  # pragma: no cover - builtins without a signature
        return


_SIGNATURES = {"init": "(key, lower, upper, params)", "ask": "(key, state, params)",
               "tell": "(population, fitness, state, params)",
               "initial": "(key, state, params)"}


def check_strategy(strategy: Strategy) -> Strategy:
    """Check a strategy once, when it is built: its functions' signatures (the Protocols
    above) and, traced abstractly (``jax.eval_shape``, nothing compiles), what they return —
    a state with the tracked fields, a population of shape (P, D), the same state structure
    from every function. One-line errors name the strategy and what is wrong."""
    if not isinstance(strategy, Strategy):
        raise TypeError(f"an optimiser factory must return a Strategy, got "
                        f"{type(strategy).__name__}")
    name, p, d = strategy.name, strategy.population_size, strategy.num_dims
    fns = {"init": strategy.init, "ask": strategy.ask, "tell": strategy.tell}
    if strategy.initial is not None:
        fns["initial"] = strategy.initial
    for what, fn in fns.items():
        if not callable(fn):
            raise TypeError(f"strategy {name!r}: {what} must be callable, got {fn!r}")
    _bind(strategy.init, "init", name, 0, 0, 0, 0)
    _bind(strategy.ask, "ask", name, 0, 0, 0)
    _bind(strategy.tell, "tell", name, 0, 0, 0, 0)
    if strategy.initial is not None:
        _bind(strategy.initial, "initial", name, 0, 0, 0)
    dtype = float_dtype()
    key = jax.random.key(0)
    box = jax.ShapeDtypeStruct((d,), dtype)
    params = strategy.default_params
    state = jax.eval_shape(strategy.init, key, box, box, params)
    missing = [f for f in TRACKED if f not in getattr(state, "_fields", ())]
    if missing:
        raise TypeError(f"strategy {name!r}: its state must be a NamedTuple declaring "
                        f"{', '.join(TRACKED)} (written by the run; give them the default "
                        f"None), it lacks {', '.join(missing)}")
    tracked = with_invariants(strategy)
    state = jax.eval_shape(tracked.init, key, box, box, params)
    structure = jax.tree.structure(state)
    for what in ("initial", "ask"):
        fn = fns.get(what)
        if fn is None:
            continue
        out = jax.eval_shape(fn, key, state, params)
        if not (isinstance(out, tuple) and len(out) == 2):
            raise TypeError(f"strategy {name!r}: {what} must return (population, state)")
        population, new = out
        if getattr(population, "shape", None) != (p, d):
            raise ValueError(f"strategy {name!r}: {what} must return a population of shape "
                             f"({p}, {d}), got {getattr(population, 'shape', population)}")
        if jax.tree.structure(new) != structure:
            raise TypeError(f"strategy {name!r}: {what} must return a state of the structure "
                            f"init returns")
    population = jax.ShapeDtypeStruct((p, d), dtype)
    fitness = jax.ShapeDtypeStruct((p,), dtype)
    new = jax.eval_shape(strategy.tell, population, fitness, state, params)
    if jax.tree.structure(new) != structure:
        raise TypeError(f"strategy {name!r}: tell must return a state of the structure init "
                        "returns")
    return strategy


def sanitize_fitness(fitness: jax.Array) -> jax.Array:
    """Map NaN and ±inf fitness to +inf so it can never become the best. ``(P,) -> (P,)``."""
    fitness = jnp.asarray(fitness, dtype=float_dtype())
    return jnp.where(jnp.isfinite(fitness), fitness, jnp.inf)


def update_best(best_solution, best_fitness, population, fitness):
    """Best-so-far: replace only on strict improvement. ``fitness`` must be sanitised."""
    idx = jnp.argmin(fitness)
    better = fitness[idx] < best_fitness
    return (
        jnp.where(better, population[idx], best_solution),
        jnp.where(better, fitness[idx], best_fitness),
    )


def uniform_draws(key, shapes: Sequence[tuple], dtype=None) -> list:
    """Uniform ``[0, 1)`` arrays of the given shapes from ONE flat draw, split in order.

    One flat ``jax.random.uniform`` call per update (reshaped, row-major) compiles several
    times faster on CPU than one multi-dimensional call per array.
    """
    dtype = dtype or float_dtype()
    sizes = [int(np.prod(s)) for s in shapes]
    flat = jax.random.uniform(key, (sum(sizes),), dtype=dtype)
    out, start = [], 0
    for shape, size in zip(shapes, sizes):
        out.append(flat[start : start + size].reshape(shape))
        start += size
    return out


def uniform_population(key, lower, upper, population_size):
    """``(P, D)`` uniform in the box: ``lower + (upper - lower) * U[0, 1)``."""
    (u,) = uniform_draws(key, [(population_size, lower.shape[0])], lower.dtype)
    return lower[None] + (upper - lower)[None] * u


def clip(x, lower, upper):
    """Clip positions ``(..., D)`` into the box (every optimiser does this after each update)."""
    return jnp.clip(x, jnp.broadcast_to(lower, x.shape), jnp.broadcast_to(upper, x.shape))


# --------------------------------------------------------------------------------------------
# Checks (raised in Python, before anything is traced or compiled)
# --------------------------------------------------------------------------------------------


def _is_concrete(x) -> bool:
    return not isinstance(x, jax.core.Tracer)


def check_bounds(lower, upper, num_dims: int | None = None):
    """Validate and convert bounds; return ``(lower (D,), upper (D,))`` float arrays.

    Shapes are always checked; values (finite, ``lower < upper``) whenever they are concrete.
    """
    dtype = float_dtype()
    arrays = []
    for name, b in (("lower", lower), ("upper", upper)):
        if _is_concrete(b):
            try:
                a = np.asarray(b)
            except Exception as err:  # pragma: no cover - exotic inputs
                raise TypeError(f"bound {name} is not array-like: {b!r}") from err
            if a.dtype == object or not np.issubdtype(a.dtype, np.number):
                raise TypeError(f"bound {name} must be numeric, got dtype {a.dtype}")
        arrays.append(b)
    lower, upper = arrays
    lshape, ushape = jnp.shape(lower), jnp.shape(upper)
    if len(lshape) != 1 or len(ushape) != 1:
        raise ValueError(
            f"bounds must be 1-D arrays of shape (num_dims,), got lower {lshape} and upper {ushape}"
        )
    if lshape != ushape:
        raise ValueError(f"lower and upper must have the same shape, got {lshape} and {ushape}")
    if lshape[0] < 1:
        raise ValueError("bounds must have at least one dimension")
    if num_dims is not None and lshape[0] != num_dims:
        raise ValueError(f"bounds have {lshape[0]} dimensions but num_dims={num_dims}")
    if _is_concrete(lower) and _is_concrete(upper):
        lo, up = np.asarray(lower, dtype=np.float64), np.asarray(upper, dtype=np.float64)
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(up))):
            raise ValueError(f"bounds must be finite, got lower={lo} upper={up}")
        if not np.all(lo < up):
            bad = np.flatnonzero(~(lo < up)).tolist()
            raise ValueError(f"need lower < upper in every dimension; violated at indices {bad}")
    return jnp.asarray(lower, dtype=dtype), jnp.asarray(upper, dtype=dtype)


def check_box(bounds):
    """A pair ``(lower, upper)`` of arrays of shape (D,), validated by :func:`check_bounds`."""
    try:
        lower, upper = bounds
    except (TypeError, ValueError):
        raise ValueError("bounds must be a pair (lower, upper) of arrays of shape (D,)") from None
    return check_bounds(lower, upper)


def replace_params(params, overrides: Mapping[str, Any], ranges: Mapping[str, Range] | None = None):
    """``params`` with some fields overridden (ValueError listing the valid names otherwise).

    Each concrete value must be a real number (not a bool, not complex), finite after the
    cast to the compute dtype (float32 unless x64) and inside its ``ranges`` entry.
    """
    valid = list(params._fields)
    unknown = [k for k in overrides if k not in valid]
    if unknown:
        raise ValueError(f"unknown hyper-parameter(s) {unknown}; valid names are {valid}")
    ranges = ranges or {}
    dtype = float_dtype()
    new = {}
    for k, v in overrides.items():
        if isinstance(v, (str, bytes, bool, np.bool_)) or v is None:
            raise ParameterTypeError(f"hyper-parameter {{{k}}} must be a number, got {v!r}", k)
        if _is_concrete(v):
            a = np.asarray(v)
            if a.dtype == bool or not (np.issubdtype(a.dtype, np.integer)
                                       or np.issubdtype(a.dtype, np.floating)):
                raise ParameterTypeError(f"hyper-parameter {{{k}}} must be a real number, got "
                                         f"dtype {a.dtype}", k)
            with np.errstate(over="ignore"):  # reported below, in one line
                cast = a.astype(dtype)
            if not np.all(np.isfinite(cast)):
                raise ParameterError(f"hyper-parameter {{{k}}} must be finite in "
                                     f"{np.dtype(dtype).name}, got {v!r}", k)
            rng = ranges.get(k)
            if rng is not None:
                bad = [float(x) for x in np.ravel(cast) if not rng.contains(float(x))]
                if bad:
                    why = f" ({rng.why})" if rng.why else ""
                    raise ParameterError(f"hyper-parameter {{{k}}} must be in "
                                         f"{rng.describe()}{why}, got {bad[0]:g}", k)
        new[k] = jnp.asarray(v, dtype=dtype)
    return params._replace(**new)


def scalar(value) -> jax.Array:
    """A default hyper-parameter value as a 0-d float array."""
    return jnp.asarray(value, dtype=float_dtype())
