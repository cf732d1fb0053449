"""Tangent frames and the perturbed-frame BSDF wrapper shared by
``relief_normalmap`` and ``relief_bumpmap``.

Conventions (Mitsuba 3.9.1's ``normalmap``/``bumpmap``, read from its source):

* A perturbed normal ``n`` is expressed in the *local* shading frame of the
  surface interaction (``si.sh_frame``), so ``(0, 0, 1)`` is "unperturbed".
* ``flip_invalid_normals`` mirrors the tangential part of ``n`` when ``wi`` lies
  below the perturbed surface (Schüssler et al. 2017).
* The perturbed frame is ``n``, ``s = normalize(tangent - n (n . tangent))``,
  ``t = n x s`` (Gram-Schmidt).
* The nested BSDF sees ``wi``/``wo`` in the perturbed frame; a sample is
  rejected unless ``wo`` lies on the same side of both frames.
* ``use_shadowing_function`` multiplies by Estevez et al.'s (Ray Tracing Gems
  2019) terminator term ``2 / (1 + sqrt(1 + min(tan^2(theta_n)/8, 1) tan^2(theta_o)))``.

Every function works on the active variant's ``mi.*`` types (vectorized,
symbolic-safe: branches are ``dr.select``).
"""
from __future__ import annotations

import drjit as dr
import mitsuba as mi

# Relative squared length below which a projected tangent is degenerate (its
# direction is then rounding noise); 1e-8 = a tangent shorter than 1e-4 of the
# vector it was projected from.
_DEGENERATE = 1e-8


def tan_theta_2(v):
    """tan^2 of the angle between ``v`` and the local +z axis (as Mitsuba's Frame3f)."""
    temp = dr.maximum(dr.fma(-v.z, v.z, 1.0), 0.0)
    z2 = dr.square(v.z)
    # IEEE division as in C++ (inf, or NaN for 0/0, at v.z = 0): scalar
    # variants divide Python floats, which raise there (a failed sample's wo = 0)
    ratio = temp / dr.select(z2 != 0.0, z2, 1.0)
    return dr.select(z2 != 0.0, ratio, dr.select(temp > 0.0, dr.inf, dr.nan))


def shadow_terminator(n, wo):
    """Estevez et al. 2019 microfacet shadowing term for a perturbed normal ``n``
    and ``wo``, both in the unperturbed local frame."""
    alpha2 = dr.minimum(0.125 * tan_theta_2(n), 1.0)
    return 2.0 / (1.0 + dr.sqrt(1.0 + alpha2 * tan_theta_2(wo)))


def flip_invalid(n, wi):
    """Schüssler et al. 2017: mirror n's tangential part when wi is below it."""
    flip = wi.z * dr.dot(wi, n) <= 0.0
    return dr.select(flip, mi.Vector3f(-n.x, -n.y, n.z), n)


def safe_normalize(v, fallback):
    """``v / |v|``, or ``fallback`` (already unit) where ``v`` is zero."""
    sq = dr.squared_norm(v)
    return dr.select(sq > 0.0, v * dr.rsqrt(sq), fallback)


def project_tangent(n, v, fallback):
    """Unit part of ``v`` orthogonal to unit ``n`` (Gram-Schmidt); ``fallback``
    (projected the same way) where that part is degenerate."""
    p = dr.fma(-n, dr.dot(n, v), v)
    ok = dr.squared_norm(p) > _DEGENERATE * dr.squared_norm(v)
    q = dr.fma(-n, dr.dot(n, fallback), fallback)
    return dr.normalize(dr.select(ok, p, q))


def frame_around(n, tangent):
    """Orthonormal frame with normal ``n`` whose ``s`` follows ``tangent``; where
    ``tangent`` is (nearly) parallel to ``n``, ``s`` follows the local x axis,
    and where that is parallel too, the local y axis."""
    ex = mi.Vector3f(1.0, 0.0, 0.0)
    ey = mi.Vector3f(0.0, 1.0, 0.0)
    fallback = dr.select(dr.abs(n.x) < 0.99999, ex, ey)
    s = project_tangent(n, tangent, fallback)
    return mi.Frame3f(s, dr.cross(n, s), n)


def surface_tangents(si):
    """World-space tangents (s, t) of the surface: ``dp_du`` and ``dp_dv``
    orthonormalized against the shading normal (Gram-Schmidt), so that s runs
    along +u and t along +v. Falls back to ``si.sh_frame`` where the uv
    parametrization is degenerate (no uvs, poles)."""
    n = si.sh_frame.n
    s = project_tangent(n, si.dp_du, si.sh_frame.s)
    t0 = dr.fma(-s, dr.dot(s, si.dp_dv), dr.fma(-n, dr.dot(n, si.dp_dv), si.dp_dv))
    ok = dr.squared_norm(t0) > _DEGENERATE * dr.squared_norm(si.dp_dv)
    t = dr.select(ok, dr.normalize(t0), dr.cross(n, s))
    return s, t


def unpolarized(spec):
    return mi.unpolarized_spectrum(spec) if dr.is_matrix_v(spec) else spec


_BASES: dict = {}


def perturbed_bsdf_base() -> type:
    """Base class (for the active variant) of a BSDF that evaluates a nested BSDF
    in a perturbed shading frame. Subclasses set ``self.nested``,
    ``self.use_shadowing`` and implement ``local_frame(si, active)``, returning
    the perturbed frame relative to ``si.sh_frame`` (an ``mi.Frame3f``)."""
    variant = mi.variant()
    if variant in _BASES:
        return _BASES[variant]

    class PerturbedBSDF(mi.BSDF):
        def init_nested(self, nested):
            self.nested = nested
            self.m_components = [nested.flags(i) for i in range(nested.component_count())]
            flags = 0
            for c in self.m_components:
                flags |= int(c)
            self.m_flags = flags

        def local_frame(self, si, active):  # pragma: no cover - abstract
            raise NotImplementedError

        def _perturbed(self, si, active):
            f = self.local_frame(si, active)
            psi = mi.SurfaceInteraction3f(si)
            # The nested BSDF gets a true world-space shading frame (the
            # built-in bumpmap hands it the local one; BSDFs that ignore
            # sh_frame, i.e. all non-nesting ones, see no difference).
            psi.sh_frame = mi.Frame3f(si.to_world(f.s), si.to_world(f.t), si.to_world(f.n))
            psi.wi = f.to_local(si.wi)
            return f, psi

        def _finish(self, f, value, wo, active):
            if self.use_shadowing:
                value = value * shadow_terminator(f.n, wo)
            return dr.select(active, value, 0.0)

        def sample(self, ctx, si, sample1, sample2, active=True):
            f, psi = self._perturbed(si, active)
            bs, weight = self.nested.sample(ctx, psi, sample1, sample2, active)
            active = mi.Bool(active) & dr.any(unpolarized(weight) != 0.0)
            wo = f.to_world(bs.wo)
            # Reject directions on different sides of the two frames.
            active &= mi.Frame3f.cos_theta(bs.wo) * mi.Frame3f.cos_theta(wo) > 0.0
            bs.pdf = dr.select(active, bs.pdf, 0.0)
            bs.wo = wo
            return bs, self._finish(f, weight, wo, active)

        def _prepare(self, si, wo, active):
            f, psi = self._perturbed(si, active)
            pwo = f.to_local(wo)
            active = mi.Bool(active) & (mi.Frame3f.cos_theta(wo) * mi.Frame3f.cos_theta(pwo) > 0.0)
            return f, psi, pwo, active

        def eval(self, ctx, si, wo, active=True):
            f, psi, pwo, active = self._prepare(si, wo, active)
            return self._finish(f, self.nested.eval(ctx, psi, pwo, active), wo, active)

        def pdf(self, ctx, si, wo, active=True):
            f, psi, pwo, active = self._prepare(si, wo, active)
            return dr.select(active, self.nested.pdf(ctx, psi, pwo, active), 0.0)

        def eval_pdf(self, ctx, si, wo, active=True):
            f, psi, pwo, active = self._prepare(si, wo, active)
            value, pdf = self.nested.eval_pdf(ctx, psi, pwo, active)
            return self._finish(f, value, wo, active), dr.select(active, pdf, 0.0)

        def eval_diffuse_reflectance(self, si, active=True):
            return self.nested.eval_diffuse_reflectance(si, active)

        def has_attribute(self, name, active=True):
            return self.nested.has_attribute(name, active)

        def eval_attribute(self, name, si, active=True):
            return self.nested.eval_attribute(name, si, active)

        def eval_attribute_1(self, name, si, active=True):
            return self.nested.eval_attribute_1(name, si, active)

        def eval_attribute_3(self, name, si, active=True):
            return self.nested.eval_attribute_3(name, si, active)

    _BASES[variant] = PerturbedBSDF
    return PerturbedBSDF
