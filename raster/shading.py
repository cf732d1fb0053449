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
``albedo``   Od only (no lighting).
=========== ==========================================================================

``S_i`` (shadowing, 1 = lit) is an input: ``visibility(light, k, si, ds)`` returns
an mi.Float per sample for sample ``k`` of ``light`` (None: everything lit).
Area and environment emitters are sampled with ``light.samples`` points of a
fixed rank-1 lattice, rotated per sample by a hash of its index
(Cranley-Patterson): deterministic, unbiased per pixel.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import drjit as dr
import mitsuba as mi

from mitsuba_plugins import ReliefError

MODES = ("lambert", "bsdf", "phong", "albedo")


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


def _lattice_generator(count: int):
    # Rank-1 lattice (k/count, k*g/count) with the Fibonacci-like generator g ~ count/phi.
    g = max(1, int(round(count / ((1 + 5 ** 0.5) / 2))))
    return dr.opaque(mi.UInt32, g)


def background(data, d, active) -> mi.Spectrum:
    """Radiance of the scene's environment emitter seen along ``d`` (0 if none)."""
    env = data.environment
    if env is None:
        return dr.zeros(mi.Spectrum, dr.width(active))
    si = dr.zeros(mi.SurfaceInteraction3f, dr.width(active))
    si.wi = -d
    si.t = dr.inf
    return dr.select(active, env.eval(si, active), 0.0)


def shade(gb, data, mode: str = "lambert", *, phong: Phong | None = None, visibility=None,
          sample_index=None) -> mi.Spectrum:
    """Radiance (or Phong intensity) per G-buffer sample; background where not valid."""
    if mode not in MODES:
        raise ReliefError(f"raster: shading: expected one of {', '.join(MODES)}, got {mode!r}")
    valid = gb.valid
    if not data.parts:
        return background(data, gb.d, ~valid)
    si = surface_interaction(gb, data)
    bsdf = si.shape.bsdf()
    emitter = si.shape.emitter() if data.has_surface_emitters else None
    # Emitters seen directly (area lights), as Mitsuba's integrators add them
    # (null EmitterPtr lanes evaluate to zero).
    if data.has_surface_emitters:
        result = mi.Spectrum(dr.select(valid, emitter.eval(si, valid), 0.0))
    else:
        result = dr.zeros(mi.Spectrum, dr.width(valid))
    odiff = bsdf.eval_diffuse_reflectance(si, valid)
    if mode == "albedo":
        return dr.select(valid, odiff, background(data, gb.d, ~valid))

    cos_i = mi.Frame3f.cos_theta(si.wi)
    two_sided = valid & dr.gather(mi.Bool, data.part_two_sided, gb.part, valid)
    toward_viewer = cos_i >= 0
    n_sh = si.sh_frame.n
    n_view = dr.select(toward_viewer, n_sh, -n_sh)
    lit_side = valid & (toward_viewer | two_sided)
    op = lambda x: dr.opaque(mi.Float, float(x))    # constants as opaque: no recompiles
    if mode == "phong":
        phong = phong or Phong()
        phong.check()
        result += _spectrum(phong.ambient) * op(phong.ka) * odiff
        consts = {"c": [op(x) for x in phong.attenuation], "kd": op(phong.kd), "ks": op(phong.ks),
                  "n": op(phong.exponent), "os": _spectrum(phong.specular)}
    ctx = mi.BSDFContext()
    if sample_index is None:
        sample_index = dr.arange(mi.UInt32, dr.width(valid))

    def term(light, k, u):
        """Contribution of sample ``u`` of ``light`` (without the 1/samples weight)."""
        ds, w = light.emitter.sample_direction(si, u, valid)
        active = valid & (ds.pdf > 0)
        L = ds.d
        if mode == "lambert":
            n_eff = dr.select(two_sided, n_view, n_sh)
            cos_o = dr.maximum(dr.dot(n_eff, L), 0.0)
            c = dr.select(active & lit_side, odiff * (cos_o * (1.0 / math.pi)) * w, 0.0)
        elif mode == "bsdf":
            c = dr.select(active, bsdf.eval(ctx, si, si.to_local(L), active) * w, 0.0)
        else:  # phong, the lecture's model
            if light.kind == "point":
                dist = ds.dist
                ip = w * dist * dist
                c1, c2, c3 = consts["c"]
                fatt = dr.minimum(dr.rcp(c1 + c2 * dist + c3 * dist * dist), 1.0)
            else:
                ip, fatt = w, 1.0
            ndl = dr.dot(n_view, L)
            H = dr.normalize(L - gb.d)
            ndh = dr.maximum(dr.dot(n_view, H), 0.0)
            spec = dr.select(ndl > 0, dr.power(ndh, consts["n"]), 0.0)
            c = fatt * ip * (consts["kd"] * odiff * dr.maximum(ndl, 0.0) + consts["ks"] * consts["os"] * spec)
            c = dr.select(active, c, 0.0)
        if visibility is not None:
            c = c * visibility(light, k, si, ds)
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
        K = light.samples
        g = _lattice_generator(K)
        ru = mi.sample_tea_float32(sample_index, mi.UInt32(2 * light.index))
        rv = mi.sample_tea_float32(sample_index, mi.UInt32(2 * light.index + 1))
        inv_k = dr.opaque(mi.Float, 1.0 / K)
        for k in range(K):
            kk = dr.opaque(mi.UInt32, k)
            # rank-1 lattice point k of K, Cranley-Patterson rotated per sample
            su = (mi.Float(kk) + 0.5) * inv_k + ru
            sv = (mi.Float((kk * g) % K) + 0.5) * inv_k + rv
            u = mi.Point2f(su - dr.floor(su), sv - dr.floor(sv))
            result += term(light, k, u) * inv_k
            dr.eval(result)
    result = dr.select(valid, result, background(data, gb.d, ~valid))
    # Guard against NaN/inf from degenerate input (zero-area uv, NaN parameters).
    finite = dr.isfinite(result[0]) & dr.isfinite(result[1]) & dr.isfinite(result[2]) \
        if mi.is_rgb else dr.isfinite(result[0])
    return dr.select(finite, result, 0.0)
