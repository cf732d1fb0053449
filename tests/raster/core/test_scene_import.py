"""raster.load on scenes written the way real scenes are: shape groups
whose children have no ids (every child reports the name "shape"), checked
against Mitsuba ray casts through the pixel centres."""
import drjit as dr
import mitsuba as mi
import numpy as np

import raster

from _rayref import primary_rays

GROUP_XML = """<scene version="3.0.0">
  <sensor type="perspective">
    <float name="fov" value="40"/>
    <transform name="to_world"><lookat origin="0.5, 1.5, 5" target="0, 0.1, 0" up="0, 1, 0"/></transform>
    <film type="hdrfilm"><integer name="width" value="48"/><integer name="height" value="36"/>
      <rfilter type="box"/></film>
  </sensor>
  <shape type="shapegroup" id="trio">
    <shape type="cube"><transform name="to_world"><scale value="0.3"/></transform>
      <bsdf type="diffuse"><rgb name="reflectance" value="0.8, 0.1, 0.1"/></bsdf></shape>
    <shape type="sphere"><point name="center" x="0" y="0.55" z="0"/><float name="radius" value="0.25"/>
      <bsdf type="diffuse"><rgb name="reflectance" value="0.1, 0.8, 0.1"/></bsdf></shape>
    <shape type="disk"><transform name="to_world"><scale value="0.6"/><rotate x="1" angle="-90"/>
      <translate y="-0.35"/></transform>
      <bsdf type="diffuse"><rgb name="reflectance" value="0.1, 0.1, 0.8"/></bsdf></shape>
  </shape>
  <shape type="instance"><ref id="trio"/>
    <transform name="to_world"><rotate y="1" angle="25"/><translate x="-0.7"/></transform></shape>
  <shape type="instance"><ref id="trio"/>
    <transform name="to_world"><scale value="1.3"/><translate x="0.7" y="-0.1" z="0.3"/></transform></shape>
</scene>"""


def _reference_albedo(sc):
    """Mitsuba's diffuse reflectance at each pixel centre's first hit (0 on background)."""
    _, _, si, H, W = primary_rays(sc)
    alb = si.bsdf().eval_diffuse_reflectance(si, si.is_valid())
    return np.array(alb).reshape(3, -1).T.reshape(H, W, 3), np.array(si.is_valid()).reshape(H, W)


def test_unnamed_shapegroup_children_all_drawn():
    sc = mi.load_string(GROUP_XML)
    data = raster.load(sc)
    assert len(data.parts) == 6           # 3 children x 2 instances, none dropped
    ref, hit = _reference_albedo(sc)
    f = raster.render(data, shading="albedo")
    ours = np.asarray(f.color)
    # every colour of the group is seen, and each pixel shows the same child as
    # Mitsuba's ray cast (tessellated silhouettes aside: at most 1 % of hits)
    for c in range(3):
        assert ((ours.argmax(-1) == c) & (ours.max(-1) > 0.5)).sum() > 20
    wrong = np.abs(ours - ref).max(-1) > 1e-5
    assert wrong.sum() <= 0.01 * hit.sum(), wrong.sum()


def test_cylinder_matches_ray_casts():
    """Cylinders, tessellated and refined per pixel: depth, normal and uv
    against Mitsuba's ray cast at every pixel both see (an open cylinder shows
    its inside through the top)."""
    from _rayref import T, diffuse, ray_cast, scene, sensor
    sc = scene({"can": {"type": "cylinder", "p0": [0, -0.5, 0], "p1": [0.2, 0.6, -0.1], "radius": 0.45,
                        "bsdf": diffuse((0.5, 0.5, 0.5))},
                "rod": {"type": "cylinder", "to_world": T().translate([0.9, -0.3, 0.4]).rotate([1, 0, 0], -60)
                        .scale([0.15, 0.15, 1.0]), "bsdf": diffuse((0.5, 0.5, 0.5))}},
               sensor(origin=(0.5, 2.5, 3.5), target=(0, 0, 0)))
    ref = ray_cast(sc)
    f = raster.render(sc, shading="albedo").numpy()
    both = (f["shape_index"] == ref["shape_index"]) & ref["hit"]
    assert ref["hit"].sum() > 300
    assert (f["shape_index"] != ref["shape_index"]).sum() <= 0.02 * ref["hit"].sum()
    assert (np.abs(f["depth"][both] - ref["depth"][both]) / ref["depth"][both]).max() <= 1e-4
    assert (f["normal"][both] * ref["normal"][both]).sum(-1).min() >= 0.9999
    du = np.abs(f["uv"][both] - ref["uv"][both])
    du[..., 0] = np.minimum(du[..., 0], 1 - du[..., 0])
    assert du.max() <= 2e-3


def test_unsupported_objects_are_all_named():
    """Curves and SDF grids are refused, every one by id and type (an unnamed
    one by type and index); media are dropped with one warning per scene
    naming each, an error under strict=True."""
    import warnings
    import pytest
    from mitsuba_plugins import ReliefError
    from raster.core.support import RasterWarning
    from _rayref import diffuse, scene, sensor
    import mitsuba as mi
    grid = np.ones((3, 3, 3, 1), np.float32)
    grid[1, 1, 1] = -1.0
    sc = mi.load_dict({"type": "scene", "sensor": sensor(res=(8, 8)), "ball": {"type": "sphere"},
                       "blob": {"type": "sdfgrid", "grid": mi.TensorXf(grid)},
                       "clot": {"type": "sdfgrid", "grid": mi.TensorXf(grid)}})
    with pytest.raises(ReliefError) as e:
        raster.load(sc)
    msg = str(e.value)
    assert "'blob' (SDFGrid)" in msg
    assert "'clot' (SDFGrid)" in msg and "Sphere" not in msg
    # an object without an id: its type and index
    unnamed = mi.load_string('<scene version="3.0.0"><shape type="sphere"/><shape type="sphere"/></scene>')
    assert raster.core.support.name(unnamed.shapes()[1], "shape", 1) == "shape #1 (Sphere, no id)"
    fog = scene({"ball": {"type": "sphere", "bsdf": diffuse((0.5, 0.5, 0.5)),
                          "interior": {"type": "homogeneous"}},
                 "box": {"type": "cube", "exterior": {"type": "homogeneous"}}})
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        raster.render(fog)
        raster.render(fog)
    texts = [str(x.message) for x in w if issubclass(x.category, RasterWarning)]
    assert len(texts) == 1
    assert "'ball' (Sphere): its interior medium (HomogeneousMedium)" in texts[0]
    assert "'box'" in texts[0] and "exterior medium" in texts[0]
    with pytest.raises(ReliefError, match="interior medium"):
        raster.render(fog, strict=True)


def test_emitters_the_shading_cannot_handle_are_refused():
    """A projector was shaded as a point light (a smooth bump where Mitsuba
    lights a sharp block), a sunsky without its sun (0.23x Mitsuba's light),
    a directional area emitter as a diffuse one: all refused, by id and type;
    relief's own emitters pass."""
    import gc
    import pytest
    import mitsuba as mi
    from mitsuba_plugins import ReliefError
    from _rayref import sensor
    ones = lambda shape: mi.Bitmap(np.ones(shape, np.float32))  # noqa: E731
    base = {"type": "scene", "sensor": sensor(res=(8, 8)), "floor": {"type": "rectangle"}}
    refused = {"projector": {"type": "projector", "irradiance": {"type": "bitmap", "bitmap": ones((4, 4, 3))}},
               "sky": {"type": "sunsky"}}
    sc = mi.load_dict({**base, **refused,
                       "panel": {"type": "rectangle", "emitter": {"type": "directionalarea", "radiance": 1.0}}})
    with pytest.raises(ReliefError) as e:
        raster.render(sc)
    msg = str(e.value)
    assert "emitter 'projector' (Projector)" in msg and "emitter 'sky' (SunskyEmitter)" in msg
    assert "(DirectionalArea" in msg
    # Free them now: while a sunsky or directionalarea (no eval_direction) is alive,
    # a symbolic call over emitter pointers in this process (relief_specular's
    # forward mode, later in the same test worker) traces it and fails.
    del sc, e
    gc.collect()
    for ok in ({"type": "relief_envmap", "bitmap": ones((4, 8, 3))}, {"type": "constant"},
               {"type": "spot"}, {"type": "directional"}):
        raster.render(mi.load_dict({**base, "light": ok}))


def test_detail_only_bsdf_shading_draws_is_named_in_the_other_modes():
    """Bump maps and non-bitmap normal maps are drawn by Mitsuba's own wrappers
    in shading='bsdf'; lambert, phong and xtoon shaded them flat without a word
    (the image equalled the bare nested BSDF's). One warning per scene naming
    each, an error with strict=True, nothing in 'bsdf'."""
    import warnings
    import pytest
    import mitsuba as mi
    from mitsuba_plugins import ReliefError
    from raster.core.support import RasterWarning
    from _rayref import sensor
    h = {"type": "bitmap", "raw": True, "bitmap": mi.Bitmap(np.random.default_rng(1).random((8, 8, 1)).astype(np.float32))}
    sc = mi.load_dict({"type": "scene", "sensor": sensor(res=(8, 8)), "l": {"type": "point", "position": [0, 1, 3]},
                       "tile": {"type": "rectangle", "bsdf": {"type": "bumpmap", "height": h, "bsdf": {"type": "diffuse"}}},
                       "ball": {"type": "sphere", "center": [2, 0, 0], "bsdf": {
                           "type": "relief_normalmap", "normalmap": {"type": "rgb", "value": [0.6, 0.5, 0.9]},
                           "bsdf": {"type": "diffuse"}}}})
    for mode, expect in (("lambert", 1), ("phong", 1), ("bsdf", 0)):
        with warnings.catch_warnings(record=True) as w:
            warnings.simplefilter("always")
            raster.render(sc, shading=mode)
            raster.render(sc, shading=mode)
        texts = [str(x.message) for x in w if issubclass(x.category, RasterWarning)]
        assert len(texts) == expect, (mode, texts)
        if expect:
            assert "'tile' (Rectangle): its bump map is drawn with shading='bsdf' only" in texts[0]
            assert "'ball' (Sphere): its normal map (SRGBReflectanceSpectrum" in texts[0]
    with pytest.raises(ReliefError, match=r"bump map .*\(strict=True\)"):
        raster.render(sc, shading="lambert", strict=True)


def test_thin_dielectrics_are_named_as_drawn_like_solid_glass():
    """A thindielectric (a sheet: light passes straight through) was drawn as a
    refracting solid without a word (a probe: 0.88 of Mitsuba's path tracer);
    it is named once per scene, also inside a wrapper; smooth glass is not."""
    import warnings
    import pytest
    import mitsuba as mi
    from mitsuba_plugins import ReliefError
    from raster.core.support import RasterWarning
    from _rayref import sensor
    flat = {"type": "bitmap", "raw": True, "bitmap": mi.Bitmap(np.tile(np.float32([0.5, 0.5, 1.0]), (2, 2, 1)))}
    for bsdf, expect in (({"type": "thindielectric"}, 1),
                         ({"type": "normalmap", "normalmap": flat, "bsdf": {"type": "thindielectric"}}, 1),
                         ({"type": "dielectric"}, 0)):
        sc = mi.load_dict({"type": "scene", "sensor": sensor(res=(8, 8)), "env": {"type": "constant"},
                           "pane": {"type": "sphere", "center": [0, 0, -3], "bsdf": bsdf}})
        with warnings.catch_warnings(record=True) as w:
            warnings.simplefilter("always")
            raster.render(sc)
            raster.render(sc)
        texts = [str(x.message) for x in w if issubclass(x.category, RasterWarning)]
        assert len(texts) == expect, (bsdf["type"], texts)
        if expect:
            assert "'pane' (Sphere): its thindielectric is drawn as a smooth dielectric solid" in texts[0]
            with pytest.raises(ReliefError, match=r"thindielectric .*\(strict=True\)"):
                raster.render(sc, strict=True)
