"""raster.surface.normal_filter (Toksvig-filtered normal maps in shading='bsdf'):
the widened lobes (raster.surface.widened_lobe) against Mitsuba's
roughconductor / roughplastic, magnified maps exactly as Mitsuba's wrappers
shade them, and a minified high-frequency map at 1 spp against Mitsuba's
`direct` at 1024 spp (no worse than the unfiltered rasterizer at 16 spp)."""

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

import raster
from mitsuba_plugins import ReliefError
from raster.surface import normal_filter, widened_lobe
from _rayref import magnified, ray_cast

T = mi.ScalarTransform4f


def _random_normals(res, tilt, seed):
    rng = np.random.default_rng(seed)
    n = rng.normal(size=(res, res, 3)) * [tilt, tilt, 0] + [0, 0, 1]
    n /= np.linalg.norm(n, axis=2, keepdims=True)
    return ((n + 1) / 2).astype(np.float32)


_LOBES = [
    {"type": "roughconductor", "material": "Cu", "alpha": 0.2},
    {"type": "roughconductor", "distribution": "ggx", "alpha_u": 0.05, "alpha_v": 0.4},
    {"type": "roughconductor", "distribution": "ggx", "alpha": 0.3, "material": "Au",
     "specular_reflectance": {"type": "rgb", "value": [0.9, 0.6, 0.3]}},
    {"type": "roughplastic"},
    {"type": "roughplastic", "distribution": "ggx", "alpha": 0.3, "int_ior": 1.7, "nonlinear": True,
     "specular_reflectance": {"type": "rgb", "value": [0.9, 0.6, 0.3]},
     "diffuse_reflectance": {"type": "rgb", "value": [0.1, 0.5, 0.8]}},
    {"type": "roughplastic", "alpha": 0.15, "specular_reflectance": 0.7,
     "diffuse_reflectance": {"type": "bitmap", "bitmap": mi.Bitmap(np.random.default_rng(6).random(
         (4, 4, 3)).astype(np.float32)), "raw": True}},
]


def _local_directions(n=4096):
    rng = np.random.default_rng(4)
    dirs = lambda: mi.warp.square_to_uniform_hemisphere(mi.Point2f(*rng.random((2, n)).astype(np.float32)))  # noqa: E731
    wi, wo = dirs(), dirs()
    si = dr.zeros(mi.SurfaceInteraction3f, n)
    si.wi = wi
    si.uv = mi.Point2f(*rng.random((2, n)).astype(np.float32))
    si.sh_frame = mi.Frame3f(mi.Vector3f(1, 0, 0), mi.Vector3f(0, 1, 0), mi.Vector3f(0, 0, 1))
    return si, wo


@pytest.mark.parametrize("lobe_dict", _LOBES)
def test_unwidened_lobe_is_mitsubas(lobe_dict):
    bsdf = mi.load_dict(lobe_dict)
    lobe = widened_lobe.lobe_of(bsdf)
    assert lobe.ok
    si, wo = _local_directions()
    ref = np.array(bsdf.eval(mi.BSDFContext(), si, wo))
    ours = np.array(mi.Color3f(lobe.eval(si, wo, mi.Float(0.0), mi.Bool(True))))
    np.testing.assert_allclose(ours, ref, rtol=2e-5, atol=1e-6 * ref.max())


@pytest.mark.parametrize("lobe_dict", _LOBES)
def test_widened_lobe_is_mitsubas_glossy_part_at_the_widened_alpha(lobe_dict):
    # Toksvig: alpha'^2 = alpha^2 + 2 sigma^2 (no diffuse part here: tested below)
    var = 0.3
    lobe_dict = {k: v for k, v in lobe_dict.items() if k != "diffuse_reflectance"}
    if lobe_dict["type"] == "roughplastic":
        lobe_dict["diffuse_reflectance"] = 0.0
    widened = dict(lobe_dict)
    for key in ("alpha", "alpha_u", "alpha_v"):
        if key in lobe_dict or (key == "alpha" and "alpha_u" not in lobe_dict):
            widened[key] = float(np.sqrt(lobe_dict.get(key, 0.1) ** 2 + 2 * var))
    si, wo = _local_directions()
    ref = np.array(mi.load_dict(widened).eval(mi.BSDFContext(), si, wo))
    ours = np.array(mi.Color3f(widened_lobe.lobe_of(mi.load_dict(lobe_dict)).eval(
        si, wo, mi.Float(var), mi.Bool(True))))
    np.testing.assert_allclose(ours, ref, rtol=2e-5, atol=1e-6 * ref.max())


@pytest.mark.parametrize("lobe_dict", _LOBES[3:])
def test_widened_plastic_diffuse_is_mitsubas_averaged_over_spread_normals(lobe_dict):
    # the diffuse part against a Monte Carlo mean of Mitsuba's own diffuse
    # component over normals with Gaussian slopes of per-axis variance var
    var, m = 0.02, 4096
    bsdf = mi.load_dict({k: v for k, v in lobe_dict.items() if k != "specular_reflectance"}
                        | {"specular_reflectance": 0.0})
    si, wo = _local_directions(256)
    keep = np.array((si.wi.z > 0.4) & (wo.z > 0.4))    # away from the horizon (clamping)
    slopes = np.random.default_rng(8).normal(scale=np.sqrt(var), size=(2, m))
    pairs = dr.width(wo)
    rep = lambda v: dr.gather(type(v), v, dr.arange(mi.UInt32, pairs * m) // m)  # noqa: E731
    n = dr.normalize(mi.Vector3f(mi.Float(np.tile(-slopes[0], pairs)), mi.Float(np.tile(-slopes[1], pairs)), 1.0))
    frame = mi.Frame3f(n)
    sk = dr.zeros(mi.SurfaceInteraction3f, pairs * m)
    sk.wi, sk.uv = frame.to_local(rep(si.wi)), rep(si.uv)
    ref = np.array(bsdf.eval(mi.BSDFContext(), sk, frame.to_local(rep(wo)))).reshape(3, pairs, m).mean(-1)
    ours = np.array(mi.Color3f(widened_lobe.lobe_of(bsdf).eval(si, wo, mi.Float(var), mi.Bool(True))))
    unfiltered = np.array(bsdf.eval(mi.BSDFContext(), si, wo))
    err = np.abs(ours - ref)[:, keep].max() / ref[:, keep].max()
    # measured: sigma points 0.0032-0.0036 of the peak, the mean frame alone 0.026-0.045
    assert err < 0.006
    assert np.abs(unfiltered - ref)[:, keep].max() / ref[:, keep].max() > 3 * err


def test_textured_or_other_lobes_are_left_to_mitsuba():
    tex = {"type": "bitmap", "bitmap": mi.Bitmap(np.full((2, 2, 1), 0.2, np.float32))}
    for other in ({"type": "plastic"}, {"type": "roughdielectric"}, {"type": "diffuse"},
                  {"type": "roughconductor", "alpha": tex},
                  {"type": "roughplastic", "specular_reflectance": tex}):
        assert not widened_lobe.lobe_of(mi.load_dict(other)).ok, other


def _sphere_scene(bsdf, res, light, spp=16):
    return mi.load_dict({
        "type": "scene", "integrator": {"type": "direct"},
        "sensor": {"type": "perspective", "fov": 30,
                   "to_world": T().look_at(origin=[0, 0, 4], target=[0, 0, 0], up=[0, 1, 0]),
                   "film": {"type": "hdrfilm", "width": res, "height": res, "rfilter": {"type": "box"}},
                   "sampler": {"type": "independent", "sample_count": spp}},
        "ball": {"type": "sphere", "bsdf": bsdf},
        "light": {"type": "point", "position": light, "intensity": {"type": "rgb", "value": 30.0}},
    }, optimize=False)


def _mapped(wrapper, rgb, tiles, nested):
    return {"type": wrapper, "bsdf": nested,
            "normalmap": {"type": "bitmap", "bitmap": mi.Bitmap(rgb), "raw": True,
                          "to_uv": T().scale([tiles, tiles, 1])}}


def _filtered_and_plain_on_a_tile(bsdf, shape="rectangle", texels=6):
    """A tilted square, disk or sphere filling the view under a point light:
    (filtered, unfiltered) 'bsdf' renders at the pixels where the map is
    magnified (all of the square; the disk's and sphere's uv seams in view);
    the unfiltered one is Mitsuba's own wrapper on the same G-buffer."""
    sc = mi.load_dict({
        "type": "scene",
        "sensor": {"type": "perspective", "fov": 30,
                   "to_world": T().look_at(origin=[0.3, 0.2, 3], target=[0, 0, 0], up=[0, 1, 0]),
                   # 41 x 31 samples: not a whole number of SIMD packets (a texture
                   # size gathered as 0 in the last packet's unused lanes was divided by)
                   "film": {"type": "hdrfilm", "width": 41, "height": 31, "rfilter": {"type": "box"}}},
        "tile": {"type": shape, "to_world": T().rotate([0.5 ** 0.5, 0.5 ** 0.5, 0], 25), "bsdf": bsdf},
        "light": {"type": "point", "position": [0.5, 1, 2.0], "intensity": {"type": "rgb", "value": 10.0}},
    }, optimize=False)
    data = raster.load(sc)
    assert normal_filter.wanted(data, "bsdf", "toksvig")
    m = magnified(sc, texels)
    assert m.sum() > 0.5 * (ray_cast(sc)["shape_index"] >= 0).sum()
    return (np.array(raster.render(data, shading="bsdf").color)[m],
            np.array(raster.render(data, shading="bsdf", normal_filter=None).color)[m])


def _relative_rmse_against_direct(sc, seed):
    """Relative RMSE over the lit pixels against Mitsuba at 1024 spp (which
    filters by supersampling): (filtered 1 spp, unfiltered 1 spp, unfiltered
    16 spp, and the filtered image's mean over the reference's)."""
    ref = np.array(mi.render(sc, spp=1024, seed=seed))
    lit = np.all(ref > 0, axis=2)
    rel = lambda img: np.sqrt(np.mean((img - ref)[lit] ** 2) / np.mean(ref[lit] ** 2))  # noqa: E731
    data = raster.load(sc)
    filtered = np.array(raster.render(data, spp=1, shading="bsdf").color)
    out = (rel(filtered),
           rel(np.array(raster.render(data, spp=1, shading="bsdf", normal_filter=None).color)),
           rel(np.array(raster.render(data, spp=16, shading="bsdf", normal_filter=None).color)),
           float(filtered[lit].mean() / ref[lit].mean()))
    print("rmse filtered %.3f, unfiltered 1 spp %.3f, 16 spp %.3f; mean %.3f" % out)
    return out


_CONDUCTOR = {"type": "roughconductor", "material": "Cu", "alpha": 0.15}
_PLASTIC = {"type": "roughplastic", "distribution": "ggx", "alpha": 0.15, "nonlinear": True,
            "specular_reflectance": {"type": "rgb", "value": [1.0, 0.8, 0.9]},
            "diffuse_reflectance": {"type": "bitmap", "raw": True, "bitmap": mi.Bitmap(
                np.random.default_rng(7).random((5, 5, 3)).astype(np.float32))}}


@pytest.mark.parametrize("shape", ["rectangle", "disk", "sphere"])
@pytest.mark.parametrize("wrapper", ["normalmap", "relief_normalmap"])
@pytest.mark.parametrize("nested", [_CONDUCTOR, _PLASTIC], ids=["conductor", "plastic"])
def test_magnified_map_shades_as_mitsubas_wrapper(wrapper, nested, shape):
    # a 6^2 map on a tilted shape filling the view: every pixel magnifies it
    # (the disk's fan tessellation gave uv differentials of a whole turn at its seam)
    rgb = _random_normals(6, 0.6, seed=3)
    ours, ref = _filtered_and_plain_on_a_tile(_mapped(wrapper, rgb, 1, nested), shape)
    assert ref.max() > 0.2
    np.testing.assert_allclose(ours, ref, rtol=1e-4, atol=1e-5 * ref.max())


@pytest.mark.parametrize("seed", [1, 2])
def test_minified_map_at_1spp_beats_16spp_against_direct(seed):
    rng = np.random.default_rng(seed)
    rgb = _random_normals(32, 0.5, seed)
    light = [float(rng.uniform(-2, 2)), float(rng.uniform(0, 2.5)), 4.0]
    nested = {"type": "roughconductor", "material": "Cu", "alpha": float(rng.uniform(0.08, 0.2))}
    sc = _sphere_scene(_mapped("relief_normalmap", rgb, 32, nested), 64, light)
    filtered, plain1, plain16, mean = _relative_rmse_against_direct(sc, seed)
    # measured (seeds 1, 2): filtered 0.34 / 0.27, unfiltered 4.4 / 2.1 at 1 spp, 0.95 / 0.51 at 16 spp
    assert filtered <= plain16
    assert filtered <= 0.15 * plain1


def _bumped(wrapper, heights, tiles, nested, scale):
    return {"type": wrapper, "bsdf": nested, "scale": scale,
            "height": {"type": "bitmap", "bitmap": mi.Bitmap(heights[..., None]), "raw": True,
                       "to_uv": T().scale([tiles, tiles, 1])}}


def _random_plastic(rng):
    return {"type": "roughplastic", "distribution": str(rng.choice(["beckmann", "ggx"])),
            "alpha": float(rng.uniform(0.08, 0.2)), "int_ior": float(rng.uniform(1.3, 1.8)),
            "nonlinear": bool(rng.random() < 0.5),
            "diffuse_reflectance": {"type": "rgb", "value": rng.uniform(0.02, 0.3, 3).tolist()}}


@pytest.mark.parametrize("kind, seed", [("normalmap", 5), ("normalmap", 6), ("bumpmap", 7), ("bumpmap", 8)])
def test_minified_map_over_plastic_at_1spp_beats_16spp_against_direct(kind, seed):
    rng = np.random.default_rng(seed)
    light = [float(rng.uniform(-2, 2)), float(rng.uniform(0, 2.5)), 4.0]
    if kind == "normalmap":
        bsdf = _mapped("relief_normalmap", _random_normals(32, 0.5, seed), 32, _random_plastic(rng))
    else:
        bsdf = _bumped("bumpmap", rng.random((32, 32)).astype(np.float32), 32, _random_plastic(rng), 0.01)
    sc = _sphere_scene(bsdf, 64, light)
    filtered, plain1, plain16, mean = _relative_rmse_against_direct(sc, seed)
    # measured (seeds 5, 6, 7, 8): filtered 0.100 / 0.087 / 0.184 / 0.146 (means 1.030 / 1.035 /
    # 0.960 / 0.937 of the reference), unfiltered 0.86 / 0.82 / 1.87 / 0.63 at 1 spp, 0.24 / 0.19 /
    # 0.48 / 0.155 at 16 spp
    assert filtered <= plain16
    assert filtered <= 0.25 * plain1
    assert abs(mean - 1.0) < (0.05 if kind == "normalmap" else 0.1)


def test_bad_normal_filter():
    sc = _sphere_scene({"type": "diffuse"}, 8, [0, 1, 3])
    with pytest.raises(ReliefError, match=r"raster: normal_filter: expected one of toksvig or None, got 'lean'"):
        raster.render(sc, shading="bsdf", normal_filter="lean")


@pytest.mark.parametrize("shape", ["rectangle", "disk", "sphere"])
@pytest.mark.parametrize("wrapper", ["bumpmap", "relief_bumpmap"])
@pytest.mark.parametrize("nested", [_CONDUCTOR, {"type": "roughplastic", "alpha": 0.15}],
                         ids=["conductor", "plastic"])
def test_magnified_bump_map_shades_as_mitsubas_wrapper(wrapper, nested, shape):
    heights = np.random.default_rng(5).random((6, 6)).astype(np.float32)
    ours, ref = _filtered_and_plain_on_a_tile(_bumped(wrapper, heights, 1, nested, 0.05), shape)
    assert ref.max() > 0.02
    np.testing.assert_allclose(ours, ref, rtol=1e-4, atol=1e-5 * ref.max())


@pytest.mark.parametrize("wrapper, seed", [("bumpmap", 3), ("relief_bumpmap", 4)])
def test_minified_bump_map_at_1spp_beats_16spp_against_direct(wrapper, seed):
    rng = np.random.default_rng(seed)
    heights = rng.random((32, 32)).astype(np.float32)
    light = [float(rng.uniform(-2, 2)), float(rng.uniform(0, 2.5)), 4.0]
    nested = {"type": "roughconductor", "material": "Cu", "alpha": float(rng.uniform(0.08, 0.2))}
    sc = _sphere_scene(_bumped(wrapper, heights, 32, nested, 0.01), 64, light)
    filtered, plain1, plain16, mean = _relative_rmse_against_direct(sc, seed)
    # measured: filtered 0.31 / 0.40 (mean 0.91 / 0.93 of the reference), unfiltered 4.4 / 6.0
    # at 1 spp, 1.01 / 1.29 at 16 spp (with alpha' clamped at 1: 0.67 / 0.78, mean 1.28 / 1.33)
    assert filtered <= 0.5 * plain16
    assert filtered <= 0.2 * plain1
    assert abs(mean - 1.0) < 0.15


@pytest.mark.parametrize("wrapper", ["bumpmap", "relief_bumpmap"])
def test_bump_map_of_scale_zero_is_the_unperturbed_wrapper(wrapper):
    """scale = 0: the filter's slope moments times a literal 0 widened the
    plugin's own scale parameter in place (Dr.Jit 1.5), and Mitsuba's next
    call of the plugin failed ("size of output variable ... must be 1")."""
    heights = np.random.default_rng(6).random((6, 6)).astype(np.float32)
    for _ in range(2):                   # and again: the parameter is still a scalar
        ours, ref = _filtered_and_plain_on_a_tile(_bumped(wrapper, heights, 1, _CONDUCTOR, 0.0), "rectangle")
        assert ref.max() > 0.01        # the flat tile's highlight lies outside the view
        np.testing.assert_allclose(ours, ref, rtol=1e-4, atol=1e-5 * ref.max())
