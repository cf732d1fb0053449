"""Filtered bump maps over glossy BSDFs: the slope moments of a height map
(LEAN mapping, Olano & Baker 2010) mipmapped, so that a minified bump map
widens the specular lobe instead of sparkling.

A height map h = scale D perturbs the normal by its gradient g = scale
(dD/du, dD/dv) (Mitsuba's ``bumpmap``: the derivative of the bilinear
interpolant, chained through ``to_uv``). Per mip level k >= 1 a texel holds
the means of (g_u, g_v, g_u^2, g_v^2, g_u g_v) over the surface below it,
sampled at 2 x 2 points per texel of level 0; their linear filtering keeps
the footprint's mean slope b = E[g] and covariance E[g g^T] - b b^T
exactly. The mean slope gives the normal by Mitsuba's own construction
(dp_du' = dp_du + n (b_u - n . dp_du), likewise v, n' = dp_du' x dp_dv');
the covariance, in world slopes (divided by |dp_du|, |dp_dv|), gives the
per-axis slope variance sigma^2 = (Var_s + Var_t) / 2 that widens the lobe as
in :mod:`raster.surface.normal_filter`. Level 0 is Mitsuba's own bump-mapped BSDF:
for lambda < 1 the result is lerp(Mitsuba's value, level 1's, lambda), so
a magnified map is exactly as sharp as before.
"""
from __future__ import annotations

import drjit as dr
import mitsuba as mi
import numpy as np

from mitsuba_plugins.tangent_frame import flip_invalid, frame_around, safe_normalize

from . import texture as _texture

# channels of the moment pyramid: g_u, g_v, g_u^2, g_v^2, g_u g_v (texture space)
_MOMENTS = 5


def slope_moments(tex: _texture.Texture):
    """(flat buffer, widths, heights, offsets) of the moment levels 1, 2, ...
    of the height texture ``tex`` (gradients per unit of its own uv, before
    ``scale``). Cached on ``tex`` while its data stay the same array."""
    key = (tex.data.array.index, dr.grad_enabled(tex.data))
    hit = tex.__dict__.get("_slope_moments")
    if hit is not None and hit[0] == key:
        return hit[1]
    h, w, c = tex.data.shape
    height = tex.data.array if c == 1 else _luminance(tex.data)
    y, x = np.mgrid[0:2 * h, 0:2 * w]
    uv = mi.Point2f(((x.ravel() + 0.5) / (2 * w)).astype(np.float32),
                    ((y.ravel() + 0.5) / (2 * h)).astype(np.float32))
    gu, gv = _bilinear_gradient(height, uv, w, h, tex.wrap_mode)
    moments = [gu, gv, gu * gu, gv * gv, gu * gv]
    flat = dr.zeros(mi.Float, 4 * h * w * _MOMENTS)
    idx = dr.arange(mi.UInt32, 4 * h * w) * _MOMENTS
    for k, m in enumerate(moments):
        dr.scatter(flat, m, idx + k)
    levels = _texture.mip_pyramid(mi.TensorXf(flat, (2 * h, 2 * w, _MOMENTS)))[2:]
    if not levels:     # a 1 x 1 map has no slopes
        levels = [mi.TensorXf(dr.zeros(mi.Float, _MOMENTS), (1, 1, _MOMENTS))]
    table = lambda vals: mi.Int32(np.asarray(vals, np.int32))  # noqa: E731
    offsets = np.cumsum([0] + [dr.width(l.array) for l in levels])[:-1]
    out = (dr.concat([l.array for l in levels]) if len(levels) > 1 else levels[0].array,
           table([l.shape[1] for l in levels]), table([l.shape[0] for l in levels]), table(offsets))
    tex.__dict__["_slope_moments"] = (key, out)
    return out


def _luminance(data):
    # Rec. 709, as Mitsuba's bitmap eval_1_grad for RGB height maps
    v = dr.unravel(mi.Color3f, data.array)
    return 0.212671 * v.x + 0.715160 * v.y + 0.072169 * v.z


def _bilinear_gradient(height, uv, w, h, wrap_mode):
    """Gradient of the bilinear interpolant of ``height`` (H x W, flat) at
    ``uv``: per texel, (d/du, d/dv) of the cell's bilinear patch."""
    px, py = dr.fma(uv.x, float(w), -0.5), dr.fma(uv.y, float(h), -0.5)
    fx, fy = dr.floor(px), dr.floor(py)
    tx, ty = px - fx, py - fy
    ix, iy = mi.Int32(fx), mi.Int32(fy)
    x0, x1 = _texture.wrap(ix, w, wrap_mode), _texture.wrap(ix + 1, w, wrap_mode)
    y0, y1 = _texture.wrap(iy, h, wrap_mode), _texture.wrap(iy + 1, h, wrap_mode)
    at = lambda x, y: dr.gather(mi.Float, height, mi.UInt32(y * w + x))  # noqa: E731
    d00, d10, d01, d11 = at(x0, y0), at(x1, y0), at(x0, y1), at(x1, y1)
    gu = dr.lerp(d10 - d00, d11 - d01, ty) * float(w)
    gv = dr.lerp(d01 - d00, d11 - d10, tx) * float(h)
    return gu, gv


class BumpSlopes:
    """The filtered normal of a height-mode bump map (``bumpmap`` or
    ``relief_bumpmap``) of one part."""

    def __init__(self, tex: _texture.Texture, scale):
        self.tex = tex
        self.scale = scale

    def frame(self, gb, si, active, flip: bool):
        """(perturbed frame in the local shading frame, slope variance, weight
        of Mitsuba's own (level 0) value)."""
        buffer, widths, heights, offsets = slope_moments(self.tex)
        q = dr.width(widths)        # levels 1 .. q
        lam = self.tex.lod(gb.duv_dx, gb.duv_dy)
        d = dr.clip(lam, 0.0, float(q))
        own = dr.maximum(1.0 - d, 0.0)         # lambda < 1: blend with level 0 (Mitsuba's)
        d = dr.maximum(d, 1.0)
        d1 = mi.UInt32(dr.floor(d))
        d2 = dr.minimum(d1 + 1, q)
        tau = d - mi.Float(d1)
        uv = self.tex.transform_uv(gb.uv)

        def level(k):
            w, h, o = (dr.gather(mi.Int32, v, k - 1) for v in (widths, heights, offsets))
            return _texture.lookup(buffer, uv, w, h, _MOMENTS, "bilinear", self.tex.wrap_mode, o, active)

        m = [dr.lerp(a, b, tau) for a, b in zip(level(d1), level(d2))]
        bu, bv, cu, cv, cuv = self._to_surface_uv(m)
        n0 = si.sh_frame.n
        # Blinn 1978 with the mean slope, as Mitsuba's bumpmap builds its normal
        dp_du = dr.fma(n0, bu - dr.dot(n0, si.dp_du), si.dp_du)
        dp_dv = dr.fma(n0, bv - dr.dot(n0, si.dp_dv), si.dp_dv)
        n = safe_normalize(dr.cross(dp_du, dp_dv), n0)
        n = si.to_local(dr.select(dr.dot(si.n, n) < 0.0, -n, n))
        if flip:
            n = flip_invalid(n, si.wi)
        inv_a2 = dr.rcp(dr.maximum(dr.squared_norm(si.dp_du), 1e-20))
        inv_b2 = dr.rcp(dr.maximum(dr.squared_norm(si.dp_dv), 1e-20))
        var = 0.5 * (dr.maximum(cu - bu * bu, 0.0) * inv_a2 + dr.maximum(cv - bv * bv, 0.0) * inv_b2)
        return frame_around(n, mi.Vector3f(1.0, 0.0, 0.0)), var, own

    def _to_surface_uv(self, m):
        """Moments in the mesh's uv (chain rule through ``to_uv``: g = J^T g_tex),
        times ``scale``."""
        gu, gv, guu, gvv, guv = m
        # a copy: Dr.Jit 1.5 widens a literal 0 in place when it multiplies a
        # wider array, and this is the plugin's own parameter (scale=0 made it
        # a per-lane array and broke Mitsuba's next call of the plugin)
        s = type(self.scale)(self.scale) if dr.is_array_v(self.scale) else self.scale
        if self.tex.to_uv is None:
            return s * gu, s * gv, s * s * guu, s * s * gvv, s * s * guv
        J = self.tex.to_uv.matrix
        a, b, c, d = float(J[0, 0]), float(J[0, 1]), float(J[1, 0]), float(J[1, 1])
        # d/du = a d/du' + c d/dv', d/dv = b d/du' + d d/dv'
        bu, bv = a * gu + c * gv, b * gu + d * gv
        cu = a * a * guu + 2 * a * c * guv + c * c * gvv
        cv = b * b * guu + 2 * b * d * guv + d * d * gvv
        cuv = a * b * guu + (a * d + b * c) * guv + c * d * gvv
        return s * bu, s * bv, s * s * cu, s * s * cv, s * s * cuv
