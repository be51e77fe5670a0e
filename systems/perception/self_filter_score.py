"""Scores a self-filter's class image against the simulated label image."""

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageGrey8U, ImageLabel16I

from closerange.systems.perception.classified_rays import OBSTACLE, ROBOT


class SelfFilterScore(LeafSystem):
    """Counts how a self-filter's classes agree with the ground-truth
    labels (robot iff the pixel's label is one of the robot's bodies).

    .. pydrake_system::

        name: SelfFilterScore
        input_ports:
        - class_image
        - label_image
        output_ports:
        - score

    - ``class_image`` (ImageGrey8U, width × height): the filter's class per
      pixel (0 = no valid depth, ROBOT, OBSTACLE).
    - ``label_image`` (ImageLabel16I, same size): the render's labels.
    - ``score`` (3,) [pixels]: robot pixels with valid depth; of those, the
      ones left as OBSTACLE (missed robot); other pixels classified ROBOT
      (swallowed obstacle or background).

    Stateless (the output is a function of the inputs).

    Args:
      width, height: image size [pixels].
      robot_labels: the render labels of the robot's bodies.
    """

    def __init__(self, width, height, robot_labels):
        super().__init__()
        self._robot_labels = np.asarray(sorted(robot_labels))
        self._robot_labels.setflags(write=False)
        self._class_port = self.DeclareAbstractInputPort(
            "class_image", AbstractValue.Make(ImageGrey8U(width, height))
        )
        self._label_port = self.DeclareAbstractInputPort(
            "label_image", AbstractValue.Make(ImageLabel16I(width, height))
        )
        self.DeclareVectorOutputPort("score", 3, self.CalcScore)

    def CalcScore(self, context, output):
        classes = self._class_port.Eval(context).data[:, :, 0]
        labels = self._label_port.Eval(context).data[:, :, 0]
        robot = np.isin(labels, self._robot_labels)
        valid = classes != 0
        output.SetFromVector(
            [
                np.count_nonzero(robot & valid),
                np.count_nonzero(robot & (classes == OBSTACLE)),
                np.count_nonzero(~robot & (classes == ROBOT)),
            ]
        )
