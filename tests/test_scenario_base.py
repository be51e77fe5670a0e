"""Scenarios built on a base: ``base:`` layers a file over another (nested
mappings merge key by key, lists replace), and the shipped variants are
their base plus exactly the differences their comments state."""

import numpy as np
import pytest
from pydrake.common.yaml import yaml_dump_typed, yaml_load

from closerange.diagrams.scenario import (
    SCENARIO_DIR,
    load_scenario,
    scenario_description,
    scenario_names,
)
from closerange.systems.common.config import ConfigError


def _as_tree(scenario):
    """The scenario as plain YAML data (ModelDirectives included)."""
    return yaml_load(data=yaml_dump_typed(scenario))


def _differences(a, b, path=""):
    """Dotted paths of the fields where two YAML trees differ (a list that
    differs anywhere is one difference)."""
    if isinstance(a, dict) and isinstance(b, dict):
        found = set()
        for key in set(a) | set(b):
            found |= _differences(a.get(key), b.get(key), f"{path}.{key}")
        return found
    return set() if a == b else {path.lstrip(".")}


def _directive_models(scenario):
    return [d.add_model.name for d in scenario.directives if d.add_model]


def test_every_shipped_scenario_loads_and_has_a_description():
    for name in scenario_names():
        module, scenario = load_scenario(name)
        assert scenario.diagram == module.__name__.split(".")[-1]
        assert scenario_description(name) == scenario.description != ""


@pytest.mark.parametrize(
    "name, base, differences",
    [
        ("nsb_case3_switch", "nsb_case3", {"controller.lambda_type"}),
        (
            "real_kinect_replay",
            "close_range_monitor",
            {
                "duration",
                "cameras",
                "lasers",
                "octree.sensors",
                "octree.floor_checks",
                "octree.stale_margin",
            },
        ),
        ("nsb_case2", "nsb_case3", {"controller.avoidance_enabled"}),
        ("nsb_case1", "nsb_case3", {"directives"}),
        ("nsb_case4", "nsb_case3", {"directives", "ee_waypoints"}),
        (
            "contact_stiff",
            "contact_soft",
            {
                "duration",
                "q0",
                "admittance.damping",
                "admittance.stiffness",
                "push.body",
                "push.geometry",
                "push.axial",
                "push.azimuth_deg",
                "push.slide_speed",
                "push.force_W",
                "push.t_end",
                "push.ramp_time",
            },
        ),
    ],
)
def test_shipped_variants_are_their_base_plus_the_stated_differences(
    name, base, differences
):
    raw = yaml_load(filename=str(SCENARIO_DIR / f"{name}.yaml"))
    assert raw["base"] == base
    _, variant = load_scenario(name)
    _, original = load_scenario(base)
    found = _differences(_as_tree(original), _as_tree(variant))
    assert found == differences | {"base", "description"}


def test_the_variants_directives_and_path():
    _, case3 = load_scenario("nsb_case3")
    _, case1 = load_scenario("nsb_case1")
    _, case4 = load_scenario("nsb_case4")
    assert _directive_models(case3) == [
        "youbot",
        "human",
        "floor",
        "box",
        "obstacle",
    ]
    # Case 1: case 3 without the unexpected obstacle.
    assert _directive_models(case1) == _directive_models(case3)[:-1]
    # Case 4: the clutter instead of the obstacle, the carry 10 cm lower.
    assert _directive_models(case4) == [
        "youbot",
        "human",
        "floor",
        "box",
        "crate",
        "column",
        "beam",
    ]
    z3 = [w.position[2] for w in case3.ee_waypoints]
    z4 = [w.position[2] for w in case4.ee_waypoints]
    np.testing.assert_allclose(z4, [0.0, 0.253, 0.30, 0.30, 0.23, 0.23])
    assert [w.time for w in case4.ee_waypoints] == [
        w.time for w in case3.ee_waypoints
    ]
    assert z3[2:4] == [0.40, 0.36]


def test_layers_merge_mappings_key_by_key_and_replace_lists(tmp_path):
    (tmp_path / "cells").mkdir()
    (tmp_path / "cells" / "mine.yaml").write_text(
        "base: nsb_case3\n"
        "duration: 12.0\n"
        "controller: {gamma_o: 3.5}\n"
        "initial_positions: {arm_joint_5: 0.25}\n"
        "buffer: {rest_lengths: [0.2, 0.2]}\n"
    )
    (tmp_path / "mine_fast.yaml").write_text(
        "base: cells/mine.yaml\ncontroller: {gamma_g: 4.0}\n"
    )
    _, base = load_scenario("nsb_case3")
    module, derived = load_scenario(str(tmp_path / "mine_fast.yaml"))
    assert module.__name__ == "closerange.diagrams.nsb_place_task"
    assert derived.duration == 12.0
    # Mappings merge: both layers' gains, the base's other fields.
    assert (derived.controller.gamma_o, derived.controller.gamma_g) == (
        3.5,
        4.0,
    )
    assert derived.controller.lambda_type == base.controller.lambda_type
    assert derived.controller.joints == base.controller.joints
    assert derived.initial_positions == {
        **base.initial_positions,
        "arm_joint_5": 0.25,
    }
    # Lists replace.
    assert derived.buffer.rest_lengths == [0.2, 0.2]
    # The base scenario itself is untouched by loading its variants.
    _, again = load_scenario("nsb_case3")
    assert _as_tree(again) == _as_tree(base)


def test_the_merged_result_is_validated_as_one_scenario(tmp_path):
    # The override alone is a valid YAML layer; the merged scenario is
    # checked as a whole, and the error names the file and the field.
    path = tmp_path / "bad.yaml"
    path.write_text("base: nsb_case3\ncontroller: {ramp_width: 0}\n")
    with pytest.raises(ConfigError) as error:
        load_scenario(str(path))
    message = str(error.value)
    assert "bad.yaml" in message and "ramp_width = 0" in message
