"""relief_bumpmap: height mode against Mitsuba's built-in bumpmap (same scene,
seed, spp), the constant-height case where the built-in breaks, tilt mode
against the lecture's formula (via the built-in normalmap with the same
normal), chi-square of both modes, gradients to the heights against finite
differences, bad input, the mono variant."""
import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

from _surface import (assert_file_loads_raw_like_a_raw_bitmap, assert_mono_variant_matches_builtin,
                      assert_same_image, bitmap, chi2_adapter, fd_check, height_map, local_si, NESTED,
                      plane_scene, render, run_chi2, T, weighted_mean64)

HMAP = height_map(16)


def _pair(nested, hmap=HMAP, scale=0.3, **kw):
    ref = {"type": "bumpmap", "height": bitmap(hmap), "scale": scale, "bsdf": NESTED[nested], **kw}
    return {**ref, "type": "relief_bumpmap"}, ref


CASES = [
    ("diffuse", "front", {}), ("diffuse", "back", {}),
    ("roughconductor", "front", {"flip_invalid_normals": False}),
    ("aniso", "front", {}), ("aniso", "back", {}), ("aniso", "plane", {"use_shadowing_function": False}),
    ("plastic", "back", {"flip_invalid_normals": False}),
    ("roughdielectric", "front", {}),
]


@pytest.mark.parametrize("nested,view,kw", CASES)
def test_height_mode_matches_builtin(nested, view, kw):
    ours, ref = _pair(nested, **kw)
    a, b = render(ours, view=view), render(ref, view=view)
    assert np.isfinite(a).all() and b.mean() > 1e-2
    assert_same_image(a, b)


def test_height_mode_matches_builtin_rgb_map_prb_and_large_scale():
    rgb = np.random.default_rng(5).random((8, 8, 3)).astype(np.float32)
    ours, ref = _pair("aniso", rgb, scale=2.0)
    a, b = render(ours, integrator="prb"), render(ref, integrator="prb")
    assert_same_image(a, b)


def test_scale_zero_stays_a_parameter_across_calls_of_other_widths():
    """Dr.Jit 1.5 widens a literal 0 in place when it multiplies a wider array:
    scale=0 became a per-lane array of the first call's width, and a call of
    another width (the next render, the raster's bump filter) failed.  Both
    plugins at scale 0 against the built-in, at three widths in turn."""
    ours = mi.load_dict(_pair("roughconductor", scale=0.0)[0])
    ref = mi.load_dict(_pair("roughconductor", scale=0.0)[1])
    tilt = mi.load_dict({"type": "relief_bumpmap", "mode": "tilt", "scale": 0.0,
                         "tilt": bitmap(np.random.default_rng(9).random((8, 8, 3)).astype(np.float32)),
                         "bsdf": NESTED["roughconductor"]})
    plain = mi.load_dict(NESTED["roughconductor"])
    rng = np.random.default_rng(8)
    for n in (16, 37, 5):
        si = local_si(n, wi=(0.3, -0.2, 1.0))
        si.uv = mi.Point2f(*rng.random((2, n)).astype(np.float32))
        wo = mi.Vector3f(*(rng.normal(size=(3, n)) * [[0.3], [0.3], [1.0]]).astype(np.float32))
        wo = dr.normalize(mi.Vector3f(wo.x, wo.y, dr.abs(wo.z)))
        a = np.array(ours.eval(mi.BSDFContext(), si, wo))
        b = np.array(ref.eval(mi.BSDFContext(), si, wo))
        assert np.abs(a - b).max() <= 1e-6 * max(np.abs(b).max(), 1e-3), n
        assert dr.width(mi.traverse(ours)["scale"]) == 1
        # tilt mode at scale 0 is the nested BSDF itself
        c = np.array(tilt.eval(mi.BSDFContext(), si, wo))
        d = np.array(plain.eval(mi.BSDFContext(), si, wo))
        assert np.abs(c - d).max() <= 1e-6 * max(np.abs(d).max(), 1e-3), n
        assert dr.width(mi.traverse(tilt)["scale"]) == 1
    ref_img = render(_pair("roughconductor", scale=0.0)[1])
    for _ in range(2):                  # renders of other widths after the evaluations
        assert_same_image(render(_pair("roughconductor", scale=0.0)[0]), ref_img)


def _wall_obj(path):
    # A quad in the x = 0 plane facing +x whose u runs along -z: the built-in
    # projects the world dp_du = (0, 0, -2) against the *local* normal (0, 0, 1)
    # of a flat map, a zero vector, so its shading frame collapses.
    path.write_text("v 0 -1 1\nv 0 -1 -1\nv 0 1 -1\nv 0 1 1\n"
                    "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nf 1/1 2/2 3/3\nf 1/1 3/3 4/4\n")
    return str(path)


def _wall_scene(obj, bsdf):
    return mi.load_dict({
        "type": "scene", "integrator": {"type": "path", "max_depth": 3},
        "sensor": {"type": "perspective", "fov": 40,
                   "to_world": T().look_at(origin=[4, 0.5, 0.3], target=[0, 0, 0], up=[0, 1, 0]),
                   "film": {"type": "hdrfilm", "width": 16, "height": 16},
                   "sampler": {"type": "independent", "sample_count": 4}},
        "wall": {"type": "obj", "filename": obj, "bsdf": bsdf},
        "env": {"type": "constant"}}, optimize=False)


@pytest.mark.parametrize("nested", ["roughplastic", "aniso"])
def test_constant_height_map_is_the_builtins_surface_or_unperturbed_where_it_breaks(tmp_path, nested):
    obj = _wall_obj(tmp_path / "wall.obj")
    nb = {"type": "roughplastic", "alpha": 0.2} if nested == "roughplastic" else NESTED[nested]
    flat = np.full((8, 8), 0.5, np.float32)
    plain = np.array(mi.render(_wall_scene(obj, nb), seed=1))
    ours = np.array(mi.render(_wall_scene(obj, {"type": "relief_bumpmap", "height": bitmap(flat),
                                                "bsdf": nb}), seed=1))
    assert plain.mean() > 0.05
    # float rounding of the local-x frame, which the anisotropic lobe (alpha_u
    # 0.05) magnifies: measured 2e-6 on the CI machine, 1.4e-5 (11 of 256
    # pixels) on an AVX-512 one
    assert_same_image(ours, plain, rtol=5e-5)
    if nested == "roughplastic":   # the measured failure of the built-in
        builtin = np.array(mi.render(_wall_scene(obj, {"type": "bumpmap", "height": bitmap(flat),
                                                       "bsdf": nb}), seed=1))
        assert np.isnan(builtin).mean() > 0.5
    # On an ordinary scene (a sphere) a flat map keeps the built-in's frame,
    # which its dp_du rotates about n: the image is the built-in's, not the
    # nested BSDF's (measured max 2.04 apart for the anisotropic one).
    for height in ({"type": "uniform", "value": 0.7}, bitmap(flat)):
        a = render({"type": "relief_bumpmap", "height": height, "bsdf": nb})
        assert_same_image(a, render({"type": "bumpmap", "height": height, "bsdf": nb}))


@pytest.mark.parametrize("view", ["plane", "back", "front"])
def test_tilt_mode_is_the_lecture_normal(view):
    # constant (r, g): n' = normalize(n + r s + g t); the built-in normalmap
    # with that normal in the shading frame must render the same. s, t follow
    # +u, +v: the rectangle's shading frame is (s, t), the sphere's is
    # (s, -t) (its v runs against n x s).
    r, g, k = 0.3, -0.5, 0.8
    tilt = np.tile(np.float32([0.5 * (r + 1), 0.5 * (g + 1), 1.0]), (4, 4, 1))
    sign_t = -1.0 if view == "front" else 1.0
    n = np.array([k * r, sign_t * k * g, 1.0])
    n /= np.linalg.norm(n)
    nmap = np.tile(((n + 1) / 2).astype(np.float32), (4, 4, 1))
    ours = {"type": "relief_bumpmap", "mode": "tilt", "tilt": bitmap(tilt), "scale": k,
            "bsdf": NESTED["aniso"]}
    ref = {"type": "normalmap", "normalmap": bitmap(nmap), "bsdf": NESTED["aniso"]}
    a, b = render(ours, view=view), render(ref, view=view)
    assert b.mean() > 1e-2
    assert_same_image(a, b)


@pytest.mark.parametrize("nested,view", [("aniso", "front"), ("aniso", "back"), ("diffuse", "front")])
def test_8bit_height_map_with_flat_cells_matches_builtin(nested, view, tmp_path):
    # An 8-bit PNG of plateaus: wherever neighbouring texels hold the same
    # level the height gradient is exactly zero; there the frame must still
    # be the built-in's (on the sphere its dp_du rotates the frame about n,
    # which an anisotropic BSDF sees).
    from PIL import Image
    levels = np.random.default_rng(4).integers(0, 256, (4, 4))
    png = tmp_path / "h8.png"
    Image.fromarray(np.repeat(np.repeat(levels, 4, 0), 4, 1).astype(np.uint8)).save(png)
    height = {"type": "bitmap", "filename": str(png), "raw": True}
    ref = {"type": "bumpmap", "height": height, "scale": 0.3, "bsdf": NESTED[nested]}
    a, b = render({**ref, "type": "relief_bumpmap"}, view=view), render(ref, view=view)
    assert b.mean() > 1e-2
    assert_same_image(a, b)


def test_tilt_mode_frame_follows_uv_tangents():
    si = local_si(1, wi=(0.2, 0.1, 1.0))
    # a rotated, stretched parametrization: s, t must follow dp_du, dp_dv
    si.dp_du = mi.Vector3f(0, 3, 0.5)
    si.dp_dv = mi.Vector3f(-2, 0.2, 0)
    b = mi.load_dict({"type": "relief_bumpmap", "mode": "tilt", "scale": 0.5,
                      "tilt": bitmap(np.tile(np.float32([1.0, 0.5, 1.0]), (2, 2, 1))),
                      "bsdf": {"type": "diffuse"}})
    wo = dr.normalize(mi.Vector3f(0.0, 0.8, 1.0))
    # r = 0.5, g = 0 -> n' = normalize((0, 0, 1) + 0.5 (0, 1, 0)); the diffuse
    # value is proportional to cos(n', wo) times Estevez's term
    n = np.array([0, 0.5, 1]) / np.linalg.norm([0, 0.5, 1])
    cos = float(np.dot(n, np.array(wo).ravel()))
    tan2_n, tan2_o = (n[0] ** 2 + n[1] ** 2) / n[2] ** 2, (1 - 1 / 1.64) / (1 / 1.64)
    shadow = 2 / (1 + np.sqrt(1 + min(tan2_n / 8, 1) * tan2_o))
    val = float(b.eval(mi.BSDFContext(), si, wo).x[0])
    assert abs(val - 0.5 / np.pi * cos * shadow) <= 1e-6


@pytest.mark.parametrize("mode,nested,wi", [("height", "aniso", (0.4, -0.2, 1.0)),
                                            ("height", "diffuse", (-0.6, 0.3, 0.5)),
                                            ("tilt", "roughconductor", (0.3, 0.3, 1.0))])
def test_chi2_sampling_matches_pdf(mode, nested, wi, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)   # a failing test writes chi2_data.py into the cwd
    if mode == "height":   # a ramp: constant gradient (0.6, -0.3) * 2 in uv
        v, u = (np.mgrid[0:8, 0:8] + 0.5) / 8
        tex = bitmap(0.6 * u - 0.3 * v)
    else:
        tex = bitmap(np.tile(np.float32([0.8, 0.35, 1.0]), (2, 2, 1)))
    d = {"type": "relief_bumpmap", "mode": mode, "scale": 2.0, "tex": tex, "bsdf": NESTED[nested]}
    ok, msg = run_chi2(*chi2_adapter(d, uv=(0.45, 0.55), wi=wi))
    assert ok, msg


@pytest.mark.parametrize("mode", ["height", "flat", "tilt"])
def test_gradient_reaches_heights_and_matches_finite_differences(mode):
    # "flat": a constant height map, where fits start
    rng = np.random.default_rng(6)
    if mode in ("height", "flat"):
        tex = 0.5 + 0.2 * rng.random((8, 8, 1)) * (mode == "height")
        d = {"type": "relief_bumpmap", "height": bitmap(tex), "scale": 0.05,
             "bsdf": {"type": "roughplastic", "alpha": 0.3}}
    else:
        tex = 0.5 + 0.15 * rng.normal(size=(8, 8, 3))
        d = {"type": "relief_bumpmap", "mode": "tilt", "tilt": bitmap(tex), "scale": 1.0,
             "bsdf": {"type": "roughplastic", "alpha": 0.3}}
    sc = plane_scene(d)
    integ = mi.load_dict({"type": "prb", "max_depth": 2})
    params = mi.traverse(sc)
    key = "shape.bsdf.nested_texture.data"
    base = mi.TensorXf(params[key])
    direction = mi.TensorXf(rng.normal(size=tex.shape).astype(np.float32))
    weights = mi.TensorXf(rng.random((24, 24, 3)).astype(np.float32))

    def loss(img):
        return dr.mean(img * weights, axis=None)

    def loss_at(step):
        params[key] = base + step * direction
        params.update()
        return weighted_mean64(mi.render(sc, params, integrator=integ, seed=11, spp=4), weights)

    dr.enable_grad(params[key])
    params.update()
    # the gradient pass replays the primal with seed_grad: d(seed-11 image)
    dr.backward(loss(mi.render(sc, params, integrator=integ, seed=12, seed_grad=11, spp=4)))
    grad = np.array(dr.grad(params[key]))
    used = grad[..., :2] if mode == "tilt" else grad   # tilt maps ignore B
    assert (np.abs(used) > 0).mean() > 0.9
    ad = float(np.sum(grad * np.array(direction)))
    dr.disable_grad(params[key])
    with dr.suspend_grad():
        fd_check(loss_at, 2e-3, ad)


def test_traverse_keys_mirror_builtin_and_scale_update():
    ours, ref = (mi.load_dict(d) for d in _pair("aniso"))
    po, pr = mi.traverse(ours), mi.traverse(ref)
    assert sorted(po.keys()) == sorted(pr.keys())
    assert {"scale", "nested_texture.data", "nested_bsdf.alpha_v.value"} <= set(po.keys())
    text = str(ours)
    assert "ReliefBumpMap" in text and "mode = height" in text and "scale = 0.3" in text
    po["scale"] = 0.9
    pr["scale"] = 0.9
    po.update(); pr.update()
    si = local_si(32, wi=(0.3, 0.2, 1.0))
    si.uv = mi.Point2f(*np.random.default_rng(1).random((2, 32)))
    wo = dr.normalize(mi.Vector3f(-0.3, 0.4, 1.0))
    ctx = mi.BSDFContext()
    assert dr.allclose(ours.eval(ctx, si, wo), ref.eval(ctx, si, wo), atol=1e-6)
    assert float(dr.max(ours.eval(ctx, si, wo).x)[0]) > 0


@pytest.mark.parametrize("d,match", [
    ({"mode": "displacement", "h": bitmap(HMAP)}, r"relief_bumpmap: parameter 'mode'.*'height', 'tilt'.*displacement"),
    ({"filename": "/nonexistent/relief_h.exr"}, r"relief_bumpmap: parameter 'filename'.*existing image file"),
    ({"mode": "tilt", "t": bitmap(HMAP)}, r"relief_bumpmap: parameter 't'.*3 channels.*1 channel"),
    ({"a": bitmap(HMAP), "b": bitmap(HMAP)}, r"relief_bumpmap: parameter 'height'.*exactly one.*\['a', 'b'\]"),
    ({}, r"relief_bumpmap: parameter 'height'.*nested texture"),
    ({"h": {"type": "checkerboard"}}, r"relief_bumpmap: parameter 'h'.*eval_1_grad.*Checkerboard"),
])
def test_bad_input_names_plugin_and_parameter(d, match):
    with pytest.raises(RuntimeError, match=match):
        mi.load_dict({"type": "relief_bumpmap", "bsdf": {"type": "diffuse"}, **d})


def test_bad_files_and_missing_bsdf(tmp_path):
    bad = tmp_path / "garbage.exr"
    bad.write_bytes(b"\x76\x2f\x31\x01 truncated")
    with pytest.raises(RuntimeError, match=r"relief_bumpmap: parameter 'filename'.*cannot read"):
        mi.load_dict({"type": "relief_bumpmap", "filename": str(bad), "bsdf": {"type": "diffuse"}})
    with pytest.raises(RuntimeError, match=r"relief_bumpmap: parameter 'bsdf'.*nested BSDF"):
        mi.load_dict({"type": "relief_bumpmap", "h": bitmap(HMAP)})


def test_file_name_loads_raw_like_a_raw_bitmap(tmp_path):
    assert_file_loads_raw_like_a_raw_bitmap("relief_bumpmap", "filename", HMAP, _pair("diffuse"), tmp_path, scale=0.3)


def test_mono_variant_registers_and_matches_builtin():
    assert_mono_variant_matches_builtin(lambda: _pair("roughconductor"))
    tilt = np.tile(np.float32([0.7, 0.4, 1.0]), (2, 2, 1))
    c = render({"type": "relief_bumpmap", "mode": "tilt", "tilt": bitmap(tilt), "bsdf": NESTED["diffuse"]})
    assert np.isfinite(c).all() and c.mean() > 1e-2


def test_loads_from_xml(tmp_path):
    path = tmp_path / "tilt.exr"
    mi.Bitmap(np.tile(np.float32([0.8, 0.35, 1.0]), (2, 2, 1))).write(str(path))
    b = mi.load_string(f"""<bsdf version="3.0.0" type="relief_bumpmap">
        <string name="mode" value="tilt"/>
        <float name="scale" value="0.5"/>
        <texture name="tilt" type="bitmap">
            <boolean name="raw" value="true"/><string name="filename" value="{path}"/>
        </texture>
        <bsdf type="diffuse"/>
    </bsdf>""")
    assert b.mode == "tilt" and "scale" in mi.traverse(b).keys()
    assert float(mi.traverse(b)["scale"][0]) == 0.5
