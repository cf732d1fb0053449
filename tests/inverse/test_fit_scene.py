"""inverse.fit_scene: a point light's position from one image of an object and
its shadow, the target rendered by Mitsuba's ``direct`` (Mitsuba itself gives
no gradient for a point light's position); checkpoints; bad input."""
import os
import sys

import mitsuba as mi
import numpy as np
import pytest

import inverse
from mitsuba_plugins import ReliefError

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "raster"))
from _rayref import T, diffuse, scene, sensor  # noqa: E402

TRUTH = np.array([0.4, 2.0, 0.6])
SQUARE_BOUND = 0.03     # on the floor, half a pixel there; measured 0.006-0.020 over seeds 0-29 (square_corner_fit)


def _mesh(V):
    from _rayref import mesh
    return mesh("caster", V, [[0, 1, 2], [0, 2, 3], [0, 3, 4]], bsdf=diffuse((0.5,) * 3))


def _scene(light_position, seed=0):
    rng = np.random.default_rng(seed)
    return scene({
        "floor": {"type": "rectangle", "to_world": T().translate([0, -0.5, 0]).rotate([1, 0, 0], -90).scale(2.0),
                  "bsdf": diffuse((0.7, 0.7, 0.7))},
        "box": {"type": "cube", "to_world": T().rotate([0, 1, 0], 90 * rng.random()).scale(0.3),
                "bsdf": diffuse(0.3 + 0.6 * rng.random(3))},
        "lamp": {"type": "point", "position": list(light_position), "intensity": {"type": "rgb", "value": 8.0}},
    }, sensor(origin=(0, 2.0, 4.0), target=(0, -0.3, 0), res=(32, 24)))


def test_point_light_position_from_its_shadow():
    target = np.array(mi.render(_scene(TRUTH), spp=512, seed=1))
    start = TRUTH + np.array([-0.4, 0.3, 0.4])
    sc = _scene(start)
    r = inverse.fit_scene(sc, [target], {"lamp.position": "value"}, iterations=24, lr=0.08)
    err = np.linalg.norm(r.value["lamp.position"] - TRUTH)
    print("light position error", np.linalg.norm(start - TRUTH), "->", err, "in", r.seconds, "s")
    assert r.losses[-1] < 0.2 * r.losses[0]
    assert err < 0.25 * np.linalg.norm(start - TRUTH)
    # the scene is left at the fitted value
    assert np.allclose(np.array(mi.traverse(sc)["lamp.position"]).ravel(), r.value["lamp.position"], atol=1e-5)


SQUARE = np.array([[-0.4, 2.0, -0.4], [0.4, 2.0, -0.4], [0.4, 2.0, 0.4], [-0.4, 2.0, 0.4]])
LAMP = np.array([0.0, 4.0, 0.0])


def _square_scene(vertices):
    """Worchel & Alexa's Fig. 5 set-up: a square caster (two triangles) above a
    floor under a point light, seen only through its shadow (the eye below it)."""
    from _rayref import mesh
    return scene({
        "floor": {"type": "rectangle", "to_world": T().rotate([1, 0, 0], -90).scale(2.0), "bsdf": diffuse((0.7,) * 3)},
        "caster": mesh("caster", vertices, [[0, 1, 2], [0, 2, 3]], bsdf=diffuse((0.6,) * 3)),
        "lamp": {"type": "point", "position": list(LAMP), "intensity": {"type": "rgb", "value": 30.0}},
    }, sensor(origin=(0, 1.2, -0.01), target=(0, 0, 0), res=(32, 32), fov=80))


def _on_floor(p):
    """Where the light's ray through ``p`` meets the floor: what a shadow fixes of a point."""
    return LAMP + (p - LAMP) * (-LAMP[1] / (p - LAMP)[1])


def square_corner_fit(seed, iterations=60, lr=0.01):
    """One corner of the square moved in its plane by 0.1-0.2 in a random
    direction; ('vertex', i) fits it back from Mitsuba's image of the shadow.
    Returns (start error, final error) of the corner's shadow on the floor."""
    rng = np.random.default_rng(seed)
    i = int(rng.integers(4))
    a = rng.uniform(0, 2 * np.pi)
    target = np.array(mi.render(_square_scene(SQUARE), spp=256, seed=1))
    start = SQUARE.copy()
    start[i] += rng.uniform(0.1, 0.2) * np.array([np.cos(a), 0.0, np.sin(a)])
    r = inverse.fit_scene(_square_scene(start), [target], {"caster.vertex_positions": ("vertex", i)},
                          iterations=iterations, lr=lr)
    err = lambda p: float(np.linalg.norm(_on_floor(p) - _on_floor(SQUARE[i])))
    return err(start[i]), err(start[i] + r.value["caster.vertex_positions"])


def test_square_caster_corner_from_its_shadow():
    """Worchel & Alexa's Fig. 5: a vertex of a square caster from its shadow
    alone (the caster is out of the eye's view), the target by Mitsuba."""
    seed = int(np.random.SeedSequence().entropy % 10_000)
    e0, e1 = square_corner_fit(seed)
    print(f"seed {seed}: corner's shadow error {e0:.4f} -> {e1:.4f}")
    assert e1 <= SQUARE_BOUND, (seed, e0, e1)


def test_checkpoint_and_resume(tmp_path):
    target = np.zeros((24, 32, 3), np.float32)
    ck = str(tmp_path / "ck.npz")
    kw = dict(lr=0.05, checkpoint=ck, checkpoint_every=1)
    a = inverse.fit_scene(_scene(TRUTH), [target], {"lamp.position": "value"}, iterations=2, **kw)
    b = inverse.fit_scene(_scene(TRUTH), [target], {"lamp.position": "value"}, iterations=4, resume=True, **kw)
    whole = inverse.fit_scene(_scene(TRUTH), [target], {"lamp.position": "value"}, iterations=4, lr=0.05)
    assert [h["step"] for h in b.history] == [1, 2, 3, 4]
    assert b.history[:2] == a.history
    # the resumed fit is the uninterrupted one (Adam's moments restored)
    assert [h["value"] for h in b.history] == [h["value"] for h in whole.history]
    np.testing.assert_array_equal(b.value["lamp.position"], whole.value["lamp.position"])
    assert b.status == whole.status == "budget" and not b.converged
    with pytest.raises(ReliefError, match="another fit"):
        inverse.fit_scene(_scene(TRUTH), [target], {"lamp.position": "value"}, iterations=3, resume=True,
                          checkpoint=ck, lr=0.01)


def test_bad_input():
    sc = _scene(TRUTH)
    target = np.zeros((24, 32, 3), np.float32)
    with pytest.raises(ReliefError, match="no parameter 'lamp.pos'"):
        inverse.fit_scene(sc, [target], {"lamp.pos": "value"})
    with pytest.raises(ReliefError, match="expected 'value', 'translate'"):
        inverse.fit_scene(sc, [target], {"lamp.position": "spin"})
    with pytest.raises(ReliefError, match="targets\\[0\\]: expected an image of shape"):
        inverse.fit_scene(sc, [np.zeros((5, 5, 3))], {"lamp.position": "value"})
    for kw, match in [(dict(iterations=0), "iterations: expected an integer >= 1, got 0"),
                      (dict(lr=-1.0), "lr: expected a finite number > 0, got -1.0"),
                      (dict(lr=float("inf")), "lr: expected a finite number > 0"),
                      (dict(spp=0), "spp: expected an integer >= 1, got 0"),
                      (dict(spp=3), r"spp: expected a square \(1, 4, 9, ...\), got 3"),
                      (dict(shadows="soft"), r"^fit_scene: shadows: expected one of"),
                      (dict(raster_options={"bogus": 1}), r"^fit_scene: raster_options: 'bogus' not an option"),
                      (dict(raster_options={"spp": 4}), r"^fit_scene: raster_options: 'spp' not an option")]:
        with pytest.raises(ReliefError, match=match):
            inverse.fit_scene(sc, [target], {"lamp.position": "value"}, **kw)


def test_cli_rejects_a_bad_fit_spec(tmp_path, capsys):
    from relief.cli import main
    rc = main(["fit", "scene", "default", "--target", str(tmp_path / "t.exr"), "--fit", "lamp.position=spin"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "--fit 'lamp.position=spin': expected value, translate, rotate:AX,AY,AZ or vertex:I" in err
    assert "Traceback" not in err
    from relief.cmd_fit_scene import parse_fit
    assert parse_fit(["caster.vertex_positions=vertex:2"]) == {"caster.vertex_positions": ("vertex", 2)}
    with pytest.raises(ReliefError, match="expected vertex:I"):
        parse_fit(["caster.vertex_positions=vertex:two"])


def test_vertex_latent_moves_that_vertex_alone():
    """('vertex', i): the offset lands on vertex i of vertex_positions, every
    other coordinate stays, and the gradient reaches the offset from that
    vertex's coordinates only (against numpy)."""
    import drjit as dr
    from inverse.fit_scene import _Latent
    rng = np.random.default_rng()
    V = rng.standard_normal((5, 3)).astype(np.float32)
    sc = scene({"caster": _mesh(V)},
               sensor(origin=(0, 0, 4.0), target=(0, 0, 0), res=(8, 8)))
    tp = mi.traverse(sc)
    i = int(rng.integers(5))
    lat = _Latent(tp, "caster.vertex_positions", ("vertex", i))
    x = mi.Float(rng.standard_normal(3).astype(np.float32))
    dr.enable_grad(x)
    lat.apply(tp, x)
    moved = np.array(dr.detach(tp["caster.vertex_positions"])).reshape(-1, 3)
    want = V.copy()
    want[i] += np.array(x)
    assert np.allclose(moved, want, atol=1e-6)
    w = rng.standard_normal(15).astype(np.float32)
    dr.backward(dr.sum(tp["caster.vertex_positions"] * mi.Float(w)))
    assert np.allclose(np.array(dr.grad(x)), w.reshape(5, 3)[i], atol=1e-6)
    with pytest.raises(ReliefError, match="vertex: expected an index in \\[0, 5\\)"):
        _Latent(tp, "caster.vertex_positions", ("vertex", 5))
