"""Environment light (raster.surface.environment_light) against Mitsuba's ``direct``
integrator along the same pixel-centre rays, on a museum-like HDR map made
here (a sun blob carrying about half the power over a sky gradient): the
unshadowed integral exact at any light_samples, shadows converging as
light_samples grows, within the reference's own noise at the defaults."""
import mitsuba as mi
import numpy as np
import pytest

import raster
from raster.surface import environment_light as envlight

from _envref import direct_at_centres, envmap, museum_map
from _rayref import T, diffuse, scene, sensor

GROUND = {"type": "rectangle", "to_world": T().rotate([1, 0, 0], -90).scale(4), "bsdf": diffuse((0.6, 0.6, 0.6))}


def _errors(ours, ref1, ref2):
    m = ref1.mean()
    return (abs(ours.mean() / m - 1), np.sqrt(np.mean((ours - ref1) ** 2)) / m,
            np.sqrt(np.mean((ref2 - ref1) ** 2)) / m)


@pytest.fixture(scope="module")
def ball():
    sc = scene({"ball": {"type": "sphere", "radius": 0.8, "bsdf": diffuse((0.5, 0.5, 0.5))},
                "env": envmap()}, sensor(origin=(0.5, 1.0, 5.5), target=(0, 0, 0), res=(32, 24)))
    return sc, direct_at_centres(sc, 1024, 0), direct_at_centres(sc, 1024, 1)


@pytest.fixture(scope="module")
def yard():
    sc = scene({"ground": GROUND,
                "box": {"type": "cube", "to_world": T().translate([0, 0.6, 0]).rotate([0, 1, 0], 25).scale(0.5),
                        "bsdf": diffuse((0.8, 0.4, 0.2))},
                "ball": {"type": "sphere", "center": [1.3, 0.5, 0.6], "radius": 0.5,
                         "bsdf": {"type": "twosided", "bsdf": diffuse((0.3, 0.5, 0.8))}},
                "env": envmap()}, sensor(origin=(0.5, 4.0, 5.5), target=(0, 0.3, 0), res=(48, 36)))
    return sc, direct_at_centres(sc, 256, 0), direct_at_centres(sc, 256, 1)


@pytest.mark.parametrize("light_samples", [4, 64])
@pytest.mark.parametrize("shading", ["lambert", "bsdf"])
def test_unshadowed_integral_is_exact(ball, light_samples, shading):
    """Nothing occludes a lone convex sphere: the image is the unshadowed
    integral, exact (to the reference's noise) whatever light_samples is."""
    sc, ref1, ref2 = ball
    ours = np.asarray(raster.render(sc, shading=shading, shadows="map", light_samples=light_samples).color)
    bias, err, noise = _errors(ours, ref1, ref2)
    assert bias <= 2e-3, bias
    assert err <= noise, (err, noise)


@pytest.mark.parametrize("shadows", ["volume-zfail", "map"])
def test_shadowed_scene_matches_direct_at_defaults(yard, shadows):
    sc, ref1, ref2 = yard
    ours = np.asarray(raster.render(sc, shading="bsdf", shadows=shadows).color)
    bias, err, noise = _errors(ours, ref1, ref2)
    assert bias <= 5e-3, bias
    assert err <= noise, (err, noise)
    # the shadows are seen: without them the error is far outside the noise
    plain = np.asarray(raster.render(sc, shading="bsdf").color)
    assert _errors(plain, ref1, ref2)[1] > 3 * noise


def test_converges_as_light_samples_grow(yard):
    sc, ref1, ref2 = yard
    res = {K: _errors(np.asarray(raster.render(sc, shading="bsdf", shadows="volume-zfail",
                                               light_samples=K).color), ref1, ref2) for K in (16, 64, 256)}
    assert all(b <= 1.5e-2 for b, _, _ in res.values()), res
    assert res[256][0] <= 2e-3 and res[256][1] <= res[64][1] <= res[16][1], res


def test_median_cut_directions_carry_equal_power():
    """Debevec's median cut: the regions' luminance powers sum to the map's and,
    on a map where no row or column of texels holds much (the sky without the
    sun), are equal within 10 % (cuts fall between texel rows or columns)."""
    for sun_peak, tol in ((400.0, None), (0.0, 0.10)):
        e = mi.load_dict({"type": "envmap", "bitmap": mi.Bitmap(museum_map(sun_peak=sun_peak))})
        Le, d, dw = envlight.radiance_grid(e, 256, 128)
        texel = envlight._luminance(Le) * dw
        for K in (16, 64, 256):
            dirs, power = envlight.median_cut(Le, d, dw, K)
            lum = power @ np.array(envlight.LUMINANCE)
            assert abs(lum.sum() / texel.sum() - 1) < 1e-9
            mean = texel.sum() / K
            if tol is not None:
                assert np.abs(lum - mean).max() <= tol * mean, (K, lum)
            assert np.allclose(np.linalg.norm(dirs, axis=1), 1.0)
    # and the irradiance table against the analytic integral of a constant map: E = pi L
    const = mi.load_dict({"type": "constant", "radiance": {"type": "rgb", "value": [0.7, 0.7, 0.7]}})
    L2, d2, w2 = envlight.radiance_grid(const, 256, 128)
    E = envlight.irradiance_table(L2, d2, w2)
    assert np.abs(E / (np.pi * 0.7) - 1).max() < 2e-3


def _env_of(kind, rng):
    img = (0.2 + rng.random((8, 16, 3)) * 2).astype(np.float32)
    if kind == "constant":
        return {"type": "constant", "radiance": {"type": "rgb", "value": rng.uniform(0.5, 2, 3).tolist()}}
    if kind == "relief_cubemap":
        from mitsuba_plugins import envmap_convert as ec
        return {"type": kind, "bitmap": mi.Bitmap(ec.faces_to_cross(ec.latlong_to_cube(img, 4))), "scale": 0.7}
    axis = rng.normal(size=3)
    return {"type": kind, "bitmap": mi.Bitmap(img), "scale": 0.7,
            "to_world": T().rotate((axis / np.linalg.norm(axis)).tolist(), float(rng.uniform(0, 360)))}


@pytest.mark.parametrize("kind", ["envmap", "relief_envmap", "relief_cubemap", "constant"])
@pytest.mark.parametrize("shading", ["lambert", "bsdf"])
def test_diffuse_light_of_an_environment_follows_its_parameters(kind, shading):
    """A diffuse ball lit by the environment alone: the image is linear in the
    emitter's scale (d sum / d scale = sum / scale exactly) and in its texels
    (a central difference along a random direction is exact up to rounding).
    The irradiance table was numpy, cut off the AD graph: on the ball both
    derivatives were 0 (background pixels had them)."""
    import drjit as dr
    import mitsuba_plugins
    rng = np.random.default_rng(len(kind) * 7 + len(shading))
    sc = scene({"ball": {"type": "sphere", "radius": 0.8, "bsdf": diffuse((0.6, 0.5, 0.4))}, "env": _env_of(kind, rng)},
               sensor(origin=(0.0, 0.5, 4.0), target=(0, 0, 0), res=(21, 17)))
    mitsuba_plugins.attach_scene(sc)
    params = mi.traverse(sc)
    ball = (np.asarray(raster.render(sc).depth) < 1e30).reshape(17, 21)
    weight = mi.Float(np.repeat(ball.ravel(), 3).astype(np.float32))     # the ball's pixels only
    loss = lambda: dr.sum(raster.render(sc, shading=shading, light_samples=16).color.array * weight)  # noqa: E731
    key = "env.radiance.value" if kind == "constant" else "env.scale"
    v0 = type(params[key])(params[key])
    x = type(v0)(v0)
    dr.enable_grad(x)
    params[key] = x
    params.update()
    value = loss()
    dr.backward(value)
    g = np.array(dr.grad(x)).ravel()
    if kind == "constant":        # per channel: that channel's sum over its radiance
        img = np.asarray(raster.render(sc, shading=shading, light_samples=16).color)[ball]
        exact = img.sum(0) / np.array(v0).ravel()
    else:
        exact = np.array([float(value[0]) / float(v0[0])])
    np.testing.assert_allclose(g, exact, rtol=1e-4)
    params[key] = v0
    params.update()
    if "env.data" in params:
        d0 = type(params["env.data"])(params["env.data"])
        t = mi.Float(d0.array)
        dr.enable_grad(t)
        params["env.data"] = mi.TensorXf(t, d0.shape)
        params.update()
        dr.backward(loss())
        dv = rng.normal(size=dr.width(t)).astype(np.float32)
        g = float(np.dot(np.array(dr.grad(t)), dv))
        vals = []
        for s in (1, -1):
            params["env.data"] = mi.TensorXf(mi.Float(np.array(d0.array) + s * 1e-2 * dv), d0.shape)
            params.update()
            vals.append(float(loss()[0]))
        params["env.data"] = d0
        params.update()
        fd = (vals[0] - vals[1]) / 2e-2
        assert abs(fd) > 1e-3
        assert abs(g - fd) <= 2e-3 * abs(fd), (g, fd)
