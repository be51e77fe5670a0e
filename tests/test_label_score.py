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


def test_counts_match_a_pixel_loop():
    """The counts (robot pixels, missed robot, swallowed) against a loop
    over the pixels."""
    rng = np.random.default_rng(5)
    width, height = 16, 12
    classes = rng.choice([0, ROBOT, OBSTACLE], size=(height, width))
    labels = rng.choice([3, 4, 7, 9], size=(height, width))
    robot_labels = [4, 9]
    class_image = ImageGrey8U(width, height)
    class_image.mutable_data[:, :, 0] = classes
    label_image = ImageLabel16I(width, height)
    label_image.mutable_data[:, :, 0] = labels
    system = LabelScore(robot_labels, width, height)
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
        system.GetOutputPort("counts").Eval(context),
        [robot_valid, missed, swallowed],
    )
    assert robot_valid and missed and swallowed  # every count exercised
