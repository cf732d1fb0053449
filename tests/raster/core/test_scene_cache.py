"""raster.render(mi_scene) keeps the scene's import (raster.core.scene_cache) and
picks up every kind of parameter update (mi.traverse + params.update()):
after each, the frame equals the one of a fresh import,
raster.render(raster.load(scene)), bit for bit, and differs from the frame
before the update."""
import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

import raster
from mitsuba_plugins import ReliefError
from raster import mirror as mr
from raster.core import scene_cache

from _rayref import T, diffuse, mesh, scene, sensor
from _shadowref import point, spot


def _lumpy_ball(rng, n_phi=12, n_theta=8):
    """A closed latitude-longitude mesh with random radii (one vertex per pole)."""
    th = np.linspace(0, np.pi, n_theta + 1)[1:-1]
    ph = np.linspace(0, 2 * np.pi, n_phi, endpoint=False)
    Th, Ph = np.meshgrid(th, ph, indexing="ij")
    dirs = np.concatenate([[[0, 1, 0]], np.stack([np.sin(Th) * np.cos(Ph), np.cos(Th), np.sin(Th) * np.sin(Ph)],
                                                 -1).reshape(-1, 3), [[0, -1, 0]]])
    P = dirs * rng.uniform(0.35, 0.5, (len(dirs), 1)) + [0.6, 0.5, 0.2]
    ring = lambda i, j: 1 + i * n_phi + j % n_phi
    F = [[0, ring(0, j + 1), ring(0, j)] for j in range(n_phi)]
    for i in range(n_theta - 2):
        for j in range(n_phi):
            F += [[ring(i, j), ring(i, j + 1), ring(i + 1, j)], [ring(i, j + 1), ring(i + 1, j + 1), ring(i + 1, j)]]
    last = len(P) - 1
    F += [[last, ring(n_theta - 2, j), ring(n_theta - 2, j + 1)] for j in range(n_phi)]
    return P, np.asarray(F)


def _scene(rng):
    P, F = _lumpy_ball(rng)
    img = rng.random((16, 16, 3)).astype(np.float32)
    d = {"floor": {"type": "rectangle", "to_world": T().rotate([1, 0, 0], -90).scale(2),
                   "bsdf": {"type": "diffuse", "reflectance": {"type": "bitmap", "bitmap": mi.Bitmap(img)}}},
         "lumpy": mesh("lumpy", P, F, bsdf=diffuse(rng.uniform(0.2, 0.9, 3))),
         "box": {"type": "cube", "to_world": T().translate([-0.6, 0.3, -0.2]).rotate([0, 1, 0], 30).scale(0.3),
                 "bsdf": diffuse(rng.uniform(0.2, 0.9, 3))},
         "ball": {"type": "sphere", "center": [-0.2, 0.25, 0.7], "radius": 0.25, "bsdf": diffuse((0.5, 0.6, 0.7))},
         "mirror": {"type": "rectangle", "to_world": T().translate([0, 0.6, -1.2]).scale(0.6),
                    "bsdf": {"type": "conductor", "material": "none"}},
         "bulb": point((1.0, 2.5, 1.5), 8.0),
         "cone": spot((-1.5, 2.5, 1.0), (0, 0, 0), cutoff=45.0, i=6.0)}
    return scene(d, sensor(origin=(0.4, 1.8, 3.2), target=(0, 0.3, 0), res=(40, 30), spp=4))


def _updates(rng):
    """(parameter, new value) per kind of parameter."""
    P = lambda params: np.asarray(params["lumpy.vertex_positions"])
    return {
        "vertex_positions": lambda p: mi.Float((P(p) + rng.normal(0, 0.03, P(p).shape)).astype(np.float32)),
        "faces": lambda p: mi.UInt32(np.asarray(p["lumpy.faces"]).reshape(-1, 3)[:, ::-1].ravel()),   # winding
        "to_world": lambda p: mi.Transform4f().translate([0.3, 0.2, 0.1]) @ p["ball.to_world"],
        "data": lambda p: mi.TensorXf(rng.random((16, 16, 3)).astype(np.float32)),
        "value": lambda p: mi.Color3f(*[float(x) for x in rng.uniform(0.2, 0.9, 3)]),
        "position": lambda p: mi.Point3f(-0.5, 2.0, 2.0),
        "intensity.value": lambda p: mi.Color3f(3.0, 5.0, 9.0),
        "cone.to_world": lambda p: T().look_at(origin=[1.5, 2.5, -0.5], target=[0, 0, 0], up=[0, 1, 0]),
        "sensor.to_world": lambda p: T().look_at(origin=[-1.0, 1.5, 3.0], target=[0, 0.4, 0], up=[0, 1, 0]),
        "x_fov": lambda p: mi.Float(55.0),
    }


KEYS = {"vertex_positions": "lumpy.vertex_positions", "faces": "lumpy.faces", "to_world": "ball.to_world",
        "data": "floor.bsdf.reflectance.data", "value": "box.bsdf.reflectance.value",
        "position": "bulb.position", "intensity.value": "bulb.intensity.value",
        "cone.to_world": "cone.to_world", "sensor.to_world": "sensor.to_world", "x_fov": "sensor.x_fov"}

# each frame kind reads the parameters through a different pass
FRAMES = {
    "map": lambda s: raster.render(s, shadows="map", texture_filter="trilinear"),
    "volume": lambda s: raster.render(s, shadows="volume-zpass", shading="bsdf"),
    "mirror": lambda s: mr.render(s, "mirror", method="stencil"),
    "polygons": lambda s: raster.render(s, shadows="polygons"),
}


def _frame(fn, s):
    return {k: np.asarray(v) for k, v in fn(s).numpy().items()}


def _equal(a, b):
    return a.keys() == b.keys() and all(np.array_equal(a[k], b[k], equal_nan=True) for k in a)


@pytest.mark.parametrize("frame", list(FRAMES))
def test_updates_of_every_kind_equal_a_fresh_import(frame):
    rng = np.random.default_rng(list(FRAMES).index(frame))
    sc = _scene(rng)
    params = mi.traverse(sc)
    fn = FRAMES[frame]
    before = _frame(fn, sc)
    assert _equal(_frame(fn, sc), before)                 # kept: the same frame again
    for kind, make in _updates(rng).items():
        key = KEYS[kind]
        params[key] = make(params)
        params.update()
        kept = _frame(fn, sc)
        fresh = _frame(fn, raster.load(sc))
        assert _equal(kept, fresh), f"{frame}: after an update of {key}"
        assert not _equal(kept, before), f"{frame}: an update of {key} changed nothing"
        before = kept


def test_the_import_is_kept_and_refreshed_by_kind():
    """No change: the same SceneData; a sensor update: the same SceneData with
    a new camera; a geometry update: a new SceneData (what was derived from
    the old positions goes with it) with the materials kept."""
    sc = _scene(np.random.default_rng(9))
    params = mi.traverse(sc)
    a = scene_cache.scene_data(sc)
    assert scene_cache.scene_data(sc) is a
    cam = a.camera
    params["sensor.x_fov"] = 50.0
    params.update()
    assert scene_cache.scene_data(sc) is a and a.camera is not cam
    params["box.bsdf.reflectance.value"] = mi.Color3f(0.1, 0.2, 0.3)
    params.update()
    assert scene_cache.scene_data(sc) is a
    params["lumpy.vertex_positions"] = mi.Float(np.asarray(params["lumpy.vertex_positions"]) * 1.01)
    params.update()
    b = scene_cache.scene_data(sc)
    assert b is not a and all(p.material is q.material for p, q in zip(a.parts, b.parts))
    assert scene_cache.scene_data(sc, sphere_segments=16) is not b       # other import options
    assert scene_cache.scene_data(sc) is b
    box = next(s for s in sc.shapes() if s.id() == "box")
    box.set_bsdf(mi.load_dict({"type": "conductor"}))                     # not a parameter
    assert scene_cache.scene_data(sc) is not b
    assert _equal(_frame(FRAMES["map"], sc), _frame(FRAMES["map"], raster.load(sc)))


def test_updates_inside_shape_groups_equal_a_fresh_import():
    """A shape group's member and its instances are the scene's geometry too:
    a member's vertex_positions and an instance's to_world, updated, give
    the frame of a fresh import (the group is the scene's child, not the
    instance's)."""
    rng = np.random.default_rng(4)
    P, F = _lumpy_ball(rng)
    sc = scene({"group": {"type": "shapegroup", "lumpy": mesh("lumpy", P, F, bsdf=diffuse((0.6, 0.5, 0.4)))},
                "a": {"type": "instance", "shapegroup": {"type": "ref", "id": "group"},
                      "to_world": T().translate([-0.7, 0.0, 0.0])},
                "b": {"type": "instance", "shapegroup": {"type": "ref", "id": "group"},
                      "to_world": T().translate([0.5, 0.1, -0.4]).scale(0.8)},
                "floor": {"type": "rectangle", "to_world": T().rotate([1, 0, 0], -90).scale(2),
                          "bsdf": diffuse((0.7,) * 3)},
                "light": point((1.0, 3.0, 2.0), 12.0)},
               sensor(origin=(0.0, 1.2, 3.5), target=(0.0, 0.3, 0.0), res=(40, 40)))
    params = mi.traverse(sc)
    member = next(k for k in params.keys() if k.endswith("lumpy.vertex_positions"))
    updates = {member: lambda p: mi.Float(np.asarray(p[member]) * rng.uniform(0.9, 1.1, dr.width(p[member]))),
               "b.to_world": lambda p: mi.Transform4f().translate([0.3, 0.2, 0.1]) @ p["b.to_world"]}
    before = _frame(FRAMES["map"], sc)
    for key, make in updates.items():
        params[key] = make(params)
        params.update()
        kept = _frame(FRAMES["map"], sc)
        assert _equal(kept, _frame(FRAMES["map"], raster.load(sc))), f"after an update of {key}"
        assert not _equal(kept, before), f"an update of {key} changed nothing"
        before = kept


def test_gradients_reach_updated_positions():
    """Positions set with gradients enabled are the ones rendered (a new AD
    variable on the same values is an update too)."""
    sc = _scene(np.random.default_rng(4))
    params = mi.traverse(sc)
    raster.render(sc).numpy()
    P = params["lumpy.vertex_positions"]
    dr.enable_grad(P)
    params.update()
    loss = dr.sum(raster.render(sc).color, axis=None)
    dr.backward(loss)
    assert np.abs(np.asarray(dr.grad(P))).max() > 0


def test_repeated_gradients_of_vertex_positions():
    """A mesh's ``params[key]`` refers to the shape's own buffer, which the next
    assignment replaces: unless the kept state holds its own reference, a new
    value can reuse the old one's ids and be taken for unchanged (the second
    gradient came back zero, from a stale import on the first one's graph)."""
    sc = scene({"box": {"type": "cube", "to_world": T().translate([0, 0.5, 0]).scale(0.4), "bsdf": diffuse((0.6,) * 3)},
                "floor": {"type": "rectangle", "to_world": T().rotate([1, 0, 0], -90).scale(2), "bsdf": diffuse((0.7,) * 3)},
                "lamp": point([0.5, 2.0, 0.5], 5.0)}, sensor(res=(24, 24)))
    params = mi.traverse(sc)
    base = mi.Float(params["box.vertex_positions"])
    n = dr.width(base) // 3

    def translate(d):
        params["box.vertex_positions"] = base + dr.ravel(mi.Point3f(d) + dr.zeros(mi.Point3f, n))
        params.update()
    grads = []
    for _ in range(3):
        th = mi.Vector3f(0.0)
        dr.enable_grad(th)
        translate(th)
        dr.backward(dr.sum(raster.render(sc).color, axis=None))
        grads.append(np.array(dr.grad(th)).ravel())
        translate(mi.Vector3f(0.0))
    print(grads)
    assert np.abs(grads[0]).max() > 0
    for g in grads[1:]:
        assert np.allclose(g, grads[0], rtol=1e-4, atol=1e-6 * np.abs(grads[0]).max())


def test_import_options_given_for_a_scene_data_are_its_own_or_refused():
    """raster.render(raster.load(sc), light_samples=4) rendered with the
    import's 64 samples without a word (0.034 off the import with 4); the
    other import options (sensor, sphere and disk tessellation) alike."""
    rng = np.random.default_rng(11)
    d = {"floor": {"type": "rectangle", "to_world": T().rotate([1, 0, 0], -90).scale(2),
                   "bsdf": diffuse((0.6, 0.6, 0.6))},
         "ball": {"type": "sphere", "center": [0, 0.4, 0], "radius": 0.4, "bsdf": diffuse((0.5, 0.6, 0.7))},
         "plate": {"type": "disk", "to_world": T().translate([0.7, 0.01, 0.4]).rotate([1, 0, 0], -90).scale(0.3),
                   "bsdf": diffuse((0.8, 0.3, 0.2))},
         "lamp": {"type": "rectangle", "to_world": T().translate([0, 2, 0]).rotate([1, 0, 0], 90).scale(0.5),
                  "emitter": {"type": "area", "radiance": {"type": "rgb", "value": 5.0}}}}
    sc = scene(dict(d, second=sensor(origin=(1.5, 2.0, 3.0), target=(0, 0.3, 0), res=(24, 18))),
               sensor(origin=(0.0, 2.0, 3.0), target=(0, 0.3, 0), res=(24, 18)))
    options = {"light_samples": 4, "sensor": 1, "sphere_segments": 6, "disk_segments": 5}
    for name, value in rng.permutation(list(options.items())).tolist():
        value = int(value)
        own = raster.load(sc, **{name: value})
        # the import's own value is accepted and is what it renders with
        assert _equal(_frame(lambda s: raster.render(s, shadows="map", **{name: value}), own),
                      _frame(lambda s: raster.render(s, shadows="map"), own))
        with pytest.raises(ReliefError, match=rf"raster: {name}=\d+: this SceneData was imported with {name}=\d+; "
                                 r"pass import options to raster.load"):
            raster.render(raster.load(sc), **{name: value})
        # the mi.Scene with the option renders as its own import does
        assert _equal(_frame(lambda s: raster.render(s, shadows="map", **{name: value}), sc),
                      _frame(lambda s: raster.render(s, shadows="map"), own))
    with pytest.raises(ReliefError, match=r"raster: light_samples=4: this SceneData"):
        mr.render(raster.load(sc), "floor", light_samples=4)
    # the sensor object an index chose is that import's sensor too
    data = raster.load(sc, sensor=1)
    assert _equal(_frame(lambda s: raster.render(s, sensor=sc.sensors()[1]), data),
                  _frame(lambda s: raster.render(s), data))
    with pytest.raises(ReliefError, match=r"^raster: sensor=<\w+ '[^']*'>: this SceneData was imported with "
                                          r"sensor=1; pass import options[^\n]*$"):
        raster.render(data, sensor=sc.sensors()[0])
