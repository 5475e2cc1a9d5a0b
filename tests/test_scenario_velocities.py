"""A scenario whose velocities disagree with its positions is told once (issue 27: a flipped
sign of x_d_dot raised a fitness from 0.125 to 6.68 silently); the built-in ones are silent.

Checks only: the reference runs on 192 times, nothing is tuned."""

import warnings

import jax.numpy as jnp
import pytest

from ieho_jax.physics import Scenario
from ieho_jax.physics.scenarios import SCENARIOS, _check_velocities, check_scenario


def _circle(t):
    w = 0.1
    return jnp.cos(w * t), jnp.sin(w * t), -w * jnp.sin(w * t), w * jnp.cos(w * t)


def _flipped(t):  # the sign of x_d_dot flipped
    x, y, xd, yd = _circle(t)
    return x, y, -xd, yd


def _degrees(t):  # the velocity in the wrong unit: cm/s
    x, y, xd, yd = _circle(t)
    return x, y, 100.0 * xd, 100.0 * yd


def _numbers(t):  # plain numbers, a point at rest: broadcast, nothing to compare
    return 1.0, 1.0, 0.0, 0.0


def _moving_without_velocity(t):
    return 0.2 * t, jnp.zeros_like(t), jnp.zeros_like(t), jnp.zeros_like(t)


@pytest.mark.parametrize("name", ["fixed_point", "scenario1", "scenario2"])
def test_built_in_scenarios_do_not_warn(name):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_scenario(SCENARIOS[name])
        assert _check_velocities.__wrapped__(name, SCENARIOS[name].reference) < 1e-3


@pytest.mark.parametrize("reference, label", [
    (_flipped, "x_d_dot"), (_degrees, "_d_dot"), (_moving_without_velocity, "x_d_dot")])
def test_velocities_that_disagree_with_positions_warn_once(reference, label):
    scenario = Scenario(f"mine_{reference.__name__}", reference, (0.0, 0.0, 0.0))
    with pytest.warns(UserWarning, match=rf"velocities disagree.*{label}") as told:
        check_scenario(scenario)
    assert len([w for w in told if "velocities" in str(w.message)]) == 1
    assert told[0].filename == __file__  # the user's line, not the package's
    assert "\n" not in str(told[0].message)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # once: the same reference again is silent
        check_scenario(scenario)


def test_consistent_user_scenarios_do_not_warn():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_scenario(Scenario("mine_circle", _circle, (0.0, 0.0, 0.0)))
        check_scenario(Scenario("mine_numbers", _numbers, (0.0, 0.0, 0.0)))
