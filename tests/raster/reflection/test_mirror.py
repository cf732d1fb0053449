"""Planar reflections (raster.mirror) against a noise-free Mitsuba reference
(ray casts through the pixel centres, one bounce on the conductor weighted by
its own sample weight, direct light with ray-test shadows: what Mitsuba's path
tracer converges to here) with a perfect and a gold conductor plane: the
stencil method matches it and shows no reflection outside the mirror; the
lecture's naive method does."""
import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

from mitsuba_plugins import ReliefError
from raster import mirror as mr

from _mirrorref import one_bounce
from _rayref import T, diffuse, interior, ray_cast, sensor, steady
from _shadowref import point


def _scene(material="none", res=(96, 72), bsdf=None, orthographic=False):
    d = {"mirror": {"type": "rectangle", "to_world": T().rotate([1, 0, 0], -90).scale(0.7),
                    "bsdf": bsdf or {"type": "conductor", "material": material}},
         "box": {"type": "cube", "to_world": T().translate([0.1, 0.55, -0.2]).rotate([0, 1, 0], 30).scale(0.35),
                 "bsdf": diffuse((0.8, 0.4, 0.2))},
         "cube": {"type": "cube", "to_world": T().translate([-0.6, 0.3, 0.5]).rotate([1, 1, 0], 30).scale(0.2),
                  "bsdf": diffuse((0.2, 0.5, 0.8))},
         "l": point((1.0, 2.5, 1.5), 8.0)}
    # depth 3: camera -> mirror -> object -> light; no other paths exist here
    # (convex objects that see only the mirror, a point light nothing can hit)
    cam = sensor(origin=(0.4, 1.6, 3.2), target=(0, 0, 0), res=res, spp=64)
    if orthographic:
        cam = {**cam, "type": "orthographic", "to_world": cam["to_world"] @ T().scale([1.3, 1.3, 1])}
        del cam["fov"]
    return mi.load_dict({"type": "scene", "integrator": {"type": "path", "max_depth": 3},
                         "sensor": cam, **d}, optimize=False)


@pytest.fixture(scope="module")
def mirror_scene():
    sc = _scene()
    return sc, one_bounce(sc, mirror=0), ray_cast(sc)


def _assert_matches(ours, ref, where):
    # float rounding of positions and normals
    err = np.abs(ours - ref["color"])[where]
    assert (err <= 1e-3 * np.abs(ref["color"][where]) + 1e-6).all(), err.max()


def test_stencil_method_matches_mitsuba(mirror_scene):
    sc, ref, cast = mirror_scene
    ours = np.asarray(mr.render(sc, "mirror", method="stencil").color)
    keep = steady(ref["first"], ref["seen"], ref["occluded"])
    reflecting = keep & ref["via_mirror"] & (ref["seen"] >= 0)
    assert reflecting.sum() > 200                       # the boxes are seen in the mirror
    _assert_matches(ours, ref, keep)
    # outside the mirror's pixels the stencil admits no reflection
    outside = _eroded(cast["shape_index"] == -1)
    assert np.abs(ours[outside]).max() == 0 and np.abs(ref["color"][outside]).max() == 0
    # step 1's stencil: the mirror's coverage, what stands in front included
    st = np.asarray(mr.render(sc, "mirror", method="stencil", spp=1).stencil) == 1
    assert (st != _stencil_ref(sc)).sum() <= 2 and st.sum() > (cast["shape_index"] == 0).sum() + 50


def _eroded(mask):
    """``mask`` pixels whose 3 x 3 neighbourhood is in ``mask`` (no partly covered pixels)."""
    out = mask.copy()
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            out &= np.roll(np.roll(mask, dy, 0), dx, 1)
    return out


def _stencil_ref(sc):
    """Pixels whose centre ray meets the mirror rectangle, whatever is in front."""
    mirror_only = mi.load_dict({"type": "scene", "sensor": sensor(origin=(0.4, 1.6, 3.2), target=(0, 0, 0),
                                                                 res=(96, 72)),
                                "mirror": {"type": "rectangle", "to_world": T().rotate([1, 0, 0], -90).scale(0.7)}})
    return ray_cast(mirror_only)["hit"]


def test_naive_method_shows_the_reflection_outside_the_mirror(mirror_scene):
    sc, ref, cast = mirror_scene
    naive = np.asarray(mr.render(sc, "mirror", method="naive", spp=4).color)
    stencil = np.asarray(mr.render(sc, "mirror", method="stencil", spp=4).color)
    outside = _eroded(cast["shape_index"] == -1)
    ghost = outside & (naive.mean(-1) > 0.02)
    assert ghost.sum() > 300                           # the inverted boxes below the mirror's edge
    assert np.abs(ref["color"][ghost]).max() == 0 and np.abs(stencil[ghost]).max() == 0
    # on the mirror both methods agree
    on = (cast["shape_index"] == 0) & interior(cast["shape_index"])
    assert np.abs(naive[on] - stencil[on]).max() < 1e-5


def test_fresnel_conductor_weights_the_reflection():
    sc = _scene("Au")
    ref = one_bounce(sc, mirror=0)
    ours = np.asarray(mr.render(sc, "mirror").color)
    keep = steady(ref["first"], ref["seen"], ref["occluded"])
    on = keep & ref["via_mirror"] & (ref["seen"] >= 0)
    assert on.sum() > 200
    # gold: red reflected more than blue, as Mitsuba's Fresnel weight has it
    lit = on & (ref["color"].max(-1) > 0.01)
    gold = ref["color"][lit] / one_bounce(_scene(), mirror=0)["color"][lit]
    assert lit.sum() > 50 and (gold[:, 0] > 1.5 * gold[:, 2]).all()
    _assert_matches(ours, ref, keep)


@pytest.mark.parametrize("case", ["plastic mirror", "orthographic"])
@pytest.mark.parametrize("method", ["stencil", "naive"])
def test_plastic_mirrors_and_orthographic_sensors(case, method):
    """A smooth plastic reflects F * specular_reflectance over its diffuse part
    (the mirror's own sample picked the diffuse lobe: no reflection at all);
    an orthographic camera's depth is its warped z' (the clip at the mirror
    plane read it as camera z: reflections dropped)."""
    if case == "plastic mirror":
        sc = _scene(bsdf={"type": "plastic", "diffuse_reflectance": {"type": "rgb", "value": [0.3, 0.2, 0.1]}})
    else:
        sc = _scene(orthographic=True)
    ref = one_bounce(sc, mirror=0)
    # 'bsdf': the plastic's own diffuse part as Mitsuba evaluates it
    ours = np.asarray(mr.render(sc, "mirror", method=method, shading="bsdf").color)
    keep = steady(ref["first"], ref["seen"], ref["occluded"])
    reflecting = keep & ref["via_mirror"] & (ref["seen"] > 0)
    assert reflecting.sum() > 200
    if method == "naive":
        keep &= ref["first"] == 0          # the naive method shows reflections beside the mirror too
    keep &= ref["mirror_occluded"] == 0    # shadows='none': the mirror's own diffuse part is unshadowed
    _assert_matches(ours, ref, keep)


def test_naive_method_with_nothing_in_front_of_the_mirror():
    sc = _scene()
    for shape in sc.shapes()[1:]:
        params = mi.traverse(sc)
        params[f"{shape.id()}.vertex_positions"] = dr.ravel(
            dr.unravel(mi.Point3f, params[f"{shape.id()}.vertex_positions"]) - mi.Vector3f(0, 3, 0))
        params.update()
    ref = one_bounce(sc, mirror=0)
    assert not (ref["via_mirror"] & (ref["seen"] > 0)).any()
    ours = np.asarray(mr.render(sc, "mirror", method="naive").color)
    _assert_matches(ours, ref, steady(ref["first"], ref["seen"], ref["occluded"]))


def test_bad_mirrors_are_refused(mirror_scene):
    sc, _, _ = mirror_scene
    with pytest.raises(ReliefError, match="no shape"):
        mr.render(sc, "window")
    with pytest.raises(ReliefError, match="not planar"):
        mr.render(sc, "box")
    for bad in ("red", [1, 2], -0.5, True, [0.5, "x", 1]):
        with pytest.raises(ReliefError, match=r"^raster.mirror: reflectance: expected a non-negative number or three"):
            mr.render(sc, "mirror", reflectance=bad)
    with pytest.raises(ReliefError, match="method"):
        mr.render(sc, "mirror", method="fancy")


def test_cli_refuses_options_a_mirror_render_would_ignore(tmp_path, capsys):
    from relief.cli import main
    out = tmp_path / "m.exr"
    for extra in (["--cull", "front"], ["--lighting", "tangent"], ["--reflections", "none"]):
        assert main(["raster", "mirror", "--mirror", "mirror", "-o", str(out), *extra]) == 2
        err = capsys.readouterr().err
        assert f"--mirror: {extra[0]} cannot be combined with a planar mirror" in err and "Traceback" not in err
        assert not out.exists()
