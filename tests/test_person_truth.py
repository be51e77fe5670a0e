"""PersonTruth and BodyRegionLabel on the probe beside the standing human
(tests/fixtures/probe_scene.py): the separation, pair, body and region
against the scene's dimensions, C(t) membership with and without its
margin, and the region label of a monitored point."""

import math

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import DiagramBuilder

from closerange.systems.common.config import ConfigError
from closerange.systems.reachability.reachability_grid import (
    ReachabilityGrid,
)
from closerange.systems.supervisor.body_region_label import (
    BodyRegionLabel,
    BodyRegionLabelConfig,
)
from closerange.systems.supervisor.person_truth import (
    PersonTruth,
    PersonTruthConfig,
)
from tests.fixtures.probe_scene import (
    HAND_OUTER_FACE_Y,
    PROBE_RADIUS,
    add_probe_and_human,
    posed_scene_graph_context,
)

# Region indices in the default ISO/TS 15066 table.
HAND, FACE, LOWER_LEG = 9, 1, 11


def scene(probe_y):
    plant, scene_graph, probe = add_probe_and_human(DiagramBuilder())
    q = np.zeros(plant.num_positions())
    q[plant.GetJointByName("probe_y").position_start()] = probe_y
    context = posed_scene_graph_context(plant, scene_graph, q)
    return plant, scene_graph, probe, context


def one_cell_grid(p_W, resolution=0.09):
    """A reachability grid whose only reachable cell holds p_W."""
    index = np.floor(np.asarray(p_W) / resolution).astype(np.int64)
    return ReachabilityGrid(
        resolution=resolution,
        time_horizon=0.5,
        lower_index=index,
        min_time=np.zeros((1, 1, 1)),
    )


def truth_outputs(probe_y, grid=None, margin=0.09):
    plant, scene_graph, probe, sg_context = scene(probe_y)
    truth = PersonTruth(
        plant,
        scene_graph.model_inspector(),
        [probe],
        PersonTruthConfig(close_range_margin=margin),
    )
    context = truth.CreateDefaultContext()
    truth.GetInputPort("query_object").FixValue(
        context, scene_graph.get_query_output_port().Eval(sg_context)
    )
    if grid is not None:
        truth.GetInputPort("close_range").FixValue(
            context, AbstractValue.Make(grid)
        )
    out = {
        name: truth.GetOutputPort(name).Eval(context).copy()
        for name in (
            "separation",
            "closest_points_W",
            "robot_body",
            "region",
            "in_close_range",
        )
    }
    out["probe_body"] = float(int(plant.GetBodyByName("probe").index()))
    return out


def test_separation_pair_and_region_match_the_scene():
    # Probe centre (0, -0.4, 0.72): 0.4 - 0.225 - 0.03 = 0.145 m from the
    # hand's outer face; the lower arm capsule (segment end (0, -0.21,
    # 0.88), r 0.04) is 0.2617 - 0.07 = 0.192 m away, the right leg
    # (y = -0.1, r 0.07) 0.3 - 0.1 = 0.2 m: the hand is nearest.
    out = truth_outputs(-0.4)
    expected = 0.4 + HAND_OUTER_FACE_Y - PROBE_RADIUS  # 0.145 m
    assert out["separation"][0] == pytest.approx(expected, abs=1e-9)
    np.testing.assert_allclose(
        out["closest_points_W"],
        [0, -0.4 + PROBE_RADIUS, 0.72, 0, HAND_OUTER_FACE_Y, 0.72],
        atol=1e-9,
    )
    assert out["robot_body"][0] == out["probe_body"]
    assert out["region"][0] == HAND
    assert math.isnan(out["in_close_range"][0])  # no C(t) given


def test_close_range_membership_uses_the_margin():
    # The only reachable cell is y in [-0.36, -0.27) (it holds (0, -0.30,
    # 0.72)); the hand's outer face is at y = -0.225: 0.045 m from the cell.
    # Within a 0.09 m margin it is in C(t), within 0.03 m it is not.
    grid = one_cell_grid([0.0, -0.30, 0.72])
    assert truth_outputs(-1.0, grid, margin=0.09)["in_close_range"][0] == 1
    assert truth_outputs(-1.0, grid, margin=0.03)["in_close_range"][0] == 0


def label_of(p_WO, probe_y=-1.0, config=None):
    plant, scene_graph, _, sg_context = scene(probe_y)
    label = BodyRegionLabel(plant, scene_graph.model_inspector(), config)
    context = label.CreateDefaultContext()
    label.GetInputPort("query_object").FixValue(
        context, scene_graph.get_query_output_port().Eval(sg_context)
    )
    label.GetInputPort("closest_points_W").FixValue(
        context, np.r_[np.zeros(3), p_WO]
    )
    return label.GetOutputPort("body_region").Eval(context)[0]


def test_region_label_of_monitored_points():
    # 0.10 m outside the hand's face (and 0.155 m from the right leg's
    # geometry, 0.157 m from the lower arm): within 0.12 m only the hand.
    hand_only = BodyRegionLabelConfig(max_distance=0.12)
    assert label_of([0.0, -0.325, 0.72], config=hand_only) == HAND
    # Within a leaf diagonal (0.1559 m) the leg too: the most restrictive
    # of the two by v_max = F / sqrt(m_H k), lower leg 260 / sqrt(75 *
    # 60000) = 0.123 m/s against the hand's 280 / sqrt(0.6 * 75000) =
    # 1.320 m/s (Tables A.2/A.3).
    assert label_of([0.0, -0.325, 0.72]) == LOWER_LEG
    # Beside the head (sphere r 0.11 at (0, 0, 1.64)): the face.
    assert label_of([0.0, 0.2, 1.64]) == FACE
    # 0.5 m from the person, or undefined: unknown.
    assert label_of([0.0, -0.725, 0.72]) == -1
    assert label_of([np.nan] * 3) == -1
    # Next to the probe (the robot) but 0.3 m from the person: unknown.
    assert label_of([0.0, -0.55, 0.72], probe_y=-0.5) == -1
    # A tighter label distance drops the hand.
    tight = BodyRegionLabelConfig(max_distance=0.05)
    assert label_of([0.0, -0.325, 0.72], config=tight) == -1


@pytest.mark.parametrize(
    "system, config, field",
    [
        (PersonTruth, PersonTruthConfig(close_range_margin=0.0), "margin"),
        (
            PersonTruth,
            PersonTruthConfig(surface_spacing=float("nan")),
            "surface_spacing",
        ),
        (
            BodyRegionLabel,
            BodyRegionLabelConfig(max_distance=-1.0),
            "max_distance",
        ),
    ],
)
def test_bad_config_names_the_field_and_value(system, config, field):
    plant, scene_graph, probe, _ = scene(-1.0)
    inspector = scene_graph.model_inspector()
    with pytest.raises(ConfigError, match=f"{field} = "):
        if system is PersonTruth:
            PersonTruth(plant, inspector, [probe], config)
        else:
            BodyRegionLabel(plant, inspector, config)
