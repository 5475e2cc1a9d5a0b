"""Shared test settings: loud broadcasting errors (STYLE.md, diffrax habit)."""

import jax

jax.config.update("jax_numpy_rank_promotion", "raise")

TABLE4 = {
    "IEHO": (23.740, 16.843, 4.889e-4),
    "EHO": (4.759, 3.791, 0.416),
    "GWO": (4.062, 2.845, 0.0037),
    "PSO": (4.719, 2.829, 0.0033),
}
