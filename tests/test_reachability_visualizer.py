"""Tests of the reachability grid drawing: the face mesh against a brute-force
count of exposed cell faces, the colour ramp's ends, and a Meshcat draw."""

import numpy as np
from pydrake.geometry import Meshcat, MeshcatParams

from closerange.systems.reachability.reachability_grid import ReachabilityGrid
from closerange.systems.reachability.reachability_meshcat import (
    ReachabilityGridVisualizer,
    ReachabilityVisualizerConfig,
    grid_point_cloud,
    grid_surface_mesh,
    time_colours,
)


def _random_grid(rng):
    min_time = np.where(
        rng.random((5, 4, 3)) < 0.5, rng.random((5, 4, 3)) * 0.5, np.inf
    )
    return ReachabilityGrid(
        resolution=0.1,
        time_horizon=0.5,
        lower_index=np.array([-2, 3, 0]),
        min_time=min_time,
    )


def test_surface_mesh_has_one_quad_per_exposed_face():
    rng = np.random.default_rng(0)
    grid = _random_grid(rng)
    reachable = np.isfinite(grid.min_time)
    # Brute force: every reachable cell's faces towards an unreachable (or
    # outside) neighbour.
    expected = 0
    for index in np.argwhere(reachable):
        for axis in range(3):
            for sign in (-1, 1):
                n = index.copy()
                n[axis] += sign
                inside = np.all(n >= 0) and np.all(n < reachable.shape)
                expected += not (inside and reachable[tuple(n)])
    vertices, faces, colours = grid_surface_mesh(grid)
    assert faces.shape[1] == 2 * expected
    assert vertices.shape[1] == 4 * expected == colours.shape[1]
    # Every vertex is a lattice corner of the world grid inside its bounds.
    lower, upper = grid.bounds
    corners = vertices.T / grid.resolution
    np.testing.assert_allclose(corners, np.round(corners), atol=1e-9)
    assert np.all(vertices.T >= lower - 1e-9)
    assert np.all(vertices.T <= upper + 1e-9)


def test_colours_run_from_red_now_to_blue_at_the_horizon():
    c = time_colours([0.0, 0.5, 1.0], 0.5)
    assert c[0, 0] > 0.8 and c[0, 2] < 0.2  # red at 0 s
    assert c[1, 2] > 0.8 and c[1, 0] < 0.2  # blue at the horizon
    np.testing.assert_allclose(c[1], c[2])  # clipped beyond it


def test_point_cloud_and_meshcat_draw():
    rng = np.random.default_rng(1)
    grid = _random_grid(rng)
    cloud = grid_point_cloud(grid)
    centres, times = grid.reachable_cells()
    np.testing.assert_allclose(cloud.xyzs().T, centres)
    meshcat = Meshcat(MeshcatParams(host="localhost"))
    for style in ("cells", "surface"):
        visualizer = ReachabilityGridVisualizer(
            meshcat,
            ReachabilityVisualizerConfig(path=f"grid_{style}", style=style),
        )
        context = visualizer.CreateDefaultContext()
        visualizer.GetInputPort("reachability_grid").FixValue(context, grid)
        visualizer.ForcedPublish(context)
        assert meshcat.HasPath(f"/drake/grid_{style}/frame_0")
