"""Dynamic cube maps (the lecture's "What if the objects in the scene are
moving?"): the rasterizer renders the scene *without* a mirror object from that
object's centre into the six faces of a cube map, every frame, and the object
reflects that map (:class:`raster.reflection.reflection_map.CubeMap`).

Faces: OpenGL's orientation (:func:`mitsuba_plugins.envmap_convert.cube_face_axes`): the
camera of face f sits at the centre c, looks along the face's major axis with
a 90 degree field of view, image columns along s and rows along t.  GL's faces
are mirror images of a right-handed camera's view, so the camera is
right-handed with columns (-s, t, major) and its x scale negated (the
rasterizer's facing test follows the sign of ax * ay).  Each face is rendered
at (N + 2)^2 pixels with the field of view widened by one texel on every
side: the border texels are the scene seen just beyond the face's edge, so
bilinear lookups blend real neighbours across edges (no seams, no copying
between faces).

A face image is an ordinary frame of the rasterizer: depth test, G-buffer and
:func:`raster.surface.shading.shade` with the frame's shading mode, lights and shadow
technique, one sample per texel, the environment as background; mirrors in it
reflect the environment ('env'), the mapped object itself is left out.

The approximation: the map holds what the centre sees; a point p of the
object at distance r from c sees along R what c sees only if the reflected
scene is far away: an object at distance D appears displaced by up to about
r / D radians.  Concave objects do not reflect themselves.
"""
from __future__ import annotations

import dataclasses
import math

import drjit as dr
import mitsuba as mi
import numpy as np

from mitsuba_plugins import ReliefError
from mitsuba_plugins.envmap_convert import cube_face_axes

from ..core import rasterize
from ..core import scene_cache as _scene_cache
from ..core.camera import Camera
from ..core.passes import gbuffer_pass
from ..core.rasterize import Target
from ..core.scene import SPHERE, part_mask
from ..core.topology import scene_bounds
from ..shadows import passes as _shadows
from ..surface import shading as _shading
from . import reflection_map as _rm

DEFAULT_SIZE = 64


def face_camera(centre, face: int, size: int, near: float, far: float = 1e30) -> Camera:
    """Camera of cube face ``face`` (0..5 = +X, -X, +Y, -Y, +Z, -Z) at
    ``centre`` for a padded (size + 2)^2 face: pixel (j, i) has its centre at
    s = (j - 1/2)/size, t = (i - 1/2)/size."""
    major, s_axis, t_axis = (np.array(v, dtype=np.float64) for v in cube_face_axes(face))
    M = np.eye(4)
    M[:3, 0], M[:3, 1], M[:3, 2] = -s_axis, t_axis, major
    M[:3, 3] = np.asarray(centre, dtype=np.float64)
    assert np.linalg.det(M[:3, :3]) > 0
    m = size + 2
    # X = m (ax x/z + cx) = size s + 1 with x = -s.d, z = major.d, s = (sc/ma + 1)/2
    a = 0.5 * size / m
    return Camera(width=m, height=m, to_world=M, ax=-a, ay=a, cx=0.5, cy=0.5, near=near, far=far)


def _bounds(data, parts):
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for k in parts:
        p = data.parts[k]
        idx = dr.arange(mi.UInt32, p.first_vertex, p.first_vertex + p.vertex_count)
        P = dr.gather(mi.Point3f, data.positions, idx)
        lo = np.minimum(lo, [float(dr.min(P[i])[0]) for i in range(3)])
        hi = np.maximum(hi, [float(dr.max(P[i])[0]) for i in range(3)])
    return lo, hi


def centre_of(data, parts) -> np.ndarray:
    """Centre of projection for ``parts``: a sphere's centre, else the centre of
    their bounding box."""
    if len(parts) == 1 and data.parts[parts[0]].kind == SPHERE:
        M = data.part_to_world
        return np.array([float(M[i][3][parts[0]]) for i in range(3)])
    lo, hi = _bounds(data, parts)
    return 0.5 * (lo + hi)


def _near(data):
    lo, hi = scene_bounds(data)
    r = max(float(np.linalg.norm(hi - lo)) * 0.5, 1e-6)
    # a power of two: moving objects do not change it (the clip planes enter kernels)
    return 2.0 ** math.floor(math.log2(1e-4 * r))


def render_cubemap(data, centre, size: int = DEFAULT_SIZE, *, exclude=(), shading: str = "lambert",
                   shadows: str = "none", shadow_map=None, **shade_options) -> _rm.CubeMap:
    """The scene ``data`` (:class:`raster.core.scene.SceneData`) seen from ``centre``
    as a cube map of ``size``^2 texels per face, without the parts in
    ``exclude``.

    ================= =============================================================
    ``size``          texels per face side (the faces are rendered at size + 2)
    ``exclude``       part indices left out (the mirror object itself)
    ``shading``       shading mode of the faces (:func:`raster.surface.shading.shade`)
    ``shadows``       shadow technique in the faces (:mod:`raster.shadows`)
    ``shade_options`` phong=, xtoon=, texture_filter=, lighting= for :func:`raster.surface.shading.shade`
    ================= =============================================================
    """
    if not isinstance(size, (int, np.integer)) or size < 1:
        raise ReliefError(f"raster: cubemap_size: expected an integer >= 1, got {size!r}")
    size = int(size)
    near = _near(data)
    target = Target(size + 2, size + 2, 1)
    keep = None
    if exclude:
        keep = ~dr.gather(mi.Bool, part_mask(data, exclude), data.face_part)
    P = data.positions
    v = [dr.gather(mi.Point3f, P, f) for f in data.faces] if data.parts else None
    flip = dr.gather(mi.Bool, data.part_flip, data.face_part) if data.parts else None
    images = []
    for face in range(6):
        cam = face_camera(centre, face, size, near)
        fd = dataclasses.replace(data, camera=cam)
        c = cam.opaque()
        zbuf = rasterize.clear_depth(target)
        if data.parts:
            frags = rasterize.fragments(v[0], v[1], v[2], cam, target, flip=flip, c=c)
            active = dr.gather(mi.Bool, keep, frags.tri) if (keep is not None and len(frags)) else None
            zbuf = rasterize.depth_test(frags, zbuf, active=active)
        gb = gbuffer_pass(fd, target, zbuf, c=c,
                          differentials=shade_options.get("texture_filter") == "trilinear")
        sp = _shadows.ShadowPass(fd, target, zbuf, gb, shadows, shadow_map, c=c)
        color = _shading.shade(gb, fd, shading, visibility=sp.combined(None),
                               sample_index=sp.sample_index, **shade_options)
        # mirrors seen in the map reflect the environment (one level)
        color = _rm.apply(gb, fd, color, "env", mode=shading)
        if not mi.is_rgb:
            color = mi.Color3f(color[0], color[0], color[0])
        images.append(dr.ravel(mi.Color3f(color)))
    faces = mi.TensorXf(dr.concat(images), (6, size + 2, size + 2, 3))
    dr.eval(faces)
    return _rm.CubeMap(faces)


def _parts_of(data, shape) -> list:
    if isinstance(shape, (int, np.integer)):
        parts = [k for k, p in enumerate(data.parts) if p.scene_index == int(shape)]
    elif isinstance(shape, str):
        parts = [k for k, p in enumerate(data.parts) if p.shape.id() == shape]
    else:
        parts = [k for k, p in enumerate(data.parts) if p.shape == shape]
    if not parts:
        raise ReliefError(f"raster: dynamic cube map: no shape {shape!r} (give a shape id, an index "
                          "into scene.shapes() or the mi.Shape)")
    return parts


def dynamic_cubemap(scene, shape, size: int = DEFAULT_SIZE, *, sensor=None, **options) -> _rm.CubeMap:
    """Cube map of ``scene`` (mi.Scene or :class:`raster.core.scene.SceneData`) seen
    from the centre of ``shape`` (id, index into ``scene.shapes()`` or the
    mi.Shape), without it; ``options`` as :func:`render_cubemap`."""
    data = _scene_cache.scene_data(scene, sensor=sensor)
    parts = _parts_of(data, shape)
    return render_cubemap(data, centre_of(data, parts), size, exclude=parts, **options)


def cubemaps(data, size: int = DEFAULT_SIZE, **options) -> dict:
    """{part index: CubeMap} for every mirror object of ``data`` (one map per
    scene shape, shared by its parts), each rendered from its centre without it."""
    by_shape = {}
    for k in _rm.mirror_parts(data):
        by_shape.setdefault(data.parts[k].scene_index, []).append(k)
    out = {}
    for parts in by_shape.values():
        cm = render_cubemap(data, centre_of(data, parts), size, exclude=parts, **options)
        out.update({k: cm for k in parts})
    return out
