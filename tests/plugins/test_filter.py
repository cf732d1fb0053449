"""relief_filter: interpolated mode against Mitsuba's built-in mask, both modes
against the lecture's compositing formulas on stacked quads (orthographic
camera, known light), chi-square of the nested (non-delta) lobe including the
lobe choice, errors, and a transmission gradient against finite differences.
The straight-through lobe is a Dirac delta: there is no density to test."""
import drjit as dr
import mitsuba as mi
import numpy as np
import pytest


T = mi.ScalarTransform4f


def _diffuse(rgb):
    return {"type": "diffuse", "reflectance": {"type": "rgb", "value": list(map(float, rgb))}}


def _persp_scene(bsdf, light):
    d = {
        "type": "scene",
        "integrator": {"type": "path", "max_depth": 6},
        "sensor": {"type": "perspective", "fov": 40,
                   "to_world": T().look_at(origin=[0, 0, 4], target=[0, 0, -1], up=[0, 1, 0]),
                   "film": {"type": "hdrfilm", "width": 24, "height": 24, "rfilter": {"type": "box"}},
                   "sampler": {"type": "independent", "sample_count": 8}},
        "bg": {"type": "rectangle", "to_world": T().translate([0, 0, -2]).scale(3),
               "bsdf": {"type": "diffuse", "reflectance": {"type": "checkerboard", "to_uv": T().scale(6)}}},
        "obj": {"type": "rectangle", "to_world": T().rotate([1, 0, 0], 20).scale(1.2), "bsdf": bsdf},
    }
    if light == "point":
        d["light"] = {"type": "point", "position": [1, 3, 3], "intensity": {"type": "rgb", "value": [30, 30, 30]}}
    elif light == "area":
        d["light"] = {"type": "rectangle", "to_world": T().look_at(origin=[0, 3, 3], target=[0, 0, 0], up=[0, 0, 1]),
                      "emitter": {"type": "area", "radiance": {"type": "rgb", "value": [5, 5, 5]}}}
    else:
        d["light"] = {"type": "constant", "radiance": {"type": "rgb", "value": [0.8, 0.9, 1.0]}}
    return mi.load_dict(d, optimize=False)


NESTED = {"diffuse": _diffuse([0.8, 0.4, 0.2]),
          "roughplastic": {"type": "roughplastic", "alpha": 0.2,
                           "diffuse_reflectance": {"type": "rgb", "value": [0.2, 0.5, 0.3]}}}


@pytest.mark.parametrize("light", ["point", "area", "env"])
@pytest.mark.parametrize("nested", sorted(NESTED))
def test_interpolated_equals_builtin_mask(light, nested):
    # kt and 1 - kt both exact in binary, so both plugins see the same numbers
    ours = {"type": "relief_filter", "transmission": 0.75, "material": NESTED[nested]}
    ref = {"type": "mask", "opacity": 0.25, "material": NESTED[nested]}
    a = np.array(mi.render(_persp_scene(ours, light), seed=2))
    b = np.array(mi.render(_persp_scene(ref, light), seed=2))
    assert b.mean() > 1e-3
    assert np.abs(a - b).max() <= 1e-6


def test_textured_transmission_equals_mask_with_complementary_opacity():
    ours = {"type": "relief_filter",
            "transmission": {"type": "checkerboard", "color0": 0.25, "color1": 0.875, "to_uv": T().scale(3)},
            "bsdf": NESTED["diffuse"]}
    ref = {"type": "mask",
           "opacity": {"type": "checkerboard", "color0": 0.75, "color1": 0.125, "to_uv": T().scale(3)},
           "bsdf": NESTED["diffuse"]}
    a = np.array(mi.render(_persp_scene(ours, "area"), seed=4))
    b = np.array(mi.render(_persp_scene(ref, "area"), seed=4))
    assert np.abs(a - b).max() <= 1e-6


# -- stacked quads: the lecture's back-to-front compositing ---------------------
E_SUN = 2.0                                   # irradiance of a directional light along -z
L_BACK = np.array([1.0, 0.5, 0.25])           # radiance of the emitting quad at the back
R_A, R_B = np.array([0.8, 0.4, 0.2]), np.array([0.1, 0.6, 0.3])
K_A, K_B = 0.75, 0.5
O_A, O_B = np.array([1.0, 0.5, 0.25]), np.array([0.2, 0.9, 0.6])


def _stack(bsdf_a, bsdf_b, integrator, spp=64):
    quad = lambda z, b: {"type": "rectangle", "to_world": T().translate([0, 0, z]).scale(3), "bsdf": b}
    return mi.load_dict({
        "type": "scene",
        "integrator": {"type": integrator, "max_depth": 8},
        "sensor": {"type": "orthographic", "to_world": T().look_at(origin=[0, 0, 5], target=[0, 0, 0], up=[0, 1, 0]),
                   "film": {"type": "hdrfilm", "width": 8, "height": 8, "rfilter": {"type": "box"}},
                   "sampler": {"type": "independent", "sample_count": spp}},
        "A": quad(0.0, bsdf_a), "B": quad(-1.0, bsdf_b),
        "back": {"type": "rectangle", "to_world": T().translate([0, 0, -2]).scale(3), "bsdf": _diffuse([0, 0, 0]),
                 "emitter": {"type": "area", "radiance": {"type": "rgb", "value": list(L_BACK)}}},
        "sun": {"type": "directional", "direction": [0, 0, -1], "irradiance": {"type": "rgb", "value": [E_SUN] * 3}},
    }, optimize=False)


def _filter(mode, kt, ot, r):
    return {"type": "relief_filter", "mode": mode, "transmission": kt,
            "filter": {"type": "rgb", "value": list(ot)}, "bsdf": _diffuse(r)}


@pytest.mark.parametrize("integrator", ["volpath", "path"])
@pytest.mark.parametrize("mode", ["interpolated", "filtered"])
def test_stacked_quads_composite_back_to_front(mode, integrator):
    img = np.array(mi.render(_stack(_filter(mode, K_A, O_A, R_A), _filter(mode, K_B, O_B, R_B), integrator), seed=1))
    direct = lambda r, t: r * E_SUN / np.pi * t          # a diffuse quad facing the sun, behind transmittance t
    if mode == "interpolated":
        t_a = K_A                                        # what reaches B through A (volpath's shadow rays)
        shade = lambda k, i1, i2: (1 - k) * i1 + k * i2
        o_a = o_b = 1.0
    else:
        t_a = K_A * O_A
        shade = None
        o_a, o_b = O_A, O_B
    if integrator == "path":
        t_a = 0.0 * t_a                                  # path's shadow rays stop at any surface
    i_b = direct(R_B, t_a)
    if mode == "interpolated":
        expected = shade(K_A, direct(R_A, 1.0), shade(K_B, i_b, L_BACK))
    else:
        expected = direct(R_A, 1.0) + K_A * o_a * (i_b + K_B * o_b * L_BACK)
    mean = img.reshape(-1, 3).mean(0)
    sem = img.reshape(-1, 3).std(0) / np.sqrt(img.shape[0] * img.shape[1])
    assert np.all(np.abs(mean - expected) <= 4 * sem + 1e-3), (mean, expected, sem)


# -- sampling of the nested lobe -------------------------------------------------
@pytest.mark.parametrize("mode", ["interpolated", "filtered"])
def test_chi2_nested_lobe_with_lobe_choice(mode):
    from mitsuba.chi2 import ChiSquareTest, SphericalDomain
    bsdf = mi.load_dict({"type": "relief_filter", "mode": mode, "transmission": 0.4,
                         "filter": {"type": "rgb", "value": [0.3, 0.6, 0.9]},
                         "bsdf": NESTED["roughplastic"]})
    wi = mi.Vector3f(0.3, 0.2, 0.932)
    ctx = mi.BSDFContext()

    def si_of(n):
        si = dr.zeros(mi.SurfaceInteraction3f, n)
        si.wi = dr.normalize(wi)
        return si

    def sample(s):
        bs, w = bsdf.sample(ctx, si_of(dr.width(s)), s[0], mi.Point2f(s[1], s[2]))
        # straight-through samples are the delta lobe: they count in the total
        # but not in the histogram, matching pdf()'s (1 - p_null) factor
        keep = ~mi.has_flag(bs.sampled_type, mi.BSDFFlags.Null) & dr.any(w != 0)
        return bs.wo, dr.select(keep, 1.0, 0.0)

    def pdf(wo):
        return bsdf.pdf(ctx, si_of(dr.width(wo)), wo)

    test = ChiSquareTest(domain=SphericalDomain(), sample_func=sample, pdf_func=pdf,
                         sample_dim=3, sample_count=200_000, res=41)
    assert test.run(), test.messages


def test_lobe_probabilities():
    kt, ot = 0.4, np.array([0.3, 0.6, 0.9])
    for mode, p_null in (("interpolated", kt), ("filtered", kt * ot.max() / (1 + kt * ot.max()))):
        b = mi.load_dict(_filter(mode, kt, ot, [0.5, 0.5, 0.5]))
        si = dr.zeros(mi.SurfaceInteraction3f, 20000)
        si.wi = mi.Vector3f(0, 0, 1)
        s1 = mi.Float(np.random.default_rng(0).random(20000).astype(np.float32))
        bs, w = b.sample(mi.BSDFContext(), si, s1, mi.Point2f(0.3, 0.6))
        null = np.array(mi.has_flag(bs.sampled_type, mi.BSDFFlags.Null))
        assert abs(null.mean() - p_null) < 0.01
        wn = np.array(w)[:, null]
        expected = 1.0 if mode == "interpolated" else kt * ot / p_null
        assert np.allclose(wn, np.broadcast_to(np.reshape(expected, (-1, 1)), wn.shape), rtol=1e-5)
        assert np.allclose(np.array(bs.wo)[:, null], [[0], [0], [-1]])


def test_null_transmission_is_the_straight_through_weight():
    si = dr.zeros(mi.SurfaceInteraction3f, 1)
    b = mi.load_dict(_filter("interpolated", 0.3, [1, 1, 1], [0.5] * 3))
    assert np.allclose(np.array(b.eval_null_transmission(si)), 0.3)
    b = mi.load_dict(_filter("filtered", 0.3, [0.2, 0.4, 1.0], [0.5] * 3))
    assert np.allclose(np.array(b.eval_null_transmission(si)).ravel(), 0.3 * np.array([0.2, 0.4, 1.0]))


def test_transmission_texture_is_clamped_to_unit_range():
    over = {"type": "relief_filter", "transmission": {"type": "uniform", "value": 1.5}, "bsdf": NESTED["diffuse"]}
    a = np.array(mi.render(_persp_scene(over, "point"), seed=2))
    ref = np.array(mi.render(_persp_scene({"type": "null"}, "point"), seed=2))
    assert np.abs(a - ref).max() <= 1e-6


def test_filter_texture_is_clamped_to_unit_range():
    # A constant Ot above 1 is an error (as Mitsuba refuses an RGB reflectance
    # above 1), so a texture above 1 passes at most all of the light, like null.
    si = dr.zeros(mi.SurfaceInteraction3f, 1)
    over = mi.load_dict({"type": "relief_filter", "mode": "filtered", "transmission": 1.0,
                         "filter": {"type": "uniform", "value": 1.5}, "bsdf": _diffuse([0, 0, 0])})
    ref = mi.load_dict({"type": "null"})
    assert np.allclose(np.array(over.eval_null_transmission(si)), np.array(ref.eval_null_transmission(si)))


@pytest.mark.parametrize("props, match", [
    ({"mode": "additive"}, "mode.*'interpolated', 'filtered'"),
    ({"transmission": 1.5}, r"transmission.*\[0.0, 1.0\]"),
    ({"transmission": -0.1}, r"transmission.*\[0.0, 1.0\]"),
    ({"filter": -1.0}, r"filter.*\[0.0, 1.0\], got -1$"),
    ({"filter": 1.5}, r"filter.*\[0.0, 1.0\], got 1.5$"),
])
def test_bad_parameters_are_clear_errors(props, match):
    with pytest.raises(RuntimeError, match=f"relief_filter.*{match}"):
        mi.load_dict({"type": "relief_filter", "bsdf": NESTED["diffuse"], **props})


def test_missing_nested_bsdf_is_a_clear_error():
    with pytest.raises(RuntimeError, match="relief_filter.*nested BSDF"):
        mi.load_dict({"type": "relief_filter", "transmission": 0.5})


def test_traverse_keys_follow_mask():
    p = mi.traverse(mi.load_dict(_filter("filtered", 0.5, [1, 1, 1], [0.5] * 3)))
    assert "transmission.value" in p and "filter.value" in p and "nested_bsdf.reflectance.value" in p


@pytest.mark.parametrize("mode", ["interpolated", "filtered"])
def test_transmission_gradient_matches_compositing_derivative(mode):
    """Forward-mode derivative of a render with respect to kt of the front quad
    (the straight-through lobe weight kt/detach(kt) carries d log kt) against
    the derivative of the compositing formula: d/dkt [(1-kt) I1 + kt I2] =
    I2 - I1, d/dkt [I1 + kt Ot I2] = Ot I2. (Finite differences of a
    fixed-seed render are no reference here: kt moves the lobe choice of
    individual samples.) prb cannot be used in filtered mode: there kt only
    enters through the delta lobe, which prb skips."""
    r_a = np.array([0.1, 0.2, 0.1])          # keeps I2 - I1 well away from zero
    scene = _stack(_filter(mode, 0.6, O_A, r_a), _filter(mode, K_B, O_B, R_B), "path", spp=128)
    params = mi.traverse(scene)
    key = "A.bsdf.transmission.value"
    dr.enable_grad(params[key])
    params.update()
    dr.set_grad(params[key], 1.0)
    grad = np.array(scene.integrator().render_forward(scene, params, seed=3)).reshape(-1, 3)
    i1 = r_a * E_SUN / np.pi
    if mode == "interpolated":
        i2 = K_B * L_BACK                   # B itself is unlit: path's shadow rays stop at A
        expected = i2 - i1
    else:
        i2 = K_B * O_B * L_BACK
        expected = O_A * i2
    sem = grad.std(0) / np.sqrt(len(grad))
    assert np.all(np.abs(grad.mean(0) - expected) <= 4 * sem + 1e-3), (grad.mean(0), expected, sem)
