"""Dynamic cube maps (raster.reflection.dynamic_cubemap): face cameras against the GL
cube-map table, a map of an environment against the emitter's eval, and a
mirror ball beside an emissive box against Mitsuba's ``path`` (max_depth 2,
camera -> conductor -> box/environment): the box shows where Mitsuba shows
it, within the parallax of the centre-of-projection approximation, and moves
with the box."""
import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

import mitsuba_plugins.envmap_convert
import raster
from mitsuba_plugins import ReliefError
from raster.reflection import dynamic_cubemap as dc
from raster.reflection import reflection_map as rm
from mitsuba_plugins.envmap_convert import cube_direction, cube_face
from _rayref import T, sensor


def test_face_cameras_follow_the_gl_table():
    """The ray through padded pixel (j, i) of face f is cube_direction(f, s, t)
    with s = (j - 1/2)/N, t = (i - 1/2)/N (border pixels lie beyond the edge)."""
    N = 6
    centre = np.array([0.5, -1.0, 2.0])
    j, i = np.meshgrid(np.arange(N + 2), np.arange(N + 2))
    for f in range(6):
        cam = dc.face_camera(centre, f, N, near=1e-3)
        X = mi.Float((j + 0.5).ravel().astype(np.float32))
        Y = mi.Float((i + 0.5).ravel().astype(np.float32))
        o, d = cam.ray(X, Y)
        np.testing.assert_allclose(np.array(o).ravel(), centre, atol=1e-6)
        s, t = ((j - 0.5) / N).ravel(), ((i - 0.5) / N).ravel()
        # beyond the edge the face plane continues: direction major + sc s_axis + tc t_axis
        major, sa, ta = (np.array(v) for v in mitsuba_plugins.envmap_convert.cube_face_axes(f))
        expect = major + (2 * s - 1)[:, None] * sa + (2 * t - 1)[:, None] * ta
        expect /= np.linalg.norm(expect, axis=1, keepdims=True)
        np.testing.assert_allclose(np.array(d).T, expect, atol=1e-6)
        inner = ((j >= 1) & (j <= N) & (i >= 1) & (i <= N)).ravel()
        face, s2, t2 = cube_face(d)
        assert np.all(np.array(face)[inner] == f)
        np.testing.assert_allclose(np.array(s2)[inner], s[inner], atol=1e-6)
        np.testing.assert_allclose(np.array(cube_direction(f, s2, t2)).T[inner], expect[inner], atol=1e-6)


def test_cube_map_of_an_environment_matches_its_eval():
    """Rendering only the environment: the map's bilinear lookups converge to
    the emitter (error falling with the resolution, about 1/N^2)."""
    h, w = 8, 16
    v, u = np.meshgrid(np.linspace(0, 1, h), np.linspace(0, 1, w), indexing="ij")
    img = np.stack([0.5 + 0.4 * np.cos(2 * np.pi * u), 0.5 + 0.4 * np.sin(np.pi * v), 0.3 + 0 * u], -1)
    sc = mi.load_dict({"type": "scene", "sensor": sensor(res=(8, 8)),
                       "env": {"type": "envmap", "bitmap": mi.Bitmap(img.astype(np.float32))}})
    data = raster.load(sc)
    d = np.random.default_rng(0).normal(size=(3000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    R = mi.Vector3f(d.T.astype(np.float32))
    ref = np.array(rm.environment(data)(R, mi.Bool(True)))
    errs = [np.abs(np.array(dc.render_cubemap(data, [1.0, 2.0, 3.0], n).lookup(R)) - ref).mean() for n in (8, 32)]
    assert errs[1] < 5e-3 and errs[1] < errs[0] / 6, errs


def _scene(box_pos, box_scale, res=64):
    return mi.load_dict({
        "type": "scene", "integrator": {"type": "path", "max_depth": 2},
        "sensor": sensor(origin=(0, 0, 3.0), target=(0, 0, 0), res=(res, res), fov=26, spp=16),
        "ball": {"type": "sphere", "radius": 0.6, "bsdf": {"type": "conductor"}},
        "box": {"type": "cube", "to_world": T().translate(box_pos).scale(box_scale),
                "emitter": {"type": "area", "radiance": {"type": "rgb", "value": [1.0, 0.3, 0.1]}}},
        "env": {"type": "constant", "radiance": {"type": "rgb", "value": [0.1, 0.2, 0.4]}}}, optimize=False)


def _box_in_ball(img, shape_index):
    """Pixels of the ball showing the box (red channel of the emitter), and the
    centroid of the box's red excess over the sky (sub-pixel)."""
    ball = shape_index == 0
    m = (img[..., 0] > 0.55) & ball
    w = np.where(ball, np.maximum(img[..., 0] - 0.1, 0.0), 0.0)
    y, x = np.mgrid[0:img.shape[0], 0:img.shape[1]]
    c = np.array([(w * x).sum(), (w * y).sum()]) / w.sum() if w.sum() > 0 else np.full(2, np.nan)
    return m, c


def _compare(sc, res=64, cubemap_size=64):
    ref = np.array(mi.render(sc, spp=64))
    f = raster.render(sc, spp=4, reflections="dynamic", cubemap_size=cubemap_size).numpy()
    ball = f["shape_index"] == 0
    m_ref, c_ref = _box_in_ball(ref, f["shape_index"])
    m_our, c_our = _box_in_ball(f["color"], f["shape_index"])
    iou = (m_ref & m_our).sum() / max((m_ref | m_our).sum(), 1)
    return dict(err=np.abs(f["color"] - ref)[ball].mean(), iou=iou, shift=c_our - c_ref, n=m_ref.sum(),
                c_ref=c_ref, c_our=c_our, frame=f)


def test_far_box_appears_where_path_tracing_shows_it():
    """Box 100x farther and larger (same solid angle, r/D = 6e-4): the
    reflection agrees with Mitsuba's mirror to a fraction of a pixel
    (measured at 64^2: IoU 0.91 of the thresholded box pixels, centroid of the
    box's radiance shifted by 0.09 px, mean abs error over the ball 4.6e-4);
    without the dynamic map the mirror shows the environment only."""
    sc = _scene([1000.0, 0.0, 400.0], 200.0)
    r = _compare(sc)
    assert r["n"] > 30
    assert r["iou"] >= 0.85 and np.abs(r["shift"]).max() <= 0.2 and r["err"] <= 1e-3, r
    env_only = raster.render(sc, spp=4).numpy()
    assert _box_in_ball(env_only["color"], env_only["shape_index"])[0].sum() == 0


def test_near_box_within_parallax_and_moving_it_moves_the_reflection():
    """Box at distance D = 5.4 from a ball of radius r = 0.6: the map's centre of
    projection shifts the reflection by up to about r / D radians (measured at
    64^2: centroid shift 0.85 px, 0.43 px at D = 10.8, IoU 0.84, mean abs
    error over the ball 2.5e-3); moving the box up moves its
    reflection up as in Mitsuba's image; cube maps are re-rendered per frame."""
    sc = _scene([5.0, 0.0, 2.0], 1.0)
    r0 = _compare(sc)
    assert r0["n"] > 30 and r0["iou"] >= 0.75 and np.abs(r0["shift"]).max() <= 1.5 and r0["err"] <= 5e-3, r0
    params = mi.traverse(sc)
    p = np.array(params["box.vertex_positions"]).reshape(-1, 3)
    params["box.vertex_positions"] = mi.Float((p + [0.0, 1.2, 0.0]).ravel().astype(np.float32))
    params.update()
    r1 = _compare(sc)
    assert r1["n"] > 20 and r1["iou"] >= 0.6 and np.abs(r1["shift"]).max() <= 1.5, r1
    move_ref, move_our = r1["c_ref"] - r0["c_ref"], r1["c_our"] - r0["c_our"]
    assert move_ref[1] < -3                       # up in the image (rows grow downwards)
    np.testing.assert_allclose(move_our, move_ref, atol=1.0)


def test_api_and_errors():
    sc = _scene([5.0, 0.0, 2.0], 1.0, res=16)
    cm = dc.dynamic_cubemap(sc, "ball", 8)
    assert cm.numpy().shape == (6, 8, 8, 3) and np.isfinite(cm.numpy()).all()
    # the ball is left out of its own map: the +X face sees the box, the others the sky
    faces = cm.numpy()
    assert faces[0, ..., 0].max() == pytest.approx(1.0) and faces[1].max() == pytest.approx(0.4)
    same = raster.render(sc, reflections="dynamic", cubemaps={0: cm}).numpy()["color"]
    np.testing.assert_allclose(same, raster.render(sc, reflections="dynamic", cubemap_size=8).numpy()["color"],
                               atol=1e-6)
    with pytest.raises(ReliefError, match="no shape"):
        dc.dynamic_cubemap(sc, "teapot", 8)
    with pytest.raises(ReliefError, match="cubemap_size"):
        dc.dynamic_cubemap(sc, 0, 0)
    for bad in ({0: 5}, [cm], {"ball": cm}):
        with pytest.raises(ReliefError, match=r"^raster: cubemaps: expected \{part index: cube map\}"):
            raster.render(sc, reflections="dynamic", cubemaps=bad)


XML = """<scene version="3.0.0">
    <sensor type="perspective">
        <float name="fov" value="30"/>
        <transform name="to_world"><lookat origin="0, 0, 3" target="0, 0, 0" up="0, 1, 0"/></transform>
        <film type="hdrfilm"><integer name="width" value="20"/><integer name="height" value="16"/></film>
    </sensor>
    <emitter type="constant"><rgb name="radiance" value="0.1, 0.2, 0.4"/></emitter>
    <shape type="sphere"><float name="radius" value="0.6"/><bsdf type="conductor"/></shape>
    <shape type="cube"><transform name="to_world"><scale value="0.5"/><translate x="2" z="1"/></transform>
        <emitter type="area"><rgb name="radiance" value="1, 0.3, 0.1"/></emitter></shape>
</scene>
"""


def test_cli_reflections(tmp_path):
    """relief raster --reflections none|env|dynamic --cubemap-size N equals raster.render."""
    from relief.cli import main
    path = tmp_path / "s.xml"
    path.write_text(XML)
    sc = mi.load_file(str(path))
    for mode in ("none", "env", "dynamic"):
        out = tmp_path / f"{mode}.exr"
        assert main(["raster", str(path), "-o", str(out), "--reflections", mode, "--cubemap-size", "16"]) == 0
        img = np.array(mi.Bitmap(str(out)))
        np.testing.assert_array_equal(img, np.asarray(raster.render(sc, reflections=mode, cubemap_size=16).color))
        if mode == "none":
            assert img[8, 10].max() == 0                       # the ball's centre: black without reflections
        else:
            np.testing.assert_allclose(img[8, 10], [0.1, 0.2, 0.4], rtol=1e-5)   # the sky behind the eye
        assert (img[..., 0] > 0.5).any() == (mode == "dynamic")   # the box, seen in the mirror
    with pytest.raises(SystemExit):
        main(["raster", str(path), "-o", str(tmp_path / "x.exr"), "--reflections", "mirror"])


def test_gradient_through_the_dynamic_map():
    """d image / d box radiance reaches the mirror through the cube map (the box
    itself is outside the view): AD vs central differences (measured 4.0641 vs 4.0640)."""
    sc = _scene([5.0, 0.0, 2.0], 1.0, res=32)
    params = mi.traverse(sc)
    key = "box.emitter.radiance.value"
    w = mi.TensorXf(np.random.default_rng(1).random((32, 32, 3)).astype(np.float32))
    loss = lambda: dr.sum(raster.render(sc, reflections="dynamic", cubemap_size=16).color * w, axis=None)  # noqa
    dr.enable_grad(params[key])
    params.update()
    dr.backward(loss())
    g = float(np.array(dr.grad(params[key])).ravel()[0])
    base = np.array(params[key]).ravel()
    dr.disable_grad(params[key])
    vals = []
    for sgn in (1, -1):
        params[key] = mi.Color3f(*[float(x) for x in base + sgn * 0.05 * np.array([1.0, 0, 0])])
        params.update()
        vals.append(float(np.asarray(loss()).ravel()[0]))
    fd = (vals[0] - vals[1]) / 0.1
    assert fd > 0.5 and abs(g - fd) <= 0.02 * fd, (g, fd)
