"""The film's reconstruction filter in the raster resolve (raster.core.reconstruction)
against Mitsuba's own image of the same scene (its image block weights every
sample by the filter): box, tent and gaussian."""
import mitsuba as mi
import numpy as np
import pytest

import raster
from raster.core import reconstruction

from _rayref import T, diffuse, scene, sensor
from _shadowref import point


def _scene(rfilter, spp):
    return scene({"ground": {"type": "rectangle", "to_world": T().rotate([1, 0, 0], -90).scale(3),
                             "bsdf": diffuse((0.7, 0.7, 0.7))},
                  "box": {"type": "cube", "to_world": T().translate([0, 0.4, 0]).rotate([0, 1, 0], 30).scale(0.4),
                          "bsdf": diffuse((0.9, 0.2, 0.1))},
                  "lamp": point((1.0, 3.0, 2.0), 20.0)},
                 sensor(origin=(0.3, 2.5, 3.0), target=(0, 0.2, 0), res=(32, 24), spp=spp,
                        film={"rfilter": {"type": rfilter}}))


@pytest.mark.parametrize("rfilter", ["box", "tent", "gaussian"])
def test_resolve_weights_samples_like_mitsuba(rfilter):
    sc = _scene(rfilter, 256)
    ref1 = np.array(mi.render(sc, spp=256, seed=0))
    ref2 = np.array(mi.render(sc, spp=256, seed=1))
    noise = np.sqrt(np.mean((ref1 - ref2) ** 2))
    ours = np.asarray(raster.render(sc, spp=16, shadows="map").color)
    err = np.sqrt(np.mean((ours - ref1) ** 2))
    # within the reference's noise (plus the 8x8 grid's quadrature of the filter)
    assert err <= 1.5 * noise, (err, noise)
    if rfilter != "box":
        # a box resolve is clearly further off
        box = np.asarray(raster.render(_scene("box", 4), spp=16, shadows="map").color)
        assert np.sqrt(np.mean((box - ref1) ** 2)) > 3 * noise


def test_filter_weights_are_mitsubas():
    g = mi.load_dict({"type": "gaussian"})
    w = reconstruction.axis_weights(g, 2)
    assert w.shape == (5, 2)
    # the sample at 0.25 of the pixel to the left is 1.25 from this centre... seen as offset -1.25
    assert abs(w[1, 0] - float(g.eval(mi.Float(-1.25))[0])) < 1e-7


@pytest.mark.parametrize("rfilter", ["tent", "gaussian"])
def test_one_sample_per_pixel_is_filtered_over_the_neighbours(rfilter):
    """At 1 spp each pixel's colour is the filter's weighted mean of the
    neighbouring pixel centres' colours, with Mitsuba's own filter weights
    (a numpy sum over the box-film frame here); the AOVs are the pixel
    centres' own, unfiltered."""
    box = raster.render(_scene("box", 1))
    ours = raster.render(_scene(rfilter, 1))
    f = mi.load_dict({"type": rfilter})
    R = int(np.ceil(f.radius() - 0.5))
    w = np.array(f.eval(mi.Float(np.arange(-R, R + 1).astype(np.float32))), np.float64)
    c = np.asarray(box.color, np.float64)
    H, W, _ = c.shape
    acc, wsum = np.zeros_like(c), np.zeros((H, W, 1))
    for dy in range(-R, R + 1):
        for dx in range(-R, R + 1):
            ys, xs = np.arange(H) + dy, np.arange(W) + dx
            oky, okx = (ys >= 0) & (ys < H), (xs >= 0) & (xs < W)
            m = (oky[:, None] & okx[None, :])[..., None]
            shifted = c[np.clip(ys, 0, H - 1)][:, np.clip(xs, 0, W - 1)]
            acc += np.where(m, w[dy + R] * w[dx + R] * shifted, 0.0)
            wsum += np.where(m, w[dy + R] * w[dx + R], 0.0)
    ref = acc / wsum
    assert np.abs(np.asarray(ours.color) - ref).max() <= 1e-5 * max(1.0, np.abs(ref).max())
    for k in ("depth", "normal", "uv", "shape_index"):
        assert np.array_equal(np.asarray(getattr(ours, k)), np.asarray(getattr(box, k))), k
