"""Contact force estimator: exact recovery when observable, the analytic
observable part when not, stacked contacts, the system's ports."""

import numpy as np
import pytest
from pydrake.multibody.tree import JacobianWrtVariable

from closerange.systems.common.config import ConfigError, load_config
from closerange.systems.contact.contact_force_estimator import (
    ContactForceEstimator,
    ContactForceEstimatorConfig,
    ContactLocation,
    estimate_contact_forces,
)
from tests.reference.contact_force_reference import stacked_contact_jacobian
from tests.serial_arm_sdf import make_arm_plant

Q = np.array([0.3, 0.6, -0.2, -0.9, 0.4, 0.7, 0.1])


@pytest.fixture(scope="module")
def plant():
    return make_arm_plant()


def _jacobian(plant, q, body_name, p_BC):
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q)
    return plant.CalcJacobianTranslationalVelocity(
        context,
        JacobianWrtVariable.kV,
        plant.GetBodyByName(body_name).body_frame(),
        p_BC,
        plant.world_frame(),
        plant.world_frame(),
    )


def test_full_rank_contact_force_recovered_exactly(plant):
    p_BC = np.array([0.06, 0.0, 0.1])
    J = _jacobian(plant, Q, "arm_link_6", p_BC)
    F = np.array([4.0, -12.0, 7.5])
    estimate = estimate_contact_forces(J, J.T @ F)
    assert estimate.rank == 3
    # Round-off of a well-conditioned 7×3 SVD.
    np.testing.assert_allclose(estimate.forces_W[0], F, atol=1e-9)
    np.testing.assert_allclose(estimate.unobservable_projector, 0, atol=1e-12)


def test_contact_on_first_link_only_tangential_force_observable(plant):
    """A point on link 1 moves only with joint 1 (about world z): its one
    observable direction is u = z × p (analytic); F̂ = (u·F) u, and the
    projector P_N = I − u uᵀ."""
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, Q)
    p_BC = np.array([0.06, 0.0, 0.05])
    body = plant.GetBodyByName("arm_link_1")
    p_WC = plant.CalcPointsPositions(
        context, body.body_frame(), p_BC, plant.world_frame()
    ).ravel()
    u = np.cross([0, 0, 1.0], p_WC)
    u /= np.linalg.norm(u)
    J = stacked_contact_jacobian(
        plant, context, [ContactLocation(body.index(), p_BC)]
    )
    F = np.array([5.0, 9.0, -20.0])
    estimate = estimate_contact_forces(J, J.T @ F)
    assert estimate.rank == 1
    np.testing.assert_allclose(estimate.forces_W[0], (u @ F) * u, atol=1e-9)
    np.testing.assert_allclose(
        estimate.unobservable_projector, np.eye(3) - np.outer(u, u), atol=1e-9
    )


def test_two_stacked_contacts_recovered(plant):
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, Q)
    contacts = [
        # Not link 3: joints 1-3 intersect at the shoulder, so a point on
        # link 3 has a rank-2 Jacobian (the radial force is unobservable).
        ContactLocation(
            plant.GetBodyByName("arm_link_4").index(),
            np.array([0.0, 0.06, 0.1]),
        ),
        ContactLocation(
            plant.GetBodyByName("arm_link_7").index(),
            np.array([0.06, 0.0, 0.04]),
        ),
    ]
    J = stacked_contact_jacobian(plant, context, contacts)
    F = np.array([3.0, -4.0, 10.0, -6.0, 2.0, 1.0])
    estimate = estimate_contact_forces(J, J.T @ F)
    # 6 force components, 7 joints: observable (rank 6) but the smallest
    # singular value is ~4e-3 of the largest, so round-off grows to ~1e-13
    # · cond ≈ 1e-10.
    assert estimate.rank == 6
    np.testing.assert_allclose(estimate.forces_W.ravel(), F, atol=1e-8)


def test_spherical_shoulder_makes_radial_force_on_link3_unobservable(plant):
    """Joint axes 1-3 meet at the shoulder point o_2: every point of link 3
    moves perpendicular to p − o_2, so the radial force is unobservable and
    F̂ = F − (n·F) n with n the unit radial direction (analytic)."""
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, Q)
    link3 = plant.GetBodyByName("arm_link_3")
    p_BC = np.array([0.0, 0.06, 0.1])
    p_WC = plant.CalcPointsPositions(
        context, link3.body_frame(), p_BC, plant.world_frame()
    ).ravel()
    o_2 = (
        plant.GetBodyByName("arm_link_2")
        .EvalPoseInWorld(context)
        .translation()
    )
    n = (p_WC - o_2) / np.linalg.norm(p_WC - o_2)
    J = stacked_contact_jacobian(
        plant, context, [ContactLocation(link3.index(), p_BC)]
    )
    F = np.array([2.0, -3.0, 25.0])
    estimate = estimate_contact_forces(J, J.T @ F)
    assert estimate.rank == 2
    np.testing.assert_allclose(
        estimate.forces_W[0], F - (n @ F) * n, atol=1e-9
    )


def test_system_ports(plant):
    estimator = ContactForceEstimator(plant, ContactForceEstimatorConfig())
    context = estimator.CreateDefaultContext()
    p_BC = np.array([0.06, 0.0, 0.1])
    J = _jacobian(plant, Q, "arm_link_6", p_BC)
    F = np.array([4.0, -12.0, 7.5])
    estimator.GetInputPort("position").FixValue(context, Q)
    estimator.GetInputPort("residual").FixValue(context, J.T @ F)
    estimator.GetInputPort("contact_locations").FixValue(
        context,
        [ContactLocation(plant.GetBodyByName("arm_link_6").index(), p_BC)],
    )
    np.testing.assert_allclose(
        estimator.GetOutputPort("force_estimate_W").Eval(context), F, atol=1e-9
    )
    assert estimator.GetOutputPort("observable_rank").Eval(context)[0] == 3
    # No contact located: nothing observable, zero force.
    estimator.GetInputPort("contact_locations").FixValue(context, [])
    np.testing.assert_array_equal(
        estimator.GetOutputPort("force_estimate_W").Eval(context), 0
    )
    np.testing.assert_array_equal(
        estimator.GetOutputPort("unobservable_projector").Eval(context),
        np.eye(3).ravel(),
    )
    assert estimator.GetOutputPort("observable_rank").Eval(context)[0] == 0
    # A NaN residual: nothing estimated, rank 0.
    estimator.GetInputPort("contact_locations").FixValue(
        context,
        [ContactLocation(plant.GetBodyByName("arm_link_6").index(), p_BC)],
    )
    bad = J.T @ F
    bad[3] = np.nan
    estimator.GetInputPort("residual").FixValue(context, bad)
    np.testing.assert_array_equal(
        estimator.GetOutputPort("force_estimate_W").Eval(context), 0
    )
    assert estimator.GetOutputPort("observable_rank").Eval(context)[0] == 0


def test_config_validation():
    with pytest.raises(ConfigError, match="max_contacts"):
        load_config(ContactForceEstimatorConfig, data="{max_contacts: 0}")
    with pytest.raises(ConfigError, match="bogus"):
        load_config(ContactForceEstimatorConfig, data="{bogus: 0}")


def test_constructor_validates_the_config(plant):
    with pytest.raises(ConfigError, match="max_contacts = 0"):
        ContactForceEstimator(plant, ContactForceEstimatorConfig(0))
    with pytest.raises(
        ConfigError, match="relative_singular_value_tolerance = 2"
    ):
        ContactForceEstimator(
            plant,
            ContactForceEstimatorConfig(relative_singular_value_tolerance=2),
        )
