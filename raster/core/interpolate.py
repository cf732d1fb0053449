"""Perspective-correct attributes at the visible samples (deferred shading input).

For a sample at grid position (X, Y) covered by triangle (p0, p1, p2), the
perspective-correct barycentrics are those of the 3D point where the sample's
view ray meets the triangle's plane: screen-space barycentrics divided by
each vertex's w and renormalised (b_i = (e_i / w_i) / sum_j e_j / w_j) give
exactly that point.  We compute them in world space from the ray
(Moller-Trumbore), which also gives the distance along the ray; both use the
*original* triangle, so clipped pieces interpolate like the whole.

Attributes follow Mitsuba's mesh conventions (``Mesh::compute_surface_interaction``):
geometric normal ``normalize((p1 - p0) x (p2 - p0))``, shading normal the
normalized interpolated vertex normal (the geometric one for flat meshes),
both negated by ``flip_normals``; uv interpolated; ``dp_du, dp_dv`` from the uv
edges (a frame around the normal when the uv triangle is degenerate).

Spheres and disks are refined analytically per sample: the exact ray-sphere
hit (root nearest to the polygon's), its normal and Mitsuba's uv
(phi/2pi, theta/pi); for disks uv = (r, phi/2pi).  Their depth, normals and
uv therefore match Mitsuba's ray tracer, not the tessellation.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import drjit as dr
import mitsuba as mi

from .scene import CYLINDER, DISK, SPHERE
from ..surface.tangent import safe_normalize


@dataclass
class GBuffer:
    """Per-sample surface attributes (world space).

    ========== ===============================================================
    ``valid``  Bool: a triangle covers the sample
    ``tri``    UInt32 triangle id; ``part``: UInt32 part id (SceneData tables)
    ``o, d``   eye position and unit view direction of the sample's ray
    ``t``      distance from the eye along ``d`` (inf where not valid)
    ``p``      position; ``ng``: geometric normal; ``n``: shading normal
    ``uv``     texture coordinates; ``dp_du``, ``dp_dv``: position derivatives
    ``bary``   (b1, b2) perspective-correct barycentrics (b0 = 1 - b1 - b2)
    ``duv_dx`` uv change per pixel step in x (``duv_dy``: in y), if asked for
    ========== ===============================================================
    """
    valid: mi.Bool
    tri: mi.UInt32
    part: mi.UInt32
    o: mi.Point3f
    d: mi.Vector3f
    t: mi.Float
    p: mi.Point3f
    ng: mi.Vector3f
    n: mi.Vector3f
    uv: mi.Point2f
    dp_du: mi.Vector3f
    dp_dv: mi.Vector3f
    bary: mi.Point2f
    duv_dx: object = None
    duv_dy: object = None


def _coordinate_system(n):
    # Duff et al. 2017, "Building an orthonormal basis, revisited" (Mitsuba's coordinate_system)
    sign = dr.copysign(1.0, n.z)
    a = -dr.rcp(sign + n.z)
    b = n.x * n.y * a
    return (mi.Vector3f(dr.fma(n.x * n.x * a, sign, 1.0), b * sign, -n.x * sign),
            mi.Vector3f(b, dr.fma(n.y * n.y, a, sign), -n.y))


def _xform(M, v, w):
    """Row-major 4x4 (mi.Matrix4f) times (v, w)."""
    return mi.Vector3f(*[M[i][0] * v[0] + M[i][1] * v[1] + M[i][2] * v[2] + M[i][3] * w for i in range(3)])


def _xform_normal(Minv, v):
    # normals transform by the inverse transpose: (M^-1)^T v
    return mi.Vector3f(*[Minv[0][i] * v[0] + Minv[1][i] * v[1] + Minv[2][i] * v[2] for i in range(3)])


# Per-triangle table for the G-buffer (_triangle_table): _ROWS packets of 4 floats,
# (p0, part bits), (p1 - p0, flag bits), (p2 - p0, 0), the three vertex normals.
_ROWS = 6
_SMOOTH, _FLIP, _HAS_UV, _KIND_SHIFT = 1, 2, 4, 8


def _triangle_table(data):
    """(flat Float table, whether any part has uv), cached on ``data`` while its
    arrays stay the same; None (gather per vertex) when they carry gradients."""
    P, N = data.positions, data.normals
    if dr.grad_enabled(P) or dr.grad_enabled(N):
        return None
    src = (P.x, P.y, P.z, N.x, N.y, N.z, *data.faces, data.face_part, data.part_smooth,
           data.part_flip, data.part_has_uv, data.part_kind)
    key = tuple(a.index for a in src)
    cached = getattr(data, "_triangle_table_cache", None)
    if cached is not None and cached[0] == key:
        return cached[2]
    f0, f1, f2 = data.faces
    T = dr.width(f0)
    part = data.face_part
    p0, p1, p2 = (dr.gather(mi.Point3f, P, f) for f in (f0, f1, f2))
    flags = dr.select(dr.gather(mi.Bool, data.part_smooth, part), _SMOOTH, 0) | \
        dr.select(dr.gather(mi.Bool, data.part_flip, part), _FLIP, 0) | \
        dr.select(dr.gather(mi.Bool, data.part_has_uv, part), _HAS_UV, 0) | \
        (dr.gather(mi.UInt32, data.part_kind, part) << _KIND_SHIFT)
    flags = mi.UInt32(flags)
    bits = lambda u: dr.reinterpret_array(mi.Float, u)
    rows = [(p0, bits(part)), (p1 - p0, bits(flags)), (p2 - p0, mi.Float(0))] + \
        [(dr.gather(mi.Vector3f, N, f), mi.Float(0)) for f in (f0, f1, f2)]
    flat = dr.zeros(mi.Float, T * _ROWS * 4)
    base = dr.arange(mi.UInt32, T) * (_ROWS * 4)
    for k, (v, w) in enumerate(rows):
        for j, comp in enumerate((v[0], v[1], v[2], w)):
            dr.scatter(flat, comp, base + (4 * k + j))
    dr.eval(flat)
    table = (flat, bool(dr.any(data.part_has_uv)) if len(data.parts) else False)
    data._triangle_table_cache = (key, src, table)
    return table


def _surface_duv(o, dn, p, n, dp_du, dp_dv):
    """uv offset of the neighbouring ray (``o``, direction ``dn``) where it meets
    the tangent plane at ``p``: least squares of dp = dp_du du + dp_dv dv
    (pbrt-v4, SurfaceInteraction::ComputeDifferentials)."""
    tn = dr.dot(p - o, n) * dr.rcp(dr.dot(dn, n))
    dp = dr.fma(dn, tn, o) - p
    a, b, c = dr.squared_norm(dp_du), dr.dot(dp_du, dp_dv), dr.squared_norm(dp_dv)
    r, q = dr.dot(dp, dp_du), dr.dot(dp, dp_dv)
    det = a * c - b * b
    inv = dr.rcp(dr.select(det != 0, det, 1.0))
    duv = mi.Point2f((c * r - b * q) * inv, (a * q - b * r) * inv)
    return dr.select((det != 0) & dr.isfinite(duv.x + duv.y), duv, 0.0)


def gbuffer(data, valid, tri, o, d, fallback_t=None, differentials=None, near_t=None) -> GBuffer:
    """Attributes of triangle ``tri`` (UInt32 per sample, ``valid`` mask) along
    rays (``o``, unit ``d``), which start at distance ``near_t`` (the near plane; None: 0).  ``differentials``: (ddx, ddy), offsets such that
    ``d + ddx`` points along the ray one pixel to the right (any length), for
    ``duv_dx``/``duv_dy`` (texture level of detail)."""
    if data.triangle_count == 0:
        n = dr.width(valid)
        z3, z2 = dr.zeros(mi.Vector3f, n), dr.zeros(mi.Point2f, n)
        return GBuffer(valid=mi.Bool(valid), tri=tri, part=dr.zeros(mi.UInt32, n), o=o, d=d,
                       t=dr.full(mi.Float, dr.inf, n), p=mi.Point3f(o), ng=z3, n=z3, uv=z2,
                       dp_du=z3, dp_dv=z3, bary=z2)
    i0 = dr.gather(mi.UInt32, data.faces[0], tri, valid)
    i1 = dr.gather(mi.UInt32, data.faces[1], tri, valid)
    i2 = dr.gather(mi.UInt32, data.faces[2], tri, valid)
    table = _triangle_table(data)
    if table is None:
        part = dr.gather(mi.UInt32, data.face_part, tri, valid)
        P = data.positions
        p0 = dr.gather(mi.Point3f, P, i0, valid)
        p1 = dr.gather(mi.Point3f, P, i1, valid)
        p2 = dr.gather(mi.Point3f, P, i2, valid)
        e1, e2 = p1 - p0, p2 - p0
        flip = dr.gather(mi.Bool, data.part_flip, part, valid)
        smooth = dr.gather(mi.Bool, data.part_smooth, part, valid)
        kind = dr.gather(mi.UInt32, data.part_kind, part, valid)
        N = data.normals
        n0 = dr.gather(mi.Vector3f, N, i0, valid & smooth)
        n1 = dr.gather(mi.Vector3f, N, i1, valid & smooth)
        n2 = dr.gather(mi.Vector3f, N, i2, valid & smooth)
        has_uv = valid & dr.gather(mi.Bool, data.part_has_uv, part, valid)
        any_uv = True
    else:
        flat, any_uv = table
        # Packet gathers of 4 contiguous floats per triangle (one load each
        # instead of 3 + 1 gathers): a lane masked off reads zeros, as before.
        rows = [dr.gather(mi.Vector4f, flat, tri * _ROWS + k, valid) for k in range(3)]
        part = dr.reinterpret_array(mi.UInt32, rows[0].w)
        flags = dr.reinterpret_array(mi.UInt32, rows[1].w)
        p0 = mi.Point3f(rows[0].x, rows[0].y, rows[0].z)
        e1 = mi.Vector3f(rows[1].x, rows[1].y, rows[1].z)
        e2 = mi.Vector3f(rows[2].x, rows[2].y, rows[2].z)
        flip = (flags & _FLIP) != 0
        smooth = (flags & _SMOOTH) != 0
        has_uv = (flags & _HAS_UV) != 0
        kind = flags >> _KIND_SHIFT
        n0, n1, n2 = [mi.Vector3f(r.x, r.y, r.z) for r in
                      (dr.gather(mi.Vector4f, flat, tri * _ROWS + k, valid & smooth) for k in range(3, 6))]
    # Moller-Trumbore: barycentrics and distance of the ray/plane hit
    pv = dr.cross(d, e2)
    det = dr.dot(e1, pv)
    ok = valid & (det != 0) & dr.isfinite(det)
    inv = dr.rcp(dr.select(ok, det, 1.0))
    tv = o - p0
    b1 = dr.dot(tv, pv) * inv
    qv = dr.cross(tv, e1)
    b2 = dr.dot(d, qv) * inv
    t = dr.dot(e2, qv) * inv
    b1 = dr.select(ok, b1, 1.0 / 3.0)
    b2 = dr.select(ok, b2, 1.0 / 3.0)
    if fallback_t is not None:
        t = dr.select(ok, t, fallback_t)
    b0 = 1.0 - b1 - b2

    ng = safe_normalize(dr.cross(e1, e2), -d)
    ns = b0 * n0 + b1 * n1 + b2 * n2
    ns = dr.select(smooth, safe_normalize(ns, ng), ng)
    UV = data.uvs
    # Masked gathers: parts without uv read nothing.
    if any_uv:
        uv0 = dr.gather(mi.Point2f, UV, i0, has_uv)
        uv1 = dr.gather(mi.Point2f, UV, i1, has_uv)
        uv2 = dr.gather(mi.Point2f, UV, i2, has_uv)
    else:   # what those gathers would read
        uv0 = uv1 = uv2 = dr.zeros(mi.Point2f, dr.width(valid))
    # A mesh without texture coordinates: Mitsuba's uv are the barycentrics
    # (b1, b2), and then dp/du, dp/dv the edges p1 - p0, p2 - p0
    uv1 = dr.select(has_uv, uv1, mi.Point2f(1.0, 0.0))
    uv2 = dr.select(has_uv, uv2, mi.Point2f(0.0, 1.0))
    uv = b0 * uv0 + b1 * uv1 + b2 * uv2
    du0, du1 = uv1 - uv0, uv2 - uv0
    uvdet = du0.x * du1.y - du0.y * du1.x
    uvok = (uvdet != 0) & dr.isfinite(uvdet)
    uinv = dr.rcp(dr.select(uvok, uvdet, 1.0))
    dp_du = (du1.y * e1 - du0.y * e2) * uinv
    dp_dv = (-du1.x * e1 + du0.x * e2) * uinv
    s_cs, t_cs = _coordinate_system(ng)
    uvok &= dr.isfinite(dr.squared_norm(dp_du) + dr.squared_norm(dp_dv))
    dp_du = dr.select(uvok, dp_du, s_cs)
    dp_dv = dr.select(uvok, dp_dv, t_cs)
    p = dr.fma(d, t, o)

    duv_dx = duv_dy = None
    if differentials is not None:
        # Barycentrics of the neighbouring pixels' rays in the same plane.
        def uv_at(dn):
            pv_ = dr.cross(dn, e2)
            inv_ = dr.rcp(dr.dot(e1, pv_))
            c1, c2 = dr.dot(tv, pv_) * inv_, dr.dot(dn, qv) * inv_
            return (1.0 - c1 - c2) * uv0 + c1 * uv1 + c2 * uv2
        duv_dx = uv_at(d + differentials[0]) - uv
        duv_dy = uv_at(d + differentials[1]) - uv
        ok_d = ok & dr.isfinite(duv_dx.x + duv_dx.y + duv_dy.x + duv_dy.y)
        duv_dx = dr.select(ok_d, duv_dx, 0.0)
        duv_dy = dr.select(ok_d, duv_dy, 0.0)

    # -- analytic refinement of spheres and disks --------------------------------
    analytic = valid & (kind != 0)
    if any(p.kind != 0 for p in data.parts):
        M = dr.gather(mi.Matrix4f, data.part_to_object, part, analytic)
        Mw = dr.gather(mi.Matrix4f, data.part_to_world, part, analytic)
        ol = _xform(M, o, 1.0)
        dl = _xform(M, d, 0.0)
        is_sphere = analytic & (kind == SPHERE)
        is_disk = analytic & (kind == DISK)
        is_cyl = analytic & (kind == CYLINDER)
        # |ol + s dl|^2 = 1 (object-space unit sphere; s is the world distance since d is unit);
        # the cylinder: the same in x, y only
        # in double precision: near grazing incidence B^2 - A C cancels, and in
        # single precision the depth was 1.6e-5 off where Mitsuba's is 2e-7
        F64 = mi.Float64
        zc = dr.select(is_cyl, 0.0, 1.0)
        ox, oy, oz = F64(ol.x), F64(ol.y), F64(ol.z) * F64(zc)
        dx, dy, dz = F64(dl.x), F64(dl.y), F64(dl.z)
        A = dx * dx + dy * dy + dz * dz * F64(zc)
        B = ox * dx + oy * dy + oz * dz
        Cc = ox * ox + oy * oy + oz * F64(ol.z) - 1.0
        sq = dr.sqrt(dr.maximum(B * B - A * Cc, 0.0))
        # the root away from -B by rounding-free addition (Numerical Recipes 5.6: q = -(B + sign(B) sq))
        q = -(B + dr.copysign(sq, B))
        near_far = (q / A, Cc / q)
        r1, r2 = dr.minimum(*near_far), dr.maximum(*near_far)
        ok_q = (A > 0) & (q != 0)
        s1 = mi.Float(dr.select(ok_q, r1, (-B - sq) / dr.select(A > 0, A, 1.0)))
        s2 = mi.Float(dr.select(ok_q, r2, (-B + sq) / dr.select(A > 0, A, 1.0)))
        # The tessellation is wound outwards: a ray entering through a triangle's
        # front takes the near root, one leaving through its back the far root.
        # A to_world of negative determinant (a mirrored scene) winds it inwards.
        entering = (dr.dot(dr.cross(e1, e2), d) < 0) ^ (dr.det(Mw) < 0)
        s = dr.select(entering, s1, s2)
        # An open cylinder near its rims: the polygon and the true wall disagree
        # about which wall a ray meets; take the first root within the wall's
        # height past the near plane, as Mitsuba's cylinder does.
        z1, z2 = dl.z * s1 + ol.z, dl.z * s2 + ol.z
        on_wall1 = (z1 >= 0.0) & (z1 <= 1.0) & (s1 >= (0.0 if near_t is None else near_t))
        on_wall2 = (z2 >= 0.0) & (z2 <= 1.0)
        s = dr.select(is_cyl & on_wall1, s1, dr.select(is_cyl & on_wall2, s2, s))
        s = dr.select(dr.isfinite(s), s, t)
        t = dr.select(is_sphere | is_cyl, s, t)
        # a disk: its plane z = 0 in double precision (the polygon's plane in world
        # space, in single precision, was 1.3e-5 off at 3 degrees' incidence)
        s_disk = mi.Float(-F64(ol.z) / dz)
        t = dr.select(is_disk & dr.isfinite(s_disk) & (dz != 0), s_disk, t)
        p = dr.fma(d, t, o)
        local = dr.select(is_sphere | is_cyl, dr.fma(dl, t, ol), _xform(M, p, 1.0))
        # Mitsuba's sphere: phi = atan2(y, x) in [0, 2 pi), theta from +z.
        phi = dr.atan2(local.y, local.x)
        phi = dr.select(phi < 0, phi + 2 * math.pi, phi)
        r_xy = dr.sqrt(dr.fma(local.x, local.x, local.y * local.y))
        theta = dr.atan2(r_xy, local.z)
        sph_n = safe_normalize(_xform_normal(M, local), ns)
        sp, cp = dr.sincos(phi)
        sph_du = _xform(Mw, mi.Vector3f(-local.y, local.x, 0.0) * (2 * math.pi), 0.0)
        sph_dv = _xform(Mw, mi.Vector3f(local.z * cp, local.z * sp, -dr.sin(theta)) * math.pi, 0.0)
        disk_du = _xform(Mw, mi.Vector3f(cp, sp, 0.0), 0.0)
        disk_dv = _xform(Mw, mi.Vector3f(-local.y, local.x, 0.0) * (2 * math.pi), 0.0)
        uv = dr.select(is_sphere, mi.Point2f(phi * (0.5 / math.pi), theta * (1.0 / math.pi)), uv)
        uv = dr.select(is_disk, mi.Point2f(r_xy, phi * (0.5 / math.pi)), uv)
        ns = dr.select(is_sphere, sph_n, ns)
        ng = dr.select(is_sphere, sph_n, ng)
        disk_n = safe_normalize(_xform_normal(M, mi.Vector3f(0, 0, 1)), ng)
        ns = dr.select(is_disk, disk_n, ns)
        ng = dr.select(is_disk, disk_n, ng)
        dp_du = dr.select(is_sphere, sph_du, dr.select(is_disk, disk_du, dp_du))
        dp_dv = dr.select(is_sphere, sph_dv, dr.select(is_disk, disk_dv, dp_dv))
        # Mitsuba's cylinder: u = phi / 2 pi, v = z, normal (x, y, 0)
        cyl_n = safe_normalize(_xform_normal(M, mi.Vector3f(local.x, local.y, 0.0)), ns)
        uv = dr.select(is_cyl, mi.Point2f(phi * (0.5 / math.pi), local.z), uv)
        ns = dr.select(is_cyl, cyl_n, ns)
        ng = dr.select(is_cyl, cyl_n, ng)
        dp_du = dr.select(is_cyl, sph_du, dp_du)
        dp_dv = dr.select(is_cyl, _xform(Mw, mi.Vector3f(0.0, 0.0, 1.0), 0.0), dp_dv)
        if differentials is not None:
            # The tessellation's uv jump across seams and at the disk's centre
            # (its fan vertex has v = 0 in every triangle): take the analytic
            # shapes' uv differentials from their own dp/du, dp/dv instead
            analytic_uv = is_sphere | is_disk | is_cyl
            duv_dx = dr.select(analytic_uv, _surface_duv(o, d + differentials[0], p, ng, dp_du, dp_dv), duv_dx)
            duv_dy = dr.select(analytic_uv, _surface_duv(o, d + differentials[1], p, ng, dp_du, dp_dv), duv_dy)

    ng = dr.select(flip, -ng, ng)
    ns = dr.select(flip, -ns, ns)
    t = dr.select(valid, t, dr.inf)
    return GBuffer(valid=valid, tri=tri, part=part, o=o, d=d, t=t, p=p, ng=ng, n=ns, uv=uv,
                   dp_du=dp_du, dp_dv=dp_dv, bary=mi.Point2f(b1, b2),
                   duv_dx=duv_dx, duv_dy=duv_dy)
