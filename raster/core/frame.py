"""The frame a render returns, and how its fields are built from the last
buffers of a frame (resolved colour, the G-buffer's AOVs at each pixel's
representative sample, the shadow outputs)."""
from __future__ import annotations

import drjit as dr
import mitsuba as mi
import numpy as np

from mitsuba_plugins import ReliefError



_AOVS = ("normal", "uv", "shape_index")       # computed when first read
_FIELDS = ("color", "depth", "lit", "stencil")


class Frame:
    """A rendered frame; every field converts with ``np.asarray``.

    =============== ===============================================================
    ``color``       (H, W, 3) mi.TensorXf, differentiable (the box-filtered samples)
    ``depth``       (H, W) distance from the eye along the pixel's ray, inf where
                    nothing is hit (Mitsuba's ``si.t`` is measured from the near
                    plane: ours = si.t + near / cos(angle to the optical axis);
                    orthographic sensors: si.t + near times the length of
                    to_world's z axis, the world distance from the film plane)
    ``normal``      (H, W, 3) world-space shading normal (0 on background)
    ``uv``          (H, W, 2) texture coordinates (0 on background)
    ``shape_index`` (H, W) int32 index into ``scene.shapes()``, -1 on background
    ``lit``         (H, W, L) per light of ``scene.emitters()``: the fraction of the
                    light reaching the visible point (0 or 1 per sample for point
                    lights, box-filtered; 1 without shadows or on background)
    ``stencil``     (H, W) uint32 stencil of the last shadow-volume pass (zeros else)
    =============== ===============================================================

    AOVs (depth, normal, uv, shape_index) come from one sample per pixel: the
    pixel centre for odd n (spp = 1, 9, 25, ...), else the sample just below and
    right of it.  ``normal``, ``uv`` and ``shape_index`` are computed when one
    of them is first read (the three in one kernel, from what the frame
    rasterized; later changes to the scene do not reach them): a frame whose
    colour and depth alone are read does not pay for them (measured: 1 ms of
    a 9 ms 2k-triangle 512² frame on one thread).
    """

    def __init__(self, color, depth, normal=None, uv=None, shape_index=None, lit=None, stencil=None,
                 *, aovs=None):
        self.color, self.depth, self.lit, self.stencil = color, depth, lit, stencil
        self._aovs = dict(zip(_AOVS, (normal, uv, shape_index)))
        self._make_aovs = aovs      # () -> (normal, uv, shape_index), called once, when first read

    def _aov(self, name):
        if self._make_aovs is not None:
            make, self._make_aovs = self._make_aovs, None
            self._aovs = dict(zip(_AOVS, make()))
        return self._aovs[name]

    normal = property(lambda self: self._aov("normal"))
    uv = property(lambda self: self._aov("uv"))
    shape_index = property(lambda self: self._aov("shape_index"))

    def replace(self, **changes) -> "Frame":
        """A copy with the fields in ``changes`` replaced (as ``dataclasses.replace``);
        AOVs not yet computed stay deferred."""
        out = Frame(self.color, self.depth, lit=self.lit, stencil=self.stencil)
        out._aovs, out._make_aovs = dict(self._aovs), self._make_aovs
        for k, v in changes.items():
            if k in _AOVS:
                out._aov(k)
                out._aovs[k] = v
            elif k in _FIELDS:
                setattr(out, k, v)
            else:
                raise ReliefError(f"raster.Frame.replace: no field {k!r}")
        return out

    def __repr__(self):
        shapes = {k: getattr(getattr(self, k), "shape", None) for k in _FIELDS}
        return f"Frame({', '.join(f'{k}={v}' for k, v in shapes.items() if v is not None)})"

    def numpy(self) -> dict:
        return {k: np.asarray(getattr(self, k)) for k in ("color", "depth", *_AOVS, "lit", "stencil")
                if getattr(self, k) is not None}


def check_variant():
    v = mi.variant()
    if v is None:
        raise ReliefError("raster: no Mitsuba variant is active (mitsuba_plugins.register() sets one)")
    if not v.startswith(("llvm_", "cuda_")):
        raise ReliefError(f"raster: variant {v!r} is not supported; the rasterizer needs a JIT "
                          "variant (llvm_ad_rgb, cuda_ad_rgb, ...)")
    if mi.is_spectral or "polarized" in v:
        raise ReliefError(f"raster: variant {v!r} is not supported; use an RGB or mono variant "
                          "(llvm_ad_rgb, cuda_ad_rgb, ...)")



def assemble(data, target, gb, color, *, lit, stencil) -> Frame:
    """A :class:`Frame` from the per-sample ``color`` (resolved here, box
    filter of each pixel's samples), the G-buffer ``gb`` (AOVs at each pixel's
    representative sample, the normal, uv and shape index when first read)
    and the shadow outputs ``lit`` and ``stencil``."""
    H, W = data.camera.height, data.camera.width
    if target.spp == 1:
        # one sample per pixel: it is the representative one
        valid, depth = gb.valid, gb.t
        if target.resolve_gathers:
            # the filter gathers the colour: evaluate it with the depth in one
            # kernel (a gather's source left lazy is a kernel of its own per
            # channel, each recomputing the G-buffer and the shading)
            dr.eval(color, valid, depth)
    else:
        # the same, and the AOVs are gathered at the representative samples
        dr.eval(color, gb.valid, gb.t)
        rep = target.representative_samples()
        valid = dr.gather(mi.Bool, gb.valid, rep)
        depth = dr.gather(mi.Float, gb.t, rep)
    color = target.resolve(color)
    if not mi.is_rgb:
        color = mi.Color3f(color[0], color[0], color[0])
    # Scheduled with the colour's flattening scatter below: one kernel.
    dr.schedule(depth)
    return Frame(color=mi.TensorXf(dr.ravel(mi.Color3f(color)), shape=(H, W, 3)),
                 depth=mi.TensorXf(depth, shape=(H, W)), lit=lit, stencil=stencil,
                 aovs=_deferred_aovs(data, target, gb, valid))


def _deferred_aovs(data, target, gb, valid):
    """() -> (normal, uv, shape_index) tensors of the frame, traced when called
    from what is captured now (the variant's types too: the caller may have
    switched variants since)."""
    H, W = data.camera.height, data.camera.width
    TensorXf, TensorXi, Int32, UInt32 = mi.TensorXf, mi.TensorXi, mi.Int32, mi.UInt32
    Vector3f, Point2f = mi.Vector3f, mi.Point2f
    scene_index = data.part_scene_index if data.parts else None
    rep = None if target.spp == 1 else target.representative_samples()

    def make():
        if rep is None:
            normal, uv, part = gb.n, gb.uv, gb.part
        else:
            dr.eval(gb.n, gb.uv, gb.part)       # one kernel for the three sources
            normal, uv = dr.gather(Vector3f, gb.n, rep), dr.gather(Point2f, gb.uv, rep)
            part = dr.gather(UInt32, gb.part, rep, valid)
        normal = dr.select(valid, normal, 0.0)
        uv = dr.select(valid, uv, 0.0)
        shape_index = dr.select(valid, dr.gather(Int32, scene_index, part, valid), -1) \
            if scene_index is not None else dr.full(Int32, -1, W * H)
        dr.schedule(shape_index)
        out = (TensorXf(dr.ravel(normal), shape=(H, W, 3)), TensorXf(dr.ravel(uv), shape=(H, W, 2)),
               TensorXi(shape_index, shape=(H, W)))
        dr.eval(*out)
        return out
    return make
