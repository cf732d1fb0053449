"""Package set-up: variant handling, the libLLVM guard, image files, the CLI."""
import os

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

import mitsuba_plugins
from mitsuba_plugins import ReliefError
from mitsuba_plugins import imageio
from relief.cli import main


def test_register_is_idempotent_and_follows_variant_switches():
    v0 = mitsuba_plugins.register()
    assert mitsuba_plugins.register() == v0
    for name in mitsuba_plugins.plugin_names():
        assert name.startswith("relief_"), name
    mi.set_variant("llvm_ad_mono")
    assert mitsuba_plugins.register() == "llvm_ad_mono"
    mitsuba_plugins.register(v0)
    assert mi.variant() == v0


def test_unknown_variant_is_a_clear_error():
    with pytest.raises(ReliefError, match="unknown Mitsuba variant"):
        mitsuba_plugins.register("llvm_rgb_nope")


@pytest.mark.parametrize("version", [(15, 0, 7), (16, 0, 6)])
def test_crashing_llvm_is_refused_with_the_fix(monkeypatch, version):
    monkeypatch.setattr(dr.detail, "llvm_version", lambda: version)
    with pytest.raises(ReliefError, match="libllvm19.*DRJIT_LIBLLVM_PATH"):
        mitsuba_plugins.check_llvm()


def test_loaded_llvm_is_usable():
    assert dr.detail.llvm_version()[0] >= 17


def test_exr_round_trip_is_exact_and_atomic(tmp_path):
    img = np.random.default_rng(0).random((5, 7, 3)).astype(np.float32)
    path = tmp_path / "a.exr"
    written = imageio.write_image(str(path), img)
    assert written == [str(path), str(tmp_path / "a.png")]
    assert np.array_equal(imageio.read_exr(str(path)), img)
    assert sorted(os.listdir(tmp_path)) == ["a.exr", "a.png"]   # no temporary left


def test_failed_write_leaves_nothing(tmp_path, monkeypatch):
    import OpenEXR

    class Boom:
        def __init__(self, *a, **k):
            pass

        def write(self, path):
            open(path, "wb").write(b"half")
            raise OSError("disk full")
    monkeypatch.setattr(OpenEXR, "File", Boom)
    with pytest.raises(OSError):
        imageio.write_exr(str(tmp_path / "b.exr"), np.zeros((2, 2, 3)))
    assert os.listdir(tmp_path) == []


def test_cli_render_writes_exr_and_preview(tmp_path):
    out = tmp_path / "r.exr"
    assert main(["render", "default", "-o", str(out), "--spp", "2"]) == 0
    img = imageio.read_exr(str(out))
    assert img.shape[2] == 3 and np.isfinite(img).all() and img.mean() > 0
    assert (tmp_path / "r.png").exists()


def test_cli_errors_name_the_input(tmp_path, capsys):
    assert main(["render", str(tmp_path / "missing.xml"), "-o", str(tmp_path / "x.exr")]) == 2
    assert "missing.xml" in capsys.readouterr().err
    assert main(["render", "nosuchscene", "-o", str(tmp_path / "x.exr")]) == 2
    assert "nosuchscene" in capsys.readouterr().err


def test_packages_import_before_a_variant_is_set():
    """``import raster`` (or inverse, scenes, the CLI, the benchmarks) must not
    need a Mitsuba variant (the scene cache's traversal callback subclasses
    a class that exists only once one is set), and the cache must work in the
    variant set afterwards, also after a switch to another variant and back:
    a frame after an update equals a fresh import's."""
    import subprocess
    import sys
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    variant = mitsuba_plugins.requested_variant()
    mono = variant.replace("_rgb", "_mono") if variant.endswith("_rgb") else "llvm_ad_mono"
    code = (
        "import mitsuba as mi, numpy as np\n"
        "import raster, inverse, scenes, benchmarks, relief.cli, mitsuba_plugins\n"
        "assert mi.variant() is None, mi.variant()\n"
        f"mitsuba_plugins.register({variant!r})\n"
        "from scenes import common\n"
        "s = common.scene({'ball': {'type': 'sphere', 'bsdf': common.diffuse([0.5, 0.6, 0.7])},\n"
        "                  'sun': {'type': 'directional', 'direction': [0, -1, -1]}},\n"
        "                 common.sensor(res=(16, 12)))\n"
        "a = raster.render(s).color\n"
        "p = mi.traverse(s); p['ball.to_world'] = mi.ScalarTransform4f().translate([0.3, 0, 0]); p.update()\n"
        "b, ref = np.array(raster.render(s).color), np.array(raster.render(raster.load(s)).color)\n"
        "assert np.array_equal(b, ref) and not np.array_equal(np.array(a), b)\n"
        # another variant in between, then this one again
        f"mitsuba_plugins.register({mono!r})\n"
        "m = common.scene({'ball': {'type': 'sphere'}, 'sun': {'type': 'directional', 'direction': [0, -1, -1]}},\n"
        "                 common.sensor(res=(16, 12)))\n"
        "c = np.array(raster.render(m).color)\n"
        "q = mi.traverse(m); q['ball.to_world'] = mi.ScalarTransform4f().translate([0.3, 0, 0]); q.update()\n"
        "d = np.array(raster.render(m).color)\n"
        "assert np.array_equal(d, np.array(raster.render(raster.load(m)).color)) and not np.array_equal(c, d)\n"
        f"mitsuba_plugins.register({variant!r})\n"
        "p = mi.traverse(s); p['ball.to_world'] = mi.ScalarTransform4f().translate([0, 0.2, 0]); p.update()\n"
        "assert np.array_equal(np.array(raster.render(s).color), np.array(raster.render(raster.load(s)).color))\n"
        "print('ok')\n")
    env = dict(os.environ, PYTHONPATH=root + os.pathsep + os.environ.get("PYTHONPATH", ""))
    r = subprocess.run([sys.executable, "-c", code], cwd=root, env=env, capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout.strip().endswith("ok"), r.stderr[-2000:]
