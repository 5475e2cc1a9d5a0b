"""Restart CMA-ES: IPOP-CMA-ES and BIPOP-CMA-ES (docs/model.md#restart_cma_es).

Auger & Hansen, "A restart CMA evolution strategy with increasing population size", CEC 2005
(IPOP); Hansen, "Benchmarking a BI-population CMA-ES on the BBOB-2009 function testbed",
GECCO 2009 (BIPOP); stopping rules, their defaults and the budget bookkeeping as pycma 4.x
(``cma.fmin2(..., restarts=9, incpopsize=2)`` / ``bipop=True``).

A *restart* is one (μ/μ_w, λ)-CMA-ES run (the update of :mod:`ieho_jax.optimizers.cmaes`:
positive weights, box-normalised coordinates ``y ∈ [0, 1]^D``, clip repair + fitness-scaled
penalty) from a fresh mean drawn uniformly in the box, until one of the stopping rules fires or
the budget is spent. The host loop (:func:`restart_minimize`) picks each restart's λ, σ0 and
key; inside a restart the generations run as compiled chunks of ``CHUNK`` generations
(``lax.scan`` with the stop test in the carry; generations after a stop are skipped with
``lax.cond``), one compiled program per (fitness, D, padded λ).

Population sizes are static under ``jit``: λ is padded to the next power of two ``λ_pad``;
the padded candidates are sampled and evaluated (they cost compute) but masked: they enter
neither the ranking, the update, the evaluation count nor the best-so-far, and λ itself (with
μ, the weights and the learning rates) is a traced number, so one program serves every λ in
``(λ_pad/2, λ_pad]``. IPOP from λ0 = 6 uses λ_pad = 8, 16, ..., 4096 (10 programs for its 10
runs); BIPOP's small-regime sizes fall in the same set.

Budget: ``max_evaluations`` counts the evaluations actually made (λ per generation, never the
padding), over all restarts. The last generation is cut to the remaining count (only the
first ``remaining`` candidates are evaluated: the total is never exceeded, and it equals the
budget when the budget ends the run); pycma instead finishes the generation that crosses its
``maxfevals`` (``countevals >= maxfevals`` stops it), overshooting by up to λ - 1.
"""

from __future__ import annotations

import functools
import math
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ieho_jax.util.checks import check_int
from ieho_jax.util.errors import ParameterError

from .base import check_box, sanitize_fitness
from .cmaes import cmaes_constants, penalized_fitness

__all__ = [
    "CHUNK",
    "DEFAULT_TOLERANCES",
    "RESTART_ALGORITHMS",
    "STOP_RULES",
    "RestartResult",
    "default_population_size",
    "is_restart_algorithm",
    "make_restart_chunk",
    "padded_size",
    "restart_minimize",
]

#: The restart algorithms by name.
RESTART_ALGORITHMS = ("ipop-cmaes", "bipop-cmaes")
#: Generations per compiled chunk of a restart.
CHUNK = 64
#: Entries of the long best / median history that tolstagnation reads (pycma keeps 2e4).
LONG_HISTORY = 2048
#: The stopping rules, in the order they are tested; index + 1 is the stop code in the carry.
STOP_RULES = ("ftarget", "maxfevals", "maxiter", "tolx", "tolfun", "tolfunhist",
              "tolstagnation", "tolconditioncov", "noeffectaxis", "noeffectcoord",
              "tolupsigma", "tolfacupx", "tolflatfitness")
#: pycma's defaults (``cma.CMAOptions()``); tolx is measured in box-normalised coordinates.
DEFAULT_TOLERANCES = dict(tolx=1e-11, tolfun=1e-11, tolfunhist=1e-12, tolconditioncov=1e14,
                          tolupsigma=1e20, tolfacupx=1e3, tolflatfitness=1)


def is_restart_algorithm(algorithm) -> bool:
    """True for the names of the restart CMA-ES variants (``ipop-cmaes``, ``bipop-cmaes``)."""
    return isinstance(algorithm, str) and algorithm.lower() in RESTART_ALGORITHMS


def restart_variant(algorithm) -> str | None:
    """``"ipop"`` / ``"bipop"`` for the restart CMA-ES names, else None."""
    return algorithm.lower().split("-")[0] if is_restart_algorithm(algorithm) else None


def check_restart_budget(algorithm: str, num_generations, max_evaluations) -> int:
    """``max_evaluations`` of a restart run, checked (``num_generations`` refused)."""
    if num_generations is not None:
        raise ParameterError(f"{algorithm!r} restarts with growing populations: give it "
                             "{max_evaluations} (the total evaluations over all restarts), "
                             "not {num_generations}", "num_generations", "max_evaluations")
    if max_evaluations is None:
        raise ParameterError(f"{algorithm!r} needs {{max_evaluations}} (the total evaluations "
                             "over all restarts)", "max_evaluations")
    return check_int("max_evaluations", max_evaluations, 1)


def generations_of_budget(population_size: int, max_evaluations: int) -> int:
    """``G = max_evaluations // P`` of a fixed-population run given an evaluation budget
    (both already checked ints); a ParameterError when the budget is less than one
    generation."""
    if max_evaluations < population_size:
        raise ParameterError(f"{{max_evaluations}} ({max_evaluations}) is less than one "
                             f"generation of population_size {population_size}",
                             "max_evaluations")
    return max_evaluations // population_size


def default_population_size(num_dims: int) -> int:
    """Hansen's default λ0 = 4 + ⌊3 ln D⌋."""
    return 4 + int(3 * math.log(num_dims))


def padded_size(population_size: int) -> int:
    """The compiled population size: the next power of two >= λ (at least 4)."""
    return max(4, 1 << (int(population_size) - 1).bit_length())


def default_max_iterations(population_size: int, num_dims: int) -> int:
    """pycma's ``maxiter`` default, ``100 + 150 (D + 3)² // sqrt(λ)`` (λ may be pycma's float
    default popsize ``4 + 3 ln D``)."""
    return int(100 + 150 * (num_dims + 3) ** 2 // population_size**0.5)


def tolstagnation(population_size: int, num_dims: int) -> int:
    """pycma's ``tolstagnation`` default, ``int(100 + 100 D^1.5 / λ)`` generations."""
    return int(100 + 100 * num_dims**1.5 / population_size)


class RestartCarry(NamedTuple):
    key: jax.Array  # typed PRNG key
    mean: jax.Array  # (D,) normalised
    sigma: jax.Array  # ()
    cov: jax.Array  # (D, D)
    eigvals: jax.Array  # (D,) eigenvalues of cov (ascending)
    eigvecs: jax.Array  # (D, D) eigenvectors (columns)
    p_sigma: jax.Array  # (D,)
    p_c: jax.Array  # (D,)
    generation: jax.Array  # () int32, generations of this restart
    evaluations: jax.Array  # () int32, evaluations of this restart
    best_solution: jax.Array  # (D,) original coordinates
    best_fitness: jax.Array  # ()
    best_evaluations: jax.Array  # () int32, evaluations when best_fitness was found
    hist: jax.Array  # (H,) newest first: each generation's best fitness (pycma's fit.hist)
    long_best: jax.Array  # (LONG_HISTORY,) every 5th generation's best, newest first
    long_median: jax.Array  # (LONG_HISTORY,) and its median
    long_len: jax.Array  # () int32
    flat: jax.Array  # () int32, consecutive flat-fitness generations
    stop: jax.Array  # () int32, 0 while running, else 1 + index in STOP_RULES


class RestartConsts(NamedTuple):
    """Per-restart numbers, traced (a new λ within the same padded size does not recompile)."""

    lam: jax.Array  # () int32 λ
    weights: jax.Array  # (λ_pad,) positive recombination weights, zero beyond μ
    mu_eff: jax.Array
    c_sigma: jax.Array
    d_sigma: jax.Array
    c_c: jax.Array
    c_1: jax.Array
    c_mu: jax.Array
    chi_n: jax.Array
    sigma0: jax.Array  # this restart's initial σ
    bound_penalty: jax.Array
    max_evaluations: jax.Array  # () int32, this restart's share of the budget (remaining)
    max_iterations: jax.Array  # () int32
    target: jax.Array  # () ftarget (-inf: none)
    tolstagnation: jax.Array  # () int32
    hist_len: jax.Array  # () int32, floor(10 + 30 D / λ)
    tolx: jax.Array
    tolfun: jax.Array
    tolfunhist: jax.Array
    tolconditioncov: jax.Array
    tolupsigma: jax.Array
    tolfacupx: jax.Array
    tolflatfitness: jax.Array  # () int32
    lower: jax.Array  # (D,)
    upper: jax.Array  # (D,)


def make_consts(lam: int, lam_pad: int, d: int, *, sigma0, bound_penalty, max_evaluations,
                max_iterations, target, tolerances, lower, upper, dtype) -> RestartConsts:
    k = cmaes_constants(lam, d)
    w = np.zeros(lam_pad)
    w[: k.mu] = k.weights

    def f(x):
        return jnp.asarray(x, dtype)

    def i(x):
        return jnp.asarray(x, jnp.int32)

    return RestartConsts(
        lam=i(lam), weights=f(w), mu_eff=f(k.mu_eff), c_sigma=f(k.c_sigma),
        d_sigma=f(k.d_sigma), c_c=f(k.c_c), c_1=f(k.c_1), c_mu=f(k.c_mu), chi_n=f(k.chi_n),
        sigma0=f(sigma0), bound_penalty=f(bound_penalty), max_evaluations=i(max_evaluations),
        max_iterations=i(max_iterations), target=f(target),
        tolstagnation=i(tolstagnation(lam, d)), hist_len=i(int(10 + 30 * d / lam)),
        tolx=f(tolerances["tolx"]), tolfun=f(tolerances["tolfun"]),
        tolfunhist=f(tolerances["tolfunhist"]), tolconditioncov=f(tolerances["tolconditioncov"]),
        tolupsigma=f(tolerances["tolupsigma"]), tolfacupx=f(tolerances["tolfacupx"]),
        tolflatfitness=i(tolerances["tolflatfitness"]), lower=f(lower), upper=f(upper))


def hist_size(d: int) -> int:
    """Static length of the short history buffer (pycma's ``10 + 30 D / λ`` for λ >= 2)."""
    return int(10 + 15 * d) + 1


def init_carry(key, mean, c: RestartConsts, d: int) -> RestartCarry:
    dtype = mean.dtype
    lower, upper = c.lower, c.upper
    inf = jnp.asarray(jnp.inf, dtype)
    return RestartCarry(
        key=key, mean=mean, sigma=c.sigma0, cov=jnp.eye(d, dtype=dtype),
        eigvals=jnp.ones((d,), dtype), eigvecs=jnp.eye(d, dtype=dtype),
        p_sigma=jnp.zeros((d,), dtype), p_c=jnp.zeros((d,), dtype),
        generation=jnp.zeros((), jnp.int32), evaluations=jnp.zeros((), jnp.int32),
        best_solution=lower + mean * (upper - lower), best_fitness=inf,
        best_evaluations=jnp.zeros((), jnp.int32),
        hist=jnp.full((hist_size(d),), jnp.nan, dtype),
        long_best=jnp.full((LONG_HISTORY,), jnp.nan, dtype),
        long_median=jnp.full((LONG_HISTORY,), jnp.nan, dtype),
        long_len=jnp.zeros((), jnp.int32), flat=jnp.zeros((), jnp.int32),
        stop=jnp.zeros((), jnp.int32))


def _window_median(values, start, stop):
    """Median of ``values[start:stop]`` (traced bounds, ``stop > start``, no NaN inside)."""
    idx = jnp.arange(values.shape[0])
    ordered = jnp.sort(jnp.where((idx >= start) & (idx < stop), values, jnp.inf))
    n = stop - start
    return 0.5 * (ordered[(n - 1) // 2] + ordered[n // 2])


def stop_flags(s: RestartCarry, c: RestartConsts, sorted_f, d: int):
    """Every stopping rule's test after a generation (pycma's ``_update`` of its stop dict)."""
    dtype = s.mean.dtype
    lam = c.lam
    scale = s.sigma * jnp.sqrt(jnp.diagonal(s.cov))  # per-coordinate σ sqrt(C_ii)
    sqrt_eig = jnp.sqrt(jnp.maximum(s.eigvals, 0.0))
    hist_idx = jnp.arange(s.hist.shape[0])
    hist_n = jnp.minimum(s.generation, c.hist_len)
    in_hist = hist_idx < hist_n
    hist_range = (jnp.max(jnp.where(in_hist, s.hist, -jnp.inf))
                  - jnp.min(jnp.where(in_hist, s.hist, jnp.inf)))
    current_range = sorted_f[lam - 1] - sorted_f[0]
    # tolstagnation (pycma: l = max(tolstagnation / 10, len(histbest) / 10))
    n_long = s.long_len
    ell = jnp.maximum(c.tolstagnation.astype(dtype) / 10.0, n_long.astype(dtype) / 10.0)
    ell_i = ell.astype(jnp.int32)
    cheap = (
        (ell <= s.generation.astype(dtype))
        & (s.generation.astype(dtype) > d * (5 + 100 / lam.astype(dtype)))
        & ((s.evaluations - s.best_evaluations).astype(dtype) / lam.astype(dtype)
           > c.tolstagnation.astype(dtype) / 2)
        & (n_long > 100) & (2 * ell_i < n_long)
    )

    def medians():  # the four medians only when every cheap condition holds
        return ((_window_median(s.long_median, 0, ell_i)
                 >= _window_median(s.long_median, ell_i, 2 * ell_i))
                & (_window_median(s.long_best, 0, ell_i)
                   >= _window_median(s.long_best, ell_i, 2 * ell_i)))

    stagnation = jax.lax.cond(cheap, medians, lambda: jnp.zeros((), bool))
    axis = s.generation % d
    axis_step = 0.1 * s.sigma * sqrt_eig[axis] * s.eigvecs[:, axis]
    flags = [
        s.best_fitness <= c.target,  # ftarget
        s.evaluations >= c.max_evaluations,  # maxfevals (this restart's remaining budget)
        s.generation >= c.max_iterations,  # maxiter
        jnp.all(scale < c.tolx) & jnp.all(jnp.abs(s.sigma * s.p_c) < c.tolx),  # tolx
        (current_range < c.tolfun) & (hist_range < c.tolfun),  # tolfun
        (hist_n > 9) & (hist_range < c.tolfunhist),  # tolfunhist
        stagnation,  # tolstagnation
        sqrt_eig[-1] > jnp.sqrt(c.tolconditioncov) * sqrt_eig[0],  # tolconditioncov
        jnp.all(s.mean == s.mean + axis_step),  # noeffectaxis
        jnp.any(s.mean == s.mean + 0.2 * scale),  # noeffectcoord
        s.sigma / c.sigma0 / jnp.max(sqrt_eig) > c.tolupsigma,  # tolupsigma
        jnp.any(scale > c.sigma0 * c.tolfacupx),  # tolfacupx
        s.flat > c.tolflatfitness,  # tolflatfitness
    ]
    return jnp.stack(flags)


def make_restart_chunk(fitness_fn: Callable, lam_pad: int, d: int,
                       fitness_takes_key: bool = False) -> Callable:
    """``chunk(carry, consts, fitness_args) -> (carry, (evaluations (CHUNK,), best (CHUNK,)))``,
    jitted: up to ``CHUNK`` generations of one restart, frozen once a stopping rule fired.
    With ``fitness_takes_key`` the fitness is ``fitness_fn(key, population, *fitness_args)``
    with a fresh key each generation."""

    def generation(s: RestartCarry, c: RestartConsts, args) -> RestartCarry:
        dtype = s.mean.dtype
        key, k_ask, k_fit = jax.random.split(s.key, 3)
        z = jax.random.normal(k_ask, (lam_pad, d), dtype)
        root = (s.eigvecs * jnp.sqrt(jnp.maximum(
            s.eigvals, jnp.maximum(jnp.max(s.eigvals) * jnp.finfo(dtype).eps,
                                   jnp.finfo(dtype).tiny)))[None]) @ s.eigvecs.T
        steps = z @ root.T
        samples = s.mean[None] + s.sigma * steps
        width = c.upper - c.lower
        population = jnp.clip(c.lower[None] + jnp.clip(samples, 0.0, 1.0) * width[None],
                              c.lower[None], c.upper[None])
        remaining = c.max_evaluations - s.evaluations
        n_active = jnp.minimum(c.lam, remaining)
        active = jnp.arange(lam_pad) < n_active
        fitness = sanitize_fitness(fitness_fn(k_fit, population, *args) if fitness_takes_key
                                   else fitness_fn(population, *args))
        fitness = jnp.where(active, fitness, jnp.inf)
        # best-so-far of this restart (active candidates only)
        i_best = jnp.argmin(fitness)
        improved = fitness[i_best] < s.best_fitness
        evaluations = (s.evaluations + n_active).astype(jnp.int32)
        best_fitness = jnp.where(improved, fitness[i_best], s.best_fitness)
        best_solution = jnp.where(improved, population[i_best], s.best_solution)
        best_evaluations = jnp.where(improved, s.evaluations + i_best.astype(jnp.int32) + 1,
                                     s.best_evaluations).astype(jnp.int32)
        # the update (cmaes.py's, with traced λ, μ, weights)
        ranked = penalized_fitness(fitness, samples, s.sigma, s.cov, c.bound_penalty)
        ranked = jnp.where(active, ranked, jnp.inf)
        order = jnp.argsort(ranked, stable=True)
        y_sorted, z_sorted = steps[order], z[order]
        y_w, z_w = c.weights @ y_sorted, c.weights @ z_sorted
        mean = s.mean + s.sigma * y_w
        ps_scale = jnp.sqrt(c.c_sigma * (2 - c.c_sigma) * c.mu_eff)
        pc_scale = jnp.sqrt(c.c_c * (2 - c.c_c) * c.mu_eff)
        p_sigma = (1 - c.c_sigma) * s.p_sigma + ps_scale * z_w
        norm = jnp.linalg.norm(p_sigma)
        t = (s.generation + 1).astype(dtype)
        h_threshold = (1.4 + 2 / (d + 1)) * c.chi_n
        h_sigma = (norm / jnp.sqrt(1 - (1 - c.c_sigma) ** (2 * t)) < h_threshold).astype(dtype)
        p_c = (1 - c.c_c) * s.p_c + h_sigma * pc_scale * y_w
        delta_h = (1 - h_sigma) * c.c_c * (2 - c.c_c)
        rank_mu = (y_sorted * c.weights[:, None]).T @ y_sorted
        cov = ((1 + c.c_1 * delta_h - c.c_1 - c.c_mu) * s.cov
               + c.c_1 * jnp.outer(p_c, p_c) + c.c_mu * rank_mu)
        cov = 0.5 * (cov + cov.T)
        log_step = jnp.minimum(c.c_sigma / c.d_sigma * (norm / c.chi_n - 1), 1.0)
        sigma = jnp.clip(s.sigma * jnp.exp(log_step), 1e-20, 1e4)
        eigvals, eigvecs = jnp.linalg.eigh(cov)
        # fitness histories (true fitness of the active candidates, sorted)
        sorted_f = jnp.sort(fitness)
        lam = c.lam
        half = lam // 2
        median = jnp.where(lam % 2 == 1, sorted_f[half],
                           0.5 * (sorted_f[jnp.maximum(half - 1, 0)] + sorted_f[half]))
        hist = jnp.roll(s.hist, 1).at[0].set(sorted_f[0])
        generation = s.generation + 1
        record = generation % 5 == 0
        long_best = jnp.where(record, jnp.roll(s.long_best, 1).at[0].set(sorted_f[0]),
                              s.long_best)
        long_median = jnp.where(record, jnp.roll(s.long_median, 1).at[0].set(median),
                                s.long_median)
        long_len = jnp.where(record, jnp.minimum(s.long_len + 1, LONG_HISTORY), s.long_len)
        quartile = (0.75 * lam.astype(dtype)).astype(jnp.int32)
        flat = jnp.where(sorted_f[0] < sorted_f[quartile], 0, s.flat + 1)
        new = RestartCarry(
            key=key, mean=mean, sigma=sigma, cov=cov, eigvals=eigvals, eigvecs=eigvecs,
            p_sigma=p_sigma, p_c=p_c, generation=generation, evaluations=evaluations,
            best_solution=best_solution, best_fitness=best_fitness,
            best_evaluations=best_evaluations, hist=hist, long_best=long_best,
            long_median=long_median, long_len=long_len, flat=flat.astype(jnp.int32),
            stop=s.stop)
        flags = stop_flags(new, c, sorted_f, d)
        code = jnp.where(jnp.any(flags), jnp.argmax(flags) + 1, 0).astype(jnp.int32)
        return new._replace(stop=code)

    def step(carry, _, c, args):
        s = jax.lax.cond(carry.stop == 0, lambda: generation(carry, c, args), lambda: carry)
        return s, (s.evaluations, s.best_fitness)

    @jax.jit
    def chunk(carry, c, args):
        return jax.lax.scan(functools.partial(step, c=c, args=args), carry, None, length=CHUNK)

    return chunk


@functools.lru_cache(maxsize=128)
def _cached_chunk(fitness_fn, lam_pad, d, takes_key):
    return make_restart_chunk(fitness_fn, lam_pad, d, takes_key)


def chunk_fn(fitness_fn, lam_pad: int, d: int, fitness_takes_key: bool = False) -> Callable:
    """The compiled chunk for (fitness, padded λ, D), cached when ``fitness_fn`` hashes."""
    try:
        return _cached_chunk(fitness_fn, lam_pad, d, fitness_takes_key)
    except TypeError:
        return make_restart_chunk(fitness_fn, lam_pad, d, fitness_takes_key)


class RestartResult(NamedTuple):
    """A restart run's result: the first five fields as ``OptimizeResult``'s (``state`` is
    None: there is no single strategy state), then the per-evaluation history and the
    restart log."""

    best_solution: jax.Array  # (D,)
    best_fitness: jax.Array  # ()
    history: jax.Array  # (generations,) best-so-far after each generation, over all restarts
    num_evaluations: jax.Array  # () int, evaluations made (<= max_evaluations)
    state: Any
    evaluation_history: np.ndarray  # (generations, 2): (evaluations so far, best-so-far)
    restarts: list  # one dict per restart: population_size, regime, evaluations, stop, ...


def check_restart_args(variant, max_evaluations, population_size, num_dims, max_restarts):
    if variant not in ("ipop", "bipop"):
        raise ParameterError(f"{{variant}} must be 'ipop' or 'bipop', got {variant!r}",
                             "variant")
    if max_evaluations is None:
        raise ParameterError("restart CMA-ES needs {max_evaluations} (the total number of "
                             "evaluations over all restarts)", "max_evaluations")
    max_evaluations = check_int("max_evaluations", max_evaluations, 1)
    if population_size is None:
        population_size = default_population_size(num_dims)
    population_size = check_int("population_size", population_size, 2)
    max_restarts = check_int("max_restarts", max_restarts, 0)
    return max_evaluations, population_size, max_restarts


def restart_minimize(
    fitness_fn: Callable,
    bounds,
    variant: str = "ipop",
    max_evaluations: int | None = None,
    population_size: int | None = None,
    seed: int = 0,
    key: jax.Array | None = None,
    *,
    sigma0: float = 0.3,
    bound_penalty: float = 1.0,
    target_fitness: float = -math.inf,
    max_restarts: int = 9,
    fitness_args: tuple = (),
    fitness_takes_key: bool = False,
    tolerances: dict | None = None,
    progress: Callable | None = None,
) -> RestartResult:
    """Minimise ``fitness_fn`` over a box with IPOP- or BIPOP-CMA-ES.

    Args:
      fitness_fn: ``(P, D) -> (P,)`` (``fitness_fn(population, *fitness_args)``), jittable.
      bounds: ``(lower, upper)``.
      variant: "ipop" (λ doubles at every restart) or "bipop" (Hansen 2009's two regimes).
      max_evaluations: the total evaluations over all restarts (required).
      population_size: the first run's λ0 (default ``4 + ⌊3 ln D⌋``).
      seed: the run's randomness (one run); key: a typed or raw key used instead of seed.
      sigma0: the first run's σ in box-normalised coordinates (fraction of the box width).
      bound_penalty: as CMA-ES's (docs/model.md#cma_es).
      target_fitness: stop everything once the best-so-far is <= this (pycma's ftarget).
      max_restarts: restarts after the first run (pycma's ``restarts=9``; BIPOP counts only
        large-regime runs, as pycma).
      fitness_args: extra traced arguments of the fitness (new values never recompile).
      fitness_takes_key: call ``fitness_fn(key, population, *fitness_args)`` with a fresh
        key per generation (noisy fitness).
      progress: None or ``progress(evaluations, max_evaluations, best_fitness)``, called
        after every compiled chunk.
      tolerances: overrides of :data:`DEFAULT_TOLERANCES`.

    Returns:
      :class:`RestartResult`.
    """
    lower, upper = check_box(bounds)
    d = int(lower.shape[0])
    max_evaluations, lam0, max_restarts = check_restart_args(
        variant, max_evaluations, population_size, d, max_restarts)
    tol = dict(DEFAULT_TOLERANCES)
    unknown = sorted(set(tolerances or {}) - set(tol))
    if unknown:
        raise ParameterError(f"{{tolerances}} has no rule(s) {unknown}; known: {sorted(tol)}",
                             "tolerances")
    tol.update(tolerances or {})
    if not 0 < float(sigma0) <= 1:
        raise ParameterError(f"{{sigma0}} must be in (0, 1] (a fraction of the box width), "
                             f"got {sigma0}", "sigma0")
    if key is None:
        key = jax.random.key(check_int("seed", seed, 0))
    elif not jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        key = jax.random.wrap_key_data(key)
    dtype = lower.dtype
    rng = np.random.default_rng(np.asarray(jax.random.key_data(key)).astype(np.uint32))
    # pycma evaluates maxiter once, for the first run, with its popsize expression (the float
    # 4 + 3 ln D for the default λ0), and keeps that value for every later run; the default λ0
    # given explicitly (as a config records it) gets the same value, so a rerun is identical
    default = lam0 == default_population_size(d)
    max_iter0 = default_max_iterations(4 + 3 * math.log(d) if default else lam0, d)
    total = 0
    best_f, best_x = math.inf, np.asarray(lower + 0.5 * (upper - lower))
    evals_hist, best_hist, log = [], [], []
    small_evals, large_evals = [], []
    irun, runs_with_small = 0, 0
    while True:
        regime, sigma, lam, max_iter = "ipop", float(sigma0), lam0 * 2**irun, max_iter0
        if variant == "bipop":
            if irun == 0:
                regime, lam = "first", lam0
            elif sum(small_evals) < max(1, sum(large_evals)):
                regime = "small"
                runs_with_small += 1
                sigma = float(sigma0) * 0.01 ** rng.uniform()
                multiplier = 2 ** (irun - runs_with_small)
                lam = max(2, int(lam0 * multiplier ** (rng.uniform() ** 2)))
                max_iter = int(min(max_iter0, 0.5 * sum(large_evals) / lam))
            else:
                regime = "large"
                lam = lam0 * 2 ** (irun - runs_with_small)
        lam_pad = padded_size(lam)
        key, k_run, k_mean = jax.random.split(key, 3)
        mean = jax.random.uniform(k_mean, (d,), dtype)
        consts = make_consts(lam, lam_pad, d, sigma0=sigma, bound_penalty=bound_penalty,
                             max_evaluations=max_evaluations - total, max_iterations=max_iter,
                             target=target_fitness, tolerances=tol, lower=lower, upper=upper,
                             dtype=dtype)
        chunk = chunk_fn(fitness_fn, lam_pad, d, fitness_takes_key)
        carry = init_carry(k_run, mean, consts, d)
        done = 0  # this restart's evaluations before the chunk
        while True:
            carry, (ev, bf) = chunk(carry, consts, tuple(fitness_args))
            ev, bf = np.asarray(ev), np.asarray(bf)
            ran = ev > np.concatenate([[done], ev[:-1]])  # generations that ran
            for e, b in zip(ev[ran], bf[ran]):
                evals_hist.append(total + int(e))
                best_hist.append(min(best_f, float(b)))
            done = int(ev[-1])
            if progress is not None:
                progress(total + done, max_evaluations, min(best_f, float(carry.best_fitness)))
            if int(carry.stop):
                break
        used = int(carry.evaluations)
        stop = STOP_RULES[int(carry.stop) - 1]
        if float(carry.best_fitness) < best_f:
            best_f, best_x = float(carry.best_fitness), np.asarray(carry.best_solution)
        total += used
        log.append(dict(population_size=int(lam), compiled_size=lam_pad, regime=regime,
                        sigma0=sigma, max_iterations=int(max_iter), evaluations=used,
                        generations=int(carry.generation), stop=stop,
                        best_fitness=float(carry.best_fitness)))
        if variant == "bipop":
            (large_evals if regime == "large" else small_evals).append(used)
        irun += 1
        if (irun - runs_with_small > max_restarts or total >= max_evaluations
                or best_f <= target_fitness):
            break
    history = np.asarray(best_hist, dtype=np.asarray(lower).dtype)
    return RestartResult(
        best_solution=jnp.asarray(best_x), best_fitness=jnp.asarray(best_f, dtype),
        history=jnp.asarray(history), num_evaluations=jnp.asarray(total),
        state=None,
        evaluation_history=np.stack([np.asarray(evals_hist, float), history], axis=1)
        if evals_hist else np.zeros((0, 2)),
        restarts=log)



#: Numeric hyper-parameters and options of the restart algorithms in ``minimize``.
RESTART_OPTIONS = ("sigma0", "bound_penalty", "target_fitness", "max_restarts", "tolerances")


def minimize_restart(fitness_fn, bounds, algorithm: str, population_size, seed, key,
                     hyperparams: dict) -> RestartResult:
    """``minimize`` for "ipop-cmaes" / "bipop-cmaes": one :func:`restart_minimize` per seed
    (several seeds run one after the other; the results get a leading axis ``S``, histories
    padded with their last value to the longest)."""
    from .run import resolve_keys

    hp = dict(hyperparams)
    max_evaluations = hp.pop("max_evaluations", None)
    unknown = sorted(set(hp) - set(RESTART_OPTIONS))
    if unknown:
        raise ValueError(f"{algorithm} has no hyper-parameter {', '.join(unknown)}; its "
                         f"hyper-parameters and options are {list(RESTART_OPTIONS)}")
    variant = restart_variant(algorithm)
    lower, upper = check_box(bounds)
    check_restart_args(variant, max_evaluations, population_size, int(lower.shape[0]),
                       hp.get("max_restarts", 9))
    keys, batched = resolve_keys(seed, key)
    runs = [restart_minimize(fitness_fn, (lower, upper), variant, max_evaluations,
                             population_size, key=k, **hp)
            for k in (keys if batched else [keys])]
    if not batched:
        return runs[0]
    length = max(len(r.history) for r in runs)
    history = np.stack([np.pad(np.asarray(r.history), (0, length - len(r.history)), mode="edge")
                        for r in runs])
    return RestartResult(
        best_solution=jnp.stack([r.best_solution for r in runs]),
        best_fitness=jnp.stack([r.best_fitness for r in runs]),
        history=jnp.asarray(history),
        num_evaluations=jnp.stack([r.num_evaluations for r in runs]),
        state=None,
        evaluation_history=[r.evaluation_history for r in runs],
        restarts=[r.restarts for r in runs])
