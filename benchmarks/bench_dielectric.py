"""relief_dielectric / dielectric and relief_filter / mask: path-traced render time, same scene, interleaved."""
from __future__ import annotations

import mitsuba as mi

from benchmarks.timing import interleaved, render_timer

RES, SPP = 128, 16


def _scene(obj_bsdf, shape="sphere", light="area"):
    T = mi.ScalarTransform4f
    obj = {"type": shape, "bsdf": obj_bsdf}
    if shape != "sphere":
        obj["to_world"] = T().rotate([1, 0, 0], 20).scale(1.2)
    d = {
        "type": "scene",
        "integrator": {"type": "path", "max_depth": 8},
        "sensor": {"type": "perspective", "fov": 40,
                   "to_world": T().look_at(origin=[0, 0, 4], target=[0, 0, -1], up=[0, 1, 0]),
                   "film": {"type": "hdrfilm", "width": RES, "height": RES, "rfilter": {"type": "box"}},
                   "sampler": {"type": "independent", "sample_count": SPP}},
        "bg": {"type": "rectangle", "to_world": T().translate([0, 0, -2]).scale(3),
               "bsdf": {"type": "diffuse", "reflectance": {"type": "checkerboard", "to_uv": T().scale(6)}}},
        "obj": obj,
    }
    if light == "area":
        d["light"] = {"type": "rectangle", "to_world": T().look_at(origin=[0, 3, 3], target=[0, 0, 0], up=[0, 0, 1]),
                      "emitter": {"type": "area", "radiance": {"type": "rgb", "value": [5, 5, 5]}}}
    else:
        d["light"] = {"type": "constant", "radiance": {"type": "rgb", "value": [0.8, 0.9, 1.0]}}
    return mi.load_dict(d, optimize=False)



def run():
    rows = []
    for light in ("area", "env"):
        ours = _scene({"type": "relief_dielectric", "int_ior": 1.5}, light=light)
        ref = _scene({"type": "dielectric", "int_ior": 1.5}, light=light)
        rows.append((f"relief_dielectric / dielectric (sphere, {light})", *interleaved(render_timer(ours), render_timer(ref))))
    nested = {"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.8, 0.4, 0.2]}}
    for light in ("area", "env"):
        ours = _scene({"type": "relief_filter", "transmission": 0.75, "bsdf": nested}, shape="rectangle", light=light)
        ref = _scene({"type": "mask", "opacity": 0.25, "bsdf": nested}, shape="rectangle", light=light)
        rows.append((f"relief_filter / mask (quad, {light})", *interleaved(render_timer(ours), render_timer(ref))))
    return rows
