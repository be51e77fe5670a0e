"""The beam-wise self-filter on a laser scan, against analytic 2D ray
casting of the scene (robot base box, an obstacle column)."""

import math

import numpy as np
import pytest
from pydrake.common.schema import Transform
from pydrake.geometry import Cylinder
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from closerange.systems.common.config import ConfigError
from closerange.systems.perception.classified_rays import (
    INVALID,
    OBSTACLE,
    ROBOT,
)
from closerange.systems.perception.laser_scanner import (
    AddLaserScanner,
    LaserScannerConfig,
)
from closerange.systems.perception.self_filter import (
    FILTER_BAD_POSITIONS,
    AddScanSelfFilter,
    ScanSelfFilter,
    SelfFilterConfig,
)
from tests.fixtures.side_by_side import run_side_by_side
from tests.test_self_filter import INERTIA, add_bot

P_WS = np.array([-1.2, -0.4, 0.15])  # scanner, below the base top
COLUMN_R = 0.12


def build(column_xy, padding, laser_on_robot=False):
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    plant.mutable_gravity_field().set_gravity_vector([0, 0, 0])
    bot = add_bot(plant)
    column = plant.AddRigidBody(
        "column", plant.AddModelInstance("env"), INERTIA
    )
    plant.WeldFrames(
        plant.world_frame(),
        column.body_frame(),
        RigidTransform([column_xy[0], column_xy[1], 0.5]),
    )
    plant.RegisterVisualGeometry(
        column,
        RigidTransform(),
        Cylinder(COLUMN_R, 1.0),
        "column",
        [0.5, 0.5, 0.5, 1],
    )
    plant.Finalize()
    cfg = LaserScannerConfig(
        X_PS=Transform(RigidTransform(P_WS)),
        max_range=6.0,
        noise_enabled=False,
    )
    scanner = AddLaserScanner(builder, plant, scene_graph, cfg)
    filt = AddScanSelfFilter(
        builder,
        plant,
        scene_graph,
        scanner,
        SelfFilterConfig(robot_model_instances=["bot"], padding=padding),
    )
    builder.ExportInput(filt.GetInputPort("robot_positions"), "q_measured")
    diagram = builder.Build()
    return diagram, plant, bot, scanner, filt, cfg


def run(scene, q, q_measured=None):
    diagram, plant, bot, scanner, filt, cfg = scene
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    plant.SetPositions(plant.GetMyMutableContextFromRoot(context), bot, q)
    diagram.GetInputPort("q_measured").FixValue(
        context, q if q_measured is None else q_measured
    )
    simulator.Initialize()
    fc = filt.GetMyContextFromRoot(context)
    return {
        name: filt.GetOutputPort(name).Eval(fc)
        for name in ("classes", "counts", "classified_rays", "virtual_ranges")
    }, scanner.GetOutputPort("ranges").Eval(
        scanner.GetMyContextFromRoot(context)
    )


def analytic_truth(cfg, q, column_xy):
    """First hit per beam: 1 robot (the base's 0.8 x 0.5 box, the only
    robot part at the scan height), 2 column, 0 nothing within range."""
    theta = cfg.beam_angles()
    d = np.stack([np.cos(theta), np.sin(theta)], axis=1)
    o = P_WS[:2]
    # Box centred at (x, y) of the base, yawed by q[2], half sizes.
    c, s = math.cos(q[2]), math.sin(q[2])
    R = np.array([[c, -s], [s, c]])
    lo, hi = -np.array([0.4, 0.25]), np.array([0.4, 0.25])
    o_B = R.T @ (o - q[:2])
    d_B = d @ R
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (lo - o_B) / d_B
        t2 = (hi - o_B) / d_B
    t_near = np.nanmax(np.minimum(t1, t2), axis=1)
    t_far = np.nanmin(np.maximum(t1, t2), axis=1)
    t_box = np.where((t_near <= t_far) & (t_near > 0), t_near, np.inf)
    cc = np.asarray(column_xy) - o
    along = d @ cc
    disc = COLUMN_R**2 - (cc @ cc - along**2)
    t_col = np.where(
        (disc > 0) & (along > 0), along - np.sqrt(np.maximum(disc, 0)), np.inf
    )
    t = np.minimum(t_box, t_col)
    truth = np.where(t_box <= t_col, ROBOT, OBSTACLE)
    truth[~(t <= cfg.max_range)] = INVALID
    return truth, t


@pytest.mark.parametrize("padding", [0.0, 0.03])
def test_beam_classes_match_analytic_scene(padding):
    column = (-0.2, -1.2)
    scene = build(column, padding)
    q = np.array([0.1, -0.1, 0.4, 0.3, 0.5])
    out, ranges = run(scene, q)
    truth, t = analytic_truth(scene[5], q, column)
    classes = out["classes"].astype(np.uint8)
    assert np.count_nonzero(truth == ROBOT) > 30
    assert np.count_nonzero(truth == OBSTACLE) > 5
    # Beams within one beam of an object's silhouette may differ (the
    # tangent beam); everywhere else the class is exact.
    edge = np.zeros_like(truth, bool)
    change = np.nonzero(np.diff(truth.astype(int)) != 0)[0]
    edge[change] = edge[np.minimum(change + 1, len(edge) - 1)] = True
    np.testing.assert_array_equal(classes[~edge], truth[~edge])
    rays = out["classified_rays"]
    np.testing.assert_array_equal(rays.classes, classes)
    ok = classes != INVALID
    np.testing.assert_allclose(rays.ranges[ok], ranges[ok])
    assert out["counts"][ROBOT] == np.count_nonzero(classes == ROBOT)


def test_column_touching_the_base_is_swallowed_only_within_the_padding():
    # Column surface 1 cm from the base's -y face: with 3 cm padding its
    # beams close to the base are swallowed, farther ones stay obstacle.
    q = np.zeros(5)
    column = (-0.2, -0.25 - 0.01 - COLUMN_R)
    out, ranges = run(build(column, 0.03), q)
    truth, t = analytic_truth(build(column, 0.0)[5], q, column)
    classes = out["classes"].astype(np.uint8)
    swallowed = (truth == OBSTACLE) & (classes == ROBOT)
    kept = (truth == OBSTACLE) & (classes == OBSTACLE)
    assert kept.sum() > 0
    # Swallowed hit points are within the padded shell of the base box:
    # within padding + tolerance of it (here ≤ 3 + 3 cm).
    theta = build(column, 0.0)[5].beam_angles()
    p = P_WS[:2] + t[swallowed, None] * np.stack(
        [np.cos(theta[swallowed]), np.sin(theta[swallowed])], axis=1
    )
    dist_to_box = np.maximum(np.abs(p) - [0.4, 0.25], 0)
    assert np.all(np.linalg.norm(dist_to_box, axis=1) <= 0.06)


def test_lagging_base_yaw_leaves_robot_beams_as_obstacle_without_padding():
    q = np.array([0.0, 0.0, 0.3, 0.0, 0.0])
    lagged = q - np.array([0.05, 0.0, 0.06, 0, 0])
    column = (-0.2, -1.5)
    lost = {}
    for padding in (0.0, 0.06):
        out, _ = run(build(column, padding), q, q_measured=lagged)
        truth, _ = analytic_truth(build(column, 0.0)[5], q, column)
        lost[padding] = np.count_nonzero(
            (truth == ROBOT) & (out["classes"] == OBSTACLE)
        )
    assert lost[0.0] >= 5
    assert lost[0.06] < 0.3 * lost[0.0]


def test_classified_rays_carry_the_scan_time_so_held_frames_age():
    # A scan is held between scanner updates (12.5 Hz: every 0.08 s). The
    # fuser judges staleness by ClassifiedRays.time, so it must be the time
    # the scan was taken, not the time the output is read.
    scene = build((0.8, 0.9), padding=0.02)
    diagram, plant, bot, scanner, filt, cfg = scene
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    diagram.GetInputPort("q_measured").FixValue(
        context, plant.GetPositions(plant.GetMyContextFromRoot(context), bot)
    )
    period = 1.0 / cfg.rate_hz
    simulator.AdvanceTo(2.5 * period)
    rays = filt.GetOutputPort("classified_rays").Eval(
        filt.GetMyContextFromRoot(context)
    )
    assert rays.time == pytest.approx(2 * period)
    assert context.get_time() - rays.time == pytest.approx(0.5 * period)


def test_bad_config_is_refused_and_non_finite_positions_are_a_fault():
    scene = build((0.8, 0.9), padding=0.02)
    diagram, plant, bot, scanner, filt, cfg = scene
    with pytest.raises(ConfigError, match="tolerance = -0.01"):
        ScanSelfFilter(
            plant,
            None,
            cfg,
            SelfFilterConfig(robot_model_instances=["bot"], tolerance=-0.01),
        )
    # NaN measured positions after a good scan: a flagged fault, every beam
    # INVALID (frees nothing), never an abort; good positions recover.
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    port = diagram.GetInputPort("q_measured")
    q = np.array([0.1, -0.1, 0.4, 0.3, 0.5])
    plant.SetPositions(plant.GetMyMutableContextFromRoot(context), bot, q)
    port.FixValue(context, q)
    simulator.AdvanceTo(0.1)
    fc = filt.GetMyContextFromRoot(context)
    good = filt.GetOutputPort("counts").Eval(fc).copy()
    assert good[ROBOT] > 10 and filt.GetOutputPort("fault").Eval(fc)[0] == 0
    port.FixValue(context, np.where(np.arange(5) == 2, np.nan, q))
    simulator.AdvanceTo(0.2)
    assert filt.GetOutputPort("fault").Eval(fc)[0] == FILTER_BAD_POSITIONS
    assert np.all(filt.GetOutputPort("classes").Eval(fc) == INVALID)
    assert np.all(np.isnan(filt.GetOutputPort("virtual_ranges").Eval(fc)))
    rays = filt.GetOutputPort("classified_rays").Eval(fc)
    assert np.all(rays.classes == INVALID) and np.all(np.isnan(rays.ranges))
    port.FixValue(context, q)
    simulator.AdvanceTo(0.3)
    np.testing.assert_array_equal(filt.GetOutputPort("counts").Eval(fc), good)


def test_two_simulators_side_by_side_equal_each_alone():
    scene = build((0.8, 0.9), padding=0.02)
    diagram, plant, bot, scanner, filt, cfg = scene

    def setup(q):
        def set_context(context):
            plant.SetPositions(
                plant.GetMyMutableContextFromRoot(context), bot, q
            )
            diagram.GetInputPort("q_measured").FixValue(context, q)

        return set_context

    def read(context):
        fc = filt.GetMyContextFromRoot(context)
        rays = filt.GetOutputPort("classified_rays").Eval(fc)
        return rays.classes.copy(), rays.ranges.copy(), rays.time

    alone = run_side_by_side(
        diagram,
        [
            setup(np.array([0.1, -0.1, 0.4, 0.3, 0.5])),
            setup(np.array([-0.2, 0.2, -0.5, 0.0, 0.0])),
        ],
        [0.05, 0.1, 0.2, 0.3],
        read,
    )
    assert not np.array_equal(alone[0][-1][0], alone[1][-1][0])


def _count_scan_renders(monkeypatch):
    """The list every PlanarScanRenderer.render_ranges call appends its
    renderer to (the render still runs)."""
    from closerange.systems.perception import laser_scanner

    renders = []
    render = laser_scanner.PlanarScanRenderer.render_ranges

    def counted(self, *args):
        renders.append(self)
        return render(self, *args)

    monkeypatch.setattr(
        laser_scanner.PlanarScanRenderer, "render_ranges", counted
    )
    return renders


def test_robot_only_scan_is_rendered_once_per_robot_state(monkeypatch):
    """Between scans the fuser reads the filter at its own rate and every
    state change invalidates the filter's caches: the robot-only scan is
    re-rendered only when the held positions (or the pose) change, and the
    kept render gives the classes a fresh context computes."""
    renders = _count_scan_renders(monkeypatch)
    scene = build((0.8, 0.9), padding=0.02)
    diagram, plant, bot, scanner, filt, cfg = scene
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    q0 = plant.GetPositions(plant.GetMyContextFromRoot(context), bot)
    diagram.GetInputPort("q_measured").FixValue(context, q0)
    fc = filt.GetMyContextFromRoot(context)
    port = filt.GetOutputPort("classified_rays")
    mine = filt.GetSubsystemByName(
        f"self_filter_classifier_{cfg.name}"
    )._renderer

    def filter_renders():
        return sum(r is mine for r in renders)  # not the scanner's own

    def read_at(t):
        simulator.AdvanceTo(t)
        return port.Eval(fc)

    first = read_at(0.01)
    n_first = filter_renders()
    assert n_first == 2  # padded and unpadded scenes
    for t in (0.02, 0.03, 0.05):  # no new scan, the state changes
        later = read_at(t)
        np.testing.assert_array_equal(later.classes, first.classes)
    assert filter_renders() == n_first
    q1 = q0.copy()
    q1[-1] += 0.4  # the measured arm moves: a new render
    diagram.GetInputPort("q_measured").FixValue(context, q1)
    moved = port.Eval(fc)
    assert filter_renders() == 2 * n_first
    fresh, _ = run(scene, q0, q1)
    np.testing.assert_array_equal(moved.classes, fresh["classes"])


@pytest.mark.parametrize(
    "base_x,column",
    [
        (0.1, (0.9, -0.6)),  # the column half behind the base
        (0.1, (-0.2, -1.2)),  # base and column apart
        (20.0, (-0.2, -1.2)),  # the robot out of range
    ],
)
def test_true_robot_scan_is_rendered_only_for_beams_behind_the_shell(
    monkeypatch, base_x, column
):
    """The unpadded robot's scan decides only beams seen behind the padded
    shell (z_m > z_p + 2 p + τ(z_p)): it is rendered when such a beam
    exists, skipped otherwise, and the classes equal those of the filter
    that always renders it."""
    from closerange.systems.perception import self_filter

    renders = _count_scan_renders(monkeypatch)
    q = np.array([base_x, -0.1, 0.4, 0.3, 0.5])
    padding = 0.03
    scene = build(column, padding)
    mine = (
        scene[4]
        .GetSubsystemByName(f"self_filter_classifier_{scene[5].name}")
        ._renderer
    )
    out, r_m = run(scene, q)
    n_lazy = sum(r is mine for r in renders)
    config = SelfFilterConfig()
    r_p = out["virtual_ranges"]
    tau = config.tolerance + config.tolerance_quadratic * r_p**2
    behind = (
        np.isfinite(r_m) & np.isfinite(r_p) & (r_m > r_p + 2 * padding + tau)
    )
    assert n_lazy == (2 if behind.any() else 1)
    monkeypatch.setattr(self_filter, "_any_behind", lambda *a: True)
    always, _ = run(build(column, padding), q)
    np.testing.assert_array_equal(out["classes"], always["classes"])
    assert np.count_nonzero(out["classes"] == OBSTACLE) > 5
    if column == (0.9, -0.6):
        assert behind.sum() >= 3  # the case the unpadded scan decides
    if base_x > 10:
        assert np.count_nonzero(out["classes"] == ROBOT) == 0
