"""Rasterizing triangles given in homogeneous camera coordinates (x, y, z, w),
some of them at infinity (w = 0): GL's infinite projection / depth clamp, for
shadow volumes extruded to infinity and for the light views of shadow maps.

Triangles are clipped here against the near plane and the rasterizer's guard
band (there is no far plane); every clipped or infinite vertex is then
replaced by a finite point on the same eye ray, which projects identically,
and each triangle keeps the depth plane it is given.  Vertices that are not
clipped keep their exact camera coordinates, so a triangle shared with the
depth pass covers exactly the samples it covers there.
"""
from __future__ import annotations

from dataclasses import replace

import drjit as dr
import mitsuba as mi
import numpy as np

from . import clip as _clip
from . import rasterize


def to_camera_h(camera, p, w, c):
    """World (p, w) -> camera-space (x, y, z, w): points translate, directions don't."""
    R, o = c["R"], c["o"]
    d = [p[i] - o[i] * w for i in range(3)]
    cam = [R[0][j] * d[0] + R[1][j] * d[1] + R[2][j] * d[2] for j in range(3)]
    return cam[0], cam[1], cam[2], w


def clip_planes(camera, target, c):
    """Near plane and guard band as (a, b, c, d) on homogeneous camera (x, y, z, w),
    a little inside the rasterizer's own (raster.core.clip.planes), so that every
    clipped triangle passes its clipper untouched; no far plane: volumes reach
    infinity."""
    near = c["near"] * (1.0 + 1e-4) + 1e-7
    return [(0.0, 0.0, 1.0, -near)] + _clip.border_planes(target.grid_w, target.grid_h, _clip.GUARD - 64, c)


def all_finite(h):
    """Bool per triangle: every homogeneous coordinate of its corners ``h`` is finite."""
    ok = mi.Bool(True)
    for v in h:
        for x in v:
            ok &= dr.isfinite(x)
    return ok


def plane_distance_h(pl, v):
    a, b, cz, d = pl
    out = v[2] * cz
    if not (isinstance(d, float) and d == 0.0):
        out = out + v[3] * d
    if not (isinstance(a, float) and a == 0.0):
        out = out + v[0] * a
    if not (isinstance(b, float) and b == 0.0):
        out = out + v[1] * b
    return out


def clip_plane_h(v0, v1, v2, tri, pl, keep=None):
    """Triangles (homogeneous corners) clipped to the half space ``pl`` >= 0:
    0, 1 or 2 triangles each (``keep`` False: none), ids carried in ``tri``
    (:func:`raster.core.clip.clip_to_plane`)."""
    return _clip.clip_to_plane(v0, v1, v2, tri, [plane_distance_h(pl, v) for v in (v0, v1, v2)], keep)


def cuts_near_rectangle(h, camera, target, c, near, finite):
    """Does some triangle's intersection with the near plane cross the part of
    it the sample grid sees (one sample of margin)?  Liang-Barsky on the
    segment where each triangle meets the plane, in sample coordinates."""
    d = [plane_distance_h(near, v) for v in h]
    pts, got = [], []
    for i, j in ((0, 1), (1, 2), (2, 0)):
        cross = ((d[i] < 0) != (d[j] < 0)) & finite
        t = d[i] / (d[i] - d[j])
        q = [dr.fma(h[j][k] - h[i][k], t, h[i][k]) for k in range(4)]
        # on the near plane z = near w: x / z = x / (near w)
        inv = dr.rcp(q[2])
        X = target.grid_w * (c["ax"] * q[0] * inv + c["cx"])
        Y = target.grid_h * (c["ay"] * q[1] * inv + c["cy"])
        pts.append((X, Y))
        got.append(cross)
    # the two crossing edges' points (a triangle crosses on two edges or none)
    first = [dr.select(got[0], pts[0][k], pts[1][k]) for k in range(2)]
    second = [dr.select(got[2], pts[2][k], pts[1][k]) for k in range(2)]
    any_cross = got[0] | got[1] | got[2]
    x0, y0 = first
    dx, dy = second[0] - x0, second[1] - y0
    lo_t, hi_t = mi.Float(0.0), mi.Float(1.0)
    ok = any_cross & dr.isfinite(x0) & dr.isfinite(y0) & dr.isfinite(dx) & dr.isfinite(dy)
    for pk, qk in ((-dx, x0 + 1.0), (dx, target.grid_w + 1.0 - x0),
                   (-dy, y0 + 1.0), (dy, target.grid_h + 1.0 - y0)):
        r = qk / pk
        ok &= ~((pk == 0) & (qk < 0))
        lo_t = dr.select(pk < 0, dr.maximum(lo_t, r), lo_t)
        hi_t = dr.select(pk > 0, dr.minimum(hi_t, r), hi_t)
    ok &= lo_t <= hi_t
    # a non-finite intersection (a vertex exactly on the plane at infinity): be safe
    unsure = any_cross & ~(dr.isfinite(x0) & dr.isfinite(y0) & dr.isfinite(dx) & dr.isfinite(dy))
    return bool(dr.any(ok | unsure)[0])


def _proxy(v, zq):
    """A finite camera-space point on the eye ray of homogeneous v (z > 0)."""
    s = zq / v[2]
    return mi.Point3f(v[0] * s, v[1] * s, dr.full(mi.Float, zq, dr.width(s)))


def rasterize_homogeneous(h, planes, camera, target, c=None, depth_offset=None, extra_planes=(),
                          hiz=None, materialize: bool = True, drop_facing=None, chunk: int = 1):
    """Fragments of triangles with homogeneous camera-space corners ``h`` (three
    lists [x, y, z, w], w = 1 for points, 0 for directions), each with its depth
    plane ``planes`` (:func:`raster.core.rasterize.depth_planes`) and optional
    ``depth_offset`` (UInt32 ULPs); fragment ids index the input triangles.
    Clipped here against the near plane and the guard band (no far plane), so
    the rasterizer's own clipper finds every triangle inside.
    ``extra_planes``: more (a, b, c, d) half spaces to clip against;
    ``hiz``: see :func:`raster.core.rasterize.fragments` (for passes that count
    depth-passing fragments only); ``materialize``, ``drop_facing`` (per
    input triangle), ``chunk``: see :func:`raster.core.rasterize.fragments_clipped`."""
    c = c or camera.opaque()
    n = dr.width(h[0][0])
    if n == 0:
        return rasterize.empty_fragments()
    pa, pb, pe = planes
    pls = clip_planes(camera, target, c) + list(extra_planes)
    finite = all_finite(h)
    # Per triangle: dropped (outside some plane, or not finite); per plane, does
    # it straddle it; two more counters: a kept finite corner beyond the
    # rasterizer's far plane (1e30, see _identity_camera), which would need its
    # clipper, and the dropped triangles.  One kernel and one read-back for all.
    drop = ~finite
    hits = dr.zeros(mi.UInt32, len(pls) + 2)
    for j, pl in enumerate(pls):
        d = [plane_distance_h(pl, v) for v in h]
        inside = (d[0] >= 0) & (d[1] >= 0) & (d[2] >= 0)
        outside = (d[0] < 0) & (d[1] < 0) & (d[2] < 0)
        drop |= outside
        dr.scatter_reduce(dr.ReduceOp.Add, hits, mi.UInt32(1), j, ~inside & ~outside & finite)
    far = mi.Bool(False)
    for v in h:
        far |= (v[3] > 0) & ~(v[2] <= _FAR * (1.0 - 1e-6))
    dr.scatter_reduce(dr.ReduceOp.Add, hits, mi.UInt32(1), len(pls), far & ~drop)
    dr.scatter_reduce(dr.ReduceOp.Add, hits, mi.UInt32(1), len(pls) + 1, drop)
    dr.eval(drop, pa, pb, pe)
    counts = hits.numpy()
    counts, n_drop = counts[:-1], int(counts[-1])
    crossed = [pl for pl, k in zip(pls, counts[:-1]) if k > 0]
    tri = dr.arange(mi.UInt32, n)
    if crossed:
        # every triangle through the first crossed plane (the dropped ones yield
        # nothing), the survivors through the next ones
        v = h
        for pl in crossed:
            v0, v1, v2, tri = clip_plane_h(v[0], v[1], v[2], tri, pl, keep=~drop if v is h else None)
            v = [v0, v1, v2]
            if dr.width(tri) == 0:
                return rasterize.empty_fragments()
    elif n_drop == 0:
        v = h                                    # every triangle kept whole
    else:
        tri = dr.compress(~drop)
        if dr.width(tri) == 0:
            return rasterize.empty_fragments()
        v = [[dr.gather(mi.Float, x, tri) for x in vk] for vk in h]
    zq = max(2.0 * camera.near, 1.0)
    # unclipped finite corners keep the depth pass's exact camera coordinates
    Q = [dr.select(vk[3] == 1.0, mi.Point3f(vk[0], vk[1], vk[2]), _proxy(vk, zq)) for vk in v]
    cam_id = _identity_camera(camera)
    # planes and offsets go by position in the rasterizer's input; fragments report our ids
    planes = tuple(dr.gather(mi.Float, x, tri) for x in (pa, pb, pe))
    offsets = None if depth_offset is None else dr.gather(mi.UInt32, depth_offset, tri)
    facing = None if drop_facing is None else dr.gather(mi.Int32, drop_facing, tri)
    if counts[-1] == 0:
        # every corner is inside the rasterizer's planes (ours lie inside them)
        return rasterize.fragments_clipped(Q[0], Q[1], Q[2], cam_id, target, tri=tri, planes=planes,
                                           depth_offset=offsets, c=cam_id.opaque(), hiz=hiz,
                                           materialize=materialize, drop_facing=facing, chunk=chunk)
    return rasterize.fragments(Q[0], Q[1], Q[2], cam_id, target, tri=tri, planes=planes,
                               depth_offset=offsets, c=cam_id.opaque(), hiz=hiz, drop_facing=facing)


_FAR = 1e30


def _identity_camera(camera):
    # camera space in, no far plane: volumes reach infinity (GL's infinite projection)
    return replace(camera, to_world=np.eye(4), far=_FAR)


