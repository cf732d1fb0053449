"""Refraction (and Fresnel-weighted reflection) of the environment through
dielectric surfaces: the lecture's refraction vector on a rasterized frame.

At a visible sample of a smooth dielectric (``relief_dielectric``, Mitsuba's
``dielectric``: relative index eta = int_ior / ext_ior read from the scene,
``eta`` of ``relief_dielectric`` stays attached for gradients), with v the
direction to the eye and n the shading normal:

========================= ===========================================================
reflection                r = 2 (n.v) n - v  (:func:`raster.surface.optics.reflect`)
refraction (Snell)        t = (eta_i/eta_t)(n cos(theta_i) - v) - cos(theta_t) n, with
                          total internal reflection where (eta_i/eta_t) sin(theta_i) > 1
                          (:func:`raster.surface.optics.refract`)
Fresnel                   R unpolarised (:func:`mitsuba_plugins.dielectric.fresnel_dielectric`,
                          the plugin's own formula; R = 1 on total internal reflection)
========================= ===========================================================

The colour is R Ks L_env(r) + (1 - R) Kt L_t with Ks, Kt the BSDF's
``specular_reflectance``/``specular_transmittance`` (1 if absent) and L_env the
scene's environment emitter evaluated along the direction (``emitter.eval``,
vectorized: envmap, relief_envmap, relief_cubemap, constant).  L_t follows
the refracted ray through at most two interfaces:

=================== ====================================================================
one interface       open surfaces, or the eye inside the object:
                    L_t = (eta_i/eta_t)^2 L_env(t)   (radiance compression, as Mitsuba's
                    dielectric in radiance mode)
two interfaces      closed objects seen from outside: the ray leaves at the second
                    interface (n2) into t2 = refract(-t, n2):
                    L_t = (1 - R2) Kt2 L_env(t2)   (the eta^2 factors cancel; Kt2 the
                    transmittance at the exit's uv); 0 on total internal reflection there.  Spheres: the exact exit point (analytic
                    ray-sphere solve in object space).  Meshes: the nearest back face of
                    the same object behind the visible sample at the same sample (exact
                    for slabs with parallel faces where the straight and the refracted
                    ray leave through the same face; near a slab's rim, where one leaves
                    through a side face, and on curved meshes an approximation of where
                    the refracted ray leaves)
=================== ====================================================================

Light reflected back inside the object at the second interface is dropped:
this is Mitsuba's ``path`` with ``max_depth = 3`` (eye -> entry -> exit -> env),
whereas a full path tracer adds the paths with internal reflections (a few
percent in the middle of a glass sphere, more near its rim, and all the light
that total internal reflection traps).  Objects behind a dielectric are not
seen through it: only the environment is refracted (environment mapping).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import drjit as dr
import mitsuba as mi

from mitsuba_plugins.dielectric import fresnel_dielectric

from ..core import interpolate
from ..core import rasterize
from ..surface import shading as _shading
from ..surface.optics import reflect, refract
from ..core.rasterize import EMPTY
from ..core.interpolate import _xform, _xform_normal
from ..core.scene import MESH, SPHERE


def is_refractive(bsdf) -> bool:
    """A smooth dielectric: delta transmission, no straight-through (null) lobe."""
    if bsdf is None:
        return False
    f = bsdf.flags()
    return mi.has_flag(f, mi.BSDFFlags.DeltaTransmission) and not mi.has_flag(f, mi.BSDFFlags.Null)


def _parameters(obj) -> dict:
    found = {}

    class Collect(mi.TraversalCallback):     # built per call: bound to the active variant
        def put(self, name, value, *rest):
            found[name] = value

    obj.traverse(Collect())
    return found


@dataclass
class Dielectrics:
    """Per part: ``refractive`` (mi.Bool) and ``eta`` (mi.Float, 1 elsewhere);
    ``textures``: part -> (specular_reflectance, specular_transmittance), either
    None; ``count``: refractive parts."""
    refractive: mi.Bool
    eta: mi.Float
    textures: dict
    count: int


def dielectrics(data) -> Dielectrics:
    nparts = len(data.parts)
    flags, textures = [], {}
    eta = dr.full(mi.Float, 1.0, nparts)
    index = dr.arange(mi.UInt32, nparts)
    for k, p in enumerate(data.parts):
        bsdf = p.shape.bsdf()
        ok = is_refractive(bsdf)
        flags.append(ok)
        if not ok:
            continue
        params = _parameters(bsdf)
        values = mi.traverse(bsdf)
        value = values["eta"] if "eta" in values else 1.5046 / 1.000277
        # select keeps an attached eta (relief_dielectric) on the AD graph
        eta = dr.select(index == k, value if isinstance(value, mi.Float) else mi.Float(float(value)), eta)
        ks, kt = params.get("specular_reflectance"), params.get("specular_transmittance")
        if isinstance(ks, mi.Texture) or isinstance(kt, mi.Texture):
            textures[k] = (ks if isinstance(ks, mi.Texture) else None,
                           kt if isinstance(kt, mi.Texture) else None)
    return Dielectrics(mi.Bool(flags), eta, textures, sum(flags))


def sphere_exit(data, part, p, t, active):
    """(outward normal, uv) where the ray (p, t), started on a sphere part,
    leaves it (uv: Mitsuba's sphere, u = phi / 2 pi, v = theta / pi)."""
    M = dr.gather(mi.Matrix4f, data.part_to_object, part, active)
    ol, dl = _xform(M, p, 1.0), _xform(M, t, 0.0)
    A = dr.squared_norm(dl)
    B = dr.dot(ol, dl)
    C = dr.squared_norm(ol) - 1.0
    s = (-B + dr.sqrt(dr.maximum(B * B - A * C, 0.0))) / dr.select(A > 0, A, 1.0)
    local = dr.fma(dl, s, ol)
    n = _xform_normal(M, local)      # to_object^T: the inverse transpose of to_world
    phi = dr.atan2(local.y, local.x)
    phi = dr.select(phi < 0, phi + 2 * math.pi, phi)
    theta = dr.atan2(dr.sqrt(dr.fma(local.x, local.x, local.y * local.y)), local.z)
    return dr.normalize(n), mi.Point2f(phi * (0.5 / math.pi), theta * (1.0 / math.pi))


def mesh_exit(data, target, gb, zbuf, frags, candidates, c, refracted=None):
    """(found, outward normal, uv) of the nearest back face of the same part
    behind the visible sample, at the same sample; the uv where the
    ``refracted`` direction from the visible point meets that face's plane
    (None: where the camera ray does)."""
    n = target.size
    if frags is None or len(frags) == 0:
        return dr.zeros(mi.Bool, n), dr.zeros(mi.Vector3f, n), dr.zeros(mi.Point2f, n)
    part = dr.gather(mi.UInt32, data.face_part, frags.tri)
    key = rasterize.depth_keys(frags)
    cand = ~frags.front & dr.gather(mi.Bool, candidates, frags.sample)
    cand &= part == dr.gather(mi.UInt32, gb.part, frags.sample)
    cand &= key > dr.gather(mi.UInt64, zbuf, frags.sample)
    back = dr.full(mi.UInt64, EMPTY, n)
    dr.scatter_reduce(dr.ReduceOp.Min, back, key, frags.sample, cand)
    valid, tri, z = rasterize.resolve(back)
    cos_axis = data.camera.axis_cosine(gb.d, c)
    gb2 = interpolate.gbuffer(data, valid, tri, gb.o, gb.d, fallback_t=data.camera.ray_distance(z, cos_axis))
    uv = gb2.uv if refracted is None else interpolate.gbuffer(data, valid, tri, gb.p, refracted).uv
    return valid, gb2.n, uv


def radiance(data, target, gb, zbuf, frags, mat: Dielectrics, active, c=None) -> mi.Spectrum:
    """Colour of the dielectric surfaces at the G-buffer samples ``active``."""
    c = c or data.camera.opaque()
    v = -gb.d
    n = gb.n
    eta = dr.gather(mi.Float, mat.eta, gb.part, active)
    cos1 = dr.dot(n, v)
    outside = cos1 >= 0
    r1_coef, _, _, eta_ti = fresnel_dielectric(cos1, eta)
    r1 = reflect(v, n)
    t1, tir1 = refract(v, n, dr.select(outside, 1.0, eta), dr.select(outside, eta, 1.0))
    ks = kt = mi.Spectrum(1.0)
    si = None
    if mat.textures:
        si = _shading.surface_interaction(gb, data)
        for k, (tks, tkt) in mat.textures.items():
            on = active & (gb.part == k)
            if tks is not None:
                ks = dr.select(on, tks.eval(si, on), ks)
            if tkt is not None:
                kt = dr.select(on, tkt.eval(si, on), kt)
    reflected = r1_coef * ks * _shading.background(data, r1, active)

    # -- the second interface (closed objects seen from outside) -------------------
    kind = dr.gather(mi.UInt32, data.part_kind, gb.part, active)
    two = active & outside & ~tir1
    on_sphere = two & (kind == SPHERE)
    n2 = dr.zeros(mi.Vector3f, dr.width(active))
    uv2 = dr.zeros(mi.Point2f, dr.width(active))
    if dr.any(on_sphere):
        ns, uvs = sphere_exit(data, gb.part, gb.p, t1, on_sphere)
        n2, uv2 = dr.select(on_sphere, ns, n2), dr.select(on_sphere, uvs, uv2)
    found = mi.Bool(on_sphere)
    on_mesh = two & (kind == MESH)
    textured_kt = any(tkt is not None for _, tkt in mat.textures.values())
    if dr.any(on_mesh):
        hit, nb, uvb = mesh_exit(data, target, gb, zbuf, frags, on_mesh, c, t1 if textured_kt else None)
        hit &= on_mesh
        n2, uv2 = dr.select(hit, nb, n2), dr.select(hit, uvb, uv2)
        found |= hit
    # Kt again where the ray leaves, at the exit's own uv (as Mitsuba's path
    # meets the texture twice); squaring the entry's value was wrong for textures
    kt2 = kt
    if textured_kt:
        si2 = mi.SurfaceInteraction3f(si)
        si2.uv = uv2
        for k, (_, tkt) in mat.textures.items():
            if tkt is not None:
                on = found & (gb.part == k)
                kt2 = dr.select(on, tkt.eval(si2, on), kt2)
    i2 = -t1
    r2_coef, _, _, _ = fresnel_dielectric(dr.dot(n2, i2), eta)
    t2, _ = refract(i2, n2, eta, 1.0)
    through = (1.0 - r1_coef) * (1.0 - r2_coef) * kt * kt2 * _shading.background(data, t2, found)
    single = (1.0 - r1_coef) * dr.square(eta_ti) * kt * _shading.background(data, t1, active & ~found)
    transmitted = dr.select(found, through, single)
    return dr.select(active, reflected + dr.select(tir1, 0.0, transmitted), 0.0)


def apply(data, target, gb, zbuf, frags, color, c=None):
    """``color`` with the samples that see a dielectric replaced by its refracted
    and reflected environment."""
    mat = dielectrics(data)
    if mat.count == 0:
        return color
    active = gb.valid & dr.gather(mi.Bool, mat.refractive, gb.part, gb.valid)
    if not dr.any(active):
        return color
    return dr.select(active, radiance(data, target, gb, zbuf, frags, mat, active, c), color)
