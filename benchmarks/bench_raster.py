"""raster.render vs OpenGL on Mesa llvmpipe: depth test + Lambert shading of the same scene.

Scene: a UV-sphere mesh of about N triangles standing on a floor quad, one
point and one directional light, the same triangles on both sides (Mitsuba
meshes; benchmarks.gl reads them back for OpenGL).  Ours: ``raster.render`` of
a prepared ``raster.load`` (colour + depth + AOVs, waited for); GL: the
``shade`` pass of benchmarks.gl (colour + depth, glFinish, no read-back) in a
child process with LP_NUM_THREADS = threads, timed alternately with ours
(``dr.set_thread_count``).  Rows: 512^2 at 2k and 20k triangles on 1 and 2
threads, then a scaling table on 2 threads (triangles 2k..200k at 512^2,
resolution 256..2048 at 20k triangles).
"""
from __future__ import annotations

import numpy as np

from benchmarks.timing import raster_timer


def uv_sphere(n_triangles: int, centre=(0.0, 0.6, 0.0), radius: float = 1.0):
    """(positions, normals, faces) of a latitude-longitude sphere with about
    ``n_triangles`` triangles, counter-clockwise seen from outside."""
    n_phi = max(8, int(round(np.sqrt(n_triangles))))
    n_theta = max(3, int(round(n_triangles / (2 * n_phi))) + 1)
    th = np.linspace(0, np.pi, n_theta + 1)
    ph = np.linspace(0, 2 * np.pi, n_phi + 1)
    T, P = np.meshgrid(th, ph, indexing="ij")
    n = np.stack([np.sin(T) * np.cos(P), np.cos(T), -np.sin(T) * np.sin(P)], -1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(n_theta), np.arange(n_phi), indexing="ij")
    a = i * (n_phi + 1) + j
    b, c = a + 1, a + n_phi + 1
    d = c + 1
    upper = np.stack([a, c, b], -1)[i > 0]
    lower = np.stack([b, c, d], -1)[i < n_theta - 1]
    faces = np.concatenate([upper, lower]).astype(np.uint32)
    return n * radius + np.asarray(centre), n, faces


def _mesh(name, P, F, N=None):
    import mitsuba as mi
    m = mi.Mesh(name, len(P), len(F), has_vertex_normals=N is not None)
    p = mi.traverse(m)
    p["vertex_positions"] = mi.Float(np.asarray(P, np.float32).ravel())
    p["faces"] = mi.UInt32(np.asarray(F, np.uint32).ravel())
    if N is not None:
        p["vertex_normals"] = mi.Float(np.asarray(N, np.float32).ravel())
    p.update()
    return m


def bench_scene(n_triangles: int, res: int):
    import mitsuba as mi
    P, N, F = uv_sphere(n_triangles - 2)
    floor = np.array([[-3, -0.4, -3], [3, -0.4, -3], [3, -0.4, 3], [-3, -0.4, 3]], float)
    return mi.load_dict({
        "type": "scene",
        "sensor": {"type": "perspective", "fov": 45,
                   "to_world": mi.ScalarTransform4f().look_at(origin=[0, 1.5, 4], target=[0, 0.5, 0], up=[0, 1, 0]),
                   "film": {"type": "hdrfilm", "width": res, "height": res}},
        "ball": _mesh("ball", P, F, N),
        "floor": _mesh("floor", floor, np.array([[0, 2, 1], [0, 3, 2]])),
        "bulb": {"type": "point", "position": [2.0, 3.0, 3.0], "intensity": {"type": "rgb", "value": 20.0}},
        "sun": {"type": "directional", "direction": [-1.0, -1.0, -1.0],
                "irradiance": {"type": "rgb", "value": 0.5}},
    }, optimize=False)


def _case(n_triangles, res, threads, repeat=5):
    import drjit as dr

    import raster
    from benchmarks import gl

    sc = bench_scene(n_triangles, res)
    data = raster.load(sc)
    vp, eye = gl.from_mitsuba_sensor(sc.sensors()[0])
    meshes = gl.meshes_from_mitsuba(sc)
    lights = gl.lights_from_mitsuba(sc)

    ours = raster_timer(data)

    dr.set_thread_count(threads)
    with gl.Worker(threads=threads, width=res, height=res) as w:
        ms = [w.mesh(**m) for m in meshes]
        return gl.time_against(ours, w, "shade", ms, vp, eye, lights, repeat=repeat), data.triangle_count


def run():
    from benchmarks.timing import thread_count_restored
    rows = []
    with thread_count_restored():
        for tris in (2_000, 20_000):
            for threads in (1, 2):
                (ours, ref), n = _case(tris, 512, threads)
                rows.append((f"512^2 {n / 1000:.0f}k tris, {threads} thr", ours, ref))
        for tris in (2_000, 20_000, 200_000):
            (ours, ref), n = _case(tris, 512, 2, repeat=3)
            rows.append((f"scaling: {n / 1000:.0f}k tris at 512^2, 2 thr", ours, ref))
        for res in (256, 1024, 2048):
            (ours, ref), n = _case(20_000, res, 2, repeat=3)
            rows.append((f"scaling: {res}^2 at {n / 1000:.0f}k tris, 2 thr", ours, ref))
    return rows
