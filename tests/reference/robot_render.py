"""Reference virtual depth of a self-filter: Drake's VTK render of the
padded robot's primitives (VTK's own fine tessellation, every body, every
frame), from a robot-only scene the test builds itself.

The filter draws the same padded robot another way: the bodies rigid with
the camera as coarse polyhedra containing them (rendered once per camera
pose) and the moving primitives ray-cast exactly. VTK's tessellation has its
vertices on the surface, so it lies inside the true shape: the filter's
depth is never behind this reference (beyond float noise) and in front of
it by at most the tessellation error plus ``render_facet_tolerance``.
"""

import dataclasses

from pydrake.systems.framework import DiagramBuilder

from closerange.systems.perception._robot_only_scene import RobotOnlyScene
from closerange.systems.perception.depth_camera import resolve_frame

RENDERER = "reference_robot_vtk"


class PaddedRobotRenderer:
    """Renders the padded robot alone as ``camera_config`` sees it."""

    def __init__(self, plant, scene_graph, camera_config, filter_config):
        frame = resolve_frame(plant, camera_config.parent_frame)
        X_PS = camera_config.X_PS.GetDeterministicValue()
        p_BS = (frame.GetFixedPoseInBodyFrame() @ X_PS).translation()
        scene = RobotOnlyScene(
            plant,
            scene_graph,
            filter_config.robot_model_instances,
            filter_config.padding,
            RENDERER,
            sensor_on_body=(frame.body(), p_BS),
            facet_tolerance=0.0,
        )
        builder = DiagramBuilder()
        scene.AddTo(builder, "reference")
        builder.ExportInput(scene.positions_input, "robot_positions")
        builder.ExportOutput(scene.query_output, "query_object")
        self._diagram = builder.Build()
        self._context = self._diagram.CreateDefaultContext()
        self._frame, self._scene = frame, scene
        # The filter's render convention: the camera's intrinsics, a near
        # clip small enough for robot parts close to the lens.
        self._camera = dataclasses.replace(
            camera_config,
            clipping_near=min(0.01, camera_config.clipping_near),
            renderer_name=RENDERER,
        ).depth_render_camera()

    def depth(self, q_robot, X_PS):
        """(H, W) float32 depth [m] of the padded robot (+inf: none) for the
        robot positions ``q_robot`` and the camera at X_PS in its parent."""
        frame_id, X_PbS = self._scene.camera_mount(self._frame, X_PS)
        self._diagram.GetInputPort("robot_positions").FixValue(
            self._context, q_robot
        )
        query = self._diagram.GetOutputPort("query_object").Eval(self._context)
        image = query.RenderDepthImage(self._camera, frame_id, X_PbS)
        return image.data[:, :, 0].copy()
