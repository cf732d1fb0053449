"""relief_normalmap against Mitsuba's built-in normalmap (same scene, seed,
spp) on front and back faces with isotropic and anisotropic nested BSDFs; its
sampling by chi-square; gradients to the texels against finite differences;
bad input; the mono variant."""
import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

from _surface import (assert_file_loads_raw_like_a_raw_bitmap, assert_mono_variant_matches_builtin,
                      assert_same_image, bitmap, chi2_adapter, fd_check, NESTED, normal_map, plane_scene,
                      render, run_chi2, weighted_mean64)
from mitsuba.chi2 import BSDFAdapter

NMAP = normal_map(16)


def _pair(nested, nmap=NMAP, **kw):
    ref = {"type": "normalmap", "normalmap": bitmap(nmap), "bsdf": NESTED[nested], **kw}
    return {**ref, "type": "relief_normalmap"}, ref


CASES = [
    ("diffuse", "front", {}), ("diffuse", "back", {}),
    ("roughconductor", "back", {"flip_invalid_normals": False}),
    ("aniso", "front", {}), ("aniso", "back", {}), ("aniso", "plane", {"use_shadowing_function": False}),
    ("plastic", "front", {"flip_invalid_normals": False}),
    ("roughdielectric", "front", {}),   # rays inside the sphere hit its back faces
]


@pytest.mark.parametrize("nested,view,kw", CASES)
def test_matches_builtin(nested, view, kw):
    ours, ref = _pair(nested, **kw)
    a, b = render(ours, view=view), render(ref, view=view)
    assert np.isfinite(a).all() and b.mean() > 1e-2
    assert_same_image(a, b)


def test_matches_builtin_with_prb_and_tilted_map():
    # strong tilts: many directions get flipped / rejected
    nmap = normal_map(8, tilt=1.5, seed=4)
    ours, ref = _pair("aniso", nmap)
    a, b = render(ours, integrator="prb"), render(ref, integrator="prb")
    assert_same_image(a, b)


def test_flat_map_is_the_nested_bsdf():
    flat = np.tile(np.float32([0.5, 0.5, 1.0]), (4, 4, 1))
    ours, _ = _pair("aniso", flat)
    a, b = render(ours, view="plane"), render(NESTED["aniso"], view="plane")
    assert_same_image(a, b)


def test_traverse_keys_mirror_builtin_and_update():
    ours, ref = (mi.load_dict(d) for d in _pair("aniso"))
    po, pr = mi.traverse(ours), mi.traverse(ref)
    assert sorted(po.keys()) == sorted(pr.keys())
    assert "normalmap.data" in po.keys() and "nested_bsdf.alpha_u.value" in po.keys()
    assert po.flags("normalmap.data") & mi.ParamFlags.Discontinuous
    text = str(ours)
    assert "ReliefNormalMap" in text and "RoughConductor" in text and "flip_invalid_normals = True" in text
    # After the same texel update, both evaluate alike
    new = mi.TensorXf(normal_map(16, tilt=0.9, seed=9))
    po["normalmap.data"] = new
    pr["normalmap.data"] = new
    po.update(); pr.update()
    si = mi.SurfaceInteraction3f(dr.zeros(mi.SurfaceInteraction3f, 64))
    rng = np.random.default_rng(0)
    si.uv = mi.Point2f(*rng.random((2, 64)))
    si.sh_frame = mi.Frame3f(mi.Vector3f(0, 0, 1))
    si.wi = dr.normalize(mi.Vector3f(0.3, 0.1, 1))
    wo = dr.normalize(mi.Vector3f(*(rng.normal(size=(3, 64)) + [[0], [0], [1.5]])))
    ctx = mi.BSDFContext()
    assert dr.allclose(ours.eval(ctx, si, wo), ref.eval(ctx, si, wo), atol=1e-6)
    assert dr.allclose(ours.pdf(ctx, si, wo), ref.pdf(ctx, si, wo), atol=1e-6)


@pytest.mark.parametrize("nested,wi", [("aniso", (0.4, -0.2, 1.0)), ("diffuse", (-0.6, 0.3, 0.5)),
                                       ("roughconductor", (0.0, 0.0, 1.0))])
def test_chi2_sampling_matches_pdf(nested, wi, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)   # a failing test writes chi2_data.py into the cwd
    wi = [float(x) for x in np.asarray(wi) / np.linalg.norm(wi)]
    # one tilted normal (about 30 degrees) over the whole map
    n = np.array([0.45, 0.2, 0.87])
    n /= np.linalg.norm(n)
    nmap = np.tile(((n + 1) / 2).astype(np.float32), (2, 2, 1))
    d = {"type": "relief_normalmap", "normalmap": bitmap(nmap), "bsdf": NESTED[nested]}
    ok, msg = run_chi2(*BSDFAdapter("relief_normalmap", d, wi=wi))
    assert ok, msg
    # the same on a surface interaction with a real shading frame
    ok, msg = run_chi2(*chi2_adapter(d, wi=wi))
    assert ok, msg


def test_gradient_reaches_texels_and_matches_finite_differences():
    nmap = normal_map(8, tilt=0.3, seed=5)
    d = {"type": "relief_normalmap", "normalmap": bitmap(nmap),
         "bsdf": {"type": "roughplastic", "alpha": 0.3}}
    sc = plane_scene(d)
    integ = mi.load_dict({"type": "prb", "max_depth": 2})
    params = mi.traverse(sc)
    key = "shape.bsdf.normalmap.data"
    base = mi.TensorXf(params[key])
    rng = np.random.default_rng(3)
    direction = mi.TensorXf(rng.normal(size=nmap.shape).astype(np.float32))
    weights = mi.TensorXf(rng.random((24, 24, 3)).astype(np.float32))

    def loss_at(step):
        params[key] = base + step * direction
        params.update()
        img = mi.render(sc, params, integrator=integ, seed=11, spp=4)
        return weighted_mean64(img, weights)

    dr.enable_grad(params[key])
    params.update()
    # Mitsuba refuses seed_grad == seed; the gradient pass replays the primal
    # with seed_grad, so this is the derivative of the seed-11 image.
    img = mi.render(sc, params, integrator=integ, seed=12, seed_grad=11, spp=4)
    loss = dr.mean(img * weights, axis=None)
    dr.backward(loss)
    grad = np.array(dr.grad(params[key]))
    assert (np.abs(grad) > 0).mean() > 0.9   # almost every texel is visible and moves the image
    ad = float(np.sum(grad * np.array(direction)))
    dr.disable_grad(params[key])
    with dr.suspend_grad():
        fd_check(loss_at, 2e-3, ad)
        # one texel on its own (red channel of a centre texel)
        e = np.zeros(nmap.shape, np.float32)
        e[4, 3, 0] = 1
        direction = mi.TensorXf(e)
        fd_check(loss_at, 5e-3, float(grad[4, 3, 0]))


@pytest.mark.parametrize("d,match", [
    ({"normalmap": "/nonexistent/relief_nm.png"}, r"relief_normalmap: parameter 'normalmap'.*existing image file"),
    ({"normalmap": bitmap(np.zeros((4, 4)))}, r"relief_normalmap: parameter 'normalmap'.*3 channels.*1 channel"),
    ({}, r"relief_normalmap: parameter 'normalmap'"),
])
def test_bad_input_names_plugin_and_parameter(d, match):
    with pytest.raises(RuntimeError, match=match):
        mi.load_dict({"type": "relief_normalmap", "bsdf": {"type": "diffuse"}, **d})


def test_bad_files_and_missing_bsdf(tmp_path):
    bad = tmp_path / "garbage.png"
    bad.write_bytes(b"not an image at all")
    with pytest.raises(RuntimeError, match=r"relief_normalmap: parameter 'normalmap'.*cannot read"):
        mi.load_dict({"type": "relief_normalmap", "normalmap": str(bad), "bsdf": {"type": "diffuse"}})
    gray = tmp_path / "gray.exr"
    mi.Bitmap(np.zeros((4, 4, 1), np.float32)).write(str(gray))
    with pytest.raises(RuntimeError, match=r"relief_normalmap: parameter 'normalmap'.*3 channels"):
        mi.load_dict({"type": "relief_normalmap", "normalmap": str(gray), "bsdf": {"type": "diffuse"}})
    with pytest.raises(RuntimeError, match=r"relief_normalmap: parameter 'bsdf'.*nested BSDF"):
        mi.load_dict({"type": "relief_normalmap", "normalmap": bitmap(NMAP)})


def test_file_name_loads_raw_like_a_raw_bitmap(tmp_path):
    assert_file_loads_raw_like_a_raw_bitmap("relief_normalmap", "normalmap", NMAP, _pair("diffuse"), tmp_path)


def test_mono_variant_registers_and_matches_builtin():
    assert_mono_variant_matches_builtin(lambda: _pair("roughconductor"))


def test_loads_from_xml_like_the_builtin(tmp_path):
    path = tmp_path / "nm.exr"
    mi.Bitmap(NMAP).write(str(path))
    xml = """<bsdf version="3.0.0" type="{t}">
        <texture name="normalmap" type="bitmap">
            <boolean name="raw" value="true"/>
            <string name="filename" value="{f}"/>
        </texture>
        <boolean name="flip_invalid_normals" value="false"/>
        <bsdf type="roughconductor"><float name="alpha_u" value="0.05"/><float name="alpha_v" value="0.4"/></bsdf>
    </bsdf>"""
    ours = mi.load_string(xml.format(t="relief_normalmap", f=path))
    ref = mi.load_string(xml.format(t="normalmap", f=path))
    assert not ours.flip_normals
    si = mi.SurfaceInteraction3f(dr.zeros(mi.SurfaceInteraction3f, 16))
    si.uv = mi.Point2f(*np.random.default_rng(2).random((2, 16)))
    si.wi = dr.normalize(mi.Vector3f(0.5, -0.4, 0.3))
    wo = dr.normalize(mi.Vector3f(-0.2, 0.3, 1))
    ctx = mi.BSDFContext()
    assert dr.allclose(ours.eval(ctx, si, wo), ref.eval(ctx, si, wo), atol=1e-6)
    assert ours.flags() == ref.flags() and ours.component_count() == ref.component_count()


def test_attributes_come_from_the_nested_bsdf():
    ours = mi.load_dict(_pair("diffuse")[0])
    si = mi.SurfaceInteraction3f(dr.zeros(mi.SurfaceInteraction3f, 1))
    assert ours.has_attribute("reflectance")[0]
    assert dr.allclose(ours.eval_attribute_3("reflectance", si), [0.7, 0.5, 0.3])
    assert dr.allclose(ours.eval_diffuse_reflectance(si), [0.7, 0.5, 0.3])


@pytest.mark.parametrize("form", ["xml", "dict"])
def test_constant_rgb_map_renders_like_builtin(form):
    """<rgb name="normalmap" value=.../>: the built-in makes a constant texture of it."""
    def bsdf(kind):
        if form == "dict":
            return {"type": kind, "normalmap": {"type": "rgb", "value": [0.6, 0.5, 0.9]},
                    "bsdf": NESTED["roughconductor"]}
        return mi.load_string(f"""<bsdf version="3.0.0" type="{kind}">
            <rgb name="normalmap" value="0.6, 0.5, 0.9"/>
            <bsdf type="roughconductor"><float name="alpha" value="0.2"/></bsdf></bsdf>""")
    a, b = render(bsdf("relief_normalmap")), render(bsdf("normalmap"))
    flat = render(NESTED["roughconductor"] if form == "dict" else mi.load_string(
        '<bsdf version="3.0.0" type="roughconductor"><float name="alpha" value="0.2"/></bsdf>'))
    assert np.abs(b - flat).max() > 0.05 * b.max()     # the map tilts the normal
    assert_same_image(a, b)
