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
    """Random smooth heights (slopes up to 30°, no ripple) on a 128² map,
    compared where the pixel sees the plane at least two texels inside the
    map's border (Mitsuba's clamped bilinear lookup is flat in the outer half
    texel, where no central difference can follow it).  The two differ by the
    gradient of a bilinear lookup against interpolated central differences,
    which shrinks with the texel (32²: 39-51 dB on four fields, 128²: 62-72
    on the same).  Measured on 44 random fields at 128²: 60.8-81.2 dB; with
    |dp/du| 10 % off 39-55 dB, with one axis's sign flipped 18-33 dB."""
    seed = int(np.random.SeedSequence().entropy % 10_000)
    res = 128
    h = bf.bumps_and_ripple(res, 30, seed, ripple=0.0)
    ref_dict, _ = bf.generated(seed, "height", res=64, height_res=res, texture=h[..., None])
    ref = _render_light_by_light(_builtin_bumpmap(ref_dict, h[..., None]))
    m = IntegrableMap(kind, (res, res, 3), dpdu=(2 * bf.PLANE_HALF,) * 2)
    d, _ = bf.generated(seed, kind, res=64, height_res=res, texture=m.forward(h[..., None]).astype(np.float32))
    img = _render_light_by_light(d)
    inside = _inside_the_map(ref_dict, margin=2.0 / res)
    assert inside.sum() > 200, (seed, inside.sum())
    score = psnr(img[inside], ref[inside], peak=ref.max())
    assert score >= 56.0, (kind, seed, score)


def _render_light_by_light(d):
    """The sum of one render per light, each at the same seed.  The two
    scenes are compared at the same random numbers, and Mitsuba 3.9.1 puts
    three or more area lights in scene.emitters() in an order that changes
    from one load to the next (docs/field-notes.md), which would change which
    light each sample picks: 31 dB between two loads of one scene."""
    lights = [k for k in d if k.startswith("light")]
    total = 0.0
    for k in lights:
        one = {key: v for key, v in d.items() if key == k or key not in lights}
        total = total + np.array(mi.render(mi.load_dict(one), sensor=0, spp=64, seed=3))
    return total


def _inside_the_map(d, margin):
    """(H, W) mask of the pixels of sensor 0 whose four corners and centre
    all hit the plane (a Mitsuba ray cast) at uv within ``margin`` of [0, 1]²
    shrunk on every side."""
    scene = mi.load_dict(d)
    sensor = scene.sensors()[0]
    W, H = sensor.film().crop_size()
    y, x = np.mgrid[0:H, 0:W]
    plane = mi.ShapePtr([s for s in scene.shapes() if s.id() == "plane"][0])
    inside = np.ones((H, W), bool)
    for ox, oy in [(0.5, 0.5), (0, 0), (1, 0), (0, 1), (1, 1)]:
        pos = mi.Point2f(((x + ox) / W).ravel().astype(np.float32), ((y + oy) / H).ravel().astype(np.float32))
        ray, _ = sensor.sample_ray(0.0, 0.5, pos, mi.Point2f(0.5, 0.5))
        si = scene.ray_intersect(ray)
        uv = np.array(si.uv).T.reshape(H, W, 2)
        on_plane = np.array(si.shape == plane).reshape(H, W)
        inside &= on_plane & np.all((uv >= margin) & (uv <= 1 - margin), -1)
    return inside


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
