"""The default scene shows every relief plugin and renders cleanly."""
import mitsuba as mi
import numpy as np

import mitsuba_plugins
import scenes


def _types(node, out):
    if isinstance(node, dict):
        if "type" in node:
            out.add(node["type"])
        for v in node.values():
            _types(v, out)
    return out


def test_default_scene_uses_every_relief_bsdf_and_emitter():
    used = _types(scenes.build("default"), set()) | _types(scenes.build("default", env="cube"), set())
    from mitsuba_plugins import _registry
    wanted = {n for n, (kind, _) in _registry._BUILDERS.items() if kind in ("bsdf", "emitter")}
    assert wanted and wanted <= used, wanted - used


def test_default_scene_renders_finite_both_environments():
    for env in ("latlong", "cube"):
        img = np.array(mi.render(mi.load_dict(scenes.build("default", res=(40, 25), spp=4, env=env))))
        assert np.isfinite(img).all() and img.mean() > 0.05
