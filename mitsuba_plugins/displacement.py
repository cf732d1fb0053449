"""Displacement mapping: the lecture's displacement map D moves the surface
itself ("displacements along the original normal. Black (0) is mapped to a
maximum negative displacement ... 0.5 grey values mean no displacement"),
where a bump map only tilts the shading normal.

:func:`displace` (re-exported as ``mitsuba_plugins.maps.displace``) refines a
triangle mesh by midpoint subdivision (each triangle into 4^s, uv linear),
moves every vertex along its interpolated unit normal by
scale * (D(u, v) - 0.5), with D sampled bilinearly in the converters'
texel convention (row i is v = (i + 1/2)/H, column j is u = (j + 1/2)/W,
periodic, i.e. Mitsuba's bitmap with ``wrap_mode="repeat"``), and recomputes
the vertex normals from the displaced triangles (area-weighted).

Everything after the (integer, host-side) subdivision topology is Dr.Jit
arithmetic on the active variant's arrays: with ``dr.enable_grad`` on D's
texels, the displaced positions and the recomputed normals carry the AD
graph into whatever renders them.
"""
from __future__ import annotations

import drjit as dr
import mitsuba as mi
import numpy as np

from ._setup import ReliefError

NAME = "maps.displace"
# Vertices closer than this fraction of the mesh's size are one point for the
# recomputed normals (uv seams duplicate vertices; their normals must agree).
_WELD = 1e-6


def midpoint_topology(faces: np.ndarray, vertex_count: int, levels: int, split_edges=None):
    """Midpoint subdivision, ``levels`` times, of the triangles ``faces``
    (F x 3 vertex indices): ``(faces, parents)`` with the refined faces and,
    per level, an (E, 2) array of the two vertices whose midpoint each new
    vertex is (new vertices follow the old ones, in order). Edges shared by
    two triangles get one midpoint, so a closed mesh stays closed.

    Uniform (``split_edges`` None): every triangle into 4 per level (F 4^levels
    faces). Adaptive: ``split_edges(edges, parents_so_far)`` returns, per
    unique edge (E x 2 vertex indices), whether to split it; a triangle with
    1, 2 or 3 split edges becomes 2, 3 or 4 triangles (red-green refinement:
    the decision is per edge, so no T-junction and no crack appears)."""
    parents = []
    f = np.asarray(faces, np.int64)
    n = int(vertex_count)
    for _ in range(levels):
        edges = np.stack([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])   # (3, F, 2): ab, bc, ca
        keys = np.sort(edges.reshape(-1, 2), axis=1)
        uniq, inverse = np.unique(keys, axis=0, return_inverse=True)
        split = np.ones(len(uniq), bool) if split_edges is None else np.asarray(split_edges(uniq, parents), bool)
        if not split.any():
            break
        new_id = np.full(len(uniq), -1, np.int64)
        new_id[split] = n + np.arange(int(split.sum()))
        mid = new_id[inverse.reshape(-1)].reshape(3, -1)
        f = _split_triangles(f, mid)
        parents.append(uniq[split])
        n += int(split.sum())
    return f, parents


def _split_triangles(f, mid):
    """Triangles (a, b, c) with midpoints ``mid`` (3 x F: of ab, bc, ca, -1
    where not split) into 1 to 4 triangles of the same winding."""
    flags = mid >= 0
    count = flags.sum(0)
    out = [f[count == 0]]
    # rotate each triangle so that its pattern is canonical: 1 split on ab,
    # 2 splits on ab and bc; (a, b, c) -> (b, c, a) moves the flags by one
    rot = np.zeros(len(f), np.int64)
    rot[count == 1] = np.argmax(flags, axis=0)[count == 1]              # the split edge becomes ab
    rot[count == 2] = (np.argmin(flags, axis=0)[count == 2] + 1) % 3    # the unsplit one becomes ca
    idx = np.arange(len(f))
    tri = np.stack([f[idx, (rot + k) % 3] for k in range(3)], 1)
    m = np.stack([mid[(rot + k) % 3, idx] for k in range(3)], 0)
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    ab, bc, ca = m[0], m[1], m[2]
    s1, s2, s3 = count == 1, count == 2, count == 3
    out += [np.stack([a, ab, c], 1)[s1], np.stack([ab, b, c], 1)[s1]]
    out += [np.stack([ab, b, bc], 1)[s2], np.stack([a, ab, bc], 1)[s2], np.stack([a, bc, c], 1)[s2]]
    # Loop's 1-to-4 split: three corner triangles and the middle one
    out += [np.stack([a, ab, ca], 1)[s3], np.stack([ab, b, bc], 1)[s3],
            np.stack([ca, bc, c], 1)[s3], np.stack([ab, bc, ca], 1)[s3]]
    return np.concatenate(out)


def bilinear_host(D: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """:func:`sample_bilinear` in numpy (float64), for refinement decisions."""
    h, w = D.shape
    px, py = uv[:, 0] * w - 0.5, uv[:, 1] * h - 0.5
    x0, y0 = np.floor(px).astype(np.int64), np.floor(py).astype(np.int64)
    tx, ty = px - x0, py - y0
    at = lambda x, y: D[y % h, x % w]  # noqa: E731
    top = at(x0, y0) * (1 - tx) + at(x0 + 1, y0) * tx
    bottom = at(x0, y0 + 1) * (1 - tx) + at(x0 + 1, y0 + 1) * tx
    return top * (1 - ty) + bottom * ty


def edge_error_splitter(D: np.ndarray, uv0: np.ndarray, scale: float, tolerance: float):
    """``split_edges`` for :func:`midpoint_topology`: split an edge where the
    displaced edge, linear between its end points, is more than
    ``tolerance`` (world units) from scale * D at 1/4, 1/2 or 3/4 of its
    length (interior features narrower than that can be missed)."""
    state = {"uv": uv0, "levels": 0}

    def split(edges, parents):
        uv = state["uv"]
        for p in parents[state["levels"]:]:     # uvs of the vertices the last levels made
            uv = np.concatenate([uv, 0.5 * (uv[p[:, 0]] + uv[p[:, 1]])])
        state["uv"], state["levels"] = uv, len(parents)
        a, b = uv[edges[:, 0]], uv[edges[:, 1]]
        da, db = bilinear_host(D, a), bilinear_host(D, b)
        err = np.zeros(len(edges))
        for t in (0.25, 0.5, 0.75):
            err = np.maximum(err, np.abs(bilinear_host(D, a + t * (b - a)) - (da + t * (db - da))))
        return abs(scale) * err > tolerance
    return split


def _refine(values, parents, vec_type):
    """Vertex attributes of the subdivided mesh: each new vertex the mean of
    its two parents (linear interpolation along the edge)."""
    for pairs in parents:
        i = mi.UInt32(pairs[:, 0].astype(np.uint32))
        j = mi.UInt32(pairs[:, 1].astype(np.uint32))
        mids = 0.5 * (dr.gather(vec_type, values, i) + dr.gather(vec_type, values, j))
        values = _concat(vec_type, values, mids)
    return values


def _concat(vec_type, a, b):
    n = len(vec_type())
    return vec_type(*[dr.concat([a[k], b[k]]) for k in range(n)])


def sample_bilinear(texels: mi.TensorXf, uv):
    """D(u, v): bilinear interpolation of the (H, W) texels at ``uv``
    (mi.Point2f), texel (i, j) centred at (u, v) = ((j + 1/2)/W, (i + 1/2)/H),
    periodic in both directions. Differentiable in the texels."""
    h, w = int(texels.shape[0]), int(texels.shape[1])
    px = dr.fma(uv.x, float(w), -0.5)
    py = dr.fma(uv.y, float(h), -0.5)
    fx, fy = dr.floor(px), dr.floor(py)
    tx, ty = px - fx, py - fy
    ix, iy = mi.Int32(fx), mi.Int32(fy)
    def wrap(i, n):     # periodic texel index (Dr.Jit's % truncates like C)
        m = i % n
        return mi.UInt32(dr.select(m < 0, m + n, m))
    x0, x1 = wrap(ix, w), wrap(ix + 1, w)
    y0, y1 = wrap(iy, h), wrap(iy + 1, h)
    at = lambda x, y: dr.gather(mi.Float, texels.array, y * w + x)
    top = dr.lerp(at(x0, y0), at(x1, y0), tx)
    bottom = dr.lerp(at(x0, y1), at(x1, y1), tx)
    return dr.lerp(top, bottom, ty)


def _safe_normalize(v, fallback):
    sq = dr.squared_norm(v)
    ok = sq > 0.0
    return dr.select(ok, v * dr.rsqrt(dr.select(ok, sq, 1.0)), fallback)


def area_weighted_normals(positions, faces, groups, group_count: int):
    """Unit vertex normals: the sum of the cross products (twice the area
    times the unit normal) of the triangles around each vertex; vertices of
    one ``group`` (one point of the surface) share the sum."""
    p = [dr.gather(mi.Point3f, positions, faces[k]) for k in range(3)]
    face_n = dr.cross(p[1] - p[0], p[2] - p[0])
    acc = [dr.zeros(mi.Float, group_count) for _ in range(3)]
    for k in range(3):
        g = dr.gather(mi.UInt32, groups, faces[k])
        for c in range(3):
            dr.scatter_add(acc[c], face_n[c], g)
    return _safe_normalize(dr.gather(mi.Vector3f, mi.Vector3f(*acc), groups), mi.Vector3f(0.0, 0.0, 1.0))


def _weld_groups(points: np.ndarray, directions: np.ndarray):
    """(group id per vertex, group count): vertices whose positions round to
    the same point of a grid of _WELD times the mesh's size and whose
    displacement directions agree (creases, e.g. a cube's edges, stay sharp)."""
    size = float(np.max(np.ptp(points, axis=0))) or 1.0
    keys = np.concatenate([np.round((points - points.min(axis=0)) / (_WELD * size)),
                           np.round(directions * 1e3)], axis=1).astype(np.int64)
    _, groups = np.unique(keys, axis=0, return_inverse=True)
    return groups.ravel().astype(np.uint32), int(groups.max()) + 1


def _mesh_arrays(mesh):
    if not isinstance(mesh, mi.Mesh):
        raise ReliefError(f"{NAME}: mesh: expected an mi.Mesh (obj, ply, serialized, cube or one "
                          f"built with mi.Mesh), got {type(mesh).__name__}"
                          f"{' ' + mesh.class_name() if hasattr(mesh, 'class_name') else ''}")
    if not mesh.has_vertex_texcoords():
        raise ReliefError(f"{NAME}: mesh: expected vertex texture coordinates (uv), which D is "
                          "looked up at; the mesh has none")
    params = mi.traverse(mesh)
    if "vertex_positions" not in params:
        raise ReliefError(f"{NAME}: mesh: expected a mesh whose vertices mi.traverse exposes (obj, ply, "
                          f"serialized, cube or one built with mi.Mesh), got {mesh.class_name()}")
    P = dr.unravel(mi.Point3f, mi.Float(params["vertex_positions"]))
    F = dr.unravel(mi.Vector3u, mi.UInt32(params["faces"]))
    UV = dr.unravel(mi.Point2f, mi.Float(params["vertex_texcoords"]))
    N = dr.unravel(mi.Vector3f, mi.Float(params["vertex_normals"])) if mesh.has_vertex_normals() else None
    return P, F, UV, N


def displace(mesh, texels: mi.TensorXf, scale: float = 1.0, subdivisions: int = 0,
             tolerance: float | None = None):
    """The displaced mesh (see the module doc); ``texels`` is D as an
    ``mi.TensorXf`` of shape (H, W). Called by :func:`mitsuba_plugins.maps.displace`,
    which also accepts numpy arrays and bitmaps. With ``tolerance`` (world
    units), ``subdivisions`` is the deepest level and only edges whose
    displaced midpoints miss scale * D by more than it are split
    (:func:`edge_error_splitter`)."""
    if not (isinstance(subdivisions, (int, np.integer)) and 0 <= int(subdivisions) <= 8):
        raise ReliefError(f"{NAME}: subdivisions: expected an integer from 0 to 8, got {subdivisions!r}")
    if not np.isfinite(float(scale)):
        raise ReliefError(f"{NAME}: scale: expected a finite number, got {scale!r}")
    if tolerance is not None and not float(tolerance) > 0:
        raise ReliefError(f"{NAME}: tolerance: expected a length > 0 or None, got {tolerance!r}")
    P, F, UV, N_in = _mesh_arrays(mesh)
    V = dr.width(P)
    faces_np = np.array(dr.ravel(F)).reshape(-1, 3)
    if len(faces_np) == 0:
        raise ReliefError(f"{NAME}: mesh: expected triangles, got none")
    # Directions to displace along: the mesh's own normals, else area-weighted
    # face normals (vertices welded so that seams move together).
    if N_in is None:
        host = np.array(dr.ravel(P)).reshape(-1, 3)
        groups0, count0 = _weld_groups(host, np.zeros_like(host))
        N_in = area_weighted_normals(P, F, mi.UInt32(groups0), count0)
    splitter = None
    if tolerance is not None:
        splitter = edge_error_splitter(np.array(dr.detach(texels), np.float64),
                                       np.array(dr.ravel(UV), np.float64).reshape(-1, 2), float(scale),
                                       float(tolerance))
    faces_fine, parents = midpoint_topology(faces_np, V, int(subdivisions), splitter)
    P = _refine(P, parents, mi.Point3f)
    UV = _refine(UV, parents, mi.Point2f)
    N = _safe_normalize(_refine(N_in, parents, mi.Vector3f), mi.Vector3f(0.0, 0.0, 1.0))
    groups, count = _weld_groups(np.array(dr.ravel(P)).reshape(-1, 3), np.array(dr.ravel(N)).reshape(-1, 3))
    # Lecture: D = 0 is the largest inward, 1 the largest outward displacement, 0.5 none.
    height = mi.Float(float(scale)) * (sample_bilinear(texels, UV) - 0.5)
    P = dr.fma(N, height, P)
    F_fine = mi.Vector3u(*[mi.UInt32(faces_fine[:, k].astype(np.uint32)) for k in range(3)])
    N_out = area_weighted_normals(P, F_fine, mi.UInt32(groups), count)
    return _build_mesh(mesh, P, N_out, UV, faces_fine)


def _build_mesh(source, P, N, UV, faces):
    props = mi.Properties()
    if source.bsdf() is not None:
        props["bsdf"] = source.bsdf()
    name = f"{source.id() or 'mesh'}_displaced"
    out = mi.Mesh(name, dr.width(P), len(faces), props=props,
                  has_vertex_normals=True, has_vertex_texcoords=True)
    params = mi.traverse(out)
    params["vertex_positions"] = dr.ravel(P)
    params["vertex_normals"] = dr.ravel(N)
    params["vertex_texcoords"] = dr.ravel(UV)
    params["faces"] = mi.UInt32(faces.astype(np.uint32).ravel())
    params.update()
    return out
