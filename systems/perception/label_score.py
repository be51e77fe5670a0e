"""How well a depth self-filter classifies a frame, against the camera's
label image (Drake's ground truth of which body each pixel sees)."""

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageGrey8U, ImageLabel16I

from closerange.systems.perception.classified_rays import OBSTACLE, ROBOT


class LabelScore(LeafSystem):
    """Share of the valid pixels the filter classifies as the label image
    says (robot iff the label is a robot body).

    .. pydrake_system::

        name: LabelScore
        input_ports:
        - class_image
        - label_image
        output_ports:
        - correct_fraction
        - counts

    * ``class_image``: ImageGrey8U, a DepthSelfFilter's classes.
    * ``label_image``: ImageLabel16I, the camera's labels (body indices).
    * ``correct_fraction``: BasicVector(1) in [0, 1] over the valid
      pixels; NaN when no pixel is valid.
    * ``counts``: BasicVector(3) [pixels]: robot pixels with valid depth;
      of those, the ones left as OBSTACLE (missed robot); other pixels
      classified ROBOT (a swallowed obstacle or background).

    ``robot_labels``: the body indices of the robot (e.g.
    ``plant.GetBodyIndices(robot)``).
    """

    def __init__(self, robot_labels, width, height):
        super().__init__()
        self._robot_labels = np.asarray(sorted(int(b) for b in robot_labels))
        self._classes = self.DeclareAbstractInputPort(
            "class_image", AbstractValue.Make(ImageGrey8U(width, height))
        )
        self._labels = self.DeclareAbstractInputPort(
            "label_image", AbstractValue.Make(ImageLabel16I(width, height))
        )
        self.DeclareVectorOutputPort("correct_fraction", 1, self.CalcScore)
        self.DeclareVectorOutputPort("counts", 3, self.CalcCounts)

    def CalcScore(self, context, output):
        classes = self._classes.Eval(context).data[:, :, 0]
        labels = self._labels.Eval(context).data[:, :, 0]
        valid = classes != 0
        truth = np.where(np.isin(labels, self._robot_labels), ROBOT, OBSTACLE)
        n = np.count_nonzero(valid)
        output.SetAtIndex(
            0,
            np.count_nonzero((classes == truth) & valid) / n if n else np.nan,
        )

    def CalcCounts(self, context, output):
        classes = self._classes.Eval(context).data[:, :, 0]
        labels = self._labels.Eval(context).data[:, :, 0]
        robot = np.isin(labels, self._robot_labels)
        output.SetFromVector(
            [
                np.count_nonzero(robot & (classes != 0)),
                np.count_nonzero(robot & (classes == OBSTACLE)),
                np.count_nonzero(~robot & (classes == ROBOT)),
            ]
        )
