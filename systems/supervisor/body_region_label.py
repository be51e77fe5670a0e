"""The body region the robot would hit, from the simulated scene.

The supervisor's PFL limit depends on the body region at the monitor's
closest obstacle point (ISO/TS 15066 Annex A); a person tracker would label
it in a real cell. In simulation the scene knows it: the region of the
person's collision geometry nearest to that point, if it lies within
``max_distance`` (the point is on an octree leaf, within one leaf diagonal
of the surface that made it); otherwise the point is not on the person and
the region is unknown (-1), which the supervisor takes as its most
restrictive one.
"""

import dataclasses
import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import QueryObject
from pydrake.systems.framework import LeafSystem

from closerange.systems.common.config import (
    require_positive,
    validate_config,
)
from closerange.systems.supervisor.body_regions import (
    HumanRegionMap,
    default_body_regions,
    geometry_regions,
)


@dataclasses.dataclass
class BodyRegionLabelConfig:
    """region_map: the region of each of the person's geometries;
    max_distance [m]: farthest a labelled point may be from the person
    (default: one 0.09 m leaf's diagonal)."""

    region_map: HumanRegionMap = dataclasses.field(
        default_factory=HumanRegionMap
    )
    max_distance: float = 0.09 * math.sqrt(3.0)

    def validate(self):
        require_positive(self, "max_distance")


class BodyRegionLabel(LeafSystem):
    """Region index of the person's geometry at the monitor's obstacle
    point.

    .. pydrake_system::

        name: BodyRegionLabel
        input_ports:
        - query_object
        - closest_points_W
        output_ports:
        - body_region

    Inputs:
      query_object: SceneGraph's QueryObject.
      closest_points_W: [6] m, the monitor's closest robot point, then
        obstacle point p_WO, in W.
    Outputs:
      body_region: [1] index in ``regions`` of the region whose geometry
        is nearest to p_WO within ``max_distance``; -1 when none is, or
        p_WO is NaN (the supervisor's ``body_region`` input).

    Args:
      plant: the finalized MultibodyPlant of the scene.
      inspector: its SceneGraph's ``model_inspector()``.
      config: BodyRegionLabelConfig.
      regions: the supervisor's BodyRegion table (default: ISO/TS 15066).
    """

    def __init__(self, plant, inspector, config=None, regions=None):
        super().__init__()
        config = validate_config(config or BodyRegionLabelConfig())
        self._config = config
        names = tuple(r.name for r in (regions or default_body_regions()))
        self._region_of = geometry_regions(
            plant, inspector, config.region_map, names
        )
        self._query = self.DeclareAbstractInputPort(
            "query_object", AbstractValue.Make(QueryObject())
        )
        self._points = self.DeclareVectorInputPort("closest_points_W", 6)
        self.DeclareVectorOutputPort("body_region", 1, self._CalcBodyRegion)

    def _CalcBodyRegion(self, context, output):
        p_WO = self._points.Eval(context)[3:]
        region, nearest = -1, math.inf
        if np.all(np.isfinite(p_WO)):
            for result in self._query.Eval(
                context
            ).ComputeSignedDistanceToPoint(p_WO, self._config.max_distance):
                r = self._region_of.get(result.id_G)
                if r is not None and result.distance < nearest:
                    region, nearest = r, result.distance
        output.SetAtIndex(0, float(region))
