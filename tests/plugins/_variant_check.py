"""Run by test_variants.py in a fresh process per variant (plugin classes are
bound to the variant): each relief plugin against its built-in counterpart in
the variant named by argv[1]; prints {plugin: [max |diff|, peak of reference]}
as JSON."""
import json
import sys

import drjit as dr
import mitsuba as mi
import numpy as np

import mitsuba_plugins

mitsuba_plugins.register(sys.argv[1])
T = mi.ScalarTransform4f
RNG = np.random.default_rng(0)
ENV = (0.2 + RNG.random((8, 16, 3))).astype(np.float32)
TILTED = np.tile(np.float32([0.8, 0.5, 0.75]), (2, 2, 1))      # a normal 37 degrees off


def bitmap(a):
    return {"type": "bitmap", "bitmap": mi.Bitmap(np.asarray(a, np.float32)), "raw": True}


def bsdfs(nm, hm):
    """(relief plugin, its built-in counterpart) per sphere of the row."""
    textured = {"specular_reflectance": {"type": "checkerboard"}, "specular_transmittance": 0.7}
    ours = [{"type": "relief_dielectric", "int_ior": 1.4, **textured},
            {"type": "relief_normalmap", "normalmap": bitmap(nm), "bsdf": {"type": "roughplastic"}},
            {"type": "relief_bumpmap", "height": bitmap(hm), "scale": 0.3, "bsdf": {"type": "roughplastic"}},
            {"type": "relief_filter", "transmission": 0.3, "bsdf": {"type": "diffuse"}},
            # smooth nested BSDFs
            {"type": "relief_normalmap", "normalmap": bitmap(TILTED), "bsdf": {"type": "conductor"}},
            {"type": "relief_bumpmap", "height": bitmap(hm), "scale": 2.0, "bsdf": {"type": "dielectric"}}]
    ref = [{"type": "dielectric", "int_ior": 1.4, **textured},
           {"type": "normalmap", "normalmap": bitmap(nm), "bsdf": {"type": "roughplastic"}},
           {"type": "bumpmap", "height": bitmap(hm), "scale": 0.3, "bsdf": {"type": "roughplastic"}},
           {"type": "mask", "opacity": 0.7, "bsdf": {"type": "diffuse"}},
           {"type": "normalmap", "normalmap": bitmap(TILTED), "bsdf": {"type": "conductor"}},
           {"type": "bumpmap", "height": bitmap(hm), "scale": 2.0, "bsdf": {"type": "dielectric"}}]
    return ours, ref


def render(materials, env):
    """A row of spheres, one per material, each in its own block of 6 columns
    (one render per variant keeps the kernel compilations few)."""
    d = {"type": "scene", "integrator": {"type": "volpath", "max_depth": 4},
         "sensor": {"type": "orthographic",
                    "to_world": T().look_at(origin=[0, 0, 5], target=[0, 0, 0], up=[0, 1, 0]).scale([len(materials), 1, 1]),
                    "film": {"type": "hdrfilm", "width": 6 * len(materials), "height": 6, "rfilter": {"type": "box"}},
                    "sampler": {"type": "independent", "sample_count": 2}},
         "light": {"type": "point", "position": [2.0, 2.0, 3.0], "intensity": 10.0},
         "env": env}
    for i, m in enumerate(materials):
        d[f"ball{i}"] = {"type": "sphere", "radius": 0.9, "bsdf": m,
                         "to_world": T().translate([2.0 * i - (len(materials) - 1), 0, 0])}
    scene = mi.load_dict(d, optimize=False)
    mitsuba_plugins.attach_scene(scene)
    return np.array(mi.render(scene, seed=1))


nm = (RNG.random((8, 8, 3)) * 0.3 + [0.35, 0.35, 0.7]).astype(np.float32)
hm = RNG.random((8, 8, 1)).astype(np.float32)
ours, ref = bsdfs(nm, hm)
a = render(ours, {"type": "relief_envmap", "bitmap": mi.Bitmap(ENV)})
b = render(ref, {"type": "envmap", "bitmap": mi.Bitmap(ENV)})
out = {"relief_envmap": [float(np.abs(a - b).max()), float(np.abs(b).max())]}
for i, m in enumerate(ours):
    block = np.s_[:, 6 * i:6 * (i + 1)]
    name = m["type"] if m["type"] not in out else f'{m["type"]} over {m["bsdf"]["type"]}'
    out[name] = [float(np.abs(a[block] - b[block]).max()), float(np.abs(b[block]).max())]

# relief_cubemap with one colour per face against the built-in constant
# emitter of that colour, along directions through each face's interior.
colours = (0.2 + RNG.random((6, 3))).astype(np.float32)
faces = np.ascontiguousarray(np.repeat(np.repeat(colours[:, None, None, :], 4, 1), 4, 2))
cube = mi.load_dict({"type": "relief_cubemap", **{k: mi.Bitmap(faces[i]) for i, k in enumerate(["px", "nx", "py", "ny", "pz", "nz"])}})
axes = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
worst, peak = 0.0, 0.0
for i, axis in enumerate(axes):
    const = mi.load_dict({"type": "constant", "radiance": {"type": "rgb", "value": colours[i].tolist()}})
    for j in range(4):
        d = axis + 0.3 * RNG.uniform(-1, 1, 3) * (axis == 0)
        si = dr.zeros(mi.SurfaceInteraction3f)
        si.wi = mi.Vector3f(*(-d / np.linalg.norm(d)).tolist())
        if mi.is_spectral:
            si.wavelengths = type(si.wavelengths)(*np.linspace(420, 680, dr.size_v(si.wavelengths)).tolist())
        a, b = np.array(cube.eval(si)).ravel(), np.array(const.eval(si)).ravel()
        worst, peak = max(worst, float(np.abs(a - b).max())), max(peak, float(np.abs(b).max()))
out["relief_cubemap"] = [worst, peak]
print(json.dumps(out))
