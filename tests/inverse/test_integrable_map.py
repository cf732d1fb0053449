"""inverse.integrable_map: a tilt or normal map made from a height field shades
like Mitsuba's built-in ``bumpmap`` of that height field; its adjoint against
central differences; heights_of inverts forward."""
import mitsuba as mi
import numpy as np
import pytest

from inverse.fit_bump import psnr
from inverse.integrable_map import IntegrableMap
from scenes import bump_fit as bf


def _builtin_bumpmap(d, heights):
    """The generated height scene with Mitsuba's own ``bumpmap``."""
    surf = d["plane"]["bsdf"]
    d["plane"]["bsdf"] = {"type": "bumpmap", "scale": 1.0, "bsdf": surf["bsdf"],
                          "height": {"type": "bitmap", "bitmap": mi.Bitmap(heights), "raw": True,
                                     "filter_type": "bilinear", "wrap_mode": "clamp"}}
    return d


@pytest.mark.parametrize("kind", ["tilt", "normal"])
def test_map_of_heights_shades_like_the_builtin_bumpmap(kind):
    """Random smooth heights (slopes up to 30°, no ripple). Measured against
    relief_bumpmap's height mode on one field: 51.3-51.4 dB (central
    differences against the bilinear lookup's gradient), the generated
    scenes' own tilt and normal maps the same; with the slopes' sign flipped
    on one axis 34 dB."""
    seed = int(np.random.SeedSequence().entropy % 10_000)
    h = bf.bumps_and_ripple(32, 30, seed, ripple=0.0)
    ref_dict, _ = bf.generated(seed, "height", res=64, height_res=32, texture=h[..., None])
    ref = np.array(mi.render(mi.load_dict(_builtin_bumpmap(ref_dict, h[..., None])), sensor=0, spp=64, seed=3))
    m = IntegrableMap(kind, (32, 32, 3), dpdu=(2 * bf.PLANE_HALF,) * 2)
    d, _ = bf.generated(seed, kind, res=64, height_res=32, texture=m.forward(h[..., None]).astype(np.float32))
    img = np.array(mi.render(mi.load_dict(d), sensor=0, spp=64, seed=3))
    assert psnr(img, ref) >= 45.0, (kind, seed, psnr(img, ref))


@pytest.mark.parametrize("kind", ["tilt", "normal"])
def test_adjoint_and_inverse(kind):
    rng = np.random.default_rng()
    m = IntegrableMap(kind, (9, 7, 3), scale=rng.uniform(0.5, 2.0), dpdu=tuple(rng.uniform(1, 5, 2)))
    D = 0.3 * rng.standard_normal((9, 7, 1))
    g = rng.standard_normal((9, 7, 3))
    dD = rng.standard_normal(D.shape)
    e = 1e-6
    fd = (np.sum(m.forward(D + e * dD) * g) - np.sum(m.forward(D - e * dD) * g)) / (2 * e)
    assert np.isclose(np.sum(m.adjoint(D, g) * dD), fd, rtol=1e-6, atol=1e-9)
    y, x = np.mgrid[0:9, 0:7] / 9.0
    smooth = (np.sin(3 * x) + np.cos(2 * y))[..., None]
    back = m.heights_of(m.forward(smooth))
    assert np.abs((back - back.mean()) - (smooth - smooth.mean())).max() < 1e-8
