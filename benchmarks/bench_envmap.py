"""relief_envmap / envmap and relief_cubemap / envmap: path-traced render time, same scene, interleaved."""
from __future__ import annotations

import mitsuba as mi
import numpy as np

from benchmarks.timing import interleaved, render_timer

RES, SPP = 128, 16
MAP_W, MAP_H = 256, 129          # lat-long map; the cube has MAP_W / 4 texels per face side


def _sky():
    from mitsuba_plugins import envmap_convert as ec
    d = ec.latlong_directions(MAP_W, MAP_H)
    sun = np.array([0.4, 0.7, -0.6]) / np.linalg.norm([0.4, 0.7, -0.6])
    blob = np.exp(-np.sum((d - sun) ** 2, -1) * 40)
    lat = np.stack([0.5 + 0.3 * d[..., 1] + 20 * blob, 0.6 + 0.3 * d[..., 1] + 18 * blob,
                    0.8 + 0.2 * d[..., 1] + 15 * blob], -1).astype(np.float32)
    return lat, ec.faces_to_cross(ec.latlong_to_cube(lat, MAP_W // 4))


def _scene(emitter, bsdf):
    T = mi.ScalarTransform4f
    return mi.load_dict({
        "type": "scene",
        "integrator": {"type": "path", "max_depth": 6},
        "sensor": {"type": "perspective", "fov": 40,
                   "to_world": T().look_at(origin=[0, 0.8, 4], target=[0, 0, 0], up=[0, 1, 0]),
                   "film": {"type": "hdrfilm", "width": RES, "height": RES, "rfilter": {"type": "box"}},
                   "sampler": {"type": "independent", "sample_count": SPP}},
        "ball": {"type": "sphere", "bsdf": bsdf},
        "floor": {"type": "rectangle", "bsdf": {"type": "diffuse"},
                  "to_world": T().translate([0, -1, 0]).rotate([1, 0, 0], -90).scale(4)},
        "env": emitter,
    }, optimize=False)



def run():
    lat, cross = _sky()
    rot = mi.ScalarTransform4f().rotate([0, 1, 0], 30)
    bsdfs = {"diffuse": {"type": "diffuse"}, "roughconductor": {"type": "roughconductor", "alpha": 0.1}}
    rows = []
    for name, bsdf in bsdfs.items():
        ref = render_timer(_scene({"type": "envmap", "bitmap": mi.Bitmap(lat), "to_world": rot}, bsdf))
        ours = render_timer(_scene({"type": "relief_envmap", "bitmap": mi.Bitmap(lat), "to_world": rot}, bsdf))
        cube = render_timer(_scene({"type": "relief_cubemap", "bitmap": mi.Bitmap(cross), "to_world": rot}, bsdf))
        t_ours, t_ref = interleaved(ours, ref)
        rows.append((f"relief_envmap / envmap, {name}", t_ours, t_ref))
        t_cube, t_ref = interleaved(cube, ref)
        rows.append((f"relief_cubemap / envmap, {name}", t_cube, t_ref))
    return rows
