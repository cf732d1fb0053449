"""Mitsuba reference for planar mirrors, point light, no noise: per pixel
centre, the first hit by ``scene.ray_intersect``; on a delta-reflecting BSDF
the ray is continued along the direction and weighted by the weight that BSDF's
``sample`` gives for its delta-reflection lobe alone (Mitsuba's Fresnel), and
the mirror's own direct light is added (a plastic's diffuse part); at the
surface finally reached, one
point light's direct light, ``bsdf.eval`` · ``emitter.sample_direction``'s
I / r² · ``scene.ray_test`` visibility: what Mitsuba's ``path`` converges to
for a point light seen directly and through one mirror bounce."""
import drjit as dr
import mitsuba as mi
import numpy as np

from _rayref import primary_rays


def _shape_index(sc, si):
    index = np.full(dr.width(si.t), -1)
    for k, shape in enumerate(sc.shapes()):
        index[np.array(si.is_valid() & (si.shape == mi.ShapePtr(shape)))] = k
    return index


def _direct(sc, si, valid, ctx, weight):
    """(weight x direct light of the point lights at ``si``, bit j: light j blocked)."""
    color = mi.Spectrum(0.0)
    occluded = dr.zeros(mi.UInt32, dr.width(si.t))
    for j, emitter in enumerate(sc.emitters()):
        ds, spec = emitter.sample_direction(si, mi.Point2f(0.5, 0.5), valid)
        blocked = sc.ray_test(si.spawn_ray_to(ds.p), valid)
        f = si.bsdf().eval(ctx, si, si.to_local(ds.d), valid)
        color += dr.select(valid & ~blocked, weight * f * spec, 0.0)
        occluded |= dr.select(valid & blocked, mi.UInt32(1 << j), 0)
    return color, occluded


def one_bounce(sc, mirror=None):
    """dict of (H, W) arrays: ``color`` (H, W, 3), shape index of the first
    hit ``first`` and of the surface lit ``seen`` (-1: none), ``occluded``
    (bit j: the lit surface's shadow ray to light j is blocked), ``via_mirror``,
    ``mirror_occluded`` (the same bits for the mirror's own point)."""
    _, ray, si, H, W = primary_rays(sc)
    ctx = mi.BSDFContext()
    first = _shape_index(sc, si)
    weight = mi.Spectrum(1.0)
    bounce = dr.zeros(mi.Bool, dr.width(si.t))
    color = mi.Spectrum(0.0)
    mirror_occluded = dr.zeros(mi.UInt32, dr.width(si.t))
    if mirror is not None:
        on = si.is_valid() & (si.shape == mi.ShapePtr(sc.shapes()[mirror]))
        # the mirror's own direct light (a plastic's diffuse part; 0 for conductors)
        own, mirror_occluded = _direct(sc, si, on, ctx, mi.Spectrum(1.0))
        color += own
        # then its delta-reflection lobe alone: Mitsuba's weight for that lobe
        # (F for conductors, F * specular_reflectance for plastics)
        delta_ctx = mi.BSDFContext()
        delta_ctx.type_mask = int(mi.BSDFFlags.DeltaReflection)
        bs, w = si.bsdf().sample(delta_ctx, si, 0.5, mi.Point2f(0.5, 0.5), on)
        on &= ((bs.sampled_type & mi.UInt32(int(mi.BSDFFlags.DeltaReflection))) != 0) & (bs.pdf > 0)
        si2 = sc.ray_intersect(si.spawn_ray(si.to_world(bs.wo)), on)
        si = dr.select(on, si2, si)        # the surface reached: after the bounce, else the first hit
        weight = dr.select(on, w, weight)
        bounce = on
    valid = si.is_valid()
    lit, occluded = _direct(sc, si, valid, ctx, weight)
    color += lit
    env = sc.environment()
    if env is not None:
        # rays that leave the scene see the environment (si.wi = -ray.d on a miss)
        color += dr.select(~valid, weight * env.eval(si, ~valid), 0.0)
    c = np.array(color)
    c = (c.T if c.shape[0] == 3 else c).reshape(H, W, 3)
    return {"color": c, "first": first.reshape(H, W), "seen": _shape_index(sc, si).reshape(H, W),
            "occluded": np.array(occluded).reshape(H, W), "via_mirror": np.array(bounce).reshape(H, W),
            "mirror_occluded": np.array(mirror_occluded).reshape(H, W)}
