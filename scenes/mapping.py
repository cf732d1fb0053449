"""The lecture's "mapping applications" table, with Mitsuba built-ins:
diffuse detail (kd from a UV map), glossy detail (ks from a UV map) and light
mapping (emitted radiance from a UV map). Environment, bump and shadow mapping
and X-Toon have their own plugins/renderers and scenes."""
from __future__ import annotations

import mitsuba as mi
import numpy as np

from . import textures
from .common import camera, ground


def _bitmap(arr, raw=True, filter_type="bilinear", wrap_mode="repeat"):
    # Mitsuba's bitmap lookup puts v = 0 at row 0; the builders hand images
    # over with row 0 at the top, and rectangles have v = 0 at the bottom.
    return {"type": "bitmap", "bitmap": mi.Bitmap(np.ascontiguousarray(np.flipud(arr))),
            "raw": raw, "filter_type": filter_type, "wrap_mode": wrap_mode}


def diffuse_detail(res=(256, 192), spp=16, texture=None, filter_type="bilinear"):
    """kd, diffuse reflectivity, UV map: a woven upholstery pattern on a cushion-like slab."""
    tex = textures.weave() if texture is None else texture
    return {
        "type": "scene",
        "integrator": {"type": "path", "max_depth": 4},
        "sensor": camera(origin=(0, 2.5, 3.5), target=(0, 0, 0), res=res, spp=spp),
        "light": {"type": "directional", "direction": [-0.3, -1.0, -0.4], "irradiance": {"type": "rgb", "value": 3.0}},
        "cushion": {"type": "rectangle", "to_world": mi.ScalarTransform4f().rotate([1, 0, 0], -90).scale([1.5, 1.5, 1]),
                    "bsdf": {"type": "diffuse", "reflectance": _bitmap(tex, filter_type=filter_type)}},
    }


def glossy_detail(res=(256, 192), spp=32):
    """ks, glossy reflectivity, UV map: a tarnished doorknob, polished where it is held."""
    # a polished band around the knob's equator (where a hand holds it)
    mask = textures.polish_band()
    return {
        "type": "scene",
        "integrator": {"type": "path", "max_depth": 4},
        "sensor": camera(origin=(0, 0.4, 3.0), target=(0, 0.3, 0), res=res, spp=spp),
        "light": {"type": "point", "position": [2.0, 3.0, 3.0], "intensity": {"type": "rgb", "value": 30.0}},
        "env": {"type": "envmap", "bitmap": mi.Bitmap(textures.sky()), "scale": 0.6},
        "floor": ground(albedo=0.3),
        # pole along +Y, so the band of v = 0.5 runs around the equator
        "knob": {"type": "sphere",
                 "to_world": mi.ScalarTransform4f().translate([0, 0.5, 0]).rotate([1, 0, 0], -90).scale(0.5),
                 "bsdf": {"type": "roughplastic", "alpha": 0.05,
                          "diffuse_reflectance": {"type": "rgb", "value": [0.12, 0.09, 0.05]},
                          "specular_reflectance": _bitmap(np.repeat(0.05 + 0.95 * mask[..., None], 3, -1))}},
    }


def light_map(res=(256, 128), spp=16, emission=None):
    """Lout, UV map: a neon sign as an area emitter with textured radiance, lighting the floor."""
    em = textures.neon_sign() if emission is None else emission
    return {
        "type": "scene",
        "integrator": {"type": "path", "max_depth": 3},
        "sensor": camera(origin=(0, 1.2, 3.0), target=(0, 0.25, 0), res=res, spp=spp),
        "floor": ground(albedo=0.6),
        # tilted forward so that it lights the floor in front of it
        "sign": {"type": "rectangle",
                 "to_world": mi.ScalarTransform4f().translate([0, 0.45, 0]).rotate([1, 0, 0], 35).scale([1.2, 0.3, 1]),
                 "emitter": {"type": "area", "radiance": _bitmap(em)},
                 "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": 0.0}}},
    }
