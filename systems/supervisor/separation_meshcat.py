"""The protective separation distance S_p drawn as a shell around the
robot in Meshcat, one drawing per period, so that a replay shows it.

Each of the robot's collision geometries is drawn inflated by S_p, as a
primitive that contains its S_p-neighbourhood (a sphere or capsule grows
its radius, a cylinder becomes a capsule, a box grows by S_p on every side,
an ellipsoid becomes its bounding sphere). A person outside the shell is
farther than S_p from the robot. The colour says the mode: green
``ssm_full``, amber ``ssm_reduced`` and ``pfl``, red the stops. Without an
obstacle in the close range S_p is undefined and nothing is drawn.
"""

import math

from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    Box,
    Capsule,
    Cylinder,
    Ellipsoid,
    QueryObject,
    Rgba,
    Sphere,
)
from pydrake.systems.framework import LeafSystem

from closerange.systems.common.meshcat_tools import TimedMeshcatObject
from closerange.systems.supervisor.safety_supervisor import (
    PFL,
    SSM_FULL,
    SSM_REDUCED,
)

_COLOURS = {
    SSM_FULL: Rgba(0.2, 0.8, 0.3, 0.18),
    SSM_REDUCED: Rgba(1.0, 0.7, 0.1, 0.22),
    PFL: Rgba(1.0, 0.7, 0.1, 0.22),
}
_STOP_COLOUR = Rgba(0.9, 0.15, 0.1, 0.25)


def inflated_shape(shape, s):
    """A primitive containing every point within ``s`` [m] of ``shape``."""
    if isinstance(shape, Sphere):
        return Sphere(shape.radius() + s)
    if isinstance(shape, Capsule):
        return Capsule(shape.radius() + s, shape.length())
    if isinstance(shape, Cylinder):
        return Capsule(shape.radius() + s, shape.length())
    if isinstance(shape, Box):
        return Box(
            shape.width() + 2 * s,
            shape.depth() + 2 * s,
            shape.height() + 2 * s,
        )
    if isinstance(shape, Ellipsoid):
        return Sphere(max(shape.a(), shape.b(), shape.c()) + s)
    raise TypeError(
        f"inflated_shape: unsupported shape {type(shape).__name__}; use "
        "primitives (Box, Sphere, Cylinder, Capsule, Ellipsoid)"
    )


class ProtectiveSeparationMeshcat(LeafSystem):
    """Draws the robot inflated by S_p every ``draw_period``.

    .. pydrake_system::

        name: ProtectiveSeparationMeshcat
        input_ports:
        - query_object
        - s_p
        - mode (optional)

    Inputs:
      query_object: SceneGraph's QueryObject (the robot's geometry poses).
      s_p: [1] m, the supervisor's S_p (NaN: nothing drawn).
      mode: [1] the supervisor's mode index (colour; unconnected: amber).

    Args:
      meshcat: the Meshcat instance.
      plant: the finalized MultibodyPlant of the scene.
      inspector: its SceneGraph's ``model_inspector()``.
      robot_instances: the ModelInstanceIndex list that is the robot.
      draw_period: [s] one drawing per period.
      path: the Meshcat path.
    """

    def __init__(
        self,
        meshcat,
        plant,
        inspector,
        robot_instances,
        draw_period=0.1,
        path="supervisor/protective_separation",
    ):
        super().__init__()
        if not (draw_period > 0 and math.isfinite(draw_period)):
            raise ValueError(
                f"ProtectiveSeparationMeshcat: draw_period = "
                f"{draw_period!r} must be > 0 s"
            )
        self._meshcat = meshcat
        self._geometries = [
            (gid, inspector.GetShape(gid))
            for instance in robot_instances
            for body_index in plant.GetBodyIndices(instance)
            for gid in plant.GetCollisionGeometriesForBody(
                plant.get_body(body_index)
            )
        ]
        for _, shape in self._geometries:
            inflated_shape(shape, 0.0)  # unsupported shapes fail here
        self._frames = TimedMeshcatObject(meshcat, path)
        self._query = self.DeclareAbstractInputPort(
            "query_object", AbstractValue.Make(QueryObject())
        )
        self._s_p = self.DeclareVectorInputPort("s_p", 1)
        self._mode = self.DeclareVectorInputPort("mode", 1)
        self.DeclarePeriodicPublishEvent(draw_period, 0.0, self._Draw)

    def _Draw(self, context):
        path = self._frames.begin_frame(context.get_time())
        s = self._s_p.Eval(context)[0]
        if path is None or not (s >= 0):
            return
        mode = (
            int(self._mode.Eval(context)[0])
            if self._mode.HasValue(context)
            else PFL
        )
        colour = _COLOURS.get(mode, _STOP_COLOUR)
        query = self._query.Eval(context)
        for k, (gid, shape) in enumerate(self._geometries):
            child = f"{path}/g{k}"
            self._meshcat.SetObject(child, inflated_shape(shape, s), colour)
            self._meshcat.SetTransform(child, query.GetPoseInWorld(gid))
