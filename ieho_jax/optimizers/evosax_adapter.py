"""Any evosax 0.3 strategy as an ieho_jax optimiser: :func:`from_evosax`
(docs/model.md#evosax_adapter).

``from_evosax("CMA_ES", **kwargs)`` returns an optimiser *factory* (see
:mod:`ieho_jax.optimizers.registry`), usable wherever an algorithm name is accepted::

    ieho_jax.tune(algorithm=from_evosax("CMA_ES"), population_size=32, num_generations=20)

How the evosax strategy is run through the run protocol (:mod:`ieho_jax.optimizers.base`):

* **Coordinates.** The evosax strategy searches the box normalised to ``[0, 1]^D``
  (``x = lower + y (upper - lower)``). A distribution-based strategy starts from the box
  centre ``y = 0.5``; a hyper-parameter ``std_init`` (when the strategy has one) defaults to
  0.3, a fraction of the box width like the built-in CMA-ES's ``sigma0``, instead of evosax's
  1.0 (which would be the whole box).
* **Bounds.** Every asked candidate is repaired into the box before it is evaluated:
  ``bounds="clip"`` (default) clips each coordinate to ``[0, 1]``, ``bounds="reflect"`` folds
  it back (``y -> |y mod 2|`` mirrored at 1, a triangle wave). Non-finite coordinates (a
  diverged strategy) are first set to the centre 0.5 (±inf to the bound). The strategy is
  told the *repaired* points (Lamarckian repair): its state, means and archives stay in the
  box, and the best-so-far is always an evaluated in-box point.
* **Minimisation.** evosax minimises (its archives use ``argmin``), as ieho_jax does: the
  fitness is passed unchanged, sanitised by the run (NaN and ±inf are +inf). A population-based
  strategy sees +inf for a failed candidate (it compares fitness values, +inf never wins);
  a distribution-based one sees the worst finite fitness of its generation instead (its
  updates weight samples by their fitness or ranks, where an inf would make the update NaN).
* **Generation 0.** A population-based strategy (``evosax.algorithms.population_based``:
  DifferentialEvolution, PSO, SimpleGA, ...) needs an evaluated initial population: generation
  0 evaluates a uniform population in the box and its ``tell`` calls evosax's
  ``init(key, population, fitness, params)`` with it; every later generation is one
  ``ask`` / ``tell``. A distribution-based strategy (CMA_ES, SNES, Open_ES, ...) is initialised
  at the box centre and asks from generation 0 on. Either way G generations cost P·G
  evaluations.
* **Keys.** Every random draw comes from the run's keys: ``init`` splits its key (evosax's
  ``init`` key, and the initial population), ``ask`` splits its key into evosax's ``ask`` key
  and the key its following ``tell`` gives evosax (held in the state). Same seed, same run.
* **Hyper-parameters.** Every scalar, finite, floating-point field of the strategy's
  ``default_params`` (e.g. CMA_ES ``std_init, c_1, c_mu, ...``, PSO ``inertia_coeff,
  cognitive_coeff, social_coeff``, DifferentialEvolution ``crossover_rate,
  differential_weight, ...``) is a numeric hyper-parameter under its evosax name (traced: new
  values never recompile). Fields that are arrays (``weights``), integers, booleans
  (DifferentialEvolution ``elitism``), dicts or non-finite keep evosax's defaults. evosax
  derives some defaults from the population size (CMA_ES ``c_1``, ``mu_eff``, ...): those are
  its values for the P the factory was built with.
* **State.** :class:`EvosaxState`, a NamedTuple holding evosax's state (a flax struct of
  arrays, a pytree), so the tuning engine scans and checkpoints it like any other.

Identity: ``from_evosax(name, **kwargs)`` with the same arguments returns a factory with the
same fingerprint in every process (:func:`~ieho_jax.optimizers.registry.algorithm_identity`),
named ``"evosax-<name in lower case>"`` (e.g. ``"evosax-cma_es"``); a run records that name,
and its config reruns once the factory is registered under it
(``register_optimizer("evosax-cma_es", from_evosax("CMA_ES"))``). Keyword arguments given to
``from_evosax`` other than ``bounds`` go to the evosax class's constructor (e.g.
``std_schedule=`` of SimpleGA, ``num_diff=`` of DifferentialEvolution).
"""

from __future__ import annotations

import dataclasses
import inspect
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ieho_jax.util.checks import float_dtype
from ieho_jax.util.errors import ParameterError, ParameterTypeError

from .base import (
    DEFAULT_NUM_GENERATIONS,
    DEFAULT_POPULATION_SIZE,
    Range,
    Strategy,
    check_bounds,
    check_sizes,
    uniform_draws,
)

#: The ways a candidate is brought back into the box (see the module docstring).
BOUND_MODES = ("clip", "reflect")
#: The default ``std_init`` (a fraction of the box width), where the strategy has one.
STD_INIT = 0.3

__all__ = ["BOUND_MODES", "EvosaxState", "available_strategies", "from_evosax", "repair"]


class EvosaxState(NamedTuple):
    """The state of an evosax strategy run by the adapter."""

    es_state: Any  # evosax's state (a flax struct dataclass of arrays)
    population: jax.Array  # (P, D) last asked population, repaired, normalised to [0, 1]
    key: jax.Array  # () typed key the next tell passes to evosax
    lower: jax.Array  # (D,)
    upper: jax.Array  # (D,)
    best_solution: jax.Array | None = None  # (D,) written by the run
    best_fitness: jax.Array | None = None  # () written by the run
    generation: jax.Array | None = None  # () int32, written by the run


def _algorithms() -> dict:
    try:
        from evosax.algorithms import algorithms
    except ImportError as err:
        raise ImportError("from_evosax needs evosax 0.3 (pip install 'ieho_jax[evosax]' or "
                          f"pip install 'evosax>=0.3'): {err}") from None
    return dict(algorithms)


def available_strategies() -> list[str]:
    """The names of the evosax strategies (``evosax.algorithms.algorithms``), sorted."""
    return sorted(_algorithms())


def repair(y: jax.Array, mode: str = "clip") -> jax.Array:
    """Normalised candidates ``(..., D)`` brought into ``[0, 1]``: non-finite coordinates to
    0.5 (±inf to 1 / 0), then clipped (``"clip"``) or folded back (``"reflect"``, a triangle
    wave of period 2)."""
    y = jnp.where(jnp.isnan(y), 0.5, y)
    y = jnp.where(jnp.isposinf(y), 1.0, jnp.where(jnp.isneginf(y), 0.0, y))
    if mode == "reflect":
        y = jnp.mod(y, 2.0)
        y = jnp.where(y > 1.0, 2.0 - y, y)
    return jnp.clip(y, 0.0, 1.0)


def _resolve(name) -> tuple[str, type]:
    algorithms = _algorithms()
    if not isinstance(name, str):
        raise ParameterTypeError(f"{{strategy}} must be the name of an evosax strategy, got "
                                 f"{type(name).__name__} {name!r:.60}", "strategy")
    if name in algorithms:
        return name, algorithms[name]
    folded = {k.lower(): k for k in algorithms}
    if name.lower() in folded:
        key = folded[name.lower()]
        return key, algorithms[key]
    raise ParameterError(f"{{strategy}} {name!r} is not an evosax strategy; available: "
                         f"{', '.join(sorted(algorithms))}", "strategy")


def _check_kwargs(cls, name: str, kwargs: dict) -> None:
    try:
        signature = inspect.signature(cls.__init__)
    except (TypeError, ValueError):  # pragma: no cover - no signature
        return
    parameters = signature.parameters
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in parameters.values()):
        return
    valid = [k for k in parameters if k not in ("self", "population_size", "solution")]
    unknown = [k for k in kwargs if k not in valid]
    if unknown:
        raise ParameterError(f"{{kwargs}} {unknown} are not arguments of evosax's {name}; its "
                             f"arguments are {valid or 'none'}", "kwargs")


def _is_population_based(es) -> bool:
    from evosax.algorithms.population_based.base import PopulationBasedAlgorithm

    return isinstance(es, PopulationBasedAlgorithm)


def _numeric_fields(es_params) -> dict[str, float]:
    """{field: default} of the scalar, finite, floating-point fields of evosax params."""
    out = {}
    for field in dataclasses.fields(es_params):
        v = getattr(es_params, field.name)
        if isinstance(v, (bool, np.bool_, int, np.integer)):
            continue
        if isinstance(v, float):
            value = v
        elif hasattr(v, "dtype") and hasattr(v, "shape"):
            if v.shape != () or not jnp.issubdtype(v.dtype, jnp.floating):
                continue
            value = float(np.asarray(v))
        else:
            continue
        if math.isfinite(value):
            out[field.name] = value
    return out


def _strong(tree):
    """``tree`` with every leaf a strongly typed array (evosax starts some fields as Python
    numbers: weak types would make scan carries and cond branches disagree)."""
    return jax.tree.map(lambda a: jnp.asarray(a, dtype=jnp.asarray(a).dtype), tree)


def _evosax(fn, *args):
    """``fn(*args)`` (an evosax method) traced with implicit rank promotion allowed: evosax
    broadcasts (D,) against (P, D) implicitly, which a ``jax_numpy_rank_promotion="raise"``
    setting of the caller would refuse."""
    with jax.numpy_rank_promotion("allow"):
        return fn(*args)


_PARAMS_TYPES: dict[tuple, type] = {}


def _params_type(strategy_name: str, fields: tuple[str, ...]) -> type:
    """The NamedTuple of a strategy's numeric hyper-parameters, one type per (strategy,
    fields) in a process: every factory built with the same arguments gives params of the
    same type, so a compiled run (cached per factory and options) accepts them."""
    key = (strategy_name, fields)
    if key not in _PARAMS_TYPES:
        params_type = NamedTuple(f"Evosax{strategy_name}Params", [(k, jax.Array) for k in fields])
        params_type.__doc__ = (f"The numeric hyper-parameters of evosax's {strategy_name} (its "
                               "scalar params fields).")
        _PARAMS_TYPES[key] = params_type
    return _PARAMS_TYPES[key]


def _build(strategy_name: str, cls, population_size, num_dims, num_generations,
           bounds: str, kwargs: dict) -> Strategy:
    """The Strategy running evosax's ``cls`` (see the module docstring)."""
    p, d, g = check_sizes(population_size, num_dims, num_generations)
    if bounds not in BOUND_MODES:
        raise ParameterError(f"{{bounds}} must be one of {list(BOUND_MODES)}, got {bounds!r}",
                             "bounds")
    dtype = float_dtype()
    try:
        with jax.numpy_rank_promotion("allow"):
            es = cls(p, solution=jnp.zeros((d,), dtype), **kwargs)
            es_defaults = es.default_params
    except Exception as err:  # noqa: BLE001 - evosax's own checks (asserts, TypeErrors)
        raise ParameterError(f"evosax's {strategy_name} cannot be built for {{population_size}}"
                             f"={p}, num_dims={d}: {type(err).__name__}: {err}",
                             "population_size") from None
    fields = _numeric_fields(es_defaults)
    if "std_init" in fields:
        fields["std_init"] = STD_INIT
    params_type = _params_type(strategy_name, tuple(fields))
    default_params = params_type(**{k: jnp.asarray(v, dtype) for k, v in fields.items()})
    ranges = {"std_init": Range(0.0, lo_open=True, why="a standard deviation in box widths")}
    ranges = {k: v for k, v in ranges.items() if k in fields}
    population_based = _is_population_based(es)

    def es_params(params):
        return es_defaults.replace(**{k: getattr(params, k) for k in fields})

    def natural(y, state):
        return state.lower[None] + y * (state.upper - state.lower)[None]

    def init(key, lower, upper, params) -> EvosaxState:
        lower, upper = check_bounds(lower, upper, d)
        k_es, k_pop, k_tell = jax.random.split(key, 3)
        esp = es_params(params)
        if population_based:
            (y0,) = uniform_draws(k_pop, [(p, d)], lower.dtype)
            es_state = _evosax(es.init, k_es, y0, jnp.full((p,), jnp.inf, lower.dtype), esp)
        else:
            y0 = jnp.full((p, d), 0.5, lower.dtype)
            es_state = _evosax(es.init, k_es, jnp.full((d,), 0.5, lower.dtype), esp)
        return EvosaxState(es_state=_strong(es_state), population=y0, key=k_tell,
                           lower=lower, upper=upper)

    def initial(key, state: EvosaxState, params):
        del params
        return natural(state.population, state), state._replace(key=key)

    def ask(key, state: EvosaxState, params):
        k_ask, k_tell = jax.random.split(key)
        y, es_state = _evosax(es.ask, k_ask, state.es_state, es_params(params))
        y = repair(jnp.asarray(y, state.lower.dtype), bounds)
        return natural(y, state), state._replace(es_state=_strong(es_state), population=y,
                                                 key=k_tell)

    def tell(population, fitness, state: EvosaxState, params) -> EvosaxState:
        del population  # the run evaluates what ask returned: natural(state.population)
        esp = es_params(params)
        y = state.population
        if population_based:
            def first():
                return _strong(_evosax(es.init, state.key, y, fitness, esp))

            def later():
                return _strong(_evosax(es.tell, state.key, y, fitness, state.es_state, esp)[0])

            es_state = jax.lax.cond(state.generation == 0, first, later)
        else:
            finite = jnp.isfinite(fitness)
            worst = jnp.max(jnp.where(finite, fitness, -jnp.inf))
            worst = jnp.where(jnp.isfinite(worst), worst, 0.0)
            shaped = jnp.where(finite, fitness, worst)
            es_state = _strong(_evosax(es.tell, state.key, y, shaped, state.es_state, esp)[0])
        return state._replace(es_state=es_state)

    name = f"evosax-{strategy_name.lower()}"
    return Strategy(name, p, d, g, default_params, init, ask, tell,
                    static_options={"bounds": bounds}, param_ranges=ranges,
                    initial=initial if population_based else None)


def from_evosax(strategy: str, /, *, bounds: str = "clip", **kwargs):
    """An optimiser factory running the evosax 0.3 strategy ``strategy``
    (docs/model.md#evosax_adapter).

    Args:
      strategy: the name of an evosax strategy (``evosax.algorithms``: "CMA_ES", "SNES",
        "PSO", "DifferentialEvolution", "SimpleGA", ...; matched case-insensitively);
        :func:`available_strategies` lists them.
      bounds: how candidates are brought into the box, "clip" (default) or "reflect" (also a
        static option of the factory, recorded in configs).
      kwargs: arguments of the evosax class's constructor besides ``population_size`` and
        ``solution`` (e.g. ``num_diff=`` of DifferentialEvolution).

    Returns:
      ``factory(population_size, num_dims, *, num_generations, bounds) -> Strategy``, named
      ``"evosax-<strategy in lower case>"``; the same arguments give a factory of the same
      fingerprint. Its numeric hyper-parameters are the scalar fields of the strategy's
      evosax ``default_params`` (``std_init`` defaults to 0.3 box widths).

    An ImportError when evosax is not installed; a ParameterError, before anything compiles,
    for an unknown strategy (the message lists the available ones), an unknown constructor
    argument or a bad ``bounds``.
    """
    strategy_name, cls = _resolve(strategy)
    if not isinstance(bounds, str) or bounds not in BOUND_MODES:
        raise ParameterError(f"{{bounds}} must be one of {list(BOUND_MODES)}, got {bounds!r}",
                             "bounds")
    _check_kwargs(cls, strategy_name, kwargs)
    default_bounds = bounds

    def factory(population_size: int = DEFAULT_POPULATION_SIZE, num_dims: int = 3, *,
                num_generations: int = DEFAULT_NUM_GENERATIONS,
                bounds: str = default_bounds) -> Strategy:
        return _build(strategy_name, _algorithms()[strategy_name], population_size, num_dims,
                      num_generations, bounds, kwargs)

    factory.__name__ = factory.__qualname__ = f"evosax-{strategy_name.lower()}"
    factory.__doc__ = (f"evosax's {strategy_name} as an ieho_jax optimiser factory "
                       "(ieho_jax.optimizers.evosax_adapter.from_evosax).")
    return factory
