"""Raster transparency (raster.transparency, multipass, peel, abuffer) against
the lecture's formulas on stacked quads, against Mitsuba's path tracer on a
relief_filter/mask scene, and against per-pixel compositing of Mitsuba ray
casts (every hit along the ray) on scenes where no object order is valid
(intersecting quads, cyclically overlapping sticks): there the multipass,
peeling and exact methods agree with the reference and object sorting does
not.  The multipass algorithm's pass count is checked against the depth
complexity the ray casts find."""

import os

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

import raster
from mitsuba_plugins import ReliefError
from raster.transparency import composite as tr
from raster.transparency import layers as tr_layers
from raster.core.rasterize import Target
from _rayref import T, diffuse, interior, sensor
from _shadowref import layered_direct

from raster.core import passes  # noqa: E402
EXACT = ("multipass", "peel", "exact")


def _filter(mode, kt, ot, rgb):
    return {"type": "relief_filter", "mode": mode, "transmission": kt,
            "filter": {"type": "rgb", "value": list(ot)}, "bsdf": diffuse(rgb)}


def _mask(opacity, rgb):
    return {"type": "mask", "opacity": opacity, "bsdf": diffuse(rgb)}


def _colors(sc, method, spp=1, mode="albedo", layers=8):
    """(H, W, 3) colour and the Result of one method."""
    data = raster.load(sc)
    cam = data.camera
    tgt = Target.for_spp(cam.width, cam.height, spp)
    frags, _ = passes.geometry_pass(data, tgt)
    res = tr.render_color(data, tgt, frags, method=method, mode=mode, layers=layers)
    rgb = np.array(tgt.resolve(res.color))
    return rgb.T.reshape(cam.height, cam.width, 3), res


# -- the lecture's formulas on stacked quads ---------------------------------------
R_A, R_B, R_C = np.array([0.8, 0.4, 0.2]), np.array([0.1, 0.6, 0.3]), np.array([0.3, 0.3, 0.9])
O_B = np.array([0.2, 0.9, 0.6])
BACK = np.array([0.5, 0.45, 0.4])
E_SUN = 2.0


def _stack(mode_b="filtered"):
    quad = lambda z, b: {"type": "rectangle", "to_world": T().translate([0, 0, z]).scale(4), "bsdf": b}
    return mi.load_dict({
        "type": "scene", "sensor": sensor(origin=(0, 0, 5), target=(0, 0, 0), res=(8, 6), fov=30),
        "A": quad(0.0, _filter("interpolated", 0.75, [1, 1, 1], R_A)),
        "B": quad(-1.0, _filter(mode_b, 0.5, O_B, R_B)),
        "C": quad(-0.5, _mask(0.25, R_C)),               # drawn after B, lies in front of it
        "back": quad(-2.0, diffuse(BACK)),
        "sun": {"type": "directional", "direction": [0, 0, -1], "irradiance": {"type": "rgb", "value": [E_SUN] * 3}},
    }, optimize=False)


@pytest.mark.parametrize("method", tr.METHODS)
@pytest.mark.parametrize("shading", ["albedo", "lambert"])
@pytest.mark.parametrize("mode_b", ["interpolated", "filtered"])
def test_stacked_quads_match_the_lecture_formulas(method, shading, mode_b):
    img, res = _colors(_stack(mode_b), method, mode=shading)
    i1 = (lambda r: r) if shading == "albedo" else (lambda r: r * E_SUN / np.pi)
    # back to front: back, B (z = -1), C (mask, z = -0.5), A (z = 0)
    I = i1(BACK)
    I = (1 - 0.5) * i1(R_B) + 0.5 * I if mode_b == "interpolated" else i1(R_B) + 0.5 * O_B * I
    I = 0.25 * i1(R_C) + 0.75 * I
    I = 0.25 * i1(R_A) + 0.75 * I
    assert np.allclose(img, I, rtol=1e-5, atol=1e-6), (img[0, 0], I)
    assert res.complexity == 3


def test_bsdf_shading_weights_the_surface_by_its_own_lobe():
    # 'bsdf' shading evaluates relief_filter / mask themselves: their eval already
    # carries 1 - kt (opacity), so the composite is the same as with 'lambert'
    a, _ = _colors(_stack("filtered"), "exact", mode="lambert")
    b, _ = _colors(_stack("filtered"), "exact", mode="bsdf")
    assert np.allclose(a, b, rtol=1e-5, atol=1e-6)


def test_formula_helpers():
    i1, i2 = mi.Spectrum(0.2, 0.4, 0.6), mi.Spectrum(1.0, 0.5, 0.25)
    got = np.array(tr_layers.over(tr_layers.interpolated(0.3, i1), i2)).ravel()
    assert np.allclose(got, 0.7 * np.array([0.2, 0.4, 0.6]) + 0.3 * np.array([1.0, 0.5, 0.25]))
    got = np.array(tr_layers.over(tr_layers.filtered(0.3, mi.Spectrum(0.5, 1.0, 0.0), i1), i2)).ravel()
    assert np.allclose(got, np.array([0.2, 0.4, 0.6]) + 0.3 * np.array([0.5, 1.0, 0.0]) * np.array([1.0, 0.5, 0.25]))


# -- the same relief_filter scene in Mitsuba's path tracer ---------------------------
def _staircase():
    """Quads stacked in depth and shifted upwards, a sun grazing from above:
    no quad shadows another (path's shadow rays stop at any surface, the
    raster has no shadows here), an emitting back wall, no indirect light
    (the quads' fronts see only the others' backs, which are black)."""
    quad = lambda z, y0, y1, b: {"type": "rectangle", "bsdf": b,
                                 "to_world": T().translate([0, (y0 + y1) / 2, z]).scale([2.5, (y1 - y0) / 2, 1])}
    return mi.load_dict({
        "type": "scene", "integrator": {"type": "path", "max_depth": 12},
        "sensor": sensor(origin=(0, 0.5, 5), target=(0, 0.5, 0), res=(24, 24), spp=256),
        "A": quad(0.0, -1.5, 0.9, _filter("interpolated", 0.6, [1, 1, 1], [0.8, 0.4, 0.2])),
        "B": quad(-0.5, -0.4, 1.6, _filter("filtered", 0.7, [0.3, 0.9, 0.6], [0.1, 0.5, 0.3])),
        "C": quad(-1.0, 0.2, 2.6, _mask(0.4, [0.3, 0.3, 0.9])),
        "back": {"type": "rectangle", "to_world": T().translate([0, 0, -2]).scale(6), "bsdf": diffuse([0, 0, 0]),
                 "emitter": {"type": "area", "radiance": {"type": "rgb", "value": [1.0, 0.6, 0.3]}}},
        "sun": {"type": "directional", "direction": [0, -3, -1], "irradiance": {"type": "rgb", "value": [6, 6, 6]}},
    }, optimize=False)


def test_relief_filter_scene_matches_mitsuba_path_within_noise():
    sc = _staircase()
    m0 = np.array(mi.render(sc, seed=0))
    m1 = np.array(mi.render(sc, seed=1))
    noise = np.abs(m0 - m1).mean()          # sqrt(2) x the error of one render
    for method in tr.METHODS:
        ours, res = _colors(sc, method, spp=16, mode="lambert")
        err = np.abs(ours - m0).mean()
        # expected ratio err/noise: 1/sqrt(2) = 0.71 for an unbiased raster
        assert err < 0.9 * noise, (method, err, noise)
        assert res.complexity == 3


# -- no valid object order: per-pixel composites of Mitsuba ray casts ------------------
MATS = {  # name: (mode, kt, Ot, albedo)
    "P": ("interpolated", 0.5, (1, 1, 1), (0.9, 0.2, 0.1)),
    "Q": ("filtered", 0.6, (0.2, 0.9, 0.5), (0.1, 0.3, 0.8)),
    "S": ("interpolated", 0.3, (1, 1, 1), (0.2, 0.8, 0.2)),
    "U": ("filtered", 0.8, (0.9, 0.6, 0.2), (0.5, 0.1, 0.6)),
}
OPAQUE = (0.35, 0.35, 0.35)


def _bsdf(name):
    mode, kt, ot, rgb = MATS[name]
    return _filter(mode, kt, ot, rgb)


def _crossed():
    """Three quads through the origin, pairwise intersecting (each is in front
    of each other on one side of their line), and a fourth in front of part of
    them; an opaque wall behind."""
    sh = {
        "P": {"type": "rectangle", "to_world": T().rotate([0, 1, 0], 35).scale([1.6, 1.1, 1]), "bsdf": _bsdf("P")},
        "Q": {"type": "rectangle", "to_world": T().rotate([0, 1, 0], -35).scale([1.6, 1.1, 1]), "bsdf": _bsdf("Q")},
        "S": {"type": "rectangle", "to_world": T().rotate([1, 0, 0], 40).scale([1.3, 1.4, 1]), "bsdf": _bsdf("S")},
        "U": {"type": "rectangle", "to_world": T().translate([0.7, -0.5, 1.2]).scale(0.6), "bsdf": _bsdf("U")},
        "wall": {"type": "rectangle", "to_world": T().translate([0.5, 0, -2]).scale([2.0, 3, 1]), "bsdf": diffuse(OPAQUE)},
    }
    return _scene(sh)


def _cyclic():
    """Three tilted sticks along the sides of a triangle, each one's far end
    under the next one's near end: A over C, B over A, C over B (no
    intersections, no valid order)."""
    sh = {}
    verts = [np.array([np.cos(a), np.sin(a)]) * 1.0 for a in np.radians([90, 210, 330])]
    for k, name in enumerate(("P", "Q", "S")):
        a, b = verts[k], verts[(k + 1) % 3]
        mid, side = (a + b) / 2, b - a
        ang = np.degrees(np.arctan2(side[1], side[0]))
        length = np.linalg.norm(side) * 1.4
        tilt = np.degrees(np.arctan2(0.8, length))
        sh[name] = {"type": "rectangle", "bsdf": _bsdf(name),
                    "to_world": T().translate([mid[0], mid[1], 0]).rotate([0, 0, 1], ang)
                    .rotate([0, 1, 0], tilt).scale([length / 2, 0.3, 1])}
    sh["wall"] = {"type": "rectangle", "to_world": T().translate([0, 0, -2]).scale(3), "bsdf": diffuse(OPAQUE)}
    return _scene(sh)


def _scene(shapes):
    return mi.load_dict({"type": "scene", "sensor": sensor(origin=(0.2, 0.1, 5), target=(0, 0, 0), res=(40, 32), fov=38),
                         **shapes}, optimize=False)


def _ray_cast_composite(sc, max_hits=12):
    """Per pixel centre: every surface along the ray (Mitsuba's ray tracer),
    composited back to front with the lecture's formulas in numpy (albedo
    shading).  Returns colour, transparent depth complexity, and a code of the
    hit sequence (to find pixels away from every edge)."""
    s = sc.sensors()[0]
    W, H = s.film().crop_size()
    y, x = np.mgrid[0:H, 0:W]
    pos = mi.Point2f(((x + 0.5) / W).ravel().astype(np.float32), ((y + 0.5) / H).ravel().astype(np.float32))
    ray, _ = s.sample_ray(0.0, 0.5, pos, mi.Point2f(0.5))
    shapes = list(sc.shapes())
    names = [sh.id() for sh in shapes]
    hits = []
    alive = np.ones(W * H, bool)
    for _ in range(max_hits):
        si = sc.ray_intersect(ray)
        idx = np.full(W * H, -1)
        for k, sh in enumerate(shapes):
            idx[np.array(si.shape == mi.ShapePtr(sh))] = k
        idx[~alive] = -1
        hits.append(idx)
        alive &= idx >= 0
        alive &= np.array([names[i] != "wall" if i >= 0 else False for i in idx])
        if not alive.any():
            break
        ray = si.spawn_ray(ray.d)
    hits = np.stack(hits, 1)                        # (pixels, hits), -1 after the last
    color = np.zeros((W * H, 3))
    complexity = np.zeros(W * H, int)
    code = np.zeros(W * H, np.int64)
    for p in range(W * H):
        seq = [names[i] for i in hits[p] if i >= 0]
        code[p] = hash(tuple(seq)) & 0x7FFFFFFF
        I = np.array(OPAQUE) if seq and seq[-1] == "wall" else np.zeros(3)
        layers = [n for n in seq if n != "wall"]
        complexity[p] = len(layers)
        for n in reversed(layers):
            mode, kt, ot, rgb = MATS[n]
            I = (1 - kt) * np.array(rgb) + kt * I if mode == "interpolated" else np.array(rgb) + kt * np.array(ot) * I
        color[p] = I
    interior = np.ones((H, W), bool)
    c2 = code.reshape(H, W)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            interior &= np.roll(np.roll(c2, dy, 0), dx, 1) == c2
    interior[[0, -1], :] = interior[:, [0, -1]] = False
    return color.reshape(H, W, 3), complexity.reshape(H, W), interior


# (scene, depth complexity, least fraction of the overlapping pixels sorting gets
# wrong): the README's figures (5 passes at complexity 4, 3 at 2; 75 % and 27 %)
@pytest.mark.parametrize("build, depth_complexity, sorted_wrong",
                         [(_crossed, 4, 0.74), (_cyclic, 2, 0.26)], ids=["intersecting", "cyclic"])
def test_no_valid_order_exact_methods_agree_sorting_fails(build, depth_complexity, sorted_wrong):
    sc = build()
    ref, complexity, interior = _ray_cast_composite(sc)
    assert interior.mean() > 0.25
    assert complexity.max() == depth_complexity
    imgs = {}
    for method in tr.METHODS:
        img, res = _colors(sc, method)
        imgs[method] = img
        if method == "multipass":
            # one pass per layer, back to front, and a last one that sets no flag
            assert res.passes == complexity.max() + 1, (res.passes, complexity.max())
            print(f"multipass passes: {res.passes} (depth complexity {complexity.max()})")
        if method in EXACT:
            assert res.complexity == complexity.max()
    for method in EXACT:
        assert np.allclose(imgs[method][interior], ref[interior], atol=2e-6), method
        # everywhere, not only inside: the three agree with each other sample by sample
        assert np.allclose(imgs[method], imgs["exact"], atol=2e-6), method
    # where surfaces overlap, some order is wrong for every object order
    overlap = interior & (complexity >= 2)
    wrong = np.abs(imgs["sorted"] - ref).max(-1) > 1e-3
    print(f"sorted wrong at {wrong[overlap].mean():.0%} of the overlapping pixels")
    assert wrong[overlap].mean() >= sorted_wrong, wrong[overlap].mean()


def _random_stack(rng):
    """A wall behind 2-6 transparent quads and spheres (relief_filter in both
    modes, mask, null) over one-sided or two-sided diffuse BSDFs, a point
    light, a perspective or orthographic camera of odd size."""
    def inner():
        d = diffuse(rng.uniform(0.1, 0.9, 3).tolist())
        return {"type": "twosided", "bsdf": d} if rng.random() < 0.5 else d

    def material():
        k = rng.integers(4)
        if k == 0:
            return {"type": "relief_filter", "transmission": float(rng.uniform(0, 1)), "inner": inner()}
        if k == 1:
            return {"type": "relief_filter", "mode": "filtered", "transmission": float(rng.uniform(0, 1)),
                    "filter": {"type": "rgb", "value": rng.uniform(0, 1, 3).tolist()}, "inner": inner()}
        if k == 2:
            return {"type": "mask", "opacity": float(rng.uniform(0, 1)), "inner": inner()}
        return {"type": "null"}

    # a textured wall: layers over a bitmap killed the process before (SIGFPE: a mip
    # size gathered as 0 in unused SIMD lanes was divided by)
    wall = {"type": "diffuse", "reflectance": {
        "type": "bitmap", "raw": True, "filter_type": str(rng.choice(["bilinear", "nearest"])),
        "wrap_mode": str(rng.choice(["repeat", "mirror", "clamp"])), "to_uv": T().scale([3, 3, 1]),
        "bitmap": mi.Bitmap(rng.uniform(0.1, 0.9, (5, 7, 3)).astype(np.float32))}}
    d = {"wall": {"type": "rectangle", "to_world": T().translate([0, 0, -2.5]).scale(4), "bsdf": wall},
         "light": {"type": "point", "position": rng.uniform([-2, 1, 2], [2, 3, 4]).tolist(),
                   "intensity": {"type": "rgb", "value": 10.0}}}
    for k in range(int(rng.integers(2, 7))):
        if rng.random() < 0.7:
            axis = rng.normal(size=3)
            d[f"q{k}"] = {"type": "rectangle", "bsdf": material(),
                          "to_world": T().translate(rng.uniform(-0.6, 0.6, 3).tolist())
                          @ T().rotate((axis / np.linalg.norm(axis)).tolist(), float(rng.uniform(0, 360)))
                          @ T().scale(float(rng.uniform(0.5, 1.2)))}
        else:
            d[f"s{k}"] = {"type": "sphere", "center": rng.uniform(-0.6, 0.6, 3).tolist(),
                          "radius": float(rng.uniform(0.3, 0.7)), "bsdf": material()}
    cam = sensor(origin=(float(rng.uniform(-1, 1)), float(rng.uniform(-1, 1)), 5.0), target=(0, 0, 0),
                 res=(int(rng.integers(21, 48)), int(rng.integers(17, 40))))
    if rng.random() < 0.3:
        cam = {**cam, "type": "orthographic", "to_world": cam["to_world"] @ T().scale([2, 2, 1])}
        del cam["fov"]
    return mi.load_dict({"type": "scene", "sensor": cam, **d}, optimize=False)


def test_random_stacks_of_one_and_two_sided_layers_match_ray_casts():
    """A one-sided surface inside mask / relief_filter reflects nothing from
    behind (the Null lobe carries BackSide, which made it two-sided: 0.14 off)."""
    seed = int.from_bytes(os.urandom(4), "little")
    rng = np.random.default_rng(seed)
    for _ in range(6):
        sc = _random_stack(rng)
        ref, hits = layered_direct(sc, max_layers=24, shadows=False, hit_codes=True)
        keep = interior(hits)           # away from every layer's edges
        for method in EXACT:
            img = np.asarray(raster.render(sc, transparency=method, layers=24).color)
            # float rounding at spheres' grazing pixels: measured up to 1.2e-4 of the peak
            # over 40 scenes (the two-sided bug: about half of it)
            assert np.abs(img - ref)[keep].max() <= 5e-4 * ref.max(), (seed, method)


def test_layers_bound_keeps_nearest_for_peel_and_exact_farthest_for_multipass():
    sc = _stack("filtered")
    i1 = lambda r: r
    back, b, c, a = i1(BACK), ("f", 0.5, O_B, R_B), ("i", 0.75, 1.0, R_C), ("i", 0.75, 1.0, R_A)

    def comp(layers, I):
        for mode, kt, ot, r in layers:
            I = (1 - kt) * r + kt * I if mode == "i" else r + kt * ot * I
        return I
    for method, expect in (("peel", comp([c, a], back)), ("exact", comp([c, a], back)),
                           ("multipass", comp([b, c], back)), ("sorted", comp([b, c], back))):
        img, res = _colors(sc, method, layers=2)
        assert np.allclose(img, expect, rtol=1e-5, atol=1e-6), method
        assert res.complexity == 2


def test_opaque_scene_is_unchanged():
    sc = mi.load_dict({"type": "scene", "sensor": sensor(res=(12, 10)),
                       "box": {"type": "cube", "bsdf": diffuse((0.5, 0.6, 0.7))}}, optimize=False)
    data = raster.load(sc)
    assert not tr.needed(data)
    img, res = _colors(sc, "multipass")
    assert res.passes == 1 and res.complexity == 0
    assert np.allclose(img[5, 6], [0.5, 0.6, 0.7])


@pytest.mark.parametrize("kw, match", [({"method": "fancy"}, "transparency.*'sorted'"),
                                       ({"layers": 0}, "layers.*>= 1")])
def test_bad_arguments_are_clear_errors(kw, match):
    sc = _stack()
    data = raster.load(sc)
    tgt = Target.for_spp(8, 6, 1)
    with pytest.raises(ReliefError, match=match):
        tr.render_color(data, tgt, None, **{"method": "exact", "layers": 8, **kw})


@pytest.mark.parametrize("method", tr.METHODS)
def test_render_integrates_every_method(method):
    sc = _stack("filtered")
    ours = raster.render(sc, spp=4, shading="albedo", transparency=method).numpy()
    direct, _ = _colors(sc, method, spp=4)
    assert np.allclose(ours["color"], direct, atol=1e-6)
    # AOVs stay those of the nearest surface, transparent or not
    assert (ours["shape_index"] == 0).all()
    opaque = raster.render(sc, shading="albedo", transparency=None).numpy()["color"]
    assert np.allclose(opaque, R_A, atol=1e-6)


def test_render_rejects_bad_transparency_arguments():
    with pytest.raises(ReliefError, match="transparency"):
        raster.render(_stack(), transparency="depth")
    with pytest.raises(ReliefError, match="layers"):
        raster.render(_stack(), layers=-1)


def test_cli_transparency_flag(tmp_path):
    import OpenEXR
    from relief.cli import main
    xml = """<scene version="3.0.0">
        <sensor type="perspective"><float name="fov" value="30"/>
            <transform name="to_world"><lookat origin="0, 0, 5" target="0, 0, 0" up="0, 1, 0"/></transform>
            <film type="hdrfilm"><integer name="width" value="8"/><integer name="height" value="6"/></film></sensor>
        <shape type="rectangle"><transform name="to_world"><scale value="4"/></transform>
            <bsdf type="relief_filter"><float name="transmission" value="0.75"/>
                <bsdf type="diffuse"><rgb name="reflectance" value="0.8, 0.4, 0.2"/></bsdf></bsdf></shape>
        <shape type="rectangle"><transform name="to_world"><scale value="4"/><translate z="-1"/></transform>
            <bsdf type="diffuse"><rgb name="reflectance" value="0.5, 0.45, 0.4"/></bsdf></shape>
    </scene>"""
    path = tmp_path / "s.xml"
    path.write_text(xml)
    for method, expect in (("multipass", 0.25 * R_A + 0.75 * BACK), ("none", R_A)):
        out = tmp_path / f"{method}.exr"
        assert main(["raster", str(path), "-o", str(out), "--shading", "albedo",
                     "--transparency", method, "--layers", "3"]) == 0
        rgb = np.array(OpenEXR.File(str(out)).channels()["RGB"].pixels)
        assert np.allclose(rgb, expect, atol=1e-6), method


@pytest.mark.parametrize("method", ["exact", "multipass"])
def test_gradients_of_kt_and_filter_colour_match_finite_differences(method):
    sc = _stack("filtered")
    params = mi.traverse(sc)

    def mean(key, value):
        params[key] = value
        params.update()
        return dr.mean(raster.render(sc, shading="albedo", transparency=method).color.array)
    for key, v0 in (("A.bsdf.transmission.value", 0.75), ("C.bsdf.opacity.value", 0.25)):
        x = mi.Float(v0)
        dr.enable_grad(x)
        dr.backward(mean(key, x))
        h = 0.05                     # the image is linear in each coefficient
        fd = (float(mean(key, mi.Float(v0 + h))[0]) - float(mean(key, mi.Float(v0 - h))[0])) / (2 * h)
        mean(key, mi.Float(v0))
        assert abs(float(dr.grad(x)[0]) - fd) < 1e-4 + 1e-3 * abs(fd), (key, dr.grad(x), fd)
