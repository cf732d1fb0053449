"""Shadow maps: the lecture's "2 pass shadow generation with z-buffer".

1. A view from the light, keeping only its z-buffer (:func:`build`): the
   scene's triangles rasterized by :mod:`raster.core.rasterize` into a
   ``resolution^2`` depth map per view;
2. every visible point is transformed into the light's view, its texel looked
   up and its depth compared with the stored one (:func:`lookup`): lit where
   ``z_point - bias <= z_map``.

Views per light kind:

=============== ===========================================================
spot            one perspective map along the spot's axis, field of view
                twice its cutoff angle (plus a border for PCF)
directional     one orthographic map fitted to the scene's bounding box
                (projected onto the plane across the light), depth = distance
                along the light direction
point (others)  a cube map: six 90 degree perspective views (each widened
                by a border of texels so that PCF needs no neighbouring
                face), the face picked per point by
                :func:`mitsuba_plugins.envmap_convert.cube_face`; only faces that some
                visible point looks up are rendered
=============== ===========================================================

The orthographic view goes through the same perspective rasterizer: a point
at light-space (x, y, d) is handed over as (x s, y s, s) with s = 1/(C - d), a
projective map (planes stay planes) under which x/z = x, y/z = y and 1/z = C - d
is affine in the map, so the depth stored is exactly the orthographic one.

Bias (receiver side, in world units along the view's depth axis), the
constant + slope-scaled pair of ``glPolygonOffset``:
``bias + slope_bias * texel * slope`` with ``texel`` the world size of
one map texel at the point's depth and ``slope`` tan(theta), theta the angle
between the geometric normal and the light direction, or in a perspective
view the larger of that and the receiving plane's own change of camera z
per texel, |n_xy| / |n . (x/z, y/z, 1)| in the view's frame (off the view's
axis a plane facing the light still changes z across a texel); clamped at 10.  Too little:
*shadow acne* (surfaces shadow themselves); too much: *peter-panning*
(shadows detach from their casters).  ``back_faces``: only faces turned away
from the light are drawn into the map (``glCullFace(GL_FRONT)``): the stored
depth is the far side of closed occluders, which removes acne on lit
surfaces; open surfaces facing the light then cast no shadow.  ``pcf``:
percentage-closer filtering, the fraction of the ``pcf x pcf`` texels around
the point's texel that pass the comparison (1 = a hard lookup).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import drjit as dr
import mitsuba as mi
import numpy as np

from mitsuba_plugins import ReliefError

from mitsuba_plugins.envmap_convert import cube_face

from ..core import backface as _backface
from ..core import homogeneous as _h
from ..core import rasterize
from ..core.camera import Camera
from ..core.rasterize import Target
from ..core.scene import part_mask
from ..core.topology import scene_bounds


@dataclass
class Settings:
    """Shadow-map parameters.

    ============== ==============================================================
    ``resolution`` texels per side of each map (default 1024)
    ``bias``       constant depth bias in world units (default 1e-4 x scene radius
                   when None)
    ``slope_bias`` slope-scaled bias in texels (default 1.5)
    ``back_faces`` draw only faces turned away from the light (default False)
    ``pcf``        percentage-closer filter width in texels, odd (default 1: off)
    ============== ==============================================================
    """
    resolution: int = 1024
    bias: float | None = None
    slope_bias: float = 1.5
    back_faces: bool = False
    pcf: int = 1

    def check(self):
        r = self.resolution
        if not isinstance(r, (int, np.integer)) or not 1 <= r <= rasterize.MAX_GRID:
            raise ReliefError(f"raster.shadow_map: resolution: expected an integer in [1, "
                              f"{rasterize.MAX_GRID}], got {r!r}")
        if self.bias is not None and not (isinstance(self.bias, (int, float)) and self.bias >= 0):
            raise ReliefError(f"raster.shadow_map: bias: expected a number >= 0, got {self.bias!r}")
        if not (isinstance(self.slope_bias, (int, float)) and self.slope_bias >= 0):
            raise ReliefError(f"raster.shadow_map: slope_bias: expected a number >= 0, got {self.slope_bias!r}")
        if not isinstance(self.pcf, (int, np.integer)) or self.pcf < 1 or self.pcf % 2 == 0:
            raise ReliefError(f"raster.shadow_map: pcf: expected an odd integer >= 1, got {self.pcf!r}")


@dataclass
class Light:
    """What a map needs of a light: ``kind`` 'point', 'spot' or 'directional';
    ``position`` (point, spot), ``direction`` towards the light (directional),
    ``frame`` 3x3 columns (x, y, axis) and ``cutoff`` in radians (spot)."""
    kind: str
    position: np.ndarray | None = None
    direction: np.ndarray | None = None
    frame: np.ndarray | None = None
    cutoff: float | None = None


@dataclass
class View:
    camera: Camera
    ortho: tuple | None = None    # (origin, C) for the orthographic trick
    offset: int = 0               # first texel of this view's depth in ShadowMap.depth


@dataclass
class ShadowMap:
    """Depth maps of one light, resolution^2 texels per view: ``bits`` UInt32,
    the float bits the rasterizer stored (its camera z, +inf where empty);
    :attr:`depth` the depth they stand for."""
    light: Light
    views: list
    bits: mi.UInt32
    resolution: int
    bias: float
    faces: list = field(default_factory=list)   # cube: view index per face or -1

    @property
    def depth(self) -> mi.Float:
        """Float per texel: camera z, or the distance along the light for the
        orthographic view; +inf where empty."""
        n = self.resolution * self.resolution
        if not self.views:
            return dr.zeros(mi.Float, 0)
        return dr.concat([_texel_depth(self, v, dr.arange(mi.UInt32, n) + v.offset) for v in self.views]) \
            if len(self.views) > 1 else _texel_depth(self, self.views[0], dr.arange(mi.UInt32, n))


def _texel_depth(smap, view, texel, active=True):
    """Depth stored at ``texel`` of ``view`` (the map keeps the rasterizer's
    bits: converting on lookup costs no pass over the map)."""
    z = dr.reinterpret_array(mi.Float, dr.gather(mi.UInt32, smap.bits, texel, active))
    if view.ortho is not None:
        # the rasterizer's z is 1 / (C - d) (see the module docstring)
        z = dr.select(dr.isfinite(z), dr.opaque(mi.Float, float(view.ortho[2])) - dr.rcp(z), dr.inf)
    return z


def _radius(data):
    lo, hi = scene_bounds(data)
    return max(float(np.linalg.norm(hi - lo)) * 0.5, 1e-6)


def _frame(axis, up_hint=None):
    """Right-handed orthonormal columns (x, y, axis), like Mitsuba's look_at."""
    z = np.asarray(axis, np.float64)
    z = z / np.linalg.norm(z)
    up = np.array([0.0, 1.0, 0.0]) if up_hint is None else np.asarray(up_hint, np.float64)
    if abs(np.dot(up, z)) > 0.99:
        up = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 0.0, 1.0])
    x = np.cross(up, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z], 1)


def _camera(res, frame, origin, half_tan, near, far):
    M = np.eye(4)
    M[:3, :3] = frame
    M[:3, 3] = origin
    a = 1.0 / (2.0 * half_tan)
    return Camera(width=res, height=res, to_world=M, ax=a, ay=a, cx=0.5, cy=0.5, near=near, far=far)


def _border_tan(res, border):
    # a 90 degree face widened by `border` texels on each side
    return 1.0 + 2.0 * border / max(res - 2 * border, 1)


def _triangles(data, exclude_parts):
    P = data.positions
    v = [dr.gather(mi.Point3f, P, f) for f in data.faces]
    keep = None
    if exclude_parts:
        keep = ~dr.gather(mi.Bool, part_mask(data, exclude_parts), data.face_part)
    return v, keep


def _light_space(ortho, p):
    """Light-space (x, y, z) of world points ``p`` for the orthographic view
    ``ortho`` = (origin, frame columns, C): z along the light's travel."""
    origin, frame, _ = ortho
    d = [p[i] - dr.opaque(mi.Float, float(origin[i])) for i in range(3)]
    return [dr.fma(dr.opaque(mi.Float, float(frame[0, j])), d[0],
                   dr.fma(dr.opaque(mi.Float, float(frame[1, j])), d[1],
                          dr.opaque(mi.Float, float(frame[2, j])) * d[2])) for j in range(3)]


def _render_view(data, v, keep, camera, res, back_faces, ortho=None):
    target = Target(res, res, 1)
    c = camera.opaque()
    # the near plane enters the clipper as an opaque value too: a directional
    # light's view has its own (from the scene bounds along the light), and one
    # kernel must serve every light sample
    camera = camera.with_opaque_clip()
    # faces of closed meshes turned away from the light never hold the nearest
    # depth (raster.core.backface); with back_faces only those are drawn
    drop = None if back_faces else _backface.drop_facing(data, None if ortho is not None else camera)
    if ortho is not None:
        C = dr.opaque(mi.Float, float(ortho[2]))

        def proj(p):
            x, y, z = _light_space(ortho, p)
            s = dr.rcp(C - z)
            return mi.Point3f(x * s, y * s, s)
        v = [proj(p) for p in v]
    # clipped by the homogeneous clipper (near plane and guard band)
    pc = [camera.to_camera(q, c) for q in v]
    planes = rasterize.depth_planes(pc[0], pc[1], pc[2], camera, target, c)
    one = dr.full(mi.Float, 1.0, dr.width(pc[0][0]))
    # the stream stays symbolic, in chunks of consecutive samples: its one
    # consumer is the scatter below
    frags = _h.rasterize_homogeneous([[q[0], q[1], q[2], one] for q in pc], planes, camera, target, c,
                                      materialize=False, drop_facing=drop, chunk=rasterize.CHUNK)
    parts = rasterize.stream_parts(frags)
    # depth only: an atomic min of the float bits (positive floats order like
    # their bits), no triangle ids as the visibility buffer needs
    zb = dr.full(mi.UInt32, 0x7F800000, target.size)          # +inf
    for f, ok in parts:
        ok = ok & (f.depth > 0) & dr.isfinite(f.depth)
        if keep is not None:
            ok &= dr.gather(mi.Bool, keep, f.tri)
        if back_faces:
            ok &= ~f.front
        dr.scatter_reduce(dr.ReduceOp.Min, zb, dr.reinterpret_array(mi.UInt32, f.depth), f.sample, ok,
                          mode=rasterize.BUFFER_REDUCE)
    return zb


def build(data, light: Light, settings: Settings | None = None, *, exclude_parts=(), points=None,
          active=None) -> ShadowMap:
    """Render the depth map(s) of ``light``.  ``points`` (mi.Point3f, optional,
    masked by ``active``): the points that will be looked up; a cube map renders
    only the faces they use."""
    settings = settings or Settings()
    settings.check()
    res = int(settings.resolution)
    radius = _radius(data)
    bias = 1e-4 * radius if settings.bias is None else float(settings.bias)
    border = settings.pcf // 2 + 1
    v, keep = _triangles(data, exclude_parts)
    lo, hi = scene_bounds(data)
    views, depths, faces = [], [], []
    near = 1e-3 * radius
    far = 1e30
    if light.kind == "directional":
        axis = -np.asarray(light.direction, np.float64)          # light travels along +axis
        frame = _frame(axis)
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        origin = 0.5 * (lo + hi)
        local = (corners - origin) @ frame                          # (8, 3) light-space
        xy = max(np.abs(local[:, :2]).max(), 1e-6)
        half = xy * (1.0 + 2.0 * (border + 1) / res)               # square, a border of texels
        dmin, dmax = local[:, 2].min(), local[:, 2].max()
        span = max(dmax - dmin, 1e-6 * radius, 1e-12)
        C = float(dmax + span)
        # x/z in [-half, half] -> X in [0, res]: ax = 1/(2 half), cx = 0.5
        cam = Camera(width=res, height=res, to_world=np.eye(4), ax=1.0 / (2 * half), ay=1.0 / (2 * half),
                     cx=0.5, cy=0.5, near=0.5 / (C - dmin + span), far=2.0 / (C - dmax))
        views.append(View(cam, ortho=(origin, frame, C), offset=0))
        depths.append(_render_view(data, v, keep, cam, res, settings.back_faces, (origin, frame, C)))
    elif light.kind == "spot":
        half_tan = math.tan(min(float(light.cutoff), math.radians(89.0)))
        half_tan *= 1.0 + 2.0 * border / res
        cam = _camera(res, np.asarray(light.frame, np.float64), light.position, half_tan, near, far)
        views.append(View(cam, offset=0))
        depths.append(_render_view(data, v, keep, cam, res, settings.back_faces))
    elif light.kind == "point":
        need = [True] * 6
        if points is not None and dr.width(points[0]) > 0:
            L = mi.Point3f(*[dr.opaque(mi.Float, float(x)) for x in light.position])
            face, _, _ = cube_face(points - L)
            hist = dr.zeros(mi.UInt32, 6)
            dr.scatter_reduce(dr.ReduceOp.Add, hist, mi.UInt32(1), mi.UInt32(face), True if active is None else active)
            need = [int(x) > 0 for x in np.array(hist)]
        half_tan = _border_tan(res, border)
        axes = [(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)]
        for k, ax in enumerate(axes):
            if not need[k]:
                faces.append(-1)
                continue
            cam = _camera(res, _frame(ax), light.position, half_tan, near, far)
            faces.append(len(views))
            views.append(View(cam, offset=len(views) * res * res))
            depths.append(_render_view(data, v, keep, cam, res, settings.back_faces))
    else:
        raise ReliefError(f"raster.shadow_map: light kind {light.kind!r}: expected 'point', 'spot' or 'directional'")
    bits = dr.concat(depths) if len(depths) > 1 else (depths[0] if depths else dr.zeros(mi.UInt32, 0))
    dr.eval(bits)
    return ShadowMap(light, views, bits, res, bias, faces)


def _view_coords(view: View, p, c):
    """Map coordinates (X, Y in texels) and depth of world points ``p`` in ``view``."""
    cam = view.camera
    if view.ortho is not None:
        x, y, z = _light_space(view.ortho, p)
        X = cam.width * (c["ax"] * x + c["cx"])
        Y = cam.height * (c["ay"] * y + c["cy"])
        texel = 1.0 / (cam.width * c["ax"])
        return X, Y, z, texel + dr.zeros(mi.Float, dr.width(z)), dr.full(mi.Bool, True, dr.width(z))
    pc = cam.to_camera(p, c)
    X, Y = cam.project(pc, c)
    texel = pc[2] * dr.rcp(cam.width * c["ax"])
    return X, Y, pc[2], texel, pc[2] > 0


def lookup(smap: ShadowMap, p, n=None, settings: Settings | None = None, active=None) -> mi.Float:
    """Fraction of ``smap``'s light reaching the points ``p`` (mi.Point3f) with
    geometric normals ``n`` (for the slope bias; None: constant bias only):
    1 lit, 0 in shadow, in between with PCF.  Points outside a spot's view are lit."""
    settings = settings or Settings()
    N = dr.width(p[0])
    light = smap.light
    if light.kind == "directional":
        to_light = mi.Vector3f(*[dr.opaque(mi.Float, float(x)) for x in light.direction]) + dr.zeros(mi.Vector3f, N)
    else:
        Lp = mi.Point3f(*[dr.opaque(mi.Float, float(x)) for x in light.position])
        to_light = dr.normalize(Lp - p)
    if n is not None:
        n = dr.normalize(n)
        cosv = dr.abs(dr.dot(n, to_light))
        cosv = dr.maximum(cosv, 0.0995)       # tan <= 10
        tan = dr.sqrt(dr.maximum(1.0 - cosv * cosv, 0.0)) / cosv
    else:
        tan = mi.Float(0.0)
    r = settings.pcf // 2
    lit = dr.full(mi.Float, 1.0, N)
    if light.kind == "point":
        face, _, _ = cube_face(p - Lp)
        face = mi.UInt32(face)
        for k, vi in enumerate(smap.faces):
            if vi < 0:
                continue
            here = face == k
            lit = dr.select(here, _lookup_view(smap, smap.views[vi], p, tan, settings, r, here, n), lit)
    else:
        lit = _lookup_view(smap, smap.views[0], p, tan, settings, r, n=n)
    if active is not None:
        lit = dr.select(active, lit, 1.0)
    return lit


def _depth_slope(c, n, pc):
    """Change of a perspective view's stored camera z per unit of ``texel``
    across the plane through camera-space ``pc`` with world normal ``n``: for
    z = d / (n_c . (x/z, y/z, 1)), |grad z| = |n_c,xy| / |n_c . (x/z, y/z, 1)|
    (at the view's axis the tangent of the incidence angle; off the axis a
    plane facing the light still changes z across a texel)."""
    R = c["R"]
    nc = [R[0][j] * n[0] + R[1][j] * n[1] + R[2][j] * n[2] for j in range(3)]
    inv_z = dr.rcp(pc[2])
    D = dr.abs(nc[0] * pc[0] * inv_z + nc[1] * pc[1] * inv_z + nc[2])
    return dr.minimum(dr.sqrt(nc[0] * nc[0] + nc[1] * nc[1]) * dr.rcp(dr.maximum(D, 1e-6)), 10.0)


def _lookup_view(smap, view, p, tan, settings, r, active=True, n=None):
    """Lookup in one view; the texels of lanes not ``active`` are not read."""
    res = smap.resolution
    c = view.camera.opaque()
    X, Y, z, texel, front = _view_coords(view, p, c)
    if n is not None and view.ortho is None:
        # the larger of the two: the incidence angle's tangent alone missed the
        # slope off the view's axis (acne on a plane facing a spot: 1e-2 of its
        # pixels); the plane's own slope alone left 13 % acne in
        # test_bias_trades_acne_for_peter_panning's scene
        tan = dr.maximum(tan, _depth_slope(c, n, view.camera.to_camera(p, c)))
    bias = dr.opaque(mi.Float, smap.bias) + dr.opaque(mi.Float, float(settings.slope_bias)) * texel * tan
    zr = z - bias
    ix = mi.Int32(dr.floor(X))
    iy = mi.Int32(dr.floor(Y))
    inside = active & front & (ix >= 0) & (ix < res) & (iy >= 0) & (iy < res)
    count = dr.zeros(mi.Float, dr.width(z))
    for dy in range(-r, r + 1):
        for dx in range(-r, r + 1):
            jx = dr.clip(ix + dx, 0, res - 1)
            jy = dr.clip(iy + dy, 0, res - 1)
            zm = _texel_depth(smap, view, mi.UInt32(jy * res + jx) + view.offset, inside)
            count += dr.select(zr <= zm, 1.0, 0.0)
    frac = count * (1.0 / ((2 * r + 1) ** 2))
    return dr.select(inside, frac, 1.0)
