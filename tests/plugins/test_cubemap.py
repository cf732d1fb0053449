"""relief_cubemap and the lat-long / cube / cross converters: face orientation
against the OpenGL table (written out independently here), the cross layout,
continuity across edges and corners, renders against the built-in envmap on
the lat-long map the cube was resampled from, Mitsuba's chi-square test, and
bad input."""
import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

from mitsuba_plugins import ReliefError
from mitsuba_plugins import envmap_convert as ec
from _infinite import assert_linear_in_texels

# OpenGL 4.6 table 8.19, inverted by hand: the unnormalised direction of the
# point (s, t) of each face, with a = 2s - 1 = sc/|ma|, b = 2t - 1 = tc/|ma|.
GL_POINT = {
    "px": lambda a, b: (1.0, -b, -a),
    "nx": lambda a, b: (-1.0, -b, a),
    "py": lambda a, b: (a, 1.0, b),
    "ny": lambda a, b: (a, -1.0, -b),
    "pz": lambda a, b: (a, -b, 1.0),
    "nz": lambda a, b: (-a, -b, -1.0),
}
AXES = {"px": (1, 0, 0), "nx": (-1, 0, 0), "py": (0, 1, 0), "ny": (0, -1, 0), "pz": (0, 0, 1), "nz": (0, 0, -1)}


def cubemap(faces, **extra):
    return mi.load_dict(dict({"type": "relief_cubemap", "bitmap": mi.Bitmap(ec.faces_to_cross(faces))}, **extra))


def eval_dirs(emitter, d):
    d = np.atleast_2d(np.asarray(d, np.float64))
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    si = dr.zeros(mi.SurfaceInteraction3f, len(d))
    si.wi = -mi.Vector3f(*[mi.Float(d[:, i]) for i in range(3)])
    return np.array(emitter.eval(si)).T


def random_dirs(n, seed=0):
    d = np.random.default_rng(seed).normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def sky(d):
    """A smooth radiance function of direction (continuous at the poles)."""
    d0 = np.array([0.5, 0.6, -0.62]) / np.linalg.norm([0.5, 0.6, -0.62])
    blob = np.exp(-np.sum((d - d0) ** 2, -1) * 8)
    return np.stack([1 + 0.5 * d[..., 0] + 3 * blob, 0.8 + 0.3 * d[..., 1] ** 2 + 2 * blob,
                     0.6 + 0.4 * d[..., 2] + blob], -1).astype(np.float32)


# -- orientation -------------------------------------------------------------

def test_one_bright_face_per_axis():
    n = 4
    for k, name in enumerate(ec.FACES):
        faces = np.zeros((6, n, n, 3), np.float32)
        faces[k] = 1.0
        em = cubemap(faces)
        vals = eval_dirs(em, [AXES[f] for f in ec.FACES])[:, 0]
        assert np.allclose(vals, np.eye(6)[k]), (name, vals)


def test_texel_centres_follow_gl_table():
    n = 5
    faces = np.arange(6 * n * n * 3, dtype=np.float32).reshape(6, n, n, 3)
    em = cubemap(faces)
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    s, t = (j + 0.5) / n, (i + 0.5) / n     # row i, column j: t along rows, s along columns
    for k, name in enumerate(ec.FACES):
        d = np.stack(np.broadcast_arrays(*GL_POINT[name](2 * s - 1, 2 * t - 1)), -1).reshape(-1, 3)
        assert np.allclose(eval_dirs(em, d), faces[k].reshape(-1, 3), atol=1e-3), name
        f, ss, tt = ec.direction_to_face(d)
        assert (f == k).all() and np.allclose(ss, s.reshape(-1)) and np.allclose(tt, t.reshape(-1))


def test_cross_layout_cells():
    # Mark the first pixel (s, t near 0) of each cell of a cross image and
    # find it along the direction GL gives that texel of that face.
    n = 3
    cells = {"py": (0, 1), "nx": (1, 0), "pz": (1, 1), "px": (1, 2), "nz": (1, 3), "ny": (2, 1)}
    cross = np.zeros((3 * n, 4 * n, 3), np.float32)
    for k, (r, c) in enumerate(cells.values()):
        cross[r * n, c * n] = k + 1
    em = mi.load_dict({"type": "relief_cubemap", "bitmap": mi.Bitmap(cross)})
    a = 2 * (0.5 / n) - 1
    for k, name in enumerate(cells):
        assert eval_dirs(em, [GL_POINT[name](a, a)])[0, 0] == pytest.approx(k + 1, abs=1e-5), name


def test_unfolded_cross_is_continuous_across_shared_cell_edges():
    # In the cross image, the pixels on either side of each of the five
    # interior cell edges are neighbours on the cube (the border of one face
    # copies the other's edge texel).
    n = 4
    src, _ = ec.border_sources(n)
    src = src[0].reshape(6, n + 2, n + 2)
    F = {k: i for i, k in enumerate(ec.FACES)}
    idx = lambda f, i, j: (F[f] * n + i) * n + j
    r = np.arange(n)
    assert (src[F["pz"], r + 1, n + 1] == idx("px", r, 0)).all()       # +Z | +X
    assert (src[F["px"], r + 1, n + 1] == idx("nz", r, 0)).all()       # +X | -Z
    assert (src[F["nx"], r + 1, n + 1] == idx("pz", r, 0)).all()       # -X | +Z
    assert (src[F["pz"], 0, r + 1] == idx("py", n - 1, r)).all()       # +Y over +Z
    assert (src[F["pz"], n + 1, r + 1] == idx("ny", 0, r)).all()       # -Y under +Z


# -- filtering -----------------------------------------------------------------

def test_lookups_are_continuous_across_edges_and_corners():
    rng = np.random.default_rng(1)
    faces = rng.random((6, 6, 6, 3)).astype(np.float32)
    em = cubemap(faces)
    m = 4000
    v = rng.normal(size=(m, 3))
    ax = rng.integers(0, 3, m)
    ax2 = (ax + rng.integers(1, 3, m)) % 3
    k = np.arange(m)
    big = np.maximum(np.abs(v[k, ax]), np.abs(v[k, 3 - ax - ax2])) * 1.01 + 0.1
    v[k, ax], v[k, ax2] = np.sign(v[k, ax]) * big, np.sign(v[k, ax2]) * big
    a, b = v.copy(), v.copy()
    a[k, ax] *= 1 + 1e-6
    b[k, ax2] *= 1 + 1e-6
    assert (ec.direction_to_face(a)[0] != ec.direction_to_face(b)[0]).all()
    assert np.abs(eval_dirs(em, a) - eval_dirs(em, b)).max() <= 1e-4
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    vals = [eval_dirs(em, corners * (1 + 1e-6 * np.eye(3)[i])) for i in range(3)]
    assert np.abs(vals[0] - vals[1]).max() <= 1e-4 and np.abs(vals[0] - vals[2]).max() <= 1e-4
    # and the plugin filters exactly like the numpy reference
    d = random_dirs(3000)
    assert np.abs(eval_dirs(em, d) - ec.cube_lookup(faces, d)).max() <= 1e-5


def test_eval_is_vectorised_and_respects_to_world_and_scale():
    rng = np.random.default_rng(2)
    faces = rng.random((6, 4, 4, 3)).astype(np.float32)
    rot = mi.ScalarTransform4f().rotate([0, 1, 0], 90)
    em = cubemap(faces, to_world=rot, scale=2.0)
    d = random_dirs(2000, 3)
    local = d @ np.array(rot.matrix)[:3, :3]          # rotation^-1 r = rotation^T r
    assert np.abs(eval_dirs(em, d) - 2 * ec.cube_lookup(faces, local)).max() <= 1e-5


# -- converters and renders against envmap ------------------------------------

def test_cross_and_face_round_trips(tmp_path):
    rng = np.random.default_rng(3)
    faces = rng.random((6, 3, 3, 3)).astype(np.float32)
    cross = ec.faces_to_cross(faces)
    assert cross.shape == (9, 12, 3)
    assert np.array_equal(ec.cross_to_faces(cross), faces)
    assert np.array_equal(ec.cross_to_faces(mi.Bitmap(cross)), faces)
    assert np.array_equal(ec.faces_to_cross({k: f for k, f in zip(ec.FACES, faces)}), cross)
    # six files render exactly like the cross file
    paths = {}
    for k, f in zip(ec.FACES, faces):
        paths[k] = str(tmp_path / f"{k}.exr")
        mi.Bitmap(f).write(paths[k])
    mi.Bitmap(cross).write(str(tmp_path / "cross.exr"))
    a = mi.load_dict(dict({"type": "relief_cubemap"}, **paths))
    b = mi.load_dict({"type": "relief_cubemap", "filename": str(tmp_path / "cross.exr")})
    assert np.array_equal(np.array(mi.traverse(a)["data"]), np.array(mi.traverse(b)["data"]))
    with pytest.raises(ReliefError, match="4N x 3N"):
        ec.cross_to_faces(np.zeros((9, 13, 3)))


def test_latlong_cube_conversions_within_resampling_error():
    h, w = 33, 64
    lat = sky(ec.latlong_directions(w, h))
    cube = ec.latlong_to_cube(lat, 16)
    n = 16
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    for k in range(6):
        d = ec.face_to_direction(k, (j + 0.5) / n, (i + 0.5) / n)
        assert np.abs(cube[k] - ec.latlong_lookup(lat, d)).max() <= 1e-5
    # Measured: a 64 x 33 map through a 16^2 cube and back differs from the
    # original by 0.25 % (mean |diff| / mean), the bilinear resampling error.
    back = ec.cube_to_latlong(cube, w, h)
    assert np.abs(back - lat).mean() / lat.mean() <= 4e-3
    assert np.array_equal(ec.latlong_to_cube(mi.Bitmap(lat), 16), cube)
    assert isinstance(ec.to_bitmap(cube[0]), mi.Bitmap)


def test_converters_decode_8_bit_bitmaps_as_the_emitters_do(tmp_path):
    """An 8-bit sRGB PNG as an mi.Bitmap: the converters read its raw codes
    (0-255) before, 1111x too bright; now its linear radiance, as envmap."""
    rng = np.random.default_rng(5)
    path = str(tmp_path / "sky.png")
    mi.Bitmap((rng.random((17, 32, 3)) * 255).astype(np.uint8), mi.Bitmap.PixelFormat.RGB).write(path)
    png = mi.Bitmap(path)
    env = mi.load_dict({"type": "envmap", "filename": path})
    d = rng.normal(size=(500, 3))
    si = dr.zeros(mi.SurfaceInteraction3f, len(d))
    si.wi = mi.Vector3f(*(-d / np.linalg.norm(d, axis=1, keepdims=True)).T.astype(np.float32))
    ref = np.array(env.eval(si)).T
    assert np.abs(ec.latlong_lookup(png, d) - ref).max() <= 1e-5 * ref.max()
    assert ec.latlong_to_cube(png).max() <= 1.0


def test_converter_sizes_are_whole_numbers_or_none():
    lat = sky(ec.latlong_directions(16, 9))
    cube = ec.latlong_to_cube(lat, 4)
    for call in (lambda: ec.latlong_to_cube(lat, 0), lambda: ec.latlong_to_cube(lat, 2.7),
                 lambda: ec.latlong_to_cube(lat, 4, supersample=0), lambda: ec.cube_to_latlong(cube, 0),
                 lambda: ec.cube_to_latlong(cube, 16, 0)):
        with pytest.raises(ReliefError, match=r"expected an integer >= 1 \(or None for the default\)"):
            call()
    with pytest.raises(ReliefError, match=r"cube_lookup: expected faces of shape \(6, N, N, C\)"):
        ec.cube_lookup(np.zeros((6, 4, 5, 3)), np.ones((1, 3)))
    with pytest.raises(ReliefError, match="latlong_to_cube: expected an image array or an mi.Bitmap"):
        ec.latlong_to_cube("sky.exr")


def test_latlong_lookup_matches_envmap_on_small_maps():
    """Maps under 2 x 3 texels: envmap repeats the last column / row (a
    2-row map's rows stay on the pole and the equator, 0.33 off before)."""
    rng_seed = int(np.random.SeedSequence().entropy % 2 ** 31)
    rng = np.random.default_rng(rng_seed)
    for h, w in ((1, 1), (1, 5), (2, 1), (2, 2), (2, 7), (3, 1), (4, 6)):
        img = rng.random((h, w, 3)).astype(np.float32)
        env = mi.load_dict({"type": "envmap", "bitmap": mi.Bitmap(img)})
        d = random_dirs(400, rng_seed)
        ref = eval_dirs(env, d)
        assert np.abs(ec.latlong_lookup(img, d) - ref).max() <= 1e-5, (h, w, rng_seed)


def test_lookup_directions_are_checked():
    lat = sky(ec.latlong_directions(16, 9))
    cube = ec.latlong_to_cube(lat, 4)
    for name, call in (("cube_lookup", lambda d: ec.cube_lookup(cube, d)),
                       ("latlong_lookup", lambda d: ec.latlong_lookup(lat, d))):
        for d in (np.ones(2), np.ones((4, 2)), np.float64(1.0)):
            with pytest.raises(ReliefError, match=name + r": expected directions of shape \(\.\.\., 3\)"):
                call(d)
        for d in (np.zeros((2, 3)), [[1.0, np.nan, 0.0]], [[np.inf, 0.0, 0.0]]):
            with pytest.raises(ReliefError, match=name + ": expected finite, non-zero directions"):
                call(d)
        assert call(np.array([0.0, 0.0, 2.0])).shape == (3,)     # one direction, any length


def _resampled_pair(h=33, w=64, n=16):
    lat = sky(ec.latlong_directions(w, h))
    cube = ec.latlong_to_cube(lat, n)
    return ({"type": "envmap", "bitmap": mi.Bitmap(lat)},
            {"type": "relief_cubemap", "bitmap": mi.Bitmap(ec.faces_to_cross(cube))})


def test_radiance_matches_envmap_within_resampling_error():
    env, cube = (mi.load_dict(e) for e in _resampled_pair())
    d = random_dirs(50000, 7)
    a, b = eval_dirs(env, d), eval_dirs(cube, d)
    # Measured 1.7e-3 (mean |diff| / mean) for a 64 x 33 map resampled to 16^2
    # texels per face, 4.5e-4 at 32^2 (second order in the texel size).
    assert np.abs(a - b).mean() / a.mean() <= 2.5e-3


def _scene(emitter, integrator, bsdf, spp=8):
    return {
        "type": "scene", "integrator": {"type": integrator, "max_depth": 4},
        "sensor": {"type": "perspective", "fov": 50,
                   "to_world": mi.ScalarTransform4f().look_at([0, 0.4, 3], [0, 0, 0], [0, 1, 0]),
                   "film": {"type": "hdrfilm", "width": 32, "height": 24, "rfilter": {"type": "box"}},
                   "sampler": {"type": "independent", "sample_count": spp}},
        "ball": {"type": "sphere", "radius": 0.8, "bsdf": bsdf},
        "env": emitter,
    }


@pytest.mark.parametrize("integrator", ["path", "prb"])
def test_mirror_ball_renders_like_envmap_within_resampling_error(integrator):
    # Mirror and background: every pixel is the emitter seen along a fixed
    # direction, so the difference is the resampling error alone (measured
    # 2.0e-3 of the mean, like the radiance error over all directions).
    env, cube = _resampled_pair()
    imgs = [np.array(mi.render(mi.load_dict(_scene(e, integrator, {"type": "conductor"})), seed=2))
            for e in (env, cube)]
    assert np.abs(imgs[0] - imgs[1]).mean() / imgs[0].mean() <= 3e-3


@pytest.mark.parametrize("variant", ["llvm_ad_mono", "llvm_ad_spectral"])
def test_other_variants_render_like_envmap(variant):
    import mitsuba_plugins
    mitsuba_plugins.register(variant)
    env, cube = _resampled_pair()
    imgs = [np.array(mi.render(mi.load_dict(_scene(e, "path", {"type": "conductor"}, spp=4)), seed=2))
            for e in (env, cube)]
    assert np.abs(imgs[0] - imgs[1]).mean() / imgs[0].mean() <= 3e-3


@pytest.mark.parametrize("integrator", ["path", "prb"])
def test_diffuse_ball_renders_like_envmap_within_noise(integrator):
    # Emitter sampling differs (texel-wise cube pdf vs envmap's), so the
    # yardstick is the envmap's own seed-to-seed difference (measured: 0.010
    # against 0.017; image means 0.4 % apart).
    env, cube = _resampled_pair()
    bsdf = {"type": "roughplastic", "alpha": 0.3}
    e1, e2, c1 = (np.array(mi.render(mi.load_dict(_scene(e, integrator, bsdf, spp=16)), seed=s))
                  for e, s in ((env, 1), (env, 2), (cube, 1)))
    noise = np.abs(e1 - e2).mean()
    assert np.abs(c1 - e1).mean() <= 1.2 * noise
    assert abs(c1.mean() - e1.mean()) <= 1e-2 * e1.mean()


def test_light_tracer_agrees_with_path_tracer():
    # Light tracing starts at sample_ray (disk of the scene's bounding sphere,
    # weight pi R^2 / pdf); the ball fills that disk, so 64 spp give the mean
    # to about 0.5 % (the directly seen background, a noisy splat, is hidden).
    _, cube = _resampled_pair(17, 32, 8)
    means = []
    for integrator in ("ptracer", "path"):
        sc = _scene(cube, integrator, {"type": "diffuse"}, spp=64)
        sc["integrator"]["hide_emitters"] = True
        means.append(np.array(mi.render(mi.load_dict(sc), seed=1)).mean())
    assert abs(means[0] - means[1]) <= 0.02 * means[1]


# -- sampling ------------------------------------------------------------------

# A lone emitter has no scene: its warning about the unit sphere is expected.
@pytest.mark.filterwarnings("ignore:relief_cubemap.*not attached")
@pytest.mark.parametrize("rotated", [False, True])
def test_chi2_sampling_matches_pdf(rotated):
    from mitsuba.chi2 import ChiSquareTest, EmitterAdapter, SphericalDomain
    _, cube = _resampled_pair(17, 32, 8)
    if rotated:
        cube["to_world"] = mi.ScalarTransform4f().rotate([0.6, 0.8, 0], 40)
    sample, pdf = EmitterAdapter("relief_cubemap", cube)
    chi2 = ChiSquareTest(domain=SphericalDomain(), sample_func=sample, pdf_func=pdf,
                         sample_dim=2, res=41, ires=16, sample_count=400_000)
    assert chi2.run(), chi2.messages


@pytest.mark.filterwarnings("ignore:relief_cubemap.*not attached")
def test_sampled_weight_is_radiance_over_pdf():
    _, cube = _resampled_pair(17, 32, 8)
    em = mi.load_dict(cube)
    n = 5000
    rng = np.random.default_rng(4)
    it = dr.zeros(mi.Interaction3f, n)
    ds, w = em.sample_direction(it, mi.Point2f(mi.Float(rng.random(n)), mi.Float(rng.random(n))))
    assert np.allclose(np.array(em.pdf_direction(it, ds)), np.array(ds.pdf), rtol=1e-4)
    si = dr.zeros(mi.SurfaceInteraction3f, n)
    si.wi = -ds.d
    assert np.allclose(np.array(w), np.array(em.eval(si)) / np.array(ds.pdf), rtol=1e-4)


def test_texel_solid_angles_cover_the_sphere():
    assert ec.texel_solid_angles(9).sum() * 6 == pytest.approx(4 * np.pi, rel=1e-12)


# -- bad input -------------------------------------------------------------------

def test_bad_input_is_a_clear_error(tmp_path):
    def face(n, m=None):
        p = str(tmp_path / f"f{n}x{m or n}.exr")
        mi.Bitmap(np.ones((m or n, n, 3), np.float32)).write(p)
        return p
    six = {k: face(4) for k in ec.FACES}
    with pytest.raises(RuntimeError, match=r"relief_cubemap: parameter 'nz'.*size of face px \(4 x 4\)"):
        mi.load_dict(dict({"type": "relief_cubemap"}, **dict(six, nz=face(5))))
    with pytest.raises(RuntimeError, match=r"relief_cubemap: parameter 'px'.*square face"):
        mi.load_dict(dict({"type": "relief_cubemap"}, **dict(six, px=face(4, 3))))
    with pytest.raises(RuntimeError, match=r"relief_cubemap: parameter 'ny'.*existing image file"):
        mi.load_dict(dict({"type": "relief_cubemap"}, **dict(six, ny=str(tmp_path / "none.exr"))))
    with pytest.raises(RuntimeError, match=r"relief_cubemap: parameter 'pz'.*all six faces"):
        mi.load_dict({"type": "relief_cubemap", **{k: v for k, v in six.items() if k != "pz"}})
    with pytest.raises(RuntimeError, match=r"relief_cubemap: parameter 'filename'.*4N x 3N.*12 x 12"):
        mi.load_dict({"type": "relief_cubemap", "filename": face(12)})
    with pytest.raises(RuntimeError, match=r"relief_cubemap: parameter 'filename'.*existing image file"):
        mi.load_dict({"type": "relief_cubemap", "filename": str(tmp_path / "none.exr")})
    with pytest.raises(RuntimeError, match=r"relief_cubemap: parameters .*not both"):
        mi.load_dict({"type": "relief_cubemap", "filename": face(12), "px": six["px"]})
    with pytest.raises(RuntimeError, match=r"relief_cubemap: parameter 'filename'.*required"):
        mi.load_dict({"type": "relief_cubemap"})
    with pytest.raises(ReliefError, match=r"faces differ in size"):
        ec.faces_to_cross([np.ones((2, 2, 3))] * 5 + [np.ones((3, 3, 3))])


def test_traverse_and_update_rebuild_lookups_and_sampling():
    rng = np.random.default_rng(5)
    faces = rng.random((6, 4, 4, 3)).astype(np.float32)
    em = cubemap(faces)
    p = mi.traverse(em)
    assert set(p.keys()) == {"sampling_weight", "scale", "data", "to_world"}
    assert p["data"].shape == (6, 4, 4, 3)
    new = faces ** 3
    p["data"] = mi.TensorXf(new)
    p.update()
    d = random_dirs(1000, 6)
    assert np.abs(eval_dirs(em, d) - ec.cube_lookup(new, d)).max() <= 1e-5
    fresh = cubemap(new)
    ds = dr.zeros(mi.DirectionSample3f, 1000)
    ds.d = mi.Vector3f(*[mi.Float(d[:, i]) for i in range(3)])
    it = dr.zeros(mi.Interaction3f, 1000)
    assert np.allclose(np.array(em.pdf_direction(it, ds)), np.array(fresh.pdf_direction(it, ds)), rtol=1e-5)


def test_data_gradient_matches_scale_gradient():
    # the face texels, borders included (through the gathers that fill them)
    _, cube = _resampled_pair(9, 16, 4)
    assert_linear_in_texels(_scene(cube, "prb", {"type": "roughplastic", "alpha": 0.3}, spp=4))
