"""LabelScore against a count by hand on synthetic class and label images."""

import numpy as np
from pydrake.systems.sensors import ImageGrey8U, ImageLabel16I

from closerange.systems.perception.classified_rays import (
    INVALID,
    OBSTACLE,
    ROBOT,
)
from closerange.systems.perception.label_score import LabelScore


def test_share_of_valid_pixels_classified_as_the_labels_say():
    rng = np.random.default_rng(0)
    w, h = 40, 30
    labels = rng.integers(0, 8, (h, w))  # bodies 3 and 5 are the robot
    classes = rng.choice([INVALID, ROBOT, OBSTACLE], (h, w))
    system = LabelScore([5, 3], w, h)
    context = system.CreateDefaultContext()
    class_image, label_image = ImageGrey8U(w, h), ImageLabel16I(w, h)
    class_image.mutable_data[:, :, 0] = classes
    label_image.mutable_data[:, :, 0] = labels
    system.GetInputPort("class_image").FixValue(context, class_image)
    system.GetInputPort("label_image").FixValue(context, label_image)
    got = system.GetOutputPort("correct_fraction").Eval(context)[0]
    correct = n = 0
    for v in range(h):
        for u in range(w):
            if classes[v, u] == INVALID:
                continue
            n += 1
            robot = labels[v, u] in (3, 5)
            correct += classes[v, u] == (ROBOT if robot else OBSTACLE)
    assert got == correct / n
    # No valid pixel: NaN, not a made-up score.
    class_image.mutable_data[:] = INVALID
    system.GetInputPort("class_image").FixValue(context, class_image)
    assert np.isnan(system.GetOutputPort("correct_fraction").Eval(context)[0])
