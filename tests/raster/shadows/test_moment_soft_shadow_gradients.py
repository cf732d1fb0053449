"""Shadow gradients of area lights (soft shadows accumulated over light points,
each point's moment shadow map carrying the gradient) and of directional
lights (an orthographic moment map), raster.shadows.moment_shadow_map, against
central finite differences of Mitsuba's own ``direct`` renders (1024 spp, one
seed for both sides of the difference, so that the noise cancels).

The quantity is the derivative of the image mean with respect to a light's or
a caster's translation (or the sun's rotation).  Two errors are checked, as
the largest component error over a norm: relative to the finite difference
itself (what a fit sees), and relative to its *shadow part*, the finite
difference minus the raster's derivative with ``shadows='none'`` (shading and
silhouettes, checked elsewhere), so that a missing or wrong shadow gradient
fails even where the shading's derivative is the larger one.

Tolerance: the moment map's gradient is the derivative of a prefiltered
(3 x 3 texels), Chebyshev-bounded visibility, not of the hard shadows it
replaces.  The bound is exact (1 - covered fraction) where a texel's
footprint holds two depths, each constant over it: a receiver facing the
light; under the sun the floor is tilted in the light's view and its depth
varies over the filter.  Measured over 100-200 seeds (the constants below);
the tests draw a new scene each run.  Without the shadow gradient the
shadow part's error is 100 %.
"""
import os
import sys

import drjit as dr
import mitsuba as mi
import numpy as np
import raster

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
from _rayref import T, diffuse, scene, sensor  # noqa: E402

AREA = dict(res=(32, 32), spp=4)
SUN = dict(res=(48, 48), spp=16)
LIGHT_SAMPLES = 16       # the gradient's method does not depend on the count; 16 keeps the test short
MITSUBA_SPP = 1024
# (error / |fd|, error / |shadow part|, cosine): bounds above the worst of
# seeds 0-99, measured: area light translation 22.8 %, 12.7 %, 0.980; blocker
# under it 24.8 %, 24.8 %, 0.991; blocker under the sun 30.9 %, 47.1 %, 0.960;
# sun rotation (seeds 0-893, its finite difference at a step of 0.0125 rad:
# at 0.05 the difference's own curvature error was 10 % of a component) 20.2 %,
# 255 %, 0.977 (its shadow part is small beside the shading's: checked through
# the total). Seeds 0-199 alone had given 9.0 % and 0.9953, and seed 4578
# failed those bounds in CI
AREA_LIGHT_BOUNDS = (0.35, 0.25, 0.95)
AREA_BLOCKER_BOUNDS = (0.35, 0.35, 0.98)
SUN_ROTATION_BOUNDS = (0.25, np.inf, 0.97)
SUN_ROTATION_STEP = 0.0125
SUN_BLOCKER_BOUNDS = (0.45, 0.7, 0.93)


def _area_scene(rng, res):
    """redner's test_shadow_light set-up, jittered: a floor, a square blocker
    above it and a small square area light above that, the eye in front."""
    blocker = T().translate([0.3 * rng.uniform(-1, 1), 1.2 + 0.3 * rng.random(), 0.3 * rng.uniform(-1, 1)]) \
        .rotate([0, 1, 0], 90 * rng.random()).rotate([1, 0, 0], 90).scale(0.3 + 0.1 * rng.random())
    light = T().translate([0.3 * rng.uniform(-1, 1), 2.2 + 0.3 * rng.random(), 0.3 * rng.uniform(-1, 1)]) \
        .rotate([1, 0, 0], 90).scale(0.1 + 0.05 * rng.random())
    return scene({
        "floor": {"type": "rectangle", "to_world": T().rotate([1, 0, 0], -90).scale(2.0), "bsdf": diffuse((0.7,) * 3)},
        "blocker": {"type": "rectangle", "to_world": blocker, "bsdf": diffuse(0.3 + 0.5 * rng.random(3))},
        "light": {"type": "rectangle", "to_world": light,
                  "emitter": {"type": "area", "radiance": {"type": "rgb", "value": 60.0}}},
    }, sensor(origin=(0, 2.0, -4.0), target=(0, 0, 0), res=res, fov=50))


def _sun_scene(rng, res):
    """A cube over a floor under a directional light from a random direction."""
    # 40 to 60 degrees above the horizon, from behind the cube as the eye sees
    # it (a light from the eye's side hides the shadow behind its caster)
    az, el = np.radians(rng.uniform(100, 260)), np.radians(rng.uniform(40, 60))
    d = [-np.cos(el) * np.sin(az), -np.sin(el), np.cos(el) * np.cos(az)]
    return scene({
        "floor": {"type": "rectangle", "to_world": T().rotate([1, 0, 0], -90).scale(2.0), "bsdf": diffuse((0.7,) * 3)},
        "blocker": {"type": "cube", "to_world": T().translate([0.2 * rng.uniform(-1, 1), 0.7 + 0.2 * rng.random(), 0])
                    .rotate([0, 1, 0], 90 * rng.random()).scale(0.4 + 0.1 * rng.random()),
                    "bsdf": diffuse(0.3 + 0.5 * rng.random(3))},
        "sun": {"type": "directional", "to_world": T().look_at(origin=[0, 0, 0], target=d, up=[0, 0, 1]),
                "irradiance": {"type": "rgb", "value": 2.0}},
    }, sensor(origin=(0, 3.0, -4.0), target=(0, 0, 0), res=res, fov=45))


class Translation:
    """A translation of a shape's ``to_world`` (applied after it) or of its
    ``vertex_positions``."""

    def __init__(self, sc, key):
        self.params, self.key = mi.traverse(sc), key
        v = self.params[key]
        self.base = mi.Transform4f(v) if key.endswith("to_world") else mi.Float(v)

    def set(self, d):
        if self.key.endswith("to_world"):
            self.params[self.key] = mi.Transform4f().translate(d) @ self.base
        else:
            n = dr.width(self.base) // 3
            self.params[self.key] = self.base + dr.ravel(mi.Point3f(d) + dr.zeros(mi.Point3f, n))
        self.params.update()


class Rotation(Translation):
    """Rotations of ``to_world`` by d.x radians about world x and d.z about world z."""

    def set(self, d):
        deg = 180.0 / np.pi
        R = mi.Transform4f().rotate(mi.Vector3f(1, 0, 0), d[0] * deg) @ \
            mi.Transform4f().rotate(mi.Vector3f(0, 0, 1), d[2] * deg)
        self.params[self.key] = R @ self.base
        self.params.update()


def _image(sc, shadows, spp):
    return raster.render(sc, spp=spp, shadows=shadows, light_samples=LIGHT_SAMPLES).color


def mitsuba_difference(sc, motion, eps, spp=MITSUBA_SPP, seed=3):
    """Central difference of the mean of Mitsuba's image along each axis."""
    out = np.zeros(3)
    for i in range(3):
        m = []
        for s in (+1, -1):
            d = [0.0, 0.0, 0.0]
            d[i] = s * eps
            motion.set(mi.Vector3f(*d))
            m.append(float(np.array(mi.render(sc, spp=spp, seed=seed)).mean()))
        out[i] = (m[0] - m[1]) / (2 * eps)
    motion.set(mi.Vector3f(0.0))
    return out


def gradient(sc, motion, shadows, spp, **kw):
    th = mi.Vector3f(0.0)
    dr.enable_grad(th)
    motion.set(th)
    dr.backward(dr.mean(raster.render(sc, spp=spp, shadows=shadows, light_samples=LIGHT_SAMPLES, **kw).color,
                        axis=None))
    g = np.array(dr.grad(th)).ravel()
    motion.set(mi.Vector3f(0.0))
    return g


def errors(sc, motion, eps, spp):
    """(error / |fd|, error / |shadow part of fd|, cosine, gradient, fd)."""
    fd = mitsuba_difference(sc, motion, eps)
    g, g_none = gradient(sc, motion, "map", spp), gradient(sc, motion, "none", spp)
    err = np.abs(g - fd).max()
    cos = float(g @ fd / (np.linalg.norm(g) * np.linalg.norm(fd)))
    return err / np.linalg.norm(fd), err / np.linalg.norm(fd - g_none), cos, g, fd


def check(sc, motion, eps, label, spp, bounds):
    e_total, e_shadow, cos, g, fd = errors(sc, motion, eps, spp)
    print(f"{label}: d(mean)/d: gradient {g}, Mitsuba finite difference {fd}: error {100 * e_total:.1f} % of |fd|, "
          f"{100 * e_shadow:.1f} % of its shadow part, cosine {cos:.4f}")
    assert np.linalg.norm(fd) > 0
    assert e_total <= bounds[0] and e_shadow <= bounds[1] and cos >= bounds[2], (label, g, fd)


def _seed():
    return int(np.random.SeedSequence().entropy % 10_000)


def test_area_light_shadow_gradients_match_mitsuba_finite_differences():
    seed = _seed()
    sc = _area_scene(np.random.default_rng(seed), AREA["res"])
    check(sc, Translation(sc, "light.to_world"), 0.15, f"seed {seed}: area light translation", AREA["spp"],
          AREA_LIGHT_BOUNDS)
    check(sc, Translation(sc, "blocker.to_world"), 0.1, f"seed {seed}: blocker translation", AREA["spp"],
          AREA_BLOCKER_BOUNDS)


def test_directional_light_shadow_gradients_match_mitsuba_finite_differences():
    seed = _seed()
    sc = _sun_scene(np.random.default_rng(seed), SUN["res"])
    check(sc, Rotation(sc, "sun.to_world"), SUN_ROTATION_STEP, f"seed {seed}: sun rotation", SUN["spp"],
          SUN_ROTATION_BOUNDS)
    check(sc, Translation(sc, "blocker.vertex_positions"), 0.1, f"seed {seed}: blocker translation", SUN["spp"],
          SUN_BLOCKER_BOUNDS)


def _edge_scene(rng, res):
    """A low sun from behind a cube whose shadow runs off the floor's front edge."""
    az, el = np.radians(rng.uniform(160, 200)), np.radians(rng.uniform(35, 45))
    d = [-np.cos(el) * np.sin(az), -np.sin(el), np.cos(el) * np.cos(az)]
    half = float(rng.uniform(1.0, 1.4))
    return scene({
        "floor": {"type": "rectangle", "to_world": T().rotate([1, 0, 0], -90).scale(half), "bsdf": diffuse((0.7,) * 3)},
        "blocker": {"type": "cube", "to_world": T().translate([0.2 * rng.uniform(-1, 1), 0.7 + 0.2 * rng.random(),
                                                               -0.3 * rng.random()])
                    .rotate([0, 1, 0], 90 * rng.random()).scale(0.35 + 0.1 * rng.random()),
                    "bsdf": diffuse(0.3 + 0.5 * rng.random(3))},
        "sun": {"type": "directional", "to_world": T().look_at(origin=[0, 0, 0], target=d, up=[0, 0, 1]),
                "irradiance": {"type": "rgb", "value": 2.0}},
    }, sensor(origin=(0, 3.0, -4.0), target=(0, 0, 0), res=res, fov=45)), half


def _near_front_edge(sc, half, reach=0.3):
    """Pixels whose centre ray meets the floor within ``reach`` of its front edge (Mitsuba ray casts)."""
    s = sc.sensors()[0]
    W, H = (int(v) for v in s.film().size())
    ys, xs = np.mgrid[0:H, 0:W]
    pos = mi.Point2f(mi.Float(((xs + 0.5) / W).ravel()), mi.Float(((ys + 0.5) / H).ravel()))
    ray, _ = s.sample_ray(0.0, 0.5, pos, mi.Point2f(0.5))
    si = sc.ray_intersect(ray)
    on_floor = np.array(si.is_valid()) & (np.abs(np.array(si.p.y)) < 1e-3)
    return (on_floor & (np.array(si.p.z) < -half + reach)).reshape(H, W)


def test_sun_shadow_running_off_the_floor_edge_has_mitsubas_gradient():
    """Where a shadow ran off a receiver's outline, the light's map had the far
    'empty' depth next to it, and receivers whose prefilter footprint reached
    it mixed that depth into their moments: the bound's derivative grew with
    its square. Measured on the mean over the pixels near the floor's edge,
    d/d(sun rotation) against Mitsuba's central differences: max component
    error 0.58-4.4 of |fd| on 8 of 10 seeds before empty texels took the
    surface's depth carried on (moment_shadow_map._fill_empty); at most 0.55
    over 50 seeds after, median 0.13 (the Chebyshev bound's own error under a
    low sun; its tail reached 1.13 on one scene of about 100)."""
    seed = _seed()
    rng = np.random.default_rng(seed)
    eps, errs = 0.0125, []
    for _ in range(10):
        sc, half = _edge_scene(rng, SUN["res"])
        mask = _near_front_edge(sc, half)
        assert mask.sum() > 20, seed
        w = mask[..., None].astype(np.float32) / mask.sum()
        motion = Rotation(sc, "sun.to_world")
        fd = np.zeros(3)
        for i in (0, 2):
            vals = []
            for sgn in (1, -1):
                d = [0.0, 0.0, 0.0]
                d[i] = sgn * eps
                motion.set(mi.Vector3f(*d))
                vals.append(float((np.array(mi.render(sc, spp=MITSUBA_SPP, seed=3)) * w).sum()))
            fd[i] = (vals[0] - vals[1]) / (2 * eps)
        th = mi.Vector3f(0.0)
        dr.enable_grad(th)
        motion.set(th)
        img = raster.render(sc, spp=SUN["spp"], shadows="map", light_samples=LIGHT_SAMPLES).color
        dr.backward(dr.sum(img * mi.TensorXf(np.repeat(w, 3, axis=-1)), axis=None))
        g = np.array(dr.grad(th)).ravel()
        motion.set(mi.Vector3f(0.0))
        errs.append(np.abs(g - fd).max() / np.linalg.norm(fd))
    # the median tells the bug from the bound's own error, which has a tail
    # (one of about 100 scenes at 1.13): before the fill about 0.7 of such
    # scenes were above 0.3, after about 0.08
    assert np.median(errs) <= 0.3 and max(errs) <= 2.0, (seed, np.round(errs, 3))


def test_without_edge_blending_the_shadow_outline_has_no_gradient():
    """Worchel & Alexa's point (their Fig. 5): the gradient of the shadow's
    outline comes from antialiasing the moments from the light's view. With
    ``edge_blend=False`` the covered fraction of a texel footprint is all the
    Chebyshev bound sees (exact for two depths), so the shadow part of the
    gradient mostly vanishes (measured at most 0.39 of Mitsuba's over 100
    seeds) while Mitsuba's finite difference does not. (A point
    light over the area-light scene's blocker: one light view, fast.)"""
    from raster.shadows.moment_shadow_map import Settings
    seed = _seed()
    rng = np.random.default_rng(seed)
    blocker = T().translate([0.3 * rng.uniform(-1, 1), 1.2 + 0.3 * rng.random(), 0.3 * rng.uniform(-1, 1)]) \
        .rotate([0, 1, 0], 90 * rng.random()).rotate([1, 0, 0], 90).scale(0.3 + 0.1 * rng.random())
    lamp = [0.3 * rng.uniform(-1, 1), 2.2 + 0.3 * rng.random(), 0.3 * rng.uniform(-1, 1)]
    sc = scene({"floor": {"type": "rectangle", "to_world": T().rotate([1, 0, 0], -90).scale(2.0),
                          "bsdf": diffuse((0.7,) * 3)},
                "blocker": {"type": "rectangle", "to_world": blocker, "bsdf": diffuse((0.5,) * 3)},
                "lamp": {"type": "point", "position": lamp, "intensity": {"type": "rgb", "value": 10.0}}},
               sensor(origin=(0, 2.0, -4.0), target=(0, 0, 0), res=AREA["res"], fov=50))
    params = mi.traverse(sc)
    base = mi.Point3f(params["lamp.position"])

    class Move:
        def set(self, d):
            params["lamp.position"] = base + d
            params.update()

    motion = Move()

    def grad(**kw):
        return gradient(sc, motion, kw.pop("shadows"), AREA["spp"], **kw)[:2]

    g_none = grad(shadows="none")
    shadow_part = mitsuba_difference(sc, motion, 0.15)[:2] - g_none
    off = grad(shadows="map", moment_map=Settings(edge_blend=False)) - g_none
    on = grad(shadows="map") - g_none
    n = np.linalg.norm(shadow_part)
    assert n > 0, seed
    # with the blending the shadow part is Mitsuba's (measured over seeds 0-99:
    # norm 0.75-1.16 of it, cosine >= 0.966); without, at most 0.39 of it is left
    cos = float(on @ shadow_part) / (np.linalg.norm(on) * n)
    print(f"seed {seed}: shadow part {shadow_part}, with edge blending {on} (cosine {cos:.4f}), without {off}")
    assert 0.6 * n <= np.linalg.norm(on) <= 1.4 * n and cos >= 0.93, (seed, on, shadow_part)
    assert np.linalg.norm(off) <= 0.5 * n, (seed, off, shadow_part)
