"""ieho_jax: JAX-vectorised batch tuning of super-twisting sliding-mode controllers."""
