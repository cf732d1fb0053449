"""Microfacet lobes widened by a slope variance (Toksvig 2004): the glossy
BSDFs whose normal and bump maps :mod:`raster.surface.normal_filter` filters.

A footprint whose normals spread with per-axis slope variance sigma^2 around
their mean is shaded as one lobe whose roughness is widened with Blinn-Phong's
correspondence to Beckmann, s = 2 / alpha^2 - 2 (Walter et al. 2007), and
Toksvig's 1/s' = 1/s + sigma^2: alpha'^2 = alpha^2 + 2 sigma^2 per axis.
The glossy part of each lobe is written out as Mitsuba 3.9.1 evaluates it
(read from its ``roughconductor.cpp`` / ``roughplastic.cpp``) on the widened
distribution; at sigma^2 = 0 it is Mitsuba's own value. alpha' is not
clamped: clamping it at 1 made strongly minified bump maps' highlights 28-33 %
too bright.

* ``roughconductor`` (uniform parameters; Beckmann or GGX, isotropic or
  anisotropic): f cos theta_o = specular_reflectance F_conductor(eta, k; wi.H)
  D G / (4 cos theta_i).
* ``roughplastic`` (uniform specular_reflectance; Beckmann or GGX, always
  isotropic): the glossy component specular_reflectance F_dielectric(eta; wi.H)
  D G / (4 cos theta_i), plus the diffuse component as Mitsuba's own
  roughplastic evaluates it (``BSDFContext`` restricted to diffuse reflection:
  its rough transmittances t_i t_o of the unwidened alpha, eta, ``nonlinear``,
  any diffuse_reflectance texture), averaged over four sigma points of the
  footprint's normals (each its own perturbed frame, flipped where invalid as
  the wrapper flips; unscented transform).
"""
from __future__ import annotations

import re

import drjit as dr
import mitsuba as mi

from mitsuba_plugins.tangent_frame import flip_invalid, frame_around

_DISTRIBUTIONS = {"beckmann": mi.MicrofacetType.Beckmann, "ggx": mi.MicrofacetType.GGX}


def lobe_of(bsdf):
    """The widened lobe of a nested BSDF: a ConductorLobe or PlasticLobe whose
    ``ok`` says whether it is one with uniform parameters."""
    if bsdf is not None and bsdf.class_name() == "RoughPlastic":
        return PlasticLobe(bsdf)
    return ConductorLobe(bsdf)


def widened_alpha(alpha, var):
    """Toksvig with s = 2 / alpha^2 - 2 (Walter et al. 2007): alpha'^2 = alpha^2 + 2 sigma^2.
    Not clamped: a footprint whose slopes spread wider than alpha = 1 (strong
    minified bump maps) needs the wider lobe; clamping at 1 kept its highlight
    narrow and 28-33 % too bright."""
    return dr.sqrt(dr.fma(alpha, alpha, 2.0 * var))


def _distribution(text):
    m = re.search(r"distribution\s*=\s*(\w+)", text)
    return None if m is None else _DISTRIBUTIONS.get(m.group(1))


def _scalar(params, key):
    return mi.Float(dr.ravel(params[key])[0])


def _color(params, key, default):
    return mi.Color3f(params[key]) if key in params.keys() else mi.Color3f(default)


def _microfacet(wi, wo, distr, active):
    """(active on the front side, D(H), G(wi, wo, H), wi . H) of the half vector H."""
    cos_i, cos_o = mi.Frame3f.cos_theta(wi), mi.Frame3f.cos_theta(wo)
    active = active & (cos_i > 0.0) & (cos_o > 0.0)
    h = dr.normalize(wo + wi)
    D = distr.eval(h)
    return active & (D != 0.0), D, distr.G(wi, wo, h), dr.dot(wi, h)


class ConductorLobe:
    """A uniform ``roughconductor``'s parameters: distribution, alpha_u,
    alpha_v, eta, k, specular_reflectance (``ok`` False if it is not one)."""

    def __init__(self, bsdf):
        # RGB only (its Fresnel term is a Color3f): in a mono variant Mitsuba's
        # wrapper shades it unfiltered, as it does plastics there
        self.ok = bsdf is not None and bsdf.class_name() == "RoughConductor" and mi.is_rgb
        if not self.ok:
            return
        p = mi.traverse(bsdf)
        keys = set(p.keys())
        allowed = {"alpha.value", "alpha_u.value", "alpha_v.value", "eta.value", "k.value",
                   "specular_reflectance.value"}
        self.distribution = _distribution(str(bsdf))
        if not keys <= allowed or self.distribution is None:
            self.ok = False      # textured parameters: left to Mitsuba
            return
        self.alpha_u = _scalar(p, "alpha.value" if "alpha.value" in keys else "alpha_u.value")
        self.alpha_v = _scalar(p, "alpha.value" if "alpha.value" in keys else "alpha_v.value")
        self.isotropic = "alpha.value" in keys or float(self.alpha_u[0]) == float(self.alpha_v[0])
        self.eta = _color(p, "eta.value", 0.0)
        self.k = _color(p, "k.value", 1.0)
        self.specular = _color(p, "specular_reflectance.value", 1.0)

    def eval(self, si, wo, var, active, flip=True):
        """f cos theta_o of the conductor with its roughness widened by the
        slope variance ``var`` (si.wi, wo in its local frame; ``flip`` is the
        wrapper's flip_invalid_normals, which one lobe has no use for)."""
        distr = mi.MicrofacetDistribution(self.distribution, widened_alpha(self.alpha_u, var),
                                          widened_alpha(self.alpha_v, var), True)
        ok, D, G, cos_h = _microfacet(si.wi, wo, distr, active)
        F = mi.Color3f(*[mi.fresnel_conductor(cos_h, mi.Complex2f(self.eta[c], self.k[c]))
                         for c in range(3)])
        # roughconductor: f cos theta_o = F D G / (4 cos theta_i)
        value = D * G / (4.0 * mi.Frame3f.cos_theta(si.wi))
        return dr.select(ok, F * self.specular * value, 0.0)


class PlasticLobe:
    """A ``roughplastic`` with uniform specular_reflectance (RGB variants):
    its glossy component widened, its diffuse component Mitsuba's own
    (``ok`` False otherwise)."""

    isotropic = True     # Mitsuba's roughplastic refuses anisotropic distributions

    def __init__(self, bsdf):
        self.ok = bsdf is not None and bsdf.class_name() == "RoughPlastic" and mi.is_rgb \
            and not mi.is_polarized
        if not self.ok:
            return
        p = mi.traverse(bsdf)
        self.distribution = _distribution(str(bsdf))
        textured = [k for k in p.keys() if k.startswith("specular_reflectance.") and k != "specular_reflectance.value"]
        if self.distribution is None or textured or not {"alpha", "eta"} <= set(p.keys()):
            self.ok = False
            return
        self.bsdf = bsdf
        self.alpha = _scalar(p, "alpha")
        self.eta = _scalar(p, "eta")
        self.specular = _color(p, "specular_reflectance.value", 1.0)
        self.diffuse_only = mi.BSDFContext(mi.TransportMode.Radiance, mi.BSDFFlags.DiffuseReflection)

    def eval(self, si, wo, var, active, flip=True):
        """f cos theta_o of the plastic with its glossy roughness widened by
        the slope variance ``var`` (si.wi, wo in its local frame; ``flip``: the
        wrapper's flip_invalid_normals, applied to each of the diffuse part's
        sigma-point normals)."""
        a = widened_alpha(self.alpha, var)
        distr = mi.MicrofacetDistribution(self.distribution, a, a, True)
        ok, D, G, cos_h = _microfacet(si.wi, wo, distr, active)
        F = mi.fresnel(cos_h, self.eta)[0]      # dielectric Fresnel of the coating
        # roughplastic's glossy component: F D G / (4 cos theta_i) specular_reflectance
        glossy = dr.select(ok, self.specular * (F * D * G / (4.0 * mi.Frame3f.cos_theta(si.wi))), 0.0)
        return glossy + self.diffuse(si, wo, var, active, flip)

    def diffuse(self, si, wo, var, active, flip=True):
        """Mitsuba's diffuse component averaged over the footprint's normals:
        the four sigma points (unscented transform, Julier & Uhlmann 1997) of
        slopes with per-axis variance ``var`` around the mean normal, slope
        +-sqrt(2 var) along each axis, each in its own perturbed frame
        (at var = 0 all four are the mean frame: Mitsuba's value), each
        flipped as the wrapper flips an invalid normal (Schuessler et al.
        2017). One frame alone keeps the light that the spread normals'
        cosines lose (Lambert: E[n . wo] = |E[n]| n_mean . wo)."""
        spread = var > 0.0      # sqrt's derivative at 0 would turn gradients into NaN
        d = dr.select(spread, dr.sqrt(2.0 * dr.select(spread, var, 1.0)), 0.0)
        total = dr.zeros(mi.Spectrum, dr.width(var))
        for sx, sy in ((1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0)):
            n = dr.normalize(mi.Vector3f(sx * d, sy * d, 1.0))
            if flip:
                n = flip_invalid(n, si.wi)
            frame = frame_around(n, mi.Vector3f(1.0, 0.0, 0.0))
            sk = mi.SurfaceInteraction3f(si)
            sk.wi = frame.to_local(si.wi)
            total += self.bsdf.eval(self.diffuse_only, sk, frame.to_local(wo), active)
        return 0.25 * total
