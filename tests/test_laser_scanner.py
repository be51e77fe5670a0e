"""The planar laser scanner against analytic scenes (a wall at a known
distance and angle, and a cylinder), its config checks and contexts, and
the scan-to-rays adapter."""

import math

import numpy as np
import pytest
from pydrake.common.schema import Transform
from pydrake.geometry import Box, Cylinder
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from closerange.systems.common.config import ConfigError, load_config
from closerange.systems.perception.classified_rays import INVALID, OBSTACLE
from closerange.systems.perception.laser_scanner import (
    AddLaserScanner,
    LaserScannerConfig,
    ScanToClassifiedRays,
)
from tests.fixtures.side_by_side import run_side_by_side

P_WS = np.array([0.3, -0.2, 0.25])  # scanner origin, 25 cm above "floor"


def scene(add_geometry, config):
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    add_geometry(plant)
    plant.Finalize()
    scanner = AddLaserScanner(builder, plant, scene_graph, config)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.Initialize()
    context = scanner.GetMyContextFromRoot(simulator.get_context())
    return scanner, context


def weld_visual(plant, name, shape, X_WB):
    body = plant.AddRigidBody(name)
    plant.WeldFrames(plant.world_frame(), body.body_frame(), X_WB)
    plant.RegisterVisualGeometry(
        body, RigidTransform(), shape, name, [0.5, 0.5, 0.5, 1]
    )


def quiet(**kw):
    cfg = LaserScannerConfig(X_PS=Transform(RigidTransform(P_WS)), **kw)
    cfg.noise_enabled = False
    return cfg


@pytest.mark.parametrize(
    "distance, beta_deg", [(2.0, 0.0), (3.5, 35.0), (1.2, -60.0)]
)
def test_wall_ranges_are_exact(distance, beta_deg):
    # Wall plane {p : n·(p − p_S) = distance}, n = (cos β, sin β, 0); a beam
    # at θ hits it at r = distance / cos(θ − β).
    beta = math.radians(beta_deg)
    n = np.array([math.cos(beta), math.sin(beta), 0])
    thickness = 0.2
    X_WWall = RigidTransform(
        RotationMatrix.MakeZRotation(beta),
        P_WS + (distance + thickness / 2) * n,
    )
    cfg = quiet()
    scanner, context = scene(
        lambda plant: weld_visual(
            plant, "wall", Box(thickness, 40.0, 2.0), X_WWall
        ),
        cfg,
    )
    ranges = scanner.GetOutputPort("ranges").Eval(context)
    theta = cfg.beam_angles()
    cos = np.cos(theta - beta)
    expected = np.where(cos > 1e-9, distance / np.maximum(cos, 1e-9), np.inf)
    # Hits within the wall's 40 m length and the 30 m range.
    lateral = np.abs(expected * np.sin(theta - beta))
    hit = (expected <= cfg.max_range) & (lateral < 19.0)
    assert hit.sum() > 100
    # Noise off: float32 depth buffer + exact inverse-depth interpolation on
    # a plane; the issue asks ≤ 1 mm.
    np.testing.assert_allclose(ranges[hit], expected[hit], atol=1e-3)
    # Beams pointing away from the wall see nothing: invalid (NaN).
    assert np.all(np.isnan(ranges[cos < -0.05]))


def test_cylinder_ranges_match_ray_circle_intersection():
    radius, centre = 0.3, np.array([1.5, 0.7])
    cfg = quiet()
    X_WC = RigidTransform([centre[0], centre[1], 0.5])
    scanner, context = scene(
        lambda plant: weld_visual(
            plant, "column", Cylinder(radius, 1.0), X_WC
        ),
        cfg,
    )
    ranges = scanner.GetOutputPort("ranges").Eval(context)
    theta = cfg.beam_angles()
    d = np.stack([np.cos(theta), np.sin(theta)], axis=1)
    c = centre - P_WS[:2]
    along = d @ c
    perp2 = c @ c - along**2
    disc = radius**2 - perp2
    hit = (disc > 0) & (along > 0)
    expected = np.where(hit, along - np.sqrt(np.maximum(disc, 0)), np.nan)
    # The error is VTK's tessellation of the cylinder into 50 facets: the
    # renderer sees chords, at most the sagitta R (1 − cos(π/50)) = 0.59 mm
    # inside the circle along the normal, 1/cos(incidence) of that along the
    # beam (measured: it meets this bound). Beams with perpendicular offset
    # < 0.7 R (incidence < 45°): ≤ 0.84 mm, within the 1 mm.
    err = ranges - expected
    cos_incidence = np.sqrt(np.maximum(disc, 0)) / radius
    sagitta = radius * (1 - math.cos(math.pi / 50))
    inner = hit & (perp2 < (0.95 * radius) ** 2)
    assert np.all(err[inner] > -1e-4)  # never in front of the true circle
    assert np.all(err[inner] * cos_incidence[inner] < sagitta + 1e-4)
    central = hit & (perp2 < (0.7 * radius) ** 2)
    assert central.sum() > 10
    np.testing.assert_allclose(ranges[central], expected[central], atol=1e-3)
    # Beams far from the cylinder see nothing; at most the two tangent beams
    # disagree on hit / miss.
    disagree = np.isfinite(ranges) != hit
    assert disagree.sum() <= 2


def test_noise_statistics_and_reproducibility():
    cfg = LaserScannerConfig(
        X_PS=Transform(RigidTransform(P_WS)),
        noise_sigma=0.02,
        fov_deg=180.0,
        resolution_deg=0.25,
    )
    X_WWall = RigidTransform(P_WS + [2.6, 0, 0])
    scanner, context = scene(
        lambda plant: weld_visual(
            plant, "wall", Box(0.2, 200.0, 2.0), X_WWall
        ),
        cfg,
    )
    ranges = scanner.GetOutputPort("ranges").Eval(context)
    theta = cfg.beam_angles()
    expected = 2.5 / np.cos(theta)
    ok = expected < 25.0
    err = ranges[ok] - expected[ok]
    # 600-ish samples: std within 15 % (chi distribution), all within 4σ.
    assert abs(err.std() / 0.02 - 1) < 0.15
    assert np.all(np.abs(err) < 4 * 0.02)
    again = scanner.measure(
        scanner.GetInputPort("query_object").Eval(context), 0.0
    )
    np.testing.assert_array_equal(again, ranges)
    later = scanner.measure(
        scanner.GetInputPort("query_object").Eval(context), 1.0
    )
    assert not np.array_equal(later[ok], ranges[ok])


def test_point_cloud_and_pose():
    cfg = quiet(fov_deg=90.0)
    X_WWall = RigidTransform(P_WS + [2.1, 0, 0])
    scanner, context = scene(
        lambda plant: weld_visual(plant, "wall", Box(0.2, 20.0, 2.0), X_WWall),
        cfg,
    )
    ranges = scanner.GetOutputPort("ranges").Eval(context)
    cloud = scanner.GetOutputPort("point_cloud_S").Eval(context).xyzs().T
    np.testing.assert_allclose(cloud[:, 0], 2.0, atol=1e-3)  # on the wall
    # PointCloud stores float32: 1e-6 relative.
    np.testing.assert_allclose(
        np.linalg.norm(cloud, axis=1), ranges, rtol=1e-6
    )
    X_WS = scanner.GetOutputPort("X_WS").Eval(context)
    np.testing.assert_allclose(X_WS.translation(), P_WS)


def test_config_errors():
    with pytest.raises(ConfigError, match="fov_deg"):
        load_config(LaserScannerConfig, data="{fov_deg: 400}")
    with pytest.raises(ConfigError, match="max_range"):
        load_config(LaserScannerConfig, data="{min_range: 5, max_range: 1}")
    assert LaserScannerConfig().num_beams() == 541


def test_bad_config_is_refused_by_the_constructor():
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    plant.Finalize()
    for field, value in (("rate_hz", -12.5), ("oversampling", 0)):
        config = LaserScannerConfig(**{field: value})
        with pytest.raises(ConfigError, match=f"{field} = {value!r}"):
            AddLaserScanner(builder, plant, scene_graph, config)
    with pytest.raises(ConfigError, match="noise_sigma = -1.0"):
        ScanToClassifiedRays(LaserScannerConfig(noise_sigma=-1.0))


def test_scan_to_classified_rays():
    cfg = LaserScannerConfig(
        fov_deg=270.0, resolution_deg=90.0, min_range=0.05, max_range=10.0
    )
    system = ScanToClassifiedRays(cfg)
    context = system.CreateDefaultContext()
    context.SetTime(0.17)
    system.GetInputPort("ranges").FixValue(context, [1.0, np.nan, 0.01, 20.0])
    rays = system.GetOutputPort("classified_rays").Eval(context)
    assert list(rays.classes) == [OBSTACLE, INVALID, INVALID, INVALID]
    assert rays.ranges[0] == 1.0 and np.all(np.isnan(rays.ranges[1:]))
    np.testing.assert_allclose(rays.directions_S, cfg.beam_directions_S())
    assert rays.time == pytest.approx(0.16)  # the scan held since 2/12.5
    system.GetInputPort("scan_time").FixValue(context, [0.08])
    rays = system.GetOutputPort("classified_rays").Eval(context)
    assert rays.time == pytest.approx(0.08)  # the scanner's own stamp


def test_two_simulators_side_by_side_equal_each_alone():
    """Two contexts of one scanner diagram (a wall slid to different
    positions) advanced in turn: the held scans and their times equal each
    context's alone, and a context cloned mid-run continues the same."""
    from pydrake.multibody.tree import (
        PrismaticJoint,
        SpatialInertia,
        UnitInertia,
    )

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    wall = plant.AddRigidBody(
        "wall", SpatialInertia(1.0, np.zeros(3), UnitInertia.SolidSphere(1))
    )
    plant.AddJoint(
        PrismaticJoint("x", plant.world_frame(), wall.body_frame(), [1, 0, 0])
    )
    plant.RegisterVisualGeometry(
        wall, RigidTransform(), Box(0.2, 20.0, 2.0), "wall", [0.5] * 4
    )
    plant.Finalize()
    cfg = LaserScannerConfig(X_PS=Transform(RigidTransform(P_WS)))
    scanner = AddLaserScanner(builder, plant, scene_graph, cfg)
    diagram = builder.Build()

    def setup(x):
        return lambda context: plant.SetPositions(
            plant.GetMyMutableContextFromRoot(context), [x]
        )

    def read(context):
        c = scanner.GetMyContextFromRoot(context)
        return (
            scanner.GetOutputPort("ranges").Eval(c).copy(),
            scanner.GetOutputPort("scan_time").Eval(c).copy(),
        )

    alone = run_side_by_side(
        diagram, [setup(2.0), setup(3.1)], [0.05, 0.1, 0.2, 0.3], read
    )
    assert not np.array_equal(alone[0][-1][0], alone[1][-1][0])
    # New scans, new noise.
    assert not np.array_equal(alone[0][0][0], alone[0][-1][0])
