"""The self-filter's private robot scene with mesh robots: padded meshes
as bounding polytopes, unpadded meshes as their triangles (no materials,
no texture files), errors that name the body and the geometry."""

import shutil

import numpy as np
import pytest
from pydrake.geometry import (
    Convex,
    GeometryInstance,
    HalfSpace,
    MakeRenderEngineVtk,
    Mesh,
    PerceptionProperties,
    RenderEngineVtkParams,
    Rgba,
    SceneGraph,
)
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import RevoluteJoint, SpatialInertia
from pydrake.systems.framework import DiagramBuilder

from closerange.systems.common.config import ConfigError
from closerange.systems.common.mesh_geometry import convex_hull
from closerange.systems.perception._robot_only_scene import (
    RobotOnlyScene,
    inflate_shape,
    shape_contains,
)
from tests.fixtures.third_party_robots import drake_models_dir
from tests.test_mesh_raycast import render_one


def ur3e_forearm():
    return Mesh(str(drake_models_dir() / "ur_description/meshes/forearm.gltf"))


def test_padded_mesh_is_a_convex_covering_the_padded_hull():
    shape = ur3e_forearm()
    padded = inflate_shape(shape, 0.02, 0.002)
    assert isinstance(padded, Convex)
    vertices, normals, offsets = convex_hull(shape)
    _, p_normals, p_offsets = convex_hull(padded)
    # Every hull vertex lies at least the padding inside every face of the
    # padded polytope (it contains the hull's Minkowski sum with the ball)…
    assert (vertices @ p_normals.T - p_offsets).max() <= -0.02 + 1e-6
    # …and the padded polytope's vertices stand at most padding +
    # tolerance beyond any hull face plane.
    p_vertices, _, _ = convex_hull(padded)
    assert (p_vertices @ normals.T - offsets).max() <= 0.022 + 1e-6
    assert shape_contains(padded, vertices.mean(axis=0))
    assert not shape_contains(padded, vertices.max(axis=0) + 0.1)


def test_unpadded_mesh_renders_like_the_file_without_its_textures(tmp_path):
    """The unpadded copy of a glTF whose texture files are missing (only
    .gltf and .bin copied): VTK refuses the file itself, the private
    scene's in-memory OBJ of its triangles renders as the original does."""
    folder = drake_models_dir() / "ur_description/meshes"
    for name in ("forearm.gltf", "forearm.bin"):
        shutil.copy(folder / name, tmp_path / name)
    original = Mesh(str(folder / "forearm.gltf"))
    stripped = Mesh(str(tmp_path / "forearm.gltf"))
    X_CG = RigidTransform([0.0, 0.0, 0.35])
    z_ref, _ = render_one(original, X_CG)
    with pytest.raises(RuntimeError):
        render_one(stripped, X_CG)
    z, _ = render_one(inflate_shape(stripped, 0.0), X_CG)
    seen = np.isfinite(z_ref)
    assert seen.sum() > 500
    assert (np.isfinite(z) == seen).mean() > 0.995
    both = seen & np.isfinite(z)
    assert np.median(np.abs(z[both] - z_ref[both])) < 1e-5


def robot_with_visual(shape):
    plant = MultibodyPlant(0.0)
    scene_graph = SceneGraph()
    plant.RegisterAsSourceForSceneGraph(scene_graph)
    robot = plant.AddModelInstance("robot")
    body = plant.AddRigidBody(
        "wrist", robot, SpatialInertia.SolidSphereWithMass(1, 0.1)
    )
    plant.RegisterVisualGeometry(
        body, RigidTransform(), shape, "cover", [1, 1, 1, 1]
    )
    plant.AddJoint(
        RevoluteJoint(
            "wrist_joint", plant.world_frame(), body.body_frame(), [0, 0, 1]
        )
    )
    plant.Finalize()
    return plant, scene_graph


def test_mesh_robot_builds_padded_and_unpadded(caplog):
    plant, scene_graph = robot_with_visual(ur3e_forearm())
    for padding in (0.0, 0.02):
        scene = RobotOnlyScene(
            plant, scene_graph, ["robot"], padding, "vtk_test"
        )
        inspector = scene.scene_graph.model_inspector()
        (geometry_id,) = inspector.GetAllGeometryIds()
        shape = inspector.GetShape(geometry_id)
        assert isinstance(shape, Convex if padding else Mesh)
        # Adding the private renderer registers the geometry with VTK,
        # where Drake would warn about a colour given to a glTF.
        scene.AddTo(DiagramBuilder(), f"test_{padding}")
    assert "glTF defines its own materials" not in caplog.text
    # The check can fail: the source plant's own glTF with a colour warns.
    sg = SceneGraph()
    source = sg.RegisterSource("check")
    instance = GeometryInstance(RigidTransform(), ur3e_forearm(), "gltf")
    properties = PerceptionProperties()
    properties.AddProperty("phong", "diffuse", Rgba(1, 1, 1, 1))
    instance.set_perception_properties(properties)
    sg.AddRenderer("vtk", MakeRenderEngineVtk(RenderEngineVtkParams()))
    sg.RegisterAnchoredGeometry(source, instance)
    assert "glTF defines its own materials" in caplog.text


def test_unsupported_shape_names_body_and_geometry():
    plant, scene_graph = robot_with_visual(HalfSpace())
    with pytest.raises(ConfigError, match=r"'wrist'.*'robot::cover'"):
        RobotOnlyScene(plant, scene_graph, ["robot"], 0.02, "vtk_test")


def test_non_surface_mesh_file_names_body_and_geometry(tmp_path):
    volume = tmp_path / "volume.vtk"
    volume.write_text("# vtk DataFile Version 2.0\n")
    plant, scene_graph = robot_with_visual(Mesh(str(volume)))
    with pytest.raises(ConfigError, match=r"'wrist'.*'robot::cover'"):
        RobotOnlyScene(plant, scene_graph, ["robot"], 0.0, "vtk_test")
