"""``relief_specular``: a path tracer whose derivatives follow specular chains.

Mitsuba's differentiable integrators detach every sampled direction (``path``)
or skip delta lobes in the differential phase (``prb`` raises "not attached to
the AD graph"), so the derivative of an image with respect to an index of
refraction keeps only the Fresnel term (measured: -0.143 against a finite
difference of -0.025). Here the tracer is unrolled in Python (one kernel
segment per bounce, no symbolic loop) and the ray leaving a *delta* lobe
(reflection, refraction, straight-through) stays attached to the AD graph::

    ray = si.spawn_ray(si.to_world(bs.wo))      # bs.wo depends on eta

so d(image)/d(eta) includes the motion of everything seen through the glass.
The lobe weight carries dR/R (dT/T) through ``dr.replace_grad`` inside the
BSDF (relief_dielectric). Directions sampled from non-delta lobes are
detached and re-weighted by eval/detach(pdf), as Mitsuba's ``path`` does.
Next-event estimation with MIS at non-delta vertices; no Russian roulette
(it would make the fixed-seed objective of a fit jump).
"""
from __future__ import annotations

import drjit as dr
import mitsuba as mi

from mitsuba_plugins._registry import plugin
from mitsuba_plugins.tracing import paused_collector

NAME = "relief_specular"


def _mis(pdf_a, pdf_b):
    # power heuristic (Veach 1997, §9.2.4), detached like Mitsuba's
    a, b = dr.square(pdf_a), dr.square(pdf_b)
    w = a / (a + b)
    return dr.detach(dr.select(dr.isfinite(w), w, 0.0))


@plugin("integrator", NAME)
def _build():
    # Mitsuba re-imports its Python integrators per variant: take the base now.
    from mitsuba.ad.integrators.common import ADIntegrator

    class ReliefSpecular(ADIntegrator):
        """Specular-chain differentiable path tracer (:monosp:`relief_specular`)

        .. pluginparameters::

         * - max_depth
           - |int|
           - Longest path depth (1: only emitters seen directly, 2: direct
             lighting, ...). Unrolled: keep it small (Default: 6)
         * - hide_emitters
           - |bool|
           - Hide directly visible emitters (Default: false)

        Render with ``mi.render`` (primal) or, for derivatives that use the
        same seed as the primal, with ``render_forward`` / ``render_backward``
        / :meth:`render_primal_and_forward` directly.
        """

        def __init__(self, props):
            super().__init__(props)
            self.hide_emitters = props.get("hide_emitters", False)
            if self.max_depth > 64:
                raise ValueError(f"{NAME}: parameter 'max_depth': expected a value <= 64 "
                                 f"(the tracer is unrolled), got {self.max_depth}")

        def aov_names(self):
            return []

        # the unrolled bounces call the BSDF once each, in one kernel
        # (mitsuba_plugins.tracing: a collection mid-trace could abort it)
        @paused_collector
        def sample(self, mode, scene, sampler, ray, depth=None, δL=None, δaovs=None,
                   state_in=None, active=True, **kwargs):
            ctx = mi.BSDFContext()
            ray = mi.Ray3f(ray)
            active = mi.Bool(active)
            L = mi.Spectrum(0.0)
            beta = mi.Spectrum(1.0)
            valid = mi.Bool(False)
            prev_si = dr.zeros(mi.SurfaceInteraction3f)
            prev_pdf = mi.Float(1.0)
            prev_delta = mi.Bool(True)

            for d in range(self.max_depth):
                si = scene.ray_intersect(ray, ray_flags=mi.RayFlags.All, coherent=(d == 0), active=active)
                if d == 0:
                    valid = active & si.is_valid()

                # -- emitter hit (MIS against the previous vertex's emitter sampling)
                emitter = si.emitter(scene, active)
                hit_em = active & (emitter != None)  # noqa: E711 (Dr.Jit pointer compare)
                if d == 0 and self.hide_emitters:
                    hit_em = mi.Bool(False)
                ds = mi.DirectionSample3f(scene, si, prev_si)
                em_pdf = mi.Float(0.0)
                if d > 0:
                    em_pdf = dr.select(prev_delta, 0.0,
                                       scene.pdf_emitter_direction(prev_si, ds, hit_em & ~prev_delta))
                w_bsdf = dr.select(prev_delta, 1.0, _mis(prev_pdf, em_pdf))
                L += dr.select(hit_em, beta * w_bsdf * emitter.eval(si, hit_em), 0.0)

                active_next = active & si.is_valid() & (d + 1 < self.max_depth)
                if d + 1 >= self.max_depth:
                    break
                bsdf = si.bsdf(ray)

                # -- next-event estimation at non-delta vertices
                active_em = active_next & mi.has_flag(bsdf.flags(), mi.BSDFFlags.Smooth)
                ds, em_weight = scene.sample_emitter_direction(si, sampler.next_2d(active_em), True, active_em)
                active_em &= ds.pdf != 0
                if dr.grad_enabled(si.p):
                    # the light sample stays fixed on the emitter; the shading point moves
                    to_light = ds.p - si.p
                    ds.dist = dr.norm(to_light)
                    ds.d = to_light / ds.dist
                    em_val = scene.eval_emitter_direction(si, ds, active_em)
                    em_pdf_att = scene.pdf_emitter_direction(si, ds, active_em)
                    em_weight = dr.select(ds.delta, em_val / dr.detach(ds.pdf),
                                          dr.select(em_pdf_att != 0, em_val / em_pdf_att, 0.0))
                wo_em = si.to_local(ds.d)
                bsdf_val, bsdf_pdf = bsdf.eval_pdf(ctx, si, wo_em, active_em)
                w_em = dr.select(ds.delta, 1.0, _mis(ds.pdf, bsdf_pdf))
                L += dr.select(active_em, beta * bsdf_val * em_weight * w_em, 0.0)

                # -- BSDF sampling
                bs, weight = bsdf.sample(ctx, si, sampler.next_1d(active_next),
                                         sampler.next_2d(active_next), active_next)
                delta = mi.has_flag(bs.sampled_type, mi.BSDFFlags.Delta)
                d_world = si.to_world(bs.wo)
                # Delta lobes: the direction is a function of the parameters
                # (Snell, mirror), so it stays attached. Other lobes: a Monte
                # Carlo sample, detached and re-weighted.
                d_world = dr.select(delta, d_world, dr.detach(d_world))
                if dr.grad_enabled(d_world) or dr.grad_enabled(weight):
                    wo_2 = si.to_local(dr.detach(d_world))
                    val_2, pdf_2 = bsdf.eval_pdf(ctx, si, wo_2, active_next & ~delta)
                    weight = dr.select(~delta & (pdf_2 > 0), val_2 / dr.detach(pdf_2), weight)
                ray = si.spawn_ray(d_world)
                beta *= dr.select(active_next, weight, 0.0)

                prev_si = si
                prev_pdf = bs.pdf
                prev_delta = delta
                active = active_next & dr.any(beta != 0)

            return L, valid, [], None

        def render_primal_and_forward(self, scene, params, sensor=0, seed=0, spp=0):
            """One pass giving the image and its forward derivative (along the
            gradients set on ``params`` with ``dr.set_grad``), both from the
            same samples: ``(image, d_image)``."""
            if isinstance(sensor, int):
                sensor = scene.sensors()[sensor]
            film = sensor.film()
            with dr.suspend_grad():
                sampler, spp = self.prepare(sensor, seed, spp, self.aov_names())
                ray, weight, pos = self.sample_rays(scene, sensor, sampler)
                with dr.resume_grad():
                    L, valid, aovs, _ = self.sample(mode=dr.ADMode.Forward, scene=scene, sampler=sampler,
                                                    ray=ray, active=mi.Bool(True))
                    block = film.create_block()
                    block.set_coalesce(block.coalesce() and spp >= 4)
                    ADIntegrator._splat_to_block(
                        block, film, pos, value=L * weight, weight=1,
                        alpha=dr.select(valid, mi.Float(1), mi.Float(0)),
                        aovs=aovs, wavelengths=ray.wavelengths)
                    film.put_block(block)
                    image = film.develop()
                    dr.forward_to(image)
                    grad = dr.grad(image)
                    image = dr.detach(image)
            dr.eval(image, grad)
            return image, grad

        def to_string(self):
            return f"ReliefSpecular[max_depth={self.max_depth}, hide_emitters={self.hide_emitters}]"

    return ReliefSpecular


def register(variant: str | None = None) -> str:
    """Register relief's plugins and ``relief_specular`` for the active variant."""
    import mitsuba_plugins
    return mitsuba_plugins.register(variant)
