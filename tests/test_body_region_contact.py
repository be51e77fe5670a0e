"""BodyRegionContact: the force of a rigid probe on the person's hand against
the mass-spring model's closed forms (impact peak v sqrt(m_H k), static
press k k_hold δ / (k + k_hold)), the external torque on the probe's joint,
the peak window, the region map, bad configs and context-held state.

The scene: closerange's human model at the world origin (right hand box
0.09 x 0.03 x 0.18 m centred at (0, -0.21, 0.77), its outer face at
y = -0.225) and a probe, a sphere of radius 0.03 m at z = 0.72 m on a
prismatic joint along world y, that moves into the hand's outer face.
Contact starts at probe position y = -0.255 m.
"""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import TrajectorySource, VectorLogSink
from pydrake.systems.rendering import MultibodyPositionToGeometryPose
from pydrake.trajectories import PiecewisePolynomial

from closerange.systems.common.config import ConfigError
from closerange.systems.contact.body_region_contact import (
    BodyRegionContact,
    BodyRegionContactConfig,
)
from closerange.systems.supervisor.body_regions import (
    HumanRegionMap,
    default_body_regions,
)
from tests.fixtures.probe_scene import add_probe_and_human
from tests.fixtures.side_by_side import run_side_by_side

CONTACT_Y = -0.255  # probe position at first contact [m]
HAND = 9  # hand_finger in the default table
K_HAND, M_HAND = 75e3, 0.6  # ISO/TS 15066 Table A.3 [N/m, kg]


def probe_scene(times, probe_y, config):
    """Diagram: the probe along the piecewise-linear path (times, probe_y)
    against the standing human; returns (diagram, contact system,
    loggers, plant)."""
    builder = DiagramBuilder()
    plant, scene_graph, probe = add_probe_and_human(builder)
    q0 = plant.GetPositions(plant.CreateDefaultContext())
    k = plant.GetJointByName("probe_y").position_start()
    columns = np.tile(q0[:, None], (1, len(times)))
    columns[k] = probe_y
    source = builder.AddSystem(
        TrajectorySource(PiecewisePolynomial.FirstOrderHold(times, columns))
    )
    to_pose = builder.AddSystem(MultibodyPositionToGeometryPose(plant))
    builder.Connect(source.get_output_port(), to_pose.get_input_port())
    builder.Connect(
        to_pose.get_output_port(),
        scene_graph.get_source_pose_port(plant.get_source_id()),
    )
    contact = builder.AddSystem(
        BodyRegionContact(
            plant, scene_graph.model_inspector(), [probe], config
        )
    )
    builder.Connect(
        scene_graph.get_query_output_port(),
        contact.GetInputPort("query_object"),
    )
    builder.Connect(
        source.get_output_port(), contact.GetInputPort("positions")
    )
    logs = {}
    for name in ("force_W", "tau_ext", "peak_force", "peak_region"):
        port = contact.GetOutputPort(name)
        logs[name] = builder.AddSystem(
            VectorLogSink(port.size(), config.period)
        )
        builder.Connect(port, logs[name].get_input_port())
    return builder.Build(), contact, logs, plant


def run(times, probe_y, config, duration):
    diagram, contact, logs, plant = probe_scene(times, probe_y, config)
    simulator = Simulator(diagram)
    simulator.AdvanceTo(duration)
    root = simulator.get_context()
    out = {k: v.FindLog(root).data() for k, v in logs.items()}
    out["t"] = logs["force_W"].FindLog(root).sample_times()
    out["max"] = contact.GetOutputPort("max_region_force").Eval(
        contact.GetMyContextFromRoot(root)
    )
    return out


def test_impact_peak_is_the_energy_transfer_closed_form():
    # A rigid probe at constant v = 0.5 m/s hits the hand at rest, no hold:
    # m_H ü = k (v t - u): the overlap δ - u = (v/ω) sin ωt, ω = sqrt(k/m_H)
    # = 353.6 rad/s, so F peaks at k v / ω = v sqrt(m_H k) = 0.5 *
    # sqrt(0.6 * 75000) = 106.07 N after π/(2ω) = 4.4 ms, then the hand
    # leaves at 2 v and never comes back.
    v = 0.5
    config = BodyRegionContactConfig(
        hold_stiffness=0.0, max_substep=2e-5, peak_window=0.005
    )
    # The probe stops 0.03 m past the hand's rest position, short of the
    # leg (its capsule's surface is at y = -0.17 m).
    t_hit, t_end = 0.1, 0.16
    log = run(
        [0.0, t_end],
        [CONTACT_Y - v * t_hit, CONTACT_Y + v * (t_end - t_hit)],
        config,
        0.3,
    )
    expected = v * np.sqrt(M_HAND * K_HAND)
    # Semi-implicit Euler at ω h = 0.007 keeps the amplitude to about
    # ω h / 2 = 0.35 %; the substep sampling of the peak costs < 1e-5.
    assert log["max"][HAND] == pytest.approx(expected, rel=0.005)
    assert log["peak_force"].max() == pytest.approx(expected, rel=0.005)
    assert set(log["max"].nonzero()[0]) == {HAND}
    # Contact lasts half a period π/ω = 8.9 ms: the updates at 0.105 and
    # 0.110 s see it, and a log sample shows an update one period later
    # (a publish sees the state before the updates at its own time).
    pressing = log["t"][log["peak_force"][0] > 0]
    np.testing.assert_allclose(pressing, [t_hit + 0.01, t_hit + 0.015])


def test_a_slow_press_settles_at_the_series_springs():
    # The probe presses δ = 0.02 m into the hand at 0.05 m/s and stops:
    # the hold (500 N/m) and the hand's spring (75 000 N/m) in series give
    # F = k k_h δ / (k + k_h) = 75000 * 500 * 0.02 / 75500 = 9.934 N. The
    # force pushes the probe back along -y: τ on its joint = -F.
    config = BodyRegionContactConfig(hold_stiffness=500.0)
    delta = 0.02
    log = run(
        [0.0, 0.2, 0.2 + delta / 0.05, 3.0],
        [
            CONTACT_Y - 0.01,
            CONTACT_Y - 0.01,
            CONTACT_Y + delta,
            CONTACT_Y + delta,
        ],
        config,
        3.0,
    )
    expected = K_HAND * 500.0 * delta / (K_HAND + 500.0)
    force_W = log["force_W"][:, -1]
    # Critically damped hold, time constant sqrt(m/k_h) = 35 ms: settled
    # to far below 1e-4 after 2.4 s.
    np.testing.assert_allclose(force_W, [0.0, -expected, 0.0], atol=1e-4)
    assert log["tau_ext"][0, -1] == pytest.approx(-expected, abs=1e-4)
    assert log["peak_region"][0, -1] == HAND


def test_no_contact_no_force():
    config = BodyRegionContactConfig()
    log = run([0.0, 1.0], [-0.6, CONTACT_Y - 0.001], config, 1.0)
    assert np.all(log["force_W"] == 0)
    assert np.all(log["peak_region"] == -1)


def test_two_simulators_side_by_side_match_each_alone():
    config = BodyRegionContactConfig()
    diagram, contact, _, _ = probe_scene(
        [0.0, 0.5], [CONTACT_Y - 0.05, CONTACT_Y + 0.02], config
    )

    def read(root):
        return (
            contact.GetOutputPort("force_W")
            .Eval(contact.GetMyContextFromRoot(root))
            .copy()
        )

    run_side_by_side(diagram, [lambda c: None] * 2, [0.1, 0.2, 0.4], read)


@pytest.mark.parametrize(
    "overrides, field",
    [
        ({"period": 0.0}, "period"),
        ({"max_substep": 0.01}, "max_substep"),
        ({"hold_stiffness": -1.0}, "hold_stiffness"),
        ({"query_margin": float("nan")}, "query_margin"),
    ],
)
def test_bad_config_names_the_field_and_value(overrides, field):
    with pytest.raises(ConfigError, match=f"{field} = "):
        probe_scene(
            [0.0, 1.0], [-0.6, -0.6], BodyRegionContactConfig(**overrides)
        )


def test_a_geometry_without_a_region_is_named():
    regions = dict(HumanRegionMap().geometry_regions)
    del regions["hand"]
    config = BodyRegionContactConfig(
        region_map=HumanRegionMap(geometry_regions=regions)
    )
    with pytest.raises(ConfigError, match="'hand' of body 'hand_r'"):
        probe_scene([0.0, 1.0], [-0.6, -0.6], config)
    regions["hand"] = "paw"
    with pytest.raises(ConfigError, match="'paw'"):
        probe_scene([0.0, 1.0], [-0.6, -0.6], config)


def test_default_map_names_regions_of_the_table():
    names = [r.name for r in default_body_regions()]
    assert set(HumanRegionMap().geometry_regions.values()) <= set(names)
