"""A glass ball in front of a smooth procedural environment: the scene of the
index-of-refraction fit (``relief fit ior glass ...``, ``inverse.fit_ior``).

The environment is smooth and covers every direction, so what is seen through
the ball moves continuously with eta (no edges that would need boundary
terms in the derivative). ``builtin=True`` puts Mitsuba's own ``dielectric``
on the ball and renders with ``path``: the "other renderer" of a target
image. The eta to fit is ``mi.traverse`` key ``glass.bsdf.eta``; with
``slab=True`` the ball is seen through a pane of water (secondary refraction).
"""
from __future__ import annotations

import mitsuba as mi
import numpy as np

from .common import camera

ETA_KEY = "glass.bsdf.eta"


def environment_pixels(h=32, w=64) -> np.ndarray:
    v, u = np.meshgrid(np.linspace(0, 1, h), np.linspace(0, 1, w), indexing="ij")
    return np.stack([0.6 + 0.4 * np.sin(2 * np.pi * 3 * u + 2 * v),
                     0.6 + 0.4 * np.cos(5 * v - 2 * np.pi * 2 * u),
                     0.5 + 0.3 * np.sin(2 * np.pi * u) * np.sin(3 * np.pi * v)], -1).astype(np.float32)


def scene(res=32, spp=16, eta=1.5, builtin=False, integrator=None, max_depth=6, slab=False):
    import inverse
    inverse.register()          # relief_specular lives in inverse (mitsuba_plugins must not import it)
    T = mi.ScalarTransform4f
    res = (res, res) if isinstance(res, int) else tuple(res)
    bsdf = {"type": "dielectric" if builtin else "relief_dielectric", "int_ior": float(eta), "ext_ior": 1.0}
    integrator = integrator or ("path" if builtin else "relief_specular")
    d = {
        "type": "scene",
        "integrator": {"type": integrator, "max_depth": int(max_depth)},
        "sensor": camera(origin=(0, 0, 4), target=(0, 0, 0), fov=35, res=res, spp=int(spp)),
        "glass": {"type": "sphere", "radius": 0.8, "bsdf": bsdf},
        "env": {"type": "envmap", "bitmap": mi.Bitmap(environment_pixels())},
    }
    if slab:
        d["pane"] = {"type": "cube", "to_world": T().translate([0, 0, 1.6]).scale([5, 5, 0.1]),
                     "bsdf": {"type": "dielectric", "int_ior": 1.33, "ext_ior": 1.0}}
    return d
