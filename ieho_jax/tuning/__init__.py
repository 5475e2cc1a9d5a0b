"""Whole tuning runs: the run engine, :func:`tune`, :func:`compare`, :func:`sweep`, checkpoints
and the summary statistics of comparisons. Nothing here prints or writes files except the
sweep's JSON-lines stream and checkpoints (the report layer and the CLI do the rest)."""

from ieho_jax.tuning.compare import (
    CompareSetup,
    check_algorithms,
    compare,
    prepare_compare,
    run_compare,
    simulate_config,
    upgrade_compare_config,
)
from ieho_jax.tuning.engine import chunk_sizes, compile_count
from ieho_jax.tuning.stats import representative_seed, summarize
from ieho_jax.tuning.sweep import prepare_sweep, read_records, run_sweep, sweep
from ieho_jax.tuning.tune import TuneResult, tune

__all__ = [
    "CompareSetup",
    "TuneResult",
    "check_algorithms",
    "chunk_sizes",
    "compare",
    "compile_count",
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
    "upgrade_compare_config",
]
