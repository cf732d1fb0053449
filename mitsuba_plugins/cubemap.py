"""``relief_cubemap``: cube-map environment emitter (Mitsuba has none).

.. pluginparameters::

 * - filename
   - |string|
   - A horizontal-cross image (4N x 3N) holding the six faces (layout below).
 * - bitmap
   - ``mi.Bitmap``
   - The cross image itself, instead of ``filename`` (from Python dicts).
 * - px, nx, py, ny, pz, nz
   - |string| or ``mi.Bitmap``
   - The six faces +X, -X, +Y, -Y, +Z, -Z as separate square images of one
     size, instead of a cross.
 * - scale
   - |float|
   - Factor on the radiance. (Default: 1.0) |exposed|, |differentiable|
 * - to_world
   - |transform|
   - Emitter-to-world rotation (orthogonal; give ``rotate`` a unit axis).
     (Default: identity) |exposed|
 * - data
   - |tensor|
   - (traverse only) the faces, shape (6, N, N, C), in the order px, nx, py,
     ny, pz, nz. |exposed|, |differentiable|, |discontinuous|

Lookup: the world direction is taken into the emitter's frame
(d = to_world^-1 r); its face and (s, t) follow OpenGL's cube-map table
(see :mod:`mitsuba_plugins.envmap_convert` for the table, the face
orientation and the cross layout). Texel (i, j) of a face covers
s in [j, j+1]/N, t in [i, i+1]/N. Radiance is bilinear between texel centres
and continuous across face edges and cube corners: each face is stored with
a one-texel border copied from the neighbouring faces (the texel that touches
the shared edge at the same place; at a corner the mean of the three corner
texels). This costs four gathers per lookup like any bilinear fetch, unlike
direction-space filtering, which would need up to three faces per lookup;
along an edge both faces then blend the same two texels with the same
weights, so the seam vanishes exactly.

Sampling: a texel is drawn with probability proportional to its mean
luminance under the bilinear filter (the 3 x 3 stencil [1, 6, 1]/8 x
[1, 6, 1]/8 of the bordered face, so it is positive wherever the radiance
is) times its solid angle, then a point uniformly in (s, t) within it; in
solid angle pdf = P_texel N^2 (1 + a^2 + b^2)^(3/2) / 4 with
a = 2s - 1, b = 2t - 1.

Reflection lookups: ``emitter.eval(si)`` with ``si.wi = -r`` returns the
radiance arriving from world direction r, vectorised over lanes; only
``si.wi`` (and ``si.wavelengths`` in spectral variants) is read.
"""
from __future__ import annotations

import drjit as dr
import mitsuba as mi
import numpy as np

from ._props import fail, load_bitmap, number
from ._registry import plugin
from ._setup import ReliefError
from . import _infinite as inf
from ._any_variant import emitter_ptr, fetch, flat_types, float_param, float_value, zeros
from . import envmap_convert as ec
from .envmap import _spectral_bilinear

NAME = "relief_cubemap"


def read_faces(props: mi.Properties) -> np.ndarray:
    """Faces (6, N, N, 3) linear RGB from a cross (``filename`` / ``bitmap``)
    or six faces (``px`` ... ``nz``), with errors naming the parameter."""
    given = [k for k in ec.FACES if k in props]
    cross = [k for k in ("filename", "bitmap") if k in props]
    if given and cross:
        raise ReliefError(f"{NAME}: parameters {cross + given}: give a cross image "
                          "('filename' or 'bitmap') or six faces (px, nx, py, ny, pz, nz), not both")
    if cross:
        return ec.cross_to_faces(inf.read_image(props, NAME), f"{NAME}: parameter '{cross[0]}'")
    if not given:
        raise ReliefError(f"{NAME}: parameter 'filename' (a horizontal-cross image) or the six faces "
                          "px, nx, py, ny, pz, nz is required")
    missing = [k for k in ec.FACES if k not in props]
    if missing:
        raise fail(NAME, missing[0], "all six faces px, nx, py, ny, pz, nz", f"missing {missing}")
    faces = []
    for k in ec.FACES:
        v = props[k]
        if not isinstance(v, (mi.Bitmap, str)):
            raise fail(NAME, k, "a file name string or an mi.Bitmap", v, typed=True)
        bmp = v if isinstance(v, mi.Bitmap) else load_bitmap(v, NAME, k)
        img = inf.bitmap_to_rgb(bmp, NAME, k)
        if img.shape[0] != img.shape[1]:
            raise fail(NAME, k, "a square face image", f"{img.shape[1]} x {img.shape[0]} pixels")
        if faces and img.shape != faces[0].shape:
            raise fail(NAME, k, f"the size of face px ({faces[0].shape[1]} x {faces[0].shape[0]})",
                       f"{img.shape[1]} x {img.shape[0]} pixels")
        faces.append(img)
    return np.stack(faces)


def filtered_luminance(padded_lum: np.ndarray) -> np.ndarray:
    """Mean of the bilinear interpolant over each texel (6, N, N), from the
    bordered luminance (6, N + 2, N + 2): stencil [1, 6, 1] / 8 per axis."""
    k = np.array([0.125, 0.75, 0.125])
    p = padded_lum.astype(np.float64)
    rows = k[0] * p[:, :-2] + k[1] * p[:, 1:-1] + k[2] * p[:, 2:]
    return k[0] * rows[:, :, :-2] + k[1] * rows[:, :, 1:-1] + k[2] * rows[:, :, 2:]


@plugin("emitter", NAME)
def _build():
    class ReliefCubemap(mi.Emitter):
        __doc__ = __doc__

        def __init__(self, props: mi.Properties):
            super().__init__(props)
            faces = read_faces(props)
            self.m_filename = props["filename"] if "filename" in props else None
            self.m_data = mi.TensorXf(np.ascontiguousarray(inf.encode_pixels(faces)))
            self.m_scale = float_param(number(props, "scale", 1.0, NAME))
            self.m_to_world = mi.AffineTransform4f(self.world_transform())
            self.m_d65 = mi.Texture.D65(1.0)
            self.m_flags = mi.EmitterFlags.Infinite | mi.EmitterFlags.SpatiallyVarying
            self._relief_sphere = inf.SceneSphere(NAME)
            self._rebuild()

        # -- state --------------------------------------------------------
        def _rebuild(self):
            shape = tuple(self.m_data.shape)
            c = inf.pixel_width()
            if len(shape) != 4 or shape[0] != 6 or shape[1] != shape[2] or shape[1] < 1 or shape[3] != c:
                raise ReliefError(f"{NAME}: parameter 'data': expected a tensor of shape (6, N, N, {c}), got {shape}")
            n = shape[1]
            self.m_n = n
            src, w = ec.border_sources(n)
            flat_t, index_t = flat_types()
            # Flat (6 (N+2)^2 * C) texels, gathered per lookup; built by a
            # gather so that gradients reach the exposed faces.
            channel = np.arange(c, dtype=np.uint32)
            padded = flat_t(np.zeros(len(src[0]) * c, np.float32))
            for k in range(3):
                # unused slots (weight 0) hold -1: read texel 0 there
                idx = (np.maximum(src[k], 0).astype(np.uint32)[:, None] * c + channel[None, :]).reshape(-1)
                wk = flat_t(np.repeat(np.asarray(w[k], np.float32), c))
                padded = padded + wk * dr.gather(flat_t, self.m_data.array, index_t(idx))
            self.m_padded = padded
            host = np.array(dr.detach(self.m_padded), np.float32).reshape(6, n + 2, n + 2, c)
            lum = np.maximum(filtered_luminance(inf.texel_luminance(host)), 0.0)
            omega = ec.texel_solid_angles(n)[None]
            weights = (lum * omega).reshape(6 * n, n).astype(np.float32)
            if not weights.sum() > 0:
                weights = np.broadcast_to(omega, (6, n, n)).reshape(6 * n, n).astype(np.float32)
            self.m_distr = mi.DiscreteDistribution2D(np.ascontiguousarray(weights))
            self.m_pmf = flat_t((weights / weights.astype(np.float64).sum()).reshape(-1).astype(np.float32))

        def traverse(self, callback):
            super().traverse(callback)
            inf.traverse_infinite(self, callback)

        def parameters_changed(self, keys):
            inf.infinite_parameters_changed(self, keys)
            super().parameters_changed(keys)

        # -- geometry -----------------------------------------------------
        @staticmethod
        def _face_st(d):
            """GL table: face index, s, t of a local direction (any length)."""
            return ec.cube_face(d)

        @staticmethod
        def _st_direction(face, s, t):
            """Local unit direction of a face point, and a, b = 2s - 1, 2t - 1."""
            return ec.cube_direction(face, s, t), dr.fma(s, 2.0, -1.0), dr.fma(t, 2.0, -1.0)

        # -- radiance -----------------------------------------------------
        def _lookup(self, face, s, t, wavelengths, active, include_whitepoint=True):
            n = self.m_n
            m = n + 2
            x = dr.fma(dr.clip(s, 0.0, 1.0), float(n), 0.5)
            y = dr.fma(dr.clip(t, 0.0, 1.0), float(n), 0.5)
            x0 = dr.minimum(mi.UInt32(dr.floor(x)), n)
            y0 = dr.minimum(mi.UInt32(dr.floor(y)), n)
            fx, fy = x - mi.Float(x0), y - mi.Float(y0)
            i00 = (face * m + y0) * m + x0
            c = inf.pixel_width()
            arr_t = mi.Vector4f if c == 4 else mi.Vector3f
            v00 = fetch(arr_t, self.m_padded, i00, active)
            v01 = fetch(arr_t, self.m_padded, i00 + 1, active)
            v10 = fetch(arr_t, self.m_padded, i00 + m, active)
            v11 = fetch(arr_t, self.m_padded, i00 + m + 1, active)
            if mi.is_spectral:
                return _spectral_bilinear((v00, v01, v10, v11), mi.Point2f(fx, fy), wavelengths, active,
                                          float_value(self.m_scale), self.m_d65 if include_whitepoint else None)
            v = dr.lerp(dr.lerp(v00, v01, fx), dr.lerp(v10, v11, fx), fy)
            if mi.is_monochromatic:
                return mi.UnpolarizedSpectrum(v.x) * float_value(self.m_scale)
            return mi.UnpolarizedSpectrum(v.x, v.y, v.z) * float_value(self.m_scale)

        def _eval_dir(self, d_local, wavelengths, active, include_whitepoint=True):
            face, s, t = self._face_st(d_local)
            return self._lookup(face, s, t, wavelengths, active, include_whitepoint)

        def eval(self, si, active=True):
            return inf.depolarized(self._eval_dir(self.m_to_world.inverse() @ (-si.wi), si.wavelengths, active))

        def eval_direction(self, it, ds, active=True):
            return inf.as_spectrum(self._eval_dir(self.m_to_world.inverse() @ ds.d, it.wavelengths, active))

        # -- sampling -----------------------------------------------------
        def _sample_local(self, sample, active):
            n = self.m_n
            idx, pmf, rem = self.m_distr.sample(sample, active)
            face = idx.y // n
            i = idx.y - face * n
            s = (mi.Float(idx.x) + rem.x) / n
            t = (mi.Float(i) + rem.y) / n
            d, a, b = self._st_direction(face, s, t)
            pdf = self._pdf_from(pmf, a, b)
            return face, s, t, d, dr.select(active & (pmf > 0), pdf, 0.0)

        def _pdf_from(self, pmf, a, b):
            # Uniform in (s, t) within the texel: dA_st / domega = (1 + a^2 + b^2)^(3/2) / 4.
            r2 = 1.0 + dr.square(a) + dr.square(b)
            return pmf * (self.m_n * self.m_n * 0.25) * r2 * dr.sqrt(r2)

        def sample_direction(self, it, sample, active=True):
            sph = self._relief_sphere
            known = sph.refresh(self)
            face, s, t, d, pdf = self._sample_local(sample, active)
            active = active & (pdf > 0.0)
            if known:
                radius = dr.maximum(sph.radius, dr.norm(it.p - sph.center))
            else:
                radius = dr.maximum(inf.FAR_RADIUS, dr.norm(it.p))
            dist = 2.0 * radius
            d = dr.normalize(self.m_to_world @ d)
            ds = zeros(mi.DirectionSample3f)
            ds.p = it.p + d * dist
            ds.n = -d
            ds.uv = mi.Point2f(s, t)
            ds.time = it.time
            ds.pdf = dr.select(active, pdf, 0.0)
            ds.delta = mi.Bool(False)
            ds.emitter = emitter_ptr(self)
            ds.d = d
            ds.dist = dist
            weight = inf.depolarized(self._lookup(face, s, t, it.wavelengths, active)) / ds.pdf
            return ds, dr.select(active, weight, 0.0)

        def pdf_direction(self, it, ds, active=True):
            d = self.m_to_world.inverse() @ ds.d
            face, s, t = self._face_st(d)
            n = self.m_n
            j = dr.minimum(mi.UInt32(dr.maximum(s, 0.0) * n), n - 1)
            i = dr.minimum(mi.UInt32(dr.maximum(t, 0.0) * n), n - 1)
            pmf = fetch(mi.Float, self.m_pmf, (face * n + i) * n + j, active)
            return dr.select(active, self._pdf_from(pmf, dr.fma(s, 2.0, -1.0), dr.fma(t, 2.0, -1.0)), 0.0)

        def sample_ray(self, time, wavelength_sample, sample2, sample3, active=True):
            sph = self._relief_sphere
            sph.refresh(self)
            face, s, t, d, pdf = self._sample_local(sample3, active)
            active = active & (pdf > 0.0)
            d_global = -dr.normalize(self.m_to_world @ d)
            origin = sph.ray_origin(d_global, sample2)
            si = dr.zeros(mi.SurfaceInteraction3f)
            si.time = time
            si.p = origin
            si.uv = mi.Point2f(s, t)
            wavelengths, wweight = self.m_d65.sample_spectrum(si, inf.sample_shifted(wavelength_sample), active)
            weight = inf.as_spectrum(wweight * self._lookup(face, s, t, wavelengths, active, False))
            ray = mi.Ray3f(origin, d_global, time, wavelengths)
            weight = weight * (dr.pi * dr.square(sph.radius) / pdf)
            return ray, dr.select(active, weight, 0.0)

        def sample_wavelengths(self, si, sample, active=True):
            wavelengths, weight = self.m_d65.sample_spectrum(si, inf.sample_shifted(sample), active)
            # Radiance arriving along -si.wi (a cube map has no single uv chart).
            d = self.m_to_world.inverse() @ (-si.wi)
            return wavelengths, inf.as_spectrum(weight * self._eval_dir(d, wavelengths, active, False))

        def sample_position(self, time, sample, active=True):
            return dr.zeros(mi.PositionSample3f), dr.nan

        def pdf_position(self, ps, active=True):
            return mi.Float(0.0)

        def bbox(self):
            return mi.ScalarBoundingBox3f()

        def to_string(self):
            src = f'  filename = "{self.m_filename}",\n' if self.m_filename else ""
            return f"ReliefCubemap[\n{src}  face_size = {self.m_n},\n  scale = {float_value(self.m_scale)}\n]"

    return ReliefCubemap
