"""raster.render(mi_scene) vs OpenGL on Mesa llvmpipe: the shaded frame (depth test + Lambert shading).

Scene and cases: :mod:`benchmarks.cases` (a sphere mesh of 2k, 20k and 200k
triangles on a floor quad, a point and a directional light, 512^2 and
1024^2, 1 and 2 threads).  Ours: the user's call ``raster.render(mi_scene)``
(colour, depth and AOVs, the import kept with the scene: raster.core.scene_cache).
GL: ``Renderer.shade`` (one program: depth test, back-face culling,
radiometric Lambert of both lights into an RGBA32F renderbuffer, colour and
depth read back with glReadPixels), as fast as llvmpipe runs it here (see
:func:`benchmarks.cases.compare`).
"""
from __future__ import annotations

from benchmarks import cases


def _frames(sc, r):
    from benchmarks import gl
    vp, eye = gl.from_mitsuba_sensor(sc.sensors()[0])
    meshes = [r.mesh(**m) for m in gl.meshes_from_mitsuba(sc)]
    return [("shaded", {}, "shade", (meshes, vp, eye, gl.lights_from_mitsuba(sc)), {"cull": True})]


def run(repeat: int = 15):
    return cases.compare("shade", _frames, repeat=repeat)
