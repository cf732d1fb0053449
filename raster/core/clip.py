"""Clipping triangles in camera space: the near and far planes of the sensor and
a guard band around the sample grid.

Mitsuba's camera rays start on the near plane (camera z = near) and end on
the far plane, so geometry in front of the near plane or behind the far plane
is invisible to Mitsuba; a triangle that crosses a plane is cut, not dropped
(Sutherland-Hodgman against one plane at a time: a triangle with one vertex
inside becomes one triangle, with two inside a quad = two triangles).  The
guard band (planes through the eye, ``GUARD`` samples outside the grid on every
side) only bounds the fixed-point coordinates of :mod:`raster.core.rasterize`; it
never cuts anything visible.

Watertightness: a point where an edge meets a plane is always computed from
the edge's inside vertex towards its outside vertex, so the two triangles
sharing that edge produce the bit-identical point, and the sub-triangles of a
cut keep the original winding.

Only triangles that straddle a plane go through the clipper (``dr.compress``);
triangles inside every plane pass unchanged, triangles entirely outside one
plane or with a non-finite vertex are dropped.
"""
from __future__ import annotations

import drjit as dr
import mitsuba as mi

# Samples of guard band on each side of the grid (see raster.core.rasterize.MAX_GRID).
GUARD = 8192


def planes(camera, grid_w: int, grid_h: int, c=None):
    """Camera-space half spaces a.p + d >= 0 as (ax, ay, az, d) tuples:
    near, far, then the guard band left/right/top/bottom."""
    c = c or camera.opaque()
    return [(0.0, 0.0, 1.0, -c["near"]), (0.0, 0.0, -1.0, c["far"])] + \
        border_planes(grid_w, grid_h, float(GUARD), c)


def border_planes(grid_w: int, grid_h: int, guard: float, c):
    """The sample grid widened by ``guard`` samples on each side, as camera-space
    half spaces (left, right, top, bottom); ``c``: the camera's opaque constants."""
    W, H, G = float(grid_w), float(grid_h), float(guard)
    # X = W (ax x/z + cx) >= -G  <=>  W ax x + (W cx + G) z >= 0 (z > 0 after the near plane)
    return [
        (W * c["ax"], 0.0, W * c["cx"] + G, 0.0),
        (-W * c["ax"], 0.0, (W + G) - W * c["cx"], 0.0),
        (0.0, H * c["ay"], H * c["cy"] + G, 0.0),
        (0.0, -H * c["ay"], (H + G) - H * c["cy"], 0.0),
    ]


def _dist(pl, p):
    a, b, cz, d = pl
    out = p[2] * cz + d
    if not (isinstance(a, float) and a == 0.0):
        out = out + p[0] * a
    if not (isinstance(b, float) and b == 0.0):
        out = out + p[1] * b
    return out


def _isect(u, du, w, dw):
    # From the inside vertex u towards the outside vertex w (order matters for watertightness).
    t = du / (du - dw)
    return [dr.fma(w[i] - u[i], t, u[i]) for i in range(len(u))]


def _sel3(k, a, b, c):
    return dr.select((k == 0), a, dr.select((k == 1), b, c))


def clip_to_plane(v0, v1, v2, tri, d, keep=None):
    """Triangles with corners ``v0, v1, v2`` (lists of components: x, y, z, and
    w for homogeneous corners) clipped to the half space where their corners'
    signed distances ``d`` = (d0, d1, d2) are >= 0: 0, 1 or 2 triangles each
    (none where ``keep`` is False), ids carried in ``tri``.  Returns the
    corners (component lists) and ids."""
    d0, d1, d2 = d
    i0, i1, i2 = d0 >= 0, d1 >= 0, d2 >= 0
    n_in = mi.UInt32(i0) + mi.UInt32(i1) + mi.UInt32(i2)
    # pivot: the lone inside vertex (1 in) or the lone outside vertex (2 in)
    one = (n_in == 1)
    piv = mi.UInt32(dr.select(one, dr.select(i0, 0, dr.select(i1, 1, 2)),
                              dr.select(~i0, 0, dr.select(~i1, 1, 2))))
    k1 = dr.select(piv == 2, 0, piv + 1)
    k2 = dr.select(piv == 0, 2, piv - 1)
    sel = lambda k: [_sel3(k, v0[i], v1[i], v2[i]) for i in range(len(v0))]
    p, q, r = sel(piv), sel(k1), sel(k2)
    dp, dq, dr_ = _sel3(piv, d0, d1, d2), _sel3(k1, d0, d1, d2), _sel3(k2, d0, d1, d2)
    pick = lambda m, a, b: [dr.select(m, a[i], b[i]) for i in range(len(a))]
    xq = pick(one, _isect(p, dp, q, dq), _isect(q, dq, p, dp))
    xr = pick(one, _isect(p, dp, r, dr_), _isect(r, dr_, p, dp))
    all_in = (n_in == 3)
    count = mi.UInt32(dr.select(all_in, 1, dr.select((n_in == 2), 2, dr.select(one, 1, 0))))
    if keep is not None:
        count = dr.select(keep, count, 0)
    # first output triangle
    a0 = pick(all_in, v0, pick(one, p, xq))
    a1 = pick(all_in, v1, pick(one, xq, q))
    a2 = pick(all_in, v2, pick(one, xr, r))
    # second output (two inside only): (xq, r, xr)
    off = dr.prefix_reduce(dr.ReduceOp.Add, count)      # exclusive
    dr.eval(off, count)
    n = dr.width(count)
    total = int(off[n - 1] + count[n - 1]) if n else 0
    # every slot is written below (a triangle's pieces fill [off, off + count))
    outs = [[dr.empty(mi.Float, total) for _ in v0] for _ in range(3)]
    otri = dr.empty(mi.UInt32, total)
    if total == 0:
        return outs[0], outs[1], outs[2], otri
    m1 = count > 0
    for o, val in zip(outs, (a0, a1, a2)):
        for i in range(len(v0)):
            dr.scatter(o[i], val[i], off, m1)
    dr.scatter(otri, tri, off, m1)
    m2 = (count == 2)
    for o, val in zip(outs, (xq, r, xr)):
        for i in range(len(v0)):
            dr.scatter(o[i], val[i], off + 1, m2)
    dr.scatter(otri, tri, off + 1, m2)
    return outs[0], outs[1], outs[2], otri


def _clip_one_plane(v0, v1, v2, tri, pl):
    corners = [[v[i] for i in range(3)] for v in (v0, v1, v2)]
    o0, o1, o2, otri = clip_to_plane(*corners, tri, [_dist(pl, v) for v in (v0, v1, v2)])
    return mi.Point3f(*o0), mi.Point3f(*o1), mi.Point3f(*o2), otri


def clip(v0, v1, v2, tri, camera, grid_w: int, grid_h: int, c=None):
    """Clip camera-space triangles (corners ``v0, v1, v2``, ids ``tri``) against
    :func:`planes`.  Returns the corners and ids of the resulting triangles
    (ids repeat for the pieces of a cut triangle)."""
    pls = planes(camera, grid_w, grid_h, c)
    finite = dr.isfinite(v0[0]) & dr.isfinite(v0[1]) & dr.isfinite(v0[2]) & \
        dr.isfinite(v1[0]) & dr.isfinite(v1[1]) & dr.isfinite(v1[2]) & \
        dr.isfinite(v2[0]) & dr.isfinite(v2[1]) & dr.isfinite(v2[2])
    inside_all = mi.Bool(finite)
    outside_any = ~finite
    for pl in pls:
        d0, d1, d2 = _dist(pl, v0), _dist(pl, v1), _dist(pl, v2)
        inside_all &= (d0 >= 0) & (d1 >= 0) & (d2 >= 0)
        outside_any |= (d0 < 0) & (d1 < 0) & (d2 < 0)
    straddle = ~inside_all & ~outside_any
    # both counts from the classification kernel itself: one read-back
    counts = dr.zeros(mi.UInt32, 2)
    dr.scatter_reduce(dr.ReduceOp.Add, counts, 1, 0, inside_all)
    dr.scatter_reduce(dr.ReduceOp.Add, counts, 1, 1, straddle)
    dr.eval(inside_all, straddle, counts)
    n_in, n_cut = (int(x) for x in counts.numpy())
    if n_cut == 0 and n_in == dr.width(tri):
        return v0, v1, v2, tri                   # every triangle inside: nothing to compact
    keep = dr.compress(inside_all)
    g = lambda a, idx: dr.gather(type(a), a, idx)
    k0, k1, k2, kt = g(v0, keep), g(v1, keep), g(v2, keep), g(tri, keep)
    if n_cut == 0:
        return k0, k1, k2, kt
    cut = dr.compress(straddle)
    c0, c1, c2, ct = g(v0, cut), g(v1, cut), g(v2, cut), g(tri, cut)
    for pl in pls:
        if dr.width(ct) == 0:
            break
        c0, c1, c2, ct = _clip_one_plane(c0, c1, c2, ct, pl)
    # dr.concat refuses an empty operand: nothing kept whole, or nothing left of the cut ones
    if dr.width(kt) == 0:
        return c0, c1, c2, ct
    if dr.width(ct) == 0:
        return k0, k1, k2, kt
    cat = lambda a, b: type(a)(*[dr.concat([a[i], b[i]]) for i in range(3)])
    return cat(k0, c0), cat(k1, c1), cat(k2, c2), dr.concat([kt, ct])
