"""The true force of a contact between a robot and a person's body regions
in a kinematic scene (ISO/TS 15066 body regions, Annex A).

A kinematic scene poses the robot and the person; nothing in it pushes
back. This system gives their contacts a force from the scene's geometry
and each region's biomechanics:

* the overlap δ = −φ of the region's collision geometry with the robot's,
  φ SceneGraph's signed distance at the scripted poses (deepest pair per
  region, its normal n);
* the region is its effective mass m_H on its spring k (ISO/TS 15066
  Table A.3, :mod:`closerange.systems.supervisor.body_regions`) pressed by
  the robot's surface, and held at its scripted pose by the person
  (``hold_stiffness``, critically damped by default):

      m_H ü = F − k_hold u − c_hold u̇,   F = k max(0, δ − u),

  u the region's displacement along n, away from the robot;
* the robot is rigid: its path does not yield to the contact (a kinematic,
  position-controlled robot, i.e. ISO/TS 15066 A.3 with m_R = ∞).

Between updates the overlap moves linearly (the bodies move continuously
between samples) and the region is integrated in substeps of at most
``max_substep`` (semi-implicit Euler), so a transient's peak is not lost
between samples. An impact at speed v on a region at rest peaks at
v sqrt(m_H k) (k_hold ≪ k); a person pressing into a stopped robot by δ
settles at k k_hold δ / (k + k_hold) ≈ k_hold δ.
"""

import dataclasses
import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import QueryObject
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.framework import LeafSystem

from closerange.systems.common.config import (
    require,
    require_non_negative,
    require_positive,
    validate_config,
)
from closerange.systems.common.plant_scratch import declare_plant_scratch
from closerange.systems.contact._region_spring import (
    RegionSprings,
    advance_regions,
)
from closerange.systems.supervisor.body_regions import (
    HumanRegionMap,
    RegionTable,
    default_body_regions,
    geometry_regions,
)


@dataclasses.dataclass
class BodyRegionContactConfig:
    """Configuration of :class:`BodyRegionContact` (SI units).

    period: update period [s].
    max_substep: longest integration substep [s]; 1e-4 resolves the
      stiffest region (hand: sqrt(k / m_H) = 354 rad/s) to 3.5 % of a
      radian per step.
    region_map: the region of each of the person's collision geometries.
    hold_stiffness: [N/m] how stiffly the person holds a region at its
      scripted pose (the human arm's endpoint stiffness in a posture is a
      few hundred N/m: Mussa-Ivaldi, Hogan and Bizzi, J. Neurosci. 5, 1985).
    hold_damping_ratio: damping of the hold relative to critical
      (2 sqrt(k_hold m_H)).
    query_margin: [m] pairs farther apart than this are not in contact and
      are not queried (SceneGraph's broad phase).
    peak_window: [s] ``peak_force`` is the largest force over this window
      (set it to the log period so that sampled logs miss no peak).
    """

    period: float = 0.005
    max_substep: float = 1e-4
    region_map: HumanRegionMap = dataclasses.field(
        default_factory=HumanRegionMap
    )
    hold_stiffness: float = 500.0
    hold_damping_ratio: float = 1.0
    query_margin: float = 0.05
    peak_window: float = 0.01

    def validate(self):
        require_positive(
            self, "period", "max_substep", "query_margin", "peak_window"
        )
        require_non_negative(self, "hold_stiffness", "hold_damping_ratio")
        require(
            self.max_substep <= self.period,
            self,
            "max_substep",
            f"must be <= period ({self.period} s)",
        )


class BodyRegionContact(LeafSystem):
    """Contact forces between a robot and a person's body regions.

    .. pydrake_system::

        name: BodyRegionContact
        input_ports:
        - query_object
        - positions
        output_ports:
        - force_W
        - contact
        - tau_ext
        - peak_force
        - peak_force_limit
        - peak_region
        - max_region_force

    Inputs:
      query_object: SceneGraph's QueryObject (the scripted poses).
      positions: [plant nq] the plant's full positions (for the contact
        Jacobians) [rad, m].

    Outputs (from the last update):
      force_W: [3] N, the net force of the person on the robot, in W.
      contact: [1] 1 while some region presses on the robot.
      tau_ext: [nv] N m, Σ J_cᵀ F_c on the robot's velocities (instances
        in the order given, each in the plant's order): the external torque
        a momentum observer would see.
      peak_force: [1] N, the largest force over the last ``peak_window`` of
        the region nearest to (or beyond) its transient limit.
      peak_force_limit: [1] N, that region's transient limit (NaN without a
        contact in the window).
      peak_region: [1] that region's index in ``regions`` (-1: none).
      max_region_force: [n_regions] N, each region's largest force so far.

    Args:
      plant: the finalized MultibodyPlant of the scene.
      inspector: its SceneGraph's ``model_inspector()``.
      robot_instances: the ModelInstanceIndex list that is the robot.
      config: BodyRegionContactConfig.
      regions: the BodyRegion table (default: ISO/TS 15066 Tables A.2/A.3).
    """

    def __init__(
        self, plant, inspector, robot_instances, config=None, regions=None
    ):
        super().__init__()
        config = validate_config(config or BodyRegionContactConfig())
        self._config = config
        regions = list(regions or default_body_regions())
        for region in regions:
            validate_config(region)
        table = RegionTable(regions)
        self._table = table
        self._region_of = geometry_regions(
            plant, inspector, config.region_map, table.names
        )
        self._robot_body_of = {}
        v_index = []
        for instance in robot_instances:
            for body_index in plant.GetBodyIndices(instance):
                body = plant.get_body(body_index)
                for gid in plant.GetCollisionGeometriesForBody(body):
                    self._robot_body_of[gid] = body
            v_index.extend(
                plant.GetVelocitiesFromArray(
                    instance, np.arange(plant.num_velocities())
                ).astype(int)
            )
        if not self._robot_body_of:
            raise ValueError(
                "BodyRegionContact: the robot has no collision geometry"
            )
        self._v_index = np.array(v_index, dtype=int)
        n_r, nv = len(regions), len(v_index)
        self._n_regions = n_r
        mass = np.array([r.effective_mass for r in regions])
        self._springs = RegionSprings(
            table.spring_constant.copy(),
            1.0 / mass,
            np.full(n_r, config.hold_stiffness),
            2.0
            * config.hold_damping_ratio
            * np.sqrt(config.hold_stiffness * mass),
        )
        self._substeps = math.ceil(config.period / config.max_substep - 1e-9)
        self._window = max(1, round(config.peak_window / config.period))
        self._world = plant.world_frame()
        self._scratch = declare_plant_scratch(self, plant)

        self._query = self.DeclareAbstractInputPort(
            "query_object", AbstractValue.Make(QueryObject())
        )
        self._positions = self.DeclareVectorInputPort(
            "positions", plant.num_positions()
        )
        # [u, u̇] per region, the last overlap per region, initialized.
        self._springs_state = self.DeclareDiscreteState(2 * n_r + n_r + 1)
        # force_W, contact, tau_ext.
        self._now_state = self.DeclareDiscreteState(4 + nv)
        # Each period's peak force per region, newest first.
        self._peaks_state = self.DeclareDiscreteState(self._window * n_r)
        self._max_state = self.DeclareDiscreteState(n_r)
        self.DeclarePeriodicDiscreteUpdateEvent(
            config.period, 0.0, self._Update
        )
        now = {self.discrete_state_ticket(self._now_state)}
        peaks = {self.discrete_state_ticket(self._peaks_state)}
        self.DeclareVectorOutputPort(
            "force_W", 3, self._slice_output(0, 3), now
        )
        self.DeclareVectorOutputPort(
            "contact", 1, self._slice_output(3, 4), now
        )
        self.DeclareVectorOutputPort(
            "tau_ext", nv, self._slice_output(4, 4 + nv), now
        )
        for name, index in (
            ("peak_force", 0),
            ("peak_force_limit", 1),
            ("peak_region", 2),
        ):
            self.DeclareVectorOutputPort(
                name, 1, self._peak_output(index), peaks
            )
        self.DeclareVectorOutputPort(
            "max_region_force",
            n_r,
            lambda context, output: output.SetFromVector(
                context.get_discrete_state(self._max_state).value()
            ),
            {self.discrete_state_ticket(self._max_state)},
        )

    @property
    def region_names(self):
        return self._table.names

    def _slice_output(self, start, stop):
        def calc(context, output):
            output.SetFromVector(
                context.get_discrete_state(self._now_state).value()[start:stop]
            )

        return calc

    def _peak_output(self, index):
        def calc(context, output):
            output.SetAtIndex(0, self._worst_peak(context)[index])

        return calc

    def _worst_peak(self, context):
        """(peak, limit, region) of the region with the largest peak over
        its transient limit in the window."""
        peaks = context.get_discrete_state(self._peaks_state).value()
        peak = peaks.reshape(self._window, self._n_regions).max(axis=0)
        limit = self._table.transient_force
        if not np.any(peak > 0):
            return 0.0, math.nan, -1.0
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(peak > 0, peak / limit, 0.0)
        r = int(np.argmax(ratio))
        return float(peak[r]), float(limit[r]), float(r)

    def _deepest_pairs(self, query):
        """Per region: signed distance φ of its deepest pair with the robot
        (query_margin when none is nearer), the unit force direction on the
        robot, the robot point p_WC and its body (None)."""
        n_r = self._n_regions
        phi = np.full(n_r, self._config.query_margin)
        direction = np.zeros((n_r, 3))
        p_WC = np.zeros((n_r, 3))
        bodies = [None] * n_r
        for pair in query.ComputeSignedDistancePairwiseClosestPoints(
            self._config.query_margin
        ):
            a, b = pair.id_A, pair.id_B
            if a in self._robot_body_of and b in self._region_of:
                robot_id, r, sign = a, self._region_of[b], 1.0
                p_GC = pair.p_ACa
            elif b in self._robot_body_of and a in self._region_of:
                robot_id, r, sign = b, self._region_of[a], -1.0
                p_GC = pair.p_BCb
            else:
                continue
            if pair.distance < phi[r]:
                phi[r] = pair.distance
                # nhat_BA_W points from B to A: the push on A.
                direction[r] = sign * pair.nhat_BA_W
                X_WG = query.GetPoseInWorld(robot_id)
                p_WC[r] = X_WG @ p_GC
                bodies[r] = self._robot_body_of[robot_id]
        return phi, direction, p_WC, bodies

    def _Update(self, context, discrete_state):
        n_r = self._n_regions
        springs = context.get_discrete_state(self._springs_state).value()
        phi, direction, p_WC, bodies = self._deepest_pairs(
            self._query.Eval(context)
        )
        state = springs[: 2 * n_r].reshape(n_r, 2).copy()
        overlap_end = -phi
        overlap_start = (
            -springs[2 * n_r : 3 * n_r] if springs[-1] > 0 else overlap_end
        )
        force, peak = advance_regions(
            self._springs,
            state,
            overlap_start,
            overlap_end,
            self._config.period,
            self._substeps,
        )
        force_W = np.zeros(3)
        tau = np.zeros(len(self._v_index))
        pressing = np.flatnonzero(force > 0)
        if pressing.size:
            scratch = self._scratch.Eval(context)
            plant, plant_context = scratch.plant, scratch.context
            plant.SetPositions(plant_context, self._positions.Eval(context))
            for r in pressing:
                F_W = force[r] * direction[r]
                force_W += F_W
                body = bodies[r]
                p_BC = plant.CalcPointsPositions(
                    plant_context, self._world, p_WC[r], body.body_frame()
                ).ravel()
                J = plant.CalcJacobianTranslationalVelocity(
                    plant_context,
                    JacobianWrtVariable.kV,
                    body.body_frame(),
                    p_BC,
                    self._world,
                    self._world,
                )
                tau += J[:, self._v_index].T @ F_W
        discrete_state.set_value(
            self._springs_state, np.concatenate([state.ravel(), phi, [1.0]])
        )
        discrete_state.set_value(
            self._now_state,
            np.concatenate([force_W, [float(pressing.size > 0)], tau]),
        )
        peaks = context.get_discrete_state(self._peaks_state).value()
        discrete_state.set_value(
            self._peaks_state, np.concatenate([peak, peaks[:-n_r]])
        )
        old_max = context.get_discrete_state(self._max_state).value()
        discrete_state.set_value(self._max_state, np.maximum(old_max, peak))
