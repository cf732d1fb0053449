"""``raster.render``: the passes in order, nothing else.

    scene -> SceneData (raster.core.scene.load)
          -> depth pass: fragments of all triangles, depth-tested into a
             visibility buffer (raster.core.passes.geometry_pass)
          -> G-buffer at the visible samples (raster.core.passes.gbuffer_pass)
          -> shadows: S_i per light (raster.shadows.passes.ShadowPass)
          -> shading (raster.surface.shading.shade)
          -> reflections (raster.reflection), transparent layers (raster.transparency)
          -> resolve of the n x n samples of each pixel -> Frame (raster.core.frame)
"""
from __future__ import annotations

import functools
from dataclasses import replace

import drjit as dr
import mitsuba as mi

from mitsuba_plugins import ReliefError
from mitsuba_plugins.tracing import collector_paused

from .core import antialias as _antialias
from .core import rasterize
from .core import scene as _scene
from .core import scene_cache as _scene_cache
from .core import support as _support
from .core import thin_lens as _thin_lens
from .core.frame import Frame, assemble, check_variant
from .core.passes import gbuffer_pass, geometry_pass, part_offsets
from .core.rasterize import Target
from .reflection import dynamic_cubemap
from .reflection import reflection_map as _reflection_map
from .shadows import moment_shadow_map as _moments
from .shadows import passes as _shadows
from .shadows import shadow_map as _map
from .surface import normal_filter as _normal_filter
from .surface import shading as _shading
from .transparency import composite as _transparency

__all__ = ["Frame", "render"]


def _traced_whole(render_fn):
    """``render_fn`` with no Mitsuba object freed while its kernels are traced
    (a Dr.Jit 1.5 abort: mitsuba_plugins.tracing) and its frame evaluated
    before it returns, so that no kernel mixes calls traced in two renders."""
    @functools.wraps(render_fn)
    def render(*args, **kwargs):
        with collector_paused():
            frame = render_fn(*args, **kwargs)
            dr.eval(frame.color, frame.depth)
        return frame
    return render


@_traced_whole
def render(scene, *, spp: int = 1, shading: str = "lambert", sensor=None, cull=None,
           phong: "_shading.Phong | None" = None, xtoon: "_shading.XToon | None" = None,
           visibility=None, texture_filter: str = "mitsuba", priority: dict | None = None,
           sphere_segments: int | None = None, disk_segments: int | None = None,
           light_samples: int | None = None,
           transparency: str | None = "exact", layers: int = 8,
           shadows: str = "none", shadow_map=None, reflections: str | None = "env",
           cubemap_size: int = 64, cubemaps: dict | None = None,
           lighting: str = "world", normal_filter: str | None = "toksvig",
           antialias: str = "gradient", moment_map=None,
           strict: bool = False, lens_samples: int = 64) -> Frame:
    """Rasterize ``scene`` (an ``mi.Scene``, whose import is kept with it and
    refreshed by what changed, :mod:`raster.core.scene_cache`; or a
    :class:`raster.SceneData` from :func:`raster.load`) as seen by
    ``sensor``.

    =================== =================================================================
    ``spp``             samples per pixel, a square n^2: an n x n stratified grid (1 = centre)
    ``shading``         'lambert' (radiometric diffuse, as Mitsuba's ``direct``), 'bsdf'
                        (Mitsuba's BSDF per light), 'phong' (the lecture's model),
                        'xtoon' (X-Toon), 'albedo' (unlit diffuse reflectance); see
                        :mod:`raster.surface.shading`
    ``sensor``          index into ``scene.sensors()`` (or an ``mi.Sensor``); default 0.
                        This and the next three are import options: for a
                        :class:`raster.SceneData` they must be what :func:`raster.load`
                        was given (an error otherwise)
    ``cull``            None, 'back' or 'front' face culling
    ``phong``           :class:`raster.surface.shading.Phong` constants (mode 'phong')
    ``xtoon``           :class:`raster.surface.shading.XToon` constants (mode 'xtoon')
    ``priority``        {shape id or index: level}: surface-detail polygons (decals) of a
                        higher level win over coplanar ones (a depth offset of
                        PRIORITY_UNITS ULPs per level, like glPolygonOffset)
    ``texture_filter``  'mitsuba' (Mitsuba's bilinear bitmap lookups, default) or
                        'trilinear' (GL mipmapping of diffuse bitmaps, raster.surface.texture)
    ``visibility``      S_i: ``visibility(light, k, si, ds) -> mi.Float`` or None (all lit)
    ``sphere_segments`` tessellation of spheres (default 64 around, 32 rings)
    ``disk_segments``   triangles per disk (default 64)
    ``light_samples``   fixed samples per area/environment emitter (default 64)
    ``shadows``         'none', 'map', 'volume-zpass', 'volume-zfail', 'volume-xor',
                        'polygons', 'scanline' (object precision, delta lights): S_i per
                        light (raster.shadows); area/environment emitters get soft
                        shadows, ``light_samples`` hard shadows accumulated
    ``shadow_map``      :class:`raster.shadow_map.Settings` (resolution, bias, slope_bias,
                        back_faces, pcf) for ``shadows='map'``
    ``transparency``    surfaces with a null lobe (relief_filter, mask): 'sorted', 'multipass',
                        'peel' or 'exact' (default; see :mod:`raster.transparency`), None:
                        drawn opaque; dielectrics refract the environment unless None
    ``layers``          most transparent layers composited per sample (default 8)
    ``reflections``     mirrors (conductor, smooth plastic's coat; raster.reflection.reflection_map):
                        'env' (default: the environment emitter along R), 'dynamic' (cube
                        maps rendered by the rasterizer from each mirror's centre, every
                        frame; raster.reflection.dynamic_cubemap), 'none'/None
    ``cubemap_size``    texels per face side of dynamic cube maps (default 64)
    ``cubemaps``        {part index: lookup} to use instead of rendering ('dynamic')
    ``lighting``        'world' (default) or 'tangent': N.L, N.H computed in tangent
                        space for lambert/phong (raster.surface.tangent_lighting); same image
    ``normal_filter``   'toksvig' (default): in 'bsdf' shading, minified normal and bump maps
                        over rough conductors and plastics widen the lobe instead of sparkling
                        (raster.surface.normal_filter, bump_filter); None: unfiltered
    ``antialias``       silhouette edge blending (raster.core.antialias): 'gradient' (default:
                        today's image, gradients through silhouettes), 'image' (the
                        blended image too), 'none'
    ``moment_map``      :class:`raster.shadows.moment_shadow_map.Settings` (resolution, filter, bias,
                        min_variance): the map whose gradient the shadows of point and
                        spot lights take (their values stay the shadow technique's)
    ``lens_samples``    a ``thinlens`` sensor: pinhole views accumulated over the aperture,
                        a square n^2 of stratified lens points (raster.core.thin_lens);
                        the AOVs are the lens centre's view
    ``strict``          what the rasterizer draws without (participating media, ...) raises
                        instead of warning once per scene (raster.core.support)
    =================== =================================================================
    """
    check_variant()
    _antialias.check(antialias)
    _transparency.check(transparency, layers)
    _reflection_map.check(reflections)
    if cubemaps is not None and not (isinstance(cubemaps, dict) and all(
            isinstance(k, int) and not isinstance(k, bool) and callable(getattr(v, "lookup", None))
            for k, v in cubemaps.items())):
        raise ReliefError("raster: cubemaps: expected {part index: cube map} as "
                          f"raster.reflection.dynamic_cubemap.cubemaps gives it, got {cubemaps!r}")
    if shading not in _shading.MODES:
        raise ReliefError(f"raster: shading: expected one of {', '.join(_shading.MODES)}, got {shading!r}")
    _check_settings(phong=phong, xtoon=xtoon, shadow_map=shadow_map, moment_map=moment_map)
    if visibility is not None and not callable(visibility):
        raise ReliefError("raster: visibility: expected None or a function "
                          f"visibility(light, k, si, ds) -> mi.Float, got {visibility!r}")
    if texture_filter not in _shading.TEXTURE_FILTERS:
        raise ReliefError(f"raster: texture_filter: expected one of {', '.join(_shading.TEXTURE_FILTERS)}, "
                          f"got {texture_filter!r}")
    # an mi.Scene's import is kept with it and refreshed by what changed (raster.core.scene_cache)
    data = _scene_cache.scene_data(scene, sensor=sensor, sphere_segments=sphere_segments,
                                   disk_segments=disk_segments, light_samples=light_samples, strict=strict)
    _support.check_shading(scene, data, shading, strict)
    passes = dict(spp=spp, shading=shading, cull=cull, phong=phong, xtoon=xtoon, visibility=visibility,
                  texture_filter=texture_filter, priority=priority, transparency=transparency,
                  layers=layers, shadows=shadows, shadow_map=shadow_map, reflections=reflections,
                  cubemap_size=cubemap_size, cubemaps=cubemaps, lighting=lighting,
                  normal_filter=normal_filter, antialias=antialias, moment_map=moment_map)
    if not data.camera.aperture_radius > 0:
        return _frame(data, **passes)
    # the accumulation buffer's depth of field: the mean of sheared pinhole views
    views = _thin_lens.views(data.camera, lens_samples)
    frame = _frame(replace(data, camera=_thin_lens.pinhole(data.camera)), **passes)
    color = None
    for cam in views:
        c = _frame(replace(data, camera=cam), **passes).color
        color = c if color is None else color + c
        dr.eval(color)
    return frame.replace(color=color * (1.0 / len(views)))


def _check_settings(**given):
    """Each settings argument is None or an instance of its own class (an int
    or dict reached the passes as an AttributeError)."""
    classes = {"phong": _shading.Phong, "xtoon": _shading.XToon, "shadow_map": _map.Settings,
               "moment_map": _moments.Settings}
    for name, value in given.items():
        cls = classes[name]
        if value is not None and not isinstance(value, cls):
            raise ReliefError(f"raster: {name}: expected None or a {cls.__module__}.{cls.__qualname__}, "
                              f"got {value!r}")


def _frame(data, *, spp, shading, cull, phong, xtoon, visibility, texture_filter, priority, transparency,
           layers, shadows, shadow_map, reflections, cubemap_size, cubemaps, lighting, normal_filter,
           antialias, moment_map) -> Frame:
    """One frame of ``data`` through its (pinhole or orthographic) camera."""
    cam = data.camera
    target = Target.for_spp(cam.width, cam.height, spp, rfilter=cam.rfilter)
    c = cam.opaque()
    layered = transparency is not None and _transparency.needed(data)
    if data.parts:
        # the transparency passes read the layers behind the nearest surface
        frags, zbuf = geometry_pass(data, target, cull=cull, priority=priority, c=c, hidden=not layered,
                                    keep_fragments=layered)
    else:
        frags, zbuf = None, rasterize.clear_depth(target)
    _normal_filter.check(normal_filter)
    gb = gbuffer_pass(data, target, zbuf, c=c, differentials=texture_filter == "trilinear"
                      or _normal_filter.wanted(data, shading, normal_filter))
    # Shadows (raster.shadows): S_i per light through the visibility callback.
    offsets = part_offsets(data, priority)
    shadow_pass = _shadows.ShadowPass(
        data, target, zbuf, gb, shadows, shadow_map, c=c,
        face_offsets=None if offsets is None else dr.gather(mi.UInt32, offsets, data.face_part),
        moment_map=moment_map)
    visibility = shadow_pass.combined(visibility)
    color = _shading.shade(gb, data, shading, phong=phong, xtoon=xtoon, visibility=visibility,
                           texture_filter=texture_filter, sample_index=shadow_pass.sample_index,
                           lighting=lighting, normal_filter=normal_filter)
    if reflections == "dynamic" and cubemaps is None and _reflection_map.mirror_parts(data):
        cubemaps = dynamic_cubemap.cubemaps(data, cubemap_size, shading=shading, shadows=shadows,
                                            shadow_map=shadow_map, phong=phong, xtoon=xtoon,
                                            texture_filter=texture_filter, lighting=lighting)
    color = _reflection_map.apply(gb, data, color, reflections, mode=shading, cubemaps=cubemaps)
    if layered:
        color = _transparency.render_color(
            data, target, frags, method=transparency, layers=layers, mode=shading, c=c, zbuf=zbuf, gb=gb,
            color=color, phong=phong, xtoon=xtoon, visibility=visibility, texture_filter=texture_filter).color
    color = _antialias.apply(data, target, zbuf, color, antialias, c=c)
    return assemble(data, target, gb, color, lit=shadow_pass.lit(), stencil=shadow_pass.stencil_image())
