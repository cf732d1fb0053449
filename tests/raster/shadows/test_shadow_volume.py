"""Stencil shadow volumes (raster.shadows.volume) against Mitsuba ray tests
(scene.ray_test from every visible point towards every light): the three
counting variants where their assumptions hold, the lecture's failure cases
(camera inside a volume: depth pass wrong, depth fail right; XOR wrong where
volumes overlap), open / boundary / non-manifold meshes, a light inside the
scene's bounds and inside a closed mesh, S_i in the illumination model."""
import importlib

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

import raster
from raster.core import rasterize
from raster.core import homogeneous as sv_homogeneous
from raster.shadows import volume_mask as sv_volume_mask
from raster.core import topology as sv_topology
from raster.shadows import volume as sv
from raster.core.rasterize import Target
from _rayref import T, diffuse, mesh, ray_cast, scene, sensor, steady
from _shadowref import (GROUND, boxes, comparable, crossings, disagreement, layered_direct, occlusion, point,
                        spot, sun, unit)

_render = importlib.import_module("raster.core.passes")
from raster.core import passes as _passes  # noqa: E402
SUN = unit((0.4, 1.0, 0.6))
LIGHTS = {"bulb": point((1, 3, 1.5)), "sun": sun(SUN), "spot": spot((-2, 3, 1), (0, 0, 0), 40)}
REF = [("point", (1, 3, 1.5)), ("directional", SUN), ("point", (-2, 3, 1))]
# the README's bound for depth pass and depth fail against ray tests (fraction of
# the comparable light-facing pixels; measured 0 to 4.7e-5 over these scenes)
COUNTING_DISAGREEMENT = 4.7e-5


@pytest.fixture(scope="module")
def three_lights():
    return boxes(lights=LIGHTS)


@pytest.mark.parametrize("method", ["zpass", "zfail"])
def test_counting_variants_match_ray_tests_for_several_lights(three_lights, method):
    f = raster.render(three_lights, shadows=f"volume-{method}")
    assert np.asarray(f.lit).shape == (192, 256, 3)
    for frac, facing, shadowed in disagreement(f, three_lights, REF):
        assert facing > 20000 and shadowed > 300
        assert frac <= COUNTING_DISAGREEMENT


def test_xor_right_without_overlap_wrong_where_volumes_overlap():
    L = (4.0, 2.0, -2.4)
    both = boxes(lights={"l": point(L)})
    ref = occlusion(both, [("point", L)])[0]
    # one box alone: its volume overlaps no other, XOR is right
    single = boxes(lights={"l": point(L)}, box2=None)
    (frac, _, shadowed), = disagreement(raster.render(single, shadows="volume-xor"), single, [("point", L)])
    assert shadowed > 1000 and frac <= 1e-4
    # both boxes: where both shadows fall the count is 2, the parity 0
    ra = occlusion(single, [("point", L)])[0]
    rb = occlusion(boxes(lights={"l": point(L)}, box=None), [("point", L)])[0]
    fx = raster.render(both, shadows="volume-xor")
    fz = raster.render(both, shadows="volume-zfail")
    ok = comparable(fx, both) & ref["facing"]
    overlap = ok & ra["occluded"] & rb["occluded"]
    xor_shadow = np.asarray(fx.lit)[..., 0] < 0.5
    zfail_shadow = np.asarray(fz.lit)[..., 0] < 0.5
    assert overlap.sum() > 50
    assert (xor_shadow[overlap] == False).mean() > 0.95            # noqa: E712 (lit: wrong)
    assert (zfail_shadow[overlap] == True).mean() > 0.95           # noqa: E712 (right)
    assert np.asarray(fz.stencil)[overlap].max() == 2
    rest = ok & ~overlap
    assert ((xor_shadow != ref["occluded"]) & rest).sum() <= 1e-4 * rest.sum()


def test_camera_inside_a_volume_depth_fail_right_depth_pass_wrong():
    L = (3.0, 1.2, 0.2)
    sc = scene({"ground": {**GROUND, "to_world": T().rotate([1, 0, 0], -90).scale(6)},
                "box": {"type": "cube", "to_world": T().translate([0, 0.6, 0]).scale(0.5),
                        "bsdf": diffuse((0.8, 0.4, 0.2))},
                "l": point(L)},
               sensor(origin=(-2.5, 0.5, 0.3), target=(0, 0.6, 0), res=(160, 120), spp=1))
    ref = occlusion(sc, [("point", L)])[0]
    assert ref["occluded"][ref["facing"]].mean() > 0.2           # the camera looks out of the shadow
    (fz, _, _), = disagreement(raster.render(sc, shadows="volume-zfail"), sc, [("point", L)])
    (fp, _, _), = disagreement(raster.render(sc, shadows="volume-zpass"), sc, [("point", L)])
    assert fz <= COUNTING_DISAGREEMENT
    assert fp > 0.5           # the count misses the volume the camera starts in: inverted



@pytest.mark.parametrize("mirror", [1, -1], ids=["wound-outwards", "wound-inwards"])
def test_depth_fail_shadows_the_inside_of_a_closed_mesh_seen_from_within(mirror):
    """The eye inside a closed box, or the near plane cutting into it: its
    inner sides lie in its own shadow.  A mirroring to_world winds Mitsuba's
    cube inwards; its volume was then capped on the far faces, which left the
    box's inside out of it (every inner pixel lit)."""
    box = {"type": "cube", "to_world": T().translate([0.5, 0.55, 0.5]).scale([0.5 * mirror, 0.5, 0.5]),
           "bsdf": diffuse((0.5, 0.5, 0.5))}
    lights = {"bulb": (point((1.6, 3.0, 1.4)), ("point", (1.6, 3.0, 1.4))),
              "sun": (sun(unit((0.3, 1.0, 0.2))), ("directional", unit((0.3, 1.0, 0.2))))}
    views = {"inside": ((0.6, 0.7, 0.6), 0.01), "near plane cuts": ((1.1, 0.9, 1.3), 0.45)}
    for name, (origin, near) in views.items():
        for emitter, ref in lights.values():
            cam = sensor(origin=origin, target=(-0.5, 0.2, -0.5), res=(48, 40), spp=1)
            cam["near_clip"] = near
            sc = scene({"ground": {**GROUND, "to_world": T().rotate([1, 0, 0], -90).scale(4)}, "box": box,
                        "l": emitter}, cam)
            (frac, facing, shadowed), = disagreement(raster.render(sc, shadows="volume-zfail"), sc, [ref])
            assert shadowed > 300, (name, ref, shadowed)
            assert frac <= COUNTING_DISAGREEMENT, (name, ref, mirror, frac, facing)


def _open_box(size=1.0, h=0.8):
    s = size
    P = [(-s, 0, -s), (s, 0, -s), (s, 0, s), (-s, 0, s), (-s, h, -s), (s, h, -s), (s, h, s), (-s, h, s)]
    F = [(0, 1, 2), (0, 2, 3),                       # floor (no lid)
         (0, 4, 5), (0, 5, 1), (1, 5, 6), (1, 6, 2), (2, 6, 7), (2, 7, 3), (3, 7, 4), (3, 4, 0)]
    return np.array(P, float), np.array(F)


def _fin():
    # three quads sharing the edge x = 0, z = 0: a non-manifold edge with six faces on it
    P = [(0, 0, 0), (0, 1, 0), (0.8, 0, 0), (0.8, 1, 0), (-0.4, 0, 0.7), (-0.4, 1, 0.7), (-0.4, 0, -0.7),
         (-0.4, 1, -0.7)]
    F = [(0, 2, 3), (0, 3, 1), (0, 1, 5), (0, 5, 4), (0, 6, 7), (0, 7, 1)]
    return np.array(P, float), np.array(F)


def _tent():
    # a pyramid without its base: boundary edges all round
    P = [(-0.5, 0, -0.5), (0.5, 0, -0.5), (0.5, 0, 0.5), (-0.5, 0, 0.5), (0, 0.9, 0)]
    F = [(0, 4, 1), (1, 4, 2), (2, 4, 3), (3, 4, 0)]
    return np.array(P, float), np.array(F)


def _place(PF, offset, scale=1.0):
    P, F = PF
    return P * scale + np.asarray(offset, float), F


@pytest.fixture(scope="module")
def open_meshes():
    L = (-1.2, 0.5, 0.1)     # inside the open box: inside the scene's bounding box
    shapes = {
        "ground": GROUND,
        "open_box": mesh("open_box", *_place(_open_box(), (-1.2, 0.0, 0.0), 0.7)),
        "fin": mesh("fin", *_place(_fin(), (1.0, 0.0, -0.5))),
        "tent": mesh("tent", *_place(_tent(), (0.6, 0.0, 1.2))),
        "l": point(L), "l2": point((2.0, 2.5, 2.0)),
    }
    sc = scene(shapes, sensor(origin=(0.0, 5.5, 4.0), target=(0, 0, 0), res=(256, 192), spp=1))
    return sc, [("point", L), ("point", (2.0, 2.5, 2.0))]


@pytest.mark.parametrize("method", ["zpass", "zfail", "xor"])
def test_open_boundary_and_non_manifold_meshes(open_meshes, method):
    sc, ref = open_meshes
    data = raster.load(sc)
    topo = sv_topology.topology(data)
    assert topo.part_closed == [False, False, False, False]
    f = raster.render(data, shadows=f"volume-{method}")
    res = disagreement(f, sc, ref)
    if method == "xor":
        # the open box's walls overlap in their volumes: XOR gives the parity of
        # the sheets crossed on the way to the light, wrong where it is even
        ok = comparable(f, sc)
        for j, (_, L) in enumerate(ref):
            count = crossings(sc, L)
            m = ok & occlusion(sc, [ref[j]])[0]["facing"]
            xor_shadow = np.asarray(f.lit)[..., j] < 0.5
            assert ((xor_shadow != (count % 2 == 1)) & m).sum() <= 1e-4 * m.sum()
            assert (m & (count >= 2) & (count % 2 == 0)).sum() > 300       # overlaps: lit by XOR, wrongly
        return
    for frac, facing, shadowed in res:
        assert shadowed > 300
        assert frac <= COUNTING_DISAGREEMENT


def test_light_inside_a_closed_mesh_shadows_everything_outside():
    L = (0.0, 0.8, 0.0)
    sc = scene({"ground": GROUND,
                "cage": {"type": "cube", "to_world": T().translate([0, 0.8, 0]).scale(0.4),
                         "bsdf": diffuse((0.5, 0.5, 0.5))},
                "l": point(L)},
               sensor(origin=(0.5, 5.0, 4.0), target=(0, 0, 0), res=(128, 96), spp=1))
    data = raster.load(sc)
    assert sv_topology.topology(data).part_closed == [False, True]
    f = raster.render(data, shadows="volume-zfail")
    (frac, facing, shadowed), = disagreement(f, sc, [("point", L)])
    assert facing > 5000 and shadowed == facing and frac == 0


def test_front_caps_are_bit_identical_to_the_depth_pass(three_lights):
    data = raster.load(three_lights)
    target = Target.for_spp(data.camera.width, data.camera.height, 1)
    c = data.camera.opaque()
    _, zbuf = _passes.geometry_pass(data, target, c=c)
    vol = sv.build(data, sv.HardLight.point((1, 3, 1.5)), caps=True)
    frags = sv.rasterize_volume(vol, data.camera, target, c)
    kind = np.asarray(dr.gather(mi.UInt32, vol.kind, frags.tri))
    face = np.asarray(dr.gather(mi.UInt32, vol.face, frags.tri))
    _, vis_tri, _ = rasterize.resolve(zbuf)
    vis = np.asarray(dr.gather(mi.UInt32, vis_tri, frags.sample))
    own = (kind == sv.FRONT_CAP) & (face == vis)
    assert own.sum() > 10000
    d = np.asarray(frags.depth)[own]
    z = np.asarray(rasterize.depth_of(zbuf, frags.sample))[own]
    assert np.array_equal(d, z)
    # back caps lie at infinity
    assert np.isinf(np.asarray(frags.depth)[kind == sv.BACK_CAP]).all()


def test_s_i_multiplies_each_light_in_the_illumination_model():
    sc = boxes(res=(96, 72), lights={"bulb": point((1, 3, 1.5))})
    for shading in ("lambert", "phong"):
        plain = raster.render(sc, shading=shading)
        shadowed = raster.render(sc, shading=shading, shadows="volume-zfail")
        lit = np.asarray(shadowed.lit)[..., 0]
        base = np.asarray(plain.color)
        if shading == "phong":
            amb = np.asarray(raster.render(sc, shading="albedo").color) * 0.1
            expect = amb + (base - amb) * lit[..., None]
        else:
            expect = base * lit[..., None]
        assert np.allclose(np.asarray(shadowed.color), expect, rtol=1e-5, atol=1e-6)
        st = np.asarray(shadowed.stencil)
        seen = np.asarray(shadowed.shape_index) >= 0        # (the background may see into volumes)
        assert np.array_equal((st != 0)[seen], (lit < 0.5)[seen])


def test_bad_method_is_refused(three_lights):
    from mitsuba_plugins import ReliefError
    with pytest.raises(ReliefError, match="shadows"):
        raster.render(three_lights, shadows="volume")


XML = """<scene version="3.0.0">
    <sensor type="perspective">
        <float name="fov" value="45"/>
        <transform name="to_world"><lookat origin="0.5, 4, 4" target="0, 0, 0" up="0, 1, 0"/></transform>
        <film type="hdrfilm"><integer name="width" value="40"/><integer name="height" value="30"/></film>
    </sensor>
    <emitter type="point"><point name="position" x="1" y="3" z="1"/><rgb name="intensity" value="10"/></emitter>
    <shape type="rectangle"><transform name="to_world"><rotate x="1" angle="-90"/><scale value="3"/></transform></shape>
    <shape type="cube"><transform name="to_world"><scale value="0.4"/><translate y="0.6"/></transform></shape>
</scene>
"""


def test_cli_shadows_and_stencil_layer(tmp_path):
    import OpenEXR
    from relief.cli import main
    path = tmp_path / "s.xml"
    path.write_text(XML)
    out = tmp_path / "r.exr"
    assert main(["raster", str(path), "-o", str(out), "--shadows", "volume-zfail", "--aov", "stencil"]) == 0
    ch = OpenEXR.File(str(out)).channels()
    sc = mi.load_file(str(path))
    f = raster.render(sc, shadows="volume-zfail")
    assert np.array_equal(ch["stencil.Y"].pixels, np.asarray(f.stencil).astype(np.float32))
    assert np.allclose(ch["RGB"].pixels, np.asarray(f.color))
    assert (np.asarray(f.lit) == 0).sum() > 20
    assert main(["raster", str(path), "-o", str(tmp_path / "m.exr"), "--shadows", "map", "--pcf", "3",
                 "--shadow-map-size", "256"]) == 0
    assert main(["raster", str(path), "-o", str(tmp_path / "x.exr"), "--pcf", "2", "--shadows", "map"]) == 2


def test_shortcuts_give_the_literal_stencil(three_lights, open_meshes):
    """The depth bound and depth fail by complement must give exactly the
    stencil of the lecture's literal draws at every visible sample (camera
    inside a volume included), for one light and a batch."""
    inside = scene({"ground": {**GROUND, "to_world": T().rotate([1, 0, 0], -90).scale(6)},
                    "box": {"type": "cube", "to_world": T().translate([0, 0.6, 0]).scale(0.5),
                            "bsdf": diffuse((0.8, 0.4, 0.2))}},
                   sensor(origin=(-2.5, 0.5, 0.3), target=(0, 0.6, 0), res=(160, 120), spp=1))
    cases = [(three_lights, [sv.HardLight.point((1, 3, 1.5)), sv.HardLight.point((-2, 3, 1))]),
             (open_meshes[0], [sv.HardLight.point((-1.2, 0.5, 0.1))]),
             (inside, [sv.HardLight.point((3.0, 1.2, 0.2))])]
    for sc, lights in cases:
        data = raster.load(sc)
        target = Target(data.camera.width, data.camera.height, 1)
        c = data.camera.opaque()
        _, zbuf = _passes.geometry_pass(data, target, c=c)
        seen = np.asarray(zbuf != rasterize.EMPTY)
        for ls in (lights[0], lights):
            for method in sv_volume_mask.METHODS:
                a = np.asarray(sv_volume_mask.mask(data, target, zbuf, ls, method, c=c, shortcut=True).stencil)
                b = np.asarray(sv_volume_mask.mask(data, target, zbuf, ls, method, c=c, shortcut=False).stencil)
                n = 1 if isinstance(ls, sv.HardLight) else len(ls)
                mask = np.tile(seen, n)
                assert np.array_equal(a[mask], b[mask]), (method, (a[mask] != b[mask]).sum())


PANE = {"type": "rectangle", "to_world": T().translate([0.8, 0.8, 1.2]).scale(0.5),
        "bsdf": {"type": "mask", "opacity": 0.5, "bsdf": diffuse((0.2, 0.8, 0.2))}}


def test_transparent_layers_with_shadow_maps_match_layered_ray_casts():
    """A semi-transparent pane (shaded by the transparency passes) under a point
    light, shadow maps: every pixel away from edges as a noise-free Mitsuba
    reference composites it (the pane's own light plus what its null
    transmission lets through; every surface casts a shadow, as Mitsuba's
    shadow rays have it)."""
    L = (1, 3, 1.5)
    sc = boxes(res=(64, 48), lights={"l": point(L)}, pane=PANE)
    ref = layered_direct(sc)
    cast = ray_cast(sc)
    keep = steady(cast["shape_index"], occlusion(sc, [("point", L)])[0]["occluded"]) & cast["hit"]
    through = keep & (cast["shape_index"] == 3)
    assert through.sum() > 40 and (keep & occlusion(sc, [("point", L)])[0]["occluded"]).sum() > 30
    ours = np.asarray(raster.render(sc, shadows="map").color)
    err = np.abs(ours - ref)[keep]
    assert err.max() <= 1e-4 * ref.max(), err.max()


def test_area_light_shadows_with_transparent_layers_render():
    """The pane under an area light: shadow maps and volumes give a lit
    fraction strictly between 0 and 1 (no exact reference for 8 lattice points)."""
    lamp = {"type": "rectangle", "to_world": T().translate([0.6, 2.2, 0.6]).rotate([1, 0, 0], 90).scale(0.5),
            "emitter": {"type": "area", "radiance": {"type": "rgb", "value": [8.0, 8.0, 8.0]}}}
    sc = boxes(res=(64, 48), lights={"lamp": lamp}, pane=PANE)
    for shadows in ("map", "volume-zfail"):
        f = raster.render(sc, shadows=shadows, light_samples=8)
        assert np.isfinite(np.asarray(f.color)).all()
        assert 0.5 < np.asarray(f.lit).mean() < 1.0


def _containment_cases(open_meshes):
    """(scene, light batches): a camera outside every volume, inside one and
    inside two (two boxes in a row before a low light), open / non-manifold
    sheets, a light inside a closed mesh, a directional light."""
    row = scene({"ground": {**GROUND, "to_world": T().rotate([1, 0, 0], -90).scale(8)},
                 "a": {"type": "cube", "to_world": T().translate([0, 0.6, 0]).scale(0.5), "bsdf": diffuse((0.8,) * 3)},
                 "b": {"type": "cube", "to_world": T().translate([1.6, 0.6, 0.1]).scale(0.4), "bsdf": diffuse((0.5,) * 3)}},
                sensor(origin=(-2.5, 0.55, 0.05), target=(0, 0.6, 0), res=(96, 72), spp=1))
    cage = scene({"ground": GROUND,
                  "cage": {"type": "cube", "to_world": T().translate([0, 0.8, 0]).scale(0.4),
                           "bsdf": diffuse((0.5,) * 3)}},
                 sensor(origin=(0.5, 5.0, 4.0), target=(0, 0, 0), res=(64, 48), spp=1))
    low = [sv.HardLight.point((4.0, 0.6, 0.05)), sv.HardLight.point((3.0, 1.2, 0.2))]
    return [(row, [[low[0]], [low[1]], low]),
            (open_meshes[0], [[sv.HardLight.point((-1.2, 0.5, 0.1)), sv.HardLight.point((2.0, 2.5, 2.0))]]),
            (cage, [[sv.HardLight.point((0.0, 0.8, 0.0))]]),
            (boxes(res=(64, 48)), [[sv.HardLight.directional(SUN)], [sv.HardLight.point((1, 3, 1.5))]])]


def test_near_plane_containment_equals_the_rasterized_count(open_meshes):
    """Depth fail by complement needs, per light, the number of volumes that
    contain the visible near plane: the analytic segment tests must give the
    signed count the rasterizer finds along an eye ray."""
    seen = set()
    for sc, batches in _containment_cases(open_meshes):
        data = raster.load(sc)
        cam = data.camera
        target = Target(cam.width, cam.height, 1)
        c = cam.opaque()
        for ls in batches:
            vol = sv.build(data, ls, caps=True)
            h, _, _ = sv.volume_inputs(vol, cam, target, c)
            if sv_homogeneous.cuts_near_rectangle(h, cam, target, c, sv_homogeneous.clip_planes(cam, target, c)[0], sv_homogeneous.all_finite(h)):
                continue
            ours = sv_volume_mask._near_plane_containment(vol, ls, cam, target)
            assert ours is not None
            ref = np.asarray(sv_volume_mask._corner_crossings(vol, cam, target, len(ls)))
            assert np.array_equal(np.asarray(ours), ref)
            seen |= set(ref.tolist())
    assert {0, 1, 2} <= seen


def test_volumes_are_kept_while_geometry_and_lights_stay(three_lights):
    """raster.shadows.volume.build keeps a volume per light set on the scene
    data, and builds anew when the positions change (here in place): moving
    the boxes and the light by the same offset moves every finite corner by
    it and leaves the directions to infinity as they were."""
    data = raster.load(three_lights)
    bulb = sv.HardLight.point((1, 3, 1.5))
    a = sv.build(data, bulb)
    assert sv.build(data, sv.HardLight.point((1, 3, 1.5))) is a
    assert sv.build(data, bulb, caps=False) is not a
    for k in range(sv.VOLUME_CACHE_ENTRIES + 2):
        sv.build(data, sv.HardLight.point((k, 3, 1)))
    assert len(sv_topology.derived(data)["volumes"]) == sv.VOLUME_CACHE_ENTRIES
    a = sv.build(data, bulb)
    shift = np.array([0.25, -0.5, 1.0])
    P = data.positions
    data.positions = mi.Point3f(P.x + shift[0], P.y + shift[1], P.z + shift[2])
    assert sv.build(data, bulb) is not a                  # same light, new positions
    b = sv.build(data, sv.HardLight.point(np.array([1, 3, 1.5]) + shift))
    assert len(b) == len(a)
    for pa, pb, w in ((a.p0, b.p0, a.w0), (a.p1, b.p1, a.w1), (a.p2, b.p2, a.w2)):
        pa, pb, w = np.asarray(pa), np.asarray(pb), np.asarray(w)
        expect = pa + np.where(w[None, :] == 1, shift[:, None], 0.0)
        assert np.allclose(pb, expect, atol=1e-5)
    # the shifted scene's own volume, built afresh, is the same
    fresh = raster.load(three_lights)
    fresh.positions = mi.Point3f(*[fresh.positions[i] + float(shift[i]) for i in range(3)])
    c = sv.build(fresh, sv.HardLight.point(np.array([1, 3, 1.5]) + shift))
    assert np.array_equal(np.asarray(c.p0), np.asarray(b.p0))
