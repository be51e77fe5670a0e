"""Meshcat drawing of a sensor's self-filtered point clouds: obstacle
points red, robot points blue, in the world frame, replayable offline
(:class:`closerange.systems.common.meshcat_tools.TimedMeshcatObject`)."""

from pydrake.common.value import AbstractValue
from pydrake.geometry import Rgba
from pydrake.math import RigidTransform
from pydrake.perception import BaseField, Fields, PointCloud
from pydrake.systems.framework import LeafSystem

from closerange.systems.common.meshcat_tools import TimedMeshcatObject

OBSTACLE_RGBA = Rgba(0.9, 0.1, 0.1, 1.0)
ROBOT_RGBA = Rgba(0.1, 0.3, 0.95, 1.0)


class CloudDrawer(LeafSystem):
    """Draws a sensor's obstacle (red) and robot (blue) clouds in Meshcat at
    ``self_filter/<name>/{obstacle,robot}``, every ``period`` [s].

    .. pydrake_system::

        name: CloudDrawer
        input_ports:
        - obstacle_cloud_S
        - robot_cloud_S
        - X_WS

    * ``obstacle_cloud_S`` / ``robot_cloud_S``: PointCloud [m] in the sensor
      frame S (a self-filter's outputs).
    * ``X_WS``: RigidTransform, the sensor frame in the world.

    Every ``stride``-th point is drawn (keeps a recording small), as points
    of ``point_size`` [m].
    """

    def __init__(self, meshcat, name, period, stride=1, point_size=0.012):
        super().__init__()
        self._meshcat = meshcat
        self._stride = int(stride)
        self._point_size = float(point_size)
        self._objects = {
            "obstacle": (
                TimedMeshcatObject(meshcat, f"self_filter/{name}/obstacle"),
                OBSTACLE_RGBA,
            ),
            "robot": (
                TimedMeshcatObject(meshcat, f"self_filter/{name}/robot"),
                ROBOT_RGBA,
            ),
        }
        cloud = AbstractValue.Make(PointCloud(0))
        self._ports = {
            "obstacle": self.DeclareAbstractInputPort(
                "obstacle_cloud_S", cloud
            ),
            "robot": self.DeclareAbstractInputPort(
                "robot_cloud_S", cloud.Clone()
            ),
        }
        self._pose = self.DeclareAbstractInputPort(
            "X_WS", AbstractValue.Make(RigidTransform())
        )
        self.DeclarePeriodicPublishEvent(period, 0.0, self.Draw)

    def Draw(self, context):
        X_WS = self._pose.Eval(context)
        for key, (obj, rgba) in self._objects.items():
            path = obj.begin_frame(context.get_time())
            if path is None:
                continue
            p_S = self._ports[key].Eval(context).xyzs()[:, :: self._stride]
            p_W = X_WS @ p_S if p_S.shape[1] else p_S
            cloud = PointCloud(p_W.shape[1], Fields(BaseField.kXYZs))
            cloud.mutable_xyzs()[:] = p_W
            self._meshcat.SetObject(path, cloud, self._point_size, rgba)
