"""Default search boxes per objective (docs/model.md#default_boxes).

* ``paper`` declares none: its default bounds are the controllers' own, the contract's boxes
  (k1, lam in [0.01, 30], k2 in [0, 1]; c, K in [0.01, 30], phi in [0.001, 1]; Kp in
  [0.01, 100], Ki in [0, 500], Kd in [0, 1]).
* ``realistic``, ``hardware`` and ``robust`` declare the widened boxes of
  ``objectives.WIDE_BOXES`` (stsm k1 up to 100 and k2 up to 30), only for the gains that
  bind; smc and pid keep their own.
* Bounds left at their defaults follow the objective (``replace(objective=...)``), each name on
  its own; bounds given are kept; configs (which always record the bounds, also those written
  before objectives had boxes) load with their recorded bounds.
* A user objective without boxes behaves as before; bad boxes are refused in one line; the
  boxes are not part of an objective's fingerprint (configs record the bounds anyway).
"""

from __future__ import annotations

import pytest

import ieho_jax
from ieho_jax.sim import objectives as obj_mod
from ieho_jax.sim.objectives import OBJECTIVES, Objective, single_rollout_fitness
from ieho_jax.util.errors import ParameterError

CONTRACT = {
    "stsm": {"k1": (0.01, 30.0), "lam": (0.01, 30.0), "k2": (0.0, 1.0)},
    "smc": {"c": (0.01, 30.0), "K": (0.01, 30.0), "phi": (0.001, 1.0)},
    "pid": {"Kp": (0.01, 100.0), "Ki": (0.0, 500.0), "Kd": (0.0, 1.0)},
}
WIDE = obj_mod.WIDE_BOXES


def box(task) -> dict:
    return {n: (lo, hi) for n, lo, hi in zip(task.tuned, *task.bounds)}


@pytest.mark.parametrize("controller", list(CONTRACT))
def test_paper_keeps_the_contracts_boxes(controller):
    task = ieho_jax.make_task(controller=controller, objective="paper")
    assert box(task) == CONTRACT[controller]
    assert ieho_jax.make_task(controller=controller).bounds == task.bounds  # the default


@pytest.mark.parametrize("objective", ["realistic", "hardware", "robust"])
@pytest.mark.parametrize("controller", list(CONTRACT))
def test_hardware_objectives_widen_the_binding_gains(objective, controller):
    task = ieho_jax.make_task(controller=controller, objective=objective)
    assert box(task) == {**CONTRACT[controller], **WIDE.get(controller, {})}
    assert (box(task) != CONTRACT[controller]) == (controller in WIDE)


def test_the_widened_boxes_are_the_measured_ones():
    """The values docs/model.md#default_boxes reports (change both together)."""
    assert WIDE == {"stsm": {"k1": (0.01, 100.0), "k2": (0.0, 30.0)}}
    assert ieho_jax.make_task(objective="realistic").bounds[1][2] == 30.0  # stsm k2 upper


def test_default_bounds_follow_the_objective():
    realistic = ieho_jax.make_task(objective="realistic")
    paper = realistic.replace(objective="paper")
    assert box(paper) == CONTRACT["stsm"]
    assert box(paper.replace(objective="realistic")) == box(realistic)
    assert box(ieho_jax.make_task(objective="paper").replace(objective="hardware")) == \
        box(realistic)
    assert box(realistic.replace(objective="robust", ensemble=4)) == box(realistic)


def test_given_bounds_are_kept_and_the_others_follow():
    task = ieho_jax.make_task(objective="realistic", bounds={"k2": (0.0, 5.0)})
    assert box(task) == {**CONTRACT["stsm"], **WIDE["stsm"], "k2": (0.0, 5.0)}
    paper = task.replace(objective="paper")
    assert box(paper) == {**CONTRACT["stsm"], "k2": (0.0, 5.0)}
    given = ieho_jax.make_task(objective="paper", bounds={"k1": (1.0, 2.0)})
    assert box(given.replace(objective="realistic")) == {
        **CONTRACT["stsm"], **WIDE["stsm"], "k1": (1.0, 2.0)}
    arrays = ieho_jax.make_task(objective="realistic", bounds=((1, 1, 0), (2, 2, 3)))
    assert arrays.replace(objective="paper").bounds == arrays.bounds


def test_new_tuned_names_and_controllers_take_the_objectives_boxes():
    task = ieho_jax.make_task(objective="realistic")
    assert box(task.replace(tuned=("k2", "k_x"))) == {"k2": WIDE["stsm"]["k2"],
                                                      "k_x": (0.05, 5.0)}
    assert box(task.replace(controller="pid")) == CONTRACT["pid"]  # no box declared for pid
    assert box(task.replace(controller="smc").replace(controller="stsm")) == box(task)


def test_configs_load_with_their_recorded_bounds():
    config = ieho_jax.make_task(objective="realistic").to_config()
    assert config["bounds"]["k2"] == [0.0, 30.0]
    assert box(ieho_jax.make_task(config)) == {**CONTRACT["stsm"], **WIDE["stsm"]}
    earlier = {**config, "bounds": {n: list(b) for n, b in CONTRACT["stsm"].items()}}
    assert box(ieho_jax.make_task(earlier)) == CONTRACT["stsm"]  # as an earlier version wrote
    paper = ieho_jax.make_task(objective="paper").to_config()
    assert paper["bounds"] == {n: list(b) for n, b in CONTRACT["stsm"].items()}


def test_objective_without_boxes_behaves_as_before():
    mine = Objective("mine", "realistic options, no boxes", obj_mod.REALISTIC_OPTIONS,
                     single_rollout_fitness)
    task = ieho_jax.make_task(objective=mine)
    assert box(task) == CONTRACT["stsm"]
    assert box(task.replace(objective="realistic")) == {**CONTRACT["stsm"], **WIDE["stsm"]}
    boxed = mine._replace(name="mine_boxed", boxes={"stsm": {"lam": (0.1, 3.0)},
                                                     "not_registered": {"x": (0, 1)}})
    assert box(ieho_jax.make_task(objective=boxed)) == {**CONTRACT["stsm"], "lam": (0.1, 3.0)}
    # the boxes are not part of the fingerprint: configs record the bounds anyway
    assert OBJECTIVES.fingerprint(boxed._replace(name="mine")) == OBJECTIVES.fingerprint(mine)


@pytest.mark.parametrize("boxes, error, match", [
    ([("stsm", {})], TypeError, "boxes must be None or a dict"),
    ({"stsm": {"k2": (1.0, 0.0)}}, ValueError, "finite lower < upper"),
    ({"stsm": {"k2": (0.0, float("inf"))}}, ValueError, "finite lower < upper"),
    ({"stsm": {"k2": 3.0}}, TypeError, "pair"),
])
def test_bad_boxes_are_refused(boxes, error, match):
    bad = Objective("bad", "", None, single_rollout_fitness, boxes=boxes)
    with pytest.raises(error, match=match):
        ieho_jax.make_task(objective=bad)


def test_a_box_outside_the_gains_domain_is_refused_naming_bounds():
    bad = Objective("bad", "", None, single_rollout_fitness, boxes={"stsm": {"k2": (-1, 1)}})
    with pytest.raises(ParameterError, match="bounds"):
        ieho_jax.make_task(objective=bad)


def test_bounds_help_lists_the_per_objective_defaults():
    from ieho_jax.sim.task import _bounds_help
    text = _bounds_help()
    assert "k2 [0, 1]" in text
    assert text.endswith("objective realistic, hardware, robust: stsm k1 [0.01, 100]; "
                         "stsm k2 [0, 30]")
