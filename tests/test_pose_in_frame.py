"""PoseInFixedFrame against composing the transforms by hand."""

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw

from closerange.systems.common.pose_in_frame import PoseInFixedFrame


def test_pose_is_re_expressed_through_the_fixed_transform():
    rng = np.random.default_rng(2)
    X_PB = RigidTransform(RollPitchYaw(rng.uniform(-3, 3, 3)), [0.1, -0.2, 1])
    system = PoseInFixedFrame(X_PB)
    context = system.CreateDefaultContext()
    for _ in range(5):
        X_BC = RigidTransform(
            RollPitchYaw(rng.uniform(-3, 3, 3)), rng.normal(size=3)
        )
        system.GetInputPort("X_BC").FixValue(context, X_BC)
        X_PC = system.GetOutputPort("X_PC").Eval(context)
        # p_PQ = X_PB p_BQ for any point Q fixed in C (here C's x axis tip).
        p_CQ = np.array([1.0, 0.0, 0.0])
        expected = (
            X_PB.rotation().matrix()
            @ (X_BC.rotation().matrix() @ p_CQ + X_BC.translation())
            + X_PB.translation()
        )
        np.testing.assert_allclose(X_PC @ p_CQ, expected, atol=1e-14)


def test_port_names_follow_the_frames():
    system = PoseInFixedFrame(RigidTransform(), "X_WS", "X_MS")
    assert system.GetInputPort("X_WS").get_name() == "X_WS"
    assert system.GetOutputPort("X_MS").get_name() == "X_MS"
