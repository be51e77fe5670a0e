"""Contact point detection from a depth camera (seed §6.2, Algorithm 1).

The depth frame arrives as
:class:`~closerange.systems.perception.classified_rays.ClassifiedRays`
(the robot already removed by a self-filter: its rays are class ROBOT). The
remaining OBSTACLE points are searched for the human hand:

* acquisition: the obstacle point nearest to the robot's surface, if closer
  than ``acquisition_distance``, seeds the hand; the hand is the obstacle
  points within ``hand_radius`` of the seed;
* tracking: the next frames keep the obstacle points within
  ``tracking_radius`` of the previous hand position p_h (the centroid of the
  hand points); the hand is lost (and re-acquired) when fewer than
  ``min_hand_points`` remain.

The contact point is the robot surface vertex nearest to the hand: Algorithm 1
over all links and vertices, vectorised (a k-d tree instead of the nested
loop). The robot's surface vertices are sampled from its collision geometry
(:func:`closerange.systems.common.mesh_geometry.sample_robot_surfaces`:
primitives, and Mesh and Convex shapes from OBJ or glTF on their true
surface, the mesh's own vertices included) and posed with the current q at
every evaluation, so the contact point follows the hand as it
slides along a link and the robot as it moves between camera frames.

The camera sees only the near side of the hand: the centroid of its visible
points lies about half a hand thickness in front of the hand's centre, along
the viewing ray (for a sphere of radius ρ, the visible hemisphere's centroid
is ρ/2 in front of the centre). The hand position p_h is therefore the
centroid moved by ``hand_depth_offset`` along the mean viewing direction.

Two references for "the hand" (``contact_reference``):

* ``"hand_position"`` (default): Algorithm 1 literally, the vertex nearest to
  p_h. A hand pressing with its palm centred on the contact has its centre
  on the surface normal through the contact, so the nearest vertex is the
  contact point.
* ``"nearest_hand_point"``: the vertex at minimum distance from any visible
  hand point. The hand's own contact patch is usually hidden from the
  camera (by the hand, or removed by the self-filter's margin), so the
  nearest visible points lie on the hand's rim, a few cm from the contact;
  kept for hands seen edge-on and as a diagnostic.
"""

import dataclasses

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem, ValueProducer
from scipy.spatial import cKDTree

from closerange.systems.common.config import (
    choice,
    require,
    require_positive,
    validate_config,
)
from closerange.systems.common.mesh_geometry import sample_robot_surfaces
from closerange.systems.common.plant_scratch import declare_plant_scratch
from closerange.systems.contact.contact_force_estimator import ContactLocation
from closerange.systems.perception.classified_rays import (
    OBSTACLE,
    ClassifiedRays,
)


@dataclasses.dataclass
class ContactLocatorConfig:
    """Attributes (SI units; the seed gives none of these numbers):
    period: camera frame period [s] at which the hand is tracked
      (Kinect: 1/30 s).
    surface_spacing: spacing [m] of the robot surface vertices (the seed's
      triangle mesh); the contact point is quantised to about half this.
    acquisition_distance: an obstacle point closer than this [m] to the
      robot surface can start a hand track.
    hand_radius: radius [m] around the acquisition seed taken as the hand.
    tracking_radius: radius [m] around the previous p_h searched in the
      next frame (hand speed × frame period + hand size).
    min_hand_points: fewer points than this and the hand is lost.
    max_contact_distance: a contact location is output only when the hand
      is within this distance [m] of the robot surface (the self-filter
      removes hand pixels within its margin of the robot, so this must
      exceed that margin).
    hand_depth_offset: shift [m] of the visible hand points' centroid
      along the viewing direction to the hand's centre (≈ half the hand's
      thickness; 0 gives the plain centroid).
    contact_reference: "hand_position" or "nearest_hand_point" (see the
      module docstring).
    search_region_min_W, search_region_max_W: corners [m] of the
      axis-aligned box in W where hands are searched (e.g. above the floor
      and the table); empty: everywhere. Points outside are ignored.
    """

    period: float = 1.0 / 30.0
    surface_spacing: float = 0.01
    acquisition_distance: float = 0.25
    hand_radius: float = 0.12
    tracking_radius: float = 0.15
    min_hand_points: int = 20
    max_contact_distance: float = 0.06
    hand_depth_offset: float = 0.0225
    contact_reference: str = choice("hand_position", "nearest_hand_point")
    search_region_min_W: list[float] = dataclasses.field(default_factory=list)
    search_region_max_W: list[float] = dataclasses.field(default_factory=list)

    def validate(self):
        require_positive(
            self,
            "period",
            "surface_spacing",
            "acquisition_distance",
            "hand_radius",
            "tracking_radius",
            "max_contact_distance",
        )
        require(
            np.isfinite(self.hand_depth_offset)
            and self.hand_depth_offset >= 0,
            self,
            "hand_depth_offset",
            "must be a finite number >= 0 [m]",
        )
        require(
            isinstance(self.min_hand_points, int)
            and self.min_hand_points >= 1,
            self,
            "min_hand_points",
            "must be an integer >= 1",
        )
        for name in ("search_region_min_W", "search_region_max_W"):
            value = getattr(self, name)
            require(
                len(value) in (0, 3) and all(np.isfinite(value)),
                self,
                name,
                "must be empty or 3 finite numbers [m]",
            )
        require(
            len(self.search_region_min_W) == len(self.search_region_max_W)
            and all(
                a < b
                for a, b in zip(
                    self.search_region_min_W, self.search_region_max_W
                )
            ),
            self,
            "search_region_max_W",
            f"must be given with search_region_min_W = "
            f"{self.search_region_min_W} and exceed it",
        )

    def in_search_region(self, points_W):
        """(N,) bool: points inside the search box."""
        if not self.search_region_min_W:
            return np.ones(len(points_W), dtype=bool)
        return np.all(
            (points_W >= self.search_region_min_W)
            & (points_W <= self.search_region_max_W),
            axis=1,
        )


@dataclasses.dataclass
class HandTrack:
    """Abstract state: the tracked hand.

    Attributes:
      valid: a hand is tracked.
      p_WH: (3,) hand position p_h [m] in W (centroid of its points).
      points_W: (K, 3) the hand's points [m] in W in the last frame.
      frame_time: capture time [s] of the frame it was found in.
      num_obstacle_points: obstacle points in that frame.
    """

    valid: bool = False
    p_WH: np.ndarray = dataclasses.field(
        default_factory=lambda: np.full(3, np.nan)
    )
    points_W: np.ndarray = dataclasses.field(
        default_factory=lambda: np.zeros((0, 3))
    )
    frame_time: float = float("nan")
    num_obstacle_points: int = 0


@dataclasses.dataclass
class RobotSurface:
    """The robot's surface vertices, stacked over bodies, in body frames."""

    p_BV: np.ndarray  # (N, 3)
    vertex_body: np.ndarray  # (N,) index into body_indices
    body_indices: list  # BodyIndex per sampled body

    @classmethod
    def from_plant(cls, plant, inspector, model_instances, spacing):
        surfaces = sample_robot_surfaces(
            plant, inspector, model_instances, spacing
        )
        if not surfaces:
            raise ValueError(
                "ContactLocator: the robot model instances have "
                "no collision geometry to sample"
            )
        return cls(
            p_BV=np.vstack([s.p_BQ for s in surfaces]),
            vertex_body=np.concatenate(
                [np.full(len(s.p_BQ), k) for k, s in enumerate(surfaces)]
            ),
            body_indices=[s.body_index for s in surfaces],
        )

    def vertices_W(self, plant, plant_context):
        """(N, 3) vertices posed in W at the context's q (vectorised)."""
        poses = [
            plant.EvalBodyPoseInWorld(plant_context, plant.get_body(b))
            for b in self.body_indices
        ]
        R = np.array([X.rotation().matrix() for X in poses])
        p = np.array([X.translation() for X in poses])
        k = self.vertex_body
        return np.einsum("nij,nj->ni", R[k], self.p_BV) + p[k]


def hand_position(hand_points_W, p_WSo, depth_offset):
    """p_h [m]: the centroid of the visible hand points moved by
    ``depth_offset`` along the mean viewing ray from the sensor origin
    ``p_WSo``."""
    rays = hand_points_W - p_WSo
    view = np.mean(rays / np.linalg.norm(rays, axis=1, keepdims=True), axis=0)
    view /= np.linalg.norm(view)
    return hand_points_W.mean(axis=0) + depth_offset * view


def track_hand(points_W, vertices_W, previous, config, p_WSo=None):
    """One frame of hand acquisition/tracking (vectorised). ``points_W``:
    (M, 3) obstacle points, ``previous``: the last HandTrack, ``p_WSo``: the
    sensor origin in W (None: no depth offset). Returns
    (valid, p_WH, hand_points_W)."""
    points_W = points_W[np.all(np.isfinite(points_W), axis=1)]
    points_W = points_W[config.in_search_region(points_W)]
    if len(points_W) == 0:
        return False, np.full(3, np.nan), np.zeros((0, 3))

    def centre(hand):
        if p_WSo is None or config.hand_depth_offset == 0:
            return hand.mean(axis=0)
        return hand_position(hand, p_WSo, config.hand_depth_offset)

    if previous.valid:
        gate = (
            np.linalg.norm(points_W - previous.p_WH, axis=1)
            <= config.tracking_radius
        )
        if np.count_nonzero(gate) >= config.min_hand_points:
            hand = points_W[gate]
            return True, centre(hand), hand
    # (Re-)acquisition: the obstacle point nearest to the robot surface.
    distance, _ = cKDTree(vertices_W).query(points_W)
    seed = int(np.argmin(distance))
    if distance[seed] > config.acquisition_distance:
        return False, np.full(3, np.nan), np.zeros((0, 3))
    gate = (
        np.linalg.norm(points_W - points_W[seed], axis=1) <= config.hand_radius
    )
    if np.count_nonzero(gate) < config.min_hand_points:
        return False, np.full(3, np.nan), np.zeros((0, 3))
    hand = points_W[gate]
    return True, centre(hand), hand


def nearest_vertex(vertices_W, query_points_W):
    """Algorithm 1, vectorised: over all vertices V and query points H, the
    pair minimising ‖h − v‖. Returns (vertex index, distance [m])."""
    distance, nearest_query = cKDTree(query_points_W).query(vertices_W)
    k = int(np.argmin(distance))
    return k, float(distance[k])


@dataclasses.dataclass
class ContactPoint:
    """Cached result: the contact vertex now."""

    valid: bool
    p_WC: np.ndarray
    body_index: int
    p_BoC_B: np.ndarray
    distance: float
    p_WH: np.ndarray


class ContactLocator(LeafSystem):
    """Tracks the human hand in the self-filtered depth frame and reports the
    robot surface point nearest to it.

    .. pydrake_system::

        name: ContactLocator
        input_ports:
        - rays
        - X_WS
        - position
        output_ports:
        - contact_point_W
        - contact_body
        - hand_distance
        - hand_position_W
        - contact_valid
        - contact_locations

    Ports:
      rays: abstract ClassifiedRays in the sensor frame S (OBSTACLE rays are
        the scene without the robot).
      X_WS: abstract RigidTransform, pose of S in W.
      position: q of ``plant`` (all its positions) [rad, m].
      contact_point_W: (3,) p_WC [m], the robot surface vertex nearest to
        the hand, posed at the current q; NaN when no hand is tracked.
      contact_body: (1,) int(BodyIndex) of the link holding C; −1 if none.
      hand_distance: (1,) ‖hand − C‖ [m] (p_h or the nearest hand point,
        per ``contact_reference``); +inf if no hand is tracked.
      hand_position_W: (3,) p_h [m] in W (NaN if none).
      contact_valid: (1,) 1 if a hand is tracked within
        ``max_contact_distance`` of the robot, else 0.
      contact_locations: abstract list[ContactLocation] with the one contact
        when ``contact_valid``, else empty (for ContactForceEstimator).

    The hand is updated at ``period`` (camera rate) from the latest rays; a
    frame whose ``time`` is older than two periods counts as missing: the
    track is dropped (no contact is reported from stale data). A
    non-finite ``position`` also reports no contact (``contact_valid`` 0).
    """

    def __init__(self, plant, inspector, robot_model_instances, config=None):
        super().__init__()
        self._config = validate_config(config or ContactLocatorConfig())
        self._plant = plant
        self._surface = RobotSurface.from_plant(
            plant,
            inspector,
            robot_model_instances,
            self._config.surface_spacing,
        )
        self._rays_port = self.DeclareAbstractInputPort(
            "rays",
            AbstractValue.Make(
                ClassifiedRays(
                    np.zeros((0, 3)),
                    np.zeros(0),
                    np.zeros(0, np.uint8),
                    0.0,
                    1.0,
                    0.0,
                )
            ),
        )
        self._X_WS_port = self.DeclareAbstractInputPort(
            "X_WS", AbstractValue.Make(RigidTransform())
        )
        self._position_port = self.DeclareVectorInputPort(
            "position", plant.num_positions()
        )
        self._track_index = self.DeclareAbstractState(
            AbstractValue.Make(HandTrack())
        )
        self.DeclarePeriodicUnrestrictedUpdateEvent(
            self._config.period, 0.0, self._UpdateHandTrack
        )
        self._plant_context = declare_plant_scratch(self, plant)
        self._contact = self.DeclareCacheEntry(
            "contact_point",
            ValueProducer(
                allocate=lambda: AbstractValue.Make(_no_contact()),
                calc=self._CalcContactCache,
            ),
            prerequisites_of_calc={
                self._position_port.ticket(),
                self.abstract_state_ticket(self._track_index),
            },
        )
        ticket = {self._contact.ticket()}
        self.DeclareVectorOutputPort(
            "contact_point_W",
            3,
            lambda c, o: o.SetFromVector(self._contact.Eval(c).p_WC),
            prerequisites_of_calc=ticket,
        )
        self.DeclareVectorOutputPort(
            "contact_body",
            1,
            lambda c, o: o.SetAtIndex(
                0, float(self._contact.Eval(c).body_index)
            ),
            prerequisites_of_calc=ticket,
        )
        self.DeclareVectorOutputPort(
            "hand_distance",
            1,
            lambda c, o: o.SetAtIndex(0, self._contact.Eval(c).distance),
            prerequisites_of_calc=ticket,
        )
        self.DeclareVectorOutputPort(
            "hand_position_W",
            3,
            lambda c, o: o.SetFromVector(self._contact.Eval(c).p_WH),
            prerequisites_of_calc=ticket,
        )
        self.DeclareVectorOutputPort(
            "contact_valid",
            1,
            lambda c, o: o.SetAtIndex(0, float(self._contact.Eval(c).valid)),
            prerequisites_of_calc=ticket,
        )
        self.DeclareAbstractOutputPort(
            "contact_locations",
            lambda: AbstractValue.Make([ContactLocation(0, np.zeros(3))]),
            self.CalcContactLocations,
            prerequisites_of_calc=ticket,
        )

    @property
    def surface(self):
        return self._surface

    def _posed_vertices(self, context):
        holder = self._plant_context.Eval(context)
        self._plant.SetPositions(
            holder.context, self._position_port.Eval(context)
        )
        return self._surface.vertices_W(self._plant, holder.context)

    def _UpdateHandTrack(self, context, state):
        previous = context.get_abstract_state(self._track_index).get_value()
        rays = self._rays_port.Eval(context)
        q_finite = np.all(np.isfinite(self._position_port.Eval(context)))
        if (
            rays.time < context.get_time() - 2 * self._config.period
            or not q_finite
        ):
            # Stale frame or unknown robot pose: no hand, no contact.
            track = HandTrack()
        else:
            X_WS = self._X_WS_port.Eval(context)
            points_S = rays.points_S(OBSTACLE)
            points_W = (
                points_S @ X_WS.rotation().matrix().T + X_WS.translation()
            )
            valid, p_WH, hand = track_hand(
                points_W,
                self._posed_vertices(context),
                previous,
                self._config,
                p_WSo=X_WS.translation(),
            )
            # Read-only: the state value is shared with clones of the
            # context and with the cache entries that read it.
            p_WH.setflags(write=False)
            hand.setflags(write=False)
            track = HandTrack(
                valid, p_WH, hand, float(rays.time), len(points_W)
            )
        state.get_mutable_abstract_state(self._track_index).set_value(track)

    def _CalcContactCache(self, context, value):
        track = context.get_abstract_state(self._track_index).get_value()
        if not track.valid or not np.all(
            np.isfinite(self._position_port.Eval(context))
        ):
            value.set_value(_no_contact())
            return
        vertices_W = self._posed_vertices(context)
        query = (
            track.points_W
            if self._config.contact_reference == "nearest_hand_point"
            else track.p_WH.reshape(1, 3)
        )
        k, distance = nearest_vertex(vertices_W, query)
        body = self._surface.body_indices[self._surface.vertex_body[k]]
        value.set_value(
            ContactPoint(
                valid=distance <= self._config.max_contact_distance,
                p_WC=vertices_W[k].copy(),
                body_index=int(body),
                p_BoC_B=self._surface.p_BV[k].copy(),
                distance=distance,
                p_WH=track.p_WH.copy(),
            )
        )

    def CalcContactLocations(self, context, output):
        contact = self._contact.Eval(context)
        output.set_value(
            [ContactLocation(contact.body_index, contact.p_BoC_B)]
            if contact.valid
            else []
        )


def _no_contact():
    return ContactPoint(
        False,
        np.full(3, np.nan),
        -1,
        np.full(3, np.nan),
        float("inf"),
        np.full(3, np.nan),
    )
