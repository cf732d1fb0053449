"""Gradient checks against Mitsuba: a rigid motion of a shape through the
parameter Mitsuba exposes, central finite differences of Mitsuba's images
along it, and the rasterizer's reverse- and forward-mode derivatives of the
same motion (used by the visibility-gradient tests and benchmarks)."""
from __future__ import annotations

import drjit as dr
import mitsuba as mi
import numpy as np

import raster


class Motion:
    """A rigid translation ``d`` of one shape, through the parameter Mitsuba exposes."""

    def __init__(self, sc, shape):
        self.params = mi.traverse(sc)
        self.key = f"{shape}.to_world" if f"{shape}.to_world" in self.params else f"{shape}.vertex_positions"
        v = self.params[self.key]
        self.base = mi.Transform4f(v) if "to_world" in self.key else mi.Float(v)

    def set(self, d):
        if "to_world" in self.key:
            self.params[self.key] = mi.Transform4f().translate(d) @ self.base
        else:
            n = dr.width(self.base) // 3
            offset = dr.ravel(mi.Point3f(d[0], d[1], d[2]) + dr.zeros(mi.Point3f, n))   # x y z per vertex
            self.params[self.key] = self.base + offset
        self.params.update()


def mitsuba_fd(sc, setter, direction, eps, spp=1024, seed=3):
    """Central finite difference of Mitsuba's image along ``direction``."""
    imgs = []
    for s in (+1, -1):
        setter(mi.Vector3f(*[float(s * eps * x) for x in direction]))
        imgs.append(np.array(mi.render(sc, spp=spp, seed=seed)))
    setter(mi.Vector3f(0.0))
    return (imgs[0] - imgs[1]) / (2 * eps)


def raster_gradient(sc, setter, weights, **kw):
    """d(sum(weights * image))/d(translation) by reverse mode (3-vector)."""
    th = mi.Vector3f(0.0)
    dr.enable_grad(th)
    setter(th)
    loss = dr.sum(raster.render(sc, **kw).color * mi.TensorXf(weights), axis=None)
    dr.backward(loss)
    g = np.array(dr.grad(th)).ravel()
    setter(mi.Vector3f(0.0))
    return g


def raster_derivative_image(sc, setter, direction, **kw):
    th = mi.Float(0.0)
    dr.enable_grad(th)
    setter(mi.Vector3f(*[th * float(x) for x in direction]))
    img = raster.render(sc, **kw).color
    dr.forward(th)
    g = np.array(dr.grad(img))
    setter(mi.Vector3f(0.0))
    return g


def smooth_weights(shape, seed):
    """A random weight image varying over a few pixels' scale (bilinear from a
    4 x 5 grid), so that the loss is smooth in sub-pixel motion and its
    central difference converges."""
    rng = np.random.default_rng(seed)
    H, W = shape
    coarse = rng.random((4, 5, 3))
    y = np.linspace(0, 3, H)[:, None] + np.zeros((1, W))
    x = np.linspace(0, 4, W)[None, :] + np.zeros((H, 1))
    y0, x0 = np.minimum(y.astype(int), 2), np.minimum(x.astype(int), 3)
    fy, fx = (y - y0)[..., None], (x - x0)[..., None]
    c = lambda i, j: coarse[y0 + i, x0 + j]
    w = (1 - fy) * ((1 - fx) * c(0, 0) + fx * c(0, 1)) + fy * ((1 - fx) * c(1, 0) + fx * c(1, 1))
    return w.astype(np.float32)
