"""The estimator's compiled path (tree-kernel Jacobians, Jacobi SVD)
against the reference (tests/reference: Drake's Jacobians and numpy's SVD):
same forces, projector, rank and singular values for one, two and three
(more unknowns than joints) contacts, rank-deficient contacts, the LWR IV,
a branching tree and a floating base."""

import numpy as np
import pytest
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant

from closerange.systems.contact.contact_force_estimator import (
    ContactForceEstimator,
    ContactForceEstimatorConfig,
    ContactLocation,
)
from tests.fixtures.lwr import lwr_plant
from tests.reference.contact_force_reference import (
    ReferenceContactForceEstimator,
)
from tests.test_momentum_observer_kernel import _joint, _link, tree_plant


def _estimators(plant, max_contacts):
    config = ContactForceEstimatorConfig(max_contacts=max_contacts)
    return (
        ContactForceEstimator(plant, config),
        ReferenceContactForceEstimator(plant, config),
    )


def _random_positions(plant, rng):
    q = rng.uniform(-2.5, 2.5, plant.num_positions())
    for index in plant.GetJointIndices():
        joint = plant.get_joint(index)
        if joint.type_name() == "quaternion_floating":
            s = joint.position_start()
            q[s : s + 4] /= np.linalg.norm(q[s : s + 4])
    return q


def _compare(plant, bodies, rng, trials=8, max_contacts=None):
    systems = _estimators(plant, max_contacts or len(bodies))
    contexts = [s.CreateDefaultContext() for s in systems]
    for _ in range(trials):
        q = _random_positions(plant, rng)
        r = rng.uniform(-10, 10, plant.num_velocities())
        contacts = [
            ContactLocation(
                plant.GetBodyByName(b).index(), rng.uniform(-0.1, 0.1, 3)
            )
            for b in bodies
        ]
        outputs = []
        for system, context in zip(systems, contexts):
            system.GetInputPort("position").FixValue(context, q)
            system.GetInputPort("residual").FixValue(context, r)
            system.GetInputPort("contact_locations").FixValue(
                context, contacts
            )
            outputs.append(system.GetOutputPort("estimate").Eval(context))
        fast, ref = outputs
        assert fast.forces_W.shape == ref.forces_W.shape
        assert fast.rank == ref.rank
        # Two SVDs of the same (well-scaled, entries O(0.1–1) m) matrix:
        # rounding-level agreement; forces are O(10–100) N.
        np.testing.assert_allclose(
            fast.singular_values, ref.singular_values, rtol=0, atol=1e-12
        )
        np.testing.assert_allclose(
            fast.forces_W, ref.forces_W, rtol=1e-9, atol=1e-9
        )
        np.testing.assert_allclose(
            fast.unobservable_projector, ref.unobservable_projector, atol=1e-9
        )
    return fast


@pytest.mark.parametrize(
    "bodies",
    [
        ["lwr_link_6"],
        ["lwr_link_3", "lwr_link_7"],
        ["lwr_link_2", "lwr_link_5", "lwr_link_7"],
        ["lwr_link_1"],
    ],
)
def test_compiled_estimate_equals_reference_lwr(bodies):
    last = _compare(lwr_plant(), bodies, np.random.default_rng(len(bodies)))
    if bodies == ["lwr_link_1"]:
        # One joint moves link 1: only one force direction is seen.
        assert last.rank == 1


def test_compiled_estimate_padded_slots_equal_reference():
    # Fewer contacts than max_contacts: zero forces and identity P_N blocks
    # in the unused slots, on both paths.
    last = _compare(
        lwr_plant(), ["lwr_link_4"], np.random.default_rng(9), max_contacts=3
    )
    np.testing.assert_array_equal(last.forces_W[1:], 0)
    np.testing.assert_array_equal(
        last.unobservable_projector[3:, 3:], np.eye(6)
    )


def test_compiled_estimate_equals_reference_tree():
    # Contacts on both branches (prismatic joint in one), and on a body
    # welded to a moving one.
    _compare(tree_plant(), ["c", "e"], np.random.default_rng(3))
    _compare(tree_plant(), ["a"], np.random.default_rng(4))


def test_compiled_estimate_equals_reference_floating_base():
    """A free base (Drake's quaternion floating joint) carrying a
    revolute link: 7 velocities."""
    plant = MultibodyPlant(0.0)
    Parser(plant).AddModelsFromString(
        '<?xml version="1.0"?><sdf version="1.9"><model name="f">'
        + _link("base", 3.0, 0, 0, 0.5)
        + _link("a", 2.0, 0, 0, 0.8)
        + _joint("j1", "revolute", "base", "a", "0 1 0")
        + "</model></sdf>",
        "sdf",
    )
    plant.Finalize()
    assert plant.num_velocities() == 7
    _compare(plant, ["a"], np.random.default_rng(5))
    _compare(plant, ["base", "a"], np.random.default_rng(6))


def test_bad_body_index_is_named():
    plant = lwr_plant()
    estimator, _ = _estimators(plant, 1)
    context = estimator.CreateDefaultContext()
    estimator.GetInputPort("position").FixValue(context, np.zeros(7))
    estimator.GetInputPort("residual").FixValue(context, np.ones(7))
    estimator.GetInputPort("contact_locations").FixValue(
        context, [ContactLocation(999, np.zeros(3))]
    )
    with pytest.raises(RuntimeError, match="body_index = 999"):
        estimator.GetOutputPort("force_estimate_W").Eval(context)
    # A non-finite contact point is an error too, not a silent NaN
    # estimate.
    estimator.GetInputPort("contact_locations").FixValue(
        context,
        [
            ContactLocation(
                plant.GetBodyByName("lwr_link_6").index(),
                np.array([0.0, np.nan, 0.0]),
            )
        ],
    )
    with pytest.raises(RuntimeError, match="p_BoC_B"):
        estimator.GetOutputPort("force_estimate_W").Eval(context)
