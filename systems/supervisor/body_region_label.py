"""The body region the robot would hit, from the simulated scene.

The supervisor's PFL limit depends on the body region at the monitor's
closest obstacle point (ISO/TS 15066 Annex A); a person tracker would label
it in a real cell. In simulation the scene knows it: the region of the
person's collision geometries within ``max_distance`` of that point (the
point is an octree leaf's, within one leaf diagonal of the surface that
made it). Where several regions lie that close (a leaf at the chest and
the pelvis) the point may belong to any of them: the label is the most
restrictive one, the lowest v_max = F / sqrt(m_H k) (ISO/TS 15066 A.3 for
a rigid robot, μ = m_H; a finite robot mass raises every region's v_max).
No region that close: the point is not on the person and the region is
unknown (-1), which the supervisor takes as its most restrictive one.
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
      body_region: [1] index in ``regions`` of the most restrictive
        region with a geometry within ``max_distance`` of p_WO; -1 when
        none is, or p_WO is NaN (the supervisor's ``body_region`` input).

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
        regions = regions or default_body_regions()
        names = tuple(r.name for r in regions)
        # v_max with μ = m_H (a rigid robot): the restrictiveness order.
        self._v_max_rigid = [
            r.transient_force / math.sqrt(r.effective_mass * r.spring_constant)
            for r in regions
        ]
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
        region, lowest = -1, math.inf
        if np.all(np.isfinite(p_WO)):
            for result in self._query.Eval(
                context
            ).ComputeSignedDistanceToPoint(p_WO, self._config.max_distance):
                r = self._region_of.get(result.id_G)
                if r is not None and self._v_max_rigid[r] < lowest:
                    region, lowest = r, self._v_max_rigid[r]
        output.SetAtIndex(0, float(region))
