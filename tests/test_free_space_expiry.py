"""The blind-spot bound's pieces against independent references: the exact
distance transform against scipy's, the cube gap against brute force over
every source cell, the expiry rule on analytic cases, and the leaves a
robot primitive fills against a dense point sample."""

import itertools

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw
from scipy.ndimage import distance_transform_edt

from closerange.systems.common.primitive_raycast import KIND_BOX, KIND_SPHERE
from closerange.systems.mapping import free_space_expiry as expiry
from closerange.systems.mapping._distance_transform import (
    dilate_26,
    squared_edt,
    surface_cells,
)
from closerange.systems.mapping.obstacle_octree import LeafGrid
from closerange.systems.mapping.robot_volume import contained_leaves


# Sparse sources, and dense ones (most lines all sources: skipped).
@pytest.mark.parametrize("seed,density", [(0, 0.04), (1, 0.04), (2, 0.9)])
def test_squared_edt_equals_scipy(seed, density):
    rng = np.random.default_rng(seed)
    sources = rng.random((9, 7, 11)) < density
    sources[0, 0, 0] = True  # at least one source
    reference = distance_transform_edt(~sources) ** 2
    assert np.allclose(squared_edt(sources), reference, atol=1e-9)


def test_cube_gap_equals_brute_force_over_every_source_cell():
    rng = np.random.default_rng(3)
    sources = rng.random((6, 5, 7)) < 0.05
    sources[5, 4, 6] = True
    gap = np.sqrt(squared_edt(dilate_26(sources)))
    src = np.argwhere(sources)
    for ijk in itertools.product(*(range(n) for n in sources.shape)):
        # Cubes offset by (a, b, c) cells: sqrt(Σ max(|a_i| − 1, 0)²).
        offset = np.maximum(np.abs(src - np.array(ijk)) - 1, 0)
        brute = np.sqrt((offset**2).sum(axis=1)).min()
        assert gap[ijk] == pytest.approx(brute, abs=1e-9)


def test_surface_cells_have_a_face_neighbour_outside():
    rng = np.random.default_rng(4)
    mask = rng.random((6, 6, 6)) < 0.6
    padded = np.pad(mask, 1)
    for ijk in itertools.product(range(6), repeat=3):
        i, j, k = (c + 1 for c in ijk)
        outside_face = not all(
            padded[i + di, j + dj, k + dk]
            for di, dj, dk in (
                (1, 0, 0), (-1, 0, 0), (0, 1, 0),
                (0, -1, 0), (0, 0, 1), (0, 0, -1),
            )
        )  # fmt: skip
        assert surface_cells(mask)[ijk] == (mask[ijk] and outside_face)


def test_expiry_time_is_the_gap_over_the_human_speed():
    # 10 x 10 x 10 leaves of 0.1 m, the floor at the box's bottom.
    grid = LeafGrid([0, 0, 0], [1, 1, 1], 0.1)
    shape, n = grid.shape, grid.n_leaves
    free_now = np.ones(shape, bool)
    free_now[5, 5, 5] = False  # one leaf not seen free: a source
    free_now = free_now.reshape(-1)
    t_o, v = 2.0, 1.6
    out = expiry.free_until(
        free_now, np.full(n, -np.inf), t_o, grid, 0.0, v
    ).reshape(shape)
    # The source stays untrusted.
    assert out[5, 5, 5] == -np.inf
    # Its neighbours touch it (gap 0): free only at t_o itself.
    assert out[5, 5, 6] == pytest.approx(t_o)
    # The box's outside is a source too (except below the floor): a leaf
    # on the side wall has gap 0, one in the middle of the bottom face is
    # bounded by the nearer of the walls and the source.
    assert out[0, 5, 2] == pytest.approx(t_o)
    # Leaf (5, 5, 1): offset (0, 0, 4) from the source, a gap of 3 cells
    # = 0.3 m; the nearest wall (x = 1) is 4 cells away, the floor none.
    assert out[5, 5, 1] == pytest.approx(t_o + 0.3 / v)
    # A trusted leaf keeps the larger bound; a leaf not seen free keeps
    # its old trust.
    trusted = np.full(n, -np.inf)
    trusted.reshape(shape)[5, 5, 1] = 10.0
    trusted.reshape(shape)[5, 5, 5] = 2.5
    again = expiry.free_until(free_now, trusted, t_o, grid, 0.0, v)
    again = again.reshape(shape)
    assert again[5, 5, 1] == 10.0
    # Trusted at t_o (2.5 > 2.0): not a source, so its neighbours gain.
    assert again[5, 5, 5] == 2.5
    assert again[5, 5, 6] > t_o


def test_base_shift_bounds_every_box_point_motion():
    grid = LeafGrid([-1, -1, 0], [1, 1, 1], 0.1)
    X0 = RigidTransform(RollPitchYaw(0, 0, 0.1), [0.2, 0.0, 0.0])
    X1 = RigidTransform(RollPitchYaw(0, 0, 0.25), [0.3, -0.1, 0.0])
    bound = expiry.base_shift(X0, X1, grid)
    corners = np.array(
        list(itertools.product(*zip(grid.lo_B, grid.hi_B))), float
    )
    moved = np.linalg.norm(
        X1.multiply(corners.T).T - X0.multiply(corners.T).T, axis=1
    )
    assert bound >= moved.max() - 1e-12


PRIMITIVES = [
    (KIND_BOX, np.array([0.23, 0.17, 0.31])),
    (KIND_SPHERE, np.array([0.33])),
]


@pytest.mark.parametrize("kind,prm", PRIMITIVES)
def test_contained_leaves_are_inside_the_primitive(kind, prm):
    grid = LeafGrid([-0.5, -0.5, -0.5], [0.5, 0.5, 0.5], 0.05)
    X_BG = RigidTransform(RollPitchYaw(0.3, -0.2, 0.5), [0.02, -0.03, 0.01])
    leaves = set(contained_leaves(grid, kind, prm, X_BG).tolist())
    assert leaves  # the test has something to check
    # Brute force: every leaf whose 8 corners lie inside the primitive
    # (convex: then the whole cube does).
    h = grid.leaf_size
    X_GB = X_BG.inverse()
    for flat in range(grid.n_leaves):
        ijk = np.array(np.unravel_index(flat, grid.shape))
        corners = (
            grid.lo_B
            + (ijk + np.array(list(itertools.product((0, 1), repeat=3)))) * h
        )
        p_G = X_GB.multiply(corners.T).T
        # How far the farthest corner is outside (> 0) or inside (< 0).
        if kind == KIND_BOX:
            excess = np.max(np.abs(p_G) - prm)
        else:
            excess = np.max(np.linalg.norm(p_G, axis=1)) - prm[0]
        if abs(excess) > 1e-9:  # corners on the surface: either way
            assert (flat in leaves) == (excess < 0), flat


def test_a_leaf_counts_as_filled_when_its_part_above_the_floor_is():
    """The slot under a platform's deck: a box whose bottom lies above the
    floor fills the floor layer's leaves only once their part above the
    floor is inside it (brute force over a lattice of each leaf's points
    above the floor)."""
    grid = LeafGrid([-0.5, -0.5, 0.0], [0.5, 0.5, 0.5], 0.1)
    floor_z = 0.03
    prm = np.array([0.26, 0.21, 0.2])
    X_BG = RigidTransform([0.01, -0.02, 0.22])  # bottom at 0.02 < floor_z
    leaves = set(contained_leaves(grid, KIND_BOX, prm, X_BG, floor_z))
    plain = set(contained_leaves(grid, KIND_BOX, prm, X_BG))
    h = grid.leaf_size
    u = np.linspace(0, 1, 6)
    lattice = np.stack(np.meshgrid(u, u, u, indexing="ij"), -1)
    lattice = lattice.reshape(-1, 3)
    floor_layer = 0
    for flat in range(grid.n_leaves):
        ijk = np.array(np.unravel_index(flat, grid.shape))
        p_B = grid.lo_B + (ijk + lattice) * h
        p_B = p_B[p_B[:, 2] >= floor_z]
        inside = np.all(np.abs(p_B - X_BG.translation()) <= prm, axis=1)
        assert (flat in leaves) == bool(np.all(inside)), flat
        floor_layer += ijk[2] == 0 and flat in leaves
    # The floor layer is filled only thanks to the floor.
    assert floor_layer > 0
    assert not any(np.unravel_index(f, grid.shape)[2] == 0 for f in plain)


def test_robot_volume_grows_the_robot_by_the_padding(tmp_path):
    """RobotVolume with padding p fills the leaves inside the box grown
    by p on every side: a 0.16 m cube centred on a vertex of a 0.1 m grid
    holds no leaf, grown by 0.025 m (0.21 m) the 8 around the vertex."""
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.systems.framework import DiagramBuilder

    from closerange.systems.mapping.robot_volume import RobotVolume

    sdf = tmp_path / "cube.sdf"
    sdf.write_text(
        '<?xml version="1.0"?><sdf version="1.9"><model name="cube">'
        '<link name="l"><collision name="c"><geometry><box>'
        "<size>0.16 0.16 0.16</size></box></geometry></collision></link>"
        "</model></sdf>"
    )
    grid = LeafGrid([-0.5, -0.5, -0.5], [0.5, 0.5, 0.5], 0.1)
    counts = {}
    for padding in (0.0, 0.025):
        builder = DiagramBuilder()
        plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
        (cube,) = Parser(plant).AddModels(str(sdf))
        plant.WeldFrames(
            plant.world_frame(),
            plant.GetFrameByName("l"),
            RigidTransform([0.0, 0.0, 0.0]),
        )
        plant.Finalize()
        volume = builder.AddSystem(
            RobotVolume(
                plant,
                scene_graph.model_inspector(),
                [cube],
                grid,
                padding=padding,
            )
        )
        builder.Connect(
            scene_graph.get_query_output_port(),
            volume.GetInputPort("query_object"),
        )
        diagram = builder.Build()
        context = diagram.CreateDefaultContext()
        out = volume.GetOutputPort("robot_volume").Eval(
            volume.GetMyContextFromRoot(context)
        )
        counts[padding] = int(np.count_nonzero(out))
    assert counts == {0.0: 0, 0.025: 8}


def test_robot_volume_rejects_a_negative_padding():
    from closerange.systems.common.config import ConfigError
    from closerange.systems.mapping.robot_volume import RobotVolume

    with pytest.raises(ConfigError, match="padding -0.1"):
        RobotVolume(None, None, [], None, padding=-0.1)
