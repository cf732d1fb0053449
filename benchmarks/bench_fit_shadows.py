"""Fits from shadows (inverse.fit_scene): redner's test_shadow_light (an area light's position), Worchel & Alexa's object rotation from its shadow alone and square-caster corner (their Fig. 5); targets rendered by Mitsuba direct, ref: direct_projective's time per gradient step on the same scene."""
from __future__ import annotations

import sys
import time

import numpy as np

RES = 32


def shadow_light_scene(offset=(0.0, 0.0, 0.0), res=RES, integrator="direct"):
    """redner's test_shadow_light: a 4 x 4 floor, a 1 x 1 blocker at y = 3, a
    0.2 x 0.2 area light at y = 5 (moved by ``offset``), the eye at (0, 2, -5)."""
    from scenes.common import T, diffuse, scene, sensor
    return scene({
        "floor": {"type": "rectangle", "to_world": T().rotate([1, 0, 0], -90).scale(2.0), "bsdf": diffuse((0.5,) * 3)},
        "blocker": {"type": "rectangle", "to_world": T().translate([0, 3, 0]).rotate([1, 0, 0], 90).scale(0.5),
                    "bsdf": diffuse((0.5,) * 3)},
        "light": {"type": "rectangle", "to_world": T().translate(list(np.array([0, 5, 0]) + offset))
                  .rotate([1, 0, 0], 90).scale(0.1),
                  "emitter": {"type": "area", "radiance": {"type": "rgb", "value": 100.0}}},
    }, sensor(origin=(0, 2, -5), target=(0, 0, 0), res=(res, res), fov=45), integrator=integrator)


def rotation_scene(angle, res=RES, integrator="direct"):
    """An elongated box rotated by ``angle`` degrees about the vertical through
    its centre, above a floor under a point light; the eye looks down at the
    floor from below the box, which it does not see: only its shadow."""
    from scenes.common import T, diffuse, scene, sensor
    return scene({
        "floor": {"type": "rectangle", "to_world": T().rotate([1, 0, 0], -90).scale(2.0), "bsdf": diffuse((0.7,) * 3)},
        "caster": {"type": "cube", "to_world": T().translate([0, 2.0, 0]).rotate([0, 1, 0], angle)
                   .scale([0.5, 0.08, 0.15]), "bsdf": diffuse((0.6,) * 3)},
        "lamp": {"type": "point", "position": [0.0, 4.0, 0.0], "intensity": {"type": "rgb", "value": 30.0}},
    }, sensor(origin=(0, 1.2, -0.01), target=(0, 0, 0), res=(res, res), fov=80), integrator=integrator)


def fit_shadow_light(iterations=100, lr=0.03, res=RES):
    import mitsuba as mi
    import inverse
    target = np.array(mi.render(shadow_light_scene(res=res), spp=256, seed=1))
    start = np.array([-0.4, -0.4, -0.4])
    sc = shadow_light_scene(start, res)
    t0 = time.process_time()
    r = inverse.fit_scene(sc, [target], {"light.to_world": "translate"}, iterations=iterations, lr=lr, spp=4,
                          raster_options=dict(light_samples=16))
    cpu = time.process_time() - t0
    err = np.linalg.norm(start + r.value["light.to_world"])
    print(f"area light position (redner test_shadow_light, {res}^2, 4 spp, 16 light samples, {iterations} Adam "
          f"steps, lr {lr}): error {np.linalg.norm(start):.3f} -> {err:.4f}, {cpu:.1f} s CPU, {r.seconds:.1f} s wall")
    return cpu / iterations, err


def fit_rotation(iterations=200, lr=1.0, res=RES):
    import mitsuba as mi
    import inverse
    target = np.array(mi.render(rotation_scene(0.0, res), spp=256, seed=1))
    sc = rotation_scene(70.0, res)
    keys = {"caster.vertex_positions": ("rotate", [0, 1, 0])}
    t0 = time.process_time()
    r = inverse.fit_scene(sc, [target], keys, iterations=iterations, lr=lr, spp=4)
    cpu = time.process_time() - t0
    ang = 70.0 + float(r.value["caster.vertex_positions"][0])
    print(f"rotation from the shadow alone ({res}^2, 4 spp, {iterations} Adam steps, lr {lr} degrees): 70 -> "
          f"{ang:.3f} degrees, {cpu:.1f} s CPU, {r.seconds:.1f} s wall")
    return cpu / iterations, ang


SQUARE = np.array([[-0.4, 2.0, -0.4], [0.4, 2.0, -0.4], [0.4, 2.0, 0.4], [-0.4, 2.0, 0.4]])


def square_scene(vertices, res=RES, integrator="direct"):
    """Worchel & Alexa's Fig. 5 set-up: a square caster (two triangles) above a
    floor under a point light, seen only through its shadow (the eye below it)."""
    from scenes.common import T, diffuse, mesh, scene, sensor
    caster = mesh("caster", vertices, [[0, 1, 2], [0, 2, 3]], bsdf=diffuse((0.6,) * 3))
    return scene({
        "floor": {"type": "rectangle", "to_world": T().rotate([1, 0, 0], -90).scale(2.0), "bsdf": diffuse((0.7,) * 3)},
        "caster": caster,
        "lamp": {"type": "point", "position": [0.0, 4.0, 0.0], "intensity": {"type": "rgb", "value": 30.0}},
    }, sensor(origin=(0, 1.2, -0.01), target=(0, 0, 0), res=(res, res), fov=80), integrator=integrator)


def _on_floor(p, light=np.array([0.0, 4.0, 0.0])):
    """Where the ray from the light through ``p`` meets the floor (y = 0): what the shadow fixes."""
    d = p - light
    return light + d * (-light[1] / d[1])


def fit_square_vertex(iterations=60, lr=0.01, res=RES, edge_blend=True):
    import mitsuba as mi
    import inverse
    target = np.array(mi.render(square_scene(SQUARE, res), spp=256, seed=1))
    start = SQUARE.copy()
    start[2] += [0.15, 0.0, -0.12]                 # one corner moved in its plane
    sc = square_scene(start, res)
    t0 = time.process_time()
    from raster.shadows.moment_shadow_map import Settings
    # their task: the moved vertex alone is free
    r = inverse.fit_scene(sc, [target], {"caster.vertex_positions": ("vertex", 2)}, iterations=iterations, lr=lr,
                          spp=4, raster_options={"moment_map": Settings(edge_blend=edge_blend)})
    cpu = time.process_time() - t0
    V = start.copy()
    V[2] += r.value["caster.vertex_positions"]
    err = lambda V: np.linalg.norm(_on_floor(V[2]) - _on_floor(SQUARE[2]))
    print(f"square caster corner from its shadow ({res}^2, 4 spp, {iterations} Adam steps, lr {lr}, "
          f"light-view edge blending {'on' if edge_blend else 'off'}, the corner's 3 coordinates free): "
          f"its error on the floor (along the light's rays) {err(start):.4f} -> "
          f"{err(V):.4f}, {cpu:.1f} s CPU, {r.seconds:.1f} s wall")
    return cpu / iterations, err(V)


def projective_step(reps=2, spp=16):
    """direct_projective's time per gradient step w.r.t. the light's translation."""
    import drjit as dr
    import mitsuba as mi
    sc = shadow_light_scene(integrator="direct_projective")
    params = mi.traverse(sc)
    base = mi.Transform4f(params["light.to_world"])
    out = []
    for i in range(reps + 1):
        t0 = time.process_time()
        th = mi.Vector3f(0.0)
        dr.enable_grad(th)
        params["light.to_world"] = mi.Transform4f().translate(th) @ base
        params.update()
        img = mi.render(sc, params=params, spp=spp, seed=i, seed_grad=i + 100)
        dr.backward(dr.mean(img, axis=None))
        dr.eval(dr.grad(th))
        out.append(time.process_time() - t0)
    return float(np.mean(out[1:]))


def run():
    ours, _ = fit_shadow_light()
    ref = projective_step()
    rows = [("area light position fit, per Adam step (ref: direct_projective 16 spp gradient)", ours, ref)]
    ours_r, _ = fit_rotation()
    rows.append(("rotation from its shadow, per Adam step (ref: the same)", ours_r, ref))
    ours_s, _ = fit_square_vertex()
    rows.append(("square caster corner from its shadow, per Adam step (ref: the same)", ours_s, ref))
    # Worchel & Alexa's Fig. 5: without antialiasing from the light the corner does not move
    ours_n, _ = fit_square_vertex(edge_blend=False)
    rows.append(("the same without light-view edge blending, per Adam step (ref: the same)", ours_n, ref))
    return rows


if __name__ == "__main__":
    import mitsuba_plugins
    mitsuba_plugins.register()
    which = sys.argv[1:] or ["light", "rotation"]
    if "light" in which:
        fit_shadow_light()
    if "rotation" in which:
        fit_rotation()
    if "square" in which:
        fit_square_vertex()
        fit_square_vertex(edge_blend=False)
    if "projective" in which:
        print("direct_projective per step", projective_step())
