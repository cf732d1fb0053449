"""relief_specular: renders what Mitsuba's path tracer renders, and its
derivative with respect to eta agrees with central finite differences, for
primary refraction (a glass ball) and secondary refraction (the ball seen
through a pane of water), where Mitsuba's own path tracer keeps only the
Fresnel term."""
import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

import inverse
import scenes
from scenes.glass import ETA_KEY

inverse.register()
T = mi.ScalarTransform4f


def _load(**kw):
    return mi.load_dict(scenes.build("glass", **kw), optimize=False)


def test_registered_and_checked():
    integ = mi.load_dict({"type": "relief_specular", "max_depth": 3})
    assert "ReliefSpecular" in str(integ)
    with pytest.raises(Exception, match="relief_specular.*max_depth"):
        mi.load_dict({"type": "relief_specular", "max_depth": -1})


@pytest.mark.parametrize("slab", [False, True])
def test_primal_matches_builtin_path_in_expectation(slab):
    spp = 256
    ours = np.array(mi.render(_load(res=16, spp=spp, slab=slab), seed=1))
    ref = np.array(mi.render(_load(res=16, spp=spp, slab=slab, builtin=True), seed=2))
    # independent estimates of one image: compare against the pixel noise
    noise = np.std(ours - ref) / np.sqrt(ours.size)
    assert abs(np.mean(ours - ref)) < 4 * noise + 1e-4
    assert np.linalg.norm(_blocks(ours) - _blocks(ref)) < 0.03 * np.linalg.norm(_blocks(ref))


def test_next_event_estimation_and_mis_match_path():
    """Diffuse and rough surfaces lit by an area light and an environment:
    emitter sampling, BSDF sampling and their MIS weights."""
    d = {
        "type": "scene",
        "sensor": {"type": "perspective", "fov": 40,
                   "to_world": T().look_at(origin=[0, 1, 4], target=[0, 0, 0], up=[0, 1, 0]),
                   "film": {"type": "hdrfilm", "width": 16, "height": 16, "rfilter": {"type": "box"}},
                   "sampler": {"type": "independent", "sample_count": 1024}},
        "floor": {"type": "rectangle", "to_world": T().rotate([1, 0, 0], -90).scale(3),
                  "bsdf": {"type": "diffuse", "reflectance": {"type": "checkerboard", "to_uv": T().scale(4)}}},
        "ball": {"type": "sphere", "to_world": T().translate([0, 0.6, 0]).scale(0.6),
                 "bsdf": {"type": "roughconductor", "alpha": 0.3}},
        "light": {"type": "rectangle", "to_world": T().look_at(origin=[0, 3, 1], target=[0, 0, 0], up=[0, 0, 1]),
                  "emitter": {"type": "area", "radiance": {"type": "rgb", "value": [6, 6, 6]}}},
        "env": {"type": "constant", "radiance": {"type": "rgb", "value": [0.2, 0.25, 0.3]}},
    }
    imgs = []
    for integ, seed in (("relief_specular", 1), ("path", 2)):
        d["integrator"] = {"type": integ, "max_depth": 4}
        imgs.append(np.array(mi.render(mi.load_dict(d, optimize=False), seed=seed)))
    ours, ref = imgs
    noise = np.std(ours - ref) / np.sqrt(ours.size)
    assert abs(np.mean(ours - ref)) < 4 * noise + 1e-4
    # (two path renders of other seeds differ by 1.8 % here)
    assert np.linalg.norm(_blocks(ours) - _blocks(ref)) < 0.04 * np.linalg.norm(_blocks(ref))


def _eta_derivatives(slab, integrator="relief_specular", spp=1024, h=0.03, seed=1):
    scene = _load(res=16, spp=spp, slab=slab, integrator=integrator)
    params = mi.traverse(scene)
    integ = scene.integrator()

    def render(eta):
        params[ETA_KEY] = eta
        params.update()
        return np.array(integ.render(scene, seed=seed), dtype=np.float64)

    # central differences of the same-seed image (lobe choices that flip
    # between the two renders are what the dR/R weight accounts for)
    fd = (render(1.5 + h) - render(1.5 - h)) / (2 * h)
    params[ETA_KEY] = dr.opaque(mi.Float, 1.5)
    dr.enable_grad(params[ETA_KEY])
    params.update()
    dr.set_grad(params[ETA_KEY], 1.0)
    ad = np.array(integ.render_forward(scene, params, seed=seed), dtype=np.float64)
    dr.disable_grad(params[ETA_KEY])
    return fd, ad


def _blocks(img, b=4):
    h, w, c = img.shape
    return img.reshape(h // b, b, w // b, b, c).mean(axis=(1, 3))


@pytest.mark.parametrize("slab", [False, True], ids=["primary", "secondary"])
def test_eta_gradient_matches_finite_differences(slab):
    fd, ad = _eta_derivatives(slab)
    assert np.abs(fd).mean() > 1e-2
    # the image-mean derivative and its 4x4-pixel block structure
    assert ad.mean() == pytest.approx(fd.mean(), rel=0.1)
    fb, ab = _blocks(fd), _blocks(ad)
    assert np.linalg.norm(ab - fb) / np.linalg.norm(fb) < 0.12      # measured 0.02-0.05 over seeds


def test_builtin_path_misses_the_refraction_term():
    """Why relief_specular exists: Mitsuba's path (detached directions) is far
    off on the same scene (measured: relative error > 1)."""
    fd, ad_path = _eta_derivatives(False, integrator="path", spp=256)
    fb, pb = _blocks(fd), _blocks(ad_path)
    assert np.linalg.norm(pb - fb) / np.linalg.norm(fb) > 0.5


def test_traces_with_the_collector_paused():
    """The unrolled bounces call the BSDF once each in one kernel; a collection
    in the middle of the trace that frees an earlier scene's BSDF aborts it
    under Dr.Jit 1.5 (mitsuba_plugins.tracing). A Python BSDF records whether
    the collector ran while it was traced, bounce after bounce."""
    import gc
    seen = []

    class Probe(mi.BSDF):
        def __init__(self, props):
            super().__init__(props)
            self.m_flags = mi.BSDFFlags.DiffuseReflection | mi.BSDFFlags.FrontSide
            self.m_components = [self.m_flags]

        def sample(self, ctx, si, sample1, sample2, active):
            seen.append(gc.isenabled())
            bs = mi.BSDFSample3f()
            bs.wo = mi.warp.square_to_cosine_hemisphere(sample2)
            bs.pdf = mi.warp.square_to_cosine_hemisphere_pdf(bs.wo)
            bs.eta, bs.sampled_type = 1.0, mi.UInt32(+mi.BSDFFlags.DiffuseReflection)
            bs.sampled_component = 0
            return bs, mi.Spectrum(0.5)

        def eval(self, ctx, si, wo, active):
            return mi.Spectrum(0.5 / np.pi) * dr.maximum(mi.Frame3f.cos_theta(wo), 0)

        def pdf(self, ctx, si, wo, active):
            return mi.warp.square_to_cosine_hemisphere_pdf(wo)

        def eval_pdf(self, ctx, si, wo, active):
            return self.eval(ctx, si, wo, active), self.pdf(ctx, si, wo, active)

    mi.register_bsdf("relief_test_gc_probe", Probe)
    sc = mi.load_dict({"type": "scene", "integrator": {"type": "relief_specular", "max_depth": 3},
                       "ball": {"type": "sphere", "bsdf": {"type": "relief_test_gc_probe"}},
                       "sky": {"type": "constant"},
                       "sensor": {"type": "perspective", "to_world": T().look_at([0, 0, 4], [0, 0, 0], [0, 1, 0]),
                                  "film": {"type": "hdrfilm", "width": 4, "height": 4}}})
    assert gc.isenabled()
    img = np.array(mi.render(sc, spp=4))
    assert np.isfinite(img).all() and img.mean() > 0
    assert len(seen) >= 2 and not any(seen), seen
    assert gc.isenabled()
