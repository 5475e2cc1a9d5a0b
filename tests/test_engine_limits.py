"""Generation counts: chunking without an O(G) loop, and counts refused before compiling."""

import pytest
from compile_events import compiles

from ieho_jax import tune
from ieho_jax.tuning import engine


def _chunk_sizes_by_divisors(g, target=10):  # the earlier O(G) definition, as the reference
    if g <= target:
        return (1,) * g
    divisors = [d for d in range(1, g + 1) if g % d == 0 and 5 <= g // d <= 20]
    if divisors:
        d = min(divisors, key=lambda d: (abs(g // d - target), d))
        return (d,) * (g // d)
    c = -(-g // target)
    return (c,) * (g // c) + ((g % c,) if g % c else ())


def test_chunk_sizes_equal_the_divisor_definition():
    for g in range(1, 600):
        assert engine.chunk_sizes(g) == _chunk_sizes_by_divisors(g), g


def test_huge_generation_counts_chunk_at_once_and_are_refused():
    chunks = engine.chunk_sizes(99_999_999_999)  # returned at once (it used to loop 1e11 times)
    assert sum(chunks) == 99_999_999_999 and len(chunks) == 9
    before = compiles()
    with pytest.raises(ValueError, match="exceeds 2,147,483,647"):
        tune("pso", population_size=8, num_generations=99_999_999_999, T=1.0, dt=0.02)
    with pytest.raises(ValueError, match="history of 2,000,000,000 generations"):
        engine.check_generations(2_000_000_000, seeds=64)  # 1.5 TB of history
    assert compiles() == before
