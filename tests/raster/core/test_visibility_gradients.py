"""Visibility gradients (raster.core.antialias, raster.shadows.moment_shadow_map) against
central finite differences of Mitsuba's own ``direct`` renders (same seed,
high spp): silhouettes under rigid motion of a mesh (``vertex_positions``)
and of a sphere (``to_world``), shadow boundaries under a point light's
``position`` and a spot light's ``to_world``.

Measured per parameter: the gradient of a random-weighted sum of the image
(cosine similarity of the 3-vector and per-component error) and the
per-pixel derivative image (forward mode) along one direction (cosine
similarity, raw and over 3 x 3 pixel boxes: the finite difference moves an
edge by a fraction of a pixel and spreads it over its neighbours)."""
import mitsuba as mi
import numpy as np
import pytest

import raster

from _rayref import T, diffuse, scene, sensor
from inverse.gradient_check import Motion, mitsuba_fd, raster_derivative_image, raster_gradient, smooth_weights

RES = (40, 30)


EYE = (0, 0.5, 4.0)


def _objects(rng):
    """A cube and a sphere at random places and angles before a lit wall, a
    point light at the eye (every shadow hidden behind its caster: the
    silhouettes alone move the image, and each has the wall behind it)."""
    axis = rng.standard_normal(3)
    return {
        "wall": {"type": "rectangle", "to_world": T().translate([0, 0, -1.5]).scale(4.0),
                 "bsdf": diffuse(0.3 + 0.5 * rng.random(3))},
        "box": {"type": "cube", "to_world": T().translate([0.5 + 0.2 * rng.random(), 0.2 * rng.random() - 0.1, 0])
                .rotate(list(axis / np.linalg.norm(axis)), 360 * rng.random()).scale(0.35 + 0.1 * rng.random()),
                "bsdf": diffuse(0.3 + 0.6 * rng.random(3))},
        "ball": {"type": "sphere", "center": [-0.7 + 0.1 * rng.random(), 0.2 * rng.random() - 0.1, 0],
                 "radius": 0.4 + 0.15 * rng.random(), "bsdf": diffuse(0.3 + 0.6 * rng.random(3))},
        "bulb": {"type": "point", "position": list(EYE), "intensity": {"type": "rgb", "value": 10.0}},
    }


def _primary_scene(seed):
    rng = np.random.default_rng(seed)
    return scene(_objects(rng), sensor(origin=EYE, target=(0, 0, 0), res=RES))


def cosine(a, b):
    a, b = np.ravel(a), np.ravel(b)
    return float(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)))


def box3(img):
    """Sum over 3 x 3 pixel boxes (edge-padded)."""
    p = np.pad(img, ((1, 1), (1, 1), (0, 0)), mode="edge")
    H, W = img.shape[:2]
    return sum(p[dy:dy + H, dx:dx + W] for dy in range(3) for dx in range(3))


# silhouette gradients need a few samples per pixel: at 1 spp a short edge
# (a sphere's tessellation) is met by too few sample pairs
SPP = 16
# bounds above the worst of 600 box and 682 ball scenes (silhouette_errors,
# seeds 0-599 / 0-680 and 3966; bounds from the first 100 alone failed in CI on
# seed 3966): box cosine >= 0.989, error <= 15 %, image cosine >= 0.807 (3x3:
# 0.926); ball >= 0.843, <= 81 %, >= 0.797 (0.747).  The ball's error is the
# blend's, heavy-tailed (median 12 %): it takes the colour of the sample inside
# the silhouette, brighter than the rim it stands for (Lambert's cosine falls to
# 0 there), and where the silhouettes' parts of a component nearly cancel that
# bias is most of what is left
SILHOUETTE = {"box": dict(cos=0.98, err=0.25, img_cos=0.72, img_cos3=0.88),
              "ball": dict(cos=0.78, err=1.0, img_cos=0.70, img_cos3=0.65)}
WALL = dict(cos=0.999, err=0.05)        # measured >= 0.99998, <= 0.8 % (seeds 0-29)


def _seed():
    return int(np.random.SeedSequence().entropy % 10_000)


def silhouette_errors(seed, shape):
    """(cosine, max component error / |fd| of the weighted sum's gradient,
    derivative image cosine raw and over 3 x 3 boxes, the error with
    antialias='none') for a rigid motion of ``shape`` in scene ``seed``."""
    sc = _primary_scene(seed)
    motion = Motion(sc, shape)
    weights = smooth_weights((RES[1], RES[0]), seed=seed + 1)
    eps = 0.03           # about half a pixel
    fd_imgs = [mitsuba_fd(sc, motion.set, e, eps) for e in np.eye(3)]
    fd = np.array([(f * weights).sum() for f in fd_imgs])
    g = raster_gradient(sc, motion.set, weights, spp=SPP)
    # the derivative image along one direction, pixel by pixel
    d = np.array([0.6, 0.8, 0.0])
    fd_img = sum(di * f for di, f in zip(d, fd_imgs))
    g_img = raster_derivative_image(sc, motion.set, d, spp=SPP)
    g_none = raster_gradient(sc, motion.set, weights, spp=SPP, antialias="none")
    n = np.linalg.norm(fd)
    print(f"seed {seed} {shape}: gradient {g}, finite difference {fd}")
    return (cosine(g, fd), np.abs(g - fd).max() / n, cosine(g_img, fd_img), cosine(box3(g_img), box3(fd_img)),
            np.abs(g_none - fd).max() / n)


@pytest.mark.parametrize("shape", ["box", "ball"])
def test_silhouette_gradients_match_mitsuba_finite_differences(shape):
    seed = _seed()
    cos, err, img_cos, img_cos3, err_none = silhouette_errors(seed, shape)
    print(f"seed {seed} {shape}: cosine {cos:.4f}, error {100 * err:.1f} % of |fd|, image cosine {img_cos:.3f} "
          f"(3x3 {img_cos3:.3f}); without edge blending {100 * err_none:.1f} %")
    b = SILHOUETTE[shape]
    assert cos >= b["cos"] and err <= b["err"], seed
    assert img_cos >= b["img_cos"] and img_cos3 >= b["img_cos3"], seed
    # without the edge blending the silhouettes' part is missing: further from
    # Mitsuba in every scene (measured over 1282: at least 1.27 x the error with it)
    assert err_none > err, seed


def _wall_scene(seed):
    """A wall beside the eye from behind it to far ahead (its two triangles
    reach behind the eye, through the near plane), its top edge in view."""
    rng = np.random.default_rng(seed)
    x, top, h = 0.5 + 0.3 * rng.random(), 0.2 + 0.3 * rng.random(), 1.0 + rng.random()
    wall = T().translate([x, top - h / 2, 0.0]).rotate([0, 1, 0], -90).scale([6.0, h / 2, 1])
    return scene({"wall": {"type": "rectangle", "to_world": wall, "bsdf": diffuse(0.3 + 0.6 * rng.random(3))},
                  "bulb": {"type": "point", "position": list(EYE), "intensity": {"type": "rgb", "value": 10.0}}},
                 sensor(origin=EYE, target=(0, 0, 0), res=RES))


def wall_errors(seed):
    """(cosine, max component error / |fd|) of the wall's translation."""
    sc = _wall_scene(seed)
    motion = Motion(sc, "wall")
    weights = smooth_weights((RES[1], RES[0]), seed=seed + 3)
    fd = np.array([(mitsuba_fd(sc, motion.set, e, 0.03) * weights).sum() for e in np.eye(3)])
    g = raster_gradient(sc, motion.set, weights, spp=SPP)
    print(f"seed {seed} wall: gradient {g}, finite difference {fd}")
    return cosine(g, fd), np.abs(g - fd).max() / np.linalg.norm(fd)


def test_silhouettes_of_faces_reaching_behind_the_eye():
    """Edges are clipped to the near plane before they are blended: a face
    with a corner behind the eye (a wall or floor that passes under the
    camera) keeps the silhouette of its part in view (before, it had none)."""
    seed = _seed()
    cos, err = wall_errors(seed)
    print(f"seed {seed}: cosine {cos:.4f}, error {100 * err:.1f} % of |fd|")
    assert cos >= WALL["cos"] and err <= WALL["err"], seed


def _shadow_scene(kind, seed):
    """A cube over a floor at a random angle, lit from above by a point or spot light."""
    rng = np.random.default_rng(seed)
    pos = [0.3 + 0.2 * rng.random(), 1.8 + 0.4 * rng.random(), 0.5 + 0.2 * rng.random()]
    light = {"type": "point", "position": pos, "intensity": {"type": "rgb", "value": 8.0}} if kind == "point" else \
        {"type": "spot", "to_world": T().look_at(origin=pos, target=[0, -0.5, 0], up=[0, 0, 1]),
         "cutoff_angle": 50.0, "beam_width": 40.0, "intensity": {"type": "rgb", "value": 8.0}}
    return scene({
        "floor": {"type": "rectangle", "to_world": T().translate([0, -0.5, 0]).rotate([1, 0, 0], -90).scale(2.0),
                  "bsdf": diffuse((0.7, 0.7, 0.7))},
        "box": {"type": "cube", "to_world": T().rotate([0, 1, 0], 90 * rng.random()).scale(0.25 + 0.1 * rng.random()),
                "bsdf": diffuse(0.3 + 0.6 * rng.random(3))},
        "lamp": light}, sensor(origin=(0, 2.0, 4.0), target=(0, -0.3, 0), res=RES))


class LightMotion:
    """A translation of the light: its ``position`` (point) or ``to_world`` (spot)."""

    def __init__(self, sc):
        self.params = mi.traverse(sc)
        self.key = "lamp.position" if "lamp.position" in self.params else "lamp.to_world"
        v = self.params[self.key]
        self.base = mi.Point3f(v) if self.key.endswith("position") else mi.Transform4f(v)

    def set(self, d):
        self.params[self.key] = self.base + d if self.key.endswith("position") else \
            mi.Transform4f().translate(d) @ self.base
        self.params.update()


def _near_shadow_edge(frame):
    """Floor pixels within a pixel of a shadow boundary (raster's lit AOV)."""
    lit, floor = frame["lit"][..., 0], frame["shape_index"] == 0
    edge = (lit > 0.01) & (lit < 0.99)
    near = np.zeros_like(edge)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            near |= np.roll(np.roll(edge, dy, 0), dx, 1)
    return near & floor


# bounds above the worst of seeds 0-79 (shadow_errors, 'map'; the volume modes
# take the same gradient from the moment map), measured: cosine >= 0.9982,
# error <= 5.9 %, shadow-edge pixels' cosine >= 0.52 (3x3: 0.78; the
# prefilter spreads an edge's gradient over a few pixels); a CI-like run drew
# seed 2574 (point light): 3x3 cosine 0.66, the lowest of seeds 2500-2620 (the
# next 0.73), so the 3x3 bound is 0.6
SHADOW = dict(cos=0.995, err=0.08, edge_cos=0.4, edge_cos3=0.6)
SHADOW_MODES = ("map", "volume-zpass", "volume-zfail")


def shadow_errors(seed, kind, shadows):
    """(cosine, max component error / |fd|, shadow-edge derivative image
    cosine raw and over 3 x 3 boxes, the error with shadows='none') for a
    translation of the light."""
    sc = _shadow_scene(kind, seed)
    motion = LightMotion(sc)
    weights = smooth_weights((RES[1], RES[0]), seed=seed + 2)
    eps = 0.03
    fd_imgs = [mitsuba_fd(sc, motion.set, e, eps) for e in np.eye(3)]
    fd = np.array([(f * weights).sum() for f in fd_imgs])
    d = np.array([0.6, 0.0, 0.8])
    fd_img = sum(di * f for di, f in zip(d, fd_imgs))
    edge = _near_shadow_edge(raster.render(sc, spp=SPP, shadows="map").numpy())
    assert edge.sum() >= 40, seed
    g = raster_gradient(sc, motion.set, weights, spp=SPP, shadows=shadows)
    g_img = raster_derivative_image(sc, motion.set, d, spp=SPP, shadows=shadows)
    g_none = raster_gradient(sc, motion.set, weights, spp=SPP, shadows="none")
    print(f"seed {seed} {kind} {shadows}: gradient {g}, finite difference {fd}")
    n = np.linalg.norm(fd)
    return (cosine(g, fd), np.abs(g - fd).max() / n, cosine(g_img[edge], fd_img[edge]),
            cosine(box3(g_img)[edge], box3(fd_img)[edge]), np.abs(g_none - fd).max() / n)


@pytest.mark.parametrize("kind", ["point", "spot"])
@pytest.mark.parametrize("shadows", SHADOW_MODES)
def test_shadow_boundary_gradients_match_mitsuba_finite_differences(kind, shadows):
    seed = _seed()
    cos, err, c, c3, err_none = shadow_errors(seed, kind, shadows)
    print(f"seed {seed} {kind} {shadows}: cosine {cos:.5f}, error {100 * err:.2f} % of |fd|, shadow edge pixels' "
          f"cosine {c:.3f} (3x3 {c3:.3f}); without shadows {100 * err_none:.1f} %")
    b = SHADOW
    assert cos >= b["cos"] and err <= b["err"], seed
    assert c >= b["edge_cos"] and c3 >= b["edge_cos3"], seed
    # without shadows the light's motion moves only the shading: further from
    # Mitsuba in every scene (measured over 80 per light: always, by 0.2 % of
    # the error in the closest scene, 1.34 x or more in all others)
    assert err_none > err, seed
