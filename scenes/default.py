"""The default scene of ``make demo``."""
from __future__ import annotations

import mitsuba as mi

from .common import camera, ground


def scene(res=(256, 192), spp=16, integrator="path", max_depth=6):
    return {
        "type": "scene",
        "integrator": {"type": integrator, "max_depth": max_depth},
        "sensor": camera(res=res, spp=spp),
        "light": {"type": "point", "position": [2.0, 4.0, 3.0], "intensity": {"type": "rgb", "value": 40.0}},
        "floor": ground(),
        "ball": {"type": "sphere", "center": [0, 0.6, 0], "radius": 0.6,
                 "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.7, 0.3, 0.2]}}},
    }
