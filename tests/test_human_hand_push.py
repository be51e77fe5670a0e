"""HumanHandPush: the force profile, the contact point on the link's
cylinder, τ_ext = J_cᵀ F against Drake's Jacobian, the observable part,
the oracle contact list, bad configs named."""

import dataclasses

import numpy as np
import pytest
from pydrake.multibody.tree import JacobianWrtVariable

from closerange.systems.common.config import ConfigError
from closerange.systems.contact.human_hand_push import (
    HumanHandPush,
    PushConfig,
)
from tests.serial_arm_sdf import make_arm_diagram_parts

Q = np.array([0.3, 0.6, -0.2, -0.9, 0.4, 0.7, 0.1])
PUSH = PushConfig(
    body="arm_link_5",
    axial=0.03,
    azimuth_deg=30.0,
    force_W=[4.0, -12.0, 7.0],
    t_start=0.2,
    t_end=0.6,
    ramp_time=0.05,
)


@pytest.fixture(scope="module")
def scene():
    _, plant, scene_graph = make_arm_diagram_parts(0.001)
    hand = HumanHandPush(plant, scene_graph, PUSH)
    return plant, hand


def _context(plant, hand, t):
    context = hand.CreateDefaultContext()
    context.SetTime(t)
    plant_context = plant.CreateDefaultContext()
    plant.SetPositions(plant_context, Q)
    hand.GetInputPort("robot_state").FixValue(
        context, plant.GetPositionsAndVelocities(plant_context)
    )
    poses = [
        plant.EvalBodyPoseInWorld(plant_context, plant.get_body(b))
        for b in plant.GetBodyIndices(plant.GetModelInstanceByName("arm"))
    ]
    poses = [plant.world_body().EvalPoseInWorld(plant_context)] + poses
    hand.GetInputPort("body_poses").FixValue(context, poses)
    return context, plant_context


def test_force_profile():
    assert PUSH.force_scale(0.1) == 0.0
    assert PUSH.force_scale(0.225) == pytest.approx(0.5)
    assert PUSH.force_scale(0.4) == 1.0
    assert PUSH.force_scale(0.575) == pytest.approx(0.5)
    assert PUSH.force_scale(0.7) == 0.0


def test_ground_truth_outputs(scene):
    plant, hand = scene
    context, plant_context = _context(plant, hand, 0.4)
    body = plant.GetBodyByName("arm_link_5")
    p_WC = hand.GetOutputPort("contact_point_true_W").Eval(context)
    # On the link's cylinder (radius 6 cm about the link's z axis, which
    # the serial arm's links are built along).
    p_BC = body.EvalPoseInWorld(plant_context).inverse() @ p_WC
    assert np.hypot(p_BC[0], p_BC[1]) == pytest.approx(0.06, abs=1e-12)
    F = np.asarray(PUSH.force_W)
    np.testing.assert_allclose(
        hand.GetOutputPort("force_true_W").Eval(context), F
    )
    J = plant.CalcJacobianTranslationalVelocity(
        plant_context,
        JacobianWrtVariable.kV,
        body.body_frame(),
        p_BC,
        plant.world_frame(),
        plant.world_frame(),
    )
    np.testing.assert_allclose(
        hand.GetOutputPort("tau_ext_true").Eval(context), J.T @ F, atol=1e-12
    )
    # Link 5 of a 7-joint arm: J_c has rank 3, everything is observable.
    np.testing.assert_allclose(
        hand.GetOutputPort("force_observable_true_W").Eval(context),
        F,
        atol=1e-9,
    )
    (contact,) = hand.GetOutputPort("contact_locations_true").Eval(context)
    assert contact.body_index == int(body.index())
    np.testing.assert_allclose(contact.p_BoC_B, p_BC, atol=1e-12)
    # The hand's centre is a hand radius off the surface, along the normal.
    p_WH = hand.GetOutputPort("hand_position_W").Eval(context)
    assert np.linalg.norm(p_WH - p_WC) == pytest.approx(PUSH.hand_radius)


def test_no_contact_before_the_push(scene):
    plant, hand = scene
    context, _ = _context(plant, hand, 0.05)
    assert hand.GetOutputPort("contact_locations_true").Eval(context) == []
    assert np.isnan(
        hand.GetOutputPort("contact_point_true_W").Eval(context)
    ).all()
    np.testing.assert_array_equal(
        hand.GetOutputPort("tau_ext_true").Eval(context), 0.0
    )


def test_bad_config_is_named():
    _, plant, scene_graph = make_arm_diagram_parts(0.001)
    with pytest.raises(ConfigError, match="t_end = 0.1"):
        HumanHandPush(plant, scene_graph, dataclasses.replace(PUSH, t_end=0.1))
    with pytest.raises(ConfigError, match="body = 'nose'"):
        HumanHandPush(
            plant, scene_graph, dataclasses.replace(PUSH, body="nose")
        )
    with pytest.raises(ConfigError, match="geometry = 'elbow'"):
        HumanHandPush(
            plant, scene_graph, dataclasses.replace(PUSH, geometry="elbow")
        )
