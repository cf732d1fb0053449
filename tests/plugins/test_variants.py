"""Every relief plugin in scalar, spectral and mono variants against its
built-in counterpart (same scene, seed, spp), one fresh process per variant
(plugin classes are bound to the variant that was active when they were
built). The default variant, llvm_ad_rgb, is what the other tests run."""
import json
import os
import subprocess
import sys

import mitsuba as mi
import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
PLUGINS = ["relief_dielectric", "relief_normalmap", "relief_bumpmap", "relief_envmap",
           "relief_cubemap", "relief_filter", "relief_normalmap over conductor", "relief_bumpmap over dielectric"]


@pytest.mark.parametrize("variant", ["scalar_rgb", "scalar_spectral", "llvm_ad_spectral", "llvm_ad_mono"])
def test_plugins_match_builtins_in_variant(variant):
    assert variant in mi.variants()
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    run = subprocess.run([sys.executable, os.path.join(HERE, "_variant_check.py"), variant],
                         cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-3000:]
    last = run.stdout.strip().splitlines()[-1]      # after Mitsuba's log lines (mono: film warning)
    result = json.loads(last[last.index("{"):])
    assert sorted(result) == sorted(PLUGINS)
    for plugin, (max_diff, peak) in result.items():
        assert peak > 0.05, (plugin, peak)
        # float rounding: measured at most 3e-6 of the peak (spectral cube map)
        assert max_diff <= 1e-5 * peak, (variant, plugin, max_diff, peak)
