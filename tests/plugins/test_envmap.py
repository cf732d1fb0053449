"""relief_envmap against Mitsuba's built-in envmap: renders (path, prb,
ptracer), eval / sample / pdf lane by lane, traverse and updates, Mitsuba's
chi-square test, and bad input."""
import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

import mitsuba_plugins
from mitsuba_plugins import ReliefError
from mitsuba_plugins.envmap import attach_scene
from _infinite import assert_linear_in_texels
from _surface import assert_same_image


def smooth_map(h, w, seed=0):
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:h, 0:w] / np.array([h, w], float)[:, None, None]
    img = np.stack([1 + np.sin(6 * x) * np.cos(3 * y), 0.5 + y,
                    0.3 + 2 * np.exp(-((x - 0.3) ** 2 + (y - 0.3) ** 2) * 30)], -1)
    return (img + 0.2 * rng.random((h, w, 3))).astype(np.float32)


def scene(emitter, integrator="path", bsdf=None, spp=8, res=(32, 24)):
    return {
        "type": "scene",
        "integrator": {"type": integrator, "max_depth": 4},
        "sensor": {"type": "perspective", "fov": 45,
                   "to_world": mi.ScalarTransform4f().look_at([0, 0.5, 3], [0, 0, 0], [0, 1, 0]),
                   "film": {"type": "hdrfilm", "width": res[0], "height": res[1], "rfilter": {"type": "box"}},
                   "sampler": {"type": "independent", "sample_count": spp}},
        "ball": {"type": "sphere", "radius": 0.7, "bsdf": bsdf or {"type": "diffuse"}},
        "floor": {"type": "rectangle", "bsdf": {"type": "diffuse"},
                  "to_world": mi.ScalarTransform4f().translate([0, -0.7, 0]).rotate([1, 0, 0], -90).scale(3)},
        "env": emitter,
    }


def render_both(emitter_args, **kw):
    out = []
    for t in ("envmap", "relief_envmap"):
        sc = mi.load_dict(scene(dict(emitter_args, type=t), **kw), optimize=False)
        out.append(np.array(mi.render(sc, seed=5)))
    return out


ROT = mi.ScalarTransform4f().rotate(list(np.array([0.3, 1, 0.2]) / np.linalg.norm([0.3, 1, 0.2])), 70)
CASES = {
    "diffuse": dict(map=(16, 40), bsdf={"type": "diffuse"}, to_world=None, scale=1.0),
    "glossy-rotated": dict(map=(16, 40), bsdf={"type": "roughconductor", "alpha": 0.2}, to_world=ROT, scale=1.5),
    "tall-map-plastic": dict(map=(24, 10), bsdf={"type": "roughplastic", "alpha": 0.3}, to_world=ROT, scale=0.7),
}


@pytest.mark.parametrize("integrator", ["path", "prb"])
@pytest.mark.parametrize("case", list(CASES))
def test_renders_like_builtin(integrator, case):
    c = CASES[case]
    args = {"bitmap": mi.Bitmap(smooth_map(*c["map"])), "scale": c["scale"]}
    if c["to_world"] is not None:
        args["to_world"] = c["to_world"]
    ref, ours = render_both(args, integrator=integrator, bsdf=c["bsdf"])
    assert ref.mean() > 0.1
    assert_same_image(ours, ref)


def test_light_tracer_like_builtin_so_scene_sphere_is_found():
    # ptracer starts rays on a disk of the scene's bounding-sphere radius:
    # only the right sphere (found on the Python stack) reproduces the built-in.
    ref, ours = render_both({"bitmap": mi.Bitmap(smooth_map(8, 16))}, integrator="ptracer", spp=16)
    # Splats land on pixels computed from the ray origins, so float rounding
    # can move one between pixels: measured max 1.8e-4 at a peak of 9.
    assert_same_image(ours, ref, rtol=1e-4)


def test_attach_scene_sets_the_builtins_sphere():
    sc = mi.load_dict(scene({"type": "relief_envmap", "bitmap": mi.Bitmap(smooth_map(8, 16))}))
    ref = mi.load_dict(scene({"type": "envmap", "bitmap": mi.Bitmap(smooth_map(8, 16))}))
    assert attach_scene(sc) == 1
    sph = sc.emitters()[0]._relief_sphere
    r_ref = float(str(ref.emitters()[0]).split("radius = [")[1].split("]")[0])
    assert abs(sph.radius[0] - r_ref) <= 1e-5 * r_ref


def _pair(h=12, w=20, **extra):
    bmp = mi.Bitmap(smooth_map(h, w, seed=2))
    return [mi.load_dict(dict({"type": t, "bitmap": bmp}, **extra)) for t in ("envmap", "relief_envmap")]


def _directions(n, seed=0):
    d = np.random.default_rng(seed).normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return mi.Vector3f(*[mi.Float(d[:, i]) for i in range(3)])


def test_eval_is_a_vectorised_reflection_lookup():
    # The rasterizer's use: radiance arriving from world direction r is
    # eval(si) with si.wi = -r, for any number of lanes; nothing else is read.
    ref, ours = _pair(to_world=ROT, scale=2.0)
    r = _directions(5000)
    si = dr.zeros(mi.SurfaceInteraction3f, 5000)
    si.wi = -r
    a, b = np.array(ref.eval(si)), np.array(ours.eval(si))
    assert b.shape == (3, 5000)
    assert np.abs(a - b).max() <= 1e-5 * np.abs(a).max()


# A lone emitter has no scene: its warning about the unit sphere is expected.
@pytest.mark.filterwarnings("ignore:relief_envmap.*not attached")
def test_sampling_and_pdf_match_builtin_lane_by_lane():
    ref, ours = _pair(to_world=ROT)
    n = 4000
    rng = np.random.default_rng(3)
    sample = mi.Point2f(mi.Float(rng.random(n)), mi.Float(rng.random(n)))
    it = dr.zeros(mi.Interaction3f, n)
    (ds_a, w_a), (ds_b, w_b) = ref.sample_direction(it, sample), ours.sample_direction(it, sample)
    # The importance grids agree to float rounding (luminance x sin(theta)
    # evaluated on the host); the inverse CDF amplifies that to a few 1e-6
    # where the density is small.
    assert np.abs(np.array(ds_a.d) - np.array(ds_b.d)).max() <= 1e-4
    assert np.allclose(np.array(ds_a.pdf), np.array(ds_b.pdf), rtol=1e-4)
    assert np.allclose(np.array(w_a), np.array(w_b), rtol=1e-4)
    ds = dr.zeros(mi.DirectionSample3f, n)
    ds.d = _directions(n, 1)
    assert np.allclose(np.array(ref.pdf_direction(it, ds)), np.array(ours.pdf_direction(it, ds)), rtol=1e-5)
    assert bool(dr.all(ds_b.emitter == mi.EmitterPtr(ours)))


def test_traverse_keys_and_updates_follow_builtin():
    ref, ours = _pair()
    pa, pb = mi.traverse(ref), mi.traverse(ours)
    assert set(pa.keys()) == set(pb.keys()) == {"sampling_weight", "scale", "data", "to_world"}
    assert pa["data"].shape == pb["data"].shape
    assert pa.flags("data") == pb.flags("data")
    new = np.array(pa["data"]) ** 2
    for p in (pa, pb):
        p["data"] = mi.TensorXf(new)
        p["scale"] = 3.0
        p["to_world"] = mi.AffineTransform4f(ROT)
        p.update()
    r = _directions(2000, 4)
    si = dr.zeros(mi.SurfaceInteraction3f, 2000)
    si.wi = -r
    assert np.allclose(np.array(ref.eval(si)), np.array(ours.eval(si)), rtol=1e-5, atol=1e-6)
    ds = dr.zeros(mi.DirectionSample3f, 2000)
    ds.d = r
    it = dr.zeros(mi.Interaction3f, 2000)
    assert np.allclose(np.array(ref.pdf_direction(it, ds)), np.array(ours.pdf_direction(it, ds)), rtol=1e-5)


def test_data_gradient_matches_scale_gradient():
    assert_linear_in_texels(scene({"type": "relief_envmap", "bitmap": mi.Bitmap(smooth_map(8, 16))},
                                  integrator="prb", spp=4, res=(16, 12)))


@pytest.mark.parametrize("variant", ["llvm_ad_mono", "llvm_ad_spectral", "llvm_ad_spectral_polarized"])
def test_other_variants_render_like_builtin(variant):
    mitsuba_plugins.register(variant)
    ref, ours = render_both({"bitmap": mi.Bitmap(smooth_map(8, 16)), "to_world": ROT}, spp=4, res=(16, 12))
    assert_same_image(ours, ref)


@pytest.mark.filterwarnings("ignore:relief_envmap.*not attached")
@pytest.mark.parametrize("rotated", [False, True])
def test_chi2_sampling_matches_pdf(rotated):
    # Measured: the built-in passes this too under a rotation about a *unit*
    # axis; Transform4f.rotate does not normalise its axis, and a non-unit
    # axis gives a non-orthogonal to_world, which fails for both.
    from mitsuba.chi2 import ChiSquareTest, EmitterAdapter, SphericalDomain
    args = {"type": "relief_envmap", "bitmap": mi.Bitmap(smooth_map(16, 32))}
    if rotated:
        args["to_world"] = ROT
    sample, pdf = EmitterAdapter("relief_envmap", args)
    chi2 = ChiSquareTest(domain=SphericalDomain(), sample_func=sample, pdf_func=pdf,
                         sample_dim=2, res=41, sample_count=400_000)
    assert chi2.run(), chi2.messages


def test_file_input_matches_bitmap_input(tmp_path):
    img = smooth_map(6, 10)
    path = str(tmp_path / "env.exr")
    mi.Bitmap(img).write(path)
    a = mi.load_dict({"type": "relief_envmap", "filename": path})
    b = mi.load_dict({"type": "relief_envmap", "bitmap": mi.Bitmap(img)})
    assert np.array_equal(np.array(mi.traverse(a)["data"]), np.array(mi.traverse(b)["data"]))
    assert "env.exr" in str(a)


def test_bad_input_is_a_clear_error(tmp_path):
    bmp = mi.Bitmap(smooth_map(4, 8))
    with pytest.raises(RuntimeError, match=r"relief_envmap: parameter 'filename'.*existing image file"):
        mi.load_dict({"type": "relief_envmap", "filename": str(tmp_path / "nope.exr")})
    with pytest.raises(RuntimeError, match=r"relief_envmap: parameters 'bitmap' and 'filename'"):
        mi.load_dict({"type": "relief_envmap", "bitmap": bmp, "filename": "x.exr"})
    with pytest.raises(RuntimeError, match=r"relief_envmap: parameter 'filename'.*required"):
        mi.load_dict({"type": "relief_envmap"})
    em = mi.load_dict({"type": "relief_envmap", "bitmap": bmp})
    p = mi.traverse(em)
    p["data"] = mi.TensorXf(np.zeros((4, 10, 2), np.float32))
    with pytest.raises(ReliefError, match=r"relief_envmap: parameter 'data'.*\(H, W \+ 2, 3\)"):
        p.update()


_FROZEN_CHILD = r"""
import sys
import numpy as np, drjit as dr, mitsuba as mi
mi.set_variant("llvm_ad_rgb")
import mitsuba_plugins
from mitsuba_plugins import ReliefError
mitsuba_plugins.register()
kind = sys.argv[1]
img = np.random.default_rng(3).random((8, 16, 3)).astype(np.float32) + 0.1
if kind == "relief_cubemap":
    from mitsuba_plugins import envmap_convert as ec
    img = ec.faces_to_cross(ec.latlong_to_cube(img, 4))
d = mi.cornell_box()
d["sensor"]["film"]["width"] = d["sensor"]["film"]["height"] = 8
d["emitter"] = {"type": kind, "bitmap": mi.Bitmap(img)}
scene = mi.load_dict(d)
try:
    dr.freeze(lambda s: mi.render(s, spp=1))(scene)
    print("no error")
except RuntimeError as e:
    chain, err = [], e
    while err is not None and len(chain) < 10:
        chain.append(err)
        err = err.__cause__ or err.__context__
    print("refused" if any(isinstance(x, ReliefError) and f"{kind}: cannot be traced inside dr.freeze" in str(x)
                           for x in chain) else "other error")
print("unfrozen finite", bool(np.isfinite(np.array(mi.render(scene, spp=1))).all()))
"""


@pytest.mark.parametrize("kind", ["relief_envmap", "relief_cubemap"])
def test_refused_inside_dr_freeze(kind):
    """The scene's bounding sphere is a Python lookup at trace time: a frozen
    replay kept the recording's values (from the third call on 0.7 off at a
    peak of 6.3, where the built-in envmap replays right). Refused by name
    (in a process of its own: Dr.Jit keeps a failed recording's error)."""
    import os
    import subprocess
    import sys
    p = subprocess.run([sys.executable, "-c", _FROZEN_CHILD, kind], capture_output=True, text=True, timeout=300,
                       env=dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path)))
    assert "refused" in p.stdout and "unfrozen finite True" in p.stdout, (p.stdout, p.stderr[-1500:])
