"""SelfFilterScore against counts made pixel by pixel."""

import numpy as np
from pydrake.systems.sensors import ImageGrey8U, ImageLabel16I

from closerange.systems.perception.classified_rays import OBSTACLE, ROBOT
from closerange.systems.perception.self_filter_score import SelfFilterScore


def test_counts_match_a_pixel_loop():
    rng = np.random.default_rng(5)
    width, height = 16, 12
    classes = rng.choice([0, ROBOT, OBSTACLE], size=(height, width))
    labels = rng.choice([3, 4, 7, 9], size=(height, width))
    robot_labels = [4, 9]
    class_image = ImageGrey8U(width, height)
    class_image.mutable_data[:, :, 0] = classes
    label_image = ImageLabel16I(width, height)
    label_image.mutable_data[:, :, 0] = labels
    system = SelfFilterScore(width, height, robot_labels)
    context = system.CreateDefaultContext()
    system.GetInputPort("class_image").FixValue(context, class_image)
    system.GetInputPort("label_image").FixValue(context, label_image)
    robot_valid = missed = swallowed = 0
    for c, label in zip(classes.ravel(), labels.ravel()):
        is_robot = label in robot_labels
        robot_valid += is_robot and c != 0
        missed += is_robot and c == OBSTACLE
        swallowed += (not is_robot) and c == ROBOT
    np.testing.assert_array_equal(
        system.GetOutputPort("score").Eval(context),
        [robot_valid, missed, swallowed],
    )
    assert robot_valid and missed and swallowed  # every count exercised
