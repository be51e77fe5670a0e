"""Meshcat drawing of the reachability grid: reachable cells coloured by the
minimum time to reach them (like the seed's Figure 1), as ONE object per
frame (a coloured point cloud or a triangle mesh of the outer cell faces),
recorded-run friendly through ``TimedMeshcatObject``."""

import dataclasses

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.perception import BaseField, Fields, PointCloud
from pydrake.systems.framework import LeafSystem

from closerange.systems.common.config import (
    choice,
    require,
    require_positive,
    validate_config,
)
from closerange.systems.common.meshcat_tools import TimedMeshcatObject
from closerange.systems.reachability.reachability_grid import ReachabilityGrid

# Colour ramp for min time / horizon, 0 (now) -> 1 (horizon): red, yellow,
# green, cyan, blue.
_RAMP = np.array(
    [
        [0.85, 0.10, 0.10],
        [0.95, 0.85, 0.10],
        [0.20, 0.80, 0.20],
        [0.10, 0.75, 0.85],
        [0.15, 0.25, 0.85],
    ]
)


def time_colours(min_time, time_horizon):
    """(N, 3) RGB in [0, 1] for times [s]: red at 0, blue at the horizon
    (boolean grids: every reachable cell at 0 is red)."""
    x = np.clip(np.asarray(min_time, float) / time_horizon, 0.0, 1.0)
    position = x * (len(_RAMP) - 1)
    i = np.minimum(position.astype(int), len(_RAMP) - 2)
    f = (position - i)[:, None]
    return _RAMP[i] * (1 - f) + _RAMP[i + 1] * f


def grid_surface_mesh(grid):
    """Triangle mesh of the faces between reachable and unreachable cells.

    Returns (vertices (3, V) [m] in W, faces (3, F) int32, colours (3, V)),
    each face coloured by its cell's minimum time."""
    reachable = np.isfinite(grid.min_time)
    padded = np.pad(reachable, 1)
    times = np.pad(grid.min_time, 1, constant_values=np.inf)
    s = grid.resolution
    vertices, colours = [], []
    # Unit-square corners of a face normal to `axis`, at the +/- side.
    for axis in range(3):
        u, v = [a for a in range(3) if a != axis]
        for sign in (-1, 1):
            neighbour = np.roll(padded, -sign, axis=axis)
            face = padded & ~neighbour
            index = np.argwhere(face)
            if len(index) == 0:
                continue
            corner = (index - 1 + grid.lower_index).astype(float)
            corner[:, axis] += 1.0 if sign > 0 else 0.0
            quad = np.repeat(corner[:, None, :], 4, axis=1)
            quad[:, 1, u] += 1
            quad[:, 2, u] += 1
            quad[:, 2, v] += 1
            quad[:, 3, v] += 1
            vertices.append(quad.reshape(-1, 3) * s)
            t = times[index[:, 0], index[:, 1], index[:, 2]]
            colours.append(
                np.repeat(time_colours(t, grid.time_horizon), 4, axis=0)
            )
    if not vertices:
        return np.zeros((3, 0)), np.zeros((3, 0), np.int32), np.zeros((3, 0))
    vertices = np.vstack(vertices)
    colours = np.vstack(colours)
    n_quads = len(vertices) // 4
    base = 4 * np.arange(n_quads)
    faces = np.concatenate(
        [
            np.stack([base, base + 1, base + 2]),
            np.stack([base, base + 2, base + 3]),
        ],
        axis=1,
    )
    return vertices.T, faces.astype(np.int32), colours.T


def grid_point_cloud(grid):
    """A PointCloud of the reachable cell centres (W) with RGB by time."""
    centres, times = grid.reachable_cells()
    cloud = PointCloud(len(centres), Fields(BaseField.kXYZs | BaseField.kRGBs))
    cloud.mutable_xyzs()[:] = centres.T
    cloud.mutable_rgbs()[:] = (
        (255 * time_colours(times, grid.time_horizon)).astype(np.uint8).T
    )
    return cloud


@dataclasses.dataclass
class ReachabilityVisualizerConfig:
    """Attributes:
    path: Meshcat path of the drawing.
    period: drawing period [s] (each frame is kept in a recording).
    style: "cells" (a point cloud of cell centres, one point per cell,
      point size = the resolution) or "surface" (the outer faces of the
      reachable cells as one coloured triangle mesh).
    """

    path: str = "reachability_grid"
    period: float = 0.1
    style: str = choice("cells", "surface")

    def validate(self):
        require_positive(self, "period")
        require(
            isinstance(self.path, str) and bool(self.path),
            self,
            "path",
            "must be a non-empty string",
        )


class ReachabilityGridVisualizer(LeafSystem):
    """Draws a ReachabilityGrid in Meshcat every ``config.period``.

    .. pydrake_system::

        name: ReachabilityGridVisualizer
        input_ports:
        - reachability_grid

    Input ``reachability_grid``: AbstractValue of ReachabilityGrid (cells in
    the world frame W). Cells are coloured by minimum time from red (0 s) to
    blue (the horizon).
    """

    def __init__(self, meshcat, config=None):
        super().__init__()
        self._config = validate_config(
            config if config is not None else ReachabilityVisualizerConfig()
        )
        self._meshcat = meshcat
        self._timed = TimedMeshcatObject(meshcat, self._config.path)
        self._grid_port = self.DeclareAbstractInputPort(
            "reachability_grid",
            AbstractValue.Make(ReachabilityGrid.empty()),
        )
        self.DeclarePeriodicPublishEvent(self._config.period, 0.0, self._Draw)
        self.DeclareForcedPublishEvent(self._Draw)

    def _Draw(self, context):
        grid = self._grid_port.Eval(context)
        path = self._timed.begin_frame(context.get_time())
        if path is None:
            return
        if self._config.style == "surface":
            vertices, faces, colours = grid_surface_mesh(grid)
            if faces.shape[1]:
                self._meshcat.SetTriangleColorMesh(
                    path, vertices, faces, colours
                )
        else:
            self._meshcat.SetObject(
                path, grid_point_cloud(grid), point_size=grid.resolution
            )
