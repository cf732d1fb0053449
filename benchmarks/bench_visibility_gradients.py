"""Visibility gradients: raster (edge blending, moment shadow maps) against Mitsuba direct_projective, per gradient step, with the error against central differences of Mitsuba direct renders; and the fits only relief can do."""
from __future__ import annotations

import time

import numpy as np

RES = (64, 48)


def _scene(area: bool):
    from scenes.common import T, diffuse, scene, sensor
    lights = {
        "lamp": {"type": "rectangle", "to_world": T().look_at(origin=[0.4, 2.0, 0.6], target=[0, -0.5, 0],
                                                             up=[0, 0, 1]).scale(0.1),
                 "emitter": {"type": "area", "radiance": {"type": "rgb", "value": 60.0}}},
        "bulb": {"type": "point", "position": [-0.5, 2.0, 1.5], "intensity": {"type": "rgb", "value": 3.0}},
    } if area else {
        "bulb": {"type": "point", "position": [0.4, 2.0, 0.6], "intensity": {"type": "rgb", "value": 8.0}}}
    return scene({
        "floor": {"type": "rectangle", "to_world": T().translate([0, -0.5, 0]).rotate([1, 0, 0], -90).scale(2.0),
                  "bsdf": diffuse((0.7, 0.7, 0.7))},
        "box": {"type": "cube", "to_world": T().rotate([0, 1, 0], 25).scale(0.3), "bsdf": diffuse((0.8, 0.4, 0.2))},
        **lights}, sensor(origin=(0, 2.0, 4.0), target=(0, -0.3, 0), res=RES), integrator="direct_projective")


def _gradients(area, spp_mitsuba=64, reps=3):
    import drjit as dr
    import mitsuba as mi
    from inverse import gradient_check as tv
    sc = _scene(area)
    motion = tv.Motion(sc, "box")
    w = tv.smooth_weights((RES[1], RES[0]), seed=1)
    fd = np.array([(tv.mitsuba_fd(sc, motion.set, e, 0.03, spp=512) * w).sum() for e in np.eye(3)])

    def ours():
        return tv.raster_gradient(sc, motion.set, w, spp=16, shadows="map", light_samples=16)

    def projective():
        th = mi.Vector3f(0.0)
        dr.enable_grad(th)
        motion.set(th)
        img = mi.render(sc, spp=spp_mitsuba, seed=0, seed_grad=1, params=motion.params)
        dr.backward(dr.sum(img * mi.TensorXf(w), axis=None))
        g = np.array(dr.grad(th)).ravel()
        motion.set(mi.Vector3f(0.0))
        return g

    out = {}
    for name, f in (("raster", ours), ("direct_projective", projective)):
        f()                                       # compile
        t0 = time.perf_counter()
        for _ in range(reps):
            g = f()
        out[name] = ((time.perf_counter() - t0) / reps, g)
    return fd, out


def run():
    rows = []
    for area in (False, True):
        rows.append(_row(area))
    out, _ = area_light_task()
    ours = out["raster 4 spp, 16 light samples"][0]
    for name, (sec, _) in out.items():
        if name.startswith("direct_projective"):
            rows.append((f"area-light task (redner test_shadow_light), raster vs {name}, per gradient step", ours, sec))
    return rows


def _row(area):
    fd, out = _gradients(area)
    label = "area + point light" if area else "point light"
    for name, (sec, g) in out.items():
        err = np.abs(g - fd).max() / np.linalg.norm(fd)
        cos = float(g @ fd / (np.linalg.norm(g) * np.linalg.norm(fd)))
        print(f"{label}, {name}: gradient {np.round(g, 3)} vs finite difference {np.round(fd, 3)}: cosine {cos:.4f}, "
              f"max component error {100 * err:.1f} % of |fd|, {sec * 1e3:.0f} ms per step")
    return (f"cube translation gradient, {label} (raster 16 spp / direct_projective 64 spp)",
            out["raster"][0], out["direct_projective"][0])


def area_light_task(eps=0.1, fd_spp=1024, spps=(4, 16), reps=2):
    """redner's test_shadow_light (benchmarks.bench_fit_shadows): d(image mean)/d(light
    translation) by raster and by direct_projective at a few spp, each against
    central differences of Mitsuba direct (same seed), with CPU time per step."""
    import drjit as dr
    import mitsuba as mi
    import raster
    from benchmarks.bench_fit_shadows import shadow_light_scene
    sc = shadow_light_scene(integrator="direct_projective")
    params = mi.traverse(sc)
    base = mi.Transform4f(params["light.to_world"])

    def move(d):
        params["light.to_world"] = mi.Transform4f().translate(d) @ base
        params.update()
    direct = mi.load_dict({"type": "direct"})
    fd = []
    for e in np.eye(3):
        m = []
        for s in (1, -1):
            move(mi.Vector3f(*[float(s * eps * x) for x in e]))
            m.append(float(np.array(mi.render(sc, integrator=direct, spp=fd_spp, seed=7)).mean()))
        fd.append((m[0] - m[1]) / (2 * eps))
    move(mi.Vector3f(0.0))
    fd = np.array(fd)

    def grad(render):
        th = mi.Vector3f(0.0)
        dr.enable_grad(th)
        move(th)
        dr.backward(dr.mean(render(), axis=None))
        g = np.array(dr.grad(th)).ravel()
        move(mi.Vector3f(0.0))
        return g

    def timed(render):
        grad(render)                                   # compile
        t0 = time.process_time()
        gs = [grad(render) for _ in range(reps)]
        return (time.process_time() - t0) / reps, gs[-1]
    out = {"raster 4 spp, 16 light samples": timed(lambda: raster.render(sc, spp=4, shadows="map",
                                                                          light_samples=16).color)}
    for spp in spps:
        out[f"direct_projective {spp} spp"] = timed(lambda: mi.render(sc, params=params, spp=spp, seed=1, seed_grad=2))
    for name, (sec, g) in out.items():
        err = np.abs(g - fd).max() / np.linalg.norm(fd)
        print(f"area-light task, {name}: gradient {np.round(g, 5)} vs finite difference {np.round(fd, 5)}: "
              f"max component error {100 * err:.1f} % of |fd|, {sec:.2f} s CPU per step")
    return out, fd


if __name__ == "__main__":
    import mitsuba_plugins
    mitsuba_plugins.register()
    for r in run():
        print(r)
