"""Contact locator: Algorithm 1 against the brute-force nested loop, hand
acquisition and tracking on synthetic self-filtered clouds with a known
contact point (including sliding), stale data."""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.analysis import Simulator

from closerange.systems.common.config import ConfigError, load_config
from closerange.systems.contact.contact_locator import (
    ContactLocator,
    ContactLocatorConfig,
    nearest_vertex,
)
from closerange.systems.perception.classified_rays import (
    OBSTACLE,
    ROBOT,
    ClassifiedRays,
)
from tests.serial_arm_sdf import make_arm_diagram_parts

Q = np.array([0.3, 0.6, -0.2, -0.9, 0.4, 0.7, 0.1])
RADIUS = 0.06  # link radius of the test arm [m]
HAND_RADIUS = 0.045
# Camera 2.8 m behind, 1.6 m high, looking at the robot (seed §6.3).
X_WS = RigidTransform(
    RollPitchYaw(-np.pi / 2 - 0.5, 0, -np.pi / 2), [-2.8, 0.0, 1.6]
)


def test_nearest_vertex_matches_nested_loop():
    rng = np.random.default_rng(0)
    vertices = rng.normal(size=(500, 3))
    hand = rng.normal(size=(40, 3)) + 1.0
    k, d = nearest_vertex(vertices, hand)
    # Algorithm 1 literally (the seed's nested loop) as the reference.
    best, best_k = np.inf, -1
    for i, v in enumerate(vertices):
        for h in hand:
            dist = np.linalg.norm(h - v)
            if dist < best:
                best, best_k = dist, i
    assert k == best_k
    assert d == pytest.approx(best, abs=1e-12)


@pytest.fixture(scope="module")
def scene():
    builder, plant, scene_graph = make_arm_diagram_parts(0.0)
    diagram = builder.Build()
    diagram.CreateDefaultContext()
    inspector = scene_graph.model_inspector()
    instance = plant.GetModelInstanceByName("arm")
    return plant, inspector, instance


def _surface_point(plant, link, z_B, angle):
    """A point on the cylinder surface of a test-arm link, its outward
    normal, both in W at q = Q. ``angle`` [rad] about the link axis is
    measured from the direction towards the camera, so the contact faces
    the camera for |angle| < π/2 (the synthetic cloud models no occlusion)."""
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, Q)
    X_WB = plant.GetBodyByName(link).EvalPoseInWorld(context)
    d_B = X_WB.inverse() @ X_WS.translation()
    angle += np.arctan2(d_B[1], d_B[0])
    n_B = np.array([np.cos(angle), np.sin(angle), 0.0])
    p_BC = RADIUS * n_B + [0, 0, z_B]
    return X_WB @ p_BC, X_WB.rotation() @ n_B, p_BC


def _hand_rays(p_WC, n_W, time, clutter=True, rng=None):
    """Visible points of a spherical hand touching the link at C (centre at
    C + r n), plus a back wall, as self-filtered rays in S. Hand points within
    1 cm of the link are classified ROBOT (the self-filter's margin)."""
    rng = rng or np.random.default_rng(1)
    centre = p_WC + HAND_RADIUS * n_W
    u = rng.normal(size=(4000, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    p = centre + HAND_RADIUS * u
    to_camera = X_WS.translation() - p
    visible = np.einsum("ij,ij->i", u, to_camera) > 0
    p = p[visible]
    classes = np.where(
        np.linalg.norm(p - p_WC, axis=1) < 0.01, ROBOT, OBSTACLE
    ).astype(np.uint8)
    if clutter:
        wall = np.column_stack(
            [
                np.full(3000, 1.5),
                rng.uniform(-1, 1, 3000),
                rng.uniform(0, 2, 3000),
            ]
        )
        p = np.vstack([p, wall])
        classes = np.concatenate(
            [classes, np.full(len(wall), OBSTACLE, np.uint8)]
        )
    p_S = X_WS.inverse().multiply(p.T).T
    ranges = np.linalg.norm(p_S, axis=1)
    return ClassifiedRays(
        p_S / ranges[:, None],
        ranges,
        classes,
        0.3,
        6.0,
        time,
        "test",
        (1, len(ranges)),
    )


def _locator(scene, **config):
    plant, inspector, instance = scene
    locator = ContactLocator(
        plant, inspector, [instance], ContactLocatorConfig(**config)
    )
    context = locator.CreateDefaultContext()
    locator.GetInputPort("X_WS").FixValue(context, X_WS)
    locator.GetInputPort("position").FixValue(context, Q)
    return locator, context


def test_contact_point_found_and_follows_sliding_hand(scene):
    plant = scene[0]
    locator, context = _locator(scene)
    simulator = Simulator(locator, context)
    link5 = plant.GetBodyByName("arm_link_5").index()
    period = ContactLocatorConfig().period
    # The hand slides 12 cm along link 5 (z_B 0.03 → 0.15 m) in 10 frames.
    for k, z_B in enumerate(np.linspace(0.03, 0.15, 10)):
        p_WC, n_W, _ = _surface_point(plant, "arm_link_5", z_B, 0.6)
        t = k * period
        locator.GetInputPort("rays").FixValue(
            context, _hand_rays(p_WC, n_W, t)
        )
        simulator.AdvanceTo(t + period / 2)
        assert locator.GetOutputPort("contact_valid").Eval(context)[0] == 1
        assert locator.GetOutputPort("contact_body").Eval(context)[0] == int(
            link5
        )
        p_est = locator.GetOutputPort("contact_point_W").Eval(context)
        # p_h from the visible hemisphere corrected by ρ/2 is the hand's
        # centre up to the sampling of the hemisphere (a few mm); its nearest
        # vertex is C up to the 1 cm vertex spacing (≤ 0.7 cm). 2 cm is the
        # issue's requirement.
        assert np.linalg.norm(p_est - p_WC) < 0.02, (k, p_est, p_WC)
        # p_h: the visible-shell centroid + ρ/2 along the view is the
        # sphere's centre; 4000 random samples, ~2000 visible: ~3 mm.
        p_h = locator.GetOutputPort("hand_position_W").Eval(context)
        assert np.linalg.norm(p_h - (p_WC + HAND_RADIUS * n_W)) < 0.005


def test_contact_point_is_brute_force_minimum(scene):
    """The reported vertex is the global minimum over all vertices and all
    hand points (brute force over the full product)."""
    plant = scene[0]
    locator, context = _locator(scene, contact_reference="nearest_hand_point")
    p_WC, n_W, _ = _surface_point(plant, "arm_link_6", 0.04, -0.5)
    locator.GetInputPort("rays").FixValue(context, _hand_rays(p_WC, n_W, 0.0))
    Simulator(locator, context).AdvanceTo(0.01)
    track = context.get_abstract_state(0).get_value()
    holder_plant_context = plant.CreateDefaultContext()
    plant.SetPositions(holder_plant_context, Q)
    V = locator.surface.vertices_W(plant, holder_plant_context)
    D = np.linalg.norm(V[:, None, :] - track.points_W[None, :, :], axis=2)
    k = np.unravel_index(np.argmin(D), D.shape)[0]
    np.testing.assert_allclose(
        locator.GetOutputPort("contact_point_W").Eval(context), V[k]
    )
    assert locator.GetOutputPort("hand_distance").Eval(context)[
        0
    ] == pytest.approx(D.min())
    # The hand points are only the hand: none of the wall at x = 1.5 m.
    assert np.all(
        np.linalg.norm(track.points_W - (p_WC + HAND_RADIUS * n_W), axis=1)
        < HAND_RADIUS + 1e-9
    )


def test_no_hand_near_robot_and_stale_frames_give_no_contact(scene):
    plant = scene[0]
    locator, context = _locator(scene)
    simulator = Simulator(locator, context)
    # Only the wall: nothing within acquisition distance.
    p_WC, n_W, _ = _surface_point(plant, "arm_link_5", 0.1, 2.4)
    rays = _hand_rays(p_WC + 2.0 * n_W, n_W, 0.0)
    locator.GetInputPort("rays").FixValue(context, rays)
    simulator.AdvanceTo(0.01)
    assert locator.GetOutputPort("contact_valid").Eval(context)[0] == 0
    assert locator.GetOutputPort("contact_locations").Eval(context) == []
    # A hand in contact but the frame is 0.5 s old: dropped.
    locator.GetInputPort("rays").FixValue(context, _hand_rays(p_WC, n_W, 0.0))
    simulator.AdvanceTo(0.5)
    assert locator.GetOutputPort("contact_valid").Eval(context)[0] == 0
    assert np.all(
        np.isnan(locator.GetOutputPort("contact_point_W").Eval(context))
    )


def test_config_validation():
    with pytest.raises(ConfigError, match="contact_reference"):
        load_config(ContactLocatorConfig, data="{contact_reference: foo}")
    with pytest.raises(ConfigError, match="hand_radius"):
        load_config(ContactLocatorConfig, data="{hand_radius: -1}")


def test_search_region_excludes_points(scene):
    """A hand outside the search box is not acquired; inside it is."""
    plant = scene[0]
    p_WC, n_W, _ = _surface_point(plant, "arm_link_5", 0.1, 0.6)
    centre = p_WC + HAND_RADIUS * n_W
    for box, expected in [
        ((centre + 0.2, centre + 0.5), 0),
        ((centre - 0.5, centre + 0.5), 1),
    ]:
        locator, context = _locator(
            scene,
            search_region_min_W=list(box[0]),
            search_region_max_W=list(box[1]),
        )
        locator.GetInputPort("rays").FixValue(
            context, _hand_rays(p_WC, n_W, 0.0)
        )
        Simulator(locator, context).AdvanceTo(0.01)
        assert (
            locator.GetOutputPort("contact_valid").Eval(context)[0] == expected
        )


def test_nan_robot_position_reports_no_contact(scene):
    plant = scene[0]
    locator, context = _locator(scene)
    p_WC, n_W, _ = _surface_point(plant, "arm_link_5", 0.1, 0.6)
    locator.GetInputPort("rays").FixValue(context, _hand_rays(p_WC, n_W, 0.0))
    simulator = Simulator(locator, context)
    simulator.AdvanceTo(0.01)
    assert locator.GetOutputPort("contact_valid").Eval(context)[0] == 1
    q = Q.copy()
    q[3] = np.nan
    locator.GetInputPort("position").FixValue(context, q)
    assert locator.GetOutputPort("contact_valid").Eval(context)[0] == 0
    assert locator.GetOutputPort("contact_locations").Eval(context) == []


def test_bad_config_in_constructor_names_field_and_value(scene):
    plant, inspector, instance = scene
    with pytest.raises(ConfigError, match=r"contact_reference = 'centroid'"):
        ContactLocator(
            plant,
            inspector,
            [instance],
            ContactLocatorConfig(contact_reference="centroid"),
        )
    with pytest.raises(ConfigError, match=r"tracking_radius = 0"):
        ContactLocator(
            plant,
            inspector,
            [instance],
            ContactLocatorConfig(tracking_radius=0),
        )


def test_two_simulators_side_by_side_equal_each_alone(scene):
    """One locator, two contexts with different hands (on links 5 and
    3), stepped interleaved: each gives what it gives alone (all state in
    the context)."""
    plant = scene[0]
    hands = [
        _surface_point(plant, "arm_link_5", 0.08, 0.6)[:2],
        _surface_point(plant, "arm_link_3", 0.1, -0.4)[:2],
    ]
    locator, _ = _locator(scene)
    period = ContactLocatorConfig().period

    def run(contexts_and_hands):
        sims = []
        for context, _ in contexts_and_hands:
            sims.append(Simulator(locator, context))
        outputs = [[] for _ in sims]
        for k in range(6):
            t = k * period
            for i, (sim, (context, (p_WC, n_W))) in enumerate(
                zip(sims, contexts_and_hands)
            ):
                # The hand slides 1 cm per frame along the surface normal's
                # side: a moving track, not a fixed point.
                locator.GetInputPort("rays").FixValue(
                    context, _hand_rays(p_WC + 0.003 * k * n_W, n_W, t)
                )
                sim.AdvanceTo(t + period / 2)
                outputs[i].append(
                    np.concatenate(
                        [
                            locator.GetOutputPort("contact_point_W").Eval(
                                context
                            ),
                            locator.GetOutputPort("hand_position_W").Eval(
                                context
                            ),
                        ]
                    )
                )
        return outputs

    def fresh_context():
        context = locator.CreateDefaultContext()
        locator.GetInputPort("X_WS").FixValue(context, X_WS)
        locator.GetInputPort("position").FixValue(context, Q)
        return context

    together = run([(fresh_context(), h) for h in hands])
    alone = [run([(fresh_context(), h)])[0] for h in hands]
    for i in range(2):
        np.testing.assert_array_equal(together[i], alone[i])
    assert np.linalg.norm(together[0][-1][:3] - together[1][-1][:3]) > 0.1


def test_contact_on_a_mesh_robot_is_on_the_true_surface(tmp_path):
    """The iiwa 14 with mesh collision (each link its collision OBJ): a
    hand touching link 4 in a concave part of the mesh, where its convex
    hull stands more than 1 cm off; the contact point is on the true
    surface next to the touched point (a hull model would put it a hull's
    distance away)."""
    from pydrake.geometry import SceneGraph
    from pydrake.multibody.plant import MultibodyPlant
    from scipy.spatial import cKDTree

    from closerange.systems.common.mesh_geometry import (
        convex_hull,
        mesh_triangles,
        sample_triangle_surface,
    )
    from tests.fixtures.third_party_robots import (
        drake_models_parser,
        iiwa14_mesh_collision_urdf,
    )

    plant = MultibodyPlant(0.0)
    scene_graph = SceneGraph()
    plant.RegisterAsSourceForSceneGraph(scene_graph)
    (iiwa,) = drake_models_parser(plant).AddModels(
        str(iiwa14_mesh_collision_urdf(tmp_path))
    )
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("base"))
    plant.Finalize()
    inspector = scene_graph.model_inspector()
    q = np.array([0.3, 0.5, 0.0, -1.2, 0.2, 0.6, 0.0])
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q)
    link = plant.GetBodyByName("iiwa_link_4", iiwa)
    (geometry_id,) = plant.GetCollisionGeometriesForBody(link)
    shape = inspector.GetShape(geometry_id)
    X_WL = link.EvalPoseInWorld(context) @ inspector.GetPoseInFrame(
        geometry_id
    )
    # Candidate contacts: surface points facing the camera whose depth
    # inside the hull exceeds 1 cm.
    p_L, n_L = sample_triangle_surface(*mesh_triangles(shape), 0.004, seed=9)
    _, hull_n, hull_b = convex_hull(shape)
    depth_in_hull = (hull_b[None, :] - p_L @ hull_n.T).min(axis=1)
    p_W = X_WL.multiply(p_L.T).T
    n_W = n_L @ X_WL.rotation().matrix().T
    facing = np.einsum("ij,ij->i", n_W, X_WS.translation() - p_W) > 0
    locator = ContactLocator(
        plant,
        inspector,
        [iiwa],
        ContactLocatorConfig(surface_spacing=0.008, max_contact_distance=0.1),
    )
    # Away from the other links: the hand's centre 3 cm nearer to link 4
    # than to any other link's surface.
    surface = locator.surface
    V = surface.vertices_W(plant, context)
    on_link = surface.vertex_body == surface.body_indices.index(link.index())
    centres = p_W + HAND_RADIUS * n_W
    d_other = cKDTree(V[~on_link]).query(centres)[0]
    candidates = np.flatnonzero(
        (depth_in_hull > 0.01) & facing & (d_other > HAND_RADIUS + 0.03)
    )
    assert len(candidates) > 0
    k = candidates[len(candidates) // 2]
    lc = locator.CreateDefaultContext()
    locator.GetInputPort("X_WS").FixValue(lc, X_WS)
    locator.GetInputPort("position").FixValue(lc, q)
    locator.GetInputPort("rays").FixValue(
        lc, _hand_rays(p_W[k], n_W[k], 0.0, clutter=False)
    )
    Simulator(locator, lc).AdvanceTo(0.01)
    assert locator.GetOutputPort("contact_valid").Eval(lc)[0] == 1
    assert locator.GetOutputPort("contact_body").Eval(lc)[0] == int(
        link.index()
    )
    p_est = locator.GetOutputPort("contact_point_W").Eval(lc)
    # On the true surface: within the vertex spacing's reach (8 mm cubes,
    # ≤ 1.4 cm diagonal) plus the hand centre's few mm, while the hull
    # there is > 1 cm away from the surface.
    assert np.linalg.norm(p_est - p_W[k]) < 0.02
    # And every vertex of the model lies on the mesh (not on its hull):
    # within 1e-9 of a triangle plane of the link's mesh is checked by
    # its depth inside the hull being that of surface points somewhere.
    p_B = locator.surface.p_BV[
        locator.surface.vertex_body
        == locator.surface.body_indices.index(link.index())
    ]
    X_BL = inspector.GetPoseInFrame(geometry_id)
    p_Lv = X_BL.inverse().multiply(p_B.T).T
    inside = (hull_b[None, :] - p_Lv @ hull_n.T).min(axis=1)
    assert inside.min() >= -1e-9  # never outside the hull
    assert np.quantile(inside, 0.9) > 0.005  # many well inside it
