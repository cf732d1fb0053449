"""raster.core.frame: the normal, uv and shape-index AOVs are computed when
first read. Read after the scene has changed and been drawn again, they
still describe the frame that was rendered: checked against Mitsuba ray
casts through the pixel centres of the scene as it was (the representative
sample at odd n is the pixel centre)."""
import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

import raster
from tests.raster._rayref import diffuse, interior, ray_cast, scene, sensor

T = mi.ScalarTransform4f


def _scene(rng):
    return scene({
        "ball": {"type": "sphere", "center": list(rng.uniform(-0.6, 0.6, 3)), "radius": float(rng.uniform(0.5, 0.9)),
                 "bsdf": diffuse(rng.uniform(0.2, 0.9, 3))},
        "floor": {"type": "rectangle", "to_world": T().translate([0, -1, 0]).rotate([1, 0, 0], -90).scale(3),
                  "bsdf": diffuse(rng.uniform(0.2, 0.9, 3))},
        "sun": {"type": "directional", "direction": list(rng.uniform(-1, 1, 3) - [0, 2, 0])}},
        sensor(origin=(rng.uniform(-1, 1), 2.0, 5.0), res=(40, 30)))


@pytest.mark.parametrize("spp", [1, 9])
def test_aovs_read_later_are_the_rendered_frames(spp):
    seed = int(np.random.SeedSequence().entropy % 10_000)
    sc = _scene(np.random.default_rng(seed))
    ref = ray_cast(sc)
    f = raster.render(sc, spp=spp)
    dr.eval(f.color, f.depth)               # what a frame loop reads; the AOVs wait
    p = mi.traverse(sc)
    p["ball.to_world"] = T().translate([1.5, 0.4, -0.5])
    p.update()
    g = raster.render(sc, spp=spp)
    np.asarray(g.shape_index)               # the later frame's AOVs, read first
    index, normal, uv = np.asarray(f.shape_index), np.asarray(f.normal), np.asarray(f.uv)
    ok = interior(ref["shape_index"])
    assert ok.sum() > 100, seed
    assert np.array_equal(index[ok], ref["shape_index"][ok]), (seed, np.mean(index[ok] != ref["shape_index"][ok]))
    assert np.abs(normal[ok] - ref["normal"][ok]).max() < 2e-3, seed
    assert np.abs(uv[ok] - ref["uv"][ok]).max() < 2e-3, seed
    bg = ref["shape_index"] < 0
    assert np.all(index[bg & ok] == -1) and np.all(normal[interior(np.where(bg, 0, -1)) & bg] == 0), seed
    # and the later frame differs where the ball moved
    assert not np.array_equal(np.asarray(g.shape_index), index), seed
