"""The scene and the case grid of the rasterizer benchmarks against OpenGL
(bench_raster, bench_shadows, bench_raster_vs_direct, bench_transparency).

Scene: a latitude-longitude sphere mesh of about N triangles
(:func:`benchmarks.gl.shapes.sphere`) standing on a floor quad, seen by a
45-degree perspective camera, lit by the lights asked for: ``"shade"`` a point
and a directional light, ``"point"`` the point light alone (shadow volumes),
``"spot"`` a spot light (shadow maps).  Mitsuba meshes, so that both
renderers draw the same triangles (benchmarks.gl reads them back).
"""
from __future__ import annotations

import numpy as np

from benchmarks.gl.shapes import sphere

TRIANGLES = (2_000, 20_000, 200_000)
RESOLUTIONS = (512, 1024)
THREADS = (1, 2)

BULB = ((2.0, 3.0, 3.0), 20.0)                       # position, intensity (W/sr)
SUN = ((-1.0, -1.0, -1.0), 0.5)                      # travel direction, irradiance
SPOT = ((2.0, 3.5, 2.5), (0.0, 0.2, 0.0), 40.0, 20.0)  # position, target, cutoff (degrees), intensity
FLOOR = np.array([[-3, -0.4, -3], [3, -0.4, -3], [3, -0.4, 3], [-3, -0.4, 3]], float)
FLOOR_FACES = np.array([[0, 2, 1], [0, 3, 2]])


def mesh(name, P, F, N=None):
    """An mi.Mesh of numpy positions (V, 3), faces (F, 3) and optional normals."""
    import mitsuba as mi
    m = mi.Mesh(name, len(P), len(F), has_vertex_normals=N is not None)
    p = mi.traverse(m)
    p["vertex_positions"] = mi.Float(np.asarray(P, np.float32).ravel())
    p["faces"] = mi.UInt32(np.asarray(F, np.uint32).ravel())
    if N is not None:
        p["vertex_normals"] = mi.Float(np.asarray(N, np.float32).ravel())
    p.update()
    return m


def _emitters(lights: str) -> dict:
    import mitsuba as mi
    rgb = lambda v: {"type": "rgb", "value": v}
    bulb = {"type": "point", "position": list(BULB[0]), "intensity": rgb(BULB[1])}
    if lights == "shade":
        return {"bulb": bulb, "sun": {"type": "directional", "direction": list(SUN[0]), "irradiance": rgb(SUN[1])}}
    if lights == "point":
        return {"light": bulb}
    if lights == "spot":
        pos, tgt, cutoff, intensity = SPOT
        return {"light": {"type": "spot", "cutoff_angle": cutoff, "intensity": rgb(intensity),
                          "to_world": mi.ScalarTransform4f().look_at(origin=list(pos), target=list(tgt),
                                                                     up=[0, 1, 0])}}
    raise ValueError(f"benchmarks.cases: lights: expected 'shade', 'point' or 'spot', got {lights!r}")


def scene(n_triangles: int, res: int, lights: str = "shade"):
    """The benchmark scene (see the module docstring) at ``res``^2 pixels."""
    import mitsuba as mi
    P, F, N = sphere(n_triangles - 2, centre=(0.0, 0.6, 0.0))
    return mi.load_dict({
        "type": "scene",
        "sensor": {"type": "perspective", "fov": 45,
                   "to_world": mi.ScalarTransform4f().look_at(origin=[0, 1.5, 4], target=[0, 0.5, 0], up=[0, 1, 0]),
                   "film": {"type": "hdrfilm", "width": res, "height": res, "rfilter": {"type": "box"}}},
        "ball": mesh("ball", P, F, N),
        "floor": mesh("floor", FLOOR, FLOOR_FACES),
        **_emitters(lights),
    }, optimize=False)


# -- side by side with the OpenGL reference ---------------------------------------

def compare(lights: str, frames, *, triangles=TRIANGLES, resolutions=RESOLUTIONS, threads=THREADS,
            repeat: int = 5, check=None):
    """Rows (case, ours [s], GL [s]) of every frame over the case grid.

    ``frames(scene, r)`` -> [(label, raster.render keyword arguments, GL
    pass name, args, kwargs)] for the GL renderer ``r`` (a
    :class:`benchmarks.gl.Renderer` in this process or a
    :class:`benchmarks.gl.Worker`: both upload meshes with ``r.mesh``).

    Ours: the user's call ``raster.render(mi_scene, **kwargs)``, waited for.
    GL: the same pass with ``read="view"`` (colour and depth read back with
    glReadPixels into preallocated arrays, no copy) and glFinish; at 1 thread
    in this process with LP_NUM_THREADS=0 (llvmpipe rasterizes on the calling
    thread: no hand-off to its worker threads); at 2 threads the faster of
    that and a Worker process with LP_NUM_THREADS=2, timed inside the worker.
    Best of ``repeat`` runs each, ours and GL alternating.  ``check(scene,
    r)``, if given, runs once per scene (agreement printouts)."""
    import drjit as dr

    from benchmarks import gl
    from benchmarks.timing import raster_timer, thread_count_restored

    rows = []
    local, workers = {}, {}
    with thread_count_restored():
        try:
            for n_tri in triangles:
                for res in resolutions:
                    if res not in local:
                        local[res] = gl.local_renderer(res, res)
                    sc = scene(n_tri, res, lights)
                    if check is not None:
                        check(sc, local[res])
                    here, there = frames(sc, local[res]), {}
                    for n in threads:
                        dr.set_thread_count(n)
                        if n > 1 and n not in there:
                            if (res, n) not in workers:
                                workers[(res, n)] = gl.Worker(threads=n, width=res, height=res)
                            there[n] = frames(sc, workers[(res, n)])
                        for k, (label, kwargs, method, args, kw) in enumerate(here):
                            ours = raster_timer(sc, **kwargs)
                            t_ours, t_gl = gl.time_against_local(ours, local[res], method, *args,
                                                                 repeat=repeat, read="view", **kw)
                            how = "in-process, LP_NUM_THREADS=0"
                            if n > 1:
                                _, _, wm, wargs, wkw = there[n][k]
                                t2, t_w = gl.time_against(ours, workers[(res, n)], wm, *wargs, repeat=repeat,
                                                          read="view", **wkw)
                                t_ours = min(t_ours, t2)
                                if t_w < t_gl:
                                    t_gl, how = t_w, f"worker, LP_NUM_THREADS={n}"
                            rows.append((f"{label} {res}^2 {triangle_count(sc) / 1000:.0f}k tris, {n} thr "
                                         f"(GL {how})", t_ours, t_gl))
                            print(f"   {rows[-1][0]}: ours {t_ours * 1e3:.2f} ms, GL {t_gl * 1e3:.2f} ms",
                                  flush=True)
        finally:
            for w in workers.values():
                w.close()
    return rows


def triangle_count(sc) -> int:
    return sum(int(s.face_count()) for s in sc.shapes())
