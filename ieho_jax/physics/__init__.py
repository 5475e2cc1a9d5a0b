"""The model's pure physics as values: plant, kinematic law, controllers, scenarios, disturbance."""

from ieho_jax.physics.controllers import (
    CONTROLLERS,
    PID,
    SMC,
    STSM,
    ControlLaw,
    Controller,
    ControllerContext,
    ControllerInput,
    Gain,
    StateInit,
    STSMParams,
    STSMState,
    get_controller,
    register_controller,
    zeros_init,
)
from ieho_jax.physics.disturbance import NO_DISTURBANCE, DisturbanceParams
from ieho_jax.physics.kinematic import KinematicParams, body_references, velocity_references
from ieho_jax.physics.robot import PRESETS, ROBOT, Plant, RobotParams, derive, plant_derivatives
from ieho_jax.physics.scenarios import (
    SCENARIOS,
    Reference,
    Scenario,
    get_scenario,
    register_scenario,
)

__all__ = [
    "CONTROLLERS",
    "ControlLaw",
    "Controller",
    "ControllerContext",
    "ControllerInput",
    "DisturbanceParams",
    "Gain",
    "KinematicParams",
    "NO_DISTURBANCE",
    "PID",
    "PRESETS",
    "Plant",
    "ROBOT",
    "Reference",
    "RobotParams",
    "SCENARIOS",
    "SMC",
    "STSM",
    "STSMParams",
    "STSMState",
    "Scenario",
    "StateInit",
    "body_references",
    "derive",
    "get_controller",
    "get_scenario",
    "plant_derivatives",
    "register_controller",
    "register_scenario",
    "velocity_references",
    "zeros_init",
]
