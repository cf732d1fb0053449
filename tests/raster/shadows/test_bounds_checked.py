"""Every shadow pass reads inside its buffers, also on frames whose sample
count leaves SIMD lanes and fragment-chunk lanes unused (Dr.Jit's debug mode
checks every gather and reports a read out of bounds on stderr).  The volume
passes' depth test gathered the depth buffer for the unused tail lanes of
fragment chunks, 1-2 samples past its end, on small odd films."""
import os
import subprocess
import sys

import numpy as np

CHILD = r'''
import sys
import numpy as np, drjit as dr, mitsuba as mi
mi.set_variant("llvm_ad_rgb")
import mitsuba_plugins
mitsuba_plugins.register()
import raster
T = mi.ScalarTransform4f
rng = np.random.default_rng(int(sys.argv[1]))
for W, H, spp in ((5, 3, 1), (3, 3, 1), (7, 5, 4), (13, 1, 9)):
    scene = mi.load_dict({"type": "scene",
        "sensor": {"type": "perspective", "fov": 40, "to_world": T().look_at([0, 1, 5], [0, 0, 0], [0, 1, 0]),
                   "film": {"type": "hdrfilm", "width": W, "height": H}},
        "floor": {"type": "rectangle", "to_world": T().translate([0, -1, 0]).rotate([1, 0, 0], -90).scale(10)},
        "box": {"type": "cube", "to_world": T().rotate([0, 1, 0], float(rng.uniform(0, 90))).scale(0.6)},
        "bulb": {"type": "point", "position": rng.uniform([-2, 3, -1], [2, 5, 2]).tolist(),
                 "intensity": {"type": "rgb", "value": 20.0}}}, optimize=False)
    dr.set_flag(dr.JitFlag.Debug, True)
    for mode in ("volume-zpass", "volume-zfail", "volume-xor", "map", "polygons"):
        c = np.asarray(raster.render(scene, spp=spp, shadows=mode).color)
        assert np.isfinite(c).all(), (W, H, spp, mode)
    dr.set_flag(dr.JitFlag.Debug, False)
print("rendered")
'''


def test_shadow_passes_read_inside_their_buffers_on_odd_frames():
    seed = int.from_bytes(os.urandom(4), "little")
    p = subprocess.run([sys.executable, "-c", CHILD, str(seed)], capture_output=True, text=True, timeout=600,
                       env=dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path)))
    assert p.returncode == 0 and "rendered" in p.stdout, (seed, p.stderr[-2000:])
    oob = [line for line in p.stderr.splitlines() if "out-of-bounds" in line]
    assert not oob, (seed, len(oob), oob[:3])
