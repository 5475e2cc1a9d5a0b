"""Whole tuning runs: :func:`tune`, :func:`compare`, :func:`sweep` (on the run engine of
:mod:`ieho_jax.tuning.engine`), their shared :class:`Budget`, checkpoints, and the summary
statistics of comparisons. Nothing here prints or writes files except the sweep's JSON-lines
stream and checkpoints (the report layer and the CLI do the rest)."""

from ieho_jax.tuning import compat  # noqa: F401  (reads files of earlier versions)
from ieho_jax.tuning.budget import Budget
from ieho_jax.tuning.compare import (
    CompareSetup,
    compare,
    prepare_compare,
    run_compare,
    simulate_config,
)
from ieho_jax.tuning.pareto import ParetoResult
from ieho_jax.tuning.stats import representative_seed, summarize
from ieho_jax.tuning.sweep import SweepError, prepare_sweep, read_records, run_sweep, sweep
from ieho_jax.tuning.tune import TuneResult, tune

__all__ = [
    "Budget",
    "CompareSetup",
    "ParetoResult",
    "SweepError",
    "TuneResult",
    "compare",
    "prepare_compare",
    "prepare_sweep",
    "read_records",
    "representative_seed",
    "run_compare",
    "run_sweep",
    "simulate_config",
    "summarize",
    "sweep",
    "tune",
]
