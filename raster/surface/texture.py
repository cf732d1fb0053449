"""2D texture lookups with Mitsuba's conventions: bilinear/nearest with
``repeat``/``mirror``/``clamp`` wrapping, and trilinear (mipmapped) lookups.

Texel conventions (those of Mitsuba's ``bitmap`` texture, i.e. of
``dr.Texture2f``): the data is a tensor of shape (H, W, C), row 0 is v = 0,
column 0 is u = 0; texel (i, j) has its centre at ((i + 0.5)/W, (j + 0.5)/H).
Bilinear lookups read the 4 texels around ``uv * res - 0.5``, nearest lookups
the texel ``floor(uv * res)``; integer texel coordinates outside the image are
wrapped per axis.  A ``to_uv`` transform is applied to ``uv`` first, as
Mitsuba does.  On the LLVM backend the result equals
``bitmap_texture.eval(si)`` to the last bit (same fused multiply-adds in the
same order); CUDA variants' Mitsuba textures use hardware texture units by
default (8-bit fractional weights), which this pure-arithmetic version does
not imitate.

Mipmapping follows the OpenGL 4.6 specification (section 8.14): the mip
pyramid halves each axis per level (``max(1, floor(n/2))``) with a box filter
(exact 2x2 means for even sizes, area-weighted boxes covering 2 to 3 texels for
odd sizes, so each level keeps the mean of the level below), the level of
detail is ``lambda = log2(rho)`` with ``rho`` the larger texel-space length of
the two screen-space uv derivatives, and LINEAR_MIPMAP_LINEAR blends the two
levels around ``lambda`` (``bilinear``) or NEAREST_MIPMAP_LINEAR (``nearest``).

Everything is differentiable through Dr.Jit AD w.r.t. the texel values (and
uv); no Python loop runs over texels or lookups.
"""
from __future__ import annotations

import math
import re

import drjit as dr
import mitsuba as mi
import numpy as np

from mitsuba_plugins import ReliefError

FILTER_TYPES = ("bilinear", "nearest")
WRAP_MODES = ("repeat", "mirror", "clamp")


# --------------------------------------------------------------------------
# Pure functions on flat texel buffers
# --------------------------------------------------------------------------

def wrap(pos, res, wrap_mode: str):
    """Wrap integer texel coordinates ``pos`` (mi.Int32) into [0, res).

    ``res`` is a Python int or an mi.Int32 per lane.  Same integer
    arithmetic as Dr.Jit's ``tex_wrap``: a Euclidean modulo for ``repeat``,
    reflected every other period for ``mirror`` (edge texels repeated), a clip
    for ``clamp``."""
    Int32 = mi.Int32
    if wrap_mode == "clamp":
        return dr.clip(pos, 0, res - 1)
    if not isinstance(res, int):
        # A per-lane size gathered under a mask (or in a packet's unused tail
        # lanes) is 0 there, and an integer division by 0 kills the process
        # on the LLVM backend (SIGFPE), whatever the lane's mask says.
        res = dr.maximum(res, 1)
    neg = pos < 0
    div = dr.select(neg, pos + 1, pos) // res
    mod = pos - div * res
    mod = dr.select(mod < 0, mod + res, mod)
    if wrap_mode == "mirror":
        even = (div & 1) == Int32(0)
        mod = dr.select(even ^ neg, mod, res - 1 - mod)
    return mod


def _gather_texel(buffer, offset, x, y, width, channels, active):
    if channels in (2, 3, 4):
        # One packet gather per texel (offsets are multiples of `channels`).
        vec = {2: mi.Vector2f, 3: mi.Vector3f, 4: mi.Vector4f}[channels]
        texel = mi.UInt32(offset // channels + y * width + x)
        v = dr.gather(vec, buffer, texel, active)
        return [v[c] for c in range(channels)]
    idx = mi.UInt32(offset + (y * width + x) * channels)
    return [dr.gather(mi.Float, buffer, idx + c, active) for c in range(channels)]


def lookup(buffer, uv, width, height, channels: int, filter_type: str = "bilinear",
           wrap_mode: str = "repeat", offset=0, active=True) -> list:
    """Texture lookup in one level stored row-major (H, W, C) in ``buffer``
    (mi.Float) starting at ``offset``.

    ``width``/``height``/``offset`` are Python ints or per-lane mi.Int32 (the
    mip pyramid uses the latter).  Returns a list of ``channels`` mi.Float.
    The arithmetic is Dr.Jit's ``tex_eval``: ``pos = fma(uv, res, -0.5)``,
    weights ``w1 = pos - floor(pos)``, corners accumulated by ``fma`` in the
    order (0,0), (1,0), (0,1), (1,1)."""
    Float, Int32 = mi.Float, mi.Int32
    wf, hf = Float(width), Float(height)
    if filter_type == "nearest":
        x = wrap(Int32(dr.floor(uv.x * wf)), width, wrap_mode)
        y = wrap(Int32(dr.floor(uv.y * hf)), height, wrap_mode)
        return _gather_texel(buffer, offset, x, y, width, channels, active)
    if filter_type != "bilinear":
        raise ReliefError(f"raster.surface.texture: parameter 'filter_type': expected one of "
                          f"{FILTER_TYPES}, got {filter_type!r}")
    px = dr.fma(uv.x, wf, -0.5)
    py = dr.fma(uv.y, hf, -0.5)
    ix, iy = Int32(dr.floor(px)), Int32(dr.floor(py))
    wx1 = px - Float(ix)
    wy1 = py - Float(iy)
    wx0, wy0 = 1.0 - wx1, 1.0 - wy1
    x0, x1 = wrap(ix, width, wrap_mode), wrap(ix + 1, width, wrap_mode)
    y0, y1 = wrap(iy, height, wrap_mode), wrap(iy + 1, height, wrap_mode)
    out = [Float(0.0) for _ in range(channels)]
    for x, y, w in ((x0, y0, wx0 * wy0), (x1, y0, wx1 * wy0),
                    (x0, y1, wx0 * wy1), (x1, y1, wx1 * wy1)):
        texel = _gather_texel(buffer, offset, x, y, width, channels, active)
        out = [dr.fma(t, w, o) for t, o in zip(texel, out)]
    return out


def _box_taps(n: int, m: int):
    """Box filter from n texels to m texels along one axis: (index, weight)
    arrays of shape (m, 3); output j averages input [j*n/m, (j+1)*n/m]
    (n/m < 3 when m = max(1, n//2), so 3 taps suffice)."""
    r = n / m
    lo = np.arange(m)[:, None] * r
    hi = lo + r
    idx = np.floor(lo).astype(np.int64) + np.arange(3)[None, :]
    overlap = np.clip(np.minimum(hi, idx + 1) - np.maximum(lo, idx), 0.0, None)
    overlap[idx >= n] = 0.0
    return np.minimum(idx, n - 1), overlap / r


def downsample(level: mi.TensorXf) -> mi.TensorXf:
    """One mip step: (H, W, C) -> (max(1, H//2), max(1, W//2), C) by an area
    box filter (a 2x2 mean when both sizes are even).  Differentiable."""
    h, w, c = level.shape
    h2, w2 = max(1, h // 2), max(1, w // 2)
    ix, wx = _box_taps(w, w2)
    iy, wy = _box_taps(h, h2)
    # Separable: the 9 taps of output (j, i) are rows iy[j, a] x columns ix[i, b].
    jj, ii, cc = np.meshgrid(np.arange(h2), np.arange(w2), np.arange(c), indexing="ij")
    jj, ii, cc = jj.ravel(), ii.ravel(), cc.ravel()
    src = level.array
    out = mi.Float(0.0)
    for a in range(3):
        for b in range(3):
            weight = wy[jj, a] * wx[ii, b]
            if not np.any(weight > 0):
                continue
            index = (iy[jj, a] * w + ix[ii, b]) * c + cc
            out = dr.fma(dr.gather(mi.Float, src, mi.UInt32(index.astype(np.uint32))),
                         mi.Float(weight.astype(np.float32)), out)
    return mi.TensorXf(out, (h2, w2, c))


def mip_pyramid(data: mi.TensorXf) -> list:
    """All mip levels of ``data`` (H, W, C), finest first, down to 1x1."""
    levels = [data]
    while levels[-1].shape[0] > 1 or levels[-1].shape[1] > 1:
        levels.append(downsample(levels[-1]))
    return levels


def level_of_detail(duv_dx, duv_dy, width: int, height: int):
    """OpenGL's lambda = log2(rho), rho = max(|duv_dx * res|, |duv_dy * res|)
    in texels per pixel (uv derivatives per screen pixel).  -inf-free: rho
    is floored at 2^-60 so that gradients stay finite."""
    ax, ay = duv_dx.x * width, duv_dx.y * height
    bx, by = duv_dy.x * width, duv_dy.y * height
    rho2 = dr.maximum(dr.fma(ax, ax, ay * ay), dr.fma(bx, bx, by * by))
    return 0.5 * dr.log2(dr.maximum(rho2, 2.0 ** -120))


# --------------------------------------------------------------------------
# Texture object: data + modes + a cached pyramid
# --------------------------------------------------------------------------

class Texture:
    r"""A 2D texture of the active variant, sampled like Mitsuba's ``bitmap``.

    .. list-table::
       :header-rows: 1

       * - Parameter
         - Meaning
       * - data
         - mi.TensorXf (H, W, C), linear texel values (differentiable leaf:
           ``dr.enable_grad(tex.data)``; the pyramid is rebuilt from it).
       * - filter_type
         - ``'bilinear'`` (default) or ``'nearest'``.
       * - wrap_mode
         - ``'repeat'`` (default), ``'mirror'`` or ``'clamp'``.
       * - to_uv
         - optional affine uv transform (mi.ScalarTransform3f, 3x3 array).
    """

    def __init__(self, data, filter_type: str = "bilinear", wrap_mode: str = "repeat",
                 to_uv=None):
        if filter_type not in FILTER_TYPES:
            raise ReliefError(f"raster.surface.texture: parameter 'filter_type': expected one of "
                              f"{FILTER_TYPES}, got {filter_type!r}")
        if wrap_mode not in WRAP_MODES:
            raise ReliefError(f"raster.surface.texture: parameter 'wrap_mode': expected one of "
                              f"{WRAP_MODES}, got {wrap_mode!r}")
        if not isinstance(data, mi.TensorXf):
            data = mi.TensorXf(np.asarray(data, dtype=np.float32))
        if data.ndim == 2:
            data = mi.TensorXf(data.array, (data.shape[0], data.shape[1], 1))
        if data.ndim != 3 or min(data.shape) < 1:
            raise ReliefError(f"raster.surface.texture: parameter 'data': expected an (H, W, C) "
                              f"array, got shape {data.shape}")
        self.data = data
        self.filter_type = filter_type
        self.wrap_mode = wrap_mode
        self.to_uv = None
        if to_uv is not None:
            m = np.array(to_uv.matrix if hasattr(to_uv, "matrix") else to_uv, dtype=np.float64)
            if m.shape == (4, 4):  # Mitsuba accepts 4x4, dropping the z row/column
                m = m[np.ix_([0, 1, 3], [0, 1, 3])]
            if not np.allclose(m, np.eye(3)):
                self.to_uv = mi.ScalarTransform3f(m.astype(np.float32))
        self._pyramid = None
        self._pyramid_key = None

    # ---- construction from Mitsuba objects -------------------------------

    @classmethod
    def from_mitsuba(cls, texture, filter_type: str | None = None,
                     wrap_mode: str | None = None) -> "Texture":
        """From a Mitsuba ``bitmap`` texture (data and ``to_uv`` read with
        ``mi.traverse``), or a constant ``uniform``/``rgb`` texture (1x1).

        Mitsuba does not expose a bitmap's ``filter_type``/``wrap_mode``;
        when not given they are found by evaluating ``texture`` at a fixed
        set of probe uvs and keeping the mode pair that reproduces it (ties go
        to Mitsuba's defaults).  8-bit data is decoded (/255, and sRGB to
        linear where Mitsuba does, i.e. unless ``raw``) to float32, so that
        gradients can flow to it."""
        if mi.is_spectral:
            raise ReliefError(f"raster.surface.texture: variant {mi.variant()} is spectral; the "
                              "rasterizer reads RGB textures (use an *_rgb variant)")
        params = mi.traverse(texture)
        keys = set(params.keys())
        if "data" not in keys:
            if "value" in keys:
                value = params["value"]
                if isinstance(value, mi.Float):
                    arr = dr.ravel(value)
                    return cls(mi.TensorXf(arr, (1, 1, 1)))
                arr = dr.ravel(mi.Color3f(value))
                return cls(mi.TensorXf(arr, (1, 1, 3)))
            raise ReliefError(f"raster.surface.texture: cannot rasterize texture "
                              f"{texture.class_name()} with parameters {sorted(keys)}: "
                              "expected a 'bitmap', 'uniform' or 'rgb' texture")
        raw_data = params["data"]
        to_uv = params["to_uv"] if "to_uv" in keys else None
        shape = tuple(raw_data.shape)
        if "u8" in type(raw_data).__name__:
            # 8-bit texels: code/255, sRGB-decoded unless the texture is raw;
            # which one is decided with the modes, by reproducing eval().
            codes = mi.UInt32(raw_data.array)
            srgb_first = _is_raw(texture) is False
            datas = [mi.TensorXf(dr.gather(mi.Float, _u8_table(srgb), codes), shape)
                     for srgb in ((True, False) if srgb_first else (False, True))]
        else:
            datas = [mi.TensorXf(mi.Float(raw_data.array), shape)]
        if filter_type is not None and wrap_mode is not None and len(datas) == 1:
            return cls(datas[0], filter_type, wrap_mode, to_uv)
        combos = [(d, f, w) for d in range(len(datas)) for f in FILTER_TYPES for w in WRAP_MODES
                  if (filter_type in (None, f)) and (wrap_mode in (None, w))]
        best = _closest([cls(datas[d], f, w, to_uv) for d, f, w in combos], texture)
        d, filter_type, wrap_mode = combos[best]
        data = datas[d]
        return cls(data, filter_type, wrap_mode, to_uv)

    @classmethod
    def from_params(cls, params, prefix: str, filter_type: str | None = None,
                    wrap_mode: str | None = None) -> "Texture":
        """From scene parameters (``mi.traverse(scene)``) and a texture's key
        prefix, e.g. ``'shape.bsdf.reflectance'``: the texture object is the
        parent of ``prefix + '.data'`` (or ``'.value'``).  Gradients enabled
        on ``params[prefix + '.data']`` (then ``params.update()``) reach
        :attr:`data` of the returned texture."""
        for leaf in (".data", ".value"):
            if prefix + leaf in params.properties:
                return cls.from_mitsuba(params.properties[prefix + leaf][2],
                                        filter_type, wrap_mode)
        raise ReliefError(f"raster.surface.texture: no texture parameters under {prefix!r}; "
                          f"expected a key {prefix + '.data'!r} or {prefix + '.value'!r}")

    @classmethod
    def from_bitmap(cls, bitmap, *, raw: bool = False, filter_type: str = "bilinear",
                    wrap_mode: str = "repeat", to_uv=None) -> "Texture":
        """From an mi.Bitmap (or a file name), converted exactly as Mitsuba's
        ``bitmap`` plugin converts it (sRGB decoding unless ``raw``, RGBA ->
        RGB, half-precision storage of 16-bit data, at least 2x2)."""
        if isinstance(bitmap, str):
            from mitsuba_plugins._props import load_bitmap
            bitmap = load_bitmap(bitmap, "raster.surface.texture")
        props = {"type": "bitmap", "bitmap": bitmap, "raw": raw,
                 "filter_type": filter_type, "wrap_mode": wrap_mode}
        if to_uv is not None:
            props["to_uv"] = _as_transform4(to_uv)
        tex = mi.load_dict(props)
        return cls.from_mitsuba(tex, filter_type, wrap_mode)

    @classmethod
    def from_array(cls, array, *, raw: bool = False, filter_type: str = "bilinear",
                   wrap_mode: str = "repeat", to_uv=None) -> "Texture":
        """From a numpy array (H, W[, C]).  Float arrays are linear values
        used as they are; uint8/uint16 arrays go through :meth:`from_bitmap`
        (sRGB-decoded unless ``raw``, as Mitsuba would)."""
        a = np.asarray(array)
        if a.dtype.kind == "f":
            return cls(a.astype(np.float32), filter_type, wrap_mode, to_uv)
        return cls.from_bitmap(mi.Bitmap(a), raw=raw, filter_type=filter_type,
                               wrap_mode=wrap_mode, to_uv=to_uv)

    def luminance(self) -> "Texture":
        """This texture with its RGB texels replaced by their luminance
        (``mi.luminance``, one channel; differentiable w.r.t. :attr:`data`),
        same modes and ``to_uv``: what a mono variant's ``bitmap.eval``
        returns for an RGB bitmap, the luminance of its RGB lookup (lookups
        are linear in the texels, so only the rounding differs).  A texture
        of one channel is returned as it is."""
        if self.channels == 1:
            return self
        if self.channels != 3:
            raise ReliefError(f"raster.surface.texture: luminance(): expected 1 or 3 channels, "
                              f"got {self.channels}")
        h, w, _ = self.data.shape
        rgb = dr.unravel(mi.Color3f, self.data.array)
        out = Texture(mi.TensorXf(mi.Float(mi.luminance(rgb)), (h, w, 1)), self.filter_type, self.wrap_mode)
        out.to_uv = self.to_uv
        return out

    # ---- properties ------------------------------------------------------

    @property
    def resolution(self) -> tuple:
        """(width, height)."""
        return int(self.data.shape[1]), int(self.data.shape[0])

    @property
    def channels(self) -> int:
        return int(self.data.shape[2])

    def pyramid(self) -> list:
        """The mip levels (list of mi.TensorXf), rebuilt when ``data``
        changed (a new array, or one with gradients newly enabled)."""
        return self._mip()[0]

    def _mip(self):
        """(levels, flat buffer of all levels, widths, heights, offsets)."""
        key = (self.data.array.index, dr.grad_enabled(self.data))
        if self._pyramid is None or self._pyramid_key != key:
            levels = mip_pyramid(self.data)
            buffer = dr.concat([l.array for l in levels]) if len(levels) > 1 else levels[0].array
            offsets = np.cumsum([0] + [dr.width(l.array) for l in levels])[:-1]
            self._pyramid = (levels, buffer, [int(l.shape[1]) for l in levels],
                             [int(l.shape[0]) for l in levels], [int(o) for o in offsets])
            self._pyramid_key = key
        return self._pyramid

    @property
    def level_count(self) -> int:
        w, h = self.resolution
        return int(math.floor(math.log2(max(w, h)))) + 1

    # ---- lookups ---------------------------------------------------------

    def transform_uv(self, uv):
        uv = mi.Point2f(uv)
        return uv if self.to_uv is None else mi.Transform3f(self.to_uv) @ uv

    def _transform_duv(self, duv):
        if self.to_uv is None:
            return mi.Vector2f(duv)
        m = self.to_uv.matrix
        d = mi.Vector2f(duv)
        return mi.Vector2f(m[0, 0] * d.x + m[0, 1] * d.y, m[1, 0] * d.x + m[1, 1] * d.y)

    def _pack(self, values):
        if self.channels == 1:
            return values[0]
        if self.channels == 3:
            return mi.Color3f(*values)
        return values

    def sample(self, uv, duv_dx=None, duv_dy=None, active=True):
        """Texture value at ``uv`` (mi.Point2f, before ``to_uv``).

        Without derivatives: a bilinear/nearest lookup of level 0, equal to
        Mitsuba's ``eval``.  With ``duv_dx``/``duv_dy`` (uv change per pixel
        step in x and y): trilinear mipmapping.  Returns mi.Float (1
        channel), mi.Color3f (3 channels) or a list of mi.Float."""
        uv = self.transform_uv(uv)
        if duv_dx is None and duv_dy is None:
            w, h = self.resolution
            return self._pack(lookup(self.data.array, uv, w, h, self.channels,
                                     self.filter_type, self.wrap_mode, 0, active))
        if duv_dx is None or duv_dy is None:
            raise ReliefError("raster.surface.texture: sample(): give both duv_dx and duv_dy or neither")
        lam = self.lod(duv_dx, duv_dy, transformed=False)
        return self._pack(self._trilinear(uv, lam, active))

    def lod(self, duv_dx, duv_dy, transformed: bool = False):
        """lambda = log2(rho) for the given uv derivatives (before ``to_uv``
        unless ``transformed``)."""
        if not transformed:
            duv_dx, duv_dy = self._transform_duv(duv_dx), self._transform_duv(duv_dy)
        w, h = self.resolution
        return level_of_detail(mi.Vector2f(duv_dx), mi.Vector2f(duv_dy), w, h)

    def sample_lod(self, uv, lam, active=True):
        """Mipmapped lookup at an explicit level of detail ``lam`` (mi.Float):
        levels floor(lam) and floor(lam)+1 blended by frac(lam); lam <= 0 is
        level 0 (magnification)."""
        return self._pack(self._trilinear(self.transform_uv(uv), mi.Float(lam), active))

    def _trilinear(self, uv, lam, active):
        levels, buffer, widths, heights, offsets = self._mip()
        q = len(levels) - 1
        d = dr.clip(lam, 0.0, float(q))
        d1 = mi.Int32(dr.floor(d))
        d2 = dr.minimum(d1 + 1, q)
        tau = d - mi.Float(d1)
        table = lambda vals: mi.Int32(np.asarray(vals, np.int32))  # noqa: E731

        def at(level):
            w = dr.gather(mi.Int32, table(widths), mi.UInt32(level))
            h = dr.gather(mi.Int32, table(heights), mi.UInt32(level))
            o = dr.gather(mi.Int32, table(offsets), mi.UInt32(level))
            return lookup(buffer, uv, w, h, self.channels, self.filter_type,
                          self.wrap_mode, o, active)

        a, b = at(d1), at(d2)
        return [dr.fma(tau, vb - va, va) for va, vb in zip(a, b)]


# --------------------------------------------------------------------------
# Helpers for from_mitsuba
# --------------------------------------------------------------------------

def _u8_table(srgb: bool):
    """The 256 float values Mitsuba's bitmap texture reads for 8-bit texels
    (code/255, sRGB-decoded if ``srgb``), taken from a Mitsuba texture itself
    so that they match its decoding bit for bit."""
    codes = np.tile(np.arange(256, dtype=np.uint8)[None, :, None], (2, 1, 1))
    tex = mi.load_dict({"type": "bitmap", "bitmap": mi.Bitmap(codes, mi.Bitmap.PixelFormat.Y),
                        "raw": not srgb, "filter_type": "nearest", "wrap_mode": "clamp"})
    si = dr.zeros(mi.SurfaceInteraction3f, 256)
    si.uv = mi.Point2f((np.arange(256, dtype=np.float32) + 0.5) / 256, 0.25)
    return mi.Float(tex.eval_1(si))


def _is_raw(texture):
    m = re.search(r"raw = (\d)", str(texture))
    return None if m is None else m.group(1) == "1"


def _as_transform4(to_uv):
    m = np.array(to_uv.matrix if hasattr(to_uv, "matrix") else to_uv, dtype=np.float64)
    if m.shape == (3, 3):
        m4 = np.eye(4)
        m4[np.ix_([0, 1, 3], [0, 1, 3])] = m
        m = m4
    return mi.ScalarTransform4f(m.astype(np.float32))


def _probe_uvs():
    rng = np.random.default_rng(12345)
    u = np.concatenate([rng.uniform(-2.3, 3.3, 768), np.linspace(-1, 2, 64)])
    v = np.concatenate([rng.uniform(-2.3, 3.3, 768), np.linspace(2, -1, 64)])
    return mi.Point2f(u.astype(np.float32), v.astype(np.float32))


def _closest(candidates, texture) -> int:
    """Index of the candidate Texture whose lookups best reproduce the
    Mitsuba texture at probe uvs (the first one among equals)."""
    uv = _probe_uvs()
    si = dr.zeros(mi.SurfaceInteraction3f, dr.width(uv))
    si.uv = uv
    # The texel channels themselves, as Mitsuba reads them: ``eval`` returns
    # the variant's spectrum (the luminance of an RGB bitmap in mono
    # variants), ``eval_3`` the RGB lookup in every RGB and mono variant.
    three = candidates[0].channels >= 3
    ref = mi.Color3f(texture.eval_3(si)) if three else mi.Float(texture.eval_1(si))
    diffs = []
    for cand in candidates:
        val = cand.sample(uv)
        if three:
            val = mi.Color3f(val) if not isinstance(val, list) else mi.Color3f(*val[:3])
        else:
            val = val[0] if isinstance(val, list) else mi.Float(val)
        diffs.append(dr.abs(val - ref))
    dr.eval(diffs)  # one kernel for all candidates
    errors = [float(np.max(np.array(d))) for d in diffs]
    best = min(errors)
    return next(i for i, e in enumerate(errors) if e <= best + 1e-6)
