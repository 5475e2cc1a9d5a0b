"""CMA-ES, (μ/μ_w, λ) with the default strategy parameters of Hansen's tutorial
(docs/model.md#cma_es).

Hansen, "The CMA Evolution Strategy: A Tutorial", arXiv:1604.00772 (2016), Appendix A and
Table 1, with ``λ = P``, ``μ = ⌊λ/2⌋`` and the classic positive recombination weights only::

    w_i = ln((λ+1)/2) - ln i  (i = 1..μ, normalised to sum 1),   μ_eff = 1 / Σ w_i²
    c_σ = (μ_eff + 2) / (n + μ_eff + 5)
    d_σ = 1 + 2 max(0, sqrt((μ_eff - 1)/(n + 1)) - 1) + c_σ
    c_c = (4 + μ_eff/n) / (n + 4 + 2 μ_eff/n)
    c_1 = 2 / ((n + 1.3)² + μ_eff)
    c_μ = min(1 - c_1, 2 (μ_eff - 2 + 1/μ_eff) / ((n + 2)² + μ_eff))
    E||N(0, I)|| ≈ sqrt(n) (1 - 1/(4n) + 1/(21n²))

The tutorial's negative weights for ``i > μ`` (active CMA) are not used: they need the extra
``α``-rescaling of the weights and a per-sample renormalisation of the rank-μ term, and the
reference the project names, "(μ/μ_w, λ)-CMA-ES", is the positive-weight algorithm (pycma runs it
with ``CMA_active=False``). With positive weights only, ``Σ w_i = 1`` and the covariance decay
factor is ``1 - c_1 - c_μ (+ c_1 δ(h_σ))``.

The search runs in coordinates normalised to the box, ``x = lower + y (upper - lower)`` with
``y ∈ [0, 1]^D``; the initial mean is the box centre ``y = 0.5``, ``σ = sigma0`` (0.3), ``C = I``,
``p_σ = p_c = 0``. One update (the ``t``-th, ``t >= 1``, done in ``ask`` from what generation
``t - 1`` evaluated; m, σ, C are the distribution that sampled it, ``z_k`` its standard normals
and ``y_k = C^{1/2} z_k`` its steps, so the samples were ``m + σ y_k``)::

    rank the samples by f(x(clip(m + σ y_k))) + penalty_k (NaN/inf last)
    y_w  = Σ_{i<=μ} w_i y_{i:λ},   z_w = Σ_{i<=μ} w_i z_{i:λ}  (= C^{-1/2} y_w)
    m    = m + σ y_w                                                     (c_m = 1)
    p_σ  = (1 - c_σ) p_σ + sqrt(c_σ (2 - c_σ) μ_eff) z_w
    h_σ  = [ ||p_σ|| / sqrt(1 - (1 - c_σ)^{2t}) < (1.4 + 2/(n+1)) E||N(0, I)|| ]
    p_c  = (1 - c_c) p_c + h_σ sqrt(c_c (2 - c_c) μ_eff) y_w
    C    = (1 + c_1 (1 - h_σ) c_c (2 - c_c) - c_1 - c_μ) C + c_1 p_c p_cᵀ
           + c_μ Σ_{i<=μ} w_i y_{i:λ} y_{i:λ}ᵀ
    σ    = σ exp(min(1, (c_σ / d_σ) (||p_σ|| / E||N(0, I)|| - 1)))

Sampling uses the symmetric root ``C^{1/2} = B diag(sqrt(λ_j)) Bᵀ`` from ``jnp.linalg.eigh``
(every generation) rather than the tutorial's ``B D``: the same distribution (``Bᵀ z`` is again
standard normal) and ``C^{-1/2} y_w = z_w`` exactly, but the symmetric root is unique and
continuous in ``C``, so a run does not depend on the arbitrary signs and order of the
eigenvectors ``eigh`` returns (which can flip under tiny rounding differences, e.g. between a
vmapped and a single run, and would then change the whole sample); rounding differences stay
rounding-sized. Numerical safety: ``C`` is symmetrised after each update, the
eigenvalues are floored at ``eps · λ_max`` before the square root, ``|Δ ln σ| <= 1`` per
generation (as pycma) and ``σ`` is kept in ``[1e-20, 1e4]``.

Bounds (the repair + penalty of docs/model.md#cma_es): the candidates asked for (and
evaluated) are the repaired, in-box points ``x(clip(m + σ y_k, 0, 1))``; the best-so-far is
therefore always an in-box point with its true fitness. For the update only, each sample's true
fitness gets::

    penalty_k = bound_penalty · IQR(f) · ||y_k^unrepaired - clip(...)||² / (σ² mean(diag C))

i.e. a sample one (average) sampling standard deviation outside the box costs ``bound_penalty``
times the inter-quartile range of the generation's finite fitness values (floored at
``1e-6 max(1, |median|)`` when the IQR is 0). Scaling by the fitness spread makes the penalty
invariant to the scale of ``f`` and keeps it commensurate with the fitness differences that
decide the ranking (pycma's ``BoundPenalty`` sets its initial weight the same way, ``2 Δf /
(σ² Σ C_ii)``, and then adapts it). The update uses the unrepaired steps ``y_k``, so the
distribution is not biased by the clipping; a mean that drifts out of the box is pulled back by
the penalty.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ieho_jax.util.checks import float_dtype

from .base import (
    DEFAULT_NUM_GENERATIONS,
    DEFAULT_POPULATION_SIZE,
    Range,
    Strategy,
    check_bounds,
    check_sizes,
    clip,
    sanitize_fitness,
    scalar,
)

SIGMA_MIN, SIGMA_MAX = 1e-20, 1e4  # σ stays finite and positive (normalised coordinates)
MAX_DELTA_LOG_SIGMA = 1.0  # at most a factor e per generation (pycma's max_delta_log_sigma)
IQR_FLOOR = 1e-6  # relative spread used when the fitness IQR is 0 (e.g. a plateau)


CMAES_RANGES = {
    # the initial step in coordinates normalised to the box [0, 1]^D: beyond 1 it samples
    # mostly outside the box
    "sigma0": Range(0.0, 1.0, lo_open=True, why="a fraction of the box width"),
    "bound_penalty": Range(0.0, why="a penalty weight for out-of-box samples"),
}


class CMAESParams(NamedTuple):
    """CMA-ES's numeric hyper-parameters; their meaningful ranges are :data:`CMAES_RANGES`."""


    sigma0: jax.Array  # () initial step size in normalised coordinates (0.3)
    bound_penalty: jax.Array  # () penalty coefficient for out-of-box samples (1.0)


class CMAESState(NamedTuple):
    population: jax.Array  # (P, D) last asked candidates, repaired into the box (evaluated)
    noise: jax.Array  # (P, D) their standard normals z_k
    steps: jax.Array  # (P, D) their unrepaired steps y_k = C^{1/2} z_k (normalised coords)
    fitness: jax.Array  # (P,) true fitness of the last told population (+inf before)
    mean: jax.Array  # (D,) m, normalised coordinates
    sigma: jax.Array  # () σ
    cov: jax.Array  # (D, D) C
    p_sigma: jax.Array  # (D,) conjugate evolution path p_σ
    p_c: jax.Array  # (D,) evolution path p_c
    best_solution: jax.Array  # (D,) best-so-far, in the box, original coords (by the run)
    best_fitness: jax.Array  # () its true fitness (written by the run)
    generation: jax.Array  # () int32, generations told so far (written by the run)
    lower: jax.Array  # (D,)
    upper: jax.Array  # (D,)


class CMAESConstants(NamedTuple):
    """The tutorial's default strategy parameters for λ and n (Python / NumPy float64)."""

    mu: int
    weights: np.ndarray  # (μ,) positive, sum 1
    mu_eff: float
    c_sigma: float
    d_sigma: float
    c_c: float
    c_1: float
    c_mu: float
    chi_n: float  # E||N(0, I)||


def cmaes_constants(population_size: int, num_dims: int) -> CMAESConstants:
    """Default strategy parameters of Hansen's tutorial for ``λ = population_size``, ``n``."""
    lam, n = population_size, num_dims
    mu = lam // 2
    w = math.log((lam + 1) / 2) - np.log(np.arange(1, mu + 1, dtype=np.float64))
    w = w / w.sum()
    mu_eff = float(1.0 / np.sum(w**2))
    c_sigma = (mu_eff + 2) / (n + mu_eff + 5)
    d_sigma = 1 + 2 * max(0.0, math.sqrt((mu_eff - 1) / (n + 1)) - 1) + c_sigma
    c_c = (4 + mu_eff / n) / (n + 4 + 2 * mu_eff / n)
    alpha_cov = 2.0
    c_1 = alpha_cov / ((n + 1.3) ** 2 + mu_eff)
    c_mu = min(1 - c_1, alpha_cov * (mu_eff - 2 + 1 / mu_eff)
               / ((n + 2) ** 2 + alpha_cov * mu_eff / 2))
    chi_n = math.sqrt(n) * (1 - 1 / (4 * n) + 1 / (21 * n**2))
    return CMAESConstants(mu=mu, weights=w, mu_eff=mu_eff, c_sigma=c_sigma, d_sigma=d_sigma,
                          c_c=c_c, c_1=c_1, c_mu=c_mu, chi_n=chi_n)


def sample_noise(key, population_size: int, num_dims: int, dtype=None) -> jax.Array:
    """The draws of one generation: standard normals ``z`` of shape ``(P, D)``."""
    return jax.random.normal(key, (population_size, num_dims), dtype=dtype or float_dtype())


def sqrt_cov(cov):
    """Symmetric root ``B diag(sqrt(max(λ_j, eps λ_max))) Bᵀ`` of ``(D, D)`` ``cov``."""
    vals, vecs = jnp.linalg.eigh(cov)
    info = jnp.finfo(cov.dtype)
    floor = jnp.maximum(jnp.max(vals) * info.eps, info.tiny)
    return (vecs * jnp.sqrt(jnp.maximum(vals, floor))[None]) @ vecs.T


def penalized_fitness(fitness, samples, sigma, cov, coef):
    """Fitness for the ranking: ``f + coef IQR(f) ||y - clip(y)||² / (σ² mean diag C)``.

    ``fitness (P,)`` true (sanitised) fitness, ``samples (P, D)`` unrepaired normalised samples;
    NaN and ±inf results are +inf (they sort last).
    """
    repaired = jnp.clip(samples, 0.0, 1.0)
    dist2 = jnp.sum((samples - repaired) ** 2, axis=-1)
    finite = jnp.where(jnp.isfinite(fitness), fitness, jnp.nan)
    q25, q50, q75 = jnp.nanquantile(finite, jnp.array([0.25, 0.5, 0.75], fitness.dtype))
    iqr = q75 - q25
    floor = jnp.where(jnp.isfinite(q50), IQR_FLOOR * jnp.maximum(1.0, jnp.abs(q50)), 1.0)
    spread = jnp.where(iqr > 0, iqr, floor)  # iqr is NaN when nothing is finite
    variance = sigma**2 * jnp.mean(jnp.diagonal(cov))
    penalty = jnp.where(dist2 > 0, coef * spread * (dist2 / variance), 0.0)
    return sanitize_fitness(fitness + penalty)


def make_cmaes(
    population_size: int = DEFAULT_POPULATION_SIZE, num_dims: int = 3, *,
    num_generations: int = DEFAULT_NUM_GENERATIONS,
) -> Strategy:
    """Build (μ/μ_w, λ)-CMA-ES in box-normalised coordinates for static sizes.

    Args:
      population_size: λ = P, candidates per generation (>= 2; μ = ⌊P/2⌋). Hansen's default
        for n dimensions is ``4 + ⌊3 ln n⌋``; larger populations help on multimodal problems.
      num_dims: n = D.
      num_generations: G (unused by CMA-ES; accepted for a uniform interface).

    Returns:
      A ``Strategy`` whose params are ``CMAESParams(sigma0, bound_penalty)`` (defaults 0.3, 1).
      The strategy parameters (weights, learning rates) depend on P and D only and are fixed
      at build time (:func:`cmaes_constants`).
    """
    p, d, num_generations = check_sizes(population_size, num_dims, num_generations)
    k = cmaes_constants(p, d)
    default_params = CMAESParams(sigma0=scalar(0.3), bound_penalty=scalar(1.0))
    h_threshold = (1.4 + 2 / (d + 1)) * k.chi_n
    ps_scale = math.sqrt(k.c_sigma * (2 - k.c_sigma) * k.mu_eff)
    pc_scale = math.sqrt(k.c_c * (2 - k.c_c) * k.mu_eff)

    def init(key, lower, upper, params) -> CMAESState:
        del key  # generation 0's sample is drawn by ask from its own key
        lower, upper = check_bounds(lower, upper, d)
        dtype = lower.dtype
        zeros = jnp.zeros((p, d), dtype)
        mean = jnp.full((d,), 0.5, dtype)
        return CMAESState(
            population=clip(lower + mean * (upper - lower), lower, upper)[None].repeat(p, 0),
            noise=zeros,
            steps=zeros,
            fitness=jnp.full((p,), jnp.inf, dtype),
            mean=mean,
            sigma=jnp.asarray(params.sigma0, dtype),
            cov=jnp.eye(d, dtype=dtype),
            p_sigma=jnp.zeros((d,), dtype),
            p_c=jnp.zeros((d,), dtype),
            best_solution=lower + mean * (upper - lower),
            best_fitness=jnp.full((), jnp.inf, dtype),
            generation=jnp.zeros((), jnp.int32),
            lower=lower,
            upper=upper,
        )

    def update(state: CMAESState, params):
        """The t-th update of (m, σ, C, p_σ, p_c) and the new ``C^{1/2}``."""
        dtype = state.mean.dtype
        samples = state.mean[None] + state.sigma * state.steps
        ranked = penalized_fitness(state.fitness, samples, state.sigma, state.cov,
                                   params.bound_penalty)
        order = jnp.argsort(ranked, stable=True)[: k.mu]
        w = jnp.asarray(k.weights, dtype)
        y_sel, z_sel = state.steps[order], state.noise[order]
        y_w, z_w = w @ y_sel, w @ z_sel
        mean = state.mean + state.sigma * y_w
        p_sigma = (1 - k.c_sigma) * state.p_sigma + ps_scale * z_w
        norm = jnp.linalg.norm(p_sigma)
        t = jnp.maximum(state.generation, 1).astype(dtype)
        h_sigma = (norm / jnp.sqrt(1 - (1 - k.c_sigma) ** (2 * t)) < h_threshold).astype(dtype)
        p_c = (1 - k.c_c) * state.p_c + h_sigma * pc_scale * y_w
        delta_h = (1 - h_sigma) * k.c_c * (2 - k.c_c)
        rank_mu = (y_sel * w[:, None]).T @ y_sel
        cov = ((1 + k.c_1 * delta_h - k.c_1 - k.c_mu) * state.cov
               + k.c_1 * jnp.outer(p_c, p_c) + k.c_mu * rank_mu)
        cov = 0.5 * (cov + cov.T)
        log_step = jnp.minimum(k.c_sigma / k.d_sigma * (norm / k.chi_n - 1), MAX_DELTA_LOG_SIGMA)
        sigma = jnp.clip(state.sigma * jnp.exp(log_step), SIGMA_MIN, SIGMA_MAX)
        return mean, sigma, cov, p_sigma, p_c, sqrt_cov(cov)

    def ask(key, state: CMAESState, params):
        # No population before the first sample: generation 0 (nothing told yet) samples the
        # initial distribution, every later one the t-th update's (so initial is None)
        z = sample_noise(key, p, d, state.mean.dtype)

        def first():  # generation 0: the initial distribution (C = I)
            return (state.mean, state.sigma, state.cov, state.p_sigma, state.p_c,
                    jnp.eye(d, dtype=state.mean.dtype))

        mean, sigma, cov, p_sigma, p_c, root = jax.lax.cond(
            state.generation == 0, first, lambda: update(state, params)
        )
        steps = z @ root.T  # row k = C^{1/2} z_k
        repaired = jnp.clip(mean[None] + sigma * steps, 0.0, 1.0)
        width = state.upper - state.lower
        population = clip(state.lower[None] + repaired * width[None], state.lower, state.upper)
        return population, state._replace(
            population=population, noise=z, steps=steps, mean=mean, sigma=sigma, cov=cov,
            p_sigma=p_sigma, p_c=p_c,
        )

    def tell(population, fitness, state: CMAESState, params) -> CMAESState:
        del params
        return state._replace(population=population, fitness=fitness)

    return Strategy("cmaes", p, d, num_generations, default_params, init, ask, tell,
                    param_ranges=CMAES_RANGES)
