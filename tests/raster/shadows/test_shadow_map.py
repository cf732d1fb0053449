"""Shadow maps (raster.shadow_map) against Mitsuba ray tests: a spot
(perspective map), a point light (cube map) and a directional light
(orthographic map fitted to the scene) at 2048^2; the acne / peter-panning
trade-off of the bias; back faces only; percentage-closer filtering;
gradients of the shadowed image (materials, textures, light intensity) vs
finite differences."""
import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

import raster
from mitsuba_plugins import ReliefError
from raster import shadow_map as sm

from _rayref import T, diffuse, scene, sensor
from _shadowref import GROUND, boxes, comparable, occlusion, point, spot, sun, unit

SUN = unit((0.4, 1.0, 0.6))
LIGHTS = {"bulb": point((1, 3, 1.5)), "sun": sun(SUN), "spot": spot((-2, 3, 1), (0, 0, 0), 40)}
REF = [("point", (1, 3, 1.5)), ("directional", SUN), ("spot", (-2, 3, 1), (0, 0, 0), 40)]


def _errors(frame, sc, refs):
    """Per light: (acne: shadowed but lit, peter-panning/leak: lit but shadowed,
    shadowed) as fractions of the comparable light-facing pixels."""
    ok = comparable(frame, sc)
    lit = np.asarray(frame.lit)
    out = []
    for j, r in enumerate(refs):
        m = ok & r["facing"]
        sh = lit[..., j] < 0.5
        out.append(((m & sh & ~r["occluded"]).sum() / m.sum(), (m & ~sh & r["occluded"]).sum() / m.sum(),
                    (m & r["occluded"]).sum() / m.sum()))
    return out


@pytest.fixture(scope="module")
def three_lights():
    sc = boxes(lights=LIGHTS)
    return sc, raster.load(sc), occlusion(sc, REF)


@pytest.mark.parametrize("back_faces", [False, True])
def test_maps_match_ray_tests_at_2048(three_lights, back_faces):
    sc, data, refs = three_lights
    settings = sm.Settings(resolution=2048, back_faces=back_faces)
    if back_faces:
        settings.bias, settings.slope_bias = 0.0, 0.0          # no bias needed
    f = raster.render(data, shadows="map", shadow_map=settings)
    # the README's figures: point (cube map) 6.5e-5, sun 1.1e-4, spot 2.2e-4 of the pixels
    for (acne, leak, shadowed), bound in zip(_errors(f, sc, refs), (6.5e-5, 1.1e-4, 2.2e-4)):
        assert shadowed > 0.005
        assert acne + leak <= bound, (acne + leak, bound)


@pytest.mark.parametrize("kind", ["spot", "point", "directional"])
def test_map_texels_hold_the_nearest_hit_from_the_light(three_lights, kind):
    """Every texel of every view against a Mitsuba ray cast through its centre
    (the boxes are closed meshes: their faces turned away from the light are
    not drawn, raster.core.backface)."""
    sc, data, _ = three_lights
    res = 128
    if kind == "spot":
        o, t = np.array([-2.0, 3, 1]), np.array([0.0, 0, 0])
        light = sm.Light("spot", position=o, frame=sm._frame(t - o), cutoff=np.radians(40.0))
    elif kind == "point":
        light = sm.Light("point", position=np.array([1.0, 3, 1.5]))
    else:
        light = sm.Light("directional", direction=np.array(SUN))
    smap = sm.build(data, light, sm.Settings(resolution=res))
    depth = np.asarray(smap.depth)
    iy, ix = [a.ravel() + 0.5 for a in np.mgrid[0:res, 0:res]]
    compared = 0
    for view in smap.views:
        cam = view.camera
        X, Y = mi.Float(ix.astype(np.float32)), mi.Float(iy.astype(np.float32))
        if view.ortho is None:
            o, d = cam.ray(X, Y)
            axis = np.asarray(cam.to_world, np.float64)[:3, 2]
            si = sc.ray_intersect(mi.Ray3f(o, d))
            ref = np.where(np.asarray(si.is_valid()), np.asarray(si.t) * (np.asarray(d).T @ axis), np.inf)
        else:
            origin, frame, C = view.ortho
            x = (ix / res - cam.cx) / cam.ax
            y = (iy / res - cam.cy) / cam.ay
            back = 100.0
            start = origin + np.outer(x, frame[:, 0]) + np.outer(y, frame[:, 1]) - back * frame[:, 2]
            si = sc.ray_intersect(mi.Ray3f(mi.Point3f(*[start[:, i].astype(np.float32) for i in range(3)]),
                                           mi.Vector3f(*[float(v) for v in frame[:, 2]])))
            ref = np.where(np.asarray(si.is_valid()), np.asarray(si.t) - back, np.inf)
        ours = depth[view.offset:view.offset + res * res]
        hit = np.isfinite(ref)
        with np.errstate(invalid="ignore"):
            close = np.abs(ours - ref) <= 1e-3 * np.maximum(np.abs(ref), 1.0)
        agree = np.where(hit, close, ~np.isfinite(ours))
        # texels next to a jump in the reference (silhouettes, edges) may go either way
        r = np.where(hit, ref, 1e30).reshape(res, res)
        step = 0.02 * max(float(np.abs(ref[hit]).max()) if hit.any() else 1.0, 1.0)
        jump = np.zeros((res, res), bool)
        for ax in (0, 1):
            d = np.abs(np.diff(r, axis=ax)) > step
            if ax == 0:
                jump[:-1] |= d
                jump[1:] |= d
            else:
                jump[:, :-1] |= d
                jump[:, 1:] |= d
        interior = ~jump.ravel()
        assert agree[interior].mean() > 0.9995, (kind, agree[interior].mean())
        compared += (hit & interior).sum()
    assert compared > res * res // 4


def test_bias_trades_acne_for_peter_panning():
    """A box standing on the ground, a low point light and a low sun (1024^2)."""
    sun_dir = unit((1.0, 0.6, 0.3))
    sc = boxes(lights={"bulb": point((2.5, 1.5, 1.0)), "sun": sun(sun_dir)}, box2=None,
               box={"type": "cube", "to_world": T().translate([0, 0.5, 0]).rotate([0, 1, 0], 25).scale(0.5),
                    "bsdf": diffuse((0.8, 0.4, 0.2))})
    data = raster.load(sc)
    refs = occlusion(sc, [("point", (2.5, 1.5, 1.0)), ("directional", sun_dir)])

    def err(**kw):
        return _errors(raster.render(data, shadows="map", shadow_map=sm.Settings(resolution=1024, **kw)),
                       sc, refs)
    none = err(bias=0.0, slope_bias=0.0)
    default = err()
    large = err(bias=0.3, slope_bias=0.0)
    slope_only = err(bias=0.0, slope_bias=1.5)
    back = err(bias=0.0, slope_bias=0.0, back_faces=True)
    for j in range(2):
        assert none[j][0] > 0.1                     # acne: surfaces shadow themselves
        assert default[j][0] < 1e-3 and slope_only[j][0] < 1e-3 and back[j][0] < 1e-3
        assert large[j][1] > 2 * default[j][1]      # peter-panning: shadows leave their casters
        assert default[j][1] < 1e-3


@pytest.mark.parametrize("light, tilt", [("spot", 0), ("point", 25), ("point", 40)])
def test_nothing_shadows_a_lone_plane_off_the_views_axis(light, tilt):
    """A lone plane (nothing can shadow it) lit off the light view's axis: a
    perspective map stores camera z, which changes across a texel of a plane
    that faces the light there; the slope bias by the incidence angle alone
    (near 0 there) left 26 of 2304 lit pixels black."""
    pos = [1.80185, 1.28832, 3.8973]
    emitter = {"type": "spot", "to_world": T().look_at(origin=pos, target=[0, 0, 0], up=[0, 1, 0]),
               "cutoff_angle": 50.0, "beam_width": 40.0, "intensity": {"type": "rgb", "value": 10.0}} \
        if light == "spot" else point(tuple(pos))
    sc = scene({"wall": {"type": "rectangle", "bsdf": diffuse((0.6, 0.5, 0.4)),
                         "to_world": T().translate([0, 0, -2.5]) @ T().rotate([0, 1, 0], tilt) @ T().scale(4)},
                "light": emitter}, sensor(origin=(0.3, 0.5, 5.0), target=(0, 0, 0), res=(48, 48)))
    ref = occlusion(sc, [("spot", tuple(pos), (0, 0, 0), 50.0) if light == "spot" else ("point", tuple(pos))])[0]
    assert not ref["occluded"].any() and ref["facing"].sum() > 2000
    lit = np.asarray(raster.render(sc, shadows="map").lit)[..., 0]
    assert (lit[ref["facing"]] == 1).all(), int((lit[ref["facing"]] < 1).sum())


def test_pcf_is_the_mean_of_hard_lookups_over_its_texels(three_lights):
    """Orthographic map: moving a point by one texel across the light moves its
    lookup by one texel at the same depth, so PCF(p) = mean of the hard
    lookups at the k x k shifted points."""
    sc, data, refs = three_lights
    import importlib
    R = importlib.import_module("raster.core.passes")
    target = raster.core.rasterize.Target(data.camera.width, data.camera.height, 1)
    c = data.camera.opaque()
    _, zbuf = R.geometry_pass(data, target, c=c)
    gb = R.gbuffer_pass(data, target, zbuf, c=c)
    light = sm.Light("directional", direction=np.array(SUN))
    hard_s, soft_s = sm.Settings(resolution=256), sm.Settings(resolution=256, pcf=3)
    smap = sm.build(data, light, soft_s)
    soft = np.asarray(sm.lookup(smap, gb.p, None, soft_s, active=gb.valid))
    view = smap.views[0]
    frame = view.ortho[1]
    texel = 1.0 / (view.camera.width * view.camera.ax)
    acc = np.zeros_like(soft)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            shift = (dx * frame[:, 0] + dy * frame[:, 1]) * texel
            q = gb.p + mi.Vector3f(*[float(x) for x in shift])
            acc += np.asarray(sm.lookup(smap, q, None, hard_s, active=gb.valid))
    acc /= 9
    valid = np.asarray(gb.valid)
    partial = valid & (soft > 0.01) & (soft < 0.99)
    assert partial.sum() > 200
    # rounding of the shifted texel coordinates may move a lookup by one texel
    assert np.mean(np.abs(soft - acc)[valid]) < 1e-3
    assert np.mean(np.abs(soft - acc)[valid] < 1e-6) > 0.99


def _texture(res=8, seed=3):
    rng = np.random.default_rng(seed)
    return (0.2 + 0.7 * rng.random((res, res, 3))).astype(np.float32)


@pytest.mark.parametrize("shadows,key", [("map", "box.bsdf.reflectance.value"),
                                         ("volume-zfail", "ground.bsdf.reflectance.data"),
                                         ("map", "bulb.intensity.value")])
def test_gradients_of_the_shadowed_image_match_finite_differences(shadows, key):
    tex = {"type": "diffuse", "reflectance": {"type": "bitmap", "bitmap": mi.Bitmap(_texture()), "raw": True}}
    sc = boxes(res=(64, 48), lights={"bulb": point((1, 3, 1.5))}, ground={**GROUND, "bsdf": tex})
    params = mi.traverse(sc)
    rng = np.random.default_rng(1)
    weights = mi.TensorXf(rng.random((48, 64, 3)).astype(np.float32))
    settings = sm.Settings(resolution=512)

    def loss():
        f = raster.render(sc, shadows=shadows, shadow_map=settings)
        return dr.sum(f.color * weights, axis=None), f

    value = type(params[key])(params[key])
    n = int(np.prod(value.shape)) if isinstance(value, mi.TensorXf) else dr.width(value) * 3
    v = rng.standard_normal(n).astype(np.float32)
    v = mi.TensorXf(v.reshape(value.shape)) if isinstance(value, mi.TensorXf) else type(value)(*[float(x) for x in v])
    dr.enable_grad(params[key])
    params.update()
    total, f = loss()
    assert (np.asarray(f.lit) < 0.5).sum() > 100          # the shadows are in the image
    dr.backward(total)
    g = dr.grad(params[key])
    analytic = float(np.sum(np.asarray(g) * np.asarray(v)))
    eps = 1e-2
    vals = []
    for s in (+1, -1):
        params[key] = dr.detach(value) + s * eps * v
        params.update()
        vals.append(float(np.asarray(loss()[0])))
    params[key] = value
    params.update()
    fd = (vals[0] - vals[1]) / (2 * eps)
    assert abs(fd) > 1e-3
    assert abs(analytic - fd) <= 0.02 * abs(fd), (analytic, fd)


def test_bad_settings_are_refused(three_lights):
    sc, data, refs = three_lights
    for kw, word in (({"resolution": 0}, "resolution"), ({"pcf": 2}, "pcf"), ({"bias": -1.0}, "bias")):
        with pytest.raises(ReliefError, match=word):
            raster.render(data, shadows="map", shadow_map=sm.Settings(**kw))
