"""Ray casting of mesh geometry against independent references: the
padded bounding polytopes (rasterised face by face) against a per-ray
half-space test and VTK's render of the same polytope, the triangle BVH
against VTK's render of the mesh file and a brute-force loop over every
triangle; the polytope's containment of the padded hull."""

import numpy as np
import pytest
from pydrake.geometry import (
    ClippingRange,
    Convex,
    DepthRange,
    DepthRenderCamera,
    GeometryInstance,
    MakeRenderEngineVtk,
    Mesh,
    PerceptionProperties,
    RenderCameraCore,
    RenderEngineVtkParams,
    SceneGraph,
)
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.sensors import CameraInfo

from closerange.systems.common.mesh_geometry import (
    bounding_polytope,
    convex_hull,
    mesh_triangles,
)
from closerange.systems.common.mesh_raycast import (
    build_meshes,
    cast_meshes_depth_image,
    mesh_extents,
    meshes_on_surface_image,
)
from closerange.systems.common.primitive_raycast import (
    cast_polytopes_depth_image,
    polytope_interval,
    ray_slope_bounds,
    stack_polytopes,
)
from closerange.systems.perception.depth_camera import render_info_for
from tests.fixtures.third_party_robots import drake_models_dir

W, H, F = 160, 120, 150.0
NEAR, FAR = 0.01, 9.99


def render_one(shape, X_CG, width=W, height=H, f=F):
    """VTK's (H, W) depth render of one shape at X_CG, the camera at the
    world origin (+inf where nothing)."""
    sg = SceneGraph()
    source = sg.RegisterSource("test")
    sg.AddRenderer("vtk", MakeRenderEngineVtk(RenderEngineVtkParams()))
    geometry = GeometryInstance(X_CG, shape, "g")
    geometry.set_perception_properties(PerceptionProperties())
    sg.RegisterAnchoredGeometry(source, geometry)
    # Pixel (u, v) casts the ray ((u − (W − 1)/2)/f, (v − (H − 1)/2)/f, 1);
    # VTK's principal point is half a pixel on (render_info_for).
    info = render_info_for(
        CameraInfo(width, height, f, f, (width - 1) / 2, (height - 1) / 2)
    )
    camera = DepthRenderCamera(
        RenderCameraCore(
            "vtk", info, ClippingRange(NEAR, 10.0), RigidTransform()
        ),
        DepthRange(NEAR + 0.001, FAR),
    )
    query = sg.get_query_output_port().Eval(sg.CreateDefaultContext())
    z = query.RenderDepthImage(
        camera, sg.model_inspector().world_frame_id(), RigidTransform()
    ).data[:, :, 0]
    return z.copy(), None


def meshes():
    root = drake_models_dir()
    return {
        "iiwa_link_2_obj": Mesh(
            str(root / "iiwa_description/meshes/iiwa14/collision/link_2.obj")
        ),
        "iiwa_link_4_gltf": Mesh(
            str(
                root / "iiwa_description/meshes/iiwa14/visual/link_4_grey.gltf"
            )
        ),
        "ur3e_forearm_gltf": Mesh(
            str(root / "ur_description/meshes/forearm.gltf"), 1.5
        ),
    }


def rays():
    ray_x = (np.arange(W) - (W - 1) / 2) / F
    ray_y = (np.arange(H) - (H - 1) / 2) / F
    return ray_x, ray_y


def random_pose(rng):
    return RigidTransform(
        RollPitchYaw(rng.uniform(-np.pi, np.pi, 3)),
        [rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05), 0.6],
    )


def slopes_for(centres, half, X_CG):
    R_CG = X_CG.rotation().matrix()[None]
    p_C = (X_CG @ centres.T).T
    return ray_slope_bounds(R_CG, p_C, half, NEAR)


@pytest.mark.parametrize("name", ["iiwa_link_2_obj", "ur3e_forearm_gltf"])
def test_bounding_polytope_contains_padded_hull_within_tolerance(name):
    shape = meshes()[name]
    vertices, normals, offsets = convex_hull(shape)
    padding, tolerance = 0.02, 0.002
    poly = bounding_polytope(shape, padding, tolerance)
    n, b = poly.planes[:, :3], poly.planes[:, 3]
    # Contains the Minkowski sum of the hull and the padding ball: every
    # hull vertex is at least `padding` inside every plane.
    assert (vertices @ n.T - b).max() <= -padding + 1e-9
    # Within the tolerance of the padded hull along its face normals
    # (at the polytope's vertices, where that excess peaks).
    excess = (poly.vertices @ normals.T - offsets - padding).max()
    assert excess <= tolerance + 1e-9
    assert poly.excess == pytest.approx(max(excess, 0.0), abs=1e-9)
    # Each face polygon lies on its plane, counter-clockwise about n.
    for p, face in enumerate(poly.faces):
        corners = poly.vertices[face]
        assert np.abs(corners @ n[p] - b[p]).max() < 1e-9
        area = np.cross(
            corners - corners[0], np.roll(corners, -1, 0) - corners[0]
        )
        assert area.sum(axis=0) @ n[p] > 0


def test_polytope_raster_equals_per_ray_half_spaces():
    rng = np.random.default_rng(3)
    shapes = meshes()
    polys = [bounding_polytope(s, 0.02, 0.002) for s in shapes.values()]
    stacked = stack_polytopes(polys)
    ray_x, ray_y = rays()
    for _ in range(4):
        X_CGs = [random_pose(rng) for _ in polys]
        # Spread them over the image.
        for k, X in enumerate(X_CGs):
            X.set_translation(
                [0.25 * (k - 1), rng.uniform(-0.1, 0.1), 0.7 + 0.2 * k]
            )
        X_GC = [X.inverse() for X in X_CGs]
        R_GC = np.array([X.rotation().matrix() for X in X_GC])
        p_GC = np.array([X.translation() for X in X_GC])
        z = np.full((H, W), np.inf, np.float32)
        cast_polytopes_depth_image(
            z, ray_x, ray_y, stacked, R_GC, p_GC, NEAR, FAR, 0.0
        )
        # Reference: every ray against every polytope's half-spaces.
        ref = np.full((H, W), np.inf)
        for g in range(len(polys)):
            p0, p1 = stacked.plane_start[g], stacked.plane_start[g + 1]
            for v in range(H):
                for u in range(W):
                    d = R_GC[g] @ [ray_x[u], ray_y[v], 1.0]
                    t0, t1 = polytope_interval(
                        stacked.planes, p0, p1, *p_GC[g], *d
                    )
                    if t0 <= t1 and NEAR <= t0 <= FAR:
                        ref[v, u] = min(ref[v, u], t0)
        seen, seen_ref = np.isfinite(z), np.isfinite(ref)
        assert seen_ref.sum() > 1000
        # Exactly the same pixels; the same depth to float32 rounding.
        assert (seen == seen_ref).all()
        assert np.abs(z[seen] - ref[seen]).max() <= 1e-6 * ref[seen].max()


def test_polytope_raster_matches_vtk_render_of_the_polytope():
    rng = np.random.default_rng(5)
    shape = meshes()["ur3e_forearm_gltf"]
    poly = bounding_polytope(shape, 0.02, 0.002)
    stacked = stack_polytopes([poly])
    convex = Convex(np.asfortranarray(poly.vertices.T), "polytope")
    ray_x, ray_y = rays()
    for _ in range(3):
        X_CG = random_pose(rng)
        z_vtk, _ = render_one(convex, X_CG, W, H, F)
        X_GC = X_CG.inverse()
        z = np.full((H, W), np.inf, np.float32)
        cast_polytopes_depth_image(
            z,
            ray_x,
            ray_y,
            stacked,
            X_GC.rotation().matrix()[None],
            X_GC.translation()[None],
            NEAR,
            FAR,
            0.0,
        )
        both = np.isfinite(z) & np.isfinite(z_vtk)
        differ = np.isfinite(z) != np.isfinite(z_vtk)
        assert both.sum() > 1000
        # A polytope renders exactly: coverage differs on silhouette
        # pixels only (pixel-centre rounding), depth by float32 rounding.
        assert differ.sum() <= 0.03 * both.sum()
        assert np.median(np.abs(z[both] - z_vtk[both])) <= 1e-5
        assert np.quantile(np.abs(z[both] - z_vtk[both]), 0.99) <= 1e-3


@pytest.mark.parametrize("name", ["iiwa_link_4_gltf", "ur3e_forearm_gltf"])
def test_mesh_cast_matches_vtk_render_of_the_file(name):
    """The BVH cast of the triangles read from a glTF (trimesh, turned
    z-up as Drake does, scale applied) against VTK's own render of the
    Mesh shape: same pixels, same depths. (VTK refuses the iiwa's
    collision OBJs, which have no normals; the brute-force test below
    covers OBJ triangles.)"""
    rng = np.random.default_rng(11)
    shape = meshes()[name]
    stacked = build_meshes([mesh_triangles(shape)])
    centres, half = mesh_extents(stacked)
    ray_x, ray_y = rays()
    for _ in range(3):
        X_CG = random_pose(rng)
        z_vtk, _ = render_one(shape, X_CG, W, H, F)
        X_GC = X_CG.inverse()
        z = np.full((H, W), np.inf, np.float32)
        cast_meshes_depth_image(
            z,
            ray_x,
            ray_y,
            stacked,
            X_GC.rotation().matrix()[None],
            X_GC.translation()[None],
            NEAR,
            FAR,
            0.0,
            slopes_for(centres, half, X_CG),
        )
        both = np.isfinite(z) & np.isfinite(z_vtk)
        assert both.sum() > 500
        differ = np.isfinite(z) != np.isfinite(z_vtk)
        assert differ.sum() <= 0.03 * both.sum()
        err = np.abs(z[both] - z_vtk[both])
        assert np.median(err) <= 1e-5
        assert np.quantile(err, 0.98) <= 1e-3


def test_on_surface_query_equals_brute_force_over_triangles():
    rng = np.random.default_rng(2)
    shape = meshes()["iiwa_link_2_obj"]
    vertices, faces = mesh_triangles(shape)
    stacked = build_meshes([(vertices, faces)])
    centres, half = mesh_extents(stacked)
    ray_x, ray_y = rays()
    X_CG = random_pose(rng)
    X_GC = X_CG.inverse()
    R_GC = X_GC.rotation().matrix()
    p_GC = X_GC.translation()
    # Every hit depth of each ray (brute force over all triangles).
    # Pixels within the mesh's box on the image (and a few outside).
    s0, s1, s2, s3 = slopes_for(centres, half, X_CG)[0]
    vv, uu = np.meshgrid(np.arange(H), np.arange(W), indexing="ij")
    inside = (
        (ray_x[uu] >= s0)
        & (ray_x[uu] <= s1)
        & (ray_y[vv] >= s2)
        & (ray_y[vv] <= s3)
    ).ravel()
    pixels = np.sort(
        np.concatenate(
            [
                rng.choice(np.nonzero(inside)[0], 500, replace=False),
                rng.choice(np.nonzero(~inside)[0], 100, replace=False),
            ]
        )
    )
    v, u = np.divmod(pixels, W)
    d_G = (R_GC @ np.stack([ray_x[u], ray_y[v], np.ones(len(u))])).T
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    hits = []
    for d in d_G:
        # Solve o + t d = a + s (b - a) + w (c - a) per triangle.
        M = np.stack([np.broadcast_to(-d, a.shape), b - a, c - a], axis=-1)
        ok = np.abs(np.linalg.det(M)) > 1e-15
        sol = np.full((len(a), 3), np.nan)
        sol[ok] = np.linalg.solve(M[ok], (p_GC - a)[ok][..., None])[..., 0]
        t, s, w = sol.T
        inside = (s >= 0) & (w >= 0) & (s + w <= 1)
        hits.append(t[inside])
    # Query depths: half on a surface (perturbed within the band), half
    # random between the box bounds.
    z = np.empty(len(pixels))
    for j, h in enumerate(hits):
        if len(h) and j % 2 == 0:
            z[j] = rng.choice(h) + rng.uniform(-0.004, 0.004)
        else:
            z[j] = rng.uniform(0.4, 0.8)
    tol = np.full(len(pixels), 0.005)
    expected = np.array(
        [
            len(h) > 0 and np.abs(h - zj).min() <= 0.005
            for h, zj in zip(hits, z)
        ]
    )
    got = meshes_on_surface_image(
        pixels,
        ray_x,
        ray_y,
        z,
        tol,
        stacked,
        R_GC[None],
        p_GC[None],
        NEAR,
        FAR,
        slopes_for(centres, half, X_CG),
        np.column_stack([(X_CG @ centres.T).T, np.linalg.norm(half, axis=1)]),
    )
    assert expected.sum() > 40
    assert (got == expected).all()
