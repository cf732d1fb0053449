"""The bump-map fit's scene: a diffuse plane with a procedural height map,
seen by a few cameras and lit by point lights, plus a camera held out of the
fit (the last sensor).

Choices that make the fit well posed and the measurement honest:

* the height map tiles the plane (``wrap_mode`` repeat, ``tiles`` periods
  across it) and every camera sees more than one period, so every texel is
  observed by every view and nothing the held-out view sees is unobserved;
  the plane fills every image (no background pixels that would flatter the
  PSNR);
* ``direct`` integration with a ``multijitter`` sampler whose sample count is
  a multiple of the number of lights: each pixel gives every light the same
  number of samples, so the only noise left is the pixel footprint's;
* ``lights="white"``: two white point lights (one brightness equation per
  pixel, the harder shape-from-shading case); ``"rgb"``: three coloured
  ones (colour photometric stereo, three equations per pixel).
"""
from __future__ import annotations

import math

import mitsuba as mi
import numpy as np

from mitsuba_plugins import ReliefError

from . import textures
from .common import T


PARAM = "plane.bsdf.nested_texture.data"   # mi.traverse key of the height map
LIGHT_SETS = ("white", "rgb")
HEIGHT_MODES = ("true", "smooth", "flat", "noise")


def true_heights(height_res=64, seed=3) -> np.ndarray:
    """The procedural height map the targets are rendered with, (R, R), in [0, 1]."""
    return textures.bumps(res=height_res, count=14, seed=seed)


def smooth_heights(height_res=16, waves=4, max_frequency=2, seed=5) -> np.ndarray:
    """A smooth periodic height map, (R, R) in [0, 1]: a few plane waves of 1 to
    ``max_frequency`` periods per tile (features of several texels even on a
    small map, where :func:`true_heights`' bumps are a texel or two wide)."""
    rng = np.random.default_rng(seed)
    y, x = (np.mgrid[0:height_res, 0:height_res] + 0.5) / height_res
    h = np.zeros((height_res, height_res))
    for _ in range(waves):
        fx, fy = rng.integers(-max_frequency, max_frequency + 1, 2)
        if fx == 0 and fy == 0:
            fx = 1
        h += rng.uniform(0.5, 1.0) * np.cos(2 * np.pi * (fx * x + fy * y) + rng.uniform(0, 2 * np.pi))
    h = (h - h.min()) / (h.max() - h.min())
    return h.astype(np.float32)


def start_heights(height_res=64, amplitude=1e-3, seed=11) -> np.ndarray:
    """A tiny smooth non-constant map: where a fit with the built-in
    ``bumpmap`` has to start (a constant map renders NaN there)."""
    rng = np.random.default_rng(seed)
    coarse = rng.standard_normal((4, 4))
    x = (np.arange(height_res) + 0.5) / height_res * 4 - 0.5
    i0 = np.floor(x).astype(int)
    f = x - i0
    i0, i1 = i0 % 4, (i0 + 1) % 4
    rows = coarse[i0] * (1 - f)[:, None] + coarse[i1] * f[:, None]
    h = rows[:, i0] * (1 - f)[None, :] + rows[:, i1] * f[None, :]
    return (amplitude * h).astype(np.float32)


def _camera(azimuth, elevation, res, spp, index, distance=2.5, fov=30.0):
    a, e = np.radians(azimuth), np.radians(elevation)
    origin = [distance * np.cos(e) * np.sin(a), distance * np.sin(e), distance * np.cos(e) * np.cos(a)]
    return {"type": "perspective", "fov": fov,
            "to_world": T().look_at(origin=origin, target=[0, 0, 0], up=[0, 1, 0]),
            "film": {"type": "hdrfilm", "width": res, "height": res, "rfilter": {"type": "box"}},
            # a seed per camera keeps load_dict from merging the samplers into
            # one object: mi.render(spp=N) sets the sample count of the sensor's
            # sampler for good, and a shared one would change every camera's
            "sampler": {"type": "multijitter", "sample_count": spp, "seed": int(index)}}


def _point(azimuth, elevation, intensity, distance=4.0):
    a, e = np.radians(azimuth), np.radians(elevation)
    p = [distance * np.cos(e) * np.sin(a), distance * np.sin(e), distance * np.cos(e) * np.cos(a)]
    return {"type": "point", "position": p, "intensity": {"type": "rgb", "value": list(map(float, intensity))}}


def bump_fit(res=128, height_res=64, heights="true", views=3, held_out=True, lights="white",
             spp=12, bsdf="relief_bumpmap", scale=0.15, tiles=4, albedo=0.8):
    """Scene dict of the bump-map fit.

    ============== ============================================================================
    ``res``        image width and height of every camera (default 128)
    ``height_res`` resolution of the square height map (default 64)
    ``heights``    ``"true"`` (the map the targets come from: :func:`true_heights`),
                   ``"smooth"`` (:func:`smooth_heights`, for small maps), ``"flat"`` (zeros: a
                   starting point for ``relief_bumpmap``), ``"noise"`` (a tiny smooth map:
                   a starting point the built-in ``bumpmap`` can render) or an (R, R) array
    ``views``      cameras of the fit, evenly spread in azimuth at 60° elevation (default 3)
    ``held_out``   add one more camera, the last sensor, at 45° elevation between the
                   first two: the view to score the fit on (default True)
    ``lights``     ``"white"`` (two white point lights) or ``"rgb"`` (three coloured ones)
    ``spp``        samples per pixel (multijitter; a multiple of the light count keeps the
                   light choice noise-free; default 12)
    ``bsdf``       ``"relief_bumpmap"`` or Mitsuba's ``"bumpmap"``
    ``scale``      the bump map's height scale (default 0.15)
    ``tiles``      periods of the height map across the plane (default 4)
    ``albedo``     diffuse reflectance of the plane (default 0.8)
    ============== ============================================================================

    The height map's ``mi.traverse`` key is :data:`PARAM`.
    """
    if lights not in LIGHT_SETS:
        raise ReliefError(f"bump_fit: lights: expected one of {LIGHT_SETS}, got {lights!r}")
    if bsdf not in ("relief_bumpmap", "bumpmap"):
        raise ReliefError(f"bump_fit: bsdf: expected 'relief_bumpmap' or 'bumpmap', got {bsdf!r}")
    if isinstance(heights, str):
        if heights not in HEIGHT_MODES:
            raise ReliefError(f"bump_fit: heights: expected one of {HEIGHT_MODES} or an array, got {heights!r}")
        h = {"true": lambda: true_heights(height_res), "smooth": lambda: smooth_heights(height_res),
             "flat": lambda: np.zeros((height_res, height_res), np.float32),
             "noise": lambda: start_heights(height_res)}[heights]()
    else:
        h = np.asarray(heights, dtype=np.float32)
        if h.ndim != 2:
            raise ReliefError(f"bump_fit: heights: expected an (R, R) array, got shape {h.shape}")
    d = {
        "type": "scene",
        "integrator": {"type": "direct", "bsdf_samples": 0, "emitter_samples": 1},
        "plane": {
            "type": "rectangle", "to_world": T().rotate([1, 0, 0], -90).scale(2.0),
            "bsdf": {
                "type": bsdf, "scale": float(scale),
                "texture": {"type": "bitmap", "bitmap": mi.Bitmap(np.ascontiguousarray(h)), "raw": True,
                            "filter_type": "bilinear", "wrap_mode": "repeat",
                            "to_uv": T().scale([float(tiles), float(tiles), 1.0])},
                "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": float(albedo)}}}},
    }
    if lights == "white":
        for k, az in enumerate((30.0, 200.0)):
            d[f"light{k}"] = _point(az, 45.0, (15.0, 15.0, 15.0))
    else:
        for k, (az, c) in enumerate(zip((30.0, 150.0, 270.0), np.eye(3))):
            d[f"light{k}"] = _point(az, 45.0, 30.0 * c)
    for i in range(views):
        d[f"view{i}"] = _camera(360.0 * i / views, 60.0, res, spp, i)
    if held_out:
        d["held_out"] = _camera(180.0 / views, 45.0, res, spp, views)
    return d


def render_targets(scene, spp=144, seed=1000) -> list[np.ndarray]:
    """One image per sensor of ``scene`` (a low-noise reference at ``spp``)."""
    return [np.array(mi.render(scene, sensor=i, spp=spp, seed=seed + i)) for i in range(len(scene.sensors()))]


# -- scenes nobody designed for the fit ---------------------------------------------
MAP_KINDS = ("height", "tilt", "normal")
PLANE_HALF = 2.0                              # the plane spans [-2, 2]² (uv 0..1 over 4 units)


def bumps_and_ripple(res, max_slope_deg, seed, bumps=5, ripple=0.3, scale=1.0):
    """A height map of Gaussian bumps plus a ripple, (res, res) in map units,
    scaled so that the steepest world slope (height ``scale`` x map value over
    a plane 4 units wide) is ``max_slope_deg``."""
    rng = np.random.default_rng(seed)
    y, x = (np.mgrid[0:res, 0:res] + 0.5) / res
    h = np.zeros((res, res))
    for _ in range(bumps):
        cx, cy = rng.uniform(0.2, 0.8, 2)
        r = rng.uniform(0.06, 0.14)
        h += rng.uniform(0.5, 1.0) * np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / (2 * r * r))
    k = rng.uniform(3.0, 6.0)
    a = rng.uniform(0, np.pi)
    h += ripple * np.cos(2 * np.pi * k * (np.cos(a) * x + np.sin(a) * y))
    # world slope of texel differences: scale * dh/du / (2 PLANE_HALF), du = 1/res
    gy, gx = np.gradient(h, 1.0 / res)
    slope = scale * np.hypot(gx, gy).max() / (2 * PLANE_HALF)
    h *= math.tan(math.radians(max_slope_deg)) / slope
    return (h - h.min()).astype(np.float32)


def texture_of(heights, kind, scale=1.0):
    """The (R, R, C) texture of ``kind`` that shades like the height map
    ``heights`` (world height ``scale`` x value over the 4-unit plane):
    the heights themselves, a tilt map (relief_bumpmap ``mode="tilt"``,
    r, g = 0.5 - slope / 2 with scale 1) or a normal map (n = 2 rgb - 1) of
    the same slopes (the signs of the map's axes are the texture's own: each
    kind is its own truth in a fit)."""
    if kind == "height":
        return np.asarray(heights, np.float32)[..., None]
    res = heights.shape[0]
    gy, gx = np.gradient(np.asarray(heights, np.float64), 1.0 / res)
    # the surface's tangents dp/du, dp/dv run along +x and, for this plane, -v -> +y of the map rows
    sx, sy = scale * gx / (2 * PLANE_HALF), scale * gy / (2 * PLANE_HALF)
    if kind == "tilt":
        # lecture: n̄ = n + r s + g t, and n̄ ∝ n - ∇h for a height field h
        return np.stack([0.5 - sx / 2, 0.5 - sy / 2, np.full_like(sx, 0.5)], -1).astype(np.float32)
    n = np.stack([-sx, -sy, np.ones_like(sx)], -1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    return (0.5 * n + 0.5).astype(np.float32)


def flat_texture(kind, res):
    """The texture of ``kind`` for an unperturbed surface."""
    if kind == "height":
        return np.zeros((res, res, 1), np.float32)
    return np.broadcast_to(np.float32([0.5, 0.5, 0.5 if kind == "tilt" else 1.0]), (res, res, 3)).copy()


def _orbit(azimuth, elevation, distance):
    a, e = np.radians(azimuth), np.radians(elevation)
    return [distance * np.cos(e) * np.sin(a), distance * np.sin(e), distance * np.cos(e) * np.cos(a)]


def _view(azimuth, elevation, distance, fov, res, spp, index):
    return {"type": "perspective", "fov": float(fov),
            "to_world": T().look_at(origin=_orbit(azimuth, elevation, distance), target=[0, 0, 0], up=[0, 1, 0]),
            "film": {"type": "hdrfilm", "width": res, "height": res, "rfilter": {"type": "box"}},
            "sampler": {"type": "independent", "sample_count": int(spp), "seed": int(index)}}


def _surface(kind, texture, alpha, colour, scale=1.0):
    bitmap = {"type": "bitmap", "bitmap": mi.Bitmap(np.ascontiguousarray(texture)), "raw": True,
              "filter_type": "bilinear", "wrap_mode": "clamp"}
    nested = {"type": "roughplastic", "distribution": "ggx", "alpha": float(alpha),
              "diffuse_reflectance": {"type": "rgb", "value": [float(c) for c in colour]}}
    if kind == "normal":
        return {"type": "relief_normalmap", "normalmap": bitmap, "bsdf": nested}
    return {"type": "relief_bumpmap", "mode": kind, "scale": float(scale),
            kind: bitmap, "bsdf": nested}


def param_of(kind) -> str:
    """``mi.traverse`` key of the fitted texture in :func:`generated`."""
    return "plane.bsdf.normalmap.data" if kind == "normal" else "plane.bsdf.nested_texture.data"


def generated(seed, kind="height", res=64, height_res=32, spp=16, views=None, lights=None,
              light_type=None, max_slope=None, alpha=None, fov=62.0, texture=None):
    """A random bump-fit case nobody tuned: a bounded plane (background around it
    in every view) with a height field of Gaussian bumps and a ripple (slopes up
    to ``max_slope``, default random in 20–50°), ``roughplastic`` (GGX, alpha
    random in 0.1–0.5), 1–3 point or area lights (``light_type`` "point",
    "area", default random per light) of random colours, 2–4
    training views at random azimuths and elevations 40–70° seeing the whole
    plane (``fov``), and one held-out view (the last sensor) between them at a
    elevation of 45°. ``texture``: the map the scene carries (default the true
    one; see :func:`flat_texture` for the start). Returns ``(scene dict, true
    texture)``; the parameter key is :func:`param_of` (``kind``)."""
    rng = np.random.default_rng(seed)
    if kind not in MAP_KINDS:
        raise ReliefError(f"bump_fit.generated: kind {kind!r}: expected one of {MAP_KINDS}")
    max_slope = rng.uniform(20.0, 50.0) if max_slope is None else max_slope
    alpha = rng.uniform(0.1, 0.5) if alpha is None else alpha
    views = int(rng.integers(2, 5)) if views is None else int(views)
    lights = int(rng.integers(1, 4)) if lights is None else int(lights)
    heights = bumps_and_ripple(height_res, max_slope, int(rng.integers(1 << 30)))
    truth = texture_of(heights, kind)
    tex = truth if texture is None else np.asarray(texture, np.float32)
    colour = rng.uniform(0.3, 0.9, 3)
    # the whole plane in view, with background around it
    distance = 1.15 * PLANE_HALF * math.sqrt(2) / math.tan(math.radians(fov / 2))
    d = {"type": "scene",
         "integrator": {"type": "direct", "emitter_samples": 1, "bsdf_samples": 0},
         "plane": {"type": "rectangle", "to_world": T().rotate([1, 0, 0], -90).scale(PLANE_HALF),
                   "bsdf": _surface(kind, tex, alpha, colour)}}
    for k in range(lights):
        az, el = rng.uniform(0, 360), rng.uniform(30, 70)
        c = rng.uniform(0.4, 1.0, 3)
        point = rng.random() < 0.5 if light_type is None else light_type == "point"
        if point:
            d[f"light{k}"] = {"type": "point", "position": _orbit(az, el, 5.0),
                              "intensity": {"type": "rgb", "value": [float(v) for v in 30.0 * c]}}
        else:
            p = _orbit(az, el, 5.0)
            d[f"light{k}"] = {"type": "rectangle",
                              "to_world": T().look_at(origin=p, target=[0, 0, 0], up=[0, 1, 0]).scale(AREA_HALF),
                              "emitter": {"type": "area",
                                          "radiance": {"type": "rgb", "value": [float(v) for v in 40.0 * c]}}}
    az0 = rng.uniform(0, 360)
    azimuths = az0 + 360.0 * np.arange(views) / views + rng.uniform(-20, 20, views)
    eyes = []
    for i, az in enumerate(azimuths):
        el = rng.uniform(40, 70)
        eyes.append(_orbit(az, el, distance))
        d[f"view{i}"] = _view(az, el, distance, fov, res, spp, i)
    held_az = az0 + 180.0 / views
    eyes.append(_orbit(held_az, 45.0, distance))
    d["held_out"] = _view(held_az, 45.0, distance, fov, res, spp, views)
    _unblock_views(d, eyes, np.random.default_rng([seed, 1]))
    return d, truth


AREA_HALF = 0.4                               # the area lights' half-size


def generated_case(seed, kind, *, target_spp=1024, edit=None, **scene):
    """The fit's set-up on :func:`generated` (``seed``, ``kind`` and its other
    arguments ``scene``): ``(truth scene, start scene, true texture,
    targets)``, the start carrying :func:`flat_texture`, the targets one
    Mitsuba render per sensor at ``target_spp`` (the held-out view's last,
    seeds 1000 + i).  ``edit(d)``, if given, changes both scene dicts before
    they load."""
    truth_dict, truth = generated(seed, kind, **scene)
    start_dict, _ = generated(seed, kind, texture=flat_texture(kind, truth.shape[0]), **scene)
    if edit is not None:
        for d in (truth_dict, start_dict):
            edit(d)
    truth_scene = mi.load_dict(truth_dict, optimize=False)
    targets = render_targets(truth_scene, spp=target_spp, seed=1000)
    return truth_scene, mi.load_dict(start_dict, optimize=False), truth, targets


def _blocks_view(centre, eye) -> bool:
    """Whether an area light at ``centre`` (facing the origin) lies across a
    line of sight from ``eye`` to the plane (its bounding disc; 5x5 points
    of the plane)."""
    c = np.asarray(centre, np.float64)
    n = -c / np.linalg.norm(c)
    e = np.asarray(eye, np.float64)
    g = np.linspace(-PLANE_HALF, PLANE_HALF, 5)
    for x in g:
        for z in g:
            q = np.array([x, 0.0, z])
            denom = np.dot(q - e, n)
            if abs(denom) < 1e-12:
                continue
            t = np.dot(c - e, n) / denom
            if 0.0 < t < 1.0 and np.linalg.norm(e + t * (q - e) - c) <= AREA_HALF * math.sqrt(2.0) * 1.05:
                return True
    return False


def _unblock_views(d, eyes, rng):
    """Move an area light that hides part of the plane from a view to
    another random direction (a light between a camera and the plane made a
    training view see nothing but the light's back).  Scenes without such a
    light are left exactly as drawn."""
    for key in [k for k in d if k.startswith("light") and d[k]["type"] == "rectangle"]:
        p = np.array(d[key]["to_world"].matrix)[:3, 3]
        while any(_blocks_view(p, e) for e in eyes):
            p = _orbit(rng.uniform(0, 360), rng.uniform(30, 70), 5.0)
            d[key]["to_world"] = T().look_at(origin=p, target=[0, 0, 0], up=[0, 1, 0]).scale(AREA_HALF)
