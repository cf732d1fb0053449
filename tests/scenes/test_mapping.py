"""The mapping-applications scenes do what the lecture's table says, checked
against ray casts of the same scene and the texture arrays themselves."""
import drjit as dr
import mitsuba as mi
import numpy as np

import scenes
from scenes import textures


def _pixel_uvs(scene, offsets=((0.5, 0.5), (0.02, 0.02), (0.98, 0.02), (0.02, 0.98), (0.98, 0.98))):
    """uv and hit shape id at several points of every pixel, by Mitsuba ray casts."""
    sensor = scene.sensors()[0]
    w, h = sensor.film().crop_size()
    y, x = np.mgrid[0:h, 0:w]
    out = []
    for ox, oy in offsets:
        pos = mi.Point2f(((x.ravel() + ox) / w).astype(np.float32), ((y.ravel() + oy) / h).astype(np.float32))
        ray, _ = sensor.sample_ray(0.0, 0.5, pos, mi.Point2f(0.5, 0.5))
        si = scene.ray_intersect(ray)
        uv = np.array(si.uv).T.reshape(h, w, 2)
        out.append((uv, np.array(si.is_valid()).reshape(h, w), np.array(si.t).reshape(h, w)))
    return out


def _texel(uv, shape):
    # nearest lookup in the builder's image (row 0 at the top; Mitsuba v = 0 at the bottom of a rectangle)
    hh, ww = shape[:2]
    col = np.clip((uv[..., 0] * ww).astype(int), 0, ww - 1)
    row = np.clip(hh - 1 - (uv[..., 1] * hh).astype(int), 0, hh - 1)
    return row, col


def _same_texel_mask(samples, shape):
    rows_cols = [_texel(uv, shape) for uv, _, _ in samples]
    valid = np.all([v for _, v, _ in samples], axis=0)
    r0, c0 = rows_cols[0]
    same = np.all([(r == r0) & (c == c0) for r, c in rows_cols], axis=0)
    return valid & same, r0, c0


def test_light_map_shows_the_emission_image_upright_and_exact():
    em = np.zeros((2, 4, 3), np.float32)
    em[0] = [5.0, 0.5, 0.5]     # top row red
    em[1] = [0.5, 0.5, 5.0]     # bottom row blue
    em[:, 1] *= 2.0
    d = scenes.build("light_map", res=(96, 48), spp=4, emission=em)
    d["sign"]["emitter"]["radiance"]["filter_type"] = "nearest"
    del d["floor"]        # only the sign, so the ray cast's uv belongs to it
    scene = mi.load_dict(d)
    img = np.array(mi.render(scene, spp=4))
    inside, row, col = _same_texel_mask(_pixel_uvs(scene), em.shape)
    assert inside.sum() > 200
    assert np.allclose(img[inside], em[row[inside], col[inside]], rtol=1e-5)
    ys, _ = np.nonzero(inside)
    red = inside & (img[..., 0] > img[..., 2])
    assert np.nonzero(red)[0].mean() < ys.mean()   # red (image top) is the upper half on screen


def test_light_map_lights_the_floor():
    scene = mi.load_dict(scenes.build("light_map", res=(64, 32), spp=8))
    img = np.array(mi.render(scene))
    assert img[-8:].mean() > 0.01     # floor in front of the sign receives light


def test_diffuse_detail_is_albedo_over_pi_times_irradiance_cos():
    tex = textures.checker(res=8, cells=4, a=(0.8, 0.5, 0.2), b=(0.1, 0.3, 0.6))
    d = scenes.build("diffuse_detail", res=(64, 48), spp=4, texture=tex, filter_type="nearest")
    scene = mi.load_dict(d)
    img = np.array(mi.render(scene, spp=4))
    inside, row, col = _same_texel_mask(_pixel_uvs(scene), tex.shape)
    assert inside.sum() > 200
    light = np.array(d["light"]["direction"], float)
    light /= np.linalg.norm(light)
    cos = -light[1]        # the plane's normal is +Y
    e = d["light"]["irradiance"]["value"]
    expected = tex[row[inside], col[inside]] / np.pi * e * cos   # Lambert: L = ρ/π · E · cos θ
    assert np.allclose(img[inside], expected, rtol=1e-4)


def test_glossy_detail_polished_band_reflects_more():
    d = scenes.build("glossy_detail", res=(48, 36), spp=4)
    scene = mi.load_dict(d)
    params = mi.traverse(scene)
    key = [k for k in params.keys() if "specular_reflectance.data" in k][0]
    spec = np.array(params[key])
    assert spec.max() > 0.9 and spec.min() < 0.1      # a polished band and a tarnished rest
    img = np.array(mi.render(scene))
    assert np.isfinite(img).all()
