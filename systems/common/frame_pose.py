"""The pose in the world of a frame fixed to a plant frame, from the
SceneGraph query object (a sensor mount, the robot base)."""

from pydrake.common.value import AbstractValue
from pydrake.geometry import QueryObject
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem


class FramePoseInWorld(LeafSystem):
    """Pose X_WS = X_WB · X_BF · X_FS of a frame S fixed to a plant frame F
    (on body B).

    .. pydrake_system::

        name: FramePoseInWorld
        input_ports:
        - query_object
        output_ports:
        - X_WS

    ``X_WS``: abstract RigidTransform [m]. ``frame`` is any plant Frame
    (body frame or a fixed offset frame); ``X_FS`` an extra fixed offset.
    The body's pose is SceneGraph's, so it follows whatever poses the
    scene (a stepped plant or a kinematic one).
    """

    def __init__(self, plant, frame, X_FS=RigidTransform()):
        super().__init__()
        self._body_frame_id = plant.GetBodyFrameIdOrThrow(frame.body().index())
        self._X_BS = frame.GetFixedPoseInBodyFrame() @ X_FS
        self._query = self.DeclareAbstractInputPort(
            "query_object", AbstractValue.Make(QueryObject())
        )
        self.DeclareAbstractOutputPort(
            "X_WS",
            lambda: AbstractValue.Make(RigidTransform()),
            self.CalcPose,
            prerequisites_of_calc={self._query.ticket()},
        )

    def CalcPose(self, context, output):
        query = self._query.Eval(context)
        output.set_value(
            query.GetPoseInWorld(self._body_frame_id) @ self._X_BS
        )
