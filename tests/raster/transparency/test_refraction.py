"""Raster refraction of an environment (raster.transparency.refraction) against Mitsuba's
path tracer on the same scene: a glass plane seen from outside (one
interface: Fresnel-weighted reflection + Snell refraction) and from inside
(total internal reflection), a slab (two parallel interfaces, exit found on
the back-face layer), a sphere (two interfaces, analytic exit).  Two
interfaces are what ``path`` with max_depth = 3 computes (eye, entry, exit,
environment); the full path tracer adds internal reflections, whose share
is reported for the sphere."""

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

import raster
from raster.transparency import refraction as rf
from raster.transparency import composite as tr
from raster.core.rasterize import Target
from _rayref import T, interior, ray_cast, sensor

from raster.core import passes  # noqa: E402


def _env_bitmap(w=64, h=32):
    """A smooth lat-long map: distinct colours in every direction, no
    high frequencies (pixel footprints then average alike on both sides)."""
    v, u = np.mgrid[0:h, 0:w]
    th, ph = (v + 0.5) / h * np.pi, (u + 0.5) / w * 2 * np.pi
    rgb = np.stack([0.6 + 0.4 * np.cos(ph), 0.5 + 0.4 * np.cos(th), 0.5 + 0.3 * np.sin(ph + th)], -1)
    return mi.Bitmap(rgb.astype(np.float32))


def _scene(shapes, origin, target, max_depth=16, spp=256, res=(24, 20), env="envmap", fov=40):
    emitter = {"type": env, "bitmap": _env_bitmap()}
    return mi.load_dict({"type": "scene", "integrator": {"type": "path", "max_depth": max_depth},
                         "sensor": sensor(origin=origin, target=target, res=res, spp=spp, fov=fov),
                         "env": emitter, **shapes}, optimize=False)


def _glass(kind="relief_dielectric", ior=1.5):
    return {"type": kind, "int_ior": ior, "ext_ior": 1.0}


def _grid(size, n, bsdf):
    """A z = 0 square of 2 n^2 triangles, normal +z (a rectangle, tessellated:
    some triangles lie inside the view, not all straddle the near plane)."""
    t = np.linspace(-size, size, n + 1, dtype=np.float32)
    x, y = np.meshgrid(t, t)
    v = np.stack([x.ravel(), y.ravel(), np.zeros(x.size, np.float32)], -1)
    i, j = np.mgrid[0:n, 0:n]
    a = (i * (n + 1) + j).ravel()
    f = np.concatenate([np.stack([a, a + 1, a + n + 2], -1), np.stack([a, a + n + 2, a + n + 1], -1)])
    m = mi.Mesh("grid", len(v), len(f), props=mi.Properties(), has_vertex_normals=False)
    p = mi.traverse(m)
    p["vertex_positions"] = mi.Float(v.ravel())
    p["faces"] = mi.UInt32(f.astype(np.uint32).ravel())
    p.update()
    m.set_bsdf(mi.load_dict(bsdf))
    return m


def _raster(sc, spp=16):
    data = raster.load(sc)
    cam = data.camera
    tgt = Target.for_spp(cam.width, cam.height, spp)
    frags, _ = passes.geometry_pass(data, tgt)
    res = tr.render_color(data, tgt, frags, method="exact")
    return np.array(tgt.resolve(res.color)).T.reshape(cam.height, cam.width, 3)


def _compare(sc, mask=None):
    """(mean |ours - Mitsuba|, mean |Mitsuba seed 0 - seed 1|) over ``mask``."""
    m0 = np.array(mi.render(sc, seed=0))
    m1 = np.array(mi.render(sc, seed=1))
    ours = _raster(sc)
    mask = np.ones(ours.shape[:2], bool) if mask is None else mask
    return np.abs(ours - m0)[mask].mean(), np.abs(m0 - m1)[mask].mean(), ours, m0


@pytest.mark.parametrize("kind", ["relief_dielectric", "dielectric"])
def test_single_interface_plane_from_outside_matches_mitsuba(kind):
    plane = {"type": "rectangle", "to_world": T().rotate([1, 0, 0], -20).scale(8), "bsdf": _glass(kind)}
    sc = _scene({"plane": plane}, origin=(0.3, 1.2, 3.0), target=(0, 0, 0))
    err, noise, ours, _ = _compare(sc)
    print(f"err/noise {err / noise:.2f}")
    assert err < 0.9 * noise, (err, noise)      # unbiased: err/noise -> 1/sqrt(2)
    assert ours.mean() > 0.1


def test_single_interface_plane_from_inside_total_internal_reflection():
    # eye on the glass side (z < 0 of a rectangle whose normal is +z): beyond
    # the critical angle arcsin(1/1.5) = 41.8 deg everything is reflected
    plane = _grid(30.0, 8, _glass())
    sc = _scene({"plane": plane}, origin=(0, 0, -1.0), target=(0, 2.0, 0.0), fov=80, res=(24, 24))
    rc = ray_cast(sc)
    sin_i = np.sqrt(1 - rc["d"][..., 2] ** 2)
    tir = rc["hit"] & (1.5 * sin_i > 1)
    assert 0.2 < tir.mean() < 0.9 and rc["hit"].mean() > 0.7
    err, noise, _, _ = _compare(sc)
    print(f"err/noise {err / noise:.2f}")
    assert err < 0.9 * noise, (err, noise)


def _slab(bsdf):
    return {"type": "cube", "to_world": T().rotate([1, 0, 0], -25).rotate([0, 1, 0], 20).scale([3, 3, 0.15]),
            "bsdf": bsdf}


def _ball_scene(bsdf, max_depth=3, spp=256):
    return _scene({"ball": {"type": "sphere", "radius": 0.8, "bsdf": bsdf}}, origin=(0, 0.3, 3.0), target=(0, 0, 0),
                  max_depth=max_depth, res=(24, 24), fov=35, spp=spp)


def _assert_within_noise(sc, least):
    """Our image against Mitsuba's over the object's interior pixels (at least
    ``least`` of them): mean error below 0.9x the spread between two seeds
    (an unbiased estimate is at 1/sqrt 2 of it). Returns (ours, the pixels)."""
    rc = ray_cast(sc)
    inner = interior(rc["shape_index"], rc["normal"]) & (rc["shape_index"] == 0)
    assert inner.sum() > least
    err, noise, ours, _ = _compare(sc, inner)
    print(f"err/noise {err / noise:.2f}")
    assert err < 0.9 * noise, (err, noise)
    return ours, inner


def test_two_interfaces_slab_matches_mitsuba_depth_3():
    sc = _scene({"slab": _slab(_glass())}, origin=(0.2, 0.5, 3.0), target=(0, 0, 0), max_depth=3)
    _assert_within_noise(sc, 240)        # half the 24 x 20 image


def test_two_interfaces_sphere_matches_mitsuba_depth_3_and_reports_internal_reflections():
    ours, inner = _assert_within_noise(_ball_scene(_glass()), 80)
    # a full path tracer also follows light reflected inside the ball
    full = np.array(mi.render(_ball_scene(_glass(), max_depth=32), seed=0))
    rel = np.abs(full - ours)[inner].mean() / full[inner].mean()
    print(f"sphere: raster (2 interfaces) vs full path tracing: {rel:.1%} mean relative difference")
    assert rel < 0.2


# smooth (bilinear 6^2 texels, each pixel's footprint sees a near-linear
# patch) and strongly varying: 0.15 to 1
_KT = {"type": "bitmap", "raw": True, "to_uv": T().scale([2, 2, 1]), "bitmap": mi.Bitmap(
    (0.15 + 0.85 * np.random.default_rng(4).random((6, 6, 3))).astype(np.float32))}


@pytest.mark.parametrize("shape", ["sphere", "slab"])
@pytest.mark.parametrize("kind", ["relief_dielectric", "dielectric"])
def test_textured_transmittance_is_met_at_entry_and_exit(kind, shape):
    """Mitsuba's path meets specular_transmittance where the ray enters and
    where it leaves, each at its own uv (the square of the entry's value was
    0.23 off on average where two seeds differ by 0.014)."""
    glass = {**_glass(kind), "specular_transmittance": _KT}
    if shape == "sphere":
        sc = _ball_scene(glass)
    else:
        sc = _scene({"slab": _slab(glass)}, origin=(0.2, 0.5, 3.0), target=(0, 0, 0), max_depth=3)
    _assert_within_noise(sc, 80)


def test_relief_envmap_is_refracted_like_envmap():
    plane = {"type": "rectangle", "to_world": T().rotate([1, 0, 0], -20).scale(8), "bsdf": _glass()}
    a = _raster(_scene({"plane": plane}, origin=(0.3, 1.2, 3.0), target=(0, 0, 0), env="envmap"))
    b = _raster(_scene({"plane": plane}, origin=(0.3, 1.2, 3.0), target=(0, 0, 0), env="relief_envmap"))
    assert np.allclose(a, b, atol=1e-5)


def test_eta_gradient_reaches_the_refracted_lookup():
    plane = {"type": "rectangle", "to_world": T().rotate([1, 0, 0], -20).scale(8), "bsdf": _glass()}
    sc = _scene({"plane": plane}, origin=(0.3, 1.2, 3.0), target=(0, 0, 0), res=(12, 10))
    params = mi.traverse(sc)
    key = "plane.bsdf.eta"

    def loss(eta):
        params[key] = dr.opaque(mi.Float, eta)
        params.update()
        return _raster(sc, spp=1).mean()
    eta = dr.opaque(mi.Float, 1.5)
    dr.enable_grad(eta)
    params[key] = eta
    params.update()
    data = raster.load(sc)
    tgt = Target.for_spp(12, 10, 1)
    frags, _ = passes.geometry_pass(data, tgt)
    col = tr.render_color(data, tgt, frags).color
    total = dr.sum(col[0] + col[1] + col[2]) / (3 * tgt.size)
    dr.backward(total)
    g = float(np.array(dr.grad(eta))[0])
    h = 1e-3
    fd = (loss(1.5 + h) - loss(1.5 - h)) / (2 * h)
    assert abs(g - fd) < 0.05 * abs(fd) + 1e-4, (g, fd)
    assert rf.dielectrics(data).count == 1
