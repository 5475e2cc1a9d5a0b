"""The model's pure physics as values: plant, kinematic law, controllers, scenarios, disturbance."""

from ieho_jax.physics.controllers import (
    CONTROLLERS,
    STSM,
    Controller,
    ControllerContext,
    ControllerInput,
    Gain,
    STSMParams,
    STSMState,
    get_controller,
    register_controller,
    zeros_init,
)
from ieho_jax.physics.disturbance import NO_DISTURBANCE, DisturbanceParams
from ieho_jax.physics.kinematic import KinematicParams, kinematic_law
from ieho_jax.physics.robot import PRESETS, ROBOT, Plant, RobotParams, derive, plant_derivatives
from ieho_jax.physics.scenarios import SCENARIOS, Scenario, get_scenario, register_scenario

__all__ = [
    "CONTROLLERS",
    "Controller",
    "ControllerContext",
    "ControllerInput",
    "DisturbanceParams",
    "Gain",
    "KinematicParams",
    "NO_DISTURBANCE",
    "PRESETS",
    "Plant",
    "ROBOT",
    "RobotParams",
    "SCENARIOS",
    "STSM",
    "STSMParams",
    "STSMState",
    "Scenario",
    "derive",
    "get_controller",
    "get_scenario",
    "kinematic_law",
    "plant_derivatives",
    "register_controller",
    "register_scenario",
    "zeros_init",
]
