"""Thin-lens sensors (Mitsuba's ``thinlens``) by accumulated pinhole views
(raster.core.thin_lens) against Mitsuba's ``direct`` integrator: the error
falls to Mitsuba's own noise as lens samples grow; the AOVs are the lens
centre's rays (Mitsuba ray casts with aperture sample (0.5, 0.5))."""
import mitsuba as mi
import numpy as np
import pytest

import raster
from mitsuba_plugins import ReliefError
from _rayref import T, diffuse, interior, ray_cast, scene


def _scene(seed=0, res=(48, 36)):
    rng = np.random.default_rng(seed)
    cam = {"type": "thinlens", "fov": 40.0, "aperture_radius": float(rng.uniform(0.15, 0.25)),
           "focus_distance": float(rng.uniform(4.0, 5.0)), "near_clip": 0.1,
           "to_world": T().look_at(origin=[0.3, 0.8, 5.0], target=[0.3, 0, 0], up=[0, 1, 0]),
           "film": {"type": "hdrfilm", "width": res[0], "height": res[1], "rfilter": {"type": "box"}},
           "sampler": {"type": "independent", "sample_count": 4}}
    # objects at several depths, lit from the camera's side (no visible shadows)
    shapes = {
        "near": {"type": "sphere", "center": [-0.9, 0.0, 2.0], "radius": 0.4, "bsdf": diffuse(rng.uniform(0.2, 0.9, 3))},
        "mid": {"type": "cube", "to_world": T().translate([0.6, -0.1, 0]).rotate([0, 1, 0], 30).scale(0.45),
                "bsdf": diffuse(rng.uniform(0.2, 0.9, 3))},
        "far": {"type": "rectangle", "to_world": T().translate([1.6, 0.4, -2.5]).scale(0.8),
                "bsdf": diffuse(rng.uniform(0.2, 0.9, 3))},
        "sun": {"type": "directional", "direction": [-0.06, -0.16, -1.0],
                "irradiance": {"type": "rgb", "value": [1.0, 0.9, 0.8]}},
    }
    return scene(shapes, cam)


def test_thin_lens_converges_to_mitsuba():
    sc = _scene()
    ref1 = np.array(mi.render(sc, spp=512, seed=0))
    ref2 = np.array(mi.render(sc, spp=512, seed=1))
    mean = ref1.mean()
    noise = np.sqrt(np.mean((ref2 - ref1) ** 2)) / mean
    err = {}
    # every view takes the same n x n film samples: in-focus edges need as many as one pinhole
    for n in (1, 4, 64):
        ours = raster.render(sc, spp=16 if n == 64 else 4, lens_samples=n).numpy()["color"]
        err[n] = np.sqrt(np.mean((ours - ref1) ** 2)) / mean
    assert err[64] <= noise, (err, noise)
    assert err[1] > 3 * noise and err[4] > err[64], (err, noise)   # the blur is in the image


def test_thin_lens_aovs_are_the_lens_centre_rays():
    sc = _scene(1)
    ref = ray_cast(sc)
    f = raster.render(sc, lens_samples=4).numpy()
    assert (f["shape_index"] == ref["shape_index"]).mean() >= 0.99
    ok = interior(ref["shape_index"]) & ref["hit"]
    np.testing.assert_allclose(f["depth"][ok], ref["depth"][ok], rtol=1e-4)


def test_lens_samples_must_be_square():
    for bad in (5, 0, -4, 4.0, True):      # -4 was a bare ValueError from math.isqrt
        with pytest.raises(ReliefError, match=r"lens_samples: expected a square number >= 1"):
            raster.render(_scene(res=(8, 6)), lens_samples=bad)
