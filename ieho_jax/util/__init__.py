"""Utilities that import nothing else from ieho_jax: checks, JSON, files, progress, keys."""
