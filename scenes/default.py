"""The default scene of ``make demo``: every relief plugin in one picture.

- floor: ``relief_bumpmap`` (height mode) over a diffuse checkerboard;
- left ball: ``relief_normalmap`` over a rough conductor, normal map made by
  :func:`mitsuba_plugins.maps.displacement_to_normalmap`;
- middle ball: ``relief_dielectric`` glass (refraction, Fresnel, TIR);
- right pane: ``relief_filter`` (filtered transparency, a coloured filter);
- lighting: ``relief_envmap`` (a procedural sky, lat-long) or, with
  ``env="cube"``, the same sky as a ``relief_cubemap``; plus a point light
  (the rasterizer's light).
"""
from __future__ import annotations

import mitsuba as mi
import numpy as np

from mitsuba_plugins import maps
from mitsuba_plugins.envmap_convert import faces_to_cross, latlong_to_cube

from . import textures
from .common import T, camera


def _bitmap(arr, **kw):
    return {"type": "bitmap", "bitmap": mi.Bitmap(np.ascontiguousarray(arr, dtype=np.float32)), "raw": True, **kw}


def environment(kind="latlong", scale=0.8):
    sky = textures.sky()
    if kind == "latlong":
        return {"type": "relief_envmap", "bitmap": mi.Bitmap(sky), "scale": scale}
    if kind == "cube":
        return {"type": "relief_cubemap", "bitmap": mi.Bitmap(faces_to_cross(latlong_to_cube(sky, 32, supersample=2))),
                "scale": scale}
    raise ValueError(f"environment kind: expected 'latlong' or 'cube', got {kind!r}")


def scene(res=(320, 200), spp=32, integrator="path", max_depth=8, env="latlong"):
    heights = textures.bumps(res=64, count=7)
    return {
        "type": "scene",
        "integrator": {"type": integrator, "max_depth": max_depth},
        "sensor": camera(origin=(0, 2.0, 6.2), target=(0, 0.5, 0), fov=36, res=res, spp=spp),
        "env": environment(env),
        "sun": {"type": "point", "position": [2.5, 4.0, 3.0], "intensity": {"type": "rgb", "value": 25.0}},
        "floor": {
            "type": "rectangle", "to_world": T().rotate([1, 0, 0], -90).scale([4, 4, 1]),
            "bsdf": {"type": "relief_bumpmap", "scale": 0.3,
                     "height": _bitmap(heights, to_uv=T().scale([6, 6, 1])),
                     "bsdf": {"type": "diffuse",
                              "reflectance": {"type": "checkerboard", "color0": {"type": "rgb", "value": [0.75, 0.72, 0.65]},
                                              "color1": {"type": "rgb", "value": [0.35, 0.3, 0.28]},
                                              "to_uv": T().scale([8, 8, 1])}}},
        },
        "bumpy_ball": {
            "type": "sphere", "center": [-1.25, 0.5, 0], "radius": 0.5,
            "bsdf": {"type": "relief_normalmap",
                     "normalmap": _bitmap(maps.displacement_to_normalmap(heights, scale=0.15, flip_green=True),
                                          to_uv=T().scale([6, 3, 1])),
                     "bsdf": {"type": "roughconductor", "material": "Cu", "alpha": 0.2}},
        },
        "glass_ball": {
            "type": "sphere", "center": [0, 0.55, 0.2], "radius": 0.55,
            "bsdf": {"type": "relief_dielectric", "int_ior": "bk7", "ext_ior": "air"},
        },
        "filter_pane": {
            "type": "rectangle",
            "to_world": T().translate([1.3, 0.55, -0.1]).rotate([0, 1, 0], -25).scale([0.45, 0.55, 1]),
            "bsdf": {"type": "relief_filter", "mode": "filtered", "transmission": 0.8,
                     "filter": {"type": "rgb", "value": [0.2, 0.85, 0.3]},
                     "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": 0.1}}},
        },
        "back_wall": {
            "type": "rectangle", "to_world": T().translate([0, 1.0, -1.5]).scale([4, 1.2, 1]),
            "bsdf": {"type": "diffuse", "reflectance": {"type": "checkerboard", "color0": {"type": "rgb", "value": [0.8, 0.3, 0.2]},
                                                        "color1": {"type": "rgb", "value": [0.9, 0.85, 0.8]},
                                                        "to_uv": T().scale([10, 3, 1])}},
        },
    }
