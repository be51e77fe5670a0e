"""CloudDrawer draws both clouds, in the world frame, replayable."""

import numpy as np
from pydrake.math import RigidTransform
from pydrake.perception import BaseField, Fields, PointCloud
from pydrake.systems.analysis import Simulator

from closerange.diagrams.runner import make_meshcat
from closerange.systems.perception.cloud_meshcat import CloudDrawer


def test_draws_obstacle_and_robot_clouds_per_frame():
    meshcat = make_meshcat()
    drawer = CloudDrawer(meshcat, "cam", period=0.1, stride=2)
    context = drawer.CreateDefaultContext()
    for port, n in (("obstacle_cloud_S", 10), ("robot_cloud_S", 0)):
        cloud = PointCloud(n, Fields(BaseField.kXYZs))
        cloud.mutable_xyzs()[:] = np.arange(3 * n).reshape(3, n)
        drawer.GetInputPort(port).FixValue(context, cloud)
    drawer.GetInputPort("X_WS").FixValue(context, RigidTransform([1, 2, 3]))
    Simulator(drawer, context).AdvanceTo(0.15)  # draws at 0 and 0.1 s
    # One child per drawn frame (TimedMeshcatObject), for both clouds.
    for part in ("obstacle", "robot"):
        for k in (0, 1):
            assert meshcat.HasPath(f"self_filter/cam/{part}/frame_{k}")
