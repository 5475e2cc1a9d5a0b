"""The IEHO + gradient hybrid ("ieho+adam"): a composition of two runs.

Phase 1 is a metaheuristic run (IEHO by default) with ``P`` elephants for
``G1 = hybrid_fraction * G`` generations on the exact fitness; phase 2 is a gradient run
(:func:`~ieho_jax.optimizers.gradient.make_gradient_run`) started from ``refine_top_k``
points of phase 1 (its best-so-far and the best of its last population) for the steps that
the remaining ``P * (G - G1)`` forward-equivalents buy. The tuning engine runs both phases
with the same run protocol and keeps phase 1's best unless a refined candidate is better on
the exact fitness. Nothing here is specific to the rollout.
"""

from __future__ import annotations

import numpy as np

FIRST = "ieho"  # the metaheuristic of phase 1


def refine_budget(population_size: int, num_generations: int, hybrid_fraction: float,
                  refine_top_k: int, grad_cost: float) -> tuple[int, int]:
    """(IEHO generations G1, gradient steps) splitting ``P * G`` forward-equivalents."""
    g1 = min(num_generations - 1, max(1, round(hybrid_fraction * num_generations)))
    left = population_size * (num_generations - g1) - refine_top_k  # minus the exact re-score
    steps = max(1, int(left // (refine_top_k * grad_cost)))
    return g1, steps


def refine_starts(state, k: int) -> np.ndarray:
    """(k, D) starting points of phase 2: phase 1's best-so-far, then its best k − 1."""
    order = np.argsort(np.asarray(state.fitness))
    return np.concatenate([np.asarray(state.best_solution)[None],
                           np.asarray(state.population)[order[: k - 1]]])
