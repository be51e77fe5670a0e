"""Triangles, convex hulls and surface samples of Drake's mesh shapes.

Robot descriptions from vendors give their links as meshes: Drake's
``Mesh`` (an OBJ or glTF file, or the same in memory) and ``Convex`` (the
convex hull of such a file, or of points). The systems that read robot
geometry need them in one of two forms:

* the **convex hull**: what Drake's proximity engine uses for a ``Mesh``
  (point and signed-distance queries treat it as its hull) and what a
  ``Convex`` is. :func:`convex_hull` returns Drake's own
  (``Shape.GetConvexHull()``) as vertices and face planes;
  :func:`bounding_polytope` offsets it by a padding, with few planes, for a
  padded robot;
* the **triangles** of the surface: what a renderer draws (the depth
  self-filter compares measurements with it) and what a surface model for
  registration and contact search samples. :func:`mesh_triangles` reads
  OBJ with Drake's ``ReadObjToTriangleSurfaceMesh`` and glTF with trimesh,
  turned from glTF's y-up to Drake's z-up as Drake itself does; a ``Convex``
  gives its hull's triangles.

Supported: OBJ and glTF files (on disk or in memory); not a tetrahedral
``.vtk`` (a volume mesh for hydroelastics, not a surface), which raises
:class:`UnsupportedMeshError`. Callers add the body and geometry names.
"""

import functools
import io
from pathlib import Path

import numpy as np
from pydrake.geometry import Convex, Mesh, ReadObjToTriangleSurfaceMesh
from scipy.spatial import ConvexHull, HalfspaceIntersection

# glTF is y-up; Drake (and so its renderers and hulls) turn it z-up:
# p_Drake = R p_glTF with R a +90° rotation about x.
R_GLTF_TO_DRAKE = np.array(
    [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]
)


class UnsupportedMeshError(ValueError):
    """A mesh shape whose file cannot be read as a triangle surface."""


def is_mesh_shape(shape):
    """True for Drake's Mesh and Convex."""
    return isinstance(shape, (Mesh, Convex))


def mesh_description(shape):
    """``Mesh('…/link_1.obj')``: the shape's type and source, for
    messages."""
    source = shape.source()
    where = (
        str(source.path())
        if source.is_path()
        else source.in_memory().mesh_file.filename_hint()
    )
    return f"{type(shape).__name__}({where!r})"


def convex_hull(shape):
    """Drake's convex hull of a Mesh or Convex (scale applied), in the
    shape's frame G: (vertices (V, 3), unit outward face normals (F, 3),
    offsets (F,)), every hull point x satisfying n·x <= offset."""
    hull = shape.GetConvexHull()
    vertices = np.array([hull.vertex(i) for i in range(hull.num_vertices())])
    normals = np.array([hull.face_normal(f) for f in range(hull.num_faces())])
    first = [hull.element(f).vertex(0) for f in range(hull.num_faces())]
    offsets = np.einsum("fi,fi->f", normals, vertices[first])
    return vertices, normals, offsets


def mesh_triangles(shape):
    """The surface triangles of a Mesh (its file's) or a Convex (its
    hull's), scale applied, in the shape's frame G: (vertices (V, 3),
    faces (F, 3) int, counter-clockwise seen from outside). Read once per
    source and scale (cached)."""
    if isinstance(shape, Convex):
        return _hull_triangles(shape)
    if not isinstance(shape, Mesh):
        raise UnsupportedMeshError(
            f"{type(shape).__name__} is not a Mesh or Convex"
        )
    source = shape.source()
    scale = tuple(float(s) for s in shape.scale3())
    if source.is_path():
        vertices, faces = _read_file(str(source.path()), scale)
    else:
        vertices, faces = _read_memory(source.in_memory(), scale)
    return vertices, faces


def _hull_triangles(shape):
    vertices, _, _ = convex_hull(shape)
    hull = ConvexHull(vertices)
    faces = hull.simplices.copy()
    # Orient each triangle outward (qhull does not).
    centre = vertices.mean(axis=0)
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    flip = np.einsum("fi,fi->f", np.cross(b - a, c - a), a - centre) < 0
    faces[flip] = faces[flip][:, ::-1]
    return vertices, faces


@functools.lru_cache(maxsize=256)
def _read_file(path, scale):
    extension = Path(path).suffix.lower()
    if extension == ".obj":
        mesh = ReadObjToTriangleSurfaceMesh(path, np.array(scale))
        vertices = np.array(
            [mesh.vertex(i) for i in range(mesh.num_vertices())]
        )
        faces = np.array(
            [
                [mesh.element(t).vertex(k) for k in range(3)]
                for t in range(mesh.num_triangles())
            ],
            dtype=np.int64,
        ).reshape(-1, 3)
        return _frozen(vertices, faces)
    if extension in (".gltf", ".glb"):
        with open(path, "rb") as f:
            data = f.read()
        return _read_gltf(data, extension, Path(path).parent, None, scale)
    raise UnsupportedMeshError(
        f"mesh file {path!r}: {extension} is not a surface mesh format "
        f"supported here (OBJ, glTF)"
    )


def _read_memory(in_memory, scale):
    mesh_file = in_memory.mesh_file
    extension = mesh_file.extension().lower()
    contents = mesh_file.contents()
    data = contents.encode() if isinstance(contents, str) else contents
    if extension == ".obj":
        import trimesh

        mesh = trimesh.load_mesh(
            io.BytesIO(data), file_type="obj", skip_materials=True
        )
        vertices = np.asarray(mesh.vertices, float) * np.array(scale)
        return _frozen(vertices, np.asarray(mesh.faces, np.int64))
    if extension in (".gltf", ".glb"):
        supporting = {
            name: (f.contents() if hasattr(f, "contents") else f)
            for name, f in in_memory.supporting_files.items()
        }
        return _read_gltf(data, extension, None, supporting, scale)
    raise UnsupportedMeshError(
        f"in-memory mesh {mesh_file.filename_hint()!r}: {extension} is not "
        f"a surface mesh format supported here (OBJ, glTF)"
    )


def _read_gltf(data, extension, folder, supporting, scale):
    """glTF through trimesh (its node transforms applied), then y-up to
    z-up and scaled. Textures and materials are not read: a glTF whose
    texture files are missing still gives its triangles."""
    import trimesh
    from trimesh import resolvers

    if folder is not None:
        resolver = resolvers.FilePathResolver(str(folder) + "/")
    else:
        resolver = resolvers.ZipResolver(
            {
                k: v.encode() if isinstance(v, str) else v
                for k, v in supporting.items()
            }
        )
    scene = trimesh.load_scene(
        io.BytesIO(data),
        file_type=extension[1:],
        resolver=resolver,
        skip_materials=True,
    )
    mesh = scene.to_geometry()
    vertices = (np.asarray(mesh.vertices, float) @ R_GLTF_TO_DRAKE.T) * (
        np.array(scale)
    )
    faces = np.asarray(mesh.faces, np.int64)
    if np.prod(scale) < 0:  # a mirror flips the winding
        faces = faces[:, ::-1]
    return _frozen(vertices, faces)


def _frozen(vertices, faces):
    vertices = np.ascontiguousarray(vertices, dtype=float)
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    vertices.setflags(write=False)
    faces.setflags(write=False)
    return vertices, faces


def bounding_polytope(shape, padding, tolerance, max_planes=256):
    """A convex polytope with few faces that contains the shape's convex
    hull grown by ``padding`` [m] (its Minkowski sum with a ball) and lies
    within ``padding + tolerance`` of the hull along every hull face
    normal: the half-spaces n·x <= max_hull(n·x) + padding for a subset of
    the hull's face normals (and the 26 axis and diagonal directions that
    start it), chosen greedily: while some vertex of the polytope lies more
    than ``tolerance`` beyond a hull face plane offset by the padding, that
    face's plane is added (the excess is convex in x, so its maximum over
    the polytope is at a vertex: the bound holds everywhere, not only at
    samples). Returns :class:`Polytope`."""
    vertices, normals, offsets = convex_hull(shape)
    return polytope_around(
        vertices, normals, offsets, padding, tolerance, max_planes
    )


_DIRECTIONS = np.array(
    [
        [x, y, z]
        for x in (-1, 0, 1)
        for y in (-1, 0, 1)
        for z in (-1, 0, 1)
        if (x, y, z) != (0, 0, 0)
    ],
    dtype=float,
)
_DIRECTIONS /= np.linalg.norm(_DIRECTIONS, axis=1, keepdims=True)


class Polytope:
    """A convex polytope in its frame G: the half-spaces n·x <= b
    (``planes`` (P, 4) rows [n, b], n unit) and, per plane, its face
    polygon (``vertices`` (V, 3); ``faces``: per plane the vertex indices
    of its face in counter-clockwise order seen from outside).
    ``excess``: the largest distance [m] by which it exceeds the padded
    hull along the hull's face normals (<= the tolerance asked for)."""

    def __init__(self, planes, vertices, faces, excess):
        self.planes = planes
        self.vertices = vertices
        self.faces = faces
        self.excess = excess

    def face_arrays(self):
        """(face_start (P + 1,), face_vertices (sum of face sizes,)): the
        faces as one index array, face p in
        face_vertices[face_start[p]:face_start[p + 1]]."""
        sizes = [len(f) for f in self.faces]
        start = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        flat = (
            np.concatenate(self.faces).astype(np.int64)
            if self.faces
            else np.zeros(0, np.int64)
        )
        return start, flat


def polytope_around(
    vertices, normals, offsets, padding, tolerance, max_planes=256
):
    """:func:`bounding_polytope` from a hull given as vertices and face
    planes (n·x <= offset)."""
    padding = float(padding)
    tolerance = max(float(tolerance), 1e-9)
    vertices = np.asarray(vertices, float)
    centre = 0.5 * (vertices.min(axis=0) + vertices.max(axis=0))
    # Work about the centre (qhull wants an interior point; the hull's
    # box centre is inside the hull, and strictly inside the padded one).
    v = vertices - centre
    all_b = offsets - normals @ centre + padding
    chosen_n = list(_DIRECTIONS)
    chosen_b = list((v @ _DIRECTIONS.T).max(axis=0) + padding)
    used = set()
    for _ in range(64):
        corners = _intersection(np.array(chosen_n), np.array(chosen_b))
        violation = corners @ normals.T - all_b  # (corners, hull faces)
        worst = violation.max(axis=1)
        if worst.max() <= tolerance or len(chosen_n) >= max_planes:
            break
        added = 0
        for k in np.argsort(-worst):
            if worst[k] <= tolerance or len(chosen_n) >= max_planes:
                break
            j = int(np.argmax(violation[k]))
            if j in used:
                continue
            used.add(j)
            chosen_n.append(normals[j])
            chosen_b.append(all_b[j])
            added += 1
        if added == 0:
            break
    n = np.array(chosen_n)
    b = np.array(chosen_b)
    corners = _intersection(n, b)
    excess = float(max(0.0, (corners @ normals.T - all_b).max()))
    # Faces: the corners on each plane, ordered around the plane normal;
    # planes touching fewer than 3 corners are redundant and dropped.
    on = np.abs(corners @ n.T - b) <= 1e-9 * (1.0 + np.abs(b))
    planes, faces = [], []
    for p in range(len(n)):
        idx = np.nonzero(on[:, p])[0]
        if len(idx) < 3:
            continue
        faces.append(_ccw(corners, idx, n[p]))
        planes.append(np.r_[n[p], b[p] + n[p] @ centre])
    planes = np.array(planes)
    return Polytope(planes, corners + centre, faces, excess)


def _intersection(n, b):
    """Distinct vertices of {x: n x <= b} (bounded, 0 strictly inside)."""
    halfspaces = np.column_stack([n, -b])
    points = HalfspaceIntersection(halfspaces, np.zeros(3)).intersections
    scale = max(1e-3, float(np.abs(points).max()))
    keys = np.round(points / scale * 1e9).astype(np.int64)
    _, first = np.unique(keys, axis=0, return_index=True)
    return points[np.sort(first)]


def _ccw(points, idx, normal):
    """``idx`` ordered counter-clockwise about ``normal`` (seen from its
    tip) around their centroid."""
    p = points[idx]
    c = p.mean(axis=0)
    u = p[0] - c
    if np.linalg.norm(u) < 1e-15:
        u = np.cross(normal, [1.0, 0.0, 0.0])
        if np.linalg.norm(u) < 1e-9:
            u = np.cross(normal, [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    w = np.cross(normal, u)
    angle = np.arctan2((p - c) @ w, (p - c) @ u)
    return idx[np.argsort(angle)]


def sample_triangle_surface(vertices, faces, spacing, seed=0):
    """Points on a triangle surface about ``spacing`` [m] apart, with the
    faces' unit outward normals: (p (N, 3), n (N, 3)). Dense area-weighted
    random samples (seeded: the same every call), thinned to one per cube
    of side ``spacing`` (so no two kept points share a cube and every
    surface point is within about a cube diagonal of a kept one); the
    mesh's own vertices are kept too (corners, fine detail)."""
    vertices = np.asarray(vertices, float)
    faces = np.asarray(faces, np.int64)
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    cross = np.cross(b - a, c - a)
    area2 = np.linalg.norm(cross, axis=1)
    ok = area2 > 1e-18
    a, b, c, cross, area2 = a[ok], b[ok], c[ok], cross[ok], area2[ok]
    normal = cross / area2[:, None]
    total = 0.5 * area2.sum()
    rng = np.random.default_rng(seed)
    n_dense = int(min(4_000_000, max(64, 16 * np.ceil(total / spacing**2))))
    tri = rng.choice(len(a), n_dense, p=area2 / area2.sum())
    r1 = np.sqrt(rng.random(n_dense))
    r2 = rng.random(n_dense)
    p = (
        (1 - r1)[:, None] * a[tri]
        + (r1 * (1 - r2))[:, None] * b[tri]
        + (r1 * r2)[:, None] * c[tri]
    )
    # Vertex normals: the area-weighted mean of the adjacent faces'.
    vertex_normal = np.zeros_like(vertices)
    used = faces[ok]
    for k in range(3):
        np.add.at(vertex_normal, used[:, k], cross)
    norm = np.linalg.norm(vertex_normal, axis=1)
    has = norm > 0
    points = np.vstack([vertices[has], p])
    normals = np.vstack([vertex_normal[has] / norm[has, None], normal[tri]])
    keys = np.floor(points / spacing).astype(np.int64)
    _, first = np.unique(keys, axis=0, return_index=True)
    first = np.sort(first)
    return points[first], normals[first]


def sample_robot_surfaces(plant, inspector, model_instances, spacing):
    """:func:`closerange.systems.common.surface_sampling
    .sample_body_surfaces` with meshes sampled on their *true* surface
    (:func:`sample_triangle_surface` of :func:`mesh_triangles`), not their
    hull: a surface model for registration against measured points
    (calibration) and for the nearest surface point (contact location),
    where a hull's faces would stand off the link's concave parts.
    Primitives as surface_sampling samples them. A shape that is neither
    raises ConfigError naming the body and the geometry. Returns a list of
    BodySurfacePoints (in plant body order, bodies with collision geometry
    only)."""
    from closerange.systems.common.surface_sampling import (
        sample_body_surfaces,
        sample_shape_surface,
    )

    def true_surface(shape, spacing):
        if is_mesh_shape(shape):
            return sample_triangle_surface(*mesh_triangles(shape), spacing)
        return sample_shape_surface(shape, spacing)

    return sample_body_surfaces(
        plant, inspector, model_instances, spacing, sample_shape=true_surface
    )


def convex_polytope(shape):
    """The :class:`Polytope` of a Convex shape itself (its hull: faces,
    planes and vertices from Drake's ``GetConvexHull()``), for ray
    casting a padded mesh that :func:`bounding_polytope` made and a
    renderer draws as that Convex."""
    hull = shape.GetConvexHull()
    vertices = np.array([hull.vertex(i) for i in range(hull.num_vertices())])
    planes, faces = [], []
    for f in range(hull.num_faces()):
        element = hull.element(f)
        face = np.array(
            [element.vertex(k) for k in range(element.num_vertices())],
            np.int64,
        )
        n = np.asarray(hull.face_normal(f), float)
        planes.append(np.r_[n, n @ vertices[face].mean(axis=0)])
        faces.append(face)
    return Polytope(np.array(planes), vertices, faces, 0.0)


def obj_text(vertices, faces):
    """A Wavefront OBJ of a triangle surface with per-vertex normals (the
    area-weighted mean of the adjacent faces'; VTK refuses an OBJ without
    normals), for registering a mesh a renderer must draw without its
    file's materials and textures."""
    vertices = np.asarray(vertices, float)
    faces = np.asarray(faces, np.int64)
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    cross = np.cross(b - a, c - a)
    normals = np.zeros_like(vertices)
    for k in range(3):
        np.add.at(normals, faces[:, k], cross)
    norm = np.linalg.norm(normals, axis=1, keepdims=True)
    normals = np.where(norm > 0, normals / np.maximum(norm, 1e-300), [0, 0, 1])
    lines = [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in vertices]
    lines += [f"vn {x:.6g} {y:.6g} {z:.6g}" for x, y, z in normals]
    lines += [
        f"f {i + 1}//{i + 1} {j + 1}//{j + 1} {k + 1}//{k + 1}"
        for i, j, k in faces
    ]
    return "\n".join(lines) + "\n"
