"""IR proximity sensors: beam model on analytic cases, ray casting against
Drake's own signed distances, the Sharp curve and the ADC."""

import math

import numpy as np
import pytest
from pydrake.geometry import Box, Capsule, Cylinder, Ellipsoid, Sphere
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import (
    AddMultibodyPlantSceneGraph,
    CoulombFriction,
)
from pydrake.multibody.tree import SpatialInertia, UnitInertia
from pydrake.systems.framework import DiagramBuilder

from closerange.systems.common.config import ConfigError, load_config
from closerange.systems.proximity.ir_proximity import (
    SENSOR_TYPES,
    IrProximityConfig,
    IrProximitySensors,
    IrSensorSpec,
    beam_ray_directions_S,
    sensor_distance_from_voltage,
    sensor_voltage,
)

HALF_ANGLE_DEG = 5.0


def _build(
    obstacles, sensors=None, config_overrides=None, own_box=False, noise=0.0
):
    """A 'robot' body R at the origin (free, default pose = identity) with
    one sensor at its origin looking along +x, and welded obstacles given as
    (name, shape, X_WG)."""
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    robot = plant.AddRigidBody(
        "robot", SpatialInertia(1.0, np.zeros(3), UnitInertia.SolidSphere(0.1))
    )
    friction = CoulombFriction(0.5, 0.5)
    if own_box:
        plant.RegisterCollisionGeometry(
            robot, RigidTransform(), Box(0.3, 0.3, 0.3), "own", friction
        )
    for name, shape, X_WG in obstacles:
        plant.RegisterCollisionGeometry(
            plant.world_body(), X_WG, shape, name, friction
        )
    plant.Finalize()
    if sensors is None:
        sensors = [
            IrSensorSpec(
                name="s",
                body="robot",
                p_BS=[0, 0, 0],
                axis_B=[1, 0, 0],
                type="GP2Y0A21YK",
            )
        ]
    config = IrProximityConfig(
        sensors=sensors,
        cone_half_angle_deg=HALF_ANGLE_DEG,
        adc_noise_std_counts=noise,
        **(config_overrides or {}),
    )
    system = builder.AddSystem(IrProximitySensors(plant, scene_graph, config))
    builder.Connect(
        scene_graph.get_query_output_port(),
        system.GetInputPort("geometry_query"),
    )
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    return diagram, context, plant, scene_graph, system


def _beams(diagram, context, scene_graph, system):
    query = scene_graph.get_query_output_port().Eval(
        scene_graph.GetMyContextFromRoot(context)
    )
    return system.compute_beams(query)


def _plane(normal_toward_sensor, h):
    """A thick box whose face is the plane {x : n.x = h} facing the sensor
    at the origin (n pointing away from the sensor)."""
    n = np.asarray(normal_toward_sensor, float)
    n /= np.linalg.norm(n)
    R = RotationMatrix.MakeFromOneVector(n, 2)  # box z along n
    thickness = 0.2
    return Box(4.0, 4.0, thickness), RigidTransform(R, n * (h + thickness / 2))


@pytest.mark.parametrize("alpha_deg", [0.0, 3.0, 5.0, 12.0, 25.0])
def test_plane_at_an_angle_matches_the_exact_cone_minimum(alpha_deg):
    # Plane with normal n at angle alpha from the axis (+x), tilted towards
    # +y: that azimuth carries rays of every ring, so the fan contains the
    # exact minimiser. Exact nearest point of a plane within a cone of
    # half-angle beta: h / cos(max(0, alpha - beta)).
    h = 0.4
    alpha = math.radians(alpha_deg)
    n = np.array([math.cos(alpha), math.sin(alpha), 0.0])
    box, X = _plane(n, h)
    diagram, context, plant, sg, system = _build([("plane", box, X)])
    d, v, p_WS = _beams(diagram, context, sg, system)
    beta = math.radians(HALF_ANGLE_DEG)
    expected = h / math.cos(max(0.0, alpha - beta))
    if alpha <= beta:
        # alpha in (0, beta): the foot of the perpendicular is inside the
        # cone but generally between rays; the nearest fan ray is within
        # beta/ray_rings (polar) of n: error factor <= 1/cos(beta/2).
        assert expected <= d[0] + 1e-12
        assert d[0] <= expected / math.cos(beta / 2) + 1e-12
    else:
        assert d[0] == pytest.approx(expected, rel=1e-9)
    # v is a unit vector, and p_WS + d v lies on the plane.
    assert np.linalg.norm(v[0]) == pytest.approx(1.0, abs=1e-12)
    assert np.dot(p_WS[0] + d[0] * v[0], n) == pytest.approx(h, abs=1e-9)


def test_plane_tilted_between_ray_azimuths_is_bounded_by_the_fan_spacing():
    # Tilt toward an azimuth half way between two outer rays: the fan
    # overestimates the exact cone minimum by at most the angular gap
    # (half the outer ring's azimuth spacing, projected on the cone).
    h, alpha = 0.4, math.radians(20.0)
    config = IrProximityConfig()
    outer = config.rays_per_ring * config.ray_rings
    phi = math.pi / outer  # half the azimuth spacing of the outer ring
    n_S = np.array(
        [
            math.sin(alpha) * math.cos(phi),
            math.sin(alpha) * math.sin(phi),
            math.cos(alpha),
        ]
    )
    n = np.array([n_S[2], n_S[0], n_S[1]])  # S (x, y, z) -> robot (y, z, x)
    box, X = _plane(n, h)
    diagram, context, plant, sg, system = _build([("plane", box, X)])
    d, v, _ = _beams(diagram, context, sg, system)
    beta = math.radians(HALF_ANGLE_DEG)
    exact = h / math.cos(alpha - beta)
    # Best outer ray: polar beta, azimuth off by phi from n's azimuth.
    cos_best = math.sin(alpha) * math.sin(beta) * math.cos(phi) + math.cos(
        alpha
    ) * math.cos(beta)
    assert exact < d[0]
    assert d[0] == pytest.approx(h / cos_best, rel=1e-9)
    assert d[0] / exact < 1.001  # < 0.1 % with the default fan


def test_sphere_on_axis_and_off_axis():
    D, R = 0.5, 0.1
    diagram, context, plant, sg, system = _build(
        [("ball", Sphere(R), RigidTransform([D, 0, 0]))]
    )
    d, v, _ = _beams(diagram, context, sg, system)
    assert d[0] == pytest.approx(D - R, abs=1e-12)
    np.testing.assert_allclose(v[0], [1, 0, 0], atol=1e-12)


@pytest.mark.parametrize("margin_deg, seen", [(1.0, False), (-1.0, True)])
def test_object_just_outside_and_just_inside_the_cone(margin_deg, seen):
    # A sphere of radius R at distance D touches the cone boundary when its
    # centre is at angle beta + asin(R/D) from the axis. Place it at +-1 deg
    # around that angle, in the +y azimuth (which carries outer rays).
    D, R = 0.5, 0.02
    angle = (
        math.radians(HALF_ANGLE_DEG)
        + math.asin(R / D)
        + math.radians(margin_deg)
    )
    center = D * np.array([math.cos(angle), math.sin(angle), 0.0])
    diagram, context, plant, sg, system = _build(
        [("ball", Sphere(R), RigidTransform(center))]
    )
    d, _, _ = _beams(diagram, context, sg, system)
    assert np.isfinite(d[0]) == seen
    if seen:
        assert D - R < d[0] < D


def test_out_of_range_is_not_seen_and_own_body_is_ignored():
    max_range = SENSOR_TYPES["GP2Y0A21YK"]["max_range"]
    diagram, context, plant, sg, system = _build(
        [("far", Sphere(0.1), RigidTransform([max_range + 0.1 + 1e-3, 0, 0]))],
        own_box=True,
    )
    d, v, _ = _beams(diagram, context, sg, system)
    assert not np.isfinite(d[0])  # own box encloses the sensor: ignored
    # Reported through the port: max range, detected = 0, axis as direction.
    values = (
        system.EvalUniquePeriodicDiscreteUpdate(
            system.GetMyContextFromRoot(context)
        )
        .get_vector(0)
        .value()
    )
    n = 1
    # Reported distance: the ADC reading of V(max_range), quantised: within
    # half a count (2.44 mV / 0.47 V/m = 5.2 mm) of max range.
    assert max_range - 0.0053 <= values[0] <= max_range
    assert values[4 * n] == max_range and values[5 * n] == 0.0
    np.testing.assert_allclose(values[n : 4 * n], [1, 0, 0])


def test_sensor_inside_an_obstacle_reads_zero():
    diagram, context, plant, sg, system = _build(
        [("around", Box(0.2, 0.2, 0.2), RigidTransform([0.05, 0, 0]))]
    )
    d, _, _ = _beams(diagram, context, sg, system)
    assert d[0] == 0.0


@pytest.mark.parametrize("seed", range(4))
def test_ray_casting_matches_drake_signed_distance_marching(seed):
    # Independent reference: march along each fan ray and find the first
    # point where Drake's SignedDistanceToPoint to any obstacle is <= 0,
    # then bisect. Random primitives at random poses around the sensor.
    rng = np.random.default_rng(seed)
    shapes = [
        Box(0.1, 0.2, 0.15),
        Sphere(0.06),
        Cylinder(0.05, 0.2),
        Capsule(0.04, 0.15),
        Ellipsoid(0.05, 0.08, 0.11),
    ]
    obstacles = []
    for i, shape in enumerate(shapes):
        direction = np.array([1.0, *rng.uniform(-0.06, 0.06, 2)])
        center = rng.uniform(0.15, 0.7) * direction / np.linalg.norm(direction)
        R = RotationMatrix(RollPitchYawFromRng(rng))
        obstacles.append((f"g{i}", shape, RigidTransform(R, center)))
    # One obstacle at a time, so each shape is tested where it is nearest.
    for obstacle in obstacles:
        diagram, context, plant, sg, system = _build([obstacle])
        d, v, p_WS = _beams(diagram, context, sg, system)
        query = sg.get_query_output_port().Eval(
            sg.GetMyContextFromRoot(context)
        )
        name, shape, X_WG = obstacle
        if isinstance(shape, Ellipsoid):
            # Drake's point distance to an ellipsoid is approximate near the
            # surface (~1e-5 along grazing rays); use the implicit function.
            abc = np.array([shape.a(), shape.b(), shape.c()])
            X_GW = X_WG.inverse()

            def phi_of(p_W):
                p_G = X_GW.multiply(p_W) / abc
                return p_G @ p_G - 1.0
        else:

            def phi_of(p_W):
                return min(
                    r.distance for r in query.ComputeSignedDistanceToPoint(p_W)
                )

        rays = beam_ray_directions_S(math.radians(HALF_ANGLE_DEG), 2, 8)
        rays_W = rays[:, [2, 0, 1]]  # S (x, y, z) -> robot (y, z, x)
        best = np.inf
        for u in rays_W:
            ts = np.linspace(0.0, 0.8, 801)
            phi = np.array([phi_of(t * u) for t in ts])
            inside = np.nonzero(phi <= 0)[0]
            if inside.size == 0:
                continue
            j = inside[0]
            if j == 0:
                best = 0.0
                continue
            lo, hi = ts[j - 1], ts[j]
            for _ in range(40):
                mid = 0.5 * (lo + hi)
                if phi_of(mid * u) <= 0:
                    hi = mid
                else:
                    lo = mid
            best = min(best, hi)
        if np.isfinite(best):
            # Bisection to 1e-3/2^40; Drake's distance is exact for these
            # primitives up to ~1e-9. (The 1 mm march could skip a chord
            # shorter than 1 mm; none occurs with these seeds.)
            assert d[0] == pytest.approx(best, abs=1e-6), obstacle[0]
        else:
            assert not np.isfinite(d[0]), obstacle[0]


def RollPitchYawFromRng(rng):
    from pydrake.math import RollPitchYaw

    return RollPitchYaw(*rng.uniform(-np.pi, np.pi, 3))


def test_sharp_curves_match_datasheet_points_and_invert():
    # Datasheet typical points the curve was fitted to (exact by
    # construction, tolerance 1e-6 V for the rounded constant b).
    assert sensor_voltage("GP2Y0A21YK", 0.10) == pytest.approx(2.3, abs=1e-6)
    assert sensor_voltage("GP2Y0A21YK", 0.80) == pytest.approx(0.4, abs=1e-6)
    assert sensor_voltage("GP2D120XJ00F", 0.04) == pytest.approx(3.0, abs=1e-9)
    assert sensor_voltage("GP2D120XJ00F", 0.30) == pytest.approx(0.4, abs=1e-9)
    for t, p in SENSOR_TYPES.items():
        d = np.linspace(p["min_range"], p["max_range"], 50)
        v = sensor_voltage(t, d)
        assert np.all(np.diff(v) < 0)  # monotone: closer = higher voltage
        np.testing.assert_allclose(
            sensor_distance_from_voltage(t, v), d, rtol=1e-12
        )
        # Fail-safe: closer than the minimum range reads as the minimum.
        assert sensor_voltage(t, 0.0) == sensor_voltage(t, p["min_range"])


def test_ports_adc_quantisation_and_normalised_output():
    # Sphere at 0.45 m: the ADC reads round(V/5*1023); the distance from the
    # ADC is within one count's worth of distance of the true one.
    D, R = 0.55, 0.1
    diagram, context, plant, sg, system = _build(
        [("ball", Sphere(R), RigidTransform([D, 0, 0]))]
    )
    values = (
        system.EvalUniquePeriodicDiscreteUpdate(
            system.GetMyContextFromRoot(context)
        )
        .get_vector(0)
        .value()
    )
    distance, beam = values[0], values[4]
    volts, adc, normalized = values[6], values[7], values[8]
    true_d = D - R
    assert beam == pytest.approx(true_d, abs=1e-12)
    assert volts == pytest.approx(sensor_voltage("GP2Y0A21YK", true_d))
    assert adc == round(volts / 5.0 * 1023)
    p = SENSOR_TYPES["GP2Y0A21YK"]
    slope = p["a"] / (true_d + p["b"]) ** 2  # |dV/dd| [V/m]
    assert abs(distance - true_d) <= 0.5 * 5.0 / 1023 / slope * 1.05
    adc_min = round(sensor_voltage("GP2Y0A21YK", p["min_range"]) / 5 * 1023)
    assert normalized == pytest.approx(adc / adc_min)


def test_contact_gives_normalised_output_one():
    diagram, context, plant, sg, system = _build(
        [("touching", Sphere(0.1), RigidTransform([0.1, 0, 0]))]
    )
    values = (
        system.EvalUniquePeriodicDiscreteUpdate(
            system.GetMyContextFromRoot(context)
        )
        .get_vector(0)
        .value()
    )
    assert values[4] == pytest.approx(0.0, abs=1e-12)  # beam distance
    assert values[8] == 1.0  # normalised output saturates at contact
    assert values[0] == SENSOR_TYPES["GP2Y0A21YK"]["min_range"]


def test_noise_is_seeded_and_has_the_configured_spread():
    D, R = 0.5, 0.1
    outs = []
    for seed in (3, 3, 4):
        diagram, context, plant, sg, system = _build(
            [("ball", Sphere(R), RigidTransform([D, 0, 0]))],
            config_overrides=dict(random_seed=seed),
            noise=2.0,
        )
        sys_context = system.GetMyContextFromRoot(context)
        counts = []
        for i in range(400):
            context.SetTime(i / 300.0)
            counts.append(
                system.EvalUniquePeriodicDiscreteUpdate(sys_context)
                .get_vector(0)
                .value()[7]
            )
        outs.append(np.array(counts))
    np.testing.assert_array_equal(outs[0], outs[1])
    assert not np.array_equal(outs[0], outs[2])
    # std of round(x + N(0, 2)) ~ sqrt(4 + 1/12); 400 samples: +-15 %.
    assert 0.85 * 2.0 < np.std(outs[0]) < 1.15 * 2.04


def test_config_errors_name_the_field():
    with pytest.raises(ConfigError, match="cone_half_angle"):
        load_config(
            IrProximityConfig,
            data="""
sensors: [{body: b}]
cone_half_angle_deg: 90
""",
        )
    with pytest.raises(ConfigError, match="axis_B"):
        load_config(
            IrProximityConfig,
            data="""
sensors: [{body: b, axis_B: [1, 1, 0]}]
""",
        )
    with pytest.raises(ConfigError, match="bogus"):
        load_config(
            IrProximityConfig,
            data="""
sensors: [{body: b}]
bogus: 1
""",
        )
    with pytest.raises(ConfigError, match="not found"):
        _build([], sensors=[IrSensorSpec(body="nope")])


def test_other_links_of_the_robot_are_obstacles_ignored_instances_are_not():
    # Robot: body "robot" (sensor, own box) and body "link2" with a sphere
    # 0.3 m in front of the sensor; a second model instance "floor_like"
    # with a box 0.2 m in front, listed in ignore_model_instances.
    from pydrake.multibody.tree import WeldJoint

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    inertia = SpatialInertia(1.0, np.zeros(3), UnitInertia.SolidSphere(0.1))
    robot = plant.AddRigidBody("robot", inertia)
    link2 = plant.AddRigidBody("link2", inertia)
    plant.AddJoint(
        WeldJoint(
            "w",
            robot.body_frame(),
            link2.body_frame(),
            RigidTransform([0.4, 0, 0]),
        )
    )
    friction = CoulombFriction(0.5, 0.5)
    plant.RegisterCollisionGeometry(
        robot, RigidTransform(), Box(0.1, 0.1, 0.1), "own", friction
    )
    plant.RegisterCollisionGeometry(
        link2, RigidTransform(), Sphere(0.1), "link2", friction
    )
    other = plant.AddModelInstance("floor_like")
    thing = plant.AddRigidBody("thing", other, inertia)
    plant.WeldFrames(
        plant.world_frame(), thing.body_frame(), RigidTransform([0.25, 0, 0])
    )
    plant.RegisterCollisionGeometry(
        thing, RigidTransform(), Box(0.05, 0.3, 0.3), "thing", friction
    )
    plant.Finalize()
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    query = scene_graph.get_query_output_port().Eval(
        scene_graph.GetMyContextFromRoot(context)
    )
    sensor = IrSensorSpec(
        name="s",
        body="robot",
        p_BS=[0, 0, 0],
        axis_B=[1, 0, 0],
        type="GP2Y0A21YK",
    )
    results = {}
    for ignore in ([], ["floor_like"]):
        system = IrProximitySensors(
            plant,
            scene_graph,
            IrProximityConfig(sensors=[sensor], ignore_model_instances=ignore),
        )
        results[tuple(ignore)] = system.compute_beams(query)[0][0]
    # Robot body at the origin (free body, default pose): the thing's near
    # face is at 0.225 m, link2's sphere surface at 0.3 m.
    assert results[()] == pytest.approx(0.225, abs=1e-12)
    assert results[("floor_like",)] == pytest.approx(0.3, abs=1e-12)


def test_a_nan_pose_in_the_scene_graph_is_a_fault_not_an_exception():
    """Positions input unconnected (every frame from the query): a NaN pose
    of the sensor's body, which SceneGraph reports as a RuntimeError, gives
    the fault and an obstacle at the sensor; good poses clear it."""
    box, X = _plane([1.0, 0.0, 0.0], 0.4)
    diagram, context, plant, sg, system = _build([("plane", box, X)])
    system_context = system.GetMyMutableContextFromRoot(context)
    robot = plant.GetBodyByName("robot")
    plant_context = plant.GetMyMutableContextFromRoot(context)
    keys = ("distance", "beam_distance", "detected", "fault")

    def sample(X_WR):
        plant.SetFreeBodyPose(plant_context, robot, X_WR)
        system_context.SetDiscreteState(
            system.EvalUniquePeriodicDiscreteUpdate(system_context)
        )
        return {
            k: system.GetOutputPort(k).Eval(system_context).copy()
            for k in keys
        }

    good = sample(RigidTransform())
    assert good["fault"][0] == 0.0
    np.testing.assert_allclose(good["beam_distance"], [0.4], atol=1e-12)
    bad = sample(RigidTransform([np.nan, 0.0, 0.0]))
    assert bad["fault"][0] == 1.0
    min_range = SENSOR_TYPES["GP2Y0A21YK"]["min_range"]
    np.testing.assert_array_equal(bad["distance"], [min_range])
    np.testing.assert_array_equal(bad["detected"], [1.0])
    again = sample(RigidTransform())
    for key in keys:
        np.testing.assert_array_equal(again[key], good[key], key)


def test_positions_on_a_chain_the_kernel_does_not_model_use_the_query():
    """A sensor behind a universal joint: positions connected, but the
    frames come from the query (the generic fallback), with the same
    readings as with positions unconnected; a NaN q is still a fault."""
    from pydrake.multibody.tree import RevoluteJoint, UniversalJoint

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    inertia = SpatialInertia(1.0, np.zeros(3), UnitInertia.SolidSphere(0.1))
    l1 = plant.AddRigidBody("l1", inertia)
    l2 = plant.AddRigidBody("l2", inertia)
    plant.AddJoint(
        RevoluteJoint("j1", plant.world_frame(), l1.body_frame(), [0, 0, 1])
    )
    plant.AddJoint(UniversalJoint("wrist", l1.body_frame(), l2.body_frame()))
    box, X = _plane([1.0, 0.0, 0.0], 0.5)
    plant.RegisterCollisionGeometry(
        plant.world_body(), X, box, "plane", CoulombFriction(0.5, 0.5)
    )
    plant.Finalize()
    config = IrProximityConfig(
        sensors=[IrSensorSpec(name="s", body="l2", type="GP2Y0A21YK")],
        adc_noise_std_counts=0.0,
    )
    systems = []
    for connect in (True, False):
        system = builder.AddSystem(
            IrProximitySensors(plant, scene_graph, config)
        )
        builder.Connect(
            scene_graph.get_query_output_port(),
            system.GetInputPort("geometry_query"),
        )
        if connect:
            builder.ExportInput(system.GetInputPort("positions"), "q")
        systems.append(system)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    q = np.array([0.2, 0.1, -0.15])
    plant.SetPositions(plant_context, q)
    diagram.GetInputPort("q").FixValue(context, q)
    readings = []
    for system in systems:
        sub = system.GetMyMutableContextFromRoot(context)
        assert not system.uses_kinematics_kernel(sub)
        sub.SetDiscreteState(system.EvalUniquePeriodicDiscreteUpdate(sub))
        readings.append(
            [
                system.GetOutputPort(k).Eval(sub).copy()
                for k in ("beam_distance", "direction_W", "fault")
            ]
        )
    assert 0.5 < readings[0][0][0] < 0.6  # the tilted plane is seen
    for a, b in zip(*readings):
        np.testing.assert_array_equal(a, b)
    diagram.GetInputPort("q").FixValue(context, [np.nan, 0.0, 0.0])
    sub = systems[0].GetMyMutableContextFromRoot(context)
    sub.SetDiscreteState(systems[0].EvalUniquePeriodicDiscreteUpdate(sub))
    assert systems[0].GetOutputPort("fault").Eval(sub)[0] == 1.0
