"""The geometry passes every frame runs: rasterize all triangles into the
depth (visibility) buffer, then the G-buffer of the visible samples.

Each pass is a function from explicit buffers to buffers and can be called on
its own (the stencil, shadow, mirror and transparency passes reuse them).
"""
from __future__ import annotations

import drjit as dr
import mitsuba as mi
import numpy as np

from mitsuba_plugins import ReliefError

from . import backface as _backface
from . import interpolate
from . import rasterize
from .rasterize import Target


# Depth offset per priority level, in units in the last place of the float
# depth: coplanar polygons of different shapes differ by a few ULPs of rounding.
PRIORITY_UNITS = 256


def part_offsets(data, priority) -> mi.UInt32 | None:
    """Per-part depth offsets (UInt32 ULPs) from ``priority``: {shape id or
    index into scene.shapes(): level >= 0}; higher levels win ties in depth."""
    if not priority:
        return None
    ids = {}
    for k, part in enumerate(data.parts):
        ids.setdefault(part.scene_index, []).append(k)
        ids.setdefault(part.shape.id(), []).append(k)
    levels = [0] * len(data.parts)
    for key, level in priority.items():
        if key not in ids:
            raise ReliefError(f"raster: priority: no shape {key!r} (give shape ids or indices into "
                              "scene.shapes())")
        if not isinstance(level, (int, np.integer)) or not 0 <= level < 1 << 16:
            raise ReliefError(f"raster: priority[{key!r}]: expected an integer level in [0, 65535], "
                              f"got {level!r}")
        for k in ids[key]:
            levels[k] = int(level)
    return mi.UInt32([lv * PRIORITY_UNITS for lv in levels])


def geometry_pass(data, target: Target, *, cull=None, zbuf=None, priority=None, c=None, hidden=False,
                  keep_fragments: bool = True):
    """Rasterize every triangle of ``data``; returns (fragments, depth-tested zbuf).
    ``priority``: see :func:`part_offsets` (surface-detail polygons, decals);
    ``hidden``: drop the faces of closed meshes that cannot be nearest
    (:mod:`raster.core.backface`), for a depth buffer without the layers behind it;
    ``keep_fragments`` False: (None, zbuf), the fragments never written out
    (generated in chunks straight into the depth test)."""
    P = data.positions
    f0, f1, f2 = data.faces
    v0 = dr.gather(mi.Point3f, P, f0)
    v1 = dr.gather(mi.Point3f, P, f1)
    v2 = dr.gather(mi.Point3f, P, f2)
    flip = dr.gather(mi.Bool, data.part_flip, data.face_part)
    offsets = part_offsets(data, priority)
    offsets = None if offsets is None else dr.gather(mi.UInt32, offsets, data.face_part)
    drop = _backface.drop_facing(data, data.camera) if hidden else None
    frags = rasterize.fragments(v0, v1, v2, data.camera, target, flip=flip, cull=cull,
                                depth_offset=offsets, c=c, drop_facing=drop,
                                chunk=1 if keep_fragments else rasterize.CHUNK)
    zbuf = rasterize.clear_depth(target) if zbuf is None else zbuf
    return (frags if keep_fragments else None), rasterize.depth_test(frags, zbuf)


def sample_rays(data, target: Target, samples=None, c=None):
    """Eye position and unit directions of the camera rays through ``samples``
    (default: every sample of ``target``)."""
    if samples is None:
        samples = dr.arange(mi.UInt32, target.size)
    X, Y = target.sample_position(samples)
    return data.camera.ray(X, Y, c, scale=target.n)


def gbuffer_pass(data, target: Target, zbuf, c=None, differentials: bool = False) -> interpolate.GBuffer:
    """Per-sample attributes of the visible triangles in ``zbuf`` (every sample
    of ``target``; ``gb.valid`` marks the covered ones).  Compacting to the
    covered samples first (dr.compress) measured slower: the background lanes
    are cheap, the scatter back is not."""
    valid, tri, z = rasterize.resolve(zbuf)
    return gbuffer_at(data, target, valid, tri, z, c=c, differentials=differentials)


def gbuffer_at(data, target: Target, valid, tri, z, samples=None, c=None,
               differentials: bool = False) -> interpolate.GBuffer:
    """Attributes of triangles ``tri`` (camera-space depth ``z``, where
    ``valid``) seen through ``samples`` of ``target`` (default: every sample,
    repeats allowed); ``differentials``: uv changes per pixel step."""
    c = c or data.camera.opaque()
    o, d = sample_rays(data, target, samples, c)
    # Fallback distance where the ray/triangle solve degenerates: camera z over
    # the cosine between the ray and the optical axis.
    cos_axis = data.camera.axis_cosine(d, c)
    diffs = None
    if differentials:
        # One pixel to the right/down changes the camera-space direction (z = 1)
        # by (1/(W ax), 0, 0) / (0, 1/(H ay), 0); d is that direction over its
        # length 1/cos_axis.
        cam, R = data.camera, c["R"]
        # orthographic: the neighbour's ray starts one pixel over; to first order
        # that is the direction d + (offset / distance) from this ray's origin
        scale = dr.rcp(cam.ray_distance(z, cos_axis)) if cam.orthographic else cos_axis
        dx = [R[i][0] * (1.0 / (cam.width * c["ax"])) * scale for i in range(3)]
        dy = [R[i][1] * (1.0 / (cam.height * c["ay"])) * scale for i in range(3)]
        diffs = (mi.Vector3f(*dx), mi.Vector3f(*dy))
    return interpolate.gbuffer(data, valid, tri, o, d, fallback_t=data.camera.ray_distance(z, cos_axis),
                               near_t=data.camera.ray_distance(c["near"], cos_axis),
                               differentials=diffs)
