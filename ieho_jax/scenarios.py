"""Reference trajectories and start states (MODEL.md §7), a registry by name."""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax.numpy as jnp


class Scenario(NamedTuple):
    """A reference x_d(t), y_d(t) with its velocity, and the robot's start pose (at rest)."""

    name: str
    reference: Callable  # t -> (x_d, y_d, x_d_dot, y_d_dot), m and m/s
    start: tuple[float, float, float]  # (x, y, psi), m, m, rad
    description: str


def _fixed_point(t):
    z = jnp.zeros_like(t)
    return z + 2.0, z + 2.0, z, z


def _circle(t):
    w = 0.1
    return jnp.cos(w * t), jnp.sin(w * t), -w * jnp.sin(w * t), w * jnp.cos(w * t)


def _figure_eight(t):
    return (
        1.5 * jnp.sin(0.1 * t),
        0.75 * jnp.sin(0.2 * t),
        0.15 * jnp.cos(0.1 * t),
        0.15 * jnp.cos(0.2 * t),
    )


SCENARIOS: dict[str, Scenario] = {
    "fixed_point": Scenario(
        "fixed_point", _fixed_point, (0.0, 0.0, 0.0), "reach the point (2, 2) m (paper §6.1)"
    ),
    "scenario1": Scenario(
        "scenario1",
        _circle,
        (0.28, -0.23, 0.0),
        "unit circle x_d = cos(0.1 t), y_d = sin(0.1 t)",
    ),
    "scenario2": Scenario(
        "scenario2",
        _figure_eight,
        (-0.25, -0.27, 0.0),
        "figure-eight x_d = 1.5 sin(0.1 t), y_d = 0.75 sin(0.2 t)",
    ),
}


def get_scenario(name: str) -> Scenario:
    """Look a scenario up by name; a clear error lists the valid names."""
    if not isinstance(name, str) or name not in SCENARIOS:
        raise ValueError(
            f"unknown scenario {name!r}; choose one of {', '.join(sorted(SCENARIOS))}"
        )
    return SCENARIOS[name]
