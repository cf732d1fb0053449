"""Planar reflections (the lecture's "Reflections on a plane surface"): the scene
mirrored in the plane of a mirror and drawn through it.

``method='naive'`` is the lecture's first recipe:

1. draw the inverted (mirrored) model with the z-buffer on;
2. draw the mirror plane with the z-buffer on and blend it with the frame
   buffer (C = R * C_reflection + the mirror's own shading);
3. draw the normal model with the z-buffer on and no blending.

Where the mirror is smaller than the reflection, the inverted model shows
*outside* the mirror too: the lecture's "what if the mirror plane is not big
enough?".  ``method='stencil'`` is the lecture's solution, with the stencil
buffer of :mod:`raster.shadows.stencil`:

1. the mirror into the stencil buffer only (REPLACE 1, colour and depth
   writes masked);
2. the mirrored model with the stencil test EQUAL 1 (and the z-buffer on);
3. clear the depth buffer and draw the actual model (the mirror included
   for depth, so that what stands in front of it hides it);
4. the mirror blended over its samples: C = R * C_reflection + its own
   shading.  The reflection is kept in its own colour buffer between steps 2
   and 4 (a deferred renderer shades after visibility), so step 3 cannot
   overwrite what step 4 blends.

The mirrored model is clipped at the mirror plane (an oblique user clip plane
in GL): what lies behind the mirror is not reflected.  Mirrored triangles
change winding (the reflection has determinant -1), so their facing is
flipped.  Shading of the reflection happens at the *real* points: the
mirrored G-buffer's positions, normals and view directions are reflected
back, so lights, textures and shadow maps are the real world's (shadows of
the reflection come from shadow maps, also when the frame uses volumes).

``R`` (the mirror's reflectance towards the viewer) is the weight of the
mirror BSDF's delta reflection (``bsdf.sample``: 1 for Mitsuba's
``conductor`` with ``material='none'``, Fresnel for a real conductor), or
``reflectance`` if given.
"""
from __future__ import annotations

import math
from dataclasses import replace

import drjit as dr
import mitsuba as mi
import numpy as np

from mitsuba_plugins import ReliefError
from mitsuba_plugins.values import is_real

from ..core import rasterize
from ..core import scene as _scene
from ..core import scene_cache as _scene_cache
from ..surface import shading as _shading
from ..shadows import passes as _shadows
from ..shadows import stencil as _stencil
from ..core.frame import assemble, check_variant
from ..core.passes import gbuffer_pass, geometry_pass, sample_rays
from ..core.rasterize import Target

METHODS = ("stencil", "naive")


def mirror_parts(data, mirror):
    """Parts of the mirror shape (an index into scene.shapes() or a shape id)."""
    parts = [k for k, p in enumerate(data.parts)
             if p.scene_index == mirror or (isinstance(mirror, str) and p.shape.id() == mirror)]
    if not parts:
        raise ReliefError(f"raster.mirror: mirror: no shape {mirror!r} among the scene's shapes "
                          "(give its id or its index into scene.shapes())")
    return parts


def plane(data, parts, eye):
    """(point, unit normal towards the eye) of the mirror's plane; the mirror
    must be planar (all its vertices within 1e-4 of the plane, relative)."""
    f = np.concatenate([np.arange(data.parts[k].first_triangle,
                                  data.parts[k].first_triangle + data.parts[k].triangle_count) for k in parts])
    P = np.stack([np.array(data.positions[i]) for i in range(3)], -1).astype(np.float64)
    F = np.stack([np.array(x) for x in data.faces], -1)[f]
    V = P[np.unique(F.ravel())]
    tri = P[F]
    cr = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n = cr[np.argmax(np.linalg.norm(cr, axis=1))]     # the largest triangle's normal
    if not np.linalg.norm(n) > 0:
        raise ReliefError("raster.mirror: the mirror has no area")
    n /= np.linalg.norm(n)
    p0 = V.mean(0)
    size = max(np.ptp(V, 0).max(), 1e-12)
    if np.abs((V - p0) @ n).max() > 1e-4 * size:
        raise ReliefError("raster.mirror: the mirror is not planar (vertices off its plane by "
                          f"{np.abs((V - p0) @ n).max():.3g})")
    if np.dot(np.asarray(eye) - p0, n) < 0:
        n = -n
    return p0, n


def _reflector(p0, n):
    o = [dr.opaque(mi.Float, float(x)) for x in p0]
    nn = [dr.opaque(mi.Float, float(x)) for x in n]
    N = mi.Vector3f(*nn)

    def point(p):
        d = dr.dot(mi.Vector3f(p[0] - o[0], p[1] - o[1], p[2] - o[2]), N)
        return mi.Point3f(p - 2.0 * d * N)

    def vector(v):
        return mi.Vector3f(v - 2.0 * dr.dot(v, N) * N)
    return point, vector


def _matrix(p0, n):
    R = np.eye(4)
    R[:3, :3] -= 2.0 * np.outer(n, n)
    R[:3, 3] = 2.0 * np.dot(p0, n) * n
    return R


def mirrored(data, p0, n):
    """A SceneData of the scene reflected in the plane (p0, n): positions,
    normals and analytic shapes' transforms reflected (still attached to the
    originals for AD).  Winding is reversed by the reflection; these passes
    cull nothing, and :func:`_unmirror` turns the mesh normals round."""
    point, vector = _reflector(p0, n)
    R = mi.Matrix4f(_matrix(p0, n).astype(np.float32).tolist())
    to_world = R @ data.part_to_world if len(data.parts) else data.part_to_world
    to_object = data.part_to_object @ R if len(data.parts) else data.part_to_object
    return replace(data, positions=point(data.positions), normals=vector(data.normals),
                   part_to_world=to_world, part_to_object=to_object)


def _unmirror(gb, data, p0, n):
    """The mirrored G-buffer at the real points: positions, directions and
    normals reflected back.  A mirrored mesh triangle's geometric normal
    (from its reversed winding) points the wrong way and is negated; reflected
    vertex normals and the analytic sphere/disk normals are right as they are."""
    point, vector = _reflector(p0, n)
    kind = dr.gather(mi.UInt32, data.part_kind, gb.part, gb.valid)
    smooth = dr.gather(mi.Bool, data.part_smooth, gb.part, gb.valid)
    mesh = kind == _scene.MESH
    ng = dr.select(mesh, -vector(gb.ng), vector(gb.ng))
    ns = dr.select(mesh & ~smooth, -vector(gb.n), vector(gb.n))
    return replace(gb, o=point(gb.o), d=vector(gb.d), p=point(gb.p), ng=ng, n=ns,
                   dp_du=vector(gb.dp_du), dp_dv=vector(gb.dp_dv))


def _frags_of(data, target, c, *, only=None, exclude=None):
    frags, _ = geometry_pass(data, target, c=c)
    if len(frags) == 0:
        return frags
    part = dr.gather(mi.UInt32, data.face_part, frags.tri)
    keep = dr.full(mi.Bool, True, len(frags))
    if only is not None:
        keep &= dr.gather(mi.Bool, _scene.part_mask(data, only), part)
    if exclude is not None:
        keep &= ~dr.gather(mi.Bool, _scene.part_mask(data, exclude), part)
    return frags.subset(keep)


def _clip_behind(frags, data, target, c, p0, n):
    """Mirrored fragments whose mirrored point lies behind the mirror plane
    (their real point in front of it): the user clip plane."""
    if len(frags) == 0:
        return frags
    o, d = sample_rays(data, target, frags.sample, c)
    # an orthographic camera's depth is its warped z', not camera z
    p = o + d * data.camera.ray_distance(frags.depth, data.camera.axis_cosine(d, c))
    N = mi.Vector3f(*[dr.opaque(mi.Float, float(x)) for x in n])
    P0 = mi.Point3f(*[dr.opaque(mi.Float, float(x)) for x in p0])
    return frags.subset(dr.dot(p - P0, N) <= 0)


def _reflectance_values(v):
    """``reflectance`` as a list of 1 or 3 non-negative floats (None: the BSDF's)."""
    if v is None:
        return None
    vals = [v] if is_real(v) else list(v) if isinstance(v, (list, tuple, np.ndarray)) else None
    if vals is None or len(vals) not in (1, 3) or not all(is_real(x) and 0 <= x < math.inf for x in vals):
        raise ReliefError(f"raster.mirror: reflectance: expected a non-negative number or three (RGB), got {v!r}")
    return [float(x) for x in vals]


def _reflectance(gb, data, mask, reflectance):
    if reflectance is not None:
        v = reflectance
        return mi.Spectrum(float(v)) if len(v) == 1 else mi.Spectrum(*v)
    si = _shading.surface_interaction(gb, data)
    bsdf = si.shape.bsdf()
    # the delta reflection lobe alone: with all lobes a plastic's sample picked
    # its diffuse lobe (no reflection), or weighted F by 1 / P(specular)
    ctx = mi.BSDFContext()
    ctx.type_mask = int(mi.BSDFFlags.DeltaReflection)
    bs, w = bsdf.sample(ctx, si, 0.5, mi.Point2f(0.5, 0.5), mask)
    delta = (bs.sampled_type & mi.UInt32(int(mi.BSDFFlags.DeltaReflection))) != 0
    return dr.select(mask & delta & (bs.pdf > 0), w, 0.0)


def render(scene, mirror, *, method: str = "stencil", spp: int = 1, shading: str = "lambert",
           shadows: str = "none", shadow_map=None, reflectance=None, phong=None, sensor=None,
           light_samples: int | None = None):
    """Render ``scene`` with the planar ``mirror`` (shape index or id) by the
    lecture's ``method`` ('stencil' or 'naive'); returns a raster.core.frame.Frame
    (AOVs of the actual scene; ``stencil``: the mirror mask of step 1).

    =============== ===============================================================
    ``mirror``      the mirror shape: index into scene.shapes() or its id; planar
    ``method``      'stencil' (the four-step stencil method) or 'naive'
    ``spp``         samples per pixel (a square), as raster.render
    ``shading``     as raster.render ('lambert', 'bsdf', 'phong', ...)
    ``shadows``     as raster.render for the actual scene; the reflection uses
                    shadow maps unless 'none'
    ``reflectance`` R of the mirror (float or RGB); default: its BSDF's delta reflection
    =============== ===============================================================
    """
    if method not in METHODS:
        raise ReliefError(f"raster.mirror: method: expected one of {', '.join(METHODS)}, got {method!r}")
    reflectance = _reflectance_values(reflectance)
    _shadows.check(shadows)
    check_variant()
    data = _scene_cache.scene_data(scene, sensor=sensor, light_samples=light_samples)
    cam = data.camera
    target = Target.for_spp(cam.width, cam.height, spp)
    c = cam.opaque()
    H, W = cam.height, cam.width
    mparts = mirror_parts(data, mirror)
    p0, n = plane(data, mparts, cam.origin)

    # the actual scene (mirror included): visibility, G-buffer, shading
    _, zbuf = geometry_pass(data, target, c=c, keep_fragments=False)
    gb = gbuffer_pass(data, target, zbuf, c=c)
    sp = _shadows.ShadowPass(data, target, zbuf, gb, shadows, shadow_map, c=c)
    color = _shading.shade(gb, data, shading, phong=phong, visibility=sp.combined(None),
                           sample_index=sp.sample_index)
    on_mirror = gb.valid & dr.gather(mi.Bool, _scene.part_mask(data, mparts), gb.part, gb.valid)

    # the inverted model, clipped at the mirror plane
    mdata = mirrored(data, p0, n)
    mfrags = _clip_behind(_frags_of(mdata, target, c, exclude=mparts), mdata, target, c, p0, n)
    if method == "stencil":
        # 1. the mirror into the stencil buffer only
        mirror_frags = _frags_of(data, target, c, only=mparts)
        st1 = _stencil.State.both(_stencil.Face(func="always", ref=1, dppass="replace"), stencil_test=True,
                                  depth_test=False, depth_write=False, color_write=False)
        s = _stencil.draw(mirror_frags, st1, rasterize.clear_depth(target), _stencil.clear(target.size)).stencil
        # 2. the mirrored model where the stencil is 1, z-buffer on
        st2 = _stencil.State.both(_stencil.Face(func="equal", ref=1), stencil_test=True)
        zref = _stencil.draw(mfrags, st2, rasterize.clear_depth(target), s, need_passed=False).depth
        inside = s == 1
    else:
        # 1. the inverted model with the z-buffer, everywhere
        zref = rasterize.depth_test(mfrags, rasterize.clear_depth(target))
        s = None
        inside = None
    gbm = gbuffer_pass(mdata, target, zref, c=c)
    gbr = _unmirror(gbm, data, p0, n)
    refl_shadows = "none" if shadows == "none" else "map"
    spr = _shadows.ShadowPass(data, target, zref, gbr, refl_shadows, shadow_map, c=c)
    crefl = _shading.shade(gbr, data, shading, phong=phong, visibility=spr.combined(None),
                           sample_index=spr.sample_index)
    Rm = _reflectance(gb, data, on_mirror, reflectance)
    if method == "stencil":
        # 3./4. actual model (mirror in its depth) then the mirror blended over its samples
        crefl = dr.select(inside, crefl, 0.0)
        final = color + dr.select(on_mirror, Rm * crefl, 0.0)
    else:
        # 2. the mirror blended over the inverted model; 3. the normal model over both
        T = data.triangle_count
        shifted = mfrags if len(mfrags) == 0 else \
            rasterize.Fragments(mfrags.sample, mfrags.tri + T, mfrags.depth, mfrags.front)
        zall = rasterize.depth_test(shifted, rasterize.clear_depth(target))
        zall = rasterize.depth_test(_frags_of(data, target, c), zall)
        _, tri_all, _ = rasterize.resolve(zall)
        valid_all = zall != mi.UInt64(rasterize.EMPTY)
        inv_vis = valid_all & (tri_all >= T)
        final = dr.select(inv_vis, crefl, color + dr.select(on_mirror, Rm * crefl, 0.0))
    sten = dr.zeros(mi.UInt32, target.size) if s is None else s
    rep_stencil = mi.TensorXu(dr.gather(mi.UInt32, sten, target.representative_samples()), shape=(H, W))
    return assemble(data, target, gb, final, lit=sp.lit(), stencil=rep_stencil)
