"""The frame a render returns, and how its fields are built from the last
buffers of a frame (resolved colour, the G-buffer's AOVs at each pixel's
representative sample, the shadow outputs)."""
from __future__ import annotations

from dataclasses import dataclass

import drjit as dr
import mitsuba as mi
import numpy as np

from mitsuba_plugins import ReliefError



@dataclass
class Frame:
    """A rendered frame; every field converts with ``np.asarray``.

    =============== ===============================================================
    ``color``       (H, W, 3) mi.TensorXf, differentiable (the box-filtered samples)
    ``depth``       (H, W) distance from the eye along the pixel's ray, inf where
                    nothing is hit (Mitsuba's ``si.t`` is measured from the near
                    plane: ours = si.t + near / cos(angle to the optical axis);
                    orthographic sensors: camera z = si.t + near)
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
    right of it.
    """
    color: object
    depth: object
    normal: object
    uv: object
    shape_index: object
    lit: object = None        # (H, W, L) per light, fraction reaching the point (raster.shadows)
    stencil: object = None    # (H, W) stencil of the last shadow-volume pass

    def numpy(self) -> dict:
        return {k: np.asarray(getattr(self, k)) for k in ("color", "depth", "normal", "uv", "shape_index",
                                                           "lit", "stencil") if getattr(self, k) is not None}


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
    representative sample) and the shadow outputs ``lit`` and ``stencil``."""
    H, W = data.camera.height, data.camera.width
    if target.spp == 1:
        # one sample per pixel: it is the representative one
        valid, depth, normal, uv, part = gb.valid, gb.t, gb.n, gb.uv, gb.part
        if target.resolve_gathers:
            # the filter gathers the colour: evaluate it with the AOVs in one
            # kernel (a gather's source left lazy is a kernel of its own per
            # channel, each recomputing the G-buffer and the shading)
            dr.eval(color, valid, depth, normal, uv, part)
    else:
        # the same, and the AOVs are gathered at the representative samples
        dr.eval(color, gb.valid, gb.t, gb.n, gb.uv, gb.part)
        rep = target.representative_samples()
        valid = dr.gather(mi.Bool, gb.valid, rep)
        depth = dr.gather(mi.Float, gb.t, rep)
        normal = dr.gather(mi.Vector3f, gb.n, rep)
        uv = dr.gather(mi.Point2f, gb.uv, rep)
        part = dr.gather(mi.UInt32, gb.part, rep, valid)
    normal = dr.select(valid, normal, 0.0)
    uv = dr.select(valid, uv, 0.0)
    color = target.resolve(color)
    shape_index = dr.select(valid, dr.gather(mi.Int32, data.part_scene_index, part, valid), -1) \
        if data.parts else dr.full(mi.Int32, -1, W * H)
    if not mi.is_rgb:
        color = mi.Color3f(color[0], color[0], color[0])
    # Scheduled with the flattening scatters below (colour, normal, uv), so the
    # whole frame is one kernel instead of a second one recomputing the G-buffer.
    dr.schedule(depth, shape_index)
    return Frame(
        color=mi.TensorXf(dr.ravel(mi.Color3f(color)), shape=(H, W, 3)),
        depth=mi.TensorXf(depth, shape=(H, W)),
        normal=mi.TensorXf(dr.ravel(normal), shape=(H, W, 3)),
        uv=mi.TensorXf(dr.ravel(uv), shape=(H, W, 2)),
        shape_index=mi.TensorXi(shape_index, shape=(H, W)),
        lit=lit, stencil=stencil,
    )
