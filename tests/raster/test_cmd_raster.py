"""``relief raster``: EXR layers against a Mitsuba ray cast of the same XML
scene, the colour against raster.render, errors as exit status 2."""
import numpy as np
import OpenEXR

import mitsuba as mi
import raster
from relief.cli import main

from _rayref import ray_cast

XML = """<scene version="3.0.0">
    <sensor type="perspective">
        <float name="fov" value="45"/>
        <transform name="to_world"><lookat origin="0.5, 1, 4" target="0, 0, 0" up="0, 1, 0"/></transform>
        <film type="hdrfilm"><integer name="width" value="20"/><integer name="height" value="16"/></film>
    </sensor>
    <emitter type="point"><point name="position" x="1" y="3" z="3"/><rgb name="intensity" value="10"/></emitter>
    <shape type="sphere"><float name="radius" value="0.8"/>
        <bsdf type="diffuse"><rgb name="reflectance" value="0.6, 0.3, 0.2"/></bsdf></shape>
    <shape type="cube"><transform name="to_world"><scale value="0.4"/><translate x="1.2"/></transform></shape>
</scene>
"""


def test_cli_writes_color_and_aov_layers(tmp_path, capsys):
    scene_path = tmp_path / "s.xml"
    scene_path.write_text(XML)
    out = tmp_path / "out" / "r.exr"
    assert main(["raster", str(scene_path), "-o", str(out), "--aov", "depth,normal,uv,shape_index"]) == 0
    printed = capsys.readouterr().out.split()
    assert printed == [str(out), str(out.with_suffix(".png"))] and out.with_suffix(".png").is_file()
    ch = {k: np.array(v.pixels) for k, v in OpenEXR.File(str(out)).channels().items()}
    assert {"RGB", "depth.Y", "normal.X", "normal.Y", "normal.Z", "uv.U", "uv.V", "shape_index.Y"} <= set(ch)
    sc = mi.load_file(str(scene_path))
    ref = ray_cast(sc)
    hit = ref["hit"]
    assert np.array_equal(np.isfinite(ch["depth.Y"]), hit)
    assert (np.abs(ch["depth.Y"][hit] - ref["depth"][hit]) / ref["depth"][hit]).max() <= 1e-4
    assert np.array_equal(ch["shape_index.Y"].astype(int), ref["shape_index"])
    normal = np.stack([ch["normal.X"], ch["normal.Y"], ch["normal.Z"]], -1)
    assert (normal[hit] * ref["normal"][hit]).sum(-1).min() >= 0.9999
    np.testing.assert_array_equal(ch["RGB"], np.asarray(raster.render(sc).color))


def test_cli_errors_exit_2(tmp_path, capsys):
    scene_path = tmp_path / "s.xml"
    scene_path.write_text(XML)
    assert main(["raster", str(scene_path), "-o", str(tmp_path / "a.exr"), "--aov", "albedo"]) == 2
    assert main(["raster", str(scene_path), "-o", str(tmp_path / "a.exr"), "--spp", "2"]) == 2
    assert main(["raster", str(tmp_path / "missing.xml"), "-o", str(tmp_path / "a.exr")]) == 2
    err = capsys.readouterr().err
    assert "unknown AOV" in err and "square" in err and "no such scene file" in err
    assert not (tmp_path / "a.exr").exists()
