"""A user optimiser registered when this module is imported: the executor tests pass it in
``imports=``, so each worker process imports it before it rebuilds a batch."""

from ieho_jax import register_optimizer
from ieho_jax.optimizers.pso import make_pso


def make_pso_twin(population_size: int = 8, num_dims: int = 3, *, num_generations: int = 2):
    """PSO under another name (its runs equal PSO's)."""
    return make_pso(population_size, num_dims, num_generations=num_generations)


register_optimizer("pso_twin", make_pso_twin, replace=True)
