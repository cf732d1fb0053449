"""Outputs that cannot be written are one line naming the file (exit status
2), and an EXR and its PNG preview are written together or not at all; a
scene Mitsuba refuses to render (no integrator) is one line too."""
import os

import numpy as np
import pytest

from mitsuba_plugins import ReliefError
from mitsuba_plugins.imageio import write_image
from relief.cli import main

XML = """<scene version="3.0.0">
    <shape type="sphere"><bsdf type="diffuse"/></shape>
    <emitter type="point"><point name="position" x="1" y="2" z="3"/></emitter>
    <sensor type="perspective"><transform name="to_world"><lookat origin="0, 0, 4" target="0, 0, 0" up="0, 1, 0"/></transform>
        <film type="hdrfilm"><integer name="width" value="8"/><integer name="height" value="8"/></film></sensor>
</scene>"""


def _scene(tmp_path):
    path = tmp_path / "scene.xml"
    path.write_text(XML)
    return str(path)


def _one_line_error(capsys, *parts):
    err = capsys.readouterr().err.strip().splitlines()
    assert len([ln for ln in err if "error" in ln]) == 1 and "Traceback" not in "\n".join(err), err
    assert all(p in err[-1] for p in parts), err[-1]


@pytest.mark.parametrize("command", ["raster", "render"])
def test_output_under_a_file_is_one_line(tmp_path, capsys, command):
    scene = _scene(tmp_path)
    out = os.path.join(scene, "x.exr")          # a "folder" that is a file
    argv = [command, scene, "-o", out] + (["--spp", "1"] if command == "render" else [])
    if command == "render":
        # Mitsuba refuses a scene without an integrator: one line, nothing written
        assert main(argv) == 2
        _one_line_error(capsys, scene, "No integrator")
        (tmp_path / "scene.xml").write_text(XML.replace("<shape", '<integrator type="direct"/><shape'))
    assert main(argv) == 2
    _one_line_error(capsys, out, "is not a folder")


def test_preview_blocked_leaves_no_exr(tmp_path, capsys):
    scene = _scene(tmp_path)
    out = tmp_path / "o"
    (out / "h.png").mkdir(parents=True)
    assert main(["raster", scene, "-o", str(out / "h.exr"), "--aov", "depth"]) == 2
    _one_line_error(capsys, "h.png", "it is a folder")
    assert sorted(os.listdir(out)) == ["h.png"]          # no EXR, no temporary file
    with pytest.raises(ReliefError, match="h.png: cannot write: it is a folder"):
        write_image(str(out / "h.exr"), np.zeros((2, 2, 3), np.float32))
    assert sorted(os.listdir(out)) == ["h.png"]
