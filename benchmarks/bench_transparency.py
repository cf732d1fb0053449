"""raster transparency (sorted, multipass, peel, exact) vs OpenGL depth peeling on llvmpipe.

Scene: L transparent quads (relief_filter, interpolated and filtered in
turn) through the middle of the view, each turned and tilted differently so
that every pair intersects (no object order is valid; depth complexity L at
the centre), over an opaque wall, one directional light, 256^2 pixels.
Ours: a whole ``raster.render(data, transparency=method, layers=L)`` of a
prepared ``raster.load`` (rasterization, opaque pass, the transparent
layers, AOVs; waited for) on 2 threads.  Reference: ``depth_peel`` of
benchmarks.gl (opaque pass + one pass per layer + compositing, glFinish, no
read-back) on the same triangles in a child process with LP_NUM_THREADS = 2,
timed alternately with ours.  Rows per method and L in 1, 2, 4, 8, 16; at
L = 4 it also prints how far each method's image is from GL's (all but
``sorted`` agree to float rounding).
"""
from __future__ import annotations

import numpy as np

from benchmarks.cases import mesh as _mesh

RES = 256
LAYER_COUNTS = (1, 2, 4, 8, 16)
METHODS = ("sorted", "multipass", "peel", "exact")
CHECK_LAYERS = 4      # images compared with GL's at this layer count (sorting cannot be right)


def _quad(k: int, count: int):
    """Corners and faces of quad k of ``count``: turned by 180 k / count degrees
    about the view axis, tilted 35 degrees, centred at slightly different depths."""
    a = np.radians(180.0 * k / count)
    t = np.radians(35.0)
    corners = np.array([[-1.6, -1.6, 0], [1.6, -1.6, 0], [1.6, 1.6, 0], [-1.6, 1.6, 0]])
    tilt = np.array([[1, 0, 0], [0, np.cos(t), -np.sin(t)], [0, np.sin(t), np.cos(t)]])
    turn = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    p = corners @ tilt.T @ turn.T + np.array([0, 0, -0.3 + 0.6 * k / max(count, 1)])
    return p, np.array([[0, 1, 2], [0, 2, 3]])


def _material(k: int):
    albedo = ((0.9, 0.3, 0.2), (0.2, 0.8, 0.3), (0.2, 0.3, 0.9), (0.8, 0.8, 0.2))[k % 4]
    filtered = k % 2 == 1
    return {"albedo": albedo, "kt": 0.6, "ot": (0.9, 0.7, 0.5) if filtered else (1.0, 1.0, 1.0),
            "filtered": filtered}


def bench_scene(count: int, res: int = RES):
    """(Mitsuba scene, GL opaque mesh dict, GL transparent mesh dicts)."""
    import mitsuba as mi
    rgb = lambda v: {"type": "rgb", "value": list(v)}  # noqa: E731
    wall_p = np.array([[-6, -6, -2.5], [6, -6, -2.5], [6, 6, -2.5], [-6, 6, -2.5]], float)
    wall_f = np.array([[0, 1, 2], [0, 2, 3]])
    d = {"type": "scene",
         "sensor": {"type": "perspective", "fov": 45,
                    "to_world": mi.ScalarTransform4f().look_at(origin=[0, 0, 4], target=[0, 0, 0], up=[0, 1, 0]),
                    "film": {"type": "hdrfilm", "width": res, "height": res, "rfilter": {"type": "box"}}},
         "sun": {"type": "directional", "direction": [0.3, -0.4, -1.0], "irradiance": rgb([3.0] * 3)}}
    wall = _mesh("wall", wall_p, wall_f)
    wall.set_bsdf(mi.load_dict({"type": "diffuse", "reflectance": rgb((0.5, 0.5, 0.5))}))
    d["wall"] = wall
    gl_opaque = {"positions": wall_p, "faces": wall_f, "albedo": (0.5, 0.5, 0.5)}
    gl_transparent = []
    for k in range(count):
        P, F = _quad(k, count)
        m = _material(k)
        q = _mesh(f"q{k}", P, F)
        q.set_bsdf(mi.load_dict({
            "type": "relief_filter", "mode": "filtered" if m["filtered"] else "interpolated",
            "transmission": m["kt"], "filter": rgb(m["ot"]),
            "bsdf": {"type": "diffuse", "reflectance": rgb(m["albedo"])}}))
        d[f"q{k}"] = q
        gl_transparent.append({"positions": P, "faces": F, **m})
    return mi.load_dict(d, optimize=False), gl_opaque, gl_transparent


def run():
    import drjit as dr

    import raster
    from benchmarks import gl
    from benchmarks.timing import raster_timer, thread_count_restored

    rows = []
    with thread_count_restored():
        dr.set_thread_count(2)
        with gl.Worker(threads=2, width=RES, height=RES) as w:
            for count in LAYER_COUNTS:
                sc, op, tr = bench_scene(count)
                vp, eye = gl.from_mitsuba_sensor(sc.sensors()[0])
                lights = gl.lights_from_mitsuba(sc)
                o = w.mesh(**op)
                ts = [w.mesh(**t) for t in tr]
                if count == CHECK_LAYERS:
                    ref = w.call("depth_peel", o, ts, vp, eye, lights, layers=count, read=True)
                    for method in METHODS:
                        img = np.asarray(raster.render(sc, transparency=method, layers=count).color)
                        diff = np.abs(img - ref.color[..., :3])
                        print(f"  {count} layers, {method} vs GL depth peeling ({ref.passes} passes): "
                              f"mean |diff| {diff.mean():.1e}, 99th percentile {np.percentile(diff, 99):.1e}")
                for method in METHODS:
                    ours = raster_timer(sc, transparency=method, layers=count)
                    t_ours, t_gl = gl.time_against(ours, w, "depth_peel", o, ts, vp, eye, lights,
                                                   layers=count, repeat=5)
                    rows.append((f"{method} {count} layer(s) {RES}^2, 2 thr", t_ours, t_gl))
    return rows
