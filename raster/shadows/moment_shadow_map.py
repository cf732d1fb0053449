"""Differentiable shadow mapping with depth moments (Worchel & Alexa 2023,
"Differentiable Shadow Mapping for Efficient Inverse Graphics"; variance
shadow maps: Donnelly & Lauritzen 2006).

Per view of a light (the cube faces of a point light, the cone of a spot,
an orthographic view of the scene bounds across a directional light's
direction; an area light is one point light per light sample, see
:mod:`raster.shadows.passes`):

1. the scene rasterized from the light (:mod:`raster.core.rasterize`, the
   visible triangle per texel), and at every texel the depth of that
   triangle's plane along the texel's ray, computed from the vertex
   positions and the light's pose *on the AD graph*;
2. the moments (z, z^2) per texel, antialiased from the light's view by the
   edge blending of :mod:`raster.core.antialias` across the silhouettes seen from
   the light (so the map moves continuously with an occluder's edge);
3. a ``filter x filter`` box prefilter of the moments (3 by default);
4. at lookup, the moments bilinearly interpolated at the receiver's texel
   position and the one-sided Chebyshev bound
   ``P(z >= t) <= s^2 / (s^2 + (t - mu)^2)``, ``s^2 = m2 - m1^2``, as the
   light reaching a receiver at depth ``t`` beyond the mean ``mu`` (1 where
   ``t <= mu``).  With two depths in a texel's footprint (an occluder
   covering a fraction ``a`` of it, the receiver behind) the bound is exactly
   ``1 - a``: the lit fraction.

``raster.render`` keeps its shadows as they are (hard maps, volumes) and
takes only the gradient from here (``dr.replace_grad``): shadow boundaries
become differentiable with respect to the light's ``position`` /
``to_world``, the casters' and the receivers' geometry.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import drjit as dr
import mitsuba as mi
import numpy as np

from mitsuba_plugins import ReliefError
from mitsuba_plugins.envmap_convert import cube_face

from ..core import antialias as _aa
from ..core import backface as _backface
from ..core import rasterize
from ..core.camera import Camera
from ..core.rasterize import Target
from ..core.scene import part_mask
from ..core.topology import scene_bounds
from . import shadow_map as _map


@dataclass
class Settings:
    """Moment shadow map parameters.

    ================ ============================================================
    ``resolution``   texels per side of each view (default 256)
    ``filter``       box prefilter width in texels, odd (default 3)
    ``bias``         depth bias, relative to the receiver's depth (default 1e-3)
    ``min_variance`` variance floor, relative to the squared depth (default 1e-6)
    ``edge_blend``   blend the moments across silhouettes seen from the light
                     (default True; False only to show what it is for: the
                     shadow's outline then has no gradient)
    ================ ============================================================
    """
    resolution: int = 256
    filter: int = 3
    bias: float = 1e-3
    min_variance: float = 1e-6
    edge_blend: bool = True

    def check(self):
        r = self.resolution
        if not isinstance(r, (int, np.integer)) or not 2 <= r <= rasterize.MAX_GRID:
            raise ReliefError(f"raster.shadows.moment_shadow_map: resolution: expected an integer in [2, "
                              f"{rasterize.MAX_GRID}], got {r!r}")
        if not isinstance(self.filter, (int, np.integer)) or self.filter < 1 or self.filter % 2 == 0:
            raise ReliefError(f"raster.shadows.moment_shadow_map: filter: expected an odd integer >= 1, got {self.filter!r}")
        if not isinstance(self.edge_blend, bool):
            raise ReliefError(f"raster.shadows.moment_shadow_map: edge_blend: expected True or False, "
                              f"got {self.edge_blend!r}")
        for name in ("bias", "min_variance"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and v >= 0):
                raise ReliefError(f"raster.shadows.moment_shadow_map: {name}: expected a number >= 0, got {v!r}")


@dataclass
class PosedLight:
    """A light's pose on the AD graph: ``kind`` 'point', 'spot' or
    'directional'; ``position`` mi.Point3f (point, spot); ``frame`` three
    mi.Vector3f columns (x, y, axis: a spot's axis, the direction a
    directional light travels); ``cutoff`` radians (spot)."""
    kind: str
    position: object = None
    frame: tuple | None = None
    cutoff: float | None = None


def posed_light(emitter) -> PosedLight | None:
    """The pose of a point, spot or directional light from its own parameters
    (the arrays ``mi.traverse`` hands out, gradients and all), else None."""
    name = emitter.class_name()
    params = mi.traverse(emitter)
    if name == "PointLight" and "position" in params:
        return PosedLight("point", mi.Point3f(params["position"]))
    if name in ("SpotLight", "DirectionalEmitter") and "to_world" in params:
        M = params["to_world"].matrix
        cols = [mi.Vector3f(M[0][j], M[1][j], M[2][j]) for j in range(3)]
        if name == "DirectionalEmitter":
            return PosedLight("directional", frame=_travel_frame(dr.normalize(cols[2])))
        frame = tuple(dr.normalize(c) for c in cols)
        cutoff = math.radians(float(np.array(params["cutoff_angle"]).ravel()[0]))
        return PosedLight("spot", mi.Point3f(M[0][3], M[1][3], M[2][3]), frame, cutoff)
    return None


def _travel_frame(axis):
    """Columns (x, y, axis) on the AD graph, built as :func:`raster.shadows.shadow_map._frame`
    builds the host frame (the same up vector), so that both describe one view."""
    host = _map._frame(_host(axis))
    up = np.cross(host[:, 2], host[:, 0])                     # = y: a valid up hint for this axis
    up = mi.Vector3f(*[dr.opaque(mi.Float, float(u)) for u in up])
    x = dr.normalize(dr.cross(up, axis))
    return x, dr.cross(axis, x), axis


def differentiable(data, light: PosedLight, points) -> bool:
    """Whether a shadow term of ``light`` at ``points`` can carry gradients."""
    pose = ([] if light.position is None else [light.position]) + list(light.frame or ())
    return any(dr.grad_enabled(v) for v in pose) or dr.grad_enabled(data.positions) or dr.grad_enabled(points)


def _host(v) -> np.ndarray:
    return np.array(dr.detach(v), dtype=np.float64).reshape(3)


class _View:
    """One view of the light: a host camera for coverage and the same
    transform on the AD graph for depths and edge positions.  An
    orthographic camera (a directional light) goes through the warp of
    :mod:`raster.core.camera`, (x, y, z) -> (x, y, 1) / (1 - z/F)."""

    def __init__(self, camera, frame_ad, origin_ad):
        self.camera = camera
        self.c = camera.opaque()
        self.frame = frame_ad           # three mi.Vector3f columns (world axes of the view)
        self.origin = origin_ad
        self.F = dr.opaque(mi.Float, camera.warp_far) if camera.orthographic else None

    def to_view(self, p):
        """Camera-space point (warped for an orthographic view)."""
        d = p - self.origin
        q = [dr.dot(d, self.frame[j]) for j in range(3)]
        if self.F is None:
            return mi.Point3f(*q)
        s = dr.rcp(1.0 - q[2] * dr.rcp(self.F))
        return mi.Point3f(q[0] * s, q[1] * s, s)

    def depth(self, z):
        """Distance along the view's axis of a camera-space z (unwarped)."""
        return z if self.F is None else self.F * (1.0 - dr.rcp(z))

    @property
    def near(self):
        # opaque: the near plane follows the scene's bounds, and as a literal
        # it recompiled the edge blending's kernels every fit step
        return dr.opaque(mi.Float, self.camera.near)

    def screen(self, q):
        return self.camera.project(q, self.c)


def _views(data, light: PosedLight, settings: Settings, points, active):
    res = int(settings.resolution)
    border = settings.filter // 2 + 2
    radius = _map._radius(data)
    near, far = 1e-3 * radius, 1e30
    if light.kind == "directional":
        cam = _orthographic_camera(data, res, border, _host(light.frame[2]))
        return [(None, _View(cam, light.frame, mi.Point3f(*[dr.opaque(mi.Float, float(x)) for x in cam.origin])))]
    Lp = _host(light.position)
    if light.kind == "spot":
        frame = np.stack([_host(c) for c in light.frame], 1)
        half_tan = math.tan(min(float(light.cutoff), math.radians(89.0))) * (1.0 + 2.0 * border / res)
        return [(None, _View(_map._camera(res, frame, Lp, half_tan, near, far), light.frame, light.position))]
    face, _, _ = cube_face(dr.detach(points) - mi.Point3f(*[dr.opaque(mi.Float, float(x)) for x in Lp]))
    hist = dr.zeros(mi.UInt32, 6)
    dr.scatter_reduce(dr.ReduceOp.Add, hist, mi.UInt32(1), mi.UInt32(face), active)
    need = [int(x) > 0 for x in np.array(hist)]
    half_tan = _map._border_tan(res, border)
    axes = [(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)]
    out = []
    for k, ax in enumerate(axes):
        if need[k]:
            frame = _map._frame(ax)
            cols = tuple(mi.Vector3f(*[dr.opaque(mi.Float, float(frame[i, j])) for i in range(3)])
                         for j in range(3))
            out.append((k, _View(_map._camera(res, frame, Lp, half_tan, near, far), cols, light.position)))
    return out, mi.UInt32(face)


def _orthographic_camera(data, res, border, axis):
    """An orthographic view along ``axis`` (the light's travel) of the scene
    bounds, its z = 0 plane upstream of them (depths from about r to 3 r)."""
    lo, hi = scene_bounds(data)
    centre, r = 0.5 * (lo + hi), max(0.5 * float(np.linalg.norm(hi - lo)), 1e-6)
    M = np.eye(4)
    M[:3, :3] = _map._frame(axis)
    M[:3, 3] = centre - 2.0 * r * M[:3, 2]
    half = r * (1.0 + 2.0 * border / res)
    near, far = 0.5 * r, 3.5 * r
    F = 2.0 * far
    return Camera(width=res, height=res, to_world=M, ax=1.0 / (2.0 * half), ay=1.0 / (2.0 * half), cx=0.5,
                  cy=0.5, near=1.0 / (1.0 - near / F), far=1.0 / (1.0 - far / F), orthographic=True,
                  clip_near=near, clip_far=far)


GRAZING_COS = 0.1       # |cos| between a face and a texel's ray below which its depth has no gradient


def _texel_depths(data, view: _View, target: Target, tri, valid, z_empty):
    """Depth (view z) of triangle ``tri``'s plane along each texel's ray, on
    the AD graph; ``z_empty`` where nothing is drawn."""
    cam, c = view.camera, view.c
    s = dr.arange(mi.UInt32, target.size)
    X, Y = target.sample_position(s)
    D = cam.camera_direction(X, Y, c)                   # (x, y, 1) in view space
    q = []
    for f in data.faces:
        v = dr.gather(mi.UInt32, f, tri, valid)
        q.append(view.to_view(dr.gather(mi.Point3f, data.positions, v, valid)))
    n = dr.cross(q[1] - q[0], q[2] - q[0])
    # plane n.P = n.q0 met by P = z D
    den = dr.dot(n, D)
    z = dr.dot(n, q[0]) * dr.rcp(dr.select(den != 0, den, 1.0))
    ok = valid & (den != 0) & dr.isfinite(z) & (z > 0)
    # a face seen nearly edge-on from the light: its depth along a texel's
    # ray moves as 1 / cos of the grazing angle, and one texel on such a
    # sliver made a shadow edge's gradient 10 x too large (measured: a cube
    # face at cos 0.002 to a sun); such texels keep their depth, without
    # its gradient (the silhouettes' edge blending still moves them)
    grazing = dr.abs(dr.detach(den)) < GRAZING_COS * dr.detach(dr.norm(n) * dr.norm(D))
    z = dr.select(grazing, dr.detach(z), z)
    return dr.select(ok, view.depth(z), z_empty), ok


def _texel_grid(res):
    """(ix, iy) of every texel of a res x res map, row-major."""
    s = dr.arange(mi.UInt32, res * res)
    iy = mi.Int32(s // res)
    return mi.Int32(s) - iy * res, iy


def _clamped_index(ix, iy, res):
    """Flat index of texel (ix, iy), clamped to the map's border."""
    return mi.UInt32(dr.clip(iy, 0, res - 1) * res + dr.clip(ix, 0, res - 1))


EMPTY_FILL_TEXELS = 3   # reach of the prefilter (3 x 3) plus the bilinear lookup and the edge blend


def _fill_empty(z, ok, res, reach=EMPTY_FILL_TEXELS):
    """Texels where the light sees nothing take the depth of the drawn
    surface next to them carried on linearly (from two texels in line; the
    farthest such continuation, else the farthest neighbour), ``reach``
    texels deep, without gradient. With a far 'empty' depth left there, a
    receiver whose prefilter footprint reached past an outline (the cube's
    shadow running off a floor's edge) mixed that depth into its moments:
    the bound jumped to 1 there and its derivative grew with the depth's
    square (measured: +0.13 of a sun rotation's derivative of the image mean
    where Mitsuba's whole shadow part was -0.034). A constant fill is not
    enough: a floor sloping away from the light then shadowed its own edge.
    Nothing receives light in an empty texel, so its value only matters
    through such footprints."""
    ix, iy = _texel_grid(res)
    filled, zd = mi.Bool(ok), dr.detach(z)

    def at(dx, dy):
        j = _clamped_index(ix + dx, iy + dy, res)
        inside = (ix + dx >= 0) & (ix + dx < res) & (iy + dy >= 0) & (iy + dy < res)
        return dr.gather(mi.Bool, filled, j) & inside, dr.gather(mi.Float, zd, j)

    for _ in range(int(reach)):
        line, near = dr.full(mi.Float, -dr.inf, res * res), dr.full(mi.Float, -dr.inf, res * res)
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                if dx == 0 and dy == 0:
                    continue
                ok1, z1 = at(dx, dy)
                ok2, z2 = at(2 * dx, 2 * dy)
                near = dr.select(ok1, dr.maximum(near, z1), near)
                line = dr.select(ok1 & ok2, dr.maximum(line, 2.0 * z1 - z2), line)
        grow = ~filled & (near > -dr.inf)
        fill = dr.select(line > -dr.inf, line, near)
        zd, filled = dr.select(grow, fill, zd), filled | grow
    return dr.select(ok, z, zd)


def _box(values, res, width):
    """Mean over ``width x width`` texels (clamped at the borders)."""
    if width == 1:
        return values
    r = width // 2
    ix, iy = _texel_grid(res)
    out = [dr.zeros(mi.Float, res * res) for _ in values]
    for dy in range(-r, r + 1):
        for dx in range(-r, r + 1):
            j = _clamped_index(ix + dx, iy + dy, res)
            for k, v in enumerate(values):
                out[k] += dr.gather(mi.Float, v, j)
    return [o * (1.0 / (width * width)) for o in out]


def moments(data, view: _View, settings: Settings, exclude_parts=()):
    """Prefiltered moment maps (m1, m2) of one view: Float arrays of
    resolution^2 texels, on the AD graph."""
    res = int(settings.resolution)
    target = Target(res, res, 1)
    P = data.positions
    v = [dr.gather(mi.Point3f, P, f) for f in data.faces]
    if exclude_parts:
        keep = ~dr.gather(mi.Bool, part_mask(data, exclude_parts), data.face_part)
        v = [dr.select(keep, p, dr.nan) for p in v]       # dropped by the clipper
    v = [dr.detach(p) for p in v]
    drop = _backface.drop_facing(data, None if view.camera.orthographic else view.camera)
    frags = rasterize.fragments(v[0], v[1], v[2], view.camera.with_opaque_clip(), target, c=view.c, drop_facing=drop,
                                chunk=rasterize.CHUNK)
    zbuf = rasterize.depth_test(frags, rasterize.clear_depth(target))
    valid, tri, zr = rasterize.resolve(zbuf)
    lo, hi = scene_bounds(data)
    eye = view.camera.origin
    z_empty = dr.opaque(mi.Float, 4.0 * float(np.linalg.norm(hi - lo)) + 2.0 * float(
        np.linalg.norm(0.5 * (lo + hi) - eye)) + 1.0)
    z, drawn = _texel_depths(data, view, target, tri, valid, z_empty)
    z = _fill_empty(z, drawn, res)
    m1, m2 = z, z * z
    if settings.edge_blend:
        # moments move continuously with the silhouettes seen from the light
        nb = _aa.smooth_neighbours(data, creases=False)
        d1, d2 = _aa.blend((m1, m2), data, target, tri, zr, view, neighbours=nb)
        m1, m2 = m1 + d1, m2 + d2
    return _box([m1, m2], res, int(settings.filter))


def _bilinear(values, res, X, Y, active):
    """Bilinear lookup at continuous texel position (X, Y) (texel centres at +0.5)."""
    x, y = X - 0.5, Y - 0.5
    x0, y0 = dr.floor(dr.detach(x)), dr.floor(dr.detach(y))
    fx, fy = x - x0, y - y0
    ix, iy = mi.Int32(x0), mi.Int32(y0)
    out = [dr.zeros(mi.Float, dr.width(X)) for _ in values]
    for dy, wy in ((0, 1.0 - fy), (1, fy)):
        for dx, wx in ((0, 1.0 - fx), (1, fx)):
            j = _clamped_index(ix + dx, iy + dy, res)
            for k, v in enumerate(values):
                out[k] += wx * wy * dr.gather(mi.Float, v, j, active)
    return out


def chebyshev(m1, m2, t, min_variance):
    """One-sided Chebyshev bound on the light reaching depth ``t``."""
    var = dr.maximum(m2 - m1 * m1, min_variance)
    d = t - m1
    return dr.select(d > 0, var * dr.rcp(var + d * d), 1.0)


def _lookup(view, mom, settings, p, active):
    res = int(settings.resolution)
    q = view.to_view(p)
    X, Y = view.camera.project(q, view.c)
    inside = active & (dr.detach(q[2]) > view.near) & (dr.detach(X) >= 0) & (dr.detach(X) < res) & \
        (dr.detach(Y) >= 0) & (dr.detach(Y) < res)
    m1, m2 = _bilinear(mom, res, X, Y, inside)
    z = view.depth(q[2])
    t = z * (1.0 - settings.bias)
    S = chebyshev(m1, m2, t, dr.opaque(mi.Float, settings.min_variance) * dr.detach(z * z))
    return dr.select(inside, S, 1.0)


def visibility(data, light: PosedLight, points, active=True, settings: Settings | None = None,
               exclude_parts=()) -> mi.Float:
    """The fraction of ``light`` reaching ``points`` (mi.Point3f), on the AD
    graph; ``exclude_parts``: parts that cast no shadow (the light's own)."""
    settings = settings or Settings()
    settings.check()
    N = dr.width(points[0])
    active = dr.full(mi.Bool, True, N) & active
    if light.kind in ("spot", "directional"):
        (_, view), = _views(data, light, settings, points, active)
        return _lookup(view, moments(data, view, settings, exclude_parts), settings, points, active)
    views, face = _views(data, light, settings, points, active)
    S = dr.full(mi.Float, 1.0, N)
    for k, view in views:
        here = active & (face == k)
        S = dr.select(here, _lookup(view, moments(data, view, settings, exclude_parts), settings, points, here), S)
    return S
