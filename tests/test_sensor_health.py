"""The fuser's per-frame sensor checks (systems/mapping/sensor_health.py):
each fault is raised at the first fusion that sees the bad frame, latched
until ``fault_clear_frames`` good frames, and a faulted sensor frees
nothing (what only it saw free is occluded), on the analytic scene of
tests/test_obstacle_octree.py with its floor at z = 0.03."""

import dataclasses
import math

import numpy as np
from pydrake.math import RigidTransform

from closerange.systems.mapping import _voxel_raycast as vr
from closerange.systems.mapping.obstacle_octree import OCCUPIED
from closerange.systems.mapping.sensor_health import (
    SENSOR_BAD_TIME,
    SENSOR_BLIND,
    SENSOR_FROZEN,
    SENSOR_INCONSISTENT,
    SENSOR_INVALID_POSE,
    SENSOR_OK,
)
from closerange.systems.perception.classified_rays import INVALID
from tests.test_obstacle_octree import (
    X_WA,
    X_WB_cam,
    fixed_context,
    make_fuser,
    scene_rays,
)

PERIOD = 1.0 / 30.0
POSES = {"cam_a": X_WA, "cam_b": X_WB_cam}


def _fuser():
    # The scene's floor is the plane z = 0.03: the floor checks are on.
    # Invalid rays only withhold space (the demo's policy), so what a
    # faulted sensor's space becomes is the fault rule's doing alone.
    return make_fuser(
        floor_checks=True,
        floor_z=0.03,
        fault_clear_frames=2,
        invalid_rays="unobserved",
    )


def _frame(rng, k, seq=None):
    """Frame k of both cameras: captured at k·PERIOD, numbered k (fresh
    noise-free ranges but a new random invalid mask, as a real sensor's
    frames never repeat)."""
    a, b = scene_rays(rng, t=k * PERIOD)
    stamp = dict(sequence=k if seq is None else seq, period=PERIOD)
    return dataclasses.replace(a, **stamp), dataclasses.replace(b, **stamp)


class Run:
    """Fusions in sequence, each at the capture time of its frames plus a
    little (the fuser runs just after the cameras)."""

    def __init__(self, fuser):
        self.fuser, self.memory = fuser, None

    def step(self, t, a, b, poses=POSES):
        context = fixed_context(
            self.fuser, {"cam_a": a, "cam_b": b}, poses, t=t + 1e-3
        )
        tree, self.memory = self.fuser.compute(context, self.memory)
        return tree


def _codes(tree):
    return [int(c) for c in tree.sensor_fault]


def test_good_frames_raise_nothing_and_the_floor_checks_see_the_floor():
    rng = np.random.default_rng(1)
    run = Run(_fuser())
    for k in range(4):
        assert _codes(run.step(k * PERIOD, *_frame(rng, k))) == [0, 0]


def test_frozen_frame_is_flagged_at_once_and_latched_until_good_frames():
    rng = np.random.default_rng(2)
    run = Run(_fuser())
    a0, b0 = _frame(rng, 0)
    run.step(0.0, a0, b0)
    a1, b1 = _frame(rng, 1)
    run.step(PERIOD, a1, b1)
    # cam_b repeats frame 1's data with a fresh stamp (a stuck driver).
    a2, _ = _frame(rng, 2)
    b2 = dataclasses.replace(b1, time=2 * PERIOD, sequence=2)
    assert _codes(run.step(2 * PERIOD, a2, b2)) == [SENSOR_OK, SENSOR_FROZEN]
    # Same sequence number, new time: frozen too (a restamped message).
    a3, b3 = _frame(rng, 3, seq=None)
    b3 = dataclasses.replace(b3, sequence=2)
    assert _codes(run.step(3 * PERIOD, a3, b3))[1] == SENSOR_FROZEN
    # Latched: the first good frame does not clear it, the second does.
    assert _codes(run.step(4 * PERIOD, *_frame(rng, 4)))[1] == SENSOR_FROZEN
    assert _codes(run.step(5 * PERIOD, *_frame(rng, 5))) == [0, 0]


def test_blind_camera_is_flagged_and_frees_nothing_it_alone_saw_free():
    rng = np.random.default_rng(3)
    run = Run(_fuser())
    run.step(0.0, *_frame(rng, 0))
    good = run.step(PERIOD, *_frame(rng, 1))
    a2, b2 = _frame(rng, 2)
    n = len(b2.ranges)
    blind = dataclasses.replace(
        b2,
        ranges=np.full(n, np.nan),
        classes=np.full(n, INVALID, np.uint8),
    )
    tree = run.step(2 * PERIOD, a2, blind)
    assert _codes(tree) == [SENSOR_OK, SENSOR_BLIND]
    # Leaves cam_b freed at the good fusion that cam_a does not free now
    # are occluded now: losing cam_b turned no space free.
    blocked = vr.FLAG_OCCLUDED | vr.FLAG_ROBOT | vr.FLAG_INVALID

    def frees(flags):
        return (flags & vr.FLAG_VIEW > 0) & (flags & blocked == 0)

    only_b = (
        frees(good.sensor_flags[1])
        & ~frees(tree.sensor_flags[0])
        & good.in_close_range
    )
    assert np.count_nonzero(only_b) > 50  # the test has something to check
    assert np.all(tree.labels[only_b] >= OCCUPIED)


def test_time_backwards_and_invalid_pose_are_flagged_at_the_next_fusion():
    rng = np.random.default_rng(4)
    run = Run(_fuser())
    run.step(0.0, *_frame(rng, 0))
    run.step(PERIOD, *_frame(rng, 1))
    a2, b2 = _frame(rng, 2)
    back = dataclasses.replace(b2, time=0.5 * PERIOD)
    assert _codes(run.step(2 * PERIOD, a2, back))[1] == SENSOR_BAD_TIME
    a3, b3 = _frame(rng, 3)
    nan_pose = RigidTransform(X_WB_cam.rotation(), [np.nan, 0.0, 1.0])
    tree = run.step(3 * PERIOD, a3, b3, {"cam_a": X_WA, "cam_b": nan_pose})
    assert _codes(tree) == [SENSOR_OK, SENSOR_INVALID_POSE]
    # The NaN pose marks no garbage: cam_b's flags hold its whole box as
    # occluded or nothing, never a free leaf.
    flags_b = tree.sensor_flags[1]
    freed_b = (flags_b & vr.FLAG_VIEW > 0) & (
        flags_b & (vr.FLAG_OCCLUDED | vr.FLAG_ROBOT | vr.FLAG_INVALID) == 0
    )
    assert not np.any(freed_b)


def test_shifted_mount_is_inconsistent_with_the_floor():
    rng = np.random.default_rng(5)
    run = Run(_fuser())
    run.step(0.0, *_frame(rng, 0))
    run.step(PERIOD, *_frame(rng, 1))
    # cam_b slid 3 cm down its mount: its image is taken from there, the
    # fuser still believes the calibrated pose.
    from tests.reference.analytic_rays import cast, pinhole_directions
    from tests.test_obstacle_octree import SCENE

    X_moved = RigidTransform(X_WB_cam.translation() + [0, 0, -0.03])
    X_moved.set_rotation(X_WB_cam.rotation())
    b = cast(
        SCENE, X_moved, pinhole_directions(40, 30, 57, 43), 0.3, 3.0,
        2 * PERIOD, "cam_b", (30, 40),
    )  # fmt: skip
    b = dataclasses.replace(b, sequence=2, period=PERIOD)
    a2, _ = _frame(rng, 2)
    assert math.isclose(b.time, a2.time)
    assert _codes(run.step(2 * PERIOD, a2, b))[1] == SENSOR_INCONSISTENT
