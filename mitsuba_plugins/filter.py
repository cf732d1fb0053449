"""``relief_filter``: the lecture's thin transparent surface without refraction,
in its two forms (interpolated and filtered transparency)."""
from __future__ import annotations

import drjit as dr
import mitsuba as mi

from . import _props
from ._registry import plugin

NAME = "relief_filter"
MODES = ("interpolated", "filtered")
_ALL_COMPONENTS = 0xFFFFFFFF     # BSDFContext.component when no component is singled out


@plugin("bsdf", NAME)
def _build():
    F = mi.BSDFFlags

    class ReliefFilter(mi.BSDF):
        """Thin transparent surface (:monosp:`relief_filter`)

        .. pluginparameters::

         * - (nested bsdf)
           - |bsdf|
           - The surface's own shading I1 (any name)
           - |exposed| as ``nested_bsdf``, |differentiable|
         * - mode
           - |string|
           - ``interpolated``: I = (1 − kt)·I1 + kt·I2;
             ``filtered``: I = I1 + kt·Ot·I2 (Default: interpolated)
         * - transmission
           - |float| or |texture|
           - kt, the transmission coefficient (transparency) in [0, 1];
             a number outside is an error, texture values are clamped (Default: 0.5)
           - |exposed|, |differentiable|, |discontinuous|
         * - filter
           - |spectrum| or |texture|
           - Ot, the transparency colour (filtered mode only) in [0, 1]; a
             number or RGB value outside is an error, texture values are
             clamped (Default: 1.0)
           - |exposed|, |differentiable|

        I2, the light from behind, passes straight through as a null
        (forward delta) lobe, like Mitsuba's ``mask``/``null``; interpolated
        mode with kt = 1 − opacity is ``mask``. The null lobe is sampled with
        probability kt (interpolated) or kt·max(Ot)/(1 + kt·max(Ot))
        (filtered), the nested BSDF otherwise.
        """

        def __init__(self, props):
            super().__init__(props)
            self.m_nested = _props.nested_bsdf(props, NAME)
            self.m_mode = _props.choice(props, "mode", MODES, "interpolated", NAME)
            self.m_filtered = self.m_mode == "filtered"
            # Constants outside [0, 1] are errors, textures are clamped at
            # lookup (as mask clamps its opacity). A filter above 1 would add
            # light, and Mitsuba's <rgb> for a BSDF colour is a reflectance in
            # [0, 1]: the number and the RGB form of 'filter' say the same.
            self.m_transmission = _props.texture(props, "transmission", NAME, 0.5, 0.0, 1.0)
            self.m_filter = _props.texture(props, "filter", NAME, 1.0, 0.0, 1.0)
            nested = [self.m_nested.flags(i) for i in range(self.m_nested.component_count())]
            null = F.Null | F.FrontSide | F.BackSide
            # The straight-through component goes last, as in mask.
            self.m_components = nested + [null]
            self.m_flags = self.m_nested.flags() | null

        def traverse(self, callback):
            callback.put("transmission", self.m_transmission,
                         mi.ParamFlags.Differentiable | mi.ParamFlags.Discontinuous)
            if self.m_filtered:
                callback.put("filter", self.m_filter, mi.ParamFlags.Differentiable)
            callback.put("nested_bsdf", self.m_nested, mi.ParamFlags.Differentiable)

        # -- the two terms and how often each is sampled ---------------------
        def _kt(self, si, active):
            return dr.clip(self.m_transmission.eval_1(si, active), 0.0, 1.0)

        def _terms(self, si, active):
            """(kt, weight of I1, weight of I2 as a spectrum, probability of the null lobe)."""
            kt = self._kt(si, active)
            if self.m_filtered:
                ot = dr.clip(self.m_filter.eval(si, active), 0.0, 1.0)
                w_null = kt * ot
                m = kt * dr.max(ot)
                p_null = m / (1.0 + m)
                return kt, mi.Float(1.0), w_null, p_null
            return kt, 1.0 - kt, mi.Spectrum(kt), kt

        def _lobes(self, ctx):
            null_index = self.component_count() - 1
            sample_null = ctx.is_enabled(F.Null, null_index)
            sample_nested = ctx.component == _ALL_COMPONENTS or ctx.component < null_index
            return null_index, sample_null, sample_nested

        def sample(self, ctx, si, sample1, sample2, active=True):
            null_index, sample_null, sample_nested = self._lobes(ctx)
            bs = dr.zeros(mi.BSDFSample3f)
            if not (sample_null or sample_nested):
                return bs, mi.Spectrum(0.0)
            kt, w_nested, w_null, p_null = self._terms(si, active)
            if sample_null != sample_nested:
                p_null = mi.Float(1.0 if sample_null else 0.0)
            p_nested = 1.0 - p_null

            bs.wo = -si.wi
            bs.eta = mi.Float(1.0)
            bs.sampled_component = mi.UInt32(null_index)
            bs.sampled_type = mi.UInt32(int(F.Null))
            # The lobe choice is a discrete sample: its probability is detached,
            # so a weight w/p keeps the gradient dw/p (as dielectric's lobe choice).
            p_null_d, p_nested_d = dr.detach(p_null), dr.detach(p_nested)
            bs.pdf = p_null_d
            weight = dr.select(p_null_d > 0, w_null / p_null_d, 0.0)

            nested_mask = active & (sample1 < p_nested_d)
            n_bs, n_w = self.m_nested.sample(ctx, si, sample1 / p_nested_d, sample2, nested_mask)
            # The nested lobe's pdf includes the lobe choice so that MIS at
            # the next emitter hit sees the same density as eval_pdf reports.
            n_bs.pdf = n_bs.pdf * p_nested_d
            bs = dr.select(nested_mask, n_bs, bs)
            weight = dr.select(nested_mask, n_w * (w_nested / p_nested_d), weight)
            return bs, dr.select(active, weight, 0.0)

        def eval(self, ctx, si, wo, active=True):
            _, w_nested, _, _ = self._terms(si, active)
            return self.m_nested.eval(ctx, si, wo, active) * w_nested

        def pdf(self, ctx, si, wo, active=True):
            _, sample_null, sample_nested = self._lobes(ctx)
            if not sample_nested:
                return mi.Float(0.0)
            pdf = self.m_nested.pdf(ctx, si, wo, active)
            if sample_null:
                pdf *= 1.0 - self._terms(si, active)[3]
            return pdf

        def eval_pdf(self, ctx, si, wo, active=True):
            _, sample_null, sample_nested = self._lobes(ctx)
            _, w_nested, _, p_null = self._terms(si, active)
            value, pdf = self.m_nested.eval_pdf(ctx, si, wo, active)
            if not sample_nested:
                pdf = mi.Float(0.0)
            elif sample_null:
                pdf = pdf * (1.0 - p_null)
            return value * w_nested, pdf

        def eval_null_transmission(self, si, active=True):
            _, w_nested, w_null, _ = self._terms(si, active)
            nested_null = self.m_nested.eval_null_transmission(si, active)
            # Light passing straight through: the null lobe plus whatever the
            # nested BSDF itself lets through, weighted like its reflection.
            return w_null + w_nested * nested_null

        def eval_diffuse_reflectance(self, si, active=True):
            return self.m_nested.eval_diffuse_reflectance(si, active)

        def to_string(self):
            return f"ReliefFilter[mode={self.m_mode}, nested_bsdf={self.m_nested}]"

    return ReliefFilter
