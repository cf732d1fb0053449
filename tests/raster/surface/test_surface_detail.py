"""Surface detail in raster.render: mipmapped diffuse textures (uv derivatives
vs the analytic footprint, error vs a supersampled Mitsuba image, gradients),
normal maps in the lecture's tangent frame vs Mitsuba's normalmap wrappers,
X-Toon vs raster.surface.xtoon evaluated on Mitsuba ray casts."""
import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

import raster
from raster.core import rasterize as rr
from raster.core import scene as rs
from raster.surface import xtoon as X
from raster.core.passes import gbuffer_pass, geometry_pass
from _mirrorref import one_bounce
from _rayref import T, diffuse, interior, magnified, ray_cast, scene, sensor


def _checker(res=64):
    i, j = np.meshgrid(np.arange(res), np.arange(res), indexing="ij")
    return np.repeat(((i + j) % 2).astype(np.float32)[..., None], 3, axis=2)


def _bitmap(arr, **kw):
    return {"type": "bitmap", "bitmap": mi.Bitmap(np.asarray(arr, np.float32)), "raw": True, **kw}


def _tile(bsdf, to_world=None):
    return {"tile": {"type": "rectangle", "to_world": to_world or T().scale(1.0), "bsdf": bsdf}}


def test_uv_derivatives_match_the_pixel_footprint():
    """A fronto-parallel unit rectangle (uv over [0,1]^2) spanning a known number
    of pixels: du/dx = 1/width, dv/dy = -1/height in pixels (uv's v runs up,
    image rows down); the cross terms vanish."""
    sc = scene(_tile(diffuse((0.5, 0.5, 0.5))), sensor(origin=(0, 0, 4), target=(0, 0, 0), res=(40, 40)))
    data = rs.load(sc)
    target = rr.Target.for_spp(40, 40, 1)
    _, zbuf = geometry_pass(data, target)
    gb = gbuffer_pass(data, target, zbuf, differentials=True)
    valid = np.array(gb.valid)
    # pixel width of the 2-unit wide rectangle at distance 4 with fov 40 (x)
    px = 2.0 / (2 * 4 * np.tan(np.radians(20))) * 40
    dx = np.array(gb.duv_dx).reshape(2, -1) if np.array(gb.duv_dx).shape[0] == 2 else np.array(gb.duv_dx).T
    dy = np.array(gb.duv_dy).reshape(2, -1) if np.array(gb.duv_dy).shape[0] == 2 else np.array(gb.duv_dy).T
    np.testing.assert_allclose(np.abs(dx[0][valid]), 1 / px, rtol=1e-3)
    np.testing.assert_allclose(np.abs(dy[1][valid]), 1 / px, rtol=1e-3)
    assert np.abs(dx[1][valid]).max() < 1e-6 and np.abs(dy[0][valid]).max() < 1e-6


def test_trilinear_filtering_approaches_the_pixel_average():
    """A 1-texel checkerboard on a receding floor: Mitsuba's bilinear lookup at
    the pixel centre aliases; GL trilinear mipmapping is much closer to the
    supersampled (pixel-averaged) Mitsuba image, and it is differentiable."""
    bsdf = {"type": "diffuse", "reflectance": _bitmap(_checker())}
    sc = scene(_tile(bsdf, T().rotate([1, 0, 0], -75).scale(2.0))
               | {"sun": {"type": "directional", "direction": [0, -1, -0.2]}},
               sensor(origin=(0, 0.6, 3.0), target=(0, 0, -1), res=(48, 36)))
    ref = np.array(mi.render(sc, spp=256))
    nearest = raster.render(sc).numpy()
    tri = raster.render(sc, texture_filter="trilinear").numpy()
    m = interior(nearest["shape_index"])
    err_plain = np.abs(nearest["color"] - ref)[m].mean()
    err_tri = np.abs(tri["color"] - ref)[m].mean()
    assert err_tri < 0.5 * err_plain, (err_tri, err_plain)
    # gradient w.r.t. the texels through the mip pyramid vs finite differences
    params = mi.traverse(sc)
    key = "tile.bsdf.reflectance.data"
    w = mi.TensorXf(np.random.default_rng(1).random((36, 48, 3)).astype(np.float32))
    loss = lambda: dr.sum(raster.render(sc, texture_filter="trilinear").color * w, axis=None)
    dr.enable_grad(params[key])
    params.update()
    dr.backward(loss())
    g = np.array(dr.grad(params[key]))
    v = np.random.default_rng(2).standard_normal(g.shape).astype(np.float32)
    base = np.array(params[key])
    vals = []
    for sgn in (1, -1):
        params[key] = mi.TensorXf(base + sgn * 1e-2 * v)
        params.update()
        vals.append(float(np.asarray(loss())))
    fd = (vals[0] - vals[1]) / 2e-2
    assert abs(fd) > 1e-2 and abs((g * v).sum() - fd) <= 0.1 * abs(fd)


def _normal_map(res=16, seed=3):
    rng = np.random.default_rng(seed)
    n = rng.normal(size=(res, res, 3)) * [0.35, 0.35, 0] + [0, 0, 1]
    n /= np.linalg.norm(n, axis=2, keepdims=True)
    return ((n + 1) / 2).astype(np.float32)


@pytest.mark.parametrize("plugin", ["normalmap", "relief_normalmap"])
def test_normal_map_matches_mitsuba(plugin):
    """A normal-mapped, uv-mapped quad under a point light: 'lambert' (the raster's
    own normal mapping in the lecture's tangent frame) and 'bsdf' (Mitsuba's
    wrapper evaluated on the raster's G-buffer) against Mitsuba's direct."""
    inner = {"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.7, 0.6, 0.5]}}
    bsdf = {"type": plugin, "normalmap": _bitmap(_normal_map()), "bsdf": inner,
            "flip_invalid_normals": False}
    if plugin == "relief_normalmap":
        bsdf["use_shadowing_function"] = False
    light = {"bulb": {"type": "point", "position": [0.3, 0.4, 2.0], "intensity": {"type": "rgb", "value": 3.0}}}
    cam = sensor(origin=(0.2, -0.3, 3.0), target=(0, 0, 0), res=(40, 40))
    sc = scene(_tile(bsdf, T().rotate([0, 0, 1], 20)) | light, cam)
    ref = np.array(mi.render(sc, spp=64))
    m = interior(raster.render(sc, shading="albedo").numpy()["shape_index"])
    flat = np.array(mi.render(scene(_tile(inner, T().rotate([0, 0, 1], 20)) | light, cam), spp=16))
    effect = np.abs(flat - ref)[m].mean()
    assert effect > 0.05 * ref[m].mean()       # the map matters
    for mode in ("bsdf", "lambert"):
        ours = raster.render(sc, shading=mode, spp=4).numpy()["color"]
        err = np.abs(ours - ref)[m]
        # (measured: 3e-4 mean, 1e-3 at the 95th percentile: Mitsuba's pixel noise)
        assert err.mean() <= 0.1 * effect and np.percentile(err, 95) <= 0.02 * ref[m].max(), (mode, err.mean())


@pytest.mark.parametrize("lighting", ["world", "tangent"])
@pytest.mark.parametrize("shape, to_world", [
    ("rectangle", T().rotate([0, 0, 1], 20)), ("disk", T().rotate([1, 0, 0], -20)),
    ("sphere", T().rotate([1, 0, 0], -60)), ("cylinder", T().rotate([1, 0, 0], -60).translate([0, 0, -0.5]))])
def test_normal_map_frame_is_mitsubas_on_every_shape(shape, to_world, lighting):
    """The raster's own normal mapping reads the map in Mitsuba's shading frame
    (s along dp/du, t = n x s): the lecture's B = sign (N x T) flipped t where
    uv is left-handed (Mitsuba's sphere: 1.75x the map's whole effect off).
    Against Mitsuba's normalmap over a diffuse BSDF at the pixel-centre hits,
    noise-free (flipping and the shadowing term off: the raster has neither)."""
    inner = {"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.7, 0.6, 0.5]}}
    bsdf = {"type": "normalmap", "normalmap": _bitmap(_normal_map(6, seed=3)), "bsdf": inner,
            "flip_invalid_normals": False, "use_shadowing_function": False}
    light = {"bulb": {"type": "point", "position": [0.3, 0.4, 2.5], "intensity": {"type": "rgb", "value": 5.0}}}
    cam = sensor(origin=(0.2, -0.3, 3.5), target=(0, 0, 0), res=(40, 40), fov=45)
    sc = scene({"obj": {"type": shape, "to_world": to_world, "bsdf": bsdf}} | light, cam)
    ref = one_bounce(sc)
    flat = one_bounce(scene({"obj": {"type": shape, "to_world": to_world, "bsdf": inner}} | light, cam))["color"]
    m = interior(ref["first"])
    assert np.abs(flat - ref["color"])[m].mean() > 0.03 * ref["color"][m].mean()       # the map matters
    ours = raster.render(sc, lighting=lighting).numpy()["color"]
    # float rounding: measured at most 4.4e-7 at a peak of 0.27
    assert np.abs(ours - ref["color"])[m].max() <= 1e-5 * ref["color"][m].max()


@pytest.mark.parametrize("detail", ["orientation", "depth", "highlight"])
def test_xtoon_matches_formula_on_ray_casts(detail):
    sc = scene({"ball": {"type": "sphere", "radius": 1.0, "bsdf": diffuse((0.8, 0.8, 0.8))},
                "bulb": {"type": "point", "position": [2.0, 2.0, 3.0]}},
               sensor(origin=(0, 0.3, 4.0), res=(32, 32)))
    xt = raster.XToon(detail=detail, z_min=2.8, z_max=4.2, r=2.0, s=6.0)
    f = raster.render(sc, shading="xtoon", xtoon=xt).numpy()
    ref = ray_cast(sc)
    hit = ref["hit"]
    eye = np.array([0, 0.3, 4.0])
    p = eye + ref["d"] * np.where(hit, ref["depth"], 1.0)[..., None]
    L = np.array([2.0, 2.0, 3.0]) - p
    L /= np.linalg.norm(L, axis=-1, keepdims=True)
    vec = lambda a: mi.Vector3f(*[mi.Float(a[hit][:, i].astype(np.float32)) for i in range(3)])
    expected = X.xtoon(X.default_toon_texture(), vec(ref["normal"]), vec(L), v=vec(-ref["d"]),
                       z=mi.Float(ref["depth"][hit].astype(np.float32)), mode=detail,
                       z_min=2.8, z_max=4.2, r=2.0, s=6.0)
    np.testing.assert_allclose(f["color"][hit][:, 0], np.array(expected), atol=2e-3)
    assert np.all(f["color"][~hit] == 0)


def _random_normal_map(rng, res=6):
    """Normals tilted up to about 60 degrees, some of them more than a grazing view."""
    n = rng.normal(size=(res, res, 3)) * [0.9, 0.9, 0] + [0, 0, 1]
    n /= np.linalg.norm(n, axis=2, keepdims=True)
    return ((n + 1) / 2).astype(np.float32)


@pytest.mark.parametrize("lighting", ["world", "tangent"])
def test_normal_maps_lit_from_either_side_as_mitsubas_wrapper(lighting):
    """Random strong normal maps, lights near and below the surface's horizon,
    seen from both sides: one-sided, twosided(normalmap(diffuse)) and
    normalmap(twosided(diffuse)).  Mitsuba's normalmap lights only where the
    light lies on the same side of the shading and the perturbed frame, and
    its diffuse BSDF needs the viewer above the perturbed frame; 'lambert'
    skipped both tests (0.39 off at a peak of 0.53), and shaded the back of
    twosided(normalmap(...)) with -n instead of the mirrored n."""
    seed = int.from_bytes(__import__("os").urandom(4), "little")
    rng = np.random.default_rng(seed)
    shapes = [("rectangle", T()), ("disk", T()), ("sphere", T().scale(0.8)), ("cube", T().scale(0.6)),
              ("cylinder", T().translate([0, 0, -0.5]))]
    checked = 0
    for k in range(16):               # six scenes, more while few pixels were checked
        if k >= 6 and checked > 150:
            break
        name, base = shapes[k % len(shapes)]
        inner = {"type": "diffuse", "reflectance": {"type": "rgb", "value": rng.uniform(0.3, 0.9, 3).tolist()}}
        nesting = ["one-sided", "outer", "inner"][int(rng.integers(3))]
        mapped = lambda b: {"type": "normalmap", "normalmap": _bitmap(_random_normal_map(rng)), "bsdf": b,  # noqa
                            "flip_invalid_normals": False, "use_shadowing_function": False}
        bsdf = {"one-sided": lambda: mapped(inner), "outer": lambda: {"type": "twosided", "bsdf": mapped(inner)},
                "inner": lambda: mapped({"type": "twosided", "bsdf": inner})}[nesting]()
        axis = rng.normal(size=3)
        to_world = T().rotate((axis / np.linalg.norm(axis)).tolist(), float(rng.uniform(0, 360))) @ base
        # a sun grazing the surface's plane (both sides of it) and a bulb anywhere around
        el = np.radians(rng.uniform(-25, 25))
        az = rng.uniform(0, 2 * np.pi)
        d_local = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        d_world = np.asarray(to_world.matrix, np.float64)[:3, :3] @ d_local
        lights = {"sun": {"type": "directional", "direction": (-d_world / np.linalg.norm(d_world)).tolist(),
                          "irradiance": {"type": "rgb", "value": 1.5}},
                  "bulb": {"type": "point", "position": (rng.normal(size=3) * 2.5).tolist(),
                           "intensity": {"type": "rgb", "value": 4.0}}}
        eye = rng.normal(size=3)
        cam = sensor(origin=tuple(2.8 * eye / np.linalg.norm(eye)), target=(0, 0, 0), res=(37, 29), fov=45)
        sc = scene({"obj": {"type": name, "to_world": to_world, "bsdf": bsdf}} | lights, cam)
        ref = one_bounce(sc)
        # away from uv singularities (the disk's centre, a sphere's poles: the map's
        # texel there is not determined) and from the shadows the raster does not draw
        m = magnified(sc, 3) & (ref["occluded"] == 0)   # neighbours within one texel of the 6^2 map
        checked += int(m.sum())
        if not m.any():
            continue
        frame = raster.render(sc, lighting=lighting).numpy()
        ours = frame["color"]
        # and where both renderers hit the same face (a cube's edges: a tie)
        m &= (frame["normal"] * ray_cast(sc)["normal"]).sum(-1) > 1 - 1e-4
        # float rounding of the hit moves the lookup in these steep random maps:
        # measured up to 2e-6 at a pixel of 0.035 (a cylinder's grazing pixel)
        peak = max(float(ref["color"][m].max(initial=0)), 0.1)
        assert np.abs(ours - ref["color"])[m].max() <= 1e-4 * peak, (seed, k, name, nesting)
    assert checked > 150, (seed, checked)
