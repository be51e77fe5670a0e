"""Scripted motion of a model instance from keyframes (robots and humans).

A scenario scripts the human walking past, reaching towards the robot or
pushing a link, and a robot following a joint path, as a list of keyframes:

.. code-block:: yaml

    human_motion:
      interpolation: cubic   # or linear
      keyframes:
      - {time: 0.0, positions: {human_x: -3.0, human_y: 1.5}}
      - {time: 4.0, positions: {human_x: 0.0, human_y: 1.5, shoulder_r_pitch:
      -1.2}}

Joint positions are SI (rad for revolute, m for prismatic). Joints a
keyframe leaves out keep their value of the previous keyframe (the plant's
default position for the first one). The trajectory holds its end values
after the last keyframe.
"""

import dataclasses

import numpy as np
from pydrake.systems.primitives import TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from closerange.systems.common.config import ConfigError, choice, require


@dataclasses.dataclass
class Keyframe:
    """Joint positions (by joint name) at a time [s]."""

    time: float = 0.0
    positions: dict[str, float] = dataclasses.field(default_factory=dict)


@dataclasses.dataclass
class KeyframeMotion:
    """A scripted joint trajectory for one model instance.

    Attributes:
      interpolation: "cubic" (shape-preserving, no overshoot) or "linear".
      keyframes: joint positions at increasing times.
    """

    interpolation: str = choice("cubic", "linear")
    keyframes: list[Keyframe] = dataclasses.field(default_factory=list)

    def validate(self):
        times = [k.time for k in self.keyframes]
        for i in range(1, len(times)):
            require(
                times[i] > times[i - 1],
                self,
                "keyframes",
                f"times must increase strictly: keyframes[{i}].time = "
                f"{times[i]} follows {times[i - 1]}",
            )


def instance_positions_from_keyframes(plant, model_instance, motion):
    """(times (K,), positions (n, K)) of ``model_instance`` at the keyframes.

    Raises ConfigError naming any joint that is not in the instance."""
    default_q = plant.GetPositions(
        plant.CreateDefaultContext(), model_instance
    )
    # Index of each full-q entry within this instance's position vector
    # (an instance's positions need not be contiguous in the plant's q).
    full_indices = plant.GetPositionsFromArray(
        model_instance, np.arange(plant.num_positions(), dtype=float)
    )
    index_in_instance = {int(i): k for k, i in enumerate(full_indices)}
    columns, times = [], []
    q = default_q.copy()
    for keyframe in motion.keyframes:
        q = q.copy()
        for joint_name, value in keyframe.positions.items():
            if not plant.HasJointNamed(joint_name, model_instance):
                raise ConfigError(
                    f"keyframe at t = {keyframe.time}: no joint "
                    f"{joint_name!r} in model instance "
                    f"{plant.GetModelInstanceName(model_instance)!r}"
                )
            joint = plant.GetJointByName(joint_name, model_instance)
            if joint.num_positions() != 1:
                raise ConfigError(
                    f"joint {joint_name!r} has "
                    f"{joint.num_positions()} positions; "
                    "keyframes take 1-DoF joints"
                )
            q[index_in_instance[joint.position_start()]] = value
        columns.append(q)
        times.append(keyframe.time)
    if not columns:
        return np.array([0.0]), default_q[:, np.newaxis]
    return np.array(times), np.column_stack(columns)


def keyframe_trajectory(plant, model_instance, motion):
    """A PiecewisePolynomial of the instance's positions."""
    times, positions = instance_positions_from_keyframes(
        plant, model_instance, motion
    )
    if len(times) == 1:
        return PiecewisePolynomial(positions[:, 0])
    if motion.interpolation == "linear" or len(times) < 3:
        return PiecewisePolynomial.FirstOrderHold(times, positions)
    # Shape-preserving cubic: smooth, and no overshoot between keyframes
    # (a human hand never swings through the robot between two keyframes).
    return PiecewisePolynomial.CubicShapePreserving(
        times, positions, zero_end_point_derivatives=True
    )


def add_keyframe_source(builder, plant, model_instance, motion):
    """Adds a TrajectorySource of the instance's positions (held constant
    after the last keyframe) to ``builder`` and returns it."""
    trajectory = keyframe_trajectory(plant, model_instance, motion)
    source = builder.AddSystem(
        TrajectorySource(
            trajectory,
            output_derivative_order=0,
            zero_derivatives_beyond_limits=True,
        )
    )
    source.set_name(f"{plant.GetModelInstanceName(model_instance)}_motion")
    return source


def add_scripted_motion(builder, scene, model_instance_name, motion):
    """Adds the keyframe source of one instance of a kinematic ``scene``
    (``closerange.diagrams.scene.KinematicScene``) and connects it to the
    scene's
    position input of that instance. Returns the source."""
    plant = scene.plant
    source = add_keyframe_source(
        builder,
        plant,
        plant.GetModelInstanceByName(model_instance_name),
        motion,
    )
    builder.Connect(
        source.get_output_port(), scene.position_input(model_instance_name)
    )
    return source
