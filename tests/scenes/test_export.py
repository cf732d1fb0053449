"""Scene builders written as XML load back into the same scene (Mitsuba's own
XML parser against its dict loader)."""
import os
import subprocess
import sys

import mitsuba as mi
import numpy as np
import pytest

import inverse
import scenes
from scenes.export import export_xml

inverse.register()      # the glass scene renders with inverse's relief_specular


SMALL = {"glass": {"res": 16, "spp": 2}, "bump_fit": {"res": 24, "spp": 2}}


@pytest.mark.parametrize("name", scenes.names())
def test_xml_export_renders_like_the_dict(tmp_path, name):
    """Every builder, written as XML (`relief scene NAME`) and read by
    Mitsuba's XML parser, renders the image its dict renders."""
    kw = SMALL.get(name, {"res": (32, 24), "spp": 2})
    files = export_xml(scenes.build(name, **kw), str(tmp_path / f"{name}.xml"))
    assert all((tmp_path / f).exists() for f in files)
    a = np.array(mi.render(mi.load_dict(scenes.build(name, **kw)), seed=3))
    b = np.array(mi.render(mi.load_file(str(tmp_path / f"{name}.xml")), seed=3))
    assert a.max() > 0
    # transforms round-trip through decimal text (as scale, rotate, translate):
    # an ulp can send a rare path elsewhere (one pixel of the default scene's glass)
    off = np.abs(a - b).max(-1) > 1e-5 * a.max()
    assert off.sum() <= max(1, off.size // 500), off.sum()
    assert np.abs(a - b).mean() <= 1e-6 * a.max()


def test_scenes_exported_into_one_folder_keep_their_own_textures(tmp_path):
    """`relief scene` writes every builder to out/ by default: textures are
    named after the XML (glass's sky was overwritten by glossy_detail's
    env.bitmap.exr: 2.26 off)."""
    names = [n for n in scenes.names() if n in ("default", "glass", "glossy_detail")]
    kws = {n: SMALL.get(n, {"res": (32, 24), "spp": 2}) for n in names}
    for n in names:
        export_xml(scenes.build(n, **kws[n]), str(tmp_path / f"{n}.xml"))
    for n in names:
        a = np.array(mi.render(mi.load_dict(scenes.build(n, **kws[n])), seed=3))
        b = np.array(mi.render(mi.load_file(str(tmp_path / f"{n}.xml")), seed=3))
        assert np.abs(a - b).mean() <= 1e-6 * a.max(), n


@pytest.mark.parametrize("name", ["default", "glass"])
def test_xml_export_keeps_traverse_keys(tmp_path, name):
    export_xml(scenes.build(name), str(tmp_path / "s.xml"))
    xml_keys = set(mi.traverse(mi.load_file(str(tmp_path / "s.xml"))).keys())
    assert xml_keys == set(mi.traverse(mi.load_dict(scenes.build(name))).keys())


ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def test_cli_writes_glass_in_a_fresh_process_and_it_renders_like_the_dict(tmp_path):
    """`relief scene glass` where nothing imported inverse before (its
    relief_specular integrator was unknown to the XML writer there)."""
    out = tmp_path / "glass.xml"
    env = dict(os.environ, PYTHONPATH=ROOT)
    r = subprocess.run([sys.executable, "-c", "import sys; from relief.cli import main; sys.exit(main(sys.argv[1:]))",
                        "scene", "glass", "-o", str(out)], cwd=ROOT, env=env, capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == [str(tmp_path / "textures" / "glass.env.bitmap.exr"), str(out)]
    assert 'integrator type="relief_specular"' in out.read_text()
    a = np.array(mi.render(mi.load_dict(scenes.build("glass")), spp=2, seed=3))
    b = np.array(mi.render(mi.load_file(str(out)), spp=2, seed=3))
    assert a.max() > 0
    assert np.abs(a - b).mean() <= 1e-6 * a.max()


def test_a_failing_export_leaves_nothing(tmp_path, monkeypatch):
    d = scenes.build("glass", res=8, spp=1)
    unknown = dict(d, integrator={"type": "no_such_integrator"})
    with pytest.raises(RuntimeError, match="no_such_integrator"):
        export_xml(unknown, str(tmp_path / "a" / "glass.xml"))
    # a texture that fails to write takes the XML and the folders with it
    from mitsuba_plugins import imageio

    def fail(path, img):
        raise OSError("disk full")
    monkeypatch.setattr(imageio, "write_exr", fail)
    with pytest.raises(OSError, match="disk full"):
        export_xml(d, str(tmp_path / "b" / "glass.xml"))
    assert os.listdir(tmp_path) == []
