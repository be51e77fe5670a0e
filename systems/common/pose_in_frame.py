"""A pose input re-expressed in another frame through a fixed transform."""

from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem


class PoseInFixedFrame(LeafSystem):
    """X_PC = X_PB · X_BC: a pose of C in B, re-expressed in a frame P that
    is fixed relative to B (e.g. a calibrated camera pose in the robot base
    B → its pose in the mount's parent frame P, which a self-filter wants).

    .. pydrake_system::

        name: PoseInFixedFrame
        input_ports:
        - X_BC
        output_ports:
        - X_PC

    - ``X_BC`` (RigidTransform): the pose of C in B [m].
    - ``X_PC`` (RigidTransform): the pose of C in P [m].

    Stateless. The port names follow the frames given (defaults above).

    Args:
      X_PB: the fixed pose of B in P.
      input_name, output_name: port names, e.g. "X_BC" and "X_PC".
    """

    def __init__(self, X_PB, input_name="X_BC", output_name="X_PC"):
        super().__init__()
        self._X_PB = RigidTransform(X_PB)
        self._pose_port = self.DeclareAbstractInputPort(
            input_name, AbstractValue.Make(RigidTransform())
        )
        self.DeclareAbstractOutputPort(
            output_name,
            lambda: AbstractValue.Make(RigidTransform()),
            self.CalcPose,
        )

    def CalcPose(self, context, output):
        output.set_value(self._X_PB @ self._pose_port.Eval(context))
