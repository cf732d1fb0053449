"""raster.render(mi_scene) shadows vs OpenGL on Mesa llvmpipe: the shadow-map frame and the lecture's shadow-volume frame (zpass, zfail, xor).

Scene and cases: :mod:`benchmarks.cases` (a sphere mesh of 2k, 20k and 200k
triangles on a floor quad, 512^2 and 1024^2, 1 and 2 threads), GL as fast as
llvmpipe runs it here (:func:`benchmarks.cases.compare`).  The same work on
both sides:

* ``map``: one spot light (Mitsuba's falloff on both sides), a 1024^2 depth
  map, then the camera pass with the lookup and Lambert shading.  Ours:
  ``raster.render(mi_scene, shadows='map')``; GL: ``Renderer.shadow_map``
  with back-face culling in both passes (ours drops the faces of closed
  meshes turned away, raster.core.backface).
* ``volume <m>``: one point light, the lecture's three-pass frame (render as
  if in shadow, stencil mask by method m, add the lit pass where the stencil
  is 0).  Ours: ``raster.render(mi_scene, shadows='volume-<m>')``; GL:
  ``Renderer.shadow_volume_frame`` with back-face culling in the shaded
  passes and *our* volume (silhouette extrusion, caps for zfail), built
  without the sheets whose volume holds no visible sample (the floor under
  the light: raster.shadows.volume's idle-sheet exclusion), once, as a
  program with static geometry and lights would.

Per scene the stencil masks of both sides are compared first (pixels where
``stencil != 0`` differs, at 1 thread).
"""
from __future__ import annotations

import numpy as np

from benchmarks import cases

METHODS = ("zpass", "zfail", "xor")


def _volume(data, light, method):
    """Our volume of ``light`` as a GL triangle soup (F, 3, 4), w = 0 at
    infinity, without the idle sheets of the frame (as raster.shadows.volume_mask.mask
    builds it)."""
    from raster.shadows import volume as sv
    from raster.shadows import volume_mask as sv_volume_mask
    from raster.core.rasterize import Target
    from raster.core.passes import geometry_pass
    target = Target(data.camera.width, data.camera.height, 1)
    c = data.camera.opaque()
    _, zbuf = geometry_pass(data, target, c=c, hidden=True, keep_fragments=False)
    idle = sv_volume_mask._depth_bound_and_idle(data, target, zbuf, light, c)[1]
    vol = sv.build(data, light, caps=(method == "zfail"), exclude_parts=idle)
    corners = [np.concatenate([np.stack([np.asarray(p[i]) for i in range(3)], -1), np.asarray(w)[:, None]], -1)
               for p, w in ((vol.p0, vol.w0), (vol.p1, vol.w1), (vol.p2, vol.w2))]
    return np.stack(corners, 1).astype(np.float64)


def _volume_frames(sc, r):
    import raster
    from benchmarks import gl
    from raster.shadows import volume as sv
    vp, eye = gl.from_mitsuba_sensor(sc.sensors()[0])
    meshes = [r.mesh(**m) for m in gl.meshes_from_mitsuba(sc)]
    light = gl.lights_from_mitsuba(sc)[0]
    data = raster.load(sc)
    bulb = sv.HardLight.point(cases.BULB[0])
    return [(f"volume {m}", {"shadows": f"volume-{m}"}, "shadow_volume_frame",
             (meshes, vp, eye, [(light, r.mesh(_volume(data, bulb, m)))], m), {"cull": True})
            for m in METHODS]


def _check_volumes(sc, r):
    """Print where our stencil mask and GL's (same volume) disagree."""
    import raster
    from benchmarks import gl
    from raster.shadows import volume as sv
    from raster.shadows import volume_mask as sv_volume_mask
    from raster.core.rasterize import Target
    from raster.core.passes import geometry_pass
    data = raster.load(sc)
    res = data.camera.width
    target, c = Target(res, res, 1), data.camera.opaque()
    vp, _ = gl.from_mitsuba_sensor(sc.sensors()[0])
    meshes = [r.mesh(**m) for m in gl.meshes_from_mitsuba(sc)]
    bulb = sv.HardLight.point(cases.BULB[0])
    _, zbuf = geometry_pass(data, target, c=c, hidden=True, keep_fragments=False)
    seen = np.asarray(zbuf != 0xFFFFFFFFFFFFFFFF).reshape(res, res)
    for m in METHODS:
        theirs = r.stencil(meshes, r.mesh(_volume(data, bulb, m)), vp, m, cull=True).stencil != 0
        mine = np.asarray(sv_volume_mask.mask(data, target, zbuf, bulb, m, c=c).stencil).reshape(res, res) != 0
        diff = (mine != theirs) & seen
        print(f"   {m} mask, {data.triangle_count / 1000:.0f}k tris, {res}^2: ours vs GL differ on "
              f"{diff.sum()} of {seen.sum()} covered pixels", flush=True)


def _map_frames(sc, r, size=1024):
    from benchmarks import gl
    from raster import shadow_map as sm
    vp, eye = gl.from_mitsuba_sensor(sc.sensors()[0])
    meshes = [r.mesh(**m) for m in gl.meshes_from_mitsuba(sc)]
    spot = gl.lights_from_mitsuba(sc)[0]
    pos, tgt, cutoff, _ = cases.SPOT
    light_vp = gl.perspective(2 * cutoff, 1.0, 0.1, 20.0) @ gl.look_at(pos, tgt, (0, 1, 0))
    return [("map", {"shadows": "map", "shadow_map": sm.Settings(resolution=size)}, "shadow_map",
             (meshes, vp, eye, light_vp, spot), {"size": size, "bias": 1e-3, "cull": True})]


def run(repeat: int = 15):
    return cases.compare("spot", _map_frames, repeat=repeat) + \
        cases.compare("point", _volume_frames, repeat=repeat, check=_check_volumes)
