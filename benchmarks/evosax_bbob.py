"""evosax strategies through ``ieho_jax.optimizers.from_evosax`` on COCO's BBOB functions.

    python benchmarks/evosax_bbob.py --dims 5 10 --functions 1 2 8 10 15 21 \\
        --instances 1 2 3 --budget-multiplier 1e3 --population 20

registers ``from_evosax(name)`` under ``evosax-<name in lower case>`` for each of
:data:`STRATEGIES` (``--strategies`` to choose) and runs ``benchmarks/bbob.py`` on them and on
the built-in ``cmaes`` (the baseline), with every other flag passed to it (same setup, outputs
and resumable cells; ``--out`` defaults to ``benchmarks/out/evosax_bbob``). Used to pick the
adapter's best strategy for the full BBOB rerun.
"""

from __future__ import annotations

import argparse
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))

#: The evosax strategies compared by default (distribution- and population-based).
STRATEGIES = ("CMA_ES", "Sep_CMA_ES", "LM_MA_ES", "SNES", "xNES", "DifferentialEvolution", "PSO")


def register(strategies) -> list[str]:
    """Register ``from_evosax(name)`` for each strategy; return the labels."""
    from ieho_jax.optimizers import from_evosax, register_optimizer

    labels = []
    for name in strategies:
        factory = from_evosax(name)
        register_optimizer(factory.__name__, factory, replace=True)
        labels.append(factory.__name__)
    return labels


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0], add_help=False)
    parser.add_argument("--strategies", nargs="+", default=list(STRATEGIES))
    parser.add_argument("--no-baseline", action="store_true",
                        help="leave the built-in cmaes out")
    args, rest = parser.parse_known_args(argv)
    labels = register(args.strategies)
    if not args.no_baseline:
        labels.append("cmaes")
    if "--out" not in rest:
        rest += ["--out", os.path.join("benchmarks", "out", "evosax_bbob")]
    sys.path.insert(0, HERE)
    import bbob

    return bbob.main(rest + ["--algorithms", *labels])


if __name__ == "__main__":
    main()
