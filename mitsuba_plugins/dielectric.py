"""``relief_dielectric``: smooth dielectric interface (Snell refraction, Fresnel
reflectance, total internal reflection) with a differentiable relative index."""
from __future__ import annotations

import drjit as dr
import mitsuba as mi

from . import _props
from ._any_variant import float_param, float_value, mask_not
from ._registry import plugin
from ._setup import ReliefError

NAME = "relief_dielectric"


def fresnel_dielectric(cos_theta_i, eta):
    """Unpolarised Fresnel reflectance of a smooth dielectric interface.

    ``eta`` is the relative index int/ext; ``cos_theta_i`` the cosine of the
    incident direction with the normal (negative: arriving from inside).
    Returns ``(R, cos_theta_t, eta_it, eta_ti)`` with ``cos_theta_t`` signed
    to lie on the other side of the interface, R = 1 on total internal
    reflection, and R = 0 for an index-matched interface."""
    outside = cos_theta_i >= 0
    eta_it = dr.select(outside, eta, dr.rcp(eta))        # eta_t / eta_i along the ray
    eta_ti = dr.select(outside, dr.rcp(eta), eta)        # eta_i / eta_t
    cos_i = dr.abs(cos_theta_i)
    # Snell: sin θt = (ηi/ηt) sin θi; a negative cos² θt is total internal
    # reflection. (fma: near the critical angle the square root amplifies rounding.)
    sin_i_sqr = dr.fma(-cos_theta_i, cos_theta_i, 1.0)
    cos_t_sqr = dr.fma(-sin_i_sqr, dr.square(eta_ti), 1.0)
    cos_t = dr.sqrt(dr.maximum(cos_t_sqr, 0))
    # Fresnel amplitudes (Hecht, Optics, eq. 4.42/4.43) in relative-index form.
    r_s = dr.fma(-eta_it, cos_t, cos_i) / dr.fma(eta_it, cos_t, cos_i)
    r_p = dr.fma(-eta_it, cos_i, cos_t) / dr.fma(eta_it, cos_i, cos_t)
    r = 0.5 * (dr.square(r_s) + dr.square(r_p))
    matched = eta == 1
    # Grazing incidence: both amplitudes are 0/0; the limit is full reflection.
    r = dr.select(matched, 0.0, dr.select(cos_i == 0, 1.0, r))
    cos_t_signed = dr.select(outside, -cos_t, cos_t)
    return r, cos_t_signed, eta_it, eta_ti


def refract_lecture(wi, cos_theta_t, eta_ti):
    """The lecture's transmitted direction t = (ηi/ηt)(n cos θi − i) − cos θt n
    in the local frame, with n the normal on the incident side and i = wi."""
    # n = ±z on the side of wi; cos θt arrives signed towards the far side.
    n_z = dr.select(wi.z >= 0, 1.0, -1.0)
    cos_i = dr.abs(wi.z)
    return mi.Vector3f(-eta_ti * wi.x,
                       -eta_ti * wi.y,
                       eta_ti * (n_z * cos_i - wi.z) + cos_theta_t)


def reflect_local(wi):
    """Mirror direction r = 2 (n·i) n − i in the local frame."""
    return mi.Vector3f(-wi.x, -wi.y, wi.z)


@plugin("bsdf", NAME)
def _build():
    F = mi.BSDFFlags

    class ReliefDielectric(mi.BSDF):
        """Smooth dielectric (:monosp:`relief_dielectric`)

        .. pluginparameters::

         * - int_ior
           - |float| or |string|
           - Interior index of refraction, a number or a Mitsuba material name
             (Default: bk7 / 1.5046)
         * - ext_ior
           - |float| or |string|
           - Exterior index of refraction (side the normal points to)
             (Default: air / 1.000277)
         * - specular_reflectance
           - |spectrum| or |texture|
           - Factor on the reflected lobe (Default: 1.0)
           - |exposed|, |differentiable|
         * - specular_transmittance
           - |spectrum| or |texture|
           - Factor on the transmitted lobe (Default: 1.0)
           - |exposed|, |differentiable|
         * - eta
           - |float|
           - Relative index int_ior / ext_ior
           - |exposed|, |differentiable| (the built-in's is not)

        Reflection and refraction are Dirac deltas: ``eval`` and ``pdf`` are
        zero, ``sample`` picks the reflected lobe with probability R (Fresnel)
        and the transmitted one with 1 − R, as Mitsuba's ``dielectric``.
        Transmitted radiance is scaled by (ηi/ηt)² (solid-angle compression).
        Gradients with respect to ``eta`` flow through R and through the
        sampled direction ``bs.wo``; an integrator must keep ``bs.wo``
        attached for the latter (``inverse.specular``).
        """

        def __init__(self, props):
            super().__init__(props)
            if mi.is_polarized:
                raise ReliefError(f"{NAME}: polarised variants are not supported (variant {mi.variant()})")
            int_ior = _props.ior(props, "int_ior", "bk7", NAME)
            ext_ior = _props.ior(props, "ext_ior", "air", NAME)
            self.m_eta = float_param(int_ior / ext_ior)
            self.m_specular_reflectance = (
                _props.texture(props, "specular_reflectance", NAME)
                if "specular_reflectance" in props else None)
            self.m_specular_transmittance = (
                _props.texture(props, "specular_transmittance", NAME)
                if "specular_transmittance" in props else None)
            self.m_components = [
                F.DeltaReflection | F.FrontSide | F.BackSide,
                F.DeltaTransmission | F.FrontSide | F.BackSide | F.NonSymmetric,
            ]
            self.m_flags = self.m_components[0] | self.m_components[1]

        def traverse(self, callback):
            callback.put("eta", self.m_eta, mi.ParamFlags.Differentiable)
            if self.m_specular_reflectance is not None:
                callback.put("specular_reflectance", self.m_specular_reflectance,
                             mi.ParamFlags.Differentiable)
            if self.m_specular_transmittance is not None:
                callback.put("specular_transmittance", self.m_specular_transmittance,
                             mi.ParamFlags.Differentiable)

        def parameters_changed(self, keys):
            if "eta" in keys or not keys:
                if dr.width(self.m_eta) != 1:
                    raise ReliefError(f"{NAME}: parameter 'eta': expected a single value, "
                                      f"got {dr.width(self.m_eta)} values")
                value = float(dr.detach(self.m_eta)[0])
                if not value > 0:
                    raise ReliefError(f"{NAME}: parameter 'eta': expected an index ratio > 0, got {value!r}")
                # A new value set from Python arrives as a literal, which would be
                # baked into (and recompile) every kernel. make_opaque would cut an
                # attached value off its AD graph: callers differentiating eta
                # should pass dr.opaque(mi.Float, value).
                if not dr.grad_enabled(self.m_eta):
                    dr.make_opaque(self.m_eta)

        def sample(self, ctx, si, sample1, sample2, active=True):
            has_r = ctx.is_enabled(F.DeltaReflection, 0)
            has_t = ctx.is_enabled(F.DeltaTransmission, 1)
            bs = dr.zeros(mi.BSDFSample3f)
            if not (has_r or has_t):
                return bs, mi.Spectrum(0.0)

            cos_theta_i = mi.Frame3f.cos_theta(si.wi)
            r_i, cos_theta_t, eta_it, eta_ti = fresnel_dielectric(cos_theta_i, float_value(self.m_eta))
            t_i = 1.0 - r_i

            if has_r and has_t:
                selected_r = (sample1 <= r_i) & active
                # The lobe choice is a discrete sample: its probability carries no gradient.
                bs.pdf = dr.detach(dr.select(selected_r, r_i, t_i))
            else:
                selected_r = mi.Bool(has_r) & active
                bs.pdf = mi.Float(1.0)
            selected_t = mask_not(selected_r) & active

            bs.sampled_component = dr.select(selected_r, mi.UInt32(0), mi.UInt32(1))
            bs.sampled_type = dr.select(selected_r, mi.UInt32(int(F.DeltaReflection)),
                                        mi.UInt32(int(F.DeltaTransmission)))
            bs.wo = dr.select(selected_r, reflect_local(si.wi),
                              refract_lecture(si.wi, cos_theta_t, eta_ti))
            bs.eta = dr.select(selected_r, 1.0, eta_it)

            if has_r and has_t:
                # f/pdf is 1 for the chosen lobe; keep d(R)/R (resp. d(T)/T) as its gradient.
                if dr.grad_enabled(r_i):
                    weight = mi.Spectrum(dr.select(selected_r,
                                                   dr.replace_grad(mi.Float(1.0), r_i / dr.detach(r_i)),
                                                   dr.replace_grad(mi.Float(1.0), t_i / dr.detach(t_i))))
                else:
                    weight = mi.Spectrum(1.0)
            else:
                weight = mi.Spectrum(r_i if has_r else t_i)

            if self.m_specular_reflectance is not None:
                weight = dr.select(selected_r, weight * self.m_specular_reflectance.eval(si, selected_r), weight)
            if self.m_specular_transmittance is not None:
                weight = dr.select(selected_t, weight * self.m_specular_transmittance.eval(si, selected_t), weight)

            if ctx.mode == mi.TransportMode.Radiance:
                # Radiance is compressed into a smaller solid angle on entering
                # the denser medium: L_t = (ηt/ηi)² T L_i (Veach 1997, §5.2).
                weight = dr.select(selected_t, weight * dr.square(eta_ti), weight)

            return bs, dr.select(active, weight, 0.0)

        def eval(self, ctx, si, wo, active=True):
            return mi.Spectrum(0.0)

        def pdf(self, ctx, si, wo, active=True):
            return mi.Float(0.0)

        def eval_pdf(self, ctx, si, wo, active=True):
            return mi.Spectrum(0.0), mi.Float(0.0)

        def to_string(self):
            return f"ReliefDielectric[eta={float_value(self.m_eta)}]"

    return ReliefDielectric
