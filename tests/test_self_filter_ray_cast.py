"""The depth self-filter's ray-cast robot against independent references:
its pieces (the coarse polyhedra against the primitives' support
functions, the ray caster against VTK renders and against the exhaustive
first hit), and the whole filter against a VTK render of the padded robot
(tests/reference/robot_render.py) and against the label image, on the
demo robot's mast cameras with the human's palm touching an arm link."""

import numpy as np
import pytest
from pydrake.common.schema import Transform
from pydrake.geometry import (
    Box,
    Capsule,
    ClippingRange,
    Cylinder,
    DepthRange,
    DepthRenderCamera,
    Ellipsoid,
    GeometryInstance,
    MakeRenderEngineVtk,
    PerceptionProperties,
    RenderCameraCore,
    RenderEngineVtkParams,
    SceneGraph,
    Sphere,
)
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.systems.sensors import CameraInfo, ImageDepth32F
from scipy.spatial import ConvexHull

from closerange.systems.common.primitive_raycast import (
    box_depth_bounds,
    cast_depth_image,
    cover_spheres,
    first_hit_depths,
    front_planes,
    half_extents,
    on_any_surface,
    on_any_surface_image,
    primitive_parameters,
    ray_slope_bounds,
)
from closerange.systems.perception._robot_only_scene import render_polytope
from closerange.systems.perception.depth_camera import (
    DepthCameraConfig,
    pixel_ray_directions,
    render_info_for,
)
from closerange.systems.perception.self_filter import SelfFilterConfig
from tests.fixtures.self_filter_scenes import (
    ROBOT_DIRECTIVES,
    SCENE_DIRECTIVES,
    FilterHarness,
    directives_from_yaml,
    omnirob_cameras,
    touching_configurations,
)
from tests.reference.robot_render import PaddedRobotRenderer

SHAPES = [
    Sphere(0.1),
    Capsule(0.085, 0.2),
    Cylinder(0.095, 0.15),
    Ellipsoid(0.05, 0.08, 0.12),
    Sphere(0.3),
]


def support(shape, n):
    """Support function h(n) = max over the shape of n·x (unit n rows)."""
    nx, ny, nz = n.T
    if isinstance(shape, Sphere):
        return shape.radius() * np.ones(len(n))
    if isinstance(shape, Ellipsoid):
        return np.sqrt(
            (shape.a() * nx) ** 2
            + (shape.b() * ny) ** 2
            + (shape.c() * nz) ** 2
        )
    if isinstance(shape, Capsule):
        return shape.radius() + np.abs(nz) * shape.length() / 2
    return shape.radius() * np.hypot(nx, ny) + np.abs(nz) * shape.length() / 2


def hull_of(convex):
    mesh = convex.GetConvexHull()
    points = np.array([mesh.vertex(i) for i in range(mesh.num_vertices())])
    return points, ConvexHull(points)


@pytest.mark.parametrize("shape", SHAPES, ids=lambda s: repr(s))
@pytest.mark.parametrize("tolerance", [0.002, 0.0005])
def test_polytope_contains_or_is_inscribed_within_tolerance(shape, tolerance):
    for contain in (True, False):
        points, hull = hull_of(
            render_polytope(shape, tolerance, contain=contain)
        )
        normals, offsets = hull.equations[:, :3], -hull.equations[:, 3]
        h = support(shape, normals)
        # Face planes vs the shape's support planes: contain → no face cuts
        # into the shape; inscribed → no face lies outside it; either way
        # every face is within the tolerance of the surface (1e-9: float).
        gap = offsets - h
        if contain:
            assert gap.min() >= -1e-9
            assert gap.max() <= tolerance + 1e-9
        else:
            assert gap.max() <= 1e-9
            assert gap.min() >= -tolerance - 1e-9
        # Vertices: the polytope's farthest points from the shape (outward
        # deviation ≤ tolerance when containing, on/in the shape else).
        dirs = points / np.linalg.norm(points, axis=1)[:, None]
        excess = np.einsum("ij,ij->i", points, dirs) - support(shape, dirs)
        assert excess.max() <= (tolerance if contain else 0.0) + 1e-9
        # Coarse at the default 2 mm: far fewer triangles than VTK's ≈ 5000
        # per sphere or capsule.
        if tolerance == 0.002:
            assert len(hull.simplices) < 2000


def test_polytope_leaves_boxes_and_zero_tolerance_alone():
    box = Box(1, 2, 3)
    assert render_polytope(box, 0.002) is box
    sphere = Sphere(0.1)
    assert render_polytope(sphere, 0.0) is sphere


def render_one(shape, X_CG, width=160, height=120, f=150.0):
    """VTK depth render of one shape at X_CG (camera at the world origin)."""
    sg = SceneGraph()
    source = sg.RegisterSource("test")
    sg.AddRenderer("vtk", MakeRenderEngineVtk(RenderEngineVtkParams()))
    geometry = GeometryInstance(X_CG, shape, "g")
    geometry.set_perception_properties(PerceptionProperties())
    sg.RegisterAnchoredGeometry(source, geometry)
    info = CameraInfo(width, height, f, f, (width - 1) / 2, (height - 1) / 2)
    camera = DepthRenderCamera(
        RenderCameraCore(
            "vtk",
            render_info_for(info),
            ClippingRange(0.01, 10.0),
            RigidTransform(),
        ),
        DepthRange(0.011, 9.99),
    )
    query = sg.get_query_output_port().Eval(sg.CreateDefaultContext())
    z = query.RenderDepthImage(
        camera, sg.model_inspector().world_frame_id(), RigidTransform()
    ).data[:, :, 0]
    return z, pixel_ray_directions(info).reshape(-1, 3)


@pytest.mark.parametrize(
    "shape",
    [
        Box(0.3, 0.2, 0.5),
        Sphere(0.15),
        Cylinder(0.1, 0.4),
        Capsule(0.08, 0.3),
        Ellipsoid(0.1, 0.15, 0.25),
    ],
    ids=lambda s: type(s).__name__,
)
def test_ray_cast_matches_vtk_render(shape):
    rng = np.random.default_rng(7)
    kind, prm = primitive_parameters(shape)
    for _ in range(3):
        X_CG = RigidTransform(
            RollPitchYaw(rng.uniform(-np.pi, np.pi, 3)),
            [
                rng.uniform(-0.2, 0.2),
                rng.uniform(-0.15, 0.15),
                rng.uniform(1.0, 1.6),
            ],
        )
        z_vtk, rays = render_one(shape, X_CG)
        X_GC = X_CG.inverse()
        R_CG = X_CG.rotation().matrix()[None]
        p_CG = X_CG.translation()[None]
        z = first_hit_depths(
            np.array([kind]),
            prm[None],
            X_GC.rotation().matrix()[None],
            X_GC.translation()[None],
            rays,
            0.01,
            9.99,
            ray_slope_bounds(R_CG, p_CG, half_extents(kind, prm)[None], 0.01),
        ).reshape(z_vtk.shape)
        seen_vtk, seen = np.isfinite(z_vtk), np.isfinite(z)
        assert seen_vtk.sum() > 500
        # Coverage differs only on the silhouette: every disagreeing pixel
        # has a 4-neighbour that VTK sees differently from itself.
        differ = seen_vtk != seen
        pad = np.pad(seen_vtk, 1, mode="edge")
        edge = (
            (pad[:-2, 1:-1] != seen_vtk)
            | (pad[2:, 1:-1] != seen_vtk)
            | (pad[1:-1, :-2] != seen_vtk)
            | (pad[1:-1, 2:] != seen_vtk)
        )
        assert not (differ & ~edge).any()
        # Depth: VTK's tessellation (50 facets around, vertices on the
        # surface) lies inside the true surface, so the exact cast meets
        # the surface first: never behind the render (1e-5: float32 depth).
        # Facet sagitta s = r(1 − cos(π/50)), up to 2 s at the centre of a
        # quad facet of a sphere, divided by cos(incidence) along a ray:
        # the median pixel within 2 s, 99 % within 10 s (≤ 84° incidence).
        both = seen_vtk & seen
        err = z_vtk[both] - z[both]
        assert err.min() >= -1e-5, err.min()
        if isinstance(shape, Box):
            assert np.abs(err[~edge[both]]).max() <= 1e-4
        else:
            s = curved_radius(shape) * (1 - np.cos(np.pi / 50))
            assert np.median(err) <= 2 * s, (np.median(err), s)
            assert np.quantile(err, 0.99) <= 10 * s


def curved_radius(shape):
    """The radius VTK's tessellation of a curved primitive scales with [m]
    (an ellipsoid is its unit sphere scaled by the semi-axes)."""
    if isinstance(shape, Ellipsoid):
        return max(shape.a(), shape.b(), shape.c())
    return shape.radius()


CAST_SHAPES = [
    Box(0.3, 0.2, 0.5),
    Sphere(0.15),
    Cylinder(0.1, 0.6),
    Capsule(0.05, 0.7),
    Ellipsoid(0.1, 0.15, 0.25),
    Capsule(0.2, 0.1),
    Cylinder(0.3, 0.05),
]


def _posed_primitives(rng, n):
    kinds, params, R_GC, p_GC, R_CG, p_CG, ext = ([] for _ in range(7))
    for _ in range(n):
        kind, prm = primitive_parameters(
            CAST_SHAPES[rng.integers(len(CAST_SHAPES))]
        )
        # Mostly in front, some cut by the near plane or around the camera.
        X_CG = RigidTransform(
            RollPitchYaw(rng.uniform(-np.pi, np.pi, 3)),
            [
                rng.uniform(-0.8, 0.8),
                rng.uniform(-0.6, 0.6),
                rng.choice(
                    [rng.uniform(0.5, 3.0), rng.uniform(-0.1, 0.3)],
                    p=[0.8, 0.2],
                ),
            ],
        )
        X_GC = X_CG.inverse()
        kinds.append(kind)
        params.append(prm)
        R_GC.append(X_GC.rotation().matrix())
        p_GC.append(X_GC.translation())
        R_CG.append(X_CG.rotation().matrix())
        p_CG.append(X_CG.translation())
        ext.append(half_extents(kind, prm))
    return (
        np.array(kinds, np.int64),
        np.array(params),
        np.array(R_GC),
        np.array(p_GC),
        np.array(R_CG),
        np.array(p_CG),
        np.array(ext),
    )


@pytest.mark.parametrize("seed", range(6))
def test_culled_cast_equals_exhaustive_first_hit(seed):
    rng = np.random.default_rng(seed)
    W, H = 160, 120
    info = CameraInfo(W, H, 140.0, 150.0, 79.3, 60.1)
    rays = pixel_ray_directions(info).reshape(-1, 3)
    ray_x = (np.arange(W) - info.center_x()) / info.focal_x()
    ray_y = (np.arange(H) - info.center_y()) / info.focal_y()
    kinds, params, R_GC, p_GC, R_CG, p_CG, ext = _posed_primitives(rng, 6)
    near, far, min_depth = 0.01, 4.0, 0.05
    slopes = ray_slope_bounds(R_CG, p_CG, ext, near)
    depths = box_depth_bounds(R_CG, p_CG, ext)
    planes = front_planes(kinds, params, R_CG, p_CG)
    balls = [cover_spheres(k, p) for k, p in zip(kinds, params)]
    start = np.cumsum([0] + [len(b) for b in balls])
    owner = np.repeat(np.arange(len(kinds)), [len(b) for b in balls])
    balls_G = np.vstack(balls)
    balls_C = balls_G.copy()
    balls_C[:, :3] = (
        np.einsum("gij,gj->gi", R_CG[owner], balls_G[:, :3]) + p_CG[owner]
    )
    # The balls cover their primitive: random points inside each shape
    # (rejection-sampled in its bounding box) lie in some ball.
    for g in range(len(kinds)):
        q = rng.uniform(-1, 1, (4000, 3)) * ext[g]
        inside = _inside_mask(kinds[g], params[g], q)
        d = (
            np.linalg.norm(q[inside, None, :] - balls[g][None, :, :3], axis=2)
            - balls[g][None, :, 3]
        )
        assert np.all(d.min(axis=1) <= 1e-12)
    exhaustive = first_hit_depths(
        kinds, params, R_GC, p_GC, rays, near, far, slopes
    ).astype(np.float32)
    exhaustive[exhaustive < min_depth] = 0.0
    # Into an empty image and into a "static" image: the per-pixel minimum.
    for background in (
        np.full((H, W), np.inf, np.float32),
        rng.uniform(0.3, 5.0, (H, W)).astype(np.float32),
    ):
        z = background.copy()
        cast_depth_image(
            z,
            ray_x,
            ray_y,
            kinds,
            params,
            R_GC,
            p_GC,
            near,
            far,
            min_depth,
            slopes,
            depths,
            planes,
            balls_C,
            start,
        )
        np.testing.assert_array_equal(
            z, np.minimum(background, exhaustive.reshape(H, W))
        )
    assert np.isfinite(exhaustive).sum() > 500
    # The culled "on any surface" test on a random subset of pixels, with
    # depths on (half of them) or off the surfaces: the same as the
    # exhaustive one, element for element.
    pixels = np.sort(rng.choice(W * H, 3000, replace=False))
    z_hit = exhaustive[pixels].astype(float)
    z = np.where(
        np.isfinite(z_hit) & (rng.random(len(pixels)) < 0.5),
        z_hit + rng.uniform(-0.02, 0.02, len(pixels)),
        rng.uniform(0.3, 4.0, len(pixels)),
    )
    tol = rng.uniform(0.005, 0.03, len(pixels))
    reference = on_any_surface(
        kinds, params, R_GC, p_GC, rays[pixels], z, tol, near, far, slopes
    )
    culled = on_any_surface_image(
        pixels,
        ray_x,
        ray_y,
        z,
        tol,
        kinds,
        params,
        R_GC,
        p_GC,
        near,
        far,
        slopes,
        depths,
        balls_C,
        start,
    )
    np.testing.assert_array_equal(culled, reference)
    assert 100 < np.count_nonzero(reference) < len(pixels)


def test_front_planes_bound_and_touch_each_primitive():
    # Sampled points of each primitive (rejection-sampled in its bounding
    # box) all lie on the far side of its front plane n·p >= h; for the
    # shapes with an exact support (sphere, capsule, cylinder) the plane
    # touches it: the nearest sample within 2 % of the shape's size (the
    # sampling's resolution), so the cast's skip can work.
    from closerange.systems.common.primitive_raycast import (
        KIND_BOX,
        KIND_ELLIPSOID,
    )

    rng = np.random.default_rng(7)
    kinds, params, _, _, R_CG, p_CG, ext = _posed_primitives(rng, 40)
    planes = front_planes(kinds, params, R_CG, p_CG)
    for g in range(len(kinds)):
        q = rng.uniform(-1, 1, (40000, 3)) * ext[g]
        q = q[_inside_mask(kinds[g], params[g], q)]
        p_C = q @ R_CG[g].T + p_CG[g]
        gap = p_C @ planes[g, :3] - planes[g, 3]
        assert gap.min() >= 0.0
        if kinds[g] not in (KIND_BOX, KIND_ELLIPSOID):
            assert gap.min() < 0.02 * np.linalg.norm(ext[g])


def _inside_mask(kind, prm, q):
    from closerange.systems.common.primitive_raycast import (
        KIND_BOX,
        KIND_CYLINDER,
        KIND_ELLIPSOID,
        KIND_SPHERE,
    )

    x, y, z = q.T
    if kind == KIND_BOX:
        return np.all(np.abs(q) <= prm, axis=1)
    if kind == KIND_SPHERE:
        return np.linalg.norm(q, axis=1) <= prm[0]
    if kind == KIND_ELLIPSOID:
        return np.sum((q / prm) ** 2, axis=1) <= 1
    if kind == KIND_CYLINDER:
        return (x * x + y * y <= prm[0] ** 2) & (np.abs(z) <= prm[1])
    zc = np.clip(z, -prm[1], prm[1])
    return x * x + y * y + (z - zc) ** 2 <= prm[0] ** 2


def mast_harness(width, height):
    directives = directives_from_yaml(
        ROBOT_DIRECTIVES["omnirob_lwr"]
    ) + directives_from_yaml(SCENE_DIRECTIVES)
    cams = omnirob_cameras(width, height, noise=True, seed=1)
    config = SelfFilterConfig(
        robot_model_instances=["omnirob_lwr"], padding=0.02
    )
    harness = FilterHarness(directives, ["omnirob_lwr"], cams, config)
    references = [
        PaddedRobotRenderer(
            harness.plant, harness.scene.scene_graph, c, config
        )
        for c in cams
    ]
    return harness, references


def virtual_depth(filt, context):
    return (
        filt.GetOutputPort("virtual_depth_image")
        .Eval(filt.GetMyContextFromRoot(context))
        .data[:, :, 0]
        .copy()
    )


def assert_close_to_reference(z, z_ref, silhouette_share):
    """The filter's padded depth z against the VTK render z_ref: not
    behind it beyond the depth buffer's resolution (VTK's tessellation lies
    inside the shapes, the cast is exact and the polyhedra contain them; a
    24-bit buffer with a 1 cm near plane resolves about 6e-6 z² m) but at a
    couple of grazing silhouette pixels, where a µm sideways shifts the depth
    by tens of µm (measured: one pixel of 8 frames, 4e-5 m), never by 1 mm;
    in front of it by at most the tessellation's sagitta plus
    render_facet_tolerance (2 mm), ~3x along grazing rays, at 99 % of the
    pixels; it covers every pixel the reference covers (bar a float-rounding
    few) and more only on the silhouettes."""
    both = np.isfinite(z) & np.isfinite(z_ref)
    assert np.count_nonzero(both) > 300
    behind = z[both] - z_ref[both]
    assert np.count_nonzero(behind > 1e-5 + 2e-5 * z_ref[both] ** 2) <= 2
    assert behind.max() <= 1e-3
    assert np.quantile(z_ref[both] - z[both], 0.99) <= 0.006
    assert np.count_nonzero(np.isfinite(z_ref) & ~np.isfinite(z)) <= 2
    assert np.count_nonzero(
        np.isfinite(z) & ~np.isfinite(z_ref)
    ) <= silhouette_share * np.count_nonzero(np.isfinite(z_ref))


def test_filter_against_vtk_render_and_label_image_on_mast_cameras():
    harness, references = mast_harness(320, 240)
    classifier = harness.filters[0].GetSubsystemByName(
        "self_filter_classifier_" + harness.cameras[0].name
    )
    # The arm's 8 primitives are ray-cast; base, masts, housings rendered.
    assert len(classifier._moving[0]) == 8
    rng = np.random.default_rng(5)
    correct = valid = 0
    for c, (q, q_human, _) in enumerate(
        touching_configurations(harness, 4, rng)
    ):
        harness.set_positions({"omnirob_lwr": q, "human": q_human})
        for k in range(2):
            depth, labels = harness.measure(k, time=c / 30.0, seed=3)
            classes, _ = harness.classify(k, depth, q)
            ok = np.isfinite(depth)
            np.testing.assert_array_equal(classes == 0, ~ok)
            truth = np.where(np.isin(labels, harness.robot_labels), 1, 2)
            correct += np.count_nonzero(ok & (classes == truth))
            valid += np.count_nonzero(ok)
            cam = harness.cameras[k]
            z_ref = references[k].depth(q, cam.X_PS.GetDeterministicValue())
            assert_close_to_reference(
                virtual_depth(harness.filters[k], harness.context), z_ref, 0.01
            )
    # The acceptance level against the label image (measured
    # 99.8 %: the errors are hand pixels inside the 2 cm padding).
    assert correct / valid >= 0.995, correct / valid


def test_static_render_is_cached_per_camera_pose():
    harness, references = mast_harness(160, 120)
    filt = harness.filters[0]
    classifier = filt.GetSubsystemByName(
        "self_filter_classifier_" + harness.cameras[0].name
    )
    q = np.zeros(10)
    q[3:] = [0.3, -0.5, 0.2, 1.0, -0.3, 0.4, 0.1]
    ctx = filt.GetMyContextFromRoot(harness.context)
    cctx = classifier.GetMyContextFromRoot(harness.context)
    filt.GetInputPort("depth_image").FixValue(ctx, ImageDepth32F(160, 120))
    X_PS = harness.cameras[0].X_PS.GetDeterministicValue()
    moved = X_PS @ RigidTransform(
        RotationMatrix.MakeXRotation(0.1), [0.0, 0.02, -0.05]
    )
    renders = []
    for X, q_k in ((X_PS, q), (X_PS, 0.5 * q), (moved, 0.5 * q)):
        filt.GetInputPort("X_PS").FixValue(ctx, X)
        filt.GetInputPort("robot_positions").FixValue(ctx, q_k)
        virtual = filt.GetOutputPort("virtual_depth_image").Eval(ctx)
        z = virtual.data[:, :, 0].copy()
        assert_close_to_reference(z, references[0].depth(q_k, X), 0.02)
        renders.append(z)
        # New robot positions alone leave the static render up to date;
        # only a new camera pose renders it again.
        filt.GetInputPort("robot_positions").FixValue(ctx, q_k + 0.1)
        assert not classifier._static_cache.is_out_of_date(cctx)
        filt.GetInputPort("X_PS").FixValue(ctx, X)
        assert classifier._static_cache.is_out_of_date(cctx)
    assert np.count_nonzero(renders[0] != renders[1]) > 100  # the arm moved
    assert np.count_nonzero(renders[1] != renders[2]) > 100  # the camera


def test_world_fixed_camera_casts_every_moving_body():
    # A camera fixed in the world looking at a mobile robot: no robot body
    # is welded to the world, so the whole padded robot is ray-cast (the
    # cached render is empty). Against the VTK render, as above.
    from tests.test_self_filter import build_scene

    R = RotationMatrix(np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], float))
    X_WC = RigidTransform(
        RotationMatrix.MakeYRotation(0.4) @ R, [-1.5, 0.3, 1.5]
    )
    cam = DepthCameraConfig(
        width=120, height=90, min_range=0.3, X_PS=Transform(X_WC)
    )
    cam.noise.enabled = False
    config = SelfFilterConfig(robot_model_instances=["bot"], padding=0.02)
    diagram, plant, camera, filt, bot, hand = build_scene(
        cam, config, hand=False
    )
    classifier = filt.GetSubsystemByName("self_filter_classifier_" + cam.name)
    assert len(classifier._moving[0]) == 4  # every bot primitive
    reference = PaddedRobotRenderer(
        plant, diagram.GetSubsystemByName("scene_graph"), cam, config
    )
    ctx = filt.CreateDefaultContext()
    filt.GetInputPort("depth_image").FixValue(ctx, ImageDepth32F(120, 90))
    for q in ([0.2, 0.1, -0.3, 0.6, 0.3], [0.0, -0.2, 0.4, 0.2, 1.0]):
        filt.GetInputPort("robot_positions").FixValue(ctx, np.array(q))
        z = filt.GetOutputPort("virtual_depth_image").Eval(ctx).data[:, :, 0]
        assert_close_to_reference(z, reference.depth(np.array(q), X_WC), 0.02)
