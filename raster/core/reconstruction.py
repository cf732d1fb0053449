"""Image reconstruction from the sample grid with the film's filter, weighted
as Mitsuba's image block weights samples.

Mitsuba adds each sample at film position p to every pixel whose centre c
lies within the filter's radius, with the separable weight
f(p.x - c.x) f(p.y - c.y) (``rfilter.eval``), and divides each pixel's sum by
its sum of weights (hdrfilm, no border samples: pixels at the image edge get
fewer samples, normalised all the same).  The rasterizer's samples lie on a
fixed stratified grid (``n x n`` per pixel at ((i + 0.5)/n, (j + 0.5)/n)), so
these weights are constants per (neighbour offset, sample), evaluated once
with Mitsuba's own filter and reused: the box filter of radius 1/2 is the
plain mean over the pixel's own samples.
"""
from __future__ import annotations

import math

import drjit as dr
import mitsuba as mi
import numpy as np

_WEIGHTS: dict = {}


def is_box(rfilter) -> bool:
    """Whether ``rfilter`` weights exactly a pixel's own samples, equally (Mitsuba's box)."""
    return rfilter is None or (rfilter.class_name() == "BoxFilter" and abs(rfilter.radius() - 0.5) < 1e-9)


def axis_weights(rfilter, n: int) -> np.ndarray:
    """(2R + 1, n) weights f(x) of the ``n`` samples of the pixel at offset
    dx in [-R, R] (R = ceil(radius - 1/2)) from a pixel, along one axis."""
    key = (mi.variant(), id(rfilter), rfilter.radius(), n)
    hit = _WEIGHTS.get(key)
    if hit is not None and hit[0] is rfilter:
        return hit[1]
    R = max(0, int(math.ceil(rfilter.radius() - 0.5)))
    off = np.arange(-R, R + 1)[:, None] + (np.arange(n)[None, :] + 0.5) / n - 0.5
    w = np.array(rfilter.eval(mi.Float(off.ravel().astype(np.float32))), np.float64).reshape(off.shape)
    _WEIGHTS[key] = (rfilter, w)
    return w


def resolve(target, values, rfilter):
    """Per pixel: sum of weight x value over the samples of every pixel within
    the filter's radius, over the sum of those weights (pixel-major values, as
    :meth:`raster.core.rasterize.Target.resolve`).

    The weights are separable and so is the image-edge mask, so this runs as
    two 1-D passes (rows of samples, then columns): (2R + 1) n gathers per
    pass instead of ((2R + 1) n)^2, and the weight sum is the product of the
    two axes' sums."""
    channels = [values[i] for i in range(len(values))] if dr.depth_v(values) > 1 else [values]
    dr.eval(channels)   # together: one kernel, not one per channel at its first gather
    n, W, H = target.n, target.width, target.height
    w = axis_weights(rfilter, n)
    R = (w.shape[0] - 1) // 2

    # pass 1, along x: per (pixel, sample row j) the weighted sum over the
    # samples (i, j) of the pixels px - R .. px + R of the same row
    row = dr.arange(mi.UInt32, W * H * n)
    pix = row // n
    j = row - pix * n
    py = mi.Int32(pix // W)
    px = mi.Int32(pix) - py * W

    def along_x(d):
        inside = (px + d >= 0) & (px + d < W)
        return inside, mi.UInt32(dr.select(inside, py * W + px + d, 0)) * (n * n) + j * n
    rows = _taps(channels, W * H * n, along_x, w, R, n)
    dr.eval(rows)

    # pass 2, along y: per pixel the weighted sum of the rows j of the pixels
    # py - R .. py + R of the same column
    pix = dr.arange(mi.UInt32, W * H)
    py = mi.Int32(pix // W)
    px = mi.Int32(pix) - py * W

    def along_y(d):
        inside = (py + d >= 0) & (py + d < H)
        return inside, mi.UInt32(dr.select(inside, (py + d) * W + px, 0)) * n
    out = _taps(rows, W * H, along_y, w, R, n)
    wsum = _edge_weight_sum(px, W, w, R) * _edge_weight_sum(py, H, w, R)
    inv = dr.rcp(dr.select(wsum > 0, wsum, 1.0))
    out = [o * inv for o in out]
    return type(values)(*out) if dr.depth_v(values) > 1 else out[0]


def _taps(sources, size, tap, w, R, n):
    """Per output lane, over d in [-R, R] and k < n: the sum of w[d + R, k] x
    source[base + k], where ``tap(d)`` gives (inside, base) of offset d."""
    out = [dr.zeros(mi.Float, size) for _ in sources]
    for d in range(-R, R + 1):
        inside, base = tap(d)
        for k in range(n):
            wt = float(w[d + R, k])
            if wt == 0.0:
                continue
            for c, src in enumerate(sources):
                out[c] += dr.select(inside, dr.gather(mi.Float, src, base + k, inside) * wt, 0.0)
    return out


def _edge_weight_sum(q, size, w, R):
    """Sum of the axis weights of the pixels q - R .. q + R inside [0, size)."""
    total = dr.zeros(mi.Float, dr.width(q))
    for d in range(-R, R + 1):
        total += dr.select((q + d >= 0) & (q + d < size), float(w[d + R].sum()), 0.0)
    return total
