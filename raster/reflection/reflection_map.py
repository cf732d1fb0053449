"""Reflection mapping (the lecture's "Inter-object Reflections: Reflection
Maps"): mirror-like surfaces show the environment in the direction
R = 2 (N.V) N - V (:func:`raster.surface.optics.reflect`), looked up in a map.

Which surfaces: every part whose BSDF has a delta *reflection* lobe and no
transmission or null lobe (those are :mod:`raster.transparency.refraction`'s and
:mod:`raster.transparency`'s): Mitsuba's ``conductor`` ("conductors as
mirrors", any ``material``/``eta``/``k``/``specular_reflectance``), the
specular coat of smooth ``plastic``, and wrappers of them (``twosided``,
``normalmap``, ``bumpmap``).  At a visible sample the reflected radiance is

    L = F Ks L_map(R)

with ``F Ks`` Mitsuba's own: the weight of ``bsdf.sample`` restricted to the
delta-reflection lobe (``BSDFContext.type_mask = DeltaReflection``: the
conductor's complex Fresnel term, plastic's dielectric Fresnel term, times
``specular_reflectance``, texture included).  ``L`` is added to what
:func:`raster.surface.shading.shade` gave (nothing for a conductor, plastic's diffuse
part).  ``R`` is the lecture's reflection of the view vector about the shading
normal (the normal-mapped one, in Mitsuba's shading frame, in the lambert/phong/
xtoon/albedo modes); in mode ``bsdf`` it is the direction Mitsuba's BSDF
samples (its own normal-map wrappers perturb the frame).

Maps (a ``lookup(R, active) -> mi.Spectrum`` each):

=================== ===========================================================
:func:`environment`  the scene's environment emitter, ``emitter.eval(si)`` with
                     ``si.wi = -R`` (vectorized; Mitsuba's ``envmap`` and
                     ``relief_envmap`` do the sphere (lat-long) lookup by R's
                     polar angles, ``relief_cubemap`` the cube-map lookup by R's
                     largest component, ``constant`` a constant)
:class:`LatLongMap`  the lecture's sphere mapping on an image of ours: (phi,
                     theta) of R index a lat-long map (Mitsuba's ``envmap``
                     convention, so it equals the built-in's ``eval``)
:class:`CubeMap`     the lecture's cube mapping: the component of R of largest
                     magnitude picks the face pair, its sign the face (OpenGL's
                     table, :func:`mitsuba_plugins.envmap_convert.cube_face`); six padded
                     faces, bilinear, seamless.  Dynamic cube maps rendered by
                     the rasterizer itself: :mod:`raster.reflection.dynamic_cubemap`
=================== ===========================================================

The map is assumed infinitely far away (the lecture's caveats apply: no
self-reflections, the centre of projection of a cube map is one point).
"""
from __future__ import annotations

import math

import drjit as dr
import mitsuba as mi
import numpy as np

from mitsuba_plugins import ReliefError

from mitsuba_plugins.envmap_convert import cube_face

from ..core.scene import part_mask
from ..surface import shading as _shading
from ..surface.optics import reflect

MODES = ("none", "env", "dynamic")


def check(reflections):
    if reflections is not None and reflections not in MODES:
        raise ReliefError(f"raster: reflections: expected one of {', '.join(MODES)} or None, "
                          f"got {reflections!r}")


# -- which surfaces are mirrors ---------------------------------------------------

def is_mirror(bsdf) -> bool:
    """A delta reflection lobe, and neither transmission nor a null lobe."""
    if bsdf is None:
        return False
    f, F = bsdf.flags(), mi.BSDFFlags
    return mi.has_flag(f, F.DeltaReflection) and not mi.has_flag(f, F.Transmission) \
        and not mi.has_flag(f, F.Null)


def mirror_parts(data) -> list:
    """Indices of the parts of ``data`` whose BSDF :func:`is_mirror`."""
    return [k for k, p in enumerate(data.parts) if is_mirror(p.shape.bsdf())]


# -- maps -------------------------------------------------------------------------

def environment(data):
    """Lookup in the scene's environment emitter (zero without one)."""
    def lookup(r, active):
        return _shading.background(data, r, active)
    return lookup


def _image(img, what: str) -> mi.TensorXf:
    if isinstance(img, mi.TensorXf):
        t = img
    else:
        t = mi.TensorXf(np.ascontiguousarray(np.asarray(img, dtype=np.float32)))
    if t.ndim == 2:
        t = mi.TensorXf(t.array, (t.shape[0], t.shape[1], 1))
    if t.ndim != 3 or t.shape[2] not in (1, 3) or min(t.shape[:2]) < 1:
        raise ReliefError(f"raster.reflection.reflection_map: {what}: expected an (H, W, 1 or 3) image, "
                          f"got shape {tuple(t.shape)}")
    return t


def _spectrum(channels):
    if len(channels) == 1:
        return mi.Spectrum(channels[0])
    if mi.is_rgb:
        return mi.Spectrum(channels[0], channels[1], channels[2])
    return mi.Spectrum((channels[0] + channels[1] + channels[2]) * (1.0 / 3.0))


def _bilinear(buf, base, x, y, width, channels, active, wrap_x: int | None):
    """Bilinear fetch at continuous texel coordinates (x, y) (texel centres at
    integers) of a row-major image of ``width`` columns starting at texel
    ``base``; x wraps modulo ``wrap_x`` when given (caller keeps it in range else)."""
    x0f, y0f = dr.floor(x), dr.floor(y)
    fx, fy = x - x0f, y - y0f
    x0, y0 = mi.Int32(x0f), mi.UInt32(mi.Int32(y0f))
    if wrap_x is not None:
        x0 = x0 % wrap_x
        x0 = dr.select(x0 < 0, x0 + wrap_x, x0)
        x1 = dr.select(x0 + 1 >= wrap_x, 0, x0 + 1)
    else:
        x1 = x0 + 1
    x0, x1 = mi.UInt32(x0), mi.UInt32(x1)
    vec = {1: mi.Float, 3: mi.Vector3f}[channels]

    def tex(xx, yy):
        return dr.gather(vec, buf, base + yy * width + xx, active)
    v = dr.lerp(dr.lerp(tex(x0, y0), tex(x1, y0), fx), dr.lerp(tex(x0, y0 + 1), tex(x1, y0 + 1), fx), fy)
    return [v] if channels == 1 else [v[0], v[1], v[2]]


class LatLongMap:
    """Sphere (latitude-longitude) environment map, the lecture's spherical
    mapping, in Mitsuba's ``envmap`` convention.

    ============ ==================================================================
    ``image``    (H, W, C) radiance, C = 1 or 3 (numpy, mi.TensorXf or mi.Bitmap);
                 row 0 is straight up (+Y of the map), u = 0.5 is +Z
    ``to_world`` map-to-world rotation (mi.ScalarTransform4f or 4x4), default identity
    ``scale``    factor on the radiance (float or mi.Float), default 1
    ============ ==================================================================

    A direction d (map space) has polar angles phi = atan2(d.x, -d.z) and
    theta = acos(d.y): u = phi / 2pi, v = theta / pi, and is looked up
    bilinearly at column u W - 1/2 (texel-centred, wrapping) and row v (H - 1)
    (vertex-centred: row 0 is the pole), which is ``envmap.eval``."""

    def __init__(self, image, to_world=None, scale=1.0):
        self.data = _image(image, "image")
        self.height, self.width, self.channels = (int(s) for s in self.data.shape)
        if self.height < 2:
            raise ReliefError(f"raster.reflection.reflection_map: LatLongMap: image needs at least 2 rows, "
                              f"got shape {tuple(self.data.shape)}")
        m = np.eye(4) if to_world is None else np.array(getattr(to_world, "matrix", to_world),
                                                       dtype=np.float64).reshape(4, 4)
        self.to_local = np.linalg.inv(m)[:3, :3]
        self.scale = scale

    @classmethod
    def from_emitter(cls, emitter) -> "LatLongMap":
        """The map of Mitsuba's ``envmap`` or ``relief_envmap`` (their ``data``
        holds one halo column on each side, dropped here)."""
        p = mi.traverse(emitter)
        if "data" not in p or len(p["data"].shape) != 3:
            raise ReliefError(f"raster.reflection.reflection_map: emitter {emitter.id()!r} ({emitter.class_name()}) "
                              "is not a lat-long environment map")
        d = np.array(p["data"])
        return cls(d[:, 1:-1], to_world=p["to_world"], scale=p["scale"])

    def lookup(self, r, active=True) -> mi.Spectrum:
        M = [[dr.opaque(mi.Float, float(self.to_local[i, j])) for j in range(3)] for i in range(3)]
        d = mi.Vector3f(*[M[i][0] * r[0] + M[i][1] * r[1] + M[i][2] * r[2] for i in range(3)])
        d = dr.normalize(d)
        u = dr.atan2(d.x, -d.z) * (0.5 / math.pi)
        v = dr.safe_acos(d.y) * (1.0 / math.pi)
        u = u - dr.floor(u)
        x = dr.fma(u, float(self.width), -0.5)
        y = dr.minimum(dr.maximum(v, 0.0), 1.0) * float(self.height - 1)
        # the last row has no row below: take it with weight 1
        y = dr.minimum(y, float(self.height - 1) * (1.0 - 2 ** -23))
        c = _bilinear(self.data.array, 0, x, y, self.width, self.channels, active, self.width)
        return _spectrum(c) * self.scale

    __call__ = lookup


class CubeMap:
    """Cube environment map: six faces +X, -X, +Y, -Y, +Z, -Z of N x N texels in
    OpenGL's orientation (:func:`mitsuba_plugins.envmap_convert.cube_face`: s along a row,
    t down the image), each stored with a border of one texel on every side.

    ========== ====================================================================
    ``faces``  mi.TensorXf or array (6, N + 2, N + 2, C), C = 1 or 3: padded faces;
               padded texel (i, j) of face f has its centre at s = (j - 1/2) / N,
               t = (i - 1/2) / N of that face (the border lies beyond the face
               edge, on the face's plane: :mod:`raster.reflection.dynamic_cubemap` renders
               it, so filtering is seamless across edges)
    ========== ====================================================================

    Lookups: face and (s, t) of R by the GL table, then bilinear in the padded
    face at (s N + 1/2, t N + 1/2) (texel centres at integers)."""

    def __init__(self, faces):
        t = faces if isinstance(faces, mi.TensorXf) else \
            mi.TensorXf(np.ascontiguousarray(np.asarray(faces, dtype=np.float32)))
        if t.ndim != 4 or t.shape[0] != 6 or t.shape[1] != t.shape[2] or t.shape[1] < 3 \
                or t.shape[3] not in (1, 3):
            raise ReliefError(f"raster.reflection.reflection_map: CubeMap: faces: expected shape (6, N + 2, N + 2, 1 or 3), "
                              f"got {tuple(t.shape)}")
        self.faces = t
        self.size = int(t.shape[1]) - 2
        self.channels = int(t.shape[3])

    @classmethod
    def from_faces(cls, faces) -> "CubeMap":
        """From six unpadded (6, N, N, C) faces; the border repeats each face's
        edge texels (GL's CLAMP_TO_EDGE: visible seams at low resolution)."""
        f = np.asarray(faces, dtype=np.float32)
        if f.ndim != 4 or f.shape[0] != 6 or f.shape[1] != f.shape[2]:
            raise ReliefError(f"raster.reflection.reflection_map: CubeMap.from_faces: expected shape (6, N, N, C), "
                              f"got {f.shape}")
        return cls(np.pad(f, ((0, 0), (1, 1), (1, 1), (0, 0)), mode="edge"))

    def lookup(self, r, active=True) -> mi.Spectrum:
        face, s, t = cube_face(r)
        n = self.size
        m = n + 2
        x = dr.fma(dr.clip(s, 0.0, 1.0), float(n), 0.5)
        y = dr.fma(dr.clip(t, 0.0, 1.0), float(n), 0.5)
        # s = 1 exactly: the last interior column with weight 1 on the border
        x = dr.minimum(x, float(n) + 0.5)
        y = dr.minimum(y, float(n) + 0.5)
        c = _bilinear(self.faces.array, face * (m * m), x, y, m, self.channels, active, None)
        return _spectrum(c)

    __call__ = lookup

    def numpy(self) -> np.ndarray:
        """(6, N, N, C) faces without their border."""
        return np.array(self.faces)[:, 1:-1, 1:-1]


# -- the pass ---------------------------------------------------------------------

def specular(si, bsdf, active):
    """(F Ks, world direction) of the delta-reflection lobe of ``bsdf`` at ``si``:
    Mitsuba's ``bsdf.sample`` restricted to that lobe."""
    ctx = mi.BSDFContext()
    ctx.type_mask = mi.BSDFFlags.DeltaReflection
    bs, weight = bsdf.sample(ctx, si, mi.Float(0.5), mi.Point2f(0.5, 0.5), active)
    ok = active & (bs.pdf > 0)
    return dr.select(ok, weight, 0.0), si.to_world(bs.wo), ok


def radiance(gb, data, lookups: dict, mode: str = "lambert") -> mi.Spectrum:
    """F Ks L_map(R) per G-buffer sample of the mirror parts in ``lookups``
    ({part index: lookup(R, active)}); zero elsewhere.  R reflects about the
    G-buffer's shading normals, normal-mapped as
    :func:`raster.surface.shading.mapped_normals` does outside mode 'bsdf'."""
    n_lanes = dr.width(gb.valid)
    out = dr.zeros(mi.Spectrum, n_lanes)
    if not lookups:
        return out
    active = gb.valid & dr.gather(mi.Bool, part_mask(data, lookups), gb.part, gb.valid)
    if not dr.any(active):
        return out
    si = _shading.surface_interaction(gb, data)
    bsdf = si.shape.bsdf()
    weight, r_bsdf, ok = specular(si, bsdf, active)
    if mode == "bsdf":
        r = r_bsdf
    else:
        r = reflect(-gb.d, _shading.mapped_normals(gb, data, si.sh_frame))         # the lecture's R = 2 (N.V) N - V
    # Lookups grouped by map: one masked lookup per distinct map.
    groups = {}
    for k, fn in lookups.items():
        groups.setdefault(id(fn), (fn, []))[1].append(k)
    for fn, parts in groups.values():
        on = mi.Bool(False)
        for k in parts:
            on |= gb.part == k
        on &= ok
        out = dr.select(on, weight * fn(r, on), out)
    return out


def apply(gb, data, color, reflections="env", *, mode: str = "lambert", cubemaps: dict | None = None):
    """``color`` plus the mirror reflections (see the module docstring).

    ================ ================================================================
    ``reflections``  'env' (the scene's environment emitter), 'dynamic' (the cube maps
                     in ``cubemaps``; parts without one fall back to 'env'), 'none' /
                     None: unchanged
    ``cubemaps``     {part index: lookup} (:func:`raster.reflection.dynamic_cubemap.cubemaps`)
    ================ ================================================================
    """
    check(reflections)
    if reflections in (None, "none"):
        return color
    parts = mirror_parts(data)
    if not parts:
        return color
    env = environment(data)
    lookups = {k: env for k in parts}
    if reflections == "dynamic" and cubemaps:
        lookups.update({k: m for k, m in cubemaps.items() if k in lookups})
    if data.environment is None and not (reflections == "dynamic" and cubemaps):
        return color
    return color + radiance(gb, data, lookups, mode)
