"""scenes.shadows: the shadow demo scene loads, and its rasterized hard shadows
agree with Mitsuba ray tests (point + sun + spot, depth fail)."""
import sys
from pathlib import Path

import mitsuba as mi
import numpy as np
import pytest

import raster
import scenes

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "raster"))
from _shadowref import disagreement  # noqa: E402


def test_shadow_scene_hard_shadows_match_ray_tests():
    sc = mi.load_dict(scenes.build("shadows", res=(160, 120), light="all"))
    f = raster.render(sc, shadows="volume-zfail")
    sun = -np.array([-0.3, -1.0, -0.5])
    assert [e.id() for e in sc.emitters()] == ["bulb", "spot", "sun"]       # Frame.lit's order
    res = disagreement(f, sc, [("point", (1.5, 3.0, 2.0)), ("point", (-2.5, 3.0, 1.5)),
                               ("directional", tuple(sun / np.linalg.norm(sun)))])
    for frac, facing, shadowed in res:
        assert shadowed > 50 and frac <= 1e-4


def test_shadow_scene_area_light_and_mirror_render():
    from raster import mirror
    sc = mi.load_dict(scenes.build("shadows", res=(48, 36), light="area"))
    f = raster.render(sc, shadows="map", light_samples=4)
    lit = np.asarray(f.lit)
    assert np.isfinite(np.asarray(f.color)).all() and (lit > 0.1).any() and (lit < 0.9).any()
    m = mirror.render(sc, "mirror", shadows="map", light_samples=4)
    assert np.isfinite(np.asarray(m.color)).all()
    with pytest.raises(Exception, match="light"):
        scenes.build("shadows", light="torch")
