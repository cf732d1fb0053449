"""Deferred shading of visible samples: the lecture's illumination model and a
radiometric mode that matches Mitsuba's ``direct`` integrator.

Materials and lights are evaluated by Mitsuba itself, vectorized over the
visible samples through ``mi.ShapePtr``/``mi.BSDFPtr`` dispatch, on a
``mi.SurfaceInteraction3f`` built from the G-buffer
(:func:`surface_interaction`): textures (``bsdf.eval_diffuse_reflectance``:
bitmap lookups with Mitsuba's own filtering and wrap modes), BSDFs
(``bsdf.eval``), lights (``emitter.sample_direction``: intensity/r^2 for point
lights, the spot falloff, irradiance of directional lights, area and
environment emitters with their pdf) and directly seen emitters
(``emitter.eval``).  Units and conventions are therefore Mitsuba's, and every
parameter reachable by ``mi.traverse`` is differentiable through Dr.Jit AD.

Modes (``mode``):

=========== ==========================================================================
``lambert``  radiometric diffuse: albedo/pi * E * max(N.L, 0) with E the irradiance a
             light delivers (I/r^2 for a point light), albedo the BSDF's diffuse
             reflectance; one-sided like Mitsuba's ``diffuse`` (black from behind
             unless the BSDF is ``twosided``).  Equals ``direct`` on diffuse scenes.
``bsdf``     radiometric, Mitsuba's full ``bsdf.eval`` (cosine included) per light:
             ``direct`` without shadows for any non-delta BSDF.
``phong``    the lecture's model
             I = Ia Ka Od + sum_i S_i fatt_i Ip_i [kd Od (N.L) + Ks Os (N.H)^n]
             with Od the diffuse reflectance, Ip the light's intensity (W/sr for
             point/spot lights, irradiance for directional ones),
             fatt = min(1 / (c1 + c2 d + c3 d^2), 1), H = normalize(L + V),
             N turned towards the viewer; constants in :class:`Phong`.
``xtoon``    X-Toon (Barla et al. 2006, :mod:`raster.surface.xtoon`): the toon map at
             (tone = N.L of the first delta light, detail D by depth, orientation or
             highlight), times Od if :attr:`XToon.modulate`; constants in :class:`XToon`.
``albedo``   Od only (no lighting).
=========== ==========================================================================

Surface detail in the non-Mitsuba modes (lambert, phong, xtoon, albedo):

* ``texture_filter='trilinear'``: a bitmap diffuse reflectance is looked up by
  :mod:`raster.surface.texture` with GL trilinear mipmapping (level of detail from the
  per-pixel uv derivatives of the G-buffer) instead of Mitsuba's bilinear
  ``eval`` (``'mitsuba'``, the default, equals Mitsuba's image).
* normal maps (``normalmap``/``relief_normalmap`` wrappers): n = 2 rgb - 1 is
  taken in Mitsuba's shading frame (s along dp/du, t = n x s, as Mitsuba's
  ``normalmap`` reads it; :func:`mapped_normals`) and replaces N.  Mode
  ``bsdf`` instead runs Mitsuba's own wrapper, bump maps included.

``S_i`` (shadowing, 1 = lit) is an input: ``visibility(light, k, si, ds)`` returns
an mi.Float per sample for sample ``k`` of ``light`` (None: everything lit).
Area emitters are sampled with ``light.samples`` points of a fixed rank-1
lattice, rotated per sample by a hash of its index (Cranley-Patterson):
deterministic, unbiased per pixel.  Environment emitters in the lambert and
bsdf modes: the exact unshadowed integral minus the occluded part over
``light.samples`` median-cut directions (:mod:`raster.surface.environment_light`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import drjit as dr
import mitsuba as mi

from mitsuba_plugins import ReliefError

from . import area_light_points as _area_points
from . import environment_light as _envlight
from . import environment_mis as _env_mis
from . import lattice as _lattice
from . import normal_filter as _normal_filter
from . import xtoon as X
from .tangent_lighting import TangentSpace, mapped_tangent_normals
from .tangent_lighting import check as _check_lighting

MODES = ("lambert", "bsdf", "phong", "xtoon", "albedo")
TEXTURE_FILTERS = ("mitsuba", "trilinear")


@dataclass
class Phong:
    """Constants of the lecture's illumination model (``mode='phong'``).

    ================ ==========================================================
    ``ambient``      Ia, ambient intensity (RGB or float), default 0.1
    ``ka``           ambient coefficient, default 1
    ``kd``           diffuse coefficient, default 1
    ``ks``           specular coefficient, default 0.5
    ``specular``     Os, specular colour (RGB or float), default 1
    ``exponent``     n, Phong exponent, default 32
    ``attenuation``  (c1, c2, c3) of fatt = min(1/(c1 + c2 d + c3 d^2), 1),
                     default (0, 0, 1): inverse-square
    ================ ==========================================================
    """
    ambient: object = 0.1
    ka: float = 1.0
    kd: float = 1.0
    ks: float = 0.5
    specular: object = 1.0
    exponent: float = 32.0
    attenuation: tuple = (0.0, 0.0, 1.0)

    def check(self):
        c = tuple(self.attenuation)
        if len(c) != 3 or min(c) < 0 or sum(c) <= 0:
            raise ReliefError(f"raster: Phong.attenuation: expected three coefficients >= 0, "
                              f"not all zero, got {self.attenuation!r}")
        if not self.exponent >= 0:
            raise ReliefError(f"raster: Phong.exponent: expected a number >= 0, got {self.exponent!r}")


@dataclass
class XToon:
    """Constants of X-Toon shading (``mode='xtoon'``; see :mod:`raster.surface.xtoon`).

    ================ ==========================================================
    ``texture``      toon map (:class:`raster.surface.texture.Texture` or an (H, W[, C])
                     array; u = tone, row 0 = full detail); default: the
                     procedural three-band map of :func:`raster.surface.xtoon.default_toon_texture`
    ``detail``       'depth' (default), 'orientation' or 'highlight'
    ``z_min``        depth mode: full detail up to this distance (default: the
                     nearest visible distance)
    ``z_max``        depth mode: no detail from here on (default: the farthest)
    ``r``            orientation mode: D = abs(N.V)^r, default 1
    ``s``            highlight mode: D = abs(R.V)^s, default 8
    ``tone_mode``    'clamp' (max(N.L, 0), default) or 'half' ((N.L + 1)/2)
    ``modulate``     multiply by the diffuse reflectance Od (default False)
    ================ ==========================================================
    """
    texture: object = None
    detail: str = "depth"
    z_min: float | None = None
    z_max: float | None = None
    r: float = 1.0
    s: float = 8.0
    tone_mode: str = "clamp"
    modulate: bool = False


def _spectrum(v):
    if isinstance(v, (int, float)):
        return mi.Spectrum(float(v))
    v = [float(x) for x in v]
    if len(v) != 3:
        raise ReliefError(f"raster: expected a float or an RGB triple, got {v!r}")
    return mi.Spectrum(*v) if mi.is_rgb else mi.Spectrum(sum(v) / 3)


def _frame(n, dp_du):
    # Mitsuba's mesh shading frame: s = Gram-Schmidt of dp_du against n, t = n x s.
    s = dp_du - n * dr.dot(n, dp_du)
    s2 = dr.squared_norm(s)
    ok = (s2 > 1e-20) & dr.isfinite(s2)
    f = mi.Frame3f(n)
    s = dr.select(ok, s * dr.rsqrt(dr.select(ok, s2, 1.0)), f.s)
    fr = mi.Frame3f(s, dr.cross(n, s), n)
    return fr


def surface_interaction(gb, data) -> mi.SurfaceInteraction3f:
    """A Mitsuba SurfaceInteraction3f at the G-buffer's visible points."""
    n = dr.width(gb.valid)
    si = dr.zeros(mi.SurfaceInteraction3f, n)
    si.t = gb.t
    si.p = gb.p
    si.n = gb.ng
    si.uv = gb.uv
    si.dp_du = gb.dp_du
    si.dp_dv = gb.dp_dv
    si.sh_frame = _frame(gb.n, gb.dp_du)
    si.wi = si.to_local(-gb.d)
    si.shape = dr.gather(mi.ShapePtr, data.part_shape, gb.part, gb.valid)
    si.prim_index = gb.tri
    si.time = 0.0
    return si


def part_bsdfs(gb, data):
    """``si.shape.bsdf()`` per sample, gathered from a per-part table of BSDF
    pointers instead of a vectorized call on the shapes."""
    cached = getattr(data, "_part_bsdf_table", None)
    if cached is None or cached[0] is not data.parts:
        cached = (data.parts, mi.BSDFPtr([p.shape.bsdf() for p in data.parts]))
        data._part_bsdf_table = cached
    return dr.gather(mi.BSDFPtr, cached[1], gb.part, gb.valid)


# Scenes with at most this many distinct BSDFs evaluate Od by one masked direct
# call per BSDF rather than a vectorized call through BSDF pointers.
UNROLL_BSDFS = 4


def _unrolled_diffuse_reflectance(gb, data, si):
    """``eval_diffuse_reflectance`` per distinct BSDF, each on its own lanes
    (None when there are more than UNROLL_BSDFS of them)."""
    cached = getattr(data, "_bsdf_unroll", None)
    if cached is None or cached[0] is not data.parts:
        uniq, which = [], []
        for p in data.parts:
            b = p.shape.bsdf()
            k = next((j for j, u in enumerate(uniq) if u is b), None)
            if k is None:
                uniq.append(b)
                k = len(uniq) - 1
            which.append(k)
        cached = (data.parts, uniq, mi.UInt32(which) if len(uniq) <= UNROLL_BSDFS else None)
        data._bsdf_unroll = cached
    _, uniq, which = cached
    if which is None:
        return None
    idx = dr.gather(mi.UInt32, which, gb.part, gb.valid) if len(uniq) > 1 else None
    od = dr.zeros(mi.Spectrum, dr.width(gb.valid))
    for j, b in enumerate(uniq):
        active = gb.valid if idx is None else gb.valid & (idx == j)
        od = dr.select(active, b.eval_diffuse_reflectance(si, active), od)
    return od


def _xtoon(gb, data, si, n, odiff, xt: XToon, valid):
    lights = [l for l in data.lights if l.samples == 1]
    if not lights:
        raise ReliefError("raster: shading 'xtoon' needs a point, spot or directional light")
    tex = X.default_toon_texture() if xt.texture is None else X.toon_texture(xt.texture)
    ds, _ = lights[0].emitter.sample_direction(si, mi.Point2f(0.5, 0.5), valid)
    v = -gb.d
    n = dr.select(dr.dot(n, v) >= 0, n, -n)
    if xt.detail == "depth":
        z_min, z_max = xt.z_min, xt.z_max
        if z_min is None or z_max is None:
            lo = float(dr.min(dr.select(valid, gb.t, dr.inf))[0]) if dr.any(valid) else 1.0
            hi = float(dr.max(dr.select(valid, gb.t, 0.0))[0]) if dr.any(valid) else 2.0
            z_min = lo if z_min is None else z_min
            z_max = max(hi, z_min * 1.0001) if z_max is None else z_max
        value = X.xtoon(tex, n, ds.d, z=gb.t, mode="depth", z_min=z_min, z_max=z_max,
                        tone_mode=xt.tone_mode)
    else:
        value = X.xtoon(tex, n, ds.d, v=v, mode=xt.detail, r=xt.r, s=xt.s, tone_mode=xt.tone_mode)
    value = mi.Spectrum(value) if not isinstance(value, list) else mi.Spectrum(value[0])
    if xt.modulate:
        value = value * odiff
    return dr.select(valid, value, background(data, gb.d, ~valid))


def _diffuse_parts(data) -> mi.Bool:
    """Bool per part: its BSDF is ``diffuse`` (alone or two-sided), cached on ``data``."""
    cached = getattr(data, "_relief_diffuse_parts", None)
    if cached is None or cached[0] is not data.parts:
        cached = (data.parts, [_envlight.is_diffuse(p.shape.bsdf()) for p in data.parts])
        cached += (mi.Bool(cached[1]),)
        data._relief_diffuse_parts = cached
    return cached


def _environment(light, si, gb, data, mode, bsdf, odiff, lobe, visibility, result, *, n_eff, lit_side):
    """``result`` plus the light of environment emitter ``light``: the unshadowed
    integral (irradiance table for diffuse surfaces, per-pixel importance
    samples for other BSDFs), minus what its median-cut directions find
    occluded (:mod:`raster.surface.environment_light`)."""
    valid = gb.valid
    K = light.samples
    env = _envlight.prepare(light.emitter, K)
    flags, table = _diffuse_parts(data)[1:]
    if mode == "lambert":
        diffuse, exact = valid, True
    else:
        diffuse = valid & dr.gather(mi.Bool, table, gb.part, valid)
        exact = all(flags)
    # diffuse: albedo E(n) / pi on the side the BSDF lights (Mitsuba's diffuse is
    # one-sided in its shading frame unless two-sided)
    n_lit = n_eff if mode == "lambert" else dr.select(mi.Frame3f.cos_theta(si.wi) >= 0, si.sh_frame.n,
                                                       -si.sh_frame.n)
    side = lit_side if mode == "lambert" else valid & ((mi.Frame3f.cos_theta(si.wi) > 0) | dr.gather(
        mi.Bool, data.part_two_sided, gb.part, valid))
    U = odiff * env.irradiance(n_lit) * (1.0 / math.pi)
    result += dr.select(diffuse & side, U, 0.0)
    dr.eval(result)
    if not exact:
        # other BSDFs: U by emitter and BSDF samples, multiple importance sampled
        result = _env_mis.unshadowed(light.emitter, si, bsdf, lambda ds, w: lobe(light, ds, w),
                                     valid & ~diffuse, K, light.index, result)
    if visibility is None:
        return result
    n = dr.width(valid)
    for k in range(K):
        # the occluded part: sum_k f(w_k) cos P_k (S_k - 1), directions of equal power
        ds = _envlight.direction_sample(env.directions[k], n)
        c = lobe(light, ds, _envlight.spectrum(env.power[k]))
        S = visibility(light, k, si, ds)
        result += c * (S - 1.0)
        dr.eval(result)
    return result


def background(data, d, active) -> mi.Spectrum:
    """Radiance of the scene's environment emitter seen along ``d`` (0 if none)."""
    env = data.environment
    if env is None:
        return dr.zeros(mi.Spectrum, dr.width(active))
    si = dr.zeros(mi.SurfaceInteraction3f, dr.width(active))
    si.wi = -d
    si.t = dr.inf
    return dr.select(active, env.eval(si, active), 0.0)


def _part_mask(gb, k):
    return gb.valid & (gb.part == k)


def diffuse_reflectance(gb, data, si, bsdf, texture_filter: str = "mitsuba"):
    """Od per sample: Mitsuba's ``eval_diffuse_reflectance``, or with
    ``texture_filter='trilinear'`` a mipmapped lookup of the parts' bitmaps."""
    od = _unrolled_diffuse_reflectance(gb, data, si)
    if od is None:
        od = bsdf.eval_diffuse_reflectance(si, gb.valid)
    if texture_filter == "trilinear" and gb.duv_dx is not None:
        for k, part in enumerate(data.parts):   # one masked lookup per textured part
            m = part.material
            if m is None or m.reflectance is None:
                continue
            tex = m.texture("reflectance")
            active = _part_mask(gb, k)
            val = tex.sample(gb.uv, gb.duv_dx, gb.duv_dy, active)
            val = mi.Spectrum(val) if tex.channels in (1, 3) else mi.Spectrum(val[0])
            od = dr.select(active, val, od)
    return od


def mapped_normals(gb, data, frame):
    """Shading normals with the parts' normal maps applied (``frame.n`` where
    a part has none): n = 2 rgb - 1 in Mitsuba's shading frame (s along
    dp/du, t = n x s), as Mitsuba's ``normalmap`` reads it, so that one scene
    means one surface in both renderers.  (The lecture's per-vertex frame with
    B = sign (N x T), :mod:`raster.surface.tangent`, flips t wherever uv is
    left-handed: Mitsuba's sphere, some cube faces.)"""
    if not _has_normal_maps(data):
        return frame.n
    c = mapped_tangent_normals(gb, data)
    return frame.s * c.x + frame.t * c.y + frame.n * c.z


def _has_normal_maps(data) -> bool:
    """Whether a part's BSDF wraps a bitmap normal map the raster reads itself."""
    return any(p.material is not None and p.material.normal_map is not None for p in data.parts)


def mapped_lambert_frame(n_map, n_geo, v, L, front, two_sided, outer):
    """(normal, lit) of a diffuse BSDF under Mitsuba's normal-map wrapper at
    directions v (to the eye) and L (to the light), all in one space: the
    wrapper shades in the perturbed frame n_map and lights only where L lies
    on the same side of it and of the shading frame n_geo (Mitsuba's
    normalmap: cos θo · cos θo' > 0); the diffuse BSDF needs v and L above
    its frame.  Two-sided: ``outer`` (twosided(normalmap(...))) mirrors v and
    L about the tangent plane on the back (``~front``), which mirrors n_map
    (n − 2 (n·n_geo) n_geo); a twosided inside the wrapper flips by the
    perturbed frame's own side (−n_map)."""
    mirrored = n_map - 2.0 * dr.dot(n_map, n_geo) * n_geo
    inner_flip = two_sided & ~outer & (dr.dot(n_map, v) < 0)
    n = dr.select(outer & ~front, mirrored, dr.select(inner_flip, -n_map, n_map))
    side = dr.select(outer & ~front, -1.0, 1.0) * dr.dot(n_geo, L) * dr.dot(dr.select(outer, n, n_map), L)
    return n, (side > 0) & (dr.dot(n, v) > 0) & (dr.dot(n, L) > 0)


def shade(gb, data, mode: str = "lambert", *, phong: Phong | None = None, xtoon: XToon | None = None,
          visibility=None, sample_index=None, texture_filter: str = "mitsuba",
          lighting: str = "world", normal_filter: str | None = "toksvig") -> mi.Spectrum:
    """Radiance (or Phong / X-Toon intensity) per G-buffer sample; background
    where not valid."""
    if mode not in MODES:
        raise ReliefError(f"raster: shading: expected one of {', '.join(MODES)}, got {mode!r}")
    _check_lighting(lighting)
    if texture_filter not in TEXTURE_FILTERS:
        raise ReliefError(f"raster: texture_filter: expected one of {', '.join(TEXTURE_FILTERS)}, "
                          f"got {texture_filter!r}")
    valid = gb.valid
    if not data.parts:
        return background(data, gb.d, ~valid)
    si = surface_interaction(gb, data)
    bsdf = part_bsdfs(gb, data)
    emitter = si.shape.emitter() if data.has_surface_emitters else None
    # Emitters seen directly (area lights), as Mitsuba's integrators add them
    # (null EmitterPtr lanes evaluate to zero).
    if data.has_surface_emitters:
        result = mi.Spectrum(dr.select(valid, emitter.eval(si, valid), 0.0))
    else:
        result = dr.zeros(mi.Spectrum, dr.width(valid))
    odiff = diffuse_reflectance(gb, data, si, bsdf, texture_filter)
    if mode == "albedo":
        return dr.select(valid, odiff, background(data, gb.d, ~valid))

    cos_i = mi.Frame3f.cos_theta(si.wi)
    two_sided = valid & dr.gather(mi.Bool, data.part_two_sided, gb.part, valid)
    toward_viewer = cos_i >= 0
    n_sh = si.sh_frame.n
    if mode == "xtoon":
        return _xtoon(gb, data, si, mapped_normals(gb, data, si.sh_frame), odiff, xtoon or XToon(), valid)
    space = None    # lighting='tangent': L, V, H and N in tangent space (raster.surface.tangent_lighting)
    if lighting == "tangent" and mode in ("lambert", "phong"):
        space = TangentSpace(gb, data, si.sh_frame)     # decodes the normal maps itself
        n_sh = space.n
    elif mode != "bsdf":    # Mitsuba's wrappers perturb the frame themselves in 'bsdf'
        n_sh = mapped_normals(gb, data, si.sh_frame)
    n_view = dr.select(toward_viewer, n_sh, -n_sh)
    lit_side = valid & (toward_viewer | two_sided)
    mapped = mode == "lambert" and _has_normal_maps(data)
    if mapped:
        v_eye = -gb.d if space is None else space(-gb.d)
        n_geo = si.sh_frame.n if space is None else mi.Vector3f(0.0, 0.0, 1.0)
        outer = two_sided & dr.gather(mi.Bool, mi.Bool([p.material is not None and p.material.two_sided_outer
                                                         for p in data.parts]), gb.part, valid)
    op = lambda x: dr.opaque(mi.Float, float(x))    # constants as opaque: no recompiles
    if mode == "phong":
        phong = phong or Phong()
        phong.check()
        result += _spectrum(phong.ambient) * op(phong.ka) * odiff
        consts = {"c": [op(x) for x in phong.attenuation], "kd": op(phong.kd), "ks": op(phong.ks),
                  "n": op(phong.exponent), "os": _spectrum(phong.specular)}
    ctx = mi.BSDFContext()
    if sample_index is None:     # a shadow pass's callback knows the index its pass needs
        sample_index = getattr(visibility, "sample_index", None)
    # mode 'bsdf': minified normal maps over glossy BSDFs filtered (raster.surface.normal_filter)
    flt = _normal_filter.NormalFilter(gb, data, si) if mode == "bsdf" and normal_filter else None
    if sample_index is None:
        sample_index = dr.arange(mi.UInt32, dr.width(valid))

    def term(light, k, u):
        """Contribution of sample ``u`` of ``light`` (without the 1/samples weight)."""
        if visibility is not None and light.kind == "area" and _area_points.needs_fixed_points(light.emitter):
            # shadows need one light point per sample for the whole frame
            ds, w = _area_points.sample_direction(light.emitter, si, u, valid)
        else:
            ds, w = light.emitter.sample_direction(si, u, valid)
        c = lobe(light, ds, w)
        if visibility is not None:
            c = c * visibility(light, k, si, ds)
        return c

    def lobe(light, ds, w):
        """Unshadowed contribution of light arriving along ``ds`` with weight ``w``."""
        active = valid & (ds.pdf > 0)
        L = ds.d if space is None else space(ds.d)
        if mode == "lambert":
            n_eff = dr.select(two_sided, n_view, n_sh)
            cos_o = dr.maximum(dr.dot(n_eff, L), 0.0)
            lit = active & lit_side
            if mapped:
                n_eff, same_side = mapped_lambert_frame(n_sh, n_geo, v_eye, L, toward_viewer, two_sided,
                                                        outer)
                cos_o = dr.maximum(dr.dot(n_eff, L), 0.0)
                lit = active & valid & same_side
            c = dr.select(lit, odiff * (cos_o * (1.0 / math.pi)) * w, 0.0)
        elif mode == "bsdf":
            wo = si.to_local(L)
            f = flt.eval(si, wo, lambda rest: bsdf.eval(ctx, si, wo, active & rest)) if flt \
                else bsdf.eval(ctx, si, wo, active)
            c = dr.select(active, f * w, 0.0)
        else:  # phong, the lecture's model
            if light.kind == "point":
                dist = ds.dist
                ip = w * dist * dist
                c1, c2, c3 = consts["c"]
                fatt = dr.minimum(dr.rcp(c1 + c2 * dist + c3 * dist * dist), 1.0)
            else:
                ip, fatt = w, 1.0
            ndl = dr.dot(n_view, L)
            H = dr.normalize(L - (gb.d if space is None else space(gb.d)))
            ndh = dr.maximum(dr.dot(n_view, H), 0.0)
            spec = dr.select(ndl > 0, dr.power(ndh, consts["n"]), 0.0)
            c = fatt * ip * (consts["kd"] * odiff * dr.maximum(ndl, 0.0) + consts["ks"] * consts["os"] * spec)
            c = dr.select(active, c, 0.0)
        return c

    # Delta lights: one term each, fused into one kernel.
    for light in data.lights:
        if light.samples == 1:
            result += term(light, 0, mi.Point2f(0.5, 0.5))
    # Sampled lights: one kernel per sample, identical up to opaque constants
    # (compiled once, however many samples).
    sampled = [light for light in data.lights if light.samples > 1]
    if sampled:
        dr.eval(si, odiff, result, two_sided, lit_side, n_view)
    for light in sampled:
        if light.kind == "infinite" and mode in ("lambert", "bsdf"):
            result = _environment(light, si, gb, data, mode, bsdf, odiff, lobe, visibility, result,
                                  n_eff=dr.select(two_sided, n_view, n_sh), lit_side=lit_side)
            continue
        K = light.samples
        g = _lattice.generator(K)
        ru = mi.sample_tea_float32(sample_index, mi.UInt32(2 * light.index))
        rv = mi.sample_tea_float32(sample_index, mi.UInt32(2 * light.index + 1))
        inv_k = dr.opaque(mi.Float, 1.0 / K)
        for k in range(K):
            result += term(light, k, _lattice.point(k, K, g, ru, rv)) * inv_k
            dr.eval(result)
    result = dr.select(valid, result, background(data, gb.d, ~valid))
    # Guard against NaN/inf from degenerate input (zero-area uv, NaN parameters).
    finite = dr.isfinite(result[0]) & dr.isfinite(result[1]) & dr.isfinite(result[2]) \
        if mi.is_rgb else dr.isfinite(result[0])
    return dr.select(finite, result, 0.0)
