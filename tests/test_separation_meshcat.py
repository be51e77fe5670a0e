"""The S_p shell: each inflated primitive contains the S_p-neighbourhood of
its shape (points at S_p along the surface normals lie inside), and the
drawer draws one frame per period, nothing while S_p is NaN."""

import numpy as np
import pytest
from pydrake.geometry import (
    Box,
    Capsule,
    Cylinder,
    Ellipsoid,
    Meshcat,
    MeshcatParams,
    Sphere,
)
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from closerange.systems.common.surface_sampling import sample_shape_surface
from closerange.systems.supervisor.separation_meshcat import (
    ProtectiveSeparationMeshcat,
    inflated_shape,
)
from tests.fixtures.probe_scene import (
    add_probe_and_human,
    pose_from_constant_positions,
)


def inside(shape, p):
    """p (N, 3) inside the primitive (its own frame), by hand."""
    if isinstance(shape, Sphere):
        return np.linalg.norm(p, axis=1) <= shape.radius() + 1e-9
    if isinstance(shape, Capsule):
        z = np.clip(p[:, 2], -shape.length() / 2, shape.length() / 2)
        axis = p - np.c_[np.zeros((len(p), 2)), z]
        return np.linalg.norm(axis, axis=1) <= shape.radius() + 1e-9
    if isinstance(shape, Box):
        half = np.array([shape.width(), shape.depth(), shape.height()]) / 2
        return np.all(np.abs(p) <= half + 1e-9, axis=1)
    raise TypeError(shape)


@pytest.mark.parametrize(
    "shape",
    [
        Sphere(0.1),
        Capsule(0.05, 0.3),
        Cylinder(0.06, 0.25),
        Box(0.3, 0.1, 0.2),
        Ellipsoid(0.2, 0.1, 0.05),
    ],
)
@pytest.mark.parametrize("s_p", [0.0, 0.05, 0.8])
def test_inflated_shape_contains_the_neighbourhood(shape, s_p):
    p_GQ, n_GQ = sample_shape_surface(shape, 0.02)
    grown = inflated_shape(shape, s_p)
    assert np.all(inside(grown, p_GQ + s_p * n_GQ))


def test_drawer_draws_a_frame_per_period_and_nothing_without_s_p():
    meshcat = Meshcat(MeshcatParams(host="localhost"))
    builder = DiagramBuilder()
    plant, scene_graph, probe = add_probe_and_human(builder)
    pose_from_constant_positions(
        builder, plant, scene_graph, np.zeros(plant.num_positions())
    )
    drawer = builder.AddSystem(
        ProtectiveSeparationMeshcat(
            meshcat,
            plant,
            scene_graph.model_inspector(),
            [probe],
            draw_period=0.1,
            path="test_shell",
        )
    )
    s_p = builder.AddSystem(ConstantVectorSource([0.4]))
    builder.Connect(
        scene_graph.get_query_output_port(),
        drawer.GetInputPort("query_object"),
    )
    builder.Connect(s_p.get_output_port(), drawer.GetInputPort("s_p"))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(0.25)  # draws at 0, 0.1, 0.2
    for k in range(3):
        assert meshcat.HasPath(f"test_shell/frame_{k}/g0")
    assert not meshcat.HasPath("test_shell/frame_3")
    s_p.get_mutable_source_value(
        s_p.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    ).set_value([np.nan])
    simulator.AdvanceTo(0.35)  # a frame begins, nothing is drawn in it
    assert not meshcat.HasPath("test_shell/frame_3/g0")


def test_unsupported_shapes_are_named():
    from pydrake.geometry import HalfSpace

    with pytest.raises(TypeError, match="HalfSpace"):
        inflated_shape(HalfSpace(), 0.1)
