"""raster in variants other than the default llvm_ad_rgb, each in a fresh
process: bitmap textures (diffuse RGB and 1-channel, normal maps, trilinear
filtering, textured lights) in llvm_ad_mono against a noise-free Mitsuba
reference of the same pixels; every raster entry point refuses scalar and
spectral variants with one ReliefError naming the variant."""
import json
import os
import subprocess
import sys

import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
ENV = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))


def _run(*args):
    return subprocess.run([sys.executable, *args], cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=600)


@pytest.mark.parametrize("variant", ["llvm_ad_mono", "llvm_ad_rgb"])
def test_bitmap_textures_match_mitsuba_in_variant(variant):
    """README: the rasterizer runs in JIT RGB and mono variants. In mono every
    bitmap texture failed in the import (Texture.from_mitsuba compared with
    texture.eval, one luminance channel there, as if it were RGB)."""
    run = _run(os.path.join(HERE, "_variant_raster.py"), variant)
    assert run.returncode == 0, run.stderr[-3000:]
    last = run.stdout.strip().splitlines()[-1]
    result = json.loads(last[last.index("{"):])
    assert len(result) == 13
    for case, (max_diff, peak) in result.items():
        assert peak > 0.1, (case, peak)
        # float rounding (measured at most 1.4e-6 of the peak: the area emitter)
        assert max_diff <= 1e-5 * peak, (variant, case, max_diff, peak)


ENTRY_POINTS = r"""
import sys
import mitsuba as mi
mi.set_variant(sys.argv[1])
import mitsuba_plugins
mitsuba_plugins.register()
import raster
from raster.shadows import shadow_polygons
sc = mi.load_dict({"type": "scene", "sensor": {"type": "perspective"},
                   "bulb": {"type": "point", "position": [0, 2, 1]},
                   "floor": {"type": "rectangle"},
                   "mirror": {"type": "rectangle", "to_world": mi.ScalarTransform4f().translate([0, 0, -1]),
                              "bsdf": {"type": "conductor"}}})
calls = {"raster.load": lambda: raster.load(sc),
         "raster.render": lambda: raster.render(sc),
         "raster.render scanline": lambda: raster.render(sc, shadows="scanline"),
         "shadow_polygons.build": lambda: shadow_polygons.build(sc, light=0),
         "raster.mirror.render": lambda: raster.mirror.render(sc, "mirror")}
for name, call in calls.items():
    try:
        call()
        print(name, "| no error")
    except mitsuba_plugins.ReliefError as e:
        print(name, "|", str(e).replace("\n", "\\n"))
    except Exception as e:
        print(name, "| not a ReliefError:", type(e).__name__, str(e).splitlines()[0])
"""


@pytest.mark.parametrize("variant", ["scalar_rgb", "llvm_ad_spectral"])
def test_every_entry_point_refuses_unsupported_variants(variant):
    """raster.load had no variant check: shadow_polygons (relief shadows) in
    scalar_rgb ended in Dr.Jit's 'dtype.unravel(): input array size is not
    divisible' traceback."""
    run = _run("-c", ENTRY_POINTS, variant)
    assert run.returncode == 0, run.stderr[-3000:]
    lines = [l for l in run.stdout.splitlines() if " | " in l]
    assert len(lines) == 5, run.stdout
    for line in lines:
        name, message = line.split(" | ", 1)
        assert message.startswith(f"raster: variant '{variant}' is not supported"), line
        assert "\\n" not in message, line
