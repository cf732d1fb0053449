"""Run in a fresh process (argv[1]: the variant): raster.render of
bitmap-textured scenes against a noise-free Mitsuba reference of the same
pixels. At each pixel centre's ray-cast hit: the point and spot lights'
direct light, ``bsdf.eval`` x ``emitter.sample_direction``'s weight (no
visibility test: the raster draws no shadows by default, and the scenes have
none to see), plus the surface's own emission ``emitter.eval``; on a miss,
the environment's ``eval``. Prints one JSON line
{case: [max |raster - reference| over interior pixels, reference peak]}."""
import json
import os
import sys

import drjit as dr
import mitsuba as mi

mi.set_variant(sys.argv[1])

import numpy as np  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import mitsuba_plugins  # noqa: E402

mitsuba_plugins.register()
import raster  # noqa: E402
from _rayref import T, interior, magnified, primary_rays, scene, sensor  # noqa: E402

rng = np.random.default_rng(7)


def bitmap(h, w, c, lo=0.2, hi=0.9, **kw):
    arr = (lo + (hi - lo) * rng.random((h, w, c))).astype(np.float32)
    return {"type": "bitmap", "bitmap": mi.Bitmap(arr), "raw": True, **kw}


def normal_map(res=6):
    n = rng.normal(size=(res, res, 3)) * [0.35, 0.35, 0] + [0, 0, 1]
    n /= np.linalg.norm(n, axis=2, keepdims=True)
    return {"type": "bitmap", "bitmap": mi.Bitmap(((n + 1) / 2).astype(np.float32)), "raw": True}


def reference(sc):
    """(H, W) colour (the variant's first channel) and the (H, W) shape index."""
    _, ray, si, H, W = primary_rays(sc)
    valid = si.is_valid()
    ctx = mi.BSDFContext()
    color = dr.zeros(mi.Spectrum, dr.width(valid))
    for emitter in sc.emitters():
        if emitter.is_environment():
            continue
        ds, spec = emitter.sample_direction(si, mi.Point2f(0.5, 0.5), valid)
        f = si.bsdf().eval(ctx, si, si.to_local(ds.d), valid)
        color += dr.select(valid & (ds.pdf > 0), f * spec, 0.0)
    color += dr.select(valid, si.emitter(sc).eval(si, valid), 0.0)
    if sc.environment() is not None:
        color += dr.select(~valid, sc.environment().eval(si, ~valid), 0.0)
    index = np.full(H * W, -1)
    for k, shape in enumerate(sc.shapes()):
        index[np.array(valid & (si.shape == mi.ShapePtr(shape)))] = k
    return np.array(color)[0].reshape(H, W), index.reshape(H, W)


def compare(sc, mask=None, **options):
    ref, index = reference(sc)
    ours = np.asarray(raster.render(sc, **options).color)
    assert ours.shape[-1] == 3
    if not mi.is_rgb:        # mono: the frame repeats its one channel
        assert np.array_equal(ours[..., 0], ours[..., 1]) and np.array_equal(ours[..., 0], ours[..., 2])
    m = interior(index) if mask is None else mask
    assert m.sum() > 100, m.sum()
    return [float(np.abs(ours[..., 0] - ref)[m].max()), float(np.abs(ref[m]).max())]


cam = sensor(origin=(0.2, -0.3, 3.5), target=(0, 0, 0), res=(40, 40), fov=45, spp=1)
bulb = {"bulb": {"type": "point", "position": [0.3, 0.4, 2.5], "intensity": 5.0}}
mapped = {"flip_invalid_normals": False, "use_shadowing_function": False}
out = {}

# diffuse reflectance: an RGB bitmap (mono: its luminance) and a 1-channel one
for name, tex in (("rgb bitmap", bitmap(8, 8, 3)), ("1-channel bitmap", bitmap(8, 8, 1))):
    sc = scene({"obj": {"type": "sphere", "to_world": T().rotate([1, 0, 0], -60),
                        "bsdf": {"type": "diffuse", "reflectance": tex}}} | bulb, cam)
    for mode in ("lambert", "bsdf"):
        out[f"{name}, {mode}"] = compare(sc, shading=mode)

# normal maps over a bitmap-textured diffuse BSDF: the raster's own mapping
# (lambert) and Mitsuba's wrapper (bsdf)
for plugin in ("normalmap", "relief_normalmap"):
    bsdf = {"type": plugin, "normalmap": normal_map(),
            "bsdf": {"type": "diffuse", "reflectance": bitmap(8, 8, 3)}, **mapped}
    sc = scene({"obj": {"type": "rectangle", "to_world": T().rotate([0, 0, 1], 20), "bsdf": bsdf}} | bulb, cam)
    for mode in ("lambert", "bsdf"):
        out[f"{plugin}, {mode}"] = compare(sc, shading=mode)

# a normal map over a rough conductor, shading='bsdf' with the default normal
# filter (its widened conductor lobe is RGB only: in mono the wrapper's own value)
bsdf = {"type": "normalmap", "normalmap": normal_map(), "bsdf": {"type": "roughconductor", "alpha": 0.3}}
sc = scene({"obj": {"type": "rectangle", "to_world": T().rotate([0, 0, 1], 20), "bsdf": bsdf}} | bulb, cam)
out["normalmap over roughconductor, bsdf"] = compare(sc, mask=magnified(sc, 6), shading="bsdf")

# trilinear mipmapping where the map is magnified (level 0: Mitsuba's bilinear lookup)
tex = bitmap(6, 6, 3)
sc = scene({"obj": {"type": "rectangle", "to_world": T().rotate([1, 0, 0], -30),
                    "bsdf": {"type": "diffuse", "reflectance": tex}}} | bulb, cam)
out["trilinear, magnified"] = compare(sc, mask=magnified(sc, 6), texture_filter="trilinear")

# textured lights: a bitmap spot light on a textured surface, a bitmap area
# emitter seen directly, a bitmap environment map as the background
spot = {"spot": {"type": "spot", "to_world": T().look_at(origin=[0.2, 0.5, 2.5], target=[0, 0, 0], up=[0, 1, 0]),
                 "cutoff_angle": 40.0, "beam_width": 30.0, "intensity": 8.0, "texture": bitmap(8, 8, 3)}}
sc = scene({"obj": {"type": "rectangle", "to_world": T().scale(1.3),
                    "bsdf": {"type": "diffuse", "reflectance": bitmap(8, 8, 3)}}} | spot, cam)
out["textured spot light"] = compare(sc)
sc = scene({"panel": {"type": "rectangle", "to_world": T().rotate([0, 0, 1], 15),
                      "emitter": {"type": "area", "radiance": bitmap(8, 8, 3, 1.0, 4.0)},
                      "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.0, 0.0, 0.0]}}},
            "sky": {"type": "envmap", "bitmap": mi.Bitmap(rng.random((16, 32, 3)).astype(np.float32))}}, cam)
out["textured area emitter"] = compare(sc)
out["bitmap environment"] = compare(sc, mask=interior(np.where(reference(sc)[1] < 0, 7, -1)))
print(json.dumps(out))
