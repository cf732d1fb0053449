"""relief's plugins in ``scalar_rgb`` after a JIT variant was active in the
same process (the test session starts on llvm_ad_rgb), against the built-ins:
the environment emitters sample directions there, and ``params.update()`` of
a Float parameter takes effect as it does for the built-ins (scalar_rgb and
llvm_ad_rgb)."""
import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

import mitsuba_plugins

T = mi.ScalarTransform4f
RNG = np.random.default_rng(3)
ENV = (0.2 + RNG.random((8, 16, 3))).astype(np.float32)
FACES = ["px", "nx", "py", "ny", "pz", "nz"]
UNIFORM = [0.3, 0.5, 0.7]


@pytest.fixture
def scalar_after_jit():
    mitsuba_plugins.register("llvm_ad_rgb")
    mitsuba_plugins.register("scalar_rgb")      # conftest puts the requested variant back
    # What misled the plugins: the JIT variant's EmitterPtr stays visible.
    assert hasattr(mi, "EmitterPtr") and not dr.is_jit_v(mi.Float)


def _scene(bsdf, env, res=8, spp=4):
    s = mi.load_dict({
        "type": "scene", "integrator": {"type": "path", "max_depth": 4},
        "ball": {"type": "sphere", "bsdf": bsdf},
        "env": env,
        "sensor": {"type": "perspective", "fov": 35,
                   "to_world": T().look_at(origin=[0.4, 0.6, 4], target=[0, 0, 0], up=[0, 1, 0]),
                   "film": {"type": "hdrfilm", "width": res, "height": res, "rfilter": {"type": "box"}},
                   "sampler": {"type": "independent", "sample_count": spp}}})
    mitsuba_plugins.attach_scene(s)
    return s


def _render(scene):
    return np.array(mi.render(scene, seed=1))


def assert_same_image(a, b):
    assert b.max() > 0.05
    assert np.abs(a - b).max() <= 1e-5 * b.max()


def _uniform_cube():
    faces = np.full((4, 4, 3), UNIFORM, np.float32)
    return mi.load_dict({"type": "relief_cubemap", **{k: mi.Bitmap(faces) for k in FACES}})


def _uniform_envmap():
    return mi.load_dict({"type": "envmap", "bitmap": mi.Bitmap(np.full((8, 16, 3), UNIFORM, np.float32))})


def _eval(emitter, dirs):
    out = []
    for d in dirs:
        si = dr.zeros(mi.SurfaceInteraction3f)
        si.wi = mi.Vector3f(*(-d / np.linalg.norm(d)).tolist())
        out.append(np.array(emitter.eval(si)).ravel())
    return np.array(out)


DIRS = [np.array(d, float) for d in ([1, 0.2, 0.1], [-0.3, 1, 0.2], [0.1, -0.2, -1], [0.5, 0.4, 0.6])]


def test_envmap_samples_in_scalar_like_builtin(scalar_after_jit):
    diffuse = {"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.6, 0.5, 0.4]}}
    ours = _render(_scene(diffuse, {"type": "relief_envmap", "bitmap": mi.Bitmap(ENV)}))
    ref = _render(_scene(diffuse, {"type": "envmap", "bitmap": mi.Bitmap(ENV)}))
    assert_same_image(ours, ref)


@pytest.mark.filterwarnings("ignore:relief_cubemap.*not attached")
def test_cubemap_samples_in_scalar_like_a_uniform_envmap(scalar_after_jit):
    # A uniform cube is a uniform environment: each sample's weight times
    # its pdf is the built-in's radiance along the sampled direction.
    cube, env = _uniform_cube(), _uniform_envmap()
    it = dr.zeros(mi.Interaction3f)
    for u in ([0.3, 0.7], [0.9, 0.1], [0.55, 0.45]):
        ds, weight = cube.sample_direction(it, mi.Point2f(*u))
        assert ds.emitter is cube
        assert ds.pdf > 0 and abs(cube.pdf_direction(it, ds) - ds.pdf) <= 1e-5 * ds.pdf
        ref = _eval(env, [np.array(ds.d)])[0]
        assert np.allclose(np.array(weight) * ds.pdf, ref, rtol=1e-5)
    # and a render through sample_direction runs
    img = _render(_scene({"type": "diffuse"}, {"type": "relief_cubemap",
                                              **{k: mi.Bitmap(np.full((4, 4, 3), UNIFORM, np.float32))
                                                 for k in FACES}}))
    assert np.isfinite(img).all() and img.max() > 0.05


# (relief plugin, built-in) in a scene, the traverse key and its new value
UPDATES = {
    "dielectric-eta": ({"type": "relief_dielectric", "int_ior": 1.5}, {"type": "dielectric", "int_ior": 1.5},
                       "ball.bsdf.eta", 1.2),
    "bumpmap-scale": ({"type": "relief_bumpmap", "bsdf": {"type": "roughplastic"}},
                      {"type": "bumpmap", "bsdf": {"type": "roughplastic"}}, "ball.bsdf.scale", 0.2),
    "envmap-scale": (None, None, "env.scale", 0.4),
}


@pytest.mark.parametrize("variant", ["scalar_rgb", "llvm_ad_rgb"])
@pytest.mark.parametrize("case", list(UPDATES))
def test_float_update_renders_like_builtin(case, variant):
    mitsuba_plugins.register(variant)
    ours_bsdf, ref_bsdf, key, value = UPDATES[case]
    if "bumpmap" in case:
        height = {"type": "bitmap", "raw": True,
                  "bitmap": mi.Bitmap(RNG.random((8, 8, 1)).astype(np.float32))}
        ours_bsdf, ref_bsdf = dict(ours_bsdf, height=height), dict(ref_bsdf, height=height)
    if ours_bsdf is None:
        ours_bsdf = ref_bsdf = {"type": "diffuse"}
    ours_env = {"type": "relief_envmap" if case == "envmap-scale" else "envmap", "bitmap": mi.Bitmap(ENV)}
    ours = _scene(ours_bsdf, ours_env)
    ref = _scene(ref_bsdf, {"type": "envmap", "bitmap": mi.Bitmap(ENV)})
    before = _render(ref)
    for scene in (ours, ref):
        params = mi.traverse(scene)
        params[key] = value
        params.update()
    after = _render(ref)
    assert np.abs(after - before).max() > 0.01 * before.max()     # the update shows
    assert_same_image(_render(ours), after)


@pytest.mark.parametrize("variant", ["scalar_rgb", "llvm_ad_rgb"])
def test_cubemap_scale_update_evaluates_like_envmap(variant):
    mitsuba_plugins.register(variant)
    cube, env = _uniform_cube(), _uniform_envmap()
    for em in (cube, env):
        params = mi.traverse(em)
        params["scale"] = 0.4
        params.update()
    ref = _eval(env, DIRS)
    assert np.allclose(ref, 0.4 * np.array(UNIFORM), rtol=1e-5)
    assert np.allclose(_eval(cube, DIRS), ref, rtol=1e-5)


@pytest.mark.parametrize("plugin", ["normalmap", "bumpmap"])
@pytest.mark.parametrize("nested", ["conductor", "dielectric"])
def test_nested_sample_below_the_perturbed_normal_like_builtin(scalar_after_jit, plugin, nested):
    """wi above the surface but below the perturbed normal: the smooth nested
    BSDF may fail (wo = 0), which the built-in turns into a zero weight
    (scalar variants divided Python floats by wo.z^2 = 0: ZeroDivisionError)."""
    if plugin == "normalmap":
        texture = {"normalmap": {"type": "bitmap", "raw": True,
                                 "bitmap": mi.Bitmap(np.tile(np.float32([0.9, 0.5, 0.6]), (2, 2, 1)))}}
    else:
        texture = {"height": {"type": "bitmap", "raw": True, "bitmap": mi.Bitmap(np.float32([[0, 1], [0, 1]])[..., None])},
                   "scale": 2.0}
    si = mi.SurfaceInteraction3f()
    si.sh_frame = mi.Frame3f(mi.Vector3f(0, 0, 1))
    si.n = mi.Normal3f(0, 0, 1)
    si.dp_du, si.dp_dv = mi.Vector3f(1, 0, 0), mi.Vector3f(0, 1, 0)
    si.uv = mi.Point2f(0.5, 0.5)
    si.wi = dr.normalize(mi.Vector3f(-0.9, 0, 0.2))
    weights = []
    for kind in (plugin, "relief_" + plugin):
        bsdf = mi.load_dict({"type": kind, **texture, "bsdf": {"type": nested}, "flip_invalid_normals": False})
        weights.append(np.array(bsdf.sample(mi.BSDFContext(), si, 0.3, mi.Point2f(0.2, 0.7))[1]))
    assert np.allclose(weights[1], weights[0], rtol=1e-5, atol=1e-7), weights
