"""Converters from a displacement map D: the three routes (relief_bumpmap on D,
tilt mode on the tilt map, relief_normalmap on the normal map) render the
same surface; the converters against analytic slopes; bad input."""
import mitsuba as mi
import numpy as np
import pytest

from mitsuba_plugins import ReliefError, maps
from _surface import bitmap, plane_scene, render, smooth_height

NESTED = {"type": "roughplastic", "alpha": 0.3}
SCALE = 0.15


def _routes(res, keys=("height", "builtin", "tilt", "normal", "flat")):
    d = smooth_height(res)
    tilt, tilt_scale = maps.displacement_to_tilt(d, scale=SCALE, uv_size=(2, 2))
    nmap = maps.displacement_to_normalmap(d, scale=SCALE, uv_size=(2, 2))
    bsdfs = {
        "height": {"type": "relief_bumpmap", "height": bitmap(d), "scale": SCALE, "bsdf": NESTED},
        "builtin": {"type": "bumpmap", "height": bitmap(d), "scale": SCALE, "bsdf": NESTED},
        "tilt": {"type": "relief_bumpmap", "mode": "tilt", "tilt": bitmap(tilt), "scale": tilt_scale,
                 "bsdf": NESTED},
        "normal": {"type": "relief_normalmap", "normalmap": bitmap(nmap), "bsdf": NESTED},
        "flat": NESTED,
    }
    return {k: np.array(mi.render(plane_scene(bsdfs[k], res=32), seed=1)) for k in keys}


def test_three_routes_render_the_same_surface():
    img = _routes(64)
    diff = lambda a, b: float(np.abs(img[a] - img[b]).mean())
    relief = diff("height", "flat")        # what the bumps change: ~8.9e-3
    assert relief > 5e-3 and diff("height", "builtin") <= 1e-6
    # Height mode differentiates the bilinear interpolant (piecewise constant
    # per cell), the maps interpolate central differences: a first-order
    # difference, measured 1.3e-4 at 64^2 texels (0.17 % of the mean pixel
    # value 0.077, 1.5 % of the relief's own signal), 3.1e-4 at 32^2.
    assert diff("height", "tilt") <= 2.5e-4 and diff("height", "tilt") <= 0.03 * relief
    assert diff("height", "normal") <= 2.5e-4
    # Tilt and normal maps encode the same normals: only float rounding and
    # the interpolation of (r, g) versus of the unit normal differ (8e-7).
    assert diff("tilt", "normal") <= 1e-5


def test_route_difference_shrinks_with_resolution():
    coarse, fine = _routes(32, ("height", "tilt")), _routes(128, ("height", "tilt"))
    e_coarse = np.abs(coarse["height"] - coarse["tilt"]).mean()
    e_fine = np.abs(fine["height"] - fine["tilt"]).mean()
    assert e_fine < 0.35 * e_coarse     # measured 6.2e-5 vs 3.1e-4


def test_tilt_and_normal_routes_agree_on_the_sphere():
    # the sphere's shading t runs along -v: the normal map needs flip_green
    d = smooth_height(32)
    tilt, ts = maps.displacement_to_tilt(d, scale=0.1)
    nmap = maps.displacement_to_normalmap(d, scale=0.1, flip_green=True)
    a = render({"type": "relief_bumpmap", "mode": "tilt", "tilt": bitmap(tilt), "scale": ts, "bsdf": NESTED})
    b = render({"type": "relief_normalmap", "normalmap": bitmap(nmap), "bsdf": NESTED})
    c = render({"type": "relief_normalmap", "bsdf": NESTED,
                "normalmap": bitmap(maps.displacement_to_normalmap(d, scale=0.1))})
    assert np.abs(a - b).mean() <= 2e-4 < np.abs(a - c).mean()


def test_converters_against_analytic_slopes():
    res = 64
    v, u = (np.mgrid[0:res, 0:res] + 0.5) / res
    d = np.sin(2 * np.pi * u) + 0.5 * np.cos(2 * np.pi * 2 * v)
    scale, lu, lv = 0.2, 2.0, 4.0
    ds = scale * 2 * np.pi * np.cos(2 * np.pi * u) / lu
    dt = -scale * 0.5 * 4 * np.pi * np.sin(2 * np.pi * 2 * v) / lv
    got_s, got_t = maps.slopes(d, scale, (lu, lv))
    # central differences: relative error (k h)^2 / 6 for wave number k
    assert np.abs(got_s - ds).max() <= 2e-3 * np.abs(ds).max()
    assert np.abs(got_t - dt).max() <= 7e-3 * np.abs(dt).max()
    tilt, ts = maps.displacement_to_tilt(d, scale, (lu, lv))
    assert tilt.dtype == np.float32 and tilt.shape == (res, res, 3)
    assert np.allclose(tilt[..., 2], 1) and tilt[..., :2].min() >= 0 and tilt[..., :2].max() <= 1
    assert np.allclose(ts * (2 * tilt[..., 0] - 1), -got_s, atol=1e-6)
    assert np.allclose(ts * (2 * tilt[..., 1] - 1), -got_t, atol=1e-6)
    nmap = maps.displacement_to_normalmap(d, scale, (lu, lv))
    n = 2 * nmap.astype(np.float64) - 1
    assert np.allclose(np.linalg.norm(n, axis=-1), 1, atol=1e-6)
    assert np.allclose(n[..., 0] / n[..., 2], -got_s, atol=1e-5)
    assert np.allclose(n[..., 1] / n[..., 2], -got_t, atol=1e-5)


def test_ramp_and_input_kinds():
    # a ramp rising along +u tilts the normal towards -s: R < 0.5
    d = np.tile(np.linspace(0, 1, 8, endpoint=False), (4, 1))
    tilt, ts = maps.displacement_to_tilt(d, wrap=False)
    assert np.allclose(tilt[..., 0], 0.0) and np.allclose(tilt[..., 1], 0.5) and np.isclose(ts, 1.0)   # dD/du = (1/8) per texel * 8 texels
    # bitmaps (1 and 3 channels: luminance), uint8 read raw, flat maps
    rgb = np.random.default_rng(0).random((6, 5, 3))
    lum = rgb @ np.array([0.212671, 0.715160, 0.072169])
    assert np.allclose(maps.slopes(mi.Bitmap(rgb.astype(np.float32)))[0], maps.slopes(lum)[0], atol=1e-5)
    assert np.allclose(maps.slopes(mi.Bitmap(lum[..., None].astype(np.float32)))[1],
                       maps.slopes(lum)[1], atol=1e-5)
    u8 = (lum * 255).astype(np.uint8)
    assert np.allclose(maps.slopes(u8)[0], maps.slopes(u8 / 255.0)[0])
    flat_tilt, flat_scale = maps.displacement_to_tilt(np.full((4, 4), 0.3))
    assert flat_scale == 1.0 and np.allclose(flat_tilt, [0.5, 0.5, 1.0])
    assert np.allclose(maps.displacement_to_normalmap(np.zeros((4, 4))), [0.5, 0.5, 1.0])


@pytest.mark.parametrize("call,match", [
    (lambda: maps.slopes(np.zeros(5)), "displacement map.*shape"),
    (lambda: maps.slopes(np.zeros((4, 4, 2))), "displacement map.*shape"),
    (lambda: maps.slopes(np.full((4, 4), np.nan)), "finite"),
    (lambda: maps.slopes(np.zeros((4, 4)), uv_size=(0, 1)), "uv_size"),
    (lambda: maps.displacement_to_tilt(np.eye(4), tilt_scale=0.1), "tilt_scale.*largest slope"),
])
def test_bad_input(call, match):
    with pytest.raises(ReliefError, match=match):
        call()
