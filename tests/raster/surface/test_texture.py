"""raster.surface.texture against Mitsuba's bitmap texture (eval at random uvs, all
filter/wrap modes), against analytic mip levels of a checkerboard, and
against finite differences for texel gradients."""
import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

import raster
from _rayref import magnified
from mitsuba_plugins import ReliefError
from raster.surface.texture import Texture, level_of_detail, mip_pyramid, wrap

MODES = [(f, w) for f in ("bilinear", "nearest") for w in ("repeat", "mirror", "clamp")]


def _uvs(n=4000, lo=-2.5, hi=3.5, seed=7):
    rng = np.random.default_rng(seed)
    u = rng.uniform(lo, hi, n).astype(np.float32)
    v = rng.uniform(lo, hi, n).astype(np.float32)
    # Texel edges and centres, where floor() and the weights switch.
    grid = (np.arange(-8, 24) / 8.0).astype(np.float32)
    u = np.concatenate([u, grid, np.full_like(grid, 0.5)])
    v = np.concatenate([v, np.full_like(grid, 0.3), grid])
    return mi.Point2f(u, v)


def _mitsuba_eval(tex, uv):
    si = dr.zeros(mi.SurfaceInteraction3f, dr.width(uv))
    si.uv = uv
    return mi.Color3f(tex.eval(si))


def _bitmap_texture(array, filter_type, wrap_mode, **extra):
    # accel=False: CUDA's texture units use 8-bit interpolation weights.
    return mi.load_dict({"type": "bitmap", "bitmap": mi.Bitmap(array), "accel": False,
                         "filter_type": filter_type, "wrap_mode": wrap_mode, **extra})


RNG = np.random.default_rng(3)
ARRAYS = {
    "rgb_f32": RNG.random((5, 7, 3)).astype(np.float32),
    "y_f32": RNG.random((6, 4, 1)).astype(np.float32),
    "rgb_u8_srgb": (RNG.random((4, 6, 3)) * 255).astype(np.uint8),
    "rgb_u16": (RNG.random((3, 5, 3)) * 65535).astype(np.uint16),
}
TO_UV = mi.ScalarTransform4f().translate([0.1, -0.2, 0]).rotate([0, 0, 1], 30).scale([2, 3, 1])


@pytest.mark.parametrize("filter_type,wrap_mode", MODES)
@pytest.mark.parametrize("kind", sorted(ARRAYS))
def test_sample_equals_mitsuba_eval(kind, filter_type, wrap_mode):
    extra = {"to_uv": TO_UV} if kind == "y_f32" else {}
    ref_tex = _bitmap_texture(ARRAYS[kind], filter_type, wrap_mode, **extra)
    tex = Texture.from_mitsuba(ref_tex)
    # Modes are not exposed by Mitsuba: from_mitsuba must have found them.
    assert (tex.filter_type, tex.wrap_mode) == (filter_type, wrap_mode)
    uv = _uvs()
    ours = mi.Color3f(tex.sample(uv))
    ref = _mitsuba_eval(ref_tex, uv)
    assert float(dr.max(dr.abs(ours - ref), axis=None)[0]) <= 1e-6


def test_explicit_modes_and_raw_u8():
    arr = ARRAYS["rgb_u8_srgb"]
    ref_tex = _bitmap_texture(arr, "bilinear", "mirror", raw=True)
    tex = Texture.from_mitsuba(ref_tex, filter_type="bilinear", wrap_mode="mirror")
    # raw: no sRGB decoding, texels are code/255 (texel centres, nearest-equivalent).
    np.testing.assert_allclose(np.array(tex.data), arr / 255.0, atol=1e-7)
    uv = _uvs(500)
    assert float(dr.max(dr.abs(mi.Color3f(tex.sample(uv)) - _mitsuba_eval(ref_tex, uv)),
                        axis=None)[0]) <= 1e-6


def test_from_array_and_bitmap_match_mitsuba():
    arr = ARRAYS["rgb_u8_srgb"]
    uv = _uvs(500)
    ref = _mitsuba_eval(_bitmap_texture(arr, "bilinear", "clamp"), uv)
    a = Texture.from_array(arr, raw=False, wrap_mode="clamp")
    b = Texture.from_bitmap(mi.Bitmap(arr), wrap_mode="clamp")
    for tex in (a, b):
        assert float(dr.max(dr.abs(mi.Color3f(tex.sample(uv)) - ref), axis=None)[0]) <= 1e-6
    # float arrays are linear values, used as given
    f = ARRAYS["rgb_f32"]
    np.testing.assert_array_equal(np.array(Texture.from_array(f).data), f)


def test_constant_textures():
    uv = _uvs(50)
    rgb = Texture.from_mitsuba(mi.load_dict({"type": "rgb", "value": [0.2, 0.4, 0.6]}))
    np.testing.assert_allclose(np.array(mi.Color3f(rgb.sample(uv))),
                               np.tile([[0.2], [0.4], [0.6]], (1, dr.width(uv))), rtol=1e-6)
    uni = Texture.from_mitsuba(mi.load_dict({"type": "uniform", "value": 0.7}))
    np.testing.assert_allclose(np.array(uni.sample(uv)), 0.7, rtol=1e-6)


def test_bad_input():
    with pytest.raises(ReliefError, match="wrap_mode"):
        Texture(np.zeros((2, 2, 1)), wrap_mode="border")
    with pytest.raises(ReliefError, match="filter_type"):
        Texture(np.zeros((2, 2, 1)), filter_type="cubic")
    with pytest.raises(ReliefError, match="Checkerboard"):
        Texture.from_mitsuba(mi.load_dict({"type": "checkerboard"}))


def test_wrap_integer_table():
    pos = mi.Int32(np.arange(-9, 10, dtype=np.int32))
    p = np.arange(-9, 10)
    np.testing.assert_array_equal(np.array(wrap(pos, 4, "repeat")), p % 4)
    np.testing.assert_array_equal(np.array(wrap(pos, 4, "clamp")), np.clip(p, 0, 3))
    period = p % 8
    np.testing.assert_array_equal(np.array(wrap(pos, 4, "mirror")),
                                  np.where(period < 4, period, 7 - period))


# ---- mipmapping -----------------------------------------------------------

def _checker(n=64, size=4):
    yy, xx = np.mgrid[0:n, 0:n]
    return (((xx // size) + (yy // size)) % 2).astype(np.float32)[..., None]


def test_pyramid_box_filter():
    levels = mip_pyramid(mi.TensorXf(_checker()))
    assert [l.shape[:2] for l in levels] == [(64 >> k, 64 >> k) for k in range(7)]
    for k, level in enumerate(levels):
        a = np.array(level)[..., 0]
        if k <= 2:  # checks of 4 texels stay checks of 4 / 2^k texels
            np.testing.assert_array_equal(a, _checker(64 >> k, 4 >> k)[..., 0])
        else:       # a box of 8+ texels covers both colours equally
            np.testing.assert_allclose(a, 0.5, atol=1e-7)
    # Odd sizes: area-weighted boxes keep the mean at every level.
    odd = np.random.default_rng(0).random((7, 5, 3)).astype(np.float32)
    levels = mip_pyramid(mi.TensorXf(odd))
    assert [l.shape for l in levels] == [(7, 5, 3), (3, 2, 3), (1, 1, 3)]
    for level in levels:
        np.testing.assert_allclose(np.array(level).mean(axis=(0, 1)), odd.mean(axis=(0, 1)),
                                   rtol=1e-6)
    # 2x2 mean for even sizes
    even = np.random.default_rng(1).random((4, 6, 2)).astype(np.float32)
    lv1 = np.array(mip_pyramid(mi.TensorXf(even))[1])
    np.testing.assert_allclose(lv1, even.reshape(2, 2, 3, 2, 2).mean(axis=(1, 3)), rtol=1e-6)


def test_level_of_detail_gl_formula():
    # rho = max(|duv_dx * res|, |duv_dy * res|) in texels; lambda = log2(rho).
    dx = mi.Vector2f([1 / 64, 3 / 64, 0.0, 0.0], [0.0, 4 / 32, 0.0, 0.0])
    dy = mi.Vector2f([0.0, 0.0, 0.0, 8 / 64], [1 / 32, 0.0, 0.0, 0.0])
    lam = np.array(level_of_detail(dx, dy, 64, 32))
    np.testing.assert_allclose(lam[[0, 1, 3]], [0.0, np.log2(5.0), 3.0], rtol=1e-6)
    assert np.isfinite(lam[2]) and lam[2] < -50  # no footprint: finest level, no -inf


@pytest.mark.parametrize("lam,expected", [(0.0, 1.0), (1.0, 1.0), (2.0, 1.0), (2.5, 0.75),
                                          (3.0, 0.5), (6.0, 0.5), (12.0, 0.5)])
def test_trilinear_checkerboard(lam, expected):
    tex = Texture(_checker())
    # Centre of a white check (texels x 4..7, y 0..3), footprint 2^lam texels.
    uv = mi.Point2f(6 / 64, 2 / 64)
    d = 2.0 ** lam / 64
    value = tex.sample(uv, mi.Vector2f(d, 0), mi.Vector2f(0, d))
    assert float(value[0]) == pytest.approx(expected, abs=1e-6)
    assert float(tex.sample_lod(uv, lam)[0]) == pytest.approx(expected, abs=1e-6)


def test_trilinear_average_over_image():
    # Coarse footprints average the whole checkerboard: 0.5 at random uvs.
    tex = Texture(_checker(), wrap_mode="repeat")
    uv = _uvs(300)
    d = mi.Vector2f(1.0, 0.3)
    value = np.array(tex.sample(uv, d, mi.Vector2f(-0.2, 1.0)))
    np.testing.assert_allclose(value, 0.5, atol=1e-6)


def test_trilinear_respects_to_uv():
    # to_uv scaling by 4 makes the same uv footprint 4x larger: 2 levels up.
    t1 = Texture(_checker())
    t4 = Texture(_checker(), to_uv=np.diag([4.0, 4.0, 1.0]))
    d = mi.Vector2f(1 / 64, 0)
    assert float(t4.lod(d, mi.Vector2f(0, 1 / 64))[0]) == pytest.approx(2.0, abs=1e-6)
    uv = mi.Point2f(0.37, 0.81)
    a = t4.sample(uv, d, mi.Vector2f(0, 1 / 64))
    b = t1.sample_lod(t4.transform_uv(uv), 2.0)
    assert float(a[0]) == pytest.approx(float(b[0]), abs=1e-6)


@pytest.mark.parametrize("shape", ["rectangle", "disk", "sphere"])
def test_trilinear_leaves_a_magnified_texture_as_mitsubas_lookup(shape):
    """Where a 4^2 texture is magnified (neighbouring pixel centres' uv within
    half a texel, by Mitsuba ray casts) trilinear filtering reads level 0,
    which is the bilinear lookup the default shading makes (the disk's fan
    tessellation gave uv differentials of a whole turn at its seam)."""
    tex = {"type": "bitmap", "raw": True, "bitmap": mi.Bitmap(np.random.default_rng(1).random((4, 4, 3)).astype(np.float32))}
    sc = mi.load_dict({"type": "scene",
                       "sensor": {"type": "perspective", "fov": 45,
                                  "to_world": mi.ScalarTransform4f().look_at([0.2, 0.3, 3.5], [0, 0, 0], [0, 1, 0]),
                                  # 47 x 39: not a whole number of SIMD packets (SIGFPE before)
                                  "film": {"type": "hdrfilm", "width": 47, "height": 39, "rfilter": {"type": "box"}}},
                       "obj": {"type": shape, "bsdf": {"type": "diffuse", "reflectance": tex},
                               "to_world": mi.ScalarTransform4f().rotate([0.6, 0.8, 0], 30)},
                       "light": {"type": "point", "position": [0.5, 0.5, 3.0], "intensity": 8.0}}, optimize=False)
    m = magnified(sc, 4)
    assert m.sum() > 400
    a = np.array(raster.render(sc, shading="lambert").color)[m]
    b = np.array(raster.render(sc, shading="lambert", texture_filter="trilinear").color)[m]
    assert a.max() > 0.05
    assert np.abs(a - b).max() <= 1e-5 * a.max()


@pytest.mark.parametrize("method", ["exact", "peel", "sorted", "multipass"])
def test_trilinear_under_transparent_layers_reads_level_0_where_magnified(method):
    """A half-transparent veil over a textured floor: where the floor's 4^2
    texture is magnified (Mitsuba ray casts of the scene without the veil,
    which passes rays straight through), the trilinear frame is the default
    one.  The layer passes' lookups killed the process before (SIGFPE: a mip
    size gathered as 0 in unused SIMD lanes was divided by)."""
    rng = np.random.default_rng(4)
    floor = {"type": "rectangle", "to_world": mi.ScalarTransform4f().rotate([1, 0, 0], -70),
             "bsdf": {"type": "diffuse", "reflectance": {
                 "type": "bitmap", "raw": True, "bitmap": mi.Bitmap(rng.random((4, 4, 3)).astype(np.float32))}}}
    veil = {"type": "rectangle", "to_world": mi.ScalarTransform4f().translate([0.2, 0.1, 1.0]).scale(0.4),
            "bsdf": {"type": "mask", "opacity": 0.5, "bsdf": {"type": "diffuse"}}}

    def scene(**extra):
        return mi.load_dict({"type": "scene",
                             "sensor": {"type": "perspective", "fov": 45, "to_world": mi.ScalarTransform4f().look_at(
                                 [0.1, 0.2, 3.2], [0, 0, 0], [0, 1, 0]),
                                 "film": {"type": "hdrfilm", "width": 45, "height": 37, "rfilter": {"type": "box"}}},
                             "floor": floor, "light": {"type": "point", "position": [0.5, 1.5, 3.0], "intensity": 8.0},
                             **extra}, optimize=False)
    m = magnified(scene(), 4)
    sc = scene(veil=veil)
    assert m.sum() > 300
    a = np.array(raster.render(sc, transparency=method).color)
    b = np.array(raster.render(sc, transparency=method, texture_filter="trilinear").color)
    assert a.max() > 0.05
    assert np.abs(a - b)[m].max() <= 1e-5 * a.max()


# ---- gradients --------------------------------------------------------------

@pytest.mark.parametrize("mipmapped", [False, True])
def test_texel_gradients_match_finite_differences(mipmapped):
    rng = np.random.default_rng(5)
    base = rng.random((6, 5, 3)).astype(np.float32)
    uv = mi.Point2f(rng.uniform(-0.5, 1.5, 64).astype(np.float32),
                    rng.uniform(-0.5, 1.5, 64).astype(np.float32))
    weights = mi.Color3f(*[mi.Float(rng.random(64).astype(np.float32)) for _ in range(3)])
    dx, dy = mi.Vector2f(0.31, 0.05), mi.Vector2f(-0.02, 0.27)

    def loss(tex):
        value = tex.sample(uv, dx, dy) if mipmapped else tex.sample(uv)
        return dr.sum(dr.sum(value * weights))

    tex = Texture(base, "bilinear", "mirror")
    dr.enable_grad(tex.data)
    dr.backward(loss(tex))
    grad = np.array(dr.grad(tex.data))
    assert np.any(grad != 0)
    h = 1e-2
    for (j, i, c) in [(0, 0, 0), (2, 3, 1), (5, 4, 2), (3, 1, 0)]:
        plus, minus = base.copy(), base.copy()
        plus[j, i, c] += h
        minus[j, i, c] -= h
        fd = (float(loss(Texture(plus, "bilinear", "mirror"))[0])
              - float(loss(Texture(minus, "bilinear", "mirror"))[0])) / (2 * h)
        assert grad[j, i, c] == pytest.approx(fd, rel=1e-3, abs=1e-4)


def test_gradients_reach_scene_parameters():
    arr = ARRAYS["rgb_f32"]
    scene = mi.load_dict({"type": "scene", "s": {"type": "sphere", "bsdf": {
        "type": "diffuse", "reflectance": {"type": "bitmap", "bitmap": mi.Bitmap(arr),
                                           "wrap_mode": "mirror", "filter_type": "nearest"}}}})
    params = mi.traverse(scene)
    key = "s.bsdf.reflectance.data"
    dr.enable_grad(params[key])
    params.update()
    tex = Texture.from_params(params, "s.bsdf.reflectance")
    assert (tex.filter_type, tex.wrap_mode) == ("nearest", "mirror")
    # Texel (row 1, column 2) centre, red channel.
    value = tex.sample(mi.Point2f(2.5 / 7, 1.5 / 5))
    dr.backward(value.x)
    grad = np.array(dr.grad(params[key]))
    expected = np.zeros_like(arr)
    expected[1, 2, 0] = 1
    np.testing.assert_array_equal(grad, expected)
    with pytest.raises(ReliefError, match="no texture parameters"):
        Texture.from_params(params, "s.bsdf.nothing")


def test_material_textures_are_kept_until_their_parameters_change():
    """raster.core.scene.Material.texture: the same Texture while the bitmap stays
    as it is; a parameter update (data, to_uv) or gradients make a new one,
    equal to a fresh import of the updated scene."""
    import raster
    arr = ARRAYS["rgb_f32"]
    plane = {"type": "rectangle", "bsdf": {"type": "diffuse", "reflectance": {
        "type": "bitmap", "bitmap": mi.Bitmap(arr), "filter_type": "bilinear"}}}
    sensor = {"type": "perspective", "to_world": mi.ScalarTransform4f().look_at(origin=[0, 0, 3], target=[0, 0, 0],
                                                                                up=[0, 1, 0]),
              "film": {"type": "hdrfilm", "width": 24, "height": 16}}
    scene = mi.load_dict({"type": "scene", "plane": plane, "sensor": sensor})
    data = raster.load(scene)
    m = data.parts[0].material
    a = m.texture("reflectance")
    assert m.texture("reflectance") is a
    params = mi.traverse(scene)
    params["plane.bsdf.reflectance.data"] = mi.TensorXf(np.ascontiguousarray(arr[::-1]))
    params.update()
    b = m.texture("reflectance")
    assert b is not a
    np.testing.assert_array_equal(np.asarray(b.data), arr[::-1])
    frame = raster.render(data, texture_filter="trilinear")
    fresh = raster.render(mi.load_dict({"type": "scene", "sensor": sensor, "plane": {
        **plane, "bsdf": {"type": "diffuse", "reflectance": {"type": "bitmap", "bitmap": mi.Bitmap(
            np.ascontiguousarray(arr[::-1])), "filter_type": "bilinear"}}}}), texture_filter="trilinear")
    np.testing.assert_allclose(np.asarray(frame.color), np.asarray(fresh.color), atol=1e-6)
    dr.enable_grad(params["plane.bsdf.reflectance.data"])
    params.update()
    assert m.texture("reflectance") is not m.texture("reflectance")
