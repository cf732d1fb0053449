"""``relief_envmap``: latitude-longitude (spherical) environment map emitter,
importance-sampled, with the built-in ``envmap``'s conventions (Mitsuba 3.9.1).

.. pluginparameters::

 * - filename
   - |string|
   - Radiance image in latitude-longitude format (any format Mitsuba reads).
 * - bitmap
   - ``mi.Bitmap``
   - The image itself, instead of ``filename`` (from Python dicts).
 * - scale
   - |float|
   - Factor on the radiance. (Default: 1.0) |exposed|, |differentiable|
 * - to_world
   - |transform|
   - Emitter-to-world rotation. (Default: identity) |exposed|. As with the
     built-in, it must be orthogonal: ``ScalarTransform4f().rotate(axis, deg)``
     does not normalise ``axis``, so pass a unit axis.
 * - mis_compensation
   - |bool|
   - Subtract the mean luminance from the sampling density (Karlik et al.
     2019), as the built-in. (Default: false)
 * - data
   - |tensor|
   - (traverse only) texels, shape (H, W + 2, C): the W columns of the image
     between two halo columns (copies of the opposite edge), as the built-in.
     |exposed|, |differentiable|, |discontinuous|

Mapping (the built-in's): a local direction d = to_world^-1 (world direction)
has u = atan2(d.x, -d.z) / 2pi, v = acos(d.y) / pi; +Y is the top row and
u = 0.5 is +Z. Columns are texel-centred and wrap around; rows are
vertex-centred (row = v (H - 1)), so the top and bottom rows sit on the
poles. Radiance is bilinear in (u, v).

Sampling: density proportional to the bilinear interpolant of luminance x
sin(theta) on the grid of texel centres (``mi.Hierarchical2D0``); in solid
angle pdf = p(u, v) / (2 pi^2 sin theta).

For a reflection lookup (e.g. from a rasterizer): ``emitter.eval(si)`` with
``si.wi = -r`` (r: the world-space reflected direction, any number of lanes)
returns the radiance arriving from r; only ``si.wi`` (and ``si.wavelengths``
in spectral variants) is read. The scene's bounding sphere is found as
described in :mod:`mitsuba_plugins._infinite`.
"""
from __future__ import annotations

import drjit as dr
import mitsuba as mi
import numpy as np

from ._registry import plugin
from ._setup import ReliefError
from . import _infinite as inf
from ._any_variant import EPSILON, emitter_ptr, flat_types, float_param, float_value, zeros
from ._props import boolean, number
from ._infinite import attach_scene  # noqa: F401  (public: mitsuba_plugins.envmap.attach_scene)

NAME = "relief_envmap"


def direction_to_uv(d):
    """Lat-long coordinates of a local direction (built-in convention)."""
    return mi.Point2f(dr.atan2(d.x, -d.z) * inf.INV_2PI_F, dr.safe_acos(d.y) * inf.INV_PI_F)


def uv_to_direction(uv):
    """Local direction of lat-long coordinates and 1 / sin(theta)."""
    theta = uv.y * inf.PI_F
    phi = uv.x * (inf.PI_F * 2)
    sin_t, cos_t = dr.sincos(theta)
    sin_p, cos_p = dr.sincos(phi)
    inv_sin = dr.rcp(dr.maximum(sin_t, EPSILON))
    return mi.Vector3f(sin_p * sin_t, cos_t, -cos_p * sin_t), inv_sin


def halo_index(h: int, w: int, c: int) -> np.ndarray:
    """Flat indices that rebuild an (H, W + 2, C) tensor from its real columns:
    column 0 copies column W, column W + 1 copies column 1."""
    src = np.arange(w + 2)
    src[0], src[-1] = w, 1
    idx = (np.arange(h)[:, None, None] * (w + 2) + src[None, :, None]) * c + np.arange(c)[None, None, :]
    return idx.reshape(-1).astype(np.uint32)


def sampling_luminance(data: np.ndarray, mis_compensation: bool) -> np.ndarray:
    """The (H, W + 1) importance grid: luminance of real columns 0..W-1 and
    again column 0, times sin(theta) of the row (vertex-centred rows)."""
    h, sw = data.shape[:2]
    lum = inf.texel_luminance(data[:, 1:sw]).astype(np.float32)
    offset = np.float32(0.0)
    if mis_compensation:
        real = lum[:, :-1]
        mean = np.float32(real.astype(np.float64).mean())
        if not (mean - real.min() <= np.float32(0.01) * mean):   # skip near-constant maps
            offset = mean
    theta_scale = np.float32(1.0) / np.float32(h - 1) * inf.PI_F
    sin_t = np.sin((np.arange(h, dtype=np.float32) * theta_scale).astype(np.float32)).astype(np.float32)
    return np.ascontiguousarray((np.maximum(lum - offset, np.float32(0)) * sin_t[:, None]).astype(np.float32))


@plugin("emitter", NAME)
def _build():
    class ReliefEnvmap(mi.Emitter):
        __doc__ = __doc__

        def __init__(self, props: mi.Properties):
            super().__init__(props)
            rgb = inf.read_image(props, NAME)
            # Like the built-in: at least 2 x 3 texels, by repeating the last column/row.
            h, w = rgb.shape[:2]
            if w < 2 or h < 3:
                rgb = np.pad(rgb, ((0, max(0, 3 - h)), (0, max(0, 2 - w)), (0, 0)), mode="edge")
            self.m_filename = props["filename"] if "filename" in props else None
            enc = inf.encode_pixels(rgb)
            h, w, c = enc.shape
            store = np.empty((h, w + 2, c), np.float32)
            store[:, 1:w + 1] = enc
            store[:, 0], store[:, w + 1] = enc[:, w - 1], enc[:, 0]
            self.m_data = mi.TensorXf(store)
            self.m_scale = float_param(number(props, "scale", 1.0, NAME))
            self.m_mis = boolean(props, "mis_compensation", False, NAME)
            self.m_to_world = mi.AffineTransform4f(self.world_transform())
            self.m_d65 = mi.Texture.D65(1.0)
            self.m_flags = mi.EmitterFlags.Infinite | mi.EmitterFlags.SpatiallyVarying
            self._relief_sphere = inf.SceneSphere(NAME)
            self._rebuild()

        # -- state --------------------------------------------------------
        def _rebuild(self):
            shape = tuple(self.m_data.shape)
            c = inf.pixel_width()
            if len(shape) == 3 and shape[2] != c:
                # The built-in's wording, which code written for it matches.
                raise ReliefError(f"{NAME}: parameter 'data': Environment map data has {shape[2]} "
                                  f"channels, expected {c} (shape (H, W + 2, {c}), got {shape})")
            if len(shape) != 3 or shape[1] < 3 or shape[0] < 3:
                raise ReliefError(f"{NAME}: parameter 'data': expected a tensor of shape (H, W + 2, "
                                  f"{inf.pixel_width()}) with H >= 3, W >= 1, got {shape}")
            h, sw, c = shape
            w = sw - 2
            self.m_res = (w, h)
            # Refresh the halo from the real columns in a copy (the exposed
            # tensor stays as set); the gather routes halo gradients back to
            # the real columns.
            flat_t, index_t = flat_types()
            idx = index_t(halo_index(h, w, c))
            corrected = dr.gather(flat_t, self.m_data.array, idx)
            tensor = mi.TensorXf(corrected, (h, sw, c))
            self.m_tex = mi.Texture2f(tensor, use_accel=True, migrate=True,
                                      filter_mode=dr.FilterMode.Linear, wrap_mode=dr.WrapMode.Clamp)
            host = np.array(dr.detach(corrected), np.float32).reshape(h, sw, c)
            self.m_warp = mi.Hierarchical2D0(sampling_luminance(host, self.m_mis))
            self.m_half_texel = float(np.float32(0.5) / np.float32(w))

        def traverse(self, callback):
            super().traverse(callback)
            inf.traverse_infinite(self, callback)

        def parameters_changed(self, keys):
            inf.infinite_parameters_changed(self, keys)
            super().parameters_changed(keys)

        # -- radiance -----------------------------------------------------
        def _eval_uv(self, uv, wavelengths, active, include_whitepoint=True):
            w, h = self.m_res
            u = uv.x - dr.floor(uv.x)
            v = dr.clip(uv.y, 0.0, 1.0)
            # Texel-centred u over the W real columns (one halo column on the
            # left), vertex-centred v over the H rows, in texture coordinates.
            pos = mi.Point2f(dr.fma(u, float(w), 1.0) / float(w + 2),
                             dr.fma(v, float(h - 1), 0.5) / float(h))
            if not mi.is_spectral:
                val = self.m_tex.eval(pos, active)
                if mi.is_monochromatic:
                    return mi.UnpolarizedSpectrum(val[0]) * float_value(self.m_scale)
                return mi.UnpolarizedSpectrum(val[0], val[1], val[2]) * float_value(self.m_scale)
            corners = self.m_tex.eval_fetch(pos, active)
            pos_f = dr.fma(pos, mi.Point2f(w + 2.0, float(h)), -0.5)
            w1 = pos_f - dr.floor(pos_f)
            return _spectral_bilinear(corners, w1, wavelengths, active, float_value(self.m_scale),
                                      self.m_d65 if include_whitepoint else None)

        def eval(self, si, active=True):
            v = self.m_to_world.inverse() @ (-si.wi)
            return inf.depolarized(self._eval_uv(direction_to_uv(v), si.wavelengths, active))

        def eval_direction(self, it, ds, active=True):
            return inf.as_spectrum(self._eval_uv(ds.uv, it.wavelengths, active))

        # -- sampling -----------------------------------------------------
        def sample_direction(self, it, sample, active=True):
            sph = self._relief_sphere
            known = sph.refresh(self)
            uv, pdf = self.m_warp.sample(sample, active=active)
            uv = mi.Point2f(uv.x + self.m_half_texel, uv.y)
            active = active & (pdf > 0.0)
            d, inv_sin = uv_to_direction(uv)
            if known:
                radius = dr.maximum(sph.radius, dr.norm(it.p - sph.center))
            else:
                radius = dr.maximum(inf.FAR_RADIUS, dr.norm(it.p))
            dist = 2.0 * radius
            d = self.m_to_world @ d
            ds = zeros(mi.DirectionSample3f)
            ds.p = it.p + d * dist
            ds.n = -d
            ds.uv = uv
            ds.time = it.time
            ds.pdf = dr.select(active, pdf * inv_sin * inf.INV_2PI2_F, 0.0)
            ds.delta = mi.Bool(False)
            ds.emitter = emitter_ptr(self)
            ds.d = d
            ds.dist = dist
            weight = inf.depolarized(self._eval_uv(uv, it.wavelengths, active)) / ds.pdf
            return ds, dr.select(active, weight, 0.0)

        def pdf_direction(self, it, ds, active=True):
            d = self.m_to_world.inverse() @ ds.d
            uv = direction_to_uv(d)
            uv = mi.Point2f(uv.x - self.m_half_texel, uv.y)
            uv = uv - dr.floor(uv)
            inv_sin = dr.rsqrt(dr.maximum(dr.square(d.x) + dr.square(d.z),
                                          dr.square(EPSILON)))
            return self.m_warp.eval(uv) * inv_sin * inf.INV_2PI2_F

        def sample_ray(self, time, wavelength_sample, sample2, sample3, active=True):
            sph = self._relief_sphere
            sph.refresh(self)
            uv, pdf = self.m_warp.sample(sample3, active=active)
            uv = mi.Point2f(uv.x + self.m_half_texel, uv.y)
            active = active & (pdf > 0.0)
            d, inv_sin = uv_to_direction(uv)
            pdf = pdf * (inv_sin * inf.INV_2PI_F * inf.INV_PI_F)
            d_global = self.m_to_world @ -d
            origin = sph.ray_origin(d_global, sample2)
            si = dr.zeros(mi.SurfaceInteraction3f)
            si.t = 0.0
            si.time = time
            si.p = origin
            si.uv = uv
            wavelengths, weight = self.sample_wavelengths(si, wavelength_sample, active)
            ray = mi.Ray3f(origin, d_global, time, wavelengths)
            weight = weight * (dr.pi * dr.square(sph.radius) / pdf)
            return ray, dr.select(active, weight, 0.0)

        def sample_wavelengths(self, si, sample, active=True):
            wavelengths, weight = self.m_d65.sample_spectrum(si, inf.sample_shifted(sample), active)
            return wavelengths, inf.as_spectrum(weight * self._eval_uv(si.uv, wavelengths, active, False))

        def sample_position(self, time, sample, active=True):
            return dr.zeros(mi.PositionSample3f), dr.nan

        def pdf_position(self, ps, active=True):
            return mi.Float(0.0)

        def bbox(self):
            return mi.ScalarBoundingBox3f()

        def to_string(self):
            w, h = self.m_res
            src = f'  filename = "{self.m_filename}",\n' if self.m_filename else ""
            return f"ReliefEnvmap[\n{src}  res = [{w}, {h}],\n  scale = {float_value(self.m_scale)}\n]"

    return ReliefEnvmap


def _spectral_bilinear(corners, w1, wavelengths, active, scale, d65):
    """Spectral variants: evaluate the sRGB model at the four corners, then
    interpolate (the model is not linear in its coefficients)."""
    w0 = 1.0 - w1
    spec, fac = [], []
    for c in corners:
        spec.append(mi.srgb_model_eval(mi.Vector3f(c[0], c[1], c[2]), wavelengths))
        fac.append(c[3])
    s0 = dr.fma(w0.x, spec[0], w1.x * spec[1])
    s1 = dr.fma(w0.x, spec[2], w1.x * spec[3])
    f0 = dr.fma(w0.x, fac[0], w1.x * fac[1])
    f1 = dr.fma(w0.x, fac[2], w1.x * fac[3])
    s = dr.fma(w0.y, s0, w1.y * s1)
    f = dr.fma(w0.y, f0, w1.y * f1)
    result = mi.UnpolarizedSpectrum(s * f * scale)
    if d65 is not None:
        si = dr.zeros(mi.SurfaceInteraction3f)
        si.wavelengths = wavelengths
        result = result * d65.eval(si, active)
    return result
