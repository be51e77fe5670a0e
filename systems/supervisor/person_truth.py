"""Ground truth of a person near a robot, from the simulated scene: what the
supervisor's decisions are judged against.

The true separation of the robot's and the person's collision geometry
(every pair, SceneGraph's signed distance), the robot body and the body
region at its closest pair, and whether the person is in the robot's close
range C(t) (a reachability grid): any sample of the person's surface within
``close_range_margin`` of a reachable cell. The margin is one octree leaf by
default: the monitor's O(t) holds leaves that meet a reachable cell, so it
reaches up to one leaf beyond C(t).
"""

import dataclasses
import itertools

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import QueryObject
from pydrake.systems.framework import LeafSystem, ValueProducer

from closerange.systems.common.config import (
    require_positive,
    validate_config,
)
from closerange.systems.common.surface_sampling import sample_shape_surface
from closerange.systems.supervisor.body_regions import (
    HumanRegionMap,
    default_body_regions,
    geometry_regions,
)


@dataclasses.dataclass
class PersonTruthConfig:
    """region_map: the region of each of the person's geometries;
    close_range_margin [m]: how near a reachable cell counts as in C(t);
    surface_spacing [m]: spacing of the person's surface samples."""

    region_map: HumanRegionMap = dataclasses.field(
        default_factory=HumanRegionMap
    )
    close_range_margin: float = 0.09
    surface_spacing: float = 0.03

    def validate(self):
        require_positive(self, "close_range_margin", "surface_spacing")


class PersonTruth(LeafSystem):
    """The person's true separation from the robot, its closest pair and
    whether it is in the close range.

    .. pydrake_system::

        name: PersonTruth
        input_ports:
        - query_object
        - close_range (optional)
        output_ports:
        - separation
        - closest_points_W
        - robot_body
        - region
        - in_close_range

    Inputs:
      query_object: SceneGraph's QueryObject.
      close_range: abstract ReachabilityGrid C(t) (unconnected or None:
        ``in_close_range`` is NaN).
    Outputs (evaluated on demand, e.g. by a logger):
      separation: [1] m, minimum signed distance robot ↔ person.
      closest_points_W: [6] m, p_W of the closest robot point, then of the
        person's point.
      robot_body: [1] BodyIndex (as float) of the robot point's body.
      region: [1] index in ``regions`` of the person's region at the pair.
      in_close_range: [1] 1 if the person is within the margin of C(t).

    Args:
      plant: the finalized MultibodyPlant of the scene.
      inspector: its SceneGraph's ``model_inspector()``.
      robot_instances: the ModelInstanceIndex list that is the robot.
      config: PersonTruthConfig.
      regions: the BodyRegion table (default: ISO/TS 15066).
    """

    def __init__(
        self, plant, inspector, robot_instances, config=None, regions=None
    ):
        super().__init__()
        config = validate_config(config or PersonTruthConfig())
        self._config = config
        names = tuple(r.name for r in (regions or default_body_regions()))
        self._region_of = geometry_regions(
            plant, inspector, config.region_map, names
        )
        self._robot_body_of = {}
        for instance in robot_instances:
            for body_index in plant.GetBodyIndices(instance):
                body = plant.get_body(body_index)
                for gid in plant.GetCollisionGeometriesForBody(body):
                    self._robot_body_of[gid] = float(int(body_index))
        if not self._robot_body_of:
            raise ValueError(
                "PersonTruth: the robot has no collision geometry"
            )
        self._pairs = list(
            itertools.product(self._robot_body_of, self._region_of)
        )
        self._surface = [
            (
                gid,
                sample_shape_surface(
                    inspector.GetShape(gid), config.surface_spacing
                )[0],
            )
            for gid in self._region_of
        ]
        step = config.close_range_margin
        self._stencil = step * np.array(
            list(itertools.product((-1.0, 0.0, 1.0), repeat=3))
        )

        self._query = self.DeclareAbstractInputPort(
            "query_object", AbstractValue.Make(QueryObject())
        )
        self._close_range = self.DeclareAbstractInputPort(
            "close_range", AbstractValue.Make(object())
        )
        # [separation, p_WR, p_WP, robot body, region].
        self._pair = self.DeclareCacheEntry(
            "closest_pair",
            ValueProducer(
                allocate=AbstractValue.Make(np.zeros(9)).Clone,
                calc=self._CalcClosestPair,
            ),
            prerequisites_of_calc={self._query.ticket()},
        )
        ticket = {self._pair.ticket()}
        for name, start, stop in (
            ("separation", 0, 1),
            ("closest_points_W", 1, 7),
            ("robot_body", 7, 8),
            ("region", 8, 9),
        ):
            self.DeclareVectorOutputPort(
                name, stop - start, self._pair_output(start, stop), ticket
            )
        self.DeclareVectorOutputPort(
            "in_close_range",
            1,
            self._CalcInCloseRange,
            {self._query.ticket(), self._close_range.ticket()},
        )

    def _pair_output(self, start, stop):
        def calc(context, output):
            output.SetFromVector(self._pair.Eval(context)[start:stop])

        return calc

    def _CalcClosestPair(self, context, cache_value):
        query = self._query.Eval(context)
        best = np.full(9, np.inf)
        for robot_id, person_id in self._pairs:
            result = query.ComputeSignedDistancePairClosestPoints(
                robot_id, person_id
            )
            if result.distance < best[0]:
                if result.id_A == robot_id:
                    p_RC, p_PC = result.p_ACa, result.p_BCb
                else:
                    p_RC, p_PC = result.p_BCb, result.p_ACa
                best = np.concatenate(
                    [
                        [result.distance],
                        query.GetPoseInWorld(robot_id) @ p_RC,
                        query.GetPoseInWorld(person_id) @ p_PC,
                        [
                            self._robot_body_of[robot_id],
                            self._region_of[person_id],
                        ],
                    ]
                )
        cache_value.set_value(best)

    def _CalcInCloseRange(self, context, output):
        grid = (
            self._close_range.Eval(context)
            if self._close_range.HasValue(context)
            else None
        )
        if grid is None:
            output.SetAtIndex(0, np.nan)
            return
        query = self._query.Eval(context)
        p_W = np.vstack(
            [
                (query.GetPoseInWorld(gid) @ p_GQ.T).T
                for gid, p_GQ in self._surface
            ]
        )
        points = (p_W[:, None, :] + self._stencil[None, :, :]).reshape(-1, 3)
        output.SetAtIndex(0, float(np.any(grid.reachable_at(points))))
