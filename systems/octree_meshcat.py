"""Meshcat drawing of the close-range monitor: octree leaves, reachability
cells and the shortest robot–obstacle segment, replayable offline.

Leaves are drawn as one triangle mesh per label (thousands of separate boxes
would be slow); every drawn frame goes through
:class:`systems.meshcat_tools.TimedMeshcatObject` so ``replay.html`` shows
it at its time.
"""

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import Rgba
from pydrake.systems.framework import LeafSystem

from systems.meshcat_tools import TimedMeshcatObject
from systems.obstacle_octree import OCCLUDED, OCCUPIED

_CUBE_CORNERS = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1)
                          for z in (-1, 1)], float)
# 12 triangles of a cube over the corner numbering above (outward normals).
_CUBE_FACES = np.array([
    [0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
    [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])


def cubes_mesh(centres_W, R_WB, half):
    """(vertices (V, 3), faces (F, 3)) of axis-aligned-in-B cubes."""
    n = len(centres_W)
    corners = (_CUBE_CORNERS * half) @ R_WB.T
    vertices = (centres_W[:, None, :] + corners[None]).reshape(-1, 3)
    faces = (_CUBE_FACES[None] + 8 * np.arange(n)[:, None, None]).reshape(
        -1, 3)
    return vertices, faces


class CloseRangeMeshcatDrawer(LeafSystem):
    """Draws the monitor's state in Meshcat at a fixed period.

    .. pydrake_system::

        name: CloseRangeMeshcatDrawer
        input_ports:
        - octree
        - reachability_grid (optional)
        - closest_points_W (optional)
        output_ports: []

    ``octree``: ObstacleOctree; occupied leaves red, occluded orange.
    ``reachability_grid``: any object with ``reachable_cells()`` →
    (centres_W, min_times); drawn as a point cloud coloured from green
    (reached now) to blue (at the horizon). ``closest_points_W``: [6] the
    shortest robot–obstacle segment, drawn as a black line.
    """

    def __init__(self, meshcat, period, prefix="close_range", shrink=0.9):
        super().__init__()
        self._meshcat = meshcat
        self._shrink = shrink
        self._octree = self.DeclareAbstractInputPort(
            "octree", AbstractValue.Make(object()))
        self._grid = self.DeclareAbstractInputPort(
            "reachability_grid", AbstractValue.Make(object()))
        self._points = self.DeclareVectorInputPort("closest_points_W", 6)
        self._layers = {
            "occupied": TimedMeshcatObject(meshcat, f"{prefix}/occupied"),
            "occluded": TimedMeshcatObject(meshcat, f"{prefix}/occluded"),
            "reachability": TimedMeshcatObject(meshcat,
                                               f"{prefix}/reachability"),
            "segment": TimedMeshcatObject(meshcat, f"{prefix}/segment"),
        }
        self.DeclarePeriodicPublishEvent(period, period / 2, self._Draw)

    def _Draw(self, context):
        t = context.get_time()
        tree = self._octree.Eval(context)
        half = tree.grid.leaf_size / 2 * self._shrink
        R_WB = tree.X_WB.rotation().matrix()
        for name, label, rgba in (("occupied", OCCUPIED, Rgba(0.9, 0.1, 0.1,
                                                               0.9)),
                                  ("occluded", OCCLUDED, Rgba(1.0, 0.55, 0.0,
                                                              0.6))):
            path = self._layers[name].begin_frame(t)
            centres = tree.centres_W(label)
            if len(centres) == 0:
                continue
            v, f = cubes_mesh(centres, R_WB, half)
            self._meshcat.SetTriangleMesh(path, v.T, f.T.astype(np.int32),
                                          rgba)
        if self._grid.HasValue(context):
            grid = self._grid.Eval(context)
            centres, times = grid.reachable_cells()
            path = self._layers["reachability"].begin_frame(t)
            if len(centres):
                from pydrake.perception import BaseField, Fields, PointCloud
                cloud = PointCloud(len(centres), Fields(BaseField.kXYZs
                                                        | BaseField.kRGBs))
                cloud.mutable_xyzs()[:] = centres.T
                horizon = max(float(np.max(times)), 1e-9)
                s = np.clip(times / horizon, 0, 1)
                rgb = np.stack([0 * s, 200 * (1 - s), 80 + 175 * s])
                cloud.mutable_rgbs()[:] = rgb.astype(np.uint8)
                self._meshcat.SetObject(path, cloud,
                                        point_size=grid.resolution * 0.5)
        if self._points.HasValue(context):
            p = self._points.Eval(context)
            path = self._layers["segment"].begin_frame(t)
            if np.all(np.isfinite(p)):
                self._meshcat.SetLine(path, p.reshape(2, 3).T, 4.0,
                                      Rgba(0, 0, 0, 1))
