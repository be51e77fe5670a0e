"""The observer's compiled model terms against the Drake reference
(tests/reference/momentum_reference.py: CalcMassMatrix,
CalcGravityGeneralizedForces, AutoDiff Ṁ and CalcBiasTerm) on the LWR IV,
a branching tree with a prismatic joint and a weld, an arm with rotor
inertia, changed link masses and per-instance gravity; and whole simulated
runs of the observer against the same recursion on Drake's terms."""

import numpy as np
import pytest
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator

from closerange.systems.contact.momentum_observer import (
    MomentumObserver,
    MomentumObserverConfig,
)
from tests.fixtures.lwr import lwr_plant
from tests.reference.momentum_reference import (
    DrakeMomentumTerms,
    ReferenceMomentumObserver,
)
from tests.serial_arm_sdf import make_arm_plant, serial_arm_sdf

TREE_SDF_HEAD = """<?xml version="1.0"?><sdf version="1.9"><model name="tree">
<link name="base"/>
<joint name="w" type="fixed"><parent>world</parent><child>base</child>
<pose>0.1 -0.2 0.3 0.2 0.1 0.4</pose></joint>
"""


def _link(name, mass, x, y, z):
    return (
        f'<link name="{name}"><pose>{x} {y} {z} 0.3 0.2 0.1</pose>'
        f"<inertial><pose>0.05 0.02 0.1 0.1 0 0.2</pose>"
        f"<mass>{mass}</mass><inertia><ixx>0.02</ixx><iyy>0.03</iyy>"
        f"<izz>0.01</izz><ixy>0.001</ixy><ixz>0</ixz><iyz>0.002</iyz>"
        f"</inertia></inertial></link>"
    )


def _joint(name, kind, parent, child, axis):
    return (
        f'<joint name="{name}" type="{kind}"><parent>{parent}</parent>'
        f"<child>{child}</child><pose>0.01 0.02 -0.03 0.1 -0.2 0.3</pose>"
        f"<axis><xyz>{axis}</xyz><dynamics><damping>0.3</damping>"
        f"</dynamics></axis></joint>"
    )


def tree_plant():
    """Two branches off a base, a prismatic joint, a welded extra body,
    joint frames offset from the bodies."""
    sdf = (
        TREE_SDF_HEAD
        + _link("a", 2.0, 0, 0, 0.2)
        + _link("b", 1.5, 0.2, 0, 0.4)
        + _link("c", 1.0, 0.3, 0.1, 0.5)
        + _link("d", 1.2, -0.2, 0, 0.3)
        + _link("e", 0.7, -0.3, 0.1, 0.4)
        + _joint("j1", "revolute", "base", "a", "0 0 1")
        + _joint("j2", "revolute", "a", "b", "0 1 0")
        + _joint("j3", "prismatic", "b", "c", "1 0 0.5")
        + _joint("j4", "revolute", "a", "d", "1 0 0")
        + (
            '<joint name="we" type="fixed"><parent>d</parent><child>e</child>'
            "<pose>0.05 0 0.1 0.3 0 0</pose></joint>"
        )
        + "</model></sdf>"
    )
    plant = MultibodyPlant(0.0)
    Parser(plant).AddModelsFromString(sdf, "sdf")
    plant.Finalize()
    return plant


def arm_with_rotors():
    """The serial arm with actuators carrying rotor inertia and gear ratio
    (Drake adds ρ² I_r to M's diagonal)."""
    plant = MultibodyPlant(0.0)
    Parser(plant).AddModelsFromString(serial_arm_sdf(damping=0.2), "sdf")
    for i in range(1, 8):
        actuator = plant.get_joint_actuator(
            plant.GetJointActuatorByName(f"arm_joint_{i}").index()
        )
        actuator.set_default_rotor_inertia(1e-4 * i)
        actuator.set_default_gear_ratio(50.0 + 10 * i)
    plant.Finalize()
    return plant


PLANTS = {
    "lwr": lwr_plant,
    "tree": tree_plant,
    "rotors": arm_with_rotors,
    "arm": make_arm_plant,
}


@pytest.mark.parametrize("name", sorted(PLANTS))
def test_kernel_terms_equal_drake(name):
    plant = PLANTS[name]()
    observer = MomentumObserver(plant)
    reference = DrakeMomentumTerms(plant)
    rng = np.random.default_rng(11)
    for _ in range(10):
        q = rng.uniform(-3, 3, plant.num_positions())
        v = rng.uniform(-3, 3, plant.num_velocities())
        # Values are O(1–10); the two computations differ only by
        # rounding (~1e-14).
        for a, b in zip(observer._model_terms(None, q, v), reference(q, v)):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)


def test_kernel_uses_model_context_parameters():
    plant = make_arm_plant()
    context = plant.CreateDefaultContext()
    rng = np.random.default_rng(2)
    for i in range(1, 8):
        body = plant.GetBodyByName(f"arm_link_{i}")
        body.SetMass(context, body.default_mass() * rng.uniform(0.9, 1.1))
    observer = MomentumObserver(plant, model_context=context)
    reference = DrakeMomentumTerms(plant, context)
    q, v = rng.uniform(-2, 2, 7), rng.uniform(-2, 2, 7)
    for a, b in zip(observer._model_terms(None, q, v), reference(q, v)):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)


def test_kernel_gravity_field_settings():
    """A non-default gravity vector, and gravity disabled for one model
    instance, reach the kernel (τ_g against Drake's)."""
    plant = MultibodyPlant(0.0)
    parser = Parser(plant)
    parser.SetAutoRenaming(True)
    arm = parser.AddModelsFromString(serial_arm_sdf(), "sdf")[0]
    other = parser.AddModelsFromString(
        serial_arm_sdf(name="other").replace(
            "<pose>0 0 0.1 0 0 0</pose>", "<pose>1 0 0.1 0 0 0</pose>"
        ),
        "sdf",
    )[0]
    plant.mutable_gravity_field().set_gravity_vector([0.5, -1.0, -9.0])
    plant.mutable_gravity_field().set_enabled(other, False)
    plant.Finalize()
    observer = MomentumObserver(plant)
    context = plant.CreateDefaultContext()
    rng = np.random.default_rng(6)
    q = rng.uniform(-2, 2, plant.num_positions())
    v = rng.uniform(-2, 2, plant.num_velocities())
    plant.SetPositions(context, q)
    tau_g = observer._model_terms(None, q, v)[1]
    reference = plant.CalcGravityGeneralizedForces(context)
    index = np.arange(14.0)
    other_v = plant.GetVelocitiesFromArray(other, index).astype(int)
    arm_v = plant.GetVelocitiesFromArray(arm, index).astype(int)
    # The disabled instance feels no gravity; the other does.
    np.testing.assert_array_equal(reference[other_v], 0.0)
    assert np.abs(reference[arm_v]).max() > 0.1
    np.testing.assert_allclose(tau_g, reference, rtol=0, atol=1e-9)


@pytest.mark.parametrize("name", ["lwr", "tree"])
@pytest.mark.parametrize("integration", ["trapezoidal", "euler"])
def test_observer_run_equals_reference_observer(name, integration):
    """The same random inputs (a NaN among them, which holds the state)
    through the observer and the reference observer: the same states."""
    plant = PLANTS[name]()
    nv = plant.num_velocities()
    config = MomentumObserverConfig(
        period=0.005,
        gains=list(np.linspace(20.0, 80.0, nv)),
        integration=integration,
    )
    systems = [MomentumObserver(plant, config)]
    systems.append(ReferenceMomentumObserver(plant, config))
    simulators = [Simulator(s) for s in systems]
    rng = np.random.default_rng(4)
    for k in range(30):
        q = rng.uniform(-2, 2, plant.num_positions())
        v = rng.uniform(-2, 2, nv)
        tau = rng.uniform(-10, 10, nv)
        if k == 12:
            v[1] = np.nan
        states = []
        for system, simulator in zip(systems, simulators):
            context = simulator.get_mutable_context()
            system.GetInputPort("position").FixValue(context, q)
            system.GetInputPort("velocity").FixValue(context, v)
            system.GetInputPort("torque").FixValue(context, tau)
            simulator.AdvanceTo(k * 0.005 + 0.001)
            states.append(context.get_discrete_state_vector().CopyToVector())
        # States hold momenta/integrals of O(10): rounding-level
        # agreement, 1e-9 leaves room for accumulation over the steps.
        np.testing.assert_allclose(states[0], states[1], rtol=0, atol=1e-9)
    assert states[0][-1] == 1.0
