"""Joint-velocity admittance control at the contact point (seed §6.3).

"The robot is controlled at the joint velocity level with a classical
admittance control scheme": the contact point C (latched in its body when
the contact is detected) is given the Cartesian admittance

    M_d ë + D_d ė + K_d e = F̂_c,        e = p_WC,des − p_WC(at contact start),

so it moves along the estimated force and returns to where it was when the
force goes away. The desired contact-point motion is mapped to joint
velocities by closed-loop inverse kinematics on the reference configuration,

    q̇_ref = J_c⁺ (ė + k_clik (p_WC,0 + e − p_WC(q_ref)))
             + (I − J_c⁺ J_c) k_null (q_home − q_ref),

with J_c the contact point's translational Jacobian at q_ref and J_c⁺ its
damped pseudo-inverse; q_home is the configuration at contact start. The
reference (q_ref, q̇_ref) is tracked by the robot's inner joint controller.

The seed uses a "soft" (Experiment 1) and a "rigid" (Experiment 2) parameter
set; :meth:`AdmittanceControllerConfig.soft` / :meth:`.stiff` are ours (the
seed gives no numbers).
"""

import dataclasses

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.tree import BodyIndex, JacobianWrtVariable
from pydrake.systems.framework import LeafSystem

from closerange.systems.common.config import (
    require,
    require_non_negative,
    require_positive,
    validate_config,
)
from closerange.systems.common.plant_scratch import declare_plant_scratch
from closerange.systems.contact.contact_force_estimator import ContactLocation


@dataclasses.dataclass
class AdmittanceControllerConfig:
    """Attributes:
    period: control period h [s].
    mass: M_d [kg] of the contact-point admittance.
    damping: D_d [N s/m].
    stiffness: K_d [N/m] (pulls the point back to its start).
    clik_gain: k_clik [1/s] of the inverse kinematics' position feedback.
    nullspace_gain: k_null [1/s] pulling q_ref to q_home in J_c's null space.
    max_joint_speed: |q̇_ref| limit [rad/s]; a faster command is scaled
      down as a whole (direction kept) and ``saturated`` is raised.
    jacobian_damping: λ [m] of J⁺ = Jᵀ (J Jᵀ + λ² I)⁻¹ near singularities.
    release_distance: after the contact ends the latch is released once
      ‖e‖ and h‖ė‖ are below this [m].
    """

    period: float = 0.005
    mass: float = 2.0
    damping: float = 40.0
    stiffness: float = 100.0
    clik_gain: float = 50.0
    nullspace_gain: float = 2.0
    max_joint_speed: float = 1.5
    jacobian_damping: float = 0.01
    release_distance: float = 1e-4

    @classmethod
    def soft(cls):
        """Experiment 1: compliant (ω = 7 rad/s, ζ ≈ 1.4): 20 N moves the
        contact point 20 cm, and the point keeps moving for a while after
        release."""
        return cls(mass=2.0, damping=40.0, stiffness=100.0)

    @classmethod
    def stiff(cls):
        """Experiment 2: rigid (ω = 39 rad/s, ζ ≈ 1.3): 40 N moves the point
        1.3 cm; faster transient."""
        return cls(mass=2.0, damping=200.0, stiffness=3000.0)

    def validate(self):
        require_positive(
            self,
            "period",
            "mass",
            "damping",
            "clik_gain",
            "max_joint_speed",
            "jacobian_damping",
            "release_distance",
        )
        require_non_negative(self, "stiffness", "nullspace_gain")
        require(
            self.clik_gain * self.period < 1,
            self,
            "clik_gain",
            f"clik_gain * period must be < 1 (period = {self.period} s)",
        )
        omega = np.sqrt(self.stiffness / self.mass)
        require(
            omega * self.period < 0.5
            and self.damping / self.mass * self.period < 1,
            self,
            "stiffness",
            "the admittance is too fast for the period "
            "(need sqrt(K/M) h < 0.5 and D/M h < 1)",
        )


def _slices(nq):
    return dict(
        e=slice(0, 3),
        edot=slice(3, 6),
        q_ref=slice(6, 6 + nq),
        q_home=slice(6 + nq, 6 + 2 * nq),
        p_WC0=slice(6 + 2 * nq, 9 + 2 * nq),
        p_BC=slice(9 + 2 * nq, 12 + 2 * nq),
        body=12 + 2 * nq,
        latched=13 + 2 * nq,
        initialized=14 + 2 * nq,
        saturated=15 + 2 * nq,
        size=16 + 2 * nq,
    )


class AdmittanceController(LeafSystem):
    """Contact-point admittance producing a joint reference.

    .. pydrake_system::

        name: AdmittanceController
        input_ports:
        - position
        - force_estimate_W
        - contact_detected
        - contact_locations
        output_ports:
        - desired_state
        - contact_displacement_W
        - saturated

    Ports:
      position: measured q (nq) [rad] of ``plant`` (used once, to start the
        reference where the robot is).
      force_estimate_W: (3,) F̂_c [N] in W (the first contact's estimate).
      contact_detected: (1,) the observer's flag; no force is admitted
        without it (F = 0).
      contact_locations: abstract list[ContactLocation]; the first entry is
        latched as C when a detected contact starts.
      desired_state: (nq + nv,) [q_ref; q̇_ref] [rad, rad/s] for the inner
        joint controller ([q; 0] before the first update).
      contact_displacement_W: (3,) e [m], the admittance's displacement of C
        from its position at contact start, in W.
      saturated: (1,) 1 if the last q̇_ref was scaled to max_joint_speed.

    Requires nq = nv (revolute/prismatic joints).
    """

    def __init__(self, plant, config=None):
        super().__init__()
        self._config = validate_config(config or AdmittanceControllerConfig())
        if plant.num_positions() != plant.num_velocities():
            raise ValueError(
                "AdmittanceController: needs nq == nv, got "
                f"{plant.num_positions()} and "
                f"{plant.num_velocities()}"
            )
        self._plant = plant
        nq = plant.num_positions()
        self._nq = nq
        self._s = _slices(nq)
        self._position_port = self.DeclareVectorInputPort("position", nq)
        self._force_port = self.DeclareVectorInputPort("force_estimate_W", 3)
        self._detected_port = self.DeclareVectorInputPort(
            "contact_detected", 1
        )
        self._contacts_port = self.DeclareAbstractInputPort(
            "contact_locations",
            AbstractValue.Make([ContactLocation(0, np.zeros(3))]),
        )
        self._state_index = self.DeclareDiscreteState(self._s["size"])
        self._plant_context = declare_plant_scratch(self, plant)
        self.DeclarePeriodicDiscreteUpdateEvent(
            self._config.period, 0.0, self._UpdateReference
        )
        self._qdot_index = self.DeclareDiscreteState(nq)
        ticket = {self.discrete_state_ticket(self._state_index)}
        self.DeclareVectorOutputPort(
            "desired_state",
            2 * nq,
            self.CalcDesiredState,
            prerequisites_of_calc={
                self.xd_ticket(),
                self._position_port.ticket(),
            },
        )
        self.DeclareVectorOutputPort(
            "contact_displacement_W",
            3,
            lambda c, o: o.SetFromVector(self._x(c)[self._s["e"]]),
            prerequisites_of_calc=ticket,
        )
        self.DeclareVectorOutputPort(
            "saturated",
            1,
            lambda c, o: o.SetAtIndex(0, self._x(c)[self._s["saturated"]]),
            prerequisites_of_calc=ticket,
        )

    def _x(self, context):
        return context.get_discrete_state(self._state_index).get_value()

    def _contact_kinematics(self, context, q, body_index, p_BC):
        holder = self._plant_context.Eval(context)
        plant = self._plant
        plant.SetPositions(holder.context, q)
        frame = plant.get_body(BodyIndex(int(body_index))).body_frame()
        p_WC = plant.CalcPointsPositions(
            holder.context, frame, p_BC, plant.world_frame()
        ).ravel()
        J = plant.CalcJacobianTranslationalVelocity(
            holder.context,
            JacobianWrtVariable.kV,
            frame,
            p_BC,
            plant.world_frame(),
            plant.world_frame(),
        )
        return p_WC, J

    def _UpdateReference(self, context, discrete_state):
        s, cfg = self._s, self._config
        x = self._x(context).copy()
        h = cfg.period
        if x[s["initialized"]] < 0.5:
            x[s["q_ref"]] = self._position_port.Eval(context)
            x[s["q_home"]] = x[s["q_ref"]]
            x[s["initialized"]] = 1.0
        detected = self._detected_port.Eval(context)[0] > 0.5
        force = self._force_port.Eval(context)
        if not np.all(np.isfinite(force)):
            force = np.zeros(3)  # Unknown force: admit nothing.
        if detected and x[s["latched"]] < 0.5:
            contacts = self._contacts_port.Eval(context)
            if contacts:
                c = contacts[0]
                x[s["body"]] = c.body_index
                x[s["p_BC"]] = c.p_BoC_B
                x[s["latched"]] = 1.0
                x[s["q_home"]] = x[s["q_ref"]]
                x[s["e"]] = 0.0
                x[s["edot"]] = 0.0
                x[s["p_WC0"]] = self._contact_kinematics(
                    context, x[s["q_ref"]], c.body_index, c.p_BoC_B
                )[0]
        qdot = np.zeros(self._nq)
        x[s["saturated"]] = 0.0
        if x[s["latched"]] > 0.5:
            F = force if detected else np.zeros(3)
            e, edot = x[s["e"]], x[s["edot"]]
            # Semi-implicit Euler of M ë + D ė + K e = F.
            edot = (
                edot
                + h * (F - cfg.damping * edot - cfg.stiffness * e) / cfg.mass
            )
            e = e + h * edot
            x[s["e"]], x[s["edot"]] = e, edot
            q_ref = x[s["q_ref"]]
            p_WC, J = self._contact_kinematics(
                context, q_ref, x[s["body"]], x[s["p_BC"]]
            )
            J_pinv = J.T @ np.linalg.inv(
                J @ J.T + cfg.jacobian_damping**2 * np.eye(3)
            )
            xdot = edot + cfg.clik_gain * (x[s["p_WC0"]] + e - p_WC)
            qdot = J_pinv @ xdot + (np.eye(self._nq) - J_pinv @ J) @ (
                cfg.nullspace_gain * (x[s["q_home"]] - q_ref)
            )
            peak = np.max(np.abs(qdot))
            if peak > cfg.max_joint_speed:
                qdot *= cfg.max_joint_speed / peak
                x[s["saturated"]] = 1.0
            x[s["q_ref"]] = q_ref + h * qdot
            if (
                not detected
                and np.linalg.norm(e) < cfg.release_distance
                and h * np.linalg.norm(edot) < cfg.release_distance
            ):
                x[s["latched"]] = 0.0
                x[s["e"]] = 0.0
                x[s["edot"]] = 0.0
        discrete_state.get_mutable_vector(self._state_index).SetFromVector(x)
        discrete_state.get_mutable_vector(self._qdot_index).SetFromVector(qdot)

    def CalcDesiredState(self, context, output):
        x = self._x(context)
        if x[self._s["initialized"]] < 0.5:
            # Before the first update: hold the robot where it is.
            output.SetFromVector(
                np.concatenate(
                    [self._position_port.Eval(context), np.zeros(self._nq)]
                )
            )
            return
        qdot = context.get_discrete_state(self._qdot_index).get_value()
        output.SetFromVector(np.concatenate([x[self._s["q_ref"]], qdot]))

    def latched_contact(self, context):
        """(body index, p_BoC_B, p_WC0) of the latched contact, or None."""
        x = self._x(context)
        if x[self._s["latched"]] < 0.5:
            return None
        return (
            int(x[self._s["body"]]),
            x[self._s["p_BC"]].copy(),
            x[self._s["p_WC0"]].copy(),
        )
