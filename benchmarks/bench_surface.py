"""relief_normalmap / normalmap and relief_bumpmap / bumpmap: path-traced render time, same scene, interleaved."""
from __future__ import annotations

import mitsuba as mi
import numpy as np

from benchmarks.timing import interleaved, render_timer

RES, SPP, TEX = 128, 16, 256


def _bitmap(arr):
    return {"type": "bitmap", "bitmap": mi.Bitmap(np.asarray(arr, np.float32)), "raw": True}


def _maps():
    from mitsuba_plugins import maps
    v, u = (np.mgrid[0:TEX, 0:TEX] + 0.5) / TEX
    d = 0.5 + 0.25 * np.sin(16 * np.pi * u) * np.cos(12 * np.pi * v)
    tilt, tilt_scale = maps.displacement_to_tilt(d, scale=0.02, uv_size=(2 * np.pi, np.pi))
    nmap = maps.displacement_to_normalmap(d, scale=0.02, uv_size=(2 * np.pi, np.pi), flip_green=True)
    return d[..., None], tilt, tilt_scale, nmap


def _scene(bsdf, shape):
    T = mi.ScalarTransform4f
    obj = {"type": shape, "bsdf": bsdf}
    if shape == "rectangle":
        obj["to_world"] = T().rotate([1, 0, 0], -30)
        bsdf = {"type": "twosided", "bsdf": bsdf}
        obj["bsdf"] = bsdf
    return mi.load_dict({
        "type": "scene",
        "integrator": {"type": "path", "max_depth": 6},
        "sensor": {"type": "perspective", "fov": 40,
                   "to_world": T().look_at(origin=[0, 0.5, 4], target=[0, 0, 0], up=[0, 1, 0]),
                   "film": {"type": "hdrfilm", "width": RES, "height": RES, "rfilter": {"type": "box"}},
                   "sampler": {"type": "independent", "sample_count": SPP}},
        "obj": obj,
        "light": {"type": "rectangle", "to_world": T().look_at(origin=[0, 3, 3], target=[0, 0, 0], up=[0, 0, 1]),
                  "emitter": {"type": "area", "radiance": {"type": "rgb", "value": [5, 5, 5]}}},
        "env": {"type": "constant", "radiance": {"type": "rgb", "value": [0.3, 0.35, 0.4]}},
    }, optimize=False)



def run():
    height, tilt, tilt_scale, nmap = _maps()
    cases = [("sphere", "roughplastic", {"type": "roughplastic", "alpha": 0.2}),
             ("rectangle", "aniso roughconductor",
              {"type": "roughconductor", "alpha_u": 0.05, "alpha_v": 0.3})]
    rows = []
    for shape, name, nb in cases:
        where = f"{shape}, {name}"
        pairs = [
            ("relief_normalmap / normalmap",
             {"type": "relief_normalmap", "normalmap": _bitmap(nmap), "bsdf": nb},
             {"type": "normalmap", "normalmap": _bitmap(nmap), "bsdf": nb}),
            ("relief_bumpmap height / bumpmap",
             {"type": "relief_bumpmap", "height": _bitmap(height), "scale": 0.02, "bsdf": nb},
             {"type": "bumpmap", "height": _bitmap(height), "scale": 0.02, "bsdf": nb}),
            # no built-in tilt map: the nearest built-in is normalmap on the equivalent map
            ("relief_bumpmap tilt / normalmap",
             {"type": "relief_bumpmap", "mode": "tilt", "tilt": _bitmap(tilt), "scale": tilt_scale, "bsdf": nb},
             {"type": "normalmap", "normalmap": _bitmap(nmap), "bsdf": nb}),
        ]
        for label, ours, ref in pairs:
            rows.append((f"{label} ({where})",
                         *interleaved(render_timer(_scene(ours, shape)), render_timer(_scene(ref, shape)),
                                     repeat=11, warmup=2)))
    return rows
