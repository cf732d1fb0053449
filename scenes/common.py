"""Pieces shared by the scene builders."""
from __future__ import annotations

import mitsuba as mi


def T() -> "mi.ScalarTransform4f":
    """An identity transform of the active variant (looked up at call time, so
    the builders import before a variant is set)."""
    return mi.ScalarTransform4f()


def camera(origin=(0, 1.5, 4.5), target=(0, 0.4, 0), up=(0, 1, 0), fov=40.0, res=(256, 192), spp=16):
    return {
        "type": "perspective", "fov": fov,
        "to_world": mi.ScalarTransform4f().look_at(origin=list(origin), target=list(target), up=list(up)),
        "film": {"type": "hdrfilm", "width": res[0], "height": res[1], "rfilter": {"type": "box"}},
        "sampler": {"type": "independent", "sample_count": spp},
    }


def ground(size=6.0, albedo=0.5, bsdf=None):
    return {"type": "rectangle",
            "to_world": mi.ScalarTransform4f().rotate([1, 0, 0], -90).scale([size, size, 1]),
            "bsdf": bsdf or {"type": "diffuse", "reflectance": {"type": "rgb", "value": albedo}}}
