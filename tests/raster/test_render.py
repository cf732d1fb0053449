"""raster.render against Mitsuba: radiometric shading vs the ``direct``
integrator (point, directional, spot, area and environment emitters, a bitmap
texture), the lecture's Phong model vs its formula evaluated on Mitsuba ray
casts, gradients vs finite differences, bad input."""
import gc

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

import raster
from mitsuba_plugins import ReliefError
from raster.core.rasterize import Target
from _rayref import T, diffuse, interior, mesh, ray_cast, scene, sensor


def _texture(res=8, seed=4):
    rng = np.random.default_rng(seed)
    return (0.2 + 0.7 * rng.random((res, res, 3))).astype(np.float32)


def _bitmap(arr):
    return {"type": "diffuse", "reflectance": {"type": "bitmap", "bitmap": mi.Bitmap(arr),
                                               "raw": True, "filter_type": "bilinear"}}


def _lit_scene(lights, res=(48, 36), **shapes):
    """Convex objects side by side, lights on the camera's side: no visible shadows."""
    objects = {
        "ball": {"type": "sphere", "center": [-0.9, 0.0, 0.0], "radius": 0.6, "bsdf": _bitmap(_texture())},
        "box": {"type": "cube", "to_world": T().translate([0.6, -0.1, 0]).rotate([0, 1, 0], 30).scale(0.45),
                "bsdf": diffuse((0.8, 0.5, 0.2))},
        "tile": {"type": "rectangle", "to_world": T().translate([1.6, 0.4, -0.4]).rotate([0, 1, 0], -20).scale(0.35),
                 "bsdf": {"type": "twosided", "bsdf": diffuse((0.3, 0.6, 0.7))}},
    }
    objects.update(shapes)
    objects.update(lights)
    return scene(objects, sensor(origin=(0.3, 0.8, 5.0), target=(0.3, 0, 0), res=res, spp=64))


POINT_DIR = {
    "sun": {"type": "directional", "direction": [-0.3, -0.5, -1.0], "irradiance": {"type": "rgb", "value": [0.6, 0.5, 0.4]}},
    "bulb": {"type": "point", "position": [0.5, 2.5, 4.0], "intensity": {"type": "rgb", "value": [9.0, 10.0, 12.0]}},
}


def _mitsuba(sc, spp=128, seed=0):
    return np.array(mi.render(sc, spp=spp, seed=seed))


def test_lambert_matches_direct_point_and_directional():
    sc = _lit_scene(POINT_DIR)
    ref = _mitsuba(sc)
    f = raster.render(sc, spp=16).numpy()
    ours = f["color"]
    assert np.isfinite(ours).all()
    inner = interior(f["shape_index"], f["normal"])
    assert inner.sum() > 200
    # Mitsuba's Monte Carlo error here is pixel-position noise over a smooth image:
    # bounded by the difference of two independent Mitsuba renders.
    ref2 = _mitsuba(sc, seed=1)
    noise = np.abs(ref - ref2)[inner].mean()
    err = np.abs(ours - ref)[inner]
    assert err.mean() <= 2 * noise + 1e-3
    assert np.percentile(err, 99) <= 0.03 * ref[inner].max()
    # whole image, silhouettes included (both are box-filtered pixel averages)
    assert abs(ours.mean() - ref.mean()) <= 0.01 * ref.mean()
    # the radiometric 'bsdf' mode agrees with 'lambert' on diffuse surfaces
    np.testing.assert_allclose(raster.render(sc, spp=16, shading="bsdf").numpy()["color"], ours,
                               rtol=1e-4, atol=1e-6)


LIGHTS = {
    "spot": {"spot": {"type": "spot", "to_world": T().look_at(origin=[0.0, 2.0, 3.5], target=[-0.5, 0, 0], up=[0, 1, 0]),
                      "cutoff_angle": 25.0, "beam_width": 15.0, "intensity": {"type": "rgb", "value": 30.0}}},
    "area": {"panel": {"type": "rectangle", "to_world": T().look_at(origin=[1.0, 2.0, 3.0], target=[0.5, 0, 0],
                                                                    up=[0, 1, 0]).scale(0.4),
                       "emitter": {"type": "area", "radiance": {"type": "rgb", "value": [4.0, 3.0, 2.0]}},
                       "bsdf": diffuse((0, 0, 0))}},
    # an environment is occluded by neighbours (shadows are not this issue's): one ball alone
    "environment": {"sky": {"type": "constant", "radiance": {"type": "rgb", "value": [0.15, 0.2, 0.3]}},
                    "box": {"type": "rectangle", "to_world": T().translate([0, 0, -50])},
                    "tile": {"type": "rectangle", "to_world": T().translate([0, 0, -50])}},
}


@pytest.mark.parametrize("light", sorted(LIGHTS))
def test_spot_area_and_environment_match_direct(light):
    sc = _lit_scene(LIGHTS[light], res=(40, 30))
    ref = _mitsuba(sc, spp=256)
    f = raster.render(sc, spp=4, light_samples=64).numpy()
    ours = f["color"]
    assert np.isfinite(ours).all()
    bg = interior(np.where(f["shape_index"] < 0, 7, -1))     # pixels and neighbours all background
    np.testing.assert_allclose(ours[bg], ref[bg], rtol=1e-5, atol=1e-7)
    inner = interior(f["shape_index"], f["normal"])
    checked = 0
    for k, name in enumerate(s.id() for s in sc.shapes()):
        m = inner & (f["shape_index"] == k)
        if m.sum() < 20:
            continue
        checked += 1
        a, b = ours[m].mean(0), ref[m].mean(0)
        # fixed light samples (rotated per pixel) vs Mitsuba's MIS: means within 4 %
        np.testing.assert_allclose(a, b, rtol=0.04, atol=2e-3, err_msg=name)
    assert checked >= 1


def test_phong_follows_the_lecture_formula():
    """I = Ia Ka Od + sum Si fatt Ip [kd Od (N.L) + Ks Os (N.H)^n], evaluated in numpy
    on Mitsuba's ray-cast positions and normals."""
    sc = scene({
        "ball": {"type": "sphere", "center": [0, 0, 0], "radius": 1.0, "bsdf": diffuse((0.7, 0.4, 0.2))},
        "bulb": {"type": "point", "position": [2.0, 2.0, 3.0], "intensity": {"type": "rgb", "value": [5.0, 6.0, 7.0]}},
        "sun": {"type": "directional", "direction": [1.0, -0.2, -0.5], "irradiance": {"type": "rgb", "value": 0.8}},
    }, sensor(origin=(0, 0.5, 4.0), res=(32, 32)))
    ph = raster.Phong(ambient=(0.1, 0.12, 0.14), ka=0.9, kd=0.8, ks=0.6, specular=(1.0, 0.9, 0.8),
                      exponent=20.0, attenuation=(0.2, 0.1, 0.05))
    f = raster.render(sc, shading="phong", phong=ph).numpy()
    ref = ray_cast(sc)
    hit = ref["hit"] & (f["shape_index"] == 0)
    eye = np.array([0, 0.5, 4.0])
    p = eye + ref["d"] * np.where(ref["hit"], ref["depth"], 1.0)[..., None]
    N, V = ref["normal"], -ref["d"]
    Od = np.array([0.7, 0.4, 0.2])
    I = np.array([0.1, 0.12, 0.14]) * 0.9 * Od + np.zeros_like(p)
    lights = [(np.array([2.0, 2.0, 3.0]) - p, np.array([5.0, 6.0, 7.0]), True),
              (np.broadcast_to(-np.array([1.0, -0.2, -0.5]) / np.linalg.norm([1.0, -0.2, -0.5]), p.shape),
               np.array([0.8] * 3), False)]
    for Lv, Ip, positional in lights:
        d = np.linalg.norm(Lv, axis=-1, keepdims=True)
        L = Lv / d
        fatt = np.minimum(1 / (0.2 + 0.1 * d + 0.05 * d * d), 1) if positional else 1.0
        H = L + V
        H /= np.linalg.norm(H, axis=-1, keepdims=True)
        ndl = (N * L).sum(-1, keepdims=True)
        ndh = np.maximum((N * H).sum(-1, keepdims=True), 0)
        spec = np.where(ndl > 0, ndh ** 20.0, 0)
        I = I + fatt * Ip * (0.8 * Od * np.maximum(ndl, 0) + 0.6 * np.array([1.0, 0.9, 0.8]) * spec)
    np.testing.assert_allclose(f["color"][hit], I[hit], rtol=2e-3, atol=2e-4)


def _grad_scene():
    return _lit_scene({"bulb": POINT_DIR["bulb"]}, res=(24, 18))


def _loss(sc, weights):
    return dr.sum(raster.render(sc).color * weights, axis=None)


@pytest.mark.parametrize("key", ["ball.bsdf.reflectance.data", "bulb.intensity.value"])
def test_gradients_match_finite_differences(key):
    sc = _grad_scene()
    params = mi.traverse(sc)
    rng = np.random.default_rng(5)
    weights = mi.TensorXf(rng.random((18, 24, 3)).astype(np.float32))
    value = type(params[key])(params[key])
    direction = rng.standard_normal(dr.width(value) if not hasattr(value, "shape") else
                                    int(np.prod(value.shape))).astype(np.float32)
    if isinstance(value, mi.TensorXf):
        v = mi.TensorXf(direction.reshape(value.shape))
    else:
        v = type(value)(*[float(x) for x in direction]) if dr.width(value) == 1 else type(value)(direction)
    dr.enable_grad(params[key])
    params.update()
    loss = _loss(sc, weights)
    dr.backward(loss)
    g = dr.grad(params[key])
    analytic = float(dr.sum(g * v, axis=None)[0]) if not isinstance(g, mi.TensorXf) else \
        float(np.sum(np.array(g) * np.array(v)))
    eps = 1e-2
    vals = []
    for s in (+1, -1):
        params[key] = dr.detach(value) + s * eps * v
        params.update()
        vals.append(float(np.asarray(_loss(sc, weights))))
    params[key] = value
    params.update()
    fd = (vals[0] - vals[1]) / (2 * eps)
    assert abs(fd) > 1e-3
    assert abs(analytic - fd) <= 0.1 * abs(fd), (analytic, fd)


# -- bad input ------------------------------------------------------------------------

def test_unsupported_shape_and_sensor():
    grid = np.ones((3, 3, 3, 1), np.float32)
    grid[1, 1, 1] = -1.0
    with pytest.raises(ReliefError, match="SDFGrid"):
        raster.render(scene({"c": {"type": "sdfgrid", "grid": mi.TensorXf(grid)}}))
    for s in ({"type": "radiancemeter", "origin": [0, 0, 3], "direction": [0, 0, -1],
               "film": {"type": "hdrfilm", "width": 1, "height": 1}},):
        with pytest.raises(ReliefError, match="perspective"):
            raster.render(scene({"b": {"type": "sphere"}}, s))


def test_bad_arguments():
    sc = scene({"b": {"type": "sphere"}}, sensor(res=(8, 8)))
    for kw, msg in (({"spp": 3}, "square"), ({"spp": 0}, "square"), ({"spp": True}, "square"),
                    ({"spp": 4.0}, "square"), ({"shading": "gouraud"}, "shading"),
                    ({"cull": "sideways"}, "cull"), ({"light_samples": 0}, "light_samples"),
                    ({"sphere_segments": 2}, "sphere_segments"), ({"sensor": 3}, "sensor"),
                    # settings objects of the wrong type reached the passes as AttributeErrors
                    ({"shadows": "map", "shadow_map": 5}, "shadow_map: expected None or a raster.shadows"),
                    ({"shadows": "map", "shadow_map": {"resolution": 512}}, "shadow_map"),
                    ({"shadows": "map", "moment_map": 3}, "moment_map: expected"),
                    ({"shading": "phong", "phong": 1}, "phong: expected"),
                    ({"shading": "xtoon", "xtoon": "warm"}, "xtoon: expected"),
                    ({"visibility": 1}, "visibility: expected None or a function")):
        with pytest.raises(ReliefError, match=msg):
            raster.render(sc, **kw)
    with pytest.raises(ReliefError, match="mi.Scene"):
        raster.render({"type": "scene"})


def test_empty_scene_is_background():
    f = raster.render(scene({}, sensor(res=(8, 6)))).numpy()
    assert np.all(f["color"] == 0) and np.all(np.isinf(f["depth"])) and np.all(f["shape_index"] == -1)
    sky = raster.render(scene({"sky": {"type": "constant", "radiance": {"type": "rgb", "value": [0.2, 0.3, 0.4]}}},
                              sensor(res=(8, 6)))).numpy()["color"]
    np.testing.assert_allclose(sky, np.broadcast_to([0.2, 0.3, 0.4], sky.shape), rtol=1e-6)


def _sheet(nan_rows=(), degenerate=False):
    """A 6 x 6 vertex grid in the z = 0 plane; rows of NaN vertices or extra
    zero-area triangles (repeated and collinear vertices)."""
    gx, gy = np.meshgrid(np.linspace(-1, 1, 6), np.linspace(-1, 1, 6))
    P = np.stack([gx.ravel(), gy.ravel(), np.zeros(36)], -1)
    tris = []
    for i in range(5):
        for j in range(5):
            a = i * 6 + j
            tris += [(a, a + 1, a + 7), (a, a + 7, a + 6)]
    good = [t for t in tris if not any(v // 6 in nan_rows for v in t)]
    for r in nan_rows:
        P[r * 6:(r + 1) * 6] = np.nan
    if degenerate:
        tris += [(0, 0, 7), (0, 1, 2), (8, 8, 8), (3, 9, 15)]    # points, collinear rows and columns
    return P, np.array(tris), np.array(good)


@pytest.mark.parametrize("case", ["nan", "zero_area"])
def test_nan_and_zero_area_triangles(case):
    P, tris, good = _sheet(nan_rows=(2,)) if case == "nan" else _sheet(degenerate=True)
    cam = sensor(origin=(0.2, 0.3, 3.0), res=(24, 24))
    light = {"bulb": {"type": "point", "position": [0, 0, 3.0]}}
    sc = scene({"sheet": mesh("sheet", P, tris)} | light, cam)
    f = raster.render(sc, spp=9).numpy()     # odd n: the AOVs are the pixel centre's
    for k in ("color", "normal", "uv"):
        assert np.isfinite(f[k]).all()
    # what is drawn is what Mitsuba sees of the valid triangles
    clean = scene({"sheet": mesh("clean", np.nan_to_num(P, nan=5.0), good)} | light, cam)
    ref = ray_cast(clean)
    assert np.array_equal(f["shape_index"] >= 0, ref["hit"])
    hit = ref["hit"]
    assert (np.abs(f["depth"][hit] - ref["depth"][hit]) / ref["depth"][hit]).max() <= 1e-4


def test_nan_light_gives_no_nan_pixels():
    sc = scene({"b": {"type": "sphere"}, "bulb": {"type": "point", "position": [0, 2, 3]}}, sensor(res=(8, 8)))
    params = mi.traverse(sc)
    params["bulb.intensity.value"] = mi.Float(np.nan)
    params.update()
    assert np.isfinite(raster.render(sc).numpy()["color"]).all()


def test_stratified_sample_pattern():
    t = Target.for_spp(2, 1, 9)
    X, Y = t.sample_position(dr.arange(mi.UInt32, t.size))
    X, Y = np.array(X) / 3, np.array(Y) / 3
    # pixel 0's samples at ((i + 0.5) / 3, (j + 0.5) / 3), then pixel 1's
    np.testing.assert_allclose(X[:9], np.tile((np.arange(3) + 0.5) / 3, 3), atol=1e-6)
    np.testing.assert_allclose(Y[:9], np.repeat((np.arange(3) + 0.5) / 3, 3), atol=1e-6)
    np.testing.assert_allclose(X[9:], X[:9] + 1, atol=1e-6)


def test_decal_priority_wins_coplanar_ties():
    """A decal quad coplanar with its base (a differently triangulated, rotated
    quad in the same plane): with a priority level it is seen wherever Mitsuba's
    ray cast of the decal alone hits it, and a quad slightly in front still
    hides both."""
    plane = T().translate([0.1, 0.0, 0.0]).rotate([1, 0.2, 0], -50)
    shapes = {"base": {"type": "rectangle", "to_world": plane.rotate([0, 0, 1], 17).scale(1.5)},
              "decal": {"type": "rectangle", "to_world": plane.translate([0.2, -0.1, 0]).scale(0.5),
                        "bsdf": diffuse((0.9, 0.1, 0.1))},
              "cover": {"type": "rectangle", "to_world": plane.translate([-0.4, 0.3, 0.01]).scale(0.3)}}
    cam = sensor(origin=(0.3, 1.0, 3.0), res=(48, 40))
    sc = scene(shapes, cam)
    alone = ray_cast(scene({"decal": shapes["decal"]}, cam))["hit"]
    cover = ray_cast(scene({"cover": shapes["cover"]}, cam))["hit"]
    fighting = raster.render(sc, shading="albedo").numpy()["shape_index"]
    assert (fighting[alone & ~cover] == 1).mean() < 0.9        # z-fighting without a priority
    f = raster.render(sc, shading="albedo", priority={"decal": 1}).numpy()
    assert np.all(f["shape_index"][alone & ~cover] == 1)
    assert np.all(f["shape_index"][cover] == 2)
    assert np.all(f["shape_index"][~alone & ~cover] != 1)
    with pytest.raises(ReliefError, match="priority"):
        raster.render(sc, priority={"nothing": 1})


def _sky(h=16, w=32):
    v, u = np.meshgrid((np.arange(h) + 0.5) / h, (np.arange(w) + 0.5) / w, indexing="ij")
    sky = np.stack([0.3 + 0.2 * np.cos(2 * np.pi * u), 0.4 + 0.3 * (1 - v), 0.5 + 0.1 * np.sin(np.pi * v)], -1)
    return sky.astype(np.float32)


@pytest.mark.parametrize("kind", ["envmap", "relief_envmap", "relief_cubemap"])
def test_environment_maps_background_and_lighting(kind):
    """Lat-long and cube-map environments (built-in and relief's): background
    pixels equal Mitsuba's, a lone diffuse ball is lit like Mitsuba's direct."""
    if kind == "relief_cubemap":
        n = 8
        faces = {f: mi.Bitmap(np.full((n, n, 3), 0.2 + 0.1 * k, np.float32))
                 for k, f in enumerate(("px", "nx", "py", "ny", "pz", "nz"))}
        env = {"type": kind, **faces}
    else:
        env = {"type": kind, "bitmap": mi.Bitmap(_sky())}
    sc = scene({"ball": {"type": "sphere", "radius": 0.8, "bsdf": diffuse((0.7, 0.7, 0.7))}, "sky": env},
               sensor(origin=(0, 0.5, 3.0), res=(32, 24)))
    ref = _mitsuba(sc, spp=256)
    f = raster.render(sc, spp=4, light_samples=64).numpy()
    bg = interior(np.where(f["shape_index"] < 0, 7, -1))
    # (pixel averages of a smooth map: 4 stratified vs 256 random positions)
    np.testing.assert_allclose(f["color"][bg], ref[bg], rtol=3e-3, atol=1e-6)
    m = interior(f["shape_index"])
    np.testing.assert_allclose(f["color"][m].mean(0), ref[m].mean(0), rtol=0.03)


def test_moving_camera_lights_and_shapes_does_not_recompile():
    """Per-frame values enter the kernels as opaque scalars: after moving the
    camera, a light and a sphere through mi.traverse, the frame runs the very
    same kernels (same hashes)."""
    sc = scene({"ball": {"type": "sphere", "center": [0, 0, 0], "radius": 0.6, "bsdf": diffuse((0.3, 0.4, 0.5))},
                "box": {"type": "cube", "to_world": T().translate([1, 0, 0]).scale(0.3)},
                "bulb": {"type": "point", "position": [1, 2.0, 3]}}, sensor(res=(32, 24)))
    params = mi.traverse(sc)

    def kernels(k):
        params["sensor.to_world"] = T().look_at(origin=[0.2 * k, 0.5, 3.0 + 0.1 * k], target=[0, 0, 0], up=[0, 1, 0])
        params["bulb.position"] = mi.Point3f(1.0, 2.0 + k, 3.0)
        params["ball.to_world"] = T().translate([0.1 * k, 0, 0]).scale(0.5 + 0.1 * k)
        params.update()
        # Dr.Jit sizes virtual-call tables by the live instance registry: let
        # earlier tests' objects go first, so that only our values differ.
        gc.collect()
        dr.kernel_history()
        raster.render(sc).numpy()
        return {h["hash"] for h in dr.kernel_history() if h["type"] == dr.KernelType.JIT}

    flag = dr.flag(dr.JitFlag.KernelHistory)
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    try:
        kernels(0)
        assert kernels(1) == kernels(2)
    finally:
        dr.set_flag(dr.JitFlag.KernelHistory, flag)
