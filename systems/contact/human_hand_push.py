"""The human's hand pushing a robot link: the applied force and the hand's
geometry, and the ground truth of the push (seed §6.3's experiments).

The push is an ``ExternallyAppliedSpatialForce`` at a point C on one of the
link's collision primitives with a known profile (raised-cosine ramps), so
the true external torque τ_ext = J_cᵀ F is exact. The hand is a sphere
registered with SceneGraph (perception and illustration roles) resting on
the link at C while it pushes, approaching before and leaving after.
"""

import dataclasses

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    FramePoseVector,
    GeometryFrame,
    GeometryInstance,
    IllustrationProperties,
    PerceptionProperties,
    RenderLabel,
    Rgba,
    Sphere,
)
from pydrake.math import RigidTransform
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import ExternallyAppliedSpatialForce
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.framework import LeafSystem

from closerange.systems.common.config import (
    ConfigError,
    require,
    validate_config,
)
from closerange.systems.common.plant_scratch import declare_plant_scratch
from closerange.systems.contact.contact_force_estimator import ContactLocation

HAND_LABEL = 1000
"""The hand's RenderLabel (its pixels in a label image)."""


@dataclasses.dataclass
class PushConfig:
    """The human's push: a force at a point C on a link's surface.

    C is given on one of the link's collision primitives (``geometry``: its
    name, e.g. "wrist"; empty: the first cylinder/capsule): on a cylinder or
    capsule side at ``axial`` [m] along its axis from its centre and
    ``azimuth_deg`` [°] about the axis from its x axis; on a sphere at
    ``azimuth_deg`` and ``elevation_deg`` [°]. The hand (a sphere of
    ``hand_radius``) rests on the surface at C. During the push C slides along
    the axis at
    ``slide_speed`` [m/s]. The force is ``force_W`` [N] in W, ramped up and
    down with a raised cosine over ``ramp_time`` [s], on between ``t_start``
    and ``t_end`` [s]. The hand approaches from ``approach_distance`` [m]
    over ``approach_time`` [s] before t_start and leaves the same way.
    """

    body: str = "lwr_link_6"
    geometry: str = ""
    axial: float = 0.0
    azimuth_deg: float = 90.0
    elevation_deg: float = 0.0
    slide_speed: float = 0.0
    force_W: list[float] = dataclasses.field(
        default_factory=lambda: [0.0, -15.0, 0.0]
    )
    t_start: float = 0.5
    t_end: float = 1.24
    ramp_time: float = 0.03
    hand_radius: float = 0.045
    approach_distance: float = 0.15
    approach_time: float = 0.3

    def validate(self):
        require(
            self.t_end > self.t_start,
            self,
            "t_end",
            f"must exceed t_start = {self.t_start}",
        )
        require(
            len(self.force_W) == 3 and all(np.isfinite(self.force_W)),
            self,
            "force_W",
            "must be 3 finite numbers [N]",
        )
        require(
            0 <= self.ramp_time <= (self.t_end - self.t_start) / 2,
            self,
            "ramp_time",
            "must be in [0, (t_end - t_start)/2] s",
        )
        require(self.hand_radius > 0, self, "hand_radius", "must be > 0 m")
        require(
            self.approach_time > 0 and self.approach_distance >= 0,
            self,
            "approach_time",
            "must be > 0 s",
        )

    def force_scale(self, t):
        """Raised-cosine ramped on/off profile in [0, 1]."""
        if t < self.t_start or t > self.t_end:
            return 0.0
        if self.ramp_time == 0:
            return 1.0
        rise = min(t - self.t_start, self.t_end - t) / self.ramp_time
        return 1.0 if rise >= 1 else 0.5 - 0.5 * np.cos(np.pi * rise)

    def hand_gap(self, t):
        """Distance [m] of the hand's surface from C."""
        if self.t_start <= t <= self.t_end:
            return 0.0
        dt = self.t_start - t if t < self.t_start else t - self.t_end
        return self.approach_distance * min(1.0, dt / self.approach_time)

    def axial_at(self, t):
        s = min(max(t, self.t_start), self.t_end) - self.t_start
        return self.axial + self.slide_speed * s


def contact_geometry(plant, inspector, body, push):
    """(X_BG, radius, is_sphere) of the collision primitive C is placed on:
    the one named ``push.geometry`` (a sphere, cylinder or capsule), or the
    body's first cylinder/capsule."""
    for geometry_id in plant.GetCollisionGeometriesForBody(body):
        shape = inspector.GetShape(geometry_id)
        name = inspector.GetName(geometry_id).split("::")[-1]
        if push.geometry and name != push.geometry:
            continue
        if isinstance(shape, Sphere) and push.geometry:
            return inspector.GetPoseInFrame(geometry_id), shape.radius(), True
        if hasattr(shape, "radius") and hasattr(shape, "length"):
            return (
                inspector.GetPoseInFrame(geometry_id),
                shape.radius(),
                False,
            )
    raise ConfigError(
        f"PushConfig.geometry = {push.geometry!r} on body {push.body!r}: no "
        f"such sphere/cylinder/capsule collision geometry"
    )


class HumanHandPush(LeafSystem):
    """The human's hand: applies the push and poses the hand geometry; the
    ground truth.

    .. pydrake_system::

        name: HumanHandPush
        input_ports:
        - robot_state
        - body_poses
        output_ports:
        - applied_spatial_force
        - hand_pose
        - force_true_W
        - contact_point_true_W
        - tau_ext_true
        - force_observable_true_W
        - initial_contact_point_W
        - hand_position_W
        - contact_locations_true
        - in_contact

    Ports:
      robot_state: [q; v] of ``plant`` (nq + nv) [rad, rad/s].
      body_poses: the plant's body poses (list of X_WB).
      applied_spatial_force: for the plant's applied_spatial_force input.
      hand_pose: the hand frame's FramePoseVector for SceneGraph.
      force_true_W: F [N] in W (0 when the hand does not push).
      contact_point_true_W: p_WC [m] (NaN while the hand is off).
      tau_ext_true: τ_ext = J_cᵀ(q) F [N m] (nv).
      force_observable_true_W: (I − P_N) F [N] in W, the part of F the
        residual can see.
      initial_contact_point_W: the robot's material point where the push
        starts, posed now [m] in W.
      hand_position_W: the hand sphere's centre [m] in W.
      contact_locations_true: list[ContactLocation], the true C while the
        hand touches, else empty (an oracle contact locator).
      in_contact: 1 while F ≠ 0, else 0.
    """

    def __init__(self, plant, scene_graph, push):
        super().__init__()
        self._plant = plant
        self._push = validate_config(push)
        if not plant.HasBodyNamed(push.body):
            raise ConfigError(
                f"PushConfig.body = {push.body!r}: no such body in the plant"
            )
        self._body = plant.GetBodyByName(push.body)
        inspector = scene_graph.model_inspector()
        self._X_BG, self._radius, self._on_sphere = contact_geometry(
            plant, inspector, self._body, push
        )
        self._force = np.asarray(push.force_W, dtype=float)
        # The hand: its own SceneGraph source and frame, a sphere the camera
        # renders (perception) and Meshcat draws (illustration).
        self._source_id = scene_graph.RegisterSource("human_hand")
        self._frame_id = scene_graph.RegisterFrame(
            self._source_id, GeometryFrame("hand")
        )
        geometry = GeometryInstance(
            RigidTransform(), Sphere(push.hand_radius), "hand_sphere"
        )
        perception = PerceptionProperties()
        perception.AddProperty("phong", "diffuse", Rgba(0.9, 0.75, 0.65, 1.0))
        perception.AddProperty("label", "id", RenderLabel(HAND_LABEL))
        geometry.set_perception_properties(perception)
        illustration = IllustrationProperties()
        illustration.AddProperty(
            "phong", "diffuse", Rgba(0.9, 0.75, 0.65, 1.0)
        )
        geometry.set_illustration_properties(illustration)
        scene_graph.RegisterGeometry(self._source_id, self._frame_id, geometry)
        nx = plant.num_positions() + plant.num_velocities()
        self._state_port = self.DeclareVectorInputPort("robot_state", nx)
        self._poses_port = self.DeclareAbstractInputPort(
            "body_poses", AbstractValue.Make([RigidTransform()])
        )
        self._context_cache = declare_plant_scratch(self, plant)
        self.DeclareAbstractOutputPort(
            "applied_spatial_force",
            lambda: AbstractValue.Make([ExternallyAppliedSpatialForce()]),
            self.CalcAppliedForce,
            prerequisites_of_calc={self.time_ticket()},
        )
        self.DeclareAbstractOutputPort(
            "hand_pose",
            lambda: AbstractValue.Make(FramePoseVector()),
            self.CalcHandPose,
            prerequisites_of_calc={
                self.time_ticket(),
                self._poses_port.ticket(),
            },
        )
        self.DeclareVectorOutputPort(
            "force_true_W",
            3,
            self.CalcForceTrue,
            prerequisites_of_calc={self.time_ticket()},
        )
        self.DeclareVectorOutputPort(
            "contact_point_true_W",
            3,
            self.CalcContactPointTrue,
            prerequisites_of_calc={
                self.time_ticket(),
                self._poses_port.ticket(),
            },
        )
        self.DeclareVectorOutputPort(
            "tau_ext_true",
            plant.num_velocities(),
            self.CalcTauExtTrue,
            prerequisites_of_calc={
                self.time_ticket(),
                self._state_port.ticket(),
            },
        )
        self.DeclareVectorOutputPort(
            "force_observable_true_W",
            3,
            self.CalcForceObservable,
            prerequisites_of_calc={
                self.time_ticket(),
                self._state_port.ticket(),
            },
        )
        self.DeclareVectorOutputPort(
            "initial_contact_point_W",
            3,
            lambda c, o: o.SetFromVector(
                self._X_WB(c) @ self.contact_point_B(self._push.t_start)[0]
            ),
            prerequisites_of_calc={self._poses_port.ticket()},
        )
        self.DeclareVectorOutputPort(
            "hand_position_W",
            3,
            lambda c, o: o.SetFromVector(self._X_WH(c).translation()),
            prerequisites_of_calc={
                self.time_ticket(),
                self._poses_port.ticket(),
            },
        )
        self.DeclareAbstractOutputPort(
            "contact_locations_true",
            lambda: AbstractValue.Make([ContactLocation(0, np.zeros(3))]),
            self.CalcContactLocationsTrue,
            prerequisites_of_calc={self.time_ticket()},
        )
        self.DeclareVectorOutputPort(
            "in_contact",
            1,
            lambda c, o: o.SetAtIndex(
                0, float(self._push.force_scale(c.get_time()) > 0)
            ),
            prerequisites_of_calc={self.time_ticket()},
        )

    @property
    def source_id(self):
        return self._source_id

    @property
    def body(self):
        return self._body

    def contact_point_B(self, t):
        """(p_BC, n_B): C and the outward surface normal in B at time t."""
        phi = np.radians(self._push.azimuth_deg)
        if self._on_sphere:
            theta = np.radians(self._push.elevation_deg)
            radial = np.array(
                [
                    np.cos(phi) * np.cos(theta),
                    np.sin(phi) * np.cos(theta),
                    np.sin(theta),
                ]
            )
            p_GC = self._radius * radial
        else:
            radial = np.array([np.cos(phi), np.sin(phi), 0.0])
            p_GC = self._radius * radial + [0.0, 0.0, self._push.axial_at(t)]
        return self._X_BG @ p_GC, self._X_BG.rotation() @ radial

    def _force_W(self, t):
        return self._push.force_scale(t) * self._force

    def CalcAppliedForce(self, context, output):
        t = context.get_time()
        p_BC, _ = self.contact_point_B(t)
        force = ExternallyAppliedSpatialForce()
        force.body_index = self._body.index()
        force.p_BoBq_B = p_BC
        force.F_Bq_W = SpatialForce(np.zeros(3), self._force_W(t))
        output.set_value([force])

    def _X_WB(self, context):
        return self._poses_port.Eval(context)[int(self._body.index())]

    def _X_WH(self, context):
        t = context.get_time()
        p_BC, n_B = self.contact_point_B(t)
        offset = self._push.hand_radius + self._push.hand_gap(t)
        return self._X_WB(context) @ RigidTransform(p_BC + offset * n_B)

    def CalcHandPose(self, context, output):
        output.get_mutable_value().set_value(
            self._frame_id, self._X_WH(context)
        )

    def CalcContactLocationsTrue(self, context, output):
        t = context.get_time()
        output.set_value(
            []
            if self._push.hand_gap(t) > 0
            else [
                ContactLocation(
                    int(self._body.index()), self.contact_point_B(t)[0]
                )
            ]
        )

    def CalcForceTrue(self, context, output):
        output.SetFromVector(self._force_W(context.get_time()))

    def CalcContactPointTrue(self, context, output):
        t = context.get_time()
        if self._push.hand_gap(t) > 0:
            output.SetFromVector(np.full(3, np.nan))
            return
        output.SetFromVector(self._X_WB(context) @ self.contact_point_B(t)[0])

    def _jacobian(self, context):
        plant = self._plant
        plant_context = self._context_cache.Eval(context).context
        plant.SetPositionsAndVelocities(
            plant_context, self._state_port.Eval(context)
        )
        p_BC, _ = self.contact_point_B(context.get_time())
        return plant.CalcJacobianTranslationalVelocity(
            plant_context,
            JacobianWrtVariable.kV,
            self._body.body_frame(),
            p_BC,
            plant.world_frame(),
            plant.world_frame(),
        )

    def CalcTauExtTrue(self, context, output):
        output.SetFromVector(
            self._jacobian(context).T @ self._force_W(context.get_time())
        )

    def CalcForceObservable(self, context, output):
        # The projection of F onto range(J_c), by numpy's pseudo-inverse
        # (independent of the estimator's; the same relative cut-off as its
        # default).
        J = self._jacobian(context)
        F = self._force_W(context.get_time())
        output.SetFromVector(np.linalg.pinv(J.T, rcond=1e-3) @ (J.T @ F))
