"""Reading what earlier versions wrote: every compatibility rule for 0.1 and 0.2 files, in one
module (deleting it, and its registration below, drops them).

* Task configs of 0.1 (flat: no ``"format"``, no ``"task"``): :func:`legacy_options`, which
  :func:`ieho_jax.sim.task.from_config` reads through :data:`ieho_jax.sim.task.EARLIER_FORMATS`
  (registered at import). A 0.1 robust objective had no model uncertainty.
* ``tune`` configs of 0.1 and 0.2: the informational ``"gradient"`` record and
  ``smooth_eps`` given among the hyper-parameters (:func:`tune_options`).
* Compare directories of 0.1 (a flat ``config.json``): :func:`upgrade_compare_config`.
* Sweep records of 0.1 (flat run configs): :func:`upgrade_run_config`.
* Checkpoints of 0.1 (a fingerprint without ``"task"``): :func:`legacy_tune_fingerprint`.
* Compare records of 0.1 have no ``"tuned"``: :data:`GAIN_NAMES`.
* Numbers 0.1 stored after a float32 round trip (``0.8999999761581421`` for ``0.9``) read as
  the values the user gave (:func:`ieho_jax.util.schema.shortest_float32`, applied by every
  reader of a stored config).
"""

from __future__ import annotations

import json
from collections.abc import Mapping

from ieho_jax.optimizers.registry import build_strategy
from ieho_jax.sim import task as _task
from ieho_jax.sim.task import from_config
from ieho_jax.tuning.compare import FORMAT, prepare_compare
from ieho_jax.util.checks import jsonable
from ieho_jax.util.schema import shortest_float32

#: The tuned names of records written before "tuned" existed (the STSM gains).
GAIN_NAMES = ("k1", "lam", "k2")
# The flat rollout options of configs written before tasks existed (format 0).
LEGACY_KEYS = ("scenario", "objective", "dt", "eval_dt", "bounds", "T", "robot", "kinematic",
               "disturbance", "tau_max", "literal_k2_sign", "start", "penalty", "noise", "rho",
               "ensemble", "risk", "cvar_alpha", "ranges", "heldout")
# Keys of tune configs written by earlier versions that tune accepts and ignores.
INFORMATIONAL_KEYS = ("gradient", "restarts")  # "restarts": a restart run's log
# The other keys of flat run and compare configs (read by their own readers, not the task's).
FLAT_RUN_KEYS = ("algorithm", "algorithms", "population_size", "num_generations", "seed",
                 "seeds", "hyperparams", "scenarios", "tuning_scenario", "imports",
                 *INFORMATIONAL_KEYS)


def legacy_options(config: Mapping) -> dict:
    """make_task options from a flat config of the earlier format (no "format" key); a key
    such a config never held (a hand edit, a typo) is a one-line ValueError naming it."""
    unknown = [k for k in config if k not in LEGACY_KEYS and k not in FLAT_RUN_KEYS]
    if unknown:
        raise ValueError(f"a config without a 'format' (the flat 0.1 format) holds unknown "
                         f"key(s) {', '.join(map(repr, unknown))}; its keys are "
                         f"{', '.join(LEGACY_KEYS + FLAT_RUN_KEYS)} (a current task config "
                         "has a 'format' key: Task.to_config())")
    out = {k: config[k] for k in LEGACY_KEYS if k in config}
    if "tuning_scenario" in config:  # compare configs
        out["scenario"] = config["tuning_scenario"]
    if out.get("objective") == "robust":  # written before model uncertainty existed
        out["uncertainty"] = False
    return out


def _read_flat(config: Mapping) -> dict | None:
    """The reader :func:`ieho_jax.sim.task.from_config` uses for a config without a format."""
    return legacy_options(config)


_task.EARLIER_FORMATS.append(_read_flat)


def tune_options(options: dict, hyperparams: dict) -> tuple[dict, dict]:
    """(options, hyper-parameters) of a ``tune`` call with what configs of earlier versions
    hold removed or moved: the informational ``gradient`` record is dropped, and
    ``smooth_eps`` among the hyper-parameters (0.1) is the task setting."""
    hyperparams = {k: v for k, v in hyperparams.items() if k not in INFORMATIONAL_KEYS}
    options = dict(options)
    smooth_eps = hyperparams.pop("smooth_eps", None)
    if smooth_eps is not None and options.get("smooth_eps") is None:
        options["smooth_eps"] = smooth_eps
    return options, hyperparams


def upgrade_compare_config(old: Mapping) -> dict:
    """The current config of the comparison an earlier (flat) compare config describes."""
    if not isinstance(old, Mapping):
        raise ValueError("a compare config must be a JSON object")
    if old.get("format") == FORMAT:
        return dict(old)
    old = shortest_float32(dict(old))  # stored float32-rounded: the values the user gave
    try:
        setup = prepare_compare(
            old["algorithms"], old["scenarios"], old["seeds"],
            population_size=old["population_size"], num_generations=old["num_generations"],
            hyperparams=old.get("hyperparams"), **legacy_options(old),
        )
    except (KeyError, TypeError, AttributeError) as exc:
        raise ValueError(f"not a compare config of an earlier version ({exc})") from None
    return setup.config


def upgrade_run_config(config: Mapping) -> dict:
    """The current config of a run whose config an earlier version wrote (flat, no "task")."""
    if "task" in config:
        return dict(config)
    config = shortest_float32(dict(config))  # stored float32-rounded: the values given
    task = from_config(config)
    name, strategy, _, record = build_strategy(
        config["algorithm"], config["population_size"], task.num_dims,
        config["num_generations"], config.get("hyperparams"))
    return jsonable({"algorithm": name, "population_size": strategy.population_size,
                     "num_generations": strategy.num_generations, "seed": config["seed"],
                     "hyperparams": record, "task": task.to_config()})


def legacy_tune_fingerprint(plan, seed: int) -> dict | None:
    """The fingerprint version 0.1.0 wrote for the same run (STSM gains only), or None."""
    task = plan.task
    if task.controller.name != "stsm" or task.tuned != ("k1", "lam", "k2"):
        return None
    if plan.identity is not None or _task.identities(task):
        return None  # 0.1.0 knew only built-in values: its checkpoints are of those
    ens = task.objective.ensemble
    robust = None
    if ens is not None:
        robust = {"ensemble": ens.ensemble, "risk": ens.risk, "cvar_alpha": ens.cvar_alpha,
                  "ranges": ens.to_config()["ranges"]}
    rollout = {
        "T": task.T, "robot": task.robot._asdict(), "kinematic": task.kinematic._asdict(),
        "disturbance": task.disturbance._asdict(), "tau_max": task.tau_max,
        "literal_k2_sign": bool(task.controller_params.k2_sign < 0),
        "start": None if task.start is None else list(task.start), "penalty": task.penalty,
        "noise": None if task.noise is None else list(task.noise), "rho": task.rho,
    }
    return json.loads(json.dumps({
        "objective_robust": robust,
        "algorithm": plan.algorithm,
        "scenario": task.scenario.name,
        "objective": task.objective.name,
        "population_size": plan.population_size,
        "num_generations": plan.num_generations,
        "seed": int(seed),
        "dt": float(plan.params.dt),
        "num_steps": int(plan.num_steps),
        "bounds": [list(task.lower), list(task.upper)],
        "hyperparams": dict(plan.hyper_record),
        "chunks": list(plan.chunks),
        "rollout": rollout,
    }))


__all__ = ["legacy_options", "legacy_tune_fingerprint", "tune_options",
           "upgrade_compare_config", "upgrade_run_config"]
